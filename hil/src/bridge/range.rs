//! The SITL's downward range sensor, moved to where the world's airframe carries it (pure).
//!
//! The bridge renders the camera from the world's mount on the SITL's pose: the SITL's vehicle
//! origin is the world drone's centre, [`crate::world::DroneParams::gear_height_m`] above its feet.
//! A SITL's range sensor sits elsewhere: PX4 SIH measures from the vehicle origin itself
//! (`-z / cos(tilt)`, `simulator_sih/sih.cpp`), so it reads 0 cm with the vehicle on its ground,
//! where the world's LiDAR-Lite ([`crate::world::config::RangeConfig::offset_body_m`], 5 cm below
//! the centre) reads 7 cm. Forwarded untouched, that reading put the daemon (calibrated for the
//! world's airframe, `controller.range.offset_m` 0.07) 7 cm lower than it was for the whole
//! flight: it took itself for down while still 7 cm up, and a PX4 flight's last
//! centimetres were flown on a wrong height (measured on the campaigns of 2026-12-21/22: the
//! camera saw the board 0.187 m away at the daemon's contact on PX4, 0.115 m on the mock).
//!
//! So the bridge rewrites each downward `DISTANCE_SENSOR` the autopilot sends: the SITL's
//! reading, minus what it read at rest on its ground before the lift-off (measured, so any
//! SITL's sensor mount works), plus what the world's sensor reads there for the current
//! attitude. Readings above the sensor's maximum ("nothing seen") go on untouched, and so does
//! everything while no reading at rest is known (the bridge started with the vehicle flying).

use nalgebra::{Matrix3, Vector3};

/// The world's sensor mount and the SITL's reading at rest.
#[derive(Debug, Clone)]
pub struct RangeMount {
    /// The world drone's centre above its feet, m.
    gear_height_m: f64,
    /// The world's sensor in the body frame (FRD), m.
    offset_body_m: Vector3<f64>,
    /// The SITL's last reading with the vehicle at rest before the lift-off, m.
    at_rest_m: Option<f64>,
}

impl RangeMount {
    pub fn new(gear_height_m: f64, offset_body_m: [f64; 3]) -> Self {
        Self { gear_height_m, offset_body_m: Vector3::from(offset_body_m), at_rest_m: None }
    }

    /// A reading taken with the vehicle at rest on its ground (before the lift-off), m.
    pub fn at_rest(&mut self, reading_m: f64) {
        if reading_m.is_finite() {
            self.at_rest_m = Some(reading_m);
        }
    }

    /// The SITL's reading at rest, once known, m.
    pub fn rest_reading_m(&self) -> Option<f64> {
        self.at_rest_m
    }

    /// The world sensor's reading for the SITL's `reading_m` at attitude `r` (body → NED), m;
    /// `None` while no reading at rest is known or when the vehicle is upside down.
    ///
    /// The SITL's reading less its reading at rest is the vehicle origin's height above its
    /// ground along the sensor's ray (a sensor at the origin; PX4 SIH's is); the world's sensor
    /// sits `R·offset` from the origin and its feet plane `gear_height_m` below the origin at
    /// rest, so along the same ray it reads `(gear − (R·offset)_z) / cos(tilt)` more.
    pub fn corrected_m(&self, reading_m: f64, r: &Matrix3<f64>) -> Option<f64> {
        let rest = self.at_rest_m?;
        let cos_tilt = r[(2, 2)];
        if !(cos_tilt > 0.2) || !reading_m.is_finite() {
            return None;
        }
        let sensor_down = (r * self.offset_body_m).z;
        Some((reading_m - rest + (self.gear_height_m - sensor_down) / cos_tilt).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn at_rest_the_world_sensor_reads_its_mount_height() {
        let mut m = RangeMount::new(0.12, [0.0, 0.0, 0.05]);
        assert_eq!(m.corrected_m(0.0, &Matrix3::identity()), None, "nothing before a reading at rest");
        m.at_rest(0.0);
        let level = Matrix3::identity();
        assert!((m.corrected_m(0.0, &level).unwrap() - 0.07).abs() < 1e-12);
        assert!((m.corrected_m(1.0, &level).unwrap() - 1.07).abs() < 1e-12);
        // A SITL that reads 10 cm at rest (a sensor with ground clearance): the same heights.
        m.at_rest(0.10);
        assert!((m.corrected_m(1.10, &level).unwrap() - 1.07).abs() < 1e-12);
    }

    #[test]
    fn a_tilted_vehicle_reads_along_its_ray() {
        let mut m = RangeMount::new(0.12, [0.0, 0.0, 0.05]);
        m.at_rest(0.0);
        let tilt = 20f64.to_radians();
        let r = *Rotation3::from_euler_angles(tilt, 0.0, 0.0).matrix();
        // Origin 1 m above the ground: the SITL reads 1/cos; the world sensor sits 0.05·cos
        // below the origin, the ground is 1.12 below the origin's rest height... i.e. the feet
        // plane is 1 + 0.12 below the origin, the sensor 1.12 − 0.05 cos above it.
        let sitl = 1.0 / tilt.cos();
        let want = (1.12 - 0.05 * tilt.cos()) / tilt.cos();
        assert!((m.corrected_m(sitl, &r).unwrap() - want).abs() < 1e-12);
        // Upside down or on its side: no reading.
        let side = *Rotation3::from_euler_angles(1.5, 0.0, 0.0).matrix();
        assert_eq!(m.corrected_m(1.0, &side), None);
    }
}
