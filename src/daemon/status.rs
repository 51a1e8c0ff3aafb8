//! What `status` reports: published by the control loop every tick through a `watch` channel,
//! read by the control socket (and anything else that wants the latest).

use serde::Serialize;

use crate::control::Gains;
use crate::estimate::HeightSource;
use crate::mission::{Phase, Transition};
use crate::types::MarkerUse;

/// The link as `status` shows it.
#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct LinkReport {
    /// `waiting` (no heartbeat yet), `up`, or `lost`.
    pub status: &'static str,
    /// The link's address.
    pub address: String,
    /// Age of the autopilot's last heartbeat, s.
    pub heartbeat_age_s: Option<f64>,
    /// Autopilot boots seen (1 after the first heartbeat, +1 per reboot detected).
    pub boots: u32,
    pub rx_frames: u64,
    pub tx_frames: u64,
    /// Bytes the decoder skipped as line noise (not part of any frame: false starts, CRC errors).
    pub garbage_bytes: u64,
    pub crc_errors: u64,
    /// Whole frames of messages outside our dialect (PX4 streams ids 8, 380, 411, 436), skipped.
    pub unknown_messages: u64,
    /// Datagrams dropped because they came from another address than the autopilot's (the one
    /// a `udpout` link sends to, or the one a `udpin` link pinned while its autopilot is heard).
    pub foreign_datagrams: u64,
    /// `LANDING_TARGET`s from another system than the autopilot's, ignored.
    pub landing_target_untrusted: u64,
    /// Commands to us from a system not in `link.gcs_system_ids`, ignored.
    pub untrusted_commands: u64,
    /// MAVLink 2 signing: `off` (no `link.signing_key_file`), `on` (every incoming frame must
    /// be signed with the key) or `on, unsigned accepted` (`link.allow_unsigned`).
    pub signing: &'static str,
    /// Frames the signed link rejected: unsigned ones...
    pub unsigned_rejected: u64,
    /// ... ones whose signature did not verify (another key, a replayed or a stale timestamp) ...
    pub bad_signature_rejected: u64,
    /// ... and ones stamped more than a minute ahead of this machine's wall clock
    /// (`link::frame::SIGNATURE_FUTURE_TOLERANCE_S`).
    pub signature_future_rejected: u64,
    /// How much faster the daemon's clock runs than the autopilot's boot clock, ppm, as fitted
    /// (`clock::ClockSync`; PX4 SIH: about +4,000 to +12,000 on an idle machine, i.e. its clock
    /// 0.4-1.2 % slow, and far more on a busy one).
    pub clock_skew_ppm: Option<f64>,
    /// The least TIMESYNC round trip to the autopilot over the last minute, ms; half of it is
    /// taken off every autopilot timestamp's arrival as the link's delay (`clock::ClockSync`).
    pub round_trip_ms: Option<f64>,
}

/// The daemon's state for `status`.
#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct DaemonStatus {
    /// The mission's phase (`idle`, `explore`, `align`, `land`, `touchdown`, `abort`).
    pub phase: Phase,
    /// Time in the phase, s.
    pub time_in_phase_s: f64,
    /// `off`, `entering`, `engaged` or `leaving`: the daemon's hold on PX4's OFFBOARD mode.
    pub offboard: &'static str,
    pub link: LinkReport,
    /// The autopilot's offboard-loss failsafe (`link.offboard_loss_action`): `pending`, what
    /// was set and read back (`COM_OBL_RC_ACT = 5 (hold), set and read back`), the autopilot's
    /// own (`keep`), or `FAILED: why` (then `land` is refused).
    pub failsafe: String,
    /// Armed, from the autopilot's heartbeat.
    pub armed: Option<bool>,
    /// The autopilot's mode (`AUTO.LOITER`, `OFFBOARD`, ...).
    pub mode: Option<String>,
    /// EXTENDED_SYS_STATE's landed state (`on_ground`, `in_air`, ...).
    pub landed_state: Option<&'static str>,
    /// Height above the deck, m, and where it came from.
    pub height_m: Option<f64>,
    pub height_source: HeightSource,
    /// Target minus drone in the level frame, m.
    pub target_level_m: Option<[f64; 3]>,
    pub target_valid: bool,
    pub target_age_s: Option<f64>,
    pub horizontal_error_m: Option<f64>,
    pub marker: MarkerUse,
    /// Estimated boat ground speed, m/s, and velocity NED.
    pub boat_speed_mps: Option<f64>,
    pub boat_velocity_ned_mps: Option<[f64; 3]>,
    /// The gains in use.
    pub gains: Gains,
    pub last_transition: Option<Transition>,
    /// The last thing that went wrong (a refused command, link loss, OFFBOARD lost), if any.
    pub last_error: Option<String>,
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// Control ticks run, and ticks skipped because the loop was late.
    pub ticks: u64,
    pub ticks_late: u64,
    /// Setpoints sent by the OFFBOARD stream (all streams so far).
    pub setpoints_sent: u64,
    /// The camera's health (`[camera]` source set): frames/s, poses, last reprojection error.
    pub camera: Option<crate::vision::pipeline::CameraHealth>,
}
