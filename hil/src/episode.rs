//! One landing episode: the world and the controller core in simulated time, no sockets.
//!
//! Schedule (the world's config sets the rates and latencies): physics at `physics_rate_hz`
//! (≥ 200 Hz), the controller at its own tick rate (20 Hz), the camera at its frame rate
//! (30 Hz), attitude, velocity and range telemetry at theirs. Every sample is taken from the
//! world "now" and delivered to the controller after its latency, stamped with its capture
//! time, exactly as the daemon will receive it. Setpoints reach the drone after the telemetry
//! latency too, rotated from the level frame to NED with the drone's heading at arrival (PX4
//! treats `MAV_FRAME_BODY_NED` velocities that way).
//!
//! The camera's tag corners go through [`boatland::vision::pose::estimate_board_pose`], the
//! pose code the daemon uses, with the controller's (calibrated) camera model, while the world
//! projects (and the renderer draws) through the true camera, which differs from it by the
//! seeded calibration error of the realism floor ([`crate::world::camera::TrueCamera`]). The
//! velocity samples are the autopilot's EKF-like estimate (wandering bias + white noise,
//! `world::sensors`), and the drone flies each setpoint after PX4's transport delay
//! (`world::drone`).

use std::collections::VecDeque;

use boatland::control::schedule::GainSchedule;
use boatland::core::Controller;
use boatland::geometry::rot_z;
use boatland::mission::Phase;
use boatland::types::{Attitude, Inputs, MissionCommand, TargetObservation, Timed};
use boatland::vision::pose::{estimate_board_pose, BoardPose, PoseOptions, TagCorners};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::render::{exposure_views, RenderConfig, Renderer};
use crate::scenario::{Pilot, Scenario};
use boatland::vision::detect::{Detector, DetectorConfig};
use boatland::vision::frame::GrayImage;
use crate::world::{Touchdown, World};

pub use crate::world::PHYSICS_RATE_HZ;

/// When the mission is started after the episode begins, seconds: long enough for the
/// estimator's attitude and velocity histories to fill, as a daemon has them when `land` comes.
pub const START_DELAY_S: f64 = 0.5;

/// PX4's `MPC_LAND_SPEED` default, the AutoLand baseline's descent rate, m/s.
pub const AUTOLAND_SPEED_MPS: f64 = 0.7;

/// PX4's `MPC_XY_P` default: the position gain AUTO.LAND holds its horizontal position with, 1/s.
pub const AUTOLAND_XY_P: f64 = 0.95;

/// What one episode measured (the SPEC's definitions).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    /// Touchdown on the deck, |vz| ≤ 1 m/s, tilt ≤ 25°, within the time limit, no water.
    pub success: bool,
    /// Why the landing failed, when it did.
    pub failure: Option<String>,
    pub touchdown: Option<Touchdown>,
    /// Horizontal distance between the drone's centre and the board's centre at first deck
    /// contact, in the deck frame, metres.
    pub landing_error_m: Option<f64>,
    /// From the first entry into Land (AutoLand: from its start) to touchdown, seconds — the
    /// paper's T, "from hovering over the target to touchdown".
    pub descent_time_s: Option<f64>,
    /// Vertical speed relative to the deck at contact, m/s, positive down.
    pub touchdown_vz_mps: Option<f64>,
    /// Vertical acceleration at contact, m/s², gravity excluded.
    pub touchdown_az_mps2: Option<f64>,
    /// From the mission start to touchdown (or to the end of the episode), seconds.
    pub flight_time_s: f64,
    /// ∫|roll rate| dt and ∫|pitch rate| dt from the mission start to the end, radians.
    pub roll_rate_integral_rad: f64,
    pub pitch_rate_integral_rad: f64,
    /// The boat's ground speed at the end, m/s.
    pub boat_speed_mps: f64,
    /// Phases in the order they were entered, with the entry time.
    pub phases: Vec<(Phase, f64)>,
    /// Camera frames captured, dropped, and poses rejected by the pose fit.
    pub frames: u32,
    pub frames_dropped: u32,
    pub poses_rejected: u32,
}

/// One tick of the controller, for plots and CSV logs.
#[derive(Debug, Clone, Serialize)]
pub struct TickRecord {
    pub time_s: f64,
    pub phase: Phase,
    pub drone_ned_m: [f64; 3],
    pub drone_velocity_ned_mps: [f64; 3],
    pub board_ned_m: [f64; 3],
    pub board_velocity_ned_mps: [f64; 3],
    pub setpoint_level_mps: [f64; 3],
    pub yaw_rate_radps: f64,
    pub status: boatland::core::Status,
}

/// A latency line: values enter with a delivery time and leave in order once it is reached.
struct Delay<T> {
    queue: VecDeque<(f64, T)>,
}

impl<T> Delay<T> {
    fn new() -> Self {
        Self { queue: VecDeque::with_capacity(64) }
    }
    fn push(&mut self, deliver_s: f64, v: T) {
        self.queue.push_back((deliver_s, v));
    }
    fn drain_into(&mut self, now_s: f64, out: &mut Vec<T>) {
        while let Some((t, _)) = self.queue.front() {
            if *t > now_s {
                break;
            }
            out.push(self.queue.pop_front().unwrap().1);
        }
    }
}

/// A periodic schedule on the physics clock.
struct Every {
    period_s: f64,
    next_s: f64,
}

impl Every {
    fn new(rate_hz: f64, phase_s: f64) -> Self {
        Self { period_s: 1.0 / rate_hz, next_s: phase_s }
    }
    fn due(&mut self, t: f64) -> bool {
        if t + 1e-9 >= self.next_s {
            self.next_s += self.period_s;
            if self.next_s <= t {
                self.next_s = t + self.period_s;
            }
            true
        } else {
            false
        }
    }
}

/// The seed of run `run` of the scenario named `base_name` in a suite run with `seed`
/// (splitmix64 over the seed, an FNV-1a hash of the name, and the run), so runs are independent
/// and reproducible, and the variants of one row (markers, pilots) share their seeds.
pub fn run_seed(seed: u64, base_name: &str, run: u32) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in base_name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = seed ^ h ^ ((run as u64) << 32 | run as u64);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Where an episode's camera observations come from.
#[derive(Debug, Clone, Default, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per evaluation, never in a collection
pub enum CameraMode {
    /// The geometric camera: projected tag corners with Gaussian noise (fast; the default).
    #[default]
    Geometric,
    /// Rendered frames ([`crate::render`]) through the daemon's AprilTag detector
    /// (`boatland::vision::detect`), then the same pose fit. Frames are dropped exactly when the
    /// geometric camera would drop them (the same random stream), and delivered after the same
    /// latency; detections with an edge under the world's `camera.min_tag_size_px` are left out
    /// (the realism floor's 12 px).
    Render { render: RenderConfig, detector: DetectorConfig },
}

/// Runs one episode of `scenario` with `seed`, flying `schedule`'s gains, with the geometric
/// camera. `record`, when given, receives every controller tick.
///
/// # Errors
/// The scenario's world cannot be built (an invalid config).
pub fn run_episode(
    scenario: &Scenario,
    schedule: Box<dyn GainSchedule>,
    seed: u64,
    record: Option<&mut dyn FnMut(&TickRecord)>,
) -> Result<EpisodeResult, String> {
    run_episode_with(scenario, schedule, seed, record, &CameraMode::Geometric)
}

/// [`run_episode`] with the camera of `camera`.
///
/// # Errors
/// The scenario's world cannot be built (an invalid config), or the renderer or detector
/// cannot be (an invalid render or detector config).
pub fn run_episode_with(
    scenario: &Scenario,
    schedule: Box<dyn GainSchedule>,
    seed: u64,
    mut record: Option<&mut dyn FnMut(&TickRecord)>,
    camera_mode: &CameraMode,
) -> Result<EpisodeResult, String> {
    let mut world_cfg = scenario.world.clone();
    if scenario.start_jitter_m > 0.0 {
        // A uniform point in the disc of the jitter radius, from its own stream of the seed.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5747_4152_5400_0000);
        let r = scenario.start_jitter_m * rng.gen::<f64>().sqrt();
        let a = rng.gen::<f64>() * std::f64::consts::TAU;
        world_cfg.start.offset_m[0] += r * a.cos();
        world_cfg.start.offset_m[1] += r * a.sin();
    }
    let layout = scenario.marker.layout();
    let mut world = World::new(&world_cfg, &layout, seed)?;
    let mut rendered = match camera_mode {
        CameraMode::Geometric => None,
        CameraMode::Render { render, detector } => Some((
            Renderer::new(render, &world.true_camera().model, &layout, seed ^ 0x5245_4E44).map_err(|e| format!("renderer: {e}"))?,
            Detector::new(detector).map_err(|e| format!("detector: {e}"))?,
            GrayImage::new(1, 1),
        )),
    };
    let mut controller = Controller::new(scenario.controller.clone(), schedule);
    // The delay the daemon measures with TIMESYNC on its link (half the round trip): the world's
    // telemetry latency, which the setpoints take too.
    controller.set_link_delay(world.config().telemetry.latency_s);
    let camera = scenario.controller.camera;
    let pose_options = PoseOptions::default();

    let dt = 1.0 / PHYSICS_RATE_HZ;
    let cfg = world.config().clone();
    let telemetry_latency = cfg.telemetry.latency_s;
    let mut control = Every::new(scenario.controller.control.rate_hz, 0.0);
    let mut attitude_due = Every::new(cfg.telemetry.attitude_rate_hz, 0.0);
    let mut velocity_due = Every::new(cfg.telemetry.velocity_rate_hz, 0.0);
    let mut range_due = Every::new(cfg.range.rate_hz, 0.0);
    let mut camera_due = Every::new(cfg.camera.rate_hz, 0.0);

    let mut attitude_line: Delay<Timed<Attitude>> = Delay::new();
    // LOCAL_POSITION_NED: velocity and position, one message, one time.
    let mut velocity_line: Delay<Timed<Vector3<f64>>> = Delay::new();
    let mut position_line: Delay<Timed<Vector3<f64>>> = Delay::new();
    let mut range_line: Delay<Timed<f64>> = Delay::new();
    let mut target_line: Delay<TargetObservation> = Delay::new();
    let mut setpoint_line: Delay<(Vector3<f64>, f64)> = Delay::new();

    let mut attitudes = Vec::with_capacity(8);
    let mut velocities = Vec::with_capacity(8);
    let mut positions = Vec::with_capacity(8);
    let mut ranges = Vec::with_capacity(4);
    let mut observations = Vec::with_capacity(4);
    let mut setpoints = Vec::with_capacity(4);
    let mut corners: Vec<TagCorners> = Vec::with_capacity(8);
    // Poses fitted but not yet delivered (in the latency line), and the newest delivered one.
    let mut pending: VecDeque<(f64, BoardPose)> = VecDeque::new();
    let mut delivered: Option<(f64, BoardPose)> = None;

    let mut phases: Vec<(Phase, f64)> = Vec::new();
    let mut land_entry_s: Option<f64> = None;
    let mut hold_ned = Vector3::zeros();
    let mut started = false;
    let mut start_s = START_DELAY_S;
    let mut rates_at_start = (0.0, 0.0);
    let (mut frames, mut frames_dropped, mut poses_rejected) = (0u32, 0u32, 0u32);
    let mut failure: Option<String> = None;

    loop {
        let t = world.time_s();
        if world.touchdown().is_some() {
            break;
        }
        if t - start_s > scenario.time_limit_s {
            failure = Some(format!("no touchdown within the time limit of {} s", scenario.time_limit_s));
            break;
        }

        // Sensors: sample now, deliver after the latency.
        if attitude_due.due(t) {
            attitude_line.push(t + telemetry_latency, Timed::new(t, world.sample_attitude()));
        }
        if velocity_due.due(t) {
            velocity_line.push(t + telemetry_latency, Timed::new(t, world.sample_velocity()));
            position_line.push(t + telemetry_latency, Timed::new(t, world.sample_position()));
        }
        if range_due.due(t) {
            if let Some(r) = world.sample_range() {
                range_line.push(t + telemetry_latency, Timed::new(t, r));
            }
        }
        while let Some(&(pt, pose)) = pending.front() {
            if pt + cfg.camera.latency_s > t {
                break;
            }
            delivered = Some((pt, pose));
            pending.pop_front();
        }
        if camera_due.due(t) && scenario.pilot == Pilot::Controller {
            frames += 1;
            corners.clear();
            if world.capture(&mut corners) {
                if let Some((renderer, detector, image)) = rendered.as_mut() {
                    let c = renderer.config();
                    let views = exposure_views(&world, c.exposure_time_s, c.blur_samples);
                    renderer.render_blurred(&views, frames as u64, image);
                    let min_edge = cfg.camera.min_tag_size_px;
                    corners.clear();
                    corners.extend(detector.detect(image).into_iter().filter(|d| {
                        (0..4).all(|k| (d.corners_px[(k + 1) % 4] - d.corners_px[k]).norm() >= min_edge)
                    }));
                }
                if !corners.is_empty() {
                    // The last pose the detector has *delivered* (its frame plus the latency) seeds
                    // the fit while it is recent, as a tracking detector would do it.
                    let seed_pose = delivered.filter(|(pt, _)| t - pt < 0.2).map(|(_, p)| p);
                    match estimate_board_pose(&layout, &camera, &corners, seed_pose.as_ref(), &pose_options) {
                        Ok(pose) => {
                            pending.push_back((t, pose));
                            target_line.push(t + cfg.camera.latency_s, TargetObservation::Camera(pose.observation(t, &layout)));
                        }
                        Err(_) => poses_rejected += 1,
                    }
                }
            } else {
                frames_dropped += 1;
            }
        }

        // The autopilot receives setpoints after the link latency.
        setpoints.clear();
        setpoint_line.drain_into(t, &mut setpoints);
        if let Some(&(v_level, yaw_rate)) = setpoints.last() {
            let yaw = world.drone().attitude.yaw_rad;
            match scenario.pilot {
                // The companion's setpoints: the autopilot flies them on its velocity estimate.
                Pilot::Controller => world.set_setpoint_on_estimate(rot_z(yaw) * v_level, yaw_rate),
                // AUTO.LAND closes its own loop on a position estimate taken as the truth.
                Pilot::Autoland => world.set_setpoint(rot_z(yaw) * v_level, yaw_rate),
            }
        }

        if control.due(t) {
            match scenario.pilot {
                Pilot::Autoland => {
                    if !started && t >= start_s {
                        started = true;
                        world.release_boat();
                        rates_at_start = world.rate_integrals();
                        phases.push((Phase::Land, t));
                        land_entry_s = Some(t);
                        hold_ned = world.drone().position_ned_m;
                    }
                    if started {
                        // PX4 AUTO.LAND: hold the horizontal position where the mode began
                        // (MPC_XY_P = 0.95 on its own position estimate, taken here as the true
                        // position: a baseline with perfect GPS) and descend at MPC_LAND_SPEED.
                        let d = world.drone();
                        let e = hold_ned - d.position_ned_m;
                        let v_ned = Vector3::new(AUTOLAND_XY_P * e.x, AUTOLAND_XY_P * e.y, AUTOLAND_SPEED_MPS);
                        let v_level = rot_z(-d.attitude.yaw_rad) * v_ned;
                        setpoint_line.push(t + telemetry_latency, (v_level, 0.0));
                    }
                }
                Pilot::Controller => {
                    attitudes.clear();
                    velocities.clear();
                    positions.clear();
                    ranges.clear();
                    observations.clear();
                    attitude_line.drain_into(t, &mut attitudes);
                    velocity_line.drain_into(t, &mut velocities);
                    position_line.drain_into(t, &mut positions);
                    range_line.drain_into(t, &mut ranges);
                    target_line.drain_into(t, &mut observations);
                    let command = if !started && t >= start_s {
                        started = true;
                        start_s = t;
                        world.release_boat();
                        rates_at_start = world.rate_integrals();
                        Some(MissionCommand::Start)
                    } else {
                        None
                    };
                    let inputs = Inputs {
                        now_s: t,
                        attitude: &attitudes,
                        velocity_ned_mps: &velocities,
                        position_ned_m: &positions,
                        range_m: &ranges,
                        landed: None,
                        observations: &observations,
                        command,
                    };
                    let out = controller.tick(&inputs);
                    if phases.last().map(|(p, _)| *p) != Some(out.phase) {
                        phases.push((out.phase, t));
                        if out.phase == Phase::Land && land_entry_s.is_none() {
                            land_entry_s = Some(t);
                        }
                    }
                    if out.phase == Phase::Abort {
                        failure = Some("the mission aborted".into());
                        break;
                    }
                    let v = Vector3::from(out.setpoint.velocity_level_mps);
                    if out.active {
                        setpoint_line.push(t + telemetry_latency, (v, out.setpoint.yaw_rate_radps));
                    }
                    if let Some(rec) = record.as_deref_mut() {
                        let d = world.drone();
                        let deck = world.deck();
                        rec(&TickRecord {
                            time_s: t,
                            phase: out.phase,
                            drone_ned_m: d.position_ned_m.into(),
                            drone_velocity_ned_mps: d.velocity_ned_mps.into(),
                            board_ned_m: deck.position_ned_m.into(),
                            board_velocity_ned_mps: deck.velocity_ned_mps.into(),
                            setpoint_level_mps: out.setpoint.velocity_level_mps,
                            yaw_rate_radps: out.setpoint.yaw_rate_radps,
                            status: out.status.clone(),
                        });
                    }
                }
            }
        }
        world.step(dt);
    }

    let end_s = world.time_s();
    let rates = world.rate_integrals();
    let touchdown = world.touchdown().cloned();
    let mut success = false;
    if let Some(td) = &touchdown {
        if failure.is_none() {
            failure = if !td.on_deck {
                Some("touched the water".into())
            } else if td.vz_rel_mps.abs() > 1.0 {
                Some(format!("hit the deck at {:.2} m/s (limit 1.0)", td.vz_rel_mps))
            } else if td.tilt_deg > 25.0 {
                Some(format!("touched down tilted {:.1}° (limit 25)", td.tilt_deg))
            } else if !started {
                Some("touched down before the mission started".into())
            } else {
                None
            };
        }
        success = failure.is_none();
    }
    let on_deck = touchdown.as_ref().filter(|td| td.on_deck);
    Ok(EpisodeResult {
        seed,
        success,
        failure,
        landing_error_m: on_deck.map(|td| td.error_m),
        descent_time_s: on_deck.and(land_entry_s).zip(touchdown.as_ref()).map(|(l, td)| td.time_s - l),
        touchdown_vz_mps: on_deck.map(|td| td.vz_rel_mps),
        touchdown_az_mps2: on_deck.map(|td| td.az_mps2),
        touchdown,
        flight_time_s: end_s - start_s,
        roll_rate_integral_rad: rates.0 - rates_at_start.0,
        pitch_rate_integral_rad: rates.1 - rates_at_start.1,
        boat_speed_mps: world.deck().velocity_ned_mps.xy().norm(),
        phases,
        frames,
        frames_dropped,
        poses_rejected,
    })
}
