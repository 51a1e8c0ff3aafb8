//! Runs a suite: every scenario's runs in parallel (rayon), results in a fixed order so that a
//! seed gives identical figures whatever the thread count.

use rayon::prelude::*;
use serde::Serialize;

use crate::episode::{run_episode_with, run_seed, EpisodeResult};
use crate::scenario::{Marker, Pilot, Scenario, Suite};
use boatland::control::schedule::{ConstantSchedule, GainSchedule};

/// Mean, 90th percentile and maximum of a figure over the runs that have it.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Stat {
    pub mean: f64,
    /// The nearest-rank 90th percentile (the value below which 90 % of the runs lie).
    pub p90: f64,
    pub max: f64,
}

impl Stat {
    fn of(values: impl Iterator<Item = f64>) -> Option<Stat> {
        let mut v: Vec<f64> = values.collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let rank = (0.9 * n as f64).ceil() as usize;
        Some(Stat { mean: v.iter().sum::<f64>() / n as f64, p90: v[rank.clamp(1, n) - 1], max: v[n - 1] })
    }
}

/// One row of the report: a scenario's figures over its runs.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioReport {
    pub scenario: String,
    pub marker: Marker,
    pub pilot: Pilot,
    pub runs: u32,
    pub successes: u32,
    pub success_rate: f64,
    /// Over the successful runs (a failed landing has no landing error worth averaging: the
    /// success rate beside it tells the rest).
    pub landing_error_m: Option<Stat>,
    /// Mean over the successful runs.
    pub descent_time_s: Option<f64>,
    /// Mean |vertical speed| relative to the deck at contact over the successful runs, m/s.
    pub touchdown_vz_mps: Option<f64>,
    pub touchdown_vz_max_mps: Option<f64>,
    /// Mean time from the mission start to touchdown over the successful runs, s.
    pub flight_time_s: Option<f64>,
    /// The boat's speed in this scenario, m/s.
    pub boat_speed_mps: f64,
    /// Suites with `report_max_speed` (fast-boat): the highest boat speed below the first speed at
    /// which a run failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_boat_speed_mps: Option<f64>,
    /// The paper's figure for this row, if it has one (`null` inside = the paper failed it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub paper_error_m: Option<Option<f64>>,
    /// Failure reasons with their counts.
    pub failures: Vec<(String, u32)>,
    /// Every run, for studies; not serialised in the summary.
    #[serde(skip)]
    pub episodes: Vec<EpisodeResult>,
}

/// Options of one evaluation.
#[derive(Debug, Clone, Default)]
pub struct EvalOptions {
    pub seed: u64,
    /// Overrides every scenario's run count.
    pub runs: Option<u32>,
    /// The episodes' camera (geometric by default; rendered frames + detection).
    pub camera: crate::episode::CameraMode,
}

/// Makes the gain schedule an episode flies; called once per episode, from any thread.
pub type ScheduleFactory<'a> = &'a (dyn Fn(&Scenario) -> Box<dyn GainSchedule> + Sync);

/// The schedule the scenario names: its gains file's network when it has one
/// (`controller.gains_file`), otherwise its controller config's constant gains.
pub fn schedule_of(s: &Scenario) -> Box<dyn GainSchedule> {
    match &s.gains {
        Some(g) => Box::new(g.network.clone()),
        None => Box::new(ConstantSchedule::new(s.controller.gains)),
    }
}

/// [`schedule_of`] (the old name).
pub fn constant_from_config(s: &Scenario) -> Box<dyn GainSchedule> {
    schedule_of(s)
}

/// Runs every scenario of `suite` and returns one report per scenario, in suite order.
///
/// # Errors
/// A scenario's world cannot be built.
pub fn evaluate(suite: &Suite, opts: EvalOptions, schedule: ScheduleFactory) -> Result<Vec<ScenarioReport>, String> {
    let jobs: Vec<(usize, u32)> = suite
        .scenarios
        .iter()
        .enumerate()
        .flat_map(|(i, s)| (0..opts.runs.unwrap_or(s.runs)).map(move |r| (i, r)))
        .collect();
    let results: Vec<Result<EpisodeResult, String>> = jobs
        .par_iter()
        .map(|&(i, r)| {
            let s = &suite.scenarios[i];
            run_episode_with(s, schedule(s), run_seed(opts.seed, &s.base_name, r), None, &opts.camera)
        })
        .collect();
    let mut per: Vec<Vec<EpisodeResult>> = vec![Vec::new(); suite.scenarios.len()];
    for ((i, _), res) in jobs.iter().zip(results) {
        per[*i].push(res?);
    }
    let mut reports: Vec<ScenarioReport> =
        suite.scenarios.iter().zip(per).map(|(s, eps)| summarize(s, eps)).collect();
    if suite.report_max_speed {
        // The highest speed below the first speed at which some run failed.
        let mut by_speed: Vec<&ScenarioReport> = reports.iter().collect();
        by_speed.sort_by(|a, b| a.boat_speed_mps.total_cmp(&b.boat_speed_mps));
        let best = by_speed.iter().take_while(|r| r.successes == r.runs).last().map_or(0.0, |r| r.boat_speed_mps);
        for r in &mut reports {
            r.max_boat_speed_mps = Some(best);
        }
    }
    Ok(reports)
}

fn summarize(s: &Scenario, episodes: Vec<EpisodeResult>) -> ScenarioReport {
    let runs = episodes.len() as u32;
    let successes = episodes.iter().filter(|e| e.success).count() as u32;
    let mut failures: Vec<(String, u32)> = Vec::new();
    for e in &episodes {
        if let Some(f) = &e.failure {
            // Group by the reason's text up to the first digit, so speeds do not split groups.
            let key = f.split(|c: char| c.is_ascii_digit()).next().unwrap_or(f).trim().to_string();
            match failures.iter_mut().find(|(k, _)| *k == key) {
                Some((_, n)) => *n += 1,
                None => failures.push((key, 1)),
            }
        }
    }
    let ok = || episodes.iter().filter(|e| e.success);
    ScenarioReport {
        scenario: s.name.clone(),
        marker: s.marker,
        pilot: s.pilot,
        runs,
        successes,
        success_rate: if runs > 0 { successes as f64 / runs as f64 } else { 0.0 },
        landing_error_m: Stat::of(ok().filter_map(|e| e.landing_error_m)),
        descent_time_s: Stat::of(ok().filter_map(|e| e.descent_time_s)).map(|s| s.mean),
        touchdown_vz_mps: Stat::of(ok().filter_map(|e| e.touchdown_vz_mps.map(f64::abs))).map(|s| s.mean),
        touchdown_vz_max_mps: Stat::of(ok().filter_map(|e| e.touchdown_vz_mps.map(f64::abs))).map(|s| s.max),
        flight_time_s: Stat::of(ok().map(|e| e.flight_time_s)).map(|s| s.mean),
        boat_speed_mps: s.world.boat.motion.nominal_speed_mps(),
        max_boat_speed_mps: None,
        paper_error_m: s.paper_error_m,
        failures,
        episodes,
    }
}

/// The report as a plain-text table.
pub fn table(reports: &[ScenarioReport]) -> String {
    use std::fmt::Write;
    let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<28} {:>4} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "scenario", "runs", "success", "err mean", "err p90", "err max", "paper", "descent", "vz td"
    );
    let _ = writeln!(out, "{:<28} {:>4} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}", "", "", "", "m", "m", "m", "m", "s", "m/s");
    for r in reports {
        let paper = match r.paper_error_m {
            None => "-".to_string(),
            Some(None) => "fail".to_string(),
            Some(Some(v)) => format!("{v:.4}"),
        };
        let _ = writeln!(
            out,
            "{:<28} {:>4} {:>7.0}% {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            r.scenario,
            r.runs,
            r.success_rate * 100.0,
            opt(r.landing_error_m.map(|s| s.mean), 4),
            opt(r.landing_error_m.map(|s| s.p90), 4),
            opt(r.landing_error_m.map(|s| s.max), 4),
            paper,
            opt(r.descent_time_s, 2),
            opt(r.touchdown_vz_mps, 3),
        );
        for (why, n) in &r.failures {
            let _ = writeln!(out, "    {n} x {why}");
        }
    }
    if let Some(v) = reports.first().and_then(|r| r.max_boat_speed_mps) {
        let _ = writeln!(out, "highest boat speed landed in every run: {v:.1} m/s");
    }
    out
}
