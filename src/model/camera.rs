//! Pinhole camera with Brown–Conrady distortion (the OpenCV / ROS `plumb_bob` model), and the
//! camera's mount on the airframe. Pure: the simulator projects with it, the daemon undistorts
//! detections with it, so both sides share one model.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Intrinsics and distortion, as in a ROS `camera_info` / OpenCV calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    /// Image width, pixels. Default 640.
    pub width_px: u32,
    /// Image height, pixels. Default 480.
    pub height_px: u32,
    /// Focal length along x, pixels. Default 502.3 (65 degrees horizontal field of view at 640 px).
    pub fx: f64,
    /// Focal length along y, pixels (square pixels by default).
    pub fy: f64,
    /// Principal point x, pixels. Default the image centre.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion `[k1, k2, p1, p2, k3]` (OpenCV order). Default a mild barrel distortion of a
    /// cheap webcam lens: `[-0.08, 0.012, 0, 0, 0]`.
    pub distortion: [f64; 5],
}

impl Default for CameraModel {
    fn default() -> Self {
        Self::from_hfov(640, 480, 65f64.to_radians(), [-0.08, 0.012, 0.0, 0.0, 0.0])
    }
}

impl CameraModel {
    /// A camera of `width` x `height` pixels with horizontal field of view `hfov_rad`, square
    /// pixels and the principal point at the centre.
    pub fn from_hfov(width: u32, height: u32, hfov_rad: f64, distortion: [f64; 5]) -> Self {
        let fx = (width as f64 / 2.0) / (hfov_rad / 2.0).tan();
        Self {
            width_px: width,
            height_px: height,
            fx,
            fy: fx,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            distortion,
        }
    }

    /// Applies the lens distortion to normalized image coordinates.
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Projects a camera-frame point to pixels; `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 1e-6 {
            return None;
        }
        let d = self.distort(Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
        Some(Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy))
    }

    /// Pixel → undistorted normalized coordinates (`x/z`, `y/z`), by the fixed-point iteration
    /// OpenCV's `undistortPoints` uses (converges for the mild distortion of webcam lenses).
    pub fn undistort(&self, px: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let d = Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        let mut n = d;
        for _ in 0..8 {
            let (x, y) = (n.x, n.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            n = Vector2::new((d.x - dx) / radial, (d.y - dy) / radial);
        }
        n
    }

    /// True when a pixel lies inside the image.
    pub fn contains(&self, px: &Vector2<f64>) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x <= self.width_px as f64 - 1.0 && px.y <= self.height_px as f64 - 1.0
    }

    /// Checks the model for values no real camera has.
    ///
    /// # Errors
    /// A message naming the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        if self.width_px < 16 || self.height_px < 16 {
            return Err(format!("image size {}x{} is too small (at least 16x16)", self.width_px, self.height_px));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 1.0) {
                return Err(format!("{name} = {v} must be a focal length in pixels > 1"));
            }
        }
        for (name, v, max) in [("cx", self.cx, self.width_px), ("cy", self.cy, self.height_px)] {
            if !(v.is_finite() && v >= 0.0 && v <= max as f64) {
                return Err(format!("{name} = {v} must lie inside the image (0..{max})"));
            }
        }
        if self.distortion.iter().any(|d| !d.is_finite() || d.abs() > 10.0) {
            return Err(format!("distortion {:?} must be finite and within ±10", self.distortion));
        }
        Ok(())
    }
}

/// Where the camera sits on the airframe. It looks straight down with the top of the image
/// towards the nose (yaw 0), so camera x = body y (right), camera y = -body x, camera z = body z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Optical centre in the body frame (FRD), metres. Default `[0.02, 0.0, 0.03]`: 2 cm forward of
    /// and 3 cm below the centre of mass.
    pub offset_body_m: [f64; 3],
    /// Rotation of the camera about the body z axis, degrees. Default 0 (image top = nose).
    pub yaw_deg: f64,
}

impl Default for CameraMount {
    fn default() -> Self {
        Self { offset_body_m: [0.02, 0.0, 0.03], yaw_deg: 0.0 }
    }
}

impl CameraMount {
    /// Rotation taking camera-frame vectors to body-frame vectors.
    pub fn rotation_body_cam(&self) -> Matrix3<f64> {
        let base = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        crate::geometry::rot_z(self.yaw_deg.to_radians()) * base
    }

    pub fn offset(&self) -> Vector3<f64> {
        Vector3::from(self.offset_body_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_fov_is_65_degrees() {
        let c = CameraModel::default();
        let hfov = 2.0 * (320.0 / c.fx).atan();
        assert!((hfov.to_degrees() - 65.0).abs() < 1e-9);
    }

    #[test]
    fn undistort_inverts_distort() {
        let c = CameraModel { distortion: [-0.2, 0.05, 0.001, -0.002, 0.0], ..CameraModel::default() };
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.55, 0.4), (0.6, 0.45)] {
            let p = c.project(&Vector3::new(x, y, 1.0)).unwrap();
            let n = c.undistort(p);
            assert!((n.x - x).abs() < 1e-6 && (n.y - y).abs() < 1e-6, "{x},{y} -> {n:?}");
        }
    }

    #[test]
    fn mount_axes() {
        let r = CameraMount::default().rotation_body_cam();
        // Image right is the drone's right, image down is the drone's tail, optical axis is down.
        assert_eq!(r * Vector3::x(), Vector3::y());
        assert_eq!(r * Vector3::y(), -Vector3::x());
        assert_eq!(r * Vector3::z(), Vector3::z());
    }
}
