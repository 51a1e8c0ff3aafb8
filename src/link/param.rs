//! The MAVLink parameter protocol, the part a companion needs (mavlink.io "Parameter
//! Protocol"): set one parameter and read it back. `PARAM_SET` is answered by a `PARAM_VALUE`
//! with the value the autopilot now holds (which may differ from the one asked for, when it
//! refused or clamped it); without an answer in `ack_timeout` it is sent again, up to
//! `retries` times.
//!
//! Integers travel **byte-wise** in the message's float field, as PX4 encodes them (its
//! `AUTOPILOT_VERSION` announces `MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`): the four bytes
//! of the `i32` are the float's bytes, not `value as f32`. ArduPilot casts instead
//! (`PARAM_ENCODE_C_CAST`); its flavour will choose that when it comes (issue 13).

use boatland_dialect::boatland::{MavParamType, PARAM_SET_DATA};
use boatland_dialect::MavMessage;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{timeout_at, Instant};

use super::command::CommandConfig;
use super::connection::{LinkError, LinkHandle};

/// A parameter's value, with its MAVLink type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// `MAV_PARAM_TYPE_INT32`.
    I32(i32),
    /// `MAV_PARAM_TYPE_REAL32`.
    F32(f32),
}

impl ParamValue {
    /// The float field of `PARAM_SET` / `PARAM_VALUE` (integers byte-wise) and the type.
    pub fn encode(self) -> (f32, MavParamType) {
        match self {
            ParamValue::I32(v) => (f32::from_ne_bytes(v.to_ne_bytes()), MavParamType::MAV_PARAM_TYPE_INT32),
            ParamValue::F32(v) => (v, MavParamType::MAV_PARAM_TYPE_REAL32),
        }
    }

    /// The value of a `PARAM_VALUE`'s float field of type `ty` (`None` for the types a
    /// companion never sets: 8/16/64-bit integers and doubles).
    pub fn decode(value: f32, ty: MavParamType) -> Option<Self> {
        match ty {
            MavParamType::MAV_PARAM_TYPE_INT32 => Some(ParamValue::I32(i32::from_ne_bytes(value.to_ne_bytes()))),
            MavParamType::MAV_PARAM_TYPE_REAL32 => Some(ParamValue::F32(value)),
            _ => None,
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::I32(v) => write!(f, "{v}"),
            ParamValue::F32(v) => write!(f, "{v}"),
        }
    }
}

/// How a `PARAM_SET` ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamOutcome {
    /// The autopilot answered with the value asked for.
    Set,
    /// It answered with another value (it refused or clamped it); that value.
    Kept(ParamValue),
    /// No `PARAM_VALUE` for it after `attempts` sends (an autopilot without the parameter
    /// answers nothing).
    TimedOut { attempts: u8 },
}

/// Sets `name` to `value` on `target` (system, component) and reads the answer.
///
/// # Errors
/// [`LinkError`] when the link fails; a refusal or a timeout is an `Ok` outcome.
pub async fn set(link: &LinkHandle, name: &str, value: ParamValue, target: (u8, u8), cfg: &CommandConfig) -> Result<ParamOutcome, LinkError> {
    // Subscribe before the first send, so that a fast answer cannot be missed.
    let mut frames = link.frames();
    let (param_value, param_type) = value.encode();
    let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value,
        target_system: target.0,
        target_component: target.1,
        param_id: name.into(),
        param_type,
    });
    let mut attempts = 0;
    for _ in 0..=cfg.retries {
        link.send(&msg).await?;
        attempts += 1;
        let deadline = Instant::now() + cfg.ack_timeout;
        loop {
            let frame = match timeout_at(deadline, frames.recv()).await {
                Err(_elapsed) => break,
                Ok(Err(RecvError::Lagged(_))) => continue,
                Ok(Err(RecvError::Closed)) => return Err(LinkError::Closed),
                Ok(Ok(f)) => f,
            };
            let MavMessage::PARAM_VALUE(v) = &frame.message else { continue };
            let from_target = frame.header.system_id == target.0 as u32 && frame.header.component_id == target.1;
            if !from_target || v.param_id.to_str().map(|s| s != name).unwrap_or(true) {
                continue;
            }
            return Ok(match ParamValue::decode(v.param_value, v.param_type) {
                Some(got) if got == value => ParamOutcome::Set,
                Some(got) => ParamOutcome::Kept(got),
                // Another type than ours: the autopilot's parameter is not what we think it is.
                None => ParamOutcome::Kept(ParamValue::F32(v.param_value)),
            });
        }
    }
    Ok(ParamOutcome::TimedOut { attempts })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers_travel_bytewise() {
        let (f, ty) = ParamValue::I32(5).encode();
        assert_eq!(ty, MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(f.to_ne_bytes(), 5i32.to_ne_bytes(), "the int's bytes, not 5.0");
        assert_ne!(f, 5.0);
        assert_eq!(ParamValue::decode(f, ty), Some(ParamValue::I32(5)));
        assert_eq!(ParamValue::decode(0.5, MavParamType::MAV_PARAM_TYPE_REAL32), Some(ParamValue::F32(0.5)));
        assert_eq!(ParamValue::decode(0.5, MavParamType::MAV_PARAM_TYPE_UINT8), None);
    }
}
