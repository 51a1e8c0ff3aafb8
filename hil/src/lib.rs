//! boatland-hil: the world the controller flies in, and the tools around it.
//!
//! # Layout
//! - [`world`]: multirotor, boat, waves, wind, deck contact, range sensor, geometric camera
//!   (seeded, simulated time; no I/O).
//! - [`episode`]: one landing = world + the controller core, in simulated time.
//! - [`scenario`]: named scenario suites loaded from `config/suites/*.toml`.
//! - [`eval`]: runs suites in parallel and reports the paper's figures.
//! - [`train`]: PSO over episodes and the neural-network gain schedule.
//! - [`autopilot`]: the mock PX4 autopilot: the world in real time behind MAVLink (the only
//!   module of this crate that does network I/O).
//!
//! This crate depends on `boatland`, never the reverse.

pub mod autopilot;
pub mod episode;
pub mod eval;
pub mod scenario;
pub mod train;
pub mod world;
