//! Named scenario suites: TOML files under `config/suites/`, the same for `eval`, the
//! benchmarks and the tests.
//!
//! A suite file has suite-wide defaults and a list of scenarios; each scenario's `world` and
//! `controller` tables are deep-merged over the suite's, which are merged over the defaults
//! (the realism floor for the world, the embedded defaults for the controller):
//!
//! ```toml
//! name = "paper-table"
//! runs = 10                 # episodes per scenario (each with its own seed)
//! time_limit_s = 60
//! markers = ["dual", "single"]   # every scenario once per marker board
//! [world.start]
//! height_above_deck_m = 4.0
//! [[scenario]]
//! name = "linear-0.2"
//! [scenario.world.boat.motion]
//! kind = "linear"
//! speed_mps = 0.2
//! ```

use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

use boatland::config::{ControllerConfig, ScheduleKind};
use boatland::control::schedule::Gains;
use boatland::gains::GainsFile;
use boatland::vision::board::BoardLayout;
use serde::{Deserialize, Serialize};

use crate::world::WorldConfig;

/// The suites shipped in `config/suites/`, embedded so that `boatland-sim eval --suite NAME`
/// works from any directory.
pub const BUILTIN_SUITES: &[(&str, &str)] = &[
    ("paper-table", include_str!("../../config/suites/paper-table.toml")),
    ("descent", include_str!("../../config/suites/descent.toml")),
    ("fast-boat", include_str!("../../config/suites/fast-boat.toml")),
    ("adaptive-vs-constant", include_str!("../../config/suites/adaptive-vs-constant.toml")),
    ("ramp", include_str!("../../config/suites/ramp.toml")),
    ("px4-flights", include_str!("../../config/suites/px4-flights.toml")),
    ("px4-sih", include_str!("../../config/suites/px4-sih.toml")),
];

/// The gains files under `config/gains/` that built-in suites may name, embedded with them:
/// a built-in suite's `controller.gains_file` resolves here, never on the disk.
pub const BUILTIN_GAINS: &[(&str, &str)] = &[("config/gains/trained.toml", include_str!("../../config/gains/trained.toml"))];

/// Which schedule every controller scenario of a suite flies instead of its own (`eval
/// --gains`, `--gains-file`).
#[derive(Debug, Clone)]
pub enum ScheduleOverride {
    /// Constant gains (the gains file, if any, is dropped).
    Constant(Gains),
    /// A trained gains file: its network and its descent alpha.
    File(PathBuf, Arc<GainsFile>),
}

/// `a/b/../c` → `a/c`, textually (for the embedded files' names).
fn normalize(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// Where a suite's relative paths point.
enum Base<'a> {
    /// A built-in suite: paths resolve among the embedded files.
    Builtin,
    /// A suite file on disk: paths are relative to its directory.
    Dir(&'a Path),
}

/// Which marker board is on the deck (and in the controller's config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Marker {
    /// The paper's dual marker: 16 cm + 5.5 cm tags, 1 cm apart.
    Dual,
    /// The 16 cm tag alone.
    Single,
}

impl Marker {
    pub fn layout(self) -> BoardLayout {
        match self {
            Marker::Dual => BoardLayout::dual(),
            Marker::Single => BoardLayout::single(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Marker::Dual => "dual",
            Marker::Single => "single",
        }
    }
}

/// Who flies the landing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pilot {
    /// The boatland controller core (the paper's method).
    Controller,
    /// PX4's AUTO.LAND as the paper's baseline: hold the horizontal position where it began
    /// (PX4's `MPC_XY_P` on a perfect position estimate) and descend at `MPC_LAND_SPEED` =
    /// 0.7 m/s until touchdown. It never looks at the target.
    Autoland,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default = "default_runs")]
    runs: u32,
    #[serde(default = "default_time_limit")]
    time_limit_s: f64,
    #[serde(default)]
    markers: Option<Vec<Marker>>,
    #[serde(default)]
    pilots: Option<Vec<Pilot>>,
    #[serde(default)]
    start_jitter_m: f64,
    #[serde(default)]
    world: Option<toml::Table>,
    #[serde(default)]
    controller: Option<toml::Table>,
    /// Report the highest boat speed landed in every run (the fast-boat suite).
    #[serde(default)]
    report_max_speed: bool,
    #[serde(default)]
    scenario: Vec<ScenarioFile>,
}

fn default_runs() -> u32 {
    10
}
fn default_time_limit() -> f64 {
    60.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    /// Fly the seeds of another scenario (its name): rows that compare controllers on the
    /// same gusts, waves and starts (adaptive-vs-constant, ramp).
    #[serde(default)]
    seeds_from: Option<String>,
    /// `[height_m, boat_speed_mps]`: fly, as constant gains, the PSO result of this cell of the
    /// scenario's gains file (`controller.gains_file`, its `provenance.grid`) instead of the
    /// file's network: the paper's Fig. 6 constant PIDs "tuned using PSO" at one height.
    #[serde(default)]
    grid_cell: Option<[f64; 2]>,
    #[serde(default)]
    markers: Option<Vec<Marker>>,
    #[serde(default)]
    pilots: Option<Vec<Pilot>>,
    #[serde(default)]
    runs: Option<u32>,
    #[serde(default)]
    time_limit_s: Option<f64>,
    #[serde(default)]
    start_jitter_m: Option<f64>,
    #[serde(default)]
    world: Option<toml::Table>,
    #[serde(default)]
    controller: Option<toml::Table>,
    /// The paper's figure for this row, per marker: a landing error in metres, or "fail".
    #[serde(default)]
    paper_error_m: Option<toml::Table>,
}

/// One fully resolved scenario: a row of the evaluation table.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// `name/marker` (plus `/autoland` for the baseline).
    pub name: String,
    /// The scenario's own name without the marker and pilot (or its `seeds_from`): the seeds
    /// derive from it, so the dual and single marker (and the AutoLand baseline) of one row fly
    /// the same gusts, waves and start, and adding a scenario to a suite changes no other row.
    pub base_name: String,
    pub marker: Marker,
    pub pilot: Pilot,
    pub runs: u32,
    pub time_limit_s: f64,
    /// Each run displaces the drone's start by a seeded random offset up to this radius, metres.
    pub start_jitter_m: f64,
    pub world: WorldConfig,
    pub controller: ControllerConfig,
    /// The trained schedule of `controller.gains_file`, when the scenario names one (its alpha
    /// is already in `controller.descent.alpha`); otherwise the scenario flies
    /// `controller.gains`, constant.
    pub gains: Option<Arc<GainsFile>>,
    /// The paper's landing error for this row, metres; `Some(None)` when the paper failed it.
    pub paper_error_m: Option<Option<f64>>,
}

/// A suite of scenarios.
#[derive(Debug, Clone)]
pub struct Suite {
    pub name: String,
    pub description: String,
    /// Report the highest boat speed landed in every run.
    pub report_max_speed: bool,
    pub scenarios: Vec<Scenario>,
}

/// What went wrong reading a suite; always names the file.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    #[error("unknown suite '{0}' (built-in suites: {1})")]
    Unknown(String, String),
    #[error("{file}: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

/// Deep merge: tables merge key by key, anything else in `over` replaces `base`.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

impl Suite {
    /// A built-in suite by name.
    ///
    /// # Errors
    /// [`SuiteError::Unknown`] for a name that is not built in, or a parse error of the file.
    pub fn builtin(name: &str) -> Result<Suite, SuiteError> {
        let (_, text) = BUILTIN_SUITES.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            SuiteError::Unknown(name.into(), BUILTIN_SUITES.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "))
        })?;
        Suite::parse_with(text, &format!("config/suites/{name}.toml"), Base::Builtin)
    }

    /// A suite from a file.
    ///
    /// # Errors
    /// The file cannot be read or is not a valid suite.
    pub fn load(path: &Path) -> Result<Suite, SuiteError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SuiteError::Io { file: file.clone(), source })?;
        Suite::parse_with(&text, &file, Base::Dir(path.parent().unwrap_or(Path::new(""))))
    }

    /// Every controller scenario flies `o` instead of its own schedule.
    pub fn override_schedule(&mut self, o: &ScheduleOverride) {
        for s in &mut self.scenarios {
            match o {
                ScheduleOverride::Constant(g) => {
                    // A gains file's trained alpha goes with it: constant gains fly the default.
                    if s.gains.take().is_some() || s.controller.gains_file.is_some() {
                        s.controller.descent.alpha = boatland::config::DescentConfig::default().alpha;
                    }
                    s.controller.gains = *g;
                    s.controller.gains_file = None;
                    s.controller.schedule = ScheduleKind::Constant;
                }
                ScheduleOverride::File(path, g) => {
                    s.controller.gains_file = Some(path.clone());
                    s.controller.descent.alpha = g.descent.alpha;
                    s.gains = Some(Arc::clone(g));
                }
            }
        }
    }

    /// A suite from TOML text; `file` names it in errors.
    ///
    /// # Errors
    /// [`SuiteError::Invalid`] naming the file, the scenario and the key.
    pub fn parse(text: &str, file: &str) -> Result<Suite, SuiteError> {
        Suite::parse_with(text, file, Base::Dir(Path::new(file).parent().unwrap_or(Path::new(""))))
    }

    fn parse_with(text: &str, file: &str, base: Base) -> Result<Suite, SuiteError> {
        let invalid = |message: String| SuiteError::Invalid { file: file.to_string(), message };
        let raw: SuiteFile = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        if raw.scenario.is_empty() {
            return Err(invalid("the suite has no [[scenario]]".into()));
        }
        let world_defaults = toml::Table::try_from(WorldConfig::default()).map_err(|e| invalid(e.to_string()))?;
        let controller_defaults =
            toml::Table::try_from(ControllerConfig::default()).map_err(|e| invalid(e.to_string()))?;
        let mut scenarios = Vec::new();
        for (index, s) in raw.scenario.iter().enumerate() {
            let at = |m: String| invalid(format!("scenario[{index}] '{}': {m}", s.name));
            let mut world = world_defaults.clone();
            let mut controller = controller_defaults.clone();
            for t in [&raw.world, &s.world].into_iter().flatten() {
                merge(&mut world, t);
            }
            for t in [&raw.controller, &s.controller].into_iter().flatten() {
                merge(&mut controller, t);
            }
            let world: WorldConfig = toml::Value::Table(world).try_into().map_err(|e| at(format!("world: {e}")))?;
            world.validate().map_err(|e| at(format!("world.{e}")))?;
            // SPEC: the default world is the realism floor; a scenario easier than the floor
            // says so in its name.
            let easier = world.easier_than_floor();
            if !easier.is_empty() && !(s.name.contains("calm") || s.name.contains("ideal")) {
                return Err(at(format!(
                    "easier than the realism floor ({}): its name must say so (contain \"calm\" or \"ideal\")",
                    easier.join(", ")
                )));
            }
            let mut controller: ControllerConfig =
                toml::Value::Table(controller).try_into().map_err(|e| at(format!("controller: {e}")))?;
            // A gains file: relative to the suite's directory (built-in suites: embedded).
            let gains = match controller.gains_file.clone() {
                // schedule = "trained" without a file: the embedded trained one (with its
                // alpha), unless the scenario flies one PSO cell of a file.
                None if controller.schedule == ScheduleKind::Trained && s.grid_cell.is_none() => {
                    let g = GainsFile::embedded_trained();
                    controller.descent.alpha = g.descent.alpha;
                    Some(g)
                }
                None => None,
                Some(path) => {
                    let g = match &base {
                        Base::Builtin => {
                            let name = normalize(&Path::new("config/suites").join(&path));
                            let (_, text) = BUILTIN_GAINS.iter().find(|(n, _)| Path::new(n) == name).ok_or_else(|| {
                                at(format!("controller.gains_file = {:?}: not an embedded gains file (built-in suites may name {})",
                                    path.display().to_string(), BUILTIN_GAINS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")))
                            })?;
                            controller.gains_file = Some(name.clone());
                            GainsFile::from_toml_str(text, &name.display().to_string())
                        }
                        Base::Dir(dir) => {
                            controller.rebase_paths(dir);
                            GainsFile::load(controller.gains_file.as_deref().expect("set"))
                        }
                    }
                    .map_err(|e| at(format!("controller.gains_file: {e}")))?;
                    controller.descent.alpha = g.descent.alpha;
                    Some(Arc::new(g))
                }
            };
            let gains = match (s.grid_cell, gains) {
                (None, g) => g,
                (Some(_), None) => return Err(at("grid_cell needs controller.gains_file".into())),
                (Some([h, v]), Some(g)) => {
                    let cell = g.provenance.grid.iter().find(|c| (c.height_m - h).abs() < 1e-9 && (c.boat_speed_mps - v).abs() < 1e-9).ok_or_else(|| {
                        at(format!("grid_cell = [{h}, {v}]: the gains file has no such cell (it has {})",
                            g.provenance.grid.iter().map(|c| format!("[{}, {}]", c.height_m, c.boat_speed_mps)).collect::<Vec<_>>().join(", ")))
                    })?;
                    controller.gains = Gains { kp: cell.kp, ki: cell.ki, kd: cell.kd, beta_s: cell.beta_s };
                    None
                }
            };
            let runs = s.runs.unwrap_or(raw.runs);
            let time_limit_s = s.time_limit_s.unwrap_or(raw.time_limit_s);
            let start_jitter_m = s.start_jitter_m.unwrap_or(raw.start_jitter_m);
            if runs == 0 || runs > 100_000 {
                return Err(at(format!("runs = {runs} must be within 1..=100000")));
            }
            if !(time_limit_s.is_finite() && time_limit_s > 0.0 && time_limit_s <= 3600.0) {
                return Err(at(format!("time_limit_s = {time_limit_s} must be within (0, 3600]")));
            }
            if !(start_jitter_m.is_finite() && (0.0..=50.0).contains(&start_jitter_m)) {
                return Err(at(format!("start_jitter_m = {start_jitter_m} must be within 0..50")));
            }
            let markers = s.markers.clone().or_else(|| raw.markers.clone()).unwrap_or(vec![Marker::Dual]);
            let pilots = s.pilots.clone().or_else(|| raw.pilots.clone()).unwrap_or(vec![Pilot::Controller]);
            for &pilot in &pilots {
                for &marker in &markers {
                    let mut controller = controller.clone();
                    controller.board = marker.layout();
                    controller.validate().map_err(|e| at(format!("controller: {e}")))?;
                    let mut name = s.name.clone();
                    if markers.len() > 1 {
                        name = format!("{name}/{}", marker.name());
                    }
                    if pilot == Pilot::Autoland {
                        name = format!("{name}/autoland");
                    }
                    let paper_error_m = match s.paper_error_m.as_ref().and_then(|t| t.get(marker.name())) {
                        None => None,
                        Some(toml::Value::Float(v)) => Some(Some(*v)),
                        Some(toml::Value::String(v)) if v == "fail" => Some(None),
                        Some(other) => {
                            return Err(at(format!("paper_error_m.{} = {other} must be metres or \"fail\"", marker.name())))
                        }
                    };
                    scenarios.push(Scenario {
                        base_name: s.seeds_from.clone().unwrap_or_else(|| s.name.clone()),
                        paper_error_m,
                        name,
                        marker,
                        pilot,
                        runs,
                        time_limit_s,
                        start_jitter_m,
                        world: world.clone(),
                        controller,
                        gains: gains.clone(),
                    });
                }
            }
        }
        Ok(Suite { name: raw.name, description: raw.description, report_max_speed: raw.report_max_speed, scenarios })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_suites_parse() {
        for (name, _) in BUILTIN_SUITES {
            let s = Suite::builtin(name).unwrap_or_else(|e| panic!("{e}"));
            assert!(!s.scenarios.is_empty());
        }
        let table = Suite::builtin("paper-table").unwrap();
        assert_eq!(table.scenarios.len(), 16, "8 motions x 2 markers");
        assert!(table.scenarios.iter().any(|s| s.name == "static/single" && s.marker == Marker::Single));
        // Fig. 6: the constant rows fly the trained file's PSO cells, the adaptive row its network,
        // all on the same seeds.
        let avc = Suite::builtin("adaptive-vs-constant").unwrap();
        let (_, text) = BUILTIN_GAINS[0];
        let file = GainsFile::from_toml_str(text, "trained.toml").unwrap();
        let cell = |h: f64| file.provenance.grid.iter().find(|c| c.height_m == h && c.boat_speed_mps == 1.45).unwrap();
        let [low, high, adaptive] = &avc.scenarios[..] else { panic!("three rows") };
        assert_eq!((low.controller.gains.kp, low.controller.gains.ki), (cell(1.3).kp, cell(1.3).ki));
        assert_eq!((high.controller.gains.kp, high.controller.gains.beta_s), (cell(5.0).kp, cell(5.0).beta_s));
        assert!(low.gains.is_none() && high.gains.is_none() && adaptive.gains.is_some());
        assert!(avc.scenarios.iter().all(|s| s.base_name == "variable-boat"));
        let ramp = Suite::builtin("ramp").unwrap();
        let betas: Vec<f64> = ramp.scenarios.iter().map(|s| s.controller.gains.beta_s).collect();
        assert_eq!(betas, vec![0.0, 0.5, 1.0, 1.5, 2.15, 3.0, 4.0]);
        let descent = Suite::builtin("descent").unwrap();
        let trained = descent.scenarios.iter().find(|s| s.name == "hover-5m-trained").unwrap();
        assert_eq!(trained.controller.descent.alpha, file.descent.alpha);
        assert_eq!(trained.base_name, "hover-5m");
    }

    #[test]
    fn errors_name_the_file_scenario_and_key() {
        let text = "name = \"x\"\n[[scenario]]\nname = \"a\"\n[scenario.world.boat]\nno_such_key = 1\n";
        let e = Suite::parse(text, "my.toml").unwrap_err().to_string();
        assert!(e.contains("my.toml") && e.contains("'a'") && e.contains("no_such_key"), "{e}");
        let e = Suite::parse("name = \"x\"\n", "my.toml").unwrap_err().to_string();
        assert!(e.contains("no [[scenario]]"), "{e}");
        assert!(matches!(Suite::builtin("nope"), Err(SuiteError::Unknown(..))));
    }

    #[test]
    fn a_scenario_easier_than_the_floor_must_say_so() {
        let text = |name: &str| format!("name = \"x\"\n[[scenario]]\nname = \"{name}\"\n[scenario.world.wind]\nstill = true\n");
        let e = Suite::parse(&text("static"), "s.toml").unwrap_err().to_string();
        assert!(e.contains("wind.still") && e.contains("calm"), "{e}");
        assert!(Suite::parse(&text("static-calm"), "s.toml").is_ok());
        assert!(Suite::parse(&text("ideal"), "s.toml").is_ok());
    }

    #[test]
    fn scenarios_choose_their_schedule() {
        let text = "name = \"x\"\n[[scenario]]\nname = \"a\"\n[scenario.controller.gains]\nkp = 1.5\n\
                    [[scenario]]\nname = \"b\"\n[scenario.controller]\ngains_file = \"../gains/trained.toml\"\n";
        // Built in: the embedded gains file.
        let s = Suite::parse_with(text, "config/suites/x.toml", Base::Builtin).unwrap();
        assert!(s.scenarios[0].gains.is_none());
        assert_eq!(s.scenarios[0].controller.gains.kp, 1.5);
        assert_eq!(s.scenarios[0].controller.descent.alpha, boatland::config::DescentConfig::default().alpha);
        // schedule = "trained" without a file: the embedded trained one with its alpha.
        let d = Suite::parse("name = \"y\"\n[[scenario]]\nname = \"d\"\n[scenario.controller]\nschedule = \"trained\"\n", "y.toml").unwrap();
        let e = d.scenarios[0].gains.as_ref().expect("the embedded schedule");
        assert_eq!(**e, *GainsFile::embedded_trained());
        assert_eq!(d.scenarios[0].controller.descent.alpha, e.descent.alpha);
        let g = s.scenarios[1].gains.as_ref().expect("the trained schedule");
        assert_eq!(s.scenarios[1].controller.descent.alpha, g.descent.alpha);
        // On disk: relative to the suite's directory (this crate's `../config/suites`).
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/suites/x.toml");
        let s = Suite::parse(text, &dir.display().to_string()).unwrap();
        assert_eq!(s.scenarios[1].gains.as_deref(), Some(&**g));
        // A missing one names the scenario and the key.
        let e = Suite::parse(text, "/nonexistent/x.toml").unwrap_err().to_string();
        assert!(e.contains("'b'") && e.contains("controller.gains_file") && e.contains("/nonexistent/x/../gains/trained.toml") || e.contains("/nonexistent/../gains/trained.toml"), "{e}");
        let e = Suite::parse_with(&text.replace("../gains/trained.toml", "other.toml"), "config/suites/x.toml", Base::Builtin).unwrap_err().to_string();
        assert!(e.contains("not an embedded gains file"), "{e}");
    }

    #[test]
    fn merge_is_deep() {
        let mut a: toml::Table = toml::from_str("[x]\na = 1\nb = 2\n").unwrap();
        let b: toml::Table = toml::from_str("[x]\nb = 3\n").unwrap();
        merge(&mut a, &b);
        assert_eq!(a["x"]["a"].as_integer(), Some(1));
        assert_eq!(a["x"]["b"].as_integer(), Some(3));
    }
}
