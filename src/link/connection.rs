//! The running link: its tasks, its channels, and the handle the rest of the daemon uses.
//!
//! Tasks (one per I/O source, all owned by [`Link`], aborted when it drops):
//! - **receive**: reads the transport continuously (PX4 streams ~400 datagrams/s to a companion:
//!   a reader that pauses loses acks), decodes, updates [`VehicleState`], fans messages out; a
//!   50 ms tick checks link loss and flushes the `.tlog`;
//! - **heartbeat**: our HEARTBEAT every second;
//! - **streams**: asks for the autopilot's message streams when it appears, comes back, or
//!   reboots.
//!
//! Sending is shared: any [`LinkHandle`] encodes and writes under one async lock (one owner of
//! the writing half, frames never interleaved), so a send returns its own I/O error.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use boatland_dialect::boatland::{
    MavAutopilot, MavModeFlag, MavState, MavType, COMMAND_ACK_DATA, HEARTBEAT_DATA, TIMESYNC_DATA,
};
use boatland_dialect::{MavHeader, MavMessage};
use tokio::sync::{broadcast, watch};
use tokio::task::JoinSet;
use tokio::time::{Instant, MissedTickBehavior};

use crate::types::Setpoint;

use super::address::Address;
use super::command::{self, Command, CommandConfig, CommandOutcome};
use super::frame::{Decoder, Encoder, Frame, LinkStats, LinkStatsSnapshot, SigningKey};
use super::landing_target;
use super::setpoint::{setpoint_message, SetpointError, SetpointFrame};
use super::state::{LinkEvent, LinkStatus, StateTracker, VehicleState};
use super::tlog::TlogWriter;
use super::transport::{self, Chunk, Reader, Writer};

/// `MAV_COMP_ID_ONBOARD_COMPUTER`.
pub const ONBOARD_COMPUTER_COMPONENT: u8 = 191;

/// A message stream to ask the autopilot for with `MAV_CMD_SET_MESSAGE_INTERVAL`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamRequest {
    pub message_id: u32,
    pub rate_hz: f64,
}

/// The streams the controller needs (SPEC §3): ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz,
/// DISTANCE_SENSOR 20 Hz (the realism floor's range rate), EXTENDED_SYS_STATE 5 Hz.
pub fn default_streams() -> Vec<StreamRequest> {
    vec![
        StreamRequest { message_id: 30, rate_hz: 50.0 },  // ATTITUDE
        StreamRequest { message_id: 32, rate_hz: 30.0 },  // LOCAL_POSITION_NED
        StreamRequest { message_id: 132, rate_hz: 20.0 }, // DISTANCE_SENSOR
        StreamRequest { message_id: 245, rate_hz: 5.0 },  // EXTENDED_SYS_STATE
    ]
}

/// Everything the link needs. Defaults fit PX4 on a companion link.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Where the autopilot is.
    pub address: Address,
    /// Our system id. Default 1: a companion computer shares its autopilot's system id.
    pub system_id: u8,
    /// Our component id. Default 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`).
    pub component_id: u8,
    /// The autopilot's system id. Default 1.
    pub target_system: u8,
    /// The autopilot's component id. Default 1 (`MAV_COMP_ID_AUTOPILOT1`).
    pub target_component: u8,
    /// Period of our HEARTBEAT. Default 1 s (MAVLink's 1 Hz).
    pub heartbeat_period: Duration,
    /// Nothing from the autopilot for this long = link lost (found and regained by a heartbeat).
    /// Default 3 s.
    /// Lower detects faster but false alarms on a lossy radio.
    pub link_loss_timeout: Duration,
    /// Command protocol timing.
    pub command: CommandConfig,
    /// Streams asked for when the autopilot appears, returns or reboots (empty: ask nothing).
    pub streams: Vec<StreamRequest>,
    /// MAVLink 2 signing: sign everything we send, verify what we receive.
    pub signing: Option<SigningKey>,
    /// Record every frame sent and received to this `.tlog` file.
    pub tlog: Option<std::path::PathBuf>,
    /// Frame of outgoing velocity setpoints. Default `BodyNed` (see [`super::setpoint`]).
    pub setpoint_frame: SetpointFrame,
    /// Origin of the `f64` seconds in [`TargetObservation`]s (the daemon's clock). Default: the
    /// instant the link starts.
    pub epoch: Option<Instant>,
}

impl LinkConfig {
    /// The defaults for `address`.
    pub fn new(address: Address) -> Self {
        Self {
            address,
            system_id: 1,
            component_id: ONBOARD_COMPUTER_COMPONENT,
            target_system: 1,
            target_component: 1,
            heartbeat_period: Duration::from_secs(1),
            link_loss_timeout: Duration::from_secs(3),
            command: CommandConfig::default(),
            streams: default_streams(),
            signing: None,
            tlog: None,
            setpoint_frame: SetpointFrame::BodyNed,
            epoch: None,
        }
    }
}

/// Failures of the link. Corrupt input is never one of them (it is counted, see
/// [`LinkStatsSnapshot`]).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot open link {address}: {source}")]
    Open { address: String, source: std::io::Error },
    #[error("cannot create tlog {path}: {source}")]
    Tlog { path: String, source: std::io::Error },
    #[error("link I/O error: {0}")]
    Io(#[from] std::io::Error),
    #[error("the link is closed")]
    Closed,
    #[error(transparent)]
    Setpoint(#[from] SetpointError),
    #[error("setpoint rate {0} Hz is below 10 Hz (PX4 leaves OFFBOARD under 2 Hz; stream 10-50 Hz)")]
    RateTooLow(f64),
}

struct TxState {
    writer: Writer,
    encoder: Encoder,
}

/// Shared by the tasks and every handle.
pub(crate) struct Inner {
    config: LinkConfig,
    tx: tokio::sync::Mutex<TxState>,
    tlog: Option<Mutex<TlogWriter>>,
    stats: Arc<LinkStats>,
    state_rx: watch::Receiver<VehicleState>,
    frames_tx: broadcast::Sender<Arc<Frame>>,
    pub(crate) acks_tx: broadcast::Sender<(MavHeader, COMMAND_ACK_DATA)>,
    targets_tx: broadcast::Sender<landing_target::LandingTarget>,
    events_tx: broadcast::Sender<LinkEvent>,
    streams_tx: watch::Sender<Vec<(StreamRequest, CommandOutcome)>>,
    command_locks: Mutex<HashMap<u32, Arc<tokio::sync::Mutex<()>>>>,
    epoch: Instant,
    local_addr: Option<SocketAddr>,
}

/// A cheap, cloneable handle on a running link.
#[derive(Clone)]
pub struct LinkHandle {
    inner: Arc<Inner>,
}

/// A running link: owns its tasks. Dropping it stops them.
pub struct Link {
    handle: LinkHandle,
    tasks: JoinSet<Result<(), LinkError>>,
}

impl Link {
    /// Opens `config.address` and starts the link's tasks.
    ///
    /// # Errors
    /// [`LinkError::Open`] when the transport cannot be opened (bind, connect, serial open),
    /// [`LinkError::Tlog`] when the `.tlog` cannot be created.
    pub async fn connect(config: LinkConfig) -> Result<Link, LinkError> {
        let (reader, writer, local) = transport::open(&config.address)
            .await
            .map_err(|source| LinkError::Open { address: config.address.to_string(), source })?;
        Self::start(config, reader, writer, local)
    }

    /// Starts a link over an already open byte stream (a pty, a `tokio::io::duplex`, a device
    /// opened elsewhere); `config.address` is then only a label.
    ///
    /// # Errors
    /// [`LinkError::Tlog`] when the `.tlog` cannot be created.
    pub fn over_stream<S>(config: LinkConfig, stream: S) -> Result<Link, LinkError>
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Send + 'static,
    {
        let (reader, writer) = transport::from_stream(stream);
        Self::start(config, reader, writer, None)
    }

    fn start(config: LinkConfig, reader: Reader, writer: Writer, local_addr: Option<SocketAddr>) -> Result<Link, LinkError> {
        let stats = Arc::new(LinkStats::default());
        let signing = config.signing.as_ref().map(|k| (Arc::new(k.signing_data()), k.allow_unsigned));
        let decoder = Decoder::new(Arc::clone(&stats), signing.clone());
        let encoder = Encoder::new(config.system_id, config.component_id, signing.map(|s| s.0));
        let tlog = match &config.tlog {
            Some(path) => Some(Mutex::new(TlogWriter::create(path).map_err(|source| LinkError::Tlog {
                path: path.display().to_string(),
                source,
            })?)),
            None => None,
        };
        let tracker = StateTracker::new(config.target_system, config.target_component, config.link_loss_timeout);
        let (state_tx, state_rx) = watch::channel(VehicleState::default());
        let (events_tx, events_rx) = broadcast::channel(64);
        let (streams_tx, _) = watch::channel(Vec::new());
        let inner = Arc::new(Inner {
            epoch: config.epoch.unwrap_or_else(Instant::now),
            tx: tokio::sync::Mutex::new(TxState { writer, encoder }),
            tlog,
            stats,
            state_rx,
            frames_tx: broadcast::channel(1024).0,
            acks_tx: broadcast::channel(64).0,
            targets_tx: broadcast::channel(64).0,
            events_tx,
            streams_tx,
            command_locks: Mutex::new(HashMap::new()),
            local_addr,
            config,
        });
        let handle = LinkHandle { inner };
        let mut tasks = JoinSet::new();
        tasks.spawn(receive_task(handle.clone(), reader, decoder, tracker, state_tx));
        tasks.spawn(heartbeat_task(handle.clone()));
        tasks.spawn(timesync_task(handle.clone()));
        if !handle.inner.config.streams.is_empty() {
            tasks.spawn(streams_task(handle.clone(), events_rx));
        }
        Ok(Link { handle, tasks })
    }

    /// A handle for sending, commanding and watching.
    pub fn handle(&self) -> LinkHandle {
        self.handle.clone()
    }

    /// Waits until one of the link's tasks ends, and returns why (an I/O error, usually).
    ///
    /// # Errors
    /// The error that ended the task.
    pub async fn closed(&mut self) -> Result<(), LinkError> {
        match self.tasks.join_next().await {
            Some(Ok(r)) => r,
            Some(Err(join)) => Err(LinkError::Io(std::io::Error::other(join.to_string()))),
            None => Ok(()),
        }
    }
}

impl std::ops::Deref for Link {
    type Target = LinkHandle;
    fn deref(&self) -> &LinkHandle {
        &self.handle
    }
}

impl LinkHandle {
    pub(crate) fn inner(&self) -> &Inner {
        &self.inner
    }

    pub(crate) fn command_lock(&self, command: u32) -> Arc<tokio::sync::Mutex<()>> {
        let mut locks = self.inner.command_locks.lock().expect("command locks");
        Arc::clone(locks.entry(command).or_default())
    }

    /// Our system id.
    pub fn system_id(&self) -> u8 {
        self.inner.config.system_id
    }

    /// The link's configuration.
    pub fn config(&self) -> &LinkConfig {
        &self.inner.config
    }

    /// The bound local address of a UDP link (`udpin:...:0` picks a free port).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.inner.local_addr
    }

    /// The origin of the `f64` seconds the link reports.
    pub fn epoch(&self) -> Instant {
        self.inner.epoch
    }

    /// `t` in seconds since [`LinkHandle::epoch`] (the core's clock).
    pub fn seconds(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.inner.epoch).as_secs_f64()
    }

    /// Encodes (and signs) `msg` and writes it.
    ///
    /// # Errors
    /// [`LinkError::Io`] on a write failure. A `udpin` link that has not heard its peer yet
    /// drops the frame silently (counted in `tx_no_peer`).
    pub async fn send(&self, msg: &MavMessage) -> Result<(), LinkError> {
        let stats = &self.inner.stats;
        let mut tx = self.inner.tx.lock().await;
        let bytes = tx.encoder.encode(msg);
        if tx.writer.write(&bytes, stats).await? {
            LinkStats::add(&stats.tx_frames, 1);
            LinkStats::add(&stats.tx_bytes, bytes.len() as u64);
            if let Some(tlog) = &self.inner.tlog {
                tlog.lock().expect("tlog lock").write_frame(&bytes);
            }
        } else {
            LinkStats::add(&stats.tx_no_peer, 1);
        }
        Ok(())
    }

    /// Runs `cmd` on the autopilot with the command protocol (see [`super::command`]).
    ///
    /// # Errors
    /// [`LinkError::Io`] / [`LinkError::Closed`]; a refusal or a timeout is an `Ok` outcome.
    pub async fn command(&self, cmd: Command) -> Result<CommandOutcome, LinkError> {
        let c = &self.inner.config;
        command::run(self, cmd, (c.target_system, c.target_component), &c.command).await
    }

    /// Runs `cmd` on another system/component (component 0: any component may ack).
    ///
    /// # Errors
    /// As [`LinkHandle::command`].
    pub async fn command_to(&self, cmd: Command, system: u8, component: u8) -> Result<CommandOutcome, LinkError> {
        command::run(self, cmd, (system, component), &self.inner.config.command).await
    }

    /// The autopilot's latest state; `changed()` wakes on every update.
    pub fn state(&self) -> watch::Receiver<VehicleState> {
        self.inner.state_rx.clone()
    }

    /// Link events (found, lost, regained, rebooted, mode changed) from now on.
    pub fn events(&self) -> broadcast::Receiver<LinkEvent> {
        self.inner.events_tx.subscribe()
    }

    /// Every valid frame received from now on (any sender). Slow subscribers lag (see
    /// `broadcast`), they never slow the link.
    pub fn frames(&self) -> broadcast::Receiver<Arc<Frame>> {
        self.inner.frames_tx.subscribe()
    }

    /// Target observations from `LANDING_TARGET` messages, from now on.
    pub fn landing_targets(&self) -> broadcast::Receiver<landing_target::LandingTarget> {
        self.inner.targets_tx.subscribe()
    }

    /// The outcome of each stream request of the latest round.
    pub fn stream_requests(&self) -> watch::Receiver<Vec<(StreamRequest, CommandOutcome)>> {
        self.inner.streams_tx.subscribe()
    }

    /// The link's counters now.
    pub fn stats(&self) -> LinkStatsSnapshot {
        self.inner.stats.snapshot()
    }

    /// Counts a command addressed to us from an untrusted system.
    pub fn count_untrusted_command(&self) {
        LinkStats::add(&self.inner.stats.untrusted_commands, 1);
    }

    /// Sends one velocity setpoint now (see [`super::setpoint`] for the frame).
    ///
    /// # Errors
    /// [`LinkError::Setpoint`] for a non-finite setpoint or a LOCAL_NED frame without yaw;
    /// [`LinkError::Io`] on a write failure.
    pub async fn send_setpoint(&self, sp: &Setpoint) -> Result<(), LinkError> {
        let c = &self.inner.config;
        let yaw = self.inner.state_rx.borrow().attitude.map(|a| a.value.yaw_rad);
        let ms = (Instant::now().saturating_duration_since(self.inner.epoch).as_millis() & 0xFFFF_FFFF) as u32;
        let msg = setpoint_message(sp, c.setpoint_frame, yaw, ms, (c.target_system, c.target_component))?;
        self.send(&msg).await
    }

    /// Starts streaming `initial` (then whatever [`SetpointStream::set`] says) at `rate_hz`.
    ///
    /// # Errors
    /// [`LinkError::RateTooLow`] under 10 Hz.
    pub fn stream_setpoints(&self, initial: Setpoint, rate_hz: f64) -> Result<SetpointStream, LinkError> {
        if rate_hz.is_nan() || rate_hz < 10.0 || rate_hz.is_infinite() {
            return Err(LinkError::RateTooLow(rate_hz));
        }
        let (tx, mut rx) = watch::channel(initial);
        let sent = Arc::new(AtomicU64::new(0));
        let skipped = Arc::new(AtomicU64::new(0));
        let link = self.clone();
        let (s2, k2) = (Arc::clone(&sent), Arc::clone(&skipped));
        let started = Instant::now();
        let task = tokio::spawn(async move {
            let mut iv = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
            iv.set_missed_tick_behavior(MissedTickBehavior::Skip);
            loop {
                iv.tick().await;
                let sp = *rx.borrow_and_update();
                match link.send_setpoint(&sp).await {
                    Ok(()) => {
                        s2.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(LinkError::Setpoint(_)) => {
                        k2.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => return Err(e),
                }
            }
        });
        Ok(SetpointStream { tx, sent, skipped, started, task })
    }
}

/// A setpoint stream running at a fixed rate; dropping it stops the stream (and, on PX4, leads
/// to the offboard-loss failsafe after `COM_OF_LOSS_T`).
pub struct SetpointStream {
    tx: watch::Sender<Setpoint>,
    sent: Arc<AtomicU64>,
    skipped: Arc<AtomicU64>,
    started: Instant,
    task: tokio::task::JoinHandle<Result<(), LinkError>>,
}

impl SetpointStream {
    /// Replaces the setpoint; the next tick sends it.
    pub fn set(&self, sp: Setpoint) {
        self.tx.send_replace(sp);
    }

    /// Setpoints sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Setpoints not sent because they were invalid (non-finite, or LOCAL_NED without yaw).
    pub fn skipped(&self) -> u64 {
        self.skipped.load(Ordering::Relaxed)
    }

    /// When streaming began.
    pub fn started(&self) -> Instant {
        self.started
    }

    /// Whether the stream task is still running (it stops on an I/O error).
    pub fn is_running(&self) -> bool {
        !self.task.is_finished()
    }
}

impl Drop for SetpointStream {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn heartbeat_message() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

async fn heartbeat_task(link: LinkHandle) -> Result<(), LinkError> {
    let mut iv = tokio::time::interval(link.inner.config.heartbeat_period);
    iv.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        iv.tick().await;
        link.send(&heartbeat_message()).await?;
    }
}

/// Between two TIMESYNC requests.
const TIMESYNC_PERIOD: Duration = Duration::from_secs(1);

/// Asks the autopilot for a TIMESYNC once a second (`tc1 = 0`, `ts1` = our clock in ns since
/// the link's epoch); its answer (`tc1` its clock, `ts1` ours back) gives the round trip
/// ([`VehicleState::round_trip_s`]), from which the daemon takes the link's one-way delay
/// (`clock::ClockSync::set_link_delay`). PX4 answers TIMESYNC (AUTOPILOTS.md), so does the mock.
async fn timesync_task(link: LinkHandle) -> Result<(), LinkError> {
    let mut iv = tokio::time::interval(TIMESYNC_PERIOD);
    iv.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        iv.tick().await;
        let ts1 = (link.seconds(Instant::now()) * 1e9) as i64;
        link.send(&MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1 })).await?;
    }
}

async fn streams_task(link: LinkHandle, mut events: broadcast::Receiver<LinkEvent>) -> Result<(), LinkError> {
    loop {
        match events.recv().await {
            Ok(LinkEvent::Found | LinkEvent::Regained | LinkEvent::Rebooted) => {}
            Ok(_) => continue,
            Err(broadcast::error::RecvError::Lagged(_)) => {} // missed something: ask again to be safe
            Err(broadcast::error::RecvError::Closed) => return Ok(()),
        }
        let mut results = Vec::new();
        for req in link.inner.config.streams.clone() {
            let outcome = link.command(Command::set_message_interval(req.message_id, req.rate_hz)).await?;
            results.push((req, outcome));
        }
        link.inner.streams_tx.send_replace(results);
    }
}

async fn receive_task(
    link: LinkHandle,
    mut reader: Reader,
    mut decoder: Decoder,
    mut tracker: StateTracker,
    state_tx: watch::Sender<VehicleState>,
) -> Result<(), LinkError> {
    let inner = &link.inner;
    let mut buf = vec![0u8; 65_536];
    let mut frames = Vec::new();
    let mut history = landing_target::PoseHistory::default();
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            chunk = reader.read(&mut buf, &inner.stats) => {
                let now = Instant::now();
                match chunk? {
                    Chunk::Datagram(n, from) => {
                        decoder.push_datagram(&buf[..n], &mut frames);
                        // A `udpin` link pins the address its autopilot speaks from: while that
                        // autopilot is heard, a datagram from elsewhere is not its, whatever ids
                        // its frames claim (a forged HEARTBEAT from another port: issue 12). After
                        // a link loss the next autopilot frame may come from a new address (a
                        // restarted SITL).
                        let heard = tracker.state().link == LinkStatus::Up;
                        if reader.learns_peer() && heard && reader.peer().is_some_and(|p| p != from) {
                            LinkStats::add(&inner.stats.foreign_datagrams, 1);
                            frames.clear();
                        } else if frames.iter().any(|f| tracker.is_autopilot(&f.header)) {
                            reader.set_peer(from);
                        }
                    }
                    Chunk::Stream(n) => decoder.push_stream(&buf[..n], &mut frames),
                }
                let mut changed = false;
                for frame in frames.drain(..) {
                    changed |= on_frame(&link, &mut tracker, &mut history, frame, now);
                }
                if changed {
                    state_tx.send_replace(tracker.state().clone());
                }
            }
            _ = tick.tick() => {
                if let Some(ev) = tracker.on_tick(Instant::now()) {
                    state_tx.send_replace(tracker.state().clone());
                    let _ = inner.events_tx.send(ev);
                }
                if let Some(t) = &inner.tlog {
                    t.lock().expect("tlog lock").flush();
                }
            }
        }
    }
}

/// Handles one valid frame; returns whether the vehicle state changed.
fn on_frame(link: &LinkHandle, tracker: &mut StateTracker, history: &mut landing_target::PoseHistory, frame: Frame, now: Instant) -> bool {
    let inner = &link.inner;
    if let Some(t) = &inner.tlog {
        t.lock().expect("tlog lock").write_frame(&frame.raw);
    }
    let mut changed = false;
    if tracker.is_autopilot(&frame.header) {
        let (events, c) = tracker.on_message(&frame.header, &frame.message, now);
        changed = c;
        for ev in events {
            let _ = inner.events_tx.send(ev);
        }
        match &frame.message {
            MavMessage::ATTITUDE(m) => {
                if let Some(a) = tracker.state().attitude {
                    history.push_attitude(m.time_boot_ms, a.value);
                }
            }
            // The answer to our TIMESYNC: our `ts1` back (a request of its own has tc1 = 0).
            MavMessage::TIMESYNC(t) if t.tc1 != 0 && t.ts1 > 0 => {
                let rtt = link.seconds(now) - t.ts1 as f64 / 1e9;
                if rtt < 10.0 * TIMESYNC_PERIOD.as_secs_f64() {
                    tracker.on_round_trip(rtt);
                    changed = true;
                }
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                if let Some(p) = tracker.state().position_ned_m {
                    history.push_position(m.time_boot_ms, p.value);
                }
            }
            _ => {}
        }
    } else {
        LinkStats::add(&inner.stats.other_source_frames, 1);
    }
    match &frame.message {
        MavMessage::COMMAND_ACK(ack) => {
            let _ = inner.acks_tx.send((frame.header, ack.clone()));
        }
        // Only the vehicle's own system may say where the deck is: the autopilot, or a detector
        // component on the same vehicle (MAVLink gives a vehicle's components one system id).
        MavMessage::LANDING_TARGET(_) if frame.header.system_id != tracker.target_system() as u32 => {
            LinkStats::add(&inner.stats.landing_target_untrusted, 1);
        }
        MavMessage::LANDING_TARGET(lt) => match {
            let unix = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
            let stamp = match landing_target::CaptureStamp::read(lt.time_usec, unix) {
                // Another component's boot clock (a detector of its own) is not the autopilot's.
                landing_target::CaptureStamp::Boot(_) if !tracker.is_autopilot(&frame.header) => landing_target::CaptureStamp::Arrival,
                s => s,
            };
            let at = stamp.boot_time_s(tracker.state(), now);
            landing_target::convert_at(lt, tracker.state(), history, at).map(|(p, yaw)| (p, yaw, stamp))
        } {
            Ok((p, board_yaw_level_rad, stamp)) => {
                let _ = inner.targets_tx.send(landing_target::LandingTarget { position_level_m: p, board_yaw_level_rad, stamp, received: now });
            }
            Err(_) => LinkStats::add(&inner.stats.landing_target_rejected, 1),
        },
        _ => {}
    }
    let _ = inner.frames_tx.send(Arc::new(frame));
    changed
}
