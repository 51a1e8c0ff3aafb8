//! `boatland-sim train` as a user runs it: the quick campaign writes a valid gains file and the
//! plots; the same seed gives bit-identical weights whatever the thread count; the committed
//! gains file was written by this command and loads as a schedule.

use std::path::Path;
use std::process::Command;

use boatland::gains::GainsFile;

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("boatland-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn train(out: &Path, seed: u64, threads: usize, plots: Option<&Path>) -> String {
    let mut c = sim();
    c.args(["train", "--quick", "--seed", &seed.to_string(), "--threads", &threads.to_string(), "--out"]).arg(out);
    if let Some(p) = plots {
        c.arg("--plots").arg(p);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // stderr is not a terminal here: no progress bar in it.
    assert!(o.stderr.is_empty(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn quick_campaign_is_deterministic_across_thread_counts_and_plots() {
    let dir = temp_dir("quick");
    let plots = dir.join("plots");
    let out = train(&dir.join("a.toml"), 5, 1, Some(&plots));
    assert!(out.contains("episodes in") && out.contains("episodes/s"), "{out}");
    train(&dir.join("b.toml"), 5, 2, None);
    train(&dir.join("c.toml"), 6, 2, None);
    let a = GainsFile::load(&dir.join("a.toml")).unwrap();
    let b = GainsFile::load(&dir.join("b.toml")).unwrap();
    let c = GainsFile::load(&dir.join("c.toml")).unwrap();
    assert_eq!(a.network, b.network, "same seed, 1 vs 2 threads");
    assert_eq!(a.descent, b.descent);
    assert_eq!(a.provenance.grid, b.provenance.grid);
    assert_ne!(a.network, c.network, "another seed trains another network");
    // Provenance: the seed, the grid (2 x 2 in the quick campaign), the command, the date.
    assert_eq!(a.provenance.seed, 5);
    assert_eq!(a.provenance.grid.len(), 4);
    assert!(a.provenance.command.contains("train --quick --seed 5"), "{}", a.provenance.command);
    assert!(a.provenance.created.ends_with('Z') && a.provenance.created.len() == 20, "{}", a.provenance.created);
    assert!(a.provenance.simulator.contains("K = 1"), "{}", a.provenance.simulator);
    // The network stays inside its output ranges between the grid points.
    for h in [1.3, 2.0, 3.3, 4.9] {
        for v in [0.0, 1.0, 2.2, 2.9] {
            let g = a.network.evaluate(h, v);
            for k in 0..4 {
                assert!(g[k] >= a.network.output_range[0][k] && g[k] <= a.network.output_range[1][k], "{g:?}");
            }
        }
    }
    for f in ["pso-descent.png", "gain-table.png", "nn-surfaces.png", "pso-tracking-h1.30-v2.90.png"] {
        let bytes = std::fs::read(plots.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(bytes.len() > 5_000 && bytes.starts_with(b"\x89PNG"), "{f}: {} bytes", bytes.len());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_committed_gains_file_is_a_full_campaign_of_this_command() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/gains/trained.toml");
    let g = GainsFile::load(&path).unwrap();
    assert_eq!(g.provenance.grid.len(), 25, "the 5 x 5 grid");
    assert!(g.provenance.command.starts_with("boatland-sim train --seed 1"), "{}", g.provenance.command);
    assert!(!g.provenance.command.contains("--quick"));
    assert!(g.provenance.simulator.contains("K = 2 ") && g.provenance.simulator.contains("100 iterations"), "{}", g.provenance.simulator);
    // The network reproduces the 25 PSO results within its fit (an RMS over each output's
    // range: PSO's results are noisy, the network is the smooth surface through them).
    let mut sq = [0.0; 4];
    for c in &g.provenance.grid {
        let out = g.network.evaluate(c.height_m, c.boat_speed_mps);
        for (k, want) in [c.kp, c.ki, c.kd, c.beta_s].into_iter().enumerate() {
            sq[k] += (out[k] - want).powi(2);
        }
    }
    for k in 0..4 {
        let rms = (sq[k] / 25.0).sqrt();
        let span = g.network.output_range[1][k] - g.network.output_range[0][k];
        assert!(rms < 0.2 * span, "output {k}: RMS {rms} over a range of {span}");
    }
}

#[test]
fn bad_train_arguments_are_refused() {
    let o = sim().args(["train", "--quick", "--episodes", "0", "--out", "/tmp/never.toml"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--episodes 0"), "{}", String::from_utf8_lossy(&o.stderr));
    // A directory that cannot be created (a file is in the way): the error names it.
    let dir = temp_dir("bad");
    std::fs::write(dir.join("file"), "").unwrap();
    let o = sim().args(["train", "--quick", "--out"]).arg(dir.join("file/x/y.toml")).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("file/x"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).ok();
}
