//! `boatland-sim demo`: the whole system, as on the bench, in one command.
//!
//! It starts two real processes with real UDP between them: the mock PX4 autopilot (this same
//! binary, `autopilot --listen udpin:127.0.0.1:0`; its `listening ADDR` line gives the port the
//! kernel picked) and the daemon (`boatland run`, found next to this binary in the same target
//! directory, with a temporary config: `config/sitl-camera.toml` with the link pointed at the
//! mock's port and the socket, tlogs and logs in a temporary directory).
//!
//! The target path ([`TargetPath`], `--target`): by default the rendered camera. The mock also
//! gets `--frames tcp:127.0.0.1:0` and prints `frames ADDR` (a free port, as for UDP); the
//! daemon's `[camera] source = "stream"` points at it, with `landing_target = false`, so the
//! board the daemon flies to is what libapriltag found in the rendered frames (the mock's
//! LANDING_TARGET messages still arrive and are ignored). `--target landing-target` flies the
//! old path: `config/sitl.toml`, no frames, LANDING_TARGET from the mock's geometric camera. Then, over the daemon's control
//! socket (line-delimited JSON), it arms, takes off to 4 m from the deck of the moving boat and
//! starts the landing mission, polling `status` all along for the phases. The result is the
//! mock's own measurement: its summary line (`--stats-every`) carries the world's `touchdown`
//! and the `touchdown_success` of its BOATLAND_TOUCHDOWN message. The report adds what the run
//! measured: the daemon's CPU (`/proc/PID/stat`, to the touchdown) and peak RSS (`VmHWM`), and
//! the setpoint intervals as the mock received them (the control loop's period on the link).
//!
//! # When `land` is sent, and why
//! `land` is sent at the first status poll (every 100 ms) after the take-off command where the
//! autopilot reports `landed_state` `takeoff` or `in_air`, the height is at least
//! [`LAND_MIN_HEIGHT_M`] and the daemon's `target_valid` is true (the camera sees the board), or
//! [`LAND_AT_LATEST_S`] after the take-off command, whichever comes first. On the default
//! scenario that is about 2.2 s after the take-off command, at about 0.6 m, while climbing.
//! Why so early: in PX4's take-off the drone climbs straight up while the boat at 1 m/s drives
//! on under it; measured, the board stays valid in the daemon's status only from ~1.6 s to
//! ~2.7 s after the take-off command (1.4 m up, 1.5 m of horizontal error); after a full
//! take-off to 4 m the boat is several metres ahead and out of view, and Explore has no search
//! pattern: it chases the target predicted from the sightings in the climb. Since
//! `LANDING_TARGET` is taken at its capture time that chase finds the board and lands (the
//! flight test `lands_after_a_full_take_off_when_the_boat_has_moved_on`, and 3 of 3 manual
//! flights, 1–2 cm), but the demo keeps the earlier `land`, which needs no prediction. Sent
//! while the board is in view, the mission (OFFBOARD after
//! its 1.2 s of setpoints) goes Explore → Align → Land without losing it. The take-off's 4 m
//! target is what the vehicle is climbing to when the mission takes over. The fallback at
//! [`LAND_AT_LATEST_S`] is for scenarios where the board is never seen in the climb (it landed
//! too in trials, after an Explore → Align → Explore detour).
//!
//! Every wait is bounded ([`DemoOptions::timeout`] for the whole flight) and both children are
//! killed on every exit path (a guard's `Drop`), the temporary directory removed.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use serde::Serialize;

use crate::autopilot::{builtin_scenario, BUILTIN_SCENARIOS, DEFAULT_SCENARIO};
use crate::scenario::{Scenario, Suite};

/// `land` is not sent below this height above the deck, m: the drone must be clear of it.
pub const LAND_MIN_HEIGHT_M: f64 = 0.5;
/// `land` is sent at the latest this long after the take-off command, s, target or not.
pub const LAND_AT_LATEST_S: f64 = 4.0;

/// The config the daemon's own bench config starts from (`--target landing-target`).
const SITL_TOML: &str = include_str!("../../config/sitl.toml");
/// The bench config with the rendered camera (`--target camera`, the default): `sitl.toml`
/// plus `[camera] source = "stream"`.
const SITL_CAMERA_TOML: &str = include_str!("../../config/sitl-camera.toml");

/// Where the daemon's target comes from in the demo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TargetPath {
    /// The mock renders the camera's frames and serves them over TCP (`--frames`); the daemon
    /// detects the tags with libapriltag and fits the board pose (`[camera] source = "stream"`,
    /// `landing_target = false`: the mock's LANDING_TARGET is ignored).
    #[default]
    Camera,
    /// The mock's LANDING_TARGET messages (the board pose from its geometric camera); no frames.
    LandingTarget,
}

impl std::str::FromStr for TargetPath {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "camera" => Ok(Self::Camera),
            "landing-target" => Ok(Self::LandingTarget),
            o => Err(format!("{o}: camera or landing-target")),
        }
    }
}

/// What to fly.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// A built-in suite to take the scenario from (`None`: the mock's built-in default).
    pub suite: Option<String>,
    /// The scenario's name (`None`: `deck-linear-1.0`).
    pub scenario: Option<String>,
    /// Seed of the mock's world.
    pub seed: u64,
    /// Take-off altitude, m.
    pub takeoff_alt_m: f64,
    /// Bound on the whole demo from the start of the processes.
    pub timeout: Duration,
    /// The `boatland` binary (`None`: next to this executable).
    pub boatland: Option<PathBuf>,
    /// Fly in this directory and keep it (`None`: a temporary directory, removed at the end).
    pub keep: Option<PathBuf>,
    /// The daemon's target path.
    pub target: TargetPath,
    /// Fly with MAVLink 2 signing: a new key (`signing.key` in the flight's directory, mode
    /// 0600) for both the mock (`--signing-key`) and the daemon (`link.signing_key_file`).
    pub signing: bool,
    /// More arguments for the mock (`boatland-sim faults`: its fault knobs).
    pub mock_args: Vec<String>,
    /// A fault done to the daemon's process in Land ([`ProcessFault`]).
    pub process_fault: Option<ProcessFault>,
    /// Without a touchdown this long after `land` was sent, the flight ends without one
    /// ([`run_flight`] reports it; [`run`] fails). `None`: until `timeout`.
    pub touchdown_window: Option<Duration>,
}

/// What [`ProcessFault`] does to the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProcessFaultKind {
    /// SIGKILL: the daemon is gone (systemd would restart it; here nobody does).
    Kill,
    /// SIGSTOP, then SIGCONT this many seconds later.
    Stop(f64),
}

/// A fault done to the daemon once, when its status shows Land at or below `at_height_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProcessFault {
    pub kind: ProcessFaultKind,
    pub at_height_m: f64,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            suite: None,
            scenario: None,
            seed: 1,
            takeoff_alt_m: 4.0,
            timeout: Duration::from_secs(120),
            boatland: None,
            keep: None,
            target: TargetPath::Camera,
            signing: false,
            mock_args: Vec::new(),
            process_fault: None,
            touchdown_window: None,
        }
    }
}

/// The touchdown report.
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// The mock's BOATLAND_TOUCHDOWN verdict (SPEC: on the deck, |vz| ≤ 1 m/s, tilt ≤ 25°, in time).
    pub success: bool,
    /// Horizontal distance from the board's origin at touchdown, m.
    pub landing_error_m: f64,
    /// Vertical speed relative to the deck at touchdown, m/s, positive down.
    pub touchdown_vz_mps: f64,
    /// The scenario's nominal boat speed, m/s.
    pub boat_speed_mps: f64,
    /// From the take-off command (or, for a scenario that starts in the air, from the start of
    /// the mission) to the touchdown, s (the mock's clock).
    pub flight_time_s: f64,
    /// Mission phases the daemon's status went through, in order.
    pub phases: Vec<String>,
    /// From the `land` command to the touchdown, s.
    pub land_to_touchdown_s: f64,
    /// From the take-off command to the `land` command, s.
    pub land_sent_after_takeoff_s: f64,
    /// Height above the deck when `land` was sent, m.
    pub land_sent_at_height_m: Option<f64>,
    /// The daemon's last boat-speed estimate before the touchdown, m/s.
    pub boat_speed_estimate_mps: Option<f64>,
    pub touchdown_tilt_deg: f64,
    pub on_deck: bool,
    /// The scenario starts in the air: no arm nor take-off, `land` at once.
    pub started_in_air: bool,
    pub scenario: String,
    pub seed: u64,
    /// The daemon's CPU time (user + system, /proc/PID/stat) from its start to the touchdown, s,
    /// and as % of one core over that time.
    pub daemon_cpu_s: Option<f64>,
    pub daemon_cpu_percent: Option<f64>,
    /// The daemon's peak resident set (VmHWM, /proc/PID/status), MB.
    pub daemon_peak_rss_mb: Option<f64>,
    /// The mock autopilot's CPU over its uptime, % of one core (its summary).
    pub mock_cpu_percent: Option<f64>,
    /// The control loop's period as the autopilot saw it: intervals between consecutive
    /// setpoints at the mock (its summary at the touchdown), ms.
    pub setpoint_interval_p50_ms: Option<f64>,
    pub setpoint_interval_p99_ms: Option<f64>,
    pub setpoint_interval_max_ms: Option<f64>,
    /// Setpoints the mock accepted up to the touchdown.
    pub setpoints: Option<u64>,
    /// The target path that flew: `camera` (rendered frames → TCP → libapriltag in the daemon)
    /// or `landing-target` (the mock's LANDING_TARGET).
    pub target_path: TargetPath,
    /// The mock's frame stream at the touchdown (captured, dropped, sent, ...), camera path only.
    pub frames: Option<serde_json::Value>,
    /// Flown with MAVLink 2 signing on both sides.
    pub signing: bool,
    /// Frames the mock's signed link rejected up to the touchdown: unsigned, and with a bad
    /// signature or timestamp (`None` without signing).
    pub mock_unsigned_rejected: Option<u64>,
    pub mock_bad_signature_rejected: Option<u64>,
}

/// CPU seconds (utime + stime) and peak RSS (VmHWM, MB) of a live process (Linux).
fn process_usage(pid: u32) -> (Option<f64>, Option<f64>) {
    use boatland::daemon::procfs;
    (procfs::cpu_seconds(Some(pid)), procfs::peak_rss_mb(Some(pid)))
}

impl DemoReport {
    /// A few human lines.
    pub fn text(&self) -> String {
        let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} ms"));
        format!(
            "scenario {} (seed {}), boat at {:.2} m/s, target from {}\n\
             phases: {}\n\
             {} at {} above the deck\n\
             touchdown: {} — error {:.4} m, vz {:.2} m/s, tilt {:.1}°, {}\n\
             flight {:.2} s, land → touchdown {:.2} s, boat speed estimate {}\n\
             daemon: CPU {} ({}), peak RSS {}; mock CPU {}\n\
             control loop on the link: {} setpoints, interval p50 {} / p99 {} / max {}\n",
            self.scenario,
            self.seed,
            self.boat_speed_mps,
            match self.target_path {
                TargetPath::Camera => "the rendered camera (frames over TCP, libapriltag in the daemon)",
                TargetPath::LandingTarget => "the mock's LANDING_TARGET",
            },
            self.phases.join(" → "),
            if self.started_in_air { "started in the air: land sent at once".to_string() } else { format!("land sent {:.2} s after the take-off command", self.land_sent_after_takeoff_s) },
            self.land_sent_at_height_m.map_or("?".into(), |h| format!("{h:.2} m")),
            if self.success { "SUCCESS" } else { "FAILED" },
            self.landing_error_m,
            self.touchdown_vz_mps,
            self.touchdown_tilt_deg,
            if self.on_deck { "on the deck" } else { "not on the deck" },
            self.flight_time_s,
            self.land_to_touchdown_s,
            self.boat_speed_estimate_mps.map_or("-".into(), |v| format!("{v:.2} m/s")),
            self.daemon_cpu_s.map_or("-".into(), |v| format!("{v:.2} s")),
            self.daemon_cpu_percent.map_or("-".into(), |v| format!("{v:.1} % of a core")),
            self.daemon_peak_rss_mb.map_or("-".into(), |v| format!("{v:.1} MB")),
            self.mock_cpu_percent.map_or("-".into(), |v| format!("{v:.1} %")),
            self.setpoints.map_or("-".into(), |v| v.to_string()),
            ms(self.setpoint_interval_p50_ms),
            ms(self.setpoint_interval_p99_ms),
            ms(self.setpoint_interval_max_ms),
        ) + &if self.signing {
            format!(
                "MAVLink 2 signing on both sides; the mock rejected {} unsigned and {} badly signed frames\n",
                self.mock_unsigned_rejected.map_or("?".into(), |v| v.to_string()),
                self.mock_bad_signature_rejected.map_or("?".into(), |v| v.to_string())
            )
        } else {
            String::new()
        }
    }
}

/// The scenario the mock flies for `suite`/`name` (the built-in default when both are `None`).
///
/// # Errors
/// An unknown suite or scenario.
pub fn scenario_for(suite: Option<&str>, suite_file: Option<&Path>, name: Option<&str>) -> anyhow::Result<Scenario> {
    let name = name.unwrap_or(DEFAULT_SCENARIO);
    let suite = match (suite, suite_file) {
        (_, Some(f)) => Suite::load(f)?,
        (Some(n), None) => Suite::builtin(n)?,
        (None, None) => match builtin_scenario(name) {
            Some(s) => return Ok(s),
            None => bail!("--scenario {name} needs --suite NAME (see `boatland-sim suites`; built in: {})", BUILTIN_SCENARIOS.join(", ")),
        },
    };
    let Some(s) = suite.scenarios.iter().find(|s| s.name == name) else {
        let names: Vec<_> = suite.scenarios.iter().map(|s| s.name.as_str()).collect();
        bail!("suite {} has no scenario '{name}' (it has: {})", suite.name, names.join(", "));
    };
    Ok(s.clone())
}

/// The `boatland` binary next to the current executable.
///
/// # Errors
/// When it is not there (build it: `cargo build --release --workspace`).
pub fn find_boatland() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the current executable")?;
    let dir = exe.parent().ok_or_else(|| anyhow!("{} has no parent directory", exe.display()))?;
    // Integration tests run from target/<profile>/deps; the binaries are one level up.
    for d in [dir, dir.parent().unwrap_or(dir)] {
        let p = d.join("boatland");
        if p.is_file() {
            return Ok(p);
        }
    }
    bail!("the daemon binary `boatland` is not next to {} (build it: cargo build --release --workspace)", exe.display())
}

/// Kills the children and removes the temporary directory on every exit path: `Drop` for
/// returns, errors and panics; a signal thread for SIGINT and SIGTERM sent to the demo.
struct Guard {
    children: Vec<(&'static str, Child)>,
    dir: PathBuf,
    /// Remove `dir` at the end (not with `--keep`).
    remove: bool,
    /// Live children's pids, for the signal thread; locked while a child is being reaped so that
    /// the thread never signals a reaped (reusable) pid.
    pids: Arc<Mutex<Vec<u32>>>,
}

impl Drop for Guard {
    fn drop(&mut self) {
        let mut pids = self.pids.lock().unwrap_or_else(|e| e.into_inner());
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        pids.clear();
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

impl Guard {
    fn new(dir: PathBuf, remove: bool) -> Self {
        let pids: Arc<Mutex<Vec<u32>>> = Arc::new(Mutex::new(Vec::new()));
        let (p, d) = (Arc::clone(&pids), dir.clone());
        std::thread::spawn(move || {
            let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
            rt.block_on(async {
                let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending::<()>().await } } => {}
                }
            });
            let pids = p.lock().unwrap_or_else(|e| e.into_inner());
            for pid in pids.iter() {
                let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).stderr(Stdio::null()).status();
            }
            if remove {
                let _ = std::fs::remove_dir_all(&d);
            }
            eprintln!("boatland-sim demo: interrupted; the mock autopilot and the daemon are stopped");
            std::process::exit(130);
        });
        Self { children: Vec::new(), dir, remove, pids }
    }

    fn add(&mut self, name: &'static str, child: Child) {
        self.pids.lock().unwrap_or_else(|e| e.into_inner()).push(child.id());
        self.children.push((name, child));
    }

    /// SIGTERM, then SIGKILL after `bound`.
    fn terminate(&mut self, which: &str, bound: Duration) {
        let Some((_, c)) = self.children.iter_mut().find(|(n, _)| *n == which) else { return };
        let mut pids = self.pids.lock().unwrap_or_else(|e| e.into_inner());
        let _ = Command::new("kill").args(["-TERM", &c.id().to_string()]).stderr(Stdio::null()).status();
        let t0 = Instant::now();
        while t0.elapsed() < bound && !matches!(c.try_wait(), Ok(Some(_))) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = c.kill();
        let _ = c.wait();
        let id = c.id();
        pids.retain(|p| *p != id);
    }

    fn daemon_log_tail(&self) -> String {
        let text = std::fs::read_to_string(self.dir.join("daemon.log")).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }
}

/// One connection to the daemon's control socket.
struct Conn(boatland::daemon::client::Client);

impl Conn {
    fn open(path: &Path, timeout: Duration) -> anyhow::Result<Self> {
        Ok(Self(boatland::daemon::client::Client::connect(path, timeout)?))
    }

    fn request(&mut self, line: &str) -> anyhow::Result<serde_json::Value> {
        self.0.request_line(line).with_context(|| format!("request {line}"))
    }

    /// A request that must succeed.
    fn command(&mut self, line: &str) -> anyhow::Result<()> {
        let r = self.request(line)?;
        if r["ok"] != true {
            bail!("{line} refused: {}", r["error"].as_str().unwrap_or(&r.to_string()));
        }
        Ok(())
    }

    /// [`Self::command`], sent again (up to [`COMMAND_TRIES`] in all) while the daemon reports
    /// that the autopilot did not answer: what an operator does on a lossy link (`boatland
    /// arm` gives up after its own four attempts; at 30 % loss each way that is 7 % of the time).
    fn command_retrying(&mut self, line: &str) -> anyhow::Result<()> {
        for attempt in 1..=COMMAND_TRIES {
            match self.command(line) {
                Err(e) if attempt < COMMAND_TRIES && e.to_string().contains("no answer") => continue,
                r => return r,
            }
        }
        unreachable!("the last attempt returns")
    }
}

/// How many times the demo sends `arm` / `takeoff` while the autopilot does not answer.
const COMMAND_TRIES: u32 = 3;

fn wait_line(rx: &mpsc::Receiver<String>, deadline: Instant, what: &str, f: impl Fn(&str) -> bool) -> anyhow::Result<String> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(l) if f(&l) => return Ok(l),
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Timeout) => bail!("timed out waiting for {what}"),
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("the mock autopilot exited before {what}"),
        }
    }
}

/// The daemon's config: `config/sitl.toml` (`frames: None`) or `config/sitl-camera.toml`
/// with its stream at `frames`, pointed at the mock's UDP `port`, with its files under `dir`.
pub fn daemon_config(port: u16, frames: Option<std::net::SocketAddr>, dir: &Path) -> anyhow::Result<String> {
    let mut v: toml::Table = match frames {
        None => SITL_TOML.parse().context("parsing the embedded config/sitl.toml")?,
        Some(_) => SITL_CAMERA_TOML.parse().context("parsing the embedded config/sitl-camera.toml")?,
    };
    fn section<'a>(v: &'a mut toml::Table, name: &str) -> anyhow::Result<&'a mut toml::Table> {
        v.entry(name).or_insert_with(|| toml::Value::Table(Default::default())).as_table_mut().ok_or_else(|| anyhow!("[{name}] is not a table"))
    }
    let d = |p: &str| toml::Value::String(dir.join(p).display().to_string());
    let link = section(&mut v, "link")?;
    link.insert("address".into(), toml::Value::String(format!("udpout:127.0.0.1:{port}")));
    link.insert("tlog_dir".into(), d("tlog"));
    section(&mut v, "socket")?.insert("path".into(), d("boatland.sock"));
    section(&mut v, "logs")?.insert("dir".into(), d("logs"));
    section(&mut v, "mission")?.insert("state_file".into(), d("mission.json"));
    if let Some(a) = frames {
        let camera = section(&mut v, "camera")?;
        camera.insert("source".into(), toml::Value::String("stream".into()));
        camera.insert("stream_address".into(), toml::Value::String(a.to_string()));
        camera.insert("landing_target".into(), toml::Value::Boolean(false));
    }
    Ok(toml::to_string(&v)?)
}

/// Flies the demo; see the module's documentation.
///
/// # Errors
/// A process that cannot start, a command refused, no touchdown within the time bound.
pub fn run(opts: &DemoOptions) -> anyhow::Result<DemoReport> {
    let f = run_flight(opts)?;
    f.report.ok_or_else(|| anyhow!("no touchdown within {:?} of `land`: last status {}", opts.touchdown_window, f.last_status))
}

/// A flight that may end without a touchdown ([`DemoOptions::touchdown_window`]).
#[derive(Debug, Clone, Serialize)]
pub struct Flight {
    /// The touchdown report, if the vehicle touched down.
    pub report: Option<DemoReport>,
    /// The mock's last summary line (mode, armed, positions, touchdown, fault counters).
    pub last_summary: serde_json::Value,
    /// The daemon's last status (before a SIGKILL, if one was done).
    pub last_status: serde_json::Value,
    /// Mission phases seen in the daemon's status.
    pub phases: Vec<String>,
    /// The process fault was done (its height reached in Land).
    pub process_fault_done: bool,
}

/// As [`run`], for a flight that may not touch down.
///
/// # Errors
/// A process that cannot start, a command refused, no touchdown within `timeout`.
pub fn run_flight(opts: &DemoOptions) -> anyhow::Result<Flight> {
    let scenario = scenario_for(opts.suite.as_deref(), None, opts.scenario.as_deref())?;
    let boatland = match &opts.boatland {
        Some(p) => p.clone(),
        None => find_boatland()?,
    };
    let t_start = Instant::now();
    let deadline = t_start + opts.timeout;
    let (dir, remove) = match &opts.keep {
        Some(d) => {
            if d.exists() {
                bail!("--keep {}: already exists (give a new directory)", d.display());
            }
            (d.clone(), false)
        }
        None => {
            let d = std::env::temp_dir().join(format!("boatland-demo-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            (d, true)
        }
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let dir = dir.canonicalize().with_context(|| format!("resolving {}", dir.display()))?;
    let mut guard = Guard::new(dir.clone(), remove);

    // The mock autopilot.
    let exe = std::env::current_exe().context("locating the current executable")?;
    let mut cmd = Command::new(&exe);
    cmd.args(["autopilot", "--listen", "udpin:127.0.0.1:0", "--stats-every", "0.2", "--seed", &opts.seed.to_string()]);
    let camera = opts.target == TargetPath::Camera;
    if camera {
        // A free loopback port, as for the UDP endpoint: the mock prints `frames ADDR` first.
        cmd.args(["--frames", "tcp:127.0.0.1:0"]);
    }
    if let Some(s) = &opts.suite {
        cmd.args(["--suite", s]);
    }
    if let Some(s) = &opts.scenario {
        cmd.args(["--scenario", s]);
    }
    cmd.args(&opts.mock_args);
    let key_file = dir.join("signing.key");
    if opts.signing {
        let key = boatland::link::SigningKey::generate().context("reading /dev/urandom")?;
        key.write_new(&key_file).with_context(|| format!("creating {}", key_file.display()))?;
        cmd.arg("--signing-key").arg(&key_file);
    }
    let mut mock = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(std::fs::File::create(dir.join("mock.log"))?))
        .spawn()
        .with_context(|| format!("starting the mock autopilot {}", exe.display()))?;
    let stdout = mock.stdout.take().expect("piped");
    guard.add("mock", mock);
    let (tx, lines) = mpsc::channel::<String>();
    let mut jsonl = (!remove).then(|| std::fs::File::create(dir.join("mock.jsonl"))).transpose()?;
    std::thread::spawn(move || {
        let mut r = BufReader::new(stdout);
        let mut line = String::new();
        while r.read_line(&mut line).is_ok_and(|n| n > 0) {
            if let Some(f) = jsonl.as_mut() {
                let _ = f.write_all(line.as_bytes());
            }
            if tx.send(line.trim_end().to_string()).is_err() {
                // The demo is done: keep draining so the mock never blocks on a full pipe.
                let _ = std::io::copy(&mut r.by_ref(), &mut std::io::sink());
                return;
            }
            line.clear();
        }
    });
    let frames_addr: Option<std::net::SocketAddr> = if camera {
        let l = wait_line(&lines, t_start + Duration::from_secs(10), "the mock's `frames` line", |l| l.starts_with("frames "))?;
        Some(l["frames ".len()..].trim().parse().with_context(|| format!("the mock's frame stream address in {l:?}"))?)
    } else {
        None
    };
    let listening = wait_line(&lines, t_start + Duration::from_secs(10), "the mock's `listening` line", |l| l.starts_with("listening "))?;
    let mock_boot = Instant::now();
    let addr: std::net::SocketAddr = listening["listening ".len()..]
        .trim()
        .parse()
        .with_context(|| format!("the mock's address in {listening:?}"))?;

    // The daemon.
    let config = dir.join("boatland.toml");
    let mut text = daemon_config(addr.port(), frames_addr, &dir)?;
    if opts.signing {
        let mut v: toml::Table = text.parse()?;
        if let Some(link) = v.get_mut("link").and_then(|l| l.as_table_mut()) {
            link.insert("signing_key_file".into(), toml::Value::String(key_file.display().to_string()));
        }
        text = toml::to_string(&v)?;
    }
    std::fs::write(&config, text)?;
    let socket = dir.join("boatland.sock");
    // Every start appends to one log (a restart after a SIGKILL, as systemd would do it).
    let log_path = dir.join("daemon.log");
    let spawn_daemon = || -> anyhow::Result<std::process::Child> {
        let log = std::fs::OpenOptions::new().create(true).append(true).open(&log_path)?;
        Command::new(&boatland)
            .args(["run", "--config"])
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(log))
            .spawn()
            .with_context(|| format!("starting the daemon {}", boatland.display()))
    };
    let daemon = spawn_daemon()?;
    let daemon_started = Instant::now();
    let daemon_pid = daemon.id();
    guard.add("daemon", daemon);
    let fail = |guard: &Guard, e: anyhow::Error| -> anyhow::Error { e.context(format!("daemon log (last lines):\n{}", guard.daemon_log_tail())) };

    let flown = fly(opts, &socket, &lines, mock_boot, deadline, &mut guard, &spawn_daemon);
    let flown = match flown {
        Ok(f) => f,
        Err(e) => return Err(fail(&guard, e)),
    };
    if flown.touchdown.is_null() {
        guard.terminate("daemon", Duration::from_secs(5));
        guard.terminate("mock", Duration::from_secs(5));
        return Ok(Flight {
            report: None,
            last_summary: flown.summary,
            last_status: flown.last_status,
            phases: flown.phases,
            process_fault_done: flown.process_fault_done,
        });
    }
    // Measured at the touchdown report, before the shutdown (the daemon is still our live child).
    // CPU: up to the touchdown; peak RSS: over the whole run (VmHWM only grows).
    let (_, daemon_peak_rss_mb) = process_usage(daemon_pid);
    let daemon_up_s = flown.touchdown_seen.duration_since(daemon_started).as_secs_f64();
    let daemon_cpu_s = flown.daemon_cpu_at_touchdown_s;
    guard.terminate("daemon", Duration::from_secs(5));
    guard.terminate("mock", Duration::from_secs(5));
    let td = flown.touchdown;
    let num = |k: &str| td[k].as_f64().ok_or_else(|| anyhow!("touchdown.{k} missing in {td}"));
    let t_td = num("time_s")?;
    let (last_summary, last_status, process_fault_done) = (flown.summary.clone(), flown.last_status.clone(), flown.process_fault_done);
    let report = DemoReport {
        success: flown.success,
        landing_error_m: num("error_m")?,
        touchdown_vz_mps: num("vz_rel_mps")?,
        boat_speed_mps: scenario.world.boat.motion.nominal_speed_mps(),
        flight_time_s: t_td - flown.takeoff_s,
        phases: flown.phases,
        land_to_touchdown_s: t_td - flown.land_s,
        land_sent_after_takeoff_s: flown.land_s - flown.takeoff_s,
        land_sent_at_height_m: flown.land_height_m,
        boat_speed_estimate_mps: flown.boat_speed_estimate_mps,
        touchdown_tilt_deg: num("tilt_deg")?,
        on_deck: td["on_deck"].as_bool().unwrap_or(false),
        started_in_air: flown.started_in_air,
        scenario: scenario.name,
        seed: opts.seed,
        daemon_cpu_s,
        daemon_cpu_percent: daemon_cpu_s.map(|c| 100.0 * c / daemon_up_s.max(1e-6)),
        daemon_peak_rss_mb,
        mock_cpu_percent: flown.summary["cpu_percent"].as_f64(),
        setpoint_interval_p50_ms: flown.summary["setpoint_interval_p50_ms"].as_f64(),
        setpoint_interval_p99_ms: flown.summary["setpoint_interval_p99_ms"].as_f64(),
        setpoint_interval_max_ms: flown.summary["setpoint_interval_max_ms"].as_f64(),
        setpoints: flown.summary["setpoints"].as_u64(),
        target_path: opts.target,
        frames: (!flown.summary["frames"].is_null()).then(|| flown.summary["frames"].clone()),
        signing: opts.signing,
        mock_unsigned_rejected: opts.signing.then(|| flown.summary["unsigned_rejected"].as_u64()).flatten(),
        mock_bad_signature_rejected: opts.signing.then(|| flown.summary["bad_signature_rejected"].as_u64()).flatten(),
    };
    let phases = report.phases.clone();
    Ok(Flight { report: Some(report), last_summary, last_status, phases, process_fault_done })
}

struct Flown {
    touchdown: serde_json::Value,
    /// The mock's summary line that carried the touchdown, and when it was read.
    summary: serde_json::Value,
    touchdown_seen: Instant,
    /// The daemon's CPU seconds when the touchdown was read.
    daemon_cpu_at_touchdown_s: Option<f64>,
    success: bool,
    phases: Vec<String>,
    /// On the mock's clock (s since its `listening` line), as the touchdown's `time_s`.
    takeoff_s: f64,
    land_s: f64,
    land_height_m: Option<f64>,
    boat_speed_estimate_mps: Option<f64>,
    started_in_air: bool,
    /// The daemon's last status seen.
    last_status: serde_json::Value,
    process_fault_done: bool,
}

/// After a SIGKILL the daemon is started again this much later, as systemd does it
/// (`Restart=on-failure`, `RestartSec=2` in systemd/boatland.service).
pub const RESTART_AFTER_KILL: Duration = Duration::from_secs(2);

/// Does `fault` to process `pid`; for a stop, sleeps through it (draining the mock's lines into
/// `last`) and continues it.
fn do_process_fault(fault: ProcessFaultKind, pid: u32, lines: &mpsc::Receiver<String>, last: &mut serde_json::Value) {
    let signal = |sig: &str| {
        let _ = Command::new("kill").args([sig, &pid.to_string()]).status();
    };
    match fault {
        ProcessFaultKind::Kill => signal("-KILL"),
        ProcessFaultKind::Stop(s) => {
            signal("-STOP");
            let until = Instant::now() + Duration::from_secs_f64(s);
            while Instant::now() < until {
                while let Ok(l) = lines.try_recv() {
                    if let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) {
                        *last = v;
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            signal("-CONT");
        }
    }
}

fn fly(
    opts: &DemoOptions,
    socket: &Path,
    lines: &mpsc::Receiver<String>,
    mock_boot: Instant,
    deadline: Instant,
    guard: &mut Guard,
    spawn_daemon: &dyn Fn() -> anyhow::Result<std::process::Child>,
) -> anyhow::Result<Flown> {
    let step = Duration::from_millis(100);
    let alive = |guard: &mut Guard| -> anyhow::Result<()> {
        for (name, c) in &mut guard.children {
            if let Ok(Some(s)) = c.try_wait() {
                bail!("the {name} exited early ({s})");
            }
        }
        Ok(())
    };
    while !boatland::daemon::client::listening(socket) {
        alive(guard)?;
        if Instant::now() > deadline.min(Instant::now() + Duration::from_secs(10)) {
            bail!("the daemon did not create its socket {}", socket.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut conn = Conn::open(socket, Duration::from_secs(15))?;
    let status = |conn: &mut Conn| -> anyhow::Result<serde_json::Value> {
        let r = conn.request(r#"{"cmd":"status"}"#)?;
        Ok(r["status"].clone())
    };
    // The link up and the vehicle on the deck, ready. No height yet: on the ground PX4's range
    // reads 0 cm, below its minimum (AUTOPILOTS.md), and so does the mock's.
    let ready_by = Instant::now() + Duration::from_secs(15);
    loop {
        alive(guard)?;
        let s = status(&mut conn)?;
        if s["link"]["status"] == "up" && s["armed"].is_boolean() && s["landed_state"].is_string() {
            break;
        }
        if Instant::now() > ready_by.min(deadline) {
            bail!("the daemon never saw the autopilot: {s}");
        }
        std::thread::sleep(step);
    }
    let mut phases: Vec<String> = Vec::new();
    let note = |s: &serde_json::Value, phases: &mut Vec<String>| {
        if let Some(p) = s["phase"].as_str() {
            if phases.last().map(String::as_str) != Some(p) {
                phases.push(p.to_string());
            }
        }
    };
    let clock = |t: Instant| t.duration_since(mock_boot).as_secs_f64();

    let in_air = status(&mut conn)?["landed_state"] == "in_air";
    let takeoff_at = Instant::now();
    if !in_air {
        conn.command_retrying(r#"{"cmd":"arm"}"#)?;
        conn.command_retrying(&format!(r#"{{"cmd":"takeoff","alt_m":{}}}"#, opts.takeoff_alt_m))?;
    }
    let takeoff_s = clock(takeoff_at);

    // Take-off: send `land` once airborne, clear of the deck, with the board in view (see the
    // module's documentation), or at the latest LAND_AT_LATEST_S after the take-off command.
    let land_height_m;
    loop {
        alive(guard)?;
        let s = status(&mut conn)?;
        note(&s, &mut phases);
        let h = s["height_m"].as_f64();
        let airborne = (s["landed_state"] == "takeoff" || s["landed_state"] == "in_air") && h.is_some_and(|h| h >= LAND_MIN_HEIGHT_M);
        if (airborne && s["target_valid"] == true) || takeoff_at.elapsed().as_secs_f64() >= LAND_AT_LATEST_S {
            land_height_m = h;
            break;
        }
        if Instant::now() > deadline {
            bail!("timed out in the take-off: {s}");
        }
        std::thread::sleep(step);
    }
    // The reply comes once OFFBOARD is engaged: on its own connection, while this one polls.
    let land_at = Instant::now();
    let land_s = clock(land_at);
    let sock = socket.to_path_buf();
    let land = std::thread::spawn(move || -> anyhow::Result<()> { Conn::open(&sock, Duration::from_secs(15))?.command(r#"{"cmd":"land"}"#) });
    let mut land = Some(land);
    let mut boat_speed_estimate_mps = None;
    let mut daemon_pid = guard.children.iter().find(|(n, _)| *n == "daemon").map(|(_, c)| c.id());
    let mut last_status = serde_json::Value::Null;
    let mut last_summary = serde_json::Value::Null;
    let mut pending_fault = opts.process_fault;
    // The daemon is down (SIGKILLed, not restarted yet); it was killed once; when.
    let mut daemon_killed = false;
    let mut was_killed = false;
    let mut killed_at: Option<Instant> = None;
    let (summary, touchdown_seen, daemon_cpu_at_touchdown_s) = loop {
        if land.as_ref().is_some_and(|h| h.is_finished()) {
            let done = land.take().unwrap().join().map_err(|_| anyhow!("the land request panicked"))?;
            if !was_killed {
                done?;
            }
        }
        if killed_at.is_some_and(|t| t.elapsed() >= RESTART_AFTER_KILL) {
            // systemd's `Restart=on-failure` with `RestartSec=2` (systemd/boatland.service).
            let child = spawn_daemon()?;
            daemon_pid = Some(child.id());
            guard.add("daemon", child);
            killed_at = None;
            let up_by = Instant::now() + Duration::from_secs(10);
            while !boatland::daemon::client::listening(socket) {
                alive(guard)?;
                if Instant::now() > up_by.min(deadline) {
                    bail!("the restarted daemon did not create its socket {}", socket.display());
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            conn = Conn::open(socket, Duration::from_secs(15))?;
            daemon_killed = false;
        }
        if !daemon_killed {
            let s = status(&mut conn)?;
            note(&s, &mut phases);
            if let Some(v) = s["boat_speed_mps"].as_f64() {
                boat_speed_estimate_mps = Some(v);
            }
            last_status = s;
        }
        let mut found = None;
        while let Ok(l) = lines.try_recv() {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) {
                if !v["touchdown"].is_null() {
                    found = Some(v.clone());
                }
                last_summary = v;
            }
        }
        if let Some(v) = found {
            break (v, Instant::now(), daemon_pid.and_then(|p| process_usage(p).0));
        }
        if let (Some(f), Some(pid)) = (pending_fault, daemon_pid) {
            let low = last_status["height_m"].as_f64().is_some_and(|h| h <= f.at_height_m);
            if last_status["phase"] == "land" && low {
                do_process_fault(f.kind, pid, lines, &mut last_summary);
                pending_fault = None;
                if f.kind == ProcessFaultKind::Kill {
                    daemon_killed = true;
                    was_killed = true;
                    killed_at = Some(Instant::now());
                    // Reap it, so that `alive` does not count the kill as an early exit.
                    guard.children.retain_mut(|(n, c)| {
                        if *n == "daemon" {
                            let _ = c.wait();
                        }
                        *n != "daemon"
                    });
                    guard.pids.lock().unwrap_or_else(|e| e.into_inner()).retain(|p| *p != pid);
                }
            }
        }
        alive(guard)?;
        if opts.touchdown_window.is_some_and(|w| land_at.elapsed() > w) {
            // No touchdown in the window: the flight ends here, without one.
            break (last_summary.clone(), Instant::now(), None);
        }
        if Instant::now() > deadline {
            bail!("no touchdown within {:?}: last status {last_status}", opts.timeout);
        }
        std::thread::sleep(step);
    };
    let touched_down = !summary["touchdown"].is_null();
    // A few more polls for the phases after the touchdown (Touchdown, then Idle once disarmed).
    let until = (Instant::now() + Duration::from_secs(3)).min(deadline);
    while touched_down && !daemon_killed && Instant::now() < until {
        let s = status(&mut conn)?;
        note(&s, &mut phases);
        if s["phase"] == "idle" && phases.iter().any(|p| p == "touchdown") {
            break;
        }
        std::thread::sleep(step);
    }
    if let Some(h) = land {
        if h.is_finished() {
            let done = h.join().map_err(|_| anyhow!("the land request panicked"))?;
            if !was_killed {
                done?;
            }
        }
    }
    Ok(Flown {
        success: summary["touchdown_success"].as_bool().unwrap_or(false),
        touchdown: summary["touchdown"].clone(),
        summary: summary.clone(),
        touchdown_seen,
        daemon_cpu_at_touchdown_s,
        phases,
        takeoff_s,
        land_s,
        land_height_m,
        boat_speed_estimate_mps,
        started_in_air: in_air,
        last_status,
        process_fault_done: opts.process_fault.is_some() && pending_fault.is_none(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland::daemon::config::{CameraSection, CameraSourceKind};
    use boatland::daemon::DaemonConfig;

    #[test]
    fn the_camera_config_agrees_with_the_daemon_default_and_the_demo_points_it_at_the_mock() {
        // config/sitl-camera.toml (embedded) and the daemon's default stream address agree.
        let bench = DaemonConfig::from_toml_str(SITL_CAMERA_TOML, "config/sitl-camera.toml").unwrap();
        assert_eq!(bench.camera.source, CameraSourceKind::Stream);
        assert_eq!(bench.camera.stream_address, CameraSection::default().stream_address);
        assert!(!bench.camera.landing_target);
        // The demo's config: the mock's free port, LANDING_TARGET unused by the daemon.
        let dir = std::env::temp_dir();
        let frames: std::net::SocketAddr = "127.0.0.1:40123".parse().unwrap();
        let c = DaemonConfig::from_toml_str(&daemon_config(14555, Some(frames), &dir).unwrap(), "demo").unwrap();
        assert_eq!((c.camera.source, c.camera.stream_address.as_str(), c.camera.landing_target), (CameraSourceKind::Stream, "127.0.0.1:40123", false));
        assert_eq!(c.camera.detector.decimation, bench.camera.detector.decimation);
        // --target landing-target: no camera.
        let c = DaemonConfig::from_toml_str(&daemon_config(14555, None, &dir).unwrap(), "demo").unwrap();
        assert_eq!(c.camera.source, CameraSourceKind::None);
    }
}
