//! boatland-hil: the world the controller flies in, and the tools around it.
//!
//! # Layout
//! - [`world`]: multirotor, boat, waves, wind, deck contact, range sensor, geometric camera
//!   (seeded, simulated time; no I/O).
//! - [`episode`]: one landing = world + the controller core, in simulated time.
//! - [`scenario`]: named scenario suites loaded from `config/suites/*.toml`.
//! - [`eval`]: runs suites in parallel and reports the paper's figures.
//! - [`render`]: the rendered camera: 8-bit frames of the deck, the true tag36h11 board and the
//!   water, from the true camera pose and model (no I/O; its only FFI reads the tag codes).
//! - [`train`]: PSO over episodes and the neural-network gain schedule.
//! - [`autopilot`]: the mock PX4 autopilot: the world in real time behind MAVLink.
//! - [`bridge`]: `boatland-sim bridge`: a virtual boat under a real SITL, between it and the
//!   daemon (UDP both sides, datagrams forwarded untouched), with the deck's camera from the
//!   SITL's pose. With [`autopilot`], the only modules of this crate that do network I/O.
//! - [`demo`]: `boatland-sim demo`: the mock autopilot and the daemon `boatland` as child
//!   processes with UDP between them, one landing driven over the daemon's control socket (its
//!   only I/O: processes, pipes, a Unix socket, a temporary directory).
//!
//! This crate depends on `boatland`, never the reverse.

pub mod autopilot;
pub mod bridge;
pub mod demo;
pub mod episode;
pub mod eval;
pub mod faults;
pub mod render;
pub mod scenario;
pub mod train;
pub mod world;
