//! The horizontal PID of paper eq. 6, per axis (x and y of the level frame):
//!
//! `v = Kp*e + Ki*(I_e + e*T) + Kd*(e - e_prev)/T`, then `I_e += e*T`,
//!
//! with e the target position relative to the drone (m) and T the measured dt of this tick.
//!
//! Our additions beyond the paper (SPEC: "anti-windup and output limits are ours"):
//! - T is clamped to `[dt_min_s, dt_max_s]`; on dt <= 0 (or NaN) nothing is integrated and the
//!   derivative is 0, and on the first sample after a reset the derivative is 0 (no kick).
//! - Anti-windup: `I_e` is clamped per axis to ±`integrator_limit_m_s`, and an axis's
//!   integrator is not advanced while the output is saturated in the direction of that axis's
//!   error (conditional integration), nor while the error is farther than
//!   `integrator_zone_m` (a pursuit or a first sighting at the image edge must not wind it up).
//! - The output is limited to `output_limit_mps` as a vector norm of both axes, keeping its
//!   direction.
//!
//! Gains come in with every tick because they are scheduled (height, boat speed).

use super::schedule::Gains;
use crate::config::ControlConfig;

/// The PID's limits (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidLimits {
    /// Smallest accepted dt, s.
    pub dt_min_s: f64,
    /// Largest accepted dt, s.
    pub dt_max_s: f64,
    /// Per-axis bound of `I_e`, m·s.
    pub integrator_limit_m_s: f64,
    /// Bound of the output's norm, m/s.
    pub output_limit_mps: f64,
    /// The integrator advances only while the error's norm is below this, m.
    pub integrator_zone_m: f64,
}

impl From<&ControlConfig> for PidLimits {
    fn from(c: &ControlConfig) -> Self {
        Self {
            dt_min_s: c.dt_min_s,
            dt_max_s: c.dt_max_s,
            integrator_limit_m_s: c.integrator_limit_m_s,
            output_limit_mps: c.output_limit_mps,
            integrator_zone_m: c.integrator_zone_m,
        }
    }
}

/// Two-axis discrete PID (paper eq. 6) with anti-windup and a norm output limit.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizontalPid {
    limits: PidLimits,
    integral_m_s: [f64; 2],
    integral_before_m_s: [f64; 2],
    prev_error_m: Option<[f64; 2]>,
    saturated: bool,
}

impl HorizontalPid {
    /// A reset PID with these limits.
    pub fn new(limits: PidLimits) -> Self {
        Self { limits, integral_m_s: [0.0; 2], integral_before_m_s: [0.0; 2], prev_error_m: None, saturated: false }
    }

    /// Forgets the integrator and the previous error (the next derivative term is 0).
    pub fn reset(&mut self) {
        self.integral_m_s = [0.0; 2];
        self.integral_before_m_s = [0.0; 2];
        self.prev_error_m = None;
        self.saturated = false;
    }

    /// Undoes the last tick's integration on the axes marked `true`: conditional integration for
    /// a limiter downstream of the PID (the Align ramp) that held the command back in the
    /// direction of the error. Our addition beyond the paper, like the rest of the anti-windup.
    pub fn hold_integrator(&mut self, axes: [bool; 2]) {
        for (k, hold) in axes.iter().enumerate() {
            if *hold {
                self.integral_m_s[k] = self.integral_before_m_s[k];
            }
        }
    }

    /// The accumulated error `I_e`, m·s per axis.
    pub fn integral_m_s(&self) -> [f64; 2] {
        self.integral_m_s
    }

    /// Whether the last output hit the output limit.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// One tick: error `e` (m per axis, target minus drone in the level frame), this tick's
    /// measured `dt_s`, and the scheduled gains. Returns the velocity command, m/s per axis.
    /// A non-finite error resets the PID and returns 0.
    pub fn next(&mut self, error_m: [f64; 2], dt_s: f64, gains: &Gains) -> [f64; 2] {
        if error_m.iter().any(|e| !e.is_finite()) {
            self.reset();
            return [0.0; 2];
        }
        let g = |v: f64| if v.is_finite() { v } else { 0.0 };
        let (kp, ki, kd) = (g(gains.kp), g(gains.ki), g(gains.kd));
        let l = &self.limits;
        let stepping = dt_s.is_finite() && dt_s > 0.0;
        let t = if stepping { dt_s.clamp(l.dt_min_s, l.dt_max_s) } else { 0.0 };
        let i_lim = l.integrator_limit_m_s.max(0.0);
        self.integral_before_m_s = self.integral_m_s;

        let mut p_d = [0.0; 2];
        let mut i_candidate = [0.0; 2];
        for k in 0..2 {
            let e = error_m[k];
            let d = match self.prev_error_m {
                Some(prev) if stepping => kd * (e - prev[k]) / t,
                _ => 0.0,
            };
            p_d[k] = kp * e + d;
            let integrating = error_m[0].hypot(error_m[1]) < l.integrator_zone_m;
            let step = if integrating { e * t } else { 0.0 };
            i_candidate[k] = (self.integral_m_s[k] + step).clamp(-i_lim, i_lim);
        }
        // The paper's output, with the integrator advanced.
        let raw = [p_d[0] + ki * i_candidate[0], p_d[1] + ki * i_candidate[1]];
        let norm = raw[0].hypot(raw[1]);
        let limit = l.output_limit_mps.max(0.0);
        self.saturated = norm > limit;
        // Conditional integration: an axis whose error pushes further into the saturation keeps
        // its old integrator.
        for k in 0..2 {
            let pushing = self.saturated && error_m[k] * raw[k] > 0.0;
            if !pushing {
                self.integral_m_s[k] = i_candidate[k];
            } else {
                self.integral_m_s[k] = self.integral_m_s[k].clamp(-i_lim, i_lim);
            }
        }
        let mut out = [p_d[0] + ki * self.integral_m_s[0], p_d[1] + ki * self.integral_m_s[1]];
        let n = out[0].hypot(out[1]);
        if !n.is_finite() {
            self.reset();
            return [0.0; 2];
        }
        if n > limit {
            let s = limit / n;
            out = [out[0] * s, out[1] * s];
        }
        self.prev_error_m = Some(error_m);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pid() -> HorizontalPid {
        HorizontalPid::new(PidLimits { dt_min_s: 0.01, dt_max_s: 0.2, integrator_limit_m_s: 30.0, output_limit_mps: 12.0, integrator_zone_m: f64::INFINITY })
    }

    fn close(a: [f64; 2], b: [f64; 2]) {
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12, "{a:?} != {b:?}");
    }

    #[test]
    fn paper_equation_step_by_step() {
        let g = Gains::default(); // Kp 1.565, Ki 0.121, Kd 0.245
        let mut p = pid();
        // Tick 1 (first sample, no derivative): I = e*T = (0.05, -0.025).
        // v = 1.565*1 + 0.121*0.05 = 1.57105; v_y = -0.7825 - 0.003025 = -0.785525.
        close(p.next([1.0, -0.5], 0.05, &g), [1.57105, -0.785525]);
        close(p.integral_m_s(), [0.05, -0.025]);
        // Tick 2: e = (0.8, -0.4); I = (0.09, -0.045);
        // v_x = 1.252 + 0.121*0.09 + 0.245*(-0.2)/0.05 = 1.252 + 0.01089 - 0.98 = 0.28289
        // v_y = -0.626 - 0.005445 + 0.245*(0.1)/0.05 = -0.626 - 0.005445 + 0.49 = -0.141445
        close(p.next([0.8, -0.4], 0.05, &g), [0.28289, -0.141445]);
        close(p.integral_m_s(), [0.09, -0.045]);
        // Tick 3 with a measured dt of 0.1 s: I = (0.09 + 0.06, -0.045 - 0.03);
        // v_x = 0.939 + 0.121*0.15 + 0.245*(-0.2)/0.1 = 0.939 + 0.01815 - 0.49 = 0.46715
        // v_y = -0.4695 - 0.009075 + 0.245*(0.1)/0.1 = -0.4695 - 0.009075 + 0.245 = -0.233575
        close(p.next([0.6, -0.3], 0.1, &g), [0.46715, -0.233575]);
    }

    #[test]
    fn dt_is_clamped_and_zero_dt_has_no_kick() {
        let g = Gains { kp: 0.0, ki: 1.0, kd: 0.1, beta_s: 0.0 };
        let mut p = pid();
        p.next([1.0, 0.0], 0.05, &g);
        // dt 0: no derivative, no integration: output = Ki * I = 0.05.
        close(p.next([2.0, 0.0], 0.0, &g), [0.05, 0.0]);
        // dt 10 s is treated as 0.2 s: I = 0.05 + 2*0.2 = 0.45, D = (2-2)/0.2 = 0.
        close(p.next([2.0, 0.0], 10.0, &g), [0.45, 0.0]);
        // dt 1e-9 is treated as 0.01 s: D = 0.1*(2.5-2)/0.01 = 5, I = 0.45 + 0.025 → 5.475.
        close(p.next([2.5, 0.0], 1e-9, &g), [5.475, 0.0]);
        // After reset, the first derivative is 0 again.
        p.reset();
        close(p.next([3.0, 0.0], 0.05, &g), [0.15, 0.0]);
    }

    #[test]
    fn output_norm_limited_keeping_direction() {
        let g = Gains { kp: 10.0, ki: 0.0, kd: 0.0, beta_s: 0.0 };
        let mut p = pid();
        let v = p.next([3.0, 4.0], 0.05, &g); // raw (30, 40), norm 50 → 12
        close(v, [7.2, 9.6]);
        assert!(p.saturated());
    }

    #[test]
    fn conditional_integration_and_integrator_clamp() {
        let g = Gains { kp: 10.0, ki: 1.0, kd: 0.0, beta_s: 0.0 };
        let mut p = pid();
        // Saturated in the direction of the error: the integrator does not advance.
        for _ in 0..100 {
            p.next([5.0, 0.0], 0.05, &g);
        }
        close(p.integral_m_s(), [0.0, 0.0]);
        // Unsaturated: it integrates, and the clamp holds it at 30 m·s.
        let g = Gains { kp: 0.0, ki: 0.01, kd: 0.0, beta_s: 0.0 };
        for _ in 0..1000 {
            p.next([5.0, -5.0], 0.2, &g);
        }
        close(p.integral_m_s(), [30.0, -30.0]);
    }

    #[test]
    fn hold_integrator_undoes_one_axis() {
        let mut p = pid();
        p.next([1.0, 1.0], 0.05, &Gains::default());
        p.next([1.0, 1.0], 0.05, &Gains::default());
        p.hold_integrator([true, false]);
        close(p.integral_m_s(), [0.05, 0.1]);
    }

    #[test]
    fn integrates_only_inside_the_zone() {
        let limits = PidLimits { dt_min_s: 0.01, dt_max_s: 0.2, integrator_limit_m_s: 30.0, output_limit_mps: 12.0, integrator_zone_m: 0.5 };
        let gains = Gains { kp: 0.0, ki: 1.0, kd: 0.0, beta_s: 0.0 };
        // Exactly at the zone's edge: no integration.
        let mut pid = HorizontalPid::new(limits);
        pid.next([0.3, 0.4], 0.05, &gains);
        assert_eq!(pid.integral_m_s(), [0.0, 0.0]);
        // Just inside: I_e += e T.
        let mut pid = HorizontalPid::new(limits);
        pid.next([0.3, 0.399_999], 0.05, &gains);
        let i = pid.integral_m_s();
        assert!((i[0] - 0.015).abs() < 1e-12 && (i[1] - 0.399_999 * 0.05).abs() < 1e-12, "{i:?}");
    }

    #[test]
    fn garbage_error_resets() {
        let mut p = pid();
        p.next([1.0, 1.0], 0.05, &Gains::default());
        close(p.next([f64::NAN, 0.0], 0.05, &Gains::default()), [0.0, 0.0]);
        close(p.integral_m_s(), [0.0, 0.0]);
        let huge = Gains { kp: f64::INFINITY, ..Gains::default() };
        let v = p.next([1e300, 1e300], 0.05, &huge);
        assert!(v.iter().all(|x| x.is_finite()));
    }
}
