//! The boat filter (`estimate.filter = "kalman"`): a constant-velocity Kalman filter per
//! horizontal NED axis on the target's position relative to the drone, with the autopilot's
//! velocity estimate's coupling to the vertical speed as a third state.
//!
//! State per axis: `p`, the relative position (target minus drone); `w0`, and `c`: the velocity
//! the drone's *estimate* must hold to move with the boat is `w = w0 + c u`, `u` the drone's
//! estimated vertical speed (NED, down +). `w` is the boat's velocity plus the autopilot's
//! velocity bias, which is what the feed-forward needs (an autopilot flies its estimate, see
//! `estimate.velocity_window_n`); `c` is the part of that bias that follows the vertical speed
//! (PX4 SIH's EKF2 moved its horizontal velocity by 0.27–0.66 m/s per m/s of descent, a
//! direction and a size of its own per flight: AUTOPILOTS.md, README "The estimates' errors").
//! `c` is learnt while the drone descends over the target, and then the feed-forward follows a
//! change of the descent speed at once instead of after the relative motion it causes. Between
//! two observations the drone's own displacement (its velocity estimate integrated, the same
//! odometry that carries the bias) is the known input: `p(t1) = p(t0) + (w0 + c ū)(t1 - t0) -
//! Δodometry`, ū the mean of the two observations' `u`; `w0` takes a white acceleration of
//! spectral density `kalman_velocity_noise` (the boat's manoeuvres and the bias's wander), `c` a
//! random walk of `kalman_coupling_noise`, from a prior of σ `kalman_coupling_sigma` (0: no
//! coupling state, the two-state filter). Observations come in at their capture time, in order;
//! the relative position's noise grows with the distance to the target. An innovation beyond
//! `kalman_gate_sigma` (2-D Mahalanobis, both axes) is rejected; `max_consecutive_rejections`
//! in a row restart the filter on the newest one.
//!
//! Against the window of per-frame differences (`"window"`): the filter differences positions
//! over its whole memory instead of frame pairs, so its velocity is less noisy for the same lag,
//! and the position the loop steers on is filtered as well.

use nalgebra::{Matrix3, RowVector3, Vector2, Vector3};

/// The filter's tuning, from `estimate.kalman_*`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanParams {
    /// Spectral density of `w0`'s white acceleration, m²/s³.
    pub velocity_noise: f64,
    /// The relative position's σ at the target: `sigma_m + sigma_per_m * distance`, m.
    pub sigma_m: f64,
    /// ... its growth with the distance to the target, m per m.
    pub sigma_per_m: f64,
    /// `w`'s σ at the first observation, m/s.
    pub initial_velocity_sigma_mps: f64,
    /// Innovation gate, σ (2-D Mahalanobis distance).
    pub gate_sigma: f64,
    /// `c`'s σ at the start, m/s per m/s (0: no coupling state).
    pub coupling_sigma: f64,
    /// Spectral density of `c`'s random walk, (m/s per m/s)² per s.
    pub coupling_noise: f64,
}

/// One axis: the state `[p, w0, c]` and its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    x: Vector3<f64>,
    cov: Matrix3<f64>,
}

impl Axis {
    fn predict(&mut self, dt: f64, u_mean: f64, moved: f64, params: &KalmanParams) {
        let f = Matrix3::new(1.0, dt, u_mean * dt, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        self.x = f * self.x - Vector3::new(moved, 0.0, 0.0);
        let q = params.velocity_noise;
        let qc = if params.coupling_sigma > 0.0 { params.coupling_noise * dt } else { 0.0 };
        let noise = Matrix3::new(q * dt.powi(3) / 3.0, q * dt * dt / 2.0, 0.0, q * dt * dt / 2.0, q * dt, 0.0, 0.0, 0.0, qc);
        self.cov = f * self.cov * f.transpose() + noise;
    }

    fn update(&mut self, z: f64, r: f64) {
        let h = RowVector3::new(1.0, 0.0, 0.0);
        let s = self.cov[(0, 0)] + r;
        let k = self.cov.column(0) / s;
        self.x += k * (z - self.x[0]);
        // Joseph form: stays symmetric and positive with a near-singular c.
        let a = Matrix3::identity() - k * h;
        self.cov = a * self.cov * a.transpose() + k * k.transpose() * r;
    }

    fn w(&self, u: f64) -> f64 {
        self.x[1] + self.x[2] * u
    }

    fn w_variance(&self, u: f64) -> f64 {
        let c = &self.cov;
        c[(1, 1)] + 2.0 * u * c[(1, 2)] + u * u * c[(2, 2)]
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
    /// The drone's estimated vertical speed at `time_s` (NED, m/s).
    vertical_mps: f64,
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

/// The drone's own motion at an observation: its odometry (NED horizontal, m) and its
/// estimated vertical speed (NED, m/s; 0 when unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Odometry, m.
    pub odometry_m: Vector2<f64>,
    /// Vertical speed, m/s.
    pub vertical_mps: f64,
}

impl Motion {
    /// Odometry only (no vertical speed).
    pub fn level(odometry_m: Vector2<f64>) -> Self {
        Self { odometry_m, vertical_mps: 0.0 }
    }
}

impl BoatFilter {
    /// A filter started on one observation: `rel` relative position at `time_s`, `distance_m`
    /// from the camera, with the drone's `motion` then and its velocity estimate
    /// `drone_velocity` (the boat's velocity is unknown: `w` starts at the drone's, as if the
    /// target stood still relative to it; `c` at 0 with its prior σ).
    pub fn start(params: KalmanParams, time_s: f64, rel: Vector2<f64>, distance_m: f64, motion: Motion, drone_velocity: Vector2<f64>) -> Self {
        let r = Self::variance(&params, distance_m);
        let s = params.initial_velocity_sigma_mps;
        let cs = params.coupling_sigma.max(0.0);
        let u = if motion.vertical_mps.is_finite() { motion.vertical_mps } else { 0.0 };
        // w0 = w - c u: with c's prior, w0's σ is widened so that w's is the initial one.
        let axis = |k: usize| Axis {
            x: Vector3::new(rel[k], drone_velocity[k], 0.0),
            cov: Matrix3::new(r, 0.0, 0.0, 0.0, s * s + (cs * u).powi(2), -cs * cs * u, 0.0, -cs * cs * u, cs * cs),
        };
        Self { params, axes: [axis(0), axis(1)], time_s, odometry_m: motion.odometry_m, vertical_mps: u, updates: 1 }
    }

    fn variance(params: &KalmanParams, distance_m: f64) -> f64 {
        let d = if distance_m.is_finite() { distance_m.max(0.0) } else { 0.0 };
        let s = params.sigma_m + params.sigma_per_m * d;
        s * s
    }

    /// `w`, the boat velocity to feed forward (NED horizontal, m/s), at the newest observation's
    /// vertical speed.
    pub fn velocity(&self) -> Vector2<f64> {
        self.velocity_at(self.vertical_mps)
    }

    /// `w` at the vertical speed `vertical_mps` (NED, m/s; the newest observation's when not
    /// finite).
    pub fn velocity_at(&self, vertical_mps: f64) -> Vector2<f64> {
        let u = if vertical_mps.is_finite() { vertical_mps } else { self.vertical_mps };
        Vector2::new(self.axes[0].w(u), self.axes[1].w(u))
    }

    /// `c`, the learnt coupling of `w` to the vertical speed per axis (m/s per m/s).
    pub fn coupling(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].x[2], self.axes[1].x[2])
    }

    /// The filtered relative position at the newest observation's time (NED horizontal, m).
    pub fn position(&self) -> Vector2<f64> {
        Vector2::new(self.axes[0].x[0], self.axes[1].x[0])
    }

    /// `w`'s σ, the larger of the two axes', m/s.
    pub fn velocity_sigma_mps(&self) -> f64 {
        let u = self.vertical_mps;
        self.axes[0].w_variance(u).max(self.axes[1].w_variance(u)).max(0.0).sqrt()
    }

    /// Observations taken in since the (re)start.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Takes in the relative position `rel` captured at `time_s` (after the newest one),
    /// `distance_m` from the camera, the drone's `motion` then. A gated observation leaves the
    /// state as it was.
    pub fn observe(&mut self, time_s: f64, rel: Vector2<f64>, distance_m: f64, motion: Motion) -> Outcome {
        let dt = time_s - self.time_s;
        if !(dt > 0.0 && dt.is_finite()) || !rel.iter().all(|x| x.is_finite()) {
            return Outcome::Rejected;
        }
        let u = if motion.vertical_mps.is_finite() { motion.vertical_mps } else { self.vertical_mps };
        let moved = motion.odometry_m - self.odometry_m;
        let mut next = self.axes;
        for (k, a) in next.iter_mut().enumerate() {
            a.predict(dt, 0.5 * (u + self.vertical_mps), moved[k], &self.params);
        }
        let r = Self::variance(&self.params, distance_m);
        let d2: f64 = (0..2).map(|k| (rel[k] - next[k].x[0]).powi(2) / (next[k].cov[(0, 0)] + r)).sum();
        if !(d2.sqrt() <= self.params.gate_sigma) {
            return Outcome::Rejected;
        }
        for (k, a) in next.iter_mut().enumerate() {
            a.update(rel[k], r);
        }
        if next.iter().any(|a| !(a.x.iter().all(|v| v.is_finite()) && a.cov.iter().all(|v| v.is_finite()))) {
            return Outcome::Rejected;
        }
        self.axes = next;
        self.time_s = time_s;
        self.odometry_m = motion.odometry_m;
        self.vertical_mps = u;
        self.updates += 1;
        Outcome::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> KalmanParams {
        KalmanParams { velocity_noise: 0.1, sigma_m: 0.01, sigma_per_m: 0.01, initial_velocity_sigma_mps: 5.0, gate_sigma: 5.0, coupling_sigma: 0.0, coupling_noise: 0.0 }
    }

    #[test]
    fn a_boat_at_constant_speed_is_found_exactly_without_noise() {
        // Drone hovering (odometry 0), boat 3 m/s north from 1 m ahead, 30 Hz.
        let v = |_t: f64| Vector2::zeros();
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(1.0, 0.0), 1.0, Motion::level(Vector2::zeros()), v(0.0));
        for i in 1..60 {
            let t = i as f64 / 30.0;
            assert_eq!(f.observe(t, Vector2::new(1.0 + 3.0 * t, 0.0), 2.0, Motion::level(Vector2::zeros())), Outcome::Accepted);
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
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(0.0, 0.5), 3.0, Motion::level(Vector2::zeros()), Vector2::new(0.0, 2.0));
        for i in 1..30 {
            let t = i as f64 / 30.0;
            f.observe(t, Vector2::new(0.0, 0.5), 3.0, Motion::level(Vector2::new(0.0, 2.0 * t)));
        }
        assert!((f.velocity() - Vector2::new(0.0, 2.0)).norm() < 1e-6, "{:?}", f.velocity());
        assert!((f.position() - Vector2::new(0.0, 0.5)).norm() < 1e-3, "{:?}", f.position());
    }

    #[test]
    fn a_jump_beyond_the_gate_is_rejected_and_leaves_the_state() {
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(1.0, 1.0), 3.0, Motion::level(Vector2::zeros()), Vector2::zeros());
        for i in 1..30 {
            f.observe(i as f64 / 30.0, Vector2::new(1.0, 1.0), 3.0, Motion::level(Vector2::zeros()));
        }
        let before = f;
        assert_eq!(f.observe(1.0, Vector2::new(6.0, 1.0), 3.0, Motion::level(Vector2::zeros())), Outcome::Rejected);
        assert_eq!(f, before);
        assert_eq!(f.observe(1.0, Vector2::new(f64::NAN, 1.0), 3.0, Motion::level(Vector2::zeros())), Outcome::Rejected);
        assert_eq!(f.observe(0.5, Vector2::new(1.0, 1.0), 3.0, Motion::level(Vector2::zeros())), Outcome::Rejected, "out of order");
        assert_eq!(f, before);
    }

    #[test]
    fn the_velocity_sigma_shrinks_with_observations_and_grows_over_a_gap() {
        let mut f = BoatFilter::start(params(), 0.0, Vector2::new(0.0, 0.0), 3.0, Motion::level(Vector2::zeros()), Vector2::zeros());
        assert!((f.velocity_sigma_mps() - 5.0).abs() < 1e-12);
        for i in 1..10 {
            f.observe(i as f64 / 30.0, Vector2::zeros(), 3.0, Motion::level(Vector2::zeros()));
        }
        let settled = f.velocity_sigma_mps();
        assert!(settled < 0.5, "{settled}");
        f.observe(3.0, Vector2::zeros(), 3.0, Motion::level(Vector2::zeros()));
        assert_eq!(f.updates(), 11);
        // After a 2.7 s gap the new observation cannot pin w as tightly as 30 Hz did.
        assert!(f.velocity_sigma_mps() > 0.0);
    }

    #[test]
    fn a_velocity_change_is_followed_within_a_second() {
        // The bias of an autopilot's velocity estimate steps by 0.4 m/s (as PX4 SIH's did in a
        // 1.4 m/s descent): the drone's odometry drifts by it, the target seems to move.
        let mut f = BoatFilter::start(params(), 0.0, Vector2::zeros(), 3.0, Motion::level(Vector2::zeros()), Vector2::zeros());
        let mut odo = 0.0;
        for i in 1..=60 {
            let t = i as f64 / 30.0;
            let v = if t > 1.0 { 0.4 } else { 0.0 };
            odo += v / 30.0;
            f.observe(t, Vector2::zeros(), 3.0, Motion::level(Vector2::new(odo, 0.0)));
        }
        assert!((f.velocity().x - 0.4).abs() < 0.08, "{:?}", f.velocity());
    }

    #[test]
    fn the_coupling_to_the_vertical_speed_is_learnt_in_a_descent_and_followed_at_once() {
        // A static boat; the autopilot's velocity estimate is off by 0.5 m/s per m/s of descent
        // along north and the drone flies it: its estimate (odometry) stands still, the truth
        // drifts south by 0.5 u, so the target seems to move north at 0.5 u. Hover 1 s, then
        // descend at 1, 0.4 and 1 m/s for 1.5 s each (a single step in u is as much a change of
        // the boat's speed as of the coupling: the filter splits it by their priors).
        let coupled = KalmanParams { velocity_noise: 1.0, coupling_sigma: 1.0, coupling_noise: 0.01, ..params() };
        let plain = KalmanParams { velocity_noise: 1.0, ..params() };
        let descent = |t: f64| match t {
            t if t <= 1.0 => 0.0,
            t if t <= 2.5 => 1.0,
            t if t <= 4.0 => 0.4,
            _ => 1.0,
        };
        let run = |params: KalmanParams| {
            let mut f = BoatFilter::start(params, 0.0, Vector2::zeros(), 3.0, Motion::level(Vector2::zeros()), Vector2::zeros());
            let mut rel = 0.0;
            for i in 1..=165 {
                let t = i as f64 / 30.0;
                let u = descent(t);
                rel += 0.5 * u / 30.0;
                let motion = Motion { odometry_m: Vector2::zeros(), vertical_mps: u };
                assert_eq!(f.observe(t, Vector2::new(rel, 0.0), 3.0, motion), Outcome::Accepted);
            }
            f
        };
        let f = run(coupled);
        assert!((f.velocity().x - 0.5).abs() < 0.02, "{:?}", f.velocity());
        assert!((f.coupling().x - 0.5).abs() < 0.1, "{:?}", f.coupling());
        assert!(f.coupling().y.abs() < 0.02, "{:?}", f.coupling());
        // The slower descent's w (0.1) before any observation has shown it.
        assert!((f.velocity_at(0.2).x - 0.1).abs() < 0.08, "{:?}", f.velocity_at(0.2));
        // Without the coupling state the filter can only wait for the drift.
        let g = run(plain);
        assert!((g.velocity().x - 0.5).abs() < 0.02, "{:?}", g.velocity());
        assert_eq!(g.velocity_at(0.2), g.velocity());
        assert_eq!(g.coupling(), Vector2::zeros());
    }
}
