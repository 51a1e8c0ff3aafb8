//! The virtual deck under a real SITL (pure: no I/O, no clock; time is the SITL's boot clock).
//!
//! # Geometry
//! The SITL's drone stands on its own ground: the plane through its resting position (the
//! pose source's position while still on the ground before the first lift-off, `rest`). The
//! virtual deck is that ground plane moved horizontally and in yaw by the scenario's boat
//! ([`crate::world::Boat`], hull motion and waves):
//! - the SITL frame maps into the boat world (NED, calm water at z = 0) by a translation only:
//!   `rest` goes to where the scenario starts the drone on its deck — the board origin plus the
//!   scenario's start offset (and seeded jitter), the gear height above the deck surface at boat
//!   time 0. Heading is the SITL's own.
//! - the **boat's clock** (hull and waves) stands at 0 until the lift-off (the drone's height
//!   above `rest` first exceeds [`LIFTOFF_HEIGHT_M`]) and then runs with the SITL's boot clock:
//!   the drone takes off from the deck at its start point, and the boat drives away under it.
//! - **waves** (heave, roll, pitch) are seen by the camera only. Physical contact is the SITL's
//!   flat ground: the vehicle touches down when it reaches its ground, whatever the heave, and
//!   the touchdown's vertical speed is relative to that ground, not to the heaving deck. This is
//!   the simplification of the bridge: the SITL knows nothing of the boat.
//!
//! # Touchdown
//! After a flight (height above `rest` over [`AIRBORNE_HEIGHT_M`] at least once), the first pose
//! sample at or below [`CONTACT_HEIGHT_M`] is the contact candidate: the touchdown report is
//! taken there (the drone's centre in the deck's frame at that boat time, tilt from its
//! attitude, vertical speed and acceleration from the last airborne samples, since SIH zeroes the
//! velocity on contact). The candidate is confirmed by the SITL's landed state
//! (`EXTENDED_SYS_STATE` ON_GROUND), or by the pose alone — still at the ground (horizontal and
//! vertical speed below [`STILL_SPEED_MPS`]) for [`STILL_CONFIRM_S`]. A climb back above
//! [`AIRBORNE_HEIGHT_M`] before the confirmation discards it (a bounce, a touch-and-go). On the
//! deck rectangle it is a deck touchdown, off it "water" (the SITL's ground is everywhere; the
//! boat's deck is not), as the mock's [`crate::world::Touchdown`] reports it.

use nalgebra::Vector3;

use super::pose::Pose;
use crate::world::{Boat, ContactKind, DeckState, Touchdown};

/// Height above the rest position that counts as the lift-off (starts the boat's clock), m.
pub const LIFTOFF_HEIGHT_M: f64 = 0.10;
/// Height above the rest position the drone must have reached for a later contact to count, m.
pub const AIRBORNE_HEIGHT_M: f64 = 0.30;
/// At or below this height above the rest position the drone is on its ground, m (SIH's
/// ground truth rests exactly at it; the EKF's estimate within a few cm).
pub const CONTACT_HEIGHT_M: f64 = 0.05;
/// Speeds below this count as still for the pose-only confirmation, m/s.
pub const STILL_SPEED_MPS: f64 = 0.15;
/// How long the drone must be still on its ground for the pose-only confirmation, s.
pub const STILL_CONFIRM_S: f64 = 1.0;

/// How a touchdown was confirmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Confirmation {
    /// `EXTENDED_SYS_STATE` said ON_GROUND after the contact.
    LandedState,
    /// The pose stayed still at the ground for [`STILL_CONFIRM_S`].
    StillAtGround,
}

/// The deck and the contact state.
#[derive(Debug, Clone)]
pub struct VirtualDeck {
    boat: Boat,
    /// Board-frame start point of the drone's centre at boat time 0 (x, y, gear height).
    start_board: Vector3<f64>,
    /// The SITL's resting position, once known (source frame).
    rest: Option<Vector3<f64>>,
    liftoff_s: Option<f64>,
    /// Boot time the boat's clock started (at the lift-off, or by [`VirtualDeck::start_motion`]).
    motion_s: Option<f64>,
    /// The lift-off starts the boat's clock.
    start_at_liftoff: bool,
    airborne: bool,
    /// The last two poses (for the pre-contact speed and acceleration).
    prev: [Option<Pose>; 2],
    candidate: Option<(Touchdown, f64)>,
    /// The autopilot's latest landed state said ON_GROUND.
    on_ground: bool,
    still_since: Option<f64>,
    touchdown: Option<(Touchdown, Confirmation)>,
}

impl VirtualDeck {
    /// A deck moved by `boat`; the drone starts at `start_offset_m` (NED, from the board
    /// origin at time 0) on the deck, its centre `gear_height_m` above it.
    pub fn new(boat: Boat, start_offset_m: [f64; 2], gear_height_m: f64, start_at_liftoff: bool) -> VirtualDeck {
        let d0 = boat.deck(0.0);
        let b = d0.rotation_ned_board.tr_mul(&Vector3::new(start_offset_m[0], start_offset_m[1], 0.0));
        VirtualDeck {
            boat,
            start_board: Vector3::new(b.x, b.y, gear_height_m),
            rest: None,
            liftoff_s: None,
            motion_s: None,
            start_at_liftoff,
            airborne: false,
            prev: [None, None],
            candidate: None,
            on_ground: false,
            still_since: None,
            touchdown: None,
        }
    }

    /// The boat's clock at boot time `t_s`: 0 until its motion started.
    pub fn boat_time(&self, t_s: f64) -> f64 {
        self.motion_s.map_or(0.0, |l| (t_s - l).max(0.0))
    }

    /// Starts the boat's clock at boot time `t_s` (once; later calls change nothing).
    pub fn start_motion(&mut self, t_s: f64) {
        if self.motion_s.is_none() {
            self.motion_s = Some(t_s);
        }
    }

    /// The deck at boot time `t_s`.
    pub fn deck(&self, t_s: f64) -> DeckState {
        self.boat.deck(self.boat_time(t_s))
    }

    /// Boot time of the lift-off, s.
    pub fn liftoff_s(&self) -> Option<f64> {
        self.liftoff_s
    }

    pub fn rest(&self) -> Option<Vector3<f64>> {
        self.rest
    }

    /// A point of the source's frame in the boat world (NED, water at z = 0); `None` before the
    /// rest position is known.
    pub fn to_world(&self, p: &Vector3<f64>) -> Option<Vector3<f64>> {
        let start = self.boat.deck(0.0).to_ned(&self.start_board);
        Some(p - self.rest? + start)
    }

    /// Height of a source-frame point above the SITL's ground (the rest position), m.
    pub fn height(&self, p: &Vector3<f64>) -> Option<f64> {
        Some(self.rest?.z - p.z)
    }

    /// The confirmed touchdown, if any.
    pub fn touchdown(&self) -> Option<&(Touchdown, Confirmation)> {
        self.touchdown.as_ref()
    }

    /// One pose sample (in time order).
    pub fn on_pose(&mut self, pose: &Pose) {
        if self.touchdown.is_some() {
            return;
        }
        let p = pose.position_ned_m;
        let v = pose.velocity_ned_mps;
        if self.liftoff_s.is_none() {
            // Before the first lift-off: the resting position follows the still vehicle.
            let still = v.norm() < STILL_SPEED_MPS / 3.0;
            match self.rest {
                None => self.rest = Some(p),
                Some(r) if still && (r.z - p.z) < LIFTOFF_HEIGHT_M => self.rest = Some(p),
                _ => {}
            }
        }
        let h = self.height(&p).unwrap_or(0.0);
        if self.liftoff_s.is_none() && h > LIFTOFF_HEIGHT_M {
            self.liftoff_s = Some(pose.time_s);
            if self.start_at_liftoff {
                self.start_motion(pose.time_s);
            }
        }
        if h > AIRBORNE_HEIGHT_M {
            self.airborne = true;
            self.candidate = None;
            self.still_since = None;
        }
        if self.airborne && self.candidate.is_none() && h <= CONTACT_HEIGHT_M {
            self.candidate = Some((self.report(pose), pose.time_s));
            self.airborne = false;
            self.set_on_ground(self.on_ground);
        }
        if let Some((td, _)) = &self.candidate {
            let still = v.norm() < STILL_SPEED_MPS && h <= CONTACT_HEIGHT_M;
            match (still, self.still_since) {
                (true, None) => self.still_since = Some(pose.time_s),
                (true, Some(s)) if pose.time_s - s >= STILL_CONFIRM_S => self.touchdown = Some((*td, Confirmation::StillAtGround)),
                (false, _) => self.still_since = None,
                _ => {}
            }
        }
        self.prev = [Some(*pose), self.prev[0]];
    }

    /// The autopilot's landed state (`EXTENDED_SYS_STATE`): ON_GROUND or not. ON_GROUND
    /// confirms a contact candidate, now or when one forms while it holds (the mock reports
    /// its landed state before the delayed position sample shows the contact).
    pub fn set_on_ground(&mut self, on_ground: bool) {
        self.on_ground = on_ground;
        if on_ground && self.touchdown.is_none() {
            if let Some((td, _)) = self.candidate {
                self.touchdown = Some((td, Confirmation::LandedState));
            }
        }
    }

    /// The touchdown report at the contact sample `pose`.
    fn report(&self, pose: &Pose) -> Touchdown {
        // Vertical speed and acceleration from the last airborne samples (SIH stops the vehicle
        // at its ground, so the contact sample itself may read zero).
        let (v, a) = match self.prev {
            [Some(p1), Some(p2)] if p1.time_s > p2.time_s => {
                (p1.velocity_ned_mps, (p1.velocity_ned_mps - p2.velocity_ned_mps) / (p1.time_s - p2.time_s))
            }
            [Some(p1), _] => (p1.velocity_ned_mps, Vector3::zeros()),
            _ => (pose.velocity_ned_mps, Vector3::zeros()),
        };
        let deck = self.deck(pose.time_s);
        let p_world = self.to_world(&pose.position_ned_m).unwrap_or(pose.position_ned_m);
        let b = deck.to_board(&p_world);
        let kind = if deck.on_deck(b.x, b.y) { ContactKind::Deck } else { ContactKind::Water };
        let mut td = Touchdown::new(pose.time_s, kind, &p_world, &v, &a, &pose.rotation_ned_body, &deck);
        // Contact is the SITL's fixed ground, not the heaving deck.
        td.vz_rel_mps = v.z;
        td
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{BoatConfig, BoatMotion, WavesConfig};
    use nalgebra::Matrix3;
    use rand::SeedableRng;

    fn deck(speed: f64) -> VirtualDeck {
        let cfg = BoatConfig { motion: BoatMotion::Linear { speed_mps: speed, heading_deg: 0.0 }, ..Default::default() };
        let boat = Boat::new(&cfg, &WavesConfig { calm: true, ..Default::default() }, &mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        VirtualDeck::new(boat, [0.0, 0.0], 0.12, true)
    }

    fn pose(t: f64, p: [f64; 3], v: [f64; 3]) -> Pose {
        Pose { time_s: t, position_ned_m: p.into(), velocity_ned_mps: v.into(), rotation_ned_body: Matrix3::identity(), rates_body_radps: Vector3::zeros() }
    }

    /// Rests 1 s at z = 480 (an AMSL-like source origin), climbs to 3 m, flies to `x`, lands.
    fn fly(d: &mut VirtualDeck, x: f64, landed_state: bool) {
        let z0 = 480.0;
        let mut t = 0.0;
        let dt = 0.02;
        for _ in 0..50 {
            d.on_pose(&pose(t, [0.0, 0.0, z0], [0.0; 3]));
            t += dt;
        }
        assert_eq!(d.liftoff_s(), None);
        assert_eq!(d.boat_time(t), 0.0);
        for k in 0..150 {
            let h = 3.0 * (k + 1) as f64 / 150.0;
            d.on_pose(&pose(t, [x * (k + 1) as f64 / 150.0, 0.0, z0 - h], [0.0, 0.0, -1.0]));
            t += dt;
        }
        for k in (0..150).rev() {
            let h = 3.0 * k as f64 / 150.0;
            d.on_pose(&pose(t, [x, 0.0, z0 - h], [0.0, 0.0, 0.5]));
            t += dt;
        }
        if landed_state {
            d.set_on_ground(true);
        }
        d.set_on_ground(false);
        for _ in 0..100 {
            d.on_pose(&pose(t, [x, 0.0, z0], [0.0; 3]));
            t += dt;
        }
    }

    #[test]
    fn the_start_is_on_the_deck_and_the_boat_waits_for_the_lift_off() {
        let mut d = deck(1.0);
        d.on_pose(&pose(5.0, [10.0, 2.0, 480.0], [0.0; 3]));
        let w = d.to_world(&Vector3::new(10.0, 2.0, 480.0)).unwrap();
        let dk = d.deck(5.0);
        let b = dk.to_board(&w);
        assert!(b.x.abs() < 1e-12 && b.y.abs() < 1e-12 && (b.z - 0.12).abs() < 1e-12, "{b:?}");
        assert_eq!(d.boat_time(100.0), 0.0);
        d.on_pose(&pose(6.0, [10.0, 2.0, 479.8], [0.0, 0.0, -1.0]));
        assert_eq!(d.liftoff_s(), Some(6.0));
        assert!((d.deck(8.0).position_ned_m.x - 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_landing_where_the_boat_is_is_on_the_deck() {
        // Boat at 1 m/s from the lift-off (the first sample above 0.10 m, at ~1.1 s); the
        // contact sample (height 0.04 m) is at 6.94 s: the board is 5.84 m north then, within a
        // sample's run (2 cm at 1 m/s and 50 Hz).
        let mut d = deck(1.0);
        fly(&mut d, 5.84, true);
        let (td, how) = d.touchdown().copied().unwrap();
        assert_eq!(how, Confirmation::LandedState);
        assert!(td.on_deck && td.kind == ContactKind::Deck, "{td:?}");
        assert!(td.error_m <= 0.0201, "{td:?}");
        assert!((td.vz_rel_mps - 0.5).abs() < 1e-9, "{td:?}");
        assert!(td.tilt_deg.abs() < 1e-6);
    }

    #[test]
    fn a_landing_back_at_home_misses_a_moving_boat_and_is_water() {
        let mut d = deck(1.0);
        fly(&mut d, 0.0, false);
        let (td, how) = d.touchdown().copied().unwrap();
        assert_eq!(how, Confirmation::StillAtGround);
        assert!(!td.on_deck && td.kind == ContactKind::Water, "{td:?}");
        assert!(td.error_m > 5.0, "{td:?}");
    }

    #[test]
    fn no_touchdown_without_a_flight_nor_in_a_bounce() {
        let mut d = deck(0.0);
        for k in 0..200 {
            d.on_pose(&pose(k as f64 * 0.02, [0.0, 0.0, -0.2 * (k % 2) as f64 * 0.1], [0.0; 3]));
        }
        d.set_on_ground(true);
        assert!(d.touchdown().is_none());
        // Up, a touch, straight back up before any confirmation: no touchdown.
        let mut d = deck(0.0);
        d.on_pose(&pose(0.0, [0.0; 3], [0.0; 3]));
        d.on_pose(&pose(0.1, [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]));
        d.on_pose(&pose(0.2, [0.0, 0.0, -0.01], [0.0, 0.0, 1.0]));
        d.on_pose(&pose(0.3, [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]));
        d.set_on_ground(true);
        assert!(d.touchdown().is_none());
    }
}
