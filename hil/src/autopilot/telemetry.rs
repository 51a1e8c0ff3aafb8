//! The messages the mock sends, built from the world and the PX4 state (pure builders).
//!
//! Sources: attitude from the world's noisy telemetry (the realism floor's σ), position and
//! velocity from the world's EKF-like estimates (they disagree as PX4's do: `world::sensors`),
//! range from the LiDAR-Lite model, the global position from a flat-earth projection around
//! [`ORIGIN`] with the altitude above mean sea level of NED z = 0 given by the caller (PX4
//! state: home at 489 m, as SIH's). Every `t_s` a builder takes is on the autopilot's boot
//! clock (the caller applies its rate error).

use boatland::link::dialect::*;
use boatland::link::MavMessage;
use boatland::types::Attitude;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::world::{DroneState, Touchdown, World};

/// The geodetic origin of the local NED frame (lat, lon in degrees): the Purdue campus the paper
/// flew from. Its altitude is the PX4 state's (`Px4::origin_amsl_m`).
pub const ORIGIN: (f64, f64) = (40.4237, -86.9212);

const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// PX4 v1.15.0 release, encoded as `AUTOPILOT_VERSION.flight_sw_version` (major, minor, patch,
/// type 0xFF = release).
pub const FLIGHT_SW_VERSION: u32 = (1 << 24) | (15 << 16) | 0xFF; // patch 0

/// `(lat 1e7 deg, lon 1e7 deg, AMSL mm)` of NED `p`, with NED z = 0 at `alt0_m` AMSL.
pub fn ned_to_global(p: &Vector3<f64>, alt0_m: f64) -> (i32, i32, i32) {
    let (lat0, lon0) = ORIGIN;
    let alt0 = alt0_m;
    let lat = lat0 + (p.x / EARTH_RADIUS_M).to_degrees();
    let lon = lon0 + (p.y / (EARTH_RADIUS_M * lat0.to_radians().cos())).to_degrees();
    ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32, ((alt0 - p.z) * 1000.0).round() as i32)
}

fn quat(r: &Matrix3<f64>) -> [f32; 4] {
    let q = UnitQuaternion::from_matrix(r);
    [q.w as f32, q.i as f32, q.j as f32, q.k as f32]
}

pub fn ms(t_s: f64) -> u32 {
    ((t_s * 1000.0).max(0.0) as u64 & 0xFFFF_FFFF) as u32
}

pub fn us(t_s: f64) -> u64 {
    (t_s * 1e6).max(0.0) as u64
}

/// HEARTBEAT as PX4 sends it (the library's, which the tests' fake autopilots send too).
pub use boatland::link::px4::heartbeat;

/// SYS_STATUS: the sensors a Pixhawk 4 with GPS and LiDAR-Lite has, all healthy; the pre-arm
/// bit healthy when `ready`; `errors_comm` = frames the mock's decoder rejected (saturating).
pub fn sys_status(ready: bool, battery_remaining: i8, errors_comm: u64, drop_rate_centipercent: u16) -> MavMessage {
    use MavSysStatusSensor as S;
    let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_LASER_POSITION
        | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S::MAV_SYS_STATUS_AHRS
        | S::MAV_SYS_STATUS_SENSOR_BATTERY;
    let health = if ready { sensors | S::MAV_SYS_STATUS_PREARM_CHECK } else { sensors };
    let voltage_mv = 14_800 + (battery_remaining.max(0) as u32 * 1_800 / 100);
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors | S::MAV_SYS_STATUS_PREARM_CHECK,
        onboard_control_sensors_enabled: sensors | S::MAV_SYS_STATUS_PREARM_CHECK,
        onboard_control_sensors_health: health,
        load: 250,
        voltage_battery: voltage_mv as u16,
        current_battery: -1,
        drop_rate_comm: drop_rate_centipercent,
        errors_comm: errors_comm.min(u16::MAX as u64) as u16,
        battery_remaining,
        ..Default::default()
    })
}

pub fn extended_sys_state(landed: MavLandedState) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA { vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED, landed_state: landed })
}

pub fn attitude(t_s: f64, a: &Attitude) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: ms(t_s),
        roll: a.roll_rad as f32,
        pitch: a.pitch_rad as f32,
        yaw: a.yaw_rad as f32,
        rollspeed: a.roll_rate_radps as f32,
        pitchspeed: a.pitch_rate_radps as f32,
        yawspeed: a.yaw_rate_radps as f32,
    })
}

/// ATTITUDE_QUATERNION of the attitude estimate `a` (PX4 sends its estimate's, as ATTITUDE).
pub fn attitude_quaternion(t_s: f64, a: &Attitude) -> MavMessage {
    let r = boatland::geometry::rot_z(a.yaw_rad) * boatland::geometry::rot_level_body(a.roll_rad, a.pitch_rad);
    let [q1, q2, q3, q4] = quat(&r);
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: ms(t_s),
        q1,
        q2,
        q3,
        q4,
        rollspeed: a.roll_rate_radps as f32,
        pitchspeed: a.pitch_rate_radps as f32,
        yawspeed: a.yaw_rate_radps as f32,
        repr_offset_q: [0.0; 4],
    })
}

/// LOCAL_POSITION_NED from the position and velocity estimates.
pub fn local_position(t_s: f64, p: &Vector3<f64>, v_noisy: &Vector3<f64>) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms(t_s),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v_noisy.x as f32,
        vy: v_noisy.y as f32,
        vz: v_noisy.z as f32,
    })
}

/// GLOBAL_POSITION_INT from the position estimate `p` and the smooth velocity estimate `v`:
/// `alt` AMSL (NED z = 0 at `alt0_m`), `relative_alt` above `home`.
pub fn global_position(t_s: f64, p: &Vector3<f64>, v: &Vector3<f64>, yaw_rad: f64, home: &Vector3<f64>, alt0_m: f64) -> MavMessage {
    let (lat, lon, alt) = ned_to_global(p, alt0_m);
    let v = *v;
    let hdg = (yaw_rad.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000;
    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        time_boot_ms: ms(t_s),
        lat,
        lon,
        alt,
        relative_alt: ((home.z - p.z) * 1000.0).round() as i32,
        vx: (v.x * 100.0).round() as i16,
        vy: (v.y * 100.0).round() as i16,
        vz: (v.z * 100.0).round() as i16,
        hdg,
    })
}

pub fn home_position(t_s: f64, home: &Vector3<f64>, alt0_m: f64) -> MavMessage {
    let (latitude, longitude, altitude) = ned_to_global(home, alt0_m);
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude,
        longitude,
        altitude,
        x: home.x as f32,
        y: home.y as f32,
        z: home.z as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        time_usec: us(t_s),
        ..Default::default()
    })
}

/// HIGHRES_IMU: specific force and body rates from the truth.
pub fn highres_imu(t_s: f64, d: &DroneState, alt0_m: f64) -> MavMessage {
    let f = d.rotation_ned_body.transpose() * (d.acceleration_ned_mps2 - Vector3::new(0.0, 0.0, crate::world::G_MPS2));
    MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: us(t_s),
        xacc: f.x as f32,
        yacc: f.y as f32,
        zacc: f.z as f32,
        xgyro: d.attitude.roll_rate_radps as f32,
        ygyro: d.attitude.pitch_rate_radps as f32,
        zgyro: d.attitude.yaw_rate_radps as f32,
        abs_pressure: 1013.25 - (alt0_m - d.position_ned_m.z) as f32 * 0.12,
        temperature: 20.0,
        fields_updated: HighresImuUpdatedFlags::from_bits_truncate(0x003F | 0x0200 | 0x1000),
        ..Default::default()
    })
}

/// What the range sensor reads, for DISTANCE_SENSOR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RangeReading {
    /// Within its limits, m.
    Distance(f64),
    /// Below its minimum, or resting on the ground: PX4 SIH reports 0 cm (AUTOPILOTS.md).
    TooClose,
    /// Nothing within its maximum.
    NoReturn,
}

/// DISTANCE_SENSOR: a downward LiDAR-Lite (PITCH_270, laser, min 5 cm, max 4000 cm by default);
/// below the minimum (on the ground) 0 cm, as PX4 SIH; no return = max + 1 cm, as the
/// LiDAR-Lite driver reports "nothing in range".
pub fn distance_sensor(t_s: f64, reading: RangeReading, min_m: f64, max_m: f64) -> MavMessage {
    let (min_cm, max_cm) = ((min_m * 100.0).round() as u16, (max_m * 100.0).round() as u16);
    let (current, quality) = match reading {
        RangeReading::Distance(r) => (((r * 100.0).round().clamp(0.0, u16::MAX as f64)) as u16, 100),
        RangeReading::TooClose => (0, 0),
        RangeReading::NoReturn => (max_cm.saturating_add(1), 0),
    };
    MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
        time_boot_ms: ms(t_s),
        min_distance: min_cm,
        max_distance: max_cm,
        current_distance: current,
        mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
        id: 0,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
        covariance: 0,
        horizontal_fov: 0.0,
        vertical_fov: 0.0,
        quaternion: [0.0; 4],
        signal_quality: quality,
    })
}

/// PX4 SIH's AUTOPILOT_VERSION capabilities (AUTOPILOTS.md).
pub const PX4_CAPABILITIES: u64 = 0xe8ff;

pub fn autopilot_version() -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::from_bits_truncate(PX4_CAPABILITIES),
        uid: 0x0B0A_71A4_D000_0001,
        flight_sw_version: FLIGHT_SW_VERSION,
        middleware_sw_version: FLIGHT_SW_VERSION,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: *b"boatland",
        ..Default::default()
    })
}

/// BOATLAND_SIM_TRUTH, stamped `t_s` on the boot clock.
pub fn sim_truth(t_s: f64, world: &World) -> MavMessage {
    let d = world.drone();
    let deck = world.deck();
    let (p, v, a) = (d.position_ned_m, d.velocity_ned_mps, d.attitude);
    MavMessage::BOATLAND_SIM_TRUTH(BOATLAND_SIM_TRUTH_DATA {
        time_usec: us(t_s),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
        roll: a.roll_rad as f32,
        pitch: a.pitch_rad as f32,
        yaw: a.yaw_rad as f32,
        boat_x: deck.position_ned_m.x as f32,
        boat_y: deck.position_ned_m.y as f32,
        boat_z: deck.position_ned_m.z as f32,
        boat_vx: deck.velocity_ned_mps.x as f32,
        boat_vy: deck.velocity_ned_mps.y as f32,
        boat_vz: deck.velocity_ned_mps.z as f32,
        boat_yaw: deck.yaw_rad as f32,
    })
}

/// Success by SPEC's definition: on the deck, |vz| ≤ 1 m/s relative to it, tilt ≤ 25°, within
/// the time limit.
pub fn touchdown_success(td: &Touchdown, in_time: bool) -> bool {
    td.on_deck && td.vz_rel_mps.abs() <= 1.0 && td.tilt_deg <= 25.0 && in_time
}

/// BOATLAND_TOUCHDOWN, stamped `t_s` (the touchdown on the boot clock).
pub fn touchdown(t_s: f64, td: &Touchdown, success: bool, descent_time_s: Option<f64>) -> MavMessage {
    MavMessage::BOATLAND_TOUCHDOWN(BOATLAND_TOUCHDOWN_DATA {
        time_usec: us(t_s),
        landing_error: td.error_m as f32,
        vertical_speed: td.vz_rel_mps as f32,
        vertical_accel: td.az_mps2 as f32,
        tilt: td.tilt_deg.to_radians() as f32,
        descent_time: descent_time_s.map_or(f32::NAN, |t| t as f32),
        success: success as u8,
        on_deck: td.on_deck as u8,
    })
}

/// HIL_STATE_QUATERNION as PX4 SIH sends it on request (ground truth: attitude, body rates,
/// position, NED velocity, specific force).
pub fn hil_state_quaternion(t_s: f64, d: &DroneState, alt0_m: f64) -> MavMessage {
    let (lat, lon, alt) = ned_to_global(&d.position_ned_m, alt0_m);
    let v = d.velocity_ned_mps;
    let f = d.rotation_ned_body.transpose() * (d.acceleration_ned_mps2 - Vector3::new(0.0, 0.0, crate::world::G_MPS2));
    let mg = |x: f64| (x / crate::world::G_MPS2 * 1000.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let cms = |x: f64| (x * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
    let speed = (v.norm() * 100.0).round().min(u16::MAX as f64) as u16;
    MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
        time_usec: us(t_s),
        attitude_quaternion: quat(&d.rotation_ned_body),
        rollspeed: d.attitude.roll_rate_radps as f32,
        pitchspeed: d.attitude.pitch_rate_radps as f32,
        yawspeed: d.attitude.yaw_rate_radps as f32,
        lat,
        lon,
        alt,
        vx: cms(v.x),
        vy: cms(v.y),
        vz: cms(v.z),
        ind_airspeed: speed,
        true_airspeed: speed,
        xacc: mg(f.x),
        yacc: mg(f.y),
        zacc: mg(f.z),
    })
}

/// ODOMETRY (PX4's 30 Hz stream; the daemon ignores it): the estimates in NED, body-frame
/// velocity as PX4 sends it.
pub fn odometry(t_s: f64, p: &Vector3<f64>, v: &Vector3<f64>, d: &DroneState) -> MavMessage {
    let vb = d.rotation_ned_body.transpose() * v;
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: us(t_s),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        q: quat(&d.rotation_ned_body),
        vx: vb.x as f32,
        vy: vb.y as f32,
        vz: vb.z as f32,
        rollspeed: d.attitude.roll_rate_radps as f32,
        pitchspeed: d.attitude.pitch_rate_radps as f32,
        yawspeed: d.attitude.yaw_rate_radps as f32,
        pose_covariance: [f32::NAN; 21],
        velocity_covariance: [f32::NAN; 21],
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
        quality: 100,
    })
}

/// VFR_HUD (10 Hz on PX4's onboard link; ignored by the daemon).
pub fn vfr_hud(v: &Vector3<f64>, yaw_rad: f64, amsl_m: f64, thrust_fraction: f64) -> MavMessage {
    MavMessage::VFR_HUD(VFR_HUD_DATA {
        airspeed: v.norm() as f32,
        groundspeed: v.xy().norm() as f32,
        alt: amsl_m as f32,
        climb: -v.z as f32,
        heading: (yaw_rad.to_degrees().rem_euclid(360.0)).round() as i16 % 360,
        throttle: (thrust_fraction * 100.0).round().clamp(0.0, 100.0) as u16,
    })
}

/// GPS_RAW_INT (8 Hz on PX4's onboard link; ignored by the daemon): a 3D fix at `p`.
pub fn gps_raw_int(t_s: f64, p: &Vector3<f64>, v: &Vector3<f64>, alt0_m: f64) -> MavMessage {
    let (lat, lon, alt) = ned_to_global(p, alt0_m);
    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
        time_usec: us(t_s),
        lat,
        lon,
        alt,
        eph: 80,
        epv: 120,
        vel: (v.xy().norm() * 100.0).round() as u16,
        cog: ((v.y.atan2(v.x).to_degrees().rem_euclid(360.0)) * 100.0).round() as u16 % 36000,
        fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
        satellites_visible: 12,
        ..Default::default()
    })
}

/// SYSTEM_TIME (1 Hz): the boot clock, and no UNIX time (SIH has none to give: 0).
pub fn system_time(t_s: f64) -> MavMessage {
    MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA { time_unix_usec: 0, time_boot_ms: ms(t_s) })
}

/// BATTERY_STATUS (0.5 Hz): one 4-cell pack at `remaining` %.
pub fn battery_status(remaining: i8) -> MavMessage {
    let cell = 3_700 + remaining.max(0) as u16 * 5;
    let mut voltages = [u16::MAX; 10];
    voltages[..4].fill(cell);
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        voltages,
        battery_remaining: remaining,
        current_battery: -1,
        current_consumed: -1,
        energy_consumed: -1,
        temperature: i16::MAX,
        time_remaining: 0,
        ..Default::default()
    })
}

/// A TIMESYNC request (tc1 = 0) with the boot clock in ns, as PX4 sends them.
pub fn timesync_request(t_s: f64) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: (t_s * 1e9).max(0.0) as i64 })
}

/// The messages PX4 streams whose ids pymavlink 2.4.50's common.xml (our dialect) does not know
/// (AUTOPILOTS.md: 8, 380, 411, 436): `(id, CRC_EXTRA, payload length)`. Their payloads here are
/// placeholders of the right length (the receiver cannot decode them anyway); the CRC_EXTRA
/// values are from newer MAVLink XML as remembered, not checked against it (our decoder, like
/// any that lacks the ids, cannot check them).
pub const UNKNOWN_TO_OUR_DIALECT: [(u32, u8, usize); 4] = [(8, 117, 36), (380, 232, 20), (411, 106, 3), (436, 193, 9)];

/// STATUSTEXT (INFO or higher), cut to the field's 50 bytes (one message, as PX4 sends its own).
pub fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    boatland::link::px4::statustext(severity, text, 0).swap_remove(0)
}

/// LANDING_TARGET in `MAV_FRAME_LOCAL_NED` with `position_valid` (the frame PX4's own
/// landing-target estimator takes, and that `boatland::link::landing_target::to_level` turns
/// into the level frame with the latest LOCAL_POSITION_NED and yaw): the board origin in NED from
/// the pose fit, placed with the drone's attitude and its *estimated* position at `capture_s`
/// (so that the daemon's subtraction of its LOCAL_POSITION_NED cancels the estimate's error). `time_usec` is the capture time
/// on the mock's boot clock; the angles and distance are the line of sight in the camera frame.
pub fn landing_target(
    capture_s: f64,
    p_cam: &Vector3<f64>,
    r_cam_board: &Matrix3<f64>,
    r_body_cam: &Matrix3<f64>,
    cam_offset_body: &Vector3<f64>,
    drone_position_ned: &Vector3<f64>,
    r_ned_body: &Matrix3<f64>,
) -> MavMessage {
    let p_body = cam_offset_body + r_body_cam * p_cam;
    let p_ned = drone_position_ned + r_ned_body * p_body;
    let r_ned_board = r_ned_body * r_body_cam * r_cam_board;
    landing_target_in(MavFrame::MAV_FRAME_LOCAL_NED, us(capture_s), p_cam, &p_ned, &r_ned_board)
}

/// LANDING_TARGET with `position_valid` in `frame`: the board origin at `position` and the
/// board's orientation `rotation` (board → `frame`), both in that frame; the angles and distance
/// are the line of sight `p_cam` in the camera frame. The mock's (LOCAL_NED) and the bridge's
/// (BODY_FRD) messages.
pub fn landing_target_in(frame: MavFrame, time_usec: u64, p_cam: &Vector3<f64>, position: &Vector3<f64>, rotation: &Matrix3<f64>) -> MavMessage {
    MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
        time_usec,
        angle_x: p_cam.x.atan2(p_cam.z) as f32,
        angle_y: p_cam.y.atan2(p_cam.z) as f32,
        distance: p_cam.norm() as f32,
        size_x: 0.0,
        size_y: 0.0,
        target_num: 0,
        frame,
        x: position.x as f32,
        y: position.y as f32,
        z: position.z as f32,
        q: quat(rotation),
        mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_FIDUCIAL,
        position_valid: MavBool::MAV_BOOL_TRUE,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland::link::Px4Mode;

    #[test]
    fn heartbeat_encodes_px4_modes() {
        let MavMessage::HEARTBEAT(h) = heartbeat(true, Px4Mode::OFFBOARD) else { panic!() };
        assert_eq!(h.custom_mode, 6 << 16);
        assert!(h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
        let MavMessage::HEARTBEAT(h) = heartbeat(false, Px4Mode::HOLD) else { panic!() };
        assert_eq!(h.custom_mode, 0x0304_0000);
        assert!(!h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    }

    #[test]
    fn distance_sensor_is_a_downward_lidar_lite() {
        let MavMessage::DISTANCE_SENSOR(d) = distance_sensor(1.0, RangeReading::Distance(2.53), 0.05, 40.0) else { panic!() };
        assert_eq!((d.min_distance, d.max_distance, d.current_distance), (5, 4000, 253));
        assert_eq!(d.orientation, MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270);
        assert_eq!(d.mavtype, MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER);
        let MavMessage::DISTANCE_SENSOR(d) = distance_sensor(1.0, RangeReading::NoReturn, 0.05, 40.0) else { panic!() };
        assert_eq!(d.current_distance, 4001);
        // On the ground / below 5 cm: 0 cm, as PX4 SIH.
        let MavMessage::DISTANCE_SENSOR(d) = distance_sensor(1.0, RangeReading::TooClose, 0.05, 40.0) else { panic!() };
        assert_eq!(d.current_distance, 0);
        let MavMessage::AUTOPILOT_VERSION(v) = autopilot_version() else { panic!() };
        assert_eq!(v.capabilities.bits(), 0xe8ff);
    }

    #[test]
    fn global_projection_is_metric() {
        let (lat0, lon0, _) = ned_to_global(&Vector3::zeros(), 180.0);
        let (lat1, lon1, alt1) = ned_to_global(&Vector3::new(111.0, 0.0, -10.0), 180.0);
        assert!((lat1 - lat0 - 9983).abs() < 5, "{}", lat1 - lat0); // 111 m ≈ 0.000998°
        assert_eq!(lon1, lon0);
        assert_eq!(alt1, 190_000);
    }
}
