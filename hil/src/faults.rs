//! `boatland-sim faults`: the fault matrix of issue 12. Each cell is one landing of the demo's
//! kind (the mock and the daemon as real processes on loopback, default world, boat at 1 m/s,
//! take-off from its deck, `land` in the climb) with one fault: the mock's knobs (loss,
//! latency, frame drops, gusts; a link cut, a camera cut or forged frames from another port
//! started once the vehicle is in OFFBOARD at 2 m above the deck) or a signal to the daemon in
//! Land at 2 m (SIGKILL, after which the daemon is started again 2 s later, as systemd's
//! `Restart=on-failure` does; SIGSTOP for 2 s). Its verdict:
//! - **landed**: the mock's touchdown on the deck, |vz| ≤ 1 m/s, tilt ≤ 25° (the demo's success);
//! - **safe**: no touchdown within the window after `land` (60 s), the vehicle armed and in the
//!   air, holding (Hold, or OFFBOARD with the daemon hovering), with how far from the deck it is
//!   and in which mode;
//! - **unsafe**: any other touchdown (water, off the deck, harder than 1 m/s, tilted), or the
//!   vehicle disarmed or down anywhere else.
//!
//! A hold over the water behind the boat counts as safe here (the "hover or hold"); the
//! distance is in the table so that it can be told apart from a hold over the deck.

use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

use crate::demo::{self, DemoOptions, ProcessFault, ProcessFaultKind, TargetPath};

/// The height above the deck at which a cell's fault starts, m.
pub const FAULT_HEIGHT_M: f64 = 2.0;
/// Without a touchdown this long after `land`, the flight ends (safe, if still holding), s.
pub const WINDOW_S: f64 = 60.0;

/// One cell of the matrix.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub name: &'static str,
    /// What is done, in words.
    pub what: &'static str,
    /// The mock's extra arguments.
    pub mock_args: Vec<String>,
    pub target: TargetPath,
    pub process_fault: Option<ProcessFault>,
    /// In the quick set (`--quick`, and CI): cells that end in seconds after the fault.
    pub quick: bool,
}

fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn mock_fault(kind: &str, seconds: f64) -> Vec<String> {
    args(&["--fault", kind, "--fault-at-height", &FAULT_HEIGHT_M.to_string(), "--fault-s", &seconds.to_string()])
}

/// The matrix: issue 12's cells, in its order.
pub fn cells() -> Vec<Cell> {
    let lt = TargetPath::LandingTarget;
    let cam = TargetPath::Camera;
    let cell = |name, what, mock_args, target, quick| Cell { name, what, mock_args, target, process_fault: None, quick };
    let signal = |name, what, kind, quick| Cell {
        name,
        what,
        mock_args: Vec::new(),
        target: lt,
        process_fault: Some(ProcessFault { kind, at_height_m: FAULT_HEIGHT_M }),
        quick,
    };
    vec![
        cell("loss-10", "10 % of datagrams lost each way", args(&["--drop-rx", "0.1", "--drop-tx", "0.1"]), lt, false),
        cell("loss-30", "30 % of datagrams lost each way", args(&["--drop-rx", "0.3", "--drop-tx", "0.3"]), lt, false),
        cell("latency-100", "100 ms more link latency each way", args(&["--latency-ms", "100"]), lt, false),
        cell("latency-300", "300 ms more link latency each way", args(&["--latency-ms", "300"]), lt, false),
        cell("frames-drop-30", "30 % of camera frames dropped", args(&["--frame-drop", "0.3"]), cam, false),
        cell("occlusion-2s", "the camera covered for 2 s at 2 m (dark frames, no board)", mock_fault("occlusion", 2.0), cam, false),
        cell("gusts-8", "gusts up to 8 m/s", args(&["--gust-max-mps", "8"]), lt, false),
        cell("link-cut-0.5s", "the link cut both ways for 0.5 s at 2 m", mock_fault("link-cut", 0.5), lt, true),
        cell("link-cut-5s", "the link cut both ways for 5 s at 2 m", mock_fault("link-cut", 5.0), lt, false),
        cell("camera-cut", "the camera dead from 2 m on", mock_fault("camera-cut", 120.0), cam, false),
        signal("daemon-sigkill", "the daemon SIGKILLed in Land at 2 m, restarted 2 s later (systemd)", ProcessFaultKind::Kill, true),
        signal("daemon-sigstop-2s", "the daemon SIGSTOPped for 2 s in Land at 2 m", ProcessFaultKind::Stop(2.0), true),
        cell("forged-heartbeat", "HEARTBEAT (1/1, AUTO.LOITER) from another port, 20/s for 5 s", mock_fault("forge-heartbeat", 5.0), lt, true),
        cell("forged-target", "LANDING_TARGET from system 99, 20 m off, 20/s for 5 s", mock_fault("forge-target", 5.0), lt, true),
        cell("forged-command", "MAV_CMD_BOATLAND_LANDING abort from 255/190 on another port, 20/s for 5 s", mock_fault("forge-command", 5.0), lt, true),
        cell("forged-on-ground", "EXTENDED_SYS_STATE on-ground (1/1) from another port, 20/s for 5 s", mock_fault("forge-on-ground", 5.0), lt, true),
    ]
}

/// A cell's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Landed,
    Safe,
    Unsafe,
    /// The flight could not be flown up to the fault (a process that did not start, a command
    /// refused before `land`): the cell says nothing.
    NotFlown,
}

/// One flight of one cell.
#[derive(Debug, Clone, Serialize)]
pub struct CellRun {
    pub cell: &'static str,
    pub seed: u64,
    pub verdict: Verdict,
    /// Landing error and vertical speed at the touchdown, if any.
    pub error_m: Option<f64>,
    pub vz_mps: Option<f64>,
    /// Datagrams the daemon dropped for their source address (forged from another port), as
    /// its last status counted them.
    pub foreign_datagrams: Option<u64>,
    /// In words: where the vehicle ended, and what the daemon counted.
    pub detail: String,
}

/// Flies `cell` once with `seed`; `boatland` is the daemon binary (`None`: next to this one).
///
/// # Errors
/// A process that cannot start or a command refused before the fault (the cell cannot run).
pub fn run_cell(cell: &Cell, seed: u64, boatland: Option<PathBuf>, keep: Option<PathBuf>) -> anyhow::Result<CellRun> {
    try_cell(cell, seed, boatland, keep)
}

/// [`run_cell`], an error kept as a [`Verdict::NotFlown`] run (its first line in the detail).
pub fn run_cell_or_not_flown(cell: &Cell, seed: u64, boatland: Option<PathBuf>, keep: Option<PathBuf>) -> CellRun {
    try_cell(cell, seed, boatland, keep).unwrap_or_else(|e| CellRun {
        cell: cell.name,
        seed,
        verdict: Verdict::NotFlown,
        error_m: None,
        vz_mps: None,
        foreign_datagrams: None,
        detail: format!("not flown: {}", format!("{e:#}").lines().next().unwrap_or("")),
    })
}

/// `keep`: fly in this new directory and keep its files (the demo's `--keep`).
fn try_cell(cell: &Cell, seed: u64, boatland: Option<PathBuf>, keep: Option<PathBuf>) -> anyhow::Result<CellRun> {
    let opts = DemoOptions {
        seed,
        boatland,
        keep,
        target: cell.target,
        mock_args: cell.mock_args.clone(),
        process_fault: cell.process_fault,
        touchdown_window: Some(Duration::from_secs_f64(WINDOW_S)),
        timeout: Duration::from_secs_f64(WINDOW_S + 60.0),
        ..Default::default()
    };
    let f = demo::run_flight(&opts)?;
    Ok(judge(cell.name, seed, &f))
}

/// The verdict of a flight (see the module doc).
pub fn judge(cell: &'static str, seed: u64, f: &demo::Flight) -> CellRun {
    let st = &f.last_status["link"];
    let foreign_datagrams = st["foreign_datagrams"].as_u64();
    let counts = format!(
        "daemon: foreign datagrams {}, untrusted targets {}, untrusted commands {}; last error {}",
        st["foreign_datagrams"], st["landing_target_untrusted"], st["untrusted_commands"], f.last_status["last_error"]
    );
    if let Some(r) = &f.report {
        let verdict = if r.success { Verdict::Landed } else { Verdict::Unsafe };
        let detail = format!(
            "touchdown {} ({:.3} m, vz {:.2} m/s, tilt {:.1}°); phases {}; {counts}",
            if r.on_deck { "on the deck" } else { "OFF THE DECK" },
            r.landing_error_m,
            r.touchdown_vz_mps,
            r.touchdown_tilt_deg,
            r.phases.join(" → ")
        );
        return CellRun { cell, seed, verdict, error_m: Some(r.landing_error_m), vz_mps: Some(r.touchdown_vz_mps), foreign_datagrams, detail };
    }
    let m = &f.last_summary;
    let v3 = |v: &serde_json::Value| [0, 1, 2].map(|i| v[i].as_f64().unwrap_or(f64::NAN));
    let (d, deck) = (v3(&m["drone_ned_m"]), v3(&m["deck_ned_m"]));
    let from_deck = (d[0] - deck[0]).hypot(d[1] - deck[1]);
    let above_water = -d[2];
    let armed = m["armed"] == true;
    let mode = m["mode"].as_str().unwrap_or("?");
    let holding = armed && above_water > 0.5 && m["touchdown"].is_null();
    let detail = format!(
        "no touchdown in {WINDOW_S} s: {} in {mode}, {above_water:.1} m above the water, {from_deck:.1} m from the deck; phases {}; {counts}",
        if armed { "armed" } else { "DISARMED" },
        f.phases.join(" → ")
    );
    CellRun { cell, seed, verdict: if holding { Verdict::Safe } else { Verdict::Unsafe }, error_m: None, vz_mps: None, foreign_datagrams, detail }
}

/// The table of `runs` (one row per cell: landed / safe / unsafe counts, worst detail).
pub fn table(runs: &[CellRun]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("| cell | what | landed | safe | unsafe | not flown | error (landed, mean) | notes |\n|---|---|---|---|---|---|---|---|\n");
    let all = cells();
    for c in &all {
        let rs: Vec<&CellRun> = runs.iter().filter(|r| r.cell == c.name).collect();
        if rs.is_empty() {
            continue;
        }
        let n = |v: Verdict| rs.iter().filter(|r| r.verdict == v).count();
        let errs: Vec<f64> = rs.iter().filter_map(|r| r.error_m).collect();
        let err = if errs.is_empty() { "-".to_string() } else { format!("{:.3} m", errs.iter().sum::<f64>() / errs.len() as f64) };
        // The note of the worst run: unsafe first, then safe.
        let worst = rs.iter().max_by_key(|r| match r.verdict {
            Verdict::Unsafe => 3,
            Verdict::NotFlown => 2,
            Verdict::Safe => 1,
            Verdict::Landed => 0,
        });
        let note = worst.map(|r| format!("seed {}: {}", r.seed, r.detail)).unwrap_or_default();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {err} | {} |",
            c.name,
            c.what,
            n(Verdict::Landed),
            n(Verdict::Safe),
            n(Verdict::Unsafe),
            n(Verdict::NotFlown),
            note.replace('|', "/")
        );
    }
    out
}
