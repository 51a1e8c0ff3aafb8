//! The Align-stage velocity ramp (paper eq. 8), per horizontal axis.
//!
//! For t < beta (t = time since Align began): if the PID output `v_xy > v_r + delta`,
//! `v_r += lambda`; if `v_xy < v_r - delta`, `v_r -= lambda`; otherwise `v_r = v_xy`. For
//! t >= beta, `v_r = v_xy`. lambda = accel · dt, the velocity change allowed per tick.
//!
//! The paper prints the second case as `v_xy < v_r + delta`. Read literally it also fires
//! inside the deadband (and whenever the first case does not), so `v_r` would step down by
//! lambda every time it comes within delta of `v_xy` and chatter by ±lambda; we read it as
//! `v_xy < v_r - delta`, the symmetric deadband the text describes (SPEC, part 1).

/// The ramp's parameters for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RampParams {
    /// Time since Align began, s.
    pub t_s: f64,
    /// Ramp duration beta, s (from the gain schedule).
    pub beta_s: f64,
    /// Acceleration, m/s² (lambda = accel · dt).
    pub accel_mps2: f64,
    /// Deadband delta, m/s.
    pub deadband_mps: f64,
    /// This tick's dt, s (already clamped by the caller; <= 0 or NaN means no step).
    pub dt_s: f64,
}

/// The ramp's state: its output `v_r` per axis, m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ramp {
    v_r: [f64; 2],
}

impl Ramp {
    /// Restarts the ramp from `v0` (m/s per axis), normally the velocity being flown when Align
    /// begins, so that the command does not jump. Non-finite components start at 0.
    pub fn start(&mut self, v0: [f64; 2]) {
        self.v_r = v0.map(|v| if v.is_finite() { v } else { 0.0 });
    }

    /// The ramp's current output, m/s.
    pub fn output(&self) -> [f64; 2] {
        self.v_r
    }

    /// One tick: moves `v_r` towards the PID output `v_pid` (m/s per axis) and returns it.
    pub fn next(&mut self, v_pid: [f64; 2], p: &RampParams) -> [f64; 2] {
        let lambda = if p.dt_s.is_finite() && p.dt_s > 0.0 && p.accel_mps2.is_finite() { p.accel_mps2.max(0.0) * p.dt_s } else { 0.0 };
        let ramping = p.t_s < p.beta_s; // NaN compares false: pass through
        for (vr, &v) in self.v_r.iter_mut().zip(v_pid.iter()) {
            if !v.is_finite() {
                continue; // hold the last ramp output on a garbage input
            }
            if !ramping {
                *vr = v;
            } else if v > *vr + p.deadband_mps {
                *vr += lambda;
            } else if v < *vr - p.deadband_mps {
                *vr -= lambda;
            } else {
                *vr = v;
            }
        }
        self.v_r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(t_s: f64) -> RampParams {
        RampParams { t_s, beta_s: 2.15, accel_mps2: 2.0, deadband_mps: 0.05, dt_s: 0.05 }
    }

    #[test]
    fn ramp_steps_by_hand() {
        let mut r = Ramp::default();
        r.start([0.0, 0.0]);
        // lambda = 2.0 * 0.05 = 0.1 m/s per tick.
        assert_eq!(r.next([1.0, -1.0], &params(0.0)), [0.1, -0.1]);
        let v = r.next([1.0, -1.0], &params(0.05));
        assert!((v[0] - 0.2).abs() < 1e-12 && (v[1] + 0.2).abs() < 1e-12);
        // Inside the deadband on the upper side (v_pid = v_r + 0.04): snap.
        let v = r.next([0.24, -0.16], &params(0.1));
        assert_eq!(v, [0.24, -0.16]);
        // Exactly at v_r + delta (and v_r - delta) is not beyond the deadband: snap.
        let vr = r.output();
        let edge = [vr[0] + 0.05, vr[1] - 0.05];
        assert_eq!(r.next(edge, &params(0.15)), edge);
        r.start([0.29, -0.21]);
        // Just beyond the deadband on the low side: step down by lambda.
        let v = r.next([0.23, -0.15], &params(0.2));
        assert!((v[0] - 0.19).abs() < 1e-12, "{v:?}");
        assert!((v[1] + 0.11).abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn no_chatter_inside_deadband() {
        // The literal paper reading would step v_r down here every tick.
        let mut r = Ramp::default();
        r.start([0.5, 0.5]);
        for i in 0..10 {
            let v = r.next([0.52, 0.48], &params(i as f64 * 0.05));
            assert_eq!(v, [0.52, 0.48]);
        }
    }

    #[test]
    fn passes_through_after_beta() {
        let mut r = Ramp::default();
        r.start([0.0, 0.0]);
        assert_eq!(r.next([3.0, 0.0], &params(2.149_999))[0], 0.1);
        assert_eq!(r.next([3.0, -2.0], &params(2.15)), [3.0, -2.0]);
    }

    #[test]
    fn lambda_uses_measured_dt() {
        let mut r = Ramp::default();
        r.start([0.0, 0.0]);
        let p = RampParams { dt_s: 0.1, ..params(0.0) };
        assert!((r.next([1.0, 0.0], &p)[0] - 0.2).abs() < 1e-12);
        let p = RampParams { dt_s: -1.0, ..params(0.0) };
        assert!((r.next([1.0, 0.0], &p)[0] - 0.2).abs() < 1e-12);
        let p = RampParams { dt_s: f64::NAN, ..params(0.0) };
        assert!((r.next([f64::NAN, 0.0], &p)[0] - 0.2).abs() < 1e-12);
    }
}
