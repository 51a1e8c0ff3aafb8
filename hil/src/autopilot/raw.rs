//! Raw MAVLink 2 frames for what the generated dialect cannot express (pure).
//!
//! PX4 answers a command id it does not know with COMMAND_ACK UNSUPPORTED (AUTOPILOTS.md), and
//! streams messages that pymavlink 2.4.50's common.xml (our dialect's) does not know (ids 8,
//! 380, 411, 436). The generated `MavCmd` has no variant for an unknown id, so such a command
//! does not decode and its ack cannot be encoded; this module finds those commands in the raw
//! bytes and builds the frames by hand (header, payload, X.25 CRC with the message's CRC_EXTRA).

use boatland::link::dialect::MavCmd;
use num_traits::FromPrimitive;

/// MAVLink 2's start byte.
const STX: u8 = 0xFD;
/// COMMAND_INT, COMMAND_LONG and COMMAND_ACK: ids and CRC_EXTRA (common.xml).
pub const COMMAND_INT: (u32, u8) = (75, 158);
pub const COMMAND_LONG: (u32, u8) = (76, 152);
pub const COMMAND_ACK: (u32, u8) = (77, 143);

/// A command whose id the dialect does not know, as it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCommand {
    pub command: u16,
    pub source_system: u8,
    pub source_component: u8,
    pub target_system: u8,
    pub target_component: u8,
    /// Whether the frame carried a signature (not verified).
    pub signed: bool,
}

/// MAVLink's CRC-16/MCRF4XX (X.25) over `bytes`, continuing from `crc`.
pub fn crc_accumulate(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        let mut tmp = b ^ (crc & 0xFF) as u8;
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ ((tmp as u16) << 8) ^ ((tmp as u16) << 3) ^ ((tmp as u16) >> 4);
    }
    crc
}

/// A MAVLink 2 frame (unsigned) of message `msgid` with `payload` (trailing zeros trimmed, as
/// MAVLink 2 sends them, keeping at least one byte), CRC over the header, payload and
/// `crc_extra`.
pub fn frame(sequence: u8, system: u8, component: u8, msgid: u32, payload: &[u8], crc_extra: u8) -> Vec<u8> {
    let mut len = payload.len();
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let mut out = Vec::with_capacity(12 + len);
    out.extend_from_slice(&[STX, len as u8, 0, 0, sequence, system, component]);
    out.extend_from_slice(&msgid.to_le_bytes()[..3]);
    out.extend_from_slice(&payload[..len]);
    let crc = crc_accumulate(crc_accumulate(0xFFFF, &out[1..]), &[crc_extra]);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// COMMAND_ACK for a command id the dialect has no name for.
pub fn command_ack(sequence: u8, system: u8, component: u8, command: u16, result: u8, target: (u8, u8)) -> Vec<u8> {
    let mut p = [0u8; 10];
    p[..2].copy_from_slice(&command.to_le_bytes());
    p[2] = result;
    p[8] = target.0;
    p[9] = target.1;
    frame(sequence, system, component, COMMAND_ACK.0, &p, COMMAND_ACK.1)
}

/// The COMMAND_LONG and COMMAND_INT frames in `bytes` (a datagram, or a chunk of a stream:
/// a frame split across chunks is missed) with a good CRC and a command id `MavCmd` does not
/// know. Unsigned and signed frames alike (the signature is not checked: these are answered
/// UNSUPPORTED, nothing is done).
pub fn unknown_commands(bytes: &[u8]) -> Vec<UnknownCommand> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 12 <= bytes.len() {
        if bytes[i] != STX {
            i += 1;
            continue;
        }
        let len = bytes[i + 1] as usize;
        let signed = bytes[i + 2] & 1 != 0;
        let end = i + 10 + len + 2;
        if end > bytes.len() {
            break;
        }
        let msgid = u32::from_le_bytes([bytes[i + 7], bytes[i + 8], bytes[i + 9], 0]);
        let extra = match msgid {
            x if x == COMMAND_LONG.0 => COMMAND_LONG.1,
            x if x == COMMAND_INT.0 => COMMAND_INT.1,
            _ => {
                i += 1;
                continue;
            }
        };
        let crc = crc_accumulate(crc_accumulate(0xFFFF, &bytes[i + 1..i + 10 + len]), &[extra]);
        if crc.to_le_bytes() != [bytes[end - 2], bytes[end - 1]] {
            i += 1;
            continue;
        }
        // Both messages carry the command at payload offset 28, then the target system and
        // component; MAVLink 2 trims trailing zeros, so pad.
        let mut p = [0u8; 35];
        let n = len.min(35);
        p[..n].copy_from_slice(&bytes[i + 10..i + 10 + n]);
        let command = u16::from_le_bytes([p[28], p[29]]);
        if <MavCmd as FromPrimitive>::from_u16(command).is_none() {
            out.push(UnknownCommand {
                command,
                source_system: bytes[i + 5],
                source_component: bytes[i + 6],
                target_system: p[30],
                target_component: p[31],
                signed,
            });
        }
        i = end + if signed { 13 } else { 0 };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland::link::dialect::*;
    use boatland::link::frame::{Decoder, Encoder, LinkStats};
    use boatland::link::MavMessage;
    use std::sync::Arc;

    #[test]
    fn hand_built_ack_is_the_encoders_byte_for_byte() {
        let mut e = Encoder::new(1, 1, None);
        let m = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            progress: 0,
            result_param2: 0,
            target_system: 255,
            target_component: 190,
        });
        let want = e.encode(&m);
        assert_eq!(command_ack(0, 1, 1, 22, 3, (255, 190)), want);
    }

    #[test]
    fn an_unknown_command_id_is_found_and_known_ones_are_not() {
        let mut e = Encoder::new(255, 190, None);
        let known = e.encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_NAV_TAKEOFF,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        assert!(unknown_commands(&known).is_empty());
        // COMMAND_LONG 31999 to 1/1, built by hand: the decoder cannot read it.
        let mut p = [0u8; 33];
        p[0..4].copy_from_slice(&1.5f32.to_le_bytes());
        p[28..30].copy_from_slice(&31999u16.to_le_bytes());
        p[30] = 1;
        p[31] = 1;
        let raw = frame(7, 255, 190, COMMAND_LONG.0, &p, COMMAND_LONG.1);
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), None);
        let mut frames = Vec::new();
        d.push_datagram(&raw, &mut frames);
        assert!(frames.is_empty());
        let mut both = known.clone();
        both.extend_from_slice(&raw);
        let u = unknown_commands(&both);
        assert_eq!(u, vec![UnknownCommand { command: 31999, source_system: 255, source_component: 190, target_system: 1, target_component: 1, signed: false }]);
        // A bad CRC is not a command.
        let mut bad = raw.clone();
        let n = bad.len();
        bad[n - 1] ^= 0x55;
        assert!(unknown_commands(&bad).is_empty());
    }

    #[test]
    fn messages_outside_the_dialect_are_framed_and_skipped_by_our_decoder() {
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), None);
        let mut bytes = frame(3, 1, 1, 436, &[1, 2, 3, 4, 5, 6, 7, 8, 9], 193);
        let mut e = Encoder::new(1, 1, None);
        bytes.extend(e.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let mut frames = Vec::new();
        d.push_datagram(&bytes, &mut frames);
        assert_eq!(frames.len(), 1);
        assert_eq!(stats.snapshot().unknown_messages, 1);
    }
}
