//! The simulated world the controller flies in: a multirotor with a PX4-like velocity controller
//! ([`drone`]), a boat with waves ([`boat`]), wind and gusts ([`wind`]), deck and water contact
//! ([`contact`]), the LiDAR-Lite and telemetry ([`sensors`]), and a geometric camera
//! ([`camera`]), all configured by [`config::WorldConfig`] (whose default is SPEC's realism
//! floor). The config's camera is the calibration the controller knows; the world projects
//! with a true camera that differs from it by a seeded error ([`camera::TrueCamera`]).
//!
//! # Invariants
//! - Simulated time only: no I/O, no clock, no threads. Time advances in [`World::step`].
//! - Deterministic: the same config, board and seed give a bit-identical run. Each subsystem
//!   draws from its own ChaCha8 stream derived from the seed, so changing one (the camera rate,
//!   say) never changes another (the wind).
//! - No heap allocation per step; [`World::capture`] fills the caller's `Vec`.
//! - The world samples "now": rates and latencies are config values the episode runner reads to
//!   schedule samples and delay them.
//!
//! Frames: world = NED with the calm water surface at z = 0 (the calm deck top at z = -1.25);
//! body = FRD; board as in `boatland::vision::board` (z up out of the deck).

pub mod boat;
pub mod camera;
pub mod config;
pub mod contact;
pub mod drone;
mod fastmath;
pub mod sensors;
pub mod wind;

pub use boat::{Boat, DeckState};
pub use config::{
    BoatConfig, BoatMotion, BoatStart, CameraConfig, DroneConfig, DroneParams, DroneProfile, RangeConfig, StartConfig, TelemetryConfig,
    WavesConfig, WindConfig, WorldConfig,
};
pub use contact::{ContactKind, Touchdown};
pub use drone::{DroneState, G_MPS2};

use boatland::types::Attitude;
use boatland::vision::board::BoardLayout;
use boatland::vision::pose::TagCorners;
use camera::GeometricCamera;
use contact::ContactDetector;
use drone::Drone;
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sensors::{RangeSensor, Telemetry};
use wind::Wind;

/// Physics rate of every episode and of the stills' hover, Hz. 200 Hz is the floor the issue
/// that built the world set; the attitude time constant (≥ 0.1 s) is 20 steps.
pub const PHYSICS_RATE_HZ: f64 = 200.0;

/// An upward velocity setpoint faster than this, m/s, while landed asks for a take-off (PX4
/// keeps the motors at idle on the ground until the setpoint asks to climb).
pub const TAKEOFF_SPEED_MPS: f64 = 0.3;

/// The random stream of each subsystem.
mod stream {
    pub const WAVES: u64 = 1;
    pub const WIND: u64 = 2;
    pub const RANGE: u64 = 3;
    pub const ATTITUDE: u64 = 4;
    pub const VELOCITY: u64 = 5;
    pub const CAMERA_NOISE: u64 = 6;
    pub const CAMERA_DROP: u64 = 7;
    pub const ESTIMATE: u64 = 8;
    pub const CALIBRATION: u64 = 9;
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// What the drone is doing physically.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Flying.
    Airborne,
    /// Resting on the deck, moving with it: centre of mass at `p_board` in the board frame, body
    /// orientation `r_board_body` relative to the board.
    OnDeck { p_board: Vector3<f64>, r_board_body: Matrix3<f64> },
    /// Hit the water or the hull's side: held where it hit, motionless.
    Crashed,
}

/// The world: drone, boat, wind, sensors, camera, in simulated time.
#[derive(Debug, Clone)]
pub struct World {
    cfg: WorldConfig,
    time_s: f64,
    drone: Drone,
    boat: Boat,
    wind: Wind,
    contact: ContactDetector,
    range: RangeSensor,
    telemetry: Telemetry,
    camera: GeometricCamera,
    touchdown: Option<Touchdown>,
    phase: Phase,
    rate_integrals: (f64, f64),
    /// The deck at the time it was last computed (a step near the deck, a sample), reused while
    /// the time has not moved.
    deck_cache: Option<DeckState>,
}

/// Board frame → body, for a drone sitting flat on the deck with heading `yaw_rel` relative to
/// the bow: body z = -board z.
fn flat_on_deck(yaw_rel: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)) * boatland::geometry::rot_z(yaw_rel)
}

impl World {
    /// A world at t = 0.
    ///
    /// # Errors
    /// The config's or the board's validation message.
    pub fn new(cfg: &WorldConfig, layout: &BoardLayout, seed: u64) -> Result<World, String> {
        cfg.validate()?;
        layout.validate().map_err(|e| format!("board: {e}"))?;
        let params = cfg.drone.params();
        let boat = Boat::new(&cfg.boat, &cfg.waves, &mut rng(seed, stream::WAVES));
        let wind = Wind::new(&cfg.wind, rng(seed, stream::WIND));
        let mut contact = ContactDetector::new(&params, boat.top_bound_z());
        let deck = boat.deck(0.0);
        let s = &cfg.start;
        let yaw = boatland::geometry::wrap_pi(s.yaw_deg.to_radians());
        let offset = Vector3::new(s.offset_m[0], s.offset_m[1], 0.0);
        let (drone, phase) = if s.on_deck {
            let b = deck.rotation_ned_board.tr_mul(&offset);
            let p_board = Vector3::new(b.x, b.y, params.gear_height_m);
            let r_board_body = flat_on_deck(yaw - deck.yaw_rad);
            let mut d = Drone::new(params, deck.to_ned(&p_board), deck.velocity_ned_mps, yaw);
            contact.disarm();
            let p = deck.to_ned(&p_board);
            d.rest(p, deck.rotation_ned_board * r_board_body, deck.point_velocity(&p), Vector3::zeros(), &deck.angular_velocity_ned_radps, deck.yaw_rate_radps, true);
            (d, Phase::OnDeck { p_board, r_board_body })
        } else {
            let p = deck.position_ned_m + offset - Vector3::new(0.0, 0.0, s.height_above_deck_m);
            let v = if s.match_boat_velocity { deck.hull_velocity_ned_mps } else { Vector3::zeros() };
            let mut d = Drone::new(params, p, v, yaw);
            d.trim(&wind.velocity_ned_mps());
            (d, Phase::Airborne)
        };
        Ok(World {
            cfg: cfg.clone(),
            time_s: 0.0,
            drone,
            boat,
            wind,
            contact,
            range: RangeSensor::new(&cfg.range, rng(seed, stream::RANGE)),
            telemetry: Telemetry::new(&cfg.telemetry, rng(seed, stream::ATTITUDE), rng(seed, stream::VELOCITY), rng(seed, stream::ESTIMATE)),
            camera: GeometricCamera::new(
                &camera::TrueCamera::draw(&cfg.camera, &mut rng(seed, stream::CALIBRATION)),
                &cfg.camera,
                layout,
                rng(seed, stream::CAMERA_NOISE),
                rng(seed, stream::CAMERA_DROP),
            ),
            touchdown: None,
            phase,
            rate_integrals: (0.0, 0.0),
            deck_cache: Some(deck),
        })
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The landing mission took control now: a hull held by `BoatStart::WithMission` starts to
    /// move (later calls do nothing).
    pub fn release_boat(&mut self) {
        self.boat.release(self.time_s);
    }

    /// The velocity setpoint (NED, m/s) and yaw rate setpoint (rad/s) the drone flies, in true
    /// velocity. PX4's limits apply (see [`drone::Drone::set_setpoint`]). For the autopilot's
    /// own position loops (take-off, Hold, Land, RTL), which close on its estimates.
    pub fn set_setpoint(&mut self, velocity_ned_mps: Vector3<f64>, yaw_rate_radps: f64) {
        self.drone.set_setpoint(velocity_ned_mps, yaw_rate_radps);
    }

    /// A companion's velocity setpoint (`SET_POSITION_TARGET_LOCAL_NED`, NED, m/s), which the
    /// autopilot tracks on *its estimate*: in the air the true velocity it settles at is the
    /// setpoint minus the estimate's bias (`telemetry.velocity_bias_sigma_mps`), as PX4 flies
    /// its EKF's velocity.
    pub fn set_setpoint_on_estimate(&mut self, velocity_ned_mps: Vector3<f64>, yaw_rate_radps: f64) {
        let bias = match self.phase {
            Phase::Airborne => self.telemetry.velocity_bias(self.time_s),
            _ => Vector3::zeros(),
        };
        self.drone.set_setpoint(velocity_ned_mps - bias, yaw_rate_radps);
    }

    /// Advances the world by `dt_s` (ignored unless finite and > 0): wind, drone, contact. The
    /// first contact with the deck or the water is recorded as the touchdown.
    pub fn step(&mut self, dt_s: f64) {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return;
        }
        let t1 = self.time_s + dt_s;
        // The estimate's vertical coupling follows the speed the drone had over this step, its
        // offset near the ground the height above the deck's level (the water's, off the deck).
        let height = self.deck().position_ned_m.z - self.drone.state().position_ned_m.z;
        self.telemetry.follow_vertical(self.drone.state().velocity_ned_mps.z, height, dt_s);
        self.wind.step(dt_s);
        let wind = self.wind.velocity_ned_mps();
        match self.phase {
            Phase::Airborne => self.step_airborne(dt_s, t1, &wind),
            Phase::OnDeck { p_board, r_board_body } => {
                let v0 = self.drone.state().velocity_ned_mps;
                self.drone.advance_setpoints(dt_s);
                let takeoff = self.drone.setpoint().0.z < -TAKEOFF_SPEED_MPS;
                let deck = self.boat.deck(t1);
                self.deck_cache = Some(deck);
                if takeoff {
                    // Fly one step freely; the drone has left when its centre rose relative to
                    // the deck (the contact force would pull). The feet are not tested: levelling
                    // off a tilted deck dips one foot by more than the first step's climb.
                    self.drone.fly(dt_s, &wind);
                    let lifted = deck.to_board(&self.drone.state().position_ned_m).z > p_board.z;
                    if lifted {
                        self.drone.lift_off();
                        self.contact.disarm();
                        self.phase = Phase::Airborne;
                        self.time_s = t1;
                        return;
                    }
                }
                let p = deck.to_ned(&p_board);
                let v = deck.point_velocity(&p);
                self.drone.rest(
                    p,
                    deck.rotation_ned_board * r_board_body,
                    v,
                    (v - v0) / dt_s,
                    &deck.angular_velocity_ned_radps,
                    deck.yaw_rate_radps,
                    !takeoff,
                );
            }
            Phase::Crashed => {}
        }
        self.time_s = t1;
    }

    fn step_airborne(&mut self, dt_s: f64, t1: f64, wind: &Vector3<f64>) {
        let (p0, v0) = (self.drone.state().position_ned_m, self.drone.state().velocity_ned_mps);
        self.drone.step(dt_s, wind);
        let s = self.drone.state();
        self.rate_integrals.0 += s.attitude.roll_rate_radps.abs() * dt_s;
        self.rate_integrals.1 += s.attitude.pitch_rate_radps.abs() * dt_s;
        if !self.contact.near(&s.position_ned_m) {
            self.contact.skip();
            return;
        }
        let s = *s;
        let deck = self.boat.deck(t1);
        self.deck_cache = Some(deck);
        let was_armed = self.contact.armed();
        let Some(ev) = self.contact.check(&s.position_ned_m, &s.rotation_ned_body, &deck) else {
            return;
        };
        let gear = self.drone.params().gear_height_m;
        if ev.kind == ContactKind::Deck && !was_armed && deck.to_board(&s.position_ned_m).z > gear {
            // Just lifted off: a foot grazing the deck while the drone levels is no contact.
            return;
        }
        if (ev.kind != ContactKind::Deck || was_armed) && self.touchdown.is_none() {
            let f = ev.fraction;
            let t = self.time_s + f * dt_s;
            let p = p0 + (s.position_ned_m - p0) * f;
            let v = v0 + (s.velocity_ned_mps - v0) * f;
            let deck_t = if f < 1.0 { self.boat.deck(t) } else { deck };
            self.touchdown = Some(Touchdown::new(t, ev.kind, &p, &v, &s.acceleration_ned_mps2, &s.rotation_ned_body, &deck_t));
        }
        if ev.kind == ContactKind::Deck {
            // Settle flat on the deck where the centre of mass is, keeping the heading.
            let b = deck.to_board(&s.position_ned_m);
            let p_board = Vector3::new(b.x, b.y, gear);
            let r_board_body = flat_on_deck(s.attitude.yaw_rad - deck.yaw_rad);
            let p = deck.to_ned(&p_board);
            let idle = self.drone.setpoint().0.z >= -TAKEOFF_SPEED_MPS;
            self.drone.rest(
                p,
                deck.rotation_ned_board * r_board_body,
                deck.point_velocity(&p),
                Vector3::zeros(),
                &deck.angular_velocity_ned_radps,
                deck.yaw_rate_radps,
                idle,
            );
            self.phase = Phase::OnDeck { p_board, r_board_body };
        } else {
            self.drone.freeze();
            self.phase = Phase::Crashed;
        }
    }

    /// The drone's true state.
    pub fn drone(&self) -> &DroneState {
        self.drone.state()
    }

    /// The drone's resolved physical parameters.
    pub fn drone_params(&self) -> &DroneParams {
        self.drone.params()
    }

    /// The deck (board origin) now.
    pub fn deck(&self) -> DeckState {
        match self.deck_cache {
            Some(d) if d.time_s == self.time_s => d,
            _ => self.boat.deck(self.time_s),
        }
    }

    /// The deck now, remembered for further samples at the same time.
    fn deck_now(&mut self) -> DeckState {
        let d = self.deck();
        self.deck_cache = Some(d);
        d
    }

    /// The deck at any time `t_s` (the boat is analytic in time).
    pub fn deck_at(&self, t_s: f64) -> DeckState {
        self.boat.deck(t_s)
    }

    /// The air's velocity at the drone now (mean + gust), NED, m/s.
    pub fn wind_ned_mps(&self) -> Vector3<f64> {
        self.wind.velocity_ned_mps()
    }

    /// Flying, on the deck, or crashed.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The first contact with the deck, the hull or the water; once set it stays. A start on
    /// the deck is not a contact; a landing after a take-off from it is.
    pub fn touchdown(&self) -> Option<&Touchdown> {
        self.touchdown.as_ref()
    }

    /// `(∫|roll rate| dt, ∫|pitch rate| dt)` of the body rates while airborne since t = 0, rad.
    pub fn rate_integrals(&self) -> (f64, f64) {
        self.rate_integrals
    }

    /// A LiDAR-Lite reading now, m; `None` out of range.
    pub fn sample_range(&mut self) -> Option<f64> {
        let deck = self.deck_now();
        let s = self.drone.state();
        self.range.sample(&s.position_ned_m, &s.rotation_ned_body, &deck)
    }

    /// A LiDAR-Lite reading now before its range limits, m; `None` when nothing is below.
    pub fn sample_range_unclipped(&mut self) -> Option<f64> {
        let deck = self.deck_now();
        let s = self.drone.state();
        self.range.sample_unclipped(&s.position_ned_m, &s.rotation_ned_body, &deck)
    }

    /// Noisy attitude telemetry now.
    pub fn sample_attitude(&mut self) -> Attitude {
        self.telemetry.attitude(self.drone.state(), self.time_s)
    }

    /// The autopilot's NED velocity estimate now (bias + white noise), m/s.
    pub fn sample_velocity(&mut self) -> Vector3<f64> {
        self.telemetry.velocity(self.drone.state(), self.time_s)
    }

    /// The autopilot's NED velocity estimate now without its white noise (its bias only), m/s.
    pub fn sample_velocity_smooth(&mut self) -> Vector3<f64> {
        self.telemetry.velocity_smooth(self.drone.state(), self.time_s)
    }

    /// The autopilot's NED position estimate now (the truth + its wandering error), m.
    pub fn sample_position(&mut self) -> Vector3<f64> {
        self.telemetry.position(self.drone.state(), self.time_s)
    }

    /// The true camera (the calibration in the config perturbed by its seeded error): the
    /// lens the world projects with and a renderer must use.
    pub fn true_camera(&self) -> &camera::TrueCamera {
        self.camera.true_camera()
    }

    /// A camera frame now: fills `out` with the visible tags' corners. Returns false when the
    /// frame was dropped (`out` is then empty).
    pub fn capture(&mut self, out: &mut Vec<TagCorners>) -> bool {
        let deck = self.deck_now();
        let s = self.drone.state();
        self.camera.capture(&s.position_ned_m, &s.rotation_ned_body, &deck, out)
    }

    /// The camera's optical centre in NED and rotation camera → NED now (for a renderer).
    pub fn camera_pose(&self) -> (Vector3<f64>, Matrix3<f64>) {
        let s = self.drone.state();
        self.camera.pose(&s.position_ned_m, &s.rotation_ned_body)
    }

    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    fn calm() -> WorldConfig {
        let mut c = WorldConfig::default();
        c.waves.calm = true;
        c.wind.still = true;
        c.telemetry.velocity_bias_sigma_mps = 0.0;
        c
    }

    fn world(cfg: &WorldConfig, seed: u64) -> World {
        World::new(cfg, &BoardLayout::dual(), seed).unwrap()
    }

    fn run_until_touchdown(w: &mut World, setpoint: Vector3<f64>, max_s: f64) -> Touchdown {
        w.set_setpoint(setpoint, 0.0);
        while w.touchdown().is_none() {
            assert!(w.time_s() < max_s, "no touchdown by {max_s} s");
            w.step(DT);
        }
        *w.touchdown().unwrap()
    }

    #[test]
    fn vertical_drop_onto_a_static_deck() {
        let mut c = calm();
        c.start.height_above_deck_m = 2.0;
        c.start.offset_m = [0.3, -0.2];
        let mut w = world(&c, 1);
        let td = run_until_touchdown(&mut w, Vector3::new(0.0, 0.0, 1.0), 10.0);
        assert!(td.on_deck && td.kind == ContactKind::Deck);
        assert!((td.error_m - 0.3f64.hypot(0.2)).abs() < 1e-6, "{td:?}");
        // Board x = bow = north, board y = port = west.
        assert!((td.point_board_m[0] - 0.3).abs() < 1e-6 && (td.point_board_m[1] - 0.2).abs() < 1e-6);
        assert!((td.vz_mps - 1.0).abs() < 0.05 && (td.vz_rel_mps - td.vz_mps).abs() < 1e-12, "{td:?}");
        assert!(td.tilt_deg < 0.1 && td.az_mps2.abs() < 0.1);
        // Feet 0.12 m below the centre: contact after falling 2.0 - 0.12 m.
        assert!(td.time_s > 1.88 && td.time_s < 2.3, "{}", td.time_s);
        // Resting on the deck afterwards, and the report stays.
        for _ in 0..200 {
            w.step(DT);
        }
        assert!(matches!(w.phase(), Phase::OnDeck { .. }) && w.drone().landed);
        assert!((w.drone().position_ned_m.z - (-1.25 - 0.12)).abs() < 1e-9);
        assert_eq!(w.touchdown(), Some(&td));
    }

    #[test]
    fn drop_beside_the_deck_hits_the_water() {
        let mut c = calm();
        c.start.height_above_deck_m = 2.0;
        c.start.offset_m = [1.0, 0.0];
        let mut w = world(&c, 1);
        let td = run_until_touchdown(&mut w, Vector3::new(0.0, 0.0, 1.5), 10.0);
        assert!(!td.on_deck && td.kind == ContactKind::Water, "{td:?}");
        assert!((td.vz_mps - 1.5).abs() < 0.05, "{td:?}");
        let p = w.drone().position_ned_m;
        for _ in 0..100 {
            w.step(DT);
        }
        assert_eq!(w.phase(), Phase::Crashed);
        assert_eq!(w.drone().position_ned_m, p);
        assert_eq!(w.touchdown(), Some(&td));
    }

    #[test]
    fn touchdown_stays_after_take_off_and_second_landing_and_the_drone_rides_the_deck() {
        let mut c = WorldConfig::default();
        c.boat.motion = BoatMotion::Circular { speed_mps: 1.0, yaw_rate_radps: 0.1, heading_deg: 0.0 };
        c.start.height_above_deck_m = 1.0;
        c.start.match_boat_velocity = true;
        let mut w = world(&c, 4);
        let hull = w.deck().hull_velocity_ned_mps;
        let td = run_until_touchdown(&mut w, hull + Vector3::new(0.0, 0.0, 0.5), 10.0);
        assert!(td.on_deck, "{td:?}");
        // On the deck it moves with the deck, through waves and the turn.
        w.set_setpoint(Vector3::new(0.0, 0.0, 0.3), 0.0);
        for _ in 0..400 {
            w.step(DT);
            let d = w.deck();
            let b = d.to_board(&w.drone().position_ned_m);
            assert!((b.z - 0.12).abs() < 1e-9);
            assert!((w.drone().velocity_ned_mps - d.point_velocity(&w.drone().position_ned_m)).norm() < 1e-9);
        }
        // Take off, climb, come back down.
        w.set_setpoint(Vector3::new(0.0, 0.0, -1.0), 0.0);
        for _ in 0..400 {
            w.step(DT);
        }
        assert_eq!(w.phase(), Phase::Airborne);
        assert!(w.deck().to_board(&w.drone().position_ned_m).z > 1.0);
        w.set_setpoint(w.deck().hull_velocity_ned_mps + Vector3::new(0.0, 0.0, 1.0), 0.0);
        for _ in 0..800 {
            w.step(DT);
        }
        assert!(!matches!(w.phase(), Phase::Airborne));
        assert_eq!(w.touchdown(), Some(&td));
    }

    #[test]
    fn start_on_a_moving_deck_is_not_a_touchdown() {
        let mut c = WorldConfig::default();
        c.boat.motion = BoatMotion::Linear { speed_mps: 11.0, heading_deg: 45.0 };
        c.start.on_deck = true;
        c.start.offset_m = [0.1, 0.0];
        let mut w = world(&c, 9);
        assert!(w.drone().landed);
        for _ in 0..200 {
            w.step(DT);
        }
        assert!(w.touchdown().is_none());
        assert!((w.drone().velocity_ned_mps.xy().norm() - 11.0).abs() < 0.2);
        // Lift off at boat speed. The integrators start from zero (PX4 resets them on the
        // ground), so the 5 m/s² of drag at 11 m/s airspeed first slow the drone down.
        let v = w.deck().hull_velocity_ned_mps;
        let z0 = w.drone().position_ned_m.z;
        w.set_setpoint(v + Vector3::new(0.0, 0.0, -1.5), 0.0);
        for _ in 0..400 {
            w.step(DT);
        }
        assert_eq!(w.phase(), Phase::Airborne);
        assert!(w.touchdown().is_none());
        assert!(w.drone().position_ned_m.z < z0 - 1.5);
        assert!(w.drone().velocity_ned_mps.xy().dot(&v.xy()) > 0.5 * 121.0);
    }

    #[test]
    fn range_in_the_world_sees_deck_then_water() {
        let mut c = calm();
        c.start.height_above_deck_m = 3.0;
        let mut w = world(&c, 2);
        let r = w.sample_range().unwrap();
        assert!((r - 2.95).abs() <= 0.031, "{r}");
        // Fly 2 m east at constant height: the water is 1.25 m further.
        w.set_setpoint(Vector3::new(0.0, 1.0, 0.0), 0.0);
        for _ in 0..(4.0 / DT) as usize {
            w.step(DT);
        }
        w.set_setpoint(Vector3::zeros(), 0.0);
        for _ in 0..(4.0 / DT) as usize {
            w.step(DT);
        }
        let r = w.sample_range().unwrap();
        let h = -w.drone().position_ned_m.z - 0.05;
        assert!((r - h).abs() <= 0.031 && h > 4.0, "{r} vs {h}");
    }

    fn trajectory(cfg: &WorldConfig, seed: u64) -> Vec<[f64; 6]> {
        let mut w = world(cfg, seed);
        let mut out = Vec::new();
        let mut tags = Vec::new();
        w.set_setpoint(Vector3::new(0.5, 0.2, 0.4), 0.1);
        for k in 0..2000 {
            w.step(DT);
            if k % 7 == 0 {
                w.capture(&mut tags);
            }
            let p = w.drone().position_ned_m;
            let r = w.sample_range().unwrap_or(-1.0);
            let a = w.sample_attitude();
            out.push([p.x, p.y, p.z, r, a.roll_rad, tags.first().map_or(0.0, |t| t.corners_px[0].x)]);
        }
        out
    }

    #[test]
    fn same_seed_same_run_different_seed_different_run() {
        let c = WorldConfig::default();
        let a = trajectory(&c, 11);
        let b = trajectory(&c, 11);
        assert!(a.iter().zip(&b).all(|(x, y)| x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits())));
        let d = trajectory(&c, 12);
        assert_ne!(a, d);
        // Streams are separate: the camera's drop rate does not move the drone.
        let mut c2 = c.clone();
        c2.camera.drop_probability = 0.5;
        let e = trajectory(&c2, 11);
        assert!(a.iter().zip(&e).all(|(x, y)| x[..5] == y[..5]));
    }

    #[test]
    fn rate_integrals_grow_with_manoeuvres() {
        let mut w = world(&calm(), 3);
        for _ in 0..400 {
            w.step(DT);
        }
        assert!(w.rate_integrals().0 < 1e-12 && w.rate_integrals().1 < 1e-12);
        w.set_setpoint(Vector3::new(2.0, 2.0, 0.0), 0.0);
        for _ in 0..400 {
            w.step(DT);
        }
        let (r, p) = w.rate_integrals();
        assert!(r > 0.1 && p > 0.1, "{r} {p}");
    }

    #[test]
    fn bad_config_is_refused() {
        let mut c = WorldConfig::default();
        c.camera.drop_probability = 2.0;
        assert!(World::new(&c, &BoardLayout::dual(), 0).unwrap_err().contains("camera.drop_probability"));
        let bad = BoardLayout { tags: vec![] };
        assert!(World::new(&WorldConfig::default(), &bad, 0).unwrap_err().starts_with("board"));
    }
}
