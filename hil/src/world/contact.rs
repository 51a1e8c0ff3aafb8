//! Contact between the drone's four feet and the deck or the water, and the touchdown report.
//!
//! The deck is a rectangle on the boat; the hull below it is modelled as that rectangle extruded
//! down to the water. A foot crossing the deck plane from above inside the rectangle is a deck
//! touchdown; a foot entering the hull volume from the side is a hull strike; a foot reaching the
//! water (z >= 0 NED) outside the deck is a water contact. Detection only runs when the drone is
//! low enough for a foot to reach the highest point the deck can have, so that the usual step
//! (high above the deck) costs one comparison.

use super::boat::DeckState;
use super::config::DroneParams;
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// Clearance above the deck all feet need before contact detection re-arms after a lift-off, m.
pub const REARM_CLEARANCE_M: f64 = 0.05;

/// What a foot touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// The deck, from above.
    Deck,
    /// The side of the hull below the deck (a crash).
    Hull,
    /// The water beside the boat (a crash).
    Water,
}

/// The first contact of a foot with the deck or the water.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Touchdown {
    /// When the first foot crossed the surface (interpolated within the physics step), s.
    pub time_s: f64,
    /// True for a touchdown on the deck from above; false for water or the hull's side.
    pub on_deck: bool,
    /// What was touched.
    pub kind: ContactKind,
    /// Horizontal distance between the drone's centre of mass and the board origin, in the
    /// board (deck) frame x-y, m: the landing error d of SPEC's definitions.
    pub error_m: f64,
    /// The centre of mass in the board frame `[x, y]`, m.
    pub point_board_m: [f64; 2],
    /// Vertical speed of the drone relative to the deck point under it, NED z, positive down, m/s.
    pub vz_rel_mps: f64,
    /// Vertical speed of the drone in the world, positive down, m/s.
    pub vz_mps: f64,
    /// Vertical kinematic acceleration of the drone (dv/dt, positive down) during the step of
    /// contact, before the contact force, m/s². Gravity is not included the way an accelerometer
    /// includes it: a drone in free fall reports +9.81, a hovering one 0.
    pub az_mps2: f64,
    /// Tilt of the drone's body z axis from the vertical, deg.
    pub tilt_deg: f64,
}

impl Touchdown {
    /// The report for a contact at `time_s` with the drone's centre at `p`, velocity `v`,
    /// acceleration `a`, attitude `r`, and the deck `deck` at that time.
    pub fn new(
        time_s: f64,
        kind: ContactKind,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        a: &Vector3<f64>,
        r: &Matrix3<f64>,
        deck: &DeckState,
    ) -> Touchdown {
        let b = deck.to_board(p);
        let vd = deck.point_velocity(p);
        Touchdown {
            time_s,
            on_deck: kind == ContactKind::Deck,
            kind,
            error_m: b.x.hypot(b.y),
            point_board_m: [b.x, b.y],
            vz_rel_mps: v.z - vd.z,
            vz_mps: v.z,
            az_mps2: a.z,
            tilt_deg: r[(2, 2)].clamp(-1.0, 1.0).acos().to_degrees(),
        }
    }
}

/// A contact found in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvent {
    pub kind: ContactKind,
    /// Fraction of the step (0..=1) at which the first foot crossed the surface.
    pub fraction: f64,
    /// Which foot.
    pub foot: usize,
}

/// The feet and the state of the crossing test.
#[derive(Debug, Clone)]
pub struct ContactDetector {
    feet: [Vector3<f64>; 4],
    /// Below this NED z (higher up) no foot can touch anything.
    near_z: f64,
    /// Per foot at the previous checked step: height above the deck plane, NED z, over the deck
    /// rectangle. `None` when the previous step was not checked (the drone was high).
    prev: Option<[(f64, f64, bool); 4]>,
    armed: bool,
}

impl ContactDetector {
    /// Feet at `(±s, ±s, gear)` in the body frame; `deck_top_bound_z` the highest (most negative
    /// NED z) any deck point can reach.
    pub fn new(params: &DroneParams, deck_top_bound_z: f64) -> ContactDetector {
        let (s, h) = (params.foot_half_spacing_m, params.gear_height_m);
        let feet = [Vector3::new(s, s, h), Vector3::new(s, -s, h), Vector3::new(-s, -s, h), Vector3::new(-s, s, h)];
        let reach = (2.0 * s * s + h * h).sqrt();
        ContactDetector { feet, near_z: deck_top_bound_z - reach - 0.05, prev: None, armed: true }
    }

    /// The feet in the body frame (FRD), m.
    pub fn feet_body(&self) -> &[Vector3<f64>; 4] {
        &self.feet
    }

    /// False after a lift-off, until every foot is [`REARM_CLEARANCE_M`] above the deck.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Stops reporting deck contacts until the feet are clear (after a lift-off).
    pub fn disarm(&mut self) {
        self.armed = false;
        self.prev = None;
    }

    /// Whether a foot of a drone centred at `p` could touch the deck or the water.
    #[inline]
    pub fn near(&self, p: &Vector3<f64>) -> bool {
        p.z >= self.near_z
    }

    /// Notes a step that was not checked (the drone was high).
    #[inline]
    pub fn skip(&mut self) {
        self.prev = None;
        self.armed = true;
    }

    /// Tests the feet of the drone at `p`, `r` against `deck` (at the same time). Re-arms after
    /// a lift-off once the feet are clear.
    pub fn check(&mut self, p: &Vector3<f64>, r: &Matrix3<f64>, deck: &DeckState) -> Option<ContactEvent> {
        let mut now = [(0.0, 0.0, false); 4];
        let mut best: Option<ContactEvent> = None;
        let mut clear = true;
        for (i, foot) in self.feet.iter().enumerate() {
            let f = p + r * foot;
            let b = deck.to_board(&f);
            let inside = deck.on_deck(b.x, b.y);
            now[i] = (b.z, f.z, inside);
            let (kind, fraction) = if inside && b.z <= 0.0 {
                clear = false;
                match self.prev {
                    None => (ContactKind::Deck, 1.0),
                    Some(prev) if prev[i].0 > 0.0 => (ContactKind::Deck, prev[i].0 / (prev[i].0 - b.z)),
                    // Already below the deck plane over the deck: still (or again) in contact.
                    Some(prev) if prev[i].2 => (ContactKind::Deck, 0.0),
                    // Came in from the side, below deck level.
                    Some(_) => (ContactKind::Hull, 1.0),
                }
            } else if !inside && f.z >= 0.0 {
                clear = false;
                match self.prev {
                    Some(prev) if prev[i].1 < 0.0 => (ContactKind::Water, -prev[i].1 / (f.z - prev[i].1)),
                    _ => (ContactKind::Water, 1.0),
                }
            } else {
                if inside && b.z < REARM_CLEARANCE_M {
                    clear = false;
                }
                continue;
            };
            if best.is_none_or(|e| fraction < e.fraction) {
                best = Some(ContactEvent { kind, fraction, foot: i });
            }
        }
        self.prev = Some(now);
        if clear {
            self.armed = true;
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::boat::Boat;
    use crate::world::config::{BoatConfig, WavesConfig};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn calm_deck() -> (Boat, DeckState) {
        let b = Boat::new(&BoatConfig::default(), &WavesConfig { calm: true, ..Default::default() }, &mut ChaCha8Rng::seed_from_u64(0));
        let d = b.deck(0.0);
        (b, d)
    }

    #[test]
    fn feet_crossing_the_deck_plane_and_the_water() {
        let (boat, deck) = calm_deck();
        let mut c = ContactDetector::new(&DroneParams::iris(), boat.top_bound_z());
        let r = Matrix3::identity();
        // Gear 0.12 below the centre: at z = -1.25 - 0.13 the feet are 1 cm above the deck.
        assert!(!c.near(&Vector3::new(0.0, 0.0, -3.0)));
        assert!(c.near(&Vector3::new(0.0, 0.0, -1.5)));
        assert_eq!(c.check(&Vector3::new(0.1, 0.0, -1.38), &r, &deck), None);
        let e = c.check(&Vector3::new(0.1, 0.0, -1.36), &r, &deck).unwrap();
        assert_eq!(e.kind, ContactKind::Deck);
        assert!((e.fraction - 0.5).abs() < 1e-9);
        // Beside the deck: the deck plane means nothing, the water does.
        let mut c = ContactDetector::new(&DroneParams::iris(), boat.top_bound_z());
        assert_eq!(c.check(&Vector3::new(2.0, 0.0, -1.0), &r, &deck), None);
        assert_eq!(c.check(&Vector3::new(2.0, 0.0, -0.2), &r, &deck), None);
        let e = c.check(&Vector3::new(2.0, 0.0, -0.1), &r, &deck).unwrap();
        assert_eq!(e.kind, ContactKind::Water);
        assert!((e.fraction - 0.8).abs() < 1e-9);
        // Flying into the hull's side below deck level.
        let mut c = ContactDetector::new(&DroneParams::iris(), boat.top_bound_z());
        assert_eq!(c.check(&Vector3::new(0.8, 0.0, -1.0), &r, &deck), None);
        assert_eq!(c.check(&Vector3::new(0.7, 0.0, -1.0), &r, &deck).unwrap().kind, ContactKind::Hull);
    }

    #[test]
    fn rearms_only_when_clear() {
        let (boat, deck) = calm_deck();
        let mut c = ContactDetector::new(&DroneParams::iris(), boat.top_bound_z());
        c.disarm();
        assert!(!c.armed());
        let r = Matrix3::identity();
        c.check(&Vector3::new(0.0, 0.0, -1.25 - 0.12 - 0.02), &r, &deck);
        assert!(!c.armed());
        c.check(&Vector3::new(0.0, 0.0, -1.25 - 0.12 - 0.06), &r, &deck);
        assert!(c.armed());
    }

    #[test]
    fn touchdown_report_is_in_the_deck_frame() {
        let b = Boat::new(
            &BoatConfig { motion: crate::world::config::BoatMotion::Linear { speed_mps: 2.0, heading_deg: 90.0 }, ..Default::default() },
            &WavesConfig { calm: true, ..Default::default() },
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        let deck = b.deck(1.0);
        // Drone 0.1 m north of the board origin: the boat heads east, so board y (port) = north.
        let p = deck.position_ned_m + Vector3::new(0.1, 0.0, -0.12);
        let td = Touchdown::new(1.0, ContactKind::Deck, &p, &Vector3::new(2.0, 0.0, 0.3), &Vector3::new(0.0, 0.0, 1.0), &Matrix3::identity(), &deck);
        assert!((td.point_board_m[0]).abs() < 1e-12 && (td.point_board_m[1] - 0.1).abs() < 1e-12);
        assert!((td.error_m - 0.1).abs() < 1e-12 && (td.vz_rel_mps - 0.3).abs() < 1e-12 && td.tilt_deg.abs() < 1e-6);
    }
}
