//! The boat: hull motion on the water (static, linear, variable speed, circular) and waves (heave,
//! roll, pitch sinusoids with seeded phases), giving the deck's pose and velocity at any time.
//! Everything is analytic in time: no state, no integration error, any `t` in any order.
//!
//! Frames: the hull's body frame is FRD (x to the bow); the board frame (see
//! `boatland::vision::board`) has x to the bow, z up out of the deck, so y to port:
//! `R_boat_board = diag(1, -1, -1)`.

use super::config::{BoatConfig, BoatMotion, WavesConfig};
use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use std::f64::consts::TAU;

/// The deck (more exactly the marker board's origin, at the deck centre, on the deck surface) at
/// one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckState {
    /// The instant, s.
    pub time_s: f64,
    /// Board origin in NED, m.
    pub position_ned_m: Vector3<f64>,
    /// Rotation taking board-frame vectors to NED.
    pub rotation_ned_board: Matrix3<f64>,
    /// Velocity of the board origin in NED, m/s (hull motion, heave rate and the sway from roll
    /// and pitch about the rotation centre).
    pub velocity_ned_mps: Vector3<f64>,
    /// Angular velocity of the deck in NED, rad/s.
    pub angular_velocity_ned_radps: Vector3<f64>,
    /// Boat heading (yaw of the hull), rad.
    pub yaw_rad: f64,
    /// Heading rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Hull velocity over the water (no waves), NED, m/s.
    pub hull_velocity_ned_mps: Vector3<f64>,
    /// Half the deck's length (board x) and width (board y), m.
    pub half_size_m: [f64; 2],
}

impl DeckState {
    /// A NED point in the board frame.
    #[inline]
    pub fn to_board(&self, p_ned: &Vector3<f64>) -> Vector3<f64> {
        self.rotation_ned_board.tr_mul(&(p_ned - self.position_ned_m))
    }

    /// A board-frame point in NED.
    #[inline]
    pub fn to_ned(&self, p_board: &Vector3<f64>) -> Vector3<f64> {
        self.position_ned_m + self.rotation_ned_board * p_board
    }

    /// Velocity in NED of the deck-fixed point now at `p_ned`.
    #[inline]
    pub fn point_velocity(&self, p_ned: &Vector3<f64>) -> Vector3<f64> {
        self.velocity_ned_mps + self.angular_velocity_ned_radps.cross(&(p_ned - self.position_ned_m))
    }

    /// True when board-frame `(x, y)` lies on the deck rectangle.
    #[inline]
    pub fn on_deck(&self, x: f64, y: f64) -> bool {
        x.abs() <= self.half_size_m[0] && y.abs() <= self.half_size_m[1]
    }

    /// Upward unit normal of the deck in NED.
    #[inline]
    pub fn normal_ned(&self) -> Vector3<f64> {
        Vector3::new(self.rotation_ned_board[(0, 2)], self.rotation_ned_board[(1, 2)], self.rotation_ned_board[(2, 2)])
    }
}

/// Hull motion, precomputed from [`BoatMotion`].
#[derive(Debug, Clone)]
enum Hull {
    /// `sc` = (sin, cos) of the heading.
    Linear { speed: f64, heading: f64, sc: (f64, f64) },
    /// `knots[i] = (t_i, v_i, s_i)`, `s_i` the distance run from t = 0 to `t_i`.
    Variable { knots: Vec<(f64, f64, f64)>, heading: f64, sc: (f64, f64) },
    /// `sc` = (sin, cos) of the initial heading.
    Circular { speed: f64, yaw_rate: f64, heading: f64, sc: (f64, f64) },
}

/// One sinusoid `a sin(w t + phi)`.
#[derive(Debug, Clone, Copy)]
struct Wave {
    amplitude: f64,
    omega: f64,
    phase: f64,
}

impl Wave {
    #[inline]
    fn eval(&self, t: f64) -> (f64, f64) {
        let (s, c) = (self.omega * t + self.phase).sin_cos();
        (self.amplitude * s, self.amplitude * self.omega * c)
    }
}

/// The boat and its waves.
#[derive(Debug, Clone)]
pub struct Boat {
    hull: Hull,
    /// Heave (up), roll, pitch; `None` in calm water.
    waves: Option<[Wave; 3]>,
    half_size: [f64; 2],
    rotation_centre_height: f64,
    /// From the rotation centre up to the deck surface, m.
    arm: f64,
    /// The most negative z (highest point) any point of the deck can reach, m, NED.
    top_bound_z: f64,
    /// The hull stands still until this time, s (`BoatStart`); `None`: moving from 0. Set
    /// once by [`Boat::release`] for `BoatStart::WithMission`.
    held_until_s: Option<f64>,
}

impl Boat {
    /// The boat of `cfg`, with wave phases drawn from `rng`.
    pub fn new(cfg: &BoatConfig, waves: &WavesConfig, rng: &mut impl Rng) -> Boat {
        let hull = match &cfg.motion {
            BoatMotion::Static { heading_deg } => linear(0.0, *heading_deg),
            BoatMotion::Linear { speed_mps, heading_deg } => linear(*speed_mps, *heading_deg),
            BoatMotion::Circular { speed_mps, yaw_rate_radps, heading_deg } => {
                if yaw_rate_radps.abs() < 1e-12 {
                    linear(*speed_mps, *heading_deg)
                } else {
                    let heading = heading_deg.to_radians();
                    Hull::Circular { speed: *speed_mps, yaw_rate: *yaw_rate_radps, heading, sc: heading.sin_cos() }
                }
            }
            BoatMotion::Variable { profile, heading_deg } => {
                // Distance at each knot from the first knot, then shifted so that s(0) = 0.
                let mut knots: Vec<(f64, f64, f64)> = Vec::with_capacity(profile.len());
                for (i, &[t, v]) in profile.iter().enumerate() {
                    let s = if i == 0 {
                        0.0
                    } else {
                        let (t0, v0, s0) = knots[i - 1];
                        s0 + 0.5 * (v0 + v) * (t - t0)
                    };
                    knots.push((t, v, s));
                }
                let s_at_zero = variable_distance(&knots, 0.0);
                for k in &mut knots {
                    k.2 -= s_at_zero;
                }
                let heading = heading_deg.to_radians();
                Hull::Variable { knots, heading, sc: heading.sin_cos() }
            }
        };
        // Draw the phases even in calm water, so that `calm` does not shift other streams.
        let phases: [f64; 3] = [rng.gen::<f64>() * TAU, rng.gen::<f64>() * TAU, rng.gen::<f64>() * TAU];
        let waves = (!waves.calm).then(|| {
            [
                Wave { amplitude: waves.heave_amplitude_m, omega: TAU / waves.heave_period_s, phase: phases[0] },
                Wave { amplitude: waves.roll_amplitude_deg.to_radians(), omega: TAU / waves.roll_period_s, phase: phases[1] },
                Wave { amplitude: waves.pitch_amplitude_deg.to_radians(), omega: TAU / waves.pitch_period_s, phase: phases[2] },
            ]
        });
        let half_size = [cfg.deck_size_m[0] / 2.0, cfg.deck_size_m[1] / 2.0];
        let arm = cfg.deck_height_m - cfg.rotation_centre_height_m;
        // A deck point (x, y) at distance r from the centre, tilted by at most a (<= roll +
        // pitch amplitudes), rises at most arm cos(a) + r sin(a) <= arm + r sin(a) above the
        // rotation centre.
        let (heave_max, tilt_max) = match &waves {
            Some(w) => (w[0].amplitude, (w[1].amplitude + w[2].amplitude).min(std::f64::consts::FRAC_PI_2)),
            None => (0.0, 0.0),
        };
        let r = (half_size[0].powi(2) + half_size[1].powi(2)).sqrt();
        let top_bound_z = -(cfg.rotation_centre_height_m + heave_max + arm + r * tilt_max.sin());
        let held_until_s = (cfg.starts == super::config::BoatStart::WithMission).then_some(f64::INFINITY);
        Boat { hull, waves, half_size, rotation_centre_height: cfg.rotation_centre_height_m, arm, top_bound_z, held_until_s }
    }

    /// The highest any deck point can be (most negative NED z), m.
    pub fn top_bound_z(&self) -> f64 {
        self.top_bound_z
    }

    /// Hull position (north, east), heading, (sin, cos) of the heading, speed, yaw rate at `t`.
    #[inline]
    #[allow(clippy::type_complexity)]
    fn hull_at(&self, t: f64) -> (f64, f64, f64, (f64, f64), f64, f64) {
        match &self.hull {
            Hull::Linear { speed, heading, sc: (s, c) } => (speed * t * c, speed * t * s, *heading, (*s, *c), *speed, 0.0),
            Hull::Circular { speed, yaw_rate, heading, sc: (s0, c0) } => {
                let h = heading + yaw_rate * t;
                let (s1, c1) = h.sin_cos();
                let r = speed / yaw_rate;
                (r * (s1 - s0), -r * (c1 - c0), h, (s1, c1), *speed, *yaw_rate)
            }
            Hull::Variable { knots, heading, sc: (s, c) } => {
                let d = variable_distance(knots, t);
                (d * c, d * s, *heading, (*s, *c), variable_speed(knots, t), 0.0)
            }
        }
    }

    /// A held hull (`BoatStart::WithMission`) starts to move at `t_s` (the first call counts).
    pub fn release(&mut self, t_s: f64) {
        if self.held_until_s == Some(f64::INFINITY) {
            self.held_until_s = Some(t_s);
        }
    }

    /// The deck at time `t`, s.
    pub fn deck(&self, t: f64) -> DeckState {
        let (n, e, yaw, (sy, cy), speed, yaw_rate) = match self.held_until_s {
            None => self.hull_at(t),
            Some(start) if t > start => self.hull_at(t - start),
            Some(_) => {
                // At rest where the motion will start: the hull's pose at 0, no velocity.
                let (n, e, yaw, sc, _, _) = self.hull_at(0.0);
                (n, e, yaw, sc, 0.0, 0.0)
            }
        };
        let hull_v = Vector3::new(speed * cy, speed * sy, 0.0);
        let ((heave, heave_rate), (roll, roll_rate), (pitch, pitch_rate)) = match &self.waves {
            Some(w) => (w[0].eval(t), w[1].eval(t), w[2].eval(t)),
            None => ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        };
        let (sr, cr) = super::fastmath::sin_cos(roll);
        let (sp, cp) = super::fastmath::sin_cos(pitch);
        // Hull FRD -> NED, ZYX.
        let r = Matrix3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        );
        // Body rates from the Euler rates, then to NED.
        let w_body = Vector3::new(
            roll_rate - yaw_rate * sp,
            pitch_rate * cr + yaw_rate * sr * cp,
            -pitch_rate * sr + yaw_rate * cr * cp,
        );
        let w_ned = r * w_body;
        let centre = Vector3::new(n, e, -(self.rotation_centre_height + heave));
        let arm = Vector3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]) * -self.arm;
        let v_centre = Vector3::new(hull_v.x, hull_v.y, -heave_rate);
        let rotation_ned_board = Matrix3::new(
            r[(0, 0)],
            -r[(0, 1)],
            -r[(0, 2)],
            r[(1, 0)],
            -r[(1, 1)],
            -r[(1, 2)],
            r[(2, 0)],
            -r[(2, 1)],
            -r[(2, 2)],
        );
        DeckState {
            time_s: t,
            position_ned_m: centre + arm,
            rotation_ned_board,
            velocity_ned_mps: v_centre + w_ned.cross(&arm),
            angular_velocity_ned_radps: w_ned,
            yaw_rad: yaw,
            yaw_rate_radps: yaw_rate,
            hull_velocity_ned_mps: hull_v,
            half_size_m: self.half_size,
        }
    }
}

fn linear(speed: f64, heading_deg: f64) -> Hull {
    let heading = heading_deg.to_radians();
    Hull::Linear { speed, heading, sc: heading.sin_cos() }
}

/// Distance run along a piecewise-linear speed profile from its first knot (`s_0`) to `t`
/// (speed held before the first and after the last knot).
fn variable_distance(knots: &[(f64, f64, f64)], t: f64) -> f64 {
    let (t0, v0, s0) = knots[0];
    if t <= t0 {
        return s0 + v0 * (t - t0);
    }
    let i = knots.partition_point(|k| k.0 <= t) - 1;
    let (ti, vi, si) = knots[i];
    let tau = t - ti;
    if i + 1 == knots.len() {
        return si + vi * tau;
    }
    let (tj, vj, _) = knots[i + 1];
    si + vi * tau + 0.5 * (vj - vi) / (tj - ti) * tau * tau
}

fn variable_speed(knots: &[(f64, f64, f64)], t: f64) -> f64 {
    let (t0, v0, _) = knots[0];
    if t <= t0 {
        return v0;
    }
    let i = knots.partition_point(|k| k.0 <= t) - 1;
    if i + 1 == knots.len() {
        return knots[i].1;
    }
    let (ti, vi, _) = knots[i];
    let (tj, vj, _) = knots[i + 1];
    vi + (vj - vi) * (t - ti) / (tj - ti)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn boat(motion: BoatMotion, calm: bool) -> Boat {
        let cfg = BoatConfig { motion, ..BoatConfig::default() };
        let waves = WavesConfig { calm, ..WavesConfig::default() };
        Boat::new(&cfg, &waves, &mut ChaCha8Rng::seed_from_u64(3))
    }

    /// `starts = "with_mission"`: at rest where it will start until released, then the whole
    /// speed at once, on the clock from the release.
    #[test]
    fn a_held_boat_rests_until_released() {
        let cfg = BoatConfig { motion: BoatMotion::Linear { speed_mps: 2.0, heading_deg: 90.0 }, starts: super::super::config::BoatStart::WithMission, ..BoatConfig::default() };
        let mut b = Boat::new(&cfg, &WavesConfig { calm: true, ..WavesConfig::default() }, &mut ChaCha8Rng::seed_from_u64(3));
        let at_rest = b.deck(0.0);
        for t in [1.0, 7.5] {
            let d = b.deck(t);
            assert!((d.position_ned_m - at_rest.position_ned_m).norm() < 1e-12);
            assert!(d.velocity_ned_mps.norm() < 1e-12);
        }
        b.release(3.0);
        b.release(5.0); // only the first release counts
        assert!((b.deck(2.0).position_ned_m - at_rest.position_ned_m).norm() < 1e-12);
        let d = b.deck(4.0);
        assert!((d.position_ned_m - at_rest.position_ned_m - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-9, "{:?}", d.position_ned_m);
        assert!((d.velocity_ned_mps - Vector3::new(0.0, 2.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn calm_static_deck_is_level_at_deck_height() {
        let b = boat(BoatMotion::Static { heading_deg: 0.0 }, true);
        for t in [0.0, 1.3, 17.0] {
            let d = b.deck(t);
            assert!((d.position_ned_m - Vector3::new(0.0, 0.0, -1.25)).norm() < 1e-12);
            assert!(d.velocity_ned_mps.norm() < 1e-12);
            assert!((d.rotation_ned_board - Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))).abs().max() < 1e-12);
            assert!((d.normal_ned() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn linear_displacement_and_fast_boat() {
        for speed in [0.4, 11.0] {
            let b = boat(BoatMotion::Linear { speed_mps: speed, heading_deg: 90.0 }, true);
            let d = b.deck(10.0);
            assert!((d.position_ned_m - Vector3::new(0.0, 10.0 * speed, -1.25)).norm() < 1e-9, "{:?}", d.position_ned_m);
            assert!((d.velocity_ned_mps - Vector3::new(0.0, speed, 0.0)).norm() < 1e-9);
            // The board x axis points along the bow (east here).
            let x = d.rotation_ned_board * Vector3::x();
            assert!((x - Vector3::y()).norm() < 1e-12);
        }
    }

    #[test]
    fn circular_radius_is_v_over_omega() {
        let (v, w) = (2.0, 0.4);
        let b = boat(BoatMotion::Circular { speed_mps: v, yaw_rate_radps: w, heading_deg: 30.0 }, true);
        // Centre of the circle: to the right of the initial heading (clockwise turn).
        let h = 30f64.to_radians();
        let centre = Vector3::new(-(v / w) * h.sin(), (v / w) * h.cos(), 0.0);
        for k in 0..50 {
            let d = b.deck(k as f64 * 0.7);
            let p = Vector3::new(d.position_ned_m.x, d.position_ned_m.y, 0.0);
            assert!(((p - centre).norm() - v / w).abs() < 1e-9);
            assert!((d.velocity_ned_mps.norm() - v).abs() < 1e-9);
            assert!((d.yaw_rate_radps - w).abs() < 1e-12);
        }
        // A quarter circle later the heading has turned by 90 degrees.
        let d = b.deck(std::f64::consts::FRAC_PI_2 / w);
        assert!((d.yaw_rad - h - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn variable_profile_interpolates() {
        let b = boat(BoatMotion::Variable { profile: vec![[0.0, 0.0], [10.0, 2.0], [20.0, 2.0]], heading_deg: 0.0 }, true);
        let d = b.deck(5.0);
        assert!((d.velocity_ned_mps.x - 1.0).abs() < 1e-12);
        assert!((d.position_ned_m.x - 0.5 * 0.2 * 25.0).abs() < 1e-12); // a = 0.2 m/s²
        let d = b.deck(15.0);
        assert!((d.position_ned_m.x - (10.0 + 10.0)).abs() < 1e-12);
        let d = b.deck(30.0); // held after the last knot
        assert!((d.velocity_ned_mps.x - 2.0).abs() < 1e-12);
        assert!((d.position_ned_m.x - 50.0).abs() < 1e-12);
        // A profile starting later holds its first speed before it, and s(0) = 0.
        let b = boat(BoatMotion::Variable { profile: vec![[2.0, 1.0], [4.0, 3.0]], heading_deg: 0.0 }, true);
        assert!(b.deck(0.0).position_ned_m.x.abs() < 1e-12);
        assert!((b.deck(2.0).position_ned_m.x - 2.0).abs() < 1e-12);
        assert!((b.deck(4.0).position_ned_m.x - 6.0).abs() < 1e-12);
        // Velocity is the derivative of position.
        let t = 3.3;
        let fd = (b.deck(t + 1e-6).position_ned_m - b.deck(t - 1e-6).position_ned_m) / 2e-6;
        assert!((fd - b.deck(t).velocity_ned_mps).norm() < 1e-6);
    }

    #[test]
    fn waves_stay_within_amplitudes_and_velocity_is_consistent() {
        let b = boat(BoatMotion::Linear { speed_mps: 3.0, heading_deg: 20.0 }, false);
        let arm = 1.25 - 0.5;
        let (mut max_heave, mut max_tilt) = (0.0f64, 0.0f64);
        for k in 0..4000 {
            let t = k as f64 * 0.01;
            let d = b.deck(t);
            let n = d.normal_ned();
            let tilt = (-n.z).acos();
            max_tilt = max_tilt.max(tilt);
            // The deck centre: rotation centre + arm; its height varies by heave and arm (1 - cos).
            let h = -d.position_ned_m.z - 1.25;
            max_heave = max_heave.max(h.abs());
            for (x, y) in [(0.6, 0.6), (0.6, -0.6), (-0.6, 0.6), (-0.6, -0.6), (0.0, 0.0)] {
                assert!(d.to_ned(&Vector3::new(x, y, 0.0)).z >= b.top_bound_z() - 1e-12);
            }
            let fd = (b.deck(t + 1e-6).position_ned_m - b.deck(t - 1e-6).position_ned_m) / 2e-6;
            assert!((fd - d.velocity_ned_mps).norm() < 1e-6, "t {t}: {fd:?} vs {:?}", d.velocity_ned_mps);
        }
        let two = 2f64.to_radians();
        // Both axes at 2 degrees combine to at most ~2.83 degrees of tilt.
        assert!(max_tilt <= (2.0f64.sqrt() * two) + 1e-6 && max_tilt > two, "{}", max_tilt.to_degrees());
        assert!(max_heave <= 0.05 + arm * (1.0 - (2.0f64.sqrt() * two).cos()) + 1e-9 && max_heave > 0.045, "{max_heave}");
    }

    #[test]
    fn angular_velocity_matches_rotation_derivative() {
        let b = boat(BoatMotion::Circular { speed_mps: 1.0, yaw_rate_radps: 0.3, heading_deg: 0.0 }, false);
        let t = 2.7;
        let d = b.deck(t);
        let dr = (b.deck(t + 1e-6).rotation_ned_board - b.deck(t - 1e-6).rotation_ned_board) / 2e-6;
        let w = boatland::geometry::skew(&d.angular_velocity_ned_radps) * d.rotation_ned_board;
        assert!((dr - w).abs().max() < 1e-6);
    }

    #[test]
    fn calm_has_no_waves() {
        let b = boat(BoatMotion::Static { heading_deg: 45.0 }, true);
        for k in 0..100 {
            let d = b.deck(k as f64 * 0.37);
            assert!((d.position_ned_m.z + 1.25).abs() < 1e-12 && d.angular_velocity_ned_radps.norm() < 1e-12);
        }
    }
}
