//! The daemon's camera path as a process: a frame stream on 127.0.0.1:0 (rendered views of the
//! dual board, the simulator's wire format) → `boatland run` with `[camera] source = "stream"`
//! → detection and pose on the daemon's threads → `status` shows the camera's health. One bad
//! header mid-stream: the daemon counts it, reconnects and goes on. Bounded: the server stops
//! after 15 s, every wait after 20 s.

mod common;

use std::io::Write;
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use boatland::geometry::{rot_x, rot_z};
use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::frame::FrameHeader;
use boatland::vision::synth::{render_board, Scene};
use common::{Daemon, FakeAutopilot};
use nalgebra::Vector3;

/// Serves `frame` at 30 fps to each connection; the 20th frame of the first connection gets a
/// corrupt header. Returns the address.
fn serve(stop: Arc<AtomicBool>) -> std::net::SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let scene = Scene::new(BoardLayout::dual(), CameraModel::default())
        .with_pose(rot_x(std::f64::consts::PI) * rot_z(0.4), Vector3::new(0.1, -0.05, 1.5))
        .with_noise(2.0, 3);
    let image = render_board(&scene);
    std::thread::spawn(move || {
        let t0 = Instant::now();
        let mut seq = 0u32;
        let mut first = true;
        listener.set_nonblocking(false).unwrap();
        while !stop.load(Ordering::Relaxed) && t0.elapsed() < Duration::from_secs(15) {
            let Ok((mut s, _)) = listener.accept() else { continue };
            let mut n = 0;
            while !stop.load(Ordering::Relaxed) && t0.elapsed() < Duration::from_secs(15) {
                // The autopilot's boot clock: 100 s at the start, frames 33 ms apart.
                let mut h = FrameHeader::gray8(image.width, image.height, seq, 100_000_000 + seq as u64 * 33_333).encode();
                if first && n == 20 {
                    h[0..4].copy_from_slice(b"JUNK");
                }
                if s.write_all(&h).and_then(|_| s.write_all(&image.pixels)).is_err() {
                    break;
                }
                seq += 1;
                n += 1;
                std::thread::sleep(Duration::from_millis(33));
            }
            first = false;
        }
    });
    addr
}

/// CPU seconds (user + system) of a process so far, from /proc.
fn cpu_s(pid: u32) -> f64 {
    boatland::daemon::procfs::cpu_seconds(Some(pid)).unwrap_or(0.0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn stream_frames_become_board_poses_in_the_status() {
    let stop = Arc::new(AtomicBool::new(false));
    let addr = serve(Arc::clone(&stop));
    let fake = FakeAutopilot::start().await;
    let extra = format!("\n[camera]\nsource = \"stream\"\nstream_address = \"{addr}\"\n");
    let mut d = Daemon::start("camera", &format!("udpout:{}", fake.addr), &extra);
    let s = d.wait_status("camera poses after the bad header", |s| s["camera"]["poses"].as_u64().unwrap_or(0) >= 40);
    let c = &s["camera"];
    assert_eq!(c["state"], "streaming", "{c}");
    assert_eq!(c["last_tags"], serde_json::json!([0, 1]), "{c}");
    assert!(c["last_reprojection_px"].as_f64().unwrap() < 1.0, "{c}");
    assert!(c["source_errors"].as_u64().unwrap() >= 1, "the corrupt header was not counted: {c}");
    assert!(c["last_error"].as_str().unwrap().contains("bad magic"), "{c}");
    assert!(c["source"].as_str().unwrap().contains(&addr.to_string()), "{c}");
    // The daemon's CPU at the stream's rate (detection + pose + the control loop), printed.
    let pid = d.child.id();
    let (c0, t0) = (cpu_s(pid), Instant::now());
    std::thread::sleep(Duration::from_secs(2));
    let cpu = (cpu_s(pid) - c0) / t0.elapsed().as_secs_f64();
    let s = d.request(r#"{"cmd":"status"}"#);
    let fps = s["status"]["camera"]["frames_per_s"].as_f64().unwrap();
    eprintln!("daemon CPU at {fps:.1} frames/s: {:.1} % of one core", cpu * 100.0);
    // Frames keep flowing (the server sends 30 fps; a loaded machine delivers fewer, so only
    // a stalled stream fails). CPU is printed, not asserted: speed belongs in the benchmarks.
    assert!(fps > 3.0, "{fps} frames/s");
    // The text status shows the camera line.
    let (code, out, _) = d.cli(&["status"]);
    assert_eq!(code, 0);
    assert!(out.contains("camera    streaming frame stream tcp"), "{out}");
    stop.store(true, Ordering::Relaxed);
    let st = d.terminate();
    assert!(st.success(), "{st:?}: {}", d.log());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_dead_camera_stops_the_mission_with_its_reason() {
    let stop = Arc::new(AtomicBool::new(false));
    let addr = serve(Arc::clone(&stop));
    let fake = FakeAutopilot::start().await;
    let extra = format!("\n[camera]\nsource = \"stream\"\nstream_address = \"{addr}\"\ndead_timeout_s = 1.0\n");
    let d = Arc::new(Daemon::start("camdead", &format!("udpout:{}", fake.addr), &extra));
    d.wait_status("camera poses", |s| s["camera"]["poses"].as_u64().unwrap_or(0) >= 5 && s["link"]["status"] == "up");
    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff"]).0, 0);
    d.wait_status("in air", |s| s["landed_state"] == "in_air");
    let d2 = Arc::clone(&d);
    let (code, out, err) = tokio::task::spawn_blocking(move || d2.cli(&["land"])).await.unwrap();
    assert_eq!(code, 0, "{out}{err}");
    let s = d.wait_status("flying on the camera", |s| s["offboard"] == "engaged");
    assert!(s["last_error"].is_null(), "{s}");
    // The stream dies: the mission stops with the reason, and the vehicle is handed to Hold.
    stop.store(true, Ordering::Relaxed);
    let s = d.wait_status("aborted", |s| s["phase"] == "abort" && s["offboard"] == "off");
    let why = s["last_error"].as_str().unwrap_or_default();
    assert!(why.starts_with("camera: no frame for") && why.contains("camera.dead_timeout_s"), "{s}");
    assert_eq!(s["mode"], "AUTO.LOITER", "{s}");
}
