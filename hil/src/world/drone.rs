//! The multirotor: a point mass with thrust along body z, drag on the air-relative velocity, a
//! first-order, rate-limited roll/pitch response, a first-order yaw rate, and a first-order motor
//! lag, flown by a PX4-like velocity controller (`MulticopterPositionControl`'s velocity loop:
//! PID to an acceleration setpoint, limits, thrust vector, attitude for the current heading).
//!
//! The roll and pitch *rates* come out of the attitude dynamics, so the rates the controller is
//! judged on are real ones, not the derivative of a teleported attitude.
//!
//! Attitude state: the thrust axis (body z) in the level frame, a unit vector that moves towards
//! the commanded axis with the attitude time constant, its angular speed limited to the tilt rate
//! limit; heading separately. This is the roll/pitch first-order response without inverse and
//! forward trigonometry on the step's critical path (the Euler angles for the report are derived
//! off it), and the tilt limit holds exactly because the commanded axis stays in the tilt cone
//! and the cone is convex.
//!
//! The setpoint reaches the velocity loop through a transport delay (`setpoint_delay_s`, 0.13 s):
//! PX4's path from the MAVLink receiver through the offboard mode, the trajectory setpoint and
//! the position controller, which real PX4 SIH shows as 0.1–0.2 s before the drone moves.
//!
//! Calibration (Iris, test `velocity_step_follows_px4_sih_whole_curve`), against PX4 SIH's 2 m/s
//! velocity step from hover (OFFBOARD, LOCAL_NED setpoints at 20 Hz; AUTOPILOTS.md):
//!
//! | after | 0.29 s | 0.69 s | 1 s | 2 s | 3 s |
//! |---|---|---|---|---|---|
//! | PX4 SIH, m/s | 0.2 | 1.0 | 1.25–1.27 | 1.53 | 1.59 |
//! | this model (200 Hz physics), m/s | 0.229 | 0.973 | 1.283 | 1.565 | 1.602 |
//!
//! About first order with τ ≈ 0.6 s and gain ≈ 0.8 over 3 s: a P gain of 1.6 against 0.45 /s of
//! linear drag sets both, the small integrator (0.05) only creeps towards the setpoint, and the
//! delay plus the attitude lag give the slow start. Full acceleration (5 m/s²) holds 11 m/s
//! against the drag.

use super::config::DroneParams;
use boatland::types::Attitude;
use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;
use std::f64::consts::PI;

/// Gravity, m/s².
pub const G_MPS2: f64 = 9.81;

/// The drone's true state, as the physics has it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneState {
    /// Centre of mass in NED, m.
    pub position_ned_m: Vector3<f64>,
    /// Velocity of the centre of mass in NED, m/s.
    pub velocity_ned_mps: Vector3<f64>,
    /// Kinematic acceleration (dv/dt) in NED, m/s² (an accelerometer would read this minus g).
    pub acceleration_ned_mps2: Vector3<f64>,
    /// Rotation taking body (FRD) vectors to NED.
    pub rotation_ned_body: Matrix3<f64>,
    /// True attitude: ZYX Euler angles and body rates (what `ATTITUDE` reports, noise-free).
    pub attitude: Attitude,
    /// Specific thrust along -body z, m/s².
    pub thrust_mps2: f64,
    /// Resting on the deck.
    pub landed: bool,
}

/// The drone with its velocity controller.
#[derive(Debug, Clone)]
pub struct Drone {
    params: DroneParams,
    state: DroneState,
    t_max: f64,
    t_min: f64,
    tan_tilt: f64,
    tilt_rate_max: f64,
    yaw_rate_max: f64,
    /// Body z axis in the level frame (unit): `(sin(pitch) cos(roll), -sin(roll), cos(pitch) cos(roll))`.
    axis: Vector3<f64>,
    /// sin and cos of the reported roll and pitch: `[sin r, cos r, sin p, cos p]`.
    roll_pitch_trig: [f64; 4],
    yaw: f64,
    sin_cos_yaw: (f64, f64),
    /// Euler yaw rate (heading rate), rad/s.
    yaw_rate: f64,
    int_xy: [f64; 2],
    int_z: f64,
    sp_velocity: Vector3<f64>,
    sp_yaw_rate: f64,
    /// The drone's own clock, s: the sum of its steps (for the setpoint delay line).
    clock_s: f64,
    /// Setpoints on their way to the velocity loop: `(due on clock_s, velocity, yaw rate)`, in
    /// order. At most one per step (a later one in the same step replaces it), so it holds
    /// `setpoint_delay_s / dt + 1` entries; its capacity is reserved at construction.
    delay_line: VecDeque<(f64, Vector3<f64>, f64)>,
    /// `(dt, 1/effective attitude tau, yaw gain, motor gain)` of the last step.
    cache: (f64, f64, f64, f64),
}

impl Drone {
    /// A drone at `position`, moving at `velocity`, level, heading `yaw_rad`, hover thrust,
    /// with the setpoint equal to `velocity`. Call [`Drone::trim`] to start in steady flight.
    pub fn new(params: DroneParams, position: Vector3<f64>, velocity: Vector3<f64>, yaw_rad: f64) -> Drone {
        let t_max = params.max_thrust_to_weight * G_MPS2;
        let mut d = Drone {
            params,
            state: DroneState {
                position_ned_m: position,
                velocity_ned_mps: velocity,
                acceleration_ned_mps2: Vector3::zeros(),
                rotation_ned_body: Matrix3::identity(),
                attitude: Attitude::default(),
                thrust_mps2: G_MPS2,
                landed: false,
            },
            t_max,
            t_min: params.min_thrust_fraction * t_max,
            tan_tilt: params.max_tilt_deg.to_radians().tan(),
            tilt_rate_max: params.max_tilt_rate_degps.to_radians(),
            yaw_rate_max: params.max_yaw_rate_degps.to_radians(),
            axis: Vector3::z(),
            roll_pitch_trig: [0.0, 1.0, 0.0, 1.0],
            yaw: yaw_rad,
            sin_cos_yaw: yaw_rad.sin_cos(),
            yaw_rate: 0.0,
            int_xy: [0.0; 2],
            int_z: 0.0,
            sp_velocity: Vector3::zeros(),
            sp_yaw_rate: 0.0,
            clock_s: 0.0,
            delay_line: VecDeque::with_capacity(512),
            cache: (f64::NAN, 0.0, 0.0, 0.0),
        };
        d.set_setpoint(velocity, 0.0);
        d.apply_pending(f64::INFINITY);
        d.update_pose(0.0);
        d
    }

    pub fn params(&self) -> &DroneParams {
        &self.params
    }

    pub fn state(&self) -> &DroneState {
        &self.state
    }

    /// The (limited) velocity setpoint in NED, m/s, and yaw rate setpoint, rad/s, that the
    /// velocity loop flies now (the last one through the delay line).
    pub fn setpoint(&self) -> (Vector3<f64>, f64) {
        (self.sp_velocity, self.sp_yaw_rate)
    }

    /// The newest setpoint given, delayed or not.
    pub fn latest_setpoint(&self) -> (Vector3<f64>, f64) {
        self.delay_line.back().map_or((self.sp_velocity, self.sp_yaw_rate), |&(_, v, r)| (v, r))
    }

    /// Moves every setpoint due by `clock` from the delay line to the velocity loop.
    #[inline]
    fn apply_pending(&mut self, clock: f64) {
        while let Some(&(due, v, r)) = self.delay_line.front() {
            if due > clock + 1e-12 {
                break;
            }
            self.sp_velocity = v;
            self.sp_yaw_rate = r;
            self.delay_line.pop_front();
        }
    }

    /// Sets the velocity setpoint (NED, m/s) and yaw rate setpoint (rad/s, clockwise from above),
    /// limited as PX4 does: horizontal speed to `max_horizontal_speed_mps`, up and down speeds to
    /// their limits, the yaw rate to `max_yaw_rate_degps`. Non-finite values are ignored
    /// (the previous setpoint is kept). The velocity loop flies it `setpoint_delay_s` later.
    pub fn set_setpoint(&mut self, velocity_ned_mps: Vector3<f64>, yaw_rate_radps: f64) {
        if !(velocity_ned_mps.iter().all(|v| v.is_finite()) && yaw_rate_radps.is_finite()) {
            return;
        }
        let p = &self.params;
        let mut v = velocity_ned_mps;
        let h = (v.x * v.x + v.y * v.y).sqrt();
        if h > p.max_horizontal_speed_mps {
            let k = p.max_horizontal_speed_mps / h;
            v.x *= k;
            v.y *= k;
        }
        v.z = v.z.clamp(-p.max_up_speed_mps, p.max_down_speed_mps);
        let r = yaw_rate_radps.clamp(-self.yaw_rate_max, self.yaw_rate_max);
        let due = self.clock_s + p.setpoint_delay_s;
        match self.delay_line.back_mut() {
            Some(last) if last.0 >= due => *last = (due, v, r),
            _ => {
                if self.delay_line.len() == self.delay_line.capacity() {
                    // Setpoints faster than the steps and a long delay: fly the oldest now.
                    let (_, v0, r0) = self.delay_line.pop_front().unwrap();
                    self.sp_velocity = v0;
                    self.sp_yaw_rate = r0;
                }
                self.delay_line.push_back((due, v, r));
            }
        }
    }

    /// Puts the drone in steady flight at its current velocity in air moving at `wind_ned_mps`:
    /// integrators holding the drag, attitude and thrust to match (what PX4 has converged to
    /// after hovering a while), acceleration zero.
    pub fn trim(&mut self, wind_ned_mps: &Vector3<f64>) {
        self.apply_pending(f64::INFINITY);
        let drag = self.drag(wind_ned_mps);
        self.int_xy = [-drag.x, -drag.y];
        self.int_z = -drag.z;
        let f = Vector3::new(-drag.x, -drag.y, -drag.z - G_MPS2);
        self.axis = self.axis_for(&f);
        self.state.thrust_mps2 = f.norm();
        self.state.acceleration_ned_mps2 = Vector3::zeros();
        self.update_pose(0.0);
    }

    /// Drag per unit mass in air moving at `wind`, m/s².
    #[inline]
    fn drag(&self, wind: &Vector3<f64>) -> Vector3<f64> {
        let p = &self.params;
        let va = self.state.velocity_ned_mps - wind;
        let k = p.drag_linear_per_s + p.drag_quadratic_per_m * (va.x * va.x + va.y * va.y).sqrt();
        Vector3::new(-k * va.x, -k * va.y, -p.drag_vertical_per_s * va.z)
    }

    /// The body z axis, in the level frame, that points the thrust along the specific force `f`
    /// (NED) at the current heading: `-f/|f|` with the heading removed.
    #[inline]
    fn axis_for(&self, f: &Vector3<f64>) -> Vector3<f64> {
        self.axis_for_norm(f, f.norm())
    }

    /// [`Self::axis_for`] with `|f|` already known.
    #[inline]
    fn axis_for_norm(&self, f: &Vector3<f64>, norm: f64) -> Vector3<f64> {
        let (sy, cy) = self.sin_cos_yaw;
        let k = -1.0 / norm;
        Vector3::new((cy * f.x + sy * f.y) * k, (-sy * f.x + cy * f.y) * k, f.z * k)
    }

    /// Advances the drone by `dt_s` in air moving at `wind_ned_mps`: the setpoint delay line,
    /// then the dynamics.
    pub fn step(&mut self, dt_s: f64, wind_ned_mps: &Vector3<f64>) {
        self.advance_setpoints(dt_s);
        self.fly(dt_s, wind_ned_mps);
    }

    /// Advances the setpoint delay line alone by `dt_s` (on the deck, where the dynamics do not
    /// run, the setpoints still arrive).
    pub fn advance_setpoints(&mut self, dt_s: f64) {
        self.clock_s += dt_s;
        self.apply_pending(self.clock_s);
    }

    /// The dynamics over `dt_s`, after [`Self::advance_setpoints`] for the same step.
    pub fn fly(&mut self, dt_s: f64, wind_ned_mps: &Vector3<f64>) {
        let p = self.params;
        if self.cache.0 != dt_s {
            self.cache = (
                dt_s,
                (1.0 / p.attitude_time_constant_s).min(1.0 / dt_s),
                (dt_s / p.yaw_time_constant_s).min(1.0),
                (dt_s / p.motor_time_constant_s).min(1.0),
            );
        }
        let (_, inv_tau, k_yaw, k_motor) = self.cache;
        let v = self.state.velocity_ned_mps;
        let a_meas = self.state.acceleration_ned_mps2;

        // Velocity loop -> acceleration setpoint (PX4: P on the error, I, D on the measured
        // acceleration).
        let (ex, ey, ez) = (self.sp_velocity.x - v.x, self.sp_velocity.y - v.y, self.sp_velocity.z - v.z);
        let ax_u = p.vel_xy_p_per_s * ex + self.int_xy[0] - p.vel_xy_d * a_meas.x;
        let ay_u = p.vel_xy_p_per_s * ey + self.int_xy[1] - p.vel_xy_d * a_meas.y;
        let az_u = p.vel_z_p_per_s * ez + self.int_z - p.vel_z_d * a_meas.z;

        // Specific thrust vector, vertical first (PX4 gives altitude priority), then the
        // horizontal part within the acceleration, tilt and thrust limits.
        let fz_u = az_u - G_MPS2;
        let fz = fz_u.clamp(-self.t_max, -self.t_min);
        let a_max = p.max_horizontal_accel_mps2;
        let h_lim2 = (a_max * a_max).min(fz * fz * self.tan_tilt * self.tan_tilt).min((self.t_max * self.t_max - fz * fz).max(0.0));
        let h2 = ax_u * ax_u + ay_u * ay_u;
        let (fx, fy, h_sat) = if h2 > h_lim2 {
            let k = (h_lim2 / h2).sqrt();
            (ax_u * k, ay_u * k, true)
        } else {
            (ax_u, ay_u, false)
        };

        // Integrators, frozen while saturated in the direction of the error (anti-windup).
        if !(h_sat && ex * ax_u + ey * ay_u > 0.0) {
            let (ix, iy) = (self.int_xy[0] + p.vel_xy_i_per_s2 * ex * dt_s, self.int_xy[1] + p.vel_xy_i_per_s2 * ey * dt_s);
            let n2 = ix * ix + iy * iy;
            let m = p.max_horizontal_accel_mps2;
            let k = if n2 > m * m { m / n2.sqrt() } else { 1.0 };
            self.int_xy = [ix * k, iy * k];
        }
        if (fz_u - fz) * ez <= 0.0 {
            self.int_z = (self.int_z + p.vel_z_i_per_s2 * ez * dt_s).clamp(-G_MPS2, G_MPS2);
        }

        let f = Vector3::new(fx, fy, fz);
        let thrust_cmd = f.norm();
        let axis_d = self.axis_for_norm(&f, thrust_cmd);

        // Attitude: the thrust axis moves first-order towards the command, its angular speed
        // limited.
        let mut rate = (axis_d - self.axis) * inv_tau;
        let r2 = rate.norm_squared();
        if r2 > self.tilt_rate_max * self.tilt_rate_max {
            rate *= self.tilt_rate_max / r2.sqrt();
        }
        let a = self.axis + rate * dt_s;
        self.axis = a * (1.0 / a.norm());
        self.yaw_rate = (self.yaw_rate + (self.sp_yaw_rate - self.yaw_rate) * k_yaw).clamp(-self.yaw_rate_max, self.yaw_rate_max);
        if self.yaw_rate != 0.0 {
            self.yaw += self.yaw_rate * dt_s;
            if self.yaw > PI {
                self.yaw -= 2.0 * PI;
            } else if self.yaw <= -PI {
                self.yaw += 2.0 * PI;
            }
            self.sin_cos_yaw = self.yaw.sin_cos();
        }
        self.state.thrust_mps2 += (thrust_cmd - self.state.thrust_mps2) * k_motor;

        let drag = self.drag(wind_ned_mps);
        self.update_pose(dt_s);
        let r = &self.state.rotation_ned_body;
        let t = self.state.thrust_mps2;
        let a = Vector3::new(-t * r[(0, 2)] + drag.x, -t * r[(1, 2)] + drag.y, -t * r[(2, 2)] + G_MPS2 + drag.z);
        let v_new = v + a * dt_s;
        self.state.position_ned_m += (v + v_new) * (0.5 * dt_s);
        self.state.velocity_ned_mps = v_new;
        self.state.acceleration_ned_mps2 = a;
    }

    /// Rebuilds the rotation from the thrust axis and heading, and the reported attitude. With
    /// `dt_s` > 0 the Euler angles advance by the (small) angle between the previous and the new
    /// roll and pitch, which also gives the Euler rates; with `dt_s` = 0 they are set afresh and
    /// the rates are zero.
    #[inline]
    fn update_pose(&mut self, dt_s: f64) {
        let z = self.axis;
        let sr = -z.y;
        let cr = (1.0 - sr * sr).max(1e-12).sqrt();
        let inv_cr = 1.0 / cr;
        let (sp, cp) = (z.x * inv_cr, z.z * inv_cr);
        let (sy, cy) = self.sin_cos_yaw;
        self.state.rotation_ned_body = Matrix3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * z.x + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * z.x - cy * sr,
            -sp,
            cp * sr,
            z.z,
        );
        // Off the critical path: the next step needs none of this.
        let [sr0, cr0, sp0, cp0] = self.roll_pitch_trig;
        self.roll_pitch_trig = [sr, cr, sp, cp];
        let a = &mut self.state.attitude;
        let (roll_rate, pitch_rate) = if dt_s > 0.0 {
            let d_roll = small_angle(sr * cr0 - cr * sr0, cr * cr0 + sr * sr0);
            let d_pitch = small_angle(sp * cp0 - cp * sp0, cp * cp0 + sp * sp0);
            a.roll_rad += d_roll;
            a.pitch_rad += d_pitch;
            (d_roll / dt_s, d_pitch / dt_s)
        } else {
            a.roll_rad = sr.atan2(cr);
            a.pitch_rad = sp.atan2(cp);
            (0.0, 0.0)
        };
        let yr = self.yaw_rate;
        a.yaw_rad = self.yaw;
        a.roll_rate_radps = roll_rate - yr * sp;
        a.pitch_rate_radps = pitch_rate * cr + yr * sr * cp;
        a.yaw_rate_radps = -pitch_rate * sr + yr * cr * cp;
    }

    /// Places the drone at rest on a surface (the deck): pose, velocity and acceleration given by
    /// the caller, angular velocity `omega_ned` (the deck's), heading rate `yaw_rate`. The
    /// controller's integrators are reset (PX4 resets them while landed). With `idle` the motors
    /// drop to idle thrust (PX4 on the ground without a climb request); without, the thrust keeps
    /// spooling as the controller asks, so that a take-off can build up over several steps.
    #[allow(clippy::too_many_arguments)]
    pub fn rest(
        &mut self,
        position: Vector3<f64>,
        rotation_ned_body: Matrix3<f64>,
        velocity: Vector3<f64>,
        acceleration: Vector3<f64>,
        omega_ned: &Vector3<f64>,
        yaw_rate: f64,
        idle: bool,
    ) {
        let (roll, pitch, yaw) = boatland::geometry::euler_from_rot(&rotation_ned_body);
        self.yaw = yaw;
        self.sin_cos_yaw = yaw.sin_cos();
        let (sy, cy) = self.sin_cos_yaw;
        let r = &rotation_ned_body;
        self.axis = Vector3::new(cy * r[(0, 2)] + sy * r[(1, 2)], -sy * r[(0, 2)] + cy * r[(1, 2)], r[(2, 2)]);
        self.roll_pitch_trig = [roll.sin(), roll.cos(), pitch.sin(), pitch.cos()];
        self.yaw_rate = yaw_rate;
        self.int_xy = [0.0; 2];
        self.int_z = 0.0;
        let w = rotation_ned_body.tr_mul(omega_ned);
        self.state = DroneState {
            position_ned_m: position,
            velocity_ned_mps: velocity,
            acceleration_ned_mps2: acceleration,
            rotation_ned_body,
            attitude: Attitude {
                roll_rad: roll,
                pitch_rad: pitch,
                yaw_rad: yaw,
                roll_rate_radps: w.x,
                pitch_rate_radps: w.y,
                yaw_rate_radps: w.z,
            },
            thrust_mps2: if idle { self.t_min } else { self.state.thrust_mps2 },
            landed: true,
        };
    }

    /// Marks the drone airborne (after [`Drone::rest`]).
    pub fn lift_off(&mut self) {
        self.state.landed = false;
    }

    /// Holds the drone where it is, motionless (after hitting the water or the hull).
    pub fn freeze(&mut self) {
        self.state.velocity_ned_mps = Vector3::zeros();
        self.state.acceleration_ned_mps2 = Vector3::zeros();
        self.state.attitude.roll_rate_radps = 0.0;
        self.state.attitude.pitch_rate_radps = 0.0;
        self.state.attitude.yaw_rate_radps = 0.0;
    }
}

/// The angle whose sine and cosine are proportional to `s` and `c`, by the atan series when it
/// is small (|s/c| <= 0.05, error below 1e-17), else `atan2`.
#[inline]
fn small_angle(s: f64, c: f64) -> f64 {
    if c > 0.0 && s.abs() <= 0.05 * c {
        let t = s / c;
        let t2 = t * t;
        t * (1.0 - t2 * (1.0 / 3.0 - t2 * (1.0 / 5.0 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0 - t2 * (1.0 / 11.0))))))
    } else {
        s.atan2(c)
    }
}

/// PX4 SIH's 2 m/s velocity step from hover (AUTOPILOTS.md): `(seconds after the step, m/s)`.
/// 1.26 is the middle of the measured 1.25–1.27.
pub const PX4_SIH_STEP: [(f64, f64); 5] = [(0.29, 0.2), (0.69, 1.0), (1.0, 1.26), (2.0, 1.53), (3.0, 1.59)];

/// How close the world's drone must follow [`PX4_SIH_STEP`], m/s.
pub const STEP_TOLERANCE_MPS: f64 = 0.08;

/// The drone's speed along its 2 m/s velocity step from a trimmed hover in still air (the
/// setpoint, north, given at t = 0; the drone heading `yaw_rad`), at [`PX4_SIH_STEP`]'s times,
/// stepping the physics at `dt_s`.
pub fn velocity_step_response(params: DroneParams, yaw_rad: f64, dt_s: f64) -> [f64; 5] {
    let mut d = Drone::new(params, Vector3::new(0.0, 0.0, -10.0), Vector3::zeros(), yaw_rad);
    d.trim(&Vector3::zeros());
    d.set_setpoint(Vector3::new(2.0, 0.0, 0.0), 0.0);
    let mut out = [0.0; 5];
    let n = (PX4_SIH_STEP[4].0 / dt_s).round() as usize;
    for k in 1..=n {
        d.step(dt_s, &Vector3::zeros());
        let t = k as f64 * dt_s;
        for (i, &(at, _)) in PX4_SIH_STEP.iter().enumerate() {
            if (t - at).abs() < dt_s / 2.0 + 1e-9 && out[i] == 0.0 {
                out[i] = d.state().velocity_ned_mps.x;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.005;

    fn hover(params: DroneParams) -> Drone {
        let mut d = Drone::new(params, Vector3::new(0.0, 0.0, -10.0), Vector3::zeros(), 0.0);
        d.trim(&Vector3::zeros());
        d
    }

    /// Speed along north at [`PX4_SIH_STEP`]'s times after a 2 m/s north step from hover.
    fn step_response(params: DroneParams, yaw: f64) -> [f64; 5] {
        velocity_step_response(params, yaw, DT)
    }

    #[test]
    fn velocity_step_follows_px4_sih_whole_curve() {
        // PX4 SIH (AUTOPILOTS.md): 0.2 m/s after 0.29 s, 1.0 after 0.69 s, 1.25-1.27 after 1 s,
        // 1.53 after 2 s, 1.59 after 3 s (never 1.8 within 3 s).
        let r = step_response(DroneParams::iris(), 0.0);
        eprintln!("iris 2 m/s step at {:?} s: {r:.3?}", PX4_SIH_STEP.map(|p| p.0));
        for (k, &(t, want)) in PX4_SIH_STEP.iter().enumerate() {
            assert!((r[k] - want).abs() <= STEP_TOLERANCE_MPS, "after {t} s: {} (PX4 SIH {want})", r[k]);
        }
        // The delay: nothing moves in the first 0.1 s.
        let mut d = hover(DroneParams::iris());
        d.set_setpoint(Vector3::new(2.0, 0.0, 0.0), 0.0);
        for _ in 0..(0.1 / DT) as usize {
            d.step(DT, &Vector3::zeros());
        }
        assert!(d.state().velocity_ned_mps.x.abs() < 1e-9, "{}", d.state().velocity_ned_mps.x);
        assert_eq!(d.setpoint().0, Vector3::zeros());
        assert_eq!(d.latest_setpoint().0, Vector3::new(2.0, 0.0, 0.0));
        // The heading hardly matters (the Euler-angle response is not exactly rotation
        // invariant).
        let y = step_response(DroneParams::iris(), 2.0);
        assert!((y[2] - r[2]).abs() < 0.01, "{y:?}");
        // The physics step does not change the curve: the mock's 250 Hz gives the same.
        let m = velocity_step_response(DroneParams::iris(), 0.0, 0.004);
        assert!(m.iter().zip(&r).all(|(a, b)| (a - b).abs() < 0.03), "{m:?} vs {r:?}");
        let h = step_response(DroneParams::hexacopter(), 0.0);
        eprintln!("hexacopter 2 m/s step: {h:.3?}");
        assert!((h[2] - 1.26).abs() <= 0.1, "hex 1 s: {h:?}");
    }

    #[test]
    fn setpoints_keep_their_order_and_delay_through_the_line() {
        let mut d = hover(DroneParams::iris());
        // Two setpoints in one step: the later wins; then 20 Hz setpoints, each flown 0.13 s on.
        d.set_setpoint(Vector3::new(1.0, 0.0, 0.0), 0.0);
        d.set_setpoint(Vector3::new(0.5, 0.0, 0.0), 0.0);
        let delay = DroneParams::iris().setpoint_delay_s;
        let mut flown = Vec::new();
        for k in 1..=200 {
            if k % 10 == 0 {
                d.set_setpoint(Vector3::new(0.0, k as f64 * 0.01, 0.0), 0.0);
            }
            d.step(DT, &Vector3::zeros());
            flown.push(d.setpoint().0);
        }
        let at = |t: f64| flown[(t / DT).round() as usize - 1];
        assert_eq!(at(delay - DT), Vector3::zeros());
        assert_eq!(at(delay), Vector3::new(0.5, 0.0, 0.0));
        // The one given before step 50 (at 49 DT) is flown from 49 DT + delay on.
        assert_eq!(at(49.0 * DT + delay), Vector3::new(0.0, 0.5, 0.0));
        assert_eq!(at(49.0 * DT + delay - DT), Vector3::new(0.0, 0.4, 0.0));
    }

    #[test]
    fn top_speed_is_eleven_and_tilt_stays_limited() {
        let mut d = hover(DroneParams::iris());
        d.set_setpoint(Vector3::new(15.0 * 0.6, 15.0 * 0.8, 0.0), 0.0);
        let mut max_tilt = 0.0f64;
        for _ in 0..(40.0 / DT) as usize {
            d.step(DT, &Vector3::zeros());
            let r = &d.state().rotation_ned_body;
            max_tilt = max_tilt.max(r[(2, 2)].acos());
        }
        let v = d.state().velocity_ned_mps;
        let h = v.x.hypot(v.y);
        eprintln!("top speed {h:.3} m/s, max tilt {:.1} deg", max_tilt.to_degrees());
        assert!((h - 11.0).abs() <= 0.3, "top speed {h}");
        assert!((v.y / v.x - 0.8 / 0.6).abs() < 1e-3);
        assert!(max_tilt.to_degrees() <= 35.0);
        assert!(v.z.abs() < 0.05);
    }

    #[test]
    fn tilt_limit_holds_under_hard_manoeuvres() {
        let mut d = hover(DroneParams::iris());
        let mut max_tilt = 0.0f64;
        // Reversals at full speed while climbing and descending, and a yaw spin.
        for k in 0..(30.0 / DT) as usize {
            let t = k as f64 * DT;
            let s = if (t / 3.0) as i64 % 2 == 0 { 1.0 } else { -1.0 };
            d.set_setpoint(Vector3::new(12.0 * s, -8.0 * s, 1.5 * s), 1.5);
            d.step(DT, &Vector3::new(3.0, 0.0, 0.0));
            let r = &d.state().rotation_ned_body;
            max_tilt = max_tilt.max(r[(2, 2)].acos());
        }
        eprintln!("max tilt {:.2} deg", max_tilt.to_degrees());
        assert!(max_tilt.to_degrees() <= 35.0 + 1e-9, "{}", max_tilt.to_degrees());
        assert!(max_tilt.to_degrees() > 25.0);
    }

    #[test]
    fn vertical_speed_limits() {
        for (sp, want) in [(-10.0, -3.0), (10.0, 1.5), (-1.0, -1.0)] {
            let mut d = hover(DroneParams::iris());
            d.set_setpoint(Vector3::new(0.0, 0.0, sp), 0.0);
            for _ in 0..(8.0 / DT) as usize {
                d.step(DT, &Vector3::zeros());
            }
            let vz = d.state().velocity_ned_mps.z;
            assert!((vz - want).abs() < 0.02, "setpoint {sp}: {vz}");
        }
    }

    #[test]
    fn hover_holds_altitude_and_the_yaw_rate_is_followed() {
        for params in [DroneParams::iris(), DroneParams::hexacopter()] {
            let mut d = hover(params);
            for _ in 0..(20.0 / DT) as usize {
                d.step(DT, &Vector3::zeros());
            }
            assert!((d.state().position_ned_m - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-9);
            // Gusty air: the velocity loop holds altitude within a few centimetres.
            let mut d = hover(params);
            let mut zmax = 0.0f64;
            for k in 0..(20.0 / DT) as usize {
                let t = k as f64 * DT;
                d.step(DT, &Vector3::new(2.0 * (0.7 * t).sin(), 1.5 * (1.3 * t).cos(), 0.0));
                zmax = zmax.max((d.state().position_ned_m.z + 10.0).abs());
            }
            assert!(zmax < 0.05, "altitude wander {zmax}");
            d.set_setpoint(Vector3::zeros(), 0.5);
            for _ in 0..(2.0 / DT) as usize {
                d.step(DT, &Vector3::zeros());
            }
            assert!((d.state().attitude.yaw_rate_radps - 0.5).abs() < 0.01);
        }
    }

    #[test]
    fn trimmed_start_in_wind_is_steady() {
        let mut d = Drone::new(DroneParams::iris(), Vector3::new(0.0, 0.0, -5.0), Vector3::new(6.0, 0.0, 0.0), 0.3);
        let wind = Vector3::new(-2.0, 3.0, 0.0);
        d.trim(&wind);
        let p0 = d.state().position_ned_m;
        for _ in 0..200 {
            d.step(DT, &wind);
        }
        let v = d.state().velocity_ned_mps;
        assert!((v - Vector3::new(6.0, 0.0, 0.0)).norm() < 1e-6, "{v:?}");
        assert!((d.state().position_ned_m - p0 - Vector3::new(6.0, 0.0, 0.0)).norm() < 1e-6);
    }

    #[test]
    fn body_rates_come_from_the_dynamics() {
        let mut d = hover(DroneParams::iris());
        d.set_setpoint(Vector3::new(0.0, 3.0, 0.0), 0.0);
        let mut prev_roll = d.state().attitude.roll_rad;
        let mut peak = 0.0f64;
        for _ in 0..100 {
            d.step(DT, &Vector3::zeros());
            let a = d.state().attitude;
            let fd = (a.roll_rad - prev_roll) / DT;
            assert!((fd - a.roll_rate_radps).abs() < 1e-9);
            prev_roll = a.roll_rad;
            peak = peak.max(a.roll_rate_radps.abs());
        }
        assert!(peak > 0.5 && peak <= 220f64.to_radians() + 1e-9, "{peak}");
        // The incrementally tracked Euler angles agree with the rotation.
        for _ in 0..4000 {
            d.set_setpoint(Vector3::new(3.0 * (d.state().position_ned_m.y).cos(), -2.0, 0.5), 0.7);
            d.step(DT, &Vector3::zeros());
        }
        let (r, p, y) = boatland::geometry::euler_from_rot(&d.state().rotation_ned_body);
        let a = d.state().attitude;
        assert!((a.roll_rad - r).abs() < 1e-10 && (a.pitch_rad - p).abs() < 1e-10 && (a.yaw_rad - y).abs() < 1e-10, "{a:?} vs {r} {p} {y}");
    }
}
