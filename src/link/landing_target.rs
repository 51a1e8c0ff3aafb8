//! `LANDING_TARGET` from an external detector (IR-Lock style, or another companion process) →
//! [`crate::types::TargetObservation::Level`]: the target's position in the level frame (x
//! forward along the heading, y right, z down), metres, relative to the drone.
//!
//! Frame handling, following what the two autopilots do with the same message:
//! - **`MAV_FRAME_LOCAL_NED` with `position_valid`** (PX4's reading, landing_target_estimator):
//!   `x, y, z` are the target's *absolute* position in the autopilot's local NED frame. We
//!   subtract the drone's latest `LOCAL_POSITION_NED` and rotate by −yaw into the level frame.
//! - **`MAV_FRAME_BODY_FRD` with `position_valid`**: `x, y, z` are the target relative to the
//!   drone in the body frame; rotated by roll and pitch into the level frame.
//! - **`MAV_FRAME_BODY_FRD` (or `BODY_NED`), angles only** (ArduPilot's AC_PrecLand_Companion
//!   reading): the line of sight in the body frame is `(-tan(angle_y), tan(angle_x), 1)`; with
//!   `distance > 0` it is scaled to that length, otherwise to the range sensor's height (the
//!   level-frame z of the target equals the range reading times the cosine of the tilt).
//!
//! Any other frame is refused and counted. The capture time is the arrival time: the message's
//! `time_usec` is on the sender's clock, which we do not share.

use boatland_dialect::boatland::{MavBool, MavFrame, LANDING_TARGET_DATA};
use nalgebra::Vector3;

use crate::geometry::{rot_level_body, rot_z};

use super::state::VehicleState;

/// Why a `LANDING_TARGET` was not turned into an observation.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LandingTargetError {
    #[error("LANDING_TARGET frame {0:?} is not supported (LOCAL_NED with position, BODY_FRD)")]
    UnsupportedFrame(MavFrame),
    #[error("LANDING_TARGET in LOCAL_NED needs the drone's LOCAL_POSITION_NED, none yet")]
    NoPosition,
    #[error("LANDING_TARGET needs the drone's attitude, no ATTITUDE yet")]
    NoAttitude,
    #[error("LANDING_TARGET gives angles without distance, and there is no range reading")]
    NoRange,
    #[error("LANDING_TARGET values are not finite or the target is not below the drone")]
    Invalid,
}

/// The target's level-frame position, metres.
///
/// # Errors
/// A [`LandingTargetError`] when the frame is unsupported or the state needed to convert is
/// missing.
pub fn to_level(lt: &LANDING_TARGET_DATA, state: &VehicleState) -> Result<Vector3<f64>, LandingTargetError> {
    let att = state.attitude.map(|a| a.value);
    let position_valid = lt.position_valid == MavBool::MAV_BOOL_TRUE;
    let p = Vector3::new(lt.x as f64, lt.y as f64, lt.z as f64);
    let out = match lt.frame {
        MavFrame::MAV_FRAME_LOCAL_NED if position_valid => {
            let drone = state.position_ned_m.ok_or(LandingTargetError::NoPosition)?.value;
            let yaw = att.ok_or(LandingTargetError::NoAttitude)?.yaw_rad;
            rot_z(-yaw) * (p - drone)
        }
        MavFrame::MAV_FRAME_BODY_FRD if position_valid => {
            let a = att.ok_or(LandingTargetError::NoAttitude)?;
            rot_level_body(a.roll_rad, a.pitch_rad) * p
        }
        // BODY_NED (deprecated in common.xml) still comes from older detectors: same reading.
        #[allow(deprecated)]
        MavFrame::MAV_FRAME_BODY_FRD | MavFrame::MAV_FRAME_BODY_NED => {
            let a = att.ok_or(LandingTargetError::NoAttitude)?;
            let los_body = Vector3::new(-(lt.angle_y as f64).tan(), (lt.angle_x as f64).tan(), 1.0);
            let los_level = rot_level_body(a.roll_rad, a.pitch_rad) * los_body;
            if lt.distance > 0.0 {
                los_level.normalize() * lt.distance as f64
            } else {
                let range = state.range.ok_or(LandingTargetError::NoRange)?.value.distance_m;
                let height = range * a.roll_rad.cos() * a.pitch_rad.cos();
                if los_level.z <= 1e-6 {
                    return Err(LandingTargetError::Invalid);
                }
                los_level * (height / los_level.z)
            }
        }
        other => return Err(LandingTargetError::UnsupportedFrame(other)),
    };
    if out.iter().all(|v| v.is_finite()) {
        Ok(out)
    } else {
        Err(LandingTargetError::Invalid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::state::{Range, Stamped};
    use crate::types::Attitude;
    use tokio::time::Instant;

    fn state(roll: f64, pitch: f64, yaw: f64) -> VehicleState {
        let now = Instant::now();
        VehicleState {
            attitude: Some(Stamped { value: Attitude { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, ..Default::default() }, received: now, time_boot_ms: None }),
            position_ned_m: Some(Stamped { value: Vector3::new(10.0, 5.0, -3.0), received: now, time_boot_ms: None }),
            range: Some(Stamped { value: Range { distance_m: 3.0, min_m: 0.05, max_m: 40.0 }, received: now, time_boot_ms: None }),
            ..Default::default()
        }
    }

    fn close(a: Vector3<f64>, b: [f64; 3]) {
        assert!((a - Vector3::from(b)).norm() < 1e-5, "{a:?} vs {b:?}");
    }

    #[test]
    fn local_ned_absolute_position() {
        // Target 2 m north and 1 m east of the drone, 3 m below; drone heading east.
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_LOCAL_NED, x: 12.0, y: 6.0, z: 0.0, position_valid: MavBool::MAV_BOOL_TRUE, ..Default::default() };
        // Heading east: north is to the left (−y), east is forward (+x).
        close(to_level(&lt, &state(0.0, 0.0, std::f64::consts::FRAC_PI_2)).unwrap(), [1.0, -2.0, 3.0]);
    }

    #[test]
    fn body_frd_position_is_levelled() {
        // Pitched up 10°: the body z axis (the belly) faces forward, so a target straight down it
        // is ahead of the nadir.
        let p = 10f64.to_radians();
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_BODY_FRD, z: 3.0, position_valid: MavBool::MAV_BOOL_TRUE, ..Default::default() };
        let v = to_level(&lt, &state(0.0, p, 0.3)).unwrap();
        close(v, [3.0 * p.sin(), 0.0, 3.0 * p.cos()]);
    }

    #[test]
    fn body_frd_angles_with_range_height() {
        // Level drone, target seen 0.1 rad to the right in the image (angle_x), range 3 m.
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_BODY_FRD, angle_x: 0.1, ..Default::default() };
        close(to_level(&lt, &state(0.0, 0.0, 0.0)).unwrap(), [0.0, 3.0 * 0.1f64.tan(), 3.0]);
        // With a distance, the line of sight is scaled to it.
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_BODY_FRD, angle_y: -0.2, distance: 5.0, ..Default::default() };
        let v = to_level(&lt, &state(0.0, 0.0, 0.0)).unwrap();
        assert!((v.norm() - 5.0).abs() < 1e-5 && v.x > 0.0, "{v:?}");
    }

    #[test]
    fn refusals() {
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_GLOBAL, ..Default::default() };
        assert_eq!(to_level(&lt, &state(0.0, 0.0, 0.0)), Err(LandingTargetError::UnsupportedFrame(MavFrame::MAV_FRAME_GLOBAL)));
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_BODY_FRD, ..Default::default() };
        assert_eq!(to_level(&lt, &VehicleState::default()), Err(LandingTargetError::NoAttitude));
        let mut s = state(0.0, 0.0, 0.0);
        s.range = None;
        assert_eq!(to_level(&lt, &s), Err(LandingTargetError::NoRange));
    }
}
