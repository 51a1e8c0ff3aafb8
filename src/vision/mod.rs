//! Vision: the camera model, the marker board, and the board pose from tag corners.
//!
//! Pure so far (frame sources and the AprilTag detector come with the vision issue); the
//! simulator's geometric camera feeds [`pose::estimate_board_pose`] the same kind of corners a
//! detector will.

pub mod board;
pub mod camera;
pub mod frame;
pub mod pose;
