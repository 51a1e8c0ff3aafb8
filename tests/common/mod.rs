//! Test helpers for the daemon as a real process: a fake PX4 autopilot on 127.0.0.1:0 (a few
//! PX4 rules: arming, take-off, OFFBOARD only after > 1 s of setpoints, hold, telemetry streams)
//! speaking the link's own framing, and a daemon started with a config in a temporary
//! directory. Every wait is bounded.

#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use boatland::link::dialect::*;
use boatland::link::frame::{Decoder, Encoder, LinkStats};
use boatland::link::{MavMessage, Px4Mode};
use tokio::net::UdpSocket;

/// Longest any single wait may take before a test fails.
pub const BOUND: Duration = Duration::from_secs(20);

/// What the fake autopilot saw and does; shared with the test.
#[derive(Debug, Default)]
pub struct FakeState {
    pub armed: bool,
    pub mode: Option<Px4Mode>,
    pub in_air: bool,
    /// Stop sending anything (the autopilot "dies") while true.
    pub silent: bool,
    /// Refuse arming with TEMPORARILY_REJECTED.
    pub refuse_arm: bool,
    /// Stop sending DISTANCE_SENSOR (the range sensor dies) while true.
    pub no_range: bool,
    /// Every COMMAND_LONG received: (command id, params).
    pub commands: Vec<(u32, [f32; 7])>,
    /// Setpoints received, and when the current stream started / last one arrived.
    pub setpoints: u64,
    pub stream_start: Option<Instant>,
    pub last_setpoint: Option<Instant>,
    pub last_setpoint_v: [f32; 3],
    /// COMMAND_ACKs received from the daemon (our GCS side): (command id, result).
    pub acks: Vec<(u32, MavResult)>,
    /// STATUSTEXTs received: (id, chunk_seq, text up to its NUL).
    pub statustexts: Vec<(u16, u8, String)>,
    /// PARAM_SETs received: (name, value field as sent, type). Answered with PARAM_VALUE
    /// echoing the value, as PX4 does, unless `ignore_params`.
    pub param_sets: Vec<(String, f32, MavParamType)>,
    /// Answer no PARAM_SET (an autopilot without the parameter).
    pub ignore_params: bool,
}

/// The fake autopilot: system 1, component 1, on a UDP socket.
pub struct FakeAutopilot {
    pub addr: SocketAddr,
    pub state: Arc<Mutex<FakeState>>,
    gcs_tx: tokio::sync::mpsc::UnboundedSender<(u8, u8, MavMessage)>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for FakeAutopilot {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn heartbeat(s: &FakeState) -> MavMessage {
    boatland::link::px4::heartbeat(s.armed, s.mode.unwrap_or(Px4Mode::HOLD))
}

impl FakeAutopilot {
    /// Binds 127.0.0.1:0 and starts answering.
    pub async fn start() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let addr = sock.local_addr().unwrap();
        let state = Arc::new(Mutex::new(FakeState { mode: Some(Px4Mode::HOLD), ..Default::default() }));
        let (gcs_tx, gcs_rx) = tokio::sync::mpsc::unbounded_channel();
        let task = tokio::spawn(run(sock, Arc::clone(&state), gcs_rx));
        Self { addr, state, gcs_tx, task }
    }

    /// Sends `msg` as a ground station (system 255, component 190) on the same link.
    pub fn send_as_gcs(&self, msg: MavMessage) {
        self.send_as(255, 190, msg);
    }

    /// Sends `msg` from system `sys`, component `comp` on the same link (a stranger on the
    /// autopilot's routing).
    pub fn send_as(&self, sys: u8, comp: u8, msg: MavMessage) {
        self.gcs_tx.send((sys, comp, msg)).unwrap();
    }

    pub fn with<R>(&self, f: impl FnOnce(&mut FakeState) -> R) -> R {
        f(&mut self.state.lock().unwrap())
    }

    /// Waits until `f` holds (panics after [`BOUND`]).
    pub async fn wait_for(&self, what: &str, f: impl Fn(&FakeState) -> bool) {
        let t0 = Instant::now();
        while !f(&self.state.lock().unwrap()) {
            assert!(t0.elapsed() < BOUND, "fake autopilot: timed out waiting for {what}: {:?}", self.state.lock().unwrap());
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

async fn run(sock: UdpSocket, state: Arc<Mutex<FakeState>>, mut gcs_rx: tokio::sync::mpsc::UnboundedReceiver<(u8, u8, MavMessage)>) {
    let mut enc = Encoder::new(1, 1, None);
    let mut gcs: std::collections::HashMap<(u8, u8), Encoder> = std::collections::HashMap::new();
    let mut dec = Decoder::new(Arc::new(LinkStats::default()), None);
    let mut peer: Option<SocketAddr> = None;
    let boot = Instant::now();
    let mut buf = vec![0u8; 65_536];
    let mut tick = tokio::time::interval(Duration::from_millis(20));
    let mut n: u64 = 0;
    loop {
        let mut out: Vec<MavMessage> = Vec::new();
        let mut out_gcs: Vec<(u8, u8, MavMessage)> = Vec::new();
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                let Ok((len, from)) = r else { continue };
                peer = Some(from);
                let mut frames = Vec::new();
                dec.push_datagram(&buf[..len], &mut frames);
                let mut s = state.lock().unwrap();
                if s.silent {
                    continue;
                }
                for f in frames {
                    handle(&mut s, f.message, &mut out);
                }
            }
            Some(m) = gcs_rx.recv() => out_gcs.push(m),
            _ = tick.tick() => {
                n += 1;
                let s = state.lock().unwrap();
                if s.silent {
                    continue;
                }
                let ms = boot.elapsed().as_millis() as u32;
                if n % 10 == 0 {
                    out.push(heartbeat(&s));
                }
                out.push(MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: ms, ..Default::default() }));
                if n % 2 == 0 {
                    out.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: ms, z: if s.in_air { -4.0 } else { 0.0 }, ..Default::default() }));
                }
                if n % 5 == 0 && !s.no_range {
                    out.push(MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
                        time_boot_ms: ms,
                        min_distance: 5,
                        max_distance: 4000,
                        current_distance: if s.in_air { 400 } else { 7 },
                        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
                        ..Default::default()
                    }));
                }
                if n % 5 == 0 {
                    out.push(MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                        landed_state: if s.in_air { MavLandedState::MAV_LANDED_STATE_IN_AIR } else { MavLandedState::MAV_LANDED_STATE_ON_GROUND },
                        ..Default::default()
                    }));
                }
            }
        }
        if let Some(p) = peer {
            for m in out {
                let _ = sock.send_to(&enc.encode(&m), p).await;
            }
            for (sys, comp, m) in out_gcs {
                let enc = gcs.entry((sys, comp)).or_insert_with(|| Encoder::new(sys, comp, None));
                let _ = sock.send_to(&enc.encode(&m), p).await;
            }
        }
    }
}

fn ack(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result, target_system: 1, target_component: 191, ..Default::default() })
}

fn handle(s: &mut FakeState, msg: MavMessage, out: &mut Vec<MavMessage>) {
    use MavResult::*;
    match msg {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
            let now = Instant::now();
            if s.last_setpoint.is_none_or(|t| now - t > Duration::from_millis(500)) {
                s.stream_start = Some(now);
            }
            s.last_setpoint = Some(now);
            s.last_setpoint_v = [sp.vx, sp.vy, sp.vz];
            s.setpoints += 1;
        }
        MavMessage::COMMAND_ACK(a) => s.acks.push((a.command as u32, a.result)),
        MavMessage::PARAM_SET(p) if p.target_component == 1 => {
            let name = p.param_id.to_str().unwrap_or("").to_string();
            s.param_sets.push((name, p.param_value, p.param_type));
            if !s.ignore_params {
                out.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: p.param_value,
                    param_count: 1000,
                    param_index: 0,
                    param_id: p.param_id,
                    param_type: p.param_type,
                }));
            }
        }
        MavMessage::STATUSTEXT(t) => {
            let b: &[u8] = &t.text[..];
            let n = b.iter().position(|&c| c == 0).unwrap_or(b.len());
            s.statustexts.push((t.id, t.chunk_seq, String::from_utf8_lossy(&b[..n]).into_owned()));
        }
        MavMessage::COMMAND_LONG(c) if c.target_component == 1 => {
            let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
            s.commands.push((c.command as u32, p));
            let result = match c.command {
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 1.0 && s.refuse_arm => MAV_RESULT_TEMPORARILY_REJECTED,
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                    s.armed = c.param1 == 1.0;
                    if !s.armed {
                        s.in_air = false;
                    }
                    MAV_RESULT_ACCEPTED
                }
                MavCmd::MAV_CMD_NAV_TAKEOFF if s.armed => {
                    s.in_air = true;
                    s.mode = Some(Px4Mode { main: 4, sub: 2 });
                    MAV_RESULT_ACCEPTED
                }
                MavCmd::MAV_CMD_NAV_TAKEOFF => MAV_RESULT_TEMPORARILY_REJECTED,
                MavCmd::MAV_CMD_DO_SET_MODE => {
                    let m = Px4Mode { main: c.param2 as u8, sub: c.param3 as u8 };
                    let streaming = s.last_setpoint.is_some_and(|t| t.elapsed() < Duration::from_millis(500))
                        && s.stream_start.is_some_and(|t| t.elapsed() > Duration::from_secs(1));
                    if m.is_offboard() && !streaming {
                        MAV_RESULT_TEMPORARILY_REJECTED
                    } else {
                        s.mode = Some(m);
                        MAV_RESULT_ACCEPTED
                    }
                }
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => MAV_RESULT_ACCEPTED,
                _ => MAV_RESULT_UNSUPPORTED,
            };
            out.push(ack(c.command, result));
            if result == MAV_RESULT_ACCEPTED && matches!(c.command, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM | MavCmd::MAV_CMD_DO_SET_MODE | MavCmd::MAV_CMD_NAV_TAKEOFF) {
                out.push(heartbeat(s)); // PX4 sends one at once after a change
            }
        }
        _ => {}
    }
}

/// A daemon process with its own temporary directory.
pub struct Daemon {
    pub child: Child,
    pub dir: PathBuf,
    pub socket: PathBuf,
    pub config: PathBuf,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_boatland")
}

/// A fresh temporary directory, removed with everything in it when the guard drops (the
/// daemon's own directory is removed by [`Daemon`]'s drop).
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl TempDir {
    /// The path, no longer removed on drop (its new owner removes it).
    pub fn into_path(self) -> PathBuf {
        let p = self.0.clone();
        std::mem::forget(self);
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A fresh temporary directory (see [`TempDir`]).
pub fn temp_dir(tag: &str) -> TempDir {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("boatland-test-{tag}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

impl Daemon {
    /// Starts `boatland run` against `address` with `extra` TOML appended (sections of its own).
    pub fn start(tag: &str, address: &str, extra: &str) -> Self {
        Self::start_env(tag, address, extra, &[])
    }

    /// [`Daemon::start`] with environment variables for the process.
    pub fn start_env(tag: &str, address: &str, extra: &str, env: &[(&str, &std::ffi::OsStr)]) -> Self {
        Self::start_full(tag, address, "", "", extra, env)
    }

    /// [`Daemon::start`] with keys for the `[socket]` table too.
    pub fn start_socket(tag: &str, address: &str, socket_keys: &str) -> Self {
        Self::start_full(tag, address, "", socket_keys, "", &[])
    }

    /// [`Daemon::start`] with keys for the `[link]` table too.
    pub fn start_link(tag: &str, address: &str, link_keys: &str) -> Self {
        Self::start_full(tag, address, link_keys, "", "", &[])
    }

    fn start_full(tag: &str, address: &str, link_keys: &str, socket_keys: &str, extra: &str, env: &[(&str, &std::ffi::OsStr)]) -> Self {
        let dir = temp_dir(tag).into_path();
        let socket = dir.join("boatland.sock");
        let config = dir.join("boatland.toml");
        let text = format!(
            "[link]\naddress = \"{address}\"\ntlog_dir = \"{d}/tlog\"\nlink_loss_timeout_s = 1.0\ncommand_ack_timeout_s = 0.3\n{link_keys}\n\n\
             [socket]\npath = \"{s}\"\n{socket_keys}\n\n[logs]\ndir = \"{d}/logs\"\nlevel = \"debug\"\n\n\
             [mission]\ntakeoff_altitude = \"relative\"\nstate_file = \"{d}/mission.json\"\n{extra}\n",
            d = dir.display(),
            s = socket.display()
        );
        std::fs::write(&config, text).unwrap();
        let child = Command::new(bin())
            .envs(env.iter().map(|(k, v)| (*k, *v)))
            .args(["run", "--config"])
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(std::fs::File::create(dir.join("stderr.log")).unwrap()))
            .spawn()
            .unwrap();
        let d = Self { child, dir, socket, config };
        let t0 = Instant::now();
        while !boatland::daemon::client::listening(&d.socket) {
            assert!(t0.elapsed() < BOUND, "the daemon did not open its socket: {}", d.log());
            std::thread::sleep(Duration::from_millis(20));
        }
        d
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("stderr.log")).unwrap_or_default()
    }

    /// Runs the CLI with `args` (and `--socket`); returns (exit code, stdout, stderr).
    pub fn cli(&self, args: &[&str]) -> (i32, String, String) {
        cli(&self.socket, args)
    }

    /// One request on a fresh connection.
    pub fn request(&self, line: &str) -> serde_json::Value {
        let mut c = Conn::open(&self.socket);
        c.send(line)
    }

    /// Waits until the status satisfies `f`.
    pub fn wait_status(&self, what: &str, f: impl Fn(&serde_json::Value) -> bool) -> serde_json::Value {
        let t0 = Instant::now();
        loop {
            let r = self.request(r#"{"cmd":"status"}"#);
            if f(&r["status"]) {
                return r["status"].clone();
            }
            assert!(t0.elapsed() < BOUND, "status: timed out waiting for {what}: {r}\n{}", self.log());
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends SIGTERM and waits for the exit status.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        let ok = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status().unwrap();
        assert!(ok.success());
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(t0.elapsed() < BOUND, "the daemon did not exit after SIGTERM: {}", self.log());
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Runs the CLI against `socket`.
pub fn cli(socket: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin()).args(args).arg("--socket").arg(socket).arg("--timeout").arg("15").output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// A raw connection to the control socket.
pub struct Conn(boatland::daemon::client::Client);

impl Conn {
    pub fn open(path: &Path) -> Self {
        Self(boatland::daemon::client::Client::connect(path, BOUND).expect("connecting to the daemon"))
    }

    /// Sends one line (a newline is added) and reads one reply line.
    pub fn send(&mut self, line: &str) -> serde_json::Value {
        self.0.request_line(line).expect("a reply line in time")
    }
}
