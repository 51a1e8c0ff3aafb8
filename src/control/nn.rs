//! The neural-network gain schedule of the paper (section II.C): (height, boat speed) →
//! (Kp, Ki, Kd, beta), fitted to the PSO results of a 5 x 5 grid.
//!
//! A multilayer perceptron with one tanh hidden layer. Inputs are scaled from their training
//! ranges to [-1, 1] (and clamped there: the network is not trusted outside the grid it was
//! fitted on, so it holds the edge value); each output passes a logistic and is mapped into
//! its parameter range, so whatever the weights, a gain stays inside `[lo, hi]`.
//!
//! Pure: no I/O (the gains file is read by [`crate::gains`]), no allocation per evaluation.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::schedule::{GainSchedule, Gains};

/// Largest hidden layer accepted (the evaluation keeps its activations on the stack).
pub const MAX_HIDDEN: usize = 64;

/// The network and its scaling. Field names are those of the gains file's `[network]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NnSchedule {
    /// Input ranges `[[h_lo, h_hi], [v_lo, v_hi]]`: height above the deck (m) and boat speed
    /// (m/s) of the training grid; mapped to [-1, 1].
    pub input_range: [[f64; 2]; 2],
    /// Output ranges `[lo, hi]`, each an array of 4 for Kp, Ki, Kd, beta: a logistic maps each
    /// output into its range.
    pub output_range: [[f64; 4]; 2],
    /// Hidden-layer weights, one row of 2 per hidden unit.
    pub w1: Vec<[f64; 2]>,
    /// Hidden-layer biases.
    pub b1: Vec<f64>,
    /// Output weights, 4 rows of `hidden` values.
    pub w2: [Vec<f64>; 4],
    /// Output biases.
    pub b2: [f64; 4],
}

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl NnSchedule {
    /// Hidden units.
    pub fn hidden(&self) -> usize {
        self.b1.len()
    }

    /// Checks shapes and values.
    ///
    /// # Errors
    /// A message naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let h = self.hidden();
        if h == 0 || h > MAX_HIDDEN {
            return Err(format!("network.b1 has {h} hidden units, 1..={MAX_HIDDEN} allowed"));
        }
        if self.w1.len() != h {
            return Err(format!("network.w1 has {} rows, b1 says {h} hidden units", self.w1.len()));
        }
        for (k, row) in self.w2.iter().enumerate() {
            if row.len() != h {
                return Err(format!("network.w2[{k}] has {} values, expected {h}", row.len()));
            }
        }
        let all = self.w1.iter().flatten().chain(&self.b1).chain(self.w2.iter().flatten()).chain(&self.b2);
        if let Some(bad) = all.copied().find(|v| !v.is_finite()) {
            return Err(format!("network weights must be finite (found {bad})"));
        }
        for (i, [lo, hi]) in self.input_range.iter().enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!("network.input_range[{i}] = [{lo}, {hi}] must be increasing"));
            }
        }
        for k in 0..4 {
            let (lo, hi) = (self.output_range[0][k], self.output_range[1][k]);
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
                return Err(format!("network.output_range[..][{k}] = [{lo}, {hi}] must be increasing and >= 0"));
            }
        }
        Ok(())
    }

    /// Inputs scaled to [-1, 1] and clamped there (NaN counts as the range's low end).
    pub fn scale_inputs(&self, height_m: f64, boat_speed_mps: f64) -> [f64; 2] {
        let s = |v: f64, [lo, hi]: [f64; 2]| {
            let v = if v.is_nan() { lo } else { v };
            (2.0 * (v - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0)
        };
        [s(height_m, self.input_range[0]), s(boat_speed_mps, self.input_range[1])]
    }

    /// The raw outputs (before the logistic) for scaled inputs.
    pub fn raw(&self, x: [f64; 2]) -> [f64; 4] {
        let mut hidden = [0.0; MAX_HIDDEN];
        for (j, (w, b)) in self.w1.iter().zip(&self.b1).enumerate().take(MAX_HIDDEN) {
            hidden[j] = (w[0] * x[0] + w[1] * x[1] + b).tanh();
        }
        let h = self.hidden().min(MAX_HIDDEN);
        let mut out = self.b2;
        for (k, row) in self.w2.iter().enumerate() {
            out[k] += row.iter().zip(&hidden[..h]).map(|(w, a)| w * a).sum::<f64>();
        }
        out
    }

    /// (Kp, Ki, Kd, beta) at this height and boat speed, inside the output ranges.
    pub fn evaluate(&self, height_m: f64, boat_speed_mps: f64) -> [f64; 4] {
        let raw = self.raw(self.scale_inputs(height_m, boat_speed_mps));
        std::array::from_fn(|k| {
            let (lo, hi) = (self.output_range[0][k], self.output_range[1][k]);
            lo + (hi - lo) * logistic(raw[k])
        })
    }

    /// The hidden layer's weights as nalgebra matrices (rows = hidden units), for training.
    pub fn layers(&self) -> (DMatrix<f64>, DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let h = self.hidden();
        let w1 = DMatrix::from_fn(h, 2, |i, j| self.w1[i][j]);
        let b1 = DVector::from_column_slice(&self.b1);
        let w2 = DMatrix::from_fn(4, h, |k, j| self.w2[k][j]);
        let b2 = DVector::from_column_slice(&self.b2);
        (w1, b1, w2, b2)
    }

    /// A network from nalgebra matrices (see [`NnSchedule::layers`]).
    pub fn from_layers(
        input_range: [[f64; 2]; 2],
        output_range: [[f64; 4]; 2],
        w1: &DMatrix<f64>,
        b1: &DVector<f64>,
        w2: &DMatrix<f64>,
        b2: &DVector<f64>,
    ) -> Self {
        Self {
            input_range,
            output_range,
            w1: (0..w1.nrows()).map(|i| [w1[(i, 0)], w1[(i, 1)]]).collect(),
            b1: b1.iter().copied().collect(),
            w2: std::array::from_fn(|k| w2.row(k).iter().copied().collect()),
            b2: std::array::from_fn(|k| b2[k]),
        }
    }
}

impl GainSchedule for NnSchedule {
    fn gains(&self, height_m: f64, boat_speed_mps: f64) -> Gains {
        let [kp, ki, kd, beta_s] = self.evaluate(height_m, boat_speed_mps);
        Gains { kp, ki, kd, beta_s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net() -> NnSchedule {
        NnSchedule {
            input_range: [[1.3, 5.0], [0.0, 2.9]],
            output_range: [[0.0, 0.0, 0.0, 0.0], [8.0, 6.0, 2.0, 4.0]],
            w1: vec![[1.0, 0.0], [0.0, 1.0]],
            b1: vec![0.0, 0.0],
            w2: [vec![2.0, 0.0], vec![0.0, 2.0], vec![0.0, 0.0], vec![-1.0, 1.0]],
            b2: [0.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn evaluates_by_hand() {
        let n = net();
        n.validate().unwrap();
        // Mid-range inputs scale to 0: hidden = tanh(0) = 0, outputs = logistic(0) = 0.5 of range.
        let [kp, ki, kd, beta] = n.evaluate(3.15, 1.45);
        assert!((kp - 4.0).abs() < 1e-12 && (ki - 3.0).abs() < 1e-12 && (kd - 1.0).abs() < 1e-12 && (beta - 2.0).abs() < 1e-12);
        // Top of the height range: x = (1, 0), hidden = (tanh 1, 0), Kp = 8 logistic(2 tanh 1).
        let kp = n.evaluate(5.0, 1.45)[0];
        assert!((kp - 8.0 * logistic(2.0 * 1f64.tanh())).abs() < 1e-12);
        // Beyond the grid: clamped to its edge.
        assert_eq!(n.evaluate(50.0, 1.45), n.evaluate(5.0, 1.45));
        assert_eq!(n.evaluate(f64::NAN, f64::INFINITY), n.evaluate(1.3, 2.9));
    }

    #[test]
    fn outputs_stay_in_range_whatever_the_weights() {
        let mut n = net();
        n.w2 = [vec![1e6, -1e6], vec![-1e6, 1e6], vec![1e6, 1e6], vec![-1e6, -1e6]];
        for h in [0.0, 1.3, 3.0, 5.0, 40.0] {
            for v in [0.0, 1.0, 2.9, 11.0] {
                let out = n.evaluate(h, v);
                for k in 0..4 {
                    assert!(out[k] >= n.output_range[0][k] && out[k] <= n.output_range[1][k], "{out:?}");
                }
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut n = net();
        n.w2[2] = vec![1.0];
        assert!(n.validate().unwrap_err().contains("w2[2]"));
        let mut n = net();
        n.input_range[1] = [2.9, 0.0];
        assert!(n.validate().unwrap_err().contains("input_range[1]"));
        let mut n = net();
        n.b1[0] = f64::NAN;
        assert!(n.validate().unwrap_err().contains("finite"));
    }

    #[test]
    fn layers_round_trip() {
        let n = net();
        let (w1, b1, w2, b2) = n.layers();
        assert_eq!(NnSchedule::from_layers(n.input_range, n.output_range, &w1, &b1, &w2, &b2), n);
    }
}
