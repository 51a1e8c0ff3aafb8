//! The PX4 flavour: OFFBOARD entry and loss, arming, as PX4 behaves towards a companion
//! (AUTOPILOTS.md):
//! - OFFBOARD is entered only after setpoints have streamed at > 2 Hz for more than about 1 s;
//!   so [`enter_offboard`] waits until its stream has run [`OffboardConfig::min_stream`]
//!   (1.2 s by default) before sending `DO_SET_MODE`;
//! - armed without a stream, PX4 refuses with TEMPORARILY_REJECTED: reported as
//!   [`OffboardOutcome::Refused`];
//! - an accepted mode change shows on the next 1 Hz heartbeat (~0.2 s on PX4): confirmed within
//!   [`OffboardConfig::confirm_timeout`];
//! - offboard loss: after `COM_OF_LOSS_T` (1 s) without setpoints PX4 leaves OFFBOARD (RTL
//!   with no RC), which the companion sees 1.2–1.9 s after its last setpoint:
//!   [`offboard_lost`] resolves on that mode change, a disarm, or link loss.

use std::time::Duration;

use boatland_dialect::boatland::{MavAutopilot, MavCmd, MavModeFlag, MavResult, MavSeverity, MavState, MavType, HEARTBEAT_DATA, STATUSTEXT_DATA};
use boatland_dialect::MavMessage;
use tokio::sync::watch;
use tokio::time::Instant;

use super::command::{Command, CommandOutcome};
use super::connection::{LinkError, LinkHandle, SetpointStream};
use super::state::{LinkStatus, Px4Mode, VehicleState};

/// PX4's offboard-loss failsafe action (`COM_OBL_RC_ACT`, commander_params.c of PX4 main
/// 2026-03: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7
/// Disarm; it acts `COM_OF_LOSS_T` after the last setpoint; without RC the manual ones fall
/// back to Return, AUTOPILOTS.md).
pub const COM_OBL_RC_ACT: &str = "COM_OBL_RC_ACT";
pub const COM_OBL_RC_ACT_RTL: i32 = 3;
pub const COM_OBL_RC_ACT_LAND: i32 = 4;
pub const COM_OBL_RC_ACT_HOLD: i32 = 5;
/// PX4's offboard-loss timeout (`COM_OF_LOSS_T`, s, 0..60, default 1.0): how long it flies the
/// last setpoint after the stream stops.
pub const COM_OF_LOSS_T: &str = "COM_OF_LOSS_T";

/// `param2` of `MAV_CMD_COMPONENT_ARM_DISARM` that forces arming/disarming past the checks.
pub const FORCE_ARM_MAGIC: f32 = 21196.0;

/// `MAV_CMD_DO_SET_MODE` for a PX4 mode: base mode `MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`, custom
/// main mode in param2, sub mode in param3.
pub fn set_mode(mode: Px4Mode) -> Command {
    Command::new(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode.main as f32, mode.sub as f32, 0.0, 0.0, 0.0, 0.0])
}

/// `MAV_CMD_COMPONENT_ARM_DISARM`; `force` adds PX4's 21196.
pub fn arm(arm: bool, force: bool) -> Command {
    let p2 = if force { FORCE_ARM_MAGIC } else { 0.0 };
    Command::new(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [if arm { 1.0 } else { 0.0 }, p2, 0.0, 0.0, 0.0, 0.0, 0.0])
}

/// Chunks of one logical STATUSTEXT are at most this many (the rest of a longer text is cut).
pub const STATUSTEXT_MAX_CHUNKS: usize = 5;

/// `text` as STATUSTEXT messages. Text that fits the 50-byte field is one message with `id` 0.
/// Longer text is split at character boundaries into chunks with `id` (MAVLink 2's long
/// STATUSTEXT: `chunk_seq` from 0, a NUL in the last one, so a chunk of exactly 50 bytes is
/// followed by an empty one), at most [`STATUSTEXT_MAX_CHUNKS`]; `id` 0 cuts it to one message
/// instead.
pub fn statustext(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    const N: usize = 50;
    let msg = |chunk: &str, id: u16, seq: u8| {
        let mut bytes = [0u8; N];
        bytes[..chunk.len()].copy_from_slice(chunk.as_bytes());
        MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: bytes.into(), id, chunk_seq: seq })
    };
    let mut chunks = Vec::new();
    let mut rest = text;
    while !rest.is_empty() && chunks.len() < STATUSTEXT_MAX_CHUNKS {
        let mut end = rest.len().min(N);
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        chunks.push(&rest[..end]);
        rest = &rest[end..];
    }
    if chunks.len() <= 1 || id == 0 {
        return vec![msg(chunks.first().copied().unwrap_or(""), 0, 0)];
    }
    if chunks.last().is_some_and(|c| c.len() == N) && chunks.len() < STATUSTEXT_MAX_CHUNKS {
        chunks.push("");
    }
    chunks.iter().enumerate().map(|(k, c)| msg(c, id, k as u8)).collect()
}

/// HEARTBEAT as PX4 sends it (a quadrotor): custom mode enabled and stabilised, guided and auto
/// flags in its auto and offboard modes, `SAFETY_ARMED` and `MAV_STATE_ACTIVE` when armed. The
/// mock autopilot sends it, the tests' fake autopilots too; the daemon reads the mode and the
/// armed flag ([`super::state`]).
pub fn heartbeat(armed: bool, mode: Px4Mode) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    if mode.main == Px4Mode::MAIN_AUTO || mode.is_offboard() {
        base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: if armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
        mavlink_version: 3,
    })
}

/// Timing of the OFFBOARD entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardConfig {
    /// Stream this long before asking for OFFBOARD. Default 1.2 s (PX4 wants "more than about
    /// 1 s"); lower risks a TEMPORARILY_REJECTED.
    pub min_stream: Duration,
    /// After the ack, wait this long for a heartbeat showing OFFBOARD. Default 2.5 s (heartbeats
    /// come at 1 Hz).
    pub confirm_timeout: Duration,
}

impl Default for OffboardConfig {
    fn default() -> Self {
        Self { min_stream: Duration::from_millis(1200), confirm_timeout: Duration::from_millis(2500) }
    }
}

/// How an OFFBOARD request ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffboardOutcome {
    /// Accepted, and the heartbeat shows OFFBOARD.
    Engaged,
    /// The autopilot refused (PX4: TEMPORARILY_REJECTED when the stream is missing).
    Refused { result: MavResult, result_param2: i32 },
    /// No final ack.
    CommandTimedOut { attempts: u8 },
    /// Accepted, but the heartbeat did not show OFFBOARD in time (last mode seen).
    NotConfirmed { mode: Option<Px4Mode> },
    /// The setpoint stream stopped (I/O error) before the switch.
    StreamStopped,
}

/// Switches PX4 to OFFBOARD with `stream` already running (≥ 10 Hz by construction).
///
/// # Errors
/// [`LinkError`] on I/O failure; refusals and timeouts are outcomes.
pub async fn enter_offboard(
    link: &LinkHandle,
    stream: &SetpointStream,
    cfg: &OffboardConfig,
) -> Result<OffboardOutcome, LinkError> {
    tokio::time::sleep_until(stream.started() + cfg.min_stream).await;
    if !stream.is_running() {
        return Ok(OffboardOutcome::StreamStopped);
    }
    match link.command(set_mode(Px4Mode::OFFBOARD)).await? {
        CommandOutcome::Accepted => {}
        CommandOutcome::Refused { result, result_param2 } => return Ok(OffboardOutcome::Refused { result, result_param2 }),
        CommandOutcome::TimedOut { attempts, .. } => return Ok(OffboardOutcome::CommandTimedOut { attempts }),
    }
    let mut state = link.state();
    let deadline = Instant::now() + cfg.confirm_timeout;
    let confirmed = tokio::time::timeout_at(deadline, state.wait_for(|s| s.px4_mode.is_some_and(|m| m.is_offboard()))).await;
    let confirmed = confirmed.map(|r| r.map(|_| ()));
    match confirmed {
        Ok(Ok(())) => Ok(OffboardOutcome::Engaged),
        Ok(Err(_)) => Err(LinkError::Closed),
        Err(_) => Ok(OffboardOutcome::NotConfirmed { mode: state.borrow().px4_mode }),
    }
}

/// Why OFFBOARD ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OffboardLoss {
    /// The autopilot switched to another mode (PX4's offboard-loss failsafe: RTL, hold, land).
    ModeChanged(Px4Mode),
    /// The vehicle disarmed.
    Disarmed,
    /// No heartbeat for the link-loss time.
    LinkLost,
}

/// Classifies a state seen while OFFBOARD was expected; `None` while all is well.
pub fn offboard_loss(state: &VehicleState) -> Option<OffboardLoss> {
    if state.link == LinkStatus::Lost {
        return Some(OffboardLoss::LinkLost);
    }
    if state.armed == Some(false) {
        return Some(OffboardLoss::Disarmed);
    }
    match state.px4_mode {
        Some(m) if !m.is_offboard() => Some(OffboardLoss::ModeChanged(m)),
        _ => None,
    }
}

/// Resolves when OFFBOARD ends (see [`OffboardLoss`]).
///
/// # Errors
/// [`LinkError::Closed`] if the link stops.
pub async fn offboard_lost(state: &mut watch::Receiver<VehicleState>) -> Result<OffboardLoss, LinkError> {
    let s = state.wait_for(|s| offboard_loss(s).is_some()).await.map_err(|_| LinkError::Closed)?;
    Ok(offboard_loss(&s).expect("checked by wait_for"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parts(msgs: &[MavMessage]) -> Vec<(u16, u8, String)> {
        msgs.iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(t) => {
                    let b: &[u8] = &t.text[..];
                    let n = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                    (t.id, t.chunk_seq, String::from_utf8(b[..n].to_vec()).unwrap())
                }
                other => panic!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn statustext_is_one_message_or_chunks_at_character_boundaries() {
        let w = MavSeverity::MAV_SEVERITY_WARNING;
        assert_eq!(parts(&statustext(w, "short", 7)), vec![(0, 0, "short".to_string())]);
        assert_eq!(parts(&statustext(w, "", 7)), vec![(0, 0, String::new())]);
        // 60 bytes: 50 + 10, id kept; with id 0, cut to the first 50.
        let t = "a".repeat(60);
        assert_eq!(parts(&statustext(w, &t, 7)), vec![(7, 0, "a".repeat(50)), (7, 1, "a".repeat(10))]);
        assert_eq!(parts(&statustext(w, &t, 0)), vec![(0, 0, "a".repeat(50))]);
        // Exactly 100 bytes: an empty chunk ends it (the NUL that says "last").
        let p = parts(&statustext(w, &"b".repeat(100), 3));
        assert_eq!(p.iter().map(|x| (x.1, x.2.len())).collect::<Vec<_>>(), vec![(0, 50), (1, 50), (2, 0)]);
        // A two-byte character across the 50-byte edge goes whole into the next chunk.
        let t = format!("{}é{}", "c".repeat(49), "d".repeat(5));
        let p = parts(&statustext(w, &t, 1));
        assert_eq!((p[0].2.len(), p[1].2.as_str()), (49, "éddddd"));
        // At most STATUSTEXT_MAX_CHUNKS chunks.
        assert_eq!(statustext(w, &"e".repeat(1000), 2).len(), STATUSTEXT_MAX_CHUNKS);
    }
}
