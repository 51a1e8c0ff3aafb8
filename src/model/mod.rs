//! The models of what the camera sees, pure data and geometry shared by the controller's
//! config, the vision pipeline and the simulator: the camera (pinhole + Brown–Conrady, its mount
//! on the body) and the marker board's layout. No I/O, no clock, nothing of OpenCV or
//! libapriltag: the core's config may name them without depending on the vision pipeline.

pub mod board;
pub mod camera;
