//! Vision per frame: libapriltag detection + board pose (the daemon's detect thread) against
//! bare libapriltag detection on the same frames, at decimation 1, 1.5 (the default) and 2.
//!
//! Frames: 24 rendered 640x480 views of the dual board (heights 0.5–4 m, tilts to 25°, the
//! default lens distortion, 2 grey levels of noise). The per-frame figures (median, p99) and
//! the ratio come from an interleaved pass (ours and bare alternate frame by frame, so load
//! from other processes hits both alike); criterion then times one pass over all frames.
//!
//! `cargo bench --bench vision`

use std::time::Instant;

use apriltag_sys as sys;
use boatland::geometry::{rot_x, rot_y, rot_z};
use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::detect::{Detector, DetectorConfig};
use boatland::vision::frame::GrayImage;
use boatland::vision::pose::{estimate_board_pose, BoardPose, PoseOptions};
use boatland::vision::synth::{render_board, Scene};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;

fn frames() -> Vec<GrayImage> {
    let layout = BoardLayout::dual();
    let camera = CameraModel::default();
    (0..24)
        .map(|i| {
            let h = 0.5 + 3.5 * (i as f64 / 23.0);
            let tilt = (i % 3) as f64 * 12.5f64.to_radians();
            let yaw = 0.7 * i as f64;
            let r = rot_x(tilt * yaw.cos()) * rot_y(tilt * yaw.sin()) * rot_x(std::f64::consts::PI) * rot_z(yaw);
            render_board(&Scene::new(layout.clone(), camera).with_pose(r, Vector3::new(0.05 * h, -0.03 * h, h)).with_noise(2.0, i as u64))
        })
        .collect()
}

/// Bare libapriltag: a tag36h11 detector with the same settings, nothing else.
struct Bare {
    td: *mut sys::apriltag_detector_t,
    fam: *mut sys::apriltag_family_t,
}

impl Bare {
    fn new(c: &DetectorConfig) -> Self {
        unsafe {
            let fam = sys::tag36h11_create();
            let td = sys::apriltag_detector_create();
            sys::apriltag_detector_add_family_bits(td, fam, c.max_hamming as i32);
            (*td).quad_decimate = c.decimation;
            (*td).quad_sigma = c.blur_sigma;
            (*td).nthreads = c.threads as i32;
            (*td).refine_edges = c.refine_edges as i32;
            (*td).decode_sharpening = c.sharpening;
            Self { td, fam }
        }
    }

    fn detect(&mut self, img: &GrayImage) -> usize {
        unsafe {
            let mut im = sys::image_u8_t { width: img.width as i32, height: img.height as i32, stride: img.width as i32, buf: img.pixels.as_ptr() as *mut u8 };
            let z = sys::apriltag_detector_detect(self.td, &mut im);
            let n = (*z).size as usize;
            sys::apriltag_detections_destroy(z);
            n
        }
    }
}

impl Drop for Bare {
    fn drop(&mut self) {
        unsafe {
            sys::apriltag_detector_destroy(self.td);
            sys::tag36h11_destroy(self.fam);
        }
    }
}

fn ours(det: &mut Detector, layout: &BoardLayout, camera: &CameraModel, img: &GrayImage, prior: &mut Option<BoardPose>) -> bool {
    let tags = det.detect(img);
    match estimate_board_pose(layout, camera, &tags, prior.as_ref(), &PoseOptions::default()) {
        Ok(p) => {
            *prior = Some(p);
            true
        }
        Err(_) => false,
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let layout = BoardLayout::dual();
    let camera = CameraModel::default();
    for decimation in [1.0f32, 1.5, 2.0] {
        let cfg = DetectorConfig { decimation, ..DetectorConfig::default() };
        let mut det = Detector::new(&cfg).unwrap();
        let mut bare = Bare::new(&cfg);
        let (mut t_ours, mut t_bare) = (Vec::new(), Vec::new());
        let mut poses = 0;
        let mut prior = None;
        for round in 0..10 {
            for f in &frames {
                // Alternate which goes first, so caches and load favour neither.
                let mut run_ours = |t: &mut Vec<f64>| {
                    let t0 = Instant::now();
                    let ok = ours(&mut det, &layout, &camera, f, &mut prior);
                    t.push(t0.elapsed().as_secs_f64() * 1e3);
                    ok
                };
                if round % 2 == 0 {
                    poses += run_ours(&mut t_ours) as usize;
                    let t0 = Instant::now();
                    std::hint::black_box(bare.detect(f));
                    t_bare.push(t0.elapsed().as_secs_f64() * 1e3);
                } else {
                    let t0 = Instant::now();
                    std::hint::black_box(bare.detect(f));
                    t_bare.push(t0.elapsed().as_secs_f64() * 1e3);
                    poses += run_ours(&mut t_ours) as usize;
                }
            }
        }
        let (m_o, p_o) = (quantile(&mut t_ours.clone(), 0.5), quantile(&mut t_ours.clone(), 0.99));
        let (m_b, p_b) = (quantile(&mut t_bare.clone(), 0.5), quantile(&mut t_bare.clone(), 0.99));
        let sum_o: f64 = t_ours.iter().sum();
        let sum_b: f64 = t_bare.iter().sum();
        println!(
            "decimation {decimation}: detect+pose median {m_o:.3} ms p99 {p_o:.3} ms | bare libapriltag median {m_b:.3} ms p99 {p_b:.3} ms | ratio (median) {:.3}, (total) {:.3} | poses {poses}/{}",
            m_o / m_b,
            sum_o / sum_b,
            t_ours.len()
        );
        let mut g = c.benchmark_group(format!("vision/decimation-{decimation}"));
        g.sample_size(10);
        g.bench_function("detect+pose, 24 frames", |b| {
            b.iter(|| {
                let mut prior = None;
                frames.iter().filter(|f| ours(&mut det, &layout, &camera, f, &mut prior)).count()
            })
        });
        g.bench_function("bare libapriltag, 24 frames", |b| b.iter(|| frames.iter().map(|f| bare.detect(f)).sum::<usize>()));
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
