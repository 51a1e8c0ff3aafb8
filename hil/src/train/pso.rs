//! Particle swarm optimisation, as the paper runs it (its eqs. 4 and 5):
//!
//! ```text
//! V(t+1) = w V(t) + c1 r1 (pbest - X(t)) + c2 r2 (gbest - X(t))
//! X(t+1) = X(t) + V(t+1)
//! ```
//!
//! with `r1`, `r2` *scalars* drawn uniformly in [0, 1) per particle and iteration (the paper's
//! "random scalars"), initial positions uniform in per-dimension ranges, zero initial velocities.
//!
//! Written here rather than taken from argmin: argmin's `ParticleSwarm` draws a random vector per
//! dimension instead of the paper's scalars and handles the bounds its own way; the paper's
//! algorithm is a dozen lines, and this one also hands every particle of every iteration to an
//! observer for the paper's Fig. 4.
//!
//! Bounds: a coordinate that leaves `[lo, hi]` is put back on the wall and its velocity
//! component zeroed ("absorbing walls"), so a particle never evaluates an impossible controller
//! (a negative gain) and does not keep pushing outwards.
//!
//! Determinism: the random numbers come from one ChaCha8 stream of the seed, drawn in particle
//! order on one thread; the costs of a generation are evaluated in parallel (rayon), and only
//! the evaluation order differs between runs, never a result.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// The swarm's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PsoConfig {
    /// Particles. The paper: 5.
    pub particles: usize,
    /// Iterations after the initial evaluation. The paper: 100.
    pub iterations: usize,
    /// Inertia weight w. Default 0.7298: Clerc and Kennedy's constriction coefficient, the
    /// task-independent value of the PSO literature the paper cites (Engelbrecht 2007).
    pub w: f64,
    /// Cognitive weight c1 (towards the particle's own best). Default 1.49618 (same source).
    pub c1: f64,
    /// Social weight c2 (towards the swarm's best). Default 1.49618 (same source).
    pub c2: f64,
    /// Ranges the initial positions are drawn from, one per dimension.
    pub init: Vec<(f64, f64)>,
    /// Hard bounds of the search, one per dimension (absorbing walls).
    pub bounds: Vec<(f64, f64)>,
    /// Seed of the random numbers.
    pub seed: u64,
}

impl PsoConfig {
    /// The paper's swarm over the given ranges: 5 particles, 100 iterations, constriction weights;
    /// the initial ranges are also the bounds.
    pub fn paper(init: Vec<(f64, f64)>, seed: u64) -> Self {
        Self { particles: 5, iterations: 100, w: 0.7298, c1: 1.49618, c2: 1.49618, bounds: init.clone(), init, seed }
    }

    fn validate(&self) -> Result<(), String> {
        if self.particles == 0 || self.init.is_empty() || self.init.len() != self.bounds.len() {
            return Err("PSO needs at least one particle and matching init and bounds ranges".into());
        }
        for (i, (&(a, b), &(lo, hi))) in self.init.iter().zip(&self.bounds).enumerate() {
            if !(a < b && lo <= a && b <= hi && lo.is_finite() && hi.is_finite()) {
                return Err(format!("dimension {i}: init [{a}, {b}) must lie inside bounds [{lo}, {hi}]"));
            }
        }
        if ![self.w, self.c1, self.c2].iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(format!("w, c1, c2 = {}, {}, {} must be finite and >= 0", self.w, self.c1, self.c2));
        }
        Ok(())
    }
}

/// One iteration as the observer sees it (iteration 0 is the initial swarm).
#[derive(Debug, Clone, Serialize)]
pub struct Generation {
    pub iteration: usize,
    /// Every particle's position this iteration.
    pub positions: Vec<Vec<f64>>,
    /// Every particle's cost at that position.
    pub costs: Vec<f64>,
    /// The swarm's best so far.
    pub best: Vec<f64>,
    pub best_cost: f64,
}

/// The outcome of a run.
#[derive(Debug, Clone, Serialize)]
pub struct PsoResult {
    pub best: Vec<f64>,
    pub best_cost: f64,
    pub generations: Vec<Generation>,
    /// Cost evaluations made.
    pub evaluations: usize,
}

/// Minimises `cost` (called from several threads at once; it must be deterministic for a
/// position to keep the run reproducible). A non-finite cost counts as +infinity.
///
/// # Errors
/// An inconsistent configuration.
pub fn minimise<F>(cfg: &PsoConfig, cost: F) -> Result<PsoResult, String>
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    cfg.validate()?;
    let dims = cfg.init.len();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut x: Vec<Vec<f64>> =
        (0..cfg.particles).map(|_| cfg.init.iter().map(|&(a, b)| rng.gen_range(a..b)).collect()).collect();
    let mut v = vec![vec![0.0; dims]; cfg.particles];
    let eval = |x: &[Vec<f64>]| -> Vec<f64> {
        x.par_iter().map(|p| cost(p)).map(|c| if c.is_finite() { c } else { f64::INFINITY }).collect()
    };
    let mut costs = eval(&x);
    let mut pbest = x.clone();
    let mut pbest_cost = costs.clone();
    let argmin = |c: &[f64]| (0..c.len()).fold(0, |b, i| if c[i] < c[b] { i } else { b });
    let mut g = argmin(&pbest_cost);
    let mut gbest = pbest[g].clone();
    let mut gbest_cost = pbest_cost[g];
    let mut generations = vec![Generation {
        iteration: 0,
        positions: x.clone(),
        costs: costs.clone(),
        best: gbest.clone(),
        best_cost: gbest_cost,
    }];
    for it in 1..=cfg.iterations {
        for i in 0..cfg.particles {
            let (r1, r2): (f64, f64) = (rng.gen(), rng.gen());
            for d in 0..dims {
                let vel = cfg.w * v[i][d] + cfg.c1 * r1 * (pbest[i][d] - x[i][d]) + cfg.c2 * r2 * (gbest[d] - x[i][d]);
                let (lo, hi) = cfg.bounds[d];
                let next = x[i][d] + vel;
                if next < lo || next > hi {
                    x[i][d] = next.clamp(lo, hi);
                    v[i][d] = 0.0;
                } else {
                    x[i][d] = next;
                    v[i][d] = vel;
                }
            }
        }
        costs = eval(&x);
        for i in 0..cfg.particles {
            if costs[i] < pbest_cost[i] {
                pbest_cost[i] = costs[i];
                pbest[i] = x[i].clone();
            }
        }
        g = argmin(&pbest_cost);
        if pbest_cost[g] < gbest_cost {
            gbest_cost = pbest_cost[g];
            gbest = pbest[g].clone();
        }
        generations.push(Generation { iteration: it, positions: x.clone(), costs: costs.clone(), best: gbest.clone(), best_cost: gbest_cost });
    }
    Ok(PsoResult { best: gbest, best_cost: gbest_cost, generations, evaluations: cfg.particles * (cfg.iterations + 1) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 0.5) * (v - 0.5)).sum()
    }

    fn rosenbrock(x: &[f64]) -> f64 {
        x.windows(2).map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2)).sum()
    }

    #[test]
    fn minimises_a_shifted_sphere() {
        let cfg = PsoConfig { particles: 10, iterations: 200, ..PsoConfig::paper(vec![(-5.0, 5.0); 5], 1) };
        let r = minimise(&cfg, sphere).unwrap();
        assert!(r.best_cost < 1e-6, "cost {}", r.best_cost);
        assert!(r.best.iter().all(|v| (v - 0.5).abs() < 1e-3), "{:?}", r.best);
        assert_eq!(r.generations.len(), 201);
        // The best cost never rises.
        assert!(r.generations.windows(2).all(|g| g[1].best_cost <= g[0].best_cost));
    }

    #[test]
    fn minimises_rosenbrock_in_two_dimensions() {
        let cfg = PsoConfig { particles: 20, iterations: 400, ..PsoConfig::paper(vec![(-2.0, 2.0); 2], 3) };
        let r = minimise(&cfg, rosenbrock).unwrap();
        assert!(r.best_cost < 1e-5, "cost {}", r.best_cost);
        assert!((r.best[0] - 1.0).abs() < 0.01 && (r.best[1] - 1.0).abs() < 0.02, "{:?}", r.best);
    }

    #[test]
    fn the_papers_swarm_stays_in_bounds_and_is_deterministic() {
        let init = vec![(0.0, 2.0), (0.0, 1.0), (0.0, 1.0), (0.0, 3.0), (0.0, 3.0)];
        let cfg = PsoConfig::paper(init.clone(), 42);
        // The optimum lies outside the box on two axes: the walls must hold.
        let f = |x: &[f64]| (x[0] - 3.0).powi(2) + (x[1] + 1.0).powi(2) + x[2] * x[2] + (x[3] - 1.0).powi(2) + (x[4] - 2.0).powi(2);
        let a = minimise(&cfg, f).unwrap();
        let b = minimise(&cfg, f).unwrap();
        assert_eq!(a.best, b.best);
        assert_eq!(a.generations.last().unwrap().positions, b.generations.last().unwrap().positions);
        for g in &a.generations {
            for p in &g.positions {
                assert!(p.iter().zip(&init).all(|(v, (lo, hi))| v >= lo && v <= hi), "{p:?}");
            }
        }
        assert!(a.best_cost < a.generations[0].best_cost);
        // A larger swarm finds the optimum on the walls (x0 = 2, x1 = 0) and inside (x3, x4).
        let big = minimise(&PsoConfig { particles: 20, iterations: 200, ..cfg.clone() }, f).unwrap();
        let want = [2.0, 0.0, 0.0, 1.0, 2.0];
        assert!(big.best.iter().zip(want).all(|(v, w)| (v - w).abs() < 1e-3), "{:?}", big.best);
        let c = minimise(&PsoConfig { seed: 43, ..cfg }, f).unwrap();
        assert_ne!(a.generations[1].positions, c.generations[1].positions);
    }

    #[test]
    fn bad_config_is_refused() {
        let mut cfg = PsoConfig::paper(vec![(0.0, 1.0)], 1);
        cfg.bounds = vec![(0.5, 1.0)];
        assert!(minimise(&cfg, |_| 0.0).unwrap_err().contains("dimension 0"));
    }
}
