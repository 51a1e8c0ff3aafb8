//! The rendered fixtures of `tests/fixtures/render/` (made by `scripts/make-render-fixtures.sh`):
//! each re-renders bit for bit from its JSON (the renderer is deterministic and the fixtures
//! are current), and the daemon's detector + board pose recover the true pose from it.
//!
//! Bounds, as a fraction of the camera-to-board range:
//! - clean frames at 0.25–5 m: 1 % (the example bound). At 5 m the large tag is 16 px
//!   across and a 0.3 px corner error moves the depth by ~1 % on one tag; we measured
//!   0.01–0.7 %.
//! - hard frames (25° tilt; 1.2 cm of motion blur, 6 px, as 1.2 m/s over a 10 ms exposure;
//!   glare; a tag cut by the image edge; under-exposed): 2 %, twice the clean bound for edges
//!   the detector finds less sharply (measured 0.07–0.43 %).
//!
//! Which tags are used is checked too: a tag cut by the image edge is never reported, the
//! small tag carries the estimate when the large one has left the view, and every tag wholly
//! in view and at least 20 px across is found on the clean frames.

use std::path::{Path, PathBuf};

use boatland::vision::detect::{Detector, DetectorConfig};
use boatland::vision::pose::{estimate_board_pose, PoseOptions};
use boatland_hil::render::shot::{self, ShotTruth};

fn fixtures() -> Vec<(String, PathBuf)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/render");
    let mut v: Vec<(String, PathBuf)> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "json").then(|| (p.file_stem().unwrap().to_string_lossy().to_string(), p))
        })
        .collect();
    v.sort();
    v
}

fn load(json: &Path) -> (ShotTruth, boatland::vision::frame::GrayImage) {
    let truth: ShotTruth = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let img = shot::read_pgm(&json.with_extension("pgm")).unwrap();
    (truth, img)
}

#[test]
fn fixtures_re_render_bit_for_bit() {
    let all = fixtures();
    assert!(all.len() >= 10, "{} fixtures", all.len());
    for (name, json) in &all {
        let (truth, img) = load(json);
        let (again, t2) = shot::render(&truth.spec, &truth.render, &truth.camera, &truth.board).unwrap();
        assert_eq!(again.pixels.len(), img.pixels.len(), "{name}");
        let differ = again.pixels.iter().zip(&img.pixels).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{name}: {differ} pixels differ from the fixture (regenerate with scripts/make-render-fixtures.sh?)");
        // The JSON's decimal floats read back to within an ulp.
        assert!((t2.position() - truth.position()).norm() < 1e-12, "{name}");
    }
}

#[test]
fn detector_and_pose_recover_the_true_pose() {
    // Full resolution: at the default decimation 2 the large tag at 5 m (16 px) is 8 px wide
    // when the quads are searched, below what libapriltag finds.
    let mut detector = Detector::new(&DetectorConfig { decimation: 1.0, ..DetectorConfig::default() }).unwrap();
    let hard = ["tilt25", "blur", "glare", "partial", "dark"];
    let mut report = Vec::new();
    for (name, json) in fixtures() {
        let (truth, img) = load(&json);
        let dets = detector.detect(&img);
        let mut ids: Vec<u32> = dets.iter().map(|d| d.id).collect();
        ids.sort();
        for t in &truth.tags {
            if !t.in_view {
                assert!(!ids.contains(&t.id), "{name}: tag {} is cut by the image edge but was reported", t.id);
            } else if !hard.contains(&name.as_str()) && t.min_edge_px >= 20.0 {
                assert!(ids.contains(&t.id), "{name}: tag {} ({:.0} px) in view but not found ({ids:?})", t.id, t.min_edge_px);
            }
        }
        let pose = estimate_board_pose(&truth.board, &truth.camera, &dets, None, &PoseOptions::default())
            .unwrap_or_else(|e| panic!("{name}: no pose ({e}); detections {ids:?}"));
        let err = (pose.position_cam_m - truth.position()).norm();
        let rel = err / truth.range_m;
        let bound = if hard.contains(&name.as_str()) { 0.02 } else { 0.01 };
        let rot_err = ((pose.rotation_cam_board.transpose() * truth.rotation()).trace() - 1.0).clamp(-2.0, 2.0) / 2.0;
        let rot_deg = rot_err.acos().to_degrees();
        report.push(format!("{name}: tags {ids:?}, position {:.1} mm ({:.2} % of {:.2} m), rotation {rot_deg:.2}°, rms {:.2} px", err * 1e3, rel * 100.0, truth.range_m, pose.reprojection_rms_px));
        assert!(rel <= bound, "{name}: position error {:.1} mm = {:.2} % of the range (bound {} %)", err * 1e3, rel * 100.0, bound * 100.0);
        if name == "h0.25" || name == "partial" {
            // The large tag has left the view: the small one carries the estimate alone.
            assert_eq!(ids, vec![1], "{name}");
        }
    }
    eprintln!("{}", report.join("\n"));
}
