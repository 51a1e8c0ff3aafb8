//! The MAVLink command protocol (mavlink.io "Command Protocol"): send `COMMAND_LONG`, wait for
//! the matching `COMMAND_ACK`, re-send with `confirmation` incremented when none arrives in
//! time, keep waiting (without re-sending) while the autopilot answers `MAV_RESULT_IN_PROGRESS`.
//!
//! Judged by the *last* final ack: PX4 (main since 2025-04) answers DO_SET_MODE with two final
//! acks 2–4 ms apart, an unconditional ACCEPTED from its MAVLink receiver and then commander's
//! real result (armed OFFBOARD without a setpoint stream: ACCEPTED, then TEMPORARILY_REJECTED;
//! AUTOPILOTS.md). So after a final ack the command waits [`CommandConfig::final_ack_window`]
//! for another; each later final ack replaces the outcome (and restarts the window). A mode is
//! then confirmed by the heartbeat (`px4::enter_offboard`), not by an ack.
//!
//! An ack matches when its `command` is ours, it comes from the system (and component, unless
//! we broadcast to component 0) we addressed, and its `target_system` is us or 0 (acks without
//! the MAVLink 2 extension fields carry 0). MAVLink cannot tell two outstanding commands with
//! the same id apart, so the link runs at most one command per id at a time (others wait).

use std::time::Duration;

use boatland_dialect::boatland::{MavCmd, MavResult, COMMAND_LONG_DATA};
use boatland_dialect::MavMessage;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{timeout_at, Instant};

use super::connection::{LinkError, LinkHandle};

/// Timing of the command protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandConfig {
    /// How long to wait for an ack before re-sending. Default 1 s (PX4 acks within
    /// milliseconds; the margin covers a busy serial link).
    pub ack_timeout: Duration,
    /// Re-sends after the first attempt. Default 3 (four attempts in all), as MAVSDK.
    pub retries: u8,
    /// After an IN_PROGRESS ack, how long to wait for the next ack. Default 5 s.
    pub in_progress_timeout: Duration,
    /// After a final ack, how long to wait for a later one that overrides it. Default 100 ms
    /// (PX4's second DO_SET_MODE ack follows 2–4 ms after the first on UDP; the margin covers a
    /// serial link and our scheduling).
    pub final_ack_window: Duration,
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            ack_timeout: Duration::from_secs(1),
            retries: 3,
            in_progress_timeout: Duration::from_secs(5),
            final_ack_window: Duration::from_millis(100),
        }
    }
}

/// A command for `COMMAND_LONG`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub command: MavCmd,
    /// param1..param7, in the command's units.
    pub params: [f32; 7],
}

impl Command {
    pub fn new(command: MavCmd, params: [f32; 7]) -> Self {
        Self { command, params }
    }

    /// `MAV_CMD_SET_MESSAGE_INTERVAL` for `message_id` at `rate_hz` (≤ 0 disables the stream).
    pub fn set_message_interval(message_id: u32, rate_hz: f64) -> Self {
        let interval_us = if rate_hz > 0.0 { (1e6 / rate_hz).round() as f32 } else { -1.0 };
        Self::new(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [message_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0])
    }
}

/// How a command ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandOutcome {
    /// `MAV_RESULT_ACCEPTED`.
    Accepted,
    /// Any other final result (TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, ...), with the
    /// ack's `result_param2` (ArduPilot and PX4 put a reason code there for some commands).
    Refused { result: MavResult, result_param2: i32 },
    /// No final ack: `attempts` COMMAND_LONGs were sent (after an IN_PROGRESS, no re-send).
    TimedOut { attempts: u8, in_progress: bool },
}

impl CommandOutcome {
    pub fn is_accepted(&self) -> bool {
        matches!(self, CommandOutcome::Accepted)
    }
}

/// Runs the protocol for `cmd` addressed to `target` (system, component).
pub(crate) async fn run(
    link: &LinkHandle,
    cmd: Command,
    target: (u8, u8),
    cfg: &CommandConfig,
) -> Result<CommandOutcome, LinkError> {
    let lock = link.command_lock(cmd.command as u32);
    let _guard = lock.lock().await;
    let our_system = link.system_id();
    // Subscribe before the first send, so that a fast ack cannot be missed.
    let mut acks = link.inner().acks_tx.subscribe();
    let mut attempts: u8 = 0;
    let mut in_progress = false;
    // The last final outcome so far, and until when a later final ack may override it.
    let mut settled: Option<(CommandOutcome, Instant)> = None;
    'attempts: for confirmation in 0..=cfg.retries {
        let [p1, p2, p3, p4, p5, p6, p7] = cmd.params;
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: p3,
            param4: p4,
            param5: p5,
            param6: p6,
            param7: p7,
            command: cmd.command,
            target_system: target.0,
            target_component: target.1,
            confirmation,
        });
        link.send(&msg).await?;
        attempts += 1;
        let mut deadline = Instant::now() + cfg.ack_timeout;
        loop {
            let wait_until = settled.map_or(deadline, |(_, until)| until);
            let ack = match timeout_at(wait_until, acks.recv()).await {
                Err(_elapsed) => match settled {
                    Some((outcome, _)) => return Ok(outcome),
                    None if in_progress => break 'attempts,
                    None => continue 'attempts,
                },
                Ok(Err(RecvError::Lagged(_))) => continue,
                Ok(Err(RecvError::Closed)) => return Err(LinkError::Closed),
                Ok(Ok(ack)) => ack,
            };
            let (header, ack) = (ack.0, ack.1);
            let from_target = header.system_id == target.0 as u32
                && (target.1 == 0 || header.component_id == target.1);
            let to_us = ack.target_system == 0 || ack.target_system == our_system;
            if ack.command != cmd.command || !from_target || !to_us {
                continue;
            }
            let outcome = match ack.result {
                MavResult::MAV_RESULT_ACCEPTED => CommandOutcome::Accepted,
                MavResult::MAV_RESULT_IN_PROGRESS => {
                    if settled.is_none() {
                        in_progress = true;
                        deadline = Instant::now() + cfg.in_progress_timeout;
                    }
                    continue;
                }
                result => CommandOutcome::Refused { result, result_param2: ack.result_param2 },
            };
            if cfg.final_ack_window.is_zero() {
                return Ok(outcome);
            }
            settled = Some((outcome, Instant::now() + cfg.final_ack_window));
        }
    }
    Ok(CommandOutcome::TimedOut { attempts, in_progress })
}
