//! Closed-loop landings in simulated time: the controller core flying the default world, judged
//! by the figures the paper reports. Built for `cargo test --release` (`make test`); unoptimised
//! they pass too, only slower.

use boatland_hil::episode::{run_episode, run_seed};
use boatland_hil::eval::{constant_from_config, evaluate, EvalOptions, ScenarioReport};
use boatland_hil::scenario::{Marker, Pilot, Suite};

fn eval(suite: &str, runs: u32, seed: u64) -> Vec<ScenarioReport> {
    let suite = Suite::builtin(suite).unwrap();
    evaluate(&suite, EvalOptions { seed, runs: Some(runs), ..Default::default() }, &constant_from_config).unwrap()
}

#[test]
fn same_seed_gives_the_identical_episode_and_another_seed_does_not() {
    let suite = Suite::builtin("paper-table").unwrap();
    let s = suite.scenarios.iter().find(|s| s.name == "circular-0.2/dual").unwrap();
    let a = run_episode(s, constant_from_config(s), 42, None).unwrap();
    let b = run_episode(s, constant_from_config(s), 42, None).unwrap();
    let c = run_episode(s, constant_from_config(s), 43, None).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.touchdown, c.touchdown);
}

#[test]
fn suite_results_do_not_depend_on_the_thread_count() {
    let suite = Suite::builtin("descent").unwrap();
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let reports = pool
            .install(|| evaluate(&suite, EvalOptions { seed: 9, runs: Some(6), ..Default::default() }, &constant_from_config))
            .unwrap();
        serde_json::to_string(&reports).unwrap()
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn run_seeds_are_distinct() {
    let names = ["static", "linear-0.1", "linear-0.2", "linear-0.4", "circular-0.1", "circular-0.2", "circular-0.3", "circular-0.4"];
    let mut seeds: Vec<u64> = names.iter().flat_map(|s| (0..64).map(move |r| run_seed(1, s, r))).collect();
    seeds.sort();
    seeds.dedup();
    assert_eq!(seeds.len(), 8 * 64);
    // The variants of one row share their seeds (paired comparisons), other seeds differ.
    assert_eq!(run_seed(1, "static", 3), run_seed(1, "static", 3));
    assert_ne!(run_seed(1, "static", 3), run_seed(2, "static", 3));
}

/// The paper's Table II on the default world (waves, gusts, sensor noise, latency, drops).
#[test]
fn paper_table_dual_marker_lands_every_run_and_the_single_marker_is_worse() {
    // 40 runs per row: a 12-run mean was one gusty landing from the bound (circular-0.1/dual,
    // seed 3: 0.1018 m with one 0.29 m landing in it after the odometry fix of 2026-12-22;
    // 0.081 m over 40 runs, every dual row 0.065-0.093 m).
    let reports = eval("paper-table", 40, 3);
    let mut dual_sum = 0.0;
    let mut single_sum = 0.0;
    for r in &reports {
        let err = r.landing_error_m.map(|s| s.mean);
        match r.marker {
            Marker::Dual => {
                assert_eq!(r.success_rate, 1.0, "{}: {:?}", r.scenario, r.failures);
                let err = err.unwrap();
                let paper = r.paper_error_m.flatten().unwrap();
                // Within 10 cm (the real-PX4 flights' bound), or the paper's figure where that is
                // wider. On the world that follows PX4 SIH (its slower velocity step with 0.13 s
                // of delay, EKF-like estimates, a seeded calibration error) the dual rows land at
                // 5-8 cm: above the paper's 1.2 cm rows, measured in its Gazebo with perfect state.
                let bound = paper.max(0.10);
                assert!(err <= bound, "{}: mean error {err:.4} m > {bound} m", r.scenario);
                dual_sum += err;
            }
            Marker::Single => single_sum += err.unwrap_or(1.0) + (1.0 - r.success_rate),
        }
    }
    // Without the small tag the last decimetres are flown blind: worse on average, if only just
    // (1.05 x here, seed 3, 12 runs: the velocity estimate's wander, PX4 SIH's, now dominates
    // both; 1.28 x while it wandered 1.5 x slower, 1.5 x on version 1's kinder world, where the
    // blind phase dominated the error).
    assert!(single_sum > dual_sum, "single {single_sum:.4} vs dual {dual_sum:.4}");
}

#[test]
fn tanh_descent_beats_autoland_from_five_metres() {
    let reports = eval("descent", 12, 4);
    let ours = reports.iter().find(|r| r.pilot == Pilot::Controller).unwrap();
    let autoland = reports.iter().find(|r| r.pilot == Pilot::Autoland).unwrap();
    assert_eq!(ours.success_rate, 1.0, "{:?}", ours.failures);
    // AutoLand holds position but not over the target: a gust can put a foot over the deck's
    // edge now and then.
    assert!(autoland.success_rate >= 0.75, "{:?}", autoland.failures);
    // Both start hovering over the target: compare from the mission start (ours includes the
    // Align dwell before the descent). The default descent (v_max 1.0, alpha 2.5) is slower
    // than the paper's profile on purpose: PX4's velocity estimate swings with the vertical
    // speed, and descending slower landed closer on real PX4 (README). It stays within 30 % of
    // AutoLand's time (8.4 against 7.25 s on the world of 2026-12-21, seed 1) ...
    let (t_ours, t_auto) = (ours.flight_time_s.unwrap(), autoland.flight_time_s.unwrap());
    assert!(t_ours < 1.3 * t_auto, "mission start to touchdown {t_ours:.2} s vs AutoLand {t_auto:.2} s");
    // ... and the paper's faster profile (v_max 1.5, alpha 3.2) still beats AutoLand outright.
    let mut fast = Suite::builtin("descent").unwrap();
    for s in &mut fast.scenarios {
        s.controller.descent.v_max_mps = 1.5;
        s.controller.descent.alpha = 3.2;
    }
    let fast = evaluate(&fast, EvalOptions { seed: 4, runs: Some(12), ..Default::default() }, &constant_from_config).unwrap();
    let fast = fast.iter().find(|r| r.pilot == Pilot::Controller).unwrap();
    assert_eq!(fast.success_rate, 1.0, "{:?}", fast.failures);
    let t_fast = fast.flight_time_s.unwrap();
    assert!(t_fast < t_auto, "v_max 1.5, alpha 3.2: {t_fast:.2} s vs AutoLand {t_auto:.2} s");
    // Soft: the profile ends at v_min 0.2 m/s, and a board lost below the commit height drops
    // at `descent.blind_drop_mps` (0.5 m/s) — as the autopilot estimates it: the drone flies its
    // velocity estimate, whose vertical bias (half the horizontal σ) can add to the drop. Two σ
    // of it on top (0.77 m/s with the bias σ 0.27), far from a hard landing (1 m/s).
    let blind_drop = boatland::config::DescentConfig::default().blind_drop_mps;
    let vertical_bias_sigma = 0.5 * boatland_hil::world::config::TelemetryConfig::default().velocity_bias_sigma_mps;
    let bound = blind_drop + 2.0 * vertical_bias_sigma;
    assert!(ours.touchdown_vz_max_mps.unwrap() <= bound, "touchdown at {:?} m/s > {bound}", ours.touchdown_vz_max_mps);
    // AutoLand never looks at the target: it lands where it hovered.
    assert!(autoland.landing_error_m.unwrap().mean > ours.landing_error_m.unwrap().mean);
}

#[test]
fn fast_boat_reports_the_highest_speed_landed() {
    let reports = eval("fast-boat", 3, 5);
    let best = reports[0].max_boat_speed_mps.unwrap();
    assert!(reports.iter().all(|r| r.max_boat_speed_mps == Some(best)));
    // Every speed up to the reported one landed in every run, and the next one did not.
    for r in reports.iter().filter(|r| r.boat_speed_mps <= best) {
        assert_eq!(r.success_rate, 1.0, "{}", r.scenario);
    }
    let next = reports.iter().filter(|r| r.boat_speed_mps > best).min_by(|a, b| a.boat_speed_mps.total_cmp(&b.boat_speed_mps));
    assert!(next.is_none_or(|r| r.success_rate < 1.0));
    // Falanga et al. 2017 landed on 4.2 m/s; the paper on 8.9 m/s. On the world whose attitude
    // estimate wanders as PX4 SIH's (yaw σ 4.6°), the boat's velocity, seen by a camera turned
    // into NED with the estimated yaw and added to a GPS-aided velocity, is off by about
    // speed × yaw error (0.4 m/s at 5 m/s): 4 m/s here (3 runs, seed 5) and at 5 runs, seed 1
    // (5 m/s before Explore's closing speed was limited to one it can stop from); 6-7 m/s
    // while the yaw was exact.
    assert!(best >= 4.0, "highest boat speed landed {best} m/s");
}
