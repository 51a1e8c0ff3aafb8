//! Fitting the neural-network gain schedule to the PSO grid (the paper's section II.C).
//!
//! Full-batch Adam on the mean squared error between the network's outputs and the grid's
//! gains, each output normalised by its range so that Kp (a few units) and Kd (tenths) weigh
//! alike, plus a small L2 penalty on the weights so that the surface between the 25 points stays
//! smooth. By hand with nalgebra: 25 points and a few dozen weights need no framework.

use boatland::control::NnSchedule;
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// One training point: (height m, boat speed m/s) → (Kp, Ki, Kd, beta s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub input: [f64; 2],
    pub output: [f64; 4],
}

/// The fit's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FitConfig {
    /// Hidden units. Default 8: enough for a smooth surface over 25 points, few enough not to
    /// wiggle between them.
    pub hidden: usize,
    /// Adam steps. Default 4000.
    pub steps: usize,
    /// Adam's learning rate. Default 0.02.
    pub learning_rate: f64,
    /// L2 penalty on the weights. Default 1e-4.
    pub l2: f64,
    pub seed: u64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self { hidden: 8, steps: 4000, learning_rate: 0.02, l2: 1e-4, seed: 1 }
    }
}

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Fits a network to `samples` with the given input and output ranges. Returns it and its RMS
/// error per output, in the outputs' own units.
///
/// # Errors
/// No samples, or a sample outside the output ranges.
pub fn fit(
    samples: &[Sample],
    input_range: [[f64; 2]; 2],
    output_range: [[f64; 4]; 2],
    cfg: &FitConfig,
) -> Result<(NnSchedule, [f64; 4]), String> {
    if samples.is_empty() || cfg.hidden == 0 || cfg.hidden > boatland::control::nn::MAX_HIDDEN {
        return Err("the fit needs samples and 1..=64 hidden units".into());
    }
    for s in samples {
        for k in 0..4 {
            let (lo, hi) = (output_range[0][k], output_range[1][k]);
            if !(s.output[k] >= lo && s.output[k] <= hi) {
                return Err(format!("sample {:?}: output {k} = {} is outside [{lo}, {hi}]", s.input, s.output[k]));
            }
        }
    }
    let h = cfg.hidden;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let init = Normal::new(0.0, 0.5).unwrap();
    let mut w1 = DMatrix::from_fn(h, 2, |_, _| init.sample(&mut rng));
    let mut b1 = DVector::from_fn(h, |_, _| init.sample(&mut rng));
    let mut w2 = DMatrix::from_fn(4, h, |_, _| init.sample(&mut rng) / (h as f64).sqrt());
    let mut b2 = DVector::zeros(4);
    let template = NnSchedule::from_layers(input_range, output_range, &w1, &b1, &w2, &b2);
    let xs: Vec<DVector<f64>> = samples.iter().map(|s| DVector::from_row_slice(&template.scale_inputs(s.input[0], s.input[1]))).collect();
    // Targets normalised to [0, 1] of each output's range.
    let ys: Vec<DVector<f64>> = samples
        .iter()
        .map(|s| DVector::from_fn(4, |k, _| (s.output[k] - output_range[0][k]) / (output_range[1][k] - output_range[0][k])))
        .collect();

    // Adam state, one (m, v) pair per parameter block.
    let (b1a, b2a, eps) = (0.9, 0.999, 1e-8);
    let mut m = (DMatrix::zeros(h, 2), DVector::zeros(h), DMatrix::zeros(4, h), DVector::zeros(4));
    let mut v = m.clone();
    let n = samples.len() as f64;
    for step in 1..=cfg.steps {
        let mut g_w1 = DMatrix::zeros(h, 2);
        let mut g_b1 = DVector::zeros(h);
        let mut g_w2 = DMatrix::zeros(4, h);
        let mut g_b2 = DVector::zeros(4);
        for (x, y) in xs.iter().zip(&ys) {
            let a = (&w1 * x + &b1).map(f64::tanh);
            let z = &w2 * &a + &b2;
            let out = z.map(logistic);
            // d(mean sq err)/dz through the logistic.
            let d_out = (&out - y) * (2.0 / (4.0 * n));
            let d_z = d_out.component_mul(&out.map(|o| o * (1.0 - o)));
            g_w2 += &d_z * a.transpose();
            g_b2 += &d_z;
            let d_a = w2.transpose() * &d_z;
            let d_h = d_a.component_mul(&a.map(|t| 1.0 - t * t));
            g_w1 += &d_h * x.transpose();
            g_b1 += &d_h;
        }
        g_w1 += &w1 * (2.0 * cfg.l2);
        g_w2 += &w2 * (2.0 * cfg.l2);
        let t = step as i32;
        let corr = (1.0 - f64::powi(b2a, t)).sqrt() / (1.0 - f64::powi(b1a, t));
        let lr = cfg.learning_rate * corr;
        macro_rules! adam {
            ($p:expr, $g:expr, $m:expr, $v:expr) => {
                $m = &$m * b1a + &$g * (1.0 - b1a);
                $v = &$v * b2a + $g.map(|x| x * x) * (1.0 - b2a);
                $p -= $m.zip_map(&$v, |mm, vv| lr * mm / (vv.sqrt() + eps));
            };
        }
        adam!(w1, g_w1, m.0, v.0);
        adam!(b1, g_b1, m.1, v.1);
        adam!(w2, g_w2, m.2, v.2);
        adam!(b2, g_b2, m.3, v.3);
    }
    let net = NnSchedule::from_layers(input_range, output_range, &w1, &b1, &w2, &b2);
    let mut sq = [0.0; 4];
    for s in samples {
        let out = net.evaluate(s.input[0], s.input[1]);
        for k in 0..4 {
            sq[k] += (out[k] - s.output[k]).powi(2);
        }
    }
    Ok((net, sq.map(|e| (e / n).sqrt())))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth made-up grid like the paper's Table I: Kp rises as the drone descends, Ki with
    /// the boat speed, beta with the speed.
    fn grid() -> Vec<Sample> {
        let mut s = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                let h = 1.3 + (5.0 - 1.3) * i as f64 / 4.0;
                let v = 2.9 * j as f64 / 4.0;
                s.push(Sample { input: [h, v], output: [5.0 - 0.6 * h, 1.0 + 0.8 * v, 0.6, 1.0 + 0.5 * v] });
            }
        }
        s
    }

    const IN: [[f64; 2]; 2] = [[1.3, 5.0], [0.0, 2.9]];
    const OUT: [[f64; 4]; 2] = [[0.0, 0.0, 0.0, 0.0], [8.0, 6.0, 2.0, 4.0]];

    #[test]
    fn reproduces_the_grid_and_stays_in_range_between_its_points() {
        let (net, rms) = fit(&grid(), IN, OUT, &FitConfig::default()).unwrap();
        // Within 2 % of each output's range at the 25 points.
        for k in 0..4 {
            assert!(rms[k] < 0.02 * (OUT[1][k] - OUT[0][k]), "output {k}: rms {}", rms[k]);
        }
        // Between the points: in range, and close to the (linear) truth.
        for h in [1.5, 2.2, 3.7, 4.6] {
            for v in [0.3, 1.1, 2.0, 2.7] {
                let out = net.evaluate(h, v);
                let truth = [5.0 - 0.6 * h, 1.0 + 0.8 * v, 0.6, 1.0 + 0.5 * v];
                for k in 0..4 {
                    assert!(out[k] >= OUT[0][k] && out[k] <= OUT[1][k]);
                    assert!((out[k] - truth[k]).abs() < 0.05 * (OUT[1][k] - OUT[0][k]), "({h}, {v}) output {k}: {} vs {}", out[k], truth[k]);
                }
            }
        }
    }

    #[test]
    fn deterministic_per_seed() {
        let a = fit(&grid(), IN, OUT, &FitConfig { steps: 300, ..FitConfig::default() }).unwrap().0;
        let b = fit(&grid(), IN, OUT, &FitConfig { steps: 300, ..FitConfig::default() }).unwrap().0;
        assert_eq!(a, b);
    }

    #[test]
    fn refuses_targets_outside_the_ranges() {
        let mut g = grid();
        g[3].output[0] = 9.0;
        assert!(fit(&g, IN, OUT, &FitConfig::default()).unwrap_err().contains("outside"));
    }
}
