//! The gains file: a trained neural-network gain schedule with its provenance, as TOML.
//!
//! ```toml
//! format = "boatland-gains/1"
//! [descent]
//! alpha = 3.2                 # the descent training's tanh slope
//! [network]                   # see control::nn::NnSchedule
//! input_range = [[1.3, 5.0], [0.0, 2.9]]
//! ...
//! [provenance]
//! created = "2026-12-15T05:00:00Z"
//! code_revision = "3010da4"
//! seed = 1
//! [[provenance.grid]]         # one row per PSO cell
//! height_m = 1.3
//! boat_speed_mps = 0.0
//! kp = 3.1
//! ...
//! ```
//!
//! The daemon and the simulator load it as a [`GainSchedule`](crate::control::GainSchedule).
//! This module reads and writes files; the network itself ([`NnSchedule`]) is pure.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::control::NnSchedule;

/// The format tag every gains file starts with.
pub const FORMAT: &str = "boatland-gains/1";

/// Where a gains file came from: enough to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// When the training ran (RFC 3339, UTC).
    pub created: String,
    /// `git describe` of the code that trained it.
    pub code_revision: String,
    /// The training's seed.
    pub seed: u64,
    /// The command line that produced the file.
    pub command: String,
    /// Simulator settings of the training (suite, world summary, episodes per cost).
    pub simulator: String,
    /// The PSO's result at every grid cell, in grid order.
    pub grid: Vec<GridCell>,
}

/// One PSO result of the training grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridCell {
    pub height_m: f64,
    pub boat_speed_mps: f64,
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub beta_s: f64,
    /// The best cost PSO reached there (paper eq. 3, averaged over the episodes).
    pub cost: f64,
}

/// The descent training's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DescentGains {
    /// The tanh slope alpha, 1/m.
    pub alpha: f64,
}

/// A whole gains file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsFile {
    /// Always [`FORMAT`].
    pub format: String,
    pub descent: DescentGains,
    pub network: NnSchedule,
    pub provenance: Provenance,
}

/// What went wrong with a gains file; always names the file.
#[derive(Debug, thiserror::Error)]
pub enum GainsError {
    #[error("{file}: {source}")]
    Read { file: String, source: std::io::Error },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

/// The committed trained schedule (`config/gains/trained.toml`), compiled in: the controller's
/// default schedule (`controller.schedule = "trained"` without a `gains_file`), so that it
/// serves when no file is on the disk.
pub const EMBEDDED_TRAINED_TOML: &str = include_str!("../config/gains/trained.toml");

/// The name the embedded trained schedule goes by in logs and errors.
pub const EMBEDDED_TRAINED_NAME: &str = "config/gains/trained.toml (embedded)";

impl GainsFile {
    /// The embedded trained schedule ([`EMBEDDED_TRAINED_TOML`]), parsed once.
    ///
    /// # Panics
    /// Never in a build whose tests pass: the embedded file is checked by the tests.
    pub fn embedded_trained() -> std::sync::Arc<GainsFile> {
        static CELL: std::sync::OnceLock<std::sync::Arc<GainsFile>> = std::sync::OnceLock::new();
        CELL.get_or_init(|| std::sync::Arc::new(Self::from_toml_str(EMBEDDED_TRAINED_TOML, EMBEDDED_TRAINED_NAME).expect("the embedded gains file is valid")))
            .clone()
    }

    /// Parses and validates a gains file's text; `file` names it in errors.
    ///
    /// # Errors
    /// [`GainsError::Parse`] for TOML or shape errors, [`GainsError::Invalid`] for values.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, GainsError> {
        let g: GainsFile = toml::from_str(text).map_err(|e| GainsError::Parse { file: file.into(), message: e.to_string() })?;
        let invalid = |message: String| GainsError::Invalid { file: file.into(), message };
        if g.format != FORMAT {
            return Err(invalid(format!("format = \"{}\", this build reads \"{FORMAT}\"", g.format)));
        }
        if !(g.descent.alpha.is_finite() && g.descent.alpha > 0.0 && g.descent.alpha <= 20.0) {
            return Err(invalid(format!("descent.alpha = {} must be within (0, 20]", g.descent.alpha)));
        }
        g.network.validate().map_err(invalid)?;
        Ok(g)
    }

    /// Reads a gains file.
    ///
    /// # Errors
    /// The file cannot be read, or is not a valid gains file.
    pub fn load(path: &Path) -> Result<Self, GainsError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GainsError::Read { file: file.clone(), source })?;
        Self::from_toml_str(&text, &file)
    }

    /// The file's text.
    ///
    /// # Errors
    /// Serialisation failure (not expected for valid values).
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> GainsFile {
        GainsFile {
            format: FORMAT.into(),
            descent: DescentGains { alpha: 3.2 },
            network: NnSchedule {
                input_range: [[1.3, 5.0], [0.0, 2.9]],
                output_range: [[0.0, 0.0, 0.0, 0.0], [8.0, 6.0, 2.0, 4.0]],
                w1: vec![[0.5, -0.25], [0.125, 1.0]],
                b1: vec![0.1, -0.2],
                w2: [vec![1.0, 2.0], vec![-1.0, 0.5], vec![0.0, 0.25], vec![3.0, -3.0]],
                b2: [0.1, 0.2, 0.3, 0.4],
            },
            provenance: Provenance {
                created: "2026-12-15T05:00:00Z".into(),
                code_revision: "test".into(),
                seed: 7,
                command: "boatland-sim train --seed 7".into(),
                simulator: "default world".into(),
                grid: vec![GridCell { height_m: 1.3, boat_speed_mps: 0.0, kp: 3.0, ki: 1.0, kd: 0.5, beta_s: 2.0, cost: 4.5 }],
            },
        }
    }

    #[test]
    fn round_trips_through_toml_exactly() {
        let g = sample();
        let text = g.to_toml_string().unwrap();
        assert_eq!(GainsFile::from_toml_str(&text, "g.toml").unwrap(), g);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let mut g = sample();
        g.format = "other/9".into();
        let e = GainsFile::from_toml_str(&g.to_toml_string().unwrap(), "g.toml").unwrap_err().to_string();
        assert!(e.contains("g.toml") && e.contains("format"), "{e}");
        let mut g = sample();
        g.network.w2[1].push(1.0);
        let e = GainsFile::from_toml_str(&g.to_toml_string().unwrap(), "g.toml").unwrap_err().to_string();
        assert!(e.contains("w2[1]"), "{e}");
        let e = GainsFile::from_toml_str("format = 1", "g.toml").unwrap_err().to_string();
        assert!(e.contains("g.toml"), "{e}");
        let e = GainsFile::load(Path::new("/nonexistent/gains.toml")).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/gains.toml"), "{e}");
    }
}
