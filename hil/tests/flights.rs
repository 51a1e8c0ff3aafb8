//! End-to-end flights: the daemon (`boatland run`) and the mock PX4 autopilot
//! (`boatland-sim autopilot`) as real processes, real UDP on loopback between them, driven through
//! the `boatland` CLI as an operator would, judged by what the mock measured (its JSON summary
//! lines: mode, arming, the true drone and deck positions, BOATLAND_TOUCHDOWN).
//!
//! Here, in `hil/`, because both binaries must be reachable: cargo gives this package's tests
//! `boatland-sim` (`CARGO_BIN_EXE_boatland-sim`), and the daemon `boatland` is taken from the
//! same target directory. `cargo test --release --workspace` (`make test`) builds both; with
//! `cargo test -p boatland-hil --test flights` alone, build the daemon first
//! (`cargo build --release --bin boatland`): the tests fail with that message otherwise.
//!
//! Every flight is real time: each wait is bounded, and a flight's processes are killed when it
//! ends, however it ends (the `Drop` of [`Mock`] and [`Daemon`], which panics unwind through).
//! The flights are independent (own ports, sockets and directories) and run concurrently under
//! cargo's test threads (35 s for the file on 2 cores, measured). The moving-boat landing with
//! `land` sent in the climb (1 m/s) is `demo.rs`; here it is sent after the full take-off.
//!
//! The target path ([`Target`]): the flights that land or align (static deck, abort in Align,
//! full take-off on the moving boat) fly the rendered camera, as the demo does: the mock serves
//! frames on a free loopback port (`--frames tcp:127.0.0.1:0`) and the daemon detects the tags
//! (config/sitl-camera.toml). The two link-loss flights (daemon SIGKILL, mock killed) keep the
//! mock's LANDING_TARGET: they are about the link and time its failsafes to within 0.1–0.5 s,
//! the target path plays no part in them, and every camera flight costs the machine a detector
//! (~35 % of a core at 30 fps, measured in the demo) plus the mock's renderer (~4 ms per frame,
//! ~12 %): three camera flights at once already ask for about 1.4 of the 2 cores, five would
//! ask for more than the machine has and make those timings depend on the load.

mod autopilot_common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// The daemon's target path in a flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Target {
    /// The mock renders frames and serves them over TCP; the daemon detects the tags.
    Camera,
    /// The mock's LANDING_TARGET messages.
    LandingTarget,
}

/// The longest any single wait of these tests may take.
const BOUND: Duration = Duration::from_secs(30);
/// The mock's summary period, s (the resolution of what the tests see of the vehicle).
const STATS_EVERY_S: f64 = 0.1;

fn boatland() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim")).with_file_name("boatland");
    assert!(
        p.is_file(),
        "the daemon binary {} is missing: build it first (cargo build --release --bin boatland, or \
         cargo test --release --workspace, which builds it)",
        p.display()
    );
    p
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("boatland-flight-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The mock autopilot process; killed when dropped.
struct Mock {
    child: Child,
    port: u16,
    /// Its rendered camera's frame stream (`--frames`), when it serves one.
    frames: Option<std::net::SocketAddr>,
    lines: mpsc::Receiver<String>,
    last: Option<Value>,
    /// Every summary seen, with the instant it was read.
    history: Vec<(Instant, Value)>,
}

impl Mock {
    /// `boatland-sim autopilot --listen udpin:127.0.0.1:PORT` (0: the kernel picks), with
    /// `--frames tcp:127.0.0.1:0` for [`Target::Camera`].
    fn spawn(port: u16, scenario: &str, seed: u64, target: Target) -> Mock {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_boatland-sim"));
        cmd.args(["autopilot", "--listen", &format!("udpin:127.0.0.1:{port}"), "--scenario", scenario])
            .args(["--seed", &seed.to_string(), "--stats-every", &STATS_EVERY_S.to_string()]);
        if target == Target::Camera {
            cmd.args(["--frames", "tcp:127.0.0.1:0"]);
        }
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawning boatland-sim autopilot");
        let lines = autopilot_common::stdout_lines(&mut child);
        let mut first = lines.recv_timeout(BOUND).expect("the mock prints `listening ADDRESS`");
        let mut frames = None;
        if target == Target::Camera {
            // `frames ADDRESS` comes first.
            frames = Some(first.strip_prefix("frames ").and_then(|a| a.parse().ok()).unwrap_or_else(|| panic!("{first:?}")));
            first = lines.recv_timeout(BOUND).expect("the mock prints `listening ADDRESS`");
        }
        let addr: std::net::SocketAddr = first.strip_prefix("listening ").and_then(|a| a.parse().ok()).unwrap_or_else(|| panic!("{first:?}"));
        Mock { child, port: addr.port(), frames, lines, last: None, history: Vec::new() }
    }

    /// The newest summary (reads whatever has arrived).
    fn latest(&mut self) -> Value {
        while let Ok(l) = self.lines.try_recv() {
            if let Ok(v) = serde_json::from_str::<Value>(&l) {
                self.history.push((Instant::now(), v.clone()));
                self.last = Some(v);
            }
        }
        self.last.clone().unwrap_or(Value::Null)
    }

    /// Waits (bounded by `limit`) for a summary that satisfies `f`; returns it and when it came.
    fn wait(&mut self, what: &str, limit: Duration, f: impl Fn(&Value) -> bool) -> (Instant, Value) {
        let t0 = Instant::now();
        loop {
            let left = limit.saturating_sub(t0.elapsed());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    let Ok(v) = serde_json::from_str::<Value>(&l) else { continue };
                    let now = Instant::now();
                    self.history.push((now, v.clone()));
                    self.last = Some(v.clone());
                    if f(&v) {
                        return (now, v);
                    }
                }
                Err(_) => panic!("mock: timed out after {limit:?} waiting for {what}; last summary {:?}", self.last),
            }
        }
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Mock {
    fn drop(&mut self) {
        self.kill();
    }
}

/// `boatland run` with the demo's config (config/sitl-camera.toml pointed at the mock's frame
/// stream, or config/sitl.toml for LANDING_TARGET); killed and its directory removed when dropped
/// (kept when the test failed).
struct Daemon {
    child: Child,
    dir: PathBuf,
    socket: PathBuf,
}

impl Daemon {
    fn spawn(tag: &str, mock: &Mock) -> Daemon {
        Self::spawn_edited(tag, mock, |c| c)
    }

    /// As [`Daemon::spawn`], with the config text passed through `edit` first.
    fn spawn_edited(tag: &str, mock: &Mock, edit: impl FnOnce(String) -> String) -> Daemon {
        let dir = temp_dir(tag);
        let config = dir.join("boatland.toml");
        std::fs::write(&config, edit(boatland_hil::demo::daemon_config(mock.port, mock.frames, &dir).unwrap())).unwrap();
        let child = Command::new(boatland())
            .args(["run", "--config"])
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(std::fs::File::create(dir.join("daemon.log")).unwrap()))
            .spawn()
            .expect("spawning boatland run");
        let d = Daemon { child, socket: dir.join("boatland.sock"), dir };
        let t0 = Instant::now();
        while !boatland::daemon::client::listening(&d.socket) {
            assert!(t0.elapsed() < BOUND, "the daemon did not create its socket: {}", d.log());
            std::thread::sleep(Duration::from_millis(20));
        }
        d
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("daemon.log")).unwrap_or_default()
    }

    /// The CLI: (exit code, stdout, stderr).
    fn cli(&self, args: &[&str]) -> (i32, String, String) {
        cli(&self.socket, args)
    }

    /// The CLI, which must succeed; its stdout.
    fn ok(&self, args: &[&str]) -> String {
        let (code, out, err) = self.cli(args);
        assert_eq!(code, 0, "boatland {args:?}: {err}\ndaemon log:\n{}", self.log());
        out
    }

    fn status(&self) -> Value {
        let out = self.ok(&["status", "--json"]);
        let reply: Value = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("status --json is not JSON ({e}): {out}"));
        assert_eq!(reply["ok"], true, "{reply}");
        reply["status"].clone()
    }

    /// Polls `status` until `f` holds (bounded by `limit`).
    fn wait_status(&self, what: &str, limit: Duration, f: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            let s = self.status();
            if f(&s) {
                return s;
            }
            assert!(t0.elapsed() < limit, "status: timed out after {limit:?} waiting for {what}: {s}\ndaemon log:\n{}", self.log());
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    fn kill(&mut self) {
        let _ = self.child.kill(); // SIGKILL
        let _ = self.child.wait();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.kill();
        // A failed flight keeps its files (config, log, controller CSV, tlog) for the post-mortem.
        if std::thread::panicking() {
            eprintln!("the daemon's files kept in {}", self.dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn cli(socket: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(boatland()).args(args).arg("--socket").arg(socket).arg("--timeout").arg("15").output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn v3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

/// Height of the drone's centre above the board origin, m (NED z is down).
fn height(s: &Value) -> f64 {
    v3(&s["deck_ned_m"])[2] - v3(&s["drone_ned_m"])[2]
}

/// Starts a mock on the deck and a daemon on it, waits for the link, arms, takes off to 4 m and
/// sends `land` once the climbing drone has the board in view (the demo's rule,
/// `boatland_hil::demo`), or at the latest 4 s after the take-off command.
fn take_off_and_land(tag: &str, scenario: &str, seed: u64, target: Target) -> (Mock, Daemon) {
    let mut mock = Mock::spawn(0, scenario, seed, target);
    let daemon = Daemon::spawn(tag, &mock);
    daemon.wait_status("the link up and the vehicle's state", BOUND, |s| s["link"]["status"] == "up" && s["landed_state"] == "on_ground");
    assert_eq!(daemon.ok(&["arm"]).trim(), "arm: accepted");
    let reply = daemon.ok(&["takeoff", "--alt", "4"]);
    assert!(reply.starts_with("takeoff to 4 m: accepted; climbing ("), "{reply}");
    let t0 = Instant::now();
    daemon.wait_status("airborne with the board in view", BOUND, |s| {
        let airborne = (s["landed_state"] == "takeoff" || s["landed_state"] == "in_air") && s["height_m"].as_f64().is_some_and(|h| h >= 0.5);
        (airborne && s["target_valid"] == true) || t0.elapsed() >= Duration::from_secs(4)
    });
    assert_eq!(daemon.ok(&["land"]).trim(), "landing mission started (OFFBOARD engaged)");
    mock.wait("the mock in OFFBOARD once `land` has returned", Duration::from_secs(1), |m| m["mode"] == "OFFBOARD");
    (mock, daemon)
}

#[test]
fn lands_on_a_static_boat() {
    let t0 = Instant::now();
    let (mut mock, daemon) = take_off_and_land("static", "deck-static", 1, Target::Camera);
    let mut phases: Vec<String> = Vec::new();
    let (_, summary) = {
        let deadline = Instant::now() + Duration::from_secs(40);
        loop {
            let s = daemon.status();
            if let Some(p) = s["phase"].as_str() {
                if phases.last().map(String::as_str) != Some(p) {
                    phases.push(p.to_string());
                }
            }
            let m = mock.latest();
            if !m["touchdown"].is_null() {
                break (Instant::now(), m);
            }
            assert!(Instant::now() < deadline, "no touchdown in 40 s: status {s}\nmock {m}\n{}", daemon.log());
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let td = &summary["touchdown"];
    eprintln!("static boat: touchdown {td}, phases {phases:?}, wall {:.1} s", t0.elapsed().as_secs_f64());
    assert_eq!(summary["touchdown_success"], true, "BOATLAND_TOUCHDOWN says failure: {summary}");
    assert_eq!(td["on_deck"], true, "{td}");
    // Issue 4's acceptance figure was 10 cm on a kinder world. The drone flies PX4 SIH's biased
    // velocity estimate, which swings with the descent, under the floor's gusts: `px4-flights`'
    // still deck lands 0.065 m off on average in `eval`, 0.13 m at worst in 20 runs (1 m/s: 0.20), and this
    // flight, with four others flying concurrently on 2 cores, landed 25 cm off once. The
    // bound is the success radius.
    let error = td["error_m"].as_f64().unwrap();
    assert!(error < 0.30, "landing error {error} m: {td}");
    assert!(td["vz_rel_mps"].as_f64().unwrap().abs() <= 1.0, "{td}");
    // Explore may last less than a status poll: the board is in view when `land` is sent.
    for p in ["align", "land"] {
        assert!(phases.iter().any(|x| x == p), "phase {p} missing: {phases:?}");
    }
    // The daemon disarms at touchdown (or PX4's auto-disarm does, 2 s after its land detector).
    let s = daemon.wait_status("disarmed", Duration::from_secs(10), |s| s["armed"] == false && s["offboard"] == "off");
    assert_eq!(s["phase"], "touchdown", "{s}");
    mock.wait("the mock disarmed", Duration::from_secs(5), |m| m["armed"] == false);
}

#[test]
fn abort_during_align_holds_the_vehicle() {
    let (mut mock, daemon) = take_off_and_land("abort", "deck-static", 2, Target::Camera);
    daemon.wait_status("phase align", BOUND, |s| s["phase"] == "align");
    let out = daemon.ok(&["abort"]);
    assert_eq!(out.trim(), "landing mission stopped; the vehicle is in Hold (AUTO.LOITER)");
    let (_, at_abort) = mock.wait("the mock in Hold", Duration::from_secs(2), |m| m["mode"] == "AUTO.LOITER");
    let s = daemon.wait_status("phase abort, stream stopped", Duration::from_secs(3), |s| s["phase"] == "abort" && s["offboard"] == "off");
    assert_eq!(s["mode"], "AUTO.LOITER", "{s}");
    assert_eq!(s["armed"], true, "{s}");
    // Hold for 3 s: the mock stays in Hold, armed and airborne, holds the height it had and its
    // position. Bounds: Land would have descended > 1 m in those 3 s from ~3 m (its tanh
    // descent); Hold brakes from the velocity and acceleration it had (PX4's jerk-limited
    // trajectory: here the end of the take-off's climb) and then holds (measured 0.11 m below),
    // so 0.3 m separates the two with margin; horizontally PX4's hold brakes and holds while
    // gusts of up to 2 m/s push it (measured ≤ 0.48 m): decimetres, not the metres a drifting
    // vehicle would cover.
    let (h0, p0) = (height(&at_abort), v3(&at_abort["drone_ned_m"]));
    let until = Instant::now() + Duration::from_secs(3);
    let mut worst_drop: f64 = 0.0;
    let mut worst_xy: f64 = 0.0;
    while Instant::now() < until {
        let (_, m) = mock.wait("a summary", Duration::from_secs(2), |_| true);
        assert_eq!(m["mode"], "AUTO.LOITER", "{m}");
        assert_eq!(m["armed"], true, "{m}");
        assert!(m["touchdown"].is_null(), "touched down in Hold: {m}");
        let p = v3(&m["drone_ned_m"]);
        worst_drop = worst_drop.max(h0 - height(&m));
        worst_xy = worst_xy.max((p[0] - p0[0]).hypot(p[1] - p0[1]));
    }
    eprintln!("abort in align at {h0:.2} m: lowest {worst_drop:.3} m below, furthest {worst_xy:.3} m away in 3 s of Hold");
    assert!(h0 > 0.5, "aborted at {h0} m above the deck");
    assert!(worst_drop < 0.3, "the vehicle descended {worst_drop} m in Hold");
    assert!(worst_xy < 1.0, "the vehicle drifted {worst_xy} m in Hold");
    let s = daemon.status();
    assert_eq!((s["phase"].as_str(), s["offboard"].as_str()), (Some("abort"), Some("off")), "{s}");
}

#[test]
fn daemon_killed_mid_flight_leaves_the_mock_failsafe_to_act() {
    let (mut mock, mut daemon) = take_off_and_land("sigkill", "deck-linear-1.0", 3, Target::LandingTarget);
    let s = daemon.wait_status("phase align or land", BOUND, |s| s["phase"] == "align" || s["phase"] == "land");
    // On connect the daemon set PX4's offboard-loss action to Hold (`link.offboard_loss_action`,
    // default) and read it back: the mock's default, Return (PX4's 0 without RC), is replaced.
    assert_eq!(s["failsafe"], "COM_OBL_RC_ACT = 5 (hold), COM_OF_LOSS_T = 0.5 s, set and read back", "{s}");
    let (_, m) = mock.wait("the mock's failsafe is Hold", Duration::from_secs(2), |m| m["offboard_loss_action"] == "hold");
    assert!(m["param_sets"].as_u64().is_some_and(|n| n >= 1), "{m}");
    let killed = Instant::now();
    daemon.kill();
    // PX4: after COM_OF_LOSS_T without setpoints it leaves OFFBOARD for its failsafe: both set
    // by the daemon on connect (0.5 s, link.offboard_loss_timeout_s; Hold).
    let (seen, m) = mock.wait("the offboard-loss failsafe", Duration::from_secs(5), |m| m["mode"] != "OFFBOARD");
    let after = seen.duration_since(killed).as_secs_f64();
    eprintln!("daemon killed: the mock switched to {} {after:.2} s later", m["mode"]);
    assert_eq!(m["mode"], "AUTO.LOITER", "{m}");
    assert_eq!(m["armed"], true, "{m}");
    // Not before the loss time (less the 50 ms between setpoints: the last one may have left just
    // before the kill), and within it plus the summary period and scheduling slack.
    let loss_t = 0.5;
    assert!(after >= loss_t - 0.06, "failsafe after {after} s, before COM_OF_LOSS_T");
    assert!(after <= loss_t + STATS_EVERY_S + 0.5, "failsafe only after {after} s");
    let still_offboard = mock.history.iter().filter(|(t, v)| *t > killed && v["mode"] == "OFFBOARD").count();
    assert!(still_offboard > 0, "the mock left OFFBOARD at once, not after the loss time");
    // Hold stays where the failsafe began (RTL, the old default, flew towards the launch point
    // at up to 5 m/s, with the boat gone): it brakes from the velocity it had (it was following
    // the boat) and pulls back at MPC_XY_P 0.95/s through the drone's ~0.6 s velocity lag, so
    // it stops within about v0 · (1/0.95 + 0.6) s (1.73 m measured from ~1 m/s), plus 0.5 m for
    // gusts of up to 2 m/s; armed and airborne.
    let p0 = v3(&m["drone_ned_m"]);
    let v = v3(&m["drone_velocity_ned_mps"]);
    let bound = v[0].hypot(v[1]) * (1.0 / 0.95 + 0.6) + 0.5;
    let until = Instant::now() + Duration::from_secs(3);
    let mut worst_xy: f64 = 0.0;
    while Instant::now() < until {
        let (_, m) = mock.wait("a summary", Duration::from_secs(2), |_| true);
        assert_eq!(m["mode"], "AUTO.LOITER", "{m}");
        assert!(m["touchdown"].is_null(), "touched down in Hold: {m}");
        let p = v3(&m["drone_ned_m"]);
        worst_xy = worst_xy.max((p[0] - p0[0]).hypot(p[1] - p0[1]));
    }
    eprintln!("Hold after the kill: furthest {worst_xy:.3} m from where it began in 3 s (bound {bound:.2} m)");
    assert!(worst_xy < bound, "the vehicle went {worst_xy} m in Hold (bound {bound} m)");
}

#[test]
fn mock_killed_mid_flight_daemon_notices_and_recovers() {
    let (mut mock, mut daemon) = take_off_and_land("mockkill", "deck-linear-1.0", 4, Target::LandingTarget);
    daemon.wait_status("phase align or land", BOUND, |s| s["phase"] == "align" || s["phase"] == "land");
    let port = mock.port;
    let killed = Instant::now();
    mock.kill();
    // link.link_loss_timeout_s is 3 s in config/sitl.toml: lost, the mission stopped, the stream off.
    let s = daemon.wait_status("link lost, mission stopped", Duration::from_secs(8), |s| s["link"]["status"] == "lost" && s["phase"] == "abort" && s["offboard"] == "off");
    let noticed = killed.elapsed().as_secs_f64();
    eprintln!("mock killed: the daemon reported the link lost {noticed:.2} s later");
    // The timeout runs from the last heartbeat (1 Hz), up to 1 s before the kill.
    assert!(noticed >= 2.0, "link lost after {noticed} s, before the 3 s link-loss timeout from the last heartbeat");
    assert!(s["last_error"].as_str().is_some_and(|e| e.contains("link to the autopilot lost")), "{s}");
    assert!(daemon.running(), "the daemon exited after the link loss: {}", daemon.log());
    let (code, _, err) = daemon.cli(&["arm"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("the link to the autopilot is lost"), "{err}");
    std::thread::sleep(Duration::from_millis(500));
    assert!(daemon.running(), "the daemon exited: {}", daemon.log());

    // A new mock on the same port (a rebooted autopilot): the daemon hears it, asks its streams
    // again, shows its state, and commands work again.
    let mut mock2 = Mock::spawn(port, "deck-static", 5, Target::LandingTarget);
    assert_eq!(mock2.port, port);
    let s = daemon.wait_status("link up again", BOUND, |s| {
        // No height on the ground: the range reads 0 cm there, below its minimum, as on PX4.
        s["link"]["status"] == "up" && s["landed_state"] == "on_ground" && s["armed"] == false
    });
    assert!(s["link"]["heartbeat_age_s"].as_f64().is_some_and(|a| a < 2.0), "{s}");
    assert_eq!(s["mode"], "AUTO.LOITER", "{s}");
    assert_eq!(daemon.ok(&["arm"]).trim(), "arm: accepted");
    mock2.wait("the new mock armed", Duration::from_secs(3), |m| m["armed"] == true);
    assert_eq!(daemon.ok(&["disarm"]).trim(), "disarm: accepted");
    mock2.wait("the new mock disarmed", Duration::from_secs(3), |m| m["armed"] == false);
    assert!(daemon.running());
    assert!(daemon.log().contains("autopilot heard again"), "{}", daemon.log());
}

#[test]
fn lands_after_a_full_take_off_when_the_boat_has_moved_on() {
    // The boat at 1 m/s drives on under the climbing drone; `land` only after the take-off has
    // ended (the mock back in Hold at 4 m), when the boat is metres ahead and out of view. The
    // board was seen in the climb: Explore flies to the predicted target (the boat-velocity
    // estimate and the drone's odometry, `mission.predict_max_s`), finds it, and lands.
    let mut mock = Mock::spawn(0, "deck-linear-1.0", 6, Target::Camera);
    let daemon = Daemon::spawn("fulltakeoff", &mock);
    daemon.wait_status("the link up", BOUND, |s| s["link"]["status"] == "up" && s["landed_state"] == "on_ground");
    assert_eq!(daemon.ok(&["arm"]).trim(), "arm: accepted");
    let reply = daemon.ok(&["takeoff", "--alt", "4"]);
    assert!(reply.starts_with("takeoff to 4 m: accepted; climbing ("), "{reply}");
    let (_, m) = mock.wait("the take-off done (Hold at 4 m)", BOUND, |m| m["mode"] == "AUTO.LOITER" && height(m) > 3.5);
    let ahead = (v3(&m["deck_ned_m"])[0] - v3(&m["drone_ned_m"])[0]).abs();
    let s = daemon.status();
    eprintln!("full take-off: the boat {ahead:.1} m ahead, target valid {}, age {} s", s["target_valid"], s["target_age_s"]);
    assert!(ahead > 3.0, "the boat is only {ahead} m ahead: {m}");
    assert_eq!(s["target_valid"], false, "the board is still in view: {s}");
    assert_eq!(daemon.ok(&["land"]).trim(), "landing mission started (OFFBOARD engaged)");
    // Bound by behaviour: the mission ends in a touchdown, never in an abort; the wall-clock
    // deadline only stops a hung run (Explore alone may take its 60 s timeout, and the search
    // and the realignment took 35-50 s here on a loaded machine).
    let deadline = Instant::now() + Duration::from_secs(150);
    let summary = loop {
        let m = mock.latest();
        if !m["touchdown"].is_null() {
            break m;
        }
        let s = daemon.status();
        assert!(s["phase"] != "abort", "the mission aborted: status {s}\nmock {m}");
        assert!(Instant::now() < deadline, "no touchdown in 150 s: status {s}\nmock {m}");
        std::thread::sleep(Duration::from_millis(200));
    };
    let td = &summary["touchdown"];
    eprintln!("full take-off: touchdown {td}");
    assert_eq!(summary["touchdown_success"], true, "{summary}");
    let error = td["error_m"].as_f64().unwrap();
    // Within the success radius: on the world whose drone flies PX4 SIH's biased velocity
    // estimate the mock's landings scatter up to 20 cm (`px4-flights` in eval), real PX4's under
    // the bridge 0.7-9.4 cm (README).
    assert!(error < 0.30, "landing error {error} m: {td}");
}

#[test]
fn takeoff_that_does_not_climb_is_an_error() {
    // PX4 (and the mock) read NAV_TAKEOFF's param7 above sea level (home 489 m): a daemon
    // configured to send the height itself asks for 4 m AMSL, far below the vehicle. The autopilot
    // answers ACCEPTED, stays on the ground and disarms 10 s after arming (AUTOPILOTS.md);
    // `takeoff` must report that, not success.
    let mock = Mock::spawn(0, "deck-static", 1, Target::LandingTarget);
    let daemon = Daemon::spawn_edited("noclimb", &mock, |c| {
        assert!(c.contains("takeoff_altitude = \"amsl\""), "{c}");
        c.replace("takeoff_altitude = \"amsl\"", "takeoff_altitude = \"relative\"")
    });
    daemon.wait_status("the link up", BOUND, |s| s["link"]["status"] == "up" && s["landed_state"] == "on_ground");
    assert_eq!(daemon.ok(&["arm"]).trim(), "arm: accepted");
    let (code, out, err) = daemon.cli(&["takeoff", "--alt", "4"]);
    assert_ne!(code, 0, "takeoff succeeded: {out}");
    assert!(err.contains("takeoff to 4 m: accepted, but"), "{err}");
    assert!(err.contains("disarmed without climbing") || err.contains("has not climbed"), "{err}");
    assert!(err.contains("mission.takeoff_altitude"), "the error names the key: {err}");
    let s = daemon.status();
    assert_eq!(s["landed_state"], "on_ground", "{s}");
}
