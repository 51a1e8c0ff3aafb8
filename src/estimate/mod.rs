//! Target state estimation (paper section II.D), pure.
//!
//! Owns: the short histories of attitude and drone velocity (so a camera frame is rotated with
//! the attitude at its capture time), the camera → level-frame transform (paper eq. 9), the
//! target's relative position kept in a heading-free NED-aligned frame, the boat velocity from a
//! Kalman filter on that position (or the paper's moving average of per-frame velocities, eq. 10,
//! with dt and outlier gates), the
//! prediction of the relative position to the tick's time, and the height above the deck.
//!
//! Never does: I/O, reading a clock, deciding what to fly. It publishes validity flags,
//! counters and its last innovation so that the mission and the logs can see how it is doing.

pub mod history;
pub mod kalman;
pub mod target;

pub use history::{History, Interpolate};
pub use target::{EstimatorCounters, HeightSource, TargetEstimate, TargetEstimator, Track, clamp_link_delay, MAX_LINK_DELAY_S};
