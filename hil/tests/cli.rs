//! `boatland-sim` as a user runs it: a real process, real files.

use std::process::Command;

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("boatland-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn eval_writes_the_documented_json() {
    let dir = temp_dir("eval");
    let suite = dir.join("small.toml");
    std::fs::write(
        &suite,
        "name = \"small\"\nruns = 2\n[world.start]\nheight_above_deck_m = 3.0\n\
         [[scenario]]\nname = \"static\"\npaper_error_m = { dual = 0.012 }\n\
         [scenario.world.boat.motion]\nkind = \"static\"\n",
    )
    .unwrap();
    let json = dir.join("out.json");
    let out = sim()
        .args(["eval", "--suite-file"])
        .arg(&suite)
        .args(["--seed", "3", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("static") && stdout.contains("success"), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 1);
    let row = &rows[0];
    for key in ["scenario", "marker", "runs", "success_rate", "landing_error_m", "descent_time_s", "touchdown_vz_mps"] {
        assert!(row.get(key).is_some(), "missing {key} in {row}");
    }
    assert_eq!(row["marker"], "dual");
    assert_eq!(row["runs"], 2);
    assert!(row["landing_error_m"]["mean"].as_f64().unwrap() <= row["landing_error_m"]["max"].as_f64().unwrap());
    assert_eq!(row["paper_error_m"], 0.012);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_bad_suite_file_names_the_file_and_the_key() {
    let dir = temp_dir("bad");
    let suite = dir.join("bad.toml");
    std::fs::write(&suite, "name = \"bad\"\n[[scenario]]\nname = \"x\"\n[scenario.world.wind]\ngust_max_mps = -3\n").unwrap();
    let out = sim().args(["eval", "--suite-file"]).arg(&suite).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("gust_max_mps"), "{err}");
    let out = sim().args(["eval", "--suite", "no-such-suite"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("paper-table"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn episode_traces_every_tick() {
    let dir = temp_dir("trace");
    let trace = dir.join("t.jsonl");
    let out = sim()
        .args(["episode", "--suite", "descent", "--scenario", "hover-5m", "--trace"])
        .arg(&trace)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let result: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(result["success"], true);
    let lines: Vec<serde_json::Value> =
        std::fs::read_to_string(&trace).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    // 20 Hz ticks over the flight.
    let flight = result["flight_time_s"].as_f64().unwrap();
    assert!((lines.len() as f64 - 20.0 * (flight + 0.5)).abs() < 25.0, "{} ticks for {flight} s", lines.len());
    assert!(lines.iter().any(|l| l["phase"] == "land"));
    std::fs::remove_dir_all(dir).ok();
}
