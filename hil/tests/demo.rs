//! `boatland-sim demo --json` as a process: the mock autopilot and the daemon as real processes
//! on loopback UDP, one landing on the deck of the boat moving at 1 m/s (issue 4's criterion:
//! success and a landing error under 0.10 m, from the mock's BOATLAND_TOUCHDOWN report).
//!
//! It needs the daemon binary `boatland` next to `boatland-sim` in the target directory:
//! `cargo test --workspace` builds it (the root package's integration tests need it); with
//! `cargo test -p boatland-hil` alone, build it first (`cargo build --release --bin boatland`).

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

fn boatland_next_to_sim() -> PathBuf {
    let sim = PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim"));
    sim.with_file_name("boatland")
}

#[test]
fn demo_lands_on_the_boat_moving_at_1_mps() {
    let daemon = boatland_next_to_sim();
    assert!(
        daemon.is_file(),
        "the daemon binary {} is missing: build the workspace first (cargo build --release --workspace, \
         or cargo test --release --workspace, which builds it)",
        daemon.display()
    );
    let t0 = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
        .args(["demo", "--json", "--timeout", "120"])
        .output()
        .expect("running boatland-sim demo");
    let wall = t0.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stdout.lines().last().unwrap_or_default();
    let report: serde_json::Value =
        serde_json::from_str(last).unwrap_or_else(|e| panic!("the last line is not JSON ({e}): {stdout}\n{stderr}"));
    eprintln!("{stdout}");
    assert!(out.status.success(), "demo exited with {}: {stdout}\n{stderr}", out.status);
    assert_eq!(report["success"], true, "{report}");
    let error = report["landing_error_m"].as_f64().expect("landing_error_m");
    assert!(error < 0.10, "landing error {error} m: {report}");
    let vz = report["touchdown_vz_mps"].as_f64().expect("touchdown_vz_mps");
    assert!(vz.abs() <= 1.0, "{report}");
    assert_eq!(report["boat_speed_mps"], 1.0, "{report}");
    assert!(report["flight_time_s"].as_f64().is_some_and(|t| t > 0.0), "{report}");
    let phases: Vec<&str> = report["phases"].as_array().expect("phases").iter().filter_map(|p| p.as_str()).collect();
    for p in ["align", "land", "touchdown"] {
        assert!(phases.contains(&p), "phase {p} missing: {phases:?}");
    }
    assert!(wall < Duration::from_secs(130), "the demo took {wall:?}");
}

#[test]
fn demo_reports_a_missing_daemon_binary() {
    let out = Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
        .args(["demo", "--boatland", "/nonexistent/boatland", "--timeout", "20"])
        .output()
        .expect("running boatland-sim demo");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("starting the daemon /nonexistent/boatland"), "{stderr}");
}
