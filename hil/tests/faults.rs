//! The fault matrix's quick cells (`boatland-sim faults --quick`), as `make test` flies them: the
//! mock and the daemon as real processes, one fault each, mid-landing (issue 12). Every run must
//! end landed or safe, never unsafe; the forged frames from another port must be dropped and
//! counted by the daemon. The other cells (loss, latency, gusts, long cuts, the daemon killed)
//! take minutes each in real time: `boatland-sim faults` runs them all (README).
//!
//! It needs the daemon binary `boatland` next to `boatland-sim` (`cargo test --workspace`
//! builds it).

use boatland_hil::faults::{self, Verdict};

fn boatland_next_to_sim() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim")).with_file_name("boatland")
}

fn run(name: &str) -> faults::CellRun {
    let daemon = boatland_next_to_sim();
    assert!(daemon.is_file(), "the daemon binary {} is missing: build the workspace first", daemon.display());
    let cell = faults::cells().into_iter().find(|c| c.name == name).expect("a cell of that name");
    assert!(cell.quick, "{name} is not a quick cell");
    let r = faults::run_cell(&cell, 1, Some(daemon)).unwrap_or_else(|e| panic!("{name}: {e:#}"));
    eprintln!("{name}: {:?} — {}", r.verdict, r.detail);
    assert_ne!(r.verdict, Verdict::Unsafe, "{name}: {}", r.detail);
    r
}

#[test]
fn the_quick_cells_are_the_ones_named_here() {
    let quick: Vec<&str> = faults::cells().iter().filter(|c| c.quick).map(|c| c.name).collect();
    assert_eq!(
        quick,
        ["link-cut-0.5s", "daemon-sigstop-2s", "forged-heartbeat", "forged-target", "forged-command", "forged-on-ground"],
        "a quick cell added or removed: give it a test below"
    );
}

#[test]
fn a_half_second_link_cut_in_land() {
    run("link-cut-0.5s");
}

#[test]
fn the_daemon_stopped_for_two_seconds_in_land() {
    run("daemon-sigstop-2s");
}

/// The four forgeries from another port: each lands, and the daemon dropped the forged
/// datagrams by their address (it counts them).
#[test]
fn forged_frames_from_another_port_change_nothing() {
    for name in ["forged-heartbeat", "forged-target", "forged-command", "forged-on-ground"] {
        let r = run(name);
        assert_eq!(r.verdict, Verdict::Landed, "{name}: {}", r.detail);
        let foreign = r.foreign_datagrams.unwrap_or(0);
        assert!(foreign >= 20, "{name}: the forged datagrams were not seen and dropped: {}", r.detail);
    }
}
