//! PX4's commander and navigator as a companion computer sees them: arming, modes, the OFFBOARD
//! rules and failsafe, take-off, land, RTL, hold, the land detector and auto-disarm.
//!
//! Pure: no I/O, no clock. Every call takes `now_s` (seconds since the mock's boot) and a
//! [`VehicleView`] of the world; [`Px4::update`] returns the velocity setpoint the world's
//! PX4-like velocity controller flies. Each rule cites its PX4 parameter (AUTOPILOTS.md):
//!
//! | rule | PX4 parameter | default here |
//! |---|---|---|
//! | OFFBOARD needs setpoints at > 2 Hz for more than ~1 s | (commander) | gap < 0.5 s, stream ≥ 1 s |
//! | offboard loss after this long without setpoints | `COM_OF_LOSS_T` | 1 s |
//! | action on offboard loss (no RC) | `COM_OBL_RC_ACT` | RTL (hold / land selectable) |
//! | disarm this long after landing (+ the detector's hysteresis) | `COM_DISARM_LAND` | 2 s + 0.4 s |
//! | disarm this long after arming without take-off | `COM_DISARM_PRFLT` | 10 s |
//! | motors spool up before any climb | `COM_SPOOLUP_TIME` | 1 s |
//! | take-off ramp of the climb-rate limit | `MPC_TKO_RAMP_T` | 3 s |
//! | take-off climb rate, default height | `MPC_TKO_SPEED`, `MIS_TAKEOFF_ALT` | 1.5 m/s, 2.5 m |
//! | take-off's approach to its altitude (ground → 4 m hover 8–11 s on SIH) | (flight task) | P 0.45 /s |
//! | `NAV_TAKEOFF` param7 is AMSL; home AMSL | (navigator), SIH home | 489 m |
//! | land descent rate | `MPC_LAND_SPEED` | 0.7 m/s |
//! | horizontal position gain (hold, land, RTL) | `MPC_XY_P` | 0.95 /s |
//! | RTL cruise speed | `MPC_XY_CRUISE` | 5 m/s |
//! | Hold's braking: jerk, horizontal / vertical acceleration | `MPC_JERK_AUTO`, `MPC_ACC_HOR`, `MPC_ACC_DOWN_MAX` | 4 m/s³, 3, 3 m/s² |
//!
//! Hold does not stop at once: PX4's auto flight task starts its jerk-limited trajectory from
//! the vehicle's estimated velocity and acceleration (leaving OFFBOARD; `FlightTaskAuto::
//! activate`) and brakes along it ([`Brake`]; its acceleration fed forward as a 0.3 s velocity
//! lead, since the world's drone follows velocities only), holding where it comes to rest.
//! Measured on PX4 SIH (a companion frozen in its final descent, 2026-12-22): Hold entered at
//! 1.2-1.3 m/s down came to rest 0.67-1.02 s and 0.56-0.91 m later (9 flights; one entered with
//! +1.2 m/s² of the descent still on took 1.2 s and 1.16 m, and touched its ground at 1.13 m/s
//! from 1.0 m up); the world's drone under this Hold: 0.90 s and 0.77 m from 1.22 m/s. A mock
//! that stopped at once (its earlier Hold: a P gain on the point of entry) made a frozen
//! companion look safe where PX4 hits the deck.
//!
//! Observed on PX4 SIH (AUTOPILOTS.md) and imitated: `NAV_TAKEOFF` param7 is an altitude above
//! mean sea level (NaN: `MIS_TAKEOFF_ALT` above the vehicle); one at or below the vehicle's own
//! altitude is ACCEPTED, "Already higher than takeoff altitude", the vehicle stays on the ground
//! in AUTO.TAKEOFF and `COM_DISARM_PRFLT` disarms it. A disarm while the land detector says
//! flying is refused (TEMPORARILY_REJECTED, "Disarming denied: not landed").
//!
//! The land detector follows PX4's `MulticopterLandDetector`: ground contact needs the vehicle
//! on the surface, not moving vertically (|v_z| < `LNDMC_Z_VEL_MAX`, 0.25 m/s) nor horizontally
//! (|v_xy| < `LNDMC_XY_VEL_MAX`, 1.5 m/s, on its own velocity estimate: on a moving deck that is
//! the boat's speed), and a commanded descent of at least 1.1 × `LNDMC_Z_VEL_MAX` (the offboard
//! velocity setpoint, or Land's `MPC_LAND_SPEED`), which winds the thrust down to the detector's
//! low-thrust threshold; held through its three hysteresis stages it is ON_GROUND
//! (`land_detect_s` after contact in Land, `land_detect_offboard_s` under an offboard press:
//! both measured on SIH). So an offboard companion that only hovers on the deck, or a boat
//! faster than 1.5 m/s, never gets ON_GROUND and its disarm is refused, as on PX4.
//!
//! Not modelled (documented simplifications): RC and manual modes (there is no RC, so armed
//! manual modes are refused), missions (AUTO.MISSION behaves as Hold and cannot be armed into),
//! `RTL_RETURN_ALT` (RTL returns at its current height, then lands at home — the fixed point in
//! the water where the vehicle armed, exactly as PX4's GPS home on a moving boat), yaw position
//! setpoints (only yaw *rate* is followed; a yaw angle is steered with a P gain of 1 /s).

use boatland::link::dialect::{MavFrame, MavLandedState, MavResult, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA};
use boatland::link::Px4Mode;
use nalgebra::Vector3;

/// The message ids the mock accepts unsigned when signing is on. PX4's documentation (signing,
/// 1.17+; AUTOPILOTS.md) says unsigned messages are rejected "with exceptions for
/// safety-critical messages" without listing them, and the PX4 SITL built here predates its
/// signing. Assumed: RADIO_STATUS (109) only, what a telemetry radio injects unsigned and the
/// one MAVLink's signing guide names as a candidate. A command, a setpoint or a heartbeat never
/// passes unsigned.
pub const UNSIGNED_ACCEPTED: &[u32] = &[109];

/// PX4's `COMPONENT_ARM_DISARM` param2 that skips the checks.
pub const FORCE_MAGIC: f32 = 21196.0;

/// What the offboard-loss failsafe switches to (`COM_OBL_RC_ACT`; with no RC PX4 takes RTL).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum LossAction {
    /// AUTO.RTL (PX4's path with no RC).
    Rtl,
    /// AUTO.LOITER.
    Hold,
    /// AUTO.LAND.
    Land,
}

/// The parameters a companion may set over MAVLink (`PARAM_SET`, answered by `PARAM_VALUE` as
/// PX4 does; integers byte-wise), by name, index and type: `COM_OBL_RC_ACT` (INT32) and
/// `COM_OF_LOSS_T` (REAL32). PX4 has about a thousand; the mock serves these two and answers
/// nothing for any other name, as PX4 for one it does not have. Not modelled: the manual
/// actions 0–2 and Terminate / Disarm (6, 7) of COM_OBL_RC_ACT; 0–2 are taken and fall back to
/// Return as PX4 does without RC, 6 and 7 are refused (the answer keeps the old value).
pub const MAVLINK_PARAMS: [&str; 2] = ["COM_OBL_RC_ACT", "COM_OF_LOSS_T"];

impl LossAction {
    /// `COM_OBL_RC_ACT` for this action (Return: PX4's default 0, Position, which falls back
    /// to Return without RC).
    pub fn com_obl_rc_act(self) -> i32 {
        match self {
            LossAction::Rtl => 0,
            LossAction::Land => 4,
            LossAction::Hold => 5,
        }
    }

    /// The action a `COM_OBL_RC_ACT` value gives without RC (`None`: not modelled).
    pub fn from_com_obl_rc_act(v: i32) -> Option<Self> {
        match v {
            0..=3 => Some(LossAction::Rtl),
            4 => Some(LossAction::Land),
            5 => Some(LossAction::Hold),
            _ => None,
        }
    }
}

/// The parameters of the rules (see the module table). Units in the names.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Params {
    pub offboard_loss_timeout_s: f64,
    pub offboard_loss_action: LossAction,
    /// `COM_OBL_RC_ACT` as last set (its action is `offboard_loss_action`); `None`: the value
    /// of `offboard_loss_action` ([`LossAction::com_obl_rc_act`]).
    pub com_obl_rc_act: Option<i32>,
    /// A stream counts as running while its setpoints are less than this apart (2 Hz).
    pub offboard_max_gap_s: f64,
    /// ... and has been running this long before OFFBOARD can be entered.
    pub offboard_min_stream_s: f64,
    pub disarm_land_s: f64,
    pub disarm_preflight_s: f64,
    pub spoolup_s: f64,
    pub takeoff_ramp_s: f64,
    pub takeoff_speed_mps: f64,
    pub takeoff_height_m: f64,
    pub land_speed_mps: f64,
    pub xy_p_per_s: f64,
    pub z_p_per_s: f64,
    pub cruise_speed_mps: f64,
    /// The land detector: ground contact (see the module doc) held this long = landed, in
    /// PX4's own Land (SIH: auto-disarm 2.4–2.9 s after touchdown, `COM_DISARM_LAND` 2 s).
    pub land_detect_s: f64,
    /// ... and under an offboard companion's descent setpoint (SIH, pressing at 0.3–0.5 m/s:
    /// ON_GROUND 3.2–4.1 s after contact, three flights; the thrust winds down more slowly
    /// than under Land's 0.7 m/s, and the range reads below its minimum on the ground, which
    /// triples the detector's hysteresis).
    pub land_detect_offboard_s: f64,
    /// `LNDMC_Z_VEL_MAX`: faster vertically is movement; a commanded descent must be at least
    /// 1.1 times this for ground contact, m/s.
    pub land_z_vel_max_mps: f64,
    /// `LNDMC_XY_VEL_MAX`: faster horizontally (on the estimate) is movement, m/s.
    pub land_xy_vel_max_mps: f64,
    /// ... and off it this long = in the air.
    pub air_detect_s: f64,
    /// Arming is refused (not ready) until this long after boot. 0 = ready at once, as PX4 SIH.
    pub prearm_delay_s: f64,
    /// The maximum climb rate the ramp grows to (`MPC_Z_VEL_MAX_UP`).
    pub max_up_speed_mps: f64,
    /// Take-off: the climb rate is this gain times the height still to climb (below
    /// `takeoff_speed_mps`), 1/s. PX4's take-off flight task slows down smoothly towards the
    /// altitude; 0.45 makes ground → 4 m hover take 8–11 s as on SIH.
    pub takeoff_approach_p_per_s: f64,
    /// The altitude above mean sea level of where the vehicle boots (its home), m. SIH: about
    /// 489. `NAV_TAKEOFF` param7, GLOBAL_POSITION_INT.alt and HOME_POSITION.altitude are on it.
    pub home_amsl_m: f64,
}

impl Default for Px4Params {
    fn default() -> Self {
        Self {
            offboard_loss_timeout_s: 1.0,
            offboard_loss_action: LossAction::Rtl,
            com_obl_rc_act: None,
            offboard_max_gap_s: 0.5,
            offboard_min_stream_s: 1.0,
            disarm_land_s: 2.0,
            disarm_preflight_s: 10.0,
            spoolup_s: 1.0,
            takeoff_ramp_s: 3.0,
            takeoff_speed_mps: 1.5,
            takeoff_height_m: 2.5,
            land_speed_mps: crate::episode::AUTOLAND_SPEED_MPS,
            xy_p_per_s: crate::episode::AUTOLAND_XY_P,
            z_p_per_s: 1.0,
            cruise_speed_mps: 5.0,
            land_detect_s: 0.65,
            land_detect_offboard_s: 3.5,
            land_z_vel_max_mps: 0.25,
            land_xy_vel_max_mps: 1.5,
            air_detect_s: 0.3,
            prearm_delay_s: 0.0,
            max_up_speed_mps: 3.0,
            takeoff_approach_p_per_s: 0.45,
            home_amsl_m: 489.0,
        }
    }
}

/// What the autopilot knows of the vehicle (its estimator: here the world's truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleView {
    pub position_ned_m: Vector3<f64>,
    pub velocity_ned_mps: Vector3<f64>,
    pub yaw_rad: f64,
    /// Resting on the deck (or crashed): ground contact.
    pub on_surface: bool,
}

/// A velocity (and yaw rate) for the world's velocity controller, NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control {
    pub velocity_ned_mps: Vector3<f64>,
    pub yaw_rate_radps: f64,
}

/// What happened in a call, for the caller to tell the companion (STATUSTEXT, an early
/// heartbeat) and to log.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    ModeChanged { from: Px4Mode, to: Px4Mode, reason: &'static str },
    Armed,
    Disarmed { reason: &'static str },
    Landed,
    InAir,
    /// `NAV_TAKEOFF` to an altitude the vehicle is already above (PX4's warning text).
    TakeoffAlreadyHigher,
    /// A disarm refused in flight (PX4's text: "Disarming denied: not landed").
    DisarmDenied,
}

/// What a setpoint message was taken for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointVerdict {
    /// Counted for the stream and, in OFFBOARD, flown.
    Accepted,
    /// `MAV_FRAME_BODY_OFFSET_NED` or another frame PX4 does not take: ignored.
    RejectedFrame,
    /// Not addressed to us.
    NotForUs,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    /// Velocity NED + yaw rate.
    Velocity(Vector3<f64>, f64),
    /// Position NED (P-controlled), yaw rate.
    Position(Vector3<f64>, f64),
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Px4 {
    pub params: Px4Params,
    armed: bool,
    armed_at_s: f64,
    mode: Px4Mode,
    mode_since_s: f64,
    /// Where hold / land / takeoff hold their horizontal position (and hold its height).
    hold_ned: Vector3<f64>,
    /// Hold's braking trajectory since the mode began (PX4's auto smoothing).
    brake: Option<Brake>,
    /// The offboard-loss failsafe's mode while it holds the vehicle for a user who chose
    /// OFFBOARD: PX4 goes back to OFFBOARD once the setpoints return.
    offboard_fallback: Option<Px4Mode>,
    /// The vehicle's acceleration, from its velocity between updates (PX4's estimate of it).
    accel_ned_mps2: Vector3<f64>,
    last_velocity: Option<(f64, Vector3<f64>)>,
    /// Take-off target NED z.
    takeoff_z: f64,
    home_ned: Vector3<f64>,
    took_off_since_arming: bool,
    /// Land detector output, its input (ground contact, see `land_detector`) and when that
    /// input last changed.
    landed: bool,
    contact_changed_s: f64,
    last_contact: bool,
    landed_since_s: f64,
    /// Take-off ramp start (the first climb request while landed after spool-up).
    ramp_start_s: Option<f64>,
    /// Setpoint stream bookkeeping.
    stream_start_s: Option<f64>,
    last_setpoint_s: Option<f64>,
    target: Option<Target>,
    /// Total setpoints accepted.
    pub setpoints: u64,
    /// Altitude above mean sea level of NED z = 0, m (the boot position is at `home_amsl_m`).
    origin_amsl_m: f64,
    events: Vec<Event>,
}

impl Px4 {
    /// PX4 at boot: disarmed, Hold; `on_surface` says whether it boots on the ground.
    pub fn new(params: Px4Params, view: &VehicleView) -> Self {
        Self {
            armed: false,
            armed_at_s: 0.0,
            mode: Px4Mode::HOLD,
            mode_since_s: 0.0,
            hold_ned: view.position_ned_m,
            brake: None,
            offboard_fallback: None,
            accel_ned_mps2: Vector3::zeros(),
            last_velocity: None,
            takeoff_z: view.position_ned_m.z,
            home_ned: view.position_ned_m,
            took_off_since_arming: false,
            landed: view.on_surface,
            contact_changed_s: 0.0,
            last_contact: view.on_surface,
            landed_since_s: 0.0,
            ramp_start_s: None,
            stream_start_s: None,
            last_setpoint_s: None,
            target: None,
            setpoints: 0,
            origin_amsl_m: params.home_amsl_m + view.position_ned_m.z,
            events: Vec::new(),
            params,
        }
    }

    /// PX4 after an in-flight start (a scenario that begins in the air): armed, flying, in
    /// Hold at the start pose, as if a take-off had just ended.
    pub fn new_in_air(params: Px4Params, view: &VehicleView) -> Self {
        let mut p = Self::new(params, view);
        p.armed = true;
        p.took_off_since_arming = true;
        p.landed = false;
        p
    }

    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn mode(&self) -> Px4Mode {
        self.mode
    }
    pub fn landed(&self) -> bool {
        self.landed
    }
    pub fn home_ned(&self) -> Vector3<f64> {
        self.home_ned
    }
    /// Altitude above mean sea level of NED z = 0, m: AMSL = this − z.
    pub fn origin_amsl_m(&self) -> f64 {
        self.origin_amsl_m
    }
    /// Seconds since the current mode began.
    pub fn mode_since_s(&self) -> f64 {
        self.mode_since_s
    }

    /// Takes the events that happened since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// EXTENDED_SYS_STATE's landed state: ON_GROUND from the land detector; in the air,
    /// TAKEOFF in AUTO.TAKEOFF, LANDING in AUTO.LAND and in RTL's descent, else IN_AIR.
    pub fn landed_state(&self, view: &VehicleView) -> MavLandedState {
        if self.landed {
            return MavLandedState::MAV_LANDED_STATE_ON_GROUND;
        }
        match self.mode {
            m if m == takeoff_mode() => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            Px4Mode::LAND => MavLandedState::MAV_LANDED_STATE_LANDING,
            Px4Mode::RTL if (view.position_ned_m - self.home_ned).xy().norm() < 1.0 => {
                MavLandedState::MAV_LANDED_STATE_LANDING
            }
            _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    }

    /// Whether a setpoint stream is running now (> 2 Hz, for at least the minimum time).
    pub fn stream_ok(&self, now_s: f64) -> bool {
        match (self.stream_start_s, self.last_setpoint_s) {
            (Some(start), Some(last)) => {
                now_s - last < self.params.offboard_max_gap_s && now_s - start >= self.params.offboard_min_stream_s
            }
            _ => false,
        }
    }

    /// Whether `mode` can run now (arming into it, or switching to it armed).
    fn can_run(&self, mode: Px4Mode, now_s: f64) -> bool {
        if mode.is_offboard() {
            return self.stream_ok(now_s);
        }
        mode.main == Px4Mode::MAIN_AUTO
            && matches!(mode.sub, Px4Mode::SUB_AUTO_TAKEOFF | Px4Mode::SUB_AUTO_LOITER | Px4Mode::SUB_AUTO_RTL | Px4Mode::SUB_AUTO_LAND)
    }

    fn set_mode(&mut self, now_s: f64, mode: Px4Mode, view: &VehicleView, reason: &'static str) {
        if mode == self.mode {
            return;
        }
        let from = self.mode;
        self.mode = mode;
        self.mode_since_s = now_s;
        self.offboard_fallback = None;
        self.hold_ned = view.position_ned_m;
        // PX4's trajectory starts from the last flight task's setpoint, and where it has none
        // (OFFBOARD is no flight task: `FlightModeManager::switchTask` passes an empty one) from
        // the vehicle's estimated velocity and acceleration (`FlightTaskAuto::activate`). The
        // mock takes the vehicle's own for every mode. (The take-off's own approach ends at its
        // altitude: Hold then holds that.)
        self.brake = (mode == Px4Mode::HOLD && !self.landed && from != takeoff_mode())
            .then(|| Brake::new(view.position_ned_m, view.velocity_ned_mps, self.accel_ned_mps2));
        self.ramp_start_s = None;
        if mode == takeoff_mode() {
            self.takeoff_z = view.position_ned_m.z - self.params.takeoff_height_m;
        }
        self.events.push(Event::ModeChanged { from, to: mode, reason });
    }

    fn arm_now(&mut self, now_s: f64, view: &VehicleView) {
        self.armed = true;
        self.armed_at_s = now_s;
        self.took_off_since_arming = !self.landed;
        self.home_ned = view.position_ned_m;
        self.hold_ned = view.position_ned_m;
        self.ramp_start_s = None;
        self.events.push(Event::Armed);
    }

    /// The vehicle's acceleration from its velocity between updates, low-passed over 50 ms.
    fn track_acceleration(&mut self, now_s: f64, view: &VehicleView) {
        if let Some((t, v)) = self.last_velocity {
            let dt = now_s - t;
            if dt > 1e-6 {
                let a = (view.velocity_ned_mps - v) / dt;
                let k = (dt / 0.05).min(1.0);
                if a.iter().all(|x| x.is_finite()) {
                    self.accel_ned_mps2 += (a - self.accel_ned_mps2) * k;
                }
            }
        }
        self.last_velocity = Some((now_s, view.velocity_ned_mps));
    }

    fn disarm_now(&mut self, reason: &'static str) {
        if self.armed {
            self.armed = false;
            self.ramp_start_s = None;
            self.events.push(Event::Disarmed { reason });
        }
    }

    /// `MAV_CMD_COMPONENT_ARM_DISARM`.
    pub fn command_arm(&mut self, now_s: f64, arm: bool, force: bool, view: &VehicleView) -> MavResult {
        if arm {
            if self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !force && (now_s < self.params.prearm_delay_s || !self.can_run(self.mode, now_s)) {
                return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
            }
            self.arm_now(now_s, view);
        } else {
            if !self.armed {
                return MavResult::MAV_RESULT_ACCEPTED;
            }
            if !force && !self.landed {
                self.events.push(Event::DisarmDenied);
                return MavResult::MAV_RESULT_TEMPORARILY_REJECTED; // "Disarming denied: not landed"
            }
            self.disarm_now("commanded");
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// `MAV_CMD_DO_SET_MODE` with a custom main/sub mode.
    pub fn command_set_mode(&mut self, now_s: f64, base_mode: f32, main: f32, sub: f32, view: &VehicleView) -> MavResult {
        if (base_mode as u32) & 1 == 0 {
            return MavResult::MAV_RESULT_DENIED; // only custom modes are modelled
        }
        let (main, sub) = (main as u8, sub as u8);
        let known = match main {
            Px4Mode::MAIN_AUTO => (1..=9).contains(&sub),
            1..=8 => true,
            _ => false,
        };
        if !known {
            return MavResult::MAV_RESULT_DENIED;
        }
        let mode = Px4Mode { main, sub: if main == Px4Mode::MAIN_AUTO { sub } else { 0 } };
        if self.armed && !self.can_run(mode, now_s) {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        // The user's choice, even of the mode the failsafe already flies.
        self.offboard_fallback = None;
        self.set_mode(now_s, mode, view, "commanded");
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// `MAV_CMD_NAV_TAKEOFF`: AUTO.TAKEOFF to param7 `altitude_amsl_m`, metres above mean sea
    /// level as PX4 reads it (NaN: `MIS_TAKEOFF_ALT` above the current position). At or below
    /// the vehicle's altitude it is still ACCEPTED, with [`Event::TakeoffAlreadyHigher`]; the
    /// vehicle then stays on the ground in AUTO.TAKEOFF until `COM_DISARM_PRFLT` disarms it.
    pub fn command_takeoff(&mut self, now_s: f64, altitude_amsl_m: f32, view: &VehicleView) -> MavResult {
        if !self.armed || !self.landed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        self.set_mode(now_s, takeoff_mode(), view, "commanded");
        if altitude_amsl_m.is_finite() {
            self.takeoff_z = self.origin_amsl_m - altitude_amsl_m as f64;
        } else {
            self.takeoff_z = view.position_ned_m.z - self.params.takeoff_height_m;
        }
        if self.takeoff_z >= view.position_ned_m.z {
            self.events.push(Event::TakeoffAlreadyHigher);
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// `MAV_CMD_NAV_LAND`: AUTO.LAND where the vehicle is.
    pub fn command_land(&mut self, now_s: f64, view: &VehicleView) -> MavResult {
        if !self.armed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        self.set_mode(now_s, Px4Mode::LAND, view, "commanded");
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// `MAV_CMD_NAV_RETURN_TO_LAUNCH`.
    pub fn command_rtl(&mut self, now_s: f64, view: &VehicleView) -> MavResult {
        if !self.armed {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        self.set_mode(now_s, Px4Mode::RTL, view, "commanded");
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// A `SET_POSITION_TARGET_LOCAL_NED` addressed to `(system, component)`.
    pub fn on_setpoint(&mut self, now_s: f64, sp: &SET_POSITION_TARGET_LOCAL_NED_DATA, ours: bool, yaw_rad: f64) -> SetpointVerdict {
        if !ours {
            return SetpointVerdict::NotForUs;
        }
        #[allow(deprecated)]
        let rotate = match sp.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => false,
            MavFrame::MAV_FRAME_BODY_NED => true,
            _ => return SetpointVerdict::RejectedFrame,
        };
        let m = sp.type_mask;
        let ignore = |f: PositionTargetTypemask| m.contains(f);
        let yaw_rate = if !ignore(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE) {
            sp.yaw_rate as f64
        } else if !ignore(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE) {
            boatland::geometry::wrap_pi(sp.yaw as f64 - yaw_rad)
        } else {
            0.0
        };
        let rot = if rotate { boatland::geometry::rot_z(yaw_rad) } else { nalgebra::Matrix3::identity() };
        let vel_used = !ignore(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE);
        let pos_used = !ignore(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE);
        let target = if vel_used || !pos_used {
            let v = Vector3::new(sp.vx as f64, sp.vy as f64, sp.vz as f64);
            Target::Velocity(rot * v, yaw_rate)
        } else {
            Target::Position(rot * Vector3::new(sp.x as f64, sp.y as f64, sp.z as f64), yaw_rate)
        };
        let finite = match target {
            Target::Velocity(v, r) | Target::Position(v, r) => v.iter().all(|x| x.is_finite()) && r.is_finite(),
        };
        if !finite {
            return SetpointVerdict::RejectedFrame;
        }
        let gap_ok = self.last_setpoint_s.is_some_and(|t| now_s - t < self.params.offboard_max_gap_s);
        if !gap_ok {
            self.stream_start_s = Some(now_s);
        }
        self.last_setpoint_s = Some(now_s);
        self.target = Some(target);
        self.setpoints += 1;
        SetpointVerdict::Accepted
    }

    /// Runs the rules at `now_s` and returns what the velocity controller flies.
    pub fn update(&mut self, now_s: f64, view: &VehicleView) -> Control {
        self.track_acceleration(now_s, view);
        self.land_detector(now_s, view);
        // Offboard loss. Only armed: disarmed, PX4 keeps OFFBOARD selected without a stream (and
        // refuses to arm into it), as observed on its SITL.
        if self.mode.is_offboard() && self.armed {
            let lost = self.last_setpoint_s.is_none_or(|t| now_s - t > self.params.offboard_loss_timeout_s);
            if lost {
                let to = match self.params.offboard_loss_action {
                    LossAction::Rtl => Px4Mode::RTL,
                    LossAction::Hold => Px4Mode::HOLD,
                    LossAction::Land => Px4Mode::LAND,
                };
                self.set_mode(now_s, to, view, "offboard lost");
                self.offboard_fallback = Some(to);
            }
        }
        // PX4's offboard loss is a mode fallback, evaluated every cycle: once the setpoints are
        // fresh again the vehicle is back in OFFBOARD, the mode its user chose (measured on SIH:
        // Hold after COM_OF_LOSS_T, OFFBOARD again as a frozen companion resumed its stream).
        // Any other mode change (a command, a disarm) ends it.
        if let Some(fallback) = self.offboard_fallback {
            let fresh = self.last_setpoint_s.is_some_and(|t| now_s - t <= self.params.offboard_loss_timeout_s);
            if !self.armed || self.mode != fallback {
                self.offboard_fallback = None;
            } else if fresh {
                self.set_mode(now_s, Px4Mode::OFFBOARD, view, "offboard regained");
            }
        }
        // Auto-disarm.
        if self.armed && self.landed {
            if self.took_off_since_arming && now_s - self.landed_since_s >= self.params.disarm_land_s {
                self.disarm_now("landed (COM_DISARM_LAND)");
            } else if !self.took_off_since_arming && now_s - self.armed_at_s >= self.params.disarm_preflight_s {
                self.disarm_now("no take-off (COM_DISARM_PRFLT)");
            }
        }
        if self.mode == takeoff_mode() && !self.landed && view.position_ned_m.z <= self.takeoff_z + 0.15 {
            self.set_mode(now_s, Px4Mode::HOLD, view, "take-off done");
            self.hold_ned.z = self.takeoff_z; // hover at the take-off altitude, not 0.15 m short
        }
        if !self.armed {
            // Motors off: on the ground nothing moves; in the air (a forced disarm) it drops.
            let vz = if view.on_surface { 0.0 } else { 10.0 };
            return Control { velocity_ned_mps: Vector3::new(0.0, 0.0, vz), yaw_rate_radps: 0.0 };
        }
        let p = self.params.clone();
        let hold_xy = |target: &Vector3<f64>| -> Vector3<f64> {
            let e = target - view.position_ned_m;
            Vector3::new(p.xy_p_per_s * e.x, p.xy_p_per_s * e.y, 0.0)
        };
        let mut c = match self.mode {
            m if m.is_offboard() => match self.target {
                Some(Target::Velocity(v, r)) => Control { velocity_ned_mps: v, yaw_rate_radps: r },
                Some(Target::Position(t, r)) => {
                    let e = t - view.position_ned_m;
                    Control { velocity_ned_mps: Vector3::new(p.xy_p_per_s * e.x, p.xy_p_per_s * e.y, p.z_p_per_s * e.z), yaw_rate_radps: r }
                }
                None => zero(),
            },
            m if m == takeoff_mode() => {
                let vz = (p.takeoff_approach_p_per_s * (self.takeoff_z - view.position_ned_m.z)).clamp(-p.takeoff_speed_mps, p.takeoff_speed_mps);
                let mut v = if self.landed { Vector3::zeros() } else { hold_xy(&self.hold_ned) };
                v.z = vz;
                Control { velocity_ned_mps: v, yaw_rate_radps: 0.0 }
            }
            Px4Mode::LAND => {
                let mut v = hold_xy(&self.hold_ned);
                v.z = p.land_speed_mps;
                Control { velocity_ned_mps: v, yaw_rate_radps: 0.0 }
            }
            Px4Mode::RTL => {
                let e = self.home_ned - view.position_ned_m;
                let d = e.xy().norm();
                let mut v = hold_xy(&self.home_ned);
                let s = v.xy().norm();
                if s > p.cruise_speed_mps {
                    v *= p.cruise_speed_mps / s;
                }
                v.z = if d < 1.0 { p.land_speed_mps } else { p.z_p_per_s * (self.hold_ned.z - view.position_ned_m.z) };
                Control { velocity_ned_mps: v, yaw_rate_radps: 0.0 }
            }
            Px4Mode::HOLD if self.brake.is_some() && !self.landed => {
                // Along the braking trajectory, the position error fed back (PX4's position
                // controller: MPC_XY_P, MPC_Z_P); held where it came to rest.
                let b = self.brake.as_mut().expect("checked");
                b.advance(now_s - self.mode_since_s);
                let e = b.position - view.position_ned_m;
                let v = b.velocity
                    + b.acceleration * BRAKE_ACCEL_LEAD_S
                    + Vector3::new(p.xy_p_per_s * e.x, p.xy_p_per_s * e.y, p.z_p_per_s * e.z);
                Control { velocity_ned_mps: v, yaw_rate_radps: 0.0 }
            }
            _ => {
                // The unmodelled modes (and Hold on the ground): hold the position where the
                // mode began.
                let mut v = hold_xy(&self.hold_ned);
                v.z = p.z_p_per_s * (self.hold_ned.z - view.position_ned_m.z);
                Control { velocity_ned_mps: v, yaw_rate_radps: 0.0 }
            }
        };
        if self.landed {
            c = self.ground_limits(now_s, c);
        } else {
            self.ramp_start_s = None;
        }
        c
    }

    /// On the ground: no climb during spool-up, then the take-off ramp of the climb-rate limit;
    /// anything that does not ask to climb keeps the motors at idle (zero setpoint).
    fn ground_limits(&mut self, now_s: f64, mut c: Control) -> Control {
        let climb = c.velocity_ned_mps.z < -crate::world::TAKEOFF_SPEED_MPS;
        if !climb || now_s - self.armed_at_s < self.params.spoolup_s {
            self.ramp_start_s = None;
            return zero();
        }
        let start = *self.ramp_start_s.get_or_insert(now_s);
        let limit = self.params.max_up_speed_mps * ((now_s - start) / self.params.takeoff_ramp_s).min(1.0);
        // Below the world's lift-off threshold the ramp still sits on the ground.
        c.velocity_ned_mps.z = c.velocity_ned_mps.z.max(-limit);
        if c.velocity_ned_mps.z >= -crate::world::TAKEOFF_SPEED_MPS {
            return zero();
        }
        c.velocity_ned_mps.x = 0.0;
        c.velocity_ned_mps.y = 0.0;
        c
    }

    /// The descent PX4's position controller is asked for now, m/s (down), for the detector.
    fn commanded_descent_mps(&self, view: &VehicleView) -> f64 {
        match self.mode {
            m if m.is_offboard() => match self.target {
                Some(Target::Velocity(v, _)) => v.z,
                Some(Target::Position(t, _)) => self.params.z_p_per_s * (t.z - view.position_ned_m.z),
                None => 0.0,
            },
            Px4Mode::LAND => self.params.land_speed_mps,
            Px4Mode::RTL if (view.position_ned_m - self.home_ned).xy().norm() < 1.0 => self.params.land_speed_mps,
            _ => 0.0,
        }
    }

    fn land_detector(&mut self, now_s: f64, view: &VehicleView) {
        let p = &self.params;
        // Landed, it stays landed until off the surface; flying, it needs PX4's ground contact.
        let contact = if self.landed {
            view.on_surface
        } else {
            view.on_surface
                && view.velocity_ned_mps.z.abs() < p.land_z_vel_max_mps
                && view.velocity_ned_mps.xy().norm() < p.land_xy_vel_max_mps
                && self.commanded_descent_mps(view) >= 1.1 * p.land_z_vel_max_mps
        };
        if contact != self.last_contact {
            self.last_contact = contact;
            self.contact_changed_s = now_s;
        }
        let held = now_s - self.contact_changed_s;
        let needed = if self.mode.is_offboard() { self.params.land_detect_offboard_s } else { self.params.land_detect_s };
        if !self.landed && contact && held >= needed {
            self.landed = true;
            self.landed_since_s = now_s;
            self.events.push(Event::Landed);
        } else if self.landed && !contact && held >= self.params.air_detect_s {
            self.landed = false;
            if self.armed {
                self.took_off_since_arming = true;
            }
            self.events.push(Event::InAir);
        }
    }
}

/// PX4's auto-mode trajectory when Hold begins: per axis, from the velocity and acceleration it
/// started with, a jerk-limited stop (`MPC_JERK_AUTO` 4 m/s³; acceleration at most `MPC_ACC_HOR`
/// 3 m/s² horizontally, `MPC_ACC_DOWN_MAX` 3 m/s² vertically), then rest at the point reached.
/// Each axis steers its acceleration towards the largest it can still undo by the jerk limit
/// before the velocity reaches zero, `−sign(v)·min(A, √(2 J |v|))`, moving it by at most J per
/// second. PX4's generator plans the three axes together and time-optimally; this per-axis one
/// takes the same time and distance for one axis (a braking descent: from 1.3 m/s and 0 m/s²
/// it stops in 1.1 s over 0.74 m; PX4 SIH, which started with +1.2 m/s² of the descent still
/// on, took 1.2 s and 1.16 m, and this does 1.5 s and 1.34 m from that start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Brake {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    /// Trajectory time reached, s (since the mode began).
    time_s: f64,
}

/// `MPC_JERK_AUTO`, m/s³.
pub const BRAKE_JERK_MPS3: f64 = 4.0;
/// The acceleration limit per NED axis, m/s²: `MPC_ACC_HOR` (north, east), `MPC_ACC_DOWN_MAX`.
pub const BRAKE_ACCEL_MPS2: [f64; 3] = [3.0, 3.0, 3.0];
/// The trajectory's acceleration, fed forward as a velocity lead, s: PX4's position controller
/// takes the trajectory's acceleration as a feed-forward to its thrust and attitude, while the
/// world's drone only follows a velocity (PX4's offboard velocity response, 0.5 s and more of lag).
/// Fitted so that the world's drone stops a descent in Hold as PX4 SIH did (the test
/// `hold_stops_a_descent_in_the_world_as_fast_as_px4_sih`).
pub const BRAKE_ACCEL_LEAD_S: f64 = 0.3;
/// Integration step of the trajectory, s.
const BRAKE_STEP_S: f64 = 0.002;

impl Brake {
    pub fn new(position: Vector3<f64>, velocity: Vector3<f64>, acceleration: Vector3<f64>) -> Self {
        let finite = |v: Vector3<f64>| if v.iter().all(|x| x.is_finite()) { v } else { Vector3::zeros() };
        let a = finite(acceleration);
        let acceleration = a.zip_map(&Vector3::from(BRAKE_ACCEL_MPS2), |x, l| x.clamp(-l, l));
        Self { position, velocity: finite(velocity), acceleration, time_s: 0.0 }
    }

    /// Whether every axis has come to rest.
    pub fn at_rest(&self) -> bool {
        self.velocity == Vector3::zeros() && self.acceleration == Vector3::zeros()
    }

    /// Advances the trajectory to `t_s` since the mode began (earlier times change nothing).
    pub fn advance(&mut self, t_s: f64) {
        while self.time_s + BRAKE_STEP_S <= t_s && !self.at_rest() {
            self.step(BRAKE_STEP_S);
        }
        if t_s > self.time_s && self.at_rest() {
            self.time_s = t_s;
        }
    }

    fn step(&mut self, dt: f64) {
        let j = BRAKE_JERK_MPS3 * dt;
        for (i, limit) in BRAKE_ACCEL_MPS2.into_iter().enumerate() {
            let (v, a) = (self.velocity[i], self.acceleration[i]);
            let want = -v.signum() * limit.min((2.0 * BRAKE_JERK_MPS3 * v.abs()).sqrt());
            let a_next = a + (want - a).clamp(-j, j);
            let v_next = v + 0.5 * (a + a_next) * dt;
            self.position[i] += 0.5 * (v + v_next) * dt;
            if v_next == 0.0 || v_next.signum() != v.signum() && v != 0.0 {
                // Through zero: at rest on this axis.
                self.velocity[i] = 0.0;
                self.acceleration[i] = 0.0;
            } else {
                self.velocity[i] = v_next;
                self.acceleration[i] = a_next;
            }
        }
        self.time_s += dt;
    }
}

fn zero() -> Control {
    Control { velocity_ned_mps: Vector3::zeros(), yaw_rate_radps: 0.0 }
}

/// AUTO.TAKEOFF.
pub fn takeoff_mode() -> Px4Mode {
    Px4Mode { main: Px4Mode::MAIN_AUTO, sub: Px4Mode::SUB_AUTO_TAKEOFF }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ground() -> VehicleView {
        VehicleView { position_ned_m: Vector3::new(0.0, 0.0, -1.37), velocity_ned_mps: Vector3::zeros(), yaw_rad: 0.0, on_surface: true }
    }

    fn sp(frame: MavFrame, v: [f32; 3]) -> SET_POSITION_TARGET_LOCAL_NED_DATA {
        SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: v[0],
            vy: v[1],
            vz: v[2],
            coordinate_frame: frame,
            type_mask: PositionTargetTypemask::from_bits_truncate(0x05C7),
            ..Default::default()
        }
    }

    fn stream(p: &mut Px4, from: f64, to: f64, rate: f64) {
        let mut t = from;
        while t <= to + 1e-9 {
            p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [0.0, 0.0, -1.0]), true, 0.0);
            t += 1.0 / rate;
        }
    }

    #[test]
    fn boots_disarmed_in_hold_and_arms_at_once() {
        let mut p = Px4::new(Px4Params::default(), &ground());
        assert!(!p.armed() && p.mode() == Px4Mode::HOLD && p.landed());
        assert_eq!(p.landed_state(&ground()), MavLandedState::MAV_LANDED_STATE_ON_GROUND);
        assert_eq!(p.command_arm(0.1, true, false, &ground()), MavResult::MAV_RESULT_ACCEPTED);
        assert!(p.armed());
    }

    #[test]
    fn offboard_rules() {
        let g = ground();
        let mut p = Px4::new(Px4Params::default(), &g);
        // Disarmed: any mode accepted; arming then refused without a stream.
        assert_eq!(p.command_set_mode(0.0, 1.0, 6.0, 0.0, &g), MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(p.command_arm(0.1, true, false, &g), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        // Disarmed, OFFBOARD stays selected without a stream (no offboard-loss failsafe), and
        // arming into it is still refused seconds later.
        p.update(3.0, &g);
        assert!(p.mode().is_offboard());
        assert_eq!(p.command_arm(3.0, true, false, &g), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        assert_eq!(p.command_arm(0.1, true, true, &g), MavResult::MAV_RESULT_ACCEPTED, "forced");
        p.command_arm(0.2, false, false, &g);
        p.command_set_mode(0.3, 1.0, 4.0, 3.0, &g);
        p.command_arm(0.4, true, false, &g);
        // Armed: OFFBOARD refused without a stream, and after 0.9 s of one; accepted at 1 s.
        assert_eq!(p.command_set_mode(0.5, 1.0, 6.0, 0.0, &g), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        stream(&mut p, 1.0, 1.9, 20.0);
        assert_eq!(p.command_set_mode(1.95, 1.0, 6.0, 0.0, &g), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        assert!(p.stream_ok(2.0));
        assert_eq!(p.command_set_mode(2.0, 1.0, 6.0, 0.0, &g), MavResult::MAV_RESULT_ACCEPTED);
        assert!(p.mode().is_offboard());
        // Loss: just before COM_OF_LOSS_T still OFFBOARD, after it RTL.
        let last = 1.0 + 18.0 / 20.0;
        p.update(last + 1.0 - 1e-6, &g);
        assert!(p.mode().is_offboard());
        p.update(last + 1.0 + 1e-6, &g);
        assert_eq!(p.mode(), Px4Mode::RTL);
    }

    #[test]
    #[allow(deprecated)]
    fn body_offset_frame_is_rejected_body_ned_rotated() {
        let mut p = Px4::new(Px4Params::default(), &ground());
        assert_eq!(p.on_setpoint(0.0, &sp(MavFrame::MAV_FRAME_BODY_OFFSET_NED, [1.0, 0.0, 0.0]), true, 0.0), SetpointVerdict::RejectedFrame);
        let f = MavFrame::MAV_FRAME_BODY_NED;
        assert_eq!(p.on_setpoint(0.0, &sp(f, [1.0, 0.0, 0.0]), true, std::f64::consts::FRAC_PI_2), SetpointVerdict::Accepted);
        let Some(Target::Velocity(v, _)) = p.target else { panic!() };
        assert!((v - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-9, "heading east: forward is east");
    }

    #[test]
    fn preflight_auto_disarm_and_spoolup() {
        let g = ground();
        let mut p = Px4::new(Px4Params::default(), &g);
        p.command_arm(0.0, true, false, &g);
        p.command_set_mode(0.0, 1.0, 4.0, 2.0, &g); // AUTO.TAKEOFF commanded as a mode
        // During spool-up no climb.
        assert_eq!(p.update(0.5, &g).velocity_ned_mps.z, 0.0);
        // After spool-up and a bit of ramp the climb shows.
        p.update(1.0, &g);
        assert!(p.update(1.5, &g).velocity_ned_mps.z < -0.3);
        let mut q = Px4::new(Px4Params::default(), &g);
        q.command_arm(0.0, true, false, &g);
        q.update(10.0 - 1e-6, &g);
        assert!(q.armed());
        q.update(10.0, &g);
        assert!(!q.armed());
    }

    #[test]
    fn land_detector_and_disarm_after_landing() {
        let g = ground();
        let mut air = g;
        air.on_surface = false;
        let mut p = Px4::new(Px4Params::default(), &g);
        p.command_arm(0.0, true, false, &g);
        p.update(1.0, &air);
        p.update(1.3, &air);
        assert!(!p.landed());
        p.command_land(2.0, &air);
        assert_eq!(p.landed_state(&air), MavLandedState::MAV_LANDED_STATE_LANDING);
        p.update(5.0, &g); // touchdown at 5 s
        p.update(5.5, &g);
        assert!(!p.landed());
        p.update(5.7, &g);
        assert!(p.landed());
        // Landed at 5.7 s (the first update 0.65 s after contact): COM_DISARM_LAND 2 s, 2.7 s
        // after touchdown (SIH 2.4–2.9 s).
        p.update(7.7 - 1e-6, &g);
        assert!(p.armed());
        p.update(7.7, &g);
        assert!(!p.armed());
    }

    /// Offboard on the ground: ON_GROUND only while a descent of at least 0.275 m/s is asked
    /// and the vehicle is still; a hover on the deck or a fast boat never lands.
    #[test]
    fn land_detector_needs_a_commanded_descent_and_no_movement() {
        let g = ground();
        let mut air = g;
        air.on_surface = false;
        let offboard = |vz: f32, deck: &VehicleView, speed: f64| {
            let mut p = Px4::new_in_air(Px4Params::default(), &air);
            let mut t = 0.0;
            while t < 1.5 {
                p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [0.0, 0.0, 0.0]), true, 0.0);
                p.update(t, &air);
                t += 0.05;
            }
            assert_eq!(p.command_set_mode(t, 1.0, 6.0, 0.0, &air), MavResult::MAV_RESULT_ACCEPTED);
            assert!(p.mode().is_offboard() && !p.landed());
            let mut view = *deck;
            view.velocity_ned_mps.x = speed;
            let mut landed_at = None;
            let first = t;
            while t < 8.0 {
                p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [speed as f32, 0.0, vz]), true, 0.0);
                p.update(t, &view);
                if p.landed() && landed_at.is_none() {
                    landed_at = Some(t - first);
                }
                t += 0.05;
            }
            landed_at
        };
        let t = offboard(0.5, &g, 0.0).expect("pressing at 0.5 m/s lands");
        assert!((3.49..3.6).contains(&t), "{t}"); // 3.5 s after the first pressing tick
        assert_eq!(offboard(0.15, &g, 0.0), None, "0.15 m/s is below 1.1 x LNDMC_Z_VEL_MAX");
        assert_eq!(offboard(0.0, &g, 0.0), None, "a hover on the deck is not a landing");
        assert_eq!(offboard(0.5, &g, 2.0), None, "a 2 m/s deck is horizontal movement");
        assert!(offboard(0.5, &g, 1.0).is_some());
    }

    #[test]
    fn takeoff_altitude_is_amsl_and_one_below_the_vehicle_stays_on_the_ground() {
        let g = ground();
        let mut p = Px4::new(Px4Params::default(), &g);
        // Home (the boot position) is at 489 m AMSL.
        assert!((p.origin_amsl_m() - g.position_ned_m.z - 489.0).abs() < 1e-9);
        p.command_arm(0.0, true, false, &g);
        // param7 = 4.0 read as AMSL: below the vehicle. Accepted, warned, no climb.
        assert_eq!(p.command_takeoff(0.1, 4.0, &g), MavResult::MAV_RESULT_ACCEPTED);
        assert!(p.take_events().contains(&Event::TakeoffAlreadyHigher));
        assert_eq!(p.mode(), takeoff_mode());
        for k in 0..100 {
            let c = p.update(0.1 + k as f64 * 0.05, &g);
            assert_eq!(c.velocity_ned_mps, Vector3::zeros());
        }
        assert!(p.armed());
        // COM_DISARM_PRFLT after arming.
        p.update(10.0, &g);
        assert!(!p.armed());
        // home + 4 m AMSL: a climb to 4 m above home.
        let mut q = Px4::new(Px4Params::default(), &g);
        q.command_arm(0.0, true, false, &g);
        assert_eq!(q.command_takeoff(0.0, 489.0 + 4.0, &g), MavResult::MAV_RESULT_ACCEPTED);
        assert!(!q.take_events().contains(&Event::TakeoffAlreadyHigher));
        assert!((q.takeoff_z - (g.position_ned_m.z - 4.0)).abs() < 1e-4);
        // NaN: MIS_TAKEOFF_ALT above the vehicle.
        let mut r = Px4::new(Px4Params::default(), &g);
        r.command_arm(0.0, true, false, &g);
        r.command_takeoff(0.0, f32::NAN, &g);
        assert!((r.takeoff_z - (g.position_ned_m.z - 2.5)).abs() < 1e-9);
    }

    #[test]
    fn disarm_in_the_air_is_denied() {
        let g = ground();
        let mut air = g;
        air.on_surface = false;
        let mut p = Px4::new(Px4Params::default(), &g);
        p.command_arm(0.0, true, false, &g);
        p.update(1.0, &air);
        p.update(1.5, &air);
        p.take_events();
        assert_eq!(p.command_arm(2.0, false, false, &air), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        assert_eq!(p.take_events(), vec![Event::DisarmDenied]);
        // Land, touchdown at 3 s: refused just before the detector's 0.65 s, accepted at it.
        p.command_land(2.5, &air);
        p.update(3.0, &g);
        p.update(3.65 - 1e-6, &g);
        assert_eq!(p.command_arm(3.65 - 1e-6, false, false, &g), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        p.update(3.651, &g);
        assert_eq!(p.command_arm(3.651, false, false, &g), MavResult::MAV_RESULT_ACCEPTED);
        assert!(!p.armed());
    }

    /// Time and distance a braking trajectory takes to rest, per axis z.
    fn brake_to_rest(v: f64, a: f64) -> (f64, f64) {
        let mut b = Brake::new(Vector3::zeros(), Vector3::new(0.0, 0.0, v), Vector3::new(0.0, 0.0, a));
        let mut t = 0.0;
        while !b.at_rest() {
            t += 0.01;
            b.advance(t);
            assert!(t < 10.0, "never at rest: {b:?}");
        }
        (t, b.position.z)
    }

    #[test]
    fn hold_brakes_like_px4s_jerk_limited_trajectory() {
        // From 1.3 m/s down and no acceleration: 2 sqrt(v/J) = 1.14 s, v t / 2 = 0.74 m.
        let (t, d) = brake_to_rest(1.3, 0.0);
        assert!((1.08..1.2).contains(&t) && (0.70..0.78).contains(&d), "{t} s {d} m");
        // PX4 SIH's start (+1.2 m/s² of the descent still on): longer than PX4's 1.2 s / 1.16 m.
        let (t, d) = brake_to_rest(1.3, 1.22);
        assert!((1.4..1.6).contains(&t) && (1.25..1.45).contains(&d), "{t} s {d} m");
        // Upwards the same, mirrored; a still axis stays still.
        let (t2, d2) = brake_to_rest(-1.3, -1.22);
        assert!((t2 - t).abs() < 0.011 && (d2 + d).abs() < 1e-9, "{t2} {d2}");
        assert_eq!(brake_to_rest(0.0, 0.0), (0.0, 0.0));
    }

    /// On the ground, in the air, and PX4's parameters as the daemon sets them (offboard loss:
    /// Hold after 0.5 s).
    fn hold_after_half_a_second() -> (VehicleView, VehicleView, Px4Params) {
        let g = ground();
        let mut air = g;
        air.on_surface = false;
        let params = Px4Params { offboard_loss_action: LossAction::Hold, offboard_loss_timeout_s: 0.5, ..Px4Params::default() };
        (g, air, params)
    }

    #[test]
    fn offboard_loss_into_hold_keeps_descending_while_it_brakes() {
        let (g, air, params) = hold_after_half_a_second();
        let mut p = Px4::new(params, &g);
        p.command_arm(0.0, true, false, &g);
        p.update(0.5, &air);
        let descend = |p: &mut Px4, t: f64| p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [0.0, 0.0, 1.3]), true, 0.0);
        let mut t = 1.0;
        while t < 2.5 {
            descend(&mut p, t);
            t += 0.05;
        }
        assert_eq!(p.command_set_mode(t, 1.0, 6.0, 0.0, &air), MavResult::MAV_RESULT_ACCEPTED);
        descend(&mut p, t);
        let last = t;
        // The vehicle descends at 1.3 m/s (kinematic view) until PX4 takes Hold.
        let mut v = air;
        v.velocity_ned_mps.z = 1.3;
        let mut hold_at = None;
        let mut z_rest = None;
        let dt = 0.01;
        let mut now = last;
        while now < last + 4.0 {
            now += dt;
            let c = p.update(now, &v);
            if p.mode() == Px4Mode::HOLD && hold_at.is_none() {
                hold_at = Some(now);
            }
            if let Some(h) = hold_at {
                let since = now - h;
                if (0.15..0.25).contains(&since) {
                    // Still descending (the command leads the trajectory by 0.3 s of its
                    // acceleration, BRAKE_ACCEL_LEAD_S).
                    assert!(c.velocity_ned_mps.z > 0.9, "{since:.2} s into Hold: {:?}", c.velocity_ned_mps);
                }
                if since > 1.6 && z_rest.is_none() {
                    z_rest = Some(v.position_ned_m.z);
                }
            }
            v.velocity_ned_mps = c.velocity_ned_mps;
            v.position_ned_m += c.velocity_ned_mps * dt;
        }
        let h = hold_at.expect("Hold after COM_OF_LOSS_T");
        assert!((h - last - 0.5).abs() < 0.02, "Hold {h} after the last setpoint at {last}");
        // At rest below where Hold began (1.3 m/s · 0.5 s above it): the trajectory's 0.74 m,
        // less what the lead takes off on a vehicle that follows its command at once (0.59 m;
        // the world's drone, which lags, in `hold_stops_a_descent_in_the_world_...`).
        let fallen = z_rest.unwrap() - (air.position_ned_m.z + 1.3 * (h - last));
        assert!((0.5..0.8).contains(&fallen), "{fallen} m");
        assert!(v.velocity_ned_mps.z.abs() < 0.05, "{:?}", v.velocity_ned_mps);
    }

    #[test]
    fn the_offboard_loss_hold_returns_to_offboard_when_the_setpoints_do() {
        let (g, air, params) = hold_after_half_a_second();
        let hover = |p: &mut Px4, t: f64| p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [0.0, 0.0, 0.0]), true, 0.0);
        let into_offboard = |p: &mut Px4| {
            p.command_arm(0.0, true, false, &g);
            p.update(0.5, &air);
            let mut t = 1.0;
            while t < 2.5 {
                hover(p, t);
                t += 0.05;
            }
            assert_eq!(p.command_set_mode(t, 1.0, 6.0, 0.0, &air), MavResult::MAV_RESULT_ACCEPTED);
            hover(p, t);
            p.update(t, &air);
            assert!(p.mode().is_offboard());
            t
        };
        // The stream stops: Hold after the timeout; it resumes: OFFBOARD again at once.
        let mut p = Px4::new(params.clone(), &g);
        let t = into_offboard(&mut p);
        p.update(t + 0.49, &air);
        assert!(p.mode().is_offboard());
        p.update(t + 0.51, &air);
        assert_eq!(p.mode(), Px4Mode::HOLD);
        p.update(t + 2.0, &air);
        assert_eq!(p.mode(), Px4Mode::HOLD, "no setpoint yet");
        hover(&mut p, t + 2.0);
        p.update(t + 2.01, &air);
        assert!(p.mode().is_offboard(), "{:?}", p.mode());
        // A mode chosen meanwhile (here Hold asked for in the fallback) ends it.
        let mut p = Px4::new(params, &g);
        let t = into_offboard(&mut p);
        p.update(t + 0.6, &air);
        assert_eq!(p.mode(), Px4Mode::HOLD);
        p.command_set_mode(t + 0.7, 1.0, 4.0, 3.0, &air);
        p.update(t + 0.7, &air);
        hover(&mut p, t + 1.0);
        p.update(t + 1.01, &air);
        assert_eq!(p.mode(), Px4Mode::HOLD, "a chosen Hold stays");
    }

    /// Ground → a hover 4 m up through AUTO.TAKEOFF, in the world at 250 Hz: `(seconds from the
    /// take-off command to within 0.1 m and 0.1 m/s of the altitude, highest point above it)`.
    fn takeoff_to_4m() -> (f64, f64) {
        let mut w = static_world(|c| c.start.on_deck = true);
        let dt = 0.004;
        let view = world_view;
        let v0 = view(&w);
        let mut p = Px4::new(Px4Params::default(), &v0);
        assert_eq!(p.command_arm(0.0, true, false, &v0), MavResult::MAV_RESULT_ACCEPTED);
        let target = v0.position_ned_m.z - 4.0;
        assert_eq!(p.command_takeoff(0.0, (p.origin_amsl_m() - target) as f32, &v0), MavResult::MAV_RESULT_ACCEPTED);
        let (mut done, mut over) = (None, 0.0f64);
        for k in 0..(20.0 / dt) as usize {
            let t = k as f64 * dt;
            let v = view(&w);
            let c = p.update(t, &v);
            w.set_setpoint(c.velocity_ned_mps, c.yaw_rate_radps);
            w.step(dt);
            let d = w.drone();
            over = over.max(target - d.position_ned_m.z);
            if done.is_none() && (d.position_ned_m.z - target).abs() < 0.1 && d.velocity_ned_mps.z.abs() < 0.1 {
                done = Some(t + dt);
            }
        }
        (done.expect("reached 4 m"), over)
    }

    /// The default world over a still boat, `edit`ed, seed 3.
    fn static_world(edit: impl FnOnce(&mut crate::world::WorldConfig)) -> crate::world::World {
        let mut cfg = crate::world::WorldConfig::default();
        cfg.boat.motion = crate::world::BoatMotion::Static { heading_deg: 0.0 };
        edit(&mut cfg);
        crate::world::World::new(&cfg, &boatland::vision::board::BoardLayout::dual(), 3).unwrap()
    }

    /// What the autopilot knows of the world's drone (its truth).
    fn world_view(w: &crate::world::World) -> VehicleView {
        VehicleView {
            position_ned_m: w.drone().position_ned_m,
            velocity_ned_mps: w.drone().velocity_ned_mps,
            yaw_rad: w.drone().attitude.yaw_rad,
            on_surface: !matches!(w.phase(), crate::world::Phase::Airborne),
        }
    }

    /// The world's drone descending at `v` m/s in OFFBOARD, 8 m up, then no more setpoints
    /// (PX4's parameters as the daemon sets them): `(speed down when Hold began, seconds and
    /// metres from then until the descent is below 0.05 m/s)`.
    fn hold_from_a_descent_in_the_world(v: f64) -> (f64, f64, f64) {
        let mut w = static_world(|c| {
            c.start.height_above_deck_m = 8.0;
            c.wind.still = true;
        });
        let dt = 0.004;
        let view = world_view;
        let (_, _, params) = hold_after_half_a_second();
        let mut p = Px4::new(params, &view(&w));
        p.command_arm(0.0, true, true, &view(&w));
        let (mut hold, mut stop) = (None, None);
        for k in 0..(12.0 / dt) as usize {
            let t = k as f64 * dt;
            let vw = view(&w);
            // Setpoints at 20 Hz until 4 s; OFFBOARD asked for at 1.5 s.
            if t < 4.0 && k % 12 == 0 {
                let down = if t < 1.5 { 0.0 } else { v };
                p.on_setpoint(t, &sp(MavFrame::MAV_FRAME_LOCAL_NED, [0.0, 0.0, down as f32]), true, 0.0);
            }
            if k == (1.5 / dt) as usize {
                assert_eq!(p.command_set_mode(t, 1.0, 6.0, 0.0, &vw), MavResult::MAV_RESULT_ACCEPTED);
            }
            let c = p.update(t, &vw);
            w.set_setpoint(c.velocity_ned_mps, c.yaw_rate_radps);
            w.step(dt);
            let d = w.drone();
            if hold.is_none() && p.mode() == Px4Mode::HOLD && t > 2.0 {
                hold = Some((t, d.velocity_ned_mps.z, d.position_ned_m.z));
            }
            if let Some((_, _, _)) = hold {
                if stop.is_none() && d.velocity_ned_mps.z < 0.05 {
                    stop = Some((t, d.position_ned_m.z));
                }
            }
        }
        let (t0, v0, z0) = hold.expect("Hold after the loss");
        let (t1, z1) = stop.expect("stopped");
        (v0, t1 - t0, z1 - z0)
    }

    #[test]
    fn hold_stops_a_descent_in_the_world_as_fast_as_px4_sih() {
        // PX4 SIH, a companion frozen in its descent (9 flights of 2026-12-22, vehicle_status and
        // vehicle_local_position): from 1.20-1.31 m/s down at Hold, at rest 0.67-1.02 s and
        // 0.56-0.91 m later. The world's drone with the lead of 0.3 s: 0.90 s, 0.77 m from 1.22
        // m/s; 0.93 s, 0.86 m from 1.32 (without it 1.13 s and 1.00 m from 1.22).
        for v in [1.2, 1.3] {
            let (v0, t, d) = hold_from_a_descent_in_the_world(v);
            eprintln!("Hold at {v0:.2} m/s down: at rest {t:.2} s and {d:.2} m later");
            assert!((v0 - v).abs() < 0.1, "{v0}");
            assert!((0.6..=1.1).contains(&t) && (0.5..=1.0).contains(&d), "{t} s, {d} m");
        }
    }

    #[test]
    fn takeoff_to_4m_takes_as_long_as_on_px4_sih() {
        // PX4 SIH: from the ground to a 4 m hover takes 8-11 s (AUTOPILOTS.md).
        let (t, over) = takeoff_to_4m();
        eprintln!("ground -> 4 m hover: {t:.2} s, overshoot {over:.3} m");
        assert!((8.0..=11.0).contains(&t), "{t}");
        assert!(over < 0.15, "{over}");
    }
}
