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
    fn alpha_moves_the_knee() {
        let d = TanhDescent { v_max_mps: 1.0, v_min_mps: 0.0, alpha: 1.0 };
        assert!((d.next(3.0) - 0.5).abs() < 1e-12);
    }
}
