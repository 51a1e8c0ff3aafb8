//! Starts the vision pipeline that `[camera]` asks for: the frame source, the detector and the
//! pose fit on their own threads ([`crate::vision::pipeline`]), delivering
//! `TargetObservation::Camera` to the control loop through a bounded `mpsc` that the loop
//! drains every tick (the detect thread `try_send`s: a full channel drops the pose and never
//! blocks detection). The capture times are on the daemon's clock (`epoch`, the link's too).

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use tokio::sync::mpsc;

use super::config::{CameraSourceKind, DaemonConfig};
use super::DaemonError;
use crate::types::TargetObservation;
use crate::vision::pipeline::{Pipeline, PipelineConfig};
use crate::vision::pose::PoseOptions;
use crate::vision::replay::ReplaySource;
use crate::vision::source::FrameSource;
use crate::vision::stream::StreamSource;
use crate::vision::v4l2::V4l2Source;

/// Observations waiting for the control loop: more than a second of frames at 30 fps means the
/// loop is stuck, and older poses are worthless anyway.
const QUEUE: usize = 32;

/// The source of `[camera]`; `None` for `source = "none"`.
///
/// # Errors
/// [`DaemonError::Camera`] when the V4L2 device or the replay directory cannot be opened.
pub fn open_source(config: &DaemonConfig, stop: &Arc<AtomicBool>) -> Result<Option<Box<dyn FrameSource>>, DaemonError> {
    let c = &config.camera;
    let err = |e: crate::vision::source::SourceError| DaemonError::Camera(e.to_string());
    Ok(match c.source {
        CameraSourceKind::None => None,
        CameraSourceKind::V4l2 => Some(Box::new(V4l2Source::open(&c.device, c.format, c.width, c.height, c.fps, Arc::clone(stop)).map_err(err)?)),
        CameraSourceKind::Stream => {
            let addr = c.stream_address.parse().map_err(|e| DaemonError::Camera(format!("camera.stream_address {:?}: {e}", c.stream_address)))?;
            Some(Box::new(StreamSource::new(addr, Arc::clone(stop))))
        }
        CameraSourceKind::Replay => {
            let dir = c.replay_dir.as_deref().ok_or_else(|| DaemonError::Camera("camera.replay_dir is not set".into()))?;
            Some(Box::new(ReplaySource::open(dir, c.replay_rate_hz, false, Arc::clone(stop)).map_err(err)?))
        }
    })
}

/// Starts the pipeline; `None` without a camera.
///
/// # Errors
/// As [`open_source`], and a detector that cannot be made.
pub fn start(config: &DaemonConfig, epoch: tokio::time::Instant, boot_offset: crate::clock::SharedClock) -> Result<Option<(mpsc::Receiver<TargetObservation>, Pipeline)>, DaemonError> {
    let stop = Arc::new(AtomicBool::new(false));
    let Some(source) = open_source(config, &stop)? else { return Ok(None) };
    tracing::info!("camera: {}", source.describe());
    let pipeline_cfg = PipelineConfig {
        layout: config.controller.board.clone(),
        camera: config.controller.camera,
        detector: config.camera.detector,
        pose: PoseOptions { max_reprojection_px: config.camera.max_reprojection_px, ..PoseOptions::default() },
        boot_offset: Some(boot_offset),
    };
    let (tx, rx) = mpsc::channel(QUEUE);
    let pipeline = Pipeline::spawn(source, pipeline_cfg, stop, epoch.into_std(), move |d| {
        let _ = tx.try_send(TargetObservation::Camera(d.observation));
    })
    .map_err(|e| DaemonError::Camera(e.to_string()))?;
    Ok(Some((rx, pipeline)))
}
