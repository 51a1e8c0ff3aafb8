//! Vision: the camera model, the marker board, AprilTag detection, and the board pose from tag
//! corners.
//!
//! # Layout
//! - [`camera`], [`board`], [`pose`]: pure geometry (the simulator's geometric camera feeds
//!   [`pose::estimate_board_pose`] the same kind of corners the detector does).
//! - [`frame`]: grayscale frames and the simulator's frame-stream wire format.
//! - [`detect`]: tag36h11 detection with Debian's libapriltag (the crate's one unsafe FFI).
//! - [`synth`]: synthetic views (board, chessboard) for tests and benchmarks.

pub mod board;
pub mod camera;
pub mod detect;
pub mod frame;
pub mod pose;
pub mod synth;
