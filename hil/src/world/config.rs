//! The world's typed configuration. `WorldConfig::default()` is the realism floor of SPEC.md
//! ("Realism floor of the default world"): every suite, test and benchmark figure is quoted on it,
//! and it is never made easier to pass a test. A scenario may be harder; one that is easier says
//! so in its name, and [`WorldConfig::easier_than_floor`] lists what makes it easier.
//!
//! Units are in the field names. Every section is `#[serde(default)]`: a TOML file names only
//! what it changes, and unknown keys are rejected.

use boatland::vision::camera::{CameraModel, CameraMount};
use serde::{Deserialize, Serialize};

/// Everything the simulated world is made of, except the marker board (a [`BoardLayout`] given
/// to [`super::World::new`]) and the seed.
///
/// [`BoardLayout`]: boatland::vision::board::BoardLayout
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// The multirotor and its PX4-like velocity controller.
    pub drone: DroneConfig,
    /// The boat's motion and its deck.
    pub boat: BoatConfig,
    /// Wave heave, roll and pitch of the boat.
    pub waves: WavesConfig,
    /// Mean wind and gusts acting on the drone.
    pub wind: WindConfig,
    /// The LiDAR-Lite v3 range sensor.
    pub range: RangeConfig,
    /// The true downward camera (geometric mode: tag corners, no pixels).
    pub camera: CameraConfig,
    /// Attitude and velocity telemetry from the autopilot.
    pub telemetry: TelemetryConfig,
    /// The drone's initial state.
    pub start: StartConfig,
}

// ---------------------------------------------------------------------------------------------
// drone
// ---------------------------------------------------------------------------------------------

/// Which airframe the physical parameters default to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DroneProfile {
    /// 3DR Iris, the paper's simulated drone: 1.5 kg, top speed 11 m/s.
    #[default]
    Iris,
    /// The paper's field hexacopter: 2.4 kg, a bit slower attitude response.
    Hexacopter,
}

/// The drone's resolved physical and controller parameters (a profile with the config's
/// overrides applied). Per-profile values are in [`DroneParams::iris`] and
/// [`DroneParams::hexacopter`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DroneParams {
    /// Mass, kg. Only the contact report and thrust limits depend on it (the dynamics are per unit
    /// mass).
    pub mass_kg: f64,
    /// Maximum total thrust over weight. Limits climb acceleration and the tilt that can be held.
    pub max_thrust_to_weight: f64,
    /// Minimum thrust as a fraction of the maximum (PX4 `MPC_THR_MIN`, 0.12): limits how hard the
    /// drone can accelerate downwards.
    pub min_thrust_fraction: f64,
    /// Time constant of the roll/pitch response to the attitude setpoint, s (realism floor >= 0.1).
    pub attitude_time_constant_s: f64,
    /// Roll/pitch rate limit, deg/s (PX4 `MC_ROLLRATE_MAX` 220 for a small quad).
    pub max_tilt_rate_degps: f64,
    /// Time constant of the yaw rate response to the yaw rate setpoint, s.
    pub yaw_time_constant_s: f64,
    /// Yaw rate limit, deg/s (PX4 `MC_YAWRATE_MAX` 200).
    pub max_yaw_rate_degps: f64,
    /// Time constant of the total thrust (motor spin-up), s.
    pub motor_time_constant_s: f64,
    /// Horizontal drag per unit mass, linear part, 1/s, on the air-relative velocity. Rotor drag
    /// of a multirotor is mostly linear; with the quadratic part it sets the top speed (11 m/s at
    /// 5 m/s² for the Iris) and the plateau of the velocity step response.
    pub drag_linear_per_s: f64,
    /// Horizontal drag per unit mass, quadratic part, 1/m (body and frame drag).
    pub drag_quadratic_per_m: f64,
    /// Vertical drag per unit mass, linear, 1/s.
    pub drag_vertical_per_s: f64,
    /// Half the distance between feet along body x and y, m (feet at (±s, ±s)).
    pub foot_half_spacing_m: f64,
    /// Feet below the centre of mass along body z, m.
    pub gear_height_m: f64,
    /// Transport delay from a setpoint's arrival to the velocity loop flying it, s (PX4's
    /// receiver → offboard → trajectory → position controller path; SIH shows 0.1–0.2 s; realism
    /// floor >= 0.1). Applies to every axis and the yaw rate.
    pub setpoint_delay_s: f64,
    /// Horizontal velocity loop proportional gain, (m/s²)/(m/s) (PX4 `MPC_XY_VEL_P_ACC`),
    /// calibrated with the drag, the integrator and the delay against the PX4 SIH step response
    /// (see `world::drone`).
    pub vel_xy_p_per_s: f64,
    /// Horizontal velocity loop integral gain, (m/s²)/m (PX4 `MPC_XY_VEL_I_ACC`).
    pub vel_xy_i_per_s2: f64,
    /// Horizontal velocity loop derivative gain (on the measured acceleration), s·(m/s²)/(m/s)
    /// (PX4 `MPC_XY_VEL_D_ACC`).
    pub vel_xy_d: f64,
    /// Vertical velocity loop proportional gain, 1/s (PX4 `MPC_Z_VEL_P_ACC` 4.0).
    pub vel_z_p_per_s: f64,
    /// Vertical velocity loop integral gain, 1/s² (PX4 `MPC_Z_VEL_I_ACC` 2.0).
    pub vel_z_i_per_s2: f64,
    /// Vertical velocity loop derivative gain, s (PX4 `MPC_Z_VEL_D_ACC` 0).
    pub vel_z_d: f64,
    /// Horizontal acceleration command limit, m/s² (realism floor <= 5).
    pub max_horizontal_accel_mps2: f64,
    /// Tilt limit, deg (realism floor <= 35).
    pub max_tilt_deg: f64,
    /// Horizontal velocity setpoint limit, m/s (PX4 `MPC_XY_VEL_MAX` 12). The airframe's drag
    /// keeps the Iris at 11 m/s even when asked for more.
    pub max_horizontal_speed_mps: f64,
    /// Upward velocity setpoint limit, m/s (PX4 `MPC_Z_VEL_MAX_UP` 3).
    pub max_up_speed_mps: f64,
    /// Downward velocity setpoint limit, m/s (PX4 `MPC_Z_VEL_MAX_DN` 1.5).
    pub max_down_speed_mps: f64,
}

impl DroneParams {
    /// The 3DR Iris (the paper's simulated drone).
    pub fn iris() -> Self {
        // Drag: 0.45 /s linear, the rest of the 5 m/s² budget at 11 m/s quadratic. The linear
        // part, the velocity gains and the setpoint delay are fitted together to PX4 SIH's 2 m/s
        // step response (world::drone's table).
        let lin = 0.45;
        Self {
            mass_kg: 1.5,
            max_thrust_to_weight: 2.0,
            min_thrust_fraction: 0.12,
            attitude_time_constant_s: 0.12,
            max_tilt_rate_degps: 220.0,
            yaw_time_constant_s: 0.2,
            max_yaw_rate_degps: 200.0,
            motor_time_constant_s: 0.03,
            drag_linear_per_s: lin,
            drag_quadratic_per_m: (5.0 - lin * 11.0) / (11.0 * 11.0),
            drag_vertical_per_s: 0.3,
            foot_half_spacing_m: 0.12,
            gear_height_m: 0.12,
            setpoint_delay_s: 0.13,
            vel_xy_p_per_s: 1.6,
            vel_xy_i_per_s2: 0.05,
            vel_xy_d: 0.1,
            vel_z_p_per_s: 4.0,
            vel_z_i_per_s2: 2.0,
            vel_z_d: 0.0,
            max_horizontal_accel_mps2: 5.0,
            max_tilt_deg: 35.0,
            max_horizontal_speed_mps: 12.0,
            max_up_speed_mps: 3.0,
            max_down_speed_mps: 1.5,
        }
    }

    /// The paper's field hexacopter: heavier, less thrust margin, slower attitude. Drag per unit
    /// mass is assumed equal to the Iris's (no figure in the paper), so its top speed is similar.
    pub fn hexacopter() -> Self {
        Self {
            mass_kg: 2.4,
            max_thrust_to_weight: 1.8,
            attitude_time_constant_s: 0.15,
            max_tilt_rate_degps: 180.0,
            yaw_time_constant_s: 0.25,
            max_yaw_rate_degps: 150.0,
            motor_time_constant_s: 0.04,
            foot_half_spacing_m: 0.2,
            gear_height_m: 0.15,
            ..Self::iris()
        }
    }

    /// The parameters of a profile.
    pub fn of(profile: DroneProfile) -> Self {
        match profile {
            DroneProfile::Iris => Self::iris(),
            DroneProfile::Hexacopter => Self::hexacopter(),
        }
    }
}

/// Generates [`DroneConfig`]: the profile plus one optional override per [`DroneParams`] field,
/// with the valid range of each.
macro_rules! drone_config {
    ($( $(#[doc = $doc:expr])* $name:ident : $lo:expr, $hi:expr; )*) => {
        /// The drone: a profile, and any of its parameters overridden. Unset overrides take the
        /// profile's value (see [`DroneParams`] for what each one does).
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct DroneConfig {
            /// Airframe: `iris` (default, the paper's simulation) or `hexacopter` (the paper's
            /// field drone).
            pub profile: DroneProfile,
            $(
                $(#[doc = $doc])*
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $name: Option<f64>,
            )*
        }

        impl DroneConfig {
            /// The profile's parameters with the overrides applied.
            pub fn params(&self) -> DroneParams {
                let mut p = DroneParams::of(self.profile);
                $( if let Some(v) = self.$name { p.$name = v; } )*
                p
            }

            fn validate(&self) -> Result<(), String> {
                let p = self.params();
                $( check(concat!("drone.", stringify!($name)), p.$name, $lo, $hi)?; )*
                Ok(())
            }
        }
    };
}

drone_config! {
    /// Overrides the mass, kg, 0.1..50.
    mass_kg: 0.1, 50.0;
    /// Overrides the thrust-to-weight ratio, 1.1..5.
    max_thrust_to_weight: 1.1, 5.0;
    /// Overrides the minimum thrust fraction, 0..0.5.
    min_thrust_fraction: 0.0, 0.5;
    /// Overrides the roll/pitch time constant, s, 0.01..1 (floor 0.1).
    attitude_time_constant_s: 0.01, 1.0;
    /// Overrides the roll/pitch rate limit, deg/s, 10..2000.
    max_tilt_rate_degps: 10.0, 2000.0;
    /// Overrides the yaw time constant, s, 0.01..2.
    yaw_time_constant_s: 0.01, 2.0;
    /// Overrides the yaw rate limit, deg/s, 1..2000.
    max_yaw_rate_degps: 1.0, 2000.0;
    /// Overrides the motor time constant, s, 0.001..0.5.
    motor_time_constant_s: 0.001, 0.5;
    /// Overrides the linear horizontal drag, 1/s, 0..5.
    drag_linear_per_s: 0.0, 5.0;
    /// Overrides the quadratic horizontal drag, 1/m, 0..1.
    drag_quadratic_per_m: 0.0, 1.0;
    /// Overrides the vertical drag, 1/s, 0..5.
    drag_vertical_per_s: 0.0, 5.0;
    /// Overrides the foot half spacing, m, 0.02..2.
    foot_half_spacing_m: 0.02, 2.0;
    /// Overrides the gear height below the centre of mass, m, 0.01..1.
    gear_height_m: 0.01, 1.0;
    /// Overrides the setpoint transport delay, s, 0..1 (floor >= 0.1).
    setpoint_delay_s: 0.0, 1.0;
    /// Overrides the horizontal velocity P gain, 1/s, 0..20.
    vel_xy_p_per_s: 0.0, 20.0;
    /// Overrides the horizontal velocity I gain, 1/s², 0..20.
    vel_xy_i_per_s2: 0.0, 20.0;
    /// Overrides the horizontal velocity D gain, s, 0..5.
    vel_xy_d: 0.0, 5.0;
    /// Overrides the vertical velocity P gain, 1/s, 0..50.
    vel_z_p_per_s: 0.0, 50.0;
    /// Overrides the vertical velocity I gain, 1/s², 0..50.
    vel_z_i_per_s2: 0.0, 50.0;
    /// Overrides the vertical velocity D gain, s, 0..5.
    vel_z_d: 0.0, 5.0;
    /// Overrides the horizontal acceleration limit, m/s², 0.1..30 (floor <= 5).
    max_horizontal_accel_mps2: 0.1, 30.0;
    /// Overrides the tilt limit, deg, 1..80 (floor <= 35).
    max_tilt_deg: 1.0, 80.0;
    /// Overrides the horizontal velocity setpoint limit, m/s, 0.1..40.
    max_horizontal_speed_mps: 0.1, 40.0;
    /// Overrides the upward speed limit, m/s, 0.1..20.
    max_up_speed_mps: 0.1, 20.0;
    /// Overrides the downward speed limit, m/s, 0.1..20.
    max_down_speed_mps: 0.1, 20.0;
}

// ---------------------------------------------------------------------------------------------
// boat
// ---------------------------------------------------------------------------------------------

/// How the boat moves on the water (before waves). Headings are degrees clockwise from north.
/// The board origin starts above NED (0, 0) in every kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BoatMotion {
    /// Not moving.
    Static {
        /// Bow direction, deg, -360..360. Default 0.
        #[serde(default)]
        heading_deg: f64,
    },
    /// Constant speed along a constant heading.
    Linear {
        /// Speed over water, m/s, 0..20.
        speed_mps: f64,
        /// Course and bow direction, deg.
        #[serde(default)]
        heading_deg: f64,
    },
    /// Speed over time, linearly interpolated between `[t_s, speed_mps]` points (held before the
    /// first and after the last), along a constant heading.
    Variable {
        /// `[[t_s, speed_mps], ...]`, times strictly increasing, speeds 0..20.
        profile: Vec<[f64; 2]>,
        /// Course and bow direction, deg.
        #[serde(default)]
        heading_deg: f64,
    },
    /// Constant speed and yaw rate: a circle of radius `speed_mps / yaw_rate_radps`.
    Circular {
        /// Speed over water, m/s, 0..20.
        speed_mps: f64,
        /// Yaw rate, rad/s, positive clockwise seen from above, -2..2.
        yaw_rate_radps: f64,
        /// Initial heading, deg.
        #[serde(default)]
        heading_deg: f64,
    },
}

impl Default for BoatMotion {
    fn default() -> Self {
        BoatMotion::Static { heading_deg: 0.0 }
    }
}

/// The boat: its motion and deck.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoatConfig {
    /// Motion, a table tagged by `kind` (`static`, `linear`, `variable`, `circular`). Default
    /// static, heading 0.
    pub motion: BoatMotion,
    /// Landing deck size `[length along the bow (board x), width (board y)]`, m, each 0.2..20.
    /// Default 1.2 x 1.2 m, the paper's deck. The board origin is at the deck centre.
    pub deck_size_m: [f64; 2],
    /// Deck top above the water line in calm water, m, 0..10. Default 1.25 (SPEC).
    pub deck_height_m: f64,
    /// Height above the water of the point the boat rolls and pitches about, m, 0..deck height.
    /// Default 0.5: an assumption, roughly a WAM-V's centre of gravity. The deck centre sways by
    /// (deck height - this) x angle.
    pub rotation_centre_height_m: f64,
    /// When the hull starts its motion (the waves run from the start either way).
    pub starts: BoatStart,
}

/// When the boat's hull starts to move.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoatStart {
    /// At the episode's start: the paper's flights begin over a boat already under way.
    #[default]
    AtOnce,
    /// When the landing mission takes control (`eval`: the mission start; the mock: the first
    /// OFFBOARD engagement), from rest to its speed at once, as `boatland-sim bridge` starts
    /// it under a real SITL: the controller meets the whole speed step from a hover.
    WithMission,
}

impl Default for BoatConfig {
    fn default() -> Self {
        Self {
            motion: BoatMotion::default(),
            deck_size_m: [1.2, 1.2],
            deck_height_m: 1.25,
            rotation_centre_height_m: 0.5,
            starts: BoatStart::AtOnce,
        }
    }
}

/// Waves: heave, roll and pitch sinusoids with seeded phases.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WavesConfig {
    /// Calm water: no heave, roll or pitch (easier than the floor; say `calm` in the name).
    pub calm: bool,
    /// Heave amplitude, m, 0..2. Default 0.05 (floor ±5 cm).
    pub heave_amplitude_m: f64,
    /// Heave period, s, 0.5..60. Default 4.0.
    pub heave_period_s: f64,
    /// Roll amplitude, deg, 0..30. Default 2 (floor ±2°).
    pub roll_amplitude_deg: f64,
    /// Roll period, s, 0.5..60. Default 5.5.
    pub roll_period_s: f64,
    /// Pitch amplitude, deg, 0..30. Default 2 (floor ±2°).
    pub pitch_amplitude_deg: f64,
    /// Pitch period, s, 0.5..60. Default 3.5.
    pub pitch_period_s: f64,
}

impl Default for WavesConfig {
    fn default() -> Self {
        Self {
            calm: false,
            heave_amplitude_m: 0.05,
            heave_period_s: 4.0,
            roll_amplitude_deg: 2.0,
            roll_period_s: 5.5,
            pitch_amplitude_deg: 2.0,
            pitch_period_s: 3.5,
        }
    }
}

/// Wind on the drone: mean plus an Ornstein–Uhlenbeck gust per horizontal axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindConfig {
    /// Still air: no mean wind and no gusts (easier than the floor; say so in the name).
    pub still: bool,
    /// Mean wind velocity (where the air goes) `[north, east]`, m/s, each ±30. Default [0, 0].
    pub mean_ned_mps: [f64; 2],
    /// Stationary standard deviation of the gust per axis, m/s, 0..10. Default 0.8: the gust
    /// magnitude then exceeds 2 m/s about 4 % of the time (Rayleigh), i.e. gusts reach 2 m/s.
    pub gust_sigma_mps: f64,
    /// Gust correlation time, s, 0.05..60. Default 2.
    pub gust_time_constant_s: f64,
    /// The gust vector's magnitude is clipped here, m/s, 0..20. Default 2 (floor: up to 2 m/s).
    pub gust_max_mps: f64,
}

impl Default for WindConfig {
    fn default() -> Self {
        Self { still: false, mean_ned_mps: [0.0, 0.0], gust_sigma_mps: 0.8, gust_time_constant_s: 2.0, gust_max_mps: 2.0 }
    }
}

/// The LiDAR-Lite v3 range sensor, looking along body z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeConfig {
    /// Noise half width, m, 0..1: the datasheet's ±2.5 cm accuracy modelled as uniform in
    /// ±0.025 m (an assumption: the datasheet gives a bound, not a distribution).
    pub noise_half_width_m: f64,
    /// Output resolution, m, 0..0.5. Default 0.01 (the sensor reports centimetres).
    pub quantisation_m: f64,
    /// Shortest reading, m; below it the reading is `None`. Default 0.05.
    pub min_m: f64,
    /// Longest reading, m; beyond it `None`. Default 40.
    pub max_m: f64,
    /// Sample rate the episode runner uses, Hz, 1..1000. Default 20 (floor).
    pub rate_hz: f64,
    /// Sensor position in the body frame (FRD), m, each ±1. Default [0, 0, 0.05]: 5 cm below the
    /// centre of mass (an assumption). Readings are from here along body z.
    pub offset_body_m: [f64; 3],
}

impl Default for RangeConfig {
    fn default() -> Self {
        Self {
            noise_half_width_m: 0.025,
            quantisation_m: 0.01,
            min_m: 0.05,
            max_m: 40.0,
            rate_hz: 20.0,
            offset_body_m: [0.0, 0.0, 0.05],
        }
    }
}

/// The true downward camera, in geometric mode (tag corners, no pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// The calibrated intrinsics and distortion (what the controller is told; the true lens
    /// differs by the `calibration_*` errors).
    pub model: CameraModel,
    /// The calibrated mount on the airframe (the true one differs by `calibration_mount_error_deg`).
    pub mount: CameraMount,
    /// Gaussian noise on each corner coordinate, px, 0..20. Default 0.5 (floor >= 0.5).
    pub corner_noise_sigma_px: f64,
    /// Capture-to-detection latency the episode runner applies, s, 0..1. Default 0.045
    /// (floor >= 0.040).
    pub latency_s: f64,
    /// Frame rate the episode runner uses, Hz, 1..240. Default 30 (floor).
    pub rate_hz: f64,
    /// Probability that a frame is lost, 0..1. Default 0.02 (floor >= 0.02).
    pub drop_probability: f64,
    /// A tag counts only if its shortest edge is at least this long, px, 0..1000. Default 12
    /// (floor). It must also lie wholly inside the image.
    pub min_tag_size_px: f64,
    /// `model` and `mount` are the calibration the controller is given; the true camera the
    /// world projects and renders with differs from it by a seeded error (its own stream): fx
    /// and fy each by a factor uniform in 1 ± this, 0..0.2. Default 0.01 (floor ±1 %).
    pub calibration_focal_error: f64,
    /// ... the principal point, each coordinate uniform in ± this, px, 0..50. Default 2 (floor).
    pub calibration_principal_point_error_px: f64,
    /// ... the mount's rotation, roll, pitch and yaw each uniform in ± this, deg, 0..10.
    /// Default 1 (floor).
    pub calibration_mount_error_deg: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            model: CameraModel::default(),
            mount: CameraMount::default(),
            corner_noise_sigma_px: 0.5,
            latency_s: 0.045,
            rate_hz: 30.0,
            drop_probability: 0.02,
            min_tag_size_px: 12.0,
            calibration_focal_error: 0.01,
            calibration_principal_point_error_px: 2.0,
            calibration_mount_error_deg: 1.0,
        }
    }
}

/// Attitude and velocity telemetry from the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Gaussian noise on roll, pitch and yaw, deg, 0..10. Default 0.2 (floor >= 0.2).
    pub attitude_noise_sigma_deg: f64,
    /// The attitude estimate's wandering bias on roll and pitch (a critically damped
    /// second-order process per axis, as the velocity bias), stationary σ, deg, 0..20. Default
    /// 1.2: PX4 SIH's EKF2 roll was 1.45° and its pitch 0.80° (σ) off its ground truth over the
    /// 24 landing flights (their own logs), changing 0.68° / 0.35° in 1 s and 1.7° / 0.9° in 5 s
    /// (floor 1.0°). The camera's view is turned into the level frame with it: h × its error.
    pub attitude_bias_sigma_deg: f64,
    /// ... its natural frequency ω, rad/s, 0.01..20. Default 0.46 (1.2° · ω fits the changes).
    pub attitude_bias_frequency_radps: f64,
    /// The yaw estimate's wandering bias, σ, deg, 0..45. Default 4.6: PX4 SIH's (5.9° rms with its
    /// mean; changes 1.5° in 1 s, 4.3° in 5 s; floor 3°).
    pub yaw_bias_sigma_deg: f64,
    /// ... its natural frequency ω, rad/s, 0.01..20. Default 0.3.
    pub yaw_bias_frequency_radps: f64,
    /// Gaussian noise on the body rates, deg/s, 0..50. Default 0.5 (gyro noise after the
    /// autopilot's filter; an assumption).
    pub rate_noise_sigma_degps: f64,
    /// Attitude sample rate the episode runner uses, Hz, 1..1000. Default 50 (floor).
    pub attitude_rate_hz: f64,
    /// Gaussian noise on each NED velocity component, m/s, 0..2. Default 0.03 (an EKF2 velocity
    /// with GPS, roughly).
    pub velocity_noise_sigma_mps: f64,
    /// Velocity sample rate the episode runner uses, Hz, 1..1000. Default 30 (PX4's
    /// `LOCAL_POSITION_NED` rate).
    pub velocity_rate_hz: f64,
    /// Autopilot-to-controller latency the episode runner applies, s, 0..1. Default 0.012
    /// (floor >= 0.010). The mock autopilot applies it to every message each way (its MAVLink
    /// link latency).
    pub latency_s: f64,
    /// The position estimate's slowly wandering error (an Ornstein–Uhlenbeck process per
    /// axis): stationary σ per horizontal axis, m, 0..10. Default 0.03 (the position follows
    /// the GPS; most of the disagreement is the velocity's bias). With the two below and
    /// the velocity bias it makes position and velocity disagree as PX4's GPS-aided EKF2 does
    /// (AUTOPILOTS.md: |Δpos/Δt − vel| rms over 0.5 s windows 0.25–0.29 m/s on SIH, whose GPS
    /// has 0.2 m of white noise; floor >= 0.25, see [`super::sensors::estimate_disagreement_rms`]).
    pub position_error_sigma_m: f64,
    /// ... σ of the vertical axis, m, 0..10. Default 0.08.
    pub position_error_vertical_sigma_m: f64,
    /// ... its correlation time, s, 0.05..600. Default 1.5.
    pub position_error_time_constant_s: f64,
    /// The velocity estimate's wandering bias (a critically damped second-order Gauss–Markov
    /// process per axis, see [`super::sensors::bias_increment_sigma_mps`]; the vertical axis gets
    /// half): stationary σ per horizontal axis, m/s, 0..2. Default 0.27: PX4 SIH's EKF2 velocity
    /// was 0.274 m/s rms per axis off its ground truth in the 24 flights of 2026-12-21 (0.234 on
    /// those of 2026-12-17; its own flight logs, `scripts/ekf-bias.py`), and |Δpos/Δt − vel|
    /// 0.25–0.29 m/s. It is on top of `velocity_noise_sigma_mps` (white), and the drone flies it:
    /// the autopilot holds its *estimated* velocity at a companion's setpoint
    /// ([`super::World::set_setpoint_on_estimate`]).
    pub velocity_bias_sigma_mps: f64,
    /// ... its natural frequency ω, rad/s, 0.01..20. Default 0.69: with σ 0.27 the bias changes by
    /// 0.150 m/s (σ) in 1 s and 0.242 in 2 s, as PX4 SIH's did (0.149 and 0.235 on 2026-12-21;
    /// floor: 0.13 in 1 s). Higher wanders faster.
    pub velocity_bias_frequency_radps: f64,
    /// The velocity bias's fast part, an Ornstein–Uhlenbeck process per axis (the vertical gets
    /// half) on top of the wandering one, which the drone flies as well: stationary σ, m/s,
    /// 0..1. Default 0.03: PX4 SIH's velocity error changed by 0.030 / 0.054 m/s over 0.1 /
    /// 0.25 s (`scripts/ekf-bias.py`), the wandering part alone 0.017 / 0.041; with τ 0.2 s this
    /// adds 0.027 / 0.036 (the GPS fusions' jolts, which PX4's controller flies).
    pub velocity_bias_fast_sigma_mps: f64,
    /// ... its correlation time, s, 0.01..10. Default 0.2.
    pub velocity_bias_fast_time_constant_s: f64,
    /// The velocity estimate's horizontal error per m/s of vertical speed (m/s per m/s, 0..2),
    /// along a direction drawn per episode, on the vertical speed low-passed over
    /// `velocity_bias_vertical_lag_s`; added to the wandering bias. Its size is drawn per episode,
    /// uniformly between this and `velocity_bias_vertical_coupling_max`. Default 0.27 to 0.66: the
    /// lowest and the highest of the 24 flights of 2026-12-21 (norm per flight, `scripts/ekf-bias.py
    /// --vertical`, PX4 SIH's own logs; median of the flights' components (−0.10, +0.27), norm
    /// 0.29; four campaigns of 24 gave medians of 0.20–0.29). In one of those flights the error
    /// reached +0.99 m/s within 2 s of a 1.1 m/s descent, right over the deck (floor >= 0.2; the
    /// world of 2026-12-17 had 0.28 for every episode).
    pub velocity_bias_vertical_coupling: f64,
    /// ... the largest size drawn (m/s per m/s, >= `velocity_bias_vertical_coupling`, ..2).
    /// Default 0.66.
    pub velocity_bias_vertical_coupling_max: f64,
    /// ... the time constant of the low-pass on the vertical speed, s, 0..5. Default 0.5 (the
    /// fit's best, 0.3–0.6 s).
    pub velocity_bias_vertical_lag_s: f64,
    /// The vertical velocity estimate's offset near the ground (estimate minus truth, NED, m/s;
    /// + = the estimate descends faster than the drone does, so a drone flying its estimate sinks
    /// slower than commanded), drawn per episode as `velocity_bias_ground_min_mps` plus an
    /// exponential draw whose mean makes the episodes' mean this (before the cap `velocity_bias_ground_max_mps`), m/s, -1..1. Full at or below
    /// `velocity_bias_ground_height_m` above the surface under the drone, fading linearly to 0 at
    /// twice that. Default 0.06: PX4 SIH's vertical velocity estimate between 0.05 and 1 m above
    /// the ground was +0.06 m/s off its truth on average over the 24 flights of 2026-12-21 (per
    /// flight −0.02 to +0.26, `scripts/ekf-bias.py --vertical`); its final descent took 4.0 s
    /// below 0.6 m where the world's without it took 2.9 s (floor >= 0.04).
    pub velocity_bias_ground_mean_mps: f64,
    /// ... the lowest offset drawn, m/s, -1..`velocity_bias_ground_mean_mps`. Default −0.02 (the
    /// lowest flight's); the exponential's tail gives 3 % of episodes above +0.26.
    pub velocity_bias_ground_min_mps: f64,
    /// ... the highest offset drawn (larger draws are this), m/s, `velocity_bias_ground_mean_mps`..1.
    /// Default 0.30: the highest flight's +0.26, rounded up (the exponential alone left one
    /// paper-table episode in 320 at +0.45 m/s, hovering half a metre up for 50 s: beyond
    /// anything measured).
    pub velocity_bias_ground_max_mps: f64,
    /// ... the height below which it is whole, m, 0..20. Default 1.0.
    pub velocity_bias_ground_height_m: f64,
    /// The mock autopilot's boot clock (`time_boot_ms` and every autopilot timestamp) runs at
    /// `(1 + this)` times real time, -0.05..0.05. Default -0.006: PX4 SIH's ran 0.4–0.8 % slow
    /// (AUTOPILOTS.md; floor |this| >= 0.004).
    pub boot_clock_rate_error: f64,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            attitude_noise_sigma_deg: 0.2,
            attitude_bias_sigma_deg: 1.2,
            attitude_bias_frequency_radps: 0.46,
            yaw_bias_sigma_deg: 4.6,
            yaw_bias_frequency_radps: 0.3,
            rate_noise_sigma_degps: 0.5,
            attitude_rate_hz: 50.0,
            velocity_noise_sigma_mps: 0.03,
            velocity_rate_hz: 30.0,
            latency_s: 0.012,
            position_error_sigma_m: 0.03,
            position_error_vertical_sigma_m: 0.08,
            position_error_time_constant_s: 1.5,
            velocity_bias_sigma_mps: 0.27,
            velocity_bias_frequency_radps: 0.69,
            velocity_bias_fast_sigma_mps: 0.03,
            velocity_bias_fast_time_constant_s: 0.2,
            velocity_bias_vertical_coupling: 0.27,
            velocity_bias_vertical_coupling_max: 0.66,
            velocity_bias_vertical_lag_s: 0.5,
            velocity_bias_ground_mean_mps: 0.06,
            velocity_bias_ground_min_mps: -0.02,
            velocity_bias_ground_max_mps: 0.30,
            velocity_bias_ground_height_m: 1.0,
            boot_clock_rate_error: -0.006,
        }
    }
}

/// The drone's initial state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StartConfig {
    /// Height of the centre of mass above the deck top, m, 0.3..200 (ignored when `on_deck`).
    /// Default 4.
    pub height_above_deck_m: f64,
    /// Horizontal offset of the centre of mass from the board origin, in NED `[north, east]`, m,
    /// each ±500. Default [0, 0]. With `on_deck` it must lie on the deck.
    pub offset_m: [f64; 2],
    /// Heading, deg, -360..360. Default 0.
    pub yaw_deg: f64,
    /// Start landed on the deck (for take-off from a moving deck). Default false. A start on the
    /// deck is not a touchdown.
    pub on_deck: bool,
    /// Start with the boat's velocity (flying along over the moving deck, trimmed for the wind).
    /// Default false: the drone starts hovering (zero ground velocity, trimmed for the wind)
    /// and a moving boat drifts away from under it. Ignored when `on_deck` (the drone then
    /// moves with the deck).
    pub match_boat_velocity: bool,
}

impl Default for StartConfig {
    fn default() -> Self {
        Self { height_above_deck_m: 4.0, offset_m: [0.0, 0.0], yaw_deg: 0.0, on_deck: false, match_boat_velocity: false }
    }
}

// ---------------------------------------------------------------------------------------------
// validation
// ---------------------------------------------------------------------------------------------

fn check(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(format!("{key} = {v} must be within {lo}..{hi}"))
    }
}

impl WorldConfig {
    /// Checks every value for physical sense (not for the realism floor: see
    /// [`Self::easier_than_floor`]).
    ///
    /// # Errors
    /// A message naming the first bad key, dotted (`boat.deck_size_m`).
    pub fn validate(&self) -> Result<(), String> {
        self.drone.validate()?;
        let p = self.drone.params();
        if p.min_thrust_fraction * p.max_thrust_to_weight >= 0.95 {
            return Err("drone.min_thrust_fraction x drone.max_thrust_to_weight must be < 0.95 (the drone must be able to descend)".into());
        }

        let b = &self.boat;
        match &b.motion {
            BoatMotion::Static { heading_deg } => check("boat.motion.heading_deg", *heading_deg, -360.0, 360.0)?,
            BoatMotion::Linear { speed_mps, heading_deg } => {
                check("boat.motion.speed_mps", *speed_mps, 0.0, 20.0)?;
                check("boat.motion.heading_deg", *heading_deg, -360.0, 360.0)?;
            }
            BoatMotion::Variable { profile, heading_deg } => {
                check("boat.motion.heading_deg", *heading_deg, -360.0, 360.0)?;
                if profile.is_empty() || profile.len() > 10_000 {
                    return Err(format!("boat.motion.profile needs 1..=10000 [t_s, speed_mps] points, has {}", profile.len()));
                }
                for (i, [t, v]) in profile.iter().enumerate() {
                    check(&format!("boat.motion.profile[{i}][0] (t_s)"), *t, -1e6, 1e6)?;
                    check(&format!("boat.motion.profile[{i}][1] (speed_mps)"), *v, 0.0, 20.0)?;
                    if i > 0 && *t <= profile[i - 1][0] {
                        return Err(format!("boat.motion.profile[{i}][0] = {t} must be after the previous time {}", profile[i - 1][0]));
                    }
                }
            }
            BoatMotion::Circular { speed_mps, yaw_rate_radps, heading_deg } => {
                check("boat.motion.speed_mps", *speed_mps, 0.0, 20.0)?;
                check("boat.motion.yaw_rate_radps", *yaw_rate_radps, -2.0, 2.0)?;
                check("boat.motion.heading_deg", *heading_deg, -360.0, 360.0)?;
            }
        }
        check("boat.deck_size_m[0]", b.deck_size_m[0], 0.2, 20.0)?;
        check("boat.deck_size_m[1]", b.deck_size_m[1], 0.2, 20.0)?;
        check("boat.deck_height_m", b.deck_height_m, 0.0, 10.0)?;
        check("boat.rotation_centre_height_m", b.rotation_centre_height_m, 0.0, b.deck_height_m)?;

        let w = &self.waves;
        check("waves.heave_amplitude_m", w.heave_amplitude_m, 0.0, 2.0)?;
        check("waves.heave_period_s", w.heave_period_s, 0.5, 60.0)?;
        check("waves.roll_amplitude_deg", w.roll_amplitude_deg, 0.0, 30.0)?;
        check("waves.roll_period_s", w.roll_period_s, 0.5, 60.0)?;
        check("waves.pitch_amplitude_deg", w.pitch_amplitude_deg, 0.0, 30.0)?;
        check("waves.pitch_period_s", w.pitch_period_s, 0.5, 60.0)?;
        if !w.calm && w.heave_amplitude_m >= b.deck_height_m {
            return Err("waves.heave_amplitude_m must be below boat.deck_height_m (the deck would go under)".into());
        }

        let wi = &self.wind;
        check("wind.mean_ned_mps[0]", wi.mean_ned_mps[0], -30.0, 30.0)?;
        check("wind.mean_ned_mps[1]", wi.mean_ned_mps[1], -30.0, 30.0)?;
        check("wind.gust_sigma_mps", wi.gust_sigma_mps, 0.0, 10.0)?;
        check("wind.gust_time_constant_s", wi.gust_time_constant_s, 0.05, 60.0)?;
        check("wind.gust_max_mps", wi.gust_max_mps, 0.0, 20.0)?;

        let r = &self.range;
        check("range.noise_half_width_m", r.noise_half_width_m, 0.0, 1.0)?;
        check("range.quantisation_m", r.quantisation_m, 0.0, 0.5)?;
        check("range.min_m", r.min_m, 0.0, 10.0)?;
        check("range.max_m", r.max_m, r.min_m, 1000.0)?;
        check("range.rate_hz", r.rate_hz, 1.0, 1000.0)?;
        for (i, o) in r.offset_body_m.iter().enumerate() {
            check(&format!("range.offset_body_m[{i}]"), *o, -1.0, 1.0)?;
        }

        let c = &self.camera;
        c.model.validate().map_err(|e| format!("camera.model: {e}"))?;
        for (i, o) in c.mount.offset_body_m.iter().enumerate() {
            check(&format!("camera.mount.offset_body_m[{i}]"), *o, -1.0, 1.0)?;
        }
        check("camera.mount.yaw_deg", c.mount.yaw_deg, -360.0, 360.0)?;
        check("camera.corner_noise_sigma_px", c.corner_noise_sigma_px, 0.0, 20.0)?;
        check("camera.latency_s", c.latency_s, 0.0, 1.0)?;
        check("camera.rate_hz", c.rate_hz, 1.0, 240.0)?;
        check("camera.drop_probability", c.drop_probability, 0.0, 1.0)?;
        check("camera.min_tag_size_px", c.min_tag_size_px, 0.0, 1000.0)?;

        let t = &self.telemetry;
        check("telemetry.attitude_noise_sigma_deg", t.attitude_noise_sigma_deg, 0.0, 10.0)?;
        check("telemetry.attitude_bias_sigma_deg", t.attitude_bias_sigma_deg, 0.0, 20.0)?;
        check("telemetry.attitude_bias_frequency_radps", t.attitude_bias_frequency_radps, 0.01, 20.0)?;
        check("telemetry.yaw_bias_sigma_deg", t.yaw_bias_sigma_deg, 0.0, 45.0)?;
        check("telemetry.yaw_bias_frequency_radps", t.yaw_bias_frequency_radps, 0.01, 20.0)?;
        check("telemetry.rate_noise_sigma_degps", t.rate_noise_sigma_degps, 0.0, 50.0)?;
        check("telemetry.attitude_rate_hz", t.attitude_rate_hz, 1.0, 1000.0)?;
        check("telemetry.velocity_noise_sigma_mps", t.velocity_noise_sigma_mps, 0.0, 2.0)?;
        check("telemetry.velocity_rate_hz", t.velocity_rate_hz, 1.0, 1000.0)?;
        check("telemetry.latency_s", t.latency_s, 0.0, 1.0)?;
        check("telemetry.position_error_sigma_m", t.position_error_sigma_m, 0.0, 10.0)?;
        check("telemetry.position_error_vertical_sigma_m", t.position_error_vertical_sigma_m, 0.0, 10.0)?;
        check("telemetry.position_error_time_constant_s", t.position_error_time_constant_s, 0.05, 600.0)?;
        check("telemetry.velocity_bias_sigma_mps", t.velocity_bias_sigma_mps, 0.0, 2.0)?;
        check("telemetry.velocity_bias_frequency_radps", t.velocity_bias_frequency_radps, 0.01, 20.0)?;
        check("telemetry.velocity_bias_fast_sigma_mps", t.velocity_bias_fast_sigma_mps, 0.0, 1.0)?;
        check("telemetry.velocity_bias_fast_time_constant_s", t.velocity_bias_fast_time_constant_s, 0.01, 10.0)?;
        check("telemetry.velocity_bias_vertical_coupling", t.velocity_bias_vertical_coupling, 0.0, 2.0)?;
        check("telemetry.velocity_bias_vertical_coupling_max", t.velocity_bias_vertical_coupling_max, t.velocity_bias_vertical_coupling, 2.0)?;
        check("telemetry.velocity_bias_vertical_lag_s", t.velocity_bias_vertical_lag_s, 0.0, 5.0)?;
        check("telemetry.velocity_bias_ground_mean_mps", t.velocity_bias_ground_mean_mps, -1.0, 1.0)?;
        check("telemetry.velocity_bias_ground_min_mps", t.velocity_bias_ground_min_mps, -1.0, t.velocity_bias_ground_mean_mps)?;
        check("telemetry.velocity_bias_ground_max_mps", t.velocity_bias_ground_max_mps, t.velocity_bias_ground_mean_mps, 1.0)?;
        check("telemetry.velocity_bias_ground_height_m", t.velocity_bias_ground_height_m, 0.0, 20.0)?;
        check("telemetry.boot_clock_rate_error", t.boot_clock_rate_error, -0.05, 0.05)?;
        check("camera.calibration_focal_error", c.calibration_focal_error, 0.0, 0.2)?;
        check("camera.calibration_principal_point_error_px", c.calibration_principal_point_error_px, 0.0, 50.0)?;
        check("camera.calibration_mount_error_deg", c.calibration_mount_error_deg, 0.0, 10.0)?;

        let s = &self.start;
        check("start.height_above_deck_m", s.height_above_deck_m, 0.3, 200.0)?;
        check("start.offset_m[0]", s.offset_m[0], -500.0, 500.0)?;
        check("start.offset_m[1]", s.offset_m[1], -500.0, 500.0)?;
        check("start.yaw_deg", s.yaw_deg, -360.0, 360.0)?;
        if s.on_deck {
            // The offset is in NED; the deck's orientation at t = 0 is the boat's heading.
            let h = self.boat.initial_heading_deg().to_radians();
            let (sh, ch) = h.sin_cos();
            let [n, e] = s.offset_m;
            let along = ch * n + sh * e;
            let across = -sh * n + ch * e;
            if along.abs() > b.deck_size_m[0] / 2.0 || across.abs() > b.deck_size_m[1] / 2.0 {
                return Err(format!("start.offset_m = {:?} is off the deck, but start.on_deck = true", s.offset_m));
            }
        }
        Ok(())
    }

    /// Keys whose values make this world easier than SPEC's realism floor (empty for the
    /// default). A scenario with any says so in its name (`calm`, `still`, `ideal`).
    pub fn easier_than_floor(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let f = WorldConfig::default();
        let p = self.drone.params();
        let pf = DroneParams::of(self.drone.profile);
        let mut easier = |cond: bool, key: &'static str| {
            if cond {
                v.push(key);
            }
        };
        easier(p.max_horizontal_accel_mps2 > 5.0, "drone.max_horizontal_accel_mps2");
        easier(p.max_tilt_deg > 35.0, "drone.max_tilt_deg");
        easier(p.attitude_time_constant_s < 0.1, "drone.attitude_time_constant_s");
        easier(p.max_up_speed_mps > 3.0, "drone.max_up_speed_mps");
        easier(p.max_down_speed_mps > 1.5, "drone.max_down_speed_mps");
        easier(p.drag_linear_per_s < pf.drag_linear_per_s, "drone.drag_linear_per_s");
        easier(p.drag_quadratic_per_m < pf.drag_quadratic_per_m, "drone.drag_quadratic_per_m");
        easier(p.setpoint_delay_s < 0.1, "drone.setpoint_delay_s");
        // Whatever the gains: a velocity step faster than PX4 SIH's anywhere on its curve.
        let step = super::drone::velocity_step_response(p, 0.0, 0.005);
        let faster = super::drone::PX4_SIH_STEP.iter().zip(&step).any(|(&(_, px4), v)| *v > px4 + super::drone::STEP_TOLERANCE_MPS);
        easier(faster, "drone.velocity_step_response");
        let (w, wf) = (&self.waves, &f.waves);
        easier(w.calm, "waves.calm");
        easier(w.heave_amplitude_m < wf.heave_amplitude_m, "waves.heave_amplitude_m");
        easier(w.roll_amplitude_deg < wf.roll_amplitude_deg, "waves.roll_amplitude_deg");
        easier(w.pitch_amplitude_deg < wf.pitch_amplitude_deg, "waves.pitch_amplitude_deg");
        easier(self.wind.still, "wind.still");
        easier(self.wind.gust_max_mps < f.wind.gust_max_mps, "wind.gust_max_mps");
        easier(self.wind.gust_sigma_mps < f.wind.gust_sigma_mps, "wind.gust_sigma_mps");
        let (r, rf) = (&self.range, &f.range);
        easier(r.noise_half_width_m < rf.noise_half_width_m, "range.noise_half_width_m");
        easier(r.quantisation_m < rf.quantisation_m, "range.quantisation_m");
        easier(r.rate_hz > rf.rate_hz, "range.rate_hz");
        let (c, cf) = (&self.camera, &f.camera);
        easier(c.corner_noise_sigma_px < cf.corner_noise_sigma_px, "camera.corner_noise_sigma_px");
        easier(c.latency_s < 0.040, "camera.latency_s");
        easier(c.rate_hz > cf.rate_hz, "camera.rate_hz");
        easier(c.drop_probability < cf.drop_probability, "camera.drop_probability");
        easier(c.min_tag_size_px < cf.min_tag_size_px, "camera.min_tag_size_px");
        let (t, tf) = (&self.telemetry, &f.telemetry);
        easier(t.attitude_noise_sigma_deg < tf.attitude_noise_sigma_deg, "telemetry.attitude_noise_sigma_deg");
        easier(t.attitude_bias_sigma_deg < 1.0, "telemetry.attitude_bias_sigma_deg");
        easier(t.yaw_bias_sigma_deg < 3.0, "telemetry.yaw_bias_sigma_deg");
        easier(t.attitude_rate_hz > tf.attitude_rate_hz, "telemetry.attitude_rate_hz");
        easier(t.latency_s < 0.010, "telemetry.latency_s");
        easier(t.boot_clock_rate_error.abs() < 0.004, "telemetry.boot_clock_rate_error");
        easier(super::sensors::estimate_disagreement_rms(t, 1, 300.0) < 0.25, "telemetry.estimate_disagreement");
        let wander = super::sensors::bias_increment_sigma_mps(t.velocity_bias_sigma_mps, t.velocity_bias_frequency_radps, 1.0);
        easier(wander < 0.13, "telemetry.velocity_bias_wander");
        easier(t.velocity_bias_vertical_coupling < 0.2, "telemetry.velocity_bias_vertical_coupling");
        easier(t.velocity_bias_vertical_coupling_max < 0.6, "telemetry.velocity_bias_vertical_coupling_max");
        easier(t.velocity_bias_ground_mean_mps < 0.04, "telemetry.velocity_bias_ground_mean_mps");
        easier(t.velocity_bias_fast_sigma_mps < 0.025, "telemetry.velocity_bias_fast_sigma_mps");
        easier(c.calibration_focal_error < 0.01, "camera.calibration_focal_error");
        easier(c.calibration_principal_point_error_px < 2.0, "camera.calibration_principal_point_error_px");
        easier(c.calibration_mount_error_deg < 1.0, "camera.calibration_mount_error_deg");
        v
    }
}

impl BoatMotion {
    /// The speed that names the scenario, m/s: 0 static, the speed of linear and circular
    /// motion, the highest speed of a variable profile.
    pub fn nominal_speed_mps(&self) -> f64 {
        match self {
            BoatMotion::Static { .. } => 0.0,
            BoatMotion::Linear { speed_mps, .. } | BoatMotion::Circular { speed_mps, .. } => *speed_mps,
            BoatMotion::Variable { profile, .. } => profile.iter().map(|p| p[1]).fold(0.0, f64::max),
        }
    }
}

impl BoatConfig {
    /// The boat's heading at t = 0, deg.
    pub fn initial_heading_deg(&self) -> f64 {
        match &self.motion {
            BoatMotion::Static { heading_deg }
            | BoatMotion::Linear { heading_deg, .. }
            | BoatMotion::Variable { heading_deg, .. }
            | BoatMotion::Circular { heading_deg, .. } => *heading_deg,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_the_floor() {
        let c = WorldConfig::default();
        c.validate().unwrap();
        assert!(c.easier_than_floor().is_empty(), "{:?}", c.easier_than_floor());
    }

    #[test]
    fn toml_round_trip_and_partial_files() {
        let c = WorldConfig::default();
        let s = toml::to_string(&c).unwrap();
        let back: WorldConfig = toml::from_str(&s).unwrap();
        assert_eq!(back, c);

        let t = r#"
            [drone]
            profile = "hexacopter"
            mass_kg = 2.6
            [boat.motion]
            kind = "circular"
            speed_mps = 0.1
            yaw_rate_radps = 0.2
            [waves]
            calm = true
        "#;
        let c: WorldConfig = toml::from_str(t).unwrap();
        c.validate().unwrap();
        assert_eq!(c.drone.params().mass_kg, 2.6);
        assert_eq!(c.drone.params().attitude_time_constant_s, 0.15);
        assert_eq!(c.boat.motion, BoatMotion::Circular { speed_mps: 0.1, yaw_rate_radps: 0.2, heading_deg: 0.0 });
        assert_eq!(c.easier_than_floor(), vec!["waves.calm"]);

        let v: WorldConfig = toml::from_str("[boat.motion]\nkind = \"variable\"\nprofile = [[0.0, 1.0], [5.0, 3.0]]\n").unwrap();
        v.validate().unwrap();
    }

    #[test]
    fn every_motion_kind_round_trips_through_toml() {
        for motion in [
            BoatMotion::Static { heading_deg: 10.0 },
            BoatMotion::Linear { speed_mps: 8.9, heading_deg: -30.0 },
            BoatMotion::Variable { profile: vec![[0.0, 0.0], [5.0, 4.0], [9.0, 11.0]], heading_deg: 90.0 },
            BoatMotion::Circular { speed_mps: 0.1, yaw_rate_radps: -0.3, heading_deg: 0.0 },
        ] {
            let mut c = WorldConfig::default();
            c.boat.motion = motion.clone();
            c.validate().unwrap();
            let table = toml::Table::try_from(&c).unwrap();
            let back: WorldConfig = toml::Value::Table(table).try_into().unwrap();
            assert_eq!(back.boat.motion, motion);
        }
        let v = BoatMotion::Variable { profile: vec![[0.0, 1.0], [5.0, 3.0]], heading_deg: 0.0 };
        assert_eq!(v.nominal_speed_mps(), 3.0);
    }

    #[test]
    fn the_px4_floor_is_enforced() {
        let flags = |f: &dyn Fn(&mut WorldConfig)| {
            let mut c = WorldConfig::default();
            f(&mut c);
            c.validate().unwrap();
            c.easier_than_floor()
        };
        assert_eq!(flags(&|c| c.telemetry.boot_clock_rate_error = -0.002), vec!["telemetry.boot_clock_rate_error"]);
        assert!(flags(&|c| c.telemetry.boot_clock_rate_error = 0.005).is_empty(), "fast by 0.5 % is as hard");
        assert_eq!(flags(&|c| c.telemetry.velocity_bias_sigma_mps = 0.04), vec!["telemetry.estimate_disagreement", "telemetry.velocity_bias_wander"]);
        // Version 2's slow bias (an Ornstein–Uhlenbeck τ 5 s, σ 0.17 changed 0.10 m/s in 1 s).
        assert_eq!(flags(&|c| c.telemetry.velocity_bias_frequency_radps = 0.3), vec!["telemetry.velocity_bias_wander"]);
        assert!(flags(&|c| c.telemetry.position_error_sigma_m = 0.3).is_empty());
        assert_eq!(flags(&|c| c.telemetry.velocity_bias_vertical_coupling = 0.1), vec!["telemetry.velocity_bias_vertical_coupling"]);
        assert_eq!(flags(&|c| c.telemetry.attitude_bias_sigma_deg = 0.0), vec!["telemetry.attitude_bias_sigma_deg"]);
        assert_eq!(flags(&|c| c.telemetry.yaw_bias_sigma_deg = 1.0), vec!["telemetry.yaw_bias_sigma_deg"]);
        assert_eq!(flags(&|c| c.camera.calibration_focal_error = 0.0), vec!["camera.calibration_focal_error"]);
        assert_eq!(flags(&|c| c.camera.calibration_principal_point_error_px = 1.0), vec!["camera.calibration_principal_point_error_px"]);
        assert_eq!(flags(&|c| c.camera.calibration_mount_error_deg = 0.5), vec!["camera.calibration_mount_error_deg"]);
        // No delay: faster than SIH at 0.29 s.
        assert_eq!(flags(&|c| c.drone.setpoint_delay_s = Some(0.0)), vec!["drone.setpoint_delay_s", "drone.velocity_step_response"]);
        // Stiffer gains with the delay kept: caught by the step response alone.
        assert_eq!(flags(&|c| c.drone.vel_xy_p_per_s = Some(3.0)), vec!["drone.velocity_step_response"]);
        // A slower drone is harder, not easier.
        assert!(flags(&|c| c.drone.vel_xy_p_per_s = Some(1.2)).is_empty());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        assert!(toml::from_str::<WorldConfig>("[wind]\nspeed = 3.0\n").is_err());
        assert!(toml::from_str::<WorldConfig>("[boat.motion]\nkind = \"linear\"\nspeed_mps = 1.0\nfoo = 1\n").is_err());
        assert!(toml::from_str::<WorldConfig>("[drone]\nmass = 1.0\n").is_err());
    }

    #[test]
    fn validation_names_the_key() {
        let mut c = WorldConfig::default();
        c.boat.deck_size_m = [0.0, 1.2];
        assert!(c.validate().unwrap_err().starts_with("boat.deck_size_m[0]"));
        let mut c = WorldConfig::default();
        c.drone.max_tilt_deg = Some(100.0);
        assert!(c.validate().unwrap_err().starts_with("drone.max_tilt_deg"));
        let mut c = WorldConfig::default();
        c.boat.motion = BoatMotion::Variable { profile: vec![[0.0, 1.0], [0.0, 2.0]], heading_deg: 0.0 };
        assert!(c.validate().unwrap_err().starts_with("boat.motion.profile[1][0]"));
        let mut c = WorldConfig::default();
        c.start.on_deck = true;
        c.start.offset_m = [0.7, 0.0];
        assert!(c.validate().unwrap_err().starts_with("start.offset_m"));
    }
}
