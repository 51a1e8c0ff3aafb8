//! The daemon's configuration: one TOML file with the sections `[link]`, `[controller]` (the
//! core's [`ControllerConfig`], unchanged), `[socket]`, `[logs]`, `[mission]` and `[camera]`
//! (the frame source, its calibration file, the detector and the pose bound).
//!
//! Every struct is `#[serde(default, deny_unknown_fields)]`: a partial file fills the rest with
//! the defaults below, and a misspelt key is an error. [`DaemonConfig::load`] parses and
//! validates; every error names the file, the dotted key and what is wrong, in one line
//! (`boatland.toml:4:11: link.address: ...`). Values are checked at load, never in flight.
//!
//! Defaults fit the drone (PX4 on the Jetson's UART is `config/boatland.toml`); with no file,
//! the daemon runs the embedded bench config `config/sitl.toml` ([`DaemonConfig::embedded`]).
//! Reads files only in [`DaemonConfig::load`] and [`DaemonConfig::resolve`] (the signing key).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::config::{bad, range, range_int, Bad, ConfigError, ControllerConfig};
use crate::link::command::CommandConfig;
use crate::link::{Address, LinkConfig, SetpointFrame, SigningKey};

/// The bench config (`config/sitl.toml`), used when `boatland run` gets no `--config`.
pub const EMBEDDED_SITL_TOML: &str = include_str!("../../config/sitl.toml");
/// The name errors give the embedded config.
pub const EMBEDDED_NAME: &str = "<embedded config/sitl.toml>";

/// The whole daemon configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// The MAVLink link to the autopilot.
    pub link: LinkSection,
    /// The controller core's configuration (see [`ControllerConfig`]); its `control.rate_hz` is
    /// the control loop's rate.
    pub controller: ControllerConfig,
    /// The control socket the CLI talks to.
    pub socket: SocketSection,
    /// Log output: level, CSV of the controller, files' bounds.
    pub logs: LogsSection,
    /// Take-off and OFFBOARD timing.
    pub mission: MissionSection,
    /// The camera and the AprilTag detector (none by default: `LANDING_TARGET` only).
    pub camera: CameraSection,
}

/// Where `[camera]` frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CameraSourceKind {
    /// No camera: the target comes from the autopilot's `LANDING_TARGET` (an external detector).
    #[default]
    None,
    /// The drone's webcam (`device`, `format`, `width`, `height`, `fps`).
    V4l2,
    /// The simulator's TCP frame stream (`stream_address`).
    Stream,
    /// Recorded frames (`replay_dir`, `replay_rate_hz`).
    Replay,
}

/// `[camera]`: the frame source, calibration, detector and pose bound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSection {
    /// `none`, `v4l2`, `stream` or `replay`. Default `none`.
    pub source: CameraSourceKind,
    /// V4L2 device. Default `/dev/video0` (the unit allows `char-video4linux`).
    pub device: String,
    /// V4L2 pixel format, `yuyv` or `mjpeg`. Default `yuyv` (no decode; 640x480 at 30 fps fits
    /// USB 2). `mjpeg` for higher resolutions or rates.
    pub format: crate::vision::v4l2::CaptureFormat,
    /// Capture size, pixels, 16..=8192. Default 640 x 480. Must match the calibration's size.
    pub width: u32,
    pub height: u32,
    /// Capture rate, frames per second, 1..=240. Default 30 (the paper's webcam).
    pub fps: u32,
    /// The frame stream's address, `IP:PORT`. Default `127.0.0.1:5600` (the mock autopilot's
    /// `--camera-listen`).
    pub stream_address: String,
    /// Directory of recorded frames (`.pgm`, `.png`), replayed in name order. Default none.
    pub replay_dir: Option<PathBuf>,
    /// Replay rate, frames per second, 0..=1000 (0 = as fast as they decode). Default 30.
    pub replay_rate_hz: f64,
    /// A ROS / OpenCV `camera_info` YAML (`boatland calibrate` writes one). Default none: the
    /// `[controller.camera]` model is used. When set, it replaces `[controller.camera]`.
    pub calibration_file: Option<PathBuf>,
    /// Poses whose RMS reprojection error exceeds this are rejected, pixels, 0.1..=20. Default 3:
    /// six times the sensor's corner noise, far below what a wrong decode or a bent board gives.
    pub max_reprojection_px: f64,
    /// Also feed the autopilot's `LANDING_TARGET` to the controller while the camera runs.
    /// Default false (two sources of one target would fight); with `source = "none"` it is
    /// always used.
    pub landing_target: bool,
    /// No frame from the source for this long while the mission flies on the camera alone
    /// (`landing_target` false) stops the mission, s, 0.5..=60. Default 2 (60 frames at 30 fps; a
    /// cut stream once gave 60 s of blind climbing Explore: issue 12).
    pub dead_timeout_s: f64,
    /// libapriltag's settings.
    pub detector: crate::vision::detect::DetectorConfig,
}

impl Default for CameraSection {
    fn default() -> Self {
        Self {
            source: CameraSourceKind::None,
            device: "/dev/video0".into(),
            format: crate::vision::v4l2::CaptureFormat::Yuyv,
            width: 640,
            height: 480,
            fps: 30,
            stream_address: "127.0.0.1:5600".into(),
            replay_dir: None,
            replay_rate_hz: 30.0,
            calibration_file: None,
            max_reprojection_px: 3.0,
            landing_target: false,
            dead_timeout_s: 2.0,
            detector: Default::default(),
        }
    }
}

/// `[link]`: where the autopilot is and how to talk to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkSection {
    /// The autopilot's address: `serial:DEVICE:BAUD`, `udpin:HOST:PORT`, `udpout:HOST:PORT` or
    /// `tcpout:HOST:PORT`. Default `serial:/dev/ttyTHS1:921600` (the Jetson's UART wired to the
    /// Pixhawk's TELEM2). For the mock autopilot on the bench: `udpout:127.0.0.1:14540`.
    pub address: String,
    /// Our MAVLink system id, 1..=255. Default 1: a companion shares its autopilot's system id.
    pub system_id: u8,
    /// Our MAVLink component id, 1..=255. Default 191 (`MAV_COMP_ID_ONBOARD_COMPUTER`): a ground
    /// station sends `MAV_CMD_BOATLAND_LANDING` there.
    pub component_id: u8,
    /// The autopilot's system id, 1..=255. Default 1.
    pub autopilot_system_id: u8,
    /// The autopilot's component id, 1..=255. Default 1 (`MAV_COMP_ID_AUTOPILOT1`).
    pub autopilot_component_id: u8,
    /// A file holding the 32-byte MAVLink 2 signing key as 64 hex digits. Default none (no
    /// signing). It must be readable by its owner only (mode 0600 or stricter; otherwise
    /// `check-config` and `run` refuse it). `boatland keygen FILE` writes one.
    pub signing_key_file: Option<PathBuf>,
    /// With signing, accept unsigned frames too. Default false (a signed link that accepts
    /// unsigned frames protects nothing).
    pub allow_unsigned: bool,
    /// The ground stations whose `MAV_CMD_BOATLAND_LANDING` the daemon obeys: their MAVLink
    /// system ids, each 1..=255. Default `[255]` (QGroundControl's, MAVProxy's and pymavlink's
    /// own id; MAVSDK's ground station is 245). A command from any other system is ignored
    /// unanswered and counted (`status.link.untrusted_commands`): one from system 255 of
    /// another program still passes, which only signing stops.
    pub gcs_system_ids: Vec<u8>,
    /// Directory for one `.tlog` per daemon run (`boatland-YYYYMMDD-HHMMSS.tlog`, readable by
    /// `mavlogdump.py`). Default none (no tlog). Created if missing.
    pub tlog_dir: Option<PathBuf>,
    /// Keep at most this many `.tlog` files in `tlog_dir` (the oldest are deleted at start),
    /// 1..=10000. Default 20.
    pub tlog_max_files: u32,
    /// Period of our HEARTBEAT, s, 0.1..=5. Default 1 (MAVLink's 1 Hz).
    pub heartbeat_period_s: f64,
    /// Nothing from the autopilot for this long = link lost (the mission stops), s, 0.5..=60.
    /// Default 3 (three heartbeats, some 300 ATTITUDEs). Lower detects a dead link sooner, and false-alarms on a
    /// lossy radio.
    pub link_loss_timeout_s: f64,
    /// The range sensor (`DISTANCE_SENSOR`, the LiDAR the autopilot forwards), once heard, silent
    /// for this long while the mission flies stops the mission with the reason, s, 0.5..=60.
    /// Default 2 (20 readings at PX4's 10 Hz). Without it the height falls back to the camera's
    /// and Land's touchdown rule loses its sensor; a vehicle that never sent one is not
    /// checked, nor a link gone silent as a whole (`link_loss_timeout_s` is its rule; issue 12,
    /// sensor health).
    pub range_dead_timeout_s: f64,
    /// How long to wait for a `COMMAND_ACK` before re-sending, s, 0.05..=10. Default 1.
    pub command_ack_timeout_s: f64,
    /// Re-sends of an unanswered command, 0..=10. Default 3 (four attempts, as MAVSDK).
    pub command_retries: u8,
    /// Rate of the OFFBOARD setpoint stream, Hz, 10..=50. Default 20 (PX4 leaves OFFBOARD under
    /// 2 Hz and asks for 10–50 Hz). Each setpoint sent is the control loop's latest.
    pub setpoint_rate_hz: f64,
    /// Frame of the velocity setpoints on the wire: `body_ned` (rotated by heading only, the
    /// core's level frame) or `local_ned` (rotated here by the latest yaw). Default `body_ned`.
    pub setpoint_frame: SetpointFrameName,
    /// What the autopilot does when our setpoints stop (PX4's offboard-loss failsafe,
    /// `COM_OBL_RC_ACT`, after `COM_OF_LOSS_T`), set and read back each time the autopilot is
    /// found or reboots: `hold` (default: hover where it is, for the daemon, restarted by
    /// systemd within seconds, to take the vehicle back, or a pilot), `land` (land in place:
    /// into the water once the boat has moved on), `rtl` (fly to the home point: the place the
    /// boat was at arming, water by then) or `keep` (leave the autopilot's setting alone). PX4's
    /// default, 0 (Position), falls back to RTL without RC, which put a vehicle in the water
    /// 7.4 s after a forged heartbeat stopped our stream (issue 12).
    pub offboard_loss_action: OffboardLossAction,
    /// How long the autopilot flies our last setpoint after the stream stops before its
    /// failsafe acts (PX4's `COM_OF_LOSS_T`), set and read back with the action, s; 0 leaves
    /// the autopilot's own; else 0.2..=5. Default 0.5 (PX4's default is 1.0). In Land at 2 m a
    /// 1.2 m/s descent flown blind for PX4's 1 s, then braked, met the deck at 1.26 m/s with
    /// the daemon stopped (`boatland-sim faults`, daemon-sigstop-2s); 0.5 s is 10 setpoints at
    /// 20 Hz, which even 30 % loss does not take all of.
    pub offboard_loss_timeout_s: f64,
}

/// [`LinkSection::offboard_loss_action`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OffboardLossAction {
    #[default]
    Hold,
    Land,
    Rtl,
    Keep,
}

impl OffboardLossAction {
    /// PX4's `COM_OBL_RC_ACT` value for it (`None` for `keep`).
    pub fn px4_value(self) -> Option<i32> {
        match self {
            OffboardLossAction::Hold => Some(crate::link::px4::COM_OBL_RC_ACT_HOLD),
            OffboardLossAction::Land => Some(crate::link::px4::COM_OBL_RC_ACT_LAND),
            OffboardLossAction::Rtl => Some(crate::link::px4::COM_OBL_RC_ACT_RTL),
            OffboardLossAction::Keep => None,
        }
    }
}

/// [`SetpointFrame`] as the config spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SetpointFrameName {
    #[default]
    BodyNed,
    LocalNed,
}

impl Default for LinkSection {
    fn default() -> Self {
        Self {
            address: "serial:/dev/ttyTHS1:921600".into(),
            system_id: 1,
            component_id: 191,
            autopilot_system_id: 1,
            autopilot_component_id: 1,
            gcs_system_ids: vec![255],
            signing_key_file: None,
            allow_unsigned: false,
            tlog_dir: None,
            tlog_max_files: 20,
            heartbeat_period_s: 1.0,
            link_loss_timeout_s: 3.0,
            range_dead_timeout_s: 2.0,
            command_ack_timeout_s: 1.0,
            command_retries: 3,
            setpoint_rate_hz: 20.0,
            setpoint_frame: SetpointFrameName::BodyNed,
            offboard_loss_action: OffboardLossAction::Hold,
            offboard_loss_timeout_s: 0.5,
        }
    }
}

/// `[socket]`: the control socket.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SocketSection {
    /// Path of the Unix socket, created with mode 0600 (only the daemon's user may command the
    /// drone), or 0660 with `group`; its parent directory is created if missing, and must be the
    /// daemon user's own and no symbolic link (else another local user could swap the socket).
    /// Default `/run/boatland/boatland.sock` (systemd's `RuntimeDirectory=boatland`). A stale
    /// socket file left by a crash is replaced; a live one (another daemon) is an error.
    pub path: PathBuf,
    /// The group whose members may use the socket too (mode 0660, the socket's group set to it):
    /// a name from /etc/group or a numeric id. Default none (owner only).
    pub group: Option<String>,
    /// Most connections served at once, 1..=1024. Default 16; past it only `abort` is served.
    pub max_clients: usize,
    /// A connection that sends no request for this long is closed, s, 1..=86400. Default 60
    /// (`status --watch` asks twice a second; idle clients once locked every command out).
    pub idle_timeout_s: f64,
}

impl Default for SocketSection {
    fn default() -> Self {
        Self { path: PathBuf::from("/run/boatland/boatland.sock"), group: None, max_clients: 16, idle_timeout_s: 60.0 }
    }
}

/// `[logs]`: tracing level and the controller's CSV.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogsSection {
    /// Least severe tracing level printed: `error`, `warn`, `info`, `debug` or `trace`.
    /// Default `info` (phase changes, commands, link events; no per-tick lines).
    pub level: String,
    /// Directory of the controller CSV (`controller.csv`, rotated to `controller.csv.1`, ...).
    /// Default `/var/log/boatland` (systemd's `LogsDirectory=boatland`). Created if missing.
    pub dir: PathBuf,
    /// Write one CSV row per control tick (time, phase, inputs, estimate, gains, setpoint).
    /// Default true.
    pub csv: bool,
    /// Rotate `controller.csv` when it would exceed this size, bytes, 10_000..=10_000_000_000.
    /// Default 20_000_000 (about 2.5 h at 20 Hz).
    pub csv_max_file_bytes: u64,
    /// Keep at most this many CSV files (the current one included), 1..=1000. Default 10: the
    /// CSV never takes more than `csv_max_files * csv_max_file_bytes` on disk.
    pub csv_max_files: u32,
}

impl Default for LogsSection {
    fn default() -> Self {
        Self {
            level: "info".into(),
            dir: PathBuf::from("/var/log/boatland"),
            csv: true,
            csv_max_file_bytes: 20_000_000,
            csv_max_files: 10,
        }
    }
}

/// `[mission]`: what the daemon does around the core's mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MissionSection {
    /// Take-off height above the take-off point when `takeoff` gives none, m, 0.5..=100.
    /// Default 4 (the paper's test height; the large tag stays readable up to about 6 m).
    pub takeoff_alt_m: f64,
    /// How `MAV_CMD_NAV_TAKEOFF`'s param7 is written: `amsl` (real PX4: the current altitude AMSL
    /// from `GLOBAL_POSITION_INT` plus the height) or `relative` (the height itself, as the mock
    /// autopilot reads it). Default `amsl`.
    pub takeoff_altitude: TakeoffAltitude,
    /// Stream setpoints this long before asking PX4 for OFFBOARD, s, 1..=10. Default 1.2 (PX4
    /// wants more than about 1 s of > 2 Hz setpoints, or refuses with TEMPORARILY_REJECTED).
    pub offboard_min_stream_s: f64,
    /// After PX4 accepts OFFBOARD, wait this long for a heartbeat showing it, s, 0.5..=10.
    /// Default 2.5 (heartbeats come at 1 Hz).
    pub offboard_confirm_timeout_s: f64,
    /// After touchdown, ask for a disarm at most this many times, 1..=20. Default 5 (PX4's own
    /// auto-disarm, `COM_DISARM_LAND`, follows 2 s after its land detector in any case).
    pub disarm_attempts: u32,
    /// Between two disarm requests after a refusal, s, 0.2..=10. Default 1.
    pub disarm_retry_s: f64,
    /// Touchdown without the autopilot's ON_GROUND this long is reported in `last_error`, s,
    /// 1..=60. Default 5 (PX4 SIH: ON_GROUND 0.4–0.9 s after contact when its conditions hold).
    pub land_detector_patience_s: f64,
    /// After an outage of ours (the link lost, or the daemon stalled while the autopilot's
    /// offboard-loss failsafe took Hold), enter OFFBOARD again and resume the landing when the
    /// vehicle is back, armed, in the air and in Hold: at most this many times per `land`,
    /// 0..=10. Default 2. 0 never re-engages (the vehicle stays in the failsafe's Hold). A
    /// pilot's mode change is never overridden (`supervisor` module doc).
    pub reengage_attempts: u32,
    /// ... only within this long of the stop, s, 1..=600. Default 30 (a Hold that long is far
    /// behind a boat at 1 m/s; the camera's search then finds it or the mission times out).
    pub reengage_window_s: f64,
    /// ... only with the height estimate (the levelled range less `controller.range.offset_m`,
    /// else the board's depth) at least this high, m, 0..=20. Default 0.5. Below it (or with no
    /// height) the vehicle stays in Hold until it is, or the window ends. On
    /// PX4 SIH the daemon re-engaged a vehicle that had reached its ground after a stall, before
    /// the land detector said ON_GROUND (2026-12-22).
    pub reengage_min_height_m: f64,
    /// The mission file (`daemon::mission_file`): where the daemon says, on every phase change
    /// and once a second in flight, whether it is flying a landing and the boat's last track,
    /// so that a successor started by systemd after a crash resumes it (within
    /// `reengage_window_s`, within `reengage_attempts` over all restarts of one landing).
    /// Default `/var/lib/boatland/mission.json` (systemd's `StateDirectory=boatland`; its
    /// directory is created if missing). Empty: no file, a restarted daemon does not resume.
    pub state_file: PathBuf,
}

/// See [`MissionSection::takeoff_altitude`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TakeoffAltitude {
    #[default]
    Amsl,
    Relative,
}

impl Default for MissionSection {
    fn default() -> Self {
        Self {
            takeoff_alt_m: 4.0,
            takeoff_altitude: TakeoffAltitude::Amsl,
            offboard_min_stream_s: 1.2,
            offboard_confirm_timeout_s: 2.5,
            disarm_attempts: 5,
            disarm_retry_s: 1.0,
            land_detector_patience_s: 5.0,
            reengage_attempts: 2,
            reengage_window_s: 30.0,
            reengage_min_height_m: 0.5,
            state_file: PathBuf::from("/var/lib/boatland/mission.json"),
        }
    }
}

/// Everything derived from the file that needs checking beyond its syntax: the parsed address
/// and the loaded signing key.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub config: DaemonConfig,
    pub address: Address,
    pub signing: Option<SigningKey>,
    /// The controller's trained gain schedule (`controller.gains_file`), loaded and checked.
    pub gains: Option<std::sync::Arc<crate::gains::GainsFile>>,
    /// Where the config came from (for logs).
    pub source_name: String,
}

impl DaemonConfig {
    /// The embedded bench config (`config/sitl.toml`).
    ///
    /// # Panics
    /// Never in a released binary: a test checks that the embedded file is valid.
    pub fn embedded() -> Self {
        Self::from_toml_str(EMBEDDED_SITL_TOML, EMBEDDED_NAME).expect("config/sitl.toml is valid (tested)")
    }

    /// Parses and validates a TOML text; `source_name` goes into every error.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] (line, column, and the dotted key in the message) for bad TOML, an
    /// unknown key or a wrong type; [`ConfigError::Invalid`] naming the dotted key for a value
    /// out of range (the controller's keys prefixed with `controller.`).
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| {
            let (line, column) = match e.span() {
                Some(span) => line_col(text, span.start),
                None => (1, 1),
            };
            let message = e.message().trim().replace('\n', " ");
            let message = match e.span().and_then(|s| key_at(text, s.start)) {
                Some(key) => format!("{key}: {message}"),
                None => message,
            };
            ConfigError::Parse { source_name: source_name.to_string(), line, column, message }
        })?;
        cfg.validate_named(source_name)?;
        Ok(cfg)
    }

    /// Reads, parses and validates a file.
    ///
    /// # Errors
    /// [`ConfigError::Read`] when the file cannot be read, otherwise as
    /// [`DaemonConfig::from_toml_str`].
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read { source_name: name.clone(), error })?;
        let mut cfg = Self::from_toml_str(&text, &name)?;
        cfg.controller.rebase_paths(path.parent().unwrap_or(Path::new("")));
        Ok(cfg)
    }

    /// Checks every field's range (the controller through [`ControllerConfig::validate_named`]).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] for the first bad field.
    pub fn validate_named(&self, source_name: &str) -> Result<(), ConfigError> {
        let invalid = |b: Bad| ConfigError::Invalid {
            source_name: source_name.to_string(),
            key: b.key,
            value: b.value,
            problem: b.problem,
        };
        self.check().map_err(invalid)?;
        self.controller.validate_named(source_name).map_err(|e| match e {
            ConfigError::Invalid { source_name, key, value, problem } => {
                ConfigError::Invalid { source_name, key: format!("controller.{key}"), value, problem }
            }
            other => other,
        })
    }

    fn check(&self) -> Result<(), Bad> {
        let l = &self.link;
        if let Err(e) = l.address.parse::<Address>() {
            return Err(bad("link.address", format!("{:?}", l.address), e.to_string()));
        }
        for (key, v) in [
            ("link.system_id", l.system_id),
            ("link.component_id", l.component_id),
            ("link.autopilot_system_id", l.autopilot_system_id),
            ("link.autopilot_component_id", l.autopilot_component_id),
        ] {
            if v == 0 {
                return Err(bad(key, v, "must be within 1..=255 (0 is the broadcast id)"));
            }
        }
        if let Some(&z) = l.gcs_system_ids.iter().find(|&&z| z == 0) {
            return Err(bad("link.gcs_system_ids", z, "must be within 1..=255 (0 is the broadcast id)"));
        }
        if (l.system_id, l.component_id) == (l.autopilot_system_id, l.autopilot_component_id) {
            return Err(bad("link.component_id", l.component_id, "must differ from the autopilot's (system, component)"));
        }
        range_int("link.tlog_max_files", l.tlog_max_files as u64, 1, 10_000)?;
        range("link.heartbeat_period_s", l.heartbeat_period_s, 0.1, 5.0)?;
        range("link.link_loss_timeout_s", l.link_loss_timeout_s, 0.5, 60.0)?;
        range("link.range_dead_timeout_s", l.range_dead_timeout_s, 0.5, 60.0)?;
        if l.offboard_loss_timeout_s != 0.0 {
            range("link.offboard_loss_timeout_s", l.offboard_loss_timeout_s, 0.2, 5.0)?;
            // The stall bound must assume at least the loss timeout the autopilot is given.
            let d = &self.controller.descent;
            if d.stall_bound && d.stall_time_s < l.offboard_loss_timeout_s + 0.15 {
                return Err(bad(
                    "controller.descent.stall_time_s",
                    d.stall_time_s,
                    format!("must be at least link.offboard_loss_timeout_s ({}) + 0.15 s: the autopilot flies the last setpoint that long before it brakes", l.offboard_loss_timeout_s),
                ));
            }
        }
        range("link.command_ack_timeout_s", l.command_ack_timeout_s, 0.05, 10.0)?;
        range_int("link.command_retries", l.command_retries as u64, 0, 10)?;
        range("link.setpoint_rate_hz", l.setpoint_rate_hz, 10.0, 50.0)?;

        if self.socket.path.as_os_str().is_empty() {
            return Err(bad("socket.path", "\"\"", "must not be empty"));
        }
        range_int("socket.max_clients", self.socket.max_clients as u64, 1, 1024)?;
        range("socket.idle_timeout_s", self.socket.idle_timeout_s, 1.0, 86_400.0)?;

        let g = &self.logs;
        if !["error", "warn", "info", "debug", "trace"].contains(&g.level.as_str()) {
            return Err(bad("logs.level", format!("{:?}", g.level), "must be one of error, warn, info, debug, trace"));
        }
        if g.csv && g.dir.as_os_str().is_empty() {
            return Err(bad("logs.dir", "\"\"", "must not be empty while logs.csv is true"));
        }
        range_int("logs.csv_max_file_bytes", g.csv_max_file_bytes, 10_000, 10_000_000_000)?;
        range_int("logs.csv_max_files", g.csv_max_files as u64, 1, 1000)?;

        let m = &self.mission;
        range("mission.takeoff_alt_m", m.takeoff_alt_m, 0.5, 100.0)?;
        range("mission.offboard_min_stream_s", m.offboard_min_stream_s, 1.0, 10.0)?;
        range("mission.offboard_confirm_timeout_s", m.offboard_confirm_timeout_s, 0.5, 10.0)?;
        range_int("mission.disarm_attempts", m.disarm_attempts as u64, 1, 20)?;
        range("mission.disarm_retry_s", m.disarm_retry_s, 0.2, 10.0)?;
        range("mission.land_detector_patience_s", m.land_detector_patience_s, 1.0, 60.0)?;
        range_int("mission.reengage_attempts", m.reengage_attempts as u64, 0, 10)?;
        range("mission.reengage_window_s", m.reengage_window_s, 1.0, 600.0)?;
        range("mission.reengage_min_height_m", m.reengage_min_height_m, 0.0, 20.0)?;

        let c = &self.camera;
        range_int("camera.width", c.width, 16, 8192)?;
        range_int("camera.height", c.height, 16, 8192)?;
        range_int("camera.fps", c.fps, 1, 240)?;
        range("camera.replay_rate_hz", c.replay_rate_hz, 0.0, 1000.0)?;
        range("camera.max_reprojection_px", c.max_reprojection_px, 0.1, 20.0)?;
        range("camera.dead_timeout_s", c.dead_timeout_s, 0.5, 60.0)?;
        if let Err((field, problem)) = c.detector.validate() {
            let value = problem.split(' ').next().unwrap_or("").to_string();
            let problem = problem.split_once(' ').map(|x| x.1).unwrap_or("").to_string();
            return Err(bad(&format!("camera.detector.{field}"), value, problem));
        }
        match c.source {
            CameraSourceKind::None => {}
            CameraSourceKind::V4l2 => {
                if c.device.is_empty() {
                    return Err(bad("camera.device", "\"\"", "must name a V4L2 device (/dev/video0)"));
                }
                if c.format == crate::vision::v4l2::CaptureFormat::Yuyv && c.width % 2 != 0 {
                    return Err(bad("camera.width", c.width, "must be even for yuyv"));
                }
                let cam = &self.controller.camera;
                if c.calibration_file.is_none() && (cam.width_px, cam.height_px) != (c.width, c.height) {
                    return Err(bad(
                        "camera.width",
                        c.width,
                        format!("{}x{} differs from the calibration's {}x{} ([controller.camera])", c.width, c.height, cam.width_px, cam.height_px),
                    ));
                }
            }
            CameraSourceKind::Stream => {
                if let Err(e) = c.stream_address.parse::<std::net::SocketAddr>() {
                    return Err(bad("camera.stream_address", format!("{:?}", c.stream_address), format!("must be IP:PORT ({e})")));
                }
            }
            CameraSourceKind::Replay => {
                if c.replay_dir.is_none() {
                    return Err(bad("camera.replay_dir", "none", "must be set for source = \"replay\""));
                }
            }
        }
        Ok(())
    }

    /// Validates and resolves what needs more than the text: the address, the signing key file,
    /// the controller's gains file (whose trained alpha then replaces `controller.descent.alpha`),
    /// the camera's calibration file (it replaces `[controller.camera]`), the replay directory.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming `link.signing_key_file` when the key cannot be read or
    /// is not 64 hex digits, `controller.gains_file` when the gains file cannot be read or is
    /// invalid, `camera.calibration_file` when it does not load or its size differs from the
    /// capture size, `camera.replay_dir` when it is not a directory (and any error of
    /// [`DaemonConfig::validate_named`]).
    pub fn resolve(mut self, source_name: &str) -> Result<Resolved, ConfigError> {
        self.validate_named(source_name)?;
        let gains = self.controller.load_gains_file(source_name, "controller.")?;
        let address = self.link.address.parse::<Address>().expect("validated");
        let signing = match &self.link.signing_key_file {
            None => None,
            Some(path) => {
                let mut key = SigningKey::load(path).map_err(|e| ConfigError::Invalid {
                    source_name: source_name.to_string(),
                    key: "link.signing_key_file".into(),
                    value: format!("{:?}", path.display().to_string()),
                    problem: e.to_string(),
                })?;
                key.allow_unsigned = self.link.allow_unsigned;
                Some(key)
            }
        };
        let mut config = self;
        if let Some(path) = config.camera.calibration_file.clone() {
            let invalid = |problem: String| ConfigError::Invalid {
                source_name: source_name.to_string(),
                key: "camera.calibration_file".into(),
                value: format!("{:?}", path.display().to_string()),
                problem,
            };
            let model = crate::vision::calib::load_camera_info(&path).map_err(|e| invalid(e.to_string()))?;
            let c = &config.camera;
            if c.source == CameraSourceKind::V4l2 && (model.width_px, model.height_px) != (c.width, c.height) {
                return Err(invalid(format!("calibrated at {}x{}, camera.width/height ask for {}x{}", model.width_px, model.height_px, c.width, c.height)));
            }
            config.controller.camera = model;
        }
        if config.camera.source == CameraSourceKind::Replay {
            let dir = config.camera.replay_dir.clone().expect("validated");
            if !dir.is_dir() {
                return Err(ConfigError::Invalid {
                    source_name: source_name.to_string(),
                    key: "camera.replay_dir".into(),
                    value: format!("{:?}", dir.display().to_string()),
                    problem: "is not a directory".into(),
                });
            }
        }
        Ok(Resolved { config, address, signing, gains, source_name: source_name.to_string() })
    }
}

impl Resolved {
    /// The link's configuration (tlog path and epoch are set by the daemon).
    pub fn link_config(&self) -> LinkConfig {
        let l = &self.config.link;
        let mut c = LinkConfig::new(self.address.clone());
        c.system_id = l.system_id;
        c.component_id = l.component_id;
        c.target_system = l.autopilot_system_id;
        c.target_component = l.autopilot_component_id;
        c.heartbeat_period = Duration::from_secs_f64(l.heartbeat_period_s);
        c.link_loss_timeout = Duration::from_secs_f64(l.link_loss_timeout_s);
        c.command = CommandConfig {
            ack_timeout: Duration::from_secs_f64(l.command_ack_timeout_s),
            retries: l.command_retries,
            ..CommandConfig::default()
        };
        c.signing = self.signing.clone();
        c.setpoint_frame = match l.setpoint_frame {
            SetpointFrameName::BodyNed => SetpointFrame::BodyNed,
            SetpointFrameName::LocalNed => SetpointFrame::LocalNed,
        };
        c
    }
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, column)
}

/// The dotted key at a byte offset: the nearest `[table]` header above it, plus the key on the
/// offset's line (`link.address`), or the header itself when the offset is on a header line.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let line_start = text[..offset].rfind('\n').map(|i| i + 1).unwrap_or(0);
    let line_end = text[offset..].find('\n').map(|i| offset + i).unwrap_or(text.len());
    let line = text[line_start..line_end].trim();
    let header = |l: &str| -> Option<String> {
        let l = l.trim();
        let inner = l.strip_prefix("[[").and_then(|r| r.split("]]").next()).or_else(|| l.strip_prefix('[').and_then(|r| r.split(']').next()))?;
        Some(inner.trim().to_string())
    };
    if line.starts_with('[') {
        return header(line);
    }
    let key = line.split('=').next()?.trim().trim_matches('"');
    if key.is_empty() || key.starts_with('#') {
        return None;
    }
    let table = text[..line_start].lines().rev().find_map(|l| if l.trim_start().starts_with('[') { header(l) } else { None });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_and_example_configs_are_valid() {
        let e = DaemonConfig::embedded();
        assert!(e.link.address.starts_with("udpout:127.0.0.1:"), "{}", e.link.address);
        let drone = DaemonConfig::from_toml_str(include_str!("../../config/boatland.toml"), "boatland.toml").unwrap();
        assert_eq!(drone.link.address, "serial:/dev/ttyTHS1:921600");
        assert_eq!(drone.socket.path, PathBuf::from("/run/boatland/boatland.sock"));
        // Everything written back parses back to the same config.
        let text = toml::to_string_pretty(&drone).unwrap();
        assert_eq!(DaemonConfig::from_toml_str(&text, "x").unwrap(), drone);
    }

    fn err(text: &str) -> String {
        DaemonConfig::from_toml_str(text, "f.toml").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_key_and_problem() {
        let e = err("[link]\naddress = \"udp:1.2.3.4:5\"\n");
        assert!(e.starts_with("f.toml: link.address = \"udp:1.2.3.4:5\": "), "{e}");
        assert!(e.contains("unknown scheme"), "{e}");
        let e = err("[link]\nsetpoint_rate_hz = 5.0\n");
        assert_eq!(e, "f.toml: link.setpoint_rate_hz = 5: must be within 10..=50");
        let e = err("[logs]\nlevel = \"loud\"\n");
        assert!(e.starts_with("f.toml: logs.level = \"loud\": must be one of"), "{e}");
        // Unknown key: parse error with its position and dotted key.
        let e = err("[socket]\npath = \"/tmp/x\"\nmode = 1\n");
        assert!(e.starts_with("f.toml:3:1: socket.mode: unknown field `mode`"), "{e}");
        // Wrong type.
        let e = err("[mission]\ntakeoff_alt_m = \"high\"\n");
        assert!(e.starts_with("f.toml:2:17: mission.takeoff_alt_m: invalid type"), "{e}");
        // The controller's keys are prefixed.
        let e = err("[controller.control]\nrate_hz = 1000.0\n");
        assert_eq!(e, "f.toml: controller.control.rate_hz = 1000: must be within 5..=200");
        let e = err("[controller.descent]\nv_max = 1.0\n");
        assert!(e.starts_with("f.toml:2:1: controller.descent.v_max: unknown field"), "{e}");
        // The stall bound must assume the autopilot's loss timeout; off, it needs nothing.
        let e = err("[link]\noffboard_loss_timeout_s = 1.0\n");
        assert!(e.starts_with("f.toml: controller.descent.stall_time_s = 0.95: must be at least link.offboard_loss_timeout_s (1) + 0.15 s"), "{e}");
        DaemonConfig::from_toml_str("[link]\noffboard_loss_timeout_s = 1.0\n[controller.descent]\nstall_time_s = 1.15\n", "f").unwrap();
        DaemonConfig::from_toml_str("[link]\noffboard_loss_timeout_s = 1.0\n[controller.descent]\nstall_bound = false\n", "f").unwrap();
        let e = err("[mission]\nreengage_min_height_m = -1.0\n");
        assert_eq!(e, "f.toml: mission.reengage_min_height_m = -1: must be within 0..=20");
        // Unknown section.
        let e = err("[linc]\naddress = \"x\"\n");
        assert!(e.contains("linc"), "{e}");
    }

    #[test]
    fn camera_section_is_checked() {
        let e = err("[camera]\nsource = \"stream\"\nstream_address = \"localhost\"\n");
        assert!(e.starts_with("f.toml: camera.stream_address = \"localhost\": must be IP:PORT"), "{e}");
        let e = err("[camera]\nsource = \"webcam\"\n");
        assert!(e.starts_with("f.toml:2:10: camera.source: unknown variant `webcam`"), "{e}");
        let e = err("[camera.detector]\ndecimation = 0.5\n");
        assert_eq!(e, "f.toml: camera.detector.decimation = 0.5: must be within 1..=8");
        let e = err("[camera]\nsource = \"v4l2\"\nwidth = 1280\nheight = 720\n");
        assert!(e.contains("camera.width = 1280: 1280x720 differs from the calibration's 640x480"), "{e}");
        let e = err("[camera]\nsource = \"replay\"\n");
        assert!(e.contains("camera.replay_dir"), "{e}");
        let e = err("[camera]\nmax_reprojection_px = 0\n");
        assert_eq!(e, "f.toml: camera.max_reprojection_px = 0: must be within 0.1..=20");
        let cfg = DaemonConfig::from_toml_str("[camera]\nsource = \"replay\"\nreplay_dir = \"/nonexistent\"\n", "f.toml").unwrap();
        assert!(cfg.resolve("f.toml").unwrap_err().to_string().contains("camera.replay_dir = \"/nonexistent\": is not a directory"));
        let cfg = DaemonConfig::from_toml_str("[camera]\nsource = \"stream\"\ncalibration_file = \"/nonexistent.yaml\"\n", "f.toml").unwrap();
        let e = cfg.resolve("f.toml").unwrap_err().to_string();
        assert!(e.starts_with("f.toml: camera.calibration_file = \"/nonexistent.yaml\": /nonexistent.yaml: "), "{e}");
        // A calibration file replaces [controller.camera].
        let dir = std::env::temp_dir().join(format!("boatland-camcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let model = crate::vision::camera::CameraModel { fx: 600.0, fy: 600.0, ..Default::default() };
        let file = dir.join("cam.yaml");
        crate::vision::calib::save_camera_info(&file, &model, "test").unwrap();
        let text = format!("[camera]\nsource = \"v4l2\"\ncalibration_file = {:?}\n", file.display().to_string());
        let r = DaemonConfig::from_toml_str(&text, "f.toml").unwrap().resolve("f.toml").unwrap();
        assert_eq!(r.config.controller.camera, model);
        std::fs::remove_dir_all(&dir).ok();
        // The stream example config is valid.
        let sim = DaemonConfig::from_toml_str(include_str!("../../config/sitl-camera.toml"), "sitl-camera.toml").unwrap();
        assert_eq!(sim.camera.source, CameraSourceKind::Stream);
    }

    #[test]
    fn signing_key_file_errors_name_the_key() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("boatland-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let key = dir.join("key");
        let text = format!("[link]\nsigning_key_file = {:?}\n", key.display().to_string());
        let resolve = || DaemonConfig::from_toml_str(&text, "f.toml").unwrap().resolve("f.toml");
        let mode = |m| std::fs::set_permissions(&key, std::fs::Permissions::from_mode(m)).unwrap();
        std::fs::write(&key, "abcd").unwrap();
        mode(0o600);
        let e = resolve().unwrap_err().to_string();
        assert!(e.starts_with("f.toml: link.signing_key_file = "), "{e}");
        std::fs::write(&key, "00".repeat(32)).unwrap();
        // Readable by others: refused, naming the key and the mode.
        mode(0o640);
        let e = resolve().unwrap_err().to_string();
        assert!(e.starts_with("f.toml: link.signing_key_file = ") && e.contains("mode 0640"), "{e}");
        mode(0o600);
        assert!(resolve().unwrap().signing.is_some());
        std::fs::remove_dir_all(&dir).ok();
    }
}
