//! The geometric camera: projects each tag's four corners from the true drone and deck poses
//! through the true camera model (distortion included), adds Gaussian corner noise, keeps the
//! tags a detector would find (wholly inside the image, shortest edge long enough, facing the
//! camera), and drops whole frames at random. No pixels are rendered.
//!
//! Noise and drops use separate streams, so changing the drop probability does not change the
//! noise of the frames that survive.
//!
//! The true camera ([`TrueCamera`]) is the config's calibration perturbed by a seeded error
//! (SPEC's floor: fx, fy ±1 %, principal point ±2 px, mount ±1°), drawn once per world from its
//! own stream: the controller, told the calibration, sees a lens slightly unlike it.

use super::boat::DeckState;
use super::config::CameraConfig;
use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::pose::TagCorners;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The camera as it really is: lens and mount.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueCamera {
    pub model: CameraModel,
    /// Camera → body rotation (the calibrated mount's, times the mount error).
    pub rotation_body_cam: Matrix3<f64>,
    /// Optical centre in the body frame, m (the calibrated offset: the error is rotational).
    pub offset_body: Vector3<f64>,
}

impl TrueCamera {
    /// The calibration in `cfg` exactly (no error).
    pub fn nominal(cfg: &CameraConfig) -> Self {
        Self { model: cfg.model, rotation_body_cam: cfg.mount.rotation_body_cam(), offset_body: cfg.mount.offset() }
    }

    /// The calibration with `cfg.calibration_*` errors drawn from `rng`, each uniform within
    /// its bound: fx and fy (each its own factor), cx and cy, then the mount's roll, pitch and
    /// yaw (a rotation of the camera in its own frame). Always seven draws, so the bounds do
    /// not shift the stream.
    pub fn draw(cfg: &CameraConfig, rng: &mut ChaCha8Rng) -> Self {
        let mut u = || 2.0 * rng.gen::<f64>() - 1.0;
        let f = cfg.calibration_focal_error;
        let pp = cfg.calibration_principal_point_error_px;
        let m = cfg.calibration_mount_error_deg.to_radians();
        let mut model = cfg.model;
        model.fx *= 1.0 + f * u();
        model.fy *= 1.0 + f * u();
        model.cx += pp * u();
        model.cy += pp * u();
        let (rx, ry, rz) = (m * u(), m * u(), m * u());
        let err = boatland::geometry::rot_z(rz) * boatland::geometry::rot_y(ry) * boatland::geometry::rot_x(rx);
        Self { model, rotation_body_cam: cfg.mount.rotation_body_cam() * err, offset_body: cfg.mount.offset() }
    }
}

/// The geometric camera.
#[derive(Debug, Clone)]
pub struct GeometricCamera {
    truth: TrueCamera,
    model: CameraModel,
    rotation_body_cam: Matrix3<f64>,
    offset_body: Vector3<f64>,
    sigma_px: f64,
    drop_probability: f64,
    min_edge_px: f64,
    /// Tag id and its corners in the board frame, in the board module's order.
    tags: Vec<(u32, [Vector3<f64>; 4])>,
    rng_noise: ChaCha8Rng,
    rng_drop: ChaCha8Rng,
}

impl GeometricCamera {
    /// Projects through `truth`; noise, drops and the tag size floor from `cfg`.
    pub fn new(truth: &TrueCamera, cfg: &CameraConfig, layout: &BoardLayout, rng_noise: ChaCha8Rng, rng_drop: ChaCha8Rng) -> GeometricCamera {
        GeometricCamera {
            truth: *truth,
            model: truth.model,
            rotation_body_cam: truth.rotation_body_cam,
            offset_body: truth.offset_body,
            sigma_px: cfg.corner_noise_sigma_px,
            drop_probability: cfg.drop_probability,
            min_edge_px: cfg.min_tag_size_px,
            tags: (0..layout.tags.len()).map(|i| (layout.tags[i].id, layout.corners(i))).collect(),
            rng_noise,
            rng_drop,
        }
    }

    /// The lens and mount it projects with.
    pub fn true_camera(&self) -> &TrueCamera {
        &self.truth
    }

    /// The camera's optical centre in NED and the rotation camera → NED, for the drone at `p`, `r`.
    pub fn pose(&self, p: &Vector3<f64>, r: &Matrix3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        (p + r * self.offset_body, r * self.rotation_body_cam)
    }

    /// One frame from the drone at `p`, `r` over `deck`. Clears `out` and fills it with the
    /// visible tags (board order). Returns false when the frame was dropped (`out` then empty).
    pub fn capture(&mut self, p: &Vector3<f64>, r: &Matrix3<f64>, deck: &DeckState, out: &mut Vec<TagCorners>) -> bool {
        out.clear();
        if self.rng_drop.gen::<f64>() < self.drop_probability {
            return false;
        }
        let (c_ned, r_ned_cam) = self.pose(p, r);
        // Behind the board (camera under the deck plane): nothing to see.
        if deck.to_board(&c_ned).z <= 0.0 {
            return true;
        }
        let r_cam_board = r_ned_cam.tr_mul(&deck.rotation_ned_board);
        let t_cam = r_ned_cam.tr_mul(&(deck.position_ned_m - c_ned));
        'tags: for (id, corners) in &self.tags {
            let mut px = [Vector2::zeros(); 4];
            for (k, c) in corners.iter().enumerate() {
                let Some(q) = self.model.project(&(r_cam_board * c + t_cam)) else { continue 'tags };
                let q = if self.sigma_px > 0.0 {
                    let nx: f64 = self.rng_noise.sample(StandardNormal);
                    let ny: f64 = self.rng_noise.sample(StandardNormal);
                    q + Vector2::new(nx, ny) * self.sigma_px
                } else {
                    q
                };
                if !self.model.contains(&q) {
                    continue 'tags;
                }
                px[k] = q;
            }
            let min_edge2 = (0..4).map(|k| (px[(k + 1) % 4] - px[k]).norm_squared()).fold(f64::INFINITY, f64::min);
            if min_edge2 >= self.min_edge_px * self.min_edge_px {
                out.push(TagCorners { id: *id, corners_px: px });
            }
        }
        true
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

    fn camera(cfg: CameraConfig) -> GeometricCamera {
        GeometricCamera::new(&TrueCamera::nominal(&cfg), &cfg, &BoardLayout::dual(), ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2))
    }

    fn exact() -> CameraConfig {
        CameraConfig { corner_noise_sigma_px: 0.0, drop_probability: 0.0, ..CameraConfig::default() }
    }

    /// The drone straight above the board origin, camera `h` metres above the deck, level.
    fn above(h: f64) -> Vector3<f64> {
        let off = CameraConfig::default().mount.offset_body_m;
        Vector3::new(-off[0], -off[1], -1.25 - h - off[2])
    }

    #[test]
    fn tag_below_projects_to_the_principal_point() {
        let d = deck();
        let mut cam = camera(exact());
        let mut out = Vec::new();
        assert!(cam.capture(&above(1.0), &Matrix3::identity(), &d, &mut out));
        let small = out.iter().find(|t| t.id == 1).expect("small tag seen");
        let centre = small.corners_px.iter().fold(Vector2::zeros(), |a, c| a + c) / 4.0;
        assert!((centre - Vector2::new(320.0, 240.0)).norm() < 1e-6, "{centre:?}");
        // Corner order: board (-,-) first; the board is seen from above with board x = up in the
        // image and board y = left (port).
        let c = &small.corners_px;
        assert!(c[0].y > centre.y && c[0].x > centre.x, "{c:?}");
        assert!(c[1].y < centre.y && c[1].x > centre.x, "{c:?}");
        // Size: 5.5 cm at 1 m with fx 502 is about 27.6 px (a little less at the centre with the
        // barrel distortion).
        let edge = (c[1] - c[0]).norm();
        assert!((edge - 0.055 * 502.3).abs() < 0.5, "{edge}");
        // The large tag lies towards the stern, so lower in the image.
        let large = out.iter().find(|t| t.id == 0).expect("large tag seen");
        assert!(large.corners_px[0].y > c[0].y);
    }

    #[test]
    fn tags_out_of_view_or_too_small_are_filtered() {
        let d = deck();
        let mut cam = camera(exact());
        let mut out = Vec::new();
        // Very low: the large tag overflows the image, the small one stays.
        cam.capture(&above(0.12), &Matrix3::identity(), &d, &mut out);
        assert_eq!(out.iter().map(|t| t.id).collect::<Vec<_>>(), vec![1]);
        // High: the small tag is under 12 px (5.5 cm x 502 / h < 12 for h > 2.3 m).
        cam.capture(&above(3.0), &Matrix3::identity(), &d, &mut out);
        assert_eq!(out.iter().map(|t| t.id).collect::<Vec<_>>(), vec![0]);
        // Far: nothing.
        cam.capture(&above(12.0), &Matrix3::identity(), &d, &mut out);
        assert!(out.is_empty());
        // Off to the side: the board leaves the image.
        cam.capture(&(above(2.0) + Vector3::new(0.0, 2.0, 0.0)), &Matrix3::identity(), &d, &mut out);
        assert!(out.is_empty());
        // Partly out: at 1 m, 0.65 m east puts both tags across the image's left edge; at 0.45 m
        // both are wholly inside.
        cam.capture(&(above(1.0) + Vector3::new(0.0, 0.65, 0.0)), &Matrix3::identity(), &d, &mut out);
        assert!(out.is_empty(), "{out:?}");
        cam.capture(&(above(1.0) + Vector3::new(0.0, 0.45, 0.0)), &Matrix3::identity(), &d, &mut out);
        assert_eq!(out.len(), 2);
        for t in &out {
            assert!(t.corners_px.iter().all(|c| cam.model.contains(c)));
        }
        // Below the deck plane: nothing.
        cam.capture(&Vector3::new(0.0, 0.0, -1.0), &Matrix3::identity(), &d, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn drop_rate_and_corner_noise() {
        let d = deck();
        let mut cam = camera(CameraConfig::default());
        let mut clean = camera(exact());
        let mut truth = Vec::new();
        clean.capture(&above(1.5), &Matrix3::identity(), &d, &mut truth);
        let mut out = Vec::new();
        let (n, mut dropped) = (20_000, 0);
        let (mut s, mut s2, mut m) = (0.0, 0.0, 0usize);
        for _ in 0..n {
            if !cam.capture(&above(1.5), &Matrix3::identity(), &d, &mut out) {
                assert!(out.is_empty());
                dropped += 1;
                continue;
            }
            assert_eq!(out.len(), truth.len());
            for (a, b) in out.iter().zip(&truth) {
                for k in 0..4 {
                    let e = a.corners_px[k] - b.corners_px[k];
                    s += e.x + e.y;
                    s2 += e.x * e.x + e.y * e.y;
                    m += 2;
                }
            }
        }
        let rate = dropped as f64 / n as f64;
        assert!((rate - 0.02).abs() < 0.004, "drop rate {rate}");
        let mean = s / m as f64;
        let sd = (s2 / m as f64).sqrt();
        assert!(mean.abs() < 0.01 && (sd - 0.5).abs() < 0.01, "mean {mean}, sd {sd}");
    }

    #[test]
    fn tilted_drone_sees_the_board_shifted() {
        let d = deck();
        let mut cam = camera(exact());
        let mut out = Vec::new();
        // Rolled right by 5 degrees (right side down): body z, and the optical axis, tilt to the
        // left (west), so the board straight below appears right of the centre.
        cam.capture(&above(1.0), &boatland::geometry::rot_x(5f64.to_radians()), &d, &mut out);
        let small = out.iter().find(|t| t.id == 1).unwrap();
        let cx = small.corners_px.iter().map(|c| c.x).sum::<f64>() / 4.0;
        assert!(cx > 320.0 + 0.08 * 502.0 * 0.9, "{cx}");
    }
}
