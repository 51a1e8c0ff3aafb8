//! boatland's MAVLink dialect, generated at build time by `mavlink-bindgen` from
//! `dialects/boatland.xml` (which includes the pinned `common.xml`, `standard.xml` and
//! `minimal.xml` beside it; see `dialects/README.md` for where they came from).
//!
//! It lives in its own crate so that the ~34k generated lines compile once: inside the daemon
//! crate they made every incremental build about 15 s.
//!
//! # What is here
//! - [`boatland`]: the generated dialect module: `MavMessage` (every message of common.xml plus
//!   `BOATLAND_STATUS` 42100, `BOATLAND_SIM_TRUTH` 42101, `BOATLAND_TOUCHDOWN` 42102), the
//!   `*_DATA` structs, and the enums (`MavCmd` carries `MAV_CMD_BOATLAND_LANDING` 42100).
//! - Re-exports of the `mavlink-core` items the link layer needs to frame, check and sign bytes,
//!   so that the daemon crate depends on one MAVLink crate only.

#[allow(clippy::all, unused_imports, deprecated)]
mod generated {
    include!(concat!(env!("OUT_DIR"), "/mod.rs"));
}

pub use generated::boatland;

/// The dialect's message enum, the type every frame of the link decodes into.
pub use generated::boatland::MavMessage;

/// Framing, CRC and signing primitives from `mavlink-core` (same version the code was generated for).
pub use mavlink_core::{
    calculate_crc, consts, error::ParserError, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion,
    Message, MessageData, SigningConfig, SigningData,
};

/// `crate::utils::RustDefault` is named by generated serde attributes of extension fields.
#[cfg(feature = "serde")]
#[doc(hidden)]
pub mod utils {
    pub use mavlink_core::utils::RustDefault;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_messages_have_their_ids() {
        assert_eq!(boatland::BOATLAND_STATUS_DATA::ID, 42100);
        assert_eq!(boatland::BOATLAND_SIM_TRUTH_DATA::ID, 42101);
        assert_eq!(boatland::BOATLAND_TOUCHDOWN_DATA::ID, 42102);
        assert_eq!(boatland::MavCmd::MAV_CMD_BOATLAND_LANDING as u32, 42100);
        // common.xml is there too, with the pinned version's messages.
        assert_eq!(MavMessage::message_id_from_name("LANDING_TARGET"), Some(149));
    }

    #[test]
    fn crc_extra_matches_pymavlink() {
        // pymavlink 2.4.50's mavgen on dialects/boatland.xml computes the same CRC_EXTRA; a
        // change to a message's fields changes these and breaks every Python peer until it is
        // regenerated, so it must be deliberate.
        assert_eq!(boatland::BOATLAND_STATUS_DATA::EXTRA_CRC, 196);
        assert_eq!(boatland::BOATLAND_SIM_TRUTH_DATA::EXTRA_CRC, 43);
        assert_eq!(boatland::BOATLAND_TOUCHDOWN_DATA::EXTRA_CRC, 106);
    }

    #[test]
    fn extension_fields_are_generated() {
        // Needs mavlink-bindgen's `mav2-message-extensions` feature; without it these fields
        // silently disappear.
        let lt = boatland::LANDING_TARGET_DATA::default();
        let _ = (lt.x, lt.y, lt.z, lt.position_valid);
        let ack = boatland::COMMAND_ACK_DATA::default();
        let _ = (ack.progress, ack.result_param2, ack.target_system);
    }
}
