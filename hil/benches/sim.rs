//! Benchmarks: controller tick, physics step, board pose fit, and whole episodes per second,
//! single-threaded and on all cores, with the real-time factor.
//!
//! `cargo bench -p boatland-hil --bench sim` (or `make bench`). Criterion prints medians for the
//! micro-benchmarks; the episode throughput is measured side by side in one run and printed as
//! a table at the end.

use std::time::Instant;

use boatland::control::schedule::ConstantSchedule;
use boatland::core::Controller;
use boatland::types::{Attitude, Inputs, MissionCommand, TargetObservation, Timed};
use boatland::vision::pose::{estimate_board_pose, PoseOptions, TagCorners};
use boatland_hil::episode::{run_episode, run_seed};
use boatland_hil::eval::constant_from_config;
use boatland_hil::scenario::Suite;
use boatland_hil::world::World;
use criterion::{black_box, criterion_group, Criterion};
use nalgebra::Vector3;
use rayon::prelude::*;

fn micro(c: &mut Criterion) {
    let suite = Suite::builtin("paper-table").unwrap();
    let scenario = suite.scenarios.iter().find(|s| s.name == "linear-0.2/dual").unwrap().clone();
    let layout = scenario.marker.layout();

    // Physics steps of a world in flight: 1,000 steps (5 s) of a slow descent from 4 m, so the
    // drone is still airborne at the end (a landed drone's step is nearly free).
    c.bench_function("physics_1000_steps", |b| {
        b.iter_batched(
            || {
                let mut w = World::new(&scenario.world, &layout, 1).unwrap();
                w.set_setpoint(Vector3::new(0.3, 0.1, 0.2), 0.0);
                w
            },
            |mut w| {
                for _ in 0..1000 {
                    w.step(black_box(0.005));
                }
                assert!(w.touchdown().is_none());
                w
            },
            criterion::BatchSize::SmallInput,
        )
    });

    // The trained schedule's inference, as the core asks it every tick (the bound: 2 us).
    let (_, gains_text) = boatland_hil::scenario::BUILTIN_GAINS[0];
    let trained = boatland::gains::GainsFile::from_toml_str(gains_text, "trained.toml").unwrap().network;
    c.bench_function("nn_schedule_gains", |b| {
        use boatland::control::GainSchedule;
        b.iter(|| trained.gains(black_box(2.7), black_box(1.3)))
    });

    // A geometric camera capture + the pose fit on its corners.
    let mut world = World::new(&scenario.world, &layout, 2).unwrap();
    let mut corners: Vec<TagCorners> = Vec::new();
    while corners.is_empty() {
        world.capture(&mut corners);
    }
    let camera = scenario.controller.camera;
    let opts = PoseOptions::default();
    c.bench_function("pose_fit_cold", |b| {
        b.iter(|| estimate_board_pose(&layout, &camera, black_box(&corners), None, &opts).unwrap())
    });
    let prior = estimate_board_pose(&layout, &camera, &corners, None, &opts).unwrap();
    c.bench_function("pose_fit_with_prior", |b| {
        b.iter(|| estimate_board_pose(&layout, &camera, black_box(&corners), Some(&prior), &opts).unwrap())
    });
    let obs = TargetObservation::Camera(prior.observation(0.0, &layout));

    // A controller tick with fresh attitude, velocity, range and one observation.
    let mut ctl = Controller::new(scenario.controller.clone(), Box::new(ConstantSchedule::default()));
    let mut t = 0.0;
    let tick = |ctl: &mut Controller, t: f64, command: Option<MissionCommand>| {
        let att = [Timed::new(t - 0.01, Attitude { roll_rad: 0.01, pitch_rad: -0.02, ..Default::default() })];
        let vel = [Timed::new(t - 0.01, Vector3::new(0.1, 0.0, 0.0))];
        let range = [Timed::new(t - 0.01, 3.0)];
        let mut o = obs;
        if let TargetObservation::Camera(b) = &mut o {
            b.capture_time_s = t - 0.045;
        }
        let obs = [o];
        let inputs = Inputs {
            now_s: t,
            attitude: &att,
            velocity_ned_mps: &vel,
            position_ned_m: &[],
            range_m: &range,
            landed: None,
            observations: &obs,
            command,
        };
        ctl.tick(&inputs)
    };
    tick(&mut ctl, 0.0, Some(MissionCommand::Start));
    c.bench_function("controller_tick", |b| {
        b.iter(|| {
            t += 0.05;
            black_box(tick(&mut ctl, t, None))
        })
    });
}

/// Episodes per second and the real-time factor, one thread and all cores, side by side.
fn throughput() {
    let suite = Suite::builtin("paper-table").unwrap();
    let dual: Vec<_> = suite.scenarios.iter().enumerate().filter(|(_, s)| s.name.ends_with("/dual")).collect();
    let jobs: Vec<(usize, u32)> = (0..64u32).map(|k| (dual[k as usize % dual.len()].0, k)).collect();
    let run = |&(i, k): &(usize, u32)| {
        let s = &suite.scenarios[i];
        let r = run_episode(s, constant_from_config(s), run_seed(7, &s.base_name, k), None).unwrap();
        r.flight_time_s + boatland_hil::episode::START_DELAY_S
    };
    let cores = rayon::current_num_threads();
    println!("\nepisode throughput (paper-table dual rows, {} episodes per sample)", jobs.len());
    println!("{:<12} {:>12} {:>12} {:>14} {:>14}", "threads", "median s", "episodes/s", "episodes/s/core", "real-time x");
    for threads in [1, cores] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut samples = Vec::new();
        let mut sim_s = 0.0;
        for _ in 0..5 {
            let start = Instant::now();
            sim_s = pool.install(|| jobs.par_iter().map(run).sum::<f64>());
            samples.push(start.elapsed().as_secs_f64());
        }
        samples.sort_by(f64::total_cmp);
        let median = samples[samples.len() / 2];
        let eps = jobs.len() as f64 / median;
        println!(
            "{:<12} {:>12.4} {:>12.0} {:>14.0} {:>14.0}",
            threads,
            median,
            eps,
            eps / threads as f64,
            sim_s / median
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = micro
}

fn main() {
    benches();
    throughput();
    Criterion::default().configure_from_args().final_summary();
}
