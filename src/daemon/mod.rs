//! The daemon: the only module of the crate that spawns tasks. It wires the link, the
//! controller core, the control socket and the logs together, and shuts them down.
//!
//! # Tasks (one per I/O source) and channels
//! ```text
//!  link (src/link: receive, heartbeat, streams tasks)
//!    ├─ watch<VehicleState> ──▶ telemetry ── mpsc<Sample> ──────────────▶ control loop
//!    ├─ broadcast<LandingTarget> ──▶ telemetry (capture time → our clock) ─┘
//!    ├─ broadcast<LinkEvent> ──▶ monitor (logs, sd_notify READY)
//!    └─ broadcast<Frame> ──▶ gcs (MAV_CMD_BOATLAND_LANDING to us, acks; altitude AMSL: watch<f64>)
//!  vision pipeline (threads: capture, detect; `[camera]`) ─ mpsc<TargetObservation::Camera> ─▶ control loop
//!                                             └─ Arc<Mutex<CameraHealth>> ─▶ control loop (status)
//!  control socket ── per-connection tasks ── mpsc<MissionRequest> (+ oneshot reply) ─▶ control loop
//!                                         └─ arm / disarm / takeoff: LinkHandle::command
//!  gcs ── mpsc<MissionRequest> ─▶ control loop
//!  control loop ── watch<DaemonStatus> ─▶ control socket (`status`)
//!               ── mpsc<String> ─▶ csv writer (controller.csv, rotated)
//!               ── SetpointStream (the link's stream task) ─▶ autopilot
//!  shutdown: watch<bool> ─▶ control loop, control socket
//! ```
//! The control loop owns the controller core and the setpoint stream (see [`control`]); nothing
//! else changes the mission. Shutdown ([`run`]'s future: SIGINT/SIGTERM in the binary): the
//! control loop hands the vehicle to Hold if it flew OFFBOARD, the socket task removes the socket
//! file, the CSV writer flushes when the control loop's sender drops, the `.tlog` flushes when the
//! link drops.
//!
//! Link loss stops the mission but not the daemon; when the autopilot's heartbeat returns, the
//! link asks for its streams again and commands work again. A link that *closes* (an I/O error
//! on the serial port) ends [`run`] with an error: systemd's `Restart=on-failure` restarts the
//! daemon, and PX4's offboard-loss failsafe flies the vehicle meanwhile.
//!
//! # Layout
//! - [`config`]: `DaemonConfig` (TOML), validation.
//! - [`control`]: the control loop.
//! - [`socket`]: the control socket and its protocol.
//! - [`status`]: what `status` reports.
//! - [`camera`]: starts the vision pipeline of `[camera]` (its own threads, not tasks).
//! - [`clock`]: autopilot timestamps → the daemon's clock (pure).
//! - [`csv`]: the per-tick CSV and its rotation.
//! - [`logging`]: tracing on a terminal or the journal.

pub mod camera;
pub mod client;
pub mod config;
pub mod control;
pub mod csv;
pub mod logging;
pub mod mission_file;
pub mod procfs;
pub mod socket;
pub mod status;

use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinSet;
use tokio::time::Instant;

use crate::clock::{self, utc_civil};
use crate::core::Controller;
use crate::link::companion::{self, AckResult, CompanionRequest};
use crate::link::{Link, LinkError, LinkEvent, LinkHandle, VehicleState};
use crate::types::{Attitude, MissionCommand, Timed};

/// At shutdown, how long the control loop may take to hand the vehicle back to Hold: its one
/// `DO_SET_MODE` is bounded by `link.command_ack_timeout_s x (command_retries + 1) + 0.5 s`
/// (4.5 s by default; a config allowing longer is cut here, and PX4's offboard-loss failsafe
/// acts), and systemd's `TimeoutStopSec` (20 s in the shipped unit) must not cut it first.
const HAND_BACK_TIMEOUT: Duration = Duration::from_secs(15);
/// At shutdown, how long the socket task and the CSV writer may take to finish (a flush).
const TASK_STOP_TIMEOUT: Duration = Duration::from_secs(2);

pub use config::{DaemonConfig, Resolved};
pub use status::DaemonStatus;

/// Why the daemon stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("control socket {}: {what}: {source}", path.display())]
    Socket { path: PathBuf, what: String, source: std::io::Error },
    #[error("log directory {}: {source}", path.display())]
    Logs { path: PathBuf, source: std::io::Error },
    #[error("the link to the autopilot closed: {0}")]
    LinkClosed(LinkError),
    #[error("the control loop stopped unexpectedly")]
    ControlLoop,
    #[error("camera: {0}")]
    Camera(String),
}

/// A request to the control loop, answered once (`Ok(message)` or `Err(why)`).
#[derive(Debug)]
pub struct MissionRequest {
    pub command: MissionCommand,
    pub reply: oneshot::Sender<Result<String, String>>,
}

/// A telemetry sample, its time already on the daemon's clock.
#[derive(Debug, Clone, Copy)]
pub enum Sample {
    Attitude(Timed<Attitude>),
    Velocity(Timed<nalgebra::Vector3<f64>>),
    Position(Timed<nalgebra::Vector3<f64>>),
    Range(Timed<f64>),
    /// A `LANDING_TARGET`, its capture time on the daemon's clock.
    Target(crate::types::TargetObservation),
}

/// Resolves once the shutdown flag is true (or its sender is gone).
pub(crate) async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}

/// Civil UTC date and time of a UNIX time, for file names (no time-zone database needed).
fn utc_stamp(t: SystemTime) -> String {
    let (y, m, d, h, mi, s) = utc_civil(t);
    format!("{y:04}{m:02}{d:02}-{h:02}{mi:02}{s:02}")
}


/// Creates `dir`, deletes the oldest `boatland-*.tlog` so that `max_files - 1` remain, and
/// returns the new file's path.
fn tlog_path(dir: &Path, max_files: u32) -> Result<PathBuf, DaemonError> {
    let err = |source| DaemonError::Logs { path: dir.to_path_buf(), source };
    std::fs::create_dir_all(dir).map_err(err)?;
    let mut old: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(err)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            n.starts_with("boatland-") && n.ends_with(".tlog")
        })
        .collect();
    old.sort(); // the names sort by time
    let keep = max_files.saturating_sub(1) as usize;
    if old.len() > keep {
        for p in &old[..old.len() - keep] {
            let _ = std::fs::remove_file(p);
        }
    }
    let mut path = dir.join(format!("boatland-{}.tlog", utc_stamp(SystemTime::now())));
    let mut n = 1;
    while path.exists() {
        path = dir.join(format!("boatland-{}-{n}.tlog", utc_stamp(SystemTime::now())));
        n += 1;
    }
    Ok(path)
}

/// Feeds the control loop every new attitude, velocity and range sample of the vehicle state,
/// with its capture time on the daemon's clock ([`clock::ClockSync`]). The state is a `watch`:
/// samples that arrive faster than this task is scheduled are coalesced (the latest wins).
async fn telemetry(link: LinkHandle, tx: mpsc::Sender<Sample>, shared: clock::SharedClock) {
    use crate::link::landing_target::CaptureStamp;
    let mut state = link.state();
    let mut targets = link.landing_targets();
    let mut clock = clock::ClockSync::new();
    let (mut att, mut vel, mut pos, mut rng) = (None, None, None, None);
    loop {
        tokio::select! {
            r = state.changed() => if r.is_err() { return },
            t = targets.recv() => {
                match t {
                    Ok(t) => {
                        let received = link.seconds(t.received);
                        let capture_time_s = match t.stamp {
                            // Captured before it was sent: mapped on the telemetry's fit, never fitted.
                            CaptureStamp::Boot(b) => clock.map_boot_s(b, received),
                            CaptureStamp::Age(a) => received - a,
                            CaptureStamp::Arrival => received,
                        };
                        let obs = crate::types::TargetObservation::Level { capture_time_s, position_level_m: t.position_level_m, board_yaw_level_rad: t.board_yaw_level_rad };
                        let _ = tx.try_send(Sample::Target(obs));
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => tracing::debug!("{n} landing targets dropped (telemetry task late)"),
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                }
                continue;
            }
        }
        let s: VehicleState = state.borrow_and_update().clone();
        if let Some(rtt) = s.round_trip_s {
            // The link taken as symmetric: half the least round trip each way.
            clock.set_link_delay(rtt / 2.0);
        }
        if let Some(a) = s.attitude.filter(|a| Some(a.received) != att) {
            att = Some(a.received);
            let t = clock.capture_time(a.time_boot_ms, link.seconds(a.received));
            let _ = tx.try_send(Sample::Attitude(Timed::new(t, a.value)));
        }
        if let Some(v) = s.velocity_ned_mps.filter(|v| Some(v.received) != vel) {
            vel = Some(v.received);
            let t = clock.capture_time(v.time_boot_ms, link.seconds(v.received));
            let _ = tx.try_send(Sample::Velocity(Timed::new(t, v.value)));
        }
        if let Some(p) = s.position_ned_m.filter(|p| Some(p.received) != pos) {
            pos = Some(p.received);
            let t = clock.capture_time(p.time_boot_ms, link.seconds(p.received));
            let _ = tx.try_send(Sample::Position(Timed::new(t, p.value)));
        }
        if let Some(r) = s.range.filter(|r| Some(r.received) != rng) {
            rng = Some(r.received);
            let t = clock.capture_time(r.time_boot_ms, link.seconds(r.received));
            let _ = tx.try_send(Sample::Range(Timed::new(t, r.value.distance_m)));
        }
        shared.set(clock.model());
    }
}

/// Logs link events; tells systemd READY once the autopilot is heard.
async fn monitor(link: LinkHandle) {
    let mut events = link.events();
    let mut ready = false;
    let mut notify_ready = |why: &str| {
        if !ready {
            ready = true;
            tracing::info!("autopilot {why}: ready");
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready, sd_notify::NotifyState::Status("autopilot connected")]);
        }
    };
    if link.state().borrow().heartbeat.is_some() {
        notify_ready("heard");
    }
    loop {
        match events.recv().await {
            Ok(LinkEvent::Found) => notify_ready("found"),
            Ok(LinkEvent::Lost) => {
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Status("link to the autopilot lost")]);
            }
            Ok(LinkEvent::Regained) => {
                tracing::info!("link: autopilot heard again");
                let _ = sd_notify::notify(&[sd_notify::NotifyState::Status("autopilot connected")]);
            }
            Ok(LinkEvent::Rebooted) => tracing::warn!("link: the autopilot rebooted"),
            Ok(LinkEvent::ModeChanged) => {
                let s = link.state().borrow().clone();
                tracing::info!(
                    "autopilot: {} {}",
                    if s.armed == Some(true) { "armed" } else { "disarmed" },
                    s.px4_mode.map(|m| m.name()).unwrap_or_default()
                );
            }
            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
            Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
        }
    }
}

/// Answers commands addressed to us (a ground station's `MAV_CMD_BOATLAND_LANDING`), and keeps
/// the autopilot's latest altitude AMSL for `takeoff`.
async fn gcs(link: LinkHandle, mission: mpsc::Sender<MissionRequest>, amsl: watch::Sender<Option<f64>>, trusted: Vec<u8>) {
    let mut frames = link.frames();
    let mut last_warned: Option<Instant> = None;
    let (us_sys, us_comp) = (link.config().system_id, link.config().component_id);
    let autopilot = (link.config().target_system, link.config().target_component);
    loop {
        let frame = match frames.recv().await {
            Ok(f) => f,
            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
            Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
        };
        if let Some(a) = companion::amsl_altitude_m(&frame, autopilot) {
            amsl.send_replace(Some(a));
            continue;
        }
        let Some(cmd) = companion::incoming_command(&frame, us_sys, us_comp) else { continue };
        if !trusted.contains(&cmd.from_system) {
            // Not answered: an ack would tell a forger what we are.
            link.count_untrusted_command();
            if last_warned.is_none_or(|t| t.elapsed() >= Duration::from_secs(5)) {
                tracing::warn!(
                    "ignored command {} from system {}/{}: not in link.gcs_system_ids {trusted:?} (further ones counted in status, logged every 5 s)",
                    cmd.command_id,
                    cmd.from_system,
                    cmd.from_component
                );
                last_warned = Some(Instant::now());
            }
            continue;
        }
        let command = match cmd.request {
            CompanionRequest::StartLanding => MissionCommand::Start,
            CompanionRequest::AbortLanding => MissionCommand::Abort,
            CompanionRequest::BadAction => {
                let _ = companion::ack(&link, &cmd, AckResult::Denied).await;
                continue;
            }
            CompanionRequest::Unsupported => {
                let _ = companion::ack(&link, &cmd, AckResult::Unsupported).await;
                continue;
            }
        };
        tracing::info!("ground station {}/{}: {:?} landing", cmd.from_system, cmd.from_component, command);
        // Starting takes over a second (OFFBOARD entry): IN_PROGRESS first, as the protocol says.
        let _ = companion::ack(&link, &cmd, AckResult::InProgress).await;
        let (tx, rx) = oneshot::channel();
        if mission.send(MissionRequest { command, reply: tx }).await.is_err() {
            return;
        }
        let link = link.clone();
        tokio::spawn(async move {
            let result = match tokio::time::timeout(socket::MISSION_REPLY_TIMEOUT, rx).await {
                Ok(Ok(Ok(_))) => AckResult::Accepted,
                Ok(Ok(Err(why))) => {
                    tracing::warn!("ground station command refused: {why}");
                    AckResult::TemporarilyRejected
                }
                _ => AckResult::Failed,
            };
            let _ = companion::ack(&link, &cmd, result).await;
        });
    }
}

/// Runs the daemon until `shutdown` resolves (or the link closes).
///
/// # Errors
/// [`DaemonError`] when the link cannot be opened or closes, the socket cannot be bound, the
/// log directory cannot be created.
pub async fn run(resolved: Resolved, shutdown: impl Future<Output = ()>) -> Result<(), DaemonError> {
    let config = Arc::new(resolved.config.clone());
    let epoch = Instant::now();
    let mut link_cfg = resolved.link_config();
    link_cfg.epoch = Some(epoch);
    if let Some(dir) = &config.link.tlog_dir {
        let path = tlog_path(dir, config.link.tlog_max_files)?;
        tracing::info!("tlog: {}", path.display());
        link_cfg.tlog = Some(path);
    }
    let csv_file = if config.logs.csv {
        let f = csv::RotatingFile::open(&config.logs.dir, "controller.csv", csv::HEADER, config.logs.csv_max_file_bytes, config.logs.csv_max_files)
            .map_err(|source| DaemonError::Logs { path: config.logs.dir.clone(), source })?;
        Some(f)
    } else {
        None
    };
    let mut link = Link::connect(link_cfg).await?;
    let handle = link.handle();
    tracing::info!("link: {} (config {})", config.link.address, resolved.source_name);
    let listener = socket::bind(&config.socket.path, config.socket.group.as_deref())?;
    tracing::info!("control socket: {}", config.socket.path.display());

    let core = Controller::new(config.controller.clone(), config.controller.schedule(resolved.gains.as_deref()));
    match (&resolved.gains, &config.controller.gains_file) {
        (Some(g), path) => tracing::info!(
            "gains: trained schedule {} (seed {}, {}), descent alpha {}",
            path.as_ref().map_or(crate::gains::EMBEDDED_TRAINED_NAME.to_string(), |p| p.display().to_string()),
            g.provenance.seed,
            g.provenance.code_revision,
            g.descent.alpha
        ),
        _ => tracing::info!("gains: constant {:?}", config.controller.gains),
    }
    let (status_tx, status_rx) = watch::channel(DaemonStatus::default());
    let (mission_tx, mission_rx) = mpsc::channel(16);
    let (samples_tx, samples_rx) = mpsc::channel(4096);
    let (amsl_tx, amsl_rx) = watch::channel(None);
    let (shutdown_tx, shutdown_rx) = watch::channel(false);

    let mut tasks = JoinSet::new();
    // The autopilot clock's offset, shared with the camera's capture thread (frames from the
    // simulator's stream are stamped on the autopilot's boot clock).
    let boot_offset = clock::SharedClock::new();
    tasks.spawn(telemetry(handle.clone(), samples_tx, boot_offset.clone()));
    tasks.spawn(monitor(handle.clone()));
    tasks.spawn(gcs(handle.clone(), mission_tx.clone(), amsl_tx, config.link.gcs_system_ids.clone()));
    let shared = socket::Shared { link: handle.clone(), config: Arc::clone(&config), status: status_rx, mission: mission_tx, amsl_m: amsl_rx };
    let socket_task = tokio::spawn(socket::serve(listener, config.socket.path.clone(), shared, shutdown_rx.clone()));

    let (csv_tx, csv_task) = match csv_file {
        Some(f) => {
            let (tx, rx) = mpsc::channel(1024);
            (Some(tx), Some(tokio::spawn(csv::run_writer(f, rx))))
        }
        None => (None, None),
    };
    let (camera_rx, pipeline) = match camera::start(&config, epoch, boot_offset.clone())? {
        Some((rx, p)) => (Some(rx), Some(p)),
        None => (None, None),
    };
    let channels = control::Channels {
        samples: samples_rx,
        mission: mission_rx,
        status: status_tx,
        csv: csv_tx,
        shutdown: shutdown_rx,
        camera_health: pipeline.as_ref().map(|p| p.health()),
        camera: camera_rx,
        clock: boot_offset,
    };
    let mut control_task = tokio::spawn(control::ControlLoop::new(handle.clone(), Arc::clone(&config), core).run(channels));

    tokio::pin!(shutdown);
    let result = tokio::select! {
        _ = &mut shutdown => {
            tracing::info!("shutting down");
            Ok(())
        }
        r = link.closed() => Err(DaemonError::LinkClosed(r.err().unwrap_or(LinkError::Closed))),
        _ = &mut control_task => Err(DaemonError::ControlLoop),
    };
    let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
    shutdown_tx.send_replace(true);
    // The control loop hands the vehicle back (bounded by the command timeouts).
    if !control_task.is_finished() {
        let _ = tokio::time::timeout(HAND_BACK_TIMEOUT, &mut control_task).await;
    }
    let _ = tokio::time::timeout(TASK_STOP_TIMEOUT, socket_task).await;
    if let Some(t) = csv_task {
        // Its sender lived in the control loop, which has ended: the writer flushes and returns.
        let _ = tokio::time::timeout(TASK_STOP_TIMEOUT, t).await;
    }
    tasks.shutdown().await;
    if let Some(p) = pipeline {
        // Joins the capture and detect threads (they poll the stop flag every 0.1 s).
        let _ = tokio::task::spawn_blocking(move || p.stop()).await;
    }
    drop(handle);
    drop(link); // flushes the .tlog
    tracing::info!("stopped");
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::UNIX_EPOCH;

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(1_734_246_245)), "20241215-070405");
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(951_782_400)), "20000229-000000");
    }

    #[test]
    fn tlog_files_are_bounded() {
        let dir = std::env::temp_dir().join(format!("boatland-tlog-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for i in 0..5 {
            std::fs::write(dir.join(format!("boatland-2000010{i}-000000.tlog")), b"").unwrap();
        }
        let p = tlog_path(&dir, 3).unwrap();
        std::fs::write(&p, b"").unwrap();
        let mut names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        assert_eq!(names.len(), 3, "{names:?}");
        assert_eq!(names[0], "boatland-20000103-000000.tlog");
        std::fs::remove_dir_all(&dir).ok();
    }
}
