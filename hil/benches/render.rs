//! Renderer benchmark: 640x480 frames of the dual marker board over the water, with the
//! default (noisy, vignetted, glinting) settings, at 0.5 m, 2 m and 5 m, on all cores (rayon)
//! and on one thread. Criterion prints the medians; a table of frames per second follows.
//!
//! `cargo bench -p boatland-hil --bench render`

use std::time::Instant;

use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::frame::GrayImage;
use boatland_hil::render::{RenderConfig, Renderer, View};
use criterion::{criterion_group, Criterion};
use nalgebra::{Matrix3, Vector3};

fn looking_down(tilt: f64) -> Matrix3<f64> {
    boatland::geometry::rot_x(tilt) * boatland::geometry::rot_x(std::f64::consts::PI)
}

fn views() -> Vec<(&'static str, View)> {
    [("0.5m", 0.5, 0.0), ("2m_tilt10", 2.0, 10f64.to_radians()), ("5m", 5.0, 0.0)]
        .into_iter()
        .map(|(name, h, tilt)| (name, View::board_in_camera(looking_down(tilt), Vector3::new(0.05, 0.03, h), [1.2, 1.2], 1.25, 1.0)))
        .collect()
}

fn bench(c: &mut Criterion) {
    let r = Renderer::new(&RenderConfig::default(), &CameraModel::default(), &BoardLayout::dual(), 1).unwrap();
    let mut img = GrayImage::new(640, 480);
    let mut frame = 0u64;
    for (name, v) in views() {
        c.bench_function(&format!("render_640x480_{name}"), |b| {
            b.iter(|| {
                frame += 1;
                r.render(&v, frame, &mut img)
            })
        });
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (name, v) = views().remove(1);
    c.bench_function(&format!("render_640x480_{name}_1thread"), |b| {
        b.iter(|| {
            frame += 1;
            pool.install(|| r.render(&v, frame, &mut img))
        })
    });
}

fn table() {
    let r = Renderer::new(&RenderConfig::default(), &CameraModel::default(), &BoardLayout::dual(), 1).unwrap();
    let mut img = GrayImage::new(640, 480);
    println!("\nrenderer, 640x480, {} threads: frames per second (median of 9 runs of 50 frames)", rayon::current_num_threads());
    for (name, v) in views() {
        let mut fps: Vec<f64> = (0..9)
            .map(|k| {
                let t = Instant::now();
                for f in 0..50 {
                    r.render(&v, k * 100 + f, &mut img);
                }
                50.0 / t.elapsed().as_secs_f64()
            })
            .collect();
        fps.sort_by(f64::total_cmp);
        println!("  {name:<12} {:>7.0} fps", fps[4]);
    }
}

criterion_group!(benches, bench);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    table();
}
