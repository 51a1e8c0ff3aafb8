//! The control loop task: the one owner of the controller core and of the OFFBOARD setpoint
//! stream.
//!
//! Every tick (`controller.control.rate_hz`, `MissedTickBehavior::Skip`): take the telemetry
//! samples that arrived since the last tick (times already on the daemon's clock), the
//! `LANDING_TARGET` observations, at most one mission command; tick the core; act on its output;
//! publish the status; send a CSV row; ping the systemd watchdog (once a second).
//!
//! OFFBOARD, PX4's way (the daemon's [`Offboard`] state):
//! - `land`: the stream starts with a zero (hover) setpoint, [`px4::enter_offboard`] asks for
//!   OFFBOARD after `mission.offboard_min_stream_s`; once the heartbeat shows OFFBOARD the core
//!   gets `MissionCommand::Start` and its setpoints are streamed. A refusal stops the stream and
//!   the `land` reply says why. The core never runs a mission the vehicle does not fly.
//! - the core goes inactive (abort, explore timeout) or `abort`/shutdown: the stream keeps
//!   hovering while `DO_SET_MODE` asks for Hold (AUTO.LOITER); then it stops.
//! - PX4 leaves OFFBOARD by itself (failsafe, pilot) or the link is lost: the stream stops at
//!   once, the core is aborted, the status says why.
//! - Touchdown: the core asks for a disarm; the daemon sends it once the autopilot's land
//!   detector reports ON_GROUND (until then the core keeps pressing down), retrying once a
//!   second; the stream stops when the vehicle is disarmed (PX4's own auto-disarm counts too).
//!
//! Commands that wait for the autopilot (OFFBOARD entry, hold, disarm) run in their own small
//! tasks and report back on a channel, so the loop never blocks on the link.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use crate::core::{Controller, Output};
use crate::link::companion::{describe, describe_offboard, landed, landed_state_name};
use crate::link::px4::{self, OffboardConfig, OffboardLoss, OffboardOutcome};
use crate::link::{CommandOutcome, LinkError, LinkHandle, LinkStatus, Px4Mode, SetpointStream, VehicleState};
use crate::mission::Phase;
use crate::types::{Attitude, Inputs, MissionCommand, Setpoint, TargetObservation, Timed};

use super::config::DaemonConfig;
use super::csv::{self, TickInputs};
use super::status::{DaemonStatus, LinkReport};
use crate::vision::pipeline::CameraHealth;
use super::{MissionRequest, Sample};

/// The daemon's hold on OFFBOARD.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offboard {
    /// No stream.
    Off,
    /// Streaming a hover setpoint, OFFBOARD requested.
    Entering,
    /// OFFBOARD confirmed; the core's setpoints are flown.
    Engaged,
    /// Streaming a hover setpoint while Hold is requested.
    Leaving,
}

impl Offboard {
    fn name(self) -> &'static str {
        match self {
            Offboard::Off => "off",
            Offboard::Entering => "entering",
            Offboard::Engaged => "engaged",
            Offboard::Leaving => "leaving",
        }
    }
}

/// Results of the helper tasks.
enum Done {
    Offboard(Result<OffboardOutcome, LinkError>),
    Hold(Result<CommandOutcome, LinkError>),
    Disarm(Result<CommandOutcome, LinkError>),
}

type Reply = oneshot::Sender<Result<String, String>>;

/// Disarm attempts after touchdown, one a second (PX4's own auto-disarm, `COM_DISARM_LAND`,
/// follows 2 s after its land detector in any case).
const MAX_DISARM_ATTEMPTS: u32 = 5;
/// How long Touchdown presses without the autopilot's ON_GROUND before the daemon says so in
/// `last_error` (PX4 SIH: ON_GROUND 0.4–0.9 s after contact when its conditions hold).
const LAND_DETECTOR_PATIENCE: Duration = Duration::from_secs(5);

/// What the loop is given by the daemon.
pub(crate) struct Channels {
    pub samples: mpsc::Receiver<Sample>,
    pub mission: mpsc::Receiver<MissionRequest>,
    pub status: watch::Sender<DaemonStatus>,
    pub csv: Option<mpsc::Sender<String>>,
    pub shutdown: watch::Receiver<bool>,
    /// Board poses from the vision pipeline (`[camera]` set), and its health for `status`.
    pub camera: Option<mpsc::Receiver<TargetObservation>>,
    pub camera_health: Option<Arc<std::sync::Mutex<CameraHealth>>>,
    /// The telemetry's fit of the autopilot's clock (for `status`).
    pub clock: crate::clock::SharedClock,
}

pub(crate) struct ControlLoop {
    link: LinkHandle,
    config: Arc<DaemonConfig>,
    core: Controller,
    offboard_cfg: OffboardConfig,
    offboard: Offboard,
    stream: Option<Arc<SetpointStream>>,
    entry: Option<JoinHandle<()>>,
    done_tx: mpsc::UnboundedSender<Done>,
    done_rx: mpsc::UnboundedReceiver<Done>,
    pending_start: Option<Reply>,
    pending_abort: Vec<Reply>,
    queued: Option<MissionCommand>,
    /// Touchdown: disarm attempts so far, and when the next one is due (PX4 refuses a disarm
    /// until its own land detector agrees, ~0.5 s after the core's touchdown rule).
    disarm_attempts: u32,
    disarm_due: Option<Instant>,
    /// Touchdown: the core's rule fired but the autopilot does not report ON_GROUND yet; since
    /// when, and whether the long wait was reported.
    awaiting_land_detector: Option<Instant>,
    land_detector_reported: bool,
    last_error: Option<String>,
    ticks: u64,
    ticks_late: u64,
    setpoints_sent_before: u64,
    last_link: LinkStatus,
    // Samples of this tick.
    attitude: Vec<Timed<Attitude>>,
    velocity: Vec<Timed<nalgebra::Vector3<f64>>>,
    position: Vec<Timed<nalgebra::Vector3<f64>>>,
    range: Vec<Timed<f64>>,
    observations: Vec<TargetObservation>,
    last_attitude: Option<Timed<Attitude>>,
}

impl ControlLoop {
    pub(crate) fn new(link: LinkHandle, config: Arc<DaemonConfig>, core: Controller) -> Self {
        let (done_tx, done_rx) = mpsc::unbounded_channel();
        let offboard_cfg = OffboardConfig {
            min_stream: Duration::from_secs_f64(config.mission.offboard_min_stream_s),
            confirm_timeout: Duration::from_secs_f64(config.mission.offboard_confirm_timeout_s),
        };
        Self {
            link,
            config,
            core,
            offboard_cfg,
            offboard: Offboard::Off,
            stream: None,
            entry: None,
            done_tx,
            done_rx,
            pending_start: None,
            pending_abort: Vec::new(),
            queued: None,
            disarm_attempts: 0,
            disarm_due: None,
            awaiting_land_detector: None,
            land_detector_reported: false,
            last_error: None,
            ticks: 0,
            ticks_late: 0,
            setpoints_sent_before: 0,
            last_link: LinkStatus::Waiting,
            attitude: Vec::new(),
            velocity: Vec::new(),
            position: Vec::new(),
            range: Vec::new(),
            observations: Vec::new(),
            last_attitude: None,
        }
    }

    /// Runs until shutdown; then hands the vehicle back (Hold) if it was flying OFFBOARD.
    pub(crate) async fn run(mut self, mut ch: Channels) {
        let period = Duration::from_secs_f64(self.core.config().control.period_s());
        let mut interval = tokio::time::interval(period);
        interval.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut last_tick: Option<Instant> = None;
        let mut last_watchdog = Instant::now() - Duration::from_secs(10);
        let mut shutdown = ch.shutdown.clone();
        loop {
            tokio::select! {
                biased;
                _ = super::stopped(&mut shutdown) => break,
                t = interval.tick() => {
                    if let Some(prev) = last_tick {
                        let missed = (t.saturating_duration_since(prev).as_secs_f64() / period.as_secs_f64()).round() as u64;
                        self.ticks_late += missed.saturating_sub(1);
                    }
                    last_tick = Some(t);
                    self.tick(&mut ch);
                    if last_watchdog.elapsed() >= Duration::from_secs(1) {
                        let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                        last_watchdog = Instant::now();
                    }
                }
            }
        }
        self.shutdown(&mut ch).await;
    }

    fn state(&self) -> VehicleState {
        self.link.state().borrow().clone()
    }

    fn spawn_done<F>(&self, f: F) -> JoinHandle<()>
    where
        F: std::future::Future<Output = Done> + Send + 'static,
    {
        let tx = self.done_tx.clone();
        tokio::spawn(async move {
            let _ = tx.send(f.await);
        })
    }

    fn stop_stream(&mut self) {
        if let Some(e) = self.entry.take() {
            e.abort();
        }
        if let Some(s) = self.stream.take() {
            self.setpoints_sent_before += s.sent();
        }
        self.offboard = Offboard::Off;
    }

    fn fail(&mut self, text: String) {
        tracing::warn!("{text}");
        self.last_error = Some(text);
    }

    fn answer_aborts(&mut self, r: Result<String, String>) {
        for tx in self.pending_abort.drain(..) {
            let _ = tx.send(r.clone());
        }
    }

    /// Starts the hover stream and the OFFBOARD request.
    fn begin_offboard(&mut self) -> Result<(), String> {
        let stream = self.link.stream_setpoints(Setpoint::default(), self.config.link.setpoint_rate_hz).map_err(|e| e.to_string())?;
        let stream = Arc::new(stream);
        let (link, s, cfg) = (self.link.clone(), Arc::clone(&stream), self.offboard_cfg);
        self.entry = Some(self.spawn_done(async move { Done::Offboard(px4::enter_offboard(&link, &s, &cfg).await) }));
        self.stream = Some(stream);
        self.offboard = Offboard::Entering;
        tracing::info!("OFFBOARD: streaming a hover setpoint, switching in {:.1} s", self.offboard_cfg.min_stream.as_secs_f64());
        Ok(())
    }

    /// Keeps hovering and asks for Hold; the stream stops when the answer comes.
    fn begin_leaving(&mut self) {
        if let Some(e) = self.entry.take() {
            e.abort();
        }
        if let Some(s) = &self.stream {
            s.set(Setpoint::default());
        }
        self.offboard = Offboard::Leaving;
        let link = self.link.clone();
        self.spawn_done(async move { Done::Hold(link.command(px4::set_mode(Px4Mode::HOLD)).await) });
        tracing::info!("handing the vehicle back: Hold (AUTO.LOITER) requested");
    }

    fn on_done(&mut self, done: Done) {
        match done {
            Done::Offboard(r) => {
                self.entry = None;
                if self.offboard != Offboard::Entering {
                    return;
                }
                match r {
                    Ok(OffboardOutcome::Engaged) => {
                        tracing::info!("OFFBOARD engaged: landing mission started");
                        self.offboard = Offboard::Engaged;
                        self.queued = Some(MissionCommand::Start);
                        if let Some(tx) = self.pending_start.take() {
                            let _ = tx.send(Ok("landing mission started (OFFBOARD engaged)".into()));
                        }
                    }
                    other => {
                        let why = match other {
                            Ok(o) => format!("OFFBOARD {}", describe_offboard(&o)),
                            Err(e) => format!("OFFBOARD: {e}"),
                        };
                        let text = format!("land refused by the autopilot: {why}");
                        self.fail(text.clone());
                        // PX4 may have switched just as the confirmation timed out: ask for Hold.
                        self.begin_leaving();
                        if let Some(tx) = self.pending_start.take() {
                            let _ = tx.send(Err(text));
                        }
                    }
                }
            }
            Done::Hold(r) => {
                if self.offboard != Offboard::Leaving {
                    return;
                }
                let result = match r {
                    Ok(CommandOutcome::Accepted) => Ok("landing mission stopped; the vehicle is in Hold (AUTO.LOITER)".to_string()),
                    Ok(o) => Err(format!("landing mission stopped, but Hold {} (the autopilot's failsafe takes over)", describe(&o))),
                    Err(e) => Err(format!("landing mission stopped, but Hold could not be sent: {e}")),
                };
                match &result {
                    Ok(t) => tracing::info!("{t}"),
                    Err(t) => self.fail(t.clone()),
                }
                self.stop_stream();
                self.answer_aborts(result);
            }
            Done::Disarm(r) => {
                let retry = self.disarm_attempts < MAX_DISARM_ATTEMPTS;
                match r {
                    Ok(CommandOutcome::Accepted) => tracing::info!("touchdown: disarm accepted"),
                    Ok(o) if retry => tracing::info!("touchdown: disarm {}; retrying in 1 s", describe(&o)),
                    Ok(o) => self.fail(format!("touchdown: disarm {} ({MAX_DISARM_ATTEMPTS} attempts)", describe(&o))),
                    Err(e) => self.fail(format!("touchdown: disarm: {e}")),
                }
                self.disarm_due = retry.then(|| Instant::now() + Duration::from_secs(1));
            }
        }
    }

    /// Takes at most one mission request; returns the command for the core, if any.
    fn accept(&mut self, req: MissionRequest, state: &VehicleState) {
        let MissionRequest { command, reply } = req;
        match command {
            MissionCommand::Start => {
                if state.link != LinkStatus::Up {
                    let _ = reply.send(Err("land: the autopilot is not connected".into()));
                } else if state.armed != Some(true) {
                    let _ = reply.send(Err("land: the vehicle is not armed (arm and take off first)".into()));
                } else if landed(state) == Some(true) {
                    let _ = reply.send(Err("land: the vehicle is on the ground (take off first)".into()));
                } else if self.core.phase().is_flying() || self.offboard == Offboard::Engaged {
                    let _ = reply.send(Ok("the landing mission is already running".into()));
                } else if self.offboard == Offboard::Entering {
                    let _ = reply.send(Ok("the landing mission is starting (OFFBOARD requested)".into()));
                } else if self.offboard == Offboard::Leaving {
                    let _ = reply.send(Err("land: the previous mission is still handing over to Hold; try again".into()));
                } else {
                    match self.begin_offboard() {
                        Ok(()) => self.pending_start = Some(reply),
                        Err(e) => {
                            let _ = reply.send(Err(format!("land: {e}")));
                        }
                    }
                }
            }
            MissionCommand::Abort => match self.offboard {
                Offboard::Off => {
                    let text = if self.core.phase() == Phase::Idle { "no landing mission was running" } else { "landing mission stopped" };
                    if self.core.phase().is_flying() || self.core.phase() == Phase::Touchdown {
                        self.queued = Some(MissionCommand::Abort);
                    }
                    let _ = reply.send(Ok(text.into()));
                }
                Offboard::Entering | Offboard::Engaged => {
                    tracing::info!("abort requested");
                    if let Some(tx) = self.pending_start.take() {
                        let _ = tx.send(Err("land: aborted".into()));
                    }
                    self.queued = Some(MissionCommand::Abort);
                    self.pending_abort.push(reply);
                    self.begin_leaving();
                }
                Offboard::Leaving => self.pending_abort.push(reply),
            },
        }
    }

    fn tick(&mut self, ch: &mut Channels) {
        let now = Instant::now();
        let now_s = self.link.seconds(now);
        while let Ok(d) = self.done_rx.try_recv() {
            self.on_done(d);
        }
        let state = self.state();

        // Link events that stop the mission.
        if state.link != self.last_link {
            match state.link {
                LinkStatus::Up => tracing::info!("link: autopilot heard ({})", self.config.link.address),
                LinkStatus::Lost => tracing::warn!("link: no heartbeat for {} s", self.config.link.link_loss_timeout_s),
                LinkStatus::Waiting => {}
            }
            self.last_link = state.link;
        }
        if state.link == LinkStatus::Lost && (self.offboard != Offboard::Off || self.core.phase().is_flying()) {
            self.stop_stream();
            self.fail("link to the autopilot lost: landing mission stopped".into());
            self.queued = Some(MissionCommand::Abort);
            if let Some(tx) = self.pending_start.take() {
                let _ = tx.send(Err("land: the link to the autopilot was lost".into()));
            }
            self.answer_aborts(Ok("landing mission stopped (link lost)".into()));
        }
        if self.offboard == Offboard::Engaged {
            if let Some(loss) = px4::offboard_loss(&state) {
                let touchdown = self.core.phase() == Phase::Touchdown;
                self.stop_stream();
                match loss {
                    OffboardLoss::Disarmed if touchdown => tracing::info!("touchdown: the vehicle is disarmed"),
                    OffboardLoss::ModeChanged(m) => {
                        self.fail(format!("the autopilot left OFFBOARD (now {}): landing mission stopped", m.name()));
                        self.queued = Some(MissionCommand::Abort);
                    }
                    OffboardLoss::Disarmed => {
                        self.fail("the vehicle disarmed during the mission: landing mission stopped".into());
                        self.queued = Some(MissionCommand::Abort);
                    }
                    OffboardLoss::LinkLost => {
                        self.fail("link to the autopilot lost: landing mission stopped".into());
                        self.queued = Some(MissionCommand::Abort);
                    }
                }
            }
        }
        if let Some(s) = &self.stream {
            if !s.is_running() {
                self.stop_stream();
                self.fail("the setpoint stream stopped (link I/O error): landing mission stopped".into());
                self.queued = Some(MissionCommand::Abort);
            }
        }

        let mut command = self.queued.take();
        if command.is_none() {
            if let Ok(req) = ch.mission.try_recv() {
                self.accept(req, &state);
                command = self.queued.take();
            }
        }

        // Gather this tick's samples.
        self.attitude.clear();
        self.velocity.clear();
        self.position.clear();
        self.range.clear();
        self.observations.clear();
        let use_landing_target = ch.camera.is_none() || self.config.camera.landing_target;
        while let Ok(s) = ch.samples.try_recv() {
            match s {
                Sample::Attitude(a) => {
                    self.last_attitude = Some(a);
                    self.attitude.push(a)
                }
                Sample::Velocity(v) => self.velocity.push(v),
                Sample::Position(p) => self.position.push(p),
                Sample::Range(r) => self.range.push(r),
                // LANDING_TARGET: used without a camera, or with one when
                // `camera.landing_target` says so.
                Sample::Target(o) => {
                    if use_landing_target {
                        self.observations.push(o)
                    }
                }
            }
        }
        if let Some(rx) = ch.camera.as_mut() {
            while let Ok(o) = rx.try_recv() {
                self.observations.push(o);
            }
        }
        let landed_flag = landed(&state);
        let out = self.core.tick(&Inputs {
            now_s,
            attitude: &self.attitude,
            velocity_ned_mps: &self.velocity,
            position_ned_m: &self.position,
            range_m: &self.range,
            landed: landed_flag,
            observations: &self.observations,
            command,
        });
        self.ticks += 1;
        if let Some(t) = out.transition {
            tracing::info!(
                "phase {:?} -> {:?} ({:?}) at height {}",
                t.from,
                t.to,
                t.reason,
                out.status.height_m.map(|h| format!("{h:.2} m")).unwrap_or_else(|| "unknown".into())
            );
        }
        self.act(&out, &state);
        self.publish(&out, &state, now_s, ch, landed_flag);
    }

    fn act(&mut self, out: &Output, state: &VehicleState) {
        match self.offboard {
            Offboard::Engaged if out.active => {
                if let Some(s) = &self.stream {
                    s.set(out.setpoint);
                }
            }
            Offboard::Engaged => self.begin_leaving(),
            Offboard::Entering | Offboard::Leaving | Offboard::Off => {}
        }
        if out.phase == Phase::Touchdown {
            let due = self.disarm_attempts == 0 || self.disarm_due.is_some_and(|t| Instant::now() >= t);
            // The autopilot's land detector must agree first: PX4 refuses a disarm before it
            // reports ON_GROUND ("Disarming denied: not landed", AUTOPILOTS.md), and a disarm
            // asked in the air on our rule alone would drop the vehicle. An autopilot that sends
            // no EXTENDED_SYS_STATE (landed unknown) is disarmed on the core's rule.
            let agreed = landed(state) != Some(false);
            if !agreed && self.awaiting_land_detector.is_none() {
                self.awaiting_land_detector = Some(Instant::now());
                tracing::info!("touchdown: pressing down until the autopilot's land detector reports on ground");
            }
            let waited = self.awaiting_land_detector.map_or(Duration::ZERO, |t| t.elapsed());
            if !agreed && waited >= LAND_DETECTOR_PATIENCE && !self.land_detector_reported {
                // Still armed and pressing on the deck: safe, but not done. Say why it may be.
                self.land_detector_reported = true;
                let boat = out.status.boat_speed_mps.map_or("unknown".to_string(), |v| format!("{v:.1} m/s"));
                self.fail(format!(
                    "touchdown: the autopilot's land detector has not reported ON_GROUND {} s after touchdown (boat speed {boat}); \
                     PX4 needs the vehicle's velocity estimate below LNDMC_XY_VEL_MAX (1.5 m/s by default: raise it above the boat's speed) \
                     and a descent command of at least 1.1 x LNDMC_Z_VEL_MAX (mission.touchdown_press_mps); still pressing down",
                    LAND_DETECTOR_PATIENCE.as_secs()
                ));
            }
            if out.disarm_request && agreed && due && state.armed == Some(true) && self.disarm_attempts < MAX_DISARM_ATTEMPTS {
                self.disarm_attempts += 1;
                self.disarm_due = None;
                let link = self.link.clone();
                self.spawn_done(async move { Done::Disarm(link.command(px4::arm(false, false)).await) });
                tracing::info!("touchdown: disarming");
            }
            if state.armed == Some(false) && self.offboard != Offboard::Off {
                self.stop_stream();
            }
        } else {
            self.disarm_attempts = 0;
            self.disarm_due = None;
            self.awaiting_land_detector = None;
            self.land_detector_reported = false;
        }
        if !out.active && self.offboard == Offboard::Off && !self.pending_abort.is_empty() {
            self.answer_aborts(Ok("landing mission stopped".into()));
        }
    }

    fn publish(&mut self, out: &Output, state: &VehicleState, now_s: f64, ch: &mut Channels, landed_flag: Option<bool>) {
        let s = &out.status;
        let stats = self.link.stats();
        let now = Instant::now();
        let sent = self.setpoints_sent_before + self.stream.as_ref().map(|s| s.sent()).unwrap_or(0);
        let status = DaemonStatus {
            phase: out.phase,
            time_in_phase_s: s.time_in_phase_s,
            offboard: self.offboard.name(),
            link: LinkReport {
                status: match state.link {
                    LinkStatus::Waiting => "waiting",
                    LinkStatus::Up => "up",
                    LinkStatus::Lost => "lost",
                },
                address: self.config.link.address.clone(),
                heartbeat_age_s: state.heartbeat.map(|h| h.age(now).as_secs_f64()),
                boots: state.boots,
                rx_frames: stats.rx_frames,
                tx_frames: stats.tx_frames,
                garbage_bytes: stats.garbage_bytes,
                crc_errors: stats.crc_errors,
                unknown_messages: stats.unknown_messages,
                foreign_datagrams: stats.foreign_datagrams,
                clock_skew_ppm: ch.clock.get().map(|m| m.skew * 1e6),
            },
            armed: state.armed,
            mode: state.px4_mode.map(|m| m.name()),
            landed_state: landed_state_name(state),
            height_m: s.height_m,
            height_source: s.height_source,
            target_level_m: s.target_level_m,
            target_valid: s.target_valid,
            target_age_s: s.target_age_s,
            horizontal_error_m: s.horizontal_error_m,
            marker: s.marker,
            boat_speed_mps: s.boat_speed_mps,
            boat_velocity_ned_mps: s.boat_velocity_ned_mps,
            gains: s.gains,
            last_transition: s.last_transition,
            last_error: self.last_error.clone(),
            uptime_s: now_s,
            ticks: self.ticks,
            ticks_late: self.ticks_late,
            setpoints_sent: sent,
            camera: ch.camera_health.as_ref().map(|h| h.lock().unwrap_or_else(|e| e.into_inner()).clone()),
        };
        ch.status.send_replace(status);
        if let Some(tx) = &ch.csv {
            let inputs = TickInputs {
                link: match state.link {
                    LinkStatus::Waiting => "waiting",
                    LinkStatus::Up => "up",
                    LinkStatus::Lost => "lost",
                },
                armed: state.armed,
                offboard: self.offboard == Offboard::Engaged,
                attitude: self.last_attitude,
                velocity_ned_mps: self.velocity.last().map(|v| [v.value.x, v.value.y, v.value.z]),
                range_m: self.range.last().map(|r| r.value),
                landed: landed_flag,
                n_attitude: self.attitude.len(),
                n_velocity: self.velocity.len(),
                n_range: self.range.len(),
                n_observations: self.observations.len(),
            };
            let _ = tx.try_send(csv::row(out, &inputs));
        }
    }

    async fn shutdown(mut self, ch: &mut Channels) {
        if let Some(tx) = self.pending_start.take() {
            let _ = tx.send(Err("land: the daemon is shutting down".into()));
        }
        let state = self.state();
        if self.offboard != Offboard::Off && state.link == LinkStatus::Up {
            tracing::info!("shutdown: stopping the mission, handing the vehicle to Hold");
            if let Some(e) = self.entry.take() {
                e.abort();
            }
            if let Some(s) = &self.stream {
                s.set(Setpoint::default());
            }
            let c = &self.config.link;
            let limit = Duration::from_secs_f64(c.command_ack_timeout_s * (c.command_retries as f64 + 1.0) + 0.5);
            match tokio::time::timeout(limit, self.link.command(px4::set_mode(Px4Mode::HOLD))).await {
                Ok(Ok(CommandOutcome::Accepted)) => tracing::info!("shutdown: the vehicle is in Hold (AUTO.LOITER)"),
                Ok(Ok(o)) => tracing::warn!("shutdown: Hold {}; the autopilot's offboard failsafe takes over", describe(&o)),
                Ok(Err(e)) => tracing::warn!("shutdown: Hold could not be sent ({e}); the autopilot's offboard failsafe takes over"),
                Err(_) => tracing::warn!("shutdown: no answer to Hold; the autopilot's offboard failsafe takes over"),
            }
        }
        self.stop_stream();
        // Record the abort in the status and the CSV.
        let out = self.core.tick(&Inputs {
            now_s: self.link.seconds(Instant::now()),
            attitude: &[],
            velocity_ned_mps: &[],
            position_ned_m: &[],
            range_m: &[],
            landed: landed(&state),
            observations: &[],
            command: self.core.phase().is_flying().then_some(MissionCommand::Abort),
        });
        self.answer_aborts(Ok("landing mission stopped (daemon shutting down)".into()));
        self.publish(&out, &state, self.link.seconds(Instant::now()), ch, landed(&state));
    }
}
