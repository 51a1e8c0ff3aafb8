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

use crate::episode::EpisodeResult;

/// Cost of a failed landing, before its landing error: above any successful landing's cost in
/// the simulator (d < 1, T < 60, |nu| < 1, |a_z| < 20, rate sums < 20).
pub const FAILURE_COST: f64 = 100.0;

/// The paper's eq. 3 for one episode (see the module doc).
pub fn landing_cost(e: &EpisodeResult) -> f64 {
    let d = e.landing_error_m.unwrap_or(0.0);
    if !e.success {
        return FAILURE_COST + d.min(10.0);
    }
    let t = e.descent_time_s.unwrap_or(e.flight_time_s);
    let nu = e.touchdown_vz_mps.unwrap_or(0.0).abs();
    let az = e.touchdown_az_mps2.unwrap_or(0.0).abs();
    let f = d + t + nu + az + e.roll_rate_integral_rad.abs() + e.pitch_rate_integral_rad.abs();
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
    fn failures_cost_more_than_any_success() {
        assert!((landing_cost(&episode(false)) - 100.02).abs() < 1e-12);
        let mut miss = episode(false);
        miss.landing_error_m = None;
        assert_eq!(landing_cost(&miss), FAILURE_COST);
        assert!((mean_cost(&[episode(true), episode(false)]) - (6.92 + 100.02) / 2.0).abs() < 1e-12);
        assert_eq!(mean_cost(&[]), FAILURE_COST);
    }
}
