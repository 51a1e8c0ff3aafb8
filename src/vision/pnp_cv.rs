//! The board pose through OpenCV's `solvePnP`, and through libapriltag's per-tag
//! `estimate_tag_pose`: the two alternatives [`super::pose::estimate_board_pose`] was measured
//! against (`tests/vision_pose.rs`, `benches/vision.rs`). Not on the daemon's path.

use nalgebra::{Matrix3, Vector3};

use crate::model::board::BoardLayout;
use crate::model::camera::CameraModel;
use super::detect::LibraryTagPose;
use super::pose::TagCorners;

/// OpenCV's PnP flavours compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CvMethod {
    /// `SOLVEPNP_IPPE`: the analytic planar solution (Collins & Bartoli), any ≥ 4 coplanar points.
    Ippe,
    /// `SOLVEPNP_ITERATIVE`: DLT/homography start, then Levenberg–Marquardt (OpenCV's default).
    Iterative,
}

/// The board pose `(R_cam_board, t_cam)` from every corner of the board's tags, by OpenCV with
/// the camera's distortion (OpenCV undistorts the points itself). `None` if no board tag is
/// among the detections or OpenCV fails.
pub fn board_pose_opencv(layout: &BoardLayout, camera: &CameraModel, detections: &[TagCorners], method: CvMethod) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    use opencv::core::{Mat, MatTraitConst, Point2d, Point3d, Vector, CV_64F};
    let mut obj = Vector::<Point3d>::new();
    let mut img = Vector::<Point2d>::new();
    let mut seen = 0u32;
    for d in detections {
        let Some(i) = layout.index_of(d.id) else { continue };
        if seen & (1 << i) != 0 {
            continue;
        }
        seen |= 1 << i;
        for (c, p) in layout.corners(i).iter().zip(d.corners_px.iter()) {
            obj.push(Point3d::new(c.x, c.y, 0.0));
            img.push(Point2d::new(p.x, p.y));
        }
    }
    if obj.is_empty() {
        return None;
    }
    let k = Mat::from_slice_2d(&[[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]]).ok()?;
    let dist = Mat::from_slice(&camera.distortion).ok()?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let flags = match method {
        CvMethod::Ippe => opencv::calib3d::SOLVEPNP_IPPE,
        CvMethod::Iterative => opencv::calib3d::SOLVEPNP_ITERATIVE,
    };
    if !opencv::calib3d::solve_pnp(&obj, &img, &k, &dist, &mut rvec, &mut tvec, false, flags).ok()? {
        return None;
    }
    let mut rm = Mat::default();
    opencv::calib3d::rodrigues_def(&rvec, &mut rm).ok()?;
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            r[(i, j)] = *rm.at_2d::<f64>(i as i32, j as i32).ok()?;
        }
    }
    let tvec = if tvec.typ() == CV_64F { tvec } else { return None };
    let t = Vector3::new(*tvec.at::<f64>(0).ok()?, *tvec.at::<f64>(1).ok()?, *tvec.at::<f64>(2).ok()?);
    Some((r, t))
}

/// The board pose from libapriltag's pose of the largest board tag seen: its tag frame (x
/// right, y down in the code image, z into the tag) is the board's turned 180° about x, and
/// the board origin sits at minus the tag's centre.
pub fn board_pose_from_library(layout: &BoardLayout, poses: &[LibraryTagPose]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let best = poses.iter().filter_map(|p| layout.index_of(p.id).map(|i| (i, p))).max_by(|a, b| layout.tags[a.0].size_m.total_cmp(&layout.tags[b.0].size_m))?;
    let (i, p) = best;
    let flip = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r = p.rotation_cam_tag * flip;
    let c = layout.tags[i].center_m;
    let t = p.position_cam_m - r * Vector3::new(c[0], c[1], 0.0);
    Some((r, t))
}
