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
//! Any other frame is refused and counted.
//!
//! # Time
//! A detector measures the target at its capture time and the message arrives tens of
//! milliseconds later (PX4's and the mock's detectors: after the camera's latency, ≥ 40 ms). The
//! drone moves meanwhile, and so does the boat, so every part of the conversion is taken at the
//! capture time, never at the arrival:
//! - `time_usec` is read as [`CaptureStamp`]: time since the autopilot's boot (as PX4 stamps
//!   it; only from the autopilot itself: another component's boot clock is not ours to map, and
//!   its message counts as captured at its arrival), UNIX time (a detector with a synchronised
//!   clock), or 0 (unknown: the arrival time);
//! - the drone's position (`LOCAL_NED`) and attitude come from [`PoseHistory`], the last second
//!   of `LOCAL_POSITION_NED` and `ATTITUDE`, interpolated at a boot-clock capture time (their
//!   `time_boot_ms` is on the same clock; a UNIX capture is put on that clock through the newest
//!   `ATTITUDE`'s stamp and arrival, [`CaptureStamp::boot_time_s`]); without one, the latest
//!   samples;
//! - the daemon turns a boot-clock stamp into its own clock with the same `ClockSync` as the
//!   telemetry (`clock`).
//!
//! Measured on the demo (boat at 1 m/s), before this: the observation stamped at its arrival and
//! differenced against the newest position sample (10–43 ms old, depending on how the 30 Hz
//! camera and position streams fell) was 2 cm behind the board on average, with a 3.5 cm
//! sawtooth from one tick to the next, which the PID's derivative turned into ±3 m/s setpoint
//! swings in the last decimetres.

use boatland_dialect::boatland::{MavBool, MavFrame, LANDING_TARGET_DATA};
use nalgebra::Vector3;

use crate::estimate::history::{History, Interpolate};
use crate::geometry::{rot_level_body, rot_z};
use crate::types::{Attitude, Timed};

use super::state::VehicleState;

/// A `LANDING_TARGET` in the level frame at its capture time, as the link hands it on
/// ([`crate::link::LinkHandle::landing_targets`]); the daemon puts `stamp` on its own clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandingTarget {
    /// The target relative to the drone at the capture, level frame (x forward, y right, z
    /// down), m.
    pub position_level_m: Vector3<f64>,
    /// The board's x axis relative to the drone's heading at the capture, level frame, rad, from
    /// `q` (with `position_valid`; `None` when `q` is not a unit quaternion, e.g. all zero).
    pub board_yaw_level_rad: Option<f64>,
    pub stamp: CaptureStamp,
    /// When the message arrived.
    pub received: tokio::time::Instant,
}

/// When a `LANDING_TARGET` was captured, as its `time_usec` says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CaptureStamp {
    /// Seconds since the autopilot's boot (`time_usec` below [`CaptureStamp::UNIX_MIN_US`]).
    Boot(f64),
    /// UNIX time, read as this age at the arrival, s (0..=[`CaptureStamp::MAX_UNIX_AGE_S`]).
    Age(f64),
    /// `time_usec` 0, or a UNIX time from the future or too old to trust: the arrival time.
    Arrival,
}

impl CaptureStamp {
    /// `time_usec` at or above this is UNIX time (2001-09-09): no autopilot is up 31 years.
    pub const UNIX_MIN_US: u64 = 1_000_000_000_000_000;
    /// A UNIX stamp older than this (s) is a clock that is not synchronised: not trusted.
    pub const MAX_UNIX_AGE_S: f64 = 5.0;

    /// Reads `time_usec`, `now_unix_s` being the arrival on the system clock.
    pub fn read(time_usec: u64, now_unix_s: f64) -> Self {
        if time_usec == 0 {
            CaptureStamp::Arrival
        } else if time_usec < Self::UNIX_MIN_US {
            CaptureStamp::Boot(time_usec as f64 / 1e6)
        } else {
            let age = now_unix_s - time_usec as f64 / 1e6;
            if (0.0..=Self::MAX_UNIX_AGE_S).contains(&age) {
                CaptureStamp::Age(age)
            } else {
                CaptureStamp::Arrival
            }
        }
    }

    /// The capture on the autopilot's boot clock, for the pose at that time: a boot stamp as
    /// it is; a UNIX age (`received` being the message's arrival) back from the newest
    /// `ATTITUDE`'s `time_boot_ms` plus how long before the arrival that sample came (its own
    /// transport delay, a few ms, and the clock's rate over that span are left out); `None` for
    /// an arrival stamp or without a stamped attitude (then the latest samples are used).
    ///
    /// Until 2026-12-22 a UNIX stamp (the bridge's, on PX4 SIH) was converted with the latest
    /// attitude instead of the one at the capture, 45–90 ms earlier: a drone tilting at 40°/s
    /// levelled the body vector 2–4° wrong, 0.15–0.3 m at 4 m of height, and the loop fed on it
    /// (the bridge's `LANDING_TARGET` flights oscillated in Align and went back from Land to
    /// Align in 7 of 12, the rendered-frame flights in none).
    pub fn boot_time_s(&self, state: &VehicleState, received: tokio::time::Instant) -> Option<f64> {
        match *self {
            CaptureStamp::Boot(t) => Some(t),
            CaptureStamp::Age(age) => {
                let a = state.attitude.as_ref()?;
                let t = a.time_boot_ms? as f64 / 1000.0 + received.saturating_duration_since(a.received).as_secs_f64() - age;
                t.is_finite().then_some(t)
            }
            CaptureStamp::Arrival => None,
        }
    }
}

/// The drone's position and attitude over the last [`PoseHistory::SPAN_S`], on the autopilot's
/// clock (`time_boot_ms`), for converting a target at its capture time: two
/// [`estimate::History`](crate::estimate::history::History) buffers (yaw interpolated the short
/// way), emptied when the autopilot's clock goes back (a reboot).
#[derive(Debug, Clone)]
pub struct PoseHistory {
    position: History<Vector3<f64>>,
    attitude: History<Attitude>,
}

impl Default for PoseHistory {
    fn default() -> Self {
        Self { position: History::new(Self::CAPACITY), attitude: History::new(Self::CAPACITY) }
    }
}

impl PoseHistory {
    /// How far back samples are used, s (a capture is ≤ 0.2 s old at its arrival).
    pub const SPAN_S: f64 = 1.0;
    /// A capture time this far outside the samples is not interpolated, s.
    pub const EDGE_S: f64 = 0.005;
    /// Samples kept per history: [`Self::SPAN_S`] at up to 256 Hz.
    const CAPACITY: usize = 256;

    fn push<T: Interpolate>(h: &mut History<T>, time_boot_ms: u32, v: T) {
        let t = time_boot_ms as f64 / 1000.0;
        if h.latest().is_some_and(|last| t + 1.0 < last.time_s) {
            h.clear(); // the autopilot rebooted
        }
        // Reordered or repeated samples are refused: the history stays in order.
        h.push(Timed { time_s: t, value: v });
    }

    fn lookup<T: Interpolate>(h: &History<T>, t: f64) -> Option<T> {
        let newest = h.latest()?.time_s;
        if t < newest - Self::SPAN_S - Self::EDGE_S {
            return None;
        }
        h.covering(t, Self::EDGE_S)
    }

    pub fn push_position(&mut self, time_boot_ms: u32, p: Vector3<f64>) {
        Self::push(&mut self.position, time_boot_ms, p);
    }

    pub fn push_attitude(&mut self, time_boot_ms: u32, a: Attitude) {
        Self::push(&mut self.attitude, time_boot_ms, a);
    }

    /// The position at `t_boot_s`, linearly interpolated.
    pub fn position_at(&self, t_boot_s: f64) -> Option<Vector3<f64>> {
        Self::lookup(&self.position, t_boot_s)
    }

    /// Roll, pitch and yaw at `t_boot_s`, interpolated (yaw across ±π the short way).
    pub fn attitude_at(&self, t_boot_s: f64) -> Option<Attitude> {
        Self::lookup(&self.attitude, t_boot_s)
    }
}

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
    to_level_at(lt, state, &PoseHistory::default(), CaptureStamp::Arrival)
}

/// [`to_level`] with the drone's pose at the capture time: from `history` when `stamp` is on
/// the autopilot's boot clock and the history covers it, else the latest in `state`.
///
/// # Errors
/// As [`to_level`].
pub fn to_level_at(lt: &LANDING_TARGET_DATA, state: &VehicleState, history: &PoseHistory, stamp: CaptureStamp) -> Result<Vector3<f64>, LandingTargetError> {
    convert(lt, state, history, stamp).map(|(p, _)| p)
}

/// The board's x axis heading in the level frame from `q`, given the attitude at the capture:
/// `q` rotates board vectors into `LOCAL_NED` (then relative to `yaw`) or into `BODY_FRD` (then
/// levelled with roll and pitch).
fn board_yaw_level(lt: &LANDING_TARGET_DATA, att: &Attitude) -> Option<f64> {
    let [w, x, y, z] = lt.q.map(|v| v as f64);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 0.1 || lt.position_valid != MavBool::MAV_BOOL_TRUE {
        return None;
    }
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let axis = q * Vector3::x();
    let level = match lt.frame {
        MavFrame::MAV_FRAME_LOCAL_NED => rot_z(-att.yaw_rad) * axis,
        MavFrame::MAV_FRAME_BODY_FRD => rot_level_body(att.roll_rad, att.pitch_rad) * axis,
        _ => return None,
    };
    (level.x.hypot(level.y) > 1e-3).then(|| level.y.atan2(level.x))
}

/// [`to_level_at`] and the board's yaw relative to the heading (level frame) at the capture.
///
/// # Errors
/// As [`to_level`].
pub fn convert(lt: &LANDING_TARGET_DATA, state: &VehicleState, history: &PoseHistory, stamp: CaptureStamp) -> Result<(Vector3<f64>, Option<f64>), LandingTargetError> {
    convert_at(lt, state, history, match stamp {
        CaptureStamp::Boot(t) => Some(t),
        _ => None,
    })
}

/// [`convert`] with the capture given on the autopilot's boot clock ([`CaptureStamp::boot_time_s`]):
/// the pose from `history` when it covers `at`, else the latest in `state`.
///
/// # Errors
/// As [`to_level`].
pub fn convert_at(lt: &LANDING_TARGET_DATA, state: &VehicleState, history: &PoseHistory, at: Option<f64>) -> Result<(Vector3<f64>, Option<f64>), LandingTargetError> {
    let att = at.and_then(|t| history.attitude_at(t)).or(state.attitude.map(|a| a.value));
    let position_valid = lt.position_valid == MavBool::MAV_BOOL_TRUE;
    let p = Vector3::new(lt.x as f64, lt.y as f64, lt.z as f64);
    let out = match lt.frame {
        MavFrame::MAV_FRAME_LOCAL_NED if position_valid => {
            let drone = match at.and_then(|t| history.position_at(t)) {
                Some(d) => d,
                None => state.position_ned_m.ok_or(LandingTargetError::NoPosition)?.value,
            };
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
        Ok((out, att.as_ref().and_then(|a| board_yaw_level(lt, a))))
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
            range: Some(Stamped { value: Range { distance_m: 3.0, min_m: 0.05, max_m: 40.0, below_min: false }, received: now, time_boot_ms: None }),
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
    fn board_yaw_from_the_quaternion() {
        // The board turned 30° east of north in LOCAL_NED; the drone heads 10°: 20° to its right.
        let (b, h) = (30f64.to_radians(), 10f64.to_radians());
        let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, b);
        let mut lt = LANDING_TARGET_DATA {
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            x: 12.0,
            z: 0.0,
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            position_valid: MavBool::MAV_BOOL_TRUE,
            ..Default::default()
        };
        let (_, yaw) = convert(&lt, &state(0.0, 0.0, h), &PoseHistory::default(), CaptureStamp::Arrival).unwrap();
        assert!((yaw.unwrap() - (b - h)).abs() < 1e-6, "{yaw:?}");
        // No orientation given (all zero): none.
        lt.q = [0.0; 4];
        assert_eq!(convert(&lt, &state(0.0, 0.0, h), &PoseHistory::default(), CaptureStamp::Arrival).unwrap().1, None);
    }

    #[test]
    fn stamps_are_read_as_boot_unix_or_unknown() {
        assert_eq!(CaptureStamp::read(0, 1.7e9), CaptureStamp::Arrival);
        assert_eq!(CaptureStamp::read(12_345_000, 1.7e9), CaptureStamp::Boot(12.345));
        let now = 1_700_000_000.0;
        let CaptureStamp::Age(a) = CaptureStamp::read(1_699_999_999_950_000, now) else { panic!() };
        assert!((a - 0.05).abs() < 1e-6, "{a}");
        assert_eq!(CaptureStamp::read(1_700_000_001_000_000, now), CaptureStamp::Arrival, "from the future");
        assert_eq!(CaptureStamp::read(1_699_999_990_000_000, now), CaptureStamp::Arrival, "10 s old");
    }

    #[test]
    fn local_ned_uses_the_pose_at_the_capture_time() {
        // The drone flies north at 1 m/s; the board is fixed at (12, 6, 0). Samples every 33 ms.
        let mut h = PoseHistory::default();
        for k in 0..30u32 {
            let t_ms = 1000 + k * 33;
            let t = t_ms as f64 / 1000.0;
            h.push_position(t_ms, Vector3::new(10.0 + (t - 1.0), 5.0, -3.0));
            h.push_attitude(t_ms, Attitude { yaw_rad: 0.1 * (t - 1.0), ..Default::default() });
        }
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_LOCAL_NED, x: 12.0, y: 6.0, z: 0.0, position_valid: MavBool::MAV_BOOL_TRUE, ..Default::default() };
        // Captured at 1.5 s, between two samples: the drone was at (10.5, 5, -3), yaw 0.05.
        let v = to_level_at(&lt, &state(0.0, 0.0, 9.0), &h, CaptureStamp::Boot(1.5)).unwrap();
        close(v, (rot_z(-0.05) * Vector3::new(1.5, 1.0, 3.0)).into());
        // Outside the history (or no boot stamp): the latest state, as before.
        let v = to_level_at(&lt, &state(0.0, 0.0, 0.0), &h, CaptureStamp::Boot(5.0)).unwrap();
        close(v, [2.0, 1.0, 3.0]);
        let v = to_level_at(&lt, &state(0.0, 0.0, 0.0), &h, CaptureStamp::Arrival).unwrap();
        close(v, [2.0, 1.0, 3.0]);
    }

    #[test]
    fn a_unix_stamp_levels_with_the_attitude_at_the_capture() {
        // The drone rolls at 0.5 rad/s (ATTITUDE every 20 ms on the boot clock); the target was
        // captured 60 ms before its arrival, straight below the body 3 m down. The newest
        // attitude (roll 0.5 at 2.0 s boot) arrived 10 ms before the target.
        let mut h = PoseHistory::default();
        for k in 0..=50u32 {
            let t_ms = 1000 + k * 20;
            h.push_attitude(t_ms, Attitude { roll_rad: 0.5 * (t_ms as f64 / 1000.0 - 1.0), ..Default::default() });
        }
        let arrival = Instant::now();
        let mut st = state(0.5, 0.0, 0.0);
        st.attitude = Some(Stamped { value: Attitude { roll_rad: 0.5, ..Default::default() }, received: arrival - std::time::Duration::from_millis(10), time_boot_ms: Some(2000) });
        let stamp = CaptureStamp::Age(0.06);
        let at = stamp.boot_time_s(&st, arrival).unwrap();
        assert!((at - 1.95).abs() < 1e-6, "{at}");
        let lt = LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_BODY_FRD, z: 3.0, position_valid: MavBool::MAV_BOOL_TRUE, ..Default::default() };
        // Rolled right by 0.475 rad at the capture: the belly's target lies to the left.
        let (v, _) = convert_at(&lt, &st, &h, Some(at)).unwrap();
        close(v, [0.0, -3.0 * 0.475f64.sin(), 3.0 * 0.475f64.cos()]);
        // Without a stamped attitude there is no boot time: the latest attitude, as before.
        st.attitude.as_mut().unwrap().time_boot_ms = None;
        assert_eq!(stamp.boot_time_s(&st, arrival), None);
        assert_eq!(CaptureStamp::Arrival.boot_time_s(&st, arrival), None);
        assert_eq!(CaptureStamp::Boot(1.2).boot_time_s(&st, arrival), Some(1.2));
    }

    #[test]
    fn history_interpolates_yaw_the_short_way_and_forgets_after_a_reboot() {
        let mut h = PoseHistory::default();
        h.push_attitude(1000, Attitude { yaw_rad: 3.1, ..Default::default() });
        h.push_attitude(1100, Attitude { yaw_rad: -3.1, ..Default::default() });
        let y = h.attitude_at(1.05).unwrap().yaw_rad;
        assert!((y.sin() - std::f64::consts::PI.sin()).abs() < 1e-9 && y.cos() < -0.99, "{y}");
        assert!(h.attitude_at(0.9).is_none() && h.attitude_at(1.2).is_none());
        h.push_attitude(50, Attitude::default()); // time went back 1 s: a reboot
        assert!(h.attitude_at(1.05).is_none());
        assert!(h.attitude_at(0.05).is_some());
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
