//! Message streams and their intervals, as PX4's `mavlink` module runs them on an onboard link:
//! each message at its default rate until `MAV_CMD_SET_MESSAGE_INTERVAL` changes it.
//!
//! Pure: [`Streams::due`] takes the time. A stream's sends sit on a fixed grid (`next += period`),
//! so the mean rate is exact whatever the scheduling jitter of the caller; after a stall longer
//! than a period the grid restarts from now instead of bursting.

use boatland::link::dialect::MavResult;

/// Message ids of the streams.
pub mod id {
    pub const HEARTBEAT: u32 = 0;
    pub const SYS_STATUS: u32 = 1;
    pub const SYSTEM_TIME: u32 = 2;
    /// Not in our dialect (pymavlink 2.4.50's common.xml); PX4 streams it.
    pub const UNKNOWN_8: u32 = 8;
    pub const GPS_RAW_INT: u32 = 24;
    pub const VFR_HUD: u32 = 74;
    pub const TIMESYNC: u32 = 111;
    pub const HIL_STATE_QUATERNION: u32 = 115;
    pub const BATTERY_STATUS: u32 = 147;
    pub const ODOMETRY: u32 = 331;
    /// Not in our dialect; PX4 streams them.
    pub const UNKNOWN_380: u32 = 380;
    pub const UNKNOWN_411: u32 = 411;
    pub const UNKNOWN_436: u32 = 436;
    pub const ATTITUDE: u32 = 30;
    pub const ATTITUDE_QUATERNION: u32 = 31;
    pub const LOCAL_POSITION_NED: u32 = 32;
    pub const GLOBAL_POSITION_INT: u32 = 33;
    pub const HIGHRES_IMU: u32 = 105;
    pub const DISTANCE_SENSOR: u32 = 132;
    pub const AUTOPILOT_VERSION: u32 = 148;
    pub const LANDING_TARGET: u32 = 149;
    pub const HOME_POSITION: u32 = 242;
    pub const EXTENDED_SYS_STATE: u32 = 245;
    pub const BOATLAND_SIM_TRUTH: u32 = 42101;
    pub const BOATLAND_TOUCHDOWN: u32 = 42102;
}

/// PX4's defaults on an onboard link (AUTOPILOTS.md), plus the mock's own: LANDING_TARGET at the
/// camera's frame rate (one per camera frame with a pose) and BOATLAND_SIM_TRUTH at 10 Hz.
/// Besides what the daemon reads, PX4's streams that it ignores: ODOMETRY 30 Hz, VFR_HUD 10 Hz,
/// GPS_RAW_INT 8 Hz, SYSTEM_TIME 1 Hz, BATTERY_STATUS 0.5 Hz, TIMESYNC requests (rate not
/// measured: 1 Hz here), and ids 8, 380, 411, 436 that our dialect does not know (rates not
/// measured: 1, 1, 1, 0.5 Hz here). HIL_STATE_QUATERNION (SIH's ground truth) is off until
/// `SET_MESSAGE_INTERVAL` asks for it, as on SIH.
pub fn px4_onboard_defaults(camera_rate_hz: f64) -> Vec<(u32, f64)> {
    vec![
        (id::ODOMETRY, 30.0),
        (id::VFR_HUD, 10.0),
        (id::GPS_RAW_INT, 8.0),
        (id::SYSTEM_TIME, 1.0),
        (id::BATTERY_STATUS, 0.5),
        (id::TIMESYNC, 1.0),
        (id::UNKNOWN_8, 1.0),
        (id::UNKNOWN_380, 1.0),
        (id::UNKNOWN_411, 1.0),
        (id::UNKNOWN_436, 0.5),
        (id::HIL_STATE_QUATERNION, 0.0),
        (id::HEARTBEAT, 1.0),
        (id::ATTITUDE, 100.0),
        (id::HIGHRES_IMU, 50.0),
        (id::GLOBAL_POSITION_INT, 50.0),
        (id::ATTITUDE_QUATERNION, 50.0),
        (id::LOCAL_POSITION_NED, 30.0),
        (id::DISTANCE_SENSOR, 10.0),
        (id::EXTENDED_SYS_STATE, 5.0),
        (id::SYS_STATUS, 5.0),
        (id::HOME_POSITION, 0.5),
        (id::LANDING_TARGET, camera_rate_hz),
        (id::BOATLAND_SIM_TRUTH, 10.0),
    ]
}

#[derive(Debug, Clone)]
struct Stream {
    id: u32,
    default_hz: f64,
    /// Current period, s; `None` = disabled.
    period_s: Option<f64>,
    next_s: f64,
}

/// The streams of one link.
#[derive(Debug, Clone)]
pub struct Streams {
    streams: Vec<Stream>,
    /// Fastest period allowed (the physics step: nothing is sampled more often).
    min_period_s: f64,
}

impl Streams {
    /// Streams at `defaults` (id, Hz), starting now (`now_s`), none faster than `max_rate_hz`.
    pub fn new(defaults: &[(u32, f64)], now_s: f64, max_rate_hz: f64) -> Self {
        let streams = defaults
            .iter()
            .map(|&(id, hz)| Stream { id, default_hz: hz, period_s: (hz > 0.0).then(|| 1.0 / hz), next_s: now_s })
            .collect();
        Self { streams, min_period_s: 1.0 / max_rate_hz }
    }

    /// Whether `id` is a stream of this link.
    pub fn knows(&self, id: u32) -> bool {
        self.streams.iter().any(|s| s.id == id)
    }

    /// `MAV_CMD_SET_MESSAGE_INTERVAL`: `interval_us` -1 disables, 0 restores the default, > 0
    /// sets the period. HEARTBEAT's interval cannot be changed (PX4 answers FAILED), nor can an
    /// unknown message's.
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now_s: f64) -> MavResult {
        if id == id::HEARTBEAT || !interval_us.is_finite() {
            return MavResult::MAV_RESULT_FAILED;
        }
        let min = self.min_period_s;
        let Some(s) = self.streams.iter_mut().find(|s| s.id == id) else {
            return MavResult::MAV_RESULT_FAILED;
        };
        s.period_s = if interval_us < 0.0 {
            None
        } else if interval_us == 0.0 {
            (s.default_hz > 0.0).then(|| 1.0 / s.default_hz)
        } else {
            Some((interval_us as f64 * 1e-6).max(min))
        };
        s.next_s = now_s;
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The current interval for `MESSAGE_INTERVAL`: µs, -1 when disabled, 0 when unknown.
    pub fn interval_us(&self, id: u32) -> i32 {
        match self.streams.iter().find(|s| s.id == id) {
            Some(Stream { period_s: Some(p), .. }) => (p * 1e6).round() as i32,
            Some(_) => -1,
            None => 0,
        }
    }

    /// Appends the ids due at `now_s` to `out`.
    pub fn due(&mut self, now_s: f64, out: &mut Vec<u32>) {
        for s in &mut self.streams {
            let Some(p) = s.period_s else { continue };
            if now_s + 1e-9 >= s.next_s {
                out.push(s.id);
                s.next_s += p;
                if s.next_s <= now_s {
                    s.next_s = now_s + p; // stalled: restart the grid rather than burst
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(s: &mut Streams, id: u32, from: f64, to: f64, dt: f64) -> usize {
        let mut out = Vec::new();
        let mut n = 0;
        let mut t = from;
        while t < to {
            out.clear();
            s.due(t, &mut out);
            n += out.iter().filter(|&&i| i == id).count();
            t += dt;
        }
        n
    }

    #[test]
    fn rates_exact_on_a_4ms_tick_and_intervals_change() {
        let mut s = Streams::new(&px4_onboard_defaults(30.0), 0.0, 250.0);
        assert!((299..=301).contains(&count(&mut s, id::LOCAL_POSITION_NED, 0.0, 10.0, 0.004)));
        assert_eq!(s.set_interval(id::LOCAL_POSITION_NED, 20_000.0, 10.0), MavResult::MAV_RESULT_ACCEPTED);
        assert!((499..=501).contains(&count(&mut s, id::LOCAL_POSITION_NED, 10.0, 20.0, 0.004)));
        assert_eq!(s.set_interval(id::LOCAL_POSITION_NED, -1.0, 20.0), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(s.interval_us(id::LOCAL_POSITION_NED), -1);
        assert_eq!(count(&mut s, id::LOCAL_POSITION_NED, 20.0, 21.0, 0.004), 0);
        s.set_interval(id::LOCAL_POSITION_NED, 0.0, 21.0);
        assert_eq!(s.interval_us(id::LOCAL_POSITION_NED), 33_333);
        assert_eq!(s.set_interval(id::HEARTBEAT, 100_000.0, 0.0), MavResult::MAV_RESULT_FAILED);
        assert_eq!(s.set_interval(9999, 100_000.0, 0.0), MavResult::MAV_RESULT_FAILED);
        // Faster than the physics rate is capped at it.
        s.set_interval(id::ATTITUDE, 100.0, 30.0);
        assert_eq!(s.interval_us(id::ATTITUDE), 4000);
    }

    #[test]
    fn hil_state_quaternion_is_off_until_requested() {
        let mut s = Streams::new(&px4_onboard_defaults(30.0), 0.0, 250.0);
        assert!(s.knows(id::HIL_STATE_QUATERNION));
        assert_eq!(s.interval_us(id::HIL_STATE_QUATERNION), -1);
        assert_eq!(count(&mut s, id::HIL_STATE_QUATERNION, 0.0, 2.0, 0.004), 0);
        assert_eq!(s.set_interval(id::HIL_STATE_QUATERNION, 20_000.0, 2.0), MavResult::MAV_RESULT_ACCEPTED);
        assert!((99..=101).contains(&count(&mut s, id::HIL_STATE_QUATERNION, 2.0, 4.0, 0.004)));
        // 0 restores the default: off.
        s.set_interval(id::HIL_STATE_QUATERNION, 0.0, 4.0);
        assert_eq!(count(&mut s, id::HIL_STATE_QUATERNION, 4.0, 5.0, 0.004), 0);
    }
}
