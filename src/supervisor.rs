//! The vehicle supervisor: the daemon's hold on the autopilot's velocity mode, as a pure state
//! machine (`step(event, now) -> actions`; no I/O, no clock, no tasks). The daemon's control
//! loop (`daemon/control.rs`) feeds it what the link sees and what the core decided, and carries
//! out its actions (start or stop the setpoint stream, send a command, answer a `land`/`abort`).
//!
//! Phases ([`Offboard`], named after PX4's OFFBOARD, the one flavour flown so far):
//! - **Off**: no stream. `land` (armed, in the air, link up) starts a hover stream: **Entering**.
//! - **Entering**: hovering; after `min_stream_s` of stream (PX4 refuses OFFBOARD without about a
//!   second of setpoints) the velocity mode is asked for; once accepted, a heartbeat must show it
//!   within `confirm_timeout_s`. Then **Engaged** and the core gets `Start`. A refusal, no
//!   answer, or no heartbeat in time: the `land` reply says why and the supervisor leaves.
//! - **Engaged**: the core's setpoints are streamed. The core going inactive (abort, explore
//!   timeout) or `abort`: **Leaving**. The autopilot leaving the mode (failsafe, pilot), a disarm
//!   outside Touchdown or the link lost: the stream stops at once and the core is aborted.
//! - **Leaving**: hovering while Hold is asked for; the answer stops the stream (**Off**).
//! - Touchdown (the core's phase): a disarm is sent once the autopilot's land detector agrees
//!   (PX4 refuses one before it reports ON_GROUND), at most `disarm_attempts` times,
//!   `disarm_retry_s` apart; after `land_detector_patience_s` without ON_GROUND the status says
//!   why. The stream stops when the vehicle is disarmed (PX4's own auto-disarm counts too);
//!   once disarmed, the touchdown is over: an arm after it (a second flight) is never disarmed.
//! - **Re-engagement** after an outage of ours, not a pilot's choice: when the mission stopped
//!   because the link was lost, or because the autopilot left the mode right after the daemon
//!   itself was stalled ([`Event::Stalled`]: a stopped process, a frozen machine) or heard
//!   nothing from the autopilot for a moment ([`Event::LinkGap`]: a cut shorter than the
//!   link-loss timeout but longer than the autopilot's offboard-loss one; the autopilot's
//!   failsafe then takes its hold), the supervisor enters the mode again once the
//!   link is up and the vehicle is armed, in the air, in the flavour's hold mode and measured
//!   at least `reengage_min_height_m` high (the land detector lags a touchdown by seconds;
//!   without a height it waits), within `reengage_window_s` of the stop and at most
//!   `reengage_attempts` times per `land`; the core restarts in Explore (it still knows where the boat was going). Any other mode (a
//!   pilot took over), an `abort`, a disarm or the window passing ends it, said in the log.
//!   The autopilot leaving the mode while the daemon ran (a pilot's switch, a failsafe of its
//!   own) never re-engages. A daemon that was killed or crashed in flight is the same outage
//!   ([`Event::Restarted`]: its successor reads its mission file): the window counts from the
//!   old daemon's last word, and the attempts are shared across the restarts of one landing.
//!
//! Times are seconds on the daemon's monotonic clock. Every limit is inclusive: a timeout fires
//! at exactly its limit (the tests step one microsecond before and at each).
//!
//! What the autopilot calls its modes is the [`Flavour`]'s business: the supervisor sees only
//! whether the vehicle is in the velocity mode and the mode's name, so ArduPilot's GUIDED (no
//! stream before the switch) fits the same phases.

use crate::mission::Phase;
use crate::types::{MissionCommand, Setpoint};

/// The supervisor's limits (the daemon's `[mission]` keys of the same names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupervisorConfig {
    /// Stream this long before asking for the velocity mode, s (`offboard_min_stream_s`).
    pub min_stream_s: f64,
    /// After the mode is accepted, wait this long for a heartbeat showing it, s
    /// (`offboard_confirm_timeout_s`).
    pub confirm_timeout_s: f64,
    /// Disarm requests after touchdown before giving up (`disarm_attempts`).
    pub disarm_attempts: u32,
    /// Between two disarm requests, s (`disarm_retry_s`).
    pub disarm_retry_s: f64,
    /// Touchdown without the autopilot's ON_GROUND this long is reported, s
    /// (`land_detector_patience_s`).
    pub land_detector_patience_s: f64,
    /// Re-engage after an outage of ours at most this many times per `land`
    /// (`reengage_attempts`; 0: never).
    pub reengage_attempts: u32,
    /// ... and only this long after the mission stopped, s (`reengage_window_s`).
    pub reengage_window_s: f64,
    /// ... and only with the vehicle measured at least this high, m (`reengage_min_height_m`).
    pub reengage_min_height_m: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            min_stream_s: 1.2,
            confirm_timeout_s: 2.5,
            disarm_attempts: 5,
            disarm_retry_s: 1.0,
            land_detector_patience_s: 5.0,
            reengage_attempts: 2,
            reengage_window_s: 30.0,
            reengage_min_height_m: 0.5,
        }
    }
}

/// How an autopilot is asked for the velocity mode and the hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Flavour {
    /// PX4: OFFBOARD after a running setpoint stream; Hold is AUTO.LOITER.
    #[default]
    Px4,
}

impl Flavour {
    /// The velocity mode's name in messages.
    pub fn velocity_mode(self) -> &'static str {
        match self {
            Flavour::Px4 => "OFFBOARD",
        }
    }

    /// The hold's name in messages.
    pub fn hold(self) -> &'static str {
        match self {
            Flavour::Px4 => "Hold",
        }
    }

    /// The autopilot's own name of the hold mode.
    pub fn hold_mode(self) -> &'static str {
        match self {
            Flavour::Px4 => "AUTO.LOITER",
        }
    }

    /// The autopilot's name (in "no PX4 mode").
    pub fn autopilot(self) -> &'static str {
        match self {
            Flavour::Px4 => "PX4",
        }
    }
}

/// The link as the supervisor needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkState {
    #[default]
    Waiting,
    Up,
    Lost,
}

/// The vehicle as the link reports it (None: not reported yet).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vehicle {
    pub link: LinkState,
    pub armed: Option<bool>,
    /// The autopilot's land detector: Some(true) on the ground, Some(false) in the air.
    pub landed: Option<bool>,
    /// Whether the heartbeat's mode is the flavour's velocity mode.
    pub in_velocity_mode: Option<bool>,
    /// The heartbeat's mode in words (for messages).
    pub mode_name: Option<String>,
    /// The measured height above what is below, m (the daemon gives its core's estimate: the
    /// levelled range less its mount, 0 below the sensor's minimum, else the board's depth);
    /// None without one.
    pub height_m: Option<f64>,
}

/// What the supervisor asks the autopilot (the daemon turns it into the flavour's command).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    VelocityMode,
    Hold,
    Disarm,
}

/// The final answer to a [`Request`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Accepted,
    /// Refused or never answered, in words (`refused (DENIED)`, `no answer after 4 attempts`).
    NotAccepted(String),
    /// The command could not be sent (the link's error, in words).
    LinkError(String),
}

/// What the core decided this tick (the part the supervisor acts on).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreOutput {
    pub phase: Phase,
    pub active: bool,
    pub setpoint: Setpoint,
    pub disarm_request: bool,
    pub boat_speed_mps: Option<f64>,
}

/// What happens to the supervisor.
#[derive(Debug, Clone, PartialEq)]
pub enum Event<'a> {
    /// Every tick, before the core's: the vehicle now, and the core's phase before its tick.
    Vehicle { vehicle: &'a Vehicle, phase: Phase },
    /// A user's `land` (answered by [`Action::Answer`] now, or kept for [`Action::AnswerLand`]).
    Land,
    /// A user's `abort`.
    Abort,
    /// The answer to the [`Action::Send`] with this token.
    Done { token: u64, outcome: Outcome },
    /// The setpoint stream stopped by itself (a link I/O error).
    StreamStopped,
    /// The daemon did not run for `gap_s` (its ticks stopped: SIGSTOP, a frozen machine);
    /// sent on the first tick after, before [`Event::Vehicle`].
    Stalled { gap_s: f64 },
    /// Nothing came from the autopilot for `gap_s` (a link cut too short for the link-loss
    /// timeout, long enough for the autopilot's offboard-loss one); sent when it comes back.
    LinkGap { gap_s: f64 },
    /// Every tick, after the core's.
    Core(CoreOutput),
    /// At start: the daemon before this one stopped `ago_s` ago while it was flying a landing
    /// (its mission file, `mission.state_file`), after `resumes` restarts of that landing.
    Restarted { ago_s: f64, resumes: u32 },
}

/// What the daemon does for the supervisor, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start streaming setpoints, hovering (zero velocity).
    StartStream,
    /// Stream this setpoint from now.
    Stream(Setpoint),
    /// Stop the stream.
    StopStream,
    /// Send a command; its answer comes back as [`Event::Done`] with the token.
    Send { token: u64, request: Request },
    /// Stop waiting for the command with this token (it no longer matters; stop its retries).
    Cancel { token: u64 },
    /// Give the core this command on its next tick.
    Core(MissionCommand),
    /// Answer the request in hand.
    Answer(Result<String, String>),
    /// Keep the `land` in hand; [`Action::AnswerLand`] answers it.
    KeepLand,
    /// Keep the `abort` in hand; [`Action::AnswerAborts`] answers it.
    KeepAbort,
    /// Answer the kept `land`, if any.
    AnswerLand(Result<String, String>),
    /// Answer every kept `abort`.
    AnswerAborts(Result<String, String>),
    /// Something went wrong: log it as a warning and show it as the status's `last_error`.
    Error(String),
    /// Log it.
    Info(String),
}

/// The supervisor's hold on the velocity mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offboard {
    /// No stream.
    Off,
    /// Streaming a hover setpoint, the velocity mode requested.
    Entering,
    /// The velocity mode confirmed; the core's setpoints are flown.
    Engaged,
    /// Streaming a hover setpoint while Hold is requested.
    Leaving,
}

impl Offboard {
    pub fn name(self) -> &'static str {
        match self {
            Offboard::Off => "off",
            Offboard::Entering => "entering",
            Offboard::Engaged => "engaged",
            Offboard::Leaving => "leaving",
        }
    }
}

/// Where an entry stands.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Entry {
    /// Hovering since `since`; the mode is asked for at `since + min_stream_s`.
    Streaming { since: f64 },
    /// The mode request `token` is out.
    Asked { token: u64 },
    /// Accepted; a heartbeat must show the mode by `until`.
    Confirming { until: f64 },
}

/// The touchdown's disarm.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Disarm {
    attempts: u32,
    /// When the next attempt is due (None: after the first, not until an answer came).
    due: Option<f64>,
    /// Since when the core's rule fired without the autopilot's ON_GROUND.
    awaiting_land_detector: Option<f64>,
    reported: bool,
    /// The vehicle has been seen disarmed in this touchdown: the landing is over, and a later
    /// arm (a second flight) is the pilot's, never disarmed by us.
    done: bool,
}

/// The pure vehicle supervisor (see the module doc).
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    flavour: Flavour,
    offboard: Offboard,
    entry: Option<Entry>,
    /// The Hold request out, if any.
    hold: Option<u64>,
    /// The disarm request out, if any (its answer schedules the next).
    disarm_out: Option<u64>,
    next_token: u64,
    disarm: Disarm,
    /// The last [`Event::Vehicle`].
    vehicle: Vehicle,
    phase: Phase,
    /// A re-engagement in waiting ([`Resume`]), and the attempts used since the last `land`.
    resume: Option<Resume>,
    reengaged: u32,
    /// When the daemon last came back from a stall or a gap in the link (for the rule above).
    outage_at: Option<(f64, &'static str)>,
}

/// Why and since when the mission waits to re-engage.
#[derive(Debug, Clone, PartialEq)]
struct Resume {
    since: f64,
    why: &'static str,
    /// "Too low to re-engage" was said.
    low_said: bool,
}

/// How long after a stall or a gap in the link the autopilot's leaving the mode counts as
/// caused by it, s (the first heartbeat after it shows the failsafe's mode within about a
/// second).
const STALL_BLAME_S: f64 = 1.5;

impl Supervisor {
    pub fn new(cfg: SupervisorConfig, flavour: Flavour) -> Self {
        Self {
            cfg,
            flavour,
            offboard: Offboard::Off,
            entry: None,
            hold: None,
            disarm_out: None,
            next_token: 1,
            disarm: Disarm::default(),
            vehicle: Vehicle::default(),
            phase: Phase::Idle,
            resume: None,
            reengaged: 0,
            outage_at: None,
        }
    }

    pub fn offboard(&self) -> Offboard {
        self.offboard
    }

    /// A re-engagement is waiting (after an outage of ours, or a restart it accepted).
    pub fn awaiting_resume(&self) -> bool {
        self.resume.is_some()
    }

    /// One event at `now` (s, the daemon's monotonic clock); the actions to carry out, in order.
    pub fn step(&mut self, event: Event<'_>, now: f64) -> Vec<Action> {
        let mut out = Vec::new();
        match event {
            Event::Vehicle { vehicle, phase } => {
                self.vehicle.clone_from(vehicle);
                self.phase = phase;
                self.on_vehicle(now, &mut out);
            }
            Event::Land => self.on_land(now, &mut out),
            Event::Abort => self.on_abort(&mut out),
            Event::Done { token, outcome } => self.on_done(token, outcome, now, &mut out),
            Event::StreamStopped => {
                if self.offboard != Offboard::Off {
                    self.stop(&mut out);
                    out.push(Action::Error("the setpoint stream stopped (link I/O error): landing mission stopped".into()));
                    out.push(Action::Core(MissionCommand::Abort));
                    out.push(Action::AnswerLand(Err("land: the setpoint stream stopped (link I/O error)".into())));
                }
            }
            Event::Core(core) => self.on_core(&core, now, &mut out),
            Event::Stalled { gap_s } => {
                self.outage_at = Some((now, "the daemon's stall"));
                if self.offboard != Offboard::Off {
                    out.push(Action::Info(format!("the daemon did not run for {gap_s:.1} s")));
                }
            }
            Event::Restarted { ago_s, resumes } => {
                let fresh = ago_s.is_finite() && (0.0..=self.cfg.reengage_window_s).contains(&ago_s);
                if !fresh {
                    out.push(Action::Info(format!("not resuming the landing of the daemon before: it stopped {ago_s:.1} s ago (mission.reengage_window_s {} s)", self.cfg.reengage_window_s)));
                } else if resumes >= self.cfg.reengage_attempts {
                    out.push(Action::Error(format!("not resuming the landing of the daemon before: it was resumed {resumes} times already (mission.reengage_attempts {})", self.cfg.reengage_attempts)));
                } else {
                    self.reengaged = resumes;
                    self.await_resume(now - ago_s, "the daemon's restart", &mut out);
                }
            }
            Event::LinkGap { gap_s } => {
                self.outage_at = Some((now, "a gap in the link"));
                if self.offboard != Offboard::Off {
                    out.push(Action::Info(format!("nothing from the autopilot for {gap_s:.1} s")));
                }
            }
        }
        out
    }

    /// Waits to re-engage (if attempts are left), after the mission stopped for `why`.
    fn await_resume(&mut self, now: f64, why: &'static str, out: &mut Vec<Action>) {
        if self.reengaged < self.cfg.reengage_attempts {
            self.resume = Some(Resume { since: now, why, low_said: false });
            out.push(Action::Info(format!(
                "{why}: will re-engage when the vehicle is back in {} within {} s (attempt {} of {})",
                self.flavour.hold_mode(),
                self.cfg.reengage_window_s,
                self.reengaged + 1,
                self.cfg.reengage_attempts
            )));
        }
    }

    /// The re-engagement rule (see the module doc), while Off with a [`Resume`] waiting.
    fn try_resume(&mut self, now: f64, out: &mut Vec<Action>) {
        let Some(r) = self.resume.clone() else { return };
        let v = &self.vehicle;
        if now - r.since > self.cfg.reengage_window_s {
            self.resume = None;
            out.push(Action::Error(format!(
                "not re-engaged within {} s of the stop ({}): the vehicle stays with the autopilot ({})",
                self.cfg.reengage_window_s,
                r.why,
                v.mode_name.clone().unwrap_or_else(|| "mode unknown".into())
            )));
            return;
        }
        if v.link != LinkState::Up {
            return;
        }
        if v.armed == Some(false) || v.landed == Some(true) {
            self.resume = None;
            out.push(Action::Info(format!("not re-engaging ({}): the vehicle is disarmed or on the ground", r.why)));
            return;
        }
        let in_hold = v.mode_name.as_deref() == Some(self.flavour.hold_mode());
        // Not near the deck: PX4's land detector says ON_GROUND only seconds after a touchdown
        // (measured: a re-engagement on its ground, before it did).
        let high = v.height_m.is_some_and(|h| h >= self.cfg.reengage_min_height_m);
        match (v.armed, v.landed, v.in_velocity_mode) {
            (Some(true), Some(false), Some(false)) if in_hold && !high => {
                if !r.low_said {
                    out.push(Action::Info(format!(
                        "not re-engaging yet ({}): the vehicle is {} (re-engages at {} m or higher)",
                        r.why,
                        v.height_m.map_or("at an unmeasured height".to_string(), |h| format!("{h:.2} m high")),
                        self.cfg.reengage_min_height_m
                    )));
                    if let Some(w) = self.resume.as_mut() {
                        w.low_said = true;
                    }
                }
            }
            (Some(true), Some(false), Some(false)) if in_hold => {
                self.resume = None;
                self.reengaged += 1;
                out.push(Action::Info(format!(
                    "re-engaging after {} (attempt {} of {})",
                    r.why, self.reengaged, self.cfg.reengage_attempts
                )));
                self.begin_entry(now, out);
            }
            (_, _, Some(false)) if v.mode_name.is_some() && !in_hold => {
                self.resume = None;
                out.push(Action::Info(format!(
                    "not re-engaging ({}): the vehicle is in {}, not the failsafe's {} (a pilot's choice)",
                    r.why,
                    v.mode_name.clone().unwrap_or_default(),
                    self.flavour.hold_mode()
                )));
            }
            _ => {}
        }
    }

    /// The daemon is stopping: whether Hold should be asked for first (the vehicle flies our
    /// stream and the link is up). The stream keeps hovering meanwhile; [`Self::stopped`] ends it.
    pub fn shutting_down(&mut self) -> (bool, Vec<Action>) {
        let mut out = vec![Action::AnswerLand(Err("land: the daemon is shutting down".into()))];
        self.cancel_entry(&mut out);
        let hold = self.offboard != Offboard::Off && self.vehicle.link == LinkState::Up;
        if hold {
            out.push(Action::Stream(Setpoint::default()));
        }
        (hold, out)
    }

    /// The daemon has stopped: no stream.
    pub fn stopped(&mut self) -> Vec<Action> {
        let mut out = Vec::new();
        self.stop(&mut out);
        out.push(Action::AnswerAborts(Ok("landing mission stopped (daemon shutting down)".into())));
        out
    }

    fn token(&mut self) -> u64 {
        let t = self.next_token;
        self.next_token += 1;
        t
    }

    /// Forgets the entry; a mode request still out is cancelled.
    fn cancel_entry(&mut self, out: &mut Vec<Action>) {
        if let Some(Entry::Asked { token }) = self.entry.take() {
            out.push(Action::Cancel { token });
        }
    }

    /// Stops the stream and forgets the entry (its request cancelled).
    fn stop(&mut self, out: &mut Vec<Action>) {
        self.cancel_entry(out);
        self.hold = None;
        if self.offboard != Offboard::Off {
            out.push(Action::StopStream);
        }
        self.offboard = Offboard::Off;
    }

    fn begin_entry(&mut self, now: f64, out: &mut Vec<Action>) {
        out.push(Action::StartStream);
        self.offboard = Offboard::Entering;
        self.entry = Some(Entry::Streaming { since: now });
        out.push(Action::Info(format!(
            "{}: streaming a hover setpoint, switching in {:.1} s",
            self.flavour.velocity_mode(),
            self.cfg.min_stream_s
        )));
    }

    /// Keeps hovering and asks for Hold; the stream stops when the answer comes.
    fn begin_leaving(&mut self, out: &mut Vec<Action>) {
        self.cancel_entry(out);
        out.push(Action::Stream(Setpoint::default()));
        self.offboard = Offboard::Leaving;
        let token = self.token();
        self.hold = Some(token);
        out.push(Action::Send { token, request: Request::Hold });
        out.push(Action::Info(format!("handing the vehicle back: {} ({}) requested", self.flavour.hold(), self.flavour.hold_mode())));
    }

    fn entry_failed(&mut self, why: String, out: &mut Vec<Action>) {
        let text = format!("land refused by the autopilot: {} {why}", self.flavour.velocity_mode());
        out.push(Action::Error(text.clone()));
        // The autopilot may have switched just as the confirmation timed out: ask for Hold.
        self.begin_leaving(out);
        out.push(Action::AnswerLand(Err(text)));
    }

    fn on_vehicle(&mut self, now: f64, out: &mut Vec<Action>) {
        let (link, armed, in_mode) = (self.vehicle.link, self.vehicle.armed, self.vehicle.in_velocity_mode);
        if link == LinkState::Lost && (self.offboard != Offboard::Off || self.phase.is_flying()) {
            let was_engaged = self.offboard == Offboard::Engaged;
            self.stop(out);
            out.push(Action::Error("link to the autopilot lost: landing mission stopped".into()));
            out.push(Action::Core(MissionCommand::Abort));
            out.push(Action::AnswerLand(Err("land: the link to the autopilot was lost".into())));
            out.push(Action::AnswerAborts(Ok("landing mission stopped (link lost)".into())));
            if was_engaged {
                self.await_resume(now, "the link loss", out);
            }
            return;
        }
        if self.offboard == Offboard::Off {
            self.try_resume(now, out);
        }
        match self.offboard {
            Offboard::Engaged if armed == Some(false) => {
                self.stop(out);
                if self.phase == Phase::Touchdown {
                    out.push(Action::Info("touchdown: the vehicle is disarmed".into()));
                } else {
                    out.push(Action::Error("the vehicle disarmed during the mission: landing mission stopped".into()));
                    out.push(Action::Core(MissionCommand::Abort));
                }
            }
            Offboard::Engaged if in_mode == Some(false) => {
                let now_in = self.vehicle.mode_name.clone().unwrap_or_else(|| "an unknown mode".into());
                self.stop(out);
                out.push(Action::Error(format!(
                    "the autopilot left {} (now {now_in}): landing mission stopped",
                    self.flavour.velocity_mode()
                )));
                out.push(Action::Core(MissionCommand::Abort));
                if let Some((t, why)) = self.outage_at {
                    if now - t <= STALL_BLAME_S {
                        self.await_resume(now, why, out);
                    }
                }
            }
            Offboard::Entering => match self.entry {
                Some(Entry::Streaming { since }) if now >= since + self.cfg.min_stream_s => {
                    let token = self.token();
                    self.entry = Some(Entry::Asked { token });
                    out.push(Action::Send { token, request: Request::VelocityMode });
                }
                Some(Entry::Confirming { .. }) if in_mode == Some(true) => {
                    self.entry = None;
                    self.offboard = Offboard::Engaged;
                    let mode = self.flavour.velocity_mode();
                    out.push(Action::Info(format!("{mode} engaged: landing mission started")));
                    out.push(Action::Core(MissionCommand::Start));
                    out.push(Action::AnswerLand(Ok(format!("landing mission started ({mode} engaged)"))));
                }
                Some(Entry::Confirming { until }) if now >= until => {
                    let shows = self.vehicle.mode_name.clone().unwrap_or_else(|| format!("no {} mode", self.flavour.autopilot()));
                    self.entry_failed(format!("accepted, but the heartbeat still shows {shows}"), out);
                }
                _ => {}
            },
            Offboard::Engaged | Offboard::Off | Offboard::Leaving => {}
        }
    }

    fn on_land(&mut self, now: f64, out: &mut Vec<Action>) {
        let v = &self.vehicle;
        let answer = |r: Result<&str, &str>| Action::Answer(r.map(str::to_string).map_err(str::to_string));
        if v.link != LinkState::Up {
            out.push(answer(Err("land: the autopilot is not connected")));
        } else if v.armed != Some(true) {
            out.push(answer(Err("land: the vehicle is not armed (arm and take off first)")));
        } else if v.landed == Some(true) {
            out.push(answer(Err("land: the vehicle is on the ground (take off first)")));
        } else if self.phase.is_flying() || self.offboard == Offboard::Engaged {
            out.push(answer(Ok("the landing mission is already running")));
        } else if self.offboard == Offboard::Entering {
            out.push(Action::Answer(Ok(format!(
                "the landing mission is starting ({} requested)",
                self.flavour.velocity_mode()
            ))));
        } else if self.offboard == Offboard::Leaving {
            out.push(answer(Err("land: the previous mission is still handing over to Hold; try again")));
        } else {
            // A user's `land`: a new mission, with its own re-engagements.
            self.resume = None;
            self.reengaged = 0;
            self.begin_entry(now, out);
            out.push(Action::KeepLand);
        }
    }

    fn on_abort(&mut self, out: &mut Vec<Action>) {
        if self.resume.take().is_some() {
            out.push(Action::Info("abort: no re-engagement".into()));
        }
        match self.offboard {
            Offboard::Off => {
                let text = if self.phase == Phase::Idle { "no landing mission was running" } else { "landing mission stopped" };
                if self.phase.is_flying() || self.phase == Phase::Touchdown {
                    out.push(Action::Core(MissionCommand::Abort));
                }
                out.push(Action::Answer(Ok(text.into())));
            }
            Offboard::Entering | Offboard::Engaged => {
                out.push(Action::Info("abort requested".into()));
                out.push(Action::AnswerLand(Err("land: aborted".into())));
                out.push(Action::Core(MissionCommand::Abort));
                out.push(Action::KeepAbort);
                self.begin_leaving(out);
            }
            Offboard::Leaving => out.push(Action::KeepAbort),
        }
    }

    fn on_done(&mut self, token: u64, outcome: Outcome, now: f64, out: &mut Vec<Action>) {
        if self.entry == Some(Entry::Asked { token }) {
            match outcome {
                Outcome::Accepted => self.entry = Some(Entry::Confirming { until: now + self.cfg.confirm_timeout_s }),
                Outcome::NotAccepted(w) => self.entry_failed(w, out),
                Outcome::LinkError(e) => {
                    let text = format!("land refused by the autopilot: {}: {e}", self.flavour.velocity_mode());
                    out.push(Action::Error(text.clone()));
                    self.begin_leaving(out);
                    out.push(Action::AnswerLand(Err(text)));
                }
            }
        } else if self.hold == Some(token) {
            self.hold = None;
            let (hold, mode) = (self.flavour.hold(), self.flavour.hold_mode());
            let result = match outcome {
                Outcome::Accepted => Ok(format!("landing mission stopped; the vehicle is in {hold} ({mode})")),
                Outcome::NotAccepted(w) => Err(format!("landing mission stopped, but {hold} {w} (the autopilot's failsafe takes over)")),
                Outcome::LinkError(e) => Err(format!("landing mission stopped, but {hold} could not be sent: {e}")),
            };
            match &result {
                Ok(t) => out.push(Action::Info(t.clone())),
                Err(t) => out.push(Action::Error(t.clone())),
            }
            self.stop(out);
            out.push(Action::AnswerAborts(result));
        } else if self.disarm_out == Some(token) {
            self.disarm_out = None;
            let max = self.cfg.disarm_attempts;
            let retry = self.disarm.attempts < max;
            match outcome {
                Outcome::Accepted => out.push(Action::Info("touchdown: disarm accepted".into())),
                Outcome::NotAccepted(w) if retry => {
                    out.push(Action::Info(format!("touchdown: disarm {w}; retrying in {} s", self.cfg.disarm_retry_s)))
                }
                Outcome::NotAccepted(w) => out.push(Action::Error(format!("touchdown: disarm {w} ({max} attempts)"))),
                Outcome::LinkError(e) => out.push(Action::Error(format!("touchdown: disarm: {e}"))),
            }
            self.disarm.due = retry.then_some(now + self.cfg.disarm_retry_s);
        }
    }

    fn on_core(&mut self, core: &CoreOutput, now: f64, out: &mut Vec<Action>) {
        match self.offboard {
            Offboard::Engaged if core.active => out.push(Action::Stream(core.setpoint)),
            Offboard::Engaged => self.begin_leaving(out),
            Offboard::Entering | Offboard::Leaving | Offboard::Off => {}
        }
        if core.phase == Phase::Touchdown {
            let d = self.disarm;
            let due = d.attempts == 0 || d.due.is_some_and(|t| now >= t);
            // The autopilot's land detector must agree first: PX4 refuses a disarm before it
            // reports ON_GROUND ("Disarming denied: not landed", AUTOPILOTS.md), and a disarm
            // asked in the air on our rule alone would drop the vehicle. An autopilot that sends
            // no EXTENDED_SYS_STATE (landed unknown) is disarmed on the core's rule.
            let agreed = self.vehicle.landed != Some(false);
            if !agreed && d.awaiting_land_detector.is_none() {
                self.disarm.awaiting_land_detector = Some(now);
                out.push(Action::Info("touchdown: pressing down until the autopilot's land detector reports on ground".into()));
            }
            let since = self.disarm.awaiting_land_detector.unwrap_or(now);
            if !agreed && now - since >= self.cfg.land_detector_patience_s && !self.disarm.reported {
                // Still armed and pressing on the deck: safe, but not done. Say why it may be.
                self.disarm.reported = true;
                let boat = core.boat_speed_mps.map_or("unknown".to_string(), |v| format!("{v:.1} m/s"));
                out.push(Action::Error(format!(
                    "touchdown: the autopilot's land detector has not reported ON_GROUND {} s after touchdown (boat speed {boat}); \
                     PX4 needs the vehicle's velocity estimate below LNDMC_XY_VEL_MAX (1.5 m/s by default: raise it above the boat's speed) \
                     and a descent command of at least 1.1 x LNDMC_Z_VEL_MAX (mission.touchdown_press_mps); still pressing down",
                    self.cfg.land_detector_patience_s
                )));
            }
            if self.vehicle.armed == Some(false) {
                self.disarm.done = true;
            }
            if core.disarm_request
                && !self.disarm.done
                && agreed
                && due
                && self.vehicle.armed == Some(true)
                && self.disarm.attempts < self.cfg.disarm_attempts
            {
                self.disarm.attempts += 1;
                self.disarm.due = None;
                let token = self.token();
                self.disarm_out = Some(token);
                out.push(Action::Send { token, request: Request::Disarm });
                out.push(Action::Info("touchdown: disarming".into()));
            }
            if self.vehicle.armed == Some(false) && self.offboard != Offboard::Off {
                self.stop(out);
            }
        } else {
            self.disarm = Disarm::default();
        }
        if !core.active && self.offboard == Offboard::Off {
            out.push(Action::AnswerAborts(Ok("landing mission stopped".into())));
        }
    }
}

#[cfg(test)]
mod tests;
