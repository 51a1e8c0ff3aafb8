//! The fault matrix's quick cells (`boatland-sim faults --quick`), as `make test` flies them: the
//! mock and the daemon as real processes, one fault each, mid-landing (issue 12). Every run must
//! end landed or safe, never unsafe; the forged frames from another port must be dropped and
//! counted by the daemon, and those landings go on; a daemon killed in Land and restarted (as
//! systemd does it) must resume the landing from its mission file. The other cells (loss,
//! latency, gusts, long cuts, a dead camera) take minutes in all: `boatland-sim faults` runs
//! them (README).
//!
//! It needs the daemon binary `boatland` next to `boatland-sim` (`cargo test --workspace`
//! builds it).

use std::process::Command;

use boatland_hil::faults;

#[test]
fn the_quick_cells_end_landed_or_safe_and_forgeries_change_nothing() {
    let sim = std::path::PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim"));
    let daemon = sim.with_file_name("boatland");
    assert!(daemon.is_file(), "the daemon binary {} is missing: build the workspace first", daemon.display());
    let quick: Vec<&str> = faults::cells().iter().filter(|c| c.quick).map(|c| c.name).collect();
    assert_eq!(
        quick,
        ["link-cut-0.5s", "daemon-sigkill", "daemon-sigstop-2s", "forged-heartbeat", "forged-target", "forged-command", "forged-on-ground"],
        "a quick cell added or removed: say here what it must give"
    );
    let json = std::env::temp_dir().join(format!("boatland-faults-{}.json", std::process::id()));
    let out = Command::new(&sim).args(["faults", "--quick", "--seeds", "1", "--json"]).arg(&json).output().expect("running boatland-sim faults");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}");
    let runs: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap_or_else(|e| panic!("{e}: {stderr}")))
        .expect("the runs as JSON");
    std::fs::remove_file(&json).ok();
    let runs = runs.as_array().expect("an array");
    assert_eq!(runs.len(), quick.len(), "{stdout}");
    for r in runs {
        let (cell, verdict) = (r["cell"].as_str().unwrap(), r["verdict"].as_str().unwrap());
        assert!(verdict == "landed" || verdict == "safe", "{cell}: {verdict}: {}", r["detail"]);
        if cell.starts_with("forged-") {
            assert_eq!(verdict, "landed", "{cell}: {}", r["detail"]);
            let foreign = r["foreign_datagrams"].as_u64().unwrap_or(0);
            assert!(foreign >= 20, "{cell}: the forged datagrams were not seen and dropped: {}", r["detail"]);
        }
        if cell == "daemon-sigkill" {
            // Killed in Land: any later Explore is the restarted daemon's (one that did not
            // resume stays idle).
            let detail = r["detail"].as_str().unwrap_or("");
            let after_land = detail.split_once("phases ").and_then(|(_, p)| p.split_once("land")).map_or("", |(_, rest)| rest);
            assert!(after_land.contains("explore"), "{cell}: the restarted daemon did not resume the landing: {detail}");
        }
    }
    assert!(out.status.success(), "boatland-sim faults exited with {}: {stderr}", out.status);
}
