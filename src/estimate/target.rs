//! The target estimator: where the landing target is relative to the drone, how fast the boat
//! moves, and how high the drone is above the deck.
//!
//! Pipeline per observation (paper section II.D, plus what the realism floor needs):
//! 1. The attitude at the frame's *capture* time, interpolated in the attitude history (frames
//!    arrive 40+ ms late; the attitude is noisy 50 Hz telemetry).
//! 2. Camera → level frame (paper eq. 9, yaw 0): `P_body = R_body_cam P_cam + mount_offset`,
//!    `P_level = R_level_body(roll, pitch) P_body`. A [`TargetObservation::Level`] is used as is.
//! 3. The relative position (target minus drone) is stored rotated by the capture-time yaw into
//!    a heading-free, NED-aligned frame, so the estimate stays right while the drone yaws; it is
//!    turned back into the level frame with the current yaw for control.
//! 4. Boat velocity, by `estimate.filter`:
//!    - `"kalman"` (default): a constant-velocity Kalman filter per horizontal axis on the
//!      relative position, the drone's odometry as its input ([`super::kalman`]); it gives the
//!      filtered relative position and `w`, the boat's velocity plus the autopilot's velocity
//!      bias, which the feed-forward needs. Valid once `w`'s σ is below
//!      `kalman_valid_velocity_sigma_mps` after `min_velocity_samples` observations. An
//!      observation outside the innovation gate is not a fix; `max_consecutive_rejections` in a
//!      row restart the filter on the newest.
//!    - `"window"` (paper eq. 10): the mean of the last n per-frame velocities `Δp/Ts` (Ts
//!      measured per frame), each made a ground velocity by adding the drone's own mean velocity
//!      over the interval. Gates: Ts outside `[min_sample_dt_s, max_sample_dt_s]` gives no sample
//!      (a too-long gap restarts the differencing); a sample further than `outlier_gate_mps` from
//!      the window mean (once the window holds >= n/2 samples) is rejected and counted; after
//!      `max_consecutive_rejections` in a row the window restarts from the last sample.
//! 5. Prediction to the tick's time (our addition, latency compensation): `r(now) = r(t_c) +
//!    (v_boat - v_drone)·(now - t_c)`, with v_boat = 0 while the velocity is not valid.
//!    Once the target is lost (older than `mission.lost_timeout_s`), the prediction moves over,
//!    within another lost timeout, to the ground frame: a second Kalman filter on the same
//!    observations takes the autopilot's *position* estimate as its odometry, so its `w` is the
//!    boat's ground velocity, and `r(now) = r(t_c) + w_ground·(now - t_c) - (p(now) - p(t_c))`.
//!    Assumption (named in ARCHITECTURE.md): over a blind chase of seconds the position estimate
//!    is the better one. On PX4 SIH it is within ~3 cm of the truth, while the velocity estimate
//!    is off by a bias of 0.23–0.27 m/s that follows the vertical speed (0.27–0.66 m/s per m/s): a boat
//!    first seen in a climb was measured 0.55 m/s off in the velocity frame, and the prediction
//!    integrated that for 10 s. In view, the velocity frame stays: it is the frame the drone
//!    flies in, and over the 50-100 ms of latency both agree. Without position samples, or
//!    before the ground filter's velocity is valid, the velocity frame is used throughout.
//!
//! Everything resets when no observation was accepted for `reset_timeout_s`.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::history::History;
use super::kalman::{BoatFilter, KalmanParams, Motion, Outcome};
use crate::config::{BoatFilterKind, ControllerConfig};
use crate::geometry::{rot_level_body, rot_z, wrap_pi};
use crate::types::{Attitude, Inputs, MarkerUse, TargetObservation, Timed};

/// Drone velocities faster than this (m/s) are telemetry garbage and dropped.
pub const MAX_PLAUSIBLE_SPEED_MPS: f64 = 100.0;
/// Drone position estimates further than this from the autopilot's origin (m) are dropped.
pub const MAX_PLAUSIBLE_POSITION_M: f64 = 1.0e6;
/// Targets further than this from the camera (m) are detector garbage and dropped.
pub const MAX_TARGET_DISTANCE_M: f64 = 200.0;
/// Targets closer to the image plane than this (m, camera z) are behind or inside the lens.
pub const MIN_TARGET_DEPTH_M: f64 = 0.01;

/// Where the height above the deck came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HeightSource {
    /// No height: range stale and no fresh target.
    #[default]
    None,
    /// The range sensor, tilt-corrected.
    Range,
    /// The camera's vertical distance to the target (range stale).
    Camera,
}

/// The estimator's counters, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct EstimatorCounters {
    /// Observations used as the target's position.
    pub observations_accepted: u64,
    /// Observations dropped: non-finite or implausible, from the future, older than the last one,
    /// or without an attitude at their capture time.
    pub observations_dropped: u64,
    /// Velocity samples accepted into the window.
    pub velocity_accepted: u64,
    /// Velocity samples rejected by the outlier gate.
    pub velocity_rejected: u64,
    /// Frames that gave no velocity sample (Ts gate, or no drone velocity).
    pub velocity_skipped: u64,
    /// Window restarts after consecutive rejections.
    pub window_resets: u64,
    /// Window restarts at a change of the boat's speed (`estimate.change_gate_mps`).
    pub speed_changes: u64,
    /// Full resets after `reset_timeout_s` without an observation.
    pub timeout_resets: u64,
    /// Telemetry samples (attitude, velocity, range) dropped as invalid or out of order.
    pub telemetry_dropped: u64,
    /// Rejections in a row so far.
    pub consecutive_rejections: u32,
    /// Samples in the velocity window now.
    pub window_len: usize,
}

/// The estimator's view at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetEstimate {
    /// The target was observed less than `mission.lost_timeout_s` ago.
    pub target_valid: bool,
    /// The boat-velocity window holds at least `min_velocity_samples`.
    pub velocity_valid: bool,
    /// Time since the last accepted observation's capture, s (>= 0).
    pub target_age_s: Option<f64>,
    /// `target_age_s` less the link's measured one-way delay ([`TargetEstimator::set_link_delay`]),
    /// s (>= 0). A 300 ms link makes every LANDING_TARGET 300 ms old on arrival, and a camera
    /// frame waits as long for the attitude of its capture; the loss rules (`target_valid`, the
    /// mission's lost timeouts) mean "no new observation", so they look at this one.
    pub target_overdue_s: Option<f64>,
    /// Time since the last accepted observation *arrived* (was taken in), s (>= 0): how long
    /// the target has gone unseen, whatever the camera path's latency. A 90 ms pipeline (a real
    /// webcam and detector, or the bridge's frames under load) makes every observation 90 ms
    /// old on arrival; rules that mean "the board left the view" use this one.
    pub target_unseen_s: Option<f64>,
    /// Target minus drone in the level frame, predicted to the tick's time, m. Present until the
    /// estimator resets, also when not `target_valid`.
    pub relative_level_m: Option<Vector3<f64>>,
    /// The same in the heading-free NED-aligned frame, m.
    pub relative_ned_m: Option<Vector3<f64>>,
    /// Boat ground velocity in NED, m/s (only when `velocity_valid`).
    pub boat_velocity_ned_mps: Option<Vector3<f64>>,
    /// Boat ground velocity in the level frame (current yaw), m/s (only when `velocity_valid`).
    pub boat_velocity_level_mps: Option<Vector3<f64>>,
    /// The board's x axis relative to the drone's heading, rad in (-pi, pi], positive clockwise
    /// seen from above (only from a camera observation younger than the lost timeout).
    pub board_yaw_rel_rad: Option<f64>,
    /// Which tags carried the last observation (None when the target is not valid).
    pub marker: MarkerUse,
    /// Height above the deck, m (>= 0).
    pub height_m: Option<f64>,
    /// Where `height_m` came from.
    pub height_source: HeightSource,
    /// The drone's latest velocity in NED, m/s, when fresh.
    pub drone_velocity_ned_mps: Option<Vector3<f64>>,
    /// The drone's current yaw, rad (0 without attitude).
    pub yaw_rad: f64,
    /// Last innovation: observed minus predicted relative position at the observation's capture
    /// time, NED-aligned, m.
    pub innovation_ned_m: Option<Vector3<f64>>,
    /// Counters.
    pub counters: EstimatorCounters,
}

#[derive(Debug, Clone, Copy)]
struct Fix {
    time_s: f64,
    rel_ned: Vector3<f64>,
    /// The drone's odometry at the capture time.
    odometry_m: Vector3<f64>,
    /// The autopilot's position estimate at the capture time (NED, m), if known.
    position_m: Option<Vector3<f64>>,
    marker: MarkerUse,
    board_yaw_ned: Option<f64>,
    /// When it was taken in (the tick's time), s.
    arrived_s: f64,
}

/// The drone's own displacement since the estimator started, integrated from every velocity
/// sample (trapezoid rule), NED, m. The prediction of a lost target uses it: over seconds of dead
/// reckoning the drone's speed changes, and a bounded sample history would forget the start.
/// The last `capacity` samples are kept with their displacement, so that the displacement at a
/// past time (an observation's capture, a camera latency ago) is the integral up to that time,
/// not the newest displacement extrapolated back with the newest velocity (which, on a drone
/// accelerating through the latency, misplaced the observation by a·L²/2 and left the
/// velocity change of the last L out of the prediction).
#[derive(Debug, Clone)]
struct Odometry {
    /// (time, velocity, displacement at that time), oldest first.
    samples: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>,
    capacity: usize,
}

impl Odometry {
    fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self { samples: VecDeque::with_capacity(capacity), capacity }
    }

    fn push(&mut self, s: Timed<Vector3<f64>>) {
        let displacement = match self.samples.back() {
            Some(&(t, v, d)) if s.time_s > t => d + (v + s.value) * (0.5 * (s.time_s - t)),
            Some(_) => return,
            None => Vector3::zeros(),
        };
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back((s.time_s, s.value, displacement));
    }

    /// Displacement at `t_s`: integrated along the samples' linear velocity curve within them,
    /// extrapolated with the newest (oldest) sample's velocity after (before) them.
    fn at(&self, t_s: f64) -> Vector3<f64> {
        let Some(&(tl, vl, dl)) = self.samples.back() else { return Vector3::zeros() };
        if t_s >= tl || !t_s.is_finite() {
            return dl + vl * (t_s - tl);
        }
        let i = self.samples.partition_point(|&(t, _, _)| t <= t_s);
        if i == 0 {
            let (t0, v0, d0) = self.samples[0];
            return d0 + v0 * (t_s - t0);
        }
        let ((ta, va, da), (tb, vb, _)) = (self.samples[i - 1], self.samples[i]);
        let tau = t_s - ta;
        da + va * tau + (vb - va) * (tau * tau / (2.0 * (tb - ta)))
    }
}

/// Range samples kept for the height at capture time (0.4 s at 20 Hz).
const RANGE_RECENT: usize = 8;

#[derive(Debug, Clone, Copy)]
struct RangeSample {
    time_s: f64,
    range_m: f64,
    tilt_cos: f64,
}

/// The estimator (see the module doc).
#[derive(Debug, Clone)]
pub struct TargetEstimator {
    cfg: crate::config::EstimateConfig,
    lost_timeout_s: f64,
    range_cfg: crate::config::RangeConfig,
    r_body_cam: Matrix3<f64>,
    mount_offset: Vector3<f64>,
    attitude: History<Attitude>,
    velocity: History<Vector3<f64>>,
    /// The autopilot's position estimates (the ground-frame odometry).
    position: History<Vector3<f64>>,
    odometry: Odometry,
    range: Option<RangeSample>,
    /// The last few range samples, oldest first, for the height at a frame's capture time.
    range_recent: VecDeque<RangeSample>,
    fix: Option<Fix>,
    vel_ref: Option<(f64, Vector3<f64>)>,
    window: VecDeque<Vector3<f64>>,
    /// The boat filter (`estimate.filter = "kalman"`), from the first observation on.
    kalman: Option<BoatFilter>,
    /// The same filter on the position estimate as odometry: the boat's ground velocity, for
    /// the prediction of a lost target (see the module doc, 5.).
    ground: Option<BoatFilter>,
    ground_rejections: u32,
    innovation: Option<Vector3<f64>>,
    counters: EstimatorCounters,
    /// The link's measured one-way delay, s ([`TargetEstimator::set_link_delay`]).
    link_delay_s: f64,
    /// Observations waiting for the attitude of their capture time, oldest first (at most
    /// [`DEFERRED_MAX`]; see [`TargetEstimator::set_link_delay`]).
    deferred: VecDeque<TargetObservation>,
    /// The boat's ground velocity of a [`Track`] taken in ([`TargetEstimator::seed`]), used until
    /// the ground filter has its own.
    seeded_ground_mps: Option<Vector2<f64>>,
}

/// What the estimator knew of the boat, in the autopilot's frame, to be carried over a restart
/// of the process ([`TargetEstimator::track`], [`TargetEstimator::seed`]): the last fix's
/// capture time (on the clock of the estimator that gave it), where the board was relative to
/// the drone (NED-aligned), the autopilot's position estimate then (`LOCAL_POSITION_NED`: the
/// autopilot keeps that frame while the companion restarts) and the boat's ground velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Track {
    pub time_s: f64,
    pub relative_ned_m: [f64; 3],
    pub position_ned_m: [f64; 3],
    pub ground_velocity_ned_mps: [f64; 2],
}

/// How many observations wait for their telemetry at most (0.5 s of a 30 fps camera); beyond
/// it the oldest is dropped (and counted).
const DEFERRED_MAX: usize = 16;

/// The longest link delay the estimator allows for, s: a longer measurement is taken as this
/// (the freshness limits stretch by the delay, and no further).
pub const MAX_LINK_DELAY_S: f64 = 0.5;

/// A measured one-way link delay as the estimator and the guidance take it: clamped to
/// [0, [`MAX_LINK_DELAY_S`]], a non-finite value as 0.
pub fn clamp_link_delay(one_way_s: f64) -> f64 {
    if one_way_s.is_finite() {
        one_way_s.clamp(0.0, MAX_LINK_DELAY_S)
    } else {
        0.0
    }
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl TargetEstimator {
    /// A fresh estimator for this configuration.
    pub fn new(config: &ControllerConfig) -> Self {
        let e = config.estimate;
        Self {
            cfg: e,
            lost_timeout_s: config.mission.lost_timeout_s,
            range_cfg: config.range,
            r_body_cam: config.mount.rotation_body_cam(),
            mount_offset: config.mount.offset(),
            attitude: History::new(e.telemetry_history_len),
            velocity: History::new(e.telemetry_history_len),
            position: History::new(e.telemetry_history_len),
            odometry: Odometry::new(e.telemetry_history_len),
            range: None,
            range_recent: VecDeque::with_capacity(RANGE_RECENT),
            fix: None,
            vel_ref: None,
            window: VecDeque::with_capacity(e.velocity_window_n),
            kalman: None,
            ground: None,
            ground_rejections: 0,
            innovation: None,
            counters: EstimatorCounters::default(),
            link_delay_s: 0.0,
            deferred: VecDeque::with_capacity(DEFERRED_MAX),
            seeded_ground_mps: None,
        }
    }

    /// The boat's track to carry over a restart: the last fix with the autopilot's position at
    /// it and the ground filter's velocity (None without them).
    pub fn track(&self) -> Option<Track> {
        let f = self.fix?;
        let p = f.position_m?;
        let w = self.ground_velocity()?;
        let t = Track { time_s: f.time_s, relative_ned_m: [f.rel_ned.x, f.rel_ned.y, f.rel_ned.z], position_ned_m: [p.x, p.y, p.z], ground_velocity_ned_mps: [w.x, w.y] };
        let fin = t.time_s.is_finite() && t.relative_ned_m.iter().chain(&t.position_ned_m).chain(&t.ground_velocity_ned_mps).all(|x| x.is_finite());
        fin.then_some(t)
    }

    /// Takes in a [`Track`] from before a restart, its `time_s` already on this estimator's
    /// clock, as a lost fix: the prediction (module doc, 5.) carries it on in the ground frame
    /// with its velocity until an observation replaces it. Refused (false) when the estimator
    /// has a fix of its own, when anything is not finite, when the relative position or the
    /// speed are beyond what an observation could give, or the track is older than
    /// `estimate.reset_timeout_s`.
    pub fn seed(&mut self, track: &Track, now_s: f64) -> bool {
        let rel = Vector3::from(track.relative_ned_m);
        let pos = Vector3::from(track.position_ned_m);
        let w = Vector2::from(track.ground_velocity_ned_mps);
        let age = now_s - track.time_s;
        let ok = self.fix.is_none()
            && finite3(&rel)
            && finite3(&pos)
            && w.iter().all(|x| x.is_finite())
            && rel.norm() <= MAX_TARGET_DISTANCE_M
            && w.norm() <= MAX_PLAUSIBLE_SPEED_MPS
            && pos.norm() <= MAX_PLAUSIBLE_POSITION_M
            && age.is_finite()
            && (0.0..self.cfg.reset_timeout_s).contains(&age);
        if ok {
            let odometry_m = self.odometry.at(track.time_s);
            self.fix = Some(Fix { time_s: track.time_s, rel_ned: rel, odometry_m, position_m: Some(pos), marker: MarkerUse::External, board_yaw_ned: None, arrived_s: track.time_s });
            self.seeded_ground_mps = Some(w);
        }
        ok
    }

    /// The link's measured one-way delay (half the TIMESYNC round trip), s; 0 until measured
    /// (the simulator's episode gives the world's telemetry latency). Everything that comes
    /// over the link (attitude, velocity, position, range, LANDING_TARGET) is that much older on
    /// arrival than the camera's own frames, so
    /// - the freshness limits of link-borne samples (`range.timeout_s`,
    ///   `estimate.telemetry_timeout_s`) and the target's lost timeout count from the capture
    ///   time plus this delay: at 300 ms every range sample was stale on arrival, and the height
    ///   was lost for good;
    /// - the range's height is predicted over it to the tick with the drone's own vertical
    ///   motion (descending at 1.5 m/s, a 0.3 s old range is 0.45 m high);
    /// - an observation captured after the newest attitude waits (in order, at most
    ///   [`DEFERRED_MAX`], for at most the delay plus `estimate.max_telemetry_gap_s`) until the
    ///   attitude of its capture time has arrived: the camera's frames are not delayed by the
    ///   link, and without the attitude of their capture every one of them was dropped (the
    ///   board never seen at 300 ms). So every observation is used a link delay late, and the
    ///   loss rules allow for it in `target_overdue_s`.
    ///
    /// Clamped to [0, [`MAX_LINK_DELAY_S`]]; a non-finite value is 0.
    pub fn set_link_delay(&mut self, one_way_s: f64) {
        self.link_delay_s = clamp_link_delay(one_way_s);
    }

    /// Forgets the target and the boat velocity (keeps the telemetry histories).
    pub fn reset_target(&mut self) {
        self.fix = None;
        self.seeded_ground_mps = None;
        self.vel_ref = None;
        self.window.clear();
        self.kalman = None;
        self.ground = None;
        self.ground_rejections = 0;
        self.innovation = None;
        self.counters.consecutive_rejections = 0;
        self.counters.window_len = 0;
    }

    /// Forgets everything but the counters (used when time went backwards: the histories no
    /// longer describe the past).
    pub fn reset_all(&mut self) {
        self.reset_target();
        self.deferred.clear();
        self.attitude.clear();
        self.velocity.clear();
        self.position.clear();
        self.odometry = Odometry::new(self.cfg.telemetry_history_len);
        self.range = None;
        self.range_recent.clear();
    }

    /// The counters so far.
    pub fn counters(&self) -> EstimatorCounters {
        self.counters
    }

    /// Takes in one tick's samples and observations (see [`Inputs`]).
    pub fn update(&mut self, inputs: &Inputs<'_>) {
        let now = inputs.now_s;
        if !now.is_finite() {
            return;
        }
        let horizon = now + self.cfg.future_tolerance_s;
        for a in inputs.attitude {
            let v = &a.value;
            let ok = a.time_s <= horizon
                && v.roll_rad.is_finite()
                && v.pitch_rad.is_finite()
                && v.yaw_rad.is_finite()
                && v.roll_rad.abs() <= std::f64::consts::PI
                && v.pitch_rad.abs() <= std::f64::consts::FRAC_PI_2;
            let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
            let clean = Attitude {
                yaw_rad: wrap_pi(v.yaw_rad),
                roll_rate_radps: fin(v.roll_rate_radps),
                pitch_rate_radps: fin(v.pitch_rate_radps),
                yaw_rate_radps: fin(v.yaw_rate_radps),
                ..*v
            };
            if !(ok && self.attitude.push(Timed::new(a.time_s, clean))) {
                self.counters.telemetry_dropped += 1;
            }
        }
        for s in inputs.velocity_ned_mps {
            let ok = s.time_s <= horizon && finite3(&s.value) && s.value.norm() <= MAX_PLAUSIBLE_SPEED_MPS;
            if ok && self.velocity.push(*s) {
                self.odometry.push(*s);
            } else {
                self.counters.telemetry_dropped += 1;
            }
        }
        for p in inputs.position_ned_m {
            let ok = p.time_s <= horizon && finite3(&p.value) && p.value.norm() <= MAX_PLAUSIBLE_POSITION_M;
            if !(ok && self.position.push(*p)) {
                self.counters.telemetry_dropped += 1;
            }
        }
        for r in inputs.range_m {
            let newer = self.range.is_none_or(|old| r.time_s > old.time_s);
            let ok = r.time_s.is_finite()
                && r.time_s <= horizon
                && r.value.is_finite()
                && r.value >= 0.0
                && r.value <= self.range_cfg.max_m
                && newer;
            if !ok {
                self.counters.telemetry_dropped += 1;
                continue;
            }
            let tilt_cos = match self.attitude.at(r.time_s, self.cfg.max_telemetry_gap_s).or(self.attitude.latest().map(|a| a.value)) {
                Some(a) => (a.roll_rad.cos() * a.pitch_rad.cos()).max(0.0),
                None => 1.0,
            };
            let sample = RangeSample { time_s: r.time_s, range_m: r.value, tilt_cos };
            self.range = Some(sample);
            if self.range_recent.len() == RANGE_RECENT {
                self.range_recent.pop_front();
            }
            self.range_recent.push_back(sample);
        }
        if let Some(fix) = self.fix {
            if now - fix.time_s >= self.cfg.reset_timeout_s {
                self.reset_target();
                self.counters.timeout_resets += 1;
            }
        }
        for obs in inputs.observations {
            if self.deferred.len() == DEFERRED_MAX {
                self.deferred.pop_front();
                self.counters.observations_dropped += 1;
            }
            self.deferred.push_back(*obs);
        }
        while let Some(obs) = self.deferred.front().copied() {
            if self.waits_for_telemetry(&obs, now) {
                break;
            }
            self.deferred.pop_front();
            self.observe(&obs, now);
        }
        self.counters.window_len = self.window_len();
    }

    fn window_len(&self) -> usize {
        match self.cfg.filter {
            BoatFilterKind::Window => self.window.len(),
            BoatFilterKind::Kalman => self.kalman.map_or(0, |f| f.updates()),
        }
    }

    /// The range sensor's vertical distance to what is below (range · cos roll · cos pitch) at
    /// `t_s`, interpolated between the samples around it; `None` unless samples lie on both sides
    /// within 0.1 s (a frame is 45 ms late, the range 20 Hz: the newest sample is too new while
    /// descending at 1.5 m/s).
    fn range_vertical_at(&self, t_s: f64) -> Option<f64> {
        let v = |r: &RangeSample| r.range_m * r.tilt_cos;
        let after = self.range_recent.iter().position(|r| r.time_s >= t_s)?;
        let b = &self.range_recent[after];
        if after == 0 {
            return ((b.time_s - t_s) <= 1e-9).then(|| v(b));
        }
        let a = &self.range_recent[after - 1];
        if t_s - a.time_s > 0.1 || b.time_s - t_s > 0.1 {
            return None;
        }
        let w = if b.time_s > a.time_s { (t_s - a.time_s) / (b.time_s - a.time_s) } else { 1.0 };
        Some(v(a) + (v(b) - v(a)) * w)
    }

    /// An observation captured after the newest attitude, while the link's delay may still bring
    /// it (never without a measured delay, nor one stamped beyond `future_tolerance_s`: it would
    /// hold up every later one).
    fn waits_for_telemetry(&self, obs: &TargetObservation, now: f64) -> bool {
        let tc = obs.capture_time_s();
        let behind = self.attitude.latest().is_none_or(|a| a.time_s < tc);
        let plausible = tc.is_finite() && tc <= now + self.cfg.future_tolerance_s;
        self.link_delay_s > 0.0 && plausible && behind && now - tc <= self.link_delay_s + self.cfg.max_telemetry_gap_s
    }

    fn observe(&mut self, obs: &TargetObservation, now: f64) {
        let tc = obs.capture_time_s();
        let fresh_enough = tc.is_finite() && tc <= now + self.cfg.future_tolerance_s && now - tc < self.cfg.reset_timeout_s;
        let in_order = self.fix.is_none_or(|f| tc > f.time_s);
        let att = if fresh_enough && in_order { self.attitude.at(tc, self.cfg.max_telemetry_gap_s) } else { None };
        let Some(att) = att else {
            self.counters.observations_dropped += 1;
            return;
        };
        let measured = match obs {
            TargetObservation::Camera(b) => {
                let p = b.position_cam_m;
                let ok = finite3(&p)
                    && p.z >= MIN_TARGET_DEPTH_M
                    && p.norm() <= MAX_TARGET_DISTANCE_M
                    && b.rotation_cam_board.iter().all(|x| x.is_finite());
                if ok {
                    let r_lb = rot_level_body(att.roll_rad, att.pitch_rad);
                    let mut ray = r_lb * self.r_body_cam * p;
                    // High up a tag's depth is its poorest coordinate, and a tilted camera turns
                    // a depth error into a horizontal one: rescale the camera ray to the range
                    // sensor's height when the two agree (estimate.range_depth_min_m).
                    if let Some(h) = self.range_vertical_at(tc) {
                        let agree = (ray.z - h).abs() <= self.range_cfg.max_camera_disagreement_m;
                        if h >= self.cfg.range_depth_min_m && ray.z > 0.0 && agree {
                            ray *= h / ray.z;
                        }
                    }
                    let p_level = ray + r_lb * self.mount_offset;
                    let x_board = r_lb * self.r_body_cam * b.rotation_cam_board * Vector3::x();
                    let yaw_rel = (x_board.x.hypot(x_board.y) > 1e-3).then(|| x_board.y.atan2(x_board.x));
                    Some((p_level, b.markers, yaw_rel))
                } else {
                    None
                }
            }
            TargetObservation::Level { position_level_m, board_yaw_level_rad, .. } => {
                let p = *position_level_m;
                let yaw_rel = board_yaw_level_rad.filter(|y| y.is_finite());
                (finite3(&p) && p.norm() <= MAX_TARGET_DISTANCE_M).then_some((p, MarkerUse::External, yaw_rel))
            }
        };
        let Some((p_level, marker, yaw_rel)) = measured else {
            self.counters.observations_dropped += 1;
            return;
        };
        let rel_ned = rot_z(att.yaw_rad) * p_level;
        if let Some(pred) = self.predict_ned(tc) {
            self.innovation = Some(rel_ned - pred);
        }
        let odometry_m = self.odometry.at(tc);
        let position_m = self.position.at(tc, self.cfg.max_telemetry_gap_s);
        let observed = rel_ned;
        let rel_ned = match self.cfg.filter {
            BoatFilterKind::Window => {
                self.velocity_sample(tc, rel_ned);
                rel_ned
            }
            BoatFilterKind::Kalman => match self.kalman_sample(tc, rel_ned, odometry_m) {
                Some(p) => p,
                None => return,
            },
        };
        self.ground_sample(tc, observed, position_m);
        self.fix = Some(Fix { time_s: tc, rel_ned, odometry_m, position_m, marker, board_yaw_ned: yaw_rel.map(|y| wrap_pi(y + att.yaw_rad)), arrived_s: now });
        self.counters.observations_accepted += 1;
    }

    fn kalman_params(&self) -> KalmanParams {
        let e = &self.cfg;
        KalmanParams {
            velocity_noise: e.kalman_velocity_noise,
            sigma_m: e.kalman_sigma_m,
            sigma_per_m: e.kalman_sigma_per_m,
            initial_velocity_sigma_mps: e.kalman_initial_velocity_sigma_mps,
            gate_sigma: e.kalman_gate_sigma,
            coupling_sigma: e.kalman_coupling_sigma,
            coupling_noise: e.kalman_coupling_noise,
        }
    }

    /// The Kalman filter takes in the observation `rel_ned` captured at `tc`; returns the
    /// filtered relative position (the vertical is the observation's), or `None` when the gate
    /// rejected it (it is then not a fix either). `max_consecutive_rejections` in a row restart
    /// the filter on the newest observation, keeping its velocity (with its initial σ).
    fn kalman_sample(&mut self, tc: f64, rel_ned: Vector3<f64>, odometry_m: Vector3<f64>) -> Option<Vector3<f64>> {
        let params = self.kalman_params();
        let drone_velocity = self
            .velocity
            .latest()
            .filter(|v| v.time_s >= tc - self.cfg.telemetry_timeout_s)
            .map_or(Vector2::zeros(), |v| v.value.xy());
        let vertical = self.velocity.at(tc, self.cfg.max_telemetry_gap_s).map_or(0.0, |v| v.z);
        let (rel, odo, distance) = (rel_ned.xy(), Motion { odometry_m: odometry_m.xy(), vertical_mps: vertical }, rel_ned.norm());
        let Some(filter) = self.kalman.as_mut() else {
            self.kalman = Some(BoatFilter::start(params, tc, rel, distance, odo, drone_velocity));
            return Some(rel_ned);
        };
        match filter.observe(tc, rel, distance, odo) {
            Outcome::Accepted => {
                self.counters.velocity_accepted += 1;
                self.counters.consecutive_rejections = 0;
                let p = filter.position();
                Some(Vector3::new(p.x, p.y, rel_ned.z))
            }
            Outcome::Rejected => {
                self.counters.velocity_rejected += 1;
                self.counters.consecutive_rejections += 1;
                if self.counters.consecutive_rejections < self.cfg.max_consecutive_rejections {
                    return None;
                }
                let w = filter.velocity();
                self.kalman = Some(BoatFilter::start(params, tc, rel, distance, odo, w));
                self.counters.window_resets += 1;
                self.counters.consecutive_rejections = 0;
                Some(rel_ned)
            }
        }
    }

    /// The ground-frame filter takes in an observation the velocity-frame estimate accepted,
    /// with the position estimate at its capture time as odometry (none: the filter stops).
    /// It keeps its own gate: `max_consecutive_rejections` in a row restart it on the newest.
    fn ground_sample(&mut self, tc: f64, rel_ned: Vector3<f64>, position_m: Option<Vector3<f64>>) {
        let Some(pos) = position_m else {
            self.ground = None;
            return;
        };
        // The position estimate does not carry the velocity's coupling: no coupling state.
        let params = KalmanParams { coupling_sigma: 0.0, ..self.kalman_params() };
        let (rel, odo, distance) = (rel_ned.xy(), Motion::level(pos.xy()), rel_ned.norm());
        let restart = |w: Vector2<f64>| Some(BoatFilter::start(params, tc, rel, distance, odo, w));
        match self.ground.as_mut() {
            None => {
                // Started at the velocity-frame estimate's `w`, with the initial σ.
                let w = self.kalman.map_or(Vector2::zeros(), |f| f.velocity());
                self.ground = restart(w);
            }
            Some(f) => match f.observe(tc, rel, distance, odo) {
                Outcome::Accepted => self.ground_rejections = 0,
                Outcome::Rejected => {
                    self.ground_rejections += 1;
                    if self.ground_rejections >= self.cfg.max_consecutive_rejections {
                        let w = f.velocity();
                        self.ground = restart(w);
                        self.ground_rejections = 0;
                    }
                }
            },
        }
    }

    /// The boat's ground velocity (NED horizontal, m/s) when the ground-frame filter's is valid.
    fn ground_velocity(&self) -> Option<Vector2<f64>> {
        self.ground
            .filter(|f| f.updates() >= self.cfg.min_velocity_samples.max(1) && f.velocity_sigma_mps() <= self.cfg.kalman_valid_velocity_sigma_mps)
            .map(|f| f.velocity())
            .or(self.seeded_ground_mps)
    }

    /// The position estimate at `t_s`, extrapolated past the newest sample with the newest
    /// velocity (the 10-50 ms between a sample and the tick).
    fn position_at(&self, t_s: f64) -> Option<Vector3<f64>> {
        let last = self.position.latest()?;
        if t_s <= last.time_s {
            return self.position.at(t_s, self.cfg.max_telemetry_gap_s);
        }
        let fresh_s = self.cfg.telemetry_timeout_s + self.link_delay_s;
        let v = self.velocity.latest().filter(|v| t_s - v.time_s < fresh_s).map_or(Vector3::zeros(), |v| v.value);
        (t_s - last.time_s < fresh_s).then(|| last.value + v * (t_s - last.time_s))
    }

    /// The boat velocity (NED, m/s) the feed-forward and the prediction use, valid or not.
    fn boat_velocity(&self) -> Option<Vector3<f64>> {
        match self.cfg.filter {
            BoatFilterKind::Window => self.window_mean(),
            BoatFilterKind::Kalman => self.kalman.map(|f| {
                // At the newest vertical speed: a change of the descent moves it at once.
                let vertical = self.velocity.latest().map_or(f64::NAN, |v| v.value.z);
                let w = f.velocity_at(vertical);
                Vector3::new(w.x, w.y, 0.0)
            }),
        }
    }

    fn window_mean(&self) -> Option<Vector3<f64>> {
        if self.window.is_empty() {
            return None;
        }
        Some(self.window.iter().sum::<Vector3<f64>>() / self.window.len() as f64)
    }

    fn velocity_valid(&self) -> bool {
        match self.cfg.filter {
            BoatFilterKind::Window => self.window.len() >= self.cfg.min_velocity_samples.max(1),
            BoatFilterKind::Kalman => self.kalman.is_some_and(|f| {
                f.updates() >= self.cfg.min_velocity_samples.max(1) && f.velocity_sigma_mps() <= self.cfg.kalman_valid_velocity_sigma_mps
            }),
        }
    }

    fn velocity_sample(&mut self, tc: f64, rel_ned: Vector3<f64>) {
        let Some((tr, pr)) = self.vel_ref else {
            self.vel_ref = Some((tc, rel_ned));
            return;
        };
        let ts = tc - tr;
        if ts < self.cfg.min_sample_dt_s {
            // Too close to the reference: keep the reference, difference over a longer Ts next time.
            self.counters.velocity_skipped += 1;
            return;
        }
        let drone_fresh = self.velocity.latest().is_some_and(|v| v.time_s >= tc - self.cfg.telemetry_timeout_s);
        let v_drone = if drone_fresh { self.velocity.mean_over(tr, tc) } else { None };
        let (true, Some(v_drone)) = (ts <= self.cfg.max_sample_dt_s, v_drone) else {
            // A gap too long to difference across, or no drone velocity: restart from here.
            self.counters.velocity_skipped += 1;
            self.vel_ref = Some((tc, rel_ned));
            return;
        };
        let v = (rel_ned - pr) / ts + v_drone;
        if !finite3(&v) {
            self.counters.velocity_skipped += 1;
            self.vel_ref = Some((tc, rel_ned));
            return;
        }
        let n = self.cfg.velocity_window_n.max(1);
        if let Some(mean) = self.window_mean() {
            if self.window.len() * 2 >= n && (v - mean).norm() > self.cfg.outlier_gate_mps {
                self.counters.velocity_rejected += 1;
                self.counters.consecutive_rejections += 1;
                if self.counters.consecutive_rejections >= self.cfg.max_consecutive_rejections {
                    // The boat really changed speed: restart the window from this sample.
                    self.window.clear();
                    self.window.push_back(v);
                    self.counters.window_resets += 1;
                    self.counters.consecutive_rejections = 0;
                    self.vel_ref = Some((tc, rel_ned));
                }
                // Otherwise keep the reference: this frame may be the outlier.
                return;
            }
        }
        self.counters.consecutive_rejections = 0;
        if self.window.len() >= n {
            self.window.pop_front();
        }
        self.window.push_back(v);
        self.counters.velocity_accepted += 1;
        self.vel_ref = Some((tc, rel_ned));
        self.detect_speed_change();
    }

    /// The speed-change test (`estimate.change_gate_mps`): the newest `change_samples` against
    /// the older rest of the window; on a change, only the newest stay.
    fn detect_speed_change(&mut self) {
        let m = self.cfg.change_samples;
        let len = self.window.len();
        if self.cfg.change_gate_mps <= 0.0 || m == 0 || len < 2 * m {
            return;
        }
        let newest = self.window.iter().skip(len - m).sum::<Vector3<f64>>() / m as f64;
        let older = self.window.iter().take(len - m).sum::<Vector3<f64>>() / (len - m) as f64;
        if (newest - older).norm() > self.cfg.change_gate_mps {
            self.window.drain(..len - m);
            self.counters.speed_changes += 1;
        }
    }

    /// The relative position (NED-aligned) predicted to `t_s` from the last fix.
    fn predict_ned(&self, t_s: f64) -> Option<Vector3<f64>> {
        let fix = self.fix?;
        let dt = (t_s - fix.time_s).clamp(0.0, self.cfg.reset_timeout_s);
        // The boat moves horizontally (its heave is centimetres): its vertical estimate, mostly
        // the board's depth noise, is not carried forward.
        let v_boat = if self.velocity_valid() { self.boat_velocity().unwrap_or_default() } else { Vector3::zeros() };
        let v_boat = Vector3::new(v_boat.x, v_boat.y, 0.0);
        let drone_moved = self.odometry.at(fix.time_s + dt) - fix.odometry_m;
        let p = fix.rel_ned + v_boat * dt - drone_moved;
        // Lost: over the next lost timeout, over to the ground frame (module doc, 5.).
        let blend = ((dt - self.lost_timeout_s) / self.lost_timeout_s.max(1e-3)).clamp(0.0, 1.0);
        let ground = match (blend > 0.0, self.ground_velocity(), fix.position_m, self.position_at(fix.time_s + dt)) {
            (true, Some(w), Some(p0), Some(p1)) => Some(fix.rel_ned + Vector3::new(w.x, w.y, 0.0) * dt - (p1 - p0)),
            _ => None,
        };
        let p = ground.map_or(p, |g| p + (g - p) * blend);
        finite3(&p).then_some(p)
    }

    /// The estimate at the tick's time `now_s` (call after [`TargetEstimator::update`]).
    pub fn estimate(&self, now_s: f64) -> TargetEstimate {
        let yaw = self.attitude.at(now_s, f64::INFINITY).map_or(0.0, |a| a.yaw_rad);
        let to_level = rot_z(-yaw);
        let age = self.fix.map(|f| (now_s - f.time_s).max(0.0)).filter(|a| a.is_finite());
        let overdue = age.map(|a| (a - self.link_delay_s).max(0.0));
        let target_valid = overdue.is_some_and(|a| a < self.lost_timeout_s);
        let relative_ned = if now_s.is_finite() { self.predict_ned(now_s) } else { None };
        let relative_level = relative_ned.map(|r| to_level * r);
        let velocity_valid = self.velocity_valid();
        let boat_ned = if velocity_valid { self.boat_velocity().filter(finite3) } else { None };
        let board_yaw_rel = match self.fix {
            Some(f) if target_valid => f.board_yaw_ned.map(|y| wrap_pi(y - yaw)),
            _ => None,
        };
        let drone_velocity = self
            .velocity
            .latest()
            .filter(|v| now_s - v.time_s < self.cfg.telemetry_timeout_s + self.link_delay_s)
            .map(|v| v.value);
        let camera_h = match relative_level {
            Some(p) if target_valid && p.z.is_finite() => Some((p.z - self.range_cfg.camera_height_offset_m).max(0.0)),
            _ => None,
        };
        let range_h = match self.range {
            Some(r) if (now_s - r.time_s) < self.range_cfg.timeout_s + self.link_delay_s => {
                // Predicted over the link's delay with the drone's own vertical motion (the
                // odometry: integrated where samples exist, the newest velocity after them).
                let ahead = (now_s - r.time_s).clamp(0.0, self.link_delay_s);
                let sunk = self.odometry.at(r.time_s + ahead).z - self.odometry.at(r.time_s).z;
                let sunk = if sunk.is_finite() { sunk } else { 0.0 };
                Some((r.range_m * r.tilt_cos - self.range_cfg.offset_m - sunk).max(0.0))
            }
            _ => None,
        };
        let (height_m, height_source) = match (range_h, camera_h) {
            // A tilted drone's ray can miss the deck and read the water 1.25 m further down: while
            // the board is in view, a range that disagrees with it is not believed.
            (Some(r), Some(c)) if (r - c).abs() > self.range_cfg.max_camera_disagreement_m => (Some(c), HeightSource::Camera),
            (Some(r), _) => (Some(r), HeightSource::Range),
            (None, Some(c)) => (Some(c), HeightSource::Camera),
            (None, None) => (None, HeightSource::None),
        };
        let mut counters = self.counters;
        counters.window_len = self.window_len();
        TargetEstimate {
            target_valid,
            velocity_valid,
            target_age_s: age,
            target_overdue_s: overdue,
            target_unseen_s: self.fix.map(|f| (now_s - f.arrived_s).max(0.0)).filter(|a| a.is_finite()),
            relative_level_m: relative_level,
            relative_ned_m: relative_ned,
            boat_velocity_ned_mps: boat_ned,
            boat_velocity_level_mps: boat_ned.map(|v| to_level * v),
            board_yaw_rel_rad: board_yaw_rel,
            marker: if target_valid { self.fix.map_or(MarkerUse::None, |f| f.marker) } else { MarkerUse::None },
            height_m: height_m.filter(|h| h.is_finite()),
            height_source: if height_m.is_some_and(|h| h.is_finite()) { height_source } else { HeightSource::None },
            drone_velocity_ned_mps: drone_velocity,
            yaw_rad: yaw,
            innovation_ned_m: self.innovation,
            counters,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::BoardObservation;

    fn cfg_no_mount() -> ControllerConfig {
        let mut c = ControllerConfig::default();
        c.mount.offset_body_m = [0.0; 3];
        c.range.offset_m = 0.15; // the hand-computed heights below assume it
        c.range.camera_height_offset_m = 0.15;
        c
    }

    /// The default config with the paper's window instead of the Kalman filter.
    fn window() -> ControllerConfig {
        let mut c = ControllerConfig::default();
        c.estimate.filter = BoatFilterKind::Window;
        c
    }

    fn att(t: f64, roll: f64, pitch: f64, yaw: f64) -> Timed<Attitude> {
        Timed::new(t, Attitude { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, ..Default::default() })
    }

    fn cam(t: f64, p: Vector3<f64>) -> TargetObservation {
        TargetObservation::Camera(BoardObservation {
            capture_time_s: t,
            position_cam_m: p,
            rotation_cam_board: Matrix3::identity(),
            markers: MarkerUse::Large,
            reprojection_rms_px: 0.3,
        })
    }

    fn level(t: f64, x: f64, y: f64, z: f64) -> TargetObservation {
        TargetObservation::Level { capture_time_s: t, position_level_m: Vector3::new(x, y, z), board_yaw_level_rad: None }
    }

    struct Feed<'a> {
        now: f64,
        att: &'a [Timed<Attitude>],
        vel: &'a [Timed<Vector3<f64>>],
        range: &'a [Timed<f64>],
        obs: &'a [TargetObservation],
    }

    fn feed(e: &mut TargetEstimator, f: Feed<'_>) -> TargetEstimate {
        let inputs = Inputs {
            now_s: f.now,
            attitude: f.att,
            velocity_ned_mps: f.vel,
            position_ned_m: &[],
            range_m: f.range,
            landed: None,
            observations: f.obs,
            command: None,
        };
        e.update(&inputs);
        e.estimate(f.now)
    }

    fn close(a: Vector3<f64>, b: Vector3<f64>, tol: f64) {
        assert!((a - b).abs().max() < tol, "{a:?} != {b:?}");
    }

    #[test]
    fn level_frame_transform_with_known_pitch_and_roll() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        // Pitch up 10 degrees, target straight down the optical axis 5 m away: the optical axis
        // tilts forward, so the target is ahead: (5 sin 10°, 0, 5 cos 10°).
        let p = 10f64.to_radians();
        let est = feed(&mut e, Feed { now: 1.0, att: &[att(0.99, 0.0, p, 0.0)], vel: &[], range: &[], obs: &[cam(0.99, Vector3::new(0.0, 0.0, 5.0))] });
        close(est.relative_level_m.unwrap(), Vector3::new(0.868_240_888_3, 0.0, 4.924_038_765_1), 1e-9);

        // Roll right 0.2 rad: the optical axis tilts left: (0, -5 sin 0.2, 5 cos 0.2).
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let est = feed(&mut e, Feed { now: 1.0, att: &[att(0.99, 0.2, 0.0, 0.0)], vel: &[], range: &[], obs: &[cam(0.99, Vector3::new(0.0, 0.0, 5.0))] });
        close(est.relative_level_m.unwrap(), Vector3::new(0.0, -0.993_346_653_3, 4.900_332_889_2), 1e-9);
    }

    #[test]
    fn mount_offset_and_axes() {
        // Default mount: camera x = body y, camera y = -body x, offset (0.02, 0, 0.03).
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let est = feed(&mut e, Feed { now: 1.0, att: &[att(0.99, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[cam(0.99, Vector3::new(0.1, 0.2, 3.0))] });
        close(est.relative_level_m.unwrap(), Vector3::new(-0.18, 0.1, 3.03), 1e-12);
    }

    #[test]
    fn camera_ray_rescaled_to_the_range_high_up() {
        // Pitched 0.3 rad, the camera sees the board along its optical axis at a depth 5 %
        // short (4.75 m instead of 5.0 m; within the 0.5 m agreement gate). The range sensor says 5.0 m vertically: the ray is
        // rescaled, and the horizontal position comes out as 5 tan(0.3), not 4.75 sin(0.3).
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let pitch = 0.3f64;
        let range = [Timed::new(1.0, 5.0 / pitch.cos())];
        let a = [att(1.0, 0.0, pitch, 0.0)];
        let est = feed(&mut e, Feed { now: 1.05, att: &a, vel: &[], range: &range, obs: &[cam(1.0, Vector3::new(0.0, 0.0, 4.75))] });
        close(est.relative_level_m.unwrap(), Vector3::new(5.0 * pitch.tan(), 0.0, 5.0), 1e-9);
        // Below range_depth_min_m (1.5 m) the tag's own depth is kept.
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let range = [Timed::new(1.0, 1.0 / pitch.cos())];
        let est = feed(&mut e, Feed { now: 1.05, att: &a, vel: &[], range: &range, obs: &[cam(1.0, Vector3::new(0.0, 0.0, 0.9))] });
        close(est.relative_level_m.unwrap(), Vector3::new(0.9 * pitch.sin(), 0.0, 0.9 * pitch.cos()), 1e-9);
    }

    #[test]
    fn camera_ray_uses_the_range_at_the_capture_time() {
        // Descending: the range read 5.2 m at 0.95 s and 5.0 m at 1.05 s; the frame captured at
        // 1.00 s (delivered late) is rescaled to 5.1 m, not to the newest 5.0 m.
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let a = [att(0.95, 0.0, 0.0, 0.0), att(1.05, 0.0, 0.0, 0.0)];
        let range = [Timed::new(0.95, 5.2), Timed::new(1.05, 5.0)];
        let est = feed(&mut e, Feed { now: 1.06, att: &a, vel: &[], range: &range, obs: &[cam(1.0, Vector3::new(0.0, 0.3, 4.9))] });
        let p = est.relative_level_m.unwrap();
        assert!((p.z - 5.1).abs() < 1e-9 && (p.x + 0.3 * 5.1 / 4.9).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn attitude_interpolated_at_capture_time() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        // Samples at 1.00 (pitch 0) and 1.02 (pitch 0.2); a frame captured at 1.01 arriving at
        // 1.05 is rotated with pitch 0.1, not with the newest 0.2.
        let a = [att(1.0, 0.0, 0.0, 0.0), att(1.02, 0.0, 0.2, 0.0)];
        let est = feed(&mut e, Feed { now: 1.05, att: &a, vel: &[], range: &[], obs: &[cam(1.01, Vector3::new(0.0, 0.0, 5.0))] });
        close(est.relative_level_m.unwrap(), Vector3::new(5.0 * 0.1f64.sin(), 0.0, 5.0 * 0.1f64.cos()), 1e-9);
        // A frame captured where no attitude is known is dropped.
        let est = feed(&mut e, Feed { now: 1.6, att: &[], vel: &[], range: &[], obs: &[cam(1.5, Vector3::new(0.0, 0.0, 5.0))] });
        assert_eq!(est.counters.observations_dropped, 1);
    }

    #[test]
    fn relative_position_is_heading_free() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        // Seen 2 m ahead while heading north; the drone then yaws 90° right (east) without moving:
        // the target (north of the drone) is now on the left.
        feed(&mut e, Feed { now: 1.0, att: &[att(0.98, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[level(0.98, 2.0, 0.0, 3.0)] });
        let yaw = std::f64::consts::FRAC_PI_2;
        let est = feed(&mut e, Feed { now: 1.1, att: &[att(1.09, 0.0, 0.0, yaw)], vel: &[], range: &[], obs: &[] });
        close(est.relative_level_m.unwrap(), Vector3::new(0.0, -2.0, 3.0), 1e-9);
        close(est.relative_ned_m.unwrap(), Vector3::new(2.0, 0.0, 3.0), 1e-9);
    }

    /// Feeds level observations at `(t, x)` with a stationary level drone; returns the estimate.
    fn run_track(e: &mut TargetEstimator, frames: &[(f64, f64)], v_drone: f64) -> TargetEstimate {
        let mut last = None;
        for &(t, x) in frames {
            let a = [att(t, 0.0, 0.0, 0.0)];
            let v = [Timed::new(t, Vector3::new(v_drone, 0.0, 0.0))];
            last = Some(feed(e, Feed { now: t + 0.001, att: &a, vel: &v, range: &[], obs: &[level(t, x, 0.0, 3.0)] }));
        }
        last.unwrap()
    }

    /// A boat at 1 m/s seen for 2 s from a hovering drone whose velocity estimate is 0.5 m/s off
    /// sideways while it is seen (a climb's coupling, as on PX4 SIH) and exact afterwards, its
    /// position estimate exact throughout; then 10 s blind. The predicted target minus the truth.
    fn blind_prediction_error(with_positions: bool) -> Vector3<f64> {
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let truth = |t: f64| Vector3::new(2.0 + t, 0.0, 4.0);
        let dt = 1.0 / 30.0;
        let mut last = None;
        for i in 0..=360 {
            let t = i as f64 * dt;
            let bias = if t < 2.0 { 0.5 } else { 0.0 };
            let vel = [Timed::new(t, Vector3::new(0.0, bias, 0.0))];
            let pos = [Timed::new(t, Vector3::zeros())];
            let p = truth(t);
            let obs: Vec<_> = if t < 2.0 { vec![level(t, p.x, p.y, p.z)] } else { vec![] };
            let inputs = Inputs {
                now_s: t + 0.001,
                attitude: &[att(t, 0.0, 0.0, 0.0)],
                velocity_ned_mps: &vel,
                position_ned_m: if with_positions { &pos } else { &[] },
                range_m: &[],
                landed: None,
                observations: &obs,
                command: None,
            };
            e.update(&inputs);
            last = Some((t + 0.001, e.estimate(t + 0.001)));
        }
        let (t, est) = last.unwrap();
        assert!(!est.target_valid && est.target_age_s.unwrap() > 9.9);
        est.relative_ned_m.unwrap() - truth(t)
    }

    #[test]
    fn a_lost_target_is_predicted_in_the_ground_frame_of_the_position_estimate() {
        // In the velocity frame the boat's w carries the 0.5 m/s bias of the view, and the
        // prediction keeps it for 10 s after the bias has gone: 5 m off.
        let air = blind_prediction_error(false);
        assert!((air.y - 5.0).abs() < 0.3 && air.x.abs() < 0.3, "{air:?}");
        // With the position estimate as the ground-frame odometry: on the boat.
        let ground = blind_prediction_error(true);
        assert!(ground.xy().norm() < 0.3, "{ground:?}");
    }

    #[test]
    fn a_track_carries_the_boat_over_a_restart() {
        // A boat at 1 m/s north seen for 2 s from a drone hovering at the origin of the
        // autopilot's frame; its track handed to a fresh estimator (a restarted daemon) whose
        // clock reads 5 s less, 3 s later, the drone now 4 m north at 10 m up (the autopilot's
        // position estimate, which outlives the companion).
        let mut old = TargetEstimator::new(&ControllerConfig::default());
        let truth = |t: f64| Vector3::new(2.0 + t, 0.0, 4.0);
        let dt = 1.0 / 30.0;
        for i in 0..=60 {
            let t = i as f64 * dt;
            let p = truth(t);
            let inputs = Inputs {
                now_s: t + 0.001,
                attitude: &[att(t, 0.0, 0.0, 0.0)],
                velocity_ned_mps: &[Timed::new(t, Vector3::zeros())],
                position_ned_m: &[Timed::new(t, Vector3::zeros())],
                range_m: &[],
                landed: None,
                observations: &[level(t, p.x, p.y, p.z)],
                command: None,
            };
            old.update(&inputs);
        }
        let track = old.track().expect("a track with position and ground velocity");
        assert!((track.ground_velocity_ned_mps[0] - 1.0).abs() < 0.1, "{track:?}");
        let shift = 5.0;
        let seeded = Track { time_s: track.time_s - shift, ..track };
        let mut new = TargetEstimator::new(&ControllerConfig::default());
        assert!(new.seed(&seeded, 2.0 + 3.0 - shift));
        let now = 2.0 + 3.0 - shift;
        let drone = Vector3::new(4.0, 0.0, -6.0);
        let inputs = Inputs {
            now_s: now,
            attitude: &[att(now, 0.0, 0.0, 0.0)],
            velocity_ned_mps: &[Timed::new(now, Vector3::zeros())],
            position_ned_m: &[Timed::new(now, drone)],
            range_m: &[],
            landed: None,
            observations: &[],
            command: None,
        };
        new.update(&inputs);
        let est = new.estimate(now);
        assert!(!est.target_valid && (est.target_age_s.unwrap() - 3.0).abs() < 0.01);
        // The board is at 2 + 5 = 7 m north of the origin: 3 m ahead of the drone.
        let rel = est.relative_ned_m.unwrap();
        assert!((rel.x - 3.0).abs() < 0.3 && rel.y.abs() < 0.1, "{rel:?}");
        // A second seed, a fix of its own, or a broken or stale track are refused.
        assert!(!new.seed(&seeded, now));
        let mut fresh = TargetEstimator::new(&ControllerConfig::default());
        for bad in [
            Track { time_s: f64::NAN, ..seeded },
            Track { relative_ned_m: [f64::INFINITY, 0.0, 0.0], ..seeded },
            Track { ground_velocity_ned_mps: [500.0, 0.0], ..seeded },
            Track { time_s: now - 25.0, ..seeded },
            Track { time_s: now + 1.0, ..seeded },
        ] {
            assert!(!fresh.seed(&bad, now), "{bad:?}");
        }
    }

    #[test]
    fn boat_velocity_mean_with_uneven_dt() {
        let mut e = TargetEstimator::new(&window());
        // Ts = 0.03, 0.04, 0.03; Δx = 0.03, 0.06, 0.03 → samples 1.0, 1.5, 1.0 m/s. Drone still.
        let est = run_track(&mut e, &[(1.0, 0.0), (1.03, 0.03), (1.07, 0.09), (1.10, 0.12)], 0.0);
        assert_eq!(est.counters.window_len, 3);
        assert!(!est.velocity_valid); // needs 5
        let est = run_track(&mut e, &[(1.15, 0.17), (1.20, 0.22)], 0.0); // 1.0, 1.0
        assert!(est.velocity_valid);
        let v = est.boat_velocity_ned_mps.unwrap();
        assert!((v.x - 5.5 / 5.0).abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn drone_velocity_is_added() {
        let mut e = TargetEstimator::new(&window());
        // The drone flies north at 2 m/s and the target stays 1 m ahead: the boat does 2 m/s.
        let frames: Vec<(f64, f64)> = (0..8).map(|i| (1.0 + i as f64 / 30.0, 1.0)).collect();
        let est = run_track(&mut e, &frames, 2.0);
        close(est.boat_velocity_ned_mps.unwrap(), Vector3::new(2.0, 0.0, 0.0), 1e-9);
    }

    #[test]
    fn ts_gate_skips_and_restarts() {
        let mut e = TargetEstimator::new(&window());
        // 0.005 s after the reference: too short, skipped, the reference is kept, so the next
        // frame differences over 0.04 s: (0.04)/0.04 = 1 m/s.
        run_track(&mut e, &[(1.0, 0.0), (1.005, 0.5)], 0.0);
        let est = run_track(&mut e, &[(1.04, 0.04)], 0.0);
        assert_eq!(est.counters.velocity_skipped, 1);
        assert_eq!(est.counters.window_len, 1);
        assert!((e.window_mean().unwrap().x - 1.0).abs() < 1e-9);
        // A 0.6 s gap: no sample, the differencing restarts from that frame.
        let est = run_track(&mut e, &[(1.64, 5.0), (1.68, 5.04)], 0.0);
        assert_eq!(est.counters.velocity_skipped, 2);
        assert_eq!(est.counters.window_len, 2);
        assert!((e.window_mean().unwrap().x - 1.0).abs() < 1e-9);
    }

    /// Frame interval of the steady tracks: 1/32 s, exact in binary so timeouts compare exactly.
    const DT: f64 = 0.03125;

    fn steady(e: &mut TargetEstimator, t0: f64, n: usize, speed: f64) -> (f64, f64) {
        let frames: Vec<(f64, f64)> = (0..n).map(|i| (t0 + i as f64 * DT, speed * (t0 + i as f64 * DT))).collect();
        run_track(e, &frames, 0.0);
        *frames.last().unwrap()
    }

    #[test]
    fn the_speed_change_gate_restarts_the_window_when_enabled() {
        // 1 m/s for 13 frames, then 3 m/s (a boat speeding up, positions continuous).
        let frames: Vec<(f64, f64)> = (0..22)
            .map(|i| {
                let t = 1.0 + i as f64 * DT;
                (t, if i < 13 { t } else { 1.0 + 12.0 * DT + 3.0 * (t - 1.0 - 12.0 * DT) })
            })
            .collect();
        let fly = |gate: f64| {
            let mut cfg = window();
            cfg.estimate.velocity_window_n = 12;
            cfg.estimate.change_gate_mps = gate;
            cfg.estimate.change_samples = 6;
            let mut e = TargetEstimator::new(&cfg);
            run_track(&mut e, &frames, 0.0)
        };
        let on = fly(0.8);
        // Twice: the first restart keeps the newest 6, half of them still at 1 m/s.
        assert_eq!(on.counters.speed_changes, 2);
        assert!((on.boat_velocity_ned_mps.unwrap().x - 3.0).abs() < 1e-6, "{:?}", on.boat_velocity_ned_mps);
        // Off (the default): the window of 12 still mixes both speeds 9 frames after the change.
        let off = fly(0.0);
        assert_eq!(off.counters.speed_changes, 0);
        let v = off.boat_velocity_ned_mps.unwrap().x;
        assert!(v > 1.5 && v < 2.9, "{v}");
        assert_eq!(ControllerConfig::default().estimate.change_gate_mps, 0.0);
    }

    #[test]
    fn outlier_rejected_and_counted() {
        let mut cfg = window();
        cfg.estimate.velocity_window_n = 12;
        let mut e = TargetEstimator::new(&cfg);
        let (t, x) = steady(&mut e, 1.0, 9, 1.0); // 8 samples at 1 m/s (>= n/2 = 7.5)
        // One frame 0.3 m off: (DT + 0.3)/DT = 10.6 m/s, 9.6 from the mean > 4: rejected.
        let est = run_track(&mut e, &[(t + DT, x + DT + 0.3)], 0.0);
        assert_eq!(est.counters.velocity_rejected, 1);
        assert_eq!(est.counters.window_len, 8);
        assert!((est.boat_velocity_ned_mps.unwrap().x - 1.0).abs() < 1e-9);
        // The next good frame differences against the kept reference: 2 DT / 2 DT = 1 m/s.
        let est = run_track(&mut e, &[(t + 2.0 * DT, x + 2.0 * DT)], 0.0);
        assert_eq!(est.counters.window_len, 9);
        assert_eq!(est.counters.consecutive_rejections, 0);
        assert!((est.boat_velocity_ned_mps.unwrap().x - 1.0).abs() < 1e-9);
        // A sample 3.9 m/s off the mean (inside the 4 m/s gate) is accepted.
        let est = run_track(&mut e, &[(t + 3.0 * DT, x + 2.0 * DT + DT * 4.9)], 0.0);
        assert_eq!(est.counters.velocity_rejected, 1);
        assert_eq!(est.counters.window_len, 10);
    }

    #[test]
    fn consecutive_rejections_reset_the_window() {
        let mut e = TargetEstimator::new(&window());
        let (t, x) = steady(&mut e, 1.0, 9, 1.0);
        // The boat jumps to 7 m/s: rejected 4 times, the 5th rejection resets the window.
        for k in 1..=4 {
            let tk = t + DT * k as f64;
            let est = run_track(&mut e, &[(tk, x + 7.0 * DT * k as f64)], 0.0);
            assert_eq!(est.counters.consecutive_rejections, k);
            assert_eq!(est.counters.window_resets, 0);
        }
        let est = run_track(&mut e, &[(t + 5.0 * DT, x + 7.0 * 5.0 * DT)], 0.0);
        assert_eq!(est.counters.window_resets, 1);
        assert_eq!(est.counters.velocity_rejected, 5);
        assert_eq!(est.counters.window_len, 1);
        assert!((e.window_mean().unwrap().x - 7.0).abs() < 1e-9);
    }

    #[test]
    fn the_kalman_filter_adds_the_drones_velocity() {
        // The default filter. The drone flies north at 2 m/s (its estimate, bias and all) and the
        // target stays 1 m ahead: w, what the drone must fly to stay over it, is 2 m/s, from the
        // first observation on; valid after `min_velocity_samples` once its σ has shrunk.
        assert_eq!(ControllerConfig::default().estimate.filter, BoatFilterKind::Kalman);
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let frames: Vec<(f64, f64)> = (0..4).map(|i| (1.0 + i as f64 / 30.0, 1.0)).collect();
        assert!(!run_track(&mut e, &frames, 2.0).velocity_valid);
        let frames: Vec<(f64, f64)> = (4..12).map(|i| (1.0 + i as f64 / 30.0, 1.0)).collect();
        let est = run_track(&mut e, &frames, 2.0);
        assert!(est.velocity_valid);
        close(est.boat_velocity_ned_mps.unwrap(), Vector3::new(2.0, 0.0, 0.0), 1e-9);
        assert_eq!(est.counters.window_len, 12);
    }

    #[test]
    fn the_kalman_filter_finds_a_boat_under_a_hovering_drone() {
        // Boat 1.5 m/s north from 1 m ahead, drone still, 30 Hz for 1 s.
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let frames: Vec<(f64, f64)> = (0..31).map(|i| (1.0 + i as f64 / 30.0, 1.0 + 1.5 * i as f64 / 30.0)).collect();
        let est = run_track(&mut e, &frames, 0.0);
        assert!(est.velocity_valid);
        let v = est.boat_velocity_ned_mps.unwrap();
        assert!((v.x - 1.5).abs() < 0.02 && v.y.abs() < 1e-9 && v.z == 0.0, "{v:?}");
        // The relative position is the filter's, predicted to the estimate's time.
        let p = e.estimate(2.1).relative_ned_m.unwrap();
        assert!((p.x - (2.5 + 1.5 * 0.1)).abs() < 0.01, "{p:?}");
    }

    #[test]
    fn the_kalman_filter_gates_an_outlier_and_restarts_on_a_jump() {
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let (t, x) = steady(&mut e, 1.0, 32, 1.0);
        // One frame 1 m off: rejected, not a fix (the estimate stays on the prediction).
        let est = run_track(&mut e, &[(t + DT, x + DT + 1.0)], 0.0);
        assert_eq!((est.counters.velocity_rejected, est.counters.consecutive_rejections), (1, 1));
        assert!((est.relative_ned_m.unwrap().x - (x + DT)).abs() < 0.02, "{:?}", est.relative_ned_m);
        assert!(est.target_age_s.unwrap() > DT);
        // The next good frame is taken in again.
        let est = run_track(&mut e, &[(t + 2.0 * DT, x + 2.0 * DT)], 0.0);
        assert_eq!(est.counters.consecutive_rejections, 0);
        // The target jumps 3 m (and stays): the 5th rejection in a row restarts the filter there,
        // keeping its velocity.
        for k in 3..=7 {
            let tk = t + k as f64 * DT;
            run_track(&mut e, &[(tk, tk + 3.0)], 0.0);
        }
        let est = e.estimate(t + 7.0 * DT);
        assert_eq!((est.counters.window_resets, est.counters.velocity_rejected), (1, 6));
        assert!((est.relative_ned_m.unwrap().x - (t + 7.0 * DT + 3.0)).abs() < 1e-9);
        assert!((est.boat_velocity_ned_mps.map_or(1.0, |v| v.x) - 1.0).abs() < 0.05);
    }

    #[test]
    fn dead_reckoning_uses_the_drones_whole_path() {
        // Target seen 5 m ahead at t = 1 (boat velocity unknown: taken as 0). The drone then
        // accelerates from 0 to 4 m/s over 8 s: 240 velocity samples at 30 Hz, more than the
        // telemetry history holds. It has flown 16 m, so the target is 11 m behind it.
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        feed(&mut e, Feed { now: 1.0, att: &[att(1.0, 0.0, 0.0, 0.0)], vel: &[Timed::new(1.0, Vector3::zeros())], range: &[], obs: &[level(1.0, 5.0, 0.0, 3.0)] });
        let mut est = None;
        for k in 1..=240 {
            let t = 1.0 + k as f64 / 30.0;
            let v = Vector3::new(4.0 * (t - 1.0) / 8.0, 0.0, 0.0);
            est = Some(feed(&mut e, Feed { now: t, att: &[att(t, 0.0, 0.0, 0.0)], vel: &[Timed::new(t, v)], range: &[], obs: &[] }));
        }
        let p = est.unwrap().relative_ned_m.unwrap();
        assert!((p.x - (5.0 - 16.0)).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn timeout_resets_everything() {
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let (t, _) = steady(&mut e, 1.0, 9, 1.0);
        // Just before the 20 s reset timeout: still there (predicted), but not valid.
        let est = feed(&mut e, Feed { now: t + 19.999_999, att: &[], vel: &[], range: &[], obs: &[] });
        assert!(est.relative_level_m.is_some() && !est.target_valid && est.velocity_valid);
        assert_eq!(est.counters.timeout_resets, 0);
        let est = feed(&mut e, Feed { now: t + 20.0, att: &[], vel: &[], range: &[], obs: &[] });
        assert!(est.relative_level_m.is_none() && !est.velocity_valid && est.target_age_s.is_none());
        assert_eq!(est.counters.timeout_resets, 1);
        assert_eq!(est.counters.window_len, 0);
    }

    #[test]
    fn target_valid_until_lost_timeout() {
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        feed(&mut e, Feed { now: 10.0, att: &[att(10.0, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[level(10.0, 1.0, 0.0, 3.0)] });
        assert!(e.estimate(10.499_999).target_valid);
        assert!(!e.estimate(10.5).target_valid);
    }

    #[test]
    fn prediction_compensates_latency() {
        let mut e = TargetEstimator::new(&window());
        // Boat at 1 m/s north, drone still.
        let (t, x) = steady(&mut e, 1.0, 9, 1.0);
        let est = e.estimate(t + 0.1);
        assert!((est.relative_level_m.unwrap().x - (x + 0.1)).abs() < 1e-9);
        // Drone flying north at 3 m/s after the frame: the gap closes at 2 m/s.
        feed(&mut e, Feed { now: t + 0.05, att: &[], vel: &[Timed::new(t + 0.01, Vector3::new(3.0, 0.0, 0.0))], range: &[], obs: &[] });
        // Drone velocity over [t, t+0.1]: 0 → 3 linearly in 0.01 s, then 3: mean 2.85.
        let est = e.estimate(t + 0.1);
        assert!((est.relative_level_m.unwrap().x - (x + (1.0 - 2.85) * 0.1)).abs() < 1e-9, "{:?}", est.relative_level_m);
        // Innovation of a frame that lands exactly on the prediction is zero.
        let pred = e.estimate(t + 0.04).relative_ned_m.unwrap();
        feed(&mut e, Feed { now: t + 0.06, att: &[att(t + 0.04, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[level(t + 0.04, pred.x, pred.y, pred.z)] });
        assert!(e.estimate(t + 0.06).innovation_ned_m.unwrap().norm() < 1e-9);
    }

    #[test]
    fn board_yaw_relative_to_heading() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        // Board x axis 30° right of the nose, board z towards the camera (camera -z).
        let a = 30f64.to_radians();
        let xb = Vector3::new(a.sin(), -a.cos(), 0.0); // body (cos a, sin a, 0) in camera axes
        let zb = Vector3::new(0.0, 0.0, -1.0);
        let r = Matrix3::from_columns(&[xb, zb.cross(&xb), zb]);
        let obs = TargetObservation::Camera(BoardObservation {
            capture_time_s: 1.0,
            position_cam_m: Vector3::new(0.0, 0.0, 3.0),
            rotation_cam_board: r,
            markers: MarkerUse::Both,
            reprojection_rms_px: 0.2,
        });
        let est = feed(&mut e, Feed { now: 1.05, att: &[att(1.0, 0.0, 0.0, 0.5)], vel: &[], range: &[], obs: &[obs] });
        assert!((est.board_yaw_rel_rad.unwrap() - a).abs() < 1e-9);
        assert_eq!(est.marker, MarkerUse::Both);
        // The drone has since yawed 0.1 rad right: the board is 0.1 rad less to the right.
        let est = feed(&mut e, Feed { now: 1.1, att: &[att(1.09, 0.0, 0.0, 0.6)], vel: &[], range: &[], obs: &[] });
        assert!((est.board_yaw_rel_rad.unwrap() - (a - 0.1)).abs() < 1e-9);
    }

    #[test]
    fn range_reading_the_water_yields_to_the_camera() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        // Board 2.15 m below (camera height 2.0 m); the tilted ray read the water 1.25 m lower.
        let est = feed(&mut e, Feed { now: 1.0, att: &[att(0.99, 0.0, 0.0, 0.0)], vel: &[], range: &[Timed::new(0.99, 3.40)], obs: &[level(0.99, 0.0, 0.0, 2.15)] });
        assert_eq!(est.height_source, HeightSource::Camera);
        assert!((est.height_m.unwrap() - 2.0).abs() < 1e-12);
        // Exactly at the 0.5 m bound the range is still believed; the camera only overrides beyond.
        let est = feed(&mut e, Feed { now: 1.05, att: &[att(1.04, 0.0, 0.0, 0.0)], vel: &[], range: &[Timed::new(1.04, 2.65)], obs: &[level(1.04, 0.0, 0.0, 2.15)] });
        assert_eq!(est.height_source, HeightSource::Range);
        assert!((est.height_m.unwrap() - 2.5).abs() < 1e-9);
    }

    #[test]
    fn height_from_range_then_camera_fallback() {
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let est = feed(&mut e, Feed { now: 1.0, att: &[att(0.99, 0.0, 0.0, 0.0)], vel: &[], range: &[Timed::new(0.99, 2.15)], obs: &[] });
        assert!((est.height_m.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(est.height_source, HeightSource::Range);
        // Tilted by roll 0.1 and pitch 0.2: h = 2.15 cos 0.1 cos 0.2 - 0.15.
        let est = feed(&mut e, Feed { now: 1.1, att: &[att(1.09, 0.1, 0.2, 0.0)], vel: &[], range: &[Timed::new(1.09, 2.15)], obs: &[] });
        assert!((est.height_m.unwrap() - (2.15 * 0.1f64.cos() * 0.2f64.cos() - 0.15)).abs() < 1e-12);
        // On the deck, noise below the offset: clamped at 0. Negative readings are dropped.
        let est = feed(&mut e, Feed { now: 1.2, att: &[att(1.19, 0.0, 0.0, 0.0)], vel: &[], range: &[Timed::new(1.19, 0.13), Timed::new(1.195, -1.0)], obs: &[] });
        assert_eq!(est.height_m, Some(0.0));
        assert_eq!(est.counters.telemetry_dropped, 1);
        // Range stale (0.31 s > 0.3 s), target fresh: camera height = z - offset.
        let est = feed(&mut e, Feed { now: 1.5, att: &[att(1.48, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[level(1.48, 0.0, 0.0, 3.15)] });
        assert_eq!(est.height_source, HeightSource::Camera);
        assert!((est.height_m.unwrap() - 3.0).abs() < 1e-12);
        // Neither: no height.
        let est = e.estimate(2.5);
        assert_eq!((est.height_m, est.height_source), (None, HeightSource::None));
    }

    #[test]
    fn a_measured_link_delay_stretches_the_freshness_limits_and_predicts_the_height() {
        // 300 ms each way (`boatland-sim faults` latency-300): every sample over the link is
        // 0.3 s old on arrival. Descending at 1.5 m/s, range 2.15 m (2.0 m high) captured at
        // 0.65 s, seen at 1.0 s.
        let a = [att(0.65, 0.0, 0.0, 0.0)];
        let v = [Timed::new(0.6, Vector3::new(0.0, 0.0, 1.5)), Timed::new(0.65, Vector3::new(0.0, 0.0, 1.5))];
        let r = [Timed::new(0.65, 2.15)];
        let lt = [level(0.62, 0.5, 0.0, 2.15)];
        // Unmeasured: the range is stale (0.35 s >= 0.3 s), the height the board's, the target
        // still valid on its capture age (0.38 s < 0.5 s), the velocity fresh (0.35 < 0.5 s).
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let est = feed(&mut e, Feed { now: 1.0, att: &a, vel: &v, range: &r, obs: &lt });
        assert_eq!(est.height_source, HeightSource::Camera);
        assert!(est.target_valid && (est.target_overdue_s.unwrap() - 0.38).abs() < 1e-9);
        // Measured: the range counts, predicted 0.3 s on (1.5 m/s: 0.45 m lower, not 0.35 s:
        // the prediction covers the link's delay, no more); the LANDING_TARGET is 0.08 s overdue.
        let mut e = TargetEstimator::new(&cfg_no_mount());
        e.set_link_delay(0.3);
        let est = feed(&mut e, Feed { now: 1.0, att: &a, vel: &v, range: &r, obs: &lt });
        assert_eq!(est.height_source, HeightSource::Range);
        assert!((est.height_m.unwrap() - (2.0 - 0.45)).abs() < 1e-9, "{:?}", est.height_m);
        assert!((est.target_overdue_s.unwrap() - 0.08).abs() < 1e-9 && (est.target_age_s.unwrap() - 0.38).abs() < 1e-9);
        // The limits stretch by the delay and no further: range stale from 0.3 + 0.3 s on, the
        // target invalid from 0.5 + 0.3 s, the velocity from 0.5 + 0.3 s.
        let est = e.estimate(0.65 + 0.6 - 1e-6);
        assert_eq!(est.height_source, HeightSource::Range);
        let est = e.estimate(0.65 + 0.6 + 1e-6);
        assert_ne!(est.height_source, HeightSource::Range);
        assert!(e.estimate(0.62 + 0.8 - 1e-6).target_valid && !e.estimate(0.62 + 0.8 + 1e-6).target_valid);
        assert!(e.estimate(0.65 + 0.8 - 1e-6).drone_velocity_ned_mps.is_some() && e.estimate(0.65 + 0.8 + 1e-6).drone_velocity_ned_mps.is_none());
        // A camera frame captured at 0.9 s waits for the attitude of 0.9 s (0.3 s later), then
        // counts; without a delay it is used (or dropped) at once.
        let mut e = TargetEstimator::new(&cfg_no_mount());
        e.set_link_delay(0.3);
        let frame = [cam(0.9, Vector3::new(0.0, 0.0, 2.15))];
        let est = feed(&mut e, Feed { now: 0.95, att: &[att(0.6, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &frame });
        assert_eq!((est.target_age_s, est.counters.observations_accepted, est.counters.observations_dropped), (None, 0, 0));
        let est = feed(&mut e, Feed { now: 1.2, att: &[att(0.85, 0.0, 0.0, 0.0), att(0.95, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[] });
        assert_eq!(est.counters.observations_accepted, 1);
        assert!((est.target_age_s.unwrap() - 0.3).abs() < 1e-9 && est.target_overdue_s.unwrap() < 1e-9);
        // One whose attitude never comes is dropped once the delay and the gap have passed.
        let est = feed(&mut e, Feed { now: 1.25, att: &[], vel: &[], range: &[], obs: &[cam(1.2, Vector3::new(0.0, 0.0, 2.15))] });
        assert_eq!(est.counters.observations_dropped, 0);
        let est = feed(&mut e, Feed { now: 1.2 + 0.4 + 1e-6, att: &[], vel: &[], range: &[], obs: &[] });
        assert_eq!(est.counters.observations_dropped, 1);
        // One stamped far ahead does not wait (it would hold up every later frame): dropped at
        // once, and the next frame is not held behind it.
        let est = feed(&mut e, Feed { now: 2.0, att: &[att(1.95, 0.0, 0.0, 0.0)], vel: &[], range: &[], obs: &[cam(100.0, Vector3::new(0.0, 0.0, 2.15)), cam(1.95, Vector3::new(0.0, 0.0, 2.15))] });
        assert_eq!((est.counters.observations_dropped, est.counters.observations_accepted), (2, 2));
        // An absurd or non-finite delay is clamped.
        for (d, expected) in [(f64::NAN, 0.0), (-1.0, 0.0), (7.0, MAX_LINK_DELAY_S)] {
            let mut e = TargetEstimator::new(&cfg_no_mount());
            e.set_link_delay(d);
            assert_eq!(e.link_delay_s, expected);
        }
    }

    #[test]
    fn drops_future_out_of_order_and_garbage() {
        let mut e = TargetEstimator::new(&ControllerConfig::default());
        let a = [att(1.0, 0.0, 0.0, 0.0)];
        let obs = [
            level(1.5, 1.0, 0.0, 3.0),       // from the future
            level(f64::NAN, 1.0, 0.0, 3.0),  // no time
            level(1.0, f64::INFINITY, 0.0, 3.0),
            level(1.0, 1e300, 0.0, 3.0),
            cam(1.0, Vector3::new(0.0, 0.0, -1.0)), // behind the camera
            level(1.0, 1.0, 0.0, 3.0),       // good
            level(0.99, 1.0, 0.0, 3.0),      // older than the last
        ];
        let est = feed(&mut e, Feed { now: 1.01, att: &a, vel: &[], range: &[], obs: &obs });
        assert_eq!(est.counters.observations_accepted, 1);
        assert_eq!(est.counters.observations_dropped, 6);
        let bad_att = [Timed::new(1.1, Attitude { roll_rad: f64::NAN, ..Default::default() }), att(1e300, 0.0, 0.0, 0.0)];
        let est = feed(&mut e, Feed { now: 1.2, att: &bad_att, vel: &[Timed::new(1.1, Vector3::new(1e300, 0.0, 0.0))], range: &[], obs: &[] });
        assert_eq!(est.counters.telemetry_dropped, 3);
    }

    #[test]
    fn odometry_at_a_past_time_is_the_integral_up_to_it() {
        let mut o = Odometry::new(10);
        assert_eq!(o.at(1.0), Vector3::zeros());
        // v = t m/s along x, sampled at 0, 1, 2 s: x(t) = t²/2 within the samples (exact for a
        // linear velocity), extrapolated with the newest (oldest) velocity after (before).
        for t in [0.0, 1.0, 2.0] {
            o.push(Timed::new(t, Vector3::new(t, 0.0, 0.0)));
        }
        for (t, x) in [(0.5, 0.125), (1.0, 0.5), (1.5, 1.125), (2.0, 2.0), (2.5, 3.0), (-1.0, 0.0)] {
            assert!((o.at(t).x - x).abs() < 1e-12, "x({t}) = {} != {x}", o.at(t).x);
        }
        // A sample out of order is ignored; the oldest go first at capacity.
        o.push(Timed::new(1.5, Vector3::new(9.0, 0.0, 0.0)));
        assert!((o.at(2.0).x - 2.0).abs() < 1e-12);
        let mut o = Odometry::new(2);
        for t in [0.0, 1.0, 2.0] {
            o.push(Timed::new(t, Vector3::new(1.0, 0.0, 0.0)));
        }
        assert!((o.at(2.0).x - 2.0).abs() < 1e-12 && (o.at(0.0).x - 0.0).abs() < 1e-12);
    }

    #[test]
    fn the_prediction_counts_the_drone_motion_since_the_capture_as_it_was() {
        // The drone flew 1 m/s until the capture at 1.0 s and braked to 0 by 1.1 s; the
        // observation arrives at 1.2 s. Since the capture it moved 0.05 m, not the 0 that the
        // newest velocity extrapolated back gives.
        let mut e = TargetEstimator::new(&cfg_no_mount());
        let a: Vec<_> = (0..=12).map(|k| att(k as f64 * 0.1, 0.0, 0.0, 0.0)).collect();
        let v = [Timed::new(0.9, Vector3::new(1.0, 0.0, 0.0)), Timed::new(1.0, Vector3::new(1.0, 0.0, 0.0)), Timed::new(1.1, Vector3::zeros()), Timed::new(1.2, Vector3::zeros())];
        feed(&mut e, Feed { now: 1.2, att: &a, vel: &v, range: &[], obs: &[] });
        let est = feed(&mut e, Feed { now: 1.2, att: &[], vel: &[], range: &[], obs: &[level(1.0, 1.0, 0.0, 3.0)] });
        close(est.relative_level_m.unwrap(), Vector3::new(0.95, 0.0, 3.0), 1e-9);
        // Unseen since its arrival, aged since its capture.
        let est = e.estimate(1.5);
        assert!((est.target_unseen_s.unwrap() - 0.3).abs() < 1e-9 && (est.target_age_s.unwrap() - 0.5).abs() < 1e-9);
    }
}
