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
//! - [`model`]: the camera model and the marker board layout (pure; the controller's config names them).
//! - [`vision`]: board pose (pure); AprilTag detection (libapriltag), frame sources (V4L2, the simulator's stream, replay), the capture/detect pipeline, calibration (OpenCV).
//! - [`gains`]: the trained gains file (neural-network schedule + provenance), TOML.
//!
//! Pure (no I/O, no clock, no threads, no tokio; checked by `tests/layering.rs`): `control`,
//! `estimate`, `mission`, `core`, `clock`, `supervisor`, `model`, `geometry`, `types`. Time
//! arrives with their inputs; the simulator in `hil/` and the tests drive the same code the
//! daemon does. Not pure: `config` and `gains` read their files, `vision` runs threads and C
//! libraries, `link` and `daemon` are tokio.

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
pub mod model;
pub mod supervisor;
pub mod types;
pub mod vision;
