//! Wind on the drone: a mean plus one Ornstein–Uhlenbeck gust per horizontal axis, advanced with
//! the exact discretisation (so the statistics do not depend on the step), from its own seeded
//! stream. Horizontal only: the vertical gusts of the air over a boat deck are not modelled.
//!
//! The gust is updated every [`UPDATE_INTERVAL_S`] of simulated time and held in between: a
//! gust correlated over seconds changes nothing in 20 ms, and the physics step stays cheap.

use super::config::WindConfig;
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Simulated time between gust updates, s.
pub const UPDATE_INTERVAL_S: f64 = 0.02;

/// The wind and its gust state.
#[derive(Debug, Clone)]
pub struct Wind {
    mean: [f64; 2],
    gust: [f64; 2],
    sigma: f64,
    tau: f64,
    max: f64,
    enabled: bool,
    rng: ChaCha8Rng,
    /// Time since the last gust update, s.
    pending: f64,
    /// `(dt, exp(-dt/tau), sigma sqrt(1 - exp(-2 dt/tau)))` of the last step, to skip the `exp`.
    cache: (f64, f64, f64),
}

impl Wind {
    /// The wind of `cfg`; the gust starts from its stationary distribution.
    pub fn new(cfg: &WindConfig, mut rng: ChaCha8Rng) -> Wind {
        let enabled = !cfg.still && cfg.gust_sigma_mps > 0.0;
        let gust = if enabled {
            [cfg.gust_sigma_mps * rng.sample::<f64, _>(StandardNormal), cfg.gust_sigma_mps * rng.sample::<f64, _>(StandardNormal)]
        } else {
            [0.0, 0.0]
        };
        Wind {
            mean: if cfg.still { [0.0, 0.0] } else { cfg.mean_ned_mps },
            gust,
            sigma: cfg.gust_sigma_mps,
            tau: cfg.gust_time_constant_s,
            max: cfg.gust_max_mps,
            enabled,
            rng,
            pending: 0.0,
            cache: (f64::NAN, 0.0, 0.0),
        }
    }

    /// Advances time by `dt_s`; the gusts move every [`UPDATE_INTERVAL_S`].
    #[inline]
    pub fn step(&mut self, dt_s: f64) {
        if !self.enabled {
            return;
        }
        self.pending += dt_s;
        if self.pending >= UPDATE_INTERVAL_S * (1.0 - 1e-9) {
            let dt = self.pending;
            self.pending = 0.0;
            self.advance(dt);
        }
    }

    /// One exact Ornstein–Uhlenbeck step of `dt_s`.
    fn advance(&mut self, dt_s: f64) {
        if self.cache.0 != dt_s {
            let a = (-dt_s / self.tau).exp();
            self.cache = (dt_s, a, self.sigma * (1.0 - a * a).max(0.0).sqrt());
        }
        let (_, a, b) = self.cache;
        let n0: f64 = self.rng.sample(StandardNormal);
        let n1: f64 = self.rng.sample(StandardNormal);
        self.gust[0] = a * self.gust[0] + b * n0;
        self.gust[1] = a * self.gust[1] + b * n1;
    }

    /// The gust now, clipped in magnitude at `gust_max_mps`, NED, m/s.
    #[inline]
    pub fn gust_ned_mps(&self) -> Vector3<f64> {
        let [x, y] = self.gust;
        let n2 = x * x + y * y;
        if n2 > self.max * self.max {
            let k = self.max / n2.sqrt();
            Vector3::new(x * k, y * k, 0.0)
        } else {
            Vector3::new(x, y, 0.0)
        }
    }

    /// The air's velocity now (mean + clipped gust), NED, m/s.
    #[inline]
    pub fn velocity_ned_mps(&self) -> Vector3<f64> {
        let g = self.gust_ned_mps();
        Vector3::new(self.mean[0] + g.x, self.mean[1] + g.y, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn run(seed: u64, dt: f64, n: usize) -> Vec<[f64; 2]> {
        let mut w = Wind::new(&WindConfig::default(), ChaCha8Rng::seed_from_u64(seed));
        (0..n)
            .map(|_| {
                w.step(dt);
                w.gust
            })
            .collect()
    }

    #[test]
    fn gust_statistics_and_clip() {
        let cfg = WindConfig::default();
        let g = run(1, 0.005, 400_000); // 2000 s, 1000 correlation times
        let var = g.iter().map(|v| v[0] * v[0] + v[1] * v[1]).sum::<f64>() / (2.0 * g.len() as f64);
        assert!((var.sqrt() - cfg.gust_sigma_mps).abs() < 0.08, "sigma {}", var.sqrt());
        // Lag-one-tau autocorrelation is exp(-1).
        let lag = (cfg.gust_time_constant_s / 0.005) as usize;
        let c = g.iter().zip(&g[lag..]).map(|(a, b)| a[0] * b[0] + a[1] * b[1]).sum::<f64>() / (2.0 * (g.len() - lag) as f64);
        assert!((c / var - (-1.0f64).exp()).abs() < 0.08, "rho {}", c / var);
        // The clipped gust reaches but never exceeds the maximum.
        let mut w = Wind::new(&cfg, ChaCha8Rng::seed_from_u64(2));
        let mut top = 0.0f64;
        for _ in 0..100_000 {
            w.step(0.005);
            top = top.max(w.gust_ned_mps().norm());
        }
        assert!(top <= cfg.gust_max_mps + 1e-12 && top > 0.95 * cfg.gust_max_mps, "{top}");
    }

    #[test]
    fn deterministic_per_seed_and_still_air() {
        assert_eq!(run(5, 0.005, 1000), run(5, 0.005, 1000));
        assert_ne!(run(5, 0.005, 1000), run(6, 0.005, 1000));
        let mut w = Wind::new(&WindConfig { still: true, mean_ned_mps: [3.0, 1.0], ..WindConfig::default() }, ChaCha8Rng::seed_from_u64(1));
        for _ in 0..100 {
            w.step(0.005);
            assert_eq!(w.velocity_ned_mps(), Vector3::zeros());
        }
        let mut w = Wind::new(&WindConfig { gust_sigma_mps: 0.0, mean_ned_mps: [3.0, 1.0], ..WindConfig::default() }, ChaCha8Rng::seed_from_u64(1));
        w.step(0.005);
        assert_eq!(w.velocity_ned_mps(), Vector3::new(3.0, 1.0, 0.0));
    }
}
