//! `boatland-sim bridge`: a virtual boat under any real SITL.
//!
//! ```text
//!  SITL (PX4 SIH: 14580 → 14540) ──UDP── bridge ──UDP── daemon (boatland run)
//!                                          └── frame stream (TCP) or LANDING_TARGET ──▶ daemon
//! ```
//!
//! The bridge sits between an autopilot's SITL and the daemon and **forwards every datagram
//! untouched** in both directions, but for the autopilot's downward `DISTANCE_SENSOR`, whose
//! reading it moves to the world airframe's sensor mount ([`range`]: PX4 SIH measures from the
//! vehicle origin and reads 0 cm on its ground, the world's LiDAR-Lite reads 7 cm there; the
//! frame keeps its sender and sequence number). Only two things are its own:
//! - one request to the SITL, `MAV_CMD_SET_MESSAGE_INTERVAL` for `HIL_STATE_QUATERNION` (PX4
//!   SIH's ground truth, off by default on the onboard link), sent with the bridge's own
//!   system/component ids ([`BridgeOptions::system_id`], [`BridgeOptions::component_id`], 1 and
//!   100 by default); the `COMMAND_ACK`s addressed to those ids are swallowed (cut out of their
//!   datagram, the rest of it forwarded as it came), every other byte goes through;
//! - the camera of a virtual deck ([`deck::VirtualDeck`]: the scenario's boat and waves, moved
//!   over the SITL's own ground) seen from the SITL's pose ([`pose`]): rendered frames over the
//!   frame stream (`boatland::vision::frame`, the mock's [`crate::autopilot::frames`] server, the
//!   default) or `LANDING_TARGET` messages injected towards the daemon.
//!
//! # Pose source
//! Ground truth when the SITL offers it on MAVLink (`HIL_STATE_QUATERNION` arrives within
//! [`BridgeOptions::truth_wait_s`] of the SITL's first datagram), otherwise the autopilot's
//! estimate (`LOCAL_POSITION_NED` + `ATTITUDE`), decided once and reported
//! ([`Event::PoseSource`]). A real camera measures the true relative position, so truth is
//! preferred; the estimate makes the camera see the board where the EKF believes it is.
//!
//! # Camera timing
//! Capture instants sit on the SITL's boot clock, every 1/rate s (the scenario's camera: 30 fps),
//! each taken as soon as the pose samples cover it, the pose interpolated there. Its capture
//! time (`FrameHeader::capture_time_us`, `LANDING_TARGET.time_usec`) is that boot time; it is
//! delivered the camera latency (≥ 40 ms on the floor) after the wall instant that boot time
//! happened, from the lower envelope of (arrival, stamp) of the stamped pose messages with the
//! clock's rate fitted ([`pose::BootClock`]: PX4 SIH's runs ~1 % slow here). PX4
//! SIH's `HIL_STATE_QUATERNION` carries `time_usec` 0 (measured): such a sample is stamped at its
//! arrival through the same window, i.e. as if it had come with the minimum delay. Frames are dropped
//! at the scenario's rate (≥ 2 %) from their own seeded stream, keeping their sequence numbers.
//!
//! # LANDING_TARGET
//! `MAV_FRAME_BODY_FRD` with `position_valid`: the board origin in the body frame from a pose fit
//! on the geometric camera's noisy corners (the mock's camera, [`crate::world::camera`]), and `q`
//! the board's orientation in the body frame. It goes out from the autopilot's system id and
//! component [`BridgeOptions::target_component`] (100, MAV_COMP_ID_CAMERA, by default) with
//! `time_usec` the capture as **UNIX time**: the daemon takes a boot-clock stamp only from the
//! autopilot's own component and would read ours as captured at its arrival, 40 ms late (see
//! `boatland::link::landing_target`), while a UNIX stamp from the same machine is read as an age.
//! The mock sends `MAV_FRAME_LOCAL_NED` instead, in its own (true) frame; under a real SITL the
//! local frame is the EKF's, which the bridge does not have at the capture time, and the body
//! frame needs none.
//!
//! # Robustness
//! Every datagram is forwarded whatever it holds; the bridge reads it with the link's decoder
//! (`boatland::link::frame`, counted garbage, never an error). Socket errors on receive or send
//! are counted and reported with the side they happened on, never fatal.

pub mod deck;
pub mod pose;
pub mod range;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use boatland::link::dialect::*;
use boatland::link::frame::{encode_as, Decoder, Encoder, Frame, LinkStats};
use boatland::link::{Address, MavMessage};
use boatland::vision::pose::{estimate_board_pose, BoardPose, PoseOptions, TagCorners};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use tokio::net::UdpSocket;

use crate::autopilot::frames::{Capture, FrameServer, FrameStreamOptions, FrameSummary};
use crate::render::View;
use crate::scenario::Scenario;
use crate::world::camera::GeometricCamera;
use crate::world::{Boat, Touchdown};
use deck::{Confirmation, VirtualDeck};
use pose::{Pose, PoseSource, Track};
use range::RangeMount;

/// `HIL_STATE_QUATERNION`'s message id.
pub const HIL_STATE_QUATERNION_ID: u32 = 115;

/// What the daemon's camera is.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per process
pub enum CameraOutput {
    /// Rendered frames over TCP (the bound listener and the render settings).
    Frames(FrameStreamOptions),
    /// LANDING_TARGET messages towards the daemon.
    LandingTarget,
}

/// Which pose source to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseChoice {
    /// Ground truth if the SITL offers it, else the estimate.
    Auto,
    /// Only the estimate (no request is sent).
    Estimate,
}

/// Everything the bridge needs.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// The SITL side: `udpin:0.0.0.0:14540` (PX4's onboard link sends to it) or `udpout:`.
    pub sitl: Address,
    /// The daemon side: `udpin:127.0.0.1:14541` (the daemon's `udpout:` points at it) or `udpout:`.
    pub daemon: Address,
    pub scenario: Scenario,
    /// The world seed (waves, start jitter, camera noise and drops).
    pub seed: u64,
    pub camera: CameraOutput,
    pub pose: PoseChoice,
    /// The bridge's own ids for its request to the SITL (its acks come back to them).
    pub system_id: u8,
    pub component_id: u8,
    /// Component id of the injected LANDING_TARGET and BOATLAND_TOUCHDOWN (system: the
    /// autopilot's).
    pub target_component: u8,
    /// Requested ground-truth rate, Hz.
    pub truth_rate_hz: f64,
    /// How long after the SITL's first datagram to wait for ground truth, s.
    pub truth_wait_s: f64,
    /// Camera latency and drop probability (`None`: the scenario's camera).
    pub latency_s: Option<f64>,
    pub drop_probability: Option<f64>,
    /// Emit [`Event::Stats`] this often.
    pub stats_every: Option<Duration>,
    /// Exit after this long.
    pub duration: Option<Duration>,
    /// When the boat's clock starts.
    pub boat_starts: BoatStart,
}

/// When the boat starts to move (its clock, hull and waves, stands at 0 until then).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoatStart {
    /// At the lift-off: the boat drives away while the drone climbs.
    Liftoff,
    /// When the autopilot's heartbeat first shows OFFBOARD (PX4 main mode 6): the landing
    /// mission starts over the still deck, then the boat moves off under the drone.
    Offboard,
}

impl BridgeOptions {
    /// The defaults around a scenario: PX4's companion port on the SITL side, 14541 on the
    /// daemon's, the rendered camera at `frames`.
    pub fn new(sitl: Address, daemon: Address, scenario: Scenario, camera: CameraOutput) -> Self {
        Self {
            sitl,
            daemon,
            scenario,
            seed: 1,
            camera,
            pose: PoseChoice::Auto,
            system_id: 1,
            component_id: 100,
            target_component: 100,
            truth_rate_hz: 50.0,
            truth_wait_s: 3.0,
            latency_s: None,
            drop_probability: None,
            stats_every: None,
            duration: None,
            boat_starts: BoatStart::Offboard,
        }
    }
}

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{side} side {address}: {source}")]
    Open { side: &'static str, address: String, source: std::io::Error },
    #[error("{side} side {address}: the bridge speaks UDP only (udpin:HOST:PORT or udpout:HOST:PORT)")]
    Unsupported { side: &'static str, address: String },
    #[error("scenario {0}: {1}")]
    World(String, String),
    #[error("frame stream: {0}")]
    Frames(String),
}

/// What the bridge reports as it runs (the binary prints them).
#[derive(Debug, Clone)]
pub enum Event {
    /// Both sockets are open (their local addresses), and the frame stream's, if any.
    Ready { sitl: SocketAddr, daemon: SocketAddr, frames: Option<SocketAddr> },
    /// The pose source, decided once, and why.
    PoseSource { source: PoseSource, reason: String },
    /// The touchdown on the virtual deck.
    Touchdown(Box<TouchdownReport>),
    /// A periodic summary (and the last one at exit).
    Stats(Box<Summary>),
    /// Something went wrong on one side (never fatal); `what` names it.
    Warning(String),
}

/// The touchdown report (the mock's `touchdown` and `touchdown_success`, and the bridge's own).
#[derive(Debug, Clone, Serialize)]
pub struct TouchdownReport {
    pub touchdown: Touchdown,
    /// The mock's verdict (`autopilot::telemetry::touchdown_success`: on the deck, |vz| ≤ 1 m/s,
    /// tilt ≤ 25°, within the time limit).
    pub touchdown_success: bool,
    /// `success` (that, and d ≤ 0.30 m: SPEC's landing success), `wide` (on the deck, farther
    /// out), `water` (off the deck), or `failed` (on the deck, too fast, tilted or late).
    pub verdict: &'static str,
    pub confirmed_by: Confirmation,
    pub pose_source: PoseSource,
    /// From the lift-off to the touchdown, s (the SITL's clock).
    pub flight_time_s: f64,
    pub scenario: String,
    pub seed: u64,
    pub boat_speed_mps: f64,
}

impl TouchdownReport {
    /// One line, as the demo prints the mock's touchdown.
    pub fn text(&self) -> String {
        let td = &self.touchdown;
        format!(
            "touchdown: {} — error {:.4} m, vz {:.2} m/s, tilt {:.1}°, {} ({}; {} s after the lift-off; confirmed by {}, pose {})",
            match self.verdict {
                "success" => "SUCCESS",
                "wide" => "WIDE",
                "water" => "WATER",
                _ => "FAILED",
            },
            td.error_m,
            td.vz_rel_mps,
            td.tilt_deg,
            if td.on_deck { "on the deck" } else { "not on the deck" },
            self.scenario,
            format_args!("{:.2}", self.flight_time_s),
            match self.confirmed_by {
                Confirmation::LandedState => "the landed state",
                Confirmation::StillAtGround => "the pose (still at the ground)",
            },
            self.pose_source.describe(),
        )
    }
}

/// Counters of one side.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SideSummary {
    pub local: Option<String>,
    /// Where datagrams for this side go (udpout: fixed; udpin: the last sender of a valid frame).
    pub peer: Option<String>,
    pub rx_datagrams: u64,
    pub rx_bytes: u64,
    pub rx_frames: u64,
    pub garbage_bytes: u64,
    pub crc_errors: u64,
    pub rx_errors: u64,
    /// Datagrams from the other side sent out here (untouched, or with our ack cut out).
    pub forwarded_datagrams: u64,
    pub forwarded_bytes: u64,
    /// Datagrams of our own sent out here.
    pub injected_datagrams: u64,
    pub injected_bytes: u64,
    /// Datagrams for this side dropped because no peer had spoken yet (udpin).
    pub no_peer: u64,
    pub tx_errors: u64,
}

/// The bridge's state, one JSON line per `--stats-every`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub uptime_s: f64,
    pub sitl: SideSummary,
    pub daemon: SideSummary,
    pub pose_source: Option<PoseSource>,
    pub truth_requests: u64,
    /// The SITL's answer to the ground-truth request, as MAV_RESULT's name.
    pub truth_ack: Option<String>,
    pub truth_samples: u64,
    /// Ground-truth samples without a time (`time_usec` 0, as PX4 SIH sends them), stamped at
    /// their arrival on the boot clock.
    pub truth_stamped_at_arrival: u64,
    pub estimate_samples: u64,
    /// Our COMMAND_ACKs cut out of the SITL's stream.
    pub swallowed_acks: u64,
    /// The SITL's range reading at rest on its ground, m (what [`range::RangeMount`] takes off).
    pub range_at_rest_m: Option<f64>,
    /// Downward DISTANCE_SENSOR frames rewritten to the world's sensor mount / forwarded as
    /// they came (no reading at rest known yet, signed, "nothing seen", or no attitude).
    pub range_rewritten: u64,
    pub range_untouched: u64,
    pub landing_targets: u64,
    pub lifted_off: bool,
    pub boat_time_s: f64,
    /// The drone (boat world, NED) and the board origin, m; height above the SITL's ground.
    pub drone_ned_m: Option<[f64; 3]>,
    pub deck_ned_m: [f64; 3],
    pub height_m: Option<f64>,
    pub frames: Option<FrameSummary>,
    pub touchdown: Option<Touchdown>,
    pub touchdown_success: Option<bool>,
}

/// One UDP side.
struct Side {
    name: &'static str,
    socket: Arc<UdpSocket>,
    listen: bool,
    peer: Option<SocketAddr>,
    decoder: Decoder,
    stats: Arc<LinkStats>,
    s: SideSummary,
}

impl Side {
    async fn open(name: &'static str, address: &Address) -> Result<Side, BridgeError> {
        let err = |source| BridgeError::Open { side: name, address: address.to_string(), source };
        let (socket, peer, listen) = match address {
            Address::UdpIn { host, port } => (UdpSocket::bind((host.as_str(), *port)).await.map_err(err)?, None, true),
            Address::UdpOut { host, port } => {
                let target = tokio::net::lookup_host((host.as_str(), *port))
                    .await
                    .map_err(err)?
                    .next()
                    .ok_or_else(|| err(std::io::Error::new(std::io::ErrorKind::NotFound, "does not resolve")))?;
                let bind = if target.is_ipv6() { "[::]:0" } else { "0.0.0.0:0" };
                (UdpSocket::bind(bind).await.map_err(err)?, Some(target), false)
            }
            _ => return Err(BridgeError::Unsupported { side: name, address: address.to_string() }),
        };
        let stats = Arc::new(LinkStats::default());
        let mut s = SideSummary { local: socket.local_addr().ok().map(|a| a.to_string()), ..Default::default() };
        s.peer = peer.map(|p| p.to_string());
        Ok(Side { name, socket: Arc::new(socket), listen, peer, decoder: Decoder::new(Arc::clone(&stats), None), stats, s })
    }

    /// Reads one datagram into frames; learns the peer (udpin) from a valid one.
    fn receive(&mut self, bytes: &[u8], from: SocketAddr, out: &mut Vec<Frame>) {
        self.s.rx_datagrams += 1;
        out.clear();
        self.decoder.push_datagram(bytes, out);
        if self.listen && !out.is_empty() && self.peer != Some(from) {
            self.peer = Some(from);
            self.s.peer = Some(from.to_string());
        }
    }

    /// Sends one datagram to the peer (never blocks: a full socket buffer counts an error).
    fn send(&mut self, bytes: &[u8], injected: bool) -> Option<String> {
        let Some(peer) = self.peer else {
            self.s.no_peer += 1;
            return None;
        };
        match self.socket.try_send_to(bytes, peer) {
            Ok(_) => {
                if injected {
                    self.s.injected_datagrams += 1;
                    self.s.injected_bytes += bytes.len() as u64;
                } else {
                    self.s.forwarded_datagrams += 1;
                    self.s.forwarded_bytes += bytes.len() as u64;
                }
                None
            }
            Err(e) => {
                self.s.tx_errors += 1;
                // The first few and then one in a thousand, not one per datagram.
                (self.s.tx_errors <= 3 || self.s.tx_errors % 1000 == 0)
                    .then(|| format!("{} side: sending {} bytes to {peer}: {e} ({} send errors so far)", self.name, bytes.len(), self.s.tx_errors))
            }
        }
    }

    fn summary(&self) -> SideSummary {
        let d = self.stats.snapshot();
        SideSummary { rx_bytes: d.rx_bytes, rx_frames: d.rx_frames, garbage_bytes: d.garbage_bytes, crc_errors: d.crc_errors, ..self.s.clone() }
    }
}

/// The ground-truth request's state.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Request {
    NotSent,
    Sent { at: Instant, tries: u32 },
    Answered(MavResult),
}

/// Tries of the request, one a second.
const REQUEST_TRIES: u32 = 5;

/// The camera's end of the bridge.
#[allow(clippy::large_enum_variant)] // one per process
enum Camera {
    Frames { server: FrameServer, rng: ChaCha8Rng, render: crate::render::RenderConfig },
    Target { camera: Box<GeometricCamera>, corners: Vec<TagCorners>, prior: Option<(f64, BoardPose)>, queue: std::collections::VecDeque<(Instant, Vec<u8>)> },
}

struct Bridge {
    opts: BridgeOptions,
    /// The camera as it really is (`world::camera::TrueCamera`).
    true_camera: crate::world::camera::TrueCamera,
    layout: boatland::vision::board::BoardLayout,
    sitl: Side,
    daemon: Side,
    started: Instant,
    /// The autopilot's (system, component), from its HEARTBEAT (PX4: 1, 1).
    autopilot: (u8, u8),
    heard_autopilot: bool,
    sitl_first_heard: Option<Instant>,
    request: Request,
    request_encoder: Encoder,
    inject_encoder: Option<Encoder>,
    truth: Track,
    estimate: Track,
    /// The first truth sample's (lat, lon, alt) (the truth frame's origin).
    origin: Option<(f64, f64, f64)>,
    source: Option<PoseSource>,
    deck: VirtualDeck,
    /// The last pose time fed to the deck.
    fed_s: f64,
    /// The boot clock against `started`, from every stamped pose message (ATTITUDE,
    /// LOCAL_POSITION_NED, a stamped HIL_STATE_QUATERNION).
    clock: pose::BootClock,
    next_capture_s: Option<f64>,
    sequence: u32,
    period_s: f64,
    latency_s: f64,
    drop_probability: f64,
    camera: Camera,
    summary: Summary,
    touchdown_reported: bool,
    frames_buf: Vec<Frame>,
    range_mount: RangeMount,
}

/// Runs the bridge until `shutdown` (or `opts.duration`); `on_event` gets what it reports.
///
/// # Errors
/// A socket that cannot open, a scenario whose world is invalid, a frame stream that cannot start.
pub async fn run(opts: BridgeOptions, shutdown: impl Future<Output = ()>, mut on_event: impl FnMut(Event)) -> Result<Summary, BridgeError> {
    let cfg = crate::autopilot::world_config(&opts.scenario, opts.seed);
    cfg.validate().map_err(|e| BridgeError::World(opts.scenario.name.clone(), e))?;
    let layout = opts.scenario.marker.layout();
    layout.validate().map_err(|e| BridgeError::World(opts.scenario.name.clone(), format!("board: {e}")))?;
    // The world's own streams (world/mod.rs: waves 1, camera noise 6, drops 7).
    let stream = |s: u64| {
        let mut r = ChaCha8Rng::seed_from_u64(opts.seed);
        r.set_stream(s);
        r
    };
    let mut boat = Boat::new(&cfg.boat, &cfg.waves, &mut stream(1));
    // The bridge runs the boat on its own clock from `--boat-starts` (VirtualDeck::boat_time):
    // a scenario's `boat.starts = "with_mission"` hold is released at that clock's zero.
    boat.release(0.0);
    let gear = cfg.drone.params().gear_height_m;
    let deck = VirtualDeck::new(boat, cfg.start.offset_m, gear, opts.boat_starts == BoatStart::Liftoff);
    let sitl = Side::open("SITL", &opts.sitl).await?;
    let daemon = Side::open("daemon", &opts.daemon).await?;
    // The camera as it really is: the calibration the daemon knows, off by the floor's seeded
    // error (as the mock's and the episode's, `world::camera::TrueCamera`).
    let true_camera = crate::world::camera::TrueCamera::draw(&cfg.camera, &mut stream(8));
    let (camera, frames_addr) = match &opts.camera {
        CameraOutput::Frames(f) => {
            let server = FrameServer::start(f, &true_camera.model, &layout, opts.seed ^ 0x4652_414d_4553).map_err(BridgeError::Frames)?;
            let a = server.local_addr();
            (Camera::Frames { server, rng: ChaCha8Rng::seed_from_u64(opts.seed ^ 0xF7A3_E000), render: f.render.clone() }, Some(a))
        }
        CameraOutput::LandingTarget => (
            Camera::Target {
                camera: Box::new(GeometricCamera::new(&true_camera, &cfg.camera, &layout, stream(6), stream(7))),
                corners: Vec::with_capacity(8),
                prior: None,
                queue: Default::default(),
            },
            None,
        ),
    };
    let local = |s: &Side| s.socket.local_addr().map_err(|source| BridgeError::Open { side: s.name, address: s.s.local.clone().unwrap_or_default(), source });
    on_event(Event::Ready { sitl: local(&sitl)?, daemon: local(&daemon)?, frames: frames_addr });
    let mut b = Bridge {
        period_s: 1.0 / cfg.camera.rate_hz,
        latency_s: opts.latency_s.unwrap_or(cfg.camera.latency_s),
        drop_probability: opts.drop_probability.unwrap_or(cfg.camera.drop_probability),
        request_encoder: Encoder::new(opts.system_id, opts.component_id, None),
        summary: Summary { scenario: opts.scenario.name.clone(), ..Default::default() },
        request: if opts.pose == PoseChoice::Estimate { Request::Answered(MavResult::MAV_RESULT_DENIED) } else { Request::NotSent },
        true_camera,
        layout,
        sitl,
        daemon,
        started: Instant::now(),
        autopilot: (1, 1),
        heard_autopilot: false,
        sitl_first_heard: None,
        inject_encoder: None,
        truth: Track::default(),
        estimate: Track::default(),
        origin: None,
        source: None,
        deck,
        fed_s: f64::NEG_INFINITY,
        clock: Default::default(),
        next_capture_s: None,
        sequence: 0,
        camera,
        touchdown_reported: false,
        frames_buf: Vec::with_capacity(16),
        range_mount: RangeMount::new(gear, cfg.range.offset_body_m),
        opts,
    };
    b.run(shutdown, &mut on_event).await;
    let s = b.snapshot();
    Ok(s)
}

impl Bridge {
    async fn run(&mut self, shutdown: impl Future<Output = ()>, on_event: &mut impl FnMut(Event)) {
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut stats = tokio::time::interval(self.opts.stats_every.unwrap_or(Duration::from_secs(3600)));
        stats.tick().await;
        let end = self.opts.duration.map(|d| tokio::time::Instant::from_std(self.started + d));
        let stop = async move {
            match end {
                Some(e) => tokio::select! { _ = shutdown => {}, _ = tokio::time::sleep_until(e) => {} },
                None => shutdown.await,
            }
        };
        tokio::pin!(stop);
        let (sitl_socket, daemon_socket) = (Arc::clone(&self.sitl.socket), Arc::clone(&self.daemon.socket));
        // Large enough for any datagram (a MAVLink frame is at most 280 bytes; PX4 packs several).
        let mut a = vec![0u8; 65_536];
        let mut d = vec![0u8; 65_536];
        loop {
            tokio::select! {
                _ = &mut stop => break,
                r = sitl_socket.recv_from(&mut a) => match r {
                    Ok((n, from)) => self.on_sitl_datagram(&a[..n], from, on_event),
                    Err(e) => self.rx_error(true, e, on_event),
                },
                r = daemon_socket.recv_from(&mut d) => match r {
                    Ok((n, from)) => self.on_daemon_datagram(&d[..n], from, on_event),
                    Err(e) => self.rx_error(false, e, on_event),
                },
                _ = tick.tick() => self.on_tick(on_event),
                _ = stats.tick(), if self.opts.stats_every.is_some() => on_event(Event::Stats(Box::new(self.snapshot()))),
            }
        }
    }

    fn rx_error(&mut self, sitl: bool, e: std::io::Error, on_event: &mut impl FnMut(Event)) {
        let side = if sitl { &mut self.sitl } else { &mut self.daemon };
        side.s.rx_errors += 1;
        if side.s.rx_errors <= 3 || side.s.rx_errors % 1000 == 0 {
            on_event(Event::Warning(format!("{} side: receiving: {e} ({} receive errors so far)", side.name, side.s.rx_errors)));
        }
    }

    fn on_daemon_datagram(&mut self, bytes: &[u8], from: SocketAddr, on_event: &mut impl FnMut(Event)) {
        let mut frames = std::mem::take(&mut self.frames_buf);
        self.daemon.receive(bytes, from, &mut frames);
        self.frames_buf = frames;
        if let Some(w) = self.sitl.send(bytes, false) {
            on_event(Event::Warning(w));
        }
    }

    fn on_sitl_datagram(&mut self, bytes: &[u8], from: SocketAddr, on_event: &mut impl FnMut(Event)) {
        let mut frames = std::mem::take(&mut self.frames_buf);
        self.sitl.receive(bytes, from, &mut frames);
        if !frames.is_empty() {
            self.sitl_first_heard.get_or_insert_with(Instant::now);
        }
        // Our acks are cut out, the range is moved to the world's mount; every other byte goes
        // on as it came.
        let mut edits: Vec<(usize, Vec<u8>)> = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            if matches!(&f.message, MavMessage::COMMAND_ACK(a) if a.target_system == self.opts.system_id && a.target_component == self.opts.component_id) {
                edits.push((i, Vec::new()));
                self.summary.swallowed_acks += 1;
            } else if let Some(bytes) = self.range_rewrite(f) {
                edits.push((i, bytes));
            }
        }
        let warning = if edits.is_empty() {
            self.daemon.send(bytes, false)
        } else {
            let mut out = Vec::with_capacity(bytes.len());
            let mut pos = 0;
            for (i, replacement) in &edits {
                let raw = &frames[*i].raw;
                if let Some(off) = find(&bytes[pos..], raw) {
                    out.extend_from_slice(&bytes[pos..pos + off]);
                    out.extend_from_slice(replacement);
                    pos += off + raw.len();
                }
            }
            out.extend_from_slice(&bytes[pos..]);
            if out.is_empty() { None } else { self.daemon.send(&out, false) }
        };
        if let Some(w) = warning {
            on_event(Event::Warning(w));
        }
        for f in &frames {
            self.on_sitl_frame(f);
        }
        self.frames_buf = frames;
        self.advance(on_event);
    }

    /// The bytes that replace an autopilot's downward DISTANCE_SENSOR frame, its reading moved to
    /// the world's sensor mount ([`range`]); `None` for any other frame, or to forward it as it
    /// came. With the vehicle still on its ground before the lift-off, the reading is also
    /// taken as the SITL's reading at rest.
    fn range_rewrite(&mut self, f: &Frame) -> Option<Vec<u8>> {
        let MavMessage::DISTANCE_SENSOR(m) = &f.message else { return None };
        if !self.is_autopilot(f) || m.orientation != MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270 {
            return None;
        }
        let latest = self.track().and_then(Track::latest);
        let reading_m = m.current_distance as f64 / 100.0;
        let in_range = m.current_distance <= m.max_distance;
        if in_range && self.deck.liftoff_s().is_none() {
            let at_rest = latest.as_ref().is_some_and(|p| {
                p.velocity_ned_mps.norm() < deck::STILL_SPEED_MPS / 3.0 && self.deck.height(&p.position_ned_m).is_some_and(|h| h.abs() < 0.02)
            });
            if at_rest {
                self.range_mount.at_rest(reading_m);
            }
        }
        let corrected = (in_range && !f.signed)
            .then(|| latest.and_then(|p| self.range_mount.corrected_m(reading_m, &p.rotation_ned_body)))
            .flatten();
        let Some(c) = corrected else {
            self.summary.range_untouched += 1;
            return None;
        };
        let mut moved = m.clone();
        moved.current_distance = ((c * 100.0).round() as u16).min(m.max_distance);
        self.summary.range_rewritten += 1;
        Some(encode_as(f.header, &MavMessage::DISTANCE_SENSOR(moved)))
    }

    fn is_autopilot(&self, f: &Frame) -> bool {
        f.header.system_id == self.autopilot.0 as u32 && f.header.component_id == self.autopilot.1
    }

    fn on_sitl_frame(&mut self, f: &Frame) {
        if let MavMessage::HEARTBEAT(h) = &f.message {
            if !self.heard_autopilot && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID {
                self.heard_autopilot = true;
                self.autopilot = (f.header.system_id as u8, f.header.component_id);
            }
            let offboard = boatland::link::Px4Mode::from_custom_mode(h.custom_mode).is_offboard();
            if self.opts.boat_starts == BoatStart::Offboard && offboard && self.is_autopilot(f) {
                if let Some(t) = self.clock.boot_of(self.started.elapsed().as_secs_f64()) {
                    self.deck.start_motion(t);
                }
            }
        }
        if let MavMessage::COMMAND_ACK(a) = &f.message {
            if a.target_system == self.opts.system_id
                && a.target_component == self.opts.component_id
                && a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                && matches!(self.request, Request::Sent { .. })
            {
                self.request = Request::Answered(a.result);
                self.summary.truth_ack = Some(format!("{:?}", a.result));
            }
            return;
        }
        if !self.is_autopilot(f) {
            return;
        }
        let now_s = self.started.elapsed().as_secs_f64();
        let stamp = match &f.message {
            MavMessage::HIL_STATE_QUATERNION(m) => {
                // PX4 SIH sends time_usec 0 (measured, main of 2026-03): stamp the sample at its
                // arrival on the boot clock, from the other messages' stamps (minimum delay).
                let t = if m.time_usec > 0 {
                    m.time_usec as f64 / 1e6
                } else if let Some(t) = self.clock.boot_of(now_s) {
                    self.summary.truth_stamped_at_arrival += 1;
                    t
                } else {
                    self.truth.rejected += 1;
                    return;
                };
                let (lat, lon, alt) = (m.lat as f64 / 1e7, m.lon as f64 / 1e7, m.alt as f64 / 1000.0);
                if let Some(q) = pose::quaternion(m.attitude_quaternion) {
                    let o = *self.origin.get_or_insert((lat, lon, alt));
                    let p = pose::geodetic_to_ned(o, lat, lon, alt);
                    let v = Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64) / 100.0;
                    self.truth.push_position(t, p, v);
                    self.truth.push_attitude(t, q, Vector3::new(m.rollspeed as f64, m.pitchspeed as f64, m.yawspeed as f64));
                    self.summary.truth_samples += 1;
                } else {
                    self.truth.rejected += 1;
                }
                (m.time_usec > 0).then_some(t)
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                let t = m.time_boot_ms as f64 / 1000.0;
                self.estimate.push_position(t, Vector3::new(m.x as f64, m.y as f64, m.z as f64), Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64));
                self.summary.estimate_samples += 1;
                Some(t)
            }
            MavMessage::ATTITUDE(m) => {
                let t = m.time_boot_ms as f64 / 1000.0;
                let q = UnitQuaternion::from_euler_angles(m.roll as f64, m.pitch as f64, m.yaw as f64);
                self.estimate.push_attitude(t, q, Vector3::new(m.rollspeed as f64, m.pitchspeed as f64, m.yawspeed as f64));
                Some(t)
            }
            MavMessage::EXTENDED_SYS_STATE(m) => {
                self.deck.set_on_ground(m.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND);
                None
            }
            _ => None,
        };
        if let Some(t) = stamp {
            self.clock.push(now_s, t);
        }
    }

    /// The track of the decided source.
    fn track(&self) -> Option<&Track> {
        match self.source? {
            PoseSource::GroundTruth => Some(&self.truth),
            PoseSource::Estimate => Some(&self.estimate),
        }
    }

    /// Seconds since `started` at which boot time `t` happened.
    fn wall_of(&self, t: f64) -> Option<f64> {
        self.clock.wall_of(t)
    }

    /// The instant `secs` after `started` (clamped: a stamp from the SITL may be absurd).
    fn instant(&self, secs: f64) -> Instant {
        let d = Duration::from_secs_f64(secs.abs().min(1e9));
        let t = if secs >= 0.0 { self.started.checked_add(d) } else { self.started.checked_sub(d) };
        t.unwrap_or(self.started)
    }

    /// Feeds the deck with the new poses and takes the captures they cover.
    fn advance(&mut self, on_event: &mut impl FnMut(Event)) {
        let Some(until) = self.track().and_then(Track::covered_until) else { return };
        if until > self.fed_s {
            if let Some(p) = self.track().and_then(|t| t.at(until)) {
                self.deck.on_pose(&p);
            }
            self.fed_s = until;
        }
        let from = self.track().and_then(Track::covered_from).unwrap_or(until);
        let mut next = match self.next_capture_s {
            Some(n) if n >= from && until - n < 1.0 => n,
            _ => until, // the first capture, or after a gap (the SITL stalled or rebooted)
        };
        while next <= until + 1e-9 {
            self.capture(next);
            next += self.period_s;
        }
        self.next_capture_s = Some(next);
        self.check_touchdown(on_event);
    }

    fn capture(&mut self, tc: f64) {
        let sequence = self.sequence;
        self.sequence = self.sequence.wrapping_add(1);
        let Some(pose) = self.track().and_then(|t| t.at(tc)) else { return };
        let Some(p_world) = self.deck.to_world(&pose.position_ned_m) else { return };
        // The latency is wall time (the camera's), after the wall instant of the capture.
        let Some(wall) = self.wall_of(tc) else { return };
        let deliver_at = self.instant(wall + self.latency_s);
        let captured_at = self.instant(wall);
        let (r_body_cam, offset) = (self.true_camera.rotation_body_cam, self.true_camera.offset_body);
        let drop = self.drop_probability;
        match &mut self.camera {
            Camera::Frames { server, rng, render } => {
                if rng.gen::<f64>() < drop {
                    server.dropped();
                    return;
                }
                let views = exposure_views(&pose, &p_world, (&r_body_cam, &offset), &self.deck, tc, render.exposure_time_s, render.blur_samples);
                server.capture(Capture { sequence, capture_time_us: (tc * 1e6).round().max(0.0) as u64, deliver_at, views });
            }
            Camera::Target { camera, corners, prior, queue } => {
                let deck = self.deck.deck(tc);
                if !camera.capture(&p_world, &pose.rotation_ned_body, &deck, corners) || corners.is_empty() {
                    return;
                }
                let model = self.opts.scenario.controller.camera;
                let seed_pose = prior.filter(|(pt, _)| tc - pt < 0.2).map(|(_, p)| p);
                let Ok(fit) = estimate_board_pose(&self.layout, &model, corners, seed_pose.as_ref(), &PoseOptions::default()) else { return };
                *prior = Some((tc, fit));
                let m = &self.opts.scenario.controller.mount;
                let unix_capture_us = unix_us(captured_at);
                let msg = landing_target_body(unix_capture_us, &fit.position_cam_m, &fit.rotation_cam_board, &m.rotation_body_cam(), &m.offset());
                let enc = self.inject_encoder.get_or_insert_with(|| Encoder::new(self.autopilot.0, self.opts.target_component, None));
                queue.push_back((deliver_at, enc.encode(&msg)));
                self.summary.landing_targets += 1;
            }
        }
    }

    fn on_tick(&mut self, on_event: &mut impl FnMut(Event)) {
        // Due LANDING_TARGETs.
        if let Camera::Target { queue, .. } = &mut self.camera {
            let now = Instant::now();
            let mut due = Vec::new();
            while queue.front().is_some_and(|(at, _)| *at <= now) {
                due.push(queue.pop_front().unwrap().1);
            }
            for bytes in due {
                if let Some(w) = self.daemon.send(&bytes, true) {
                    on_event(Event::Warning(w));
                }
            }
        }
        if self.source.is_none() {
            self.decide(on_event);
        }
    }

    /// The ground-truth request and the pose source's decision.
    fn decide(&mut self, on_event: &mut impl FnMut(Event)) {
        let mut decided = |b: &mut Self, source: PoseSource, reason: String| {
            b.source = Some(source);
            b.summary.pose_source = Some(source);
            on_event(Event::PoseSource { source, reason });
        };
        if self.summary.truth_samples >= 3 && self.opts.pose == PoseChoice::Auto {
            let why = format!("{} HIL_STATE_QUATERNION samples from the SITL", self.summary.truth_samples);
            return decided(self, PoseSource::GroundTruth, why);
        }
        match self.request {
            Request::Answered(r) if r != MavResult::MAV_RESULT_ACCEPTED => {
                let why = if self.opts.pose == PoseChoice::Estimate {
                    "chosen (--pose estimate)".to_string()
                } else {
                    format!("the SITL answered SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION) with {r:?}")
                };
                return decided(self, PoseSource::Estimate, why);
            }
            Request::NotSent if self.sitl.peer.is_some() => self.send_request(1),
            Request::Sent { at, tries } if at.elapsed() >= Duration::from_secs(1) && tries < REQUEST_TRIES => self.send_request(tries + 1),
            _ => {}
        }
        // udpin: the request goes once the SITL has spoken; udpout: at once (the SITL, e.g. the
        // mock, may stream nothing before it hears from someone).
        let Some(first) = self.sitl_first_heard else { return };
        if first.elapsed().as_secs_f64() >= self.opts.truth_wait_s && !self.estimate.is_empty() {
            let why = match self.request {
                Request::Answered(_) => format!("SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION) accepted, but none arrived in {} s", self.opts.truth_wait_s),
                _ => format!("no answer to SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION) and none arrived in {} s", self.opts.truth_wait_s),
            };
            decided(self, PoseSource::Estimate, why);
        }
    }

    fn send_request(&mut self, tries: u32) {
        let (sys, comp) = self.autopilot;
        let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: sys,
            target_component: comp,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            confirmation: (tries - 1).min(255) as u8,
            param1: HIL_STATE_QUATERNION_ID as f32,
            param2: (1e6 / self.opts.truth_rate_hz) as f32,
            ..Default::default()
        });
        let bytes = self.request_encoder.encode(&m);
        self.sitl.send(&bytes, true);
        self.summary.truth_requests += 1;
        self.request = Request::Sent { at: Instant::now(), tries };
    }

    fn check_touchdown(&mut self, on_event: &mut impl FnMut(Event)) {
        if self.touchdown_reported {
            return;
        }
        let Some((td, how)) = self.deck.touchdown().copied() else { return };
        self.touchdown_reported = true;
        let flight = td.time_s - self.deck.liftoff_s().unwrap_or(td.time_s);
        let success = crate::autopilot::telemetry::touchdown_success(&td, flight <= self.opts.scenario.time_limit_s);
        let verdict = if !td.on_deck {
            "water"
        } else if success && td.error_m <= 0.30 {
            "success"
        } else if success {
            "wide"
        } else {
            "failed"
        };
        self.summary.touchdown = Some(td);
        self.summary.touchdown_success = Some(success);
        // The mock's report towards the daemon too (its .tlog keeps it).
        let msg = crate::autopilot::telemetry::touchdown(td.time_s, &td, success, None);
        let enc = self.inject_encoder.get_or_insert_with(|| Encoder::new(self.autopilot.0, self.opts.target_component, None));
        let bytes = enc.encode(&msg);
        if let Some(w) = self.daemon.send(&bytes, true) {
            on_event(Event::Warning(w));
        }
        on_event(Event::Touchdown(Box::new(TouchdownReport {
            touchdown: td,
            touchdown_success: success,
            verdict,
            confirmed_by: how,
            pose_source: self.source.unwrap_or(PoseSource::Estimate),
            flight_time_s: flight,
            scenario: self.opts.scenario.name.clone(),
            seed: self.opts.seed,
            boat_speed_mps: self.opts.scenario.world.boat.motion.nominal_speed_mps(),
        })));
    }

    fn snapshot(&self) -> Summary {
        let mut s = self.summary.clone();
        s.uptime_s = self.started.elapsed().as_secs_f64();
        s.sitl = self.sitl.summary();
        s.daemon = self.daemon.summary();
        let latest = self.track().and_then(Track::latest);
        s.lifted_off = self.deck.liftoff_s().is_some();
        s.range_at_rest_m = self.range_mount.rest_reading_m();
        let t = latest.map_or(0.0, |p| p.time_s);
        s.boat_time_s = self.deck.boat_time(t);
        s.deck_ned_m = self.deck.deck(t).position_ned_m.into();
        s.drone_ned_m = latest.and_then(|p| self.deck.to_world(&p.position_ned_m)).map(Into::into);
        s.height_m = latest.and_then(|p| self.deck.height(&p.position_ned_m));
        if let Camera::Frames { server, .. } = &self.camera {
            s.frames = Some(server.stats.snapshot());
        }
        s
    }
}

/// Where `needle` first occurs in `hay`.
fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    if needle.is_empty() || needle.len() > hay.len() {
        return None;
    }
    hay.windows(needle.len()).position(|w| w == needle)
}

fn unix_us(at: Instant) -> u64 {
    let now = Instant::now();
    let sys = SystemTime::now();
    let t = if at <= now { sys.checked_sub(now.duration_since(at)) } else { sys.checked_add(at.duration_since(now)) };
    t.and_then(|t| t.duration_since(SystemTime::UNIX_EPOCH).ok()).map_or(0, |d| d.as_micros() as u64)
}

/// `n` views over an exposure of `exposure_s` centred on the capture (as
/// [`crate::render::exposure_views`], from a pose sample instead of the world).
fn exposure_views(pose: &Pose, p_world: &Vector3<f64>, mount: (&nalgebra::Matrix3<f64>, &Vector3<f64>), deck: &VirtualDeck, tc: f64, exposure_s: f64, n: u32) -> Vec<View> {
    let (r_body_cam, offset) = (*mount.0, *mount.1);
    let view = |dt: f64| {
        let r = pose.rotation_ned_body * boatland::geometry::exp_so3(&(pose.rates_body_radps * dt));
        View { camera_position_ned_m: p_world + pose.velocity_ned_mps * dt + r * offset, rotation_ned_cam: r * r_body_cam, deck: deck.deck(tc + dt) }
    };
    if exposure_s.is_nan() || exposure_s <= 0.0 || n < 2 {
        return vec![view(0.0)];
    }
    (0..n).map(|k| view(exposure_s * (k as f64 / (n - 1) as f64 - 0.5))).collect()
}

/// LANDING_TARGET in `MAV_FRAME_BODY_FRD` with `position_valid`: the board origin relative to
/// the drone in its body frame, `q` the board's orientation there (board → body), `time_usec`
/// the capture (UNIX µs: see the module's documentation); angles and distance are the line of
/// sight in the camera frame, as the mock's.
pub fn landing_target_body(
    time_usec: u64,
    p_cam: &Vector3<f64>,
    r_cam_board: &nalgebra::Matrix3<f64>,
    r_body_cam: &nalgebra::Matrix3<f64>,
    cam_offset_body: &Vector3<f64>,
) -> MavMessage {
    let p_body = cam_offset_body + r_body_cam * p_cam;
    crate::autopilot::telemetry::landing_target_in(MavFrame::MAV_FRAME_BODY_FRD, time_usec, p_cam, &p_body, &(r_body_cam * r_cam_board))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_locates_a_frame_inside_a_datagram() {
        assert_eq!(find(b"abcdef", b"cd"), Some(2));
        assert_eq!(find(b"ab", b"abc"), None);
        assert_eq!(find(b"ab", b""), None);
    }
}
