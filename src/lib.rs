//! boatland: a MAVLink offboard autopilot that lands a multirotor on a moving boat, with the
//! controller of Wu et al., "Neural Network-PSO-based Velocity Control Algorithm for Landing UAVs
//! on a Boat".
//!
//! # Layout
//! - [`types`]: the core's inputs and outputs, and the frames they are expressed in.
//! - [`clock`]: the autopilot's clock fitted to the daemon's (offset and rate), UTC civil time (pure).
//! - [`geometry`]: rotations between those frames.
//! - [`config`]: the controller's typed, validated configuration.
//! - [`control`]: PID, ramp, tanh descent, gain schedules (pure).
//! - [`estimate`]: camera → level frame, target and boat-velocity estimation (pure).
//! - [`mission`]: the Explore / Align / Land phases and their rules (pure).
//! - [`supervisor`]: the vehicle supervisor: the hold on the autopilot's velocity mode (OFFBOARD), take-over, hand-back, disarm (pure `step(event, now) -> actions`).
//! - [`core`]: the controller core that ties the three together: `tick(inputs) -> output`.
//! - [`daemon`]: the daemon: tasks, channels, control socket, logs, shutdown (the only module that spawns tasks).
//! - [`vision`]: camera model, marker board, board pose (pure); AprilTag detection (libapriltag), frame sources (V4L2, the simulator's stream, replay), the capture/detect pipeline, calibration (OpenCV).
//! - [`gains`]: the trained gains file (neural-network schedule + provenance), TOML.
//!
//! Everything in this crate so far is pure: no I/O, no clock, no threads. Time arrives with the
//! inputs. The simulator in `hil/` and the tests drive the same code the daemon will.

pub mod clock;
pub mod config;
pub mod control;
pub mod core;
pub mod daemon;
pub mod estimate;
pub mod gains;
pub mod geometry;
pub mod link;
pub mod mission;
pub mod supervisor;
pub mod types;
pub mod vision;
