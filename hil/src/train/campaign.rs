//! The training campaign (the paper's section III.B): PSO over simulated episodes, twice, then
//! the neural network over the results.
//!
//! 1. **Descent** (paper: Kp, Ki, Kd, alpha "over a static deck"): a particle is
//!    (Kp, Ki, Kd, alpha); an episode is a whole landing from a hover 5 m above a static deck
//!    (within 0.3 m of the target, seeded); its cost is the paper's eq. 3 with our weights
//!    ([`weighted_landing_cost`], [`CostWeights::landing`]; `--paper-cost` for the unweighted one).
//! 2. **Horizontal tracking** at each cell of the 5 x 5 grid (heights 1.3..5 m above the deck,
//!    boat speeds 0..2.9 m/s): a particle is (Kp, Ki, Kd, beta). A tracking episode holds the
//!    height and tracks the boat for a fixed window (see [`TRACKING_WINDOW_S`]) and is costed on
//!    its record ([`tracking_cost`]).
//! 3. The network (height, speed) → (Kp, Ki, Kd, beta) fitted to the 25 results
//!    ([`super::nn_fit`]); the gains file holds it, the descent's alpha, and the provenance.
//!
//! **Robustness:** each particle's cost is the mean over K seeded episodes (gusts, waves, sensor
//! noise, start offset). The K seeds of a cell are the same for every particle and iteration
//! (common random numbers): particles are compared on the same conditions, so a pbest is better
//! because of its gains, not because it drew calm air. The evaluation suites fly other seeds.
//!
//! **Determinism:** every random number derives from the campaign seed (PSO streams per cell,
//! episode seeds through [`run_seed`] from the cell's name); cells, particles and episodes run in
//! parallel (rayon) and their results are collected in a fixed order, so the same seed gives
//! bit-identical weights whatever the thread count.

use std::sync::atomic::{AtomicU64, Ordering};

use boatland::config::ControllerConfig;
use boatland::control::schedule::{ConstantSchedule, Gains};
use boatland::control::NnSchedule;
use boatland::gains::{DescentGains, GainsFile, GridCell, Provenance, FORMAT};
use boatland::mission::Phase;
use rayon::prelude::*;
use serde::Serialize;

use super::cost::{weighted_landing_cost, CostWeights, FAILURE_COST};
use super::nn_fit::{fit, FitConfig, Sample};
use super::pso::{minimise, PsoConfig, PsoResult};
use crate::episode::{run_episode, run_seed, EpisodeResult, TickRecord, START_DELAY_S};
use crate::scenario::{Marker, Pilot, Scenario};
use crate::world::config::BoatMotion;
use crate::world::WorldConfig;

/// How long a tracking episode tracks, from the mission start, s. 10 s covers the approach from
/// up to h/4 away, the ramp (beta up to 4 s), and the last [`TRACKING_TAIL_S`] of steady
/// tracking that the error is taken on (with 6 s, the error of the second half still held the
/// approach at high boat speeds: stiff gains scored no better than soft ones, see README). The
/// mission's `align_dwell_s` is raised to its 10 s maximum: the drone starts up to h/4 away,
/// outside the alignment radius, so Align cannot hold it for 10 s within the window and never
/// hands over to Land: the height is held.
pub const TRACKING_WINDOW_S: f64 = 10.0;

/// The tracking error d is the mean over the window's last this many seconds.
pub const TRACKING_TAIL_S: f64 = 3.0;

/// Height of the descent training's hover above the deck, m (the `descent` suite's).
pub const DESCENT_HEIGHT_M: f64 = 5.0;

/// The search space's hard bounds (PSO's absorbing walls) and the network's output ranges:
/// Kp, Ki, Kd, beta. Wider than the paper's initial ranges (which PSO starts from): the
/// simulated PX4-like drone needs stiffer gains than the paper's Gazebo drone (see
/// `Gains::tuned_px4`, kp 2.0 ki 1.0).
pub const TRACKING_BOUNDS: [(f64, f64); 4] = [(0.0, 8.0), (0.0, 6.0), (0.0, 2.0), (0.0, 4.0)];
/// The descent particle's bounds: Kp, Ki, Kd, alpha (1/m; the config's floor 0.01 applies).
pub const DESCENT_BOUNDS: [(f64, f64); 4] = [(0.0, 8.0), (0.0, 6.0), (0.0, 2.0), (0.0, 6.0)];
/// The paper's initial ranges: [0,2) Kp, [0,1) Ki, [0,1) Kd, [0,3) alpha and beta.
pub const PAPER_INIT: [(f64, f64); 4] = [(0.0, 2.0), (0.0, 1.0), (0.0, 1.0), (0.0, 3.0)];

/// The campaign's settings.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignConfig {
    pub seed: u64,
    /// Grid heights above the deck, m.
    pub heights_m: Vec<f64>,
    /// Grid boat speeds, m/s.
    pub speeds_mps: Vec<f64>,
    /// K: episodes averaged per cost evaluation of a tracking cell.
    pub episodes_per_cost: u32,
    /// K of the descent's PSO (a single run beside 25 cells, so it can afford more: its
    /// landing error varies more from seed to seed than a cell's mean tracking error).
    pub descent_episodes_per_cost: u32,
    /// PSO particles (paper 5) and iterations (paper 100).
    pub particles: usize,
    pub iterations: usize,
    /// PSO weights (defaults: [`PsoConfig::paper`]'s constriction values).
    pub w: f64,
    pub c1: f64,
    pub c2: f64,
    /// Adam steps of the network fit.
    pub fit_steps: usize,
    /// Weights on the descent's eq. 3 (default [`CostWeights::landing`]; [`CostWeights::paper`]
    /// is the paper's unweighted eq. 3).
    pub cost: CostWeights,
    /// Weights on the tracking cost's terms (default [`CostWeights::tracking`]).
    pub tracking_cost: CostWeights,
    /// A tracking episode's duration from the mission start, s (default [`TRACKING_WINDOW_S`]).
    pub tracking_window_s: f64,
    /// The tracking error d is the mean over the window's last `tracking_tail_s` seconds
    /// (default [`TRACKING_TAIL_S`]).
    pub tracking_tail_s: f64,
    /// PSO's hard bounds for tracking and descent (defaults [`TRACKING_BOUNDS`], [`DESCENT_BOUNDS`]).
    pub tracking_bounds: [(f64, f64); 4],
    pub descent_bounds: [(f64, f64); 4],
}

/// `n` evenly spaced values from `lo` to `hi`, rounded to the millimetre (so that the gains
/// file says 3.15, not 3.1500000000000004).
fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|i| if n == 1 { lo } else { lo + (hi - lo) * i as f64 / (n - 1) as f64 }).map(|x| (x * 1000.0).round() / 1000.0).collect()
}

impl CampaignConfig {
    /// The paper's campaign: 5 x 5 grid, 5 particles, 100 iterations; K = 2 episodes per
    /// tracking cost, 8 per descent cost (more did not land closer and does not fit in a minute
    /// on two cores, see README).
    pub fn full(seed: u64) -> Self {
        let p = PsoConfig::paper(vec![(0.0, 1.0)], seed);
        Self {
            seed,
            heights_m: linspace(1.3, 5.0, 5),
            speeds_mps: linspace(0.0, 2.9, 5),
            episodes_per_cost: 2,
            descent_episodes_per_cost: 8,
            particles: p.particles,
            iterations: p.iterations,
            w: p.w,
            c1: p.c1,
            c2: p.c2,
            fit_steps: FitConfig::default().steps,
            cost: CostWeights::landing(),
            tracking_cost: CostWeights::tracking(),
            tracking_window_s: TRACKING_WINDOW_S,
            tracking_tail_s: TRACKING_TAIL_S,
            tracking_bounds: TRACKING_BOUNDS,
            descent_bounds: DESCENT_BOUNDS,
        }
    }

    /// A smoke-test campaign (a second or so): 2 x 2 grid, 4 iterations, K = 1.
    pub fn quick(seed: u64) -> Self {
        Self {
            heights_m: vec![1.3, 5.0],
            speeds_mps: vec![0.0, 2.9],
            episodes_per_cost: 1,
            descent_episodes_per_cost: 1,
            iterations: 4,
            fit_steps: 1500,
            ..Self::full(seed)
        }
    }

    /// Episodes the campaign flies (for a progress bar).
    pub fn total_episodes(&self) -> u64 {
        let per_pso = (self.particles * (self.iterations + 1)) as u64;
        per_pso * (self.descent_episodes_per_cost as u64 + (self.heights_m.len() * self.speeds_mps.len()) as u64 * self.episodes_per_cost as u64)
    }

    /// How tracking episodes are flown and costed.
    pub fn tracking_design(&self) -> TrackingDesign {
        TrackingDesign { window_s: self.tracking_window_s, tail_s: self.tracking_tail_s, weights: self.tracking_cost }
    }

    fn pso(&self, init: &[(f64, f64)], bounds: &[(f64, f64)], seed: u64) -> PsoConfig {
        PsoConfig {
            particles: self.particles,
            iterations: self.iterations,
            w: self.w,
            c1: self.c1,
            c2: self.c2,
            init: init.to_vec(),
            bounds: bounds.to_vec(),
            seed,
        }
    }
}

/// How a tracking episode is flown and costed: its window, the costed tail, the weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackingDesign {
    pub window_s: f64,
    pub tail_s: f64,
    pub weights: CostWeights,
}

/// One grid cell's PSO.
#[derive(Debug, Clone, Serialize)]
pub struct CellResult {
    pub height_m: f64,
    pub boat_speed_mps: f64,
    pub pso: PsoResult,
}

/// Everything the campaign produced.
#[derive(Debug, Clone)]
pub struct CampaignResult {
    pub config: CampaignConfig,
    pub descent: PsoResult,
    pub cells: Vec<CellResult>,
    pub network: NnSchedule,
    /// RMS of the network at the grid points, per output (Kp, Ki, Kd, beta).
    pub fit_rms: [f64; 4],
    pub episodes: u64,
}

/// A tracking cell's scenario: the default world (the realism floor), the drone flying along
/// with the boat (`match_boat_velocity`) at `height_m` above the deck, displaced from the board
/// by up to a quarter of the height (seeded per episode), the boat going north at `speed_mps`.
/// The mission starts with the board in view, so it goes straight to Align, which holds the
/// height; `align_dwell_s = 10` keeps it there for the whole window (`window_s`).
pub fn tracking_scenario(height_m: f64, speed_mps: f64, window_s: f64) -> Scenario {
    let mut world = WorldConfig::default();
    world.start.height_above_deck_m = height_m;
    world.start.match_boat_velocity = true;
    world.boat.motion = if speed_mps > 0.0 {
        BoatMotion::Linear { speed_mps, heading_deg: 0.0 }
    } else {
        BoatMotion::Static { heading_deg: 0.0 }
    };
    let mut controller = ControllerConfig::default();
    controller.mission.align_dwell_s = 10.0;
    let base_name = format!("train/track/h{height_m:.3}/v{speed_mps:.3}");
    Scenario {
        name: base_name.clone(),
        base_name,
        marker: Marker::Dual,
        pilot: Pilot::Controller,
        runs: 1,
        time_limit_s: window_s,
        start_jitter_m: 0.25 * height_m,
        world,
        controller,
        gains: None,
        paper_error_m: None,
    }
}

/// The descent training's scenario: hover [`DESCENT_HEIGHT_M`] over a static deck, within
/// 0.3 m of the target, default world; land.
pub fn descent_scenario() -> Scenario {
    let mut world = WorldConfig::default();
    world.start.height_above_deck_m = DESCENT_HEIGHT_M;
    let base_name = "train/descent".to_string();
    Scenario {
        name: base_name.clone(),
        base_name,
        marker: Marker::Dual,
        pilot: Pilot::Controller,
        runs: 1,
        time_limit_s: 30.0,
        start_jitter_m: 0.3,
        world,
        controller: ControllerConfig::default(),
        gains: None,
        paper_error_m: None,
    }
}

/// The cost of one tracking episode from its record (our analogue of eq. 3 for a flight that
/// does not land): `F = w_d d + w_T T + w_r (sum|roll rate| + sum|pitch rate|)` with the
/// weights of `design.weights` ([`CostWeights::tracking`] by default: d in mm, the rate sums
/// per second of the window; [`CostWeights::paper`]: all 1) and
/// - d: the mean horizontal distance between the drone and the board over the window's last
///   `design.tail_s` seconds, m (where it would land if it descended then),
/// - T: the time spent outside the alignment radius r = `max(0.08, 0.05 h)`, softened: each
///   tick's interval counts `min(1, e / r)` of itself, s (a hard threshold makes the cost jump
///   with one noisy sample; this is continuous in the trajectory and still equals the settling
///   time of a drone that flies straight in and then sits on the target),
/// - the rate integrals as in eq. 3 (rad, from the mission start).
///
/// `|nu|` and `|a_z|` have no meaning without a touchdown. A touchdown or an aborted mission
/// costs [`FAILURE_COST`] plus d (capped at 10 m).
pub fn tracking_cost(e: &EpisodeResult, records: &[(f64, f64)], height_m: f64, design: &TrackingDesign) -> f64 {
    let start = START_DELAY_S;
    let end = start + design.window_s;
    let half = end - design.tail_s.min(design.window_s);
    let late: Vec<f64> = records.iter().filter(|(t, _)| *t >= half).map(|(_, d)| *d).collect();
    let d = if late.is_empty() { 10.0 } else { late.iter().sum::<f64>() / late.len() as f64 };
    let aborted = e.phases.iter().any(|(p, _)| *p == Phase::Abort);
    if e.touchdown.is_some() || aborted || !d.is_finite() {
        return FAILURE_COST + d.min(10.0);
    }
    let radius = (0.05 * height_m).max(0.08);
    let settle: f64 = records
        .windows(2)
        .filter(|w| w[0].0 >= start && w[0].0 < end)
        .map(|w| (w[1].0 - w[0].0) * (w[0].1 / radius).min(1.0))
        .sum();
    let w = &design.weights;
    let f = w.distance * d + w.time * settle + w.rate_term(e.roll_rate_integral_rad, e.pitch_rate_integral_rad, design.window_s);
    if f.is_finite() {
        f
    } else {
        FAILURE_COST
    }
}

/// Flies one tracking episode with these gains; returns its cost.
///
/// # Errors
/// The scenario's world cannot be built.
pub fn tracking_episode(scenario: &Scenario, gains: Gains, seed: u64, height_m: f64, design: &TrackingDesign) -> Result<f64, String> {
    let mut records: Vec<(f64, f64)> = Vec::with_capacity(160);
    let mut sink = |r: &TickRecord| {
        if r.time_s >= START_DELAY_S {
            let dx = r.drone_ned_m[0] - r.board_ned_m[0];
            let dy = r.drone_ned_m[1] - r.board_ned_m[1];
            records.push((r.time_s, dx.hypot(dy)));
        }
    };
    let e = run_episode(scenario, Box::new(ConstantSchedule::new(gains)), seed, Some(&mut sink))?;
    Ok(tracking_cost(&e, &records, height_m, design))
}

/// Flies one descent episode with (Kp, Ki, Kd, alpha); returns its eq. 3 cost.
///
/// # Errors
/// The scenario's world cannot be built.
pub fn descent_episode(scenario: &Scenario, x: &[f64], seed: u64, weights: &CostWeights) -> Result<f64, String> {
    let mut s = scenario.clone();
    s.controller.descent.alpha = x[3].max(0.01);
    let gains = Gains { kp: x[0], ki: x[1], kd: x[2], beta_s: s.controller.gains.beta_s };
    let e = run_episode(&s, Box::new(ConstantSchedule::new(gains)), seed, None)?;
    Ok(weighted_landing_cost(&e, weights))
}

/// The mean of `f` over the K seeds of `base_name` (in parallel, summed in order). An episode
/// that cannot be built costs [`FAILURE_COST`] (it cannot happen for the campaign's scenarios,
/// which a test builds).
fn mean_over_seeds(cfg: &CampaignConfig, k: u32, base_name: &str, progress: &(dyn Fn(u64) + Sync), f: impl Fn(u64) -> Result<f64, String> + Sync) -> f64 {
    let costs: Vec<f64> = (0..k)
        .into_par_iter()
        .map(|k| {
            let c = f(run_seed(cfg.seed, base_name, k)).unwrap_or(FAILURE_COST);
            progress(1);
            c
        })
        .collect();
    costs.iter().sum::<f64>() / costs.len().max(1) as f64
}

/// Runs the campaign. `progress` is called with the number of episodes just flown (from any
/// thread).
///
/// # Errors
/// A bad configuration (PSO ranges, an empty grid) or a network fit that fails.
pub fn run(cfg: &CampaignConfig, progress: &(dyn Fn(u64) + Sync)) -> Result<CampaignResult, String> {
    if cfg.heights_m.is_empty() || cfg.speeds_mps.is_empty() || cfg.episodes_per_cost == 0 || cfg.descent_episodes_per_cost == 0 {
        return Err("the campaign needs at least one height, one speed and one episode per cost".into());
    }
    let flown = AtomicU64::new(0);
    let count = |n: u64| {
        flown.fetch_add(n, Ordering::Relaxed);
        progress(n);
    };
    let cells: Vec<(usize, f64, f64)> = cfg
        .heights_m
        .iter()
        .flat_map(|&h| cfg.speeds_mps.iter().map(move |&v| (h, v)))
        .enumerate()
        .map(|(i, (h, v))| (i, h, v))
        .collect();
    // The descent and every cell are independent PSO runs: all in parallel.
    let descent_scn = descent_scenario();
    let (descent, cells) = rayon::join(
        || {
            let pso = cfg.pso(&PAPER_INIT, &cfg.descent_bounds, run_seed(cfg.seed, "train/pso/descent", 0));
            minimise(&pso, |x| mean_over_seeds(cfg, cfg.descent_episodes_per_cost, &descent_scn.base_name, &count, |s| descent_episode(&descent_scn, x, s, &cfg.cost)))
        },
        || {
            cells
                .par_iter()
                .map(|&(i, h, v)| {
                    let scn = tracking_scenario(h, v, cfg.tracking_window_s);
                    let design = cfg.tracking_design();
                    let pso = cfg.pso(&PAPER_INIT, &cfg.tracking_bounds, run_seed(cfg.seed, "train/pso/track", i as u32));
                    let r = minimise(&pso, |x| {
                        let g = Gains { kp: x[0], ki: x[1], kd: x[2], beta_s: x[3] };
                        mean_over_seeds(cfg, cfg.episodes_per_cost, &scn.base_name, &count, |s| tracking_episode(&scn, g, s, h, &design))
                    })?;
                    Ok(CellResult { height_m: h, boat_speed_mps: v, pso: r })
                })
                .collect::<Result<Vec<_>, String>>()
        },
    );
    let descent = descent?;
    let cells = cells?;
    let samples: Vec<Sample> = cells
        .iter()
        .map(|c| Sample { input: [c.height_m, c.boat_speed_mps], output: [c.pso.best[0], c.pso.best[1], c.pso.best[2], c.pso.best[3]] })
        .collect();
    let input_range = [
        [cfg.heights_m.iter().copied().fold(f64::INFINITY, f64::min), cfg.heights_m.iter().copied().fold(f64::NEG_INFINITY, f64::max)],
        [cfg.speeds_mps.iter().copied().fold(f64::INFINITY, f64::min), cfg.speeds_mps.iter().copied().fold(f64::NEG_INFINITY, f64::max)],
    ];
    let input_range = input_range.map(|[lo, hi]| if hi > lo { [lo, hi] } else { [lo, lo + 1.0] });
    let output_range = [cfg.tracking_bounds.map(|b| b.0), cfg.tracking_bounds.map(|b| b.1)];
    let fit_cfg = FitConfig { steps: cfg.fit_steps, seed: cfg.seed, ..FitConfig::default() };
    let (network, fit_rms) = fit(&samples, input_range, output_range, &fit_cfg)?;
    Ok(CampaignResult { config: cfg.clone(), descent, cells, network, fit_rms, episodes: flown.load(Ordering::Relaxed) })
}

impl CampaignResult {
    /// The gains file of this campaign. `created`, `code_revision` and `command` are the
    /// caller's (they are the only fields that differ between two runs of one seed).
    pub fn gains_file(&self, created: String, code_revision: String, command: String) -> GainsFile {
        let c = &self.config;
        let d = &self.descent;
        let simulator = format!(
            "boatland-hil default world (the SPEC's realism floor: waves, gusts, sensor noise and latency, frame drops), \
             dual marker, physics {} Hz, controller {} Hz. Descent: hover {DESCENT_HEIGHT_M} m over a static deck \
             (start within 0.3 m), cost eq. 3 with weights {:?}; descent PID Kp {:.4} Ki {:.4} Kd {:.4} alpha {:.4}, cost {:.4}. \
             Tracking: the drone flies along at the cell's height, start within h/4 of the board, Align holds the height \
             for {} s; cost = w_d * mean error over the last {} s + w_T * soft time outside the alignment radius + w_r * roll/pitch rate integrals, weights {:?}. \
             K = {} episodes per cost (descent {}), seeds run_seed(seed, scenario name, k) for k < K (the same for every particle). \
             PSO: {} particles, {} iterations, w {}, c1 {}, c2 {}, init {:?}, bounds tracking {:?} descent {:?}. \
             Fit: RMS at the grid Kp {:.4} Ki {:.4} Kd {:.4} beta {:.4}. {} episodes.",
            crate::episode::PHYSICS_RATE_HZ,
            ControllerConfig::default().control.rate_hz,
            c.cost,
            d.best[0],
            d.best[1],
            d.best[2],
            d.best[3],
            d.best_cost,
            c.tracking_window_s,
            c.tracking_tail_s,
            c.tracking_cost,
            c.episodes_per_cost,
            c.descent_episodes_per_cost,
            c.particles,
            c.iterations,
            c.w,
            c.c1,
            c.c2,
            PAPER_INIT,
            c.tracking_bounds,
            c.descent_bounds,
            self.fit_rms[0],
            self.fit_rms[1],
            self.fit_rms[2],
            self.fit_rms[3],
            self.episodes,
        );
        GainsFile {
            format: FORMAT.into(),
            descent: DescentGains { alpha: d.best[3].max(0.01) },
            network: self.network.clone(),
            provenance: Provenance {
                created,
                code_revision,
                seed: c.seed,
                command,
                simulator,
                grid: self
                    .cells
                    .iter()
                    .map(|cell| GridCell {
                        height_m: cell.height_m,
                        boat_speed_mps: cell.boat_speed_mps,
                        kp: cell.pso.best[0],
                        ki: cell.pso.best[1],
                        kd: cell.pso.best[2],
                        beta_s: cell.pso.best[3],
                        cost: cell.pso.best_cost,
                    })
                    .collect(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_the_papers() {
        let c = CampaignConfig::full(1);
        let close = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(&c.heights_m, &[1.3, 2.225, 3.15, 4.075, 5.0]), "{:?}", c.heights_m);
        assert!(close(&c.speeds_mps, &[0.0, 0.725, 1.45, 2.175, 2.9]), "{:?}", c.speeds_mps);
        assert_eq!((c.particles, c.iterations), (5, 100));
        assert_eq!(c.total_episodes(), 505 * (25 * 2 + 8));
        assert_eq!(c.heights_m[2].to_string(), "3.15");
        assert_eq!(c.heights_m[3].to_string(), "4.075");
    }

    #[test]
    fn tracking_cost_by_hand() {
        // A 6 s window (the records below), costed on its last 3 s.
        const WIN: f64 = 6.0;
        let e = EpisodeResult {
            seed: 1,
            success: false,
            failure: Some("no touchdown".into()),
            touchdown: None,
            landing_error_m: None,
            descent_time_s: None,
            touchdown_vz_mps: None,
            touchdown_az_mps2: None,
            flight_time_s: WIN,
            roll_rate_integral_rad: 0.2,
            pitch_rate_integral_rad: -0.3,
            boat_speed_mps: 1.0,
            phases: vec![(Phase::Align, 0.5)],
            frames: 0,
            frames_dropped: 0,
            poses_rejected: 0,
        };
        // Error 1 m until t = 2.5 s, then 0.04 m (half the 0.08 m radius at 1.3 m): T = 2 s
        // fully outside + 4 s at half weight = 4 s; d = 0.04.
        let rec: Vec<(f64, f64)> = (0..=120).map(|i| 0.5 + i as f64 * 0.05).map(|t| (t, if t < 2.5 - 1e-9 { 1.0 } else { 0.04 })).collect();
        let paper = TrackingDesign { window_s: WIN, tail_s: 3.0, weights: CostWeights::paper() };
        let c = tracking_cost(&e, &rec, 1.3, &paper);
        assert!((c - (0.04 + 4.0 + 0.2 + 0.3)).abs() < 1e-9, "{c}");
        // Never inside: T is the whole window, d the error.
        let rec2: Vec<(f64, f64)> = rec.iter().map(|&(t, _)| (t, 0.5)).collect();
        assert!((tracking_cost(&e, &rec2, 1.3, &paper) - (0.5 + WIN + 0.5)).abs() < 1e-9);
        // Weighted: 100 d, rates per second of the window.
        let w = TrackingDesign { weights: CostWeights::landing(), ..paper };
        assert!((tracking_cost(&e, &rec2, 1.3, &w) - (50.0 + WIN + 0.5 / WIN)).abs() < 1e-9);
        // A shorter costed tail: d over the last second only.
        let tail = TrackingDesign { tail_s: 1.0, ..paper };
        let rec3: Vec<(f64, f64)> = rec.iter().map(|&(t, d)| (t, if t >= 0.5 + WIN - 1.0 - 1e-9 { 0.02 } else { d })).collect();
        let c3 = tracking_cost(&e, &rec3, 1.3, &tail);
        assert!((c3 - 0.02 - (2.0 + 3.0 * 0.5 + 1.0 * 0.25) - 0.5).abs() < 1e-6, "{c3}");
        // An abort is a failure.
        let mut ab = e.clone();
        ab.phases.push((Phase::Abort, 3.0));
        assert!(tracking_cost(&ab, &rec, 1.3, &paper) >= FAILURE_COST);
    }

    #[test]
    fn the_scenarios_build_and_fly() {
        let cfg = CampaignConfig::full(1);
        // A middle cell of the grid (2.225 m, 1.45 m/s). The corner cell (1.3 m, 2.9 m/s) no longer
        // holds with the default gains on the world that follows PX4 SIH's slower step (the board
        // leaves the view: cost 110); it is PSO's to find gains for it.
        let s = tracking_scenario(2.225, 1.45, cfg.tracking_window_s);
        let c = tracking_episode(&s, Gains::tuned_px4(), 7, 2.225, &cfg.tracking_design()).unwrap();
        assert!(c.is_finite() && c < FAILURE_COST, "{c}");
        let g = Gains::tuned_px4();
        let d = descent_episode(&descent_scenario(), &[g.kp, g.ki, g.kd, 3.2], 7, &cfg.cost).unwrap();
        assert!(d < FAILURE_COST, "{d}");
    }
}
