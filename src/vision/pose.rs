//! Board pose from tag corners: one planar perspective-n-point fit over every visible corner of
//! the marker board (the large and the small tag jointly when both are seen).
//!
//! The same code runs on the simulator's geometric camera (noisy projected corners) and, later,
//! on real AprilTag detections, so the estimate the controller gets carries real geometric error.
//!
//! Method: undistort the corners with the camera model; a homography from the board plane to
//! the normalized image (DLT with Hartley normalization), decomposed into `[r1 r2 t]`; then
//! Gauss–Newton (Levenberg–Marquardt damped) on the reprojection error over all corners. With a
//! prior pose (the previous frame's) the homography step is skipped when the prior converges.
//!
//! Written by hand rather than through OpenCV's `solvePnP` so that the fast simulator (hundreds
//! of thousands of poses per second) needs no C++ library; the vision issue measures it against
//! OpenCV's IPPE on real detections.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector2, Vector3, Vector6};

use crate::model::board::BoardLayout;
use crate::model::camera::CameraModel;
use crate::geometry::{exp_so3, skew};
use crate::types::BoardObservation;

/// The four corners of one detected tag, in pixels as the camera delivered them (distorted),
/// in the order documented in [`super::board`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagCorners {
    pub id: u32,
    pub corners_px: [Vector2<f64>; 4],
}

/// A fitted board pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardPose {
    /// Rotation taking board-frame vectors to camera-frame vectors.
    pub rotation_cam_board: Matrix3<f64>,
    /// Board origin in the camera frame, metres.
    pub position_cam_m: Vector3<f64>,
    /// Bit i set = `layout.tags[i]` was used.
    pub tags_mask: u32,
    /// RMS reprojection error over the corners used, pixels.
    pub reprojection_rms_px: f64,
    /// Gauss–Newton iterations spent.
    pub iterations: u32,
}

impl BoardPose {
    /// The observation the controller core consumes.
    pub fn observation(&self, capture_time_s: f64, layout: &BoardLayout) -> BoardObservation {
        BoardObservation {
            capture_time_s,
            position_cam_m: self.position_cam_m,
            rotation_cam_board: self.rotation_cam_board,
            markers: layout.marker_use(self.tags_mask),
            reprojection_rms_px: self.reprojection_rms_px,
        }
    }
}

/// Why no pose came out.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("no tag of the board among the detections")]
    NoBoardTags,
    #[error("corners are degenerate (collinear or coincident)")]
    Degenerate,
    #[error("the fitted board lies behind the camera")]
    BehindCamera,
    #[error("reprojection error {rms_px:.2} px exceeds the bound {limit_px:.2} px")]
    ReprojectionTooLarge { rms_px: f64, limit_px: f64 },
}

/// Tunables of the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOptions {
    /// Poses whose RMS reprojection error exceeds this (pixels) are rejected. Default 3 px: six
    /// times the realism floor's corner noise, well below what a wrong decode gives.
    pub max_reprojection_px: f64,
    /// Gauss–Newton iteration limit. Default 10 (it converges in 2–4 from a homography).
    pub max_iterations: u32,
}

impl Default for PoseOptions {
    fn default() -> Self {
        Self { max_reprojection_px: 3.0, max_iterations: 10 }
    }
}

/// Most corners one fit uses (16 tags); further tags of a larger board are ignored.
const MAX_POINTS: usize = 64;

/// Fits the board pose to the detected corners of the board's tags (detections of other ids
/// are ignored). `prior`, when given, seeds the fit (the previous frame's pose).
///
/// # Errors
/// [`PoseError`] when no board tag is among the detections, the corners are degenerate, the
/// fit lies behind the camera or reprojects worse than `opts.max_reprojection_px`.
pub fn estimate_board_pose(
    layout: &BoardLayout,
    camera: &CameraModel,
    detections: &[TagCorners],
    prior: Option<&BoardPose>,
    opts: &PoseOptions,
) -> Result<BoardPose, PoseError> {
    let mut board = [Vector2::zeros(); MAX_POINTS];
    let mut image = [Vector2::zeros(); MAX_POINTS];
    let mut n = 0;
    let mut mask = 0u32;
    for det in detections {
        let Some(i) = layout.index_of(det.id) else { continue };
        if mask & (1 << i) != 0 || n + 4 > MAX_POINTS {
            continue; // a duplicate id (a false decode) or a full buffer
        }
        if det.corners_px.iter().any(|c| !c.x.is_finite() || !c.y.is_finite()) {
            continue;
        }
        mask |= 1 << i;
        for (corner, px) in layout.corners(i).iter().zip(det.corners_px.iter()) {
            board[n] = corner.xy();
            image[n] = camera.undistort(*px);
            n += 1;
        }
    }
    if n == 0 {
        return Err(PoseError::NoBoardTags);
    }
    let (board, image) = (&board[..n], &image[..n]);
    let scale = (camera.fx + camera.fy) / 2.0;

    let mut best: Option<(Matrix3<f64>, Vector3<f64>, f64, u32)> = None;
    if let Some(p) = prior {
        if let Some(fit) = refine(board, image, p.rotation_cam_board, p.position_cam_m, opts.max_iterations) {
            if fit.2 * scale <= opts.max_reprojection_px {
                best = Some(fit);
            }
        }
    }
    if best.is_none() {
        let (r0, t0) = homography_pose(board, image).ok_or(PoseError::Degenerate)?;
        best = refine(board, image, r0, t0, opts.max_iterations);
    }
    let (r, t, rms, iterations) = best.ok_or(PoseError::Degenerate)?;
    if t.z <= 0.0 {
        return Err(PoseError::BehindCamera);
    }
    let rms_px = rms * scale;
    if !(rms_px <= opts.max_reprojection_px) {
        return Err(PoseError::ReprojectionTooLarge { rms_px, limit_px: opts.max_reprojection_px });
    }
    Ok(BoardPose { rotation_cam_board: r, position_cam_m: t, tags_mask: mask, reprojection_rms_px: rms_px, iterations })
}

/// Hartley normalization: translate the centroid to 0 and scale the mean distance to sqrt(2).
fn normalizer(pts: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    if !(d > 1e-12) {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / d;
    Some(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

fn apply(h: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(h[(0, 0)] * p.x + h[(0, 1)] * p.y + h[(0, 2)], h[(1, 0)] * p.x + h[(1, 1)] * p.y + h[(1, 2)])
}

/// Homography board plane → normalized image by DLT with h33 = 1 (valid: the board origin
/// projects to a finite point), decomposed into a rotation and translation.
fn homography_pose(board: &[Vector2<f64>], image: &[Vector2<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if board.len() < 4 {
        return None;
    }
    let tb = normalizer(board)?;
    let ti = normalizer(image)?;
    let mut ata = SMatrix::<f64, 8, 8>::zeros();
    let mut atb = SVector::<f64, 8>::zeros();
    for (b, i) in board.iter().zip(image.iter()) {
        let (x, y) = {
            let p = apply(&tb, b);
            (p.x, p.y)
        };
        let (u, v) = {
            let p = apply(&ti, i);
            (p.x, p.y)
        };
        let r1 = SVector::<f64, 8>::from_column_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        let r2 = SVector::<f64, 8>::from_column_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        ata += r1 * r1.transpose() + r2 * r2.transpose();
        atb += r1 * u + r2 * v;
    }
    let h = ata.cholesky()?.solve(&atb);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    let hm = ti.try_inverse()? * hn * tb;
    let (h1, h2, h3) = (hm.column(0).into_owned(), hm.column(1).into_owned(), hm.column(2).into_owned());
    let mut lambda = 2.0 / (h1.norm() + h2.norm());
    if h3.z * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = h1 * lambda;
    let r2 = h2 * lambda;
    let t = h3 * lambda;
    // Nearest rotation to [r1 r2 r1xr2] (polar decomposition through the SVD).
    let m = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    Some((r, t))
}

/// Gauss–Newton with light Levenberg–Marquardt damping on the normalized-image reprojection
/// error. Returns the pose, the RMS residual (normalized units) and the iterations spent.
fn refine(
    board: &[Vector2<f64>],
    image: &[Vector2<f64>],
    mut r: Matrix3<f64>,
    mut t: Vector3<f64>,
    max_iterations: u32,
) -> Option<(Matrix3<f64>, Vector3<f64>, f64, u32)> {
    let cost = |r: &Matrix3<f64>, t: &Vector3<f64>| -> Option<f64> {
        let mut s = 0.0;
        for (b, i) in board.iter().zip(image.iter()) {
            let p = r * Vector3::new(b.x, b.y, 0.0) + t;
            if p.z <= 1e-9 {
                return None;
            }
            let e = Vector2::new(p.x / p.z - i.x, p.y / p.z - i.y);
            s += e.norm_squared();
        }
        Some(s)
    };
    let mut current = cost(&r, &t)?;
    let mut mu = 1e-6;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jte = Vector6::<f64>::zeros();
        for (b, i) in board.iter().zip(image.iter()) {
            let rx = r * Vector3::new(b.x, b.y, 0.0);
            let p = rx + t;
            let iz = 1.0 / p.z;
            let (u, v) = (p.x * iz, p.y * iz);
            let e = [u - i.x, v - i.y];
            // d(u,v)/dP
            let dp = SMatrix::<f64, 2, 3>::new(iz, 0.0, -u * iz, 0.0, iz, -v * iz);
            // dP/d(omega) = -[R X]x (left perturbation), dP/dt = I
            let dw = dp * (-skew(&rx));
            let mut j = SMatrix::<f64, 2, 6>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&dw);
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&dp);
            jtj += j.transpose() * j;
            jte += j.transpose() * Vector2::new(e[0], e[1]);
        }
        let mut step = None;
        for _ in 0..8 {
            let mut a = jtj;
            for k in 0..6 {
                a[(k, k)] += mu * (1.0 + jtj[(k, k)]);
            }
            let Some(ch) = a.cholesky() else {
                mu *= 10.0;
                continue;
            };
            let delta = -ch.solve(&jte);
            let w = Vector3::new(delta[0], delta[1], delta[2]);
            let r_new = exp_so3(&w) * r;
            let t_new = t + Vector3::new(delta[3], delta[4], delta[5]);
            match cost(&r_new, &t_new) {
                Some(c) if c <= current => {
                    step = Some((r_new, t_new, c, delta.norm()));
                    mu = (mu * 0.1).max(1e-12);
                    break;
                }
                _ => mu *= 10.0,
            }
        }
        let Some((r_new, t_new, c, norm)) = step else { break };
        let gain = current - c;
        r = r_new;
        t = t_new;
        current = c;
        // Converged: the step moves the pose by less than 10 micrometres / microradians, or the
        // cost fell by less than 0.1 % (the remaining change is far below the corner noise).
        if norm < 1e-5 || gain <= 1e-3 * current {
            break;
        }
    }
    // Re-orthonormalize against drift from repeated small rotations (Gram–Schmidt on the
    // columns; the drift after a few exact Rodrigues steps is at rounding level).
    let c0 = r.column(0).normalize();
    let c1 = (r.column(1) - c0 * c0.dot(&r.column(1))).normalize();
    r = Matrix3::from_columns(&[c0, c1, c0.cross(&c1)]);
    Some((r, t, (current / board.len() as f64).sqrt(), iterations))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rot_x, rot_y, rot_z};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Projects the board's tags seen from a camera with the board at `t`, rotated by `r`.
    fn project(layout: &BoardLayout, cam: &CameraModel, r: &Matrix3<f64>, t: &Vector3<f64>) -> Vec<TagCorners> {
        (0..layout.tags.len())
            .map(|i| {
                let c = layout.corners(i);
                TagCorners { id: layout.tags[i].id, corners_px: c.map(|p| cam.project(&(r * p + t)).unwrap()) }
            })
            .collect()
    }

    /// A camera looking down at a board lying on the deck: board z (up) points towards the
    /// camera, i.e. along camera -z.
    fn looking_down(tilt_x: f64, tilt_y: f64, yaw: f64) -> Matrix3<f64> {
        rot_x(tilt_x) * rot_y(tilt_y) * rot_x(std::f64::consts::PI) * rot_z(yaw)
    }

    #[test]
    fn noiseless_corners_recover_truth_to_a_millimetre() {
        let cam = CameraModel::default();
        let layout = BoardLayout::dual();
        let cases = [
            (Vector3::new(0.0, 0.0, 0.5), 0.0, 0.0, 0.0),
            (Vector3::new(0.05, -0.03, 1.0), 0.1, -0.05, 0.7),
            (Vector3::new(-0.2, 0.1, 2.0), -0.2, 0.15, -2.0),
            (Vector3::new(0.4, 0.3, 4.0), 0.3, 0.2, 3.0),
        ];
        for (t, a, b, yaw) in cases {
            let r = looking_down(a, b, yaw);
            let det = project(&layout, &cam, &r, &t);
            let pose = estimate_board_pose(&layout, &cam, &det, None, &PoseOptions::default()).unwrap();
            assert!((pose.position_cam_m - t).norm() < 1e-3, "t {t:?} -> {:?}", pose.position_cam_m);
            assert!((pose.rotation_cam_board - r).abs().max() < 1e-4, "rotation off for {t:?}");
            assert!(pose.reprojection_rms_px < 1e-6);
            assert_eq!(pose.tags_mask, 0b11);
        }
    }

    #[test]
    fn single_small_tag_and_prior_seeded_fit() {
        let cam = CameraModel::default();
        let layout = BoardLayout::dual();
        let r = looking_down(0.05, 0.02, 0.3);
        let t = Vector3::new(0.01, 0.02, 0.25);
        let det: Vec<_> = project(&layout, &cam, &r, &t).into_iter().filter(|d| d.id == 1).collect();
        let first = estimate_board_pose(&layout, &cam, &det, None, &PoseOptions::default()).unwrap();
        assert_eq!(layout.marker_use(first.tags_mask), crate::types::MarkerUse::Small);
        assert!((first.position_cam_m - t).norm() < 1e-3);
        // Seeded with a prior a few centimetres off, it converges to the same pose.
        let mut prior = first;
        prior.position_cam_m += Vector3::new(0.02, -0.01, 0.03);
        let again = estimate_board_pose(&layout, &cam, &det, Some(&prior), &PoseOptions::default()).unwrap();
        assert!((again.position_cam_m - t).norm() < 1e-3);
    }

    #[test]
    fn lateral_error_under_half_pixel_noise_is_small() {
        // 0.5 px corner noise, 16 cm tag at 3 m: the lateral (x, y) position error stays within
        // about 1 % of the range (pinhole: 0.5 px / 502 px * 3 m = 3 mm per corner).
        let cam = CameraModel::default();
        let layout = BoardLayout::single();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let normal = rand_distr::Normal::new(0.0, 0.5).unwrap();
        let r = looking_down(0.05, -0.03, 0.4);
        let t = Vector3::new(0.3, -0.2, 3.0);
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let mut det = project(&layout, &cam, &r, &t);
            for d in &mut det {
                for c in &mut d.corners_px {
                    c.x += rand_distr::Distribution::sample(&normal, &mut rng);
                    c.y += rand_distr::Distribution::sample(&normal, &mut rng);
                }
            }
            let pose = estimate_board_pose(&layout, &cam, &det, None, &PoseOptions::default()).unwrap();
            worst = worst.max((pose.position_cam_m.xy() - t.xy()).norm());
        }
        assert!(worst < 0.03, "worst lateral error {worst}");
    }

    #[test]
    fn rejections() {
        let cam = CameraModel::default();
        let layout = BoardLayout::dual();
        let none: Vec<TagCorners> = vec![TagCorners { id: 99, corners_px: [Vector2::zeros(); 4] }];
        assert_eq!(estimate_board_pose(&layout, &cam, &none, None, &PoseOptions::default()), Err(PoseError::NoBoardTags));
        let collapsed = vec![TagCorners { id: 0, corners_px: [Vector2::new(100.0, 100.0); 4] }];
        assert_eq!(estimate_board_pose(&layout, &cam, &collapsed, None, &PoseOptions::default()), Err(PoseError::Degenerate));
        // A tag whose corners are scrambled does not fit any pose.
        let r = looking_down(0.0, 0.0, 0.0);
        let mut det = project(&layout, &cam, &r, &Vector3::new(0.0, 0.0, 1.0));
        det[0].corners_px.swap(0, 2);
        let err = estimate_board_pose(&layout, &cam, &det, None, &PoseOptions::default()).unwrap_err();
        assert!(matches!(err, PoseError::ReprojectionTooLarge { .. }), "{err:?}");
    }
}
