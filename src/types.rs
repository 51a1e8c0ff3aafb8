//! The controller core's inputs and outputs: plain data, no behaviour.
//!
//! Frames used everywhere in the crate:
//! - **NED**: the autopilot's local frame (x north, y east, z down), as in `LOCAL_POSITION_NED`.
//! - **level**: the drone's body frame with roll and pitch removed (yaw kept): x forward along the
//!   heading, y right, z down. It is PX4's `MAV_FRAME_BODY_NED` for velocity setpoints, and the
//!   frame of the paper's `P_body` (paper eq. 7: yaw set to 0).
//! - **body** (FRD): x forward, y right, z down, rotating with the airframe.
//! - **camera** (OpenCV): x right in the image, y down in the image, z along the optical axis.
//! - **board**: the marker board on the deck, origin at the landing target, z out of the deck
//!   (up, towards the drone), x and y in the deck plane.
//!
//! Times are seconds on one monotonic clock shared by every input (the daemon's, or the
//! simulator's). The core never reads a clock.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// A value with the time it was measured (capture time, not arrival time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed<T> {
    pub time_s: f64,
    pub value: T,
}

impl<T> Timed<T> {
    pub fn new(time_s: f64, value: T) -> Self {
        Self { time_s, value }
    }
}

/// Attitude as the autopilot reports it (`ATTITUDE`): Euler angles in radians (ZYX, aerospace
/// convention) and body rates in rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Attitude {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    pub roll_rate_radps: f64,
    pub pitch_rate_radps: f64,
    pub yaw_rate_radps: f64,
}

/// Which tags of the marker board a pose was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MarkerUse {
    /// No marker (no target, or the estimate is predicted only).
    #[default]
    None,
    /// Only the largest tag of the board.
    Large,
    /// Only smaller tags (the paper's 5.5 cm tag near the deck).
    Small,
    /// Large and small tags jointly, as one rigid board.
    Both,
    /// An external detector (`LANDING_TARGET`), which does not say.
    External,
}

/// The marker board's pose seen by the camera: the output of [`crate::vision::pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardObservation {
    /// Capture time of the frame (not the time detection finished).
    pub capture_time_s: f64,
    /// Board origin (the landing target) in the camera frame, metres.
    pub position_cam_m: Vector3<f64>,
    /// Rotation taking board-frame vectors to camera-frame vectors.
    pub rotation_cam_board: Matrix3<f64>,
    /// Which tags carried the pose.
    pub markers: MarkerUse,
    /// RMS reprojection error of the fitted pose over the corners used, pixels.
    pub reprojection_rms_px: f64,
}

/// One observation of the landing target from any target source (the AC_PrecLand idea: one
/// interface for every backend).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetObservation {
    /// A board pose from our own camera and detector.
    Camera(BoardObservation),
    /// A target position already in the level frame (for example from `LANDING_TARGET` of an
    /// external IR-Lock-style detector), metres, with its capture time.
    Level {
        capture_time_s: f64,
        position_level_m: Vector3<f64>,
        /// The board's x axis relative to the drone's heading at the capture, level frame, rad
        /// (`LANDING_TARGET`'s `q`); `None` when the source gives no orientation.
        board_yaw_level_rad: Option<f64>,
    },
}

impl TargetObservation {
    pub fn capture_time_s(&self) -> f64 {
        match self {
            TargetObservation::Camera(b) => b.capture_time_s,
            TargetObservation::Level { capture_time_s, .. } => *capture_time_s,
        }
    }
}

/// A request to the mission from outside (the CLI, a GCS command, the simulator).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionCommand {
    /// Start the landing mission (Explore → Align → Land → Touchdown).
    Start,
    /// Stop the mission and hold position.
    Abort,
}

/// Everything the core learns in one tick. Slices carry every sample that arrived since the
/// previous tick, oldest first, so that the core can keep its own short histories (the attitude
/// at a frame's capture time, for instance).
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// The tick's time.
    pub now_s: f64,
    /// Attitude samples (`ATTITUDE`).
    pub attitude: &'a [Timed<Attitude>],
    /// Drone velocity in NED, m/s (`LOCAL_POSITION_NED` vx, vy, vz).
    pub velocity_ned_mps: &'a [Timed<Vector3<f64>>],
    /// Drone position estimate in NED, m (`LOCAL_POSITION_NED` x, y, z; the same message and
    /// time as the velocity): anchors the odometry (`estimate.odometry_anchor_time_constant_s`).
    pub position_ned_m: &'a [Timed<Vector3<f64>>],
    /// Range-sensor distances along the body z axis, metres (`DISTANCE_SENSOR`).
    pub range_m: &'a [Timed<f64>],
    /// The autopilot's landed flag (`EXTENDED_SYS_STATE` ON_GROUND), if known.
    pub landed: Option<bool>,
    /// Target observations from every source.
    pub observations: &'a [TargetObservation],
    /// A mission command, at most one per tick.
    pub command: Option<MissionCommand>,
}

/// The velocity setpoint the core asks the autopilot to fly.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Setpoint {
    /// Velocity in the level frame (x forward, y right, z down), m/s.
    pub velocity_level_mps: [f64; 3],
    /// Yaw rate, rad/s, positive clockwise seen from above (NED).
    pub yaw_rate_radps: f64,
}
