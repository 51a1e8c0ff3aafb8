//! The daemon's detector and pose fit (`boatland::vision`) on the simulator's rendered frames
//! (`hil::render`, default realism: water texture and glints, exposure drift, vignetting, read
//! and shot noise, the default lens distortion): heights 0.5–5 m, tilts to 25°. Bounds as in
//! the root crate's `tests/vision_pose.rs` (lateral ≤ 0.5 % of the range, depth ≤ 3 %), with
//! detection at decimation 1, at 1.5 (the daemon's default) up to 4 m (the large tag ≥ 18 px), and at 2 only where the
//! large tag is ≥ 40 px (2 m): decimation 2 loses the board above that in the rendered noise.
//! Measured limit: 5 m with 25° of tilt (the large tag 16 x 14 px) gives no detection.

use boatland::geometry::{rot_x, rot_y, rot_z};
use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::detect::{Detector, DetectorConfig};
use boatland::vision::frame::GrayImage;
use boatland::vision::pose::{estimate_board_pose, PoseOptions};
use boatland_hil::render::{RenderConfig, Renderer, View};
use nalgebra::Vector3;

#[test]
fn rendered_frames_give_board_poses_within_bounds() {
    let layout = BoardLayout::dual();
    let camera = CameraModel::default();
    let renderer = Renderer::new(&RenderConfig::default(), &camera, &layout, 7).unwrap();
    let mut out = GrayImage::new(camera.width_px, camera.height_px);
    let mut worst = (0.0f64, 0.0f64);
    for decimation in [1.0f32, 1.5, 2.0] {
        let mut det = Detector::new(&DetectorConfig { decimation, ..DetectorConfig::default() }).unwrap();
        let mut times = Vec::new();
        for (i, &h) in [0.5, 1.0, 2.0, 3.0, 4.0, 5.0].iter().enumerate() {
            for (k, &tilt) in [0.0f64, 25.0].iter().enumerate() {
                let yaw = 0.5 + 1.7 * (i * 2 + k) as f64;
                let t = tilt.to_radians();
                let r = rot_x(t * yaw.cos()) * rot_y(t * yaw.sin()) * rot_x(std::f64::consts::PI) * rot_z(yaw);
                let p = Vector3::new(0.05 * h, -0.04 * h, h);
                let view = View::board_in_camera(r, p, [1.2, 1.2], 1.25, 0.0);
                renderer.render(&view, (i * 2 + k) as u64, &mut out);
                let (r_true, p_true) = view.board_pose_in_camera();
                let t0 = std::time::Instant::now();
                let tags = det.detect(&out);
                let pose = estimate_board_pose(&layout, &camera, &tags, None, &PoseOptions::default());
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                let large_px = 0.16 / h * camera.fx;
                let pose = match pose {
                    Ok(pose) => pose,
                    Err(e) if decimation > 1.0 && large_px < if decimation <= 1.5 { 18.0 } else { 40.0 } => {
                        println!("decimation {decimation}, h {h} m: no pose ({e}): the large tag is {large_px:.0} px");
                        continue;
                    }
                    // The measured limit: at 5 m and 25° the large tag is 16 x 14 px and
                    // libapriltag no longer finds its quad in the rendered noise.
                    Err(e) if h >= 5.0 && tilt > 0.0 => {
                        println!("decimation {decimation}, h {h} m, tilt {tilt}: no pose ({e}): beyond the detector's reach");
                        continue;
                    }
                    Err(e) => panic!("decimation {decimation}, h {h}, tilt {tilt}: {e} ({} tags)", tags.len()),
                };
                let range = p_true.norm();
                let lat = (pose.position_cam_m - p_true).xy().norm() / range;
                let depth = (pose.position_cam_m.z - p_true.z).abs() / range;
                let _ = r_true;
                println!(
                    "decimation {decimation}, h {h} m, tilt {tilt}: {:?}, lateral {:.3} %, depth {:.3} %, rms {:.2} px",
                    layout.marker_use(pose.tags_mask),
                    lat * 100.0,
                    depth * 100.0,
                    pose.reprojection_rms_px
                );
                assert!(lat < 0.005, "h {h} tilt {tilt}: lateral {:.3} %", lat * 100.0);
                assert!(depth < 0.03, "h {h} tilt {tilt}: depth {:.3} %", depth * 100.0);
                worst = (worst.0.max(lat), worst.1.max(depth));
            }
        }
        times.sort_by(f64::total_cmp);
        println!("decimation {decimation}: detect + pose median {:.2} ms, max {:.2} ms", times[times.len() / 2], times[times.len() - 1]);
    }
    println!("worst lateral {:.3} %, depth {:.3} % of the range", worst.0 * 100.0, worst.1 * 100.0);
}
