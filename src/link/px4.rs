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

use boatland_dialect::boatland::{MavAutopilot, MavCmd, MavModeFlag, MavResult, MavState, MavType, HEARTBEAT_DATA};
use boatland_dialect::MavMessage;
use tokio::sync::watch;
use tokio::time::Instant;

use super::command::{Command, CommandOutcome};
use super::connection::{LinkError, LinkHandle, SetpointStream};
use super::state::{LinkStatus, Px4Mode, VehicleState};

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
