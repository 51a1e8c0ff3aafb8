//! Gain schedules: (height, boat speed) → (Kp, Ki, Kd, beta), asked every tick.
//!
//! The paper trains a small neural network on 25 PSO results; that schedule arrives with the
//! training issue and implements [`GainSchedule`]. Until then, and as the paper's baseline,
//! [`ConstantSchedule`] returns the best PSO gains everywhere.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

/// The horizontal tracking gains in use for one tick (the tracking half of the paper's PSO
/// particle, eq. 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Gains {
    /// Proportional gain, (m/s)/m = 1/s. Range 0..=100, default 1.565 (paper's best). Raising it
    /// tracks faster and oscillates more.
    pub kp: f64,
    /// Integral gain, (m/s)/(m·s) = 1/s². Range 0..=100, default 0.121. Raising it removes the
    /// steady lag behind a moving boat sooner, with more overshoot.
    pub ki: f64,
    /// Derivative gain, (m/s)/(m/s) = 1. Range 0..=100, default 0.245. Raising it damps more and
    /// amplifies pose noise (it is divided by T = 0.05 s).
    pub kd: f64,
    /// Ramp duration beta, s. Range 0..=60, default 2.15 (paper's best ramp). For this long after
    /// Align begins the command moves towards the PID output by at most lambda per tick; raising
    /// it gives the integrator more time against a fast boat and delays full authority.
    pub beta_s: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Self::paper()
    }
}

impl Gains {
    /// The paper's best PSO gains (Kp 1.565, Ki 0.121, Kd 0.245) with its best ramp (2.15 s).
    pub fn paper() -> Self {
        Self { kp: 1.565, ki: 0.121, kd: 0.245, beta_s: 2.15 }
    }

    /// Constant gains tuned on version 1's world (random search with `boatland-sim eval --suite
    /// paper-table`), with velocity-error feedback 4.3. That world's drone answered a velocity
    /// step faster than PX4 SIH does; on real PX4 (and on today's world, which follows SIH's
    /// step) these gains with that feedback oscillate (phase margin about −40°:
    /// `scripts/loop-margin.py --kp 3.5 --ki 4 --kd 0.6`). Kept for comparison.
    pub fn tuned_sim() -> Self {
        Self { kp: 3.5, ki: 4.0, kd: 0.6, beta_s: 2.15 }
    }

    /// Constant gains designed against PX4 SIH's measured velocity response (first order,
    /// gain 0.8, τ 0.6 s, 0.1–0.2 s of delay) with velocity-error feedback 1.0: phase margin
    /// 41–57°, gain margin ≥ 5.8 dB over that delay range (`scripts/loop-margin.py --kp 2 --ki 1
    /// --kd 0.6 --k 1`), then chosen among the candidates with ≥ 40° by the landing error on the
    /// paper-table's dual rows in the default world (README). The controller config's default.
    pub fn tuned_px4() -> Self {
        Self { kp: 2.0, ki: 1.0, kd: 0.6, beta_s: 2.15 }
    }

    /// Largest gain value [`Gains::sanitized`] lets through.
    pub const MAX_GAIN: f64 = 100.0;
    /// Largest beta [`Gains::sanitized`] lets through, s.
    pub const MAX_BETA_S: f64 = 60.0;

    /// This set with every non-finite or negative value replaced by `fallback`'s and every value
    /// clamped to its range (a schedule that returns garbage cannot make the setpoint garbage).
    pub fn sanitized(&self, fallback: &Gains) -> Gains {
        let fix = |v: f64, fb: f64, max: f64| if v.is_finite() && v >= 0.0 { v.min(max) } else { fb.clamp(0.0, max) };
        Gains {
            kp: fix(self.kp, fallback.kp, Self::MAX_GAIN),
            ki: fix(self.ki, fallback.ki, Self::MAX_GAIN),
            kd: fix(self.kd, fallback.kd, Self::MAX_GAIN),
            beta_s: fix(self.beta_s, fallback.beta_s, Self::MAX_BETA_S),
        }
    }
}

/// A gain schedule: the gains for the current height above the deck (m) and boat speed over
/// ground (m/s). Asked once per tick; must be cheap and pure. Object-safe, so the core holds a
/// `Box<dyn GainSchedule>` and trainers can share one through an `Arc`.
pub trait GainSchedule: Send + Sync {
    /// Gains for this height (m, >= 0) and boat speed (m/s, >= 0).
    fn gains(&self, height_m: f64, boat_speed_mps: f64) -> Gains;
}

impl<T: GainSchedule + ?Sized> GainSchedule for Box<T> {
    fn gains(&self, height_m: f64, boat_speed_mps: f64) -> Gains {
        (**self).gains(height_m, boat_speed_mps)
    }
}

impl<T: GainSchedule + ?Sized> GainSchedule for Arc<T> {
    fn gains(&self, height_m: f64, boat_speed_mps: f64) -> Gains {
        (**self).gains(height_m, boat_speed_mps)
    }
}

/// The same gains at every height and speed (default: the paper's best PSO gains).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ConstantSchedule {
    /// The gains returned everywhere.
    pub gains: Gains,
}

impl ConstantSchedule {
    /// A schedule returning `gains` everywhere.
    pub fn new(gains: Gains) -> Self {
        Self { gains }
    }
}

impl GainSchedule for ConstantSchedule {
    fn gains(&self, _height_m: f64, _boat_speed_mps: f64) -> Gains {
        self.gains
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_schedule_is_object_safe_and_shareable() {
        let b: Box<dyn GainSchedule> = Box::new(ConstantSchedule::default());
        assert_eq!(b.gains(3.0, 1.0), Gains::default());
        let a: Arc<dyn GainSchedule> = Arc::new(ConstantSchedule::new(Gains { kp: 2.0, ..Gains::default() }));
        let b2: Box<dyn GainSchedule> = Box::new(a.clone());
        assert_eq!(b2.gains(0.0, 0.0).kp, 2.0);
    }

    #[test]
    fn sanitize_replaces_garbage() {
        let g = Gains { kp: f64::NAN, ki: -1.0, kd: 1e300, beta_s: f64::INFINITY }.sanitized(&Gains::default());
        assert_eq!(g.kp, 1.565);
        assert_eq!(g.ki, 0.121);
        assert_eq!(g.kd, Gains::MAX_GAIN);
        assert_eq!(g.beta_s, 2.15);
    }
}
