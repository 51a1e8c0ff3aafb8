//! The cost of one simulated landing, the paper's eq. 3:
//!
//! ```text
//! F = d + T + |nu| + |a_z| + sum|roll rate| + sum|pitch rate|
//! ```
//!
//! with d the landing error (m), T the time from hovering over the target to touchdown (s), nu
//! and a_z the vertical speed (m/s) and acceleration (m/s², gravity excluded) at touchdown, and
//! the rate sums taken as ∫|rate| dt over the flight (rad), which does not depend on the
//! sampling rate the way a plain sum of samples would.
//!
//! A failed landing (water, too hard, too tilted, no touchdown in time, aborted) costs
//! [`FAILURE_COST`] plus the landing error when there is one, so that PSO prefers a near miss to
//! a wild one but any success to any failure.

use serde::Serialize;

use crate::episode::EpisodeResult;

/// Weights on eq. 3's terms: `F = w_d d + w_T T + w_td (|nu| + |a_z|) + w_r (sum|roll| + sum|pitch|)`,
/// with the rate sums divided by the flight's duration when `rates_per_second` (mean |rate|, rad/s).
///
/// [`CostWeights::paper`] is the paper's eq. 3 (all weights 1, rate sums as they are).
/// [`CostWeights::landing`] is our deviation, the campaign's default: see its doc.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CostWeights {
    /// w_d, per m of landing (or tracking) error.
    pub distance: f64,
    /// w_T, per s (descent time; a tracking episode's time outside the alignment radius).
    pub time: f64,
    /// w_td, on |nu| (m/s) and |a_z| (m/s²) at touchdown.
    pub touchdown: f64,
    /// w_r, on the roll and pitch rate sums.
    pub rates: f64,
    /// Divide the rate sums by the flight's duration (rad/s instead of rad).
    pub rates_per_second: bool,
}

impl CostWeights {
    /// The paper's eq. 3, unweighted.
    pub const fn paper() -> Self {
        Self { distance: 1.0, time: 1.0, touchdown: 1.0, rates: 1.0, rates_per_second: false }
    }

    /// Our deviation from eq. 3, the campaign's default (measured in README's training section):
    /// the landing error counted in centimetres (w_d = 100 per m) and the rate sums as mean
    /// rates over the flight (rad/s). Unweighted, eq. 3 lets the rate sums (several rad over a
    /// flight) outweigh the error (centimetres, i.e. hundredths), so PSO picks soft gains that
    /// fly smoothly and land wide; with these weights one centimetre costs as much as one
    /// second of descent.
    pub const fn landing() -> Self {
        Self { distance: 100.0, time: 1.0, touchdown: 1.0, rates: 1.0, rates_per_second: true }
    }

    /// Our weights for the tracking cost (no touchdown terms): the error in millimetres
    /// (w_d = 1000 per m), the rate sums as mean rates (rad/s).
    pub const fn tracking() -> Self {
        Self { distance: 1000.0, time: 1.0, touchdown: 0.0, rates: 1.0, rates_per_second: true }
    }

    /// The weighted rate term of a flight of `duration_s` with these rate integrals (rad).
    pub fn rate_term(&self, roll_rad: f64, pitch_rad: f64, duration_s: f64) -> f64 {
        let sum = roll_rad.abs() + pitch_rad.abs();
        self.rates * if self.rates_per_second { sum / duration_s.max(1e-3) } else { sum }
    }
}

impl Default for CostWeights {
    fn default() -> Self {
        Self::landing()
    }
}

/// Cost of a failed landing or tracking flight, before its error: above any flight that did
/// not fail, with the weights too (the tracking cost counts d in mm: a drone 10 m behind the
/// boat costs 10,000; the world that follows PX4 SIH tracks at 5-10 cm, 50-100, which the
/// former 100 could not tell from a failure).
pub const FAILURE_COST: f64 = 100_000.0;

/// The paper's eq. 3 for one episode (see the module doc), unweighted.
pub fn landing_cost(e: &EpisodeResult) -> f64 {
    weighted_landing_cost(e, &CostWeights::paper())
}

/// Eq. 3 with weights on its terms ([`CostWeights`]). A failure costs [`FAILURE_COST`] plus the
/// landing error, whatever the weights.
pub fn weighted_landing_cost(e: &EpisodeResult, w: &CostWeights) -> f64 {
    let d = e.landing_error_m.unwrap_or(0.0);
    if !e.success {
        return FAILURE_COST + d.min(10.0);
    }
    let t = e.descent_time_s.unwrap_or(e.flight_time_s);
    let nu = e.touchdown_vz_mps.unwrap_or(0.0).abs();
    let az = e.touchdown_az_mps2.unwrap_or(0.0).abs();
    let f = w.distance * d + w.time * t + w.touchdown * (nu + az) + w.rate_term(e.roll_rate_integral_rad, e.pitch_rate_integral_rad, e.flight_time_s);
    if f.is_finite() {
        f
    } else {
        FAILURE_COST
    }
}

/// The mean cost over several episodes (PSO averages over seeded episodes so that the optimum
/// is robust, not lucky).
pub fn mean_cost(episodes: &[EpisodeResult]) -> f64 {
    if episodes.is_empty() {
        return FAILURE_COST;
    }
    episodes.iter().map(landing_cost).sum::<f64>() / episodes.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(success: bool) -> EpisodeResult {
        EpisodeResult {
            seed: 1,
            success,
            failure: (!success).then(|| "touched the water".to_string()),
            touchdown: None,
            landing_error_m: Some(0.02),
            descent_time_s: Some(4.5),
            touchdown_vz_mps: Some(-0.2),
            touchdown_az_mps2: Some(-1.5),
            flight_time_s: 7.0,
            roll_rate_integral_rad: 0.3,
            pitch_rate_integral_rad: 0.4,
            boat_speed_mps: 0.0,
            phases: vec![],
            frames: 0,
            frames_dropped: 0,
            poses_rejected: 0,
        }
    }

    #[test]
    fn eq3_by_hand() {
        // 0.02 + 4.5 + 0.2 + 1.5 + 0.3 + 0.4
        assert!((landing_cost(&episode(true)) - 6.92).abs() < 1e-12);
    }

    #[test]
    fn weighted_eq3_by_hand() {
        let w = CostWeights::landing();
        // 100 * 0.02 + 4.5 + 0.2 + 1.5 + (0.3 + 0.4) / 7 s
        assert!((weighted_landing_cost(&episode(true), &w) - (2.0 + 4.5 + 1.7 + 0.1)).abs() < 1e-12);
        assert_eq!(weighted_landing_cost(&episode(true), &CostWeights::paper()), landing_cost(&episode(true)));
        assert!((weighted_landing_cost(&episode(false), &w) - (FAILURE_COST + 0.02)).abs() < 1e-9);
    }

    #[test]
    fn failures_cost_more_than_any_success() {
        assert!((landing_cost(&episode(false)) - (FAILURE_COST + 0.02)).abs() < 1e-9);
        let mut miss = episode(false);
        miss.landing_error_m = None;
        assert_eq!(landing_cost(&miss), FAILURE_COST);
        assert!((mean_cost(&[episode(true), episode(false)]) - (6.92 + FAILURE_COST + 0.02) / 2.0).abs() < 1e-9);
        assert_eq!(mean_cost(&[]), FAILURE_COST);
    }
}
