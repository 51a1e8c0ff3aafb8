//! What the daemon needs from the link beyond the autopilot's state, kept here so that the rest
//! of the crate never sees a MAVLink type:
//! - commands addressed to *us* (a ground station's `MAV_CMD_BOATLAND_LANDING` to component 191)
//!   and their `COMMAND_ACK`s;
//! - PX4's take-off command, and the autopilot's altitude AMSL (`GLOBAL_POSITION_INT`) that
//!   real PX4 wants in its param7;
//! - the landed state as a plain value, and command outcomes as readable text.
//!
//! Pure apart from [`ack`], which sends one frame.

use boatland_dialect::boatland::{MavCmd, MavLandedState, MavResult, COMMAND_ACK_DATA};
use boatland_dialect::MavMessage;

use super::command::{Command, CommandOutcome};
use super::connection::{LinkError, LinkHandle};
use super::frame::Frame;
use super::state::VehicleState;

/// `MAV_CMD_BOATLAND_LANDING`'s id in the project dialect.
pub const BOATLAND_LANDING_COMMAND: u32 = 42100;

/// What a ground station asked of us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CompanionRequest {
    /// `MAV_CMD_BOATLAND_LANDING` param1 = 1.
    StartLanding,
    /// `MAV_CMD_BOATLAND_LANDING` param1 = 0.
    AbortLanding,
    /// `MAV_CMD_BOATLAND_LANDING` with another param1 (answered DENIED).
    BadAction,
    /// Another command addressed to our component (answered UNSUPPORTED).
    Unsupported,
}

/// A `COMMAND_LONG` addressed to us, with what is needed to answer it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IncomingCommand {
    pub request: CompanionRequest,
    /// The command's id (echoed in the ack).
    pub command_id: u32,
    command: MavCmd,
    /// The sender, to address the ack.
    pub from_system: u8,
    pub from_component: u8,
    /// The sender's `confirmation` counter (> 0: a re-send).
    pub confirmation: u8,
}

/// The answer to an [`IncomingCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckResult {
    Accepted,
    /// Started, a final ack follows.
    InProgress,
    /// Not possible now (not armed, link to the autopilot lost, ...).
    TemporarilyRejected,
    Denied,
    Unsupported,
    Failed,
}

/// The command in `frame`, if it is a `COMMAND_LONG` for us: `target_system` ours (or 0) and
/// `target_component` ours. A broadcast to component 0 is ours only for
/// `MAV_CMD_BOATLAND_LANDING` (other broadcasts are the autopilot's to answer).
pub fn incoming_command(frame: &Frame, our_system: u8, our_component: u8) -> Option<IncomingCommand> {
    let MavMessage::COMMAND_LONG(c) = &frame.message else { return None };
    let id = c.command as u32;
    let to_system = c.target_system == our_system || c.target_system == 0;
    let to_us = c.target_component == our_component || (c.target_component == 0 && id == BOATLAND_LANDING_COMMAND);
    if !(to_system && to_us) {
        return None;
    }
    let request = if id == BOATLAND_LANDING_COMMAND {
        if c.param1 == 1.0 {
            CompanionRequest::StartLanding
        } else if c.param1 == 0.0 {
            CompanionRequest::AbortLanding
        } else {
            CompanionRequest::BadAction
        }
    } else {
        CompanionRequest::Unsupported
    };
    Some(IncomingCommand {
        request,
        command_id: id,
        command: c.command,
        from_system: frame.header.system_id as u8,
        from_component: frame.header.component_id,
        confirmation: c.confirmation,
    })
}

/// Sends the `COMMAND_ACK` answering `cmd`.
///
/// # Errors
/// [`LinkError::Io`] on a write failure.
pub async fn ack(link: &LinkHandle, cmd: &IncomingCommand, result: AckResult) -> Result<(), LinkError> {
    let result = match result {
        AckResult::Accepted => MavResult::MAV_RESULT_ACCEPTED,
        AckResult::InProgress => MavResult::MAV_RESULT_IN_PROGRESS,
        AckResult::TemporarilyRejected => MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        AckResult::Denied => MavResult::MAV_RESULT_DENIED,
        AckResult::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
        AckResult::Failed => MavResult::MAV_RESULT_FAILED,
    };
    link.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: cmd.command,
        result,
        target_system: cmd.from_system,
        target_component: cmd.from_component,
        ..Default::default()
    }))
    .await
}

/// `MAV_CMD_NAV_TAKEOFF` to altitude `param7_m` (PX4: metres AMSL; the mock autopilot reads it
/// as metres above the take-off point), yaw and position unchanged (NaN).
pub fn takeoff(param7_m: f64) -> Command {
    Command::new(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, param7_m as f32])
}

/// The autopilot's altitude AMSL from a `GLOBAL_POSITION_INT` sent by `autopilot` (system,
/// component), metres.
pub fn amsl_altitude_m(frame: &Frame, autopilot: (u8, u8)) -> Option<f64> {
    if frame.header.system_id != autopilot.0 as u32 || frame.header.component_id != autopilot.1 {
        return None;
    }
    match &frame.message {
        MavMessage::GLOBAL_POSITION_INT(g) => Some(g.alt as f64 / 1000.0),
        _ => None,
    }
}

/// EXTENDED_SYS_STATE's landed state: `Some(true)` on the ground.
pub fn landed(state: &VehicleState) -> Option<bool> {
    state.landed_state.map(|l| l.value == MavLandedState::MAV_LANDED_STATE_ON_GROUND)
}

/// EXTENDED_SYS_STATE's landed state as a word (`on_ground`, `in_air`, `takeoff`, `landing`,
/// `undefined`).
pub fn landed_state_name(state: &VehicleState) -> Option<&'static str> {
    state.landed_state.map(|l| match l.value {
        MavLandedState::MAV_LANDED_STATE_ON_GROUND => "on_ground",
        MavLandedState::MAV_LANDED_STATE_IN_AIR => "in_air",
        MavLandedState::MAV_LANDED_STATE_TAKEOFF => "takeoff",
        MavLandedState::MAV_LANDED_STATE_LANDING => "landing",
        _ => "undefined",
    })
}

/// `MAV_RESULT_TEMPORARILY_REJECTED` → `TEMPORARILY_REJECTED`.
fn result_name(result: MavResult) -> String {
    let s = format!("{result:?}");
    s.strip_prefix("MAV_RESULT_").unwrap_or(&s).to_string()
}

/// A command outcome in words, for logs and the control socket: `accepted`,
/// `refused (TEMPORARILY_REJECTED)`, `no answer after 4 attempts`.
pub fn describe(outcome: &CommandOutcome) -> String {
    match outcome {
        CommandOutcome::Accepted => "accepted".into(),
        CommandOutcome::Refused { result, result_param2: 0 } => format!("refused ({})", result_name(*result)),
        CommandOutcome::Refused { result, result_param2 } => {
            format!("refused ({}, reason code {result_param2})", result_name(*result))
        }
        CommandOutcome::TimedOut { attempts, in_progress: false } => format!("no answer after {attempts} attempts"),
        CommandOutcome::TimedOut { attempts, in_progress: true } => {
            format!("in progress, then no final answer ({attempts} attempts)")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland_dialect::boatland::COMMAND_LONG_DATA;
    use boatland_dialect::MavHeader;

    fn frame(command: MavCmd, param1: f32, target_component: u8) -> Frame {
        Frame {
            header: MavHeader { system_id: 255, component_id: 190, sequence: 0 },
            message: MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command,
                param1,
                target_system: 1,
                target_component,
                ..Default::default()
            }),
            signed: false,
            raw: Vec::new(),
        }
    }

    #[test]
    fn landing_command_addressed_to_us() {
        let c = incoming_command(&frame(MavCmd::MAV_CMD_BOATLAND_LANDING, 1.0, 191), 1, 191).unwrap();
        assert_eq!((c.request, c.from_system, c.from_component), (CompanionRequest::StartLanding, 255, 190));
        let c = incoming_command(&frame(MavCmd::MAV_CMD_BOATLAND_LANDING, 0.0, 0), 1, 191).unwrap();
        assert_eq!(c.request, CompanionRequest::AbortLanding);
        assert_eq!(incoming_command(&frame(MavCmd::MAV_CMD_BOATLAND_LANDING, 2.0, 191), 1, 191).unwrap().request, CompanionRequest::BadAction);
        // For the autopilot, or a broadcast of another command: not ours.
        assert_eq!(incoming_command(&frame(MavCmd::MAV_CMD_BOATLAND_LANDING, 1.0, 1), 1, 191), None);
        assert_eq!(incoming_command(&frame(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0), 1, 191), None);
        let c = incoming_command(&frame(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 191), 1, 191).unwrap();
        assert_eq!(c.request, CompanionRequest::Unsupported);
        assert_eq!(c.command_id, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u32);
    }

    #[test]
    fn outcomes_in_words() {
        let r = CommandOutcome::Refused { result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED, result_param2: 0 };
        assert_eq!(describe(&r), "refused (TEMPORARILY_REJECTED)");
        assert_eq!(describe(&CommandOutcome::TimedOut { attempts: 4, in_progress: false }), "no answer after 4 attempts");
    }
}
