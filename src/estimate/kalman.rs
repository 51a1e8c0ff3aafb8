//! The boat filter (`estimate.filter = "kalman"`): a constant-velocity Kalman filter per
//! horizontal NED axis on the target's position relative to the drone.
//!
//! State per axis: `p`, the relative position (target minus drone), and `w`, the velocity the
//! drone's *estimate* must hold to move with the boat — the boat's velocity plus the autopilot's
//! velocity bias, which is what the feed-forward needs (an autopilot flies its estimate, see
//! `estimate.velocity_window_n`). Between two observations the drone's own displacement (its
//! velocity estimate integrated, the same odometry that carries the bias) is the known input:
//! `p(t1) = p(t0) + w (t1 - t0) - Δodometry`, `w(t1) = w(t0) + white acceleration` of spectral
//! density `kalman_velocity_noise` (the boat's manoeuvres and the bias's wander). Observations
//! come in at their capture time, in order; the relative position's noise grows with the
//! distance to the target. An innovation beyond `kalman_gate_sigma` (2-D Mahalanobis, both axes)
//! is rejected; `max_consecutive_rejections` in a row restart the filter on the newest one.
//!
//! Against the window of per-frame differences (`"window"`): the filter differences positions
//! over its whole memory instead of frame pairs, so its velocity is less noisy for the same lag,
//! and the position the loop steers on is filtered as well.

use nalgebra::Vector2;

/// The filter's tuning, from `estimate.kalman_*`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanParams {
    /// Spectral density of `w`'s white acceleration, m²/s³.
    pub velocity_noise: f64,
    /// The relative position's σ at the target: `sigma_m + sigma_per_m * distance`, m.
    pub sigma_m: f64,
    /// ... its growth with the distance to the target, m per m.
    pub sigma_per_m: f64,
    /// `w`'s σ at the first observation, m/s.
    pub initial_velocity_sigma_mps: f64,
    /// Innovation gate, σ (2-D Mahalanobis distance).
    pub gate_sigma: f64,
}

/// One axis: the state `[p, w]` and its covariance `[[pp, pw], [pw, ww]]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    p: f64,
    w: f64,
    pp: f64,
    pw: f64,
    ww: f64,
}

impl Axis {
    fn predict(&mut self, dt: f64, moved: f64, q: f64) {
        self.p += self.w * dt - moved;
        let (pp, pw, ww) = (self.pp, self.pw, self.ww);
        self.pp = pp + 2.0 * dt * pw + dt * dt * ww + q * dt.powi(3) / 3.0;
        self.pw = pw + dt * ww + q * dt * dt / 2.0;
        self.ww = ww + q * dt;
    }

    fn update(&mut self, z: f64, r: f64) {
        let s = self.pp + r;
        let (kp, kw) = (self.pp / s, self.pw / s);
        let nu = z - self.p;
        self.p += kp * nu;
        self.w += kw * nu;
        let (pp, pw, ww) = (self.pp, self.pw, self.ww);
        self.pp = (1.0 - kp) * pp;
        self.pw = (1.0 - kp) * pw;
        self.ww = ww - kw * pw;
    }
}

/// The filter over both horizontal axes (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoatFilter {
    params: KalmanParams,
    axes: [Axis; 2],
    /// Capture time of the newest observation taken in, s.
    time_s: f64,
    /// The drone's odometry (NED horizontal, m) at `time_s`.
    odometry_m: Vector2<f64>,
    /// Observations taken in since the (re)start.
    updates: usize,
}

/// What one observation did to the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Taken in.
    Accepted,
    /// Outside the gate (or out of order, or not finite): the state stays as it was.
    Rejected,
}

impl BoatFilter {
    /// A filter started on one observation: `rel` relative position at `time_s`, `distance_m`
    /// from the camera, with the drone's odometry `odometry_m` then and its velocity estimate
    /// `drone_velocity` (the boat's velocity is unknown: `w` starts at the drone's, as if the
    /// target stood still relative to it).
    pub fn start(params: KalmanParams, time_s: f64, rel: Vector2<f64>, distance_m: f64, odometry_m: Vector2<f64>, drone_velocity: Vector2<f64>) -> Self {
        let r = Self::variance(&params, distance_m);
        let s = params.initial_velocity_sigma_mps;
        let axis = |k: usize| Axis { p: rel[k], w: drone_velocity[k], pp: r, pw: 0.0, ww: s * s };
        Self { params, axes: [axis(0), axis(1)], time_s, odometry_m, updates: 1 }
    }

    fn variance(params: &KalmanParams, distance_m: f64) -> f64 {
        let d = if distance_m.is_finite() { distance_m.max(0.0) } else { 0.0 };
        let s = params.sigma_m + params.sigma_per_m * d;
        s * s
    }

    /// `w`, the boat velocity to feed forward (NED horizontal, m/s).
    pub fn velocity(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].w, self.axes[1].w)
    }

    /// The filtered relative position at the newest observation's time (NED horizontal, m).
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].p, self.axes[1].p)
    }

    /// `w`'s σ, the larger of the two axes', m/s.
    pub fn velocity_sigma_mps(&self) -> f64 {
        self.axes[0].ww.max(self.axes[1].ww).max(0.0).sqrt()
    }

    /// Observations taken in since the (re)start.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Takes in the relative position `rel` captured at `time_s` (after the newest one),
    /// `distance_m` from the camera, the drone at odometry `odometry_m` then. A gated observation
    /// leaves the state as it was.
    pub fn observe(&mut self, time_s: f64, rel: Vector2<f64>, distance_m: f64, odometry_m: Vector2<f64>) -> Outcome {
        let dt = time_s - self.time_s;
        if !(dt > 0.0 && dt.is_finite()) || !rel.iter().all(|x| x.is_finite()) {
            return Outcome::Rejected;
        }
        let moved = odometry_m - self.odometry_m;
        let mut next = self.axes;
        for (k, a) in next.iter_mut().enumerate() {
            a.predict(dt, moved[k], self.params.velocity_noise);
        }
        let r = Self::variance(&self.params, distance_m);
        let d2: f64 = (0..2).map(|k| (rel[k] - next[k].p).powi(2) / (next[k].pp + r)).sum();
        if !(d2.sqrt() <= self.params.gate_sigma) {
            return Outcome::Rejected;
        }
        for (k, a) in next.iter_mut().enumerate() {
            a.update(rel[k], r);
        }
        if next.iter().any(|a| ![a.p, a.w, a.pp, a.pw, a.ww].iter().all(|x| x.is_finite())) {
            return Outcome::Rejected;
        }
        self.axes = next;
        self.time_s = time_s;
        self.odometry_m = odometry_m;
        self.updates += 1;
        Outcome::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> KalmanParams {
        KalmanParams { velocity_noise: 0.1, sigma_m: 0.01, sigma_per_m: 0.01, initial_velocity_sigma_mps: 5.0, gate_sigma: 5.0 }
    }

    #[test]
    fn a_boat_at_constant_speed_is_found_exactly_without_noise() {
        // Drone hovering (odometry 0), boat 3 m/s north from 1 m ahead, 30 Hz.
        let v = |_t: f64| Vector2::zeros();
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(1.0, 0.0), 1.0, Vector2::zeros(), v(0.0));
        for i in 1..60 {
            let t = i as f64 / 30.0;
            assert_eq!(f.observe(t, Vector2::new(1.0 + 3.0 * t, 0.0), 2.0, Vector2::zeros()), Outcome::Accepted);
        }
        assert!((f.velocity().x - 3.0).abs() < 1e-3, "{:?}", f.velocity());
        assert!(f.velocity().y.abs() < 1e-9);
        let p = f.position();
        assert!((p.x - (1.0 + 3.0 * 59.0 / 30.0)).abs() < 0.01, "{p:?}");
    }

    #[test]
    fn the_drones_own_motion_is_the_input_and_its_velocity_estimate_is_the_start() {
        // Drone flying 2 m/s east over a boat doing the same: the relative position stays put,
        // w is the drone's (estimated) velocity from the first observation on.
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(0.0, 0.5), 3.0, Vector2::zeros(), Vector2::new(0.0, 2.0));
        for i in 1..30 {
            let t = i as f64 / 30.0;
            f.observe(t, Vector2::new(0.0, 0.5), 3.0, Vector2::new(0.0, 2.0 * t));
        }
        assert!((f.velocity() - Vector2::new(0.0, 2.0)).norm() < 1e-6, "{:?}", f.velocity());
        assert!((f.position() - Vector2::new(0.0, 0.5)).norm() < 1e-3, "{:?}", f.position());
    }

    #[test]
    fn a_jump_beyond_the_gate_is_rejected_and_leaves_the_state() {
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(1.0, 1.0), 3.0, Vector2::zeros(), Vector2::zeros());
        for i in 1..30 {
            f.observe(i as f64 / 30.0, Vector2::new(1.0, 1.0), 3.0, Vector2::zeros());
        }
        let before = f;
        assert_eq!(f.observe(1.0, Vector2::new(6.0, 1.0), 3.0, Vector2::zeros()), Outcome::Rejected);
        assert_eq!(f, before);
        assert_eq!(f.observe(1.0, Vector2::new(f64::NAN, 1.0), 3.0, Vector2::zeros()), Outcome::Rejected);
        assert_eq!(f.observe(0.5, Vector2::new(1.0, 1.0), 3.0, Vector2::zeros()), Outcome::Rejected, "out of order");
        assert_eq!(f, before);
    }

    #[test]
    fn the_velocity_sigma_shrinks_with_observations_and_grows_over_a_gap() {
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(0.0, 0.0), 3.0, Vector2::zeros(), Vector2::zeros());
        assert!((f.velocity_sigma_mps() - 5.0).abs() < 1e-12);
        for i in 1..10 {
            f.observe(i as f64 / 30.0, Vector2::zeros(), 3.0, Vector2::zeros());
        }
        let settled = f.velocity_sigma_mps();
        assert!(settled < 0.5, "{settled}");
        f.observe(3.0, Vector2::zeros(), 3.0, Vector2::zeros());
        assert_eq!(f.updates(), 11);
        // After a 2.7 s gap the new observation cannot pin w as tightly as 30 Hz did.
        assert!(f.velocity_sigma_mps() > 0.0);
    }

    #[test]
    fn a_velocity_change_is_followed_within_a_second() {
        // The bias of an autopilot's velocity estimate steps by 0.4 m/s (as PX4 SIH's did in a
        // 1.4 m/s descent): the drone's odometry drifts by it, the target seems to move.
        let mut f = BoatFilter::start(params(), 0.0, Vector2::zeros(), 3.0, Vector2::zeros(), Vector2::zeros());
        let mut odo = 0.0;
        for i in 1..=60 {
            let t = i as f64 / 30.0;
            let v = if t > 1.0 { 0.4 } else { 0.0 };
            odo += v / 30.0;
            f.observe(t, Vector2::zeros(), 3.0, Vector2::new(odo, 0.0));
        }
        assert!((f.velocity().x - 0.4).abs() < 0.08, "{:?}", f.velocity());
    }
}
