//! Velocity setpoints on the wire: [`crate::types::Setpoint`] → `SET_POSITION_TARGET_LOCAL_NED`.
//!
//! Frame choice. The core's setpoint is in the *level* frame (x forward along the heading, y
//! right, z down). PX4 and ArduPilot both read velocity in `MAV_FRAME_BODY_NED` (8) as rotated by
//! the heading only, which is exactly the level frame: so [`SetpointFrame::BodyNed`] (the
//! default) sends the core's numbers unchanged and does not depend on our copy of the yaw being
//! fresh. [`SetpointFrame::LocalNed`] rotates by the latest ATTITUDE yaw for autopilots or
//! configurations that need the local frame; it refuses to guess when no yaw is known.
//! (`MAV_FRAME_BODY_OFFSET_NED` is rejected by PX4 for velocity.)
//!
//! Type mask: velocity and yaw rate used, everything else ignored:
//! `X|Y|Z_IGNORE (0x007) | AX|AY|AZ_IGNORE (0x1C0) | YAW_IGNORE (0x400)` = **0x05C7**
//! (bit 9, FORCE_SET, clear; bit 11, YAW_RATE_IGNORE, clear). Without yaw rate it would be
//! 0x0DC7 (3527), as AUTOPILOTS.md says. All three velocity axes are always sent.

use boatland_dialect::boatland::{MavFrame, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA};
use boatland_dialect::MavMessage;

use crate::types::Setpoint;

/// The type mask for velocity + yaw rate (see the module docs for the bits).
pub const VELOCITY_YAW_RATE_TYPE_MASK: u16 = 0x05C7;

/// The frame the velocity is expressed in on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SetpointFrame {
    /// `MAV_FRAME_BODY_NED` (8): the level frame itself; the autopilot rotates by its heading.
    #[default]
    BodyNed,
    /// `MAV_FRAME_LOCAL_NED` (1): rotated here by the latest known yaw.
    LocalNed,
}

/// Why a setpoint was not sent.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SetpointError {
    #[error("setpoint is not finite ({0:?}); refusing to send it")]
    NotFinite(Setpoint),
    #[error("LOCAL_NED setpoints need the vehicle's yaw, and no ATTITUDE has arrived yet")]
    NoYaw,
}

/// The type mask as the generated bitflags, built from the named bits (so that a typo in the
/// constant above cannot go unnoticed: a test compares them).
pub fn velocity_yaw_rate_mask() -> PositionTargetTypemask {
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
}

/// Builds the message for `sp`.
///
/// `yaw_rad` is the vehicle's current yaw (needed for [`SetpointFrame::LocalNed`] only);
/// `time_boot_ms` is our time since the link started; `target` the autopilot's system and
/// component.
///
/// # Errors
/// [`SetpointError::NotFinite`] for NaN/inf components, [`SetpointError::NoYaw`] for LOCAL_NED
/// without a yaw.
pub fn setpoint_message(
    sp: &Setpoint,
    frame: SetpointFrame,
    yaw_rad: Option<f64>,
    time_boot_ms: u32,
    target: (u8, u8),
) -> Result<MavMessage, SetpointError> {
    let [x, y, z] = sp.velocity_level_mps;
    if !(x.is_finite() && y.is_finite() && z.is_finite() && sp.yaw_rate_radps.is_finite()) {
        return Err(SetpointError::NotFinite(*sp));
    }
    let (vx, vy, coordinate_frame) = match frame {
        // Deprecated in common.xml in favour of BODY_FRD, but BODY_NED (8) is what PX4 and
        // ArduPilot read as "rotated by heading only" for velocity setpoints.
        #[allow(deprecated)]
        SetpointFrame::BodyNed => (x, y, MavFrame::MAV_FRAME_BODY_NED),
        SetpointFrame::LocalNed => {
            let yaw = yaw_rad.filter(|y| y.is_finite()).ok_or(SetpointError::NoYaw)?;
            let (s, c) = yaw.sin_cos();
            (c * x - s * y, s * x + c * y, MavFrame::MAV_FRAME_LOCAL_NED)
        }
    };
    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        vx: vx as f32,
        vy: vy as f32,
        vz: z as f32,
        yaw_rate: sp.yaw_rate_radps as f32,
        type_mask: velocity_yaw_rate_mask(),
        target_system: target.0,
        target_component: target.1,
        coordinate_frame,
        ..Default::default()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_bits() {
        assert_eq!(velocity_yaw_rate_mask().bits(), VELOCITY_YAW_RATE_TYPE_MASK);
        assert_eq!(VELOCITY_YAW_RATE_TYPE_MASK | 0x0800, 0x0DC7, "without yaw rate: AUTOPILOTS.md's 3527");
    }

    #[test]
    fn body_ned_passes_level_frame_through_local_ned_rotates() {
        let sp = Setpoint { velocity_level_mps: [1.0, 0.5, 0.2], yaw_rate_radps: 0.1 };
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) =
            setpoint_message(&sp, SetpointFrame::BodyNed, None, 7, (1, 1)).unwrap()
        else {
            panic!()
        };
        assert_eq!((m.vx, m.vy, m.vz, m.yaw_rate), (1.0, 0.5, 0.2, 0.1));
        assert_eq!(m.coordinate_frame as u8, 8, "MAV_FRAME_BODY_NED");
        // Heading east (yaw 90°): forward is east, right is south.
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) =
            setpoint_message(&sp, SetpointFrame::LocalNed, Some(std::f64::consts::FRAC_PI_2), 7, (1, 1)).unwrap()
        else {
            panic!()
        };
        assert!((m.vx - -0.5).abs() < 1e-6 && (m.vy - 1.0).abs() < 1e-6, "{m:?}");
        assert_eq!(m.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        assert_eq!(setpoint_message(&sp, SetpointFrame::LocalNed, None, 0, (1, 1)), Err(SetpointError::NoYaw));
        let nan = Setpoint { velocity_level_mps: [f64::NAN, 0.0, 0.0], yaw_rate_radps: 0.0 };
        assert!(matches!(setpoint_message(&nan, SetpointFrame::BodyNed, None, 0, (1, 1)), Err(SetpointError::NotFinite(_))));
    }
}
