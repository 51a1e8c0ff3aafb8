//! The vision pipeline: frame source → detection → board pose, on two threads of its own, so
//! that neither the control loop nor the async runtime ever waits on a camera.
//!
//! ```text
//!  capture thread: FrameSource::next_frame ─ capture time → daemon clock ─▶ latest-wins slot
//!  detect thread:  slot ─▶ Detector::detect ─▶ estimate_board_pose ─▶ sink(BoardDetection)
//!  both ─▶ CameraHealth (Arc<Mutex>): frames/s, detections, last reprojection error, errors
//! ```
//! - **Latest wins**: the capture thread keeps draining the source (a TCP stream or V4L2 queue
//!   that is not drained turns into latency); a frame that arrives while the detector is busy
//!   replaces the waiting one (counted as skipped). The detector always works on the newest.
//! - **Capture time**: mapped to the daemon's clock on arrival, by the source's
//!   [`CaptureClock`]: the frame stream's autopilot time through [`ClockSync`], V4L2's
//!   `CLOCK_MONOTONIC` by its age, replayed files by arrival. The observation carries it, not
//!   the time detection finished, so the estimator compensates the whole latency.
//! - **Pose**: one fit over all visible corners of the board ([`estimate_board_pose`]), seeded
//!   with the previous pose when it is recent; poses over the reprojection bound are rejected
//!   and counted.
//! - **Stop**: [`Pipeline::stop`] (or drop) sets a flag both threads poll at least every 0.1 s.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::model::board::BoardLayout;
use crate::model::camera::CameraModel;
use super::detect::{Detector, DetectorConfig};
use super::frame::Frame;
use super::pose::{estimate_board_pose, BoardPose, PoseOptions};
use super::source::{monotonic_now_s, CaptureClock, FrameSource, SourceError};
use crate::clock::ClockSync;
use crate::types::BoardObservation;

/// What the pipeline needs besides its source.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    pub layout: BoardLayout,
    pub camera: CameraModel,
    pub detector: DetectorConfig,
    pub pose: PoseOptions,
    /// The autopilot boot clock's fit (offset and skew) as the telemetry measures it, for sources stamped on
    /// that clock (the simulator's stream): used once known, the pipeline's own `ClockSync`
    /// only before (see [`crate::clock::SharedClock`]: the frames' constant latency
    /// would otherwise be taken for the offset and every frame stamped at its arrival).
    pub boot_offset: Option<crate::clock::SharedClock>,
}

/// One board pose out of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardDetection {
    /// The observation for the controller core (capture time on the daemon's clock).
    pub observation: BoardObservation,
    /// Ids of the tags the pose was fitted to.
    pub tags: Vec<u32>,
    /// The camera's frame counter.
    pub sequence: u32,
    /// Capture to pose, s (latency as the daemon sees it).
    pub latency_s: f64,
}

/// The camera's health, for `status`.
#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct CameraHealth {
    /// The source (`frame stream tcp 127.0.0.1:5600`, `v4l2 /dev/video0 ...`).
    pub source: String,
    /// `starting`, `streaming`, `no frames` (nothing for 1 s), `stopped`, `failed`.
    pub state: &'static str,
    /// Frames received and processed per second, over the last second.
    pub frames_per_s: f64,
    /// Board poses delivered per second, over the last second.
    pub poses_per_s: f64,
    pub frames: u64,
    /// Frames replaced in the latest-wins slot before the detector took them.
    pub frames_skipped: u64,
    /// Frames the detector processed.
    pub frames_processed: u64,
    /// Board poses delivered.
    pub poses: u64,
    /// Poses rejected (reprojection over the bound, degenerate, behind the camera).
    pub poses_rejected: u64,
    /// RMS reprojection error of the last fitted pose (delivered or rejected), pixels.
    pub last_reprojection_px: Option<f64>,
    /// Tags of the last delivered pose.
    pub last_tags: Vec<u32>,
    /// Detection + pose time of the last frame, ms.
    pub last_process_ms: Option<f64>,
    /// Capture-to-pose latency of the last pose, ms.
    pub last_latency_ms: Option<f64>,
    /// Source errors (bad frames, reconnects) so far, and the last one.
    pub source_errors: u64,
    pub last_error: Option<String>,
}

struct Slot {
    frame: Mutex<Option<Frame>>,
    ready: Condvar,
}

/// The running pipeline (see the module doc).
pub struct Pipeline {
    stop: Arc<AtomicBool>,
    health: Arc<Mutex<CameraHealth>>,
    threads: Vec<JoinHandle<()>>,
}

/// Maps source capture times to the daemon's clock.
struct TimeMapper {
    clock: CaptureClock,
    sync: ClockSync,
    boot_offset: Option<crate::clock::SharedClock>,
    epoch: Instant,
}

impl TimeMapper {
    fn map(&mut self, source_time_s: f64) -> f64 {
        let now = self.epoch.elapsed().as_secs_f64();
        match self.clock {
            CaptureClock::AutopilotBoot => {
                let own = self.sync.capture_time_boot_s(source_time_s, now);
                match self.boot_offset.as_ref().and_then(|o| o.get()) {
                    Some(model) => crate::clock::map_with(Some(&model), source_time_s, now),
                    None => own,
                }
            }
            CaptureClock::Monotonic => {
                let age = (monotonic_now_s() - source_time_s).clamp(0.0, 10.0);
                now - age
            }
            CaptureClock::Arrival => now,
        }
    }
}

impl Pipeline {
    /// Starts the two threads. `stop` is shared with the source (so a blocked read returns);
    /// `epoch` is the daemon clock's zero; `sink` gets every delivered pose, on the detect
    /// thread (it must not block: a `try_send`).
    ///
    /// # Errors
    /// The detector cannot be made from `config.detector`.
    pub fn spawn(
        mut source: Box<dyn FrameSource>,
        config: PipelineConfig,
        stop: Arc<AtomicBool>,
        epoch: Instant,
        mut sink: impl FnMut(BoardDetection) + Send + 'static,
    ) -> Result<Pipeline, super::detect::DetectError> {
        let mut detector = Detector::new(&config.detector)?;
        let health = Arc::new(Mutex::new(CameraHealth { source: source.describe(), state: "starting", ..CameraHealth::default() }));
        let slot = Arc::new(Slot { frame: Mutex::new(None), ready: Condvar::new() });

        let capture = {
            let (stop, health, slot) = (Arc::clone(&stop), Arc::clone(&health), Arc::clone(&slot));
            let mut times = TimeMapper { clock: source.clock(), sync: ClockSync::new(), boot_offset: config.boot_offset.clone(), epoch };
            std::thread::Builder::new()
                .name("vision-capture".into())
                .spawn(move || {
                    let mut last_logged: Option<Instant> = None;
                    while !stop.load(Ordering::Relaxed) {
                        match source.next_frame() {
                            Ok(mut f) => {
                                f.capture_time_s = times.map(f.capture_time_s);
                                let mut s = slot.frame.lock().unwrap_or_else(|e| e.into_inner());
                                let skipped = s.replace(f).is_some();
                                drop(s);
                                slot.ready.notify_one();
                                let mut h = health.lock().unwrap_or_else(|e| e.into_inner());
                                h.frames += 1;
                                h.frames_skipped += skipped as u64;
                            }
                            Err(SourceError::Stopped) => break,
                            Err(e) => {
                                let fatal = matches!(e, SourceError::Fatal(_) | SourceError::End);
                                // One log line per 5 s at most: a reconnecting stream retries twice a second.
                                if fatal || last_logged.is_none_or(|t| t.elapsed() > Duration::from_secs(5)) {
                                    tracing::warn!("camera: {e}");
                                    last_logged = Some(Instant::now());
                                }
                                let mut h = health.lock().unwrap_or_else(|e| e.into_inner());
                                h.source_errors += 1;
                                h.last_error = Some(e.to_string());
                                if fatal {
                                    h.state = if matches!(e, SourceError::End) { "stopped" } else { "failed" };
                                    break;
                                }
                            }
                        }
                    }
                    slot.ready.notify_all();
                })
                .expect("spawn a thread")
        };

        let detect = {
            let (stop, health) = (Arc::clone(&stop), Arc::clone(&health));
            std::thread::Builder::new()
                .name("vision-detect".into())
                .spawn(move || {
                    let mut prior: Option<(BoardPose, f64)> = None;
                    let mut window = (Instant::now(), 0u64, 0u64);
                    let mut last_frame = Instant::now();
                    while !stop.load(Ordering::Relaxed) {
                        let frame = {
                            let mut s = slot.frame.lock().unwrap_or_else(|e| e.into_inner());
                            if s.is_none() {
                                s = slot.ready.wait_timeout(s, Duration::from_millis(100)).unwrap_or_else(|e| e.into_inner()).0;
                            }
                            s.take()
                        };
                        // Rates over the last second.
                        if window.0.elapsed() >= Duration::from_secs(1) {
                            let dt = window.0.elapsed().as_secs_f64();
                            let mut h = health.lock().unwrap_or_else(|e| e.into_inner());
                            h.frames_per_s = window.1 as f64 / dt;
                            h.poses_per_s = window.2 as f64 / dt;
                            if h.state == "streaming" && last_frame.elapsed() > Duration::from_secs(1) {
                                h.state = "no frames";
                            }
                            window = (Instant::now(), 0, 0);
                        }
                        let Some(frame) = frame else { continue };
                        last_frame = Instant::now();
                        window.1 += 1;
                        let t0 = Instant::now();
                        let tags = detector.detect(&frame.image);
                        let seed = prior.as_ref().filter(|(_, t)| frame.capture_time_s - t < 0.5).map(|(p, _)| p);
                        let fit = if tags.is_empty() { None } else { Some(estimate_board_pose(&config.layout, &config.camera, &tags, seed, &config.pose)) };
                        let process_ms = t0.elapsed().as_secs_f64() * 1e3;
                        let mut h = health.lock().unwrap_or_else(|e| e.into_inner());
                        h.frames_processed += 1;
                        h.last_process_ms = Some(process_ms);
                        if matches!(h.state, "starting" | "no frames") {
                            h.state = "streaming";
                        }
                        match fit {
                            Some(Ok(pose)) => {
                                let obs = pose.observation(frame.capture_time_s, &config.layout);
                                let used: Vec<u32> = config.layout.tags.iter().enumerate().filter(|(i, _)| pose.tags_mask & (1 << i) != 0).map(|(_, t)| t.id).collect();
                                let latency_s = epoch.elapsed().as_secs_f64() - frame.capture_time_s;
                                h.poses += 1;
                                h.last_reprojection_px = Some(pose.reprojection_rms_px);
                                h.last_tags = used.clone();
                                h.last_latency_ms = Some(latency_s * 1e3);
                                drop(h);
                                window.2 += 1;
                                prior = Some((pose, frame.capture_time_s));
                                sink(BoardDetection { observation: obs, tags: used, sequence: frame.sequence, latency_s });
                            }
                            Some(Err(e)) => {
                                if let super::pose::PoseError::ReprojectionTooLarge { rms_px, .. } = e {
                                    h.last_reprojection_px = Some(rms_px);
                                }
                                if !matches!(e, super::pose::PoseError::NoBoardTags) {
                                    h.poses_rejected += 1;
                                }
                            }
                            None => {}
                        }
                    }
                })
                .expect("spawn a thread")
        };
        Ok(Pipeline { stop, health, threads: vec![capture, detect] })
    }

    /// The shared health record (the daemon's status reads it).
    pub fn health(&self) -> Arc<Mutex<CameraHealth>> {
        Arc::clone(&self.health)
    }

    /// Stops both threads and waits for them (at most about 0.2 s plus one detection).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        let mut h = self.health.lock().unwrap_or_else(|e| e.into_inner());
        if h.state != "failed" {
            h.state = "stopped";
        }
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rot_x, rot_z};
    use crate::vision::synth::{render_board, Scene};
    use nalgebra::Vector3;

    #[test]
    fn stream_frames_take_the_telemetry_offset_not_their_latency() {
        // The autopilot booted 100 s before the daemon's epoch (offset -100 s, as the telemetry
        // measures it); frames captured at boot time b arrive 45 ms later. Their own ClockSync
        // would see a constant 45 ms and take it for the offset: capture = arrival.
        let epoch = Instant::now() - Duration::from_secs(2);
        let offset = crate::clock::SharedClock::new();
        let model = |o: f64| Some(crate::clock::ClockModel { ref_boot_s: 0.0, offset_s: o, skew: 0.0 });
        let mut own = TimeMapper { clock: CaptureClock::AutopilotBoot, sync: ClockSync::new(), boot_offset: None, epoch };
        let mut shared = TimeMapper { clock: CaptureClock::AutopilotBoot, sync: ClockSync::new(), boot_offset: Some(offset.clone()), epoch };
        let boot_now = || 100.0 + epoch.elapsed().as_secs_f64();
        // Before the link has an offset: the pipeline's own sync (the arrival, here).
        let b = boot_now() - 0.045;
        let t = shared.map(b);
        assert!((t - (b - 100.0 + 0.045)).abs() < 0.01, "{t}");
        offset.set(model(-100.0));
        for _ in 0..3 {
            let b = boot_now() - 0.045;
            let (t_own, t_shared) = (own.map(b), shared.map(b));
            assert!((t_shared - (b - 100.0)).abs() < 1e-9, "{t_shared} vs {}", b - 100.0);
            // The own sync is 45 ms late (± scheduling).
            assert!(t_own - t_shared > 0.04, "{t_own} {t_shared}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Frames from memory, stamped on a fake autopilot clock, at most `n`.
    struct Canned {
        frames: Vec<Frame>,
        i: usize,
    }

    impl FrameSource for Canned {
        fn next_frame(&mut self) -> Result<Frame, SourceError> {
            std::thread::sleep(Duration::from_millis(30));
            let f = self.frames.get(self.i).cloned().ok_or(SourceError::End)?;
            self.i += 1;
            Ok(f)
        }
        fn clock(&self) -> CaptureClock {
            CaptureClock::AutopilotBoot
        }
        fn describe(&self) -> String {
            "canned".into()
        }
    }

    #[test]
    fn poses_come_out_with_capture_times_and_health_counts() {
        let layout = BoardLayout::dual();
        let camera = CameraModel::default();
        let t = Vector3::new(0.05, -0.03, 1.2);
        let r = rot_x(std::f64::consts::PI) * rot_z(0.3);
        let img = render_board(&Scene::new(layout.clone(), camera).with_pose(r, t));
        // Autopilot stamps 40 ms before each arrival (plus scheduling); 4 frames, one blank.
        let mut frames: Vec<Frame> = (0..4).map(|i| Frame { image: img.clone(), sequence: i, capture_time_s: 500.0 + 0.03 * i as f64 }).collect();
        frames[2].image.pixels.iter_mut().for_each(|p| *p = 128);
        let cfg = PipelineConfig { layout, camera, detector: DetectorConfig::default(), pose: PoseOptions::default(), boot_offset: None };
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let p = Pipeline::spawn(Box::new(Canned { frames, i: 0 }), cfg, Arc::clone(&stop), Instant::now(), move |d| {
            let _ = tx.send(d);
        })
        .unwrap();
        let got: Vec<BoardDetection> = rx.iter().take(3).collect();
        let health = p.health();
        std::thread::sleep(Duration::from_millis(100));
        p.stop();
        for d in &got {
            assert!((d.observation.position_cam_m - t).norm() < 0.012, "{:?}", d.observation.position_cam_m);
            assert_eq!(d.tags, vec![0, 1]);
            assert!(d.latency_s >= 0.0 && d.latency_s < 0.5, "{}", d.latency_s);
        }
        // Capture times keep the autopilot's spacing (the clock offset is fixed by the first
        // frames), and frame 2 (blank) gave nothing.
        assert_eq!(got.iter().map(|d| d.sequence).collect::<Vec<_>>(), vec![0, 1, 3]);
        let dt = got[2].observation.capture_time_s - got[0].observation.capture_time_s;
        assert!((dt - 0.09).abs() < 0.03, "{dt}");
        let h = health.lock().unwrap().clone();
        assert_eq!((h.frames, h.poses, h.source_errors), (4, 3, 1));
        assert_eq!(h.state, "stopped");
        assert!(h.last_reprojection_px.unwrap() < 0.5);
    }
}
