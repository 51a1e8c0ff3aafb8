//! The control loop task: the one owner of the controller core, of the vehicle supervisor and
//! of the OFFBOARD setpoint stream.
//!
//! Every tick (`controller.control.rate_hz`, `MissedTickBehavior::Skip`): take the answers of the
//! commands the supervisor sent, the telemetry samples that arrived since the last tick (times
//! already on the daemon's clock), the `LANDING_TARGET` observations, at most one mission
//! request; step the supervisor ([`crate::supervisor`]: when to stream, ask for OFFBOARD, hand
//! back to Hold, disarm) and the core; carry out the supervisor's actions; publish the status;
//! send a CSV row; ping the systemd watchdog (once a second).
//!
//! The supervisor is pure; this task is its hands: it turns [`Action`]s into the setpoint stream,
//! commands (each in its own small task, answering on a channel, so the loop never blocks on the
//! link) and replies to the control socket.

use std::sync::Arc;
use std::time::Duration;

use boatland_dialect::boatland::MavSeverity;
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use crate::core::{Controller, Output};
use crate::link::companion::{describe, landed, landed_state_name};
use crate::link::px4;
use crate::link::{CommandOutcome, LinkError, LinkHandle, LinkStatus, Px4Mode, SetpointStream, VehicleState};
use crate::supervisor::{self, Action, CoreOutput, Event, Flavour, Offboard, Outcome, Request, Supervisor, SupervisorConfig};
use crate::types::{Attitude, Inputs, MissionCommand, Setpoint, TargetObservation, Timed};

use super::config::DaemonConfig;
use super::csv::{self, TickInputs};
use super::status::{DaemonStatus, LinkReport};
use crate::vision::pipeline::CameraHealth;
use super::{MissionRequest, Sample};

/// A command's answer, for the supervisor.
struct Done {
    token: u64,
    outcome: Result<CommandOutcome, LinkError>,
}

type Reply = oneshot::Sender<Result<String, String>>;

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
    supervisor: Supervisor,
    stream: Option<Arc<SetpointStream>>,
    /// Commands the supervisor sent, still out (aborted on its `Cancel`).
    commands: Vec<(u64, JoinHandle<()>)>,
    done_tx: mpsc::UnboundedSender<Done>,
    done_rx: mpsc::UnboundedReceiver<Done>,
    pending_start: Option<Reply>,
    pending_abort: Vec<Reply>,
    /// A command for the core that came after its tick (for the next).
    queued: Option<MissionCommand>,
    /// The stream asked for could not start (told to the supervisor next tick).
    stream_failed: bool,
    /// The camera's frame count and when it last grew (daemon seconds), for its dead timeout.
    camera_frames: (u64, f64),
    last_error: Option<String>,
    /// The id of the last chunked STATUSTEXT sent (never 0: 0 is a single message).
    statustext_id: u16,
    ticks: u64,
    ticks_late: u64,
    /// The gap before this tick, when the loop did not run for [`STALL_S`] or more.
    stalled: Option<f64>,
    /// When the autopilot's newest ATTITUDE arrived (its gaps are link gaps).
    attitude_arrival: Option<Instant>,
    setpoints_sent_before: u64,
    last_link: LinkStatus,
    /// The core's height estimate at the last tick (the supervisor's re-engagement height).
    last_height_m: Option<f64>,
    /// The offboard-loss failsafe as last set on the autopilot (`link.offboard_loss_action`):
    /// for which boot, the setter still running, and what came of it (for `status`).
    failsafe_boot: u32,
    failsafe_rx: Option<oneshot::Receiver<Result<String, String>>>,
    failsafe: FailsafeState,
    /// After a failure, when to try again (daemon seconds).
    failsafe_retry_at: Option<f64>,
    /// Rejected input (signing, foreign source, untrusted target or command) as last logged,
    /// and when (daemon seconds): logged at most every [`REJECTION_LOG_PERIOD_S`].
    rejections_logged: (u64, f64),
    // Samples of this tick.
    attitude: Vec<Timed<Attitude>>,
    velocity: Vec<Timed<nalgebra::Vector3<f64>>>,
    position: Vec<Timed<nalgebra::Vector3<f64>>>,
    range: Vec<Timed<f64>>,
    observations: Vec<TargetObservation>,
    last_attitude: Option<Timed<Attitude>>,
    /// The mission file (`mission.state_file`; None: empty key): when it was last written
    /// (daemon seconds; None: not since the start, and never before a first `land`), how many
    /// restarts this landing has been resumed after, and whether its write failure was logged.
    mission_file: Option<std::path::PathBuf>,
    mission_written_s: Option<f64>,
    resumes: u32,
    mission_file_error_said: bool,
}

/// While flying, the mission file is rewritten at least this often, s.
const MISSION_FILE_PERIOD_S: f64 = 1.0;

/// A gap between two control ticks this long is a stall of the daemon (its period is 50 ms;
/// a loaded machine delays ticks by tens of ms, a stopped process by seconds), s.
const STALL_S: f64 = 0.5;

/// The failsafe's PARAM_SETs are re-sent at least this many times.
const FAILSAFE_MIN_RETRIES: u8 = 9;

/// A gap between two ATTITUDE arrivals this long is a gap in the link, s (PX4 streams ATTITUDE
/// at 100 Hz, the mock at 50; 30 % loss leaves gaps of a few tens of ms).
const LINK_GAP_S: f64 = 0.3;

/// After a failed failsafe setting, the time before the next try, s.
const FAILSAFE_RETRY_S: f64 = 5.0;

/// The offboard-loss failsafe on the autopilot, as `status` shows it.
#[derive(Debug, Clone, PartialEq)]
enum FailsafeState {
    /// Not set yet (no autopilot, or the setter is running).
    Pending,
    /// `link.offboard_loss_action = "keep"`: not touched.
    Kept,
    /// Set and read back: what.
    Set(String),
    /// The autopilot did not take it: why. `land` is refused meanwhile.
    Failed(String),
}

impl FailsafeState {
    fn text(&self) -> String {
        match self {
            FailsafeState::Pending => "pending".into(),
            FailsafeState::Kept => "the autopilot's own (link.offboard_loss_action = \"keep\")".into(),
            FailsafeState::Set(t) => t.clone(),
            FailsafeState::Failed(t) => format!("FAILED: {t}"),
        }
    }
}

/// Sets PX4's offboard-loss failsafe (its action, then its timeout) and reads each back; the
/// words for `status`, or the first error.
async fn set_failsafe(link: LinkHandle, config: Arc<DaemonConfig>) -> Result<String, String> {
    use crate::link::param::{self, ParamOutcome, ParamValue};
    let l = &config.link;
    let mut wanted = Vec::new();
    if let Some(value) = l.offboard_loss_action.px4_value() {
        let words = format!("{} = {value} ({})", px4::COM_OBL_RC_ACT, format!("{:?}", l.offboard_loss_action).to_lowercase());
        wanted.push((px4::COM_OBL_RC_ACT, ParamValue::I32(value), words));
    }
    if l.offboard_loss_timeout_s > 0.0 {
        let t = l.offboard_loss_timeout_s as f32;
        wanted.push((px4::COM_OF_LOSS_T, ParamValue::F32(t), format!("{} = {t} s", px4::COM_OF_LOSS_T)));
    }
    // More patient than a command: nobody waits on it, and `land` is refused until it is set
    // (at 30 % loss each way four attempts all failed 7 % of the time; ten, 0.1 %).
    let cmd = crate::link::CommandConfig {
        ack_timeout: Duration::from_secs_f64(l.command_ack_timeout_s),
        retries: l.command_retries.max(FAILSAFE_MIN_RETRIES),
        ..Default::default()
    };
    let target = (l.autopilot_system_id, l.autopilot_component_id);
    let mut done = Vec::new();
    for (name, value, words) in wanted {
        match param::set(&link, name, value, target, &cmd).await {
            Ok(ParamOutcome::Set) => done.push(words),
            Ok(ParamOutcome::Kept(v)) => return Err(format!("the autopilot kept {name} = {v} when asked for {words}")),
            Ok(ParamOutcome::TimedOut { attempts }) => return Err(format!("no PARAM_VALUE for {name} after {attempts} PARAM_SETs ({words})")),
            Err(e) => return Err(format!("setting {words}: {e}")),
        }
    }
    Ok(format!("{}, set and read back", done.join(", ")))
}

/// The shortest time between two log lines about rejected input, s (a flood of forged
/// datagrams must not flood the journal: the counts are in `status` at any time).
const REJECTION_LOG_PERIOD_S: f64 = 5.0;

/// The supervisor's limits from the daemon's `[mission]`.
pub(crate) fn supervisor_config(config: &DaemonConfig) -> SupervisorConfig {
    let m = &config.mission;
    SupervisorConfig {
        min_stream_s: m.offboard_min_stream_s,
        confirm_timeout_s: m.offboard_confirm_timeout_s,
        disarm_attempts: m.disarm_attempts,
        disarm_retry_s: m.disarm_retry_s,
        land_detector_patience_s: m.land_detector_patience_s,
        reengage_attempts: m.reengage_attempts,
        reengage_window_s: m.reengage_window_s,
        reengage_min_height_m: m.reengage_min_height_m,
    }
}

/// The autopilot counts as talking while its ATTITUDE is younger than this, s (the dead-sensor
/// rules; the link-loss rule owns a silent link).
const TALKING_AGE_S: f64 = 0.5;

/// The vehicle as the supervisor sees it (PX4: the velocity mode is OFFBOARD), with `height_m`
/// the core's height estimate of the last tick (the levelled range less its mount, else the
/// board's depth).
fn vehicle(state: &VehicleState, height_m: Option<f64>) -> supervisor::Vehicle {
    supervisor::Vehicle {
        link: match state.link {
            LinkStatus::Waiting => supervisor::LinkState::Waiting,
            LinkStatus::Up => supervisor::LinkState::Up,
            LinkStatus::Lost => supervisor::LinkState::Lost,
        },
        armed: state.armed,
        landed: landed(state),
        in_velocity_mode: state.px4_mode.map(|m| m.is_offboard()),
        mode_name: state.px4_mode.map(|m| m.name()),
        height_m,
    }
}

/// The supervisor's request as PX4's command.
fn px4_command(request: Request) -> crate::link::Command {
    match request {
        Request::VelocityMode => px4::set_mode(Px4Mode::OFFBOARD),
        Request::Hold => px4::set_mode(Px4Mode::HOLD),
        Request::Disarm => px4::arm(false, false),
    }
}

/// A command's answer in the supervisor's words.
fn outcome(r: Result<CommandOutcome, LinkError>) -> Outcome {
    match r {
        Ok(CommandOutcome::Accepted) => Outcome::Accepted,
        Ok(o) => Outcome::NotAccepted(describe(&o)),
        Err(e) => Outcome::LinkError(e.to_string()),
    }
}

impl ControlLoop {
    pub(crate) fn new(link: LinkHandle, config: Arc<DaemonConfig>, core: Controller) -> Self {
        let (done_tx, done_rx) = mpsc::unbounded_channel();
        let mission_file = Some(config.mission.state_file.clone()).filter(|p| !p.as_os_str().is_empty());
        let supervisor = Supervisor::new(supervisor_config(&config), Flavour::Px4);
        Self {
            link,
            config,
            core,
            supervisor,
            stream: None,
            commands: Vec::new(),
            done_tx,
            done_rx,
            pending_start: None,
            pending_abort: Vec::new(),
            queued: None,
            stream_failed: false,
            camera_frames: (0, 0.0),
            last_error: None,
            statustext_id: 0,
            ticks: 0,
            ticks_late: 0,
            stalled: None,
            attitude_arrival: None,
            setpoints_sent_before: 0,
            last_link: LinkStatus::Waiting,
            last_height_m: None,
            failsafe_boot: 0,
            failsafe_rx: None,
            failsafe: FailsafeState::Pending,
            failsafe_retry_at: None,
            rejections_logged: (0, f64::NEG_INFINITY),
            attitude: Vec::new(),
            velocity: Vec::new(),
            position: Vec::new(),
            range: Vec::new(),
            observations: Vec::new(),
            last_attitude: None,
            mission_file,
            mission_written_s: None,
            resumes: 0,
            mission_file_error_said: false,
        }
    }

    /// At the first tick: a predecessor that was flying a landing (its mission file) is an
    /// outage of ours to resume from (`supervisor::Event::Restarted`), and its boat track seeds
    /// the core.
    fn read_mission_file(&mut self, now_s: f64) -> Vec<Action> {
        let Some(path) = self.mission_file.clone() else { return Vec::new() };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if let Err(e) = std::fs::create_dir_all(dir) {
                tracing::warn!("mission file {}: cannot create its directory: {e}", path.display());
            }
        }
        let file = match super::mission_file::read(&path) {
            Ok(Some(f)) => f,
            Ok(None) => return Vec::new(),
            Err(e) => {
                tracing::warn!("{e}: a landing in flight before this start is not resumed");
                return Vec::new();
            }
        };
        if !file.flying {
            return Vec::new();
        }
        let now_unix = super::mission_file::unix_now_s();
        let ago_s = now_unix - file.written_unix_s;
        tracing::warn!("the daemon before this one was flying a landing ({}) {ago_s:.1} s ago, resumed {} times", file.phase, file.resumes);
        let actions = self.supervisor.step(Event::Restarted { ago_s, resumes: file.resumes }, now_s);
        if self.supervisor.awaiting_resume() {
            self.resumes = file.resumes + 1;
            if let Some(t) = file.track {
                let seeded = self.core.seed_track(&t.to_track(now_s, now_unix), now_s);
                tracing::info!("the boat's last track ({:.1} s old): {}", now_unix - t.capture_unix_s, if seeded { "taken in" } else { "refused (too old or implausible)" });
            }
            // Said at once, so that a crash loop uses the attempts up.
            self.write_mission_file(now_s, true);
        }
        actions
    }

    /// Writes the mission file (once a `land` has started a mission, or a restart resumed one):
    /// on `force`, else when flying and it is `MISSION_FILE_PERIOD_S` old.
    fn write_mission_file(&mut self, now_s: f64, force: bool) {
        let Some(path) = self.mission_file.clone() else { return };
        let phase = self.core.phase();
        let due = self.mission_written_s.is_some_and(|t| phase.is_flying() && now_s - t >= MISSION_FILE_PERIOD_S);
        if !(force || due) {
            return;
        }
        let now_unix = super::mission_file::unix_now_s();
        let file = super::mission_file::MissionFile {
            version: super::mission_file::VERSION,
            // A resume in waiting counts as flying: a second crash before it re-engaged keeps it.
            flying: phase.is_flying() || (self.resumes > 0 && phase == crate::mission::Phase::Idle && self.mission_written_s.is_none()),
            phase: format!("{phase:?}").to_lowercase(),
            written_unix_s: now_unix,
            resumes: self.resumes,
            track: self.core.track().map(|t| super::mission_file::TrackUnix::from_track(&t, now_s, now_unix)),
        };
        match super::mission_file::write(&path, &file) {
            Ok(()) => self.mission_file_error_said = false,
            Err(e) if !self.mission_file_error_said => {
                self.mission_file_error_said = true;
                tracing::warn!("{e}: a restarted daemon would not resume this landing");
            }
            Err(_) => {}
        }
        self.mission_written_s = Some(now_s);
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
                        let gap = t.saturating_duration_since(prev).as_secs_f64();
                        let missed = (gap / period.as_secs_f64()).round() as u64;
                        self.ticks_late += missed.saturating_sub(1);
                        if gap >= STALL_S {
                            self.stalled = Some(gap);
                        }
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

    /// Carries out the supervisor's actions. `reply` is the request in hand, if any; the
    /// command for the core's next tick, if any, goes to `core_command`.
    fn apply(&mut self, actions: Vec<Action>, mut reply: Option<Reply>, core_command: &mut Option<MissionCommand>) {
        for a in actions {
            match a {
                Action::StartStream => match self.link.stream_setpoints(Setpoint::default(), self.config.link.setpoint_rate_hz) {
                    Ok(s) => self.stream = Some(Arc::new(s)),
                    // Cannot happen once the link is up (the stream only needs the link's
                    // sender); the supervisor learns of it as a stopped stream.
                    Err(e) => {
                        self.fail(format!("the setpoint stream could not start: {e}"));
                        self.stream_failed = true;
                    }
                },
                Action::Stream(sp) => {
                    if let Some(s) = &self.stream {
                        s.set(sp);
                    }
                }
                Action::StopStream => {
                    if let Some(s) = self.stream.take() {
                        self.setpoints_sent_before += s.sent();
                    }
                }
                Action::Send { token, request } => {
                    let command = px4_command(request);
                    let (link, tx) = (self.link.clone(), self.done_tx.clone());
                    let task = tokio::spawn(async move {
                        let outcome = link.command(command).await;
                        let _ = tx.send(Done { token, outcome });
                    });
                    self.commands.retain(|(_, t)| !t.is_finished());
                    self.commands.push((token, task));
                }
                Action::Cancel { token } => {
                    for (_, t) in self.commands.iter().filter(|(k, _)| *k == token) {
                        t.abort();
                    }
                    self.commands.retain(|(k, _)| *k != token);
                }
                Action::Core(c) => *core_command = Some(c),
                Action::Answer(r) => {
                    if let Some(tx) = reply.take() {
                        let _ = tx.send(r);
                    }
                }
                Action::KeepLand => self.pending_start = reply.take(),
                Action::KeepAbort => self.pending_abort.extend(reply.take()),
                Action::AnswerLand(r) => {
                    if let Some(tx) = self.pending_start.take() {
                        let _ = tx.send(r);
                    }
                }
                Action::AnswerAborts(r) => {
                    for tx in self.pending_abort.drain(..) {
                        let _ = tx.send(r.clone());
                    }
                }
                Action::Error(text) => self.fail(text),
                Action::Info(text) => tracing::info!("{text}"),
            }
        }
    }

    /// Sets the offboard-loss failsafe once per autopilot boot (when it is first heard, and
    /// again after a reboot), and takes the setter's result; after a failure (a lossy link can
    /// lose every PARAM_SET or its answer) it tries again every
    /// [`FAILSAFE_RETRY_S`] while the link is up.
    fn keep_failsafe(&mut self, state: &VehicleState, now_s: f64) {
        if let Some(rx) = self.failsafe_rx.as_mut() {
            match rx.try_recv() {
                Ok(Ok(text)) => {
                    tracing::info!("failsafe: {text}");
                    self.failsafe = FailsafeState::Set(text);
                    self.failsafe_rx = None;
                }
                Ok(Err(why)) => {
                    if !matches!(self.failsafe, FailsafeState::Failed(_)) {
                        self.fail(format!("failsafe: {why}; `land` is refused until it is set (trying again every {FAILSAFE_RETRY_S} s)"));
                    }
                    self.failsafe = FailsafeState::Failed(why);
                    self.failsafe_rx = None;
                    self.failsafe_retry_at = Some(now_s + FAILSAFE_RETRY_S);
                }
                Err(oneshot::error::TryRecvError::Empty) => {}
                Err(oneshot::error::TryRecvError::Closed) => self.failsafe_rx = None,
            }
        }
        let retry = self.failsafe_rx.is_none() && self.failsafe_retry_at.is_some_and(|t| now_s >= t);
        if state.link != LinkStatus::Up || (state.boots == self.failsafe_boot && !retry) {
            return;
        }
        self.failsafe_boot = state.boots;
        self.failsafe_retry_at = None;
        if self.config.link.offboard_loss_action.px4_value().is_none() && self.config.link.offboard_loss_timeout_s <= 0.0 {
            self.failsafe = FailsafeState::Kept;
            return;
        }
        let (tx, rx) = oneshot::channel();
        let (link, config) = (self.link.clone(), Arc::clone(&self.config));
        tokio::spawn(async move {
            let _ = tx.send(set_failsafe(link, config).await);
        });
        if !matches!(self.failsafe, FailsafeState::Failed(_)) {
            self.failsafe = FailsafeState::Pending;
        }
        self.failsafe_rx = Some(rx);
    }

    /// A failure: logged, in `status`'s `last_error`, and told to the autopilot's side as a
    /// STATUSTEXT (WARNING, "boatland: ...", long text in chunks), so that a ground station
    /// behind an autopilot that forwards it (PX4: `MAV_x_FORWARD` on the companion's instance)
    /// shows why the landing stopped.
    fn fail(&mut self, text: String) {
        tracing::warn!("{text}");
        self.statustext_id = self.statustext_id.wrapping_add(1).max(1);
        let msgs = px4::statustext(MavSeverity::MAV_SEVERITY_WARNING, &format!("boatland: {text}"), self.statustext_id);
        let link = self.link.clone();
        tokio::spawn(async move {
            for m in msgs {
                if link.send(&m).await.is_err() {
                    break;
                }
            }
        });
        self.last_error = Some(text);
    }

    fn tick(&mut self, ch: &mut Channels) {
        let now = Instant::now();
        let now_s = self.link.seconds(now);
        if self.ticks == 0 {
            let actions = self.read_mission_file(now_s);
            let mut none = None;
            self.apply(actions, None, &mut none);
        }
        let mut command = self.queued.take();
        while let Ok(d) = self.done_rx.try_recv() {
            self.commands.retain(|(k, _)| *k != d.token);
            let actions = self.supervisor.step(Event::Done { token: d.token, outcome: outcome(d.outcome) }, now_s);
            self.apply(actions, None, &mut command);
        }
        let state = self.state();
        // ATTITUDE streams at 50-100 Hz: a gap of LINK_GAP_S between two is the link's, not a
        // lost message; unless the daemon itself stalled (then nothing was read meanwhile).
        let mut link_gap_s = None;
        if let Some(a) = state.attitude.filter(|a| Some(a.received) != self.attitude_arrival) {
            link_gap_s = self.attitude_arrival.map(|p| a.received.saturating_duration_since(p).as_secs_f64()).filter(|g| *g >= LINK_GAP_S);
            self.attitude_arrival = Some(a.received);
        }
        if let Some(gap_s) = self.stalled.take() {
            tracing::warn!("control loop: no tick for {gap_s:.2} s (the daemon was stopped or starved)");
            // The link's backlog read after the stall is not a gap of the link.
            self.attitude_arrival = None;
            let actions = self.supervisor.step(Event::Stalled { gap_s }, now_s);
            self.apply(actions, None, &mut command);
        } else if let Some(gap_s) = link_gap_s {
            tracing::warn!("link: nothing from the autopilot for {gap_s:.2} s");
            let actions = self.supervisor.step(Event::LinkGap { gap_s }, now_s);
            self.apply(actions, None, &mut command);
        }

        if state.link != self.last_link {
            match state.link {
                LinkStatus::Up => tracing::info!("link: autopilot heard ({})", self.config.link.address),
                LinkStatus::Lost => tracing::warn!("link: nothing from the autopilot for {} s", self.config.link.link_loss_timeout_s),
                LinkStatus::Waiting => {}
            }
            self.last_link = state.link;
        }
        self.keep_failsafe(&state, now_s);
        let seen = vehicle(&state, self.last_height_m);
        let actions = self.supervisor.step(Event::Vehicle { vehicle: &seen, phase: self.core.phase() }, now_s);
        self.apply(actions, None, &mut command);
        if std::mem::take(&mut self.stream_failed) || self.stream.as_ref().is_some_and(|s| !s.is_running()) {
            let actions = self.supervisor.step(Event::StreamStopped, now_s);
            self.apply(actions, None, &mut command);
        }

        // A dead camera stops a mission that flies on it alone (`camera.dead_timeout_s`).
        if let Some(h) = &ch.camera_health {
            let frames = h.lock().unwrap_or_else(|e| e.into_inner()).frames;
            if frames != self.camera_frames.0 {
                self.camera_frames = (frames, now_s);
            }
            let dead_s = now_s - self.camera_frames.1;
            let limit = self.config.camera.dead_timeout_s;
            if !self.config.camera.landing_target && self.core.phase().is_flying() && dead_s >= limit && command.is_none() {
                self.fail(format!("camera: no frame for {dead_s:.1} s (camera.dead_timeout_s {limit} s): landing mission stopped"));
                command = Some(MissionCommand::Abort);
            }
        }

        // A dead range sensor stops the mission (`link.range_dead_timeout_s`), once it was heard,
        // while the autopilot still talks (its ATTITUDE, 50 Hz on PX4, fresh): a silent link is
        // the link-loss rule's, and must not be reported as a dead sensor. (An ATTITUDE merely
        // younger than the limit was not enough: in a 5 s link cut the range, at 10 Hz, passed
        // the limit a few ms before the attitude did, and the mission stopped as an abort
        // instead of waiting to re-engage.)
        if let (Some(r), Some(a)) = (&state.range, &state.attitude) {
            let dead_s = r.age(now).as_secs_f64();
            let limit = self.config.link.range_dead_timeout_s;
            let talking = a.age(now).as_secs_f64() < TALKING_AGE_S;
            if self.core.phase().is_flying() && talking && dead_s >= limit && command.is_none() {
                self.fail(format!("range: no DISTANCE_SENSOR for {dead_s:.1} s (link.range_dead_timeout_s {limit} s): landing mission stopped"));
                command = Some(MissionCommand::Abort);
            }
        }

        // At most one mission request a tick, and none when the core already has a command.
        if command.is_none() {
            if let Ok(MissionRequest { command: c, reply }) = ch.mission.try_recv() {
                if let (MissionCommand::Start, FailsafeState::Failed(why)) = (c, &self.failsafe) {
                    // Without a failsafe fit for a boat, losing our stream would send the
                    // vehicle where the autopilot's default takes it (PX4: RTL, to the water).
                    let _ = reply.send(Err(format!(
                        "not starting the landing: the offboard-loss failsafe is not set ({why}); set link.offboard_loss_action = \"keep\" to fly with the autopilot's own"
                    )));
                } else {
                    let event = match c {
                        MissionCommand::Start => {
                            // A new landing: its restarts are counted afresh.
                            self.resumes = 0;
                            Event::Land
                        }
                        MissionCommand::Abort => Event::Abort,
                    };
                    let actions = self.supervisor.step(event, now_s);
                    self.apply(actions, Some(reply), &mut command);
                }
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
        // The link's delay (half the TIMESYNC round trip) lowers the loop's gains beyond the
        // design's (`core::delay_gain_factor`).
        self.core.set_link_delay(state.round_trip_s.map_or(0.0, |r| r / 2.0));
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
        self.last_height_m = out.status.height_m;
        if let Some(t) = out.transition {
            tracing::info!(
                "phase {:?} -> {:?} ({:?}) at height {}",
                t.from,
                t.to,
                t.reason,
                out.status.height_m.map(|h| format!("{h:.2} m")).unwrap_or_else(|| "unknown".into())
            );
        }
        let core = CoreOutput {
            phase: out.phase,
            active: out.active,
            setpoint: out.setpoint,
            disarm_request: out.disarm_request,
            boat_speed_mps: out.status.boat_speed_mps,
        };
        let actions = self.supervisor.step(Event::Core(core), now_s);
        let mut next = None;
        self.apply(actions, None, &mut next);
        self.queued = next;
        // A mission started by `land` or a resume is said on every phase change, and once a
        // second while flying; an idle daemon never writes.
        let started = out.transition.is_some_and(|t| t.from == crate::mission::Phase::Idle || self.mission_written_s.is_some());
        self.write_mission_file(now_s, started);
        self.publish(&out, &state, now_s, ch, landed_flag);
    }

    fn publish(&mut self, out: &Output, state: &VehicleState, now_s: f64, ch: &mut Channels, landed_flag: Option<bool>) {
        let s = &out.status;
        let stats = self.link.stats();
        let rejected = stats.signing_rejected() + stats.foreign_datagrams + stats.landing_target_untrusted + stats.untrusted_commands;
        if rejected > self.rejections_logged.0 && now_s - self.rejections_logged.1 >= REJECTION_LOG_PERIOD_S {
            tracing::warn!(
                "link: rejected so far: {} unsigned, {} bad signature, {} signed from the future, {} datagrams from a foreign address, {} LANDING_TARGET from an untrusted system, {} commands from an untrusted system",
                stats.unsigned_rejected,
                stats.bad_signature_rejected,
                stats.signature_future_rejected,
                stats.foreign_datagrams,
                stats.landing_target_untrusted,
                stats.untrusted_commands
            );
            self.rejections_logged = (rejected, now_s);
        }
        let now = Instant::now();
        let sent = self.setpoints_sent_before + self.stream.as_ref().map(|s| s.sent()).unwrap_or(0);
        let status = DaemonStatus {
            phase: out.phase,
            time_in_phase_s: s.time_in_phase_s,
            offboard: self.supervisor.offboard().name(),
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
                landing_target_untrusted: stats.landing_target_untrusted,
                untrusted_commands: stats.untrusted_commands,
                signing: match (&self.config.link.signing_key_file, self.config.link.allow_unsigned) {
                    (None, _) => "off",
                    (Some(_), true) => "on, unsigned accepted",
                    (Some(_), false) => "on",
                },
                unsigned_rejected: stats.unsigned_rejected,
                bad_signature_rejected: stats.bad_signature_rejected,
                signature_future_rejected: stats.signature_future_rejected,
                clock_skew_ppm: ch.clock.get().map(|m| m.skew * 1e6),
                round_trip_ms: state.round_trip_s.map(|r| r * 1000.0),
            },
            failsafe: self.failsafe.text(),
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
                offboard: self.supervisor.offboard() == Offboard::Engaged,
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
        let mut ignored = None;
        let (hold, actions) = self.supervisor.shutting_down();
        self.apply(actions, None, &mut ignored);
        if hold {
            tracing::info!("shutdown: stopping the mission, handing the vehicle to Hold");
            let c = &self.config.link;
            let limit = Duration::from_secs_f64(c.command_ack_timeout_s * (c.command_retries as f64 + 1.0) + 0.5);
            match tokio::time::timeout(limit, self.link.command(px4_command(Request::Hold))).await {
                Ok(Ok(CommandOutcome::Accepted)) => tracing::info!("shutdown: the vehicle is in Hold (AUTO.LOITER)"),
                Ok(Ok(o)) => tracing::warn!("shutdown: Hold {}; the autopilot's offboard failsafe takes over", describe(&o)),
                Ok(Err(e)) => tracing::warn!("shutdown: Hold could not be sent ({e}); the autopilot's offboard failsafe takes over"),
                Err(_) => tracing::warn!("shutdown: no answer to Hold; the autopilot's offboard failsafe takes over"),
            }
        }
        let state = self.state();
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
        let actions = self.supervisor.stopped();
        self.apply(actions, None, &mut ignored);
        self.publish(&out, &state, self.link.seconds(Instant::now()), ch, landed(&state));
    }
}
