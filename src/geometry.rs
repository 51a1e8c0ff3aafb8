//! Rotations between the crate's frames (see [`crate::types`] for the frames). Pure functions.

use nalgebra::{Matrix3, Vector3};

/// Rotation about x by `a` (active, right-handed).
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about y by `a`.
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about z by `a`.
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Body (FRD) → NED for ZYX Euler angles (yaw, then pitch, then roll): `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rot_ned_body(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    rot_z(yaw) * rot_y(pitch) * rot_x(roll)
}

/// Body (FRD) → level frame: the same rotation with yaw set to 0 (paper eq. 7).
pub fn rot_level_body(roll: f64, pitch: f64) -> Matrix3<f64> {
    rot_y(pitch) * rot_x(roll)
}

/// ZYX Euler angles (roll, pitch, yaw) of a rotation matrix body → NED.
pub fn euler_from_rot(r: &Matrix3<f64>) -> (f64, f64, f64) {
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    (roll, pitch, yaw)
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let mut x = (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    if x <= -std::f64::consts::PI {
        x += 2.0 * std::f64::consts::PI;
    }
    x
}

/// Skew-symmetric matrix of `v` (`skew(v) * w == v.cross(&w)`).
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rotation matrix of the rotation vector `w` (Rodrigues).
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let k = skew(w);
    if theta < 1e-9 {
        return Matrix3::identity() + k;
    }
    let a = theta.sin() / theta;
    let b = (1.0 - theta.cos()) / (theta * theta);
    Matrix3::identity() + k * a + k * k * b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip() {
        let r = rot_ned_body(0.1, -0.2, 2.5);
        let (a, b, c) = euler_from_rot(&r);
        assert!((a - 0.1).abs() < 1e-12 && (b + 0.2).abs() < 1e-12 && (c - 2.5).abs() < 1e-12);
    }

    #[test]
    fn pitch_up_tilts_forward_axis_up() {
        // Pitching nose up by 10 degrees: the body x axis points up (negative z in NED).
        let x = rot_ned_body(0.0, 10f64.to_radians(), 0.0) * Vector3::x();
        assert!(x.z < -0.17 && x.z > -0.18);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-12);
    }

    #[test]
    fn exp_matches_axis_rotation() {
        let r = exp_so3(&Vector3::new(0.0, 0.0, 0.7));
        assert!((r - rot_z(0.7)).abs().max() < 1e-12);
    }
}
