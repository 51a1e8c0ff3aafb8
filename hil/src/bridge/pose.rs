//! The SITL's pose as the bridge reads it off the forwarded stream (pure: no I/O, no clock).
//!
//! Two sources, both on the autopilot's boot clock:
//! - **ground truth**: `HIL_STATE_QUATERNION` (id 115; PX4 SIH streams it on the onboard link
//!   once asked with `MAV_CMD_SET_MESSAGE_INTERVAL`): true attitude and body rates, lat/lon/alt
//!   (turned into metres north/east/down of the first sample by a flat-earth projection, which
//!   is exact to millimetres over the few hundred metres of a flight), NED velocity. `time_usec`,
//!   when not 0, is on the clock of `time_boot_ms`; PX4 SIH sends 0 (the bridge then stamps the
//!   sample at its arrival, see `bridge`).
//! - **estimate**: `LOCAL_POSITION_NED` (position, velocity) and `ATTITUDE` (Euler angles,
//!   rates), each with its `time_boot_ms`: what the autopilot believes, EKF errors included.
//!
//! [`Track`] keeps the last [`Track::SPAN_S`] of each and interpolates at any time the samples
//! cover (linear for position, velocity and rates, slerp for the attitude).

use std::collections::VecDeque;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Which messages the bridge takes the drone's pose from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseSource {
    /// `HIL_STATE_QUATERNION`: the simulator's truth.
    GroundTruth,
    /// `LOCAL_POSITION_NED` + `ATTITUDE`: the autopilot's estimate.
    Estimate,
}

impl PoseSource {
    pub fn describe(self) -> &'static str {
        match self {
            PoseSource::GroundTruth => "ground-truth (HIL_STATE_QUATERNION)",
            PoseSource::Estimate => "estimate (LOCAL_POSITION_NED + ATTITUDE)",
        }
    }
}

/// The drone at one instant of the boot clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Boot-clock time, s.
    pub time_s: f64,
    /// Position in the source's NED frame, m.
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    /// Body FRD → NED.
    pub rotation_ned_body: Matrix3<f64>,
    /// Body rates (roll, pitch, yaw rate = FRD x, y, z), rad/s.
    pub rates_body_radps: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Position {
    p: Vector3<f64>,
    v: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Orientation {
    q: UnitQuaternion<f64>,
    w: Vector3<f64>,
}

/// The last second of position and attitude samples of one source.
#[derive(Debug, Clone, Default)]
pub struct Track {
    position: VecDeque<(f64, Position)>,
    attitude: VecDeque<(f64, Orientation)>,
    /// Samples refused: not finite, or out of order.
    pub rejected: u64,
    /// Times the boot clock went back by more than 1 s (the autopilot rebooted): history cleared.
    pub resets: u64,
}

fn push<T>(q: &mut VecDeque<(f64, T)>, t: f64, v: T, rejected: &mut u64, resets: &mut u64) {
    if q.back().is_some_and(|(last, _)| t + 1.0 < *last) {
        q.clear();
        *resets += 1;
    }
    if q.back().is_some_and(|(last, _)| t <= *last) {
        *rejected += 1;
        return;
    }
    q.push_back((t, v));
    while q.front().is_some_and(|(first, _)| *first < t - Track::SPAN_S) {
        q.pop_front();
    }
}

/// The two samples around `t` and the weight of the second, or `None` when `t` is outside.
fn around<T: Copy>(q: &VecDeque<(f64, T)>, t: f64) -> Option<(T, T, f64)> {
    let (first, last) = (q.front()?, q.back()?);
    if t < first.0 - 1e-9 || t > last.0 + 1e-9 {
        return None;
    }
    if q.len() == 1 {
        return Some((last.1, last.1, 0.0));
    }
    let i = q.partition_point(|(s, _)| *s <= t).clamp(1, q.len() - 1);
    let ((ta, a), (tb, b)) = (q[i - 1], q[i]);
    let w = if tb > ta { ((t - ta) / (tb - ta)).clamp(0.0, 1.0) } else { 1.0 };
    Some((a, b, w))
}

impl Track {
    /// Samples older than this behind the newest are dropped, s.
    pub const SPAN_S: f64 = 1.0;

    /// A position sample (source NED, m and m/s). Non-finite values are refused and counted.
    pub fn push_position(&mut self, t_s: f64, p: Vector3<f64>, v: Vector3<f64>) {
        if !(t_s.is_finite() && p.iter().chain(v.iter()).all(|x| x.is_finite())) {
            self.rejected += 1;
            return;
        }
        push(&mut self.position, t_s, Position { p, v }, &mut self.rejected, &mut self.resets);
    }

    /// An attitude sample (body → NED, body rates). Non-finite values are refused and counted.
    pub fn push_attitude(&mut self, t_s: f64, q: UnitQuaternion<f64>, rates: Vector3<f64>) {
        if !(t_s.is_finite() && q.coords.iter().chain(rates.iter()).all(|x| x.is_finite())) {
            self.rejected += 1;
            return;
        }
        push(&mut self.attitude, t_s, Orientation { q, w: rates }, &mut self.rejected, &mut self.resets);
    }

    /// The latest time both position and attitude cover, s.
    pub fn covered_until(&self) -> Option<f64> {
        Some(self.position.back()?.0.min(self.attitude.back()?.0))
    }

    /// The earliest time both cover, s.
    pub fn covered_from(&self) -> Option<f64> {
        Some(self.position.front()?.0.max(self.attitude.front()?.0))
    }

    /// The pose at `t_s`, interpolated; `None` outside the samples.
    pub fn at(&self, t_s: f64) -> Option<Pose> {
        let (a, b, w) = around(&self.position, t_s)?;
        let (qa, qb, wq) = around(&self.attitude, t_s)?;
        let q = qa.q.try_slerp(&qb.q, wq, 1e-9).unwrap_or(qb.q);
        Some(Pose {
            time_s: t_s,
            position_ned_m: a.p.lerp(&b.p, w),
            velocity_ned_mps: a.v.lerp(&b.v, w),
            rotation_ned_body: q.to_rotation_matrix().into_inner(),
            rates_body_radps: qa.w.lerp(&qb.w, wq),
        })
    }

    /// The newest covered pose.
    pub fn latest(&self) -> Option<Pose> {
        self.at(self.covered_until()?)
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty() || self.attitude.is_empty()
    }
}

/// Metres north, east, down of `(lat, lon, alt)` from `origin` (degrees, degrees, metres AMSL):
/// the flat-earth (equirectangular) projection, error below 1 mm at 500 m from the origin.
pub fn geodetic_to_ned(origin: (f64, f64, f64), lat_deg: f64, lon_deg: f64, alt_m: f64) -> Vector3<f64> {
    const R: f64 = 6_378_137.0;
    let (lat0, lon0, alt0) = origin;
    let mut dlon = lon_deg - lon0;
    if dlon > 180.0 {
        dlon -= 360.0;
    } else if dlon < -180.0 {
        dlon += 360.0;
    }
    Vector3::new((lat_deg - lat0).to_radians() * R, dlon.to_radians() * R * lat0.to_radians().cos(), alt0 - alt_m)
}

/// A quaternion from MAVLink's `[w, x, y, z]`, normalised; `None` when it is not close to unit.
pub fn quaternion(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(|v| v as f64);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    (n.is_finite() && (n - 1.0).abs() < 0.1).then(|| UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_samples_and_refuses_outside() {
        let mut t = Track::default();
        for k in 0..5 {
            let s = k as f64 * 0.02;
            t.push_position(s, Vector3::new(s, 0.0, -1.0), Vector3::new(1.0, 0.0, 0.0));
            t.push_attitude(s, UnitQuaternion::from_euler_angles(0.0, 0.0, s), Vector3::new(0.0, 0.0, 1.0));
        }
        let p = t.at(0.031).unwrap();
        assert!((p.position_ned_m.x - 0.031).abs() < 1e-12);
        let yaw = p.rotation_ned_body[(1, 0)].atan2(p.rotation_ned_body[(0, 0)]);
        assert!((yaw - 0.031).abs() < 1e-9);
        assert!(t.at(0.0801).is_none() && t.at(-0.001).is_none());
        assert_eq!(t.covered_until(), Some(0.08));
        // Out of order and non-finite samples are counted, not kept.
        t.push_position(0.05, Vector3::zeros(), Vector3::zeros());
        t.push_position(0.1, Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
        assert_eq!(t.rejected, 2);
        // A reboot (clock back by more than 1 s) clears the history.
        t.push_position(3.0, Vector3::zeros(), Vector3::zeros());
        t.push_position(0.5, Vector3::zeros(), Vector3::zeros());
        assert_eq!(t.resets, 1);
    }

    #[test]
    fn geodetic_projection_is_metric() {
        let o = (47.397742, 8.545594, 488.0);
        let p = geodetic_to_ned(o, 47.397742 + (100.0f64 / 6_378_137.0).to_degrees(), 8.545594, 478.0);
        assert!((p.x - 100.0).abs() < 1e-6 && p.y.abs() < 1e-9 && (p.z - 10.0).abs() < 1e-12, "{p:?}");
    }
}

/// The SITL's boot clock against the bridge's (seconds since the bridge started): the lower
/// envelope of (arrival, stamp) pairs over the last [`BootClock::WINDOW_S`], with the rate fitted
/// (PX4 SIH's boot clock runs ~1 % slow on a loaded machine: −9,200 ppm measured; a minimum of
/// arrival − stamp alone would map the newest stamps 1 % of the window early).
///
/// Model: `arrival = c + k · stamp + delay`, delay ≥ 0. `k` comes from the lowest point of
/// each half of the window (1 until the halves are [`BootClock::MIN_SPAN_S`] apart), `c` from
/// the minimum of `arrival − k · stamp` over the window.
#[derive(Debug, Clone, Default)]
pub struct BootClock {
    samples: VecDeque<(f64, f64)>,
}

impl BootClock {
    pub const WINDOW_S: f64 = 10.0;
    pub const MIN_SPAN_S: f64 = 2.0;

    /// A stamped message: `arrival_s` on the bridge's clock, `stamp_s` on the boot clock.
    pub fn push(&mut self, arrival_s: f64, stamp_s: f64) {
        if !(arrival_s.is_finite() && stamp_s.is_finite()) {
            return;
        }
        if self.samples.back().is_some_and(|(_, last)| stamp_s + 1.0 < *last) {
            self.samples.clear(); // rebooted
        }
        self.samples.push_back((arrival_s, stamp_s));
        while self.samples.front().is_some_and(|(a, _)| *a < arrival_s - Self::WINDOW_S) {
            self.samples.pop_front();
        }
    }

    /// (k, c): wall seconds per boot second, and the offset.
    fn fit(&self) -> Option<(f64, f64)> {
        let n = self.samples.len();
        if n == 0 {
            return None;
        }
        let low = |it: &mut dyn Iterator<Item = &(f64, f64)>| it.copied().min_by(|x, y| (x.0 - x.1).total_cmp(&(y.0 - y.1)));
        let k = match (low(&mut self.samples.iter().take(n / 2)), low(&mut self.samples.iter().skip(n / 2))) {
            (Some(p), Some(q)) if q.1 - p.1 >= Self::MIN_SPAN_S => ((q.0 - p.0) / (q.1 - p.1)).clamp(0.5, 2.0),
            _ => 1.0,
        };
        let c = self.samples.iter().map(|(a, s)| a - k * s).fold(f64::INFINITY, f64::min);
        Some((k, c))
    }

    /// When boot time `stamp_s` happened on the bridge's clock, s.
    pub fn wall_of(&self, stamp_s: f64) -> Option<f64> {
        self.fit().map(|(k, c)| c + k * stamp_s)
    }

    /// The boot time at the bridge's `arrival_s`.
    pub fn boot_of(&self, arrival_s: f64) -> Option<f64> {
        self.fit().map(|(k, c)| (arrival_s - c) / k)
    }
}

#[cfg(test)]
mod clock_tests {
    use super::*;

    #[test]
    fn a_slow_boot_clock_is_mapped_with_its_rate() {
        // Boot runs 1 % slow, booted 100 s before the bridge; delays 2..12 ms, the lowest 2 ms.
        let mut c = BootClock::default();
        for k in 0..1000 {
            let a = k as f64 * 0.01;
            let delay = 0.002 + 0.010 * ((k * 7919) % 13) as f64 / 12.0;
            c.push(a + delay, 100.0 + 0.99 * a);
        }
        let s = 100.0 + 0.99 * 9.99;
        let w = c.wall_of(s).unwrap();
        assert!((w - (9.99 + 0.002)).abs() < 0.001, "{w}");
        assert!((c.boot_of(9.992).unwrap() - s).abs() < 0.001);
    }
}
