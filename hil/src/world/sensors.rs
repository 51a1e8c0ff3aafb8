//! The LiDAR-Lite range sensor and the autopilot's attitude and velocity telemetry, sampled "now"
//! from the true state (rates and latencies are the episode runner's business). Each has its own
//! seeded random stream.

use super::boat::DeckState;
use super::config::{RangeConfig, TelemetryConfig};
use super::drone::DroneState;
use boatland::types::Attitude;
use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The true distance along the ray from `origin` in direction `dir` (unit) to the first surface
/// below: the deck (if the hit point lies on the deck rectangle) or the water plane z = 0.
/// `None` when the ray points away from both (upwards).
pub fn ray_distance(origin: &Vector3<f64>, dir: &Vector3<f64>, deck: &DeckState) -> Option<f64> {
    let n = deck.normal_ned();
    let denom = n.dot(dir);
    if denom < -1e-9 {
        let t = n.dot(&(deck.position_ned_m - origin)) / denom;
        if t >= 0.0 {
            let hit = deck.to_board(&(origin + dir * t));
            if deck.on_deck(hit.x, hit.y) {
                return Some(t);
            }
        }
    }
    if dir.z > 1e-9 {
        let t = -origin.z / dir.z;
        if t >= 0.0 {
            return Some(t);
        }
    }
    None
}

/// The LiDAR-Lite v3 looking along body z.
#[derive(Debug, Clone)]
pub struct RangeSensor {
    cfg: RangeConfig,
    offset: Vector3<f64>,
    rng: ChaCha8Rng,
}

impl RangeSensor {
    pub fn new(cfg: &RangeConfig, rng: ChaCha8Rng) -> RangeSensor {
        RangeSensor { cfg: *cfg, offset: Vector3::from(cfg.offset_body_m), rng }
    }

    /// A reading for the drone at `p`, `r` above `deck`: the true distance plus uniform noise in
    /// ±`noise_half_width_m`, rounded to `quantisation_m`; `None` outside `min_m..=max_m` or when
    /// nothing is below. One noise draw per call, hit or not, so the stream does not depend on
    /// the geometry.
    pub fn sample(&mut self, p: &Vector3<f64>, r: &Matrix3<f64>, deck: &DeckState) -> Option<f64> {
        let u: f64 = self.rng.gen();
        let origin = p + r * self.offset;
        let dir = Vector3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]);
        let d = ray_distance(&origin, &dir, deck)? + (2.0 * u - 1.0) * self.cfg.noise_half_width_m;
        let q = self.cfg.quantisation_m;
        let d = if q > 0.0 { (d / q).round() * q } else { d };
        (d >= self.cfg.min_m && d <= self.cfg.max_m).then_some(d)
    }
}

/// Attitude and velocity telemetry with Gaussian noise.
#[derive(Debug, Clone)]
pub struct Telemetry {
    att_sigma: f64,
    rate_sigma: f64,
    vel_sigma: f64,
    rng_attitude: ChaCha8Rng,
    rng_velocity: ChaCha8Rng,
}

impl Telemetry {
    pub fn new(cfg: &TelemetryConfig, rng_attitude: ChaCha8Rng, rng_velocity: ChaCha8Rng) -> Telemetry {
        Telemetry {
            att_sigma: cfg.attitude_noise_sigma_deg.to_radians(),
            rate_sigma: cfg.rate_noise_sigma_degps.to_radians(),
            vel_sigma: cfg.velocity_noise_sigma_mps,
            rng_attitude,
            rng_velocity,
        }
    }

    /// The drone's attitude with noise on the angles and the rates (yaw wrapped to ±pi).
    pub fn attitude(&mut self, s: &DroneState) -> Attitude {
        let a = &s.attitude;
        let mut n = [0.0f64; 6];
        for x in &mut n {
            *x = self.rng_attitude.sample(StandardNormal);
        }
        Attitude {
            roll_rad: a.roll_rad + self.att_sigma * n[0],
            pitch_rad: a.pitch_rad + self.att_sigma * n[1],
            yaw_rad: boatland::geometry::wrap_pi(a.yaw_rad + self.att_sigma * n[2]),
            roll_rate_radps: a.roll_rate_radps + self.rate_sigma * n[3],
            pitch_rate_radps: a.pitch_rate_radps + self.rate_sigma * n[4],
            yaw_rate_radps: a.yaw_rate_radps + self.rate_sigma * n[5],
        }
    }

    /// The drone's NED velocity with noise on each component.
    pub fn velocity(&mut self, s: &DroneState) -> Vector3<f64> {
        let n = Vector3::new(
            self.rng_velocity.sample::<f64, _>(StandardNormal),
            self.rng_velocity.sample::<f64, _>(StandardNormal),
            self.rng_velocity.sample::<f64, _>(StandardNormal),
        );
        s.velocity_ned_mps + n * self.vel_sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::boat::Boat;
    use crate::world::config::{BoatConfig, WavesConfig};
    use rand::SeedableRng;

    fn deck() -> DeckState {
        Boat::new(&BoatConfig::default(), &WavesConfig { calm: true, ..Default::default() }, &mut ChaCha8Rng::seed_from_u64(0)).deck(0.0)
    }

    #[test]
    fn range_reads_the_deck_within_noise_in_centimetre_steps() {
        let d = deck();
        let cfg = RangeConfig::default();
        let mut s = RangeSensor::new(&cfg, ChaCha8Rng::seed_from_u64(1));
        let r = Matrix3::identity();
        let height = 3.0; // centre of mass above the deck
        let p = Vector3::new(0.2, -0.1, -1.25 - height);
        let truth = height - cfg.offset_body_m[2];
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..2000 {
            let x = s.sample(&p, &r, &d).unwrap();
            assert!((x - truth).abs() <= 0.025 + 0.005 + 1e-9, "{x}");
            assert!(((x / 0.01).round() * 0.01 - x).abs() < 1e-9);
            lo = lo.min(x);
            hi = hi.max(x);
        }
        assert!(hi - lo >= 0.04, "noise spread {lo}..{hi}");
    }

    #[test]
    fn range_beside_the_deck_reads_the_water_and_limits_give_none() {
        let d = deck();
        let cfg = RangeConfig { noise_half_width_m: 0.0, ..RangeConfig::default() };
        let mut s = RangeSensor::new(&cfg, ChaCha8Rng::seed_from_u64(1));
        let r = Matrix3::identity();
        let x = s.sample(&Vector3::new(0.0, 1.0, -4.0), &r, &d).unwrap();
        assert!((x - (4.0 - 0.05)).abs() < 1e-9, "{x}");
        // Too close, too far, pointing up.
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -1.25 - 0.09), &r, &d), None);
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -60.0), &r, &d), None);
        let upside_down = boatland::geometry::rot_x(std::f64::consts::PI);
        assert_eq!(s.sample(&Vector3::new(0.0, 0.0, -4.0), &upside_down, &d), None);
        // Tilted 30 degrees: the slant range to the deck.
        let tilt = boatland::geometry::rot_x(30f64.to_radians());
        let x = s.sample(&Vector3::new(0.0, 0.0, -1.25 - 1.0), &tilt, &d).unwrap();
        assert!((x - ((1.0 - 0.05 * 30f64.to_radians().cos()) / 30f64.to_radians().cos())).abs() < 0.006, "{x}");
    }

    #[test]
    fn telemetry_noise_statistics() {
        let mut t = Telemetry::new(&TelemetryConfig::default(), ChaCha8Rng::seed_from_u64(2), ChaCha8Rng::seed_from_u64(3));
        let s = DroneState {
            position_ned_m: Vector3::zeros(),
            velocity_ned_mps: Vector3::new(1.0, 2.0, 0.5),
            acceleration_ned_mps2: Vector3::zeros(),
            rotation_ned_body: Matrix3::identity(),
            attitude: Attitude { roll_rad: 0.1, ..Attitude::default() },
            thrust_mps2: 9.81,
            landed: false,
        };
        let n = 20_000;
        let (mut sr, mut sr2, mut sv2) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let a = t.attitude(&s);
            sr += a.roll_rad - 0.1;
            sr2 += (a.roll_rad - 0.1).powi(2);
            sv2 += (t.velocity(&s).x - 1.0).powi(2);
        }
        let nf = n as f64;
        assert!((sr / nf).abs() < 1e-4);
        assert!(((sr2 / nf).sqrt().to_degrees() - 0.2).abs() < 0.005);
        assert!(((sv2 / nf).sqrt() - 0.03).abs() < 0.001);
    }
}
