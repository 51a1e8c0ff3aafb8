//! The controller core's configuration: typed, with units in the field names, validated at load.
//!
//! Every struct is `#[serde(default, deny_unknown_fields)]`: a partial TOML file fills the rest
//! with the defaults below, and a misspelt key is an error instead of a silently ignored line.
//! [`ControllerConfig::validate`] checks each field's range; its errors name the file, the dotted
//! key and what is wrong. The vision sections (`camera`, `mount`, `board`) reuse the types of
//! [`crate::vision`]; they default as a whole when absent, but a section that is present must be
//! complete (those types have no per-field defaults).
//!
//! This module reads a file only in [`ControllerConfig::load`]; everything else is pure.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::control::schedule::{ConstantSchedule, GainSchedule, Gains};
use crate::gains::GainsFile;
use crate::model::board::BoardLayout;
use crate::model::camera::{CameraModel, CameraMount};

/// Everything the controller core needs, in one file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Tick rate and the horizontal PID's limits.
    pub control: ControlConfig,
    /// The tanh descent profile (paper eq. 7).
    pub descent: DescentConfig,
    /// The Align-stage velocity ramp (paper eq. 8).
    pub ramp: RampConfig,
    /// The constant gain schedule's gains; a trained neural-network schedule replaces them when
    /// one is loaded. Default [`Gains::tuned_px4`] (kp 2.0, ki 1.0, kd 0.6, beta 2.15 s),
    /// designed for margin against PX4 SIH's measured velocity response and chosen with
    /// `boatland-sim eval` on the default world, whose drone follows that response; the paper's
    /// best PSO gains ([`Gains::paper`], kp 1.565, ki 0.121, kd 0.245) were found for the paper's
    /// Gazebo drone.
    pub gains: Gains,
    /// Which schedule flies when no `gains_file` is set: `"constant"` (default: `gains`, and
    /// this config's `descent.alpha`) or `"trained"` (the committed
    /// `config/gains/trained.toml`, compiled in, with its descent alpha; on the default world
    /// it lands 2 % wider than the constant gains on `paper-table` and 12 % closer on
    /// `adaptive-vs-constant`, see README).
    pub schedule: ScheduleKind,
    /// A trained gain schedule (`boatland-sim train`'s gains file, e.g.
    /// `config/gains/trained.toml`) to fly instead of the embedded one. Default none. A
    /// relative path is relative to the directory of the config file that names it. When set,
    /// the file's network gives Kp, Ki, Kd and beta at every tick from the height and the boat
    /// speed, and its trained `descent.alpha` replaces this config's; `gains` remain the
    /// fallback for a non-finite output. The file is read and checked at load: a missing or
    /// invalid file is a config error naming this key.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gains_file: Option<PathBuf>,
    /// Target and boat-velocity estimation.
    pub estimate: EstimateConfig,
    /// Explore / Align / Land rules and thresholds.
    pub mission: MissionConfig,
    /// Hard limits every setpoint is clamped to.
    pub limits: LimitsConfig,
    /// The downward range sensor.
    pub range: RangeConfig,
    /// Camera intrinsics and distortion.
    pub camera: CameraModel,
    /// Camera mount on the airframe.
    pub mount: CameraMount,
    /// The marker board on the deck.
    pub board: BoardLayout,
}

/// The controller's default schedule (`controller.schedule`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleKind {
    /// The embedded trained schedule (or `gains_file`'s).
    Trained,
    /// The constant `gains`.
    #[default]
    Constant,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            control: Default::default(),
            descent: Default::default(),
            ramp: Default::default(),
            gains: Gains::tuned_px4(),
            schedule: ScheduleKind::Constant,
            gains_file: None,
            estimate: Default::default(),
            mission: Default::default(),
            limits: Default::default(),
            range: Default::default(),
            camera: Default::default(),
            mount: Default::default(),
            board: Default::default(),
        }
    }
}

/// Tick rate and the horizontal PID's limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Control loop rate, Hz. Range 5..=200, default 20 (the paper's T = 0.05 s). The daemon
    /// and the simulator tick at this rate; the core uses `1/rate_hz` as T on the first tick
    /// after a reset, when no measured dt exists yet. Raising it tightens the loop but makes the
    /// derivative term noisier (it divides by T).
    pub rate_hz: f64,
    /// Smallest dt the PID and ramp accept, s. Range 0.001..=period, default 0.01. A measured
    /// tick dt below it is raised to it, so a burst of back-to-back ticks cannot blow up the
    /// derivative term. Lowering it lets jittery loops differentiate over shorter intervals.
    pub dt_min_s: f64,
    /// Largest dt the PID and ramp accept, s. Range period..=1, default 0.2. A longer gap (a
    /// stalled loop) is treated as this long, so one late tick cannot integrate or ramp a huge
    /// step. Raising it makes the controller trust long gaps more.
    pub dt_max_s: f64,
    /// Anti-windup limit of the PID's accumulated error `I_e` per axis, m·s. Range 0..=1000,
    /// default 30 (with Ki = 0.121 the integral term contributes at most 3.6 m/s). Our addition
    /// beyond the paper. Raising it lets the integrator alone carry a faster boat when the
    /// feed-forward is off, at the cost of longer overshoot after a target jump.
    pub integrator_limit_m_s: f64,
    /// The PID integrates only while the horizontal error is within this radius, m. Range
    /// 0..=100, default 0.5. Our addition (anti-windup): chasing a boat first seen at the edge of
    /// the image would otherwise charge the integrator (Ki 4) with metres of error. Raising it
    /// lets the integrator help from farther out.
    pub integrator_zone_m: f64,
    /// Limit of the PID's horizontal output (norm of x and y, direction kept), m/s. Range
    /// 0.1..=50, default 12. Our addition beyond the paper. The boat-velocity feed-forward is
    /// added after it and the sum is clamped again to `limits.max_horizontal_speed_mps`; lowering
    /// it makes the correction on top of the feed-forward gentler.
    pub output_limit_mps: f64,
    /// While the Align ramp holds the command back (by more than its deadband, in the direction
    /// of the error), the PID's integrator on that axis is not advanced. Default true. Our
    /// addition beyond the paper: with the boat-velocity feed-forward, an integrator charged
    /// during the ramp only overshoots and then takes many seconds to unwind (Ki is small).
    /// `false` is the paper's behaviour, where the integrator "proactively contributes" during
    /// the ramp (it has to learn the boat's speed when there is no feed-forward).
    pub ramp_holds_integrator: bool,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            dt_min_s: 0.01,
            dt_max_s: 0.2,
            integrator_limit_m_s: 30.0,
            integrator_zone_m: 0.5,
            output_limit_mps: 12.0,
            ramp_holds_integrator: true,
        }
    }
}

impl ControlConfig {
    /// The nominal control period T = 1/rate_hz, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// The tanh descent profile `v_z = v_max/2 (tanh(alpha h - 3) + 1) + v_min` (paper eq. 7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DescentConfig {
    /// `v_max`, the span of the descent speed, m/s (down). Range 0.05..=5, default 1.0 (1.5,
    /// PX4's MPC_Z_VEL_MAX_DN, until PX4 SIH's logs showed its horizontal velocity estimate
    /// moving by 0.2–0.3 m/s per m/s of vertical speed: a fast descent swings the bias the drone
    /// flies right over the deck). With `alpha` 2.5 and the Kalman boat filter, against 1.5 and
    /// 3.2 (400 runs, seed 1): `px4-sih` mean error 0.029 against 0.041 m, 90th percentile 0.062
    /// against 0.075, max 0.109 against 0.144; `px4-flights` (with the floor's gusts) 0.072
    /// against 0.081; at 7.2 s instead of 4.8 s of descent from 5 m (`descent`, where the error
    /// is the same 0.074 m). High up the drone
    /// descends at `v_max + v_min` (then clamped to `limits.max_down_speed_mps`). Raising it
    /// shortens the descent and raises the touchdown speed unless `alpha` is lowered too.
    pub v_max_mps: f64,
    /// `v_min`, the descent speed at the deck, m/s (down). Range 0..=1, default 0.2. Keeps the
    /// drone sinking onto the deck instead of hovering a few cm above it; raising it hits the deck
    /// harder. 0.15 until the world's near-ground velocity error (PX4 SIH's estimate descends
    /// +0.06 m/s faster than the drone below 1 m, so 0.15 commanded sank at ~0.09): on the
    /// `descent` / `px4-sih` / `paper-table` suites (20 runs per row, seed 1, world of
    /// 2026-12-21) 0.15 / 0.2 / 0.25 took 10.0 / 8.3 / 7.2 s from 5 m, with mean errors 0.066 /
    /// 0.067 / 0.068, 0.032 / 0.031 / 0.035 and 0.084 / 0.084 / 0.080 m; with
    /// `height_gain_per_s` 1 (the default) 0.2 took 8.0 s at 0.067, 0.027 and 0.086 m.
    pub v_min_mps: f64,
    /// `alpha`, the tanh's slope, 1/m. Range 0.01..=20, default 2.5 (the braking knee is at
    /// h = 3/alpha = 1.2 m; 3.2 until the estimate's vertical coupling, see `v_max_mps`; 1.5 and
    /// 2.0 landed about as close and slower). Raising it moves the knee lower: faster descent,
    /// later braking.
    /// Trained by PSO together with the descent gains.
    pub alpha: f64,
    /// Height-tracking gain of the descent, 1/s. Range 0..=10, default 1 (0 with a 0 integral:
    /// the paper's open profile, v_z from the measured height alone). Our addition: Land also
    /// integrates a reference height down the tanh profile from where it began, and adds this
    /// gain times (measured height − reference) to v_z: a drone that sinks slower than its
    /// estimate says (PX4 SIH near the ground, the world since 2026-12-21) is pulled down the
    /// profile in time. On that world (seed 1, 20 runs per row, v_min 0.2) 0 / 1 / 2 gave
    /// `px4-sih` mean errors of 0.031 / 0.027 / 0.028 m and touchdowns of 0.30 / 0.23 / 0.19 m/s;
    /// `paper-table` 0.084 / 0.086 / 0.092 m. (On the world before, without the near-ground
    /// error, 0.5–1 had touched down harder, 0.31–0.41 m/s against 0.17–0.19, and it was off.)
    pub height_gain_per_s: f64,
    /// Integral gain on the height above the reference once the reference has reached the deck,
    /// 1/s². Range 0..=10, default 0.5. The autopilot flies *its estimate* of v_z: PX4 SIH's
    /// EKF was seen 0.2–0.3 m/s off near the deck, so a commanded 0.16 m/s hovered 0.1–0.4 m above
    /// it for 7 s (under the bridge). The range measures the true height; when the profile would
    /// have landed and the drone has not, this adds descent until it does. Only towards descent.
    pub height_integral_per_s2: f64,
    /// Largest extra descent speed the integral may add, m/s. Range 0..=1, default 0.25 (so the
    /// touchdown stays far below the 1 m/s of a hard landing).
    pub height_integral_max_mps: f64,
    /// Below `mission.commit_height_m`, once the target has not been seen for
    /// `blind_after_s`, Land descends at least this fast, m/s (down). Range 0..=1.5, default
    /// 0.5; 0 disables. Our addition: the last decimetre is flown blind (the board leaves the
    /// view), on a prediction from the autopilot's velocity estimate, which on PX4 SIH changed
    /// by 0.3–0.5 m/s near the deck: at v_min 0.15 m/s that was 0.6 s of drift and a 0.24 m
    /// landing error on a still deck; at 0.5 m/s it is 0.2 s. Raising it lands harder.
    pub blind_drop_mps: f64,
    /// How long the target must be unseen below the commit height before the blind drop, s:
    /// since the last observation *arrived* (`TargetEstimate::target_unseen_s`), not since its
    /// capture, so a slow camera path is not taken for a lost board (with 90 ms of latency,
    /// about what the bridge's frames had on PX4 SIH, every observation was "older" than 0.1 s
    /// and Land dropped at 0.5 m/s while it still saw the board). Range 0..=2, default 0.1
    /// (three frames at 30 fps).
    pub blind_after_s: f64,
    /// The stall bound (our addition; `control::descent::StallBound`): Land never descends faster
    /// than a speed from which the autopilot, left without setpoints (the daemon frozen or
    /// killed, the link cut), still reaches the deck at most `stall_touchdown_mps`: it flies the
    /// last setpoint for `stall_time_s`, then its Hold brakes jerk-limited at `stall_jerk_mps3`.
    /// Default on. Measured on PX4 SIH (2026-12-22): the daemon frozen 1.6 m above the deck at
    /// 1.3 m/s down (the height tracking above the profile), PX4 took Hold 0.5 s later at 1.0 m
    /// and touched its ground at 1.13 m/s.
    pub stall_bound: bool,
    /// ... how long the autopilot flies the last setpoint before it brakes, s. Range 0..=5,
    /// default 0.95: `COM_OF_LOSS_T` as the daemon sets it (`link.offboard_loss_timeout_s`, 0.5),
    /// 0.15 for the last setpoint's age and the commander's check, and 0.3 for the descent's
    /// acceleration PX4's Hold starts from and must undo first (+1.2 m/s² measured, at 4 m/s³).
    /// `check-config` refuses a value below the link's loss timeout plus 0.15.
    pub stall_time_s: f64,
    /// ... the autopilot's braking jerk, m/s³. Range 0.5..=50, default 4 (`MPC_JERK_AUTO`).
    pub stall_jerk_mps3: f64,
    /// ... the deck speed the bound allows, m/s. Range 0.1..=1, default 0.8 (a touchdown above
    /// 1 m/s is a hard one).
    pub stall_touchdown_mps: f64,
}

impl Default for DescentConfig {
    fn default() -> Self {
        Self {
            v_max_mps: 1.0,
            v_min_mps: 0.2,
            alpha: 2.5,
            height_gain_per_s: 1.0,
            height_integral_per_s2: 0.5,
            height_integral_max_mps: 0.25,
            blind_drop_mps: 0.5,
            blind_after_s: 0.1,
            stall_bound: true,
            stall_time_s: 0.95,
            stall_jerk_mps3: 4.0,
            stall_touchdown_mps: 0.8,
        }
    }
}

/// The Align-stage ramp (paper eq. 8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RampConfig {
    /// Ramp acceleration, m/s². Range 0.01..=20, default 2.0; the paper's lambda is
    /// `accel_mps2 * dt` per tick (0.1 m/s at 20 Hz). Raising it makes Align reach the PID's
    /// velocity sooner (less lag, more tilt and more risk of losing the tag at the image edge).
    pub accel_mps2: f64,
    /// The deadband delta, m/s. Range 0..=2, default 0.05. Inside it the ramp output snaps to
    /// the PID output; raising it snaps earlier (bigger final step).
    pub deadband_mps: f64,
}

impl Default for RampConfig {
    fn default() -> Self {
        Self { accel_mps2: 2.0, deadband_mps: 0.05 }
    }
}

/// How the boat velocity (and the relative position) is filtered (`estimate.filter`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BoatFilterKind {
    /// The paper's eq. 10: the mean of the last `velocity_window_n` per-frame velocities; the
    /// relative position is the newest observation's.
    Window,
    /// A constant-velocity Kalman filter per horizontal axis on the relative position, with the
    /// drone's odometry as its input (`estimate::kalman`, `kalman_*` keys).
    #[default]
    Kalman,
}

/// Target and boat-velocity estimation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimateConfig {
    /// `"kalman"` (default) or `"window"` (the paper's moving average, eq. 10; the window keys
    /// below apply to it only). See [`BoatFilterKind`] and the figures in `kalman_velocity_noise`.
    pub filter: BoatFilterKind,
    /// The Kalman filter's process noise: spectral density of the white acceleration of `w`
    /// (the boat's velocity plus the autopilot's velocity bias), m²/s³. Range 0.0001..=100,
    /// default 1.0 (σ 1 m/s of change in 1 s: PX4 SIH's bias moved 0.14 m/s in 1 s at rest and
    /// ~0.4 m/s within a second of a 1.4 m/s descent, and the filter must follow both). On
    /// `px4-sih` (400 runs, seed 1, the world of 2026-12-21 with the descent of before: v_min
    /// 0.15, no height tracking) 0.1 / 0.3 / 1 gave mean errors of 0.038 / 0.033 / 0.031 m with
    /// the coupling state, 0.038 / 0.034 / 0.030 without. Raising it follows faster and noisier.
    pub kalman_velocity_noise: f64,
    /// The observed relative position's σ near the target, m. Range 0.0001..=1, default 0.01.
    pub kalman_sigma_m: f64,
    /// ... its growth per metre of distance to the target, m/m. Range 0..=1, default 0.01 (a
    /// 0.2° attitude noise is 0.35 cm per metre; the tag's pose a few millimetres more).
    pub kalman_sigma_per_m: f64,
    /// `w`'s σ at the first observation, m/s. Range 0.1..=50, default 5 (boats up to 10 m/s
    /// under a hovering drone).
    pub kalman_initial_velocity_sigma_mps: f64,
    /// The boat velocity counts as valid (fed forward, predicted with) once `w`'s σ is below this
    /// and `min_velocity_samples` observations were taken in, m/s. Range 0.01..=10, default 1.0:
    /// from its initial 5 m/s the σ falls below 0.7 within 5 frames at 30 fps at any height;
    /// its steady state grows with the process noise and the distance (0.14–0.35 m/s at 1–4 m
    /// with 0.1–1 m²/s³), and a bound near it (0.3 was tried) left a boat unmatched for good.
    pub kalman_valid_velocity_sigma_mps: f64,
    /// Innovation gate, σ (2-D Mahalanobis, both horizontal axes). Range 1..=100, default 5;
    /// `max_consecutive_rejections` in a row restart the filter on the newest observation.
    pub kalman_gate_sigma: f64,
    /// The boat filter's coupling state (`estimate::kalman`): the prior σ of the autopilot's
    /// horizontal velocity error per m/s of its vertical speed, m/s per m/s. Range 0..=2, default
    /// 1.0 (PX4 SIH's: 0.27–0.66 per flight, in a direction of the flight's); 0 turns the state
    /// off (the two-state filter of before). A step of the descent speed is as much a change of
    /// the boat's speed as of the coupling, so the filter learns it only partly (about 0.44 of
    /// 0.5 after three descent speeds, the unit test); on `px4-sih` (100 runs per row, seed 1,
    /// the world of 2026-12-21) 0 / 0.5 / 1 / 2 left the mean errors as they were (0.029–0.032
    /// m) and the worst of the static row 0.100 / 0.071 / 0.078 / 0.072 m.
    pub kalman_coupling_sigma: f64,
    /// ... the spectral density of its random walk, (m/s per m/s)²/s. Range 0..=1, default 0.01
    /// (σ 0.1 m/s per m/s of change over 1 s).
    pub kalman_coupling_noise: f64,
    /// n, the number of per-frame velocity samples averaged (paper eq. 10; `filter = "window"`
    /// only, as are the keys down to `change_samples`). Range 1..=200, default 8 (0.27 s at 30
    /// fps). Raising it smooths the boat velocity and slows its response to a real change of
    /// speed — and to the autopilot's velocity bias, which the window also measures (the boat
    /// velocity it feeds forward is the boat's plus that bias, which is what an autopilot flying
    /// its estimate needs). On the world whose bias wanders as PX4 SIH's, 8 beat 12 (session 5);
    /// against the Kalman filter see `kalman_velocity_noise`.
    pub velocity_window_n: usize,
    /// Samples the window needs before the boat velocity counts as valid (and is fed forward).
    /// Range 1..=velocity_window_n, default 5. Raising it delays the first feed-forward but makes
    /// it less noisy.
    pub min_velocity_samples: usize,
    /// Smallest frame interval Ts used for a velocity sample, s. Range 0.001..max_sample_dt_s,
    /// default 0.01. A frame closer to the previous reference than this is used for position only
    /// (the difference is kept for the next frame), because dividing noise by a tiny Ts makes a
    /// huge velocity.
    pub min_sample_dt_s: f64,
    /// Largest frame interval Ts used for a velocity sample, s. Range min_sample_dt_s..=5,
    /// default 0.5. A longer gap (dropped frames, tag out of view) gives no sample and restarts
    /// the differencing from the new frame. Raising it accepts differences across longer gaps,
    /// which a manoeuvring boat makes wrong.
    pub max_sample_dt_s: f64,
    /// Outlier gate, m/s. Range 0.1..=100, default 4.0. Once the window holds at least n/2
    /// samples, a sample further than this from the window's mean is rejected. Lowering it rejects
    /// more noise and more real accelerations (those end in a window reset, see below).
    pub outlier_gate_mps: f64,
    /// Consecutive rejected samples after which the window is reset (the boat really changed
    /// speed), and the last rejected sample seeds the new window. Range 1..=100, default 5.
    /// Raising it tolerates longer bursts of bad frames and adapts later to a real change.
    pub max_consecutive_rejections: u32,
    /// Speed-change gate, m/s. Range 0..=20, default 0 (off); 0.8 was the default while the
    /// window held 12 samples. Our addition to eq. 10:
    /// when the mean of the newest `change_samples` samples differs from the mean of the older
    /// ones by more than this, the boat changed speed and the window restarts from those newest
    /// samples. A boat that starts under a hovering drone (PX4 SIH through the bridge: from rest
    /// to 2 m/s) is then matched in about 6 frames instead of a whole window, before the drone's
    /// tilt can take it out of the camera's view. Lowering it restarts on noise. With the window
    /// of 8 the window itself follows such a start in 0.27 s, and the gate (0.8, 4 samples)
    /// restarted on the bias's wander (session 5: runs failed on it).
    pub change_gate_mps: f64,
    /// The newest samples the speed-change test compares with the rest of the window. Range
    /// 1..velocity_window_n, default 6 (0.2 s at 30 fps). Fewer react sooner and noisier.
    pub change_samples: usize,
    /// No accepted observation for this long resets the whole target estimate, s. Range
    /// 0.1..=60, default 20. Must be at least `mission.predict_max_s` (the prediction needs the
    /// estimate). Raising it keeps flying on old predictions longer.
    pub reset_timeout_s: f64,
    /// Length of the attitude and drone-velocity histories, samples. Range 10..=10000, default
    /// 200 (4 s at 50 Hz). Must cover the camera latency and `max_sample_dt_s`; longer costs only
    /// memory.
    pub telemetry_history_len: usize,
    /// How far a time may lie outside the telemetry history and still use its nearest sample, s.
    /// Range 0..=1, default 0.1. A camera frame captured further than this from any attitude
    /// sample cannot be rotated into the level frame and is dropped.
    pub max_telemetry_gap_s: f64,
    /// Attitude or velocity older than this counts as stale, s. Range 0.01..=5, default 0.5.
    /// Stale drone velocity disables touchdown detection by speed.
    pub telemetry_timeout_s: f64,
    /// Above this range height the camera ray to the board is rescaled to the range sensor's
    /// vertical distance, m. Range 0..=100, default 1.5. Our addition: a 16 cm tag's depth at 4 m
    /// is uncertain by about 10 cm, and while the drone pitches to chase a boat that error leaks
    /// into the horizontal position (and the boat velocity); the LiDAR is good to 2.5 cm. Below
    /// the bound the centimetres between the range sensor and the camera matter more than the
    /// tag's depth, which is accurate there. Set it above the flight height to disable.
    pub range_depth_min_m: f64,
    /// How far in the future (beyond the tick's `now_s`) a sample's time may lie, s. Range
    /// 0..=1, default 0.02 (clock jitter between threads). Samples from further in the future are
    /// dropped, so one bad timestamp cannot block the histories.
    pub future_tolerance_s: f64,
}

impl Default for EstimateConfig {
    fn default() -> Self {
        Self {
            filter: BoatFilterKind::Kalman,
            kalman_velocity_noise: 1.0,
            kalman_sigma_m: 0.01,
            kalman_sigma_per_m: 0.01,
            kalman_initial_velocity_sigma_mps: 5.0,
            kalman_valid_velocity_sigma_mps: 1.0,
            kalman_gate_sigma: 5.0,
            kalman_coupling_sigma: 1.0,
            kalman_coupling_noise: 0.01,
            velocity_window_n: 8,
            min_velocity_samples: 5,
            min_sample_dt_s: 0.01,
            max_sample_dt_s: 0.5,
            outlier_gate_mps: 4.0,
            max_consecutive_rejections: 5,
            change_gate_mps: 0.0,
            change_samples: 6,
            reset_timeout_s: 20.0,
            telemetry_history_len: 200,
            max_telemetry_gap_s: 0.1,
            telemetry_timeout_s: 0.5,
            range_depth_min_m: 1.5,
            future_tolerance_s: 0.02,
        }
    }
}

/// Explore / Align / Land rules (see [`crate::mission`] for the rules themselves).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionConfig {
    /// Explore: climb speed while searching, m/s (up). Range 0..=3, default 0.5. A higher view
    /// widens the camera's footprint on the water; raising it regains the view sooner.
    pub search_climb_mps: f64,
    /// Explore: climb until this height above the deck (or water), m. Range 0.5..=50, default 6.
    /// Higher sees more but the small tag is unreadable and the large one near its limit.
    pub search_height_m: f64,
    /// Explore: fly towards the predicted target while the last observation is younger than this,
    /// s (with the boat velocity fed forward once it is valid; before, towards where the target
    /// was last seen). Range 0..=reset_timeout, default 15 (a fast boat leaves the view long
    /// before the drone matches its speed: at 8.9 m/s the drone needs 10 s to catch up). Raising
    /// it chases a lost boat longer on dead reckoning.
    pub predict_max_s: f64,
    /// Explore: the chase's closing speed on top of the boat-velocity feed-forward is at most
    /// this, m/s. Range 0.1..=30, default 5. Our addition: the PID alone (Kp 2) asked for the
    /// 12 m/s limit on a boat 8 m ahead, arrived at 7 m/s, overflew the board, lost it within a
    /// second of finding it and lost the boat (a flight test that failed in CI). Raising it closes
    /// a gap sooner and arrives faster.
    pub chase_speed_mps: f64,
    /// Explore: ... and at most `sqrt(2 a d)` at d metres from the predicted target, so that the
    /// drone can stop relative to the boat where the prediction puts it, m/s² (a). Range
    /// 0.1..=20, default 2.0: half of `limits.max_horizontal_accel_mps2`, for PX4's 0.5 s
    /// velocity lag (a first-order lag trails a deceleration a by a·τ, 1 m/s, and stops a·τ²,
    /// 0.5 m, late). Lowering it arrives gentler and later: on `fast-boat` (seed 1, 5 runs) a
    /// = 1 / 2 / 3 landed every run up to 3 / 4 / 5 m/s, no limit up to 5 m/s (the boat leaves
    /// the view behind and the drone must close on it); the flight that overflew the board at 7
    /// m/s landed 3 of 3 at load average 6 with 2.
    pub chase_decel_mps2: f64,
    /// Explore longer than this aborts the mission (target not found), s. Range 1..=3600,
    /// default 60.
    pub explore_timeout_s: f64,
    /// Explore and Align together, since the mission started or last left Land, longer than this
    /// abort it (`search_timeout`), s. Range 1..=3600, default 120: each brief Align restarts
    /// Explore's own timeout, and with 300 ms of link latency the two alternated for 70–120 s
    /// 30 m behind the boat without ever aborting (issue 12). Longer than any built-in suite's
    /// episode (60 s), so the simulator's figures do not depend on it.
    pub search_timeout_s: f64,
    /// Align: target age at which the target counts as lost (→ Explore), s. Also the estimator's
    /// "target valid" limit. Range 0.05..=10, default 0.5 (15 frames at 30 fps). Raising it rides
    /// out longer occlusions on the prediction.
    pub lost_timeout_s: f64,
    /// Align's height reference is at least this, m (see `align_height_gain_per_s`). Range
    /// 0..=50, default 1.0: low down the board fills the view and leaves it on the first offset
    /// (lost at 0.64 m in the flight below); at 1 m there is room to track it.
    pub align_min_height_m: f64,
    /// Align's floor: once the height falls more than [`ALIGN_SINK_BAND_M`] below
    /// `max(the height Align began at, align_min_height_m)`, it climbs back at this gain × the
    /// shortfall, 1/s (at most `search_climb_mps`). Range 0..=5, default 0.5; 0 flies the paper's
    /// constant height (v_z = 0) whatever happens. Our addition: entered from Land at 1.5 m/s
    /// over a 300 ms link (0.6 s before the stop arrives and is seen), the drone sank from 2.4 to
    /// 0.7 m, and with v_z = 0 an estimate bias sank it on to 0.64 m, where the board left the
    /// view for good (`boatland-sim faults` latency-300, issue 12).
    pub align_height_gain_per_s: f64,
    /// Smallest alignment radius, m. Range 0.01..=5, default 0.08. Align → Land needs the
    /// horizontal error below `max(align_radius_min_m, align_radius_per_m * h)`.
    pub align_radius_min_m: f64,
    /// Alignment radius per metre of height, m/m. Range 0..=1, default 0.05 (30 cm at 6 m): high
    /// up the pose is noisier and the error will shrink during the descent anyway.
    pub align_radius_per_m: f64,
    /// Align → Land needs the error inside the radius continuously for this long, s. Range
    /// 0..=10, default 0.5. Raising it lands later but only from a settled track.
    pub align_dwell_s: f64,
    /// Land → Align when the error exceeds this many alignment radii (for `land_abort_dwell_s`,
    /// above the commit height). Range 1..=100, default 3.
    pub land_abort_factor: f64,
    /// How long the error must stay above the abort radius before Land gives up, s. Range 0..=10,
    /// default 0.3 (one noisy frame does not abort).
    pub land_abort_dwell_s: f64,
    /// Land → Align when the target age reaches this above the commit height, s. Range 0.05..=10,
    /// default 0.4. Align then holds altitude and its own `lost_timeout_s` takes it to Explore.
    pub land_lost_timeout_s: f64,
    /// Below this height Land commits: no more aborts, it keeps descending on the predicted
    /// target, m. Range 0..=5, default 0.3 (the camera is too close to see the board whole, and
    /// climbing away from a heaving deck is riskier than landing).
    pub commit_height_m: f64,
    /// Touchdown when the height is below this (with a low vertical speed, for
    /// `touchdown_dwell_s`), m. Range 0..commit_height_m, default 0.05.
    pub touchdown_height_m: f64,
    /// Touchdown needs |drone vertical speed| below this, m/s. Range 0.01..=2, default 0.2.
    pub touchdown_speed_mps: f64,
    /// Touchdown needs both conditions for this long, s. Range 0..=5, default 0.3. (The
    /// autopilot's own landed flag triggers Touchdown at once.)
    pub touchdown_dwell_s: f64,
    /// In Touchdown the drone presses down at least this fast, m/s (down). Range 0..=1.5,
    /// default 0.5. PX4's land detector counts ground contact only while the commanded descent
    /// is at least 1.1 × `LNDMC_Z_VEL_MAX` (0.25 m/s by default: 0.275 m/s) and the thrust has
    /// wound down (`MulticopterLandDetector::_get_ground_contact_state`); below that it never
    /// reports ON_GROUND and refuses the disarm. 0.5 lies between that and `MPC_LAND_SPEED` (0.7,
    /// PX4's own Land). Raise it with `LNDMC_Z_VEL_MAX`.
    pub touchdown_press_mps: f64,
    /// Gain of the boat-velocity feed-forward added to the PID output, 0..=1, default 1.0. Our
    /// addition beyond the paper (whose integrator alone carries the boat's speed): 0 flies the
    /// paper's controller, 1 feeds the full estimated boat velocity forward.
    pub feedforward_gain: f64,
    /// Yaw-rate gain on the board's yaw relative to the heading, 1/s. Range 0..=10, default 0.7
    /// (0 disables yaw tracking). Keeps the board's axes under the camera on a turning boat;
    /// raising it turns faster and couples more pose noise into yaw.
    pub yaw_gain_per_s: f64,
    /// Velocity-error feedback gain k_v, dimensionless. Range 0..=5, default 1.0 (designed with
    /// the gains, see [`Gains::tuned_px4`]). Our addition beyond the paper: the horizontal
    /// command becomes `v_des + k_v (v_des - v_drone)`, with `v_des` the tracking law's output
    /// and `v_drone` the autopilot's measured velocity. PX4's velocity loop is slow against
    /// gusts (a 2 m/s step reaches 1.27 m/s after 1 s); this raises its effective gain by
    /// (1 + k_v) without touching the autopilot's parameters. 0 flies the paper's law. On PX4
    /// SIH's response (gain 0.8, τ 0.6 s, 0.1–0.2 s delay) with the default gains the loop keeps
    /// 41–57° of phase margin at 1.0; at 2 it falls to −22–34°, and version 1's 4.3 oscillated
    /// in every flight on real PX4 (`scripts/loop-margin.py`, AUTOPILOTS.md).
    pub velocity_feedback_gain: f64,
    /// Radius of the velocity-error feedback's zone, m. Range 0..=100, default 2.0: the gain fades
    /// from `velocity_feedback_gain` at zero error to 0 at this distance (see the guidance doc).
    pub velocity_feedback_zone_m: f64,
}

impl Default for MissionConfig {
    fn default() -> Self {
        Self {
            search_climb_mps: 0.5,
            search_height_m: 6.0,
            predict_max_s: 15.0,
            chase_speed_mps: 5.0,
            chase_decel_mps2: 2.0,
            explore_timeout_s: 60.0,
            search_timeout_s: 120.0,
            lost_timeout_s: 0.5,
            align_min_height_m: 1.0,
            align_height_gain_per_s: 0.5,
            align_radius_min_m: 0.08,
            align_radius_per_m: 0.05,
            align_dwell_s: 0.5,
            land_abort_factor: 3.0,
            land_abort_dwell_s: 0.3,
            land_lost_timeout_s: 0.4,
            commit_height_m: 0.3,
            touchdown_height_m: 0.05,
            touchdown_speed_mps: 0.2,
            touchdown_dwell_s: 0.3,
            touchdown_press_mps: 0.5,
            feedforward_gain: 1.0,
            yaw_gain_per_s: 0.7,
            velocity_feedback_gain: 1.0,
            velocity_feedback_zone_m: 2.0,
        }
    }
}

/// How far Align lets the height sink below its reference before it climbs back, m
/// (`MissionConfig::align_height_gain_per_s`): the deck's heave and the height's noise stay inside
/// it, so a settled Align flies the paper's constant height.
pub const ALIGN_SINK_BAND_M: f64 = 0.25;

impl MissionConfig {
    /// The height-dependent alignment radius `max(align_radius_min_m, align_radius_per_m * h)`,
    /// m (h unknown counts as 0).
    pub fn align_radius_m(&self, height_m: Option<f64>) -> f64 {
        let h = height_m.filter(|h| h.is_finite()).unwrap_or(0.0).max(0.0);
        self.align_radius_min_m.max(self.align_radius_per_m * h)
    }
}

/// Hard limits every setpoint is clamped to, whatever the inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitsConfig {
    /// Largest horizontal speed (norm), m/s. Range 0.1..=30, default 12 (the Iris tops out at
    /// 11 m/s; the autopilot clamps as well).
    pub max_horizontal_speed_mps: f64,
    /// Largest climb speed, m/s. Range 0.1..=10, default 3 (PX4 MPC_Z_VEL_MAX_UP).
    pub max_up_speed_mps: f64,
    /// Largest descent speed, m/s. Range 0.1..=10, default 1.5 (PX4 MPC_Z_VEL_MAX_DN).
    pub max_down_speed_mps: f64,
    /// Largest yaw rate, rad/s. Range 0.01..=10, default 0.785 (45 °/s).
    pub max_yaw_rate_radps: f64,
    /// Largest change of the horizontal setpoint per second (norm of the change), m/s². Range
    /// 0.1..=20, default 4 (tan⁻¹(4 / 9.81) = 22° of tilt to follow it: inside the 30° we allow
    /// ourselves on PX4, whose own limit is 45°, and below `MPC_ACC_HOR_MAX` 5 m/s²). A step in
    /// the command then asks the autopilot for no more than it can fly; raising it lets the
    /// command jump, lowering it slows every reaction.
    pub max_horizontal_accel_mps2: f64,
    /// Largest change of the vertical setpoint per second, m/s². Range 0.1..=20, default 4.
    pub max_vertical_accel_mps2: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            max_horizontal_speed_mps: 12.0,
            max_up_speed_mps: 3.0,
            max_down_speed_mps: 1.5,
            max_yaw_rate_radps: 0.785,
            max_horizontal_accel_mps2: 4.0,
            max_vertical_accel_mps2: 4.0,
        }
    }
}

/// The downward range sensor (LiDAR-Lite via `DISTANCE_SENSOR`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeConfig {
    /// The range reading when the drone sits on the deck, m. Range 0..=5, default 0.07 (the
    /// simulated Iris: gear 0.12 m, sensor 5 cm below the centre of mass; measure yours). The
    /// height above the deck is `range·cos(roll)·cos(pitch) - offset_m`, clamped at 0.
    pub offset_m: f64,
    /// A range sample older than this is stale, s. Range 0.01..=5, default 0.3 (6 samples at
    /// 20 Hz). Then the camera's vertical distance is used when the target is fresh.
    pub timeout_s: f64,
    /// Readings above this are dropped as out of range, m. Range 1..=1000, default 40
    /// (LiDAR-Lite v3).
    pub max_m: f64,
    /// Largest disagreement between the range height and the camera's height (the board's depth
    /// below the drone) before the range reading is taken for the water beside the deck, m.
    /// Range 0.05..=10, default 0.5 (the deck stands 1.25 m above the water). While the board is
    /// in view and the two disagree by more, the camera's height is used.
    pub max_camera_disagreement_m: f64,
    /// The board's depth below the centre of mass when the drone sits on the deck (the gear
    /// height), m. Range 0..=5, default 0.12 (the simulated Iris). The camera's estimate of the
    /// height above the deck is the board's depth minus this (the range's `offset_m` belongs to
    /// the range sensor, which sits elsewhere on the airframe).
    pub camera_height_offset_m: f64,
}

impl Default for RangeConfig {
    fn default() -> Self {
        Self { offset_m: 0.07, timeout_s: 0.3, max_m: 40.0, max_camera_disagreement_m: 0.5, camera_height_offset_m: 0.12 }
    }
}

/// Why a config was refused. Every variant names the file (`source_name`).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{source_name}: cannot read the config: {error}")]
    Read {
        /// The file.
        source_name: String,
        /// The I/O error.
        #[source]
        error: std::io::Error,
    },
    /// The text is not valid TOML, or does not match the structure (unknown key, wrong type).
    #[error("{source_name}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        source_name: String,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// What the TOML parser said (names the unknown key or the expected type).
        message: String,
    },
    /// A value is outside its range.
    #[error("{source_name}: {key} = {value}: {problem}")]
    Invalid {
        /// The file.
        source_name: String,
        /// The dotted key, e.g. `descent.v_min_mps`.
        key: String,
        /// The offending value as written back.
        value: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// A range violation before it is attached to a file name (shared with the daemon's config).
pub(crate) struct Bad {
    pub(crate) key: String,
    pub(crate) value: String,
    pub(crate) problem: String,
}

pub(crate) fn bad(key: &str, value: impl std::fmt::Display, problem: impl Into<String>) -> Bad {
    Bad { key: key.to_string(), value: value.to_string(), problem: problem.into() }
}

/// `lo <= v <= hi` and finite.
pub(crate) fn range(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), Bad> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(bad(key, v, format!("must be within {lo}..={hi}")))
    }
}

/// `lo <= v <= hi` for an integer.
pub(crate) fn range_int<T: PartialOrd + std::fmt::Display + Copy>(key: &str, v: T, lo: T, hi: T) -> Result<(), Bad> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(bad(key, v, format!("must be within {lo}..={hi}")))
    }
}

impl ControllerConfig {
    /// Parses and validates a TOML text; `source_name` (a file name) goes into every error.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] with the line and column for bad TOML, an unknown key or a wrong
    /// type; [`ConfigError::Invalid`] naming the dotted key for a value out of range.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => line_col(text, span.start),
                None => (1, 1),
            };
            ConfigError::Parse { source_name: source_name.to_string(), line, column, message: e.message().trim().to_string() }
        })?;
        cfg.validate_named(source_name)?;
        Ok(cfg)
    }

    /// Reads, parses and validates a TOML file.
    ///
    /// # Errors
    /// [`ConfigError::Read`] when the file cannot be read, otherwise as
    /// [`ControllerConfig::from_toml_str`].
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read { source_name: name.clone(), error })?;
        let mut cfg = Self::from_toml_str(&text, &name)?;
        cfg.rebase_paths(path.parent().unwrap_or(Path::new("")));
        Ok(cfg)
    }

    /// Makes a relative `gains_file` relative to `base_dir` (the directory of the file that
    /// named it).
    pub fn rebase_paths(&mut self, base_dir: &Path) {
        if let Some(p) = &self.gains_file {
            if p.is_relative() {
                self.gains_file = Some(base_dir.join(p));
            }
        }
    }

    /// Reads and checks `gains_file`, if set (otherwise takes the embedded trained schedule
    /// when `schedule = "trained"`, nothing when `"constant"`), and applies its trained descent
    /// alpha to this config. `source_name` is the config file's name and `key_prefix` the dotted prefix of
    /// this config in it (`"controller."` in the daemon's file), both for the error.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming `gains_file` (the file, what is wrong in it).
    pub fn load_gains_file(&mut self, source_name: &str, key_prefix: &str) -> Result<Option<Arc<GainsFile>>, ConfigError> {
        let Some(path) = &self.gains_file else {
            return Ok(match self.schedule {
                ScheduleKind::Constant => None,
                ScheduleKind::Trained => {
                    let g = GainsFile::embedded_trained();
                    self.descent.alpha = g.descent.alpha;
                    Some(g)
                }
            });
        };
        let g = GainsFile::load(path).map_err(|e| ConfigError::Invalid {
            source_name: source_name.to_string(),
            key: format!("{key_prefix}gains_file"),
            value: format!("{:?}", path.display().to_string()),
            problem: e.to_string(),
        })?;
        self.descent.alpha = g.descent.alpha;
        Ok(Some(Arc::new(g)))
    }

    /// The gain schedule to fly: the gains file's network when one is loaded, otherwise the
    /// constant `gains`.
    pub fn schedule(&self, gains_file: Option<&GainsFile>) -> Box<dyn GainSchedule> {
        match gains_file {
            Some(g) => Box::new(g.network.clone()),
            None => Box::new(ConstantSchedule::new(self.gains)),
        }
    }

    /// Checks every field's range (and the camera and board through their own checks).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] for the first bad field, with source name `<config>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_named("<config>")
    }

    /// [`ControllerConfig::validate`] with the name of the file the config came from.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] for the first bad field.
    pub fn validate_named(&self, source_name: &str) -> Result<(), ConfigError> {
        self.check().map_err(|b| ConfigError::Invalid {
            source_name: source_name.to_string(),
            key: b.key,
            value: b.value,
            problem: b.problem,
        })
    }

    fn check(&self) -> Result<(), Bad> {
        let c = &self.control;
        range("control.rate_hz", c.rate_hz, 5.0, 200.0)?;
        let period = c.period_s();
        range("control.dt_min_s", c.dt_min_s, 0.001, period)?;
        range("control.dt_max_s", c.dt_max_s, period, 1.0)?;
        range("control.integrator_limit_m_s", c.integrator_limit_m_s, 0.0, 1000.0)?;
        range("control.integrator_zone_m", c.integrator_zone_m, 0.0, 100.0)?;
        range("control.output_limit_mps", c.output_limit_mps, 0.1, 50.0)?;

        let d = &self.descent;
        range("descent.v_max_mps", d.v_max_mps, 0.05, 5.0)?;
        range("descent.v_min_mps", d.v_min_mps, 0.0, 1.0)?;
        range("descent.alpha", d.alpha, 0.01, 20.0)?;
        range("descent.height_gain_per_s", d.height_gain_per_s, 0.0, 10.0)?;
        range("descent.height_integral_per_s2", d.height_integral_per_s2, 0.0, 10.0)?;
        range("descent.height_integral_max_mps", d.height_integral_max_mps, 0.0, 1.0)?;
        range("descent.blind_drop_mps", d.blind_drop_mps, 0.0, 1.5)?;
        range("descent.blind_after_s", d.blind_after_s, 0.0, 2.0)?;
        range("descent.stall_time_s", d.stall_time_s, 0.0, 5.0)?;
        range("descent.stall_jerk_mps3", d.stall_jerk_mps3, 0.5, 50.0)?;
        range("descent.stall_touchdown_mps", d.stall_touchdown_mps, 0.1, 1.0)?;

        range("ramp.accel_mps2", self.ramp.accel_mps2, 0.01, 20.0)?;
        range("ramp.deadband_mps", self.ramp.deadband_mps, 0.0, 2.0)?;

        let g = &self.gains;
        range("gains.kp", g.kp, 0.0, 100.0)?;
        range("gains.ki", g.ki, 0.0, 100.0)?;
        range("gains.kd", g.kd, 0.0, 100.0)?;
        range("gains.beta_s", g.beta_s, 0.0, 60.0)?;

        let e = &self.estimate;
        range("estimate.kalman_velocity_noise", e.kalman_velocity_noise, 0.0001, 100.0)?;
        range("estimate.kalman_sigma_m", e.kalman_sigma_m, 0.0001, 1.0)?;
        range("estimate.kalman_sigma_per_m", e.kalman_sigma_per_m, 0.0, 1.0)?;
        range("estimate.kalman_initial_velocity_sigma_mps", e.kalman_initial_velocity_sigma_mps, 0.1, 50.0)?;
        range("estimate.kalman_valid_velocity_sigma_mps", e.kalman_valid_velocity_sigma_mps, 0.01, 10.0)?;
        range("estimate.kalman_gate_sigma", e.kalman_gate_sigma, 1.0, 100.0)?;
        range("estimate.kalman_coupling_sigma", e.kalman_coupling_sigma, 0.0, 2.0)?;
        range("estimate.kalman_coupling_noise", e.kalman_coupling_noise, 0.0, 1.0)?;
        range_int("estimate.velocity_window_n", e.velocity_window_n, 1, 200)?;
        range_int("estimate.min_velocity_samples", e.min_velocity_samples, 1, e.velocity_window_n)?;
        range("estimate.max_sample_dt_s", e.max_sample_dt_s, 0.002, 5.0)?;
        range("estimate.min_sample_dt_s", e.min_sample_dt_s, 0.001, e.max_sample_dt_s)?;
        if e.min_sample_dt_s >= e.max_sample_dt_s {
            return Err(bad("estimate.min_sample_dt_s", e.min_sample_dt_s, "must be below estimate.max_sample_dt_s"));
        }
        range("estimate.outlier_gate_mps", e.outlier_gate_mps, 0.1, 100.0)?;
        if !(1..=100).contains(&e.max_consecutive_rejections) {
            return Err(bad("estimate.max_consecutive_rejections", e.max_consecutive_rejections, "must be within 1..=100"));
        }
        range("estimate.change_gate_mps", e.change_gate_mps, 0.0, 20.0)?;
        range_int("estimate.change_samples", e.change_samples, 1, e.velocity_window_n)?;
        range("estimate.reset_timeout_s", e.reset_timeout_s, 0.1, 60.0)?;
        range_int("estimate.telemetry_history_len", e.telemetry_history_len, 10, 10_000)?;
        range("estimate.max_telemetry_gap_s", e.max_telemetry_gap_s, 0.0, 1.0)?;
        range("estimate.telemetry_timeout_s", e.telemetry_timeout_s, 0.01, 5.0)?;
        range("estimate.range_depth_min_m", e.range_depth_min_m, 0.0, 100.0)?;
        range("estimate.future_tolerance_s", e.future_tolerance_s, 0.0, 1.0)?;

        let m = &self.mission;
        range("mission.search_climb_mps", m.search_climb_mps, 0.0, 3.0)?;
        range("mission.search_height_m", m.search_height_m, 0.5, 50.0)?;
        range("mission.predict_max_s", m.predict_max_s, 0.0, 60.0)?;
        range("mission.chase_speed_mps", m.chase_speed_mps, 0.1, 30.0)?;
        range("mission.chase_decel_mps2", m.chase_decel_mps2, 0.1, 20.0)?;
        if m.predict_max_s > e.reset_timeout_s {
            return Err(bad("mission.predict_max_s", m.predict_max_s, "must not exceed estimate.reset_timeout_s"));
        }
        range("mission.explore_timeout_s", m.explore_timeout_s, 1.0, 3600.0)?;
        range("mission.search_timeout_s", m.search_timeout_s, 1.0, 3600.0)?;
        range("mission.lost_timeout_s", m.lost_timeout_s, 0.05, 10.0)?;
        range("mission.align_radius_min_m", m.align_radius_min_m, 0.01, 5.0)?;
        range("mission.align_radius_per_m", m.align_radius_per_m, 0.0, 1.0)?;
        range("mission.align_dwell_s", m.align_dwell_s, 0.0, 10.0)?;
        range("mission.land_abort_factor", m.land_abort_factor, 1.0, 100.0)?;
        range("mission.land_abort_dwell_s", m.land_abort_dwell_s, 0.0, 10.0)?;
        range("mission.land_lost_timeout_s", m.land_lost_timeout_s, 0.05, 10.0)?;
        range("mission.commit_height_m", m.commit_height_m, 0.0, 5.0)?;
        range("mission.align_min_height_m", m.align_min_height_m, 0.0, 50.0)?;
        range("mission.align_height_gain_per_s", m.align_height_gain_per_s, 0.0, 5.0)?;
        range("mission.touchdown_height_m", m.touchdown_height_m, 0.0, 5.0)?;
        if m.touchdown_height_m >= m.commit_height_m && m.commit_height_m > 0.0 {
            return Err(bad("mission.touchdown_height_m", m.touchdown_height_m, "must be below mission.commit_height_m"));
        }
        range("mission.touchdown_speed_mps", m.touchdown_speed_mps, 0.01, 2.0)?;
        range("mission.touchdown_dwell_s", m.touchdown_dwell_s, 0.0, 5.0)?;
        range("mission.touchdown_press_mps", m.touchdown_press_mps, 0.0, 1.5)?;
        range("mission.feedforward_gain", m.feedforward_gain, 0.0, 1.0)?;
        range("mission.velocity_feedback_gain", m.velocity_feedback_gain, 0.0, 5.0)?;
        range("mission.velocity_feedback_zone_m", m.velocity_feedback_zone_m, 0.0, 100.0)?;
        range("mission.yaw_gain_per_s", m.yaw_gain_per_s, 0.0, 10.0)?;

        let l = &self.limits;
        range("limits.max_horizontal_speed_mps", l.max_horizontal_speed_mps, 0.1, 30.0)?;
        range("limits.max_up_speed_mps", l.max_up_speed_mps, 0.1, 10.0)?;
        range("limits.max_down_speed_mps", l.max_down_speed_mps, 0.1, 10.0)?;
        range("limits.max_yaw_rate_radps", l.max_yaw_rate_radps, 0.01, 10.0)?;
        range("limits.max_horizontal_accel_mps2", l.max_horizontal_accel_mps2, 0.1, 20.0)?;
        range("limits.max_vertical_accel_mps2", l.max_vertical_accel_mps2, 0.1, 20.0)?;

        range("range.offset_m", self.range.offset_m, 0.0, 5.0)?;
        range("range.timeout_s", self.range.timeout_s, 0.01, 5.0)?;
        range("range.max_m", self.range.max_m, 1.0, 1000.0)?;
        range("range.max_camera_disagreement_m", self.range.max_camera_disagreement_m, 0.05, 10.0)?;
        range("range.camera_height_offset_m", self.range.camera_height_offset_m, 0.0, 5.0)?;

        self.camera.validate().map_err(|p| bad("camera", "(section)", p))?;
        for (i, o) in self.mount.offset_body_m.iter().enumerate() {
            range(&format!("mount.offset_body_m[{i}]"), *o, -2.0, 2.0)?;
        }
        range("mount.yaw_deg", self.mount.yaw_deg, -360.0, 360.0)?;
        self.board.validate().map_err(|p| bad("board", "(section)", p))?;
        Ok(())
    }
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let col = offset - before.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1) + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_round_trips() {
        let c = ControllerConfig::default();
        c.validate().unwrap();
        let text = toml::to_string_pretty(&c).unwrap();
        let back = ControllerConfig::from_toml_str(&text, "round.toml").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn defaults_are_the_briefs() {
        let c = ControllerConfig::default();
        assert_eq!(c.control.period_s(), 0.05);
        assert_eq!(c.gains, Gains::tuned_px4());
        // The constant schedule's own default stays the paper's best PSO gains.
        assert_eq!(Gains::default(), Gains::paper());
        assert_eq!((Gains::paper().kp, Gains::paper().ki, Gains::paper().kd, Gains::paper().beta_s), (1.565, 0.121, 0.245, 2.15));
        assert_eq!((c.descent.v_max_mps, c.descent.v_min_mps, c.descent.alpha), (1.0, 0.2, 2.5));
        assert_eq!(c.descent.height_gain_per_s, 1.0);
        assert_eq!(c.limits.max_yaw_rate_radps, 0.785);
        assert_eq!(c.range.offset_m, 0.07);
    }

    #[test]
    fn partial_file_fills_defaults() {
        let c = ControllerConfig::from_toml_str("[descent]\nalpha = 1.2\n", "p.toml").unwrap();
        assert_eq!(c.descent.alpha, 1.2);
        assert_eq!(c.descent.v_max_mps, 1.0);
        assert_eq!(c.mission, MissionConfig::default());
    }

    #[test]
    fn bad_value_names_file_and_key() {
        let e = ControllerConfig::from_toml_str("[descent]\nv_min_mps = -0.1\n", "drone.toml").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "descent.v_min_mps"), "{msg}");
        assert!(msg.contains("drone.toml") && msg.contains("descent.v_min_mps") && msg.contains("-0.1"), "{msg}");
    }

    #[test]
    fn cross_field_rules() {
        let e = ControllerConfig::from_toml_str("[mission]\npredict_max_s = 25.0\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("mission.predict_max_s"), "{e}");
        let e = ControllerConfig::from_toml_str("[estimate]\nmin_sample_dt_s = 0.6\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("estimate.min_sample_dt_s"), "{e}");
        let e = ControllerConfig::from_toml_str("[mission]\ntouchdown_height_m = 0.3\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("mission.touchdown_height_m"), "{e}");
        let e = ControllerConfig::from_toml_str("[control]\nrate_hz = 1000.0\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("control.rate_hz"), "{e}");
    }

    #[test]
    fn nan_is_rejected() {
        let e = ControllerConfig::from_toml_str("[gains]\nkp = nan\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("gains.kp"), "{e}");
    }

    #[test]
    fn board_and_camera_errors_name_the_section() {
        let mut c = ControllerConfig::default();
        c.board.tags[1].center_m = [-0.1, 0.0];
        let e = c.validate_named("b.toml").unwrap_err().to_string();
        assert!(e.contains("b.toml") && e.contains("board") && e.contains("overlaps"), "{e}");
        let mut c = ControllerConfig::default();
        c.camera.fx = 0.0;
        assert!(c.validate().unwrap_err().to_string().contains("camera"));
    }

    #[test]
    fn unknown_key_rejected_with_line() {
        let text = "[mission]\nlost_timeout_s = 0.5\nlost_timout_s = 0.4\n";
        let e = ControllerConfig::from_toml_str(text, "typo.toml").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::Parse { line: 3, .. }), "{msg}");
        assert!(msg.starts_with("typo.toml:3:") && msg.contains("lost_timout_s"), "{msg}");
        let e = ControllerConfig::from_toml_str("[nope]\n", "typo.toml").unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
    }

    #[test]
    fn toml_syntax_error_names_file_and_line() {
        let e = ControllerConfig::from_toml_str("[ramp]\naccel_mps2 = 2.0\ndeadband_mps = = 1\n", "broken.toml").unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, ConfigError::Parse { line: 3, .. }), "{msg}");
        assert!(msg.starts_with("broken.toml:3:"), "{msg}");
    }

    #[test]
    fn load_names_missing_file() {
        let e = ControllerConfig::load(Path::new("/nonexistent/boatland.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Read { .. }));
        assert!(e.to_string().contains("/nonexistent/boatland.toml"));
        let _: &dyn std::error::Error = &e;
    }

    #[test]
    fn gains_file_is_relative_to_the_config_and_checked() {
        let dir = std::env::temp_dir().join(format!("boatland-gains-cfg-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let cfg_path = dir.join("sub/ctl.toml");
        std::fs::write(&cfg_path, "gains_file = \"../g.toml\"\n").unwrap();
        let mut c = ControllerConfig::load(&cfg_path).unwrap();
        assert_eq!(c.gains_file.as_deref(), Some(dir.join("sub/../g.toml").as_path()));
        // Missing file: the error names the config, the key and the gains file.
        let e = c.load_gains_file("ctl.toml", "").unwrap_err().to_string();
        assert!(e.starts_with("ctl.toml: gains_file = ") && e.contains("g.toml"), "{e}");
        // An invalid one: what is wrong in it.
        std::fs::write(dir.join("g.toml"), "format = \"boatland-gains/9\"\n").unwrap();
        let e = c.load_gains_file("ctl.toml", "controller.").unwrap_err().to_string();
        assert!(e.contains("controller.gains_file") && e.contains("g.toml"), "{e}");
        // No file, the default schedule = "constant": the constant gains and the config's alpha.
        let mut plain = ControllerConfig::default();
        assert_eq!(plain.schedule, ScheduleKind::Constant);
        assert!(plain.load_gains_file("x", "").unwrap().is_none());
        assert_eq!(plain.schedule(None).gains(1.0, 1.0), Gains::tuned_px4());
        assert_eq!(plain.descent.alpha, DescentConfig::default().alpha);
        // No file, schedule = "trained": the embedded trained one, with its alpha, whatever
        // is on the disk.
        let mut default = ControllerConfig::from_toml_str("schedule = \"trained\"\n", "x").unwrap();
        let g = default.load_gains_file("x", "").unwrap().expect("the embedded schedule");
        assert_eq!(*g, GainsFile::from_toml_str(crate::gains::EMBEDDED_TRAINED_TOML, "t").unwrap());
        assert_eq!(default.descent.alpha, g.descent.alpha);
        let s = default.schedule(Some(&g));
        assert_ne!(s.gains(1.3, 0.0), s.gains(5.0, 2.9), "the schedule adapts");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn align_radius_is_height_dependent() {
        let m = MissionConfig::default();
        assert_eq!(m.align_radius_m(None), 0.08);
        assert_eq!(m.align_radius_m(Some(1.0)), 0.08);
        assert!((m.align_radius_m(Some(6.0)) - 0.3).abs() < 1e-12);
        assert_eq!(m.align_radius_m(Some(f64::NAN)), 0.08);
    }
}
