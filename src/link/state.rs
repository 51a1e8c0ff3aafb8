//! The autopilot as the link sees it: heartbeat, mode, armed and landed state, attitude,
//! velocity, range height, each with the time it arrived; link loss and reboots.
//!
//! [`StateTracker`] is pure: it takes a message (or a clock tick) and the time `now`, and returns
//! what changed. The receive task publishes its [`VehicleState`] through a `watch` channel.
//! Times are `tokio::time::Instant`, so tests run it under `tokio::time::pause()` or with
//! instants they make themselves.

use std::time::Duration;

use boatland_dialect::boatland::{
    MavAutopilot, MavLandedState, MavModeFlag, MavSensorOrientation, MavState, MavType,
};
use boatland_dialect::{MavHeader, MavMessage};
use nalgebra::Vector3;
use tokio::time::Instant;

use crate::types::Attitude;

/// A value with the time it arrived at the link, and the autopilot's own `time_boot_ms` if the
/// message carried one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    pub value: T,
    /// Arrival time on the daemon's monotonic clock.
    pub received: Instant,
    /// The autopilot's timestamp (ms since its boot), when the message has one.
    pub time_boot_ms: Option<u32>,
}

impl<T> Stamped<T> {
    /// Age of the value at `now` (zero if `now` is earlier).
    pub fn age(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.received)
    }
}

/// The fields of the autopilot's HEARTBEAT.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    pub mavtype: MavType,
    pub autopilot: MavAutopilot,
    pub base_mode: MavModeFlag,
    pub custom_mode: u32,
    pub system_status: MavState,
}

impl Heartbeat {
    /// `MAV_MODE_FLAG_SAFETY_ARMED` of `base_mode`.
    pub fn armed(&self) -> bool {
        self.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    }

    /// PX4's main and sub mode, when the autopilot is PX4 and a custom mode is set.
    pub fn px4_mode(&self) -> Option<Px4Mode> {
        (self.autopilot == MavAutopilot::MAV_AUTOPILOT_PX4
            && self.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED))
        .then(|| Px4Mode::from_custom_mode(self.custom_mode))
    }
}

/// PX4's mode, decoded from HEARTBEAT `custom_mode`: main mode in bits 16–23, sub mode in bits
/// 24–31 (px4_custom_mode.h).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Px4Mode {
    pub main: u8,
    pub sub: u8,
}

impl Px4Mode {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    pub const SUB_AUTO_READY: u8 = 1;
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_MISSION: u8 = 4;
    pub const SUB_AUTO_RTL: u8 = 5;
    pub const SUB_AUTO_LAND: u8 = 6;

    /// OFFBOARD (main 6).
    pub const OFFBOARD: Px4Mode = Px4Mode { main: Self::MAIN_OFFBOARD, sub: 0 };
    /// Hold: AUTO.LOITER (what PX4 boots into).
    pub const HOLD: Px4Mode = Px4Mode { main: Self::MAIN_AUTO, sub: Self::SUB_AUTO_LOITER };
    /// AUTO.LAND.
    pub const LAND: Px4Mode = Px4Mode { main: Self::MAIN_AUTO, sub: Self::SUB_AUTO_LAND };
    /// AUTO.RTL (PX4's offboard-loss failsafe with no RC).
    pub const RTL: Px4Mode = Px4Mode { main: Self::MAIN_AUTO, sub: Self::SUB_AUTO_RTL };
    /// AUTO.TAKEOFF (where `MAV_CMD_NAV_TAKEOFF` puts the vehicle).
    pub const TAKEOFF: Px4Mode = Px4Mode { main: Self::MAIN_AUTO, sub: Self::SUB_AUTO_TAKEOFF };

    /// Decodes `custom_mode`.
    pub fn from_custom_mode(custom_mode: u32) -> Self {
        Self { main: ((custom_mode >> 16) & 0xFF) as u8, sub: ((custom_mode >> 24) & 0xFF) as u8 }
    }

    /// Encodes back into `custom_mode`.
    pub fn custom_mode(self) -> u32 {
        ((self.main as u32) << 16) | ((self.sub as u32) << 24)
    }

    pub fn is_offboard(self) -> bool {
        self.main == Self::MAIN_OFFBOARD
    }

    /// A readable name (`"AUTO.LOITER"`, `"OFFBOARD"`, ...).
    pub fn name(self) -> String {
        let main = match self.main {
            1 => "MANUAL",
            2 => "ALTCTL",
            3 => "POSCTL",
            4 => "AUTO",
            5 => "ACRO",
            6 => "OFFBOARD",
            7 => "STABILIZED",
            8 => "RATTITUDE",
            _ => return format!("main {} sub {}", self.main, self.sub),
        };
        if self.main != Self::MAIN_AUTO {
            return main.to_string();
        }
        let sub = match self.sub {
            1 => "READY",
            2 => "TAKEOFF",
            3 => "LOITER",
            4 => "MISSION",
            5 => "RTL",
            6 => "LAND",
            8 => "FOLLOW_TARGET",
            9 => "PRECLAND",
            _ => return format!("AUTO sub {}", self.sub),
        };
        format!("AUTO.{sub}")
    }
}

/// Whether we hear the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkStatus {
    /// No heartbeat from the autopilot yet.
    #[default]
    Waiting,
    /// Heartbeats arrive.
    Up,
    /// No heartbeat for the configured link-loss time.
    Lost,
}

/// What the tracker noticed; the link re-asks its message streams on `Found`, `Regained` and
/// `Rebooted`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkEvent {
    /// First heartbeat of the autopilot.
    Found,
    /// No heartbeat for the link-loss time.
    Lost,
    /// Heartbeats again after `Lost`.
    Regained,
    /// The autopilot's `time_boot_ms` went backwards: it rebooted (maybe within the loss time).
    Rebooted,
    /// HEARTBEAT's mode or armed flag changed.
    ModeChanged,
}

/// A range-sensor reading from `DISTANCE_SENSOR`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Distance along the sensor's axis, metres (the message's `current_distance` is in cm).
    pub distance_m: f64,
    /// The sensor's valid interval, metres.
    pub min_m: f64,
    pub max_m: f64,
    /// The reading was below `min_m` (`distance_m` is then `min_m`).
    pub below_min: bool,
}

/// Everything the link knows about the autopilot. `None` until the first message of its kind.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VehicleState {
    /// Link status (heartbeat seen, lost).
    pub link: LinkStatus,
    /// The last HEARTBEAT.
    pub heartbeat: Option<Stamped<Heartbeat>>,
    /// Armed, from HEARTBEAT `base_mode`.
    pub armed: Option<bool>,
    /// PX4 main/sub mode, from HEARTBEAT `custom_mode` (PX4 autopilots only).
    pub px4_mode: Option<Px4Mode>,
    /// EXTENDED_SYS_STATE's landed state. Pair it with `armed`: PX4 has been seen stuck in LANDING.
    pub landed_state: Option<Stamped<MavLandedState>>,
    /// ATTITUDE: Euler angles and body rates.
    pub attitude: Option<Stamped<Attitude>>,
    /// LOCAL_POSITION_NED position, metres.
    pub position_ned_m: Option<Stamped<Vector3<f64>>>,
    /// LOCAL_POSITION_NED velocity, m/s.
    pub velocity_ned_mps: Option<Stamped<Vector3<f64>>>,
    /// The downward range sensor (DISTANCE_SENSOR with orientation PITCH_270), in range only.
    pub range: Option<Stamped<Range>>,
    /// Boots of the autopilot seen: 1 after the first heartbeat, +1 per detected reboot.
    pub boots: u32,
    /// The least TIMESYNC round trip to the autopilot over the last
    /// [`ROUND_TRIP_WINDOW`] answers, s (`None` until one is answered).
    pub round_trip_s: Option<f64>,
}

/// How many TIMESYNC answers the least round trip is taken over (the link sends one request a
/// second: a minute of them follows a radio whose delay changes, and one fast answer, which is
/// the truth for the least delay, is kept that long).
pub const ROUND_TRIP_WINDOW: usize = 60;

/// Tolerance before a smaller `time_boot_ms` counts as a reboot: messages of different streams
/// can arrive slightly out of order over UDP.
pub const REBOOT_BACKSTEP_MS: u32 = 1_000;

/// Turns autopilot messages into [`VehicleState`] and [`LinkEvent`]s. Pure.
#[derive(Debug, Clone)]
pub struct StateTracker {
    /// The autopilot's system id (PX4 and ArduPilot default: 1).
    pub target_system: u8,
    /// The autopilot's component id (`MAV_COMP_ID_AUTOPILOT1` = 1).
    pub target_component: u8,
    /// No heartbeat for this long means the link is lost (default 3 s: three missed 1 Hz beats).
    pub loss_timeout: Duration,
    state: VehicleState,
    last_boot_ms: Option<u32>,
    /// The last TIMESYNC round trips, s, newest last.
    round_trips: std::collections::VecDeque<f64>,
    /// When anything from the autopilot last arrived (the link-loss timer).
    last_heard: Option<Instant>,
}

impl StateTracker {
    pub fn new(target_system: u8, target_component: u8, loss_timeout: Duration) -> Self {
        Self {
            target_system,
            target_component,
            loss_timeout,
            state: VehicleState::default(),
            last_boot_ms: None,
            round_trips: std::collections::VecDeque::with_capacity(ROUND_TRIP_WINDOW),
            last_heard: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// A TIMESYNC round trip of `rtt_s` was measured: the state's `round_trip_s` becomes the
    /// least of the last [`ROUND_TRIP_WINDOW`] (non-finite or negative ones are dropped).
    pub fn on_round_trip(&mut self, rtt_s: f64) {
        if !(rtt_s.is_finite() && rtt_s >= 0.0) {
            return;
        }
        if self.round_trips.len() == ROUND_TRIP_WINDOW {
            self.round_trips.pop_front();
        }
        self.round_trips.push_back(rtt_s);
        self.state.round_trip_s = self.round_trips.iter().copied().reduce(f64::min);
    }

    /// The autopilot's system id.
    pub fn target_system(&self) -> u8 {
        self.target_system
    }

    /// Whether a frame's sender is the autopilot we track.
    pub fn is_autopilot(&self, header: &MavHeader) -> bool {
        header.system_id == self.target_system as u32 && header.component_id == self.target_component
    }

    /// Applies one message received at `now`. Messages from other senders must not be passed
    /// (see [`StateTracker::is_autopilot`]); they are ignored if they are. Returns the events
    /// (in order) and whether the state changed.
    pub fn on_message(&mut self, header: &MavHeader, msg: &MavMessage, now: Instant) -> (Vec<LinkEvent>, bool) {
        let mut events = Vec::new();
        if !self.is_autopilot(header) {
            return (events, false);
        }
        self.last_heard = Some(now);
        let s = &mut self.state;
        let boot_ms = match msg {
            MavMessage::HEARTBEAT(hb) => {
                let h = Heartbeat {
                    mavtype: hb.mavtype,
                    autopilot: hb.autopilot,
                    base_mode: hb.base_mode,
                    custom_mode: hb.custom_mode,
                    system_status: hb.system_status,
                };
                match s.link {
                    LinkStatus::Waiting => {
                        s.boots = 1;
                        events.push(LinkEvent::Found);
                    }
                    LinkStatus::Lost => events.push(LinkEvent::Regained),
                    LinkStatus::Up => {}
                }
                s.link = LinkStatus::Up;
                let armed = Some(h.armed());
                let mode = h.px4_mode();
                if s.heartbeat.is_some() && (s.armed != armed || s.px4_mode != mode || s.heartbeat.map(|x| x.value.custom_mode) != Some(h.custom_mode)) {
                    events.push(LinkEvent::ModeChanged);
                }
                s.armed = armed;
                s.px4_mode = mode;
                s.heartbeat = Some(Stamped { value: h, received: now, time_boot_ms: None });
                None
            }
            MavMessage::EXTENDED_SYS_STATE(m) => {
                s.landed_state = Some(Stamped { value: m.landed_state, received: now, time_boot_ms: None });
                None
            }
            MavMessage::ATTITUDE(m) => {
                let a = Attitude {
                    roll_rad: m.roll as f64,
                    pitch_rad: m.pitch as f64,
                    yaw_rad: m.yaw as f64,
                    roll_rate_radps: m.rollspeed as f64,
                    pitch_rate_radps: m.pitchspeed as f64,
                    yaw_rate_radps: m.yawspeed as f64,
                };
                s.attitude = Some(Stamped { value: a, received: now, time_boot_ms: Some(m.time_boot_ms) });
                Some(m.time_boot_ms)
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                let t = Some(m.time_boot_ms);
                s.position_ned_m = Some(Stamped { value: Vector3::new(m.x as f64, m.y as f64, m.z as f64), received: now, time_boot_ms: t });
                s.velocity_ned_mps = Some(Stamped { value: Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64), received: now, time_boot_ms: t });
                Some(m.time_boot_ms)
            }
            MavMessage::DISTANCE_SENSOR(m) => {
                // Downward sensors only; a reading above max is "no reading" (LiDAR-Lite
                // reports max + 1 when it sees nothing). One below min is "closer than min": PX4
                // SIH reads 0 cm with its feet on the deck (AUTOPILOTS.md), so it is delivered as
                // the minimum itself, the farthest the surface can be (`below_min` says so).
                if m.orientation == MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270 && m.current_distance <= m.max_distance {
                    let below_min = m.current_distance < m.min_distance;
                    let r = Range {
                        distance_m: m.current_distance.max(m.min_distance) as f64 / 100.0,
                        below_min,
                        min_m: m.min_distance as f64 / 100.0,
                        max_m: m.max_distance as f64 / 100.0,
                    };
                    s.range = Some(Stamped { value: r, received: now, time_boot_ms: Some(m.time_boot_ms) });
                }
                Some(m.time_boot_ms)
            }
            _ => return (events, false),
        };
        if let Some(t) = boot_ms {
            if let Some(last) = self.last_boot_ms {
                if t.saturating_add(REBOOT_BACKSTEP_MS) < last {
                    self.state.boots += 1;
                    events.push(LinkEvent::Rebooted);
                    self.last_boot_ms = Some(t);
                } else {
                    self.last_boot_ms = Some(last.max(t));
                }
            } else {
                self.last_boot_ms = Some(t);
            }
        }
        (events, true)
    }

    /// Checks the link-loss timer at `now`: the link is lost when nothing from the autopilot
    /// arrived for `loss_timeout` (it is found, and regained, by a heartbeat). Not the heartbeat
    /// alone: at 1 Hz, three in a row are lost 3 % of the time at 30 % loss, which stopped a
    /// landing while ATTITUDE came in at 100 Hz (`boatland-sim faults`, loss-30).
    pub fn on_tick(&mut self, now: Instant) -> Option<LinkEvent> {
        self.state.heartbeat?;
        let heard = self.last_heard?;
        if self.state.link == LinkStatus::Up && now.saturating_duration_since(heard) >= self.loss_timeout {
            self.state.link = LinkStatus::Lost;
            return Some(LinkEvent::Lost);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland_dialect::boatland::*;

    fn hdr() -> MavHeader {
        MavHeader { system_id: 1, component_id: 1, sequence: 0 }
    }

    fn hb(armed: bool, mode: Px4Mode) -> MavMessage {
        crate::link::px4::heartbeat(armed, mode)
    }

    fn att(t: u32) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, roll: 0.1, yawspeed: 0.5, ..Default::default() })
    }

    #[test]
    fn px4_custom_mode_decoding() {
        assert_eq!(Px4Mode::from_custom_mode(0x0304_0000), Px4Mode::HOLD);
        assert_eq!(Px4Mode::from_custom_mode(6 << 16), Px4Mode::OFFBOARD);
        assert_eq!(Px4Mode::RTL.custom_mode(), 0x0504_0000);
        assert_eq!(Px4Mode::HOLD.name(), "AUTO.LOITER");
        assert_eq!(Px4Mode::OFFBOARD.name(), "OFFBOARD");
    }

    #[test]
    fn heartbeat_mode_armed_and_loss_at_exactly_the_timeout() {
        let t0 = Instant::now();
        let mut tr = StateTracker::new(1, 1, Duration::from_secs(3));
        let (ev, _) = tr.on_message(&hdr(), &hb(false, Px4Mode::HOLD), t0);
        assert_eq!(ev, vec![LinkEvent::Found]);
        assert_eq!(tr.state().armed, Some(false));
        assert_eq!(tr.state().px4_mode, Some(Px4Mode::HOLD));
        let (ev, _) = tr.on_message(&hdr(), &hb(true, Px4Mode::OFFBOARD), t0 + Duration::from_secs(1));
        assert_eq!(ev, vec![LinkEvent::ModeChanged]);
        let last = t0 + Duration::from_secs(1);
        assert_eq!(tr.on_tick(last + Duration::from_secs(3) - Duration::from_micros(1)), None);
        assert_eq!(tr.state().link, LinkStatus::Up);
        assert_eq!(tr.on_tick(last + Duration::from_secs(3)), Some(LinkEvent::Lost));
        assert_eq!(tr.on_tick(last + Duration::from_secs(4)), None, "reported once");
        let (ev, _) = tr.on_message(&hdr(), &hb(true, Px4Mode::OFFBOARD), last + Duration::from_secs(5));
        assert_eq!(ev, vec![LinkEvent::Regained]);
    }

    #[test]
    fn reboot_from_time_boot_ms_going_backwards() {
        let t0 = Instant::now();
        let mut tr = StateTracker::new(1, 1, Duration::from_secs(3));
        tr.on_message(&hdr(), &hb(false, Px4Mode::HOLD), t0);
        assert_eq!(tr.on_message(&hdr(), &att(50_000), t0).0, vec![]);
        assert_eq!(tr.on_message(&hdr(), &att(49_500), t0).0, vec![], "small reorder tolerated");
        assert_eq!(tr.on_message(&hdr(), &att(200), t0).0, vec![LinkEvent::Rebooted]);
        assert_eq!(tr.state().boots, 2);
        let a = tr.state().attitude.unwrap();
        assert_eq!((a.value.roll_rad as f32, a.time_boot_ms), (0.1, Some(200)));
    }

    #[test]
    fn range_in_metres_downward_in_range_only() {
        let t0 = Instant::now();
        let mut tr = StateTracker::new(1, 1, Duration::from_secs(3));
        let ds = |cm: u16, o| {
            MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
                time_boot_ms: 10,
                min_distance: 5,
                max_distance: 4000,
                current_distance: cm,
                orientation: o,
                ..Default::default()
            })
        };
        tr.on_message(&hdr(), &ds(253, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270), t0);
        assert_eq!(tr.state().range.unwrap().value.distance_m, 2.53);
        tr.on_message(&hdr(), &ds(4001, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270), t0);
        tr.on_message(&hdr(), &ds(100, MavSensorOrientation::MAV_SENSOR_ROTATION_NONE), t0);
        assert_eq!(tr.state().range.unwrap().value.distance_m, 2.53);
        // PX4 SIH on the deck: 0 cm, below the 5 cm minimum: "at most 5 cm".
        tr.on_message(&hdr(), &ds(0, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270), t0);
        let r = tr.state().range.unwrap().value;
        assert_eq!((r.distance_m, r.below_min), (0.05, true));
    }

    #[test]
    fn other_senders_are_ignored() {
        let mut tr = StateTracker::new(1, 1, Duration::from_secs(3));
        let other = MavHeader { system_id: 1, component_id: 100, sequence: 0 };
        let (ev, changed) = tr.on_message(&other, &hb(true, Px4Mode::HOLD), Instant::now());
        assert!(ev.is_empty() && !changed);
        assert_eq!(tr.state().link, LinkStatus::Waiting);
    }
}
