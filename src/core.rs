//! The controller core: `tick(inputs) -> output`, the same code in the daemon, the simulator
//! and the tests.
//!
//! One tick: take in the samples (estimator), schedule the gains from (height, boat speed),
//! apply the mission's rules (at most one transition), run the phase's setpoint law
//! ([`crate::mission::guidance`]), and pass the result through [`sanitize`] and [`rate_limit`],
//! so the setpoint is finite, inside `limits` and changes by no more than the acceleration
//! limits allow per tick, whatever came in (NaN, infinities, stale data, absurd values, time
//! going backwards).
//!
//! Never does: I/O, reading a clock, threads, async. Time comes in as `Inputs::now_s`.

use serde::Serialize;

use crate::config::{ControllerConfig, LimitsConfig};
use crate::control::{GainSchedule, Gains};
use crate::estimate::{EstimatorCounters, HeightSource, TargetEstimate, TargetEstimator};
use crate::mission::guidance::GuidanceInput;
use crate::mission::{Guidance, Mission, Phase, Situation, Transition};
use crate::types::{Inputs, MarkerUse, Setpoint};

/// What the core reports every tick, for logs, the ground station and the simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Status {
    /// The tick's time, s.
    pub time_s: f64,
    /// The phase after this tick.
    pub phase: Phase,
    /// Time since the phase was entered, s.
    pub time_in_phase_s: f64,
    /// Target minus drone in the level frame, predicted to now, m.
    pub target_level_m: Option<[f64; 3]>,
    /// The target was observed less than the lost timeout ago.
    pub target_valid: bool,
    /// Time since the target's last observation (capture time), s.
    pub target_age_s: Option<f64>,
    /// Boat ground velocity, NED, m/s (when valid).
    pub boat_velocity_ned_mps: Option<[f64; 3]>,
    /// Boat horizontal ground speed, m/s (when valid).
    pub boat_speed_mps: Option<f64>,
    /// The gains in use this tick (scheduled, sanitized).
    pub gains: Gains,
    /// Which tags carried the target.
    pub marker: MarkerUse,
    /// Height above the deck, m.
    pub height_m: Option<f64>,
    /// Where the height came from.
    pub height_source: HeightSource,
    /// Horizontal tracking error (norm), m.
    pub horizontal_error_m: Option<f64>,
    /// The alignment radius at this height, m.
    pub align_radius_m: f64,
    /// The board's yaw relative to the heading, rad.
    pub board_yaw_rel_rad: Option<f64>,
    /// The estimator's last innovation (observed minus predicted), NED-aligned, m.
    pub innovation_ned_m: Option<[f64; 3]>,
    /// The estimator's counters.
    pub estimator: EstimatorCounters,
    /// The last phase change, whenever it happened.
    pub last_transition: Option<Transition>,
}

/// The result of one tick.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Output {
    /// The velocity setpoint, always finite and inside `limits`.
    pub setpoint: Setpoint,
    /// The core wants its setpoint flown (offboard): Explore, Align, Land and Touchdown (the
    /// zero setpoint keeps streaming until the vehicle is disarmed). False in Idle and Abort:
    /// the daemon leaves the vehicle to (or hands it back to) the autopilot's own hold.
    pub active: bool,
    /// The phase after this tick.
    pub phase: Phase,
    /// The core asks for a disarm (Touchdown).
    pub disarm_request: bool,
    /// Everything else worth logging.
    pub status: Status,
    /// The transition that happened in this tick, if any.
    pub transition: Option<Transition>,
}

/// The last line of defence: NaN or infinite components become 0, the horizontal norm is
/// clamped to `max_horizontal_speed_mps` (direction kept), v_z to `[-max_up, max_down]`, the yaw
/// rate to ±`max_yaw_rate_radps`. A non-finite or non-positive limit counts as 0.
pub fn sanitize(sp: Setpoint, limits: &LimitsConfig) -> Setpoint {
    let fin = |x: f64| if x.is_finite() { x } else { 0.0 };
    let lim = |x: f64| if x.is_finite() && x > 0.0 { x } else { 0.0 };
    let [x, y, z] = sp.velocity_level_mps.map(fin);
    let (mut x, mut y) = (x, y);
    let big = x.abs().max(y.abs());
    let max_h = lim(limits.max_horizontal_speed_mps);
    if big > 0.0 {
        // Normalise first so the norm cannot overflow.
        let (ux, uy) = (x / big, y / big);
        let n = big * ux.hypot(uy);
        if n > max_h {
            let u = ux.hypot(uy);
            x = ux / u * max_h;
            y = uy / u * max_h;
        }
    }
    let z = z.clamp(-lim(limits.max_up_speed_mps), lim(limits.max_down_speed_mps));
    let r = lim(limits.max_yaw_rate_radps);
    let yaw = fin(sp.yaw_rate_radps).clamp(-r, r);
    Setpoint { velocity_level_mps: [x, y, z], yaw_rate_radps: yaw }
}

/// Limits how far `next` may move from `prev` in `dt_s`: the horizontal change (a vector) to
/// `max_horizontal_accel_mps2 · dt`, the vertical to `max_vertical_accel_mps2 · dt`. The yaw rate
/// passes. Both inputs are sanitized setpoints, so the result is too (it lies between them).
/// A non-finite or non-positive `dt_s` or limit leaves `next` as it is.
pub fn rate_limit(prev: &Setpoint, next: Setpoint, dt_s: f64, limits: &LimitsConfig) -> Setpoint {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return next;
    }
    let [px, py, pz] = prev.velocity_level_mps;
    let [nx, ny, nz] = next.velocity_level_mps;
    let (mut x, mut y, mut z) = (nx, ny, nz);
    let a_h = limits.max_horizontal_accel_mps2;
    if a_h.is_finite() && a_h > 0.0 {
        let (dx, dy) = (nx - px, ny - py);
        let d = dx.hypot(dy);
        let max = a_h * dt_s;
        if d > max {
            x = px + dx / d * max;
            y = py + dy / d * max;
        }
    }
    let a_v = limits.max_vertical_accel_mps2;
    if a_v.is_finite() && a_v > 0.0 {
        let max = a_v * dt_s;
        z = pz + (nz - pz).clamp(-max, max);
    }
    Setpoint { velocity_level_mps: [x, y, z], yaw_rate_radps: next.yaw_rate_radps }
}

/// The controller core (see the module doc).
pub struct Controller {
    config: ControllerConfig,
    schedule: Box<dyn GainSchedule>,
    estimator: TargetEstimator,
    guidance: Guidance,
    mission: Mission,
    last_now_s: Option<f64>,
    last_setpoint: Setpoint,
    last_height_m: Option<f64>,
    last_status: Status,
    /// The link's one-way delay beyond the design's, s ([`Controller::set_link_delay`]).
    extra_delay_s: f64,
}

/// The one-way link delay the loop was designed with, s: the mock's 12 ms telemetry latency
/// and scheduling (PX4 SIH on loopback: about 1 ms). Only the delay beyond it lowers the gains.
pub const DESIGN_LINK_DELAY_S: f64 = 0.02;
/// The extra one-way delay that halves the gains, s ([`delay_gain_factor`]).
pub const DELAY_HALVING_S: f64 = 0.2;

/// The factor on the horizontal loop's gain for an extra one-way link delay `extra_s` (each way):
/// `1 / (1 + extra_s / DELAY_HALVING_S)`. Kp and the velocity-error feedback gain take it, Ki its
/// square (the integral's crossover moves with Kp's), Kd stays. With PX4 SIH's fitted plant
/// (`scripts/loop-margin.py --kp 2 --ki 1 --kd 0.6 --k 1 --plant-delay 0.19`, K 0.8, τ 0.6 s:
/// 42.4° and 6.1 dB at no extra delay) an extra 0.08 / 0.18 / 0.28 s each way (plant, telemetry
/// and prediction delays all longer by it: `--plant-delay 0.19+x --le 0.05+x --lv 0.05+x`) left
/// 17° / −15° / −46° and 2.0 / −1.5 / −4.4 dB unscaled (the Align ↔ Explore limit cycle of
/// `boatland-sim faults` latency-100), and 42° / 45° / 49° with 4.8 / 4.1 / 3.8 dB scaled (0.71 /
/// 0.53 / 0.42): the design's phase margin is kept, at the price of a slower loop. A halving delay
/// of 0.1 s (0.26 at 0.28 s: 77°, crossover 0.61 rad/s) left the error wandering 0.3–0.8 m in
/// Align for 20 s at 300 ms (too slow for the estimate's drifts), and the landing never came.
pub fn delay_gain_factor(extra_s: f64) -> f64 {
    if extra_s.is_finite() && extra_s > 0.0 {
        1.0 / (1.0 + extra_s / DELAY_HALVING_S)
    } else {
        1.0
    }
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller").field("phase", &self.mission.phase()).field("last_now_s", &self.last_now_s).finish_non_exhaustive()
    }
}

fn opt3(v: Option<nalgebra::Vector3<f64>>) -> Option<[f64; 3]> {
    v.filter(|v| v.iter().all(|x| x.is_finite())).map(|v| [v.x, v.y, v.z])
}

impl Controller {
    /// A core in Idle. `config` should have passed [`ControllerConfig::validate`] (the loaders
    /// do); the setpoint stays finite and bounded even if it did not.
    pub fn new(config: ControllerConfig, schedule: Box<dyn GainSchedule>) -> Self {
        Self {
            estimator: TargetEstimator::new(&config),
            guidance: Guidance::new(&config),
            mission: Mission::new(config.mission),
            schedule,
            config,
            last_now_s: None,
            last_setpoint: Setpoint::default(),
            last_height_m: None,
            last_status: Status::default(),
            extra_delay_s: 0.0,
        }
    }

    /// The link's measured one-way delay (half the TIMESYNC round trip), s: beyond
    /// [`DESIGN_LINK_DELAY_S`] it lowers the horizontal loop's gains ([`delay_gain_factor`]).
    /// The simulator's episode sets the world's telemetry latency (which its setpoints take too).
    /// The estimator allows for the whole delay ([`TargetEstimator::set_link_delay`]).
    pub fn set_link_delay(&mut self, one_way_s: f64) {
        self.estimator.set_link_delay(one_way_s);
        self.guidance.set_link_delay(one_way_s);
        self.extra_delay_s = if one_way_s.is_finite() { (one_way_s - DESIGN_LINK_DELAY_S).clamp(0.0, 1.0) } else { 0.0 };
    }

    /// The boat's track, to carry over a restart of the process ([`TargetEstimator::track`]).
    pub fn track(&self) -> Option<crate::estimate::Track> {
        self.estimator.track()
    }

    /// Takes in a track from before a restart (`time_s` on this core's clock) as a lost fix
    /// ([`TargetEstimator::seed`]); false when refused.
    pub fn seed_track(&mut self, track: &crate::estimate::Track, now_s: f64) -> bool {
        self.estimator.seed(track, now_s)
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.mission.phase()
    }

    /// One control tick (see the module doc). A non-finite `now_s` changes nothing and returns a
    /// zero setpoint with the previous status.
    pub fn tick(&mut self, inputs: &Inputs<'_>) -> Output {
        let now = inputs.now_s;
        if !now.is_finite() {
            self.last_setpoint = Setpoint::default();
            return self.output(Setpoint::default(), self.last_status.clone(), None);
        }
        let went_back = self.last_now_s.is_some_and(|t| now < t);
        if went_back {
            // The histories no longer describe the past.
            self.estimator.reset_all();
            self.guidance.reset();
        }
        let dt = match self.last_now_s {
            Some(t) if !went_back => now - t,
            _ => self.config.control.period_s(),
        };
        self.last_now_s = Some(now);

        self.estimator.update(inputs);
        let est = self.estimator.estimate(now);
        if est.height_m.is_some() {
            self.last_height_m = est.height_m;
        }
        let boat_speed = est.boat_velocity_ned_mps.map(|v| v.x.hypot(v.y)).filter(|s| s.is_finite());
        let h_sched = self.last_height_m.unwrap_or(0.0);
        let gains = self.schedule.gains(h_sched, boat_speed.unwrap_or(0.0)).sanitized(&self.config.gains);
        let f = delay_gain_factor(self.extra_delay_s);
        let gains = Gains { kp: gains.kp * f, ki: gains.ki * f * f, ..gains };

        let horizontal_error = est.relative_level_m.map(|p| p.x.hypot(p.y)).filter(|e| e.is_finite());
        let situation = Situation {
            now_s: now,
            target_age_s: est.target_overdue_s,
            horizontal_error_m: horizontal_error,
            height_m: est.height_m,
            vertical_speed_mps: est.drone_velocity_ned_mps.map(|v| v.z),
            landed: inputs.landed,
            command: inputs.command,
            time_went_backwards: went_back,
            radius_scale: 1.0 / f,
        };
        let transition = self.mission.step(&situation);
        if let Some(t) = &transition {
            let [x, y, _] = self.last_setpoint.velocity_level_mps;
            self.guidance.on_enter(t, [x, y]);
        }
        let phase_now = self.mission.phase();
        let raw = self.guidance.setpoint(&GuidanceInput {
            phase: phase_now,
            time_in_phase_s: self.mission.time_in_phase_s(now),
            dt_s: dt,
            estimate: &est,
            gains,
            feedback_factor: f,
        });
        // The step is bounded by the acceleration limits, from the last setpoint (dt clamped as
        // the controllers clamp it, so a late tick cannot release a jump). The result lies
        // between two sanitized setpoints, so it is inside the limits too.
        let c = &self.config.control;
        let dt_limit = if dt > 0.0 { dt.clamp(c.dt_min_s, c.dt_max_s) } else { 0.0 };
        let sp = sanitize(rate_limit(&self.last_setpoint, sanitize(raw, &self.config.limits), dt_limit, &self.config.limits), &self.config.limits);
        self.last_setpoint = sp;
        let status = self.status(now, &est, gains, horizontal_error, boat_speed);
        self.last_status = status.clone();
        self.output(sp, status, transition)
    }

    fn status(&self, now: f64, est: &TargetEstimate, gains: Gains, err: Option<f64>, boat_speed: Option<f64>) -> Status {
        Status {
            time_s: now,
            phase: self.mission.phase(),
            time_in_phase_s: self.mission.time_in_phase_s(now),
            target_level_m: opt3(est.relative_level_m),
            target_valid: est.target_valid,
            target_age_s: est.target_age_s,
            boat_velocity_ned_mps: opt3(est.boat_velocity_ned_mps),
            boat_speed_mps: boat_speed,
            gains,
            marker: est.marker,
            height_m: est.height_m,
            height_source: est.height_source,
            horizontal_error_m: err,
            align_radius_m: self.config.mission.align_radius_m(est.height_m),
            board_yaw_rel_rad: est.board_yaw_rel_rad.filter(|y| y.is_finite()),
            innovation_ned_m: opt3(est.innovation_ned_m),
            estimator: est.counters,
            last_transition: self.mission.last_transition(),
        }
    }

    fn output(&self, setpoint: Setpoint, status: Status, transition: Option<Transition>) -> Output {
        let phase = self.mission.phase();
        Output {
            setpoint,
            active: matches!(phase, Phase::Explore | Phase::Align | Phase::Land | Phase::Touchdown),
            phase,
            disarm_request: phase == Phase::Touchdown,
            status,
            transition,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ConstantSchedule;
    use crate::mission::Reason;
    use crate::types::{Attitude, BoardObservation, MissionCommand, TargetObservation, Timed};
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::sync::{Arc, Mutex};

    /// The configuration the hand-computed values below assume: the paper's gains and descent
    /// (v_max 1.5, v_min 0.1, alpha 2), a 0.15 m range offset, no velocity-error feedback (the
    /// tests give no drone velocity and want the bare tracking law).
    fn paper_config() -> ControllerConfig {
        let mut c = ControllerConfig::default();
        c.gains = Gains::paper();
        c.descent.v_max_mps = 1.5;
        c.descent.v_min_mps = 0.1;
        c.descent.alpha = 2.0;
        c.range.offset_m = 0.15;
        c.mission.velocity_feedback_gain = 0.0;
        c.mission.yaw_gain_per_s = 1.0;
        // No height tracking, no acceleration limit: the bare law's values (both have tests of
        // their own).
        c.descent.height_gain_per_s = 0.0;
        c.descent.height_integral_per_s2 = 0.0;
        c.limits.max_horizontal_accel_mps2 = f64::INFINITY;
        c.limits.max_vertical_accel_mps2 = f64::INFINITY;
        c
    }

    #[test]
    fn rate_limit_bounds_the_step_per_tick() {
        let l = LimitsConfig::default(); // 4 m/s² both ways
        let prev = Setpoint { velocity_level_mps: [1.0, 0.0, 0.0], yaw_rate_radps: 0.0 };
        let next = Setpoint { velocity_level_mps: [1.0, 12.0, 1.5], yaw_rate_radps: 0.5 };
        let s = rate_limit(&prev, next, 0.05, &l);
        assert!((s.velocity_level_mps[1] - 0.2).abs() < 1e-12, "{s:?}");
        assert_eq!(s.velocity_level_mps[0], 1.0);
        assert!((s.velocity_level_mps[2] - 0.2).abs() < 1e-12);
        assert_eq!(s.yaw_rate_radps, 0.5);
        // The horizontal limit is on the vector: a diagonal step is shortened as a whole.
        let s = rate_limit(&Setpoint::default(), Setpoint { velocity_level_mps: [3.0, 4.0, 0.0], yaw_rate_radps: 0.0 }, 0.05, &l);
        assert!((s.velocity_level_mps[0] - 0.12).abs() < 1e-12 && (s.velocity_level_mps[1] - 0.16).abs() < 1e-12, "{s:?}");
        // A small step passes; no time, or a bad dt, changes nothing.
        let small = Setpoint { velocity_level_mps: [1.1, 0.1, 0.0], yaw_rate_radps: 0.0 };
        assert_eq!(rate_limit(&prev, small, 0.05, &l), small);
        assert_eq!(rate_limit(&prev, next, 0.0, &l), next);
        assert_eq!(rate_limit(&prev, next, f64::NAN, &l), next);
    }

    #[test]
    fn the_cores_setpoint_never_steps_beyond_the_acceleration_limit() {
        // Default limits; the target jumps 10 m away: 12 m/s is asked, 0.2 m/s more per tick flown.
        let mut cfg = paper_config();
        cfg.limits = LimitsConfig::default();
        let mut c = Controller::new(cfg, Box::new(ConstantSchedule::default()));
        let mut t = Tick::new(1.0, Some(3.15), Some([0.0, 0.0, 3.0]));
        t.cmd = Some(MissionCommand::Start);
        let mut prev = run(&mut c, t).setpoint;
        let mut now = 1.0;
        for i in 0..60 {
            now += 0.05;
            let target = if i < 20 { [0.0, 0.0, 3.0] } else { [10.0, 0.0, 3.0] };
            let o = run(&mut c, Tick::new(now, Some(3.15), Some(target)));
            let [x, y, z] = o.setpoint.velocity_level_mps;
            let [px, py, pz] = prev.velocity_level_mps;
            assert!((x - px).hypot(y - py) <= 4.0 * 0.05 + 1e-9, "tick {i}: {prev:?} -> {:?}", o.setpoint);
            assert!((z - pz).abs() <= 4.0 * 0.05 + 1e-9);
            prev = o.setpoint;
        }
        assert!(prev.velocity_level_mps[0] > 1.0, "it does move: {prev:?}");
    }

    fn controller() -> Controller {
        Controller::new(paper_config(), Box::new(ConstantSchedule::default()))
    }

    /// One tick's worth of fresh, level telemetry with the target at `target` (level frame,
    /// observed 50 ms ago) and the given range.
    struct Tick {
        now: f64,
        att: [Timed<Attitude>; 1],
        vel: [Timed<Vector3<f64>>; 1],
        range: Vec<Timed<f64>>,
        obs: Vec<TargetObservation>,
        cmd: Option<MissionCommand>,
        landed: Option<bool>,
    }

    impl Tick {
        fn new(now: f64, range: Option<f64>, target: Option<[f64; 3]>) -> Self {
            Self {
                now,
                att: [Timed::new(now - 0.01, Attitude::default())],
                vel: [Timed::new(now - 0.01, Vector3::zeros())],
                range: range.map(|r| vec![Timed::new(now - 0.01, r)]).unwrap_or_default(),
                obs: target
                    .map(|p| vec![TargetObservation::Level { capture_time_s: now - 0.05, position_level_m: Vector3::from(p), board_yaw_level_rad: None }])
                    .unwrap_or_default(),
                cmd: None,
                landed: None,
            }
        }
        fn inputs(&self) -> Inputs<'_> {
            Inputs {
                now_s: self.now,
                attitude: &self.att,
                velocity_ned_mps: &self.vel,
                position_ned_m: &[],
                range_m: &self.range,
                landed: self.landed,
                observations: &self.obs,
                command: self.cmd,
            }
        }
    }

    fn run(c: &mut Controller, t: Tick) -> Output {
        c.tick(&t.inputs())
    }

    #[test]
    fn idle_is_inactive_and_zero() {
        let mut c = controller();
        let o = run(&mut c, Tick::new(1.0, Some(3.0), Some([1.0, 0.0, 3.0])));
        assert_eq!(o.phase, Phase::Idle);
        assert!(!o.active && !o.disarm_request);
        assert_eq!(o.setpoint, Setpoint::default());
    }

    #[test]
    fn explore_climbs_to_search_height_then_holds() {
        let mut c = controller();
        let mut t = Tick::new(1.0, Some(2.15), None);
        t.cmd = Some(MissionCommand::Start);
        let o = run(&mut c, t);
        assert_eq!(o.phase, Phase::Explore);
        assert_eq!(o.transition.unwrap().reason, Reason::StartCommand);
        assert!(o.active);
        assert_eq!(o.setpoint.velocity_level_mps, [0.0, 0.0, -0.5]);
        let o = run(&mut c, Tick::new(1.05, Some(6.15), None));
        assert_eq!(o.setpoint.velocity_level_mps, [0.0, 0.0, 0.0]);
        // No height: no climb.
        let o = run(&mut c, Tick::new(2.0, None, None));
        assert_eq!(o.setpoint.velocity_level_mps[2], 0.0);
    }

    /// Below the commit height, with the target unseen for `descent.blind_after_s`, Land drops
    /// at `descent.blind_drop_mps` instead of the profile's last centimetres per second.
    #[test]
    fn blind_below_the_commit_height_drops_faster() {
        let mut c = controller();
        let mut t = Tick::new(1.0, Some(3.15), Some([0.05, 0.0, 3.0]));
        t.cmd = Some(MissionCommand::Start);
        run(&mut c, t);
        let mut now = 1.05;
        while c.phase() != Phase::Land {
            run(&mut c, Tick::new(now, Some(3.15), Some([0.05, 0.0, 3.0])));
            now += 0.05;
            assert!(now < 3.0, "never landed");
        }
        // Seen at 0.2 m: the profile (about 0.16 m/s), reached through the rate limit.
        let mut vz = 0.0;
        for _ in 0..40 {
            vz = run(&mut c, Tick::new(now, Some(0.35), Some([0.0, 0.0, 0.2]))).setpoint.velocity_level_mps[2];
            now += 0.05;
        }
        assert!(vz < 0.2, "{vz}");
        // Unseen: the last capture was at now - 0.1; blind after 0.1 s, then 0.5 m/s.
        let o = run(&mut c, Tick::new(now - 0.01, Some(0.35), None));
        assert!(o.setpoint.velocity_level_mps[2] < 0.2, "{:?}", o.setpoint);
        for _ in 0..10 {
            vz = run(&mut c, Tick::new(now, Some(0.35), None)).setpoint.velocity_level_mps[2];
            now += 0.05;
        }
        assert_eq!(c.phase(), Phase::Land);
        assert!((vz - 0.5).abs() < 1e-9, "{vz}");
    }

    #[test]
    fn align_ramps_then_lands_on_tanh() {
        let mut c = controller();
        let mut t = Tick::new(1.0, Some(3.15), Some([2.0, 0.0, 3.0]));
        t.cmd = Some(MissionCommand::Start);
        let o = run(&mut c, t);
        assert_eq!((o.phase, o.transition.unwrap().reason), (Phase::Align, Reason::StartTargetInView));
        // Ramp from 0 by lambda = 2 m/s² x 0.05 s (the nominal T on the first tick).
        assert!((o.setpoint.velocity_level_mps[0] - 0.1).abs() < 1e-12, "{:?}", o.setpoint);
        assert_eq!(o.setpoint.velocity_level_mps[2], 0.0);
        let o = run(&mut c, Tick::new(1.05, Some(3.15), Some([2.0, 0.0, 3.0])));
        assert!((o.setpoint.velocity_level_mps[0] - 0.2).abs() < 1e-12);
        // A fresh run with the target 0.1 m off from the start: aligned (0.1 < 0.15 at h = 3)
        // from the tick after Start, 1.05 s, for 0.5 s → Land at 1.55 s, on the tanh.
        let mut c = controller();
        let mut t = Tick::new(1.0, Some(3.15), Some([0.1, 0.0, 3.0]));
        t.cmd = Some(MissionCommand::Start);
        run(&mut c, t);
        let mut now = 1.05;
        let mut landed_at = None;
        while now < 3.0 {
            let o = run(&mut c, Tick::new(now, Some(3.15), Some([0.1, 0.0, 3.0])));
            if o.phase == Phase::Land {
                landed_at = Some(now);
                assert_eq!(o.transition.unwrap().reason, Reason::Aligned);
                let v = TanhDescent::from(&paper_config().descent).next(3.0);
                assert!((o.setpoint.velocity_level_mps[2] - v.min(1.5)).abs() < 1e-12);
                break;
            }
            now += 0.05;
        }
        let t_land = landed_at.expect("never landed");
        assert!((t_land - 1.55).abs() < 1e-9, "{t_land}");
        let o = run(&mut c, Tick::new(t_land + 0.05, Some(1.15), Some([0.0, 0.0, 1.0])));
        assert!((o.setpoint.velocity_level_mps[2] - TanhDescent { v_max_mps: 1.5, v_min_mps: 0.1, alpha: 2.0 }.next(1.0)).abs() < 1e-12);
        // The autopilot says landed: Touchdown, disarm requested; until the disarm the drone
        // keeps riding the deck at the estimated boat velocity (the Kalman filter read this
        // test's jumping target as motion; the heading is 0, so level is NED) and presses down at
        // `mission.touchdown_press_mps` (0.5), above the descent profile at the deck's height
        // (h = 0: v_min + v_max/2 (tanh(-3) + 1) = 0.104).
        let mut t = Tick::new(t_land + 0.1, Some(0.15), Some([0.0, 0.0, 0.15]));
        t.landed = Some(true);
        let o = run(&mut c, t);
        assert_eq!(o.phase, Phase::Touchdown);
        assert!(o.disarm_request && o.active);
        let [x, y, z] = o.setpoint.velocity_level_mps;
        assert!(TanhDescent { v_max_mps: 1.5, v_min_mps: 0.1, alpha: 2.0 }.next(0.0) < 0.5);
        assert!((z - 0.5).abs() < 1e-12, "{z}");
        let boat = o.status.boat_velocity_ned_mps.map_or([0.0; 2], |v| [v[0], v[1]]);
        assert!((x - boat[0]).hypot(y - boat[1]) < 1e-9, "{:?} against the boat's {boat:?}", o.setpoint);
        assert_eq!(o.status.last_transition.unwrap().reason, Reason::AutopilotLanded);
    }

    use crate::control::TanhDescent;

    #[test]
    fn sanitize_bounds_everything() {
        let l = LimitsConfig::default();
        let s = sanitize(Setpoint { velocity_level_mps: [f64::MAX, f64::MAX, f64::NEG_INFINITY], yaw_rate_radps: 5.0 }, &l);
        assert!((s.velocity_level_mps[0] - 12.0 / 2f64.sqrt()).abs() < 1e-9);
        assert_eq!(s.velocity_level_mps[2], 0.0);
        assert_eq!(s.yaw_rate_radps, 0.785);
        let s = sanitize(Setpoint { velocity_level_mps: [f64::NAN, -3.0, -10.0], yaw_rate_radps: f64::NAN }, &l);
        assert_eq!(s.velocity_level_mps, [0.0, -3.0, -3.0]);
        assert_eq!(s.yaw_rate_radps, 0.0);
        let s = sanitize(Setpoint { velocity_level_mps: [0.0, 0.0, 10.0], yaw_rate_radps: -1.0 }, &l);
        assert_eq!((s.velocity_level_mps[2], s.yaw_rate_radps), (1.5, -0.785));
        let bad = LimitsConfig { max_horizontal_speed_mps: f64::NAN, ..l };
        assert_eq!(sanitize(Setpoint { velocity_level_mps: [1.0, 1.0, 0.0], yaw_rate_radps: 0.0 }, &bad).velocity_level_mps, [0.0; 3]);
    }

    /// Records what it is asked, and returns garbage high up.
    struct Recording(Arc<Mutex<Vec<(f64, f64)>>>);
    impl GainSchedule for Recording {
        fn gains(&self, height_m: f64, boat_speed_mps: f64) -> Gains {
            self.0.lock().unwrap().push((height_m, boat_speed_mps));
            if height_m > 5.0 {
                Gains { kp: f64::NAN, ki: -1.0, kd: f64::INFINITY, beta_s: 1e300 }
            } else {
                Gains { kp: 1.0 + height_m, ..Gains::default() }
            }
        }
    }

    #[test]
    fn a_long_link_delay_lowers_the_gains_and_the_design_s_does_not() {
        assert_eq!(delay_gain_factor(0.0), 1.0);
        assert_eq!(delay_gain_factor(f64::NAN), 1.0);
        assert_eq!(delay_gain_factor(-1.0), 1.0);
        assert!((delay_gain_factor(0.2) - 0.5).abs() < 1e-12);
        assert!((delay_gain_factor(0.6) - 0.25).abs() < 1e-12);
        let mut c = Controller::new(ControllerConfig::default(), Box::new(ConstantSchedule::new(Gains { kp: 2.0, ki: 1.0, kd: 0.6, beta_s: 2.15 })));
        let tick = |c: &mut Controller, t: f64| c.tick(&Inputs { now_s: t, attitude: &[], velocity_ned_mps: &[], position_ned_m: &[], range_m: &[], landed: None, observations: &[], command: None });
        tick(&mut c, 0.0);
        assert_eq!(c.last_status.gains.kp, 2.0);
        c.set_link_delay(DESIGN_LINK_DELAY_S);
        tick(&mut c, 0.05);
        assert_eq!(c.last_status.gains.kp, 2.0, "the design's delay changes nothing");
        c.set_link_delay(DESIGN_LINK_DELAY_S + DELAY_HALVING_S);
        tick(&mut c, 0.1);
        let g = c.last_status.gains;
        assert!((g.kp - 1.0).abs() < 1e-12 && (g.ki - 0.25).abs() < 1e-12 && g.kd == 0.6, "{g:?}");
        c.set_link_delay(f64::INFINITY);
        tick(&mut c, 0.15);
        assert_eq!(c.last_status.gains.kp, 2.0, "a broken measurement is ignored");
    }

    #[test]
    fn gains_scheduled_every_tick_from_height_and_speed() {
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut c = Controller::new(paper_config(), Box::new(Recording(log.clone())));
        let o = run(&mut c, Tick::new(1.0, Some(2.15), None));
        assert_eq!(o.status.gains.kp, 3.0);
        let o = run(&mut c, Tick::new(1.05, Some(8.15), None));
        assert_eq!(o.status.gains.kp, 1.565); // NaN replaced by the config's gain
        assert_eq!(o.status.gains.kd, 0.245); // infinite: replaced too
        assert_eq!(o.status.gains.beta_s, Gains::MAX_BETA_S); // finite but absurd: clamped
        assert_eq!(*log.lock().unwrap(), vec![(2.0, 0.0), (8.0, 0.0)]);
    }

    #[test]
    fn time_backwards_drops_to_explore() {
        let mut c = controller();
        let mut t = Tick::new(10.0, Some(3.15), Some([1.0, 0.0, 3.0]));
        t.cmd = Some(MissionCommand::Start);
        assert_eq!(run(&mut c, t).phase, Phase::Align);
        let o = run(&mut c, Tick::new(5.0, Some(3.15), None));
        assert_eq!((o.phase, o.transition.unwrap().reason), (Phase::Explore, Reason::TimeWentBackwards));
        let o = run(&mut c, Tick::new(5.05, Some(3.15), Some([1.0, 0.0, 3.0])));
        assert_eq!(o.phase, Phase::Align);
    }

    fn garbage(rng: &mut ChaCha8Rng) -> f64 {
        match rng.gen_range(0..12) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 1e300,
            4 => -1e300,
            5 => 0.0,
            6 => -rng.gen_range(0.0..10.0),
            _ => rng.gen_range(-10.0..10.0),
        }
    }

    fn maybe(rng: &mut ChaCha8Rng, sane: f64) -> f64 {
        if rng.gen_bool(0.1) {
            garbage(rng)
        } else {
            sane
        }
    }

    fn rnd(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
        let sane = rng.gen_range(lo..hi);
        maybe(rng, sane)
    }

    fn check_output(o: &Output, l: &LimitsConfig, tick: usize) {
        let [x, y, z] = o.setpoint.velocity_level_mps;
        let yaw = o.setpoint.yaw_rate_radps;
        assert!(x.is_finite() && y.is_finite() && z.is_finite() && yaw.is_finite(), "tick {tick}: {:?}", o.setpoint);
        assert!(x.hypot(y) <= l.max_horizontal_speed_mps * (1.0 + 1e-12), "tick {tick}: {:?}", o.setpoint);
        assert!(z >= -l.max_up_speed_mps && z <= l.max_down_speed_mps, "tick {tick}: {:?}", o.setpoint);
        assert!(yaw.abs() <= l.max_yaw_rate_radps, "tick {tick}: {:?}", o.setpoint);
        let s = &o.status;
        let opt = |v: Option<f64>| v.is_none_or(|v| v.is_finite());
        let opt3 = |v: Option<[f64; 3]>| v.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        assert!(
            s.time_in_phase_s.is_finite()
                && opt(s.target_age_s)
                && opt(s.boat_speed_mps)
                && opt(s.height_m)
                && opt(s.horizontal_error_m)
                && opt(s.board_yaw_rel_rad)
                && opt3(s.target_level_m)
                && opt3(s.boat_velocity_ned_mps)
                && opt3(s.innovation_ned_m)
                && s.align_radius_m.is_finite()
                && [s.gains.kp, s.gains.ki, s.gains.kd, s.gains.beta_s].iter().all(|g| g.is_finite() && *g >= 0.0),
            "tick {tick}: {s:?}"
        );
        assert_eq!(o.disarm_request, o.phase == Phase::Touchdown);
    }

    #[test]
    fn hostile_inputs_give_finite_bounded_setpoints() {
        let limits = LimitsConfig::default();
        let log = Arc::new(Mutex::new(Vec::new()));
        for seed in 0..4u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut c = if seed % 2 == 0 { controller() } else { Controller::new(ControllerConfig::default(), Box::new(Recording(log.clone()))) };
            let mut now = 100.0;
            let mut phases = std::collections::HashSet::new();
            for tick in 0..5000 {
                now += match rng.gen_range(0..40) {
                    0 => -rng.gen_range(0.0..50.0),
                    1 => 0.0,
                    2 => rng.gen_range(0.0..10.0),
                    3 => 1e-9,
                    _ => 0.05,
                };
                let t_in = match rng.gen_range(0..60) {
                    0 => f64::NAN,
                    1 => f64::INFINITY,
                    2 => -1e300,
                    3 => 1e300,
                    _ => now,
                };
                let att: Vec<_> = (0..rng.gen_range(0..4))
                    .map(|k| {
                        let t = maybe(&mut rng, now - 0.06 + 0.02 * k as f64);
                        Timed::new(
                            t,
                            Attitude {
                                roll_rad: rnd(&mut rng, -0.5, 0.5),
                                pitch_rad: rnd(&mut rng, -0.5, 0.5),
                                yaw_rad: rnd(&mut rng, -7.0, 7.0),
                                roll_rate_radps: maybe(&mut rng, 0.0),
                                pitch_rate_radps: maybe(&mut rng, 0.0),
                                yaw_rate_radps: maybe(&mut rng, 0.0),
                            },
                        )
                    })
                    .collect();
                let vel: Vec<_> = (0..rng.gen_range(0..4))
                    .map(|_| {
                        let v = Vector3::new(maybe(&mut rng, 1.0), maybe(&mut rng, -2.0), maybe(&mut rng, 0.3));
                        Timed::new(maybe(&mut rng, now - 0.01), v)
                    })
                    .collect();
                let range: Vec<_> = (0..rng.gen_range(0..3)).map(|_| Timed::new(maybe(&mut rng, now - 0.01), rnd(&mut rng, 0.0, 8.0))).collect();
                let obs: Vec<_> = (0..rng.gen_range(0..3))
                    .map(|_| {
                        let d = rng.gen_range(0.0..0.2);
                        let tc = maybe(&mut rng, now - d);
                        let p = Vector3::new(rnd(&mut rng, -3.0, 3.0), rnd(&mut rng, -3.0, 3.0), rnd(&mut rng, 0.0, 8.0));
                        if rng.gen_bool(0.5) {
                            let mut r = crate::geometry::rot_z(rng.gen_range(-4.0..4.0));
                            if rng.gen_bool(0.1) {
                                r[(0, 0)] = garbage(&mut rng);
                            }
                            if rng.gen_bool(0.05) {
                                r = Matrix3::zeros();
                            }
                            TargetObservation::Camera(BoardObservation {
                                capture_time_s: tc,
                                position_cam_m: p,
                                rotation_cam_board: r,
                                markers: MarkerUse::Both,
                                reprojection_rms_px: garbage(&mut rng),
                            })
                        } else {
                            TargetObservation::Level { capture_time_s: tc, position_level_m: p, board_yaw_level_rad: None }
                        }
                    })
                    .collect();
                let command = match rng.gen_range(0..100) {
                    0 => Some(MissionCommand::Abort),
                    1..=4 => Some(MissionCommand::Start),
                    _ => None,
                };
                let landed = match rng.gen_range(0..50) {
                    0 => Some(true),
                    1..=25 => Some(false),
                    _ => None,
                };
                let inputs = Inputs { now_s: t_in, attitude: &att, velocity_ned_mps: &vel, position_ned_m: &[], range_m: &range, landed, observations: &obs, command };
                let o = c.tick(&inputs);
                check_output(&o, &limits, tick);
                phases.insert(o.phase);
            }
            // The garbage must not have kept the mission in one place.
            assert!(phases.len() >= 4, "seed {seed}: only {phases:?}");
        }
    }

    /// A kinematic closed loop: drone as a lagged velocity follower, boat at 1 m/s with a
    /// slow turn, camera at 30 fps with 50 ms latency and a field of view, range at 20 Hz.
    #[test]
    fn closed_loop_lands_on_a_moving_boat() {
        let cfg = ControllerConfig::default();
        let mut c = Controller::new(cfg.clone(), Box::new(ConstantSchedule::default()));
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut p, mut v, mut yaw) = (Vector3::new(-1.0, 0.6, -4.0), Vector3::zeros(), 0.3f64);
        let boat = |t: f64| Vector3::new(1.0 * t, 0.05 * t * t, 0.0);
        let (dt_phys, tau) = (0.005, 0.15);
        let mut t = 0.0f64;
        let mut sp = Setpoint::default();
        let mut pending: Vec<TargetObservation> = Vec::new();
        let (mut next_cam, mut next_att, mut next_range, mut next_tick) = (0.0, 0.0, 0.0, 0.0);
        let (mut att_buf, mut vel_buf, mut range_buf) = (Vec::new(), Vec::new(), Vec::new());
        let mut started = false;
        let mut contact = None;
        let mut seen = Vec::new();
        while t < 60.0 && contact.is_none() {
            // Physics.
            let r = crate::geometry::rot_z(yaw);
            let v_sp = r * Vector3::from(sp.velocity_level_mps);
            let dv = (v_sp - v) * (dt_phys / tau);
            let dv = if dv.norm() > 5.0 * dt_phys { dv * (5.0 * dt_phys / dv.norm()) } else { dv };
            v += dv;
            p += v * dt_phys;
            yaw += sp.yaw_rate_radps * dt_phys;
            t += dt_phys;
            let deck = boat(t);
            if p.z >= deck.z {
                contact = Some((p - deck).xy().norm());
            }
            // Sensors.
            if t >= next_att {
                next_att += 0.02;
                let noise = || 0.0;
                att_buf.push(Timed::new(t, Attitude { roll_rad: noise(), yaw_rad: yaw, ..Default::default() }));
                vel_buf.push(Timed::new(t, v));
            }
            if t >= next_range {
                next_range += 0.05;
                range_buf.push(Timed::new(t, (deck.z - p.z + 0.15 + rng.gen_range(-0.025..0.025)).max(0.0)));
            }
            if t >= next_cam {
                next_cam += 1.0 / 30.0;
                let rel = crate::geometry::rot_z(-yaw) * (deck - p);
                let visible = rel.xy().norm() < 0.6 * rel.z.max(0.0) && rel.z > 0.1 && rng.gen_bool(0.97);
                if visible {
                    let noise = Vector3::new(rng.gen_range(-0.01..0.01), rng.gen_range(-0.01..0.01), rng.gen_range(-0.02..0.02));
                    pending.push(TargetObservation::Level { capture_time_s: t, position_level_m: rel + noise, board_yaw_level_rad: None });
                }
            }
            // Control at 20 Hz, seeing frames 50 ms after capture.
            if t >= next_tick {
                next_tick += 0.05;
                let (ready, later): (Vec<_>, Vec<_>) = pending.iter().partition(|o| o.capture_time_s() <= t - 0.05);
                pending = later;
                let inputs = Inputs {
                    now_s: t,
                    attitude: &att_buf,
                    velocity_ned_mps: &vel_buf,
                    position_ned_m: &[],
                    range_m: &range_buf,
                    landed: None,
                    observations: &ready,
                    command: if started { None } else { Some(MissionCommand::Start) },
                };
                started = true;
                let o = c.tick(&inputs);
                check_output(&o, &cfg.limits, 0);
                if let Some(tr) = o.transition {
                    seen.push(tr.reason);
                }
                sp = o.setpoint;
                att_buf.clear();
                vel_buf.clear();
                range_buf.clear();
            }
        }
        let err = contact.expect("no deck contact within 60 s");
        assert!(err < 0.1, "landing error {err} m, transitions {seen:?}");
        assert!(seen.contains(&Reason::Aligned), "{seen:?}");
    }
}
