//! The setpoint law of each phase: which controllers run and how their outputs combine.
//!
//! - Idle, Abort: zero.
//! - Touchdown: the feed-forward horizontally (ride with the deck, no PID), v_z from Land's
//!   height tracking, at least `mission.touchdown_press_mps` (press down until the autopilot
//!   disarms: PX4's land detector needs a commanded descent to see ground contact).
//! - Explore: climb at `search_climb_mps` until `search_height_m` (no climb without a height),
//!   and hold horizontally; but while the last observation is younger than `predict_max_s`, fly
//!   towards the predicted target: feed-forward + PID, the PID's part (the closing speed) at
//!   most `chase_speed_mps` and `sqrt(2 chase_decel_mps2 d)` at d metres from the target, so
//!   that the drone arrives over it at the boat's speed. Before the boat velocity is valid the
//!   prediction is where the target was last seen and there is no feed-forward.
//! - Align: `ramp(PID(e)) + feed-forward` while t_align < beta (the paper's ramp on the PID's
//!   output; the measured boat velocity is matched at once), pass-through after; v_z = 0
//!   (constant height), but never sinking more than `config::ALIGN_SINK_BAND_M` below
//!   `max(the height Align began at, mission.align_min_height_m)`: below that it climbs back
//!   (`mission.align_height_gain_per_s`). While the ramp holds the command back towards the
//!   error, the PID does not integrate on that axis (`control.ramp_holds_integrator`).
//! - Land: feed-forward + PID(e), no ramp; v_z from the tanh descent along a reference height,
//!   with a PI term on the measured height above it (`descent.height_gain_per_s`; 0 without a
//!   height); below the commit height with the target unseen (no observation arrived for
//!   `descent.blind_after_s`), at least `descent.blind_drop_mps`; never above the stall bound
//!   (`descent.stall_bound`: a speed from which the autopilot, left without setpoints, still
//!   reaches the deck at `descent.stall_touchdown_mps`), its time stretched by the link's
//!   measured round trip ([`Guidance::set_link_delay`]).
//! - Yaw (Align, Land): `yaw_gain_per_s` × the board's yaw relative to the heading; 0 without a
//!   fresh board pose.
//!
//! The boat-velocity feed-forward (`feedforward_gain` × boat velocity in the level frame) is our
//! addition beyond the paper, whose integrator alone has to learn the boat's speed. Limits are
//! applied afterwards by the core's `sanitize`.
//!
//! Velocity-error feedback (our addition, `velocity_feedback_gain` k_v): in Align and Land the
//! horizontal command `v_des` becomes `v_des + k (v_des - v_drone)`, with the
//! drone's measured velocity rotated into the level frame and k fading linearly from k_v at zero
//! error to 0 at `velocity_feedback_zone_m`. It stiffens PX4's slow velocity loop against gusts
//! while the drone holds over the target, and stays out of a pursuit, where it would only
//! saturate the command; without a fresh velocity or a target it is skipped.

use super::{Phase, Transition};
use crate::config::{ControllerConfig, MissionConfig, RampConfig, ALIGN_SINK_BAND_M};
use crate::control::descent::StallBound;
use crate::control::{Gains, HorizontalPid, PidLimits, Ramp, RampParams, TanhDescent};
use crate::estimate::TargetEstimate;
use crate::types::Setpoint;

/// What the setpoint law needs in one tick.
#[derive(Debug, Clone, Copy)]
pub struct GuidanceInput<'a> {
    /// The phase after this tick's transition.
    pub phase: Phase,
    /// Time since the phase was entered, s.
    pub time_in_phase_s: f64,
    /// This tick's measured dt, s (0 when time did not advance).
    pub dt_s: f64,
    /// The estimate at this tick.
    pub estimate: &'a TargetEstimate,
    /// The scheduled gains (already sanitized).
    pub gains: Gains,
    /// The factor on the velocity-error feedback gain (`core::delay_gain_factor`; 1 by design).
    pub feedback_factor: f64,
}

/// The controllers of the mission and their composition (see the module doc).
#[derive(Debug, Clone)]
pub struct Guidance {
    pid: HorizontalPid,
    ramp: Ramp,
    descent: TanhDescent,
    height_tracking: HeightTracking,
    ramp_cfg: RampConfig,
    mission: MissionConfig,
    dt_min_s: f64,
    dt_max_s: f64,
    ramp_holds_integrator: bool,
    /// Land's blind drop: (speed, after how long unseen) (`descent.blind_drop_mps`).
    blind_drop: (f64, f64),
    /// Land's bound for a stall (`descent.stall_bound`).
    stall: Option<StallBound>,
    /// The link's measured one-way delay, s ([`Guidance::set_link_delay`]).
    link_delay_s: f64,
    /// Align's height floor reference, m (set on its first tick with a height).
    align_reference_m: Option<f64>,
    /// The feed-forward of the last tick, level frame, m/s (Align's ramp restarts from the
    /// command minus it).
    last_ff: [f64; 2],
}

/// Land's height tracking (see `DescentConfig::height_gain_per_s`): a reference height that
/// descends on the tanh profile from where Land began, and a PI term on the measured height's
/// distance above it.
#[derive(Debug, Clone)]
struct HeightTracking {
    kp_per_s: f64,
    ki_per_s2: f64,
    i_max_mps: f64,
    reference_m: Option<f64>,
    integral_mps: f64,
}

impl HeightTracking {
    fn new(c: &crate::config::DescentConfig) -> Self {
        Self { kp_per_s: c.height_gain_per_s, ki_per_s2: c.height_integral_per_s2, i_max_mps: c.height_integral_max_mps, reference_m: None, integral_mps: 0.0 }
    }

    fn reset(&mut self) {
        self.reference_m = None;
        self.integral_mps = 0.0;
    }

    /// v_z (down) at measured height `h`: the tanh profile at `h` (the paper's), plus
    /// `kp · (h − reference)`, plus the integral, which grows only once the reference has reached
    /// the deck (the profile would have landed by now, the drone has not: an estimate bias holds
    /// it up); never a climb. The reference starts at `h` and moves down by `dt` of the profile
    /// per tick, never below 0.
    fn next(&mut self, descent: &TanhDescent, h: f64, dt: f64) -> f64 {
        let bare = descent.next(h);
        if self.kp_per_s == 0.0 && self.ki_per_s2 == 0.0 {
            return bare; // the paper's open profile
        }
        let r = *self.reference_m.get_or_insert(h);
        self.reference_m = Some((r - descent.next(r) * dt).max(0.0));
        let e = h - r;
        if e.is_finite() && dt > 0.0 && r <= 0.0 {
            self.integral_mps = (self.integral_mps + self.ki_per_s2 * e * dt).clamp(0.0, self.i_max_mps);
        }
        let v = bare + self.kp_per_s * e + self.integral_mps;
        if v.is_finite() {
            v.max(0.0)
        } else {
            0.0
        }
    }
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// `v` scaled down to a norm of at most `max` (direction kept; a non-finite `v` is zero).
fn clamp_norm(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = v[0].hypot(v[1]);
    if !n.is_finite() {
        [0.0; 2]
    } else if n > max {
        [v[0] * max / n, v[1] * max / n]
    } else {
        v
    }
}

impl Guidance {
    /// Controllers configured from `cfg`, reset.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self {
            pid: HorizontalPid::new(PidLimits::from(&cfg.control)),
            ramp: Ramp::default(),
            descent: TanhDescent::from(&cfg.descent),
            height_tracking: HeightTracking::new(&cfg.descent),
            ramp_cfg: cfg.ramp,
            mission: cfg.mission,
            dt_min_s: cfg.control.dt_min_s,
            dt_max_s: cfg.control.dt_max_s,
            ramp_holds_integrator: cfg.control.ramp_holds_integrator,
            blind_drop: (cfg.descent.blind_drop_mps, cfg.descent.blind_after_s),
            stall: Option::<StallBound>::from(&cfg.descent),
            link_delay_s: 0.0,
            align_reference_m: None,
            last_ff: [0.0; 2],
        }
    }

    /// The link's measured one-way delay, s (0 until measured; clamped to
    /// [0, `estimate::MAX_LINK_DELAY_S`]). A setpoint that slows the descent reaches the autopilot
    /// that much later, and its effect is seen that much later again: the stall bound's time
    /// (`descent.stall_time_s`) grows by the round trip.
    pub fn set_link_delay(&mut self, one_way_s: f64) {
        self.link_delay_s = crate::estimate::clamp_link_delay(one_way_s);
    }

    /// Resets every controller.
    pub fn reset(&mut self) {
        self.pid.reset();
        self.ramp.start([0.0, 0.0]);
        self.height_tracking.reset();
        self.align_reference_m = None;
    }

    /// Entry actions of a phase. `flying_mps` is the horizontal velocity commanded last tick
    /// (level frame): Align's ramp starts from it so the command does not jump.
    /// - Explore: the PID restarts (no derivative kick when a target reappears).
    /// - Align: the ramp restarts from `flying_mps` minus the last feed-forward, the height
    ///   floor from the next height; the PID keeps its integrator (coming back from Land it
    ///   holds the boat-speed compensation).
    /// - Land: nothing (tracking continues).
    /// - Idle, Abort: everything resets.
    /// - Touchdown: nothing (it keeps tracking the deck until the disarm).
    pub fn on_enter(&mut self, t: &Transition, flying_mps: [f64; 2]) {
        match t.to {
            Phase::Explore => self.pid.reset(),
            Phase::Align => {
                self.ramp.start([flying_mps[0] - self.last_ff[0], flying_mps[1] - self.last_ff[1]]);
                self.align_reference_m = None;
            }
            Phase::Land => self.height_tracking.reset(),
            Phase::Idle | Phase::Abort => self.reset(),
            Phase::Touchdown => {}
        }
    }

    /// Align's v_z (down): 0, or a climb back once the height `h` has sunk more than
    /// [`ALIGN_SINK_BAND_M`] below the reference (`max(first height, align_min_height_m)`), at
    /// `align_height_gain_per_s` × the shortfall beyond the band, at most `search_climb_mps`.
    fn align_floor(&mut self, h: Option<f64>) -> f64 {
        let m = self.mission;
        let Some(h) = h.filter(|h| h.is_finite()) else { return 0.0 };
        let r = *self.align_reference_m.get_or_insert(h.max(m.align_min_height_m));
        let short = r - ALIGN_SINK_BAND_M - h;
        if short > 0.0 {
            -(m.align_height_gain_per_s * short).min(m.search_climb_mps)
        } else {
            0.0
        }
    }

    /// The setpoint of this tick, before limits.
    pub fn setpoint(&mut self, inp: &GuidanceInput<'_>) -> Setpoint {
        let est = inp.estimate;
        let m = self.mission;
        let ff = est.boat_velocity_level_mps.map_or([0.0; 2], |v| [v.x * m.feedforward_gain, v.y * m.feedforward_gain]);
        self.last_ff = ff;
        let err = est.relative_level_m.map(|p| [p.x, p.y]);
        // The tick's dt as the ramp and the descent take it (0 when time did not advance).
        let dt = if inp.dt_s > 0.0 { inp.dt_s.clamp(self.dt_min_s, self.dt_max_s) } else { 0.0 };
        let yaw_rate = match inp.phase {
            Phase::Align | Phase::Land => est.board_yaw_rel_rad.map_or(0.0, |y| m.yaw_gain_per_s * y),
            _ => 0.0,
        };
        let (horizontal, down) = match inp.phase {
            Phase::Idle | Phase::Abort => ([0.0; 2], 0.0),
            Phase::Touchdown => {
                // Until the autopilot disarms: ride with the deck at the estimated boat velocity
                // (the feed-forward; no PID, which would wind up against a deck the feet already
                // stand on), and keep descending on Land's height tracking, at least at v_min:
                // PX4's EKF was seen 0.2-0.3 m/s off near the deck, so v_min alone rose off it,
                // and PX4's land detector needs a commanded descent of at least 0.275 m/s to
                // see ground contact (`mission.touchdown_press_mps`).
                // Not the drone's own velocity: fed back to an autopilot that flies its biased
                // estimate, that drifts without bound (PX4 SIH under the bridge: 11 m).
                let press = self.descent.v_min_mps.max(m.touchdown_press_mps);
                let down = est.height_m.map_or(press, |h| self.height_tracking.next(&self.descent, h, dt));
                (ff, down.max(press))
            }
            Phase::Explore => {
                let predicting = est.target_age_s.is_some_and(|a| a < m.predict_max_s);
                let horizontal = match err {
                    Some(e) if predicting => {
                        let d = e[0].hypot(e[1]);
                        let closing = m.chase_speed_mps.min((2.0 * m.chase_decel_mps2 * d).sqrt());
                        add(ff, clamp_norm(self.pid.next(e, inp.dt_s, &inp.gains), closing))
                    }
                    _ => {
                        self.pid.reset();
                        [0.0; 2]
                    }
                };
                let down = match est.height_m {
                    Some(h) if h < m.search_height_m => -m.search_climb_mps,
                    _ => 0.0,
                };
                (horizontal, down)
            }
            Phase::Align => {
                // The paper's ramp shapes the PID's output; the boat-velocity feed-forward (a
                // measured speed to match, not an error to rush at) is added after it.
                let v = match err {
                    Some(e) => self.pid.next(e, inp.dt_s, &inp.gains),
                    None => [0.0; 2],
                };
                let p = RampParams {
                    t_s: inp.time_in_phase_s,
                    beta_s: inp.gains.beta_s,
                    accel_mps2: self.ramp_cfg.accel_mps2,
                    deadband_mps: self.ramp_cfg.deadband_mps,
                    dt_s: dt,
                };
                let out = self.ramp.next(v, &p);
                if let (Some(e), true) = (err, self.ramp_holds_integrator) {
                    // The ramp holds the command back towards the error: no integration there.
                    let held = |k: usize| (v[k] - out[k]).abs() > self.ramp_cfg.deadband_mps && (v[k] - out[k]) * e[k] > 0.0;
                    self.pid.hold_integrator([held(0), held(1)]);
                }
                (add(out, ff), self.align_floor(est.height_m))
            }
            Phase::Land => {
                let v = match err {
                    Some(e) => add(ff, self.pid.next(e, inp.dt_s, &inp.gains)),
                    None => ff,
                };
                let down = est.height_m.map_or(0.0, |h| self.height_tracking.next(&self.descent, h, dt));
                // Committed and blind (`descent.blind_drop_mps`): shorten the drift on prediction.
                let (drop, after) = self.blind_drop;
                let blind = est.target_unseen_s.is_none_or(|a| a > after);
                let committed = est.height_m.is_some_and(|h| h <= m.commit_height_m);
                let down = if blind && committed { down.max(drop) } else { down };
                // Never faster than a stall could survive (`descent.stall_bound`).
                let down = match (self.stall, est.height_m) {
                    (Some(b), Some(h)) => down.min(StallBound { hold_after_s: b.hold_after_s + 2.0 * self.link_delay_s, ..b }.max_speed_mps(h)),
                    _ => down,
                };
                (v, down)
            }
        };
        let horizontal = match (inp.phase, est.drone_velocity_ned_mps, err) {
            (Phase::Align | Phase::Land, Some(v), Some(e)) => {
                // Velocity-error feedback (module doc): v_des + k (v_des - v_drone), level frame,
                // with k fading from k_v at zero error to 0 at the feedback zone's edge.
                let zone = m.velocity_feedback_zone_m;
                let fade = if zone > 0.0 { (1.0 - e[0].hypot(e[1]) / zone).clamp(0.0, 1.0) } else { 0.0 };
                let k = m.velocity_feedback_gain * fade * inp.feedback_factor.clamp(0.0, 1.0);
                let (s, c) = est.yaw_rad.sin_cos();
                let v_level = [c * v.x + s * v.y, -s * v.x + c * v.y];
                [horizontal[0] + k * (horizontal[0] - v_level[0]), horizontal[1] + k * (horizontal[1] - v_level[1])]
            }
            _ => horizontal,
        };
        Setpoint { velocity_level_mps: [horizontal[0], horizontal[1], down], yaw_rate_radps: yaw_rate }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DescentConfig;

    /// Flies a descent from 4 m where the autopilot's vertical velocity estimate is `bias` m/s
    /// too fast downwards (so it sinks `bias` slower than asked): the time to reach the deck.
    fn descent_time(cfg: &DescentConfig, bias: f64) -> Option<f64> {
        let descent = TanhDescent::from(cfg);
        let mut ht = HeightTracking::new(cfg);
        let (mut h, dt) = (4.0f64, 0.05);
        for i in 0..2400 {
            if h <= 0.0 {
                return Some(i as f64 * dt);
            }
            let v = ht.next(&descent, h, dt);
            assert!(v.is_finite() && v >= 0.0);
            h -= (v - bias).max(-0.5) * dt;
        }
        None
    }

    #[test]
    fn height_tracking_lands_through_an_estimate_bias() {
        let tracked = DescentConfig::default();
        let open = DescentConfig { height_gain_per_s: 0.0, height_integral_per_s2: 0.0, ..tracked };
        // No bias: about the same descent either way.
        let (a, b) = (descent_time(&open, 0.0).unwrap(), descent_time(&tracked, 0.0).unwrap());
        assert!((a - b).abs() < 1.0, "{a} {b}");
        // 0.25 m/s of bias (PX4 SIH near the deck): the open profile hovers, tracking lands.
        assert_eq!(descent_time(&open, 0.25), None);
        let t = descent_time(&tracked, 0.25).expect("lands");
        assert!(t < 15.0, "{t}");
    }

    /// Explore's horizontal setpoint for one tick on a target predicted `e` metres away (level
    /// frame), with the boat velocity `boat` when it is valid.
    fn explore_setpoint(e: [f64; 2], boat: Option<[f64; 2]>) -> [f64; 2] {
        use nalgebra::Vector3;
        let cfg = ControllerConfig::default();
        let mut g = Guidance::new(&cfg);
        let mut est = crate::estimate::TargetEstimator::new(&cfg).estimate(0.0);
        est.relative_level_m = Some(Vector3::new(e[0], e[1], 5.0));
        est.target_age_s = Some(3.0);
        est.velocity_valid = boat.is_some();
        est.boat_velocity_level_mps = boat.map(|b| Vector3::new(b[0], b[1], 0.0));
        est.height_m = Some(6.0);
        let gains = Gains { kp: 2.0, ki: 1.0, kd: 0.6, beta_s: 2.15 };
        let sp = g.setpoint(&GuidanceInput { phase: Phase::Explore, time_in_phase_s: 1.0, dt_s: 0.05, estimate: &est, gains, feedback_factor: 1.0 });
        [sp.velocity_level_mps[0], sp.velocity_level_mps[1]]
    }

    #[test]
    fn the_chase_closes_at_a_speed_it_can_stop_from() {
        let m = MissionConfig::default();
        let closing = |e: [f64; 2], boat: [f64; 2]| {
            let v = explore_setpoint(e, Some(boat));
            (v[0] - boat[0]).hypot(v[1] - boat[1])
        };
        // 8 m behind a 1 m/s boat: the PID alone (Kp 2) asked for 16 m/s on top of the boat's
        // speed; the closing speed is sqrt(2 a d), towards the target.
        let c = closing([8.0, 0.0], [1.0, 0.0]);
        assert!((c - (2.0 * m.chase_decel_mps2 * 8.0).sqrt().min(m.chase_speed_mps)).abs() < 1e-9, "{c}");
        let v = explore_setpoint([0.0, -8.0], Some([1.0, 0.0]));
        assert!(v[1] < 0.0 && (v[0] - 1.0).abs() < 1e-9, "{v:?}");
        // Far away: at most chase_speed_mps.
        assert!((closing([60.0, 0.0], [3.0, 0.0]) - m.chase_speed_mps).abs() < 1e-9);
        // Close in, the PID's own output is below the bound: untouched (Kp 2 x 0.2 m + Kd).
        let c = closing([0.2, 0.0], [1.0, 0.0]);
        assert!(c < (2.0 * m.chase_decel_mps2 * 0.2).sqrt() && c > 0.3, "{c}");
    }

    #[test]
    fn without_a_boat_velocity_the_chase_flies_to_where_the_target_was_seen() {
        // A board seen for a moment in the climb, the boat velocity not valid yet: towards the
        // last sighting, with no feed-forward (it used to hold and let the boat drive away).
        let v = explore_setpoint([4.0, 3.0], None);
        assert!(v[0] > 0.0 && v[1] > 0.0 && (v[0] / v[1] - 4.0 / 3.0).abs() < 1e-6, "{v:?}");
    }

    /// One tick of `phase` at height `h` (target 0.1 m off, level frame), after `g`'s history.
    fn tick(g: &mut Guidance, phase: Phase, h: f64) -> Setpoint {
        use nalgebra::Vector3;
        let cfg = ControllerConfig::default();
        let mut est = crate::estimate::TargetEstimator::new(&cfg).estimate(0.0);
        est.relative_level_m = Some(Vector3::new(0.1, 0.0, h));
        est.target_age_s = Some(0.05);
        est.target_unseen_s = Some(0.05);
        est.height_m = Some(h);
        let gains = Gains { kp: 2.0, ki: 1.0, kd: 0.6, beta_s: 2.15 };
        g.setpoint(&GuidanceInput { phase, time_in_phase_s: 5.0, dt_s: 0.05, estimate: &est, gains, feedback_factor: 1.0 })
    }

    fn enter(g: &mut Guidance, to: Phase) {
        g.on_enter(&Transition { time_s: 0.0, from: Phase::Land, to, reason: super::super::Reason::ErrorGrew }, [0.0; 2]);
    }

    #[test]
    fn align_climbs_back_once_it_sank_below_its_floor() {
        let m = MissionConfig::default();
        let mut g = Guidance::new(&ControllerConfig::default());
        // Entered at 2.4 m (from Land, still sinking): v_z 0 while within the band below it...
        enter(&mut g, Phase::Align);
        assert_eq!(tick(&mut g, Phase::Align, 2.4).velocity_level_mps[2], 0.0);
        assert_eq!(tick(&mut g, Phase::Align, 2.4 - ALIGN_SINK_BAND_M + 1e-9).velocity_level_mps[2], 0.0);
        // ... a climb at the gain beyond it, at most search_climb_mps.
        let vz = tick(&mut g, Phase::Align, 2.0).velocity_level_mps[2];
        assert!((vz + m.align_height_gain_per_s * (2.4 - ALIGN_SINK_BAND_M - 2.0)).abs() < 1e-12, "{vz}");
        assert_eq!(tick(&mut g, Phase::Align, 0.7).velocity_level_mps[2], -m.search_climb_mps);
        // Never a descent above the reference (the paper's constant height).
        assert_eq!(tick(&mut g, Phase::Align, 3.5).velocity_level_mps[2], 0.0);
        // Entered low down: the reference is align_min_height_m.
        enter(&mut g, Phase::Align);
        assert_eq!(tick(&mut g, Phase::Align, 0.5).velocity_level_mps[2], -(m.align_height_gain_per_s * (m.align_min_height_m - ALIGN_SINK_BAND_M - 0.5)));
        // Gain 0: the paper's v_z = 0 whatever the height.
        let mut cfg = ControllerConfig::default();
        cfg.mission.align_height_gain_per_s = 0.0;
        let mut g = Guidance::new(&cfg);
        enter(&mut g, Phase::Align);
        tick(&mut g, Phase::Align, 3.0);
        assert_eq!(tick(&mut g, Phase::Align, 0.3).velocity_level_mps[2], 0.0);
    }

    #[test]
    fn a_measured_link_delay_slows_the_descent_by_the_stall_bound() {
        // Held up at 1.5 m for 2 s (an estimate bias), the height tracking pushes the descent
        // to the stall bound; a 0.3 s link lowers the bound (its time + the 0.6 s round trip).
        let cfg = ControllerConfig::default();
        let b = Option::<StallBound>::from(&cfg.descent).unwrap();
        let pushed = |delay: f64| {
            let mut g = Guidance::new(&cfg);
            g.set_link_delay(delay);
            enter(&mut g, Phase::Land);
            (0..40).map(|_| tick(&mut g, Phase::Land, 1.5).velocity_level_mps[2]).last().unwrap()
        };
        let (fast, slow) = (pushed(0.0), pushed(0.3));
        assert!((fast - b.max_speed_mps(1.5)).abs() < 1e-12, "{fast}");
        let bound = StallBound { hold_after_s: b.hold_after_s + 0.6, ..b }.max_speed_mps(1.5);
        assert!(slow < fast - 0.1 && (slow - bound).abs() < 1e-12, "{slow} {fast} {bound}");
    }

    #[test]
    fn height_tracking_starts_on_the_profile_and_never_climbs() {
        let cfg = DescentConfig { height_gain_per_s: 2.0, ..DescentConfig::default() };
        let descent = TanhDescent::from(&cfg);
        let mut ht = HeightTracking::new(&cfg);
        assert_eq!(ht.next(&descent, 3.0, 0.05), descent.next(3.0));
        // Far below the reference (a wave lifted the deck): no climb.
        assert_eq!(ht.next(&descent, 0.5, 0.05), 0.0);
        // Integral only (height gain 0): the bare profile until the reference has landed.
        let mut ht = HeightTracking::new(&DescentConfig { height_gain_per_s: 0.0, ..DescentConfig::default() });
        ht.next(&descent, 3.0, 0.05);
        assert_eq!(ht.next(&descent, 0.5, 0.05), descent.next(0.5));
        ht.reset();
        assert_eq!(ht.next(&descent, 1.0, 0.05), descent.next(1.0));
        assert_eq!(ht.next(&descent, f64::NAN, 0.05), 0.0);
    }
}
