//! Where frames come from: one blocking [`FrameSource`] trait with three backends, the drone's
//! V4L2 camera ([`super::v4l2`]), the simulator's TCP frame stream ([`super::stream`]), and a
//! directory of recorded frames ([`super::replay`]).
//!
//! Sources are blocking and run on the vision pipeline's capture thread
//! ([`super::pipeline`]), never on the async runtime: a frame read is a syscall that may take
//! a frame period, and the capture thread must keep draining the source so that frames never
//! queue up (queued frames are latency).

use super::frame::Frame;

/// The clock a source's [`Frame::capture_time_s`] is on; the pipeline maps it to the daemon's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureClock {
    /// The autopilot's boot clock (the simulator's stream): mapped through
    /// [`crate::clock::ClockSync`], as the MAVLink telemetry is.
    AutopilotBoot,
    /// The kernel's `CLOCK_MONOTONIC` (V4L2 buffer timestamps).
    Monotonic,
    /// No clock worth the name (replayed files): the frame's arrival time is used.
    Arrival,
}

/// Why a source gave no frame.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// One bad frame or a broken connection; the source recovers by itself on the next call
    /// (a stream reconnects). Counted and logged, never fatal.
    #[error("{0}")]
    Transient(String),
    /// The source cannot go on (the device vanished, a replay directory ran out).
    #[error("{0}")]
    Fatal(String),
    /// A replay reached its last frame.
    #[error("end of the recording")]
    End,
    /// The pipeline asked the source to stop.
    #[error("stopped")]
    Stopped,
}

/// A camera, a stream or a recording.
pub trait FrameSource: Send {
    /// Blocks until the next frame (at most about a frame period plus the source's own
    /// timeout, so that the caller can notice a stop request between calls).
    ///
    /// # Errors
    /// [`SourceError`]: transient ones are counted and the caller calls again.
    fn next_frame(&mut self) -> Result<Frame, SourceError>;

    /// The clock of [`Frame::capture_time_s`].
    fn clock(&self) -> CaptureClock;

    /// What it is, for logs and the status (`v4l2 /dev/video0 640x480 YUYV 30 fps`).
    fn describe(&self) -> String;
}

/// `CLOCK_MONOTONIC` now, seconds (what V4L2 stamps buffers with).
pub fn monotonic_now_s() -> f64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clk: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_MONOTONIC: i32 = 1;
    let mut ts = Timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a plain libc call writing into a local struct of the kernel's layout (x86-64 and
    // aarch64 Linux: two 64-bit fields).
    unsafe { clock_gettime(CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}
