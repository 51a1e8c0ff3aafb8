//! The landing mission: Idle → Explore → Align → Land → Touchdown (+ Abort), as an explicit
//! phase enum with entry handling and named, documented rules (the PX4 flight-task style).
//!
//! The paper's flow chart is not in its text; these are our rules. Every transition is one of
//! the [`Reason`]s below, recorded with its time in a [`Transition`]. At most one transition
//! happens per tick; rules are checked in the order listed, the first that holds wins. "For a
//! dwell" means the condition held on every tick from its first tick until now, with
//! `now - first >= dwell` (so a dwell of 0.5 s is met at 0.5 s, not at 0.499999 s).
//!
//! Any phase:
//! - [`Reason::AbortCommand`]: `MissionCommand::Abort` → Abort (from any phase but Abort).
//! - [`Reason::StartCommand`] / [`Reason::StartTargetInView`]: `MissionCommand::Start` in Idle,
//!   Abort or Touchdown → Explore, or straight to Align when the target is valid. Start in an
//!   active phase is ignored.
//! - [`Reason::TimeWentBackwards`]: the tick's time is earlier than the previous tick's (a clock
//!   fault; the estimator has been reset) → Explore from Explore, Align or Land (Explore
//!   restarts its timer).
//!
//! Explore (no target: climb to `search_height_m` and hold, or chase the prediction):
//! - [`Reason::TargetFound`]: target valid (age < `lost_timeout_s`) → Align.
//! - [`Reason::ExploreTimeout`]: `explore_timeout_s` in Explore → Abort (target not found).
//! - [`Reason::SearchTimeout`]: Explore and Align together for `search_timeout_s` since the start
//!   or the last Land → Abort (a target seen on and off, never landed on).
//!
//! Align (ramp + PID at constant height, never sinking far below where it began; the guidance
//! doc):
//! - [`Reason::TargetLost`]: target age >= `lost_timeout_s` (or no target) → Explore.
//! - [`Reason::Aligned`]: the height is known and the horizontal error < the alignment radius
//!   `max(align_radius_min_m, align_radius_per_m * h)` (× the situation's `radius_scale`, 1
//!   unless the link is slow) for `align_dwell_s` → Land.
//!
//! Land (tanh descent + PID):
//! - [`Reason::AutopilotLanded`]: the autopilot reports landed → Touchdown.
//! - [`Reason::TouchdownDetected`]: h < `touchdown_height_m` and still (|v_z| <
//!   `touchdown_speed_mps`, or h within [`TOUCHDOWN_HEIGHT_STEADY_M`] of where it first went
//!   below `touchdown_height_m`) for `touchdown_dwell_s` → Touchdown. The daemon still disarms
//!   only once the autopilot's land detector agrees.
//! - Above the commit height only (h > `commit_height_m`, or h unknown before Land has seen a
//!   height at or below it: once committed, a height lost low down — the range below its
//!   minimum at the deck, as PX4 SIH's reads 0 cm there — does not take the drone back up):
//!   - [`Reason::LandTargetLost`]: target age >= `land_lost_timeout_s` → Align (which holds the
//!     altitude; its own `TargetLost` rule then takes it to Explore).
//!   - [`Reason::ErrorGrew`]: error > `land_abort_factor` × the alignment radius (× the
//!     situation's `radius_scale`) for `land_abort_dwell_s` → Align.
//!
//! Touchdown and Abort stay until Start. Never does: I/O, clocks, computing velocities (that is
//! [`guidance`]).

pub mod guidance;

use serde::Serialize;

use crate::config::MissionConfig;
use crate::types::MissionCommand;

pub use guidance::Guidance;

/// The mission's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Not running: zero setpoint, `active = false`.
    #[default]
    Idle,
    /// Searching: climb to regain the view, or chase the predicted target.
    Explore,
    /// Tracking horizontally at constant height (ramp + PID), estimating the boat's velocity.
    Align,
    /// Descending on the tanh profile while tracking.
    Land,
    /// On the deck: riding with it at the estimated boat velocity and pressing down (the guidance
    /// doc); a disarm is requested (the daemon sends it once the autopilot agrees).
    Touchdown,
    /// Stopped by a command or a failure: zero setpoint, `active = false` (the daemon hands the
    /// vehicle back to the autopilot's own hold).
    Abort,
}

impl Phase {
    /// Phases in which the core flies the vehicle.
    pub fn is_flying(self) -> bool {
        matches!(self, Phase::Explore | Phase::Align | Phase::Land)
    }
}

/// Why a transition happened (the named rules of the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// `MissionCommand::Start` without a valid target.
    StartCommand,
    /// `MissionCommand::Start` with the target already in view.
    StartTargetInView,
    /// `MissionCommand::Abort`.
    AbortCommand,
    /// Explore saw the target.
    TargetFound,
    /// Explore did not find the target within `explore_timeout_s`.
    ExploreTimeout,
    /// Explore and Align together lasted `search_timeout_s` since the start or the last Land.
    SearchTimeout,
    /// Align lost the target for `lost_timeout_s`.
    TargetLost,
    /// Align held the error inside the alignment radius for `align_dwell_s`.
    Aligned,
    /// Land lost the target for `land_lost_timeout_s` above the commit height.
    LandTargetLost,
    /// Land's error stayed beyond `land_abort_factor` radii for `land_abort_dwell_s` above the
    /// commit height.
    ErrorGrew,
    /// The autopilot reported landed.
    AutopilotLanded,
    /// Low and still for `touchdown_dwell_s`.
    TouchdownDetected,
    /// The tick's time went backwards.
    TimeWentBackwards,
}

/// One phase change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Transition {
    /// The tick's time, s.
    pub time_s: f64,
    /// The phase left.
    pub from: Phase,
    /// The phase entered.
    pub to: Phase,
    /// The rule that fired.
    pub reason: Reason,
}

/// What the rules look at in one tick (built by the core from the estimate).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Situation {
    /// The tick's time, s.
    pub now_s: f64,
    /// Time since the target was last observed, s (None: no target at all): the capture age
    /// less the link's measured delay (`TargetEstimate::target_overdue_s`).
    pub target_age_s: Option<f64>,
    /// Horizontal error (norm of the predicted target's level x, y), m.
    pub horizontal_error_m: Option<f64>,
    /// Height above the deck, m.
    pub height_m: Option<f64>,
    /// The drone's vertical speed (NED, positive down), m/s, when fresh.
    pub vertical_speed_mps: Option<f64>,
    /// The autopilot's landed flag.
    pub landed: Option<bool>,
    /// A command this tick.
    pub command: Option<MissionCommand>,
    /// The tick's time is earlier than the previous tick's.
    pub time_went_backwards: bool,
    /// The factor on the alignment radius in the `Aligned` and `ErrorGrew` rules, >= 1 (a
    /// smaller or non-finite value counts as 1): `1 / core::delay_gain_factor`. A loop slowed
    /// for a long link tracks that much looser (the estimate's wandering errors are rejected
    /// later): at 300 ms each way the error wandered 0.1–0.5 m in Align for 40 s at 2 m, never
    /// inside the 10 cm radius for the dwell, and a Land that grew to 0.45 m was taken for a
    /// diverging one (`boatland-sim faults` latency-300, issue 12).
    pub radius_scale: f64,
}

/// How little the measured height may change during `touchdown_dwell_s` for the drone to count
/// as still on the deck without the autopilot's vertical speed, m (two LiDAR-Lite steps).
pub const TOUCHDOWN_HEIGHT_STEADY_M: f64 = 0.02;

/// The phase state machine (see the module doc for its rules).
#[derive(Debug, Clone)]
pub struct Mission {
    cfg: MissionConfig,
    phase: Phase,
    entered_s: f64,
    aligned_since_s: Option<f64>,
    diverged_since_s: Option<f64>,
    still_since_s: Option<f64>,
    /// Land's last known height was at or below `commit_height_m` (cleared on every phase entry).
    committed: bool,
    /// The height when it first fell below `touchdown_height_m` (cleared when it rises above).
    low_since_height_m: Option<(f64, f64)>,
    last: Option<Transition>,
    /// Since when the mission has been searching (Explore or Align) without reaching Land.
    searching_since_s: Option<f64>,
}

/// Keeps `since` while `cond` holds (starting it now if needed), clears it otherwise; true when
/// it has held for `dwell`.
fn dwell(since: &mut Option<f64>, cond: bool, now: f64, dwell_s: f64) -> bool {
    if !cond {
        *since = None;
        return false;
    }
    let start = *since.get_or_insert(now);
    now - start >= dwell_s
}

impl Mission {
    /// A mission in Idle.
    pub fn new(cfg: MissionConfig) -> Self {
        Self { cfg, phase: Phase::Idle, entered_s: 0.0, aligned_since_s: None, diverged_since_s: None, still_since_s: None, committed: false, low_since_height_m: None, last: None, searching_since_s: None }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Time since the current phase was entered, s (>= 0).
    pub fn time_in_phase_s(&self, now_s: f64) -> f64 {
        let t = now_s - self.entered_s;
        if t.is_finite() {
            t.max(0.0)
        } else {
            0.0
        }
    }

    /// The last transition, if any.
    pub fn last_transition(&self) -> Option<Transition> {
        self.last
    }

    fn target_valid(&self, s: &Situation) -> bool {
        s.target_age_s.is_some_and(|a| a < self.cfg.lost_timeout_s)
    }

    /// Applies the rules for one tick; returns the transition that happened, if any.
    pub fn step(&mut self, s: &Situation) -> Option<Transition> {
        let next = self.rule(s);
        next.map(|(to, reason)| self.enter(to, reason, s.now_s))
    }

    fn rule(&mut self, s: &Situation) -> Option<(Phase, Reason)> {
        let c = self.cfg;
        let now = s.now_s;
        match s.command {
            Some(MissionCommand::Abort) if self.phase != Phase::Abort => return Some((Phase::Abort, Reason::AbortCommand)),
            Some(MissionCommand::Start) if !self.phase.is_flying() => {
                return Some(if self.target_valid(s) {
                    (Phase::Align, Reason::StartTargetInView)
                } else {
                    (Phase::Explore, Reason::StartCommand)
                });
            }
            _ => {}
        }
        if s.time_went_backwards && matches!(self.phase, Phase::Align | Phase::Land | Phase::Explore) {
            return Some((Phase::Explore, Reason::TimeWentBackwards));
        }
        if matches!(self.phase, Phase::Explore | Phase::Align)
            && self.searching_since_s.is_some_and(|t0| now - t0 >= c.search_timeout_s)
        {
            return Some((Phase::Abort, Reason::SearchTimeout));
        }
        let h = s.height_m.filter(|h| h.is_finite());
        let radius = c.align_radius_m(h);
        let radius_scale = if s.radius_scale.is_finite() { s.radius_scale.max(1.0) } else { 1.0 };
        let age = s.target_age_s.filter(|a| a.is_finite());
        match self.phase {
            Phase::Idle | Phase::Touchdown | Phase::Abort => None,
            Phase::Explore => {
                if self.target_valid(s) {
                    Some((Phase::Align, Reason::TargetFound))
                } else if self.time_in_phase_s(now) >= c.explore_timeout_s {
                    Some((Phase::Abort, Reason::ExploreTimeout))
                } else {
                    None
                }
            }
            Phase::Align => {
                if !age.is_some_and(|a| a < c.lost_timeout_s) {
                    return Some((Phase::Explore, Reason::TargetLost));
                }
                let inside = h.is_some() && s.horizontal_error_m.is_some_and(|e| e < radius * radius_scale);
                dwell(&mut self.aligned_since_s, inside, now, c.align_dwell_s).then_some((Phase::Land, Reason::Aligned))
            }
            Phase::Land => {
                if s.landed == Some(true) {
                    return Some((Phase::Touchdown, Reason::AutopilotLanded));
                }
                // Still: the autopilot's vertical speed is small, or the measured height has not
                // moved by more than `TOUCHDOWN_HEIGHT_STEADY_M` since the dwell began (PX4's
                // EKF was seen 0.2-0.3 m/s off near the deck: on the deck its v_z is no proof).
                // Steady: within `TOUCHDOWN_HEIGHT_STEADY_M` of a reference that restarts (with
                // its clock) whenever the height leaves it, so a drone that sank onto the deck
                // and then sits still counts from where it stopped.
                let low = h.is_some_and(|h| h < c.touchdown_height_m);
                let slow = s.vertical_speed_mps.is_some_and(|v| v.abs() < c.touchdown_speed_mps);
                match (low, h, self.low_since_height_m) {
                    (true, Some(h), Some((h0, _))) if (h - h0).abs() <= TOUCHDOWN_HEIGHT_STEADY_M => {}
                    (true, Some(h), _) => self.low_since_height_m = Some((h, now)),
                    _ => self.low_since_height_m = None,
                }
                let steady = self.low_since_height_m.is_some_and(|(_, since)| now - since >= c.touchdown_dwell_s);
                if dwell(&mut self.still_since_s, low && slow, now, c.touchdown_dwell_s) || steady {
                    return Some((Phase::Touchdown, Reason::TouchdownDetected));
                }
                if let Some(h) = h {
                    self.committed = h <= c.commit_height_m;
                }
                let above_commit = match h {
                    Some(h) => h > c.commit_height_m,
                    None => !self.committed,
                };
                if above_commit && !age.is_some_and(|a| a < c.land_lost_timeout_s) {
                    return Some((Phase::Align, Reason::LandTargetLost));
                }
                let diverged = above_commit && s.horizontal_error_m.is_some_and(|e| e > c.land_abort_factor * radius * radius_scale);
                dwell(&mut self.diverged_since_s, diverged, now, c.land_abort_dwell_s).then_some((Phase::Align, Reason::ErrorGrew))
            }
        }
    }

    /// Exit of the old phase and entry of the new one: the timers of the rules restart.
    fn enter(&mut self, to: Phase, reason: Reason, now_s: f64) -> Transition {
        let t = Transition { time_s: now_s, from: self.phase, to, reason };
        // The search clock runs from the start, or from leaving Land, until Land.
        match to {
            Phase::Explore | Phase::Align if !matches!(self.phase, Phase::Explore | Phase::Align) => self.searching_since_s = Some(now_s),
            Phase::Explore | Phase::Align => {}
            _ => self.searching_since_s = None,
        }
        self.phase = to;
        self.entered_s = now_s;
        self.aligned_since_s = None;
        self.diverged_since_s = None;
        self.still_since_s = None;
        self.committed = false;
        self.low_since_height_m = None;
        self.last = Some(t);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sit(now: f64) -> Situation {
        Situation { now_s: now, target_age_s: Some(0.05), horizontal_error_m: Some(1.0), height_m: Some(3.0), ..Default::default() }
    }

    fn started(phase: Phase, at: f64) -> Mission {
        let mut m = Mission::new(MissionConfig::default());
        let reason = Reason::StartCommand;
        m.enter(phase, reason, at);
        m
    }

    #[test]
    fn start_goes_to_explore_or_align() {
        let mut m = Mission::new(MissionConfig::default());
        assert_eq!(m.step(&Situation { command: None, ..sit(0.0) }), None);
        let t = m.step(&Situation { command: Some(MissionCommand::Start), target_age_s: None, ..sit(1.0) }).unwrap();
        assert_eq!((t.from, t.to, t.reason, t.time_s), (Phase::Idle, Phase::Explore, Reason::StartCommand, 1.0));
        let mut m = Mission::new(MissionConfig::default());
        let t = m.step(&Situation { command: Some(MissionCommand::Start), ..sit(1.0) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Align, Reason::StartTargetInView));
        // Start while flying is ignored; Abort from anywhere.
        assert_eq!(m.step(&Situation { command: Some(MissionCommand::Start), horizontal_error_m: Some(5.0), ..sit(1.1) }), None);
        let t = m.step(&Situation { command: Some(MissionCommand::Abort), ..sit(1.2) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Abort, Reason::AbortCommand));
        assert_eq!(m.step(&Situation { command: Some(MissionCommand::Abort), ..sit(1.3) }), None);
        assert_eq!(m.step(&sit(100.0)), None);
        let t = m.step(&Situation { command: Some(MissionCommand::Start), target_age_s: None, ..sit(101.0) }).unwrap();
        assert_eq!((t.from, t.to), (Phase::Abort, Phase::Explore));
    }

    #[test]
    fn explore_finds_target_at_lost_timeout_edge() {
        let mut m = started(Phase::Explore, 10.0);
        assert_eq!(m.step(&Situation { target_age_s: Some(0.5), ..sit(11.0) }), None);
        let t = m.step(&Situation { target_age_s: Some(0.499_999), ..sit(11.05) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Align, Reason::TargetFound));
    }

    #[test]
    fn explore_timeout() {
        let mut m = started(Phase::Explore, 10.0);
        assert_eq!(m.step(&Situation { target_age_s: None, ..sit(69.999_999) }), None);
        let t = m.step(&Situation { target_age_s: None, ..sit(70.0) }).unwrap();
        assert_eq!((t.from, t.to, t.reason), (Phase::Explore, Phase::Abort, Reason::ExploreTimeout));
    }

    #[test]
    fn explore_and_align_together_are_bounded_by_the_search_timeout() {
        // Align and Explore alternate (each brief Align restarts Explore's own clock): the search
        // clock, started at 10 s, aborts at 10 + 120 s, not before.
        let mut m = started(Phase::Explore, 10.0);
        let mut t = 10.0;
        let mut found = true;
        while t + 5.0 <= 125.0 {
            t += 5.0;
            let age = if found { Some(0.05) } else { None };
            assert!(m.step(&Situation { target_age_s: age, horizontal_error_m: Some(5.0), ..sit(t) }).is_some(), "{t}");
            found = !found;
        }
        if m.phase() == Phase::Align {
            m.step(&Situation { target_age_s: None, ..sit(127.0) });
        }
        assert_eq!(m.phase(), Phase::Explore);
        assert_eq!(m.step(&Situation { target_age_s: None, ..sit(130.0 - 1e-6) }), None);
        let tr = m.step(&Situation { target_age_s: None, ..sit(130.0) }).unwrap();
        assert_eq!((tr.from, tr.to, tr.reason), (Phase::Explore, Phase::Abort, Reason::SearchTimeout));
        // Reaching Land restarts it: leaving Land at 200 s, the search may last until 320 s.
        let mut m = started(Phase::Land, 190.0);
        m.enter(Phase::Align, Reason::ErrorGrew, 200.0);
        m.aligned_since_s = None;
        assert_eq!(m.step(&Situation { horizontal_error_m: Some(5.0), ..sit(319.9) }), None);
        let tr = m.step(&Situation { horizontal_error_m: Some(5.0), ..sit(320.0) }).unwrap();
        assert_eq!(tr.reason, Reason::SearchTimeout);
    }

    #[test]
    fn align_lost_timeout() {
        let mut m = started(Phase::Align, 10.0);
        assert_eq!(m.step(&Situation { target_age_s: Some(0.499_999), ..sit(10.5) }), None);
        let t = m.step(&Situation { target_age_s: Some(0.5), ..sit(10.55) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Explore, Reason::TargetLost));
        let mut m = started(Phase::Align, 10.0);
        let t = m.step(&Situation { target_age_s: None, ..sit(10.05) }).unwrap();
        assert_eq!(t.reason, Reason::TargetLost);
    }

    #[test]
    fn align_dwell_and_radius() {
        // h = 3 m: radius = max(0.08, 0.15) = 0.15 m.
        let mut m = started(Phase::Align, 10.0);
        let inside = |t: f64| Situation { horizontal_error_m: Some(0.149_999), ..sit(t) };
        assert_eq!(m.step(&inside(11.0)), None);
        assert_eq!(m.step(&inside(11.25)), None);
        assert_eq!(m.step(&inside(11.499_999)), None);
        let t = m.step(&inside(11.5)).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Land, Reason::Aligned));
        // Exactly at the radius is not inside; leaving it restarts the dwell.
        let mut m = started(Phase::Align, 10.0);
        assert_eq!(m.step(&inside(11.0)), None);
        let radius = MissionConfig::default().align_radius_m(Some(3.0));
        assert_eq!(m.step(&Situation { horizontal_error_m: Some(radius), ..sit(11.2) }), None);
        assert_eq!(m.step(&inside(11.3)), None);
        assert_eq!(m.step(&inside(11.6)), None);
        assert!(m.step(&inside(11.85)).is_some());
        // Low down the radius is the 8 cm minimum; without a height there is no landing.
        let mut m = started(Phase::Align, 10.0);
        let low = |t: f64, e: f64| Situation { horizontal_error_m: Some(e), height_m: Some(1.0), ..sit(t) };
        assert_eq!(m.step(&low(11.0, 0.081)), None);
        assert_eq!(m.step(&low(12.0, 0.081)), None);
        assert_eq!(m.step(&Situation { height_m: None, ..low(12.1, 0.01) }), None);
        assert_eq!(m.step(&Situation { height_m: None, ..low(13.0, 0.01) }), None);
        assert_eq!(m.step(&low(13.5, 0.079)), None);
        assert!(m.step(&low(14.0, 0.079)).is_some());
    }

    #[test]
    fn land_error_grew_dwell() {
        // h = 3: abort radius 3 x 0.15 = 0.45 m, for 0.3 s.
        let mut m = started(Phase::Land, 10.0);
        let far = |t: f64| Situation { horizontal_error_m: Some(0.450_001), ..sit(t) };
        let at_edge = 3.0 * MissionConfig::default().align_radius_m(Some(3.0));
        assert_eq!(m.step(&Situation { horizontal_error_m: Some(at_edge), ..sit(10.0) }), None);
        assert_eq!(m.step(&far(10.5)), None);
        assert_eq!(m.step(&far(10.799_999)), None);
        let t = m.step(&far(10.8)).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Align, Reason::ErrorGrew));
    }

    #[test]
    fn a_slow_link_widens_the_radii() {
        // 300 ms each way: gains × 0.42, radii × 2.4 (abort: 0.45 m → 1.08 m at 3 m).
        let scale = 1.0 / crate::core::delay_gain_factor(0.28);
        let mut m = started(Phase::Land, 10.0);
        let at = |t: f64, e: f64, k: f64| Situation { horizontal_error_m: Some(e), radius_scale: k, ..sit(t) };
        let edge = 0.45 * scale;
        assert_eq!(m.step(&at(10.5, edge, scale)), None);
        assert_eq!(m.step(&at(11.0, edge, scale)), None);
        assert_eq!(m.step(&at(11.1, edge + 1e-6, scale)), None);
        assert!(m.step(&at(11.4, edge + 1e-6, scale)).is_some());
        // Aligned inside the widened radius (0.15 m → 0.36 m at 3 m) for the dwell.
        let mut m = started(Phase::Align, 10.0);
        assert_eq!(m.step(&at(10.5, 0.15 * scale - 1e-6, scale)), None);
        let t = m.step(&at(11.0, 0.15 * scale - 1e-6, scale)).unwrap();
        assert_eq!(t.reason, Reason::Aligned);
        // Below 1 or broken: the plain radii.
        for k in [0.5, f64::NAN, 0.0] {
            let mut m = started(Phase::Land, 10.0);
            assert_eq!(m.step(&at(10.5, 0.450_001, k)), None);
            assert!(m.step(&at(10.8, 0.450_001, k)).is_some(), "{k}");
            let mut m = started(Phase::Align, 10.0);
            assert_eq!(m.step(&at(10.5, 0.151, k)), None);
            assert_eq!(m.step(&at(11.5, 0.151, k)), None);
        }
    }

    #[test]
    fn land_lost_and_commit_height() {
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&Situation { target_age_s: Some(0.399_999), ..sit(10.4) }), None);
        let t = m.step(&Situation { target_age_s: Some(0.4), ..sit(10.45) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Align, Reason::LandTargetLost));
        // At the commit height (0.3 m) no abort any more, lost or far.
        let mut m = started(Phase::Land, 10.0);
        let committed = |t: f64| Situation { target_age_s: Some(2.0), horizontal_error_m: Some(5.0), height_m: Some(0.3), ..sit(t) };
        assert_eq!(m.step(&committed(10.5)), None);
        assert_eq!(m.step(&committed(11.5)), None);
        let t = m.step(&Situation { height_m: Some(0.300_001), ..committed(11.6) }).unwrap();
        assert_eq!(t.reason, Reason::LandTargetLost);
        // Unknown height counts as above the commit height...
        let mut m = started(Phase::Land, 10.0);
        assert!(m.step(&Situation { height_m: None, ..committed(10.5) }).is_some());
        // ... unless Land has been at or below it: the range lost at the deck keeps it committed.
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&committed(10.5)), None);
        assert_eq!(m.step(&Situation { height_m: None, ..committed(10.6) }), None);
        assert_eq!(m.step(&Situation { height_m: None, ..committed(12.0) }), None);
        // A known height above it again un-commits (a bounce, a wave).
        assert!(m.step(&Situation { height_m: Some(0.6), ..committed(12.1) }).is_some());
        // Re-entering Land starts uncommitted.
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&committed(10.5)), None);
        m.enter(Phase::Land, Reason::Aligned, 11.0);
        assert!(m.step(&Situation { height_m: None, ..committed(11.1) }).is_some());
    }

    #[test]
    fn touchdown_rules() {
        let mut m = started(Phase::Land, 10.0);
        let t = m.step(&Situation { landed: Some(true), ..sit(11.0) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Touchdown, Reason::AutopilotLanded));
        let mut m = started(Phase::Land, 10.0);
        let low = |t: f64, h: f64, v: f64| Situation { height_m: Some(h), vertical_speed_mps: Some(v), landed: Some(false), ..sit(t) };
        assert_eq!(m.step(&low(11.0, 0.049, 0.19)), None);
        assert_eq!(m.step(&low(11.299_999, 0.049, -0.19)), None);
        let t = m.step(&low(11.3, 0.049, 0.0)).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Touchdown, Reason::TouchdownDetected));
        // At the thresholds themselves it is not touchdown.
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&low(11.0, 0.05, 0.0)), None);
        assert_eq!(m.step(&low(12.0, 0.05, 0.0)), None);
        // Still sinking, 2.1 cm every 0.1 s at the speed limit: never steady, never slow.
        for k in 0..3 {
            assert_eq!(m.step(&low(12.1 + 0.1 * k as f64, 0.045 - 0.021 * k as f64, 0.2)), None, "tick {k}");
        }
        // A biased v_z (0.25 m/s "down" on the deck), but the measured height is steady: touchdown
        // after the dwell from the first low tick.
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&low(11.0, 0.01, 0.25)), None);
        assert_eq!(m.step(&low(11.25, 0.0, 0.25)), None);
        let t = m.step(&low(11.3, 0.02, 0.25)).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Touchdown, Reason::TouchdownDetected));
        // PX4 SIH under the bridge: sank 3.7 cm onto the deck (the reference moves with it),
        // then sat at 0 with its EKF reading 0.35 m/s of climb: touchdown 0.3 s after it stopped.
        let mut m = started(Phase::Land, 10.0);
        assert_eq!(m.step(&low(11.0, 0.037, 0.08)), None);
        assert_eq!(m.step(&low(11.05, 0.018, 0.11)), None);
        assert_eq!(m.step(&low(11.1, 0.0, -0.38)), None);
        assert_eq!(m.step(&low(11.35, 0.0, -0.35)), None);
        let t = m.step(&low(11.4, 0.0, -0.35)).unwrap();
        assert_eq!((t.to, t.reason, t.time_s), (Phase::Touchdown, Reason::TouchdownDetected, 11.4));
        // Touchdown stays until Start.
        let mut m = started(Phase::Touchdown, 10.0);
        assert_eq!(m.step(&low(20.0, 3.0, 1.0)), None);
        assert_eq!(m.phase(), Phase::Touchdown);
    }

    #[test]
    fn time_backwards_restarts_explore() {
        let mut m = started(Phase::Land, 10.0);
        let t = m.step(&Situation { time_went_backwards: true, ..sit(5.0) }).unwrap();
        assert_eq!((t.to, t.reason), (Phase::Explore, Reason::TimeWentBackwards));
        assert_eq!(m.time_in_phase_s(5.0), 0.0);
        let mut m = Mission::new(MissionConfig::default());
        assert_eq!(m.step(&Situation { time_went_backwards: true, ..sit(5.0) }), None);
    }
}
