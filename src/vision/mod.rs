//! Vision: the camera model, the marker board, AprilTag detection, and the board pose from tag
//! corners.
//!
//! # Layout
//! - [`camera`], [`board`], [`pose`]: pure geometry (the simulator's geometric camera feeds
//!   [`pose::estimate_board_pose`] the same kind of corners the detector does).
//! - [`frame`]: grayscale frames and the simulator's frame-stream wire format.
//! - [`detect`]: tag36h11 detection with Debian's libapriltag (the crate's one unsafe FFI).
//! - [`source`]: the [`source::FrameSource`] trait; [`v4l2`] (the drone's webcam, YUYV and
//!   MJPEG → GRAY8), [`stream`] (the simulator's TCP frame stream), [`replay`] (recorded files).
//! - [`pipeline`]: capture and detection threads, latest-wins, board poses with capture times.
//! - [`synth`]: synthetic views (board, chessboard) for tests and benchmarks.

/// The camera and board models live in [`crate::model`] (pure, shared with the controller's
/// config); re-exported here where the pipeline and its users have always found them.
pub use crate::model::{board, camera};
pub mod calib;
pub mod detect;
pub mod frame;
pub mod pipeline;
pub mod pnp_cv;
pub mod pose;
pub mod replay;
pub mod source;
pub mod stream;
pub mod synth;
pub mod v4l2;
