//! The mock autopilot: the simulated world in real time behind a MAVLink 2 endpoint that
//! behaves towards a companion computer as PX4 does (AUTOPILOTS.md). `boatland-sim autopilot`.
//!
//! # Layout
//! - [`px4`]: commander + navigator rules (arming, modes, OFFBOARD, failsafe, land detector,
//!   auto-disarm) — pure, time passed in.
//! - [`streams`]: message streams and `SET_MESSAGE_INTERVAL` — pure.
//! - [`telemetry`]: the messages, built from the world — pure.
//! - [`endpoint`]: UDP / serial, the link's framing, fault injection — the only I/O.
//! - this file: [`run`], the one task that owns the world and the PX4 state.
//!
//! # Schedule
//! Physics at a fixed step (`physics_rate_hz`, 250 Hz by default, ≥ 200): a timer wakes the
//! task every step, and the task steps the world as many times as real time demands
//! (`steps = floor(elapsed / dt)`), so simulated time never drifts from the wall clock however
//! late a wake-up is (a lag over 1 s — the process was stopped — resets the schedule and is
//! counted). Each step: the PX4 rules, the world, the streams that are due. The world's
//! telemetry latency (≥ 10 ms on the default world) is the link's latency each way: every frame
//! in and out waits that long (plus any injected [`Faults`] latency). LANDING_TARGET arrives the
//! camera's capture-to-detection latency (≥ 40 ms) after its capture, stamped with the capture
//! time. Commands are handled as they arrive and acked at once (REQUEST_MESSAGE: the message at
//! once, its ack 10 ms later, as PX4; DO_SET_MODE: two acks, see below).
//!
//! # The boot clock
//! `time_boot_ms` and every other autopilot timestamp (`time_usec`, LANDING_TARGET's capture
//! time, the frame stream's capture times, TIMESYNC) run at `1 + telemetry.boot_clock_rate_error`
//! times the world's time (−0.6 % by default: PX4 SIH's ran 0.4–0.8 % slow, AUTOPILOTS.md).
//! Only the stamps: the world, its schedule and the delivery times stay on real time.
//!
//! # What a companion sees (PX4 behaviours imitated)
//! Boots disarmed in Hold (AUTO.LOITER) on the deck (or, for a scenario that starts in the air,
//! armed and flying in Hold). HEARTBEAT 1 Hz (QUADROTOR, PX4, custom mode main << 16 | sub << 24),
//! plus one right after an accepted command that changes arming or mode (the companion sees the
//! new mode within milliseconds; a failsafe change waits for the next 1 Hz beat, as observed on
//! PX4). Streams at PX4's onboard-link defaults (~400 messages/s), with the ones a companion
//! ignores (ODOMETRY, VFR_HUD, GPS_RAW_INT, ...) and ids our dialect does not know (8, 380, 411,
//! 436: [`raw`]), as PX4's link carries them; HIL_STATE_QUATERNION (ground truth) on request.
//! One COMMAND_ACK per COMMAND_LONG / COMMAND_INT addressed to us (system 1 or 0, component 1 or
//! 0), except DO_SET_MODE, which gets two 3 ms apart as on PX4 main since 2025-04: an
//! unconditional ACCEPTED from the receiver, then commander's real result (AUTOPILOTS.md). A
//! command id the dialect does not know is answered UNSUPPORTED (PX4 does; it does not decode,
//! so [`raw`] finds it in the bytes). Commands for other components (the companion's
//! `MAV_CMD_BOATLAND_LANDING` to 191) are not ours and are not acked, as PX4 does not ack what
//! it routes. STATUSTEXT as PX4 words it: "Already higher than takeoff altitude", "Disarming
//! denied: not landed", the failsafe and auto-disarm.
//!
//! # Faults
//! [`endpoint::Faults`]: packet loss per direction and added latency. Corrupt input is always
//! counted (the link's decoder) and reported in SYS_STATUS `errors_comm` and in the summary.

pub mod endpoint;
pub mod frames;
pub mod px4;
pub mod raw;
pub mod streams;
pub mod telemetry;

use std::future::Future;
use std::time::Duration;

use boatland::config::ControllerConfig;
use boatland::link::dialect::*;
use boatland::link::frame::{Encoder, Frame};
use boatland::link::{Address, MavMessage, Px4Mode};
use boatland::vision::pose::{estimate_board_pose, BoardPose, PoseOptions, TagCorners};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tokio::time::{Instant, MissedTickBehavior};

use crate::scenario::{Marker, Pilot, Scenario};
use crate::world::{BoatMotion, Phase, World, WorldConfig};
use endpoint::{Endpoint, Faults};
use px4::{Event, Px4, Px4Params, VehicleView};
use streams::{id, Streams};

/// The built-in default scenario's name.
pub const DEFAULT_SCENARIO: &str = "deck-linear-1.0";
/// The other built-in scenario: the same, on a boat that does not move (waves and gusts still).
pub const STATIC_SCENARIO: &str = "deck-static";
/// The scenarios that need no `--suite`.
pub const BUILTIN_SCENARIOS: [&str; 2] = [DEFAULT_SCENARIO, STATIC_SCENARIO];

/// A built-in scenario by name ([`BUILTIN_SCENARIOS`]).
pub fn builtin_scenario(name: &str) -> Option<Scenario> {
    match name {
        DEFAULT_SCENARIO => Some(default_scenario()),
        STATIC_SCENARIO => {
            let mut s = default_scenario();
            s.world.boat.motion = BoatMotion::Static { heading_deg: 0.0 };
            s.name = STATIC_SCENARIO.into();
            s.base_name = STATIC_SCENARIO.into();
            Some(s)
        }
        _ => None,
    }
}

/// The mock's default scenario: the realism-floor world, a boat going north at 1 m/s, the
/// drone resting on the deck at the board's centre (start `on_deck`), the dual marker, 120 s
/// time limit counted from the lift-off.
pub fn default_scenario() -> Scenario {
    let mut world = WorldConfig::default();
    world.boat.motion = BoatMotion::Linear { speed_mps: 1.0, heading_deg: 0.0 };
    world.start.on_deck = true;
    world.start.offset_m = [0.0, 0.0];
    let controller = ControllerConfig { board: Marker::Dual.layout(), ..ControllerConfig::default() };
    Scenario {
        name: DEFAULT_SCENARIO.into(),
        base_name: DEFAULT_SCENARIO.into(),
        marker: Marker::Dual,
        pilot: Pilot::Controller,
        runs: 1,
        time_limit_s: 120.0,
        start_jitter_m: 0.0,
        world,
        controller,
        gains: None,
        paper_error_m: None,
    }
}

/// Everything the mock needs.
#[derive(Debug, Clone)]
pub struct AutopilotOptions {
    /// `udpin:HOST:PORT` (PX4 SITL's companion port is 14540), `udpout:`, or `serial:DEV:BAUD`.
    pub address: Address,
    pub scenario: Scenario,
    /// World seed (each subsystem's stream derives from it).
    pub seed: u64,
    /// Physics rate, Hz (≥ 200; default 250, PX4 SIH's lockstep rate).
    pub physics_rate_hz: f64,
    pub px4: Px4Params,
    pub faults: Faults,
    /// Our system and component ids (PX4: 1, 1).
    pub system_id: u8,
    pub component_id: u8,
    /// Exit after this long (tests); `None` runs until shutdown.
    pub duration: Option<Duration>,
    /// Print a [`Summary`] line to stdout this often.
    pub stats_every: Option<Duration>,
    /// Serve rendered camera frames over TCP ([`frames`]).
    pub frames: Option<frames::FrameStreamOptions>,
    /// A fault started once, mid-landing ([`TriggeredFault`]); `None`: none.
    pub fault: Option<TriggeredFault>,
    /// MAVLink 2 signing, as PX4 with a key provisioned (its SD card's
    /// `mavlink-signing-key.bin`): everything sent is signed, every frame received must be
    /// signed with the key (but for [`px4::UNSIGNED_ACCEPTED`]). `None`: no signing, everything
    /// accepted (PX4's default).
    pub signing: Option<boatland::link::SigningKey>,
}

impl AutopilotOptions {
    pub fn new(address: Address) -> Self {
        Self {
            address,
            scenario: default_scenario(),
            seed: 1,
            physics_rate_hz: 250.0,
            px4: Px4Params::default(),
            faults: Faults::default(),
            system_id: 1,
            component_id: 1,
            duration: None,
            stats_every: None,
            frames: None,
            fault: None,
            signing: None,
        }
    }
}

/// What a [`TriggeredFault`] does while it lasts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// The link is cut both ways: nothing the companion sends is handled, nothing is sent.
    LinkCut,
    /// The camera goes dark: no rendered frame and no LANDING_TARGET.
    CameraCut,
    /// The camera is covered: frames keep coming, uniformly dark, with no board in them (and
    /// no LANDING_TARGET).
    Occlusion,
    /// Forged from another UDP port to the companion, 20 a second: a HEARTBEAT as this
    /// autopilot (system/component 1/1) in AUTO.LOITER (issue 12: one made the daemon stop
    /// streaming and the vehicle went into the water) ...
    ForgeHeartbeat,
    /// ... a LANDING_TARGET from system 99 placing the board 20 m away ...
    ForgeTarget,
    /// ... `MAV_CMD_BOATLAND_LANDING` abort from a ground station's ids (255/190) ...
    ForgeCommand,
    /// ... EXTENDED_SYS_STATE "on ground" as this autopilot.
    ForgeOnGround,
}

/// A fault the mock injects once: when the vehicle, in OFFBOARD, first descends to
/// `at_height_m` above the deck (the "in Land at about 2 m"), for `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TriggeredFault {
    pub kind: FaultKind,
    pub at_height_m: f64,
    pub duration_s: f64,
}

/// What the mock measured; printed as one JSON line (`--stats-every`, and at exit).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub uptime_s: f64,
    pub physics_steps: u64,
    /// Worst lag of the physics behind the wall clock at a wake-up, ms.
    pub max_lag_ms: f64,
    /// Schedule resets after a lag over 1 s.
    pub schedule_resets: u64,
    /// CPU time of the whole process over its uptime, % of one core (Linux; `None` elsewhere).
    pub cpu_percent: Option<f64>,
    pub rx_bytes: u64,
    pub rx_frames: u64,
    pub garbage_bytes: u64,
    pub crc_errors: u64,
    pub unknown_messages: u64,
    pub truncated_frames: u64,
    pub decode_errors: u64,
    /// Every rejected frame candidate (crc + unknown + flags + decode + truncated).
    pub rejected_frames: u64,
    /// Signing on ([`AutopilotOptions::signing`]).
    pub signing: bool,
    /// Unsigned frames rejected by the signed link (commands of ids the dialect does not know
    /// included).
    pub unsigned_rejected: u64,
    /// Signed frames rejected: another key, a replayed, stale or future timestamp.
    pub bad_signature_rejected: u64,
    /// When the [`TriggeredFault`] started (world time, s) and whether it still lasts.
    pub fault_started_s: Option<f64>,
    pub fault_active: bool,
    /// Frames the link cut swallowed (received, and not sent).
    pub fault_dropped_rx: u64,
    pub fault_dropped_tx: u64,
    /// Forged datagrams sent to the companion.
    pub forged_sent: u64,
    /// PARAM_SETs of a parameter the mock has (answered).
    pub param_sets: u64,
    /// The offboard-loss failsafe action now (`COM_OBL_RC_ACT`'s, without RC).
    pub offboard_loss_action: Option<px4::LossAction>,
    /// SETUP_SIGNING messages obeyed (a key set, changed or cleared) ...
    pub signing_setups: u64,
    /// ... and refused (armed; or clearing a key that is not there).
    pub signing_setups_refused: u64,
    pub rx_dropped_fault: u64,
    pub tx_dropped_fault: u64,
    pub tx_dropped_full: u64,
    pub tx_frames: u64,
    pub commands: u64,
    pub acks: u64,
    pub commands_not_for_us: u64,
    /// Commands with an id the dialect does not know, answered UNSUPPORTED.
    pub unsupported_commands: u64,
    pub setpoints: u64,
    pub setpoints_rejected: u64,
    /// Intervals between consecutive setpoints as the mock received them, ms.
    pub setpoint_interval_p50_ms: Option<f64>,
    pub setpoint_interval_p99_ms: Option<f64>,
    pub setpoint_interval_max_ms: Option<f64>,
    pub landing_targets: u64,
    pub armed: bool,
    pub mode: String,
    /// The drone's true position and velocity (NED, m and m/s) and the board origin's position
    /// (NED, m) at the snapshot: what an observer on the deck would see.
    pub drone_ned_m: [f64; 3],
    pub drone_velocity_ned_mps: [f64; 3],
    pub deck_ned_m: [f64; 3],
    pub touchdown: Option<crate::world::Touchdown>,
    pub touchdown_success: Option<bool>,
    /// The frame stream's counters, when it runs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames: Option<frames::FrameSummary>,
}

/// Why the mock could not run.
#[derive(Debug, thiserror::Error)]
pub enum AutopilotError {
    #[error(transparent)]
    Endpoint(#[from] endpoint::EndpointError),
    #[error("scenario {0}: {1}")]
    World(String, String),
    #[error("physics rate {0} Hz: must be within 200..=2000")]
    PhysicsRate(f64),
    #[error("frame stream: {0}")]
    Frames(String),
}

/// How long after DO_SET_MODE's first (unconditional) ack its real result follows, s (PX4:
/// 2–4 ms).
pub const SET_MODE_SECOND_ACK_S: f64 = 0.003;

/// A message waiting for its delivery time (constant latency per line, so FIFO).
struct Line {
    queue: std::collections::VecDeque<(f64, MavMessage)>,
}

impl Line {
    fn new() -> Self {
        Self { queue: std::collections::VecDeque::new() }
    }
}

/// The running mock: world, PX4 state, streams, endpoint.
struct Mock {
    opts: AutopilotOptions,
    world: World,
    px4: Px4,
    streams: Streams,
    endpoint: Endpoint,
    encoder: Encoder,
    /// The [`TriggeredFault`]'s window (world time, s), once started.
    fault_window: Option<(f64, f64)>,
    /// Forged datagrams sent so far (by the forging task).
    forged: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// The signing state of [`AutopilotOptions::signing`], shared by the encoder and the
    /// hand-built frames (one running timestamp).
    signing: Option<std::sync::Arc<boatland::link::SigningData>>,
    layout: boatland::vision::board::BoardLayout,
    pose_options: PoseOptions,
    prior: Option<(f64, BoardPose)>,
    corners: Vec<TagCorners>,
    /// Camera detections (camera latency less the link's), delayed acks.
    camera_line: Line,
    ack_line: Line,
    due: Vec<u32>,
    summary: Summary,
    last_setpoint_wall: Option<Instant>,
    intervals_ms: Vec<f64>,
    touchdown_sent: bool,
    /// When the flight began for the time limit: boot for an in-air start, else the lift-off.
    flight_start_s: Option<f64>,
    land_mode_since_s: Option<f64>,
    battery: f64,
    boot: Instant,
    rng: ChaCha8Rng,
    /// The frame stream, its next capture time (world s), sequence, drop stream, latency and
    /// drop probability.
    frames: Option<frames::FrameServer>,
    frame_next_s: f64,
    frame_sequence: u32,
    frame_rng: ChaCha8Rng,
    frame_latency_s: f64,
    frame_drop: f64,
    /// Wall-clock instant and world time of the schedule's epoch (the boot, or the last reset):
    /// world time t happened at `epoch.0 + (t - epoch.1)`.
    epoch: (Instant, f64),
}

fn server_render_config(f: Option<&frames::FrameStreamOptions>) -> &crate::render::RenderConfig {
    static DEFAULT: std::sync::OnceLock<crate::render::RenderConfig> = std::sync::OnceLock::new();
    f.map(|f| &f.render).unwrap_or_else(|| DEFAULT.get_or_init(crate::render::RenderConfig::default))
}

/// Resolves a scenario's world the way `run_episode` does (start jitter from the seed).
pub fn world_config(s: &Scenario, seed: u64) -> WorldConfig {
    let mut cfg = s.world.clone();
    if s.start_jitter_m > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5747_4152_5400_0000);
        let r = s.start_jitter_m * rng.gen::<f64>().sqrt();
        let a = rng.gen::<f64>() * std::f64::consts::TAU;
        cfg.start.offset_m[0] += r * a.cos();
        cfg.start.offset_m[1] += r * a.sin();
    }
    cfg
}

fn view(world: &World) -> VehicleView {
    let d = world.drone();
    VehicleView {
        position_ned_m: d.position_ned_m,
        velocity_ned_mps: d.velocity_ned_mps,
        yaw_rad: d.attitude.yaw_rad,
        on_surface: !matches!(world.phase(), Phase::Airborne),
    }
}

/// Runs the mock until `shutdown` resolves (or `opts.duration` passes). `on_ready` receives the
/// bound local address once the endpoint is open (tests bind port 0).
///
/// # Errors
/// [`AutopilotError`] when the endpoint cannot open or the scenario's world is invalid.
pub async fn run(
    opts: AutopilotOptions,
    shutdown: impl Future<Output = ()>,
    on_ready: impl FnOnce(Option<std::net::SocketAddr>),
) -> Result<Summary, AutopilotError> {
    if !(200.0..=2000.0).contains(&opts.physics_rate_hz) {
        return Err(AutopilotError::PhysicsRate(opts.physics_rate_hz));
    }
    let cfg = world_config(&opts.scenario, opts.seed);
    let layout = opts.scenario.marker.layout();
    let world = World::new(&cfg, &layout, opts.seed).map_err(|e| AutopilotError::World(opts.scenario.name.clone(), e))?;
    // The link's latency each way: the world's telemetry latency plus any injected.
    let mut faults = opts.faults;
    faults.latency_s += cfg.telemetry.latency_s;
    let endpoint = Endpoint::open(&opts.address, faults, opts.seed, opts.signing.as_ref()).await?;
    let signing = opts.signing.as_ref().map(|k| std::sync::Arc::new(k.signing_data()));
    let frame_server = match &opts.frames {
        Some(f) => Some(frames::FrameServer::start(f, &world.true_camera().model, &layout, opts.seed ^ 0x4652_414d_4553).map_err(AutopilotError::Frames)?),
        None => None,
    };
    let frame_latency_s = opts.frames.as_ref().and_then(|f| f.latency_s).unwrap_or(cfg.camera.latency_s);
    let frame_drop = opts.frames.as_ref().and_then(|f| f.drop_probability).unwrap_or(cfg.camera.drop_probability);
    on_ready(endpoint.local_addr);
    let v = view(&world);
    let px4 = if v.on_surface { Px4::new(opts.px4.clone(), &v) } else { Px4::new_in_air(opts.px4.clone(), &v) };
    let streams = Streams::new(&streams::px4_onboard_defaults(cfg.camera.rate_hz), 0.0, opts.physics_rate_hz);
    let mut mock = Mock {
        encoder: Encoder::new(opts.system_id, opts.component_id, signing.clone()),
        signing,
        fault_window: None,
        forged: Default::default(),
        flight_start_s: (!v.on_surface).then_some(0.0),
        summary: Summary { scenario: opts.scenario.name.clone(), ..Default::default() },
        opts,
        world,
        px4,
        streams,
        endpoint,
        layout,
        pose_options: PoseOptions::default(),
        prior: None,
        corners: Vec::with_capacity(8),
        camera_line: Line::new(),
        ack_line: Line::new(),
        due: Vec::with_capacity(16),
        last_setpoint_wall: None,
        intervals_ms: Vec::new(),
        touchdown_sent: false,
        land_mode_since_s: None,
        battery: 100.0,
        boot: Instant::now(),
        rng: ChaCha8Rng::seed_from_u64(0),
        frames: frame_server,
        frame_next_s: 0.0,
        frame_sequence: 0,
        frame_rng: ChaCha8Rng::seed_from_u64(0),
        frame_latency_s,
        frame_drop,
        epoch: (Instant::now(), 0.0),
    };
    mock.frame_rng = ChaCha8Rng::seed_from_u64(mock.opts.seed ^ 0xF7A3_E000);
    mock.epoch = (mock.boot, 0.0);
    mock.rng = ChaCha8Rng::seed_from_u64(mock.opts.seed ^ 0xA070_0000);
    mock.run(shutdown).await;
    Ok(mock.finish())
}

impl Mock {
    async fn run(&mut self, shutdown: impl Future<Output = ()>) {
        let dt = 1.0 / self.opts.physics_rate_hz;
        let mut tick = tokio::time::interval(Duration::from_secs_f64(dt));
        tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
        let mut stats_tick = tokio::time::interval(self.opts.stats_every.unwrap_or(Duration::from_secs(3600)));
        stats_tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
        stats_tick.tick().await;
        let end = self.opts.duration.map(|d| self.boot + d);
        let stop = async move {
            match end {
                Some(e) => tokio::select! { _ = shutdown => {}, _ = tokio::time::sleep_until(e) => {} },
                None => shutdown.await,
            }
        };
        tokio::pin!(stop);
        let mut epoch = self.boot;
        let mut epoch_steps: u64 = 0;
        let mut pending: std::collections::VecDeque<endpoint::Incoming> = std::collections::VecDeque::new();
        loop {
            tokio::select! {
                _ = &mut stop => break,
                incoming = self.endpoint.rx.recv() => {
                    let Some(incoming) = incoming else { break };
                    if incoming.due > Instant::now() {
                        pending.push_back(incoming);
                    } else {
                        self.on_incoming(incoming);
                    }
                }
                _ = tick.tick() => {
                    let now = Instant::now();
                    while pending.front().is_some_and(|p| p.due <= now) {
                        let incoming = pending.pop_front().unwrap();
                        self.on_incoming(incoming);
                    }
                    let elapsed = now.saturating_duration_since(epoch).as_secs_f64();
                    let target = (elapsed / dt).floor() as u64;
                    let behind = target.saturating_sub(epoch_steps);
                    let lag_ms = behind as f64 * dt * 1000.0;
                    self.summary.max_lag_ms = self.summary.max_lag_ms.max(lag_ms);
                    if lag_ms > 1000.0 {
                        // Stopped (SIGSTOP, a debugger): do not fast-forward the world.
                        self.summary.schedule_resets += 1;
                        epoch = now;
                        epoch_steps = 0;
                        self.epoch = (now, self.world.time_s());
                        self.step(dt);
                        continue;
                    }
                    while epoch_steps < target {
                        self.step(dt);
                        epoch_steps += 1;
                    }
                    self.flush_lines();
                }
                _ = stats_tick.tick(), if self.opts.stats_every.is_some() => {
                    let s = self.snapshot();
                    println!("{}", serde_json::to_string(&s).unwrap_or_default());
                }
            }
        }
    }

    fn now_s(&self) -> f64 {
        self.world.time_s()
    }

    /// World time `t_s` on the autopilot's boot clock (its rate error applied), s.
    fn boot_s(&self, t_s: f64) -> f64 {
        t_s * (1.0 + self.world.config().telemetry.boot_clock_rate_error)
    }

    fn on_incoming(&mut self, incoming: endpoint::Incoming) {
        if self.fault_active(FaultKind::LinkCut) {
            self.summary.fault_dropped_rx += (incoming.frames.len() + incoming.unknown_commands.len()) as u64;
            return;
        }
        for f in incoming.frames {
            self.on_frame(f);
        }
        for u in incoming.unknown_commands {
            if !self.ours(u.target_system, u.target_component) {
                self.summary.commands_not_for_us += 1;
                continue;
            }
            self.summary.commands += 1;
            self.summary.acks += 1;
            self.summary.unsupported_commands += 1;
            let seq = self.reserve_sequence();
            let bytes = raw::command_ack(seq, self.opts.system_id, self.opts.component_id, u.command, 3, (u.source_system, u.source_component));
            let bytes = self.signed(bytes, raw::COMMAND_ACK.1);
            self.emit(bytes, Duration::ZERO);
        }
    }

    /// A sequence number for a hand-built frame, taken from the encoder's running count (by
    /// encoding and discarding a message), so the companion sees no gap.
    fn reserve_sequence(&mut self) -> u8 {
        let bytes = self.encoder.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        bytes[4]
    }

    /// A message our dialect does not know (PX4 streams them), with a placeholder payload.
    fn send_unknown(&mut self, id: u32) {
        let Some(&(_, extra, len)) = telemetry::UNKNOWN_TO_OUR_DIALECT.iter().find(|u| u.0 == id) else { return };
        let mut payload = [0u8; 64];
        for (k, b) in payload[..len].iter_mut().enumerate() {
            *b = (k as u8).wrapping_mul(37).wrapping_add(id as u8) | 1;
        }
        let seq = self.reserve_sequence();
        let bytes = raw::frame(seq, self.opts.system_id, self.opts.component_id, id, &payload[..len], extra);
        let bytes = self.signed(bytes, extra);
        self.emit(bytes, Duration::ZERO);
    }

    /// PARAM_SET of one of [`px4::MAVLINK_PARAMS`]: taken (or refused) and answered with the
    /// value now held, as PX4 answers; any other name is not answered.
    fn on_param_set(&mut self, p: &PARAM_SET_DATA) {
        let name = p.param_id.to_str().unwrap_or("");
        let Some(i) = px4::MAVLINK_PARAMS.iter().position(|n| *n == name) else { return };
        let bits = i32::from_ne_bytes(p.param_value.to_ne_bytes());
        match (i, p.param_type) {
            (0, MavParamType::MAV_PARAM_TYPE_INT32) => {
                if let Some(action) = px4::LossAction::from_com_obl_rc_act(bits) {
                    self.px4.params.offboard_loss_action = action;
                    self.px4.params.com_obl_rc_act = Some(bits);
                }
            }
            (1, MavParamType::MAV_PARAM_TYPE_REAL32) if p.param_value.is_finite() && (0.0..=60.0).contains(&p.param_value) => {
                self.px4.params.offboard_loss_timeout_s = p.param_value as f64;
            }
            _ => {}
        }
        self.summary.param_sets += 1;
        self.send_param(i);
    }

    /// PARAM_VALUE of [`px4::MAVLINK_PARAMS`]`[i]`.
    fn send_param(&mut self, i: usize) {
        let p = &self.px4.params;
        let (value, ty) = match i {
            0 => (
                f32::from_ne_bytes(p.com_obl_rc_act.unwrap_or(p.offboard_loss_action.com_obl_rc_act()).to_ne_bytes()),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
            _ => (p.offboard_loss_timeout_s as f32, MavParamType::MAV_PARAM_TYPE_REAL32),
        };
        let m = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: px4::MAVLINK_PARAMS.len() as u16,
            param_index: i as u16,
            param_id: px4::MAVLINK_PARAMS[i].into(),
            param_type: ty,
        });
        self.send(&m);
    }

    /// SETUP_SIGNING as PX4's signing documentation (main, 2026-04) gives its rules: with no key
    /// provisioned, a key is set from any link; with one, the message must itself be signed
    /// with the current key (the decoder has already rejected it otherwise) and sets a new key,
    /// or, all zero with a zero timestamp, turns signing off; never while armed. PX4 answers
    /// nothing; the mock counts (`signing_setups`, `signing_setups_refused`). Not modelled: the
    /// older rule of PX4's docs that SETUP_SIGNING is taken on a USB link only, and the key's
    /// persistence across reboots (the mock has no SD card: `--signing-key` is its key file).
    fn on_setup_signing(&mut self, f: &Frame, setup: &SETUP_SIGNING_DATA) {
        if !self.ours(setup.target_system, setup.target_component) {
            return;
        }
        let off = setup.secret_key.iter().all(|&b| b == 0) && setup.initial_timestamp == 0;
        let refused = self.px4.armed() || (self.signing.is_some() && !f.signed) || (self.signing.is_none() && off);
        if refused {
            self.summary.signing_setups_refused += 1;
            return;
        }
        self.summary.signing_setups += 1;
        let key = (!off).then(|| boatland::link::SigningKey::new(setup.secret_key));
        self.signing = key.as_ref().map(|k| std::sync::Arc::new(k.signing_data()));
        self.encoder.set_signing(self.signing.clone());
        self.endpoint.set_signing(key);
    }

    /// A hand-built frame, signed when signing is on (as everything the mock sends then).
    fn signed(&self, bytes: Vec<u8>, crc_extra: u8) -> Vec<u8> {
        match &self.signing {
            Some(s) => boatland::link::frame::sign_frame(&bytes, crc_extra, s),
            None => bytes,
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = self.encoder.encode(msg);
        self.emit(bytes, Duration::ZERO);
    }

    /// Every frame the mock sends goes out here (`extra` later than the link latency), unless
    /// a link cut swallows it.
    fn emit(&mut self, bytes: Vec<u8>, extra: Duration) {
        if self.fault_active(FaultKind::LinkCut) {
            self.summary.fault_dropped_tx += 1;
            return;
        }
        self.endpoint.send_after(bytes, extra);
    }

    /// Whether a fault of `kind` is in its window now.
    fn fault_active(&self, kind: FaultKind) -> bool {
        let t = self.world.time_s();
        self.opts.fault.is_some_and(|f| f.kind == kind) && self.fault_window.is_some_and(|(a, b)| t >= a && t < b)
    }

    /// Starts the [`TriggeredFault`] once the vehicle, in OFFBOARD, is at or below its height.
    fn trigger_fault(&mut self, t: f64) {
        let Some(f) = self.opts.fault else { return };
        if self.fault_window.is_some() || !self.px4.mode().is_offboard() {
            return;
        }
        let d = self.world.drone().position_ned_m;
        let deck = self.world.deck().position_ned_m;
        if deck.z - d.z > f.at_height_m {
            return;
        }
        self.fault_window = Some((t, t + f.duration_s));
        self.summary.fault_started_s = Some(t);
        eprintln!("autopilot: fault {:?} for {} s at {:.2} m above the deck", f.kind, f.duration_s, deck.z - d.z);
        if matches!(f.kind, FaultKind::ForgeHeartbeat | FaultKind::ForgeTarget | FaultKind::ForgeCommand | FaultKind::ForgeOnGround) {
            if let Some(to) = self.endpoint.peer() {
                tokio::spawn(forge(f.kind, to, f.duration_s, std::sync::Arc::clone(&self.forged)));
            } else {
                eprintln!("autopilot: no companion address to forge to");
            }
        }
    }

    /// One physics step and everything scheduled on it.
    fn step(&mut self, dt: f64) {
        let t = self.now_s();
        let v = view(&self.world);
        let c = self.px4.update(t, &v);
        if self.px4.mode().is_offboard() {
            // The companion's setpoints: PX4 flies them on its velocity estimate.
            self.world.set_setpoint_on_estimate(c.velocity_ned_mps, c.yaw_rate_radps);
        } else {
            self.world.set_setpoint(c.velocity_ned_mps, c.yaw_rate_radps);
        }
        self.handle_events(t);
        if self.px4.armed() {
            self.battery = (self.battery - dt * 100.0 / 1200.0).max(0.0); // 20 min of flight
        }
        self.streams_due(t);
        self.frame_due(t);
        self.world.step(dt);
        self.trigger_fault(t);
        self.check_touchdown();
        self.summary.physics_steps += 1;
    }

    fn handle_events(&mut self, t: f64) {
        for ev in self.px4.take_events() {
            let text = match &ev {
                Event::ModeChanged { to, reason, .. } => {
                    self.land_mode_since_s = (*to == Px4Mode::LAND).then_some(t);
                    if to.is_offboard() && self.px4.armed() {
                        // The companion's mission took control: a boat held until then
                        // (`BoatStart::WithMission`) starts, as the bridge starts its deck.
                        self.world.release_boat();
                    }
                    if *reason == "offboard lost" {
                        Some((MavSeverity::MAV_SEVERITY_WARNING, format!("Failsafe: offboard lost, {}", to.name())))
                    } else {
                        None
                    }
                }
                Event::Disarmed { reason } if reason.starts_with("landed") || reason.starts_with("no take-off") => {
                    Some((MavSeverity::MAV_SEVERITY_INFO, format!("Disarmed by auto disarm: {reason}")))
                }
                Event::InAir => {
                    self.flight_start_s.get_or_insert(t);
                    None
                }
                Event::TakeoffAlreadyHigher => Some((MavSeverity::MAV_SEVERITY_WARNING, "Already higher than takeoff altitude".to_string())),
                Event::DisarmDenied => Some((MavSeverity::MAV_SEVERITY_CRITICAL, "Disarming denied: not landed".to_string())),
                _ => None,
            };
            if let Some((sev, text)) = text {
                let m = telemetry::statustext(sev, &text);
                self.send(&m);
            }
        }
    }

    fn streams_due(&mut self, t: f64) {
        let mut due = std::mem::take(&mut self.due);
        due.clear();
        self.streams.due(t, &mut due);
        for &id in &due {
            if id == id::LANDING_TARGET {
                self.camera_frame(t);
            } else if matches!(id, id::UNKNOWN_8 | id::UNKNOWN_380 | id::UNKNOWN_411 | id::UNKNOWN_436) {
                self.send_unknown(id);
            } else if let Some(m) = self.message(id, t) {
                self.send(&m); // the endpoint delays it by the link latency
            }
        }
        self.due = due;
    }

    /// The message `id` now (streams and REQUEST_MESSAGE), stamped on the boot clock.
    fn message(&mut self, id: u32, t: f64) -> Option<MavMessage> {
        let home = self.px4.home_ned();
        let alt0 = self.px4.origin_amsl_m();
        let tb = self.boot_s(t);
        Some(match id {
            id::HEARTBEAT => telemetry::heartbeat(self.px4.armed(), self.px4.mode()),
            id::SYS_STATUS => {
                let s = self.endpoint.decoder_stats.snapshot();
                let e = &self.endpoint.stats;
                let dropped = e.rx_dropped_fault.load(std::sync::atomic::Ordering::Relaxed);
                let total = s.rx_frames + dropped;
                let rate = (dropped * 10_000).checked_div(total).unwrap_or(0) as u16;
                let ready = t >= self.px4.params.prearm_delay_s;
                telemetry::sys_status(ready, self.battery.round() as i8, s.rejected_total(), rate)
            }
            id::EXTENDED_SYS_STATE => telemetry::extended_sys_state(self.px4.landed_state(&view(&self.world))),
            id::ATTITUDE => {
                let a = self.world.sample_attitude();
                telemetry::attitude(tb, &a)
            }
            id::ATTITUDE_QUATERNION => {
                let a = self.world.sample_attitude();
                telemetry::attitude_quaternion(tb, &a)
            }
            id::LOCAL_POSITION_NED => {
                let p = self.world.sample_position();
                let v = self.world.sample_velocity();
                telemetry::local_position(tb, &p, &v)
            }
            id::GLOBAL_POSITION_INT => {
                let p = self.world.sample_position();
                let v = self.world.sample_velocity_smooth();
                telemetry::global_position(tb, &p, &v, self.world.drone().attitude.yaw_rad, &home, alt0)
            }
            id::HIGHRES_IMU => telemetry::highres_imu(tb, self.world.drone(), alt0),
            id::DISTANCE_SENSOR => {
                let on_surface = !matches!(self.world.phase(), Phase::Airborne);
                let raw = self.world.sample_range_unclipped();
                let c = &self.world.config().range;
                let reading = match raw {
                    _ if on_surface => telemetry::RangeReading::TooClose,
                    Some(r) if r < c.min_m => telemetry::RangeReading::TooClose,
                    Some(r) if r <= c.max_m => telemetry::RangeReading::Distance(r),
                    _ => telemetry::RangeReading::NoReturn,
                };
                telemetry::distance_sensor(tb, reading, c.min_m, c.max_m)
            }
            id::HOME_POSITION => telemetry::home_position(tb, &home, alt0),
            id::AUTOPILOT_VERSION => telemetry::autopilot_version(),
            id::BOATLAND_SIM_TRUTH => telemetry::sim_truth(tb, &self.world),
            id::HIL_STATE_QUATERNION => telemetry::hil_state_quaternion(tb, self.world.drone(), alt0),
            id::ODOMETRY => {
                let p = self.world.sample_position();
                let v = self.world.sample_velocity_smooth();
                telemetry::odometry(tb, &p, &v, self.world.drone())
            }
            id::VFR_HUD => {
                let d = *self.world.drone();
                let t_max = self.world.drone_params().max_thrust_to_weight * crate::world::G_MPS2;
                let throttle = if self.px4.armed() { d.thrust_mps2 / t_max } else { 0.0 };
                telemetry::vfr_hud(&d.velocity_ned_mps, d.attitude.yaw_rad, alt0 - d.position_ned_m.z, throttle)
            }
            id::GPS_RAW_INT => {
                let p = self.world.sample_position();
                let v = self.world.sample_velocity_smooth();
                telemetry::gps_raw_int(tb, &p, &v, alt0)
            }
            id::SYSTEM_TIME => telemetry::system_time(tb),
            id::BATTERY_STATUS => telemetry::battery_status(self.battery.round() as i8),
            id::TIMESYNC => telemetry::timesync_request(tb),
            id::BOATLAND_TOUCHDOWN => {
                let td = *self.world.touchdown()?;
                self.touchdown_message(&td)
            }
            _ => return None,
        })
    }

    /// A rendered frame for the stream, when one is due: the views over the exposure now,
    /// capture time on the boot clock, delivery after the latency (or a drop).
    fn frame_due(&mut self, t: f64) {
        if self.fault_active(FaultKind::CameraCut) {
            return;
        }
        let Some(server) = &self.frames else { return };
        if t + 1e-9 < self.frame_next_s {
            return;
        }
        let period = 1.0 / self.world.config().camera.rate_hz;
        self.frame_next_s += period;
        if self.frame_next_s <= t {
            self.frame_next_s = t + period;
        }
        let sequence = self.frame_sequence;
        self.frame_sequence = self.frame_sequence.wrapping_add(1);
        if self.frame_rng.gen::<f64>() < self.frame_drop {
            server.dropped();
            return;
        }
        let r = server_render_config(self.opts.frames.as_ref());
        let views = if self.fault_active(FaultKind::Occlusion) {
            Vec::new()
        } else {
            crate::render::exposure_views(&self.world, r.exposure_time_s, r.blur_samples)
        };
        let deliver_at = self.epoch.0 + Duration::from_secs_f64((t - self.epoch.1 + self.frame_latency_s).max(0.0));
        let capture_time_us = (self.boot_s(t) * 1e6).round() as u64;
        server.capture(frames::Capture { sequence, capture_time_us, deliver_at: deliver_at.into_std(), views });
    }

    /// A camera frame: capture, pose fit with the controller's camera model (as `episode.rs`),
    /// and a LANDING_TARGET after the camera latency.
    fn camera_frame(&mut self, t: f64) {
        if self.fault_active(FaultKind::CameraCut) || self.fault_active(FaultKind::Occlusion) {
            return;
        }
        self.corners.clear();
        if !self.world.capture(&mut self.corners) || self.corners.is_empty() {
            return;
        }
        let camera = self.opts.scenario.controller.camera;
        let seed_pose = self.prior.filter(|(pt, _)| t - pt < 0.2).map(|(_, p)| p);
        let Ok(pose) = estimate_board_pose(&self.layout, &camera, &self.corners, seed_pose.as_ref(), &self.pose_options) else {
            return;
        };
        self.prior = Some((t, pose));
        let mount = &self.opts.scenario.controller.mount;
        // Placed with the drone's *estimated* position (the LOCAL_POSITION_NED the daemon
        // subtracts again): the camera measures the board relative to the drone, so the EKF's
        // position error must cancel. With the true position it did not, and the wander of the
        // estimate (σ 0.11 m) reached the daemon as target motion: Align oscillated at 0.2-0.6 m
        // on the mock, where PX4 under the bridge (BODY_FRD) held 3-7 cm.
        let p_est = self.world.sample_position();
        let d = self.world.drone();
        let m = telemetry::landing_target(
            self.boot_s(t),
            &pose.position_cam_m,
            &pose.rotation_cam_board,
            &mount.rotation_body_cam(),
            &mount.offset(),
            &p_est,
            &d.rotation_ned_body,
        );
        // Capture to arrival is the camera's latency: the link's own latency comes on top in the
        // endpoint.
        let c = self.world.config();
        let lat = (c.camera.latency_s - c.telemetry.latency_s).max(0.0);
        self.camera_line.queue.push_back((t + lat, m));
        self.summary.landing_targets += 1;
    }

    fn touchdown_message(&self, td: &crate::world::Touchdown) -> MavMessage {
        let in_time = self.flight_start_s.is_some_and(|s| td.time_s - s <= self.opts.scenario.time_limit_s);
        let success = telemetry::touchdown_success(td, in_time);
        let descent = self.land_mode_since_s.map(|s| td.time_s - s);
        telemetry::touchdown(self.boot_s(td.time_s), td, success, descent)
    }

    fn check_touchdown(&mut self) {
        if self.touchdown_sent {
            return;
        }
        if let Some(td) = self.world.touchdown().copied() {
            self.touchdown_sent = true;
            let m = self.touchdown_message(&td);
            if let MavMessage::BOATLAND_TOUCHDOWN(d) = &m {
                self.summary.touchdown_success = Some(d.success == 1);
            }
            self.summary.touchdown = Some(td);
            self.send(&m);
        }
    }

    fn flush_lines(&mut self) {
        let t = self.now_s();
        for which in 0..2 {
            loop {
                let line = match which {
                    0 => &mut self.camera_line,
                    _ => &mut self.ack_line,
                };
                match line.queue.front() {
                    Some((due, _)) if *due <= t + 1e-9 => {
                        let (_, m) = line.queue.pop_front().unwrap();
                        self.send(&m);
                    }
                    _ => break,
                }
            }
        }
    }

    fn ours(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.opts.system_id) && (component == 0 || component == self.opts.component_id)
    }

    fn on_frame(&mut self, f: Frame) {
        match &f.message {
            MavMessage::COMMAND_LONG(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7];
                self.on_command(&f, c.command, p, c.target_system, c.target_component);
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z];
                self.on_command(&f, c.command, p, c.target_system, c.target_component);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(sp) => {
                let ours = self.ours(sp.target_system, sp.target_component);
                let t = self.now_s();
                let yaw = self.world.drone().attitude.yaw_rad;
                match self.px4.on_setpoint(t, sp, ours, yaw) {
                    px4::SetpointVerdict::Accepted => {
                        let now = Instant::now();
                        if let Some(last) = self.last_setpoint_wall {
                            if self.intervals_ms.len() < 1_000_000 {
                                self.intervals_ms.push(now.saturating_duration_since(last).as_secs_f64() * 1000.0);
                            }
                        }
                        self.last_setpoint_wall = Some(now);
                        self.summary.setpoints += 1;
                    }
                    px4::SetpointVerdict::RejectedFrame => self.summary.setpoints_rejected += 1,
                    px4::SetpointVerdict::NotForUs => {}
                }
            }
            MavMessage::SETUP_SIGNING(setup) => self.on_setup_signing(&f, setup),
            MavMessage::PARAM_SET(p) if self.ours(p.target_system, p.target_component) => self.on_param_set(p),
            MavMessage::PARAM_REQUEST_READ(p) if self.ours(p.target_system, p.target_component) => {
                let name = p.param_id.to_str().unwrap_or("").to_string();
                let index = (p.param_index >= 0).then_some(p.param_index as usize);
                if let Some(i) = index.filter(|&i| i < px4::MAVLINK_PARAMS.len()).or_else(|| px4::MAVLINK_PARAMS.iter().position(|n| *n == name)) {
                    self.send_param(i);
                }
            }
            MavMessage::TIMESYNC(ts) if ts.tc1 == 0 => {
                // PX4 answers with its own clock (the boot clock, in ns).
                // World time now, between steps: the epoch's world time plus the wall time since.
                let t_now = self.epoch.1 + Instant::now().saturating_duration_since(self.epoch.0).as_secs_f64();
                let boot_s = self.boot_s(t_now);
                let now_ns = ((boot_s * 1e9) as i64).max(1);
                let m = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: now_ns, ts1: ts.ts1 });
                self.send(&m);
            }
            _ => {}
        }
    }

    fn ack(&mut self, f: &Frame, command: MavCmd, result: MavResult) -> MavMessage {
        self.summary.acks += 1;
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: f.header.system_id as u8,
            target_component: f.header.component_id,
        })
    }

    fn on_command(&mut self, f: &Frame, command: MavCmd, p: [f32; 7], target_system: u8, target_component: u8) {
        if !self.ours(target_system, target_component) {
            self.summary.commands_not_for_us += 1;
            return;
        }
        self.summary.commands += 1;
        let t = self.now_s();
        let v = view(&self.world);
        let (was_armed, was_mode) = (self.px4.armed(), self.px4.mode());
        // REQUEST_AUTOPILOT_CAPABILITIES is deprecated, but MAVSDK and QGC still send it.
        #[allow(deprecated)]
        let capabilities = MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES;
        let result = match command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let force = (p[1] - px4::FORCE_MAGIC).abs() < 0.5;
                self.px4.command_arm(t, p[0] > 0.5, force, &v)
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                // PX4 (main since 2025-04): the receiver's unconditional ACCEPTED at once, then
                // commander's real result 2-4 ms later (AUTOPILOTS.md). The last is the truth.
                let first = self.ack(f, command, MavResult::MAV_RESULT_ACCEPTED);
                self.send(&first);
                let result = self.px4.command_set_mode(t, p[0], p[1], p[2], &v);
                let ack = self.ack(f, command, result);
                let bytes = self.encoder.encode(&ack);
                self.emit(bytes, Duration::from_secs_f64(SET_MODE_SECOND_ACK_S));
                self.after_command(t, was_armed, was_mode);
                return;
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => self.px4.command_takeoff(t, p[6], &v),
            MavCmd::MAV_CMD_NAV_LAND => self.px4.command_land(t, &v),
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.px4.command_rtl(t, &v),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.streams.set_interval(p[0] as u32, p[1], t),
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                if self.streams.knows(id) {
                    let interval_us = self.streams.interval_us(id);
                    let m = MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA { interval_us, message_id: id as u16 });
                    self.send(&m);
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            c if c == MavCmd::MAV_CMD_REQUEST_MESSAGE || c == capabilities => {
                let id = if command == MavCmd::MAV_CMD_REQUEST_MESSAGE { p[0] as u32 } else { id::AUTOPILOT_VERSION };
                let msg = if id == id::LANDING_TARGET { None } else { self.message(id, t) };
                match msg {
                    Some(m) => {
                        // The message first, the ack ~10 ms later (as PX4).
                        self.send(&m);
                        let ack = self.ack(f, command, MavResult::MAV_RESULT_ACCEPTED);
                        self.ack_line.queue.push_back((t + 0.010, ack));
                        return;
                    }
                    None => MavResult::MAV_RESULT_FAILED,
                }
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        let ack = self.ack(f, command, result);
        self.send(&ack);
        self.after_command(t, was_armed, was_mode);
    }

    /// After a command: its events, and a heartbeat at once when arming or the mode changed.
    fn after_command(&mut self, t: f64, was_armed: bool, was_mode: Px4Mode) {
        self.handle_events(t);
        if self.px4.armed() != was_armed || self.px4.mode() != was_mode {
            let hb = telemetry::heartbeat(self.px4.armed(), self.px4.mode());
            self.send(&hb);
        }
    }

    fn snapshot(&self) -> Summary {
        let mut s = self.summary.clone();
        let d = self.endpoint.decoder_stats.snapshot();
        let e = &self.endpoint.stats;
        let r = |c: &std::sync::atomic::AtomicU64| c.load(std::sync::atomic::Ordering::Relaxed);
        s.uptime_s = self.boot.elapsed().as_secs_f64();
        s.frames = self.frames.as_ref().map(|f| f.stats.snapshot());
        s.cpu_percent = cpu_seconds().map(|c| 100.0 * c / s.uptime_s.max(1e-6));
        s.rx_bytes = d.rx_bytes;
        s.rx_frames = d.rx_frames;
        s.garbage_bytes = d.garbage_bytes;
        s.crc_errors = d.crc_errors;
        s.unknown_messages = d.unknown_messages;
        s.truncated_frames = d.truncated_frames;
        s.decode_errors = d.decode_errors;
        s.rejected_frames = d.rejected_total();
        s.signing = self.signing.is_some();
        s.offboard_loss_action = Some(self.px4.params.offboard_loss_action);
        s.fault_active = self.opts.fault.is_some_and(|f| self.fault_active(f.kind));
        s.forged_sent = self.forged.load(std::sync::atomic::Ordering::Relaxed);
        s.unsigned_rejected = d.unsigned_rejected;
        s.bad_signature_rejected = d.bad_signature_rejected + d.signature_future_rejected;
        s.rx_dropped_fault = r(&e.rx_dropped_fault);
        s.tx_dropped_fault = r(&e.tx_dropped_fault);
        s.tx_dropped_full = r(&e.tx_dropped_full);
        s.tx_frames = r(&e.tx_frames);
        let mut iv = self.intervals_ms.clone();
        iv.sort_by(|a, b| a.total_cmp(b));
        let pct = |q: f64| (!iv.is_empty()).then(|| iv[((iv.len() - 1) as f64 * q).round() as usize]);
        s.setpoint_interval_p50_ms = pct(0.5);
        s.setpoint_interval_p99_ms = pct(0.99);
        s.setpoint_interval_max_ms = iv.last().copied();
        s.armed = self.px4.armed();
        s.mode = self.px4.mode().name();
        let (d, deck) = (self.world.drone(), self.world.deck());
        s.drone_ned_m = d.position_ned_m.into();
        s.drone_velocity_ned_mps = d.velocity_ned_mps.into();
        s.deck_ned_m = deck.position_ned_m.into();
        s
    }

    fn finish(self) -> Summary {
        self.snapshot()
    }
}

/// Sends forged frames of `kind` to `to` from a fresh UDP socket (another port than the
/// mock's), 20 a second for `duration_s`.
async fn forge(kind: FaultKind, to: std::net::SocketAddr, duration_s: f64, sent: std::sync::Arc<std::sync::atomic::AtomicU64>) {
    let bind = if to.is_ipv6() { "[::]:0" } else { "0.0.0.0:0" };
    let Ok(socket) = tokio::net::UdpSocket::bind(bind).await else { return };
    let (system, component) = match kind {
        FaultKind::ForgeTarget => (99, 1),
        FaultKind::ForgeCommand => (255, 190),
        _ => (1, 1),
    };
    let mut enc = Encoder::new(system, component, None);
    let end = Instant::now() + Duration::from_secs_f64(duration_s);
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let t0 = Instant::now();
    while Instant::now() < end {
        tick.tick().await;
        let m = match kind {
            FaultKind::ForgeHeartbeat => telemetry::heartbeat(true, Px4Mode::HOLD),
            FaultKind::ForgeOnGround => telemetry::extended_sys_state(MavLandedState::MAV_LANDED_STATE_ON_GROUND),
            FaultKind::ForgeTarget => MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
                time_usec: t0.elapsed().as_micros() as u64,
                frame: MavFrame::MAV_FRAME_LOCAL_NED,
                x: 20.0,
                y: 0.0,
                z: 0.0,
                distance: 20.0,
                position_valid: MavBool::MAV_BOOL_TRUE,
                q: [1.0, 0.0, 0.0, 0.0],
                ..Default::default()
            }),
            _ => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_BOATLAND_LANDING,
                param1: 0.0,
                target_system: 1,
                target_component: 191,
                ..Default::default()
            }),
        };
        if socket.send_to(&enc.encode(&m), to).await.is_ok() {
            sent.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`).
fn cpu_seconds() -> Option<f64> {
    boatland::daemon::procfs::cpu_seconds(None)
}
