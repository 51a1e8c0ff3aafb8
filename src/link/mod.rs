//! The MAVLink link to the autopilot: the only module of the crate that touches MAVLink.
//!
//! It owns the transport (UDP, TCP, serial), the framing (every corrupt or foreign byte counted
//! and skipped, never fatal), our HEARTBEAT, the autopilot's message streams, the command
//! protocol, the vehicle state, the setpoint stream, `LANDING_TARGET` as a target source,
//! MAVLink 2 signing and the `.tlog`. It never decides anything about the flight: the mission
//! decides, the link carries.
//!
//! # Layout
//! - [`address`]: `udpin:` / `udpout:` / `tcpout:` / `serial:` strings (pure).
//! - [`frame`]: bytes ↔ frames, counters, signing keys (pure).
//! - [`state`]: the vehicle state and link-loss / reboot detection (pure, time passed in).
//! - [`setpoint`]: `Setpoint` → `SET_POSITION_TARGET_LOCAL_NED` (pure).
//! - [`landing_target`]: `LANDING_TARGET` → level-frame target (pure).
//! - [`command`]: the command protocol (ack, retry, IN_PROGRESS).
//! - [`param`]: the parameter protocol (set one, read it back).
//! - [`companion`]: commands addressed to us and their acks, take-off, landed state, outcomes in words.
//! - [`px4`]: OFFBOARD entry and loss, arming, for PX4.
//! - [`tlog`]: `.tlog` recording.
//! - `connection`: the running [`Link`], its tasks and its [`LinkHandle`]; `transport`: sockets.
//!
//! # Channels
//! - `watch<VehicleState>` ([`LinkHandle::state`]): latest autopilot state, each value stamped.
//! - `broadcast<LinkEvent>` ([`LinkHandle::events`]): found / lost / regained / rebooted / mode.
//! - `broadcast<LandingTarget>` ([`LinkHandle::landing_targets`]): level-frame targets at their capture time.
//! - `broadcast<Arc<Frame>>` ([`LinkHandle::frames`]): everything valid that arrives.
//!
//! # Example
//! ```no_run
//! # async fn f() -> Result<(), boatland::link::LinkError> {
//! use boatland::link::{Link, LinkConfig};
//! let link = Link::connect(LinkConfig::new("udpin:0.0.0.0:14540".parse().unwrap())).await?;
//! let mut state = link.state();
//! state.wait_for(|s| s.heartbeat.is_some()).await.ok();
//! let outcome = link.command(boatland::link::px4::arm(true, false)).await?;
//! # Ok(()) }
//! ```

pub mod address;
pub mod command;
pub mod companion;
mod connection;
pub mod frame;
pub mod landing_target;
pub mod param;
pub mod px4;
pub mod setpoint;
pub mod state;
pub mod tlog;
mod transport;
pub use transport::open_serial;

pub use address::{Address, AddressError};
pub use command::{Command, CommandConfig, CommandOutcome};
pub use connection::{
    default_streams, Link, LinkConfig, LinkError, LinkHandle, SetpointStream, StreamRequest,
    ONBOARD_COMPUTER_COMPONENT,
};
pub use frame::{Frame, LinkStatsSnapshot, SigningKey, SigningKeyError};
pub use setpoint::{SetpointError, SetpointFrame, VELOCITY_YAW_RATE_TYPE_MASK};
pub use state::{Heartbeat, LinkEvent, LinkStatus, Px4Mode, Range, Stamped, VehicleState};

/// The generated dialect, for code that builds or matches messages (the mock autopilot, tests).
pub use boatland_dialect::{boatland as dialect, MavHeader, MavMessage, SigningData};

#[cfg(test)]
mod tests;
