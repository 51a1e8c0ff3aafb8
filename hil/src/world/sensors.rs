//! The LiDAR-Lite range sensor and the autopilot's attitude, velocity and position estimates,
//! sampled "now" from the true state (rates and latencies are the episode runner's business).
//! Each has its own seeded random stream.
//!
//! The estimates carry the errors of a GPS-aided EKF, as PX4 SIH's EKF2 showed against its own
//! ground truth (`scripts/ekf-bias.py` on its flight logs): the position wanders off the truth
//! (an Ornstein–Uhlenbeck error per axis, σ 0.03 m horizontally, τ 1.5 s); the velocity has
//! white noise (0.03 m/s) on a wandering bias (σ 0.27 m/s, a second-order process that changes
//! 0.149 m/s in 1 s), a fast part (σ 0.03 m/s, τ 0.2 s), a part that follows the vertical
//! speed (0.27–0.66 m/s per m/s, drawn per episode) and, near the ground, a vertical offset
//! (mean +0.06 m/s, drawn per episode); the attitude has white noise (0.2°) on wandering biases
//! (roll and pitch σ 1.2°, yaw σ 4.6°). Position and velocity then disagree: |Δpos/Δt − vel| rms
//! over 0.5 s windows ([`estimate_disagreement_rms`]) 0.43–0.44 m/s (test
//! `estimates_disagree_like_px4_ekf2`). The error processes advance with the time of each
//! sample (exact discretisation), so their statistics do not depend on the sample rate.

use super::boat::DeckState;
use super::config::{RangeConfig, TelemetryConfig};
use super::drone::DroneState;
use boatland::types::Attitude;
use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The true distance along the ray from `origin` in direction `dir` (unit) to the first surface
/// below: the deck (if the hit point lies on the deck rectangle) or the water plane z = 0.
/// `None` when the ray points away from both (upwards).
pub fn ray_distance(origin: &Vector3<f64>, dir: &Vector3<f64>, deck: &DeckState) -> Option<f64> {
    let n = deck.normal_ned();
    let denom = n.dot(dir);
    if denom < -1e-9 {
        let t = n.dot(&(deck.position_ned_m - origin)) / denom;
        if t >= 0.0 {
            let hit = deck.to_board(&(origin + dir * t));
            if deck.on_deck(hit.x, hit.y) {
                return Some(t);
            }
        }
    }
    if dir.z > 1e-9 {
        let t = -origin.z / dir.z;
        if t >= 0.0 {
            return Some(t);
        }
    }
    None
}

/// The LiDAR-Lite v3 looking along body z.
#[derive(Debug, Clone)]
pub struct RangeSensor {
    cfg: RangeConfig,
    offset: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl RangeSensor {
    pub fn new(cfg: &RangeConfig, rng: ChaCha8Rng) -> RangeSensor {
        RangeSensor { cfg: *cfg, offset: Vector3::from(cfg.offset_body_m), rng }
    }

    /// A reading for the drone at `p`, `r` above `deck`: the true distance plus uniform noise in
    /// ±`noise_half_width_m`, rounded to `quantisation_m`; `None` outside `min_m..=max_m` or when
    /// nothing is below. One noise draw per call, hit or not, so the stream does not depend on
    /// the geometry.
    pub fn sample(&mut self, p: &Vector3<f64>, r: &Matrix3<f64>, deck: &DeckState) -> Option<f64> {
        self.sample_unclipped(p, r, deck).filter(|d| *d >= self.cfg.min_m && *d <= self.cfg.max_m)
    }

    /// [`Self::sample`] before the `min_m..=max_m` limits (the same draw): `None` only when
    /// nothing is below. The mock autopilot reports a reading under the minimum as 0 cm.
    pub fn sample_unclipped(&mut self, p: &Vector3<f64>, r: &Matrix3<f64>, deck: &DeckState) -> Option<f64> {
        let u: f64 = self.rng.gen();
        let origin = p + r * self.offset;
        let dir = Vector3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]);
        let d = ray_distance(&origin, &dir, deck)? + (2.0 * u - 1.0) * self.cfg.noise_half_width_m;
        let q = self.cfg.quantisation_m;
        Some(if q > 0.0 { (d / q).round() * q } else { d })
    }
}

/// Attitude telemetry with Gaussian noise; position and velocity estimates with an EKF's errors.
#[derive(Debug, Clone)]
pub struct Telemetry {
    att_sigma: f64,
    rate_sigma: f64,
    vel_sigma: f64,
    rng_attitude: ChaCha8Rng,
    rng_velocity: ChaCha8Rng,
    errors: EstimateErrors,
}

/// The slowly wandering errors of the position estimate, the velocity estimate's bias and the
/// attitude estimate's biases.
///
/// The position error and the velocity bias's fast part are Ornstein–Uhlenbeck processes per
/// axis ([`Ou3`]). The velocity and attitude
/// biases are critically damped second-order Gauss–Markov processes per axis ([`Gm2`]): smooth
/// over a tenth of a second, wandering over seconds, which is how PX4 SIH's EKF2 errors moved
/// against its ground truth (see [`bias_increment_sigma_mps`]).
#[derive(Debug, Clone)]
struct EstimateErrors {
    /// The position error per NED axis, m.
    position: Ou3,
    /// The velocity bias per NED axis, m/s.
    bias: [Gm2; 3],
    /// The attitude biases: roll, pitch, yaw, rad.
    attitude: [Gm2; 3],
    /// The velocity bias's fast part per NED axis, m/s.
    fast: Ou3,
    /// The horizontal velocity error per m/s of (low-passed) vertical speed, NED north/east.
    vertical_coupling: [f64; 2],
    vertical_lag_s: f64,
    /// The true vertical speed low-passed over `vertical_lag_s`, m/s (NED, down positive).
    vertical_speed_mps: f64,
    /// The vertical velocity's offset near the ground (`telemetry.velocity_bias_ground_*`), m/s,
    /// and the height below which it is whole, m.
    ground_offset_mps: f64,
    ground_height_m: f64,
    /// The drone's true height above the surface under it, m (unknown: far up).
    height_m: f64,
    /// Time the errors were last advanced to, s.
    time_s: f64,
    rng: ChaCha8Rng,
}

/// An Ornstein–Uhlenbeck process per NED axis (`x' = -x/τ + noise`) of stationary σ `sigma`
/// per axis, advanced exactly for any step.
#[derive(Debug, Clone, Copy)]
struct Ou3 {
    sigma: Vector3<f64>,
    tau: f64,
    x: Vector3<f64>,
}

impl Ou3 {
    /// Drawn from the stationary distribution (the EKF has been running since boot).
    fn new(sigma: Vector3<f64>, tau: f64, rng: &mut ChaCha8Rng) -> Self {
        Self { sigma, tau, x: sigma.map(|s| s * rng.sample::<f64, _>(StandardNormal)) }
    }

    /// The decay and the noise gain of a step of `dt`: `x ← a x + k σ n`.
    fn gains(&self, dt: f64) -> (f64, f64) {
        let a = (-dt / self.tau).exp();
        (a, (1.0 - a * a).sqrt())
    }

    /// Advances axis `i` with the step's `gains` and one standard normal draw.
    fn advance_axis(&mut self, i: usize, (a, k): (f64, f64), n: f64) {
        self.x[i] = a * self.x[i] + k * self.sigma[i] * n;
    }
}

/// A critically damped second-order Gauss–Markov process (`x'' = -2ω x' - ω² x + q w`) of
/// stationary σ `sigma`: smooth over short times, wandering over `1/ω`. Advanced exactly for any
/// step (transition matrix, and the noise whose covariance keeps it stationary).
#[derive(Debug, Clone, Copy)]
struct Gm2 {
    sigma: f64,
    omega: f64,
    x: f64,
    rate: f64,
}

impl Gm2 {
    /// Drawn from the stationary distribution (the value and its rate are independent, the
    /// rate's σ is ω σ).
    fn new(sigma: f64, omega: f64, rng: &mut ChaCha8Rng) -> Self {
        let x = sigma * rng.sample::<f64, _>(StandardNormal);
        let rate = omega * sigma * rng.sample::<f64, _>(StandardNormal);
        Self { sigma, omega, x, rate }
    }

    /// Advances by `dt` (> 0) with two standard normal draws.
    fn advance(&mut self, dt: f64, n1: f64, n2: f64) {
        // Φ = e^(−ωt) [[1 + ωt, t], [−ω²t, 1 − ωt]]; P∞ = diag(σ², ω²σ²); Q = P∞ − Φ P∞ Φᵀ.
        let w = self.omega;
        let e = (-w * dt).exp();
        let phi = [[e * (1.0 + w * dt), e * dt], [-e * w * w * dt, e * (1.0 - w * dt)]];
        let (s2, r2) = (self.sigma * self.sigma, (w * self.sigma).powi(2));
        let q11 = s2 - (phi[0][0].powi(2) * s2 + phi[0][1].powi(2) * r2);
        let q12 = -(phi[0][0] * phi[1][0] * s2 + phi[0][1] * phi[1][1] * r2);
        let q22 = r2 - (phi[1][0].powi(2) * s2 + phi[1][1].powi(2) * r2);
        let l11 = q11.max(0.0).sqrt();
        let l21 = if l11 > 1e-15 { q12 / l11 } else { 0.0 };
        let l22 = (q22 - l21 * l21).max(0.0).sqrt();
        let (x, r) = (self.x, self.rate);
        self.x = phi[0][0] * x + phi[0][1] * r + l11 * n1;
        self.rate = phi[1][0] * x + phi[1][1] * r + l21 * n1 + l22 * n2;
    }
}

/// The σ of the velocity bias's change over `dt_s` (per axis, m/s) for stationary σ `sigma` and
/// natural frequency `omega`: `sqrt(2σ²(1 − (1 + ωΔ) e^(−ωΔ)))`, the structure function of the
/// critically damped process. PX4 SIH (24 flights of `px4-flights`, `vehicle_local_position`
/// against `vehicle_local_position_groundtruth` in its own flight logs, airborne samples, both
/// horizontal axes; `scripts/ekf-bias.py`): on the campaign of 2026-12-21 rms 0.274 m/s, changes
/// 0.031 / 0.056 / 0.090 / 0.149 / 0.235 m/s over 0.1 / 0.25 / 0.5 / 1 / 2 s; this model with σ
/// 0.27 and ω 0.69 rad/s gives 0.018 / 0.044 / 0.083 / 0.149 / 0.242 (smoother than PX4 below
/// 0.25 s, where the drone's own lag filters it anyway, and the fast part adds to it).
pub fn bias_increment_sigma_mps(sigma: f64, omega: f64, dt_s: f64) -> f64 {
    let x = omega * dt_s;
    (2.0 * sigma * sigma * (1.0 - (1.0 + x) * (-x).exp())).max(0.0).sqrt()
}

impl EstimateErrors {
    fn new(cfg: &TelemetryConfig, mut rng: ChaCha8Rng) -> Self {
        let h = cfg.position_error_sigma_m;
        let b = cfg.velocity_bias_sigma_mps;
        let w = cfg.velocity_bias_frequency_radps;
        let position = Ou3::new(Vector3::new(h, h, cfg.position_error_vertical_sigma_m), cfg.position_error_time_constant_s, &mut rng);
        let bias = [Gm2::new(b, w, &mut rng), Gm2::new(b, w, &mut rng), Gm2::new(0.5 * b, w, &mut rng)];
        let (rp, rpw) = (cfg.attitude_bias_sigma_deg.to_radians(), cfg.attitude_bias_frequency_radps);
        let (y, yw) = (cfg.yaw_bias_sigma_deg.to_radians(), cfg.yaw_bias_frequency_radps);
        let attitude = [Gm2::new(rp, rpw, &mut rng), Gm2::new(rp, rpw, &mut rng), Gm2::new(y, yw, &mut rng)];
        let (s, c) = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI).sin_cos();
        let f = cfg.velocity_bias_fast_sigma_mps;
        let fast = Ou3::new(Vector3::new(f, f, 0.5 * f), cfg.velocity_bias_fast_time_constant_s, &mut rng);
        let (k_lo, k_hi) = (cfg.velocity_bias_vertical_coupling, cfg.velocity_bias_vertical_coupling_max);
        let k = if k_hi > k_lo { rng.gen_range(k_lo..=k_hi) } else { k_lo };
        let (g_min, g_mean) = (cfg.velocity_bias_ground_min_mps, cfg.velocity_bias_ground_mean_mps);
        let ground_offset_mps = (g_min + (g_mean - g_min) * rng.sample::<f64, _>(rand_distr::Exp1)).min(cfg.velocity_bias_ground_max_mps);
        Self {
            position,
            fast,
            bias,
            attitude,
            vertical_coupling: [k * c, k * s],
            vertical_lag_s: cfg.velocity_bias_vertical_lag_s,
            vertical_speed_mps: 0.0,
            ground_offset_mps,
            ground_height_m: cfg.velocity_bias_ground_height_m,
            height_m: f64::INFINITY,
            time_s: 0.0,
            rng,
        }
    }

    fn bias_mps(&self) -> Vector3<f64> {
        let [cn, ce] = self.vertical_coupling;
        let vz = self.vertical_speed_mps;
        let f = self.fast.x;
        Vector3::new(self.bias[0].x + cn * vz + f.x, self.bias[1].x + ce * vz + f.y, self.bias[2].x + f.z + self.ground_offset())
    }

    /// The vertical offset near the ground at the current height: whole up to
    /// `ground_height_m`, fading linearly to 0 at twice that.
    fn ground_offset(&self) -> f64 {
        let (h, h0) = (self.height_m, self.ground_height_m);
        let share = if !(h > h0) {
            1.0
        } else if h >= 2.0 * h0 {
            0.0
        } else {
            2.0 - h / h0
        };
        self.ground_offset_mps * share
    }

    /// Low-passes the true vertical speed (first order, exact for the step).
    fn follow_vertical(&mut self, vz_mps: f64, height_m: f64, dt_s: f64) {
        if !height_m.is_nan() {
            self.height_m = height_m;
        }
        if !(vz_mps.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let a = if self.vertical_lag_s > 0.0 { 1.0 - (-dt_s / self.vertical_lag_s).exp() } else { 1.0 };
        self.vertical_speed_mps += a * (vz_mps - self.vertical_speed_mps);
    }

    /// Advances both processes to `t_s` (no-op unless later than the last call), exactly for
    /// any step: the state moves by the processes' transition matrices and gains the noise whose
    /// covariance keeps them stationary (`Q = P∞ − Φ P∞ Φᵀ`).
    fn advance(&mut self, t_s: f64) {
        let dt = t_s - self.time_s;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        self.time_s = t_s;
        let (gp, gf) = (self.position.gains(dt), self.fast.gains(dt));
        for i in 0..3 {
            let n: [f64; 6] = std::array::from_fn(|_| self.rng.sample(StandardNormal));
            self.position.advance_axis(i, gp, n[0]);
            self.bias[i].advance(dt, n[1], n[2]);
            self.attitude[i].advance(dt, n[3], n[4]);
            self.fast.advance_axis(i, gf, n[5]);
        }
    }
}

impl Telemetry {
    /// Attitude noise from `rng_attitude`, the velocity's white noise from `rng_velocity`, the
    /// estimates' wandering errors from `rng_estimate`.
    pub fn new(cfg: &TelemetryConfig, rng_attitude: ChaCha8Rng, rng_velocity: ChaCha8Rng, rng_estimate: ChaCha8Rng) -> Telemetry {
        Telemetry {
            att_sigma: cfg.attitude_noise_sigma_deg.to_radians(),
            rate_sigma: cfg.rate_noise_sigma_degps.to_radians(),
            vel_sigma: cfg.velocity_noise_sigma_mps,
            rng_attitude,
            rng_velocity,
            errors: EstimateErrors::new(cfg, rng_estimate),
        }
    }

    /// The position estimate at `t_s` for the true state `s`: truth + the wandering error.
    pub fn position(&mut self, s: &DroneState, t_s: f64) -> Vector3<f64> {
        self.errors.advance(t_s);
        s.position_ned_m + self.errors.position.x
    }

    /// Follows the drone's true vertical speed (NED, m/s) over a physics step of `dt_s`, for the
    /// velocity estimate's vertical coupling (`telemetry.velocity_bias_vertical_coupling`), and
    /// its true height above the surface under it (m; NaN keeps the last), for the vertical
    /// offset near the ground (`telemetry.velocity_bias_ground_*`).
    pub fn follow_vertical(&mut self, vz_mps: f64, height_m: f64, dt_s: f64) {
        self.errors.follow_vertical(vz_mps, height_m, dt_s);
    }

    /// The velocity estimate's bias at `t_s` (the estimate minus the truth, without its white
    /// noise), m/s: what an autopilot flying its estimate is off by.
    pub fn velocity_bias(&mut self, t_s: f64) -> Vector3<f64> {
        self.errors.advance(t_s);
        self.errors.bias_mps()
    }

    /// The velocity estimate at `t_s` without its white noise (truth + bias): what an EKF's
    /// smoother outputs (`GLOBAL_POSITION_INT`'s velocity).
    pub fn velocity_smooth(&mut self, s: &DroneState, t_s: f64) -> Vector3<f64> {
        self.errors.advance(t_s);
        s.velocity_ned_mps + self.errors.bias_mps()
    }

    /// The attitude estimate at `t_s`: the truth + the wandering biases + white noise on the
    /// angles, white noise on the rates (yaw wrapped to ±pi).
    pub fn attitude(&mut self, s: &DroneState, t_s: f64) -> Attitude {
        self.errors.advance(t_s);
        let bias = [self.errors.attitude[0].x, self.errors.attitude[1].x, self.errors.attitude[2].x];
        let a = &s.attitude;
        let mut n = [0.0f64; 6];
        for x in &mut n {
            *x = self.rng_attitude.sample(StandardNormal);
        }
        Attitude {
            roll_rad: a.roll_rad + bias[0] + self.att_sigma * n[0],
            pitch_rad: a.pitch_rad + bias[1] + self.att_sigma * n[1],
            yaw_rad: boatland::geometry::wrap_pi(a.yaw_rad + bias[2] + self.att_sigma * n[2]),
            roll_rate_radps: a.roll_rate_radps + self.rate_sigma * n[3],
            pitch_rate_radps: a.pitch_rate_radps + self.rate_sigma * n[4],
            yaw_rate_radps: a.yaw_rate_radps + self.rate_sigma * n[5],
        }
    }

    /// The velocity estimate at `t_s`: truth + the wandering bias + white noise on each
    /// component.
    pub fn velocity(&mut self, s: &DroneState, t_s: f64) -> Vector3<f64> {
        let n = Vector3::new(
            self.rng_velocity.sample::<f64, _>(StandardNormal),
            self.rng_velocity.sample::<f64, _>(StandardNormal),
            self.rng_velocity.sample::<f64, _>(StandardNormal),
        );
        self.velocity_smooth(s, t_s) + n * self.vel_sigma
    }
}

/// The statistic AUTOPILOTS.md measured on PX4 SIH's `LOCAL_POSITION_NED`: over windows of
/// 0.5 s, the norm of (position change / 0.5 s − the window's mean velocity estimate, by the
/// trapezoid rule), rms over all windows (one starting at every sample). Measured on `cfg`'s
/// estimate model, sampled at `velocity_rate_hz` for `duration_s` of a drone cruising at
/// (3, -2, 0.5) m/s (the truth cancels: Δpos/Δt of the truth is its velocity), seed `seed`.
pub fn estimate_disagreement_rms(cfg: &TelemetryConfig, seed: u64, duration_s: f64) -> f64 {
    use rand::SeedableRng;
    let mut t = Telemetry::new(cfg, ChaCha8Rng::seed_from_u64(seed), ChaCha8Rng::seed_from_u64(seed ^ 1), ChaCha8Rng::seed_from_u64(seed ^ 2));
    let v_true = Vector3::new(3.0, -2.0, 0.5);
    let mut s = DroneState {
        position_ned_m: Vector3::zeros(),
        velocity_ned_mps: v_true,
        acceleration_ned_mps2: Vector3::zeros(),
        rotation_ned_body: Matrix3::identity(),
        attitude: Attitude::default(),
        thrust_mps2: 9.81,
        landed: false,
    };
    let dt = 1.0 / cfg.velocity_rate_hz;
    let n = (duration_s / dt) as usize;
    let mut samples = Vec::with_capacity(n);
    for k in 0..n {
        let time = k as f64 * dt;
        s.position_ned_m = v_true * time;
        samples.push((t.position(&s, time), t.velocity(&s, time)));
    }
    disagreement_rms(&samples, dt, 0.5)
}

/// [`estimate_disagreement_rms`]'s statistic on `(position, velocity)` samples `dt_s` apart,
/// windows of `window_s`.
pub fn disagreement_rms(samples: &[(Vector3<f64>, Vector3<f64>)], dt_s: f64, window_s: f64) -> f64 {
    let w = ((window_s / dt_s).round() as usize).max(1);
    let span = w as f64 * dt_s;
    let (mut sum2, mut count) = (0.0, 0usize);
    for k in 0..samples.len().saturating_sub(w) {
        let dp = (samples[k + w].0 - samples[k].0) / span;
        let mut v = (samples[k].1 + samples[k + w].1) * 0.5;
        for s in &samples[k + 1..k + w] {
            v += s.1;
        }
        let v = v / w as f64;
        sum2 += (dp - v).norm_squared();
        count += 1;
    }
    (sum2 / count.max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::boat::Boat;
    use crate::world::config::{BoatConfig, WavesConfig};
    use rand::SeedableRng;

    /// A drone hovering level at the origin.
    fn at_rest() -> DroneState {
        DroneState {
            position_ned_m: Vector3::zeros(),
            velocity_ned_mps: Vector3::zeros(),
            acceleration_ned_mps2: Vector3::zeros(),
            rotation_ned_body: Matrix3::identity(),
            attitude: Attitude::default(),
            thrust_mps2: 9.81,
            landed: false,
        }
    }

    fn deck() -> DeckState {
        Boat::new(&BoatConfig::default(), &WavesConfig { calm: true, ..Default::default() }, &mut ChaCha8Rng::seed_from_u64(0)).deck(0.0)
    }

    #[test]
    fn range_reads_the_deck_within_noise_in_centimetre_steps() {
        let d = deck();
        let cfg = RangeConfig::default();
        let mut s = RangeSensor::new(&cfg, ChaCha8Rng::seed_from_u64(1));
        let r = Matrix3::identity();
        let height = 3.0; // centre of mass above the deck
        let p = Vector3::new(0.2, -0.1, -1.25 - height);
        let truth = height - cfg.offset_body_m[2];
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..2000 {
            let x = s.sample(&p, &r, &d).unwrap();
            assert!((x - truth).abs() <= 0.025 + 0.005 + 1e-9, "{x}");
            assert!(((x / 0.01).round() * 0.01 - x).abs() < 1e-9);
            lo = lo.min(x);
            hi = hi.max(x);
        }
        assert!(hi - lo >= 0.04, "noise spread {lo}..{hi}");
    }

    #[test]
    fn range_beside_the_deck_reads_the_water_and_limits_give_none() {
        let d = deck();
        let cfg = RangeConfig { noise_half_width_m: 0.0, ..RangeConfig::default() };
        let mut s = RangeSensor::new(&cfg, ChaCha8Rng::seed_from_u64(1));
        let r = Matrix3::identity();
        let x = s.sample(&Vector3::new(0.0, 1.0, -4.0), &r, &d).unwrap();
        assert!((x - (4.0 - 0.05)).abs() < 1e-9, "{x}");
        // Too close, too far, pointing up.
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -1.25 - 0.09), &r, &d), None);
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -60.0), &r, &d), None);
        let upside_down = boatland::geometry::rot_x(std::f64::consts::PI);
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -4.0), &upside_down, &d), None);
        // Tilted 30 degrees: the slant range to the deck.
        let tilt = boatland::geometry::rot_x(30f64.to_radians());
        let x = s.sample(&Vector3::new(0.0, 0.0, -1.25 - 1.0), &tilt, &d).unwrap();
        assert!((x - ((1.0 - 0.05 * 30f64.to_radians().cos()) / 30f64.to_radians().cos())).abs() < 0.006, "{x}");
    }

    #[test]
    fn telemetry_noise_statistics() {
        let quiet = TelemetryConfig { velocity_bias_sigma_mps: 0.0, attitude_bias_sigma_deg: 0.0, yaw_bias_sigma_deg: 0.0, ..TelemetryConfig::default() };
        let mut t = Telemetry::new(&quiet, ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(4));
        let s = DroneState {
            position_ned_m: Vector3::zeros(),
            velocity_ned_mps: Vector3::new(1.0, 2.0, 0.5),
            acceleration_ned_mps2: Vector3::zeros(),
            rotation_ned_body: Matrix3::identity(),
            attitude: Attitude { roll_rad: 0.1, ..Attitude::default() },
            thrust_mps2: 9.81,
            landed: false,
        };
        let n = 20_000;
        let (mut sr, mut sr2, mut sv2) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let a = t.attitude(&s, 0.0);
            sr += a.roll_rad - 0.1;
            sr2 += (a.roll_rad - 0.1).powi(2);
            sv2 += (t.velocity(&s, 0.0).x - 1.0).powi(2);
        }
        let nf = n as f64;
        assert!((sr / nf).abs() < 1e-4);
        assert!(((sr2 / nf).sqrt().to_degrees() - 0.2).abs() < 0.005);
        assert!(((sv2 / nf).sqrt() - 0.03).abs() < 0.001);
    }

    #[test]
    fn velocity_bias_wanders_like_px4_sih() {
        // The simulated bias against the closed form, at the mock's 30 Hz and with uneven steps:
        // stationary σ, and its change over 0.1 / 1 / 2 s (PX4 SIH: 0.029 / 0.138 / 0.224). The
        // wandering part alone here; the fast part below.
        let cfg = TelemetryConfig { velocity_bias_fast_sigma_mps: 0.0, ..TelemetryConfig::default() };
        let (sigma, omega) = (cfg.velocity_bias_sigma_mps, cfg.velocity_bias_frequency_radps);
        for uneven in [false, true] {
            let mut t = Telemetry::new(&cfg, ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(10));
            let mut jitter = ChaCha8Rng::seed_from_u64(11);
            let (mut time, mut xs) = (0.0, Vec::new());
            while time < 4000.0 {
                xs.push((time, t.velocity_bias(time).x));
                time += if uneven { jitter.gen_range(0.005..0.06) } else { 1.0 / 30.0 };
            }
            let var = xs.iter().map(|x| x.1 * x.1).sum::<f64>() / xs.len() as f64;
            assert!((var.sqrt() - sigma).abs() < 0.1 * sigma, "σ {}", var.sqrt());
            for lag in [0.1, 1.0, 2.0] {
                // Pairs at least `lag` apart; the closed form at each pair's actual lag.
                let (mut j, mut sum2, mut want2, mut n) = (0, 0.0, 0.0, 0);
                for i in 0..xs.len() {
                    while j < xs.len() && xs[j].0 < xs[i].0 + lag {
                        j += 1;
                    }
                    if j == xs.len() {
                        break;
                    }
                    sum2 += (xs[j].1 - xs[i].1).powi(2);
                    want2 += bias_increment_sigma_mps(sigma, omega, xs[j].0 - xs[i].0).powi(2);
                    n += 1;
                }
                let (got, want) = ((sum2 / n as f64).sqrt(), (want2 / n as f64).sqrt());
                assert!((got - want).abs() < 0.12 * want, "lag {lag} s: {got} against {want} (uneven {uneven})");
            }
        }
        let one_s = bias_increment_sigma_mps(sigma, omega, 1.0);
        assert!((0.13..0.16).contains(&one_s), "{one_s}");
        // The fast part alone: an Ornstein–Uhlenbeck process, σ 0.03, changing by
        // σ sqrt(2 (1 - e^(-lag/τ))) over a lag (0.027 m/s over 0.1 s with τ 0.2 s).
        let d = TelemetryConfig::default();
        let (f, tau) = (d.velocity_bias_fast_sigma_mps, d.velocity_bias_fast_time_constant_s);
        let fast = TelemetryConfig { velocity_bias_sigma_mps: 0.0, ..d };
        let mut t = Telemetry::new(&fast, ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(12));
        let xs: Vec<f64> = (0..60_000).map(|k| t.velocity_bias(k as f64 / 30.0).x).collect();
        let rms = |v: &mut dyn Iterator<Item = f64>| {
            let (s, n) = v.fold((0.0, 0), |(s, n), x| (s + x * x, n + 1));
            (s / n as f64).sqrt()
        };
        let sd = rms(&mut xs.iter().copied());
        assert!((sd - f).abs() < 0.1 * f, "fast σ {sd}");
        let want = f * (2.0 * (1.0 - (-0.1f64 / tau).exp())).sqrt();
        let got = rms(&mut xs.windows(4).map(|w| w[3] - w[0])); // 3 samples at 30 Hz: 0.1 s
        assert!((got - want).abs() < 0.1 * want, "fast change over 0.1 s {got} against {want}");
    }

    #[test]
    fn attitude_bias_wanders_like_px4_sih() {
        // Roll's bias against the closed form: σ 1.2°, and its change over 1 and 5 s (PX4 SIH's
        // roll 0.68° and 1.73°, pitch 0.35° and 0.89°; the model sits between them).
        let cfg = TelemetryConfig { attitude_noise_sigma_deg: 0.0, ..TelemetryConfig::default() };
        let mut t = Telemetry::new(&cfg, ChaCha8Rng::seed_from_u64(12), ChaCha8Rng::seed_from_u64(13), ChaCha8Rng::seed_from_u64(14));
        let s = at_rest();
        let dt = 0.02;
        let xs: Vec<(f64, f64)> = (0..400_000)
            .map(|k| {
                let a = t.attitude(&s, k as f64 * dt);
                (a.roll_rad.to_degrees(), a.yaw_rad.to_degrees())
            })
            .collect();
        let rms = |f: &dyn Fn(&(f64, f64)) -> f64| (xs.iter().map(|x| f(x).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        assert!((rms(&|x| x.0) - 1.2).abs() < 0.15, "roll σ {}", rms(&|x| x.0));
        assert!((rms(&|x| x.1) - 4.6).abs() < 0.8, "yaw σ {}", rms(&|x| x.1));
        for lag_s in [1.0, 5.0] {
            let k = (lag_s / dt) as usize;
            let got = (xs.windows(k + 1).map(|w| (w[k].0 - w[0].0).powi(2)).sum::<f64>() / (xs.len() - k) as f64).sqrt();
            let want = bias_increment_sigma_mps(1.2, cfg.attitude_bias_frequency_radps, lag_s);
            assert!((got - want).abs() < 0.15 * want, "roll change over {lag_s} s: {got} against {want}");
        }
    }

    #[test]
    fn estimates_disagree_like_px4_ekf2() {
        // PX4 SIH: |Δpos/Δt − vel| rms over 0.5 s windows 0.25–0.29 m/s over MAVLink in hovers
        // (AUTOPILOTS.md); in the 24 landing flights' own logs 0.213 m/s per horizontal axis
        // (0.30 horizontally, more with the vertical; `scripts/ekf-bias.py`). Mostly the
        // velocity's bias (the position follows the GPS). The world's is harder than both
        // (0.43–0.44 with the velocity bias σ 0.27 of the campaign of 2026-12-21, 0.37–0.38 with
        // σ 0.23 before).
        let cfg = TelemetryConfig::default();
        let stats: Vec<f64> = (1..=4).map(|seed| estimate_disagreement_rms(&cfg, seed, 600.0)).collect();
        eprintln!("|dpos/dt - vel| rms over 0.5 s: {stats:.3?}");
        assert!(stats.iter().all(|&x| (0.38..=0.48).contains(&x)), "{stats:?}");
        // The same at the mock's 30 Hz and at 10 Hz (the errors advance with time, not samples).
        let slow = TelemetryConfig { velocity_rate_hz: 10.0, ..cfg };
        let x = estimate_disagreement_rms(&slow, 1, 600.0);
        assert!((x - stats[0]).abs() < 0.03, "10 Hz: {x}");
        // Without the errors the estimates agree (the statistic sees only the white noise).
        let exact = TelemetryConfig { position_error_sigma_m: 0.0, position_error_vertical_sigma_m: 0.0, velocity_bias_sigma_mps: 0.0, velocity_bias_fast_sigma_mps: 0.0, ..cfg };
        assert!(estimate_disagreement_rms(&exact, 1, 100.0) < 0.02);
        // The wander is slow: over 0.1 s the position error moves little, over 10 s it decorrelates.
        let mut t = Telemetry::new(&cfg, ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(6), ChaCha8Rng::seed_from_u64(7));
        let s = at_rest();
        let (mut d_short, mut e2, n) = (0.0, 0.0, 20_000);
        for k in 0..n {
            let a = t.position(&s, k as f64 * 10.0);
            let b = t.position(&s, k as f64 * 10.0 + 0.1);
            d_short += (b - a).x.powi(2);
            e2 += a.x * a.x;
        }
        let sigma = (e2 / n as f64).sqrt();
        assert!((sigma - cfg.position_error_sigma_m).abs() < 0.1 * cfg.position_error_sigma_m, "sigma {sigma}");
        assert!((d_short / n as f64).sqrt() < 0.5 * sigma, "{}", (d_short / n as f64).sqrt());
    }

    #[test]
    fn the_velocity_estimate_swings_with_the_vertical_speed_like_px4_sih() {
        // Only the vertical coupling at its smallest size (no wander, no fast part, no spread, no
        // ground offset): a 1.4 m/s descent moves the horizontal bias by 0.27 * 1.4 m/s after the 0.5 s low-pass has settled, along a direction of the seed's,
        // and it relaxes again once the drone stops; the vertical axis is untouched.
        let d = TelemetryConfig::default();
        let cfg = TelemetryConfig {
            velocity_bias_sigma_mps: 0.0,
            velocity_bias_fast_sigma_mps: 0.0,
            velocity_bias_vertical_coupling_max: d.velocity_bias_vertical_coupling,
            velocity_bias_ground_mean_mps: 0.0,
            velocity_bias_ground_min_mps: 0.0,
            ..d
        };
        let k = cfg.velocity_bias_vertical_coupling;
        let mut directions = Vec::new();
        for seed in [1, 2] {
            let mut t = Telemetry::new(&cfg, ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(seed));
            let dt = 0.005;
            let mut time = 0.0;
            let mut step = |t: &mut Telemetry, vz: f64, secs: f64| {
                for _ in 0..(secs / dt).round() as usize {
                    t.follow_vertical(vz, f64::INFINITY, dt);
                    time += dt;
                }
                t.velocity_bias(time)
            };
            let half = step(&mut t, 1.4, 0.5);
            let settled = step(&mut t, 1.4, 3.0);
            let h = |b: Vector3<f64>| b.x.hypot(b.y);
            assert!((h(half) - k * 1.4 * (1.0 - (-1.0f64).exp())).abs() < 1e-3, "{half:?}");
            assert!((h(settled) - k * 1.4).abs() < 1e-3, "{settled:?}");
            assert_eq!(settled.z, 0.0);
            directions.push(settled.y.atan2(settled.x));
            let stopped = step(&mut t, 0.0, 3.0);
            assert!(h(stopped) < 0.01 * h(settled), "{stopped:?}");
        }
        assert!((directions[0] - directions[1]).abs() > 0.1, "the direction is drawn per seed: {directions:?}");
        // Without the coupling the vertical speed does nothing.
        let none = TelemetryConfig { velocity_bias_vertical_coupling: 0.0, velocity_bias_vertical_coupling_max: 0.0, ..cfg };
        let mut t = Telemetry::new(&none, ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(3));
        for _ in 0..400 {
            t.follow_vertical(1.4, f64::INFINITY, 0.005);
        }
        assert_eq!(t.velocity_bias(2.0), Vector3::zeros());
    }

    #[test]
    fn the_coupling_size_and_the_ground_offset_are_drawn_per_episode_as_px4_sih_flew() {
        // Only the coupling and the ground offset: the coupling's size over 400 episodes spans the
        // configured range uniformly; the vertical offset is whole low down, gone high up, and its
        // mean over the episodes is the configured one.
        let d = TelemetryConfig::default();
        let cfg = TelemetryConfig { velocity_bias_sigma_mps: 0.0, velocity_bias_fast_sigma_mps: 0.0, ..d };
        let (mut sizes, mut low, mut high) = (Vec::new(), Vec::new(), Vec::new());
        for seed in 0..400 {
            let mut t = Telemetry::new(&cfg, ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(seed));
            for _ in 0..1000 {
                t.follow_vertical(1.0, 0.5, 0.005);
            }
            let b = t.velocity_bias(5.0);
            sizes.push(b.x.hypot(b.y));
            low.push(b.z);
            t.follow_vertical(1.0, 1.5, 0.005);
            let mid = t.velocity_bias(5.0).z;
            assert!((mid - 0.5 * b.z).abs() < 1e-12, "half the offset at 1.5 m: {mid} vs {}", b.z);
            t.follow_vertical(1.0, 5.0, 0.005);
            high.push(t.velocity_bias(5.0).z);
        }
        let (lo, hi) = (d.velocity_bias_vertical_coupling, d.velocity_bias_vertical_coupling_max);
        assert!(sizes.iter().all(|&k| (lo - 1e-9..=hi + 1e-9).contains(&k)), "{lo}..{hi}");
        let below_mid = sizes.iter().filter(|&&k| k < 0.5 * (lo + hi)).count();
        assert!((160..240).contains(&below_mid), "uniform: {below_mid} of 400 below the middle");
        let mean = low.iter().sum::<f64>() / low.len() as f64;
        assert!((mean - d.velocity_bias_ground_mean_mps).abs() < 0.012, "mean {mean}");
        assert!(low.iter().all(|&z| z >= d.velocity_bias_ground_min_mps - 1e-12 && z <= d.velocity_bias_ground_max_mps + 1e-12), "{low:?}");
        let tail = low.iter().filter(|&&z| z > 0.26).count();
        assert!((3..=30).contains(&tail), "{tail} of 400 above +0.26 m/s");
        assert!(high.iter().all(|&z| z == 0.0), "no offset at 5 m");
    }
}
