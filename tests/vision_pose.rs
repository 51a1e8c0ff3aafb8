//! Board pose from rendered frames, end to end through libapriltag: heights 0.3–5 m, tilts up to
//! 25°, the default camera's lens distortion, 2 grey levels of sensor noise. Compares the three
//! pose methods on the same detections (printed with `--nocapture`):
//! - ours (`vision::pose`: undistorted corners, homography + Gauss–Newton over all corners),
//! - OpenCV `solvePnP` IPPE over all corners (distortion passed to OpenCV),
//! - libapriltag's `estimate_tag_pose` of the largest tag seen (pinhole only: it knows no
//!   distortion).
//!
//! Bounds on ours (asserted), from the geometry: a corner located to σ ≈ 0.2 px (measured in
//! `detect.rs`) moves the lateral position by about σ/f × range = 0.04 % of the range per
//! corner, so lateral error ≤ 0.5 % of the range leaves a factor of ten; the depth comes from
//! the tag's apparent size, d(range)/range ≈ σ/size_px, which is 1.5 % for the large tag at 5 m
//! (16 px across): depth error ≤ 3 % of the range, and ≤ 1 % in position overall below 3 m.

use boatland::geometry::{rot_x, rot_y, rot_z};
use boatland::types::MarkerUse;
use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::detect::{Detector, DetectorConfig};
use boatland::vision::pnp_cv::{board_pose_from_library, board_pose_opencv, CvMethod};
use boatland::vision::pose::{estimate_board_pose, PoseOptions};
use boatland::vision::synth::{render_board, Scene};
use nalgebra::{Matrix3, Vector3};

struct Case {
    height_m: f64,
    tilt_deg: f64,
    yaw: f64,
    offset: (f64, f64),
}

fn rot_err_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn rendered_board_poses_within_bounds_and_methods_compared() {
    let layout = BoardLayout::dual();
    let camera = CameraModel::default(); // with its barrel distortion
    let mut detector = Detector::new(&DetectorConfig { decimation: 1.0, ..DetectorConfig::default() }).unwrap();
    let mut cases = Vec::new();
    for &h in &[0.3, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0] {
        for (k, &tilt) in [0.0, 12.0, 25.0].iter().enumerate() {
            // Low down, turn the board so the large tag runs out of the short side of the view.
            let yaw = if h < 0.4 { std::f64::consts::FRAC_PI_2 + 0.1 * k as f64 } else { 0.4 + 1.3 * k as f64 };
            cases.push(Case { height_m: h, tilt_deg: tilt, yaw, offset: (0.06 * h, -0.04 * h) });
        }
    }
    println!("  h m  tilt  markers   ours: pos %  lat %  rot deg  rms px | IPPE: pos %  rot deg | apriltag: pos %  rot deg");
    let (mut sum_ours, mut sum_ippe, mut sum_lib, mut n_lib) = (0.0, 0.0, 0.0, 0);
    for (i, c) in cases.iter().enumerate() {
        let t = c.tilt_deg.to_radians();
        let r = rot_x(t * c.yaw.cos()) * rot_y(t * c.yaw.sin()) * rot_x(std::f64::consts::PI) * rot_z(c.yaw);
        let p = Vector3::new(c.offset.0, c.offset.1, c.height_m);
        let img = render_board(&Scene::new(layout.clone(), camera).with_pose(r, p).with_noise(2.0, i as u64));
        let tags = detector.detect(&img);
        let range = p.norm();
        let ours = estimate_board_pose(&layout, &camera, &tags, None, &PoseOptions::default())
            .unwrap_or_else(|e| panic!("h {} tilt {}: {e} ({} tags)", c.height_m, c.tilt_deg, tags.len()));
        let err = (ours.position_cam_m - p).norm() / range;
        let lat = (ours.position_cam_m - p).xy().norm() / range;
        let depth = (ours.position_cam_m.z - p.z).abs() / range;
        let rot = rot_err_deg(&ours.rotation_cam_board, &r);
        let markers = layout.marker_use(ours.tags_mask);
        let (cv_r, cv_t) = board_pose_opencv(&layout, &camera, &tags, CvMethod::Ippe).expect("OpenCV IPPE");
        let cv_err = (cv_t - p).norm() / range;
        let lib = detector.detect_library_poses(&img, &|id| layout.index_of(id).map(|k| layout.tags[k].size_m), camera.fx, camera.fy, camera.cx, camera.cy);
        let lib_pose = board_pose_from_library(&layout, &lib);
        let lib_txt = match lib_pose {
            Some((lr, lt)) => {
                let e = (lt - p).norm() / range;
                sum_lib += e;
                n_lib += 1;
                format!("{:6.2}  {:6.2}", e * 100.0, rot_err_deg(&lr, &r))
            }
            None => "   -       -".into(),
        };
        println!(
            "{:5.1} {:5.0}  {:8}  {:9.3}  {:5.3}  {:7.2}  {:6.2} | {:9.3}  {:7.2} | {lib_txt}",
            c.height_m,
            c.tilt_deg,
            format!("{markers:?}"),
            err * 100.0,
            lat * 100.0,
            rot,
            ours.reprojection_rms_px,
            cv_err * 100.0,
            rot_err_deg(&cv_r, &r)
        );
        sum_ours += err;
        sum_ippe += cv_err;
        assert!(lat < 0.005, "h {} tilt {}: lateral error {:.3} % of the range", c.height_m, c.tilt_deg, lat * 100.0);
        assert!(depth < 0.03, "h {} tilt {}: depth error {:.3} % of the range", c.height_m, c.tilt_deg, depth * 100.0);
        if c.height_m <= 3.0 {
            assert!(err < 0.01, "h {} tilt {}: position error {:.3} % of the range", c.height_m, c.tilt_deg, err * 100.0);
        }
        assert!(ours.reprojection_rms_px < 1.0, "rms {}", ours.reprojection_rms_px);
        // The small tag carries the estimate once the large one leaves the view.
        if c.height_m < 0.4 {
            assert_eq!(markers, MarkerUse::Small, "h {}", c.height_m);
        }
        if (0.5..=2.0).contains(&c.height_m) {
            assert_eq!(markers, MarkerUse::Both, "h {}", c.height_m);
        }
    }
    let n = cases.len() as f64;
    println!(
        "mean position error, % of range: ours {:.3}, OpenCV IPPE {:.3}, libapriltag (largest tag, {n_lib} frames) {:.3}",
        sum_ours / n * 100.0,
        sum_ippe / n * 100.0,
        if n_lib > 0 { sum_lib / n_lib as f64 * 100.0 } else { f64::NAN }
    );
    // Ours is the daemon's: as good as OpenCV's over the same corners (both minimise the same
    // reprojection error), and better than one tag's pose without distortion.
    assert!(sum_ours <= sum_ippe * 1.1, "ours {sum_ours} vs IPPE {sum_ippe}");
}
