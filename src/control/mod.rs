//! Pure controllers of the paper's section II: the horizontal PID (eq. 6), the tanh descent
//! (eq. 7), the Align ramp (eq. 8), and the gain schedules that feed the PID every tick: constant,
//! or the paper's neural network (section II.C).
//!
//! Each controller is a small struct with a `next(...)` step in the copper-rs style: inputs and
//! the measured dt in, a command out. This module never does I/O, never reads a clock and never
//! allocates per tick.

pub mod descent;
pub mod nn;
pub mod pid;
pub mod ramp;
pub mod schedule;

pub use descent::TanhDescent;
pub use nn::NnSchedule;
pub use pid::{HorizontalPid, PidLimits};
pub use ramp::{Ramp, RampParams};
pub use schedule::{ConstantSchedule, GainSchedule, Gains};
