//! The tanh descent profile (paper eq. 7): fast high up, braking near the deck.

use crate::config::DescentConfig;

/// `v_z = v_max/2 * (tanh(alpha*h - 3) + 1) + v_min`, h the height above the deck (m), v_z
/// positive down (m/s). The result lies in `[v_min, v_max + v_min]`; the caller clamps it to the
/// vehicle's descent limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TanhDescent {
    /// `v_max`, m/s.
    pub v_max_mps: f64,
    /// `v_min`, m/s.
    pub v_min_mps: f64,
    /// `alpha`, 1/m.
    pub alpha: f64,
}

impl From<&DescentConfig> for TanhDescent {
    fn from(c: &DescentConfig) -> Self {
        Self { v_max_mps: c.v_max_mps, v_min_mps: c.v_min_mps, alpha: c.alpha }
    }
}

impl TanhDescent {
    /// The descent speed (m/s, down) at height `height_m` above the deck. A negative height
    /// counts as 0; +inf gives the top speed; NaN gives 0 (no descent on an unknown height).
    pub fn next(&self, height_m: f64) -> f64 {
        if height_m.is_nan() {
            return 0.0;
        }
        let h = height_m.max(0.0);
        let v = self.v_max_mps / 2.0 * ((self.alpha * h - 3.0).tanh() + 1.0) + self.v_min_mps;
        if v.is_finite() {
            v
        } else {
            0.0
        }
    }
}

/// The fastest descent that stays safe if the setpoints stop (`DescentConfig::stall_bound`).
///
/// Left without setpoints the autopilot flies the last one for `hold_after_s`, then brakes
/// (PX4's Hold: a jerk-limited stop at `jerk_mps3`, `MPC_JERK_AUTO`, from zero acceleration; the
/// acceleration it may start with is in `hold_after_s`). From a descent `v` it slows to the
/// allowed deck speed `touch` in `τ = √(2 (v − touch) / J)` over `v τ − J τ³ / 6`, so at height
/// `h` the bound is the largest `v` with `v · hold_after_s + v τ − J τ³ / 6 ≤ h`; never below
/// `touch` itself (flown on, that reaches the deck at `touch`). Assumes the autopilot's
/// acceleration limit is not reached while it slows by `v − touch` (3 m/s², `MPC_ACC_DOWN_MAX`:
/// up to 1.1 m/s of slowing at 4 m/s³): the bound never allows more than that above `touch`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallBound {
    pub hold_after_s: f64,
    pub jerk_mps3: f64,
    pub touch_mps: f64,
}

/// The autopilot's braking acceleration the bound assumes is not reached, m/s² (`MPC_ACC_DOWN_MAX`).
const STALL_ACCEL_MPS2: f64 = 3.0;

impl From<&DescentConfig> for Option<StallBound> {
    fn from(c: &DescentConfig) -> Self {
        c.stall_bound.then_some(StallBound { hold_after_s: c.stall_time_s, jerk_mps3: c.stall_jerk_mps3, touch_mps: c.stall_touchdown_mps })
    }
}

impl StallBound {
    /// Height used up from descent `v` until the autopilot is down to the deck speed, m.
    pub fn height_needed_m(&self, v: f64) -> f64 {
        let j = self.jerk_mps3;
        let slow = (v - self.touch_mps).max(0.0);
        let tau = (2.0 * slow / j).sqrt();
        v * self.hold_after_s + v * tau - j * tau.powi(3) / 6.0
    }

    /// The largest descent speed at height `h` above the deck, m/s (down); `touch_mps` at or
    /// below the height that speed itself needs, and for an unknown height.
    pub fn max_speed_mps(&self, height_m: f64) -> f64 {
        let top = self.touch_mps + STALL_ACCEL_MPS2 * STALL_ACCEL_MPS2 / (2.0 * self.jerk_mps3);
        if !height_m.is_finite() || self.height_needed_m(self.touch_mps) >= height_m {
            return self.touch_mps;
        }
        if self.height_needed_m(top) <= height_m {
            return top;
        }
        // height_needed_m rises with v: bisect.
        let (mut lo, mut hi) = (self.touch_mps, top);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if self.height_needed_m(mid) <= height_m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(h: f64, expected: f64) {
        let d = TanhDescent { v_max_mps: 1.5, v_min_mps: 0.1, alpha: 2.0 };
        let v = d.next(h);
        assert!((v - expected).abs() < 1e-6, "h = {h}: {v} != {expected}");
    }

    #[test]
    fn tanh_profile_by_hand() {
        // v_max 1.5, v_min 0.1, alpha 2: v = 0.75 (tanh(2h - 3) + 1) + 0.1.
        check(0.0, 0.75 * (1.0 - 0.995_054_753_7) + 0.1); // 0.103709
        check(0.5, 0.75 * (1.0 - 0.964_027_580_1) + 0.1); // tanh(-2)
        check(1.5, 0.85); // tanh(0) = 0: half speed at the knee
        check(2.0, 0.75 * (1.0 + 0.761_594_155_9) + 0.1); // tanh(1)
        check(3.0, 0.75 * (1.0 + 0.995_054_753_7) + 0.1); // 1.596291
        check(100.0, 1.6);
        check(-5.0, 0.75 * (1.0 - 0.995_054_753_7) + 0.1);
        check(f64::INFINITY, 1.6);
        assert_eq!(TanhDescent::from(&DescentConfig::default()).next(f64::NAN), 0.0);
    }

    #[test]
    fn stall_bound_by_hand() {
        let b = StallBound { hold_after_s: 0.95, jerk_mps3: 4.0, touch_mps: 0.8 };
        // 1.3 m/s: τ = √(2·0.5/4) = 0.5 s; 1.3·0.95 + 1.3·0.5 − 4·0.125/6 = 1.235 + 0.65 − 0.0833.
        assert!((b.height_needed_m(1.3) - 1.801_667).abs() < 1e-5);
        assert!((b.max_speed_mps(1.801_667) - 1.3).abs() < 1e-4);
        // Low down only the deck speed itself; never below it; an unknown height gets it too.
        assert_eq!(b.max_speed_mps(0.3), 0.8);
        assert_eq!(b.max_speed_mps(f64::NAN), 0.8);
        // High up at most 1.125 m/s above it (the autopilot's 3 m/s² at 4 m/s³).
        assert!((b.max_speed_mps(50.0) - 1.925).abs() < 1e-12);
        // Monotonic in height.
        let mut last = 0.0;
        for k in 0..100 {
            let v = b.max_speed_mps(k as f64 * 0.05);
            assert!(v >= last, "{k}");
            last = v;
        }
    }

    #[test]
    fn the_default_profile_is_inside_the_stall_bound() {
        // The paper's profile alone (no height tracking) never needs the bound: it binds only
        // when the tracking pushes the descent above it.
        let c = DescentConfig::default();
        let (d, b) = (TanhDescent::from(&c), Option::<StallBound>::from(&c).unwrap());
        for k in 0..100 {
            let h = k as f64 * 0.05;
            assert!(d.next(h) <= b.max_speed_mps(h), "{h} m: {} > {}", d.next(h), b.max_speed_mps(h));
        }
    }

    #[test]
    fn alpha_moves_the_knee() {
        let d = TanhDescent { v_max_mps: 1.0, v_min_mps: 0.0, alpha: 1.0 };
        assert!((d.next(3.0) - 0.5).abs() < 1e-12);
    }
}
