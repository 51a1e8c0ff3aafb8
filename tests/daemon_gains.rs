//! The daemon as a real process with a trained gains file (`controller.gains_file`): it flies
//! the file's schedule, and `status` shows the gains it uses change with the height. A fake
//! autopilot on 127.0.0.1:0 reports the range: 7 cm on the ground, 4 m once it has taken off.

mod common;

use boatland::control::NnSchedule;
use boatland::gains::{DescentGains, GainsFile, Provenance, FORMAT};
use common::{temp_dir, Daemon, FakeAutopilot};

/// A network whose Kp rises with height and whose beta falls with it (made by hand: the test
/// must not depend on what a training found).
fn gains_file() -> GainsFile {
    GainsFile {
        format: FORMAT.into(),
        descent: DescentGains { alpha: 2.5 },
        network: NnSchedule {
            input_range: [[1.3, 5.0], [0.0, 2.9]],
            output_range: [[0.0, 0.0, 0.0, 0.0], [8.0, 6.0, 2.0, 4.0]],
            w1: vec![[1.5, 0.0]],
            b1: vec![0.0],
            w2: [vec![2.0], vec![0.5], vec![0.0], vec![-2.0]],
            b2: [0.0; 4],
        },
        provenance: Provenance { code_revision: "test".into(), ..Default::default() },
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_daemon_with_a_gains_file_uses_it_and_its_gains_follow_the_height() {
    let g = gains_file();
    let dir = temp_dir("gainsfile");
    let path = dir.join("trained.toml");
    std::fs::write(&path, g.to_toml_string().unwrap()).unwrap();
    let fake = FakeAutopilot::start().await;
    let extra = format!("\n[controller]\ngains_file = {:?}\n", path.display().to_string());
    let d = Daemon::start("gains", &format!("udpout:{}", fake.addr), &extra);
    let low = d.wait_status("link up and a height", |s| s["link"]["status"] == "up" && s["height_m"].is_number());
    let h0 = low["height_m"].as_f64().unwrap();
    assert!(h0 < 0.5, "on the ground: {low}");
    let gains = |s: &serde_json::Value| [s["gains"]["kp"].as_f64().unwrap(), s["gains"]["ki"].as_f64().unwrap(), s["gains"]["kd"].as_f64().unwrap(), s["gains"]["beta_s"].as_f64().unwrap()];
    let g0 = gains(&low);
    // The file's network at that height (no boat seen: speed 0), not the config's constant gains.
    let want0 = g.network.evaluate(h0, 0.0);
    for k in 0..4 {
        assert!((g0[k] - want0[k]).abs() < 1e-6, "gains {g0:?} vs the network's {want0:?}");
    }
    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff", "--alt", "4"]).0, 0);
    let high = d.wait_status("in the air", |s| s["height_m"].as_f64().is_some_and(|h| h > 3.0));
    let h1 = high["height_m"].as_f64().unwrap();
    let g1 = gains(&high);
    let want1 = g.network.evaluate(h1, 0.0);
    for k in 0..4 {
        assert!((g1[k] - want1[k]).abs() < 1e-6, "gains {g1:?} vs the network's {want1:?} at {h1} m");
    }
    // Kp rises and beta falls with the height, by more than a rounding error.
    assert!(g1[0] > g0[0] + 1.0 && g1[3] < g0[3] - 1.0, "low {g0:?}, high {g1:?}");
    // The CLI shows them too, and the log names the schedule.
    let (code, out, _) = d.cli(&["status"]);
    assert_eq!(code, 0);
    assert!(out.contains(&format!("gains     kp {:.3}", g1[0])), "{out}");
    assert!(d.log().contains("gains: trained schedule"), "{}", d.log());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_bad_gains_file_stops_the_daemon_with_the_key_and_the_file() {
    let dir = temp_dir("badgains");
    let gains = dir.join("g.toml");
    std::fs::write(&gains, "format = \"boatland-gains/1\"\n[descent]\nalpha = 99.0\n").unwrap();
    let cfg = dir.join("boatland.toml");
    std::fs::write(&cfg, "[controller]\ngains_file = \"g.toml\"\n").unwrap();
    let out = std::process::Command::new(common::bin()).arg("check-config").arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("controller.gains_file") && err.contains("g.toml"), "{err}");
    // The file parses as TOML but lacks [network]: the gains file's own error is in the line.
    assert!(err.contains("network"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
