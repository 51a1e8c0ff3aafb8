//! `boatland-sim`: the simulator's command line. Subcommands: `eval` (run a scenario suite in
//! simulated time and report the paper's figures), `episode` (fly one episode and trace it),
//! `suites` (list the built-in suites and their scenarios).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context};
use boatland_hil::episode::{run_episode, run_seed, TickRecord};
use boatland_hil::eval::{constant_from_config, evaluate, table, EvalOptions};
use boatland_hil::scenario::{Suite, BUILTIN_SUITES};
use clap::{Args, Parser, Subcommand};

#[derive(Parser)]
#[command(name = "boatland-sim", version, about = "boatland's simulator, scenario runner and mock autopilot")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct SuiteArg {
    /// A built-in suite (see `boatland-sim suites`).
    #[arg(long, conflicts_with = "suite_file", required_unless_present = "suite_file")]
    suite: Option<String>,
    /// A suite from a TOML file instead.
    #[arg(long)]
    suite_file: Option<PathBuf>,
}

impl SuiteArg {
    fn load(&self) -> anyhow::Result<Suite> {
        Ok(match (&self.suite, &self.suite_file) {
            (_, Some(f)) => Suite::load(f)?,
            (Some(n), None) => Suite::builtin(n)?,
            (None, None) => bail!("give --suite NAME or --suite-file PATH"),
        })
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run every scenario of a suite, in parallel, in simulated time; print a table.
    Eval {
        #[command(flatten)]
        suite: SuiteArg,
        /// Seed of the whole run; each episode's seed derives from it. Same seed, same figures.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Episodes per scenario (overrides the suite's `runs`).
        #[arg(long)]
        runs: Option<u32>,
        /// Also write the report as JSON: an array with one object per scenario.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Fly one episode of one scenario and print its result as JSON.
    Episode {
        #[command(flatten)]
        suite: SuiteArg,
        /// The scenario's name as `suites` lists it.
        #[arg(long)]
        scenario: String,
        /// Seed of the suite run (the episode's seed is derived as in `eval`).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Which run of the scenario (as in `eval`, 0-based).
        #[arg(long, default_value_t = 0)]
        run: u32,
        /// Write every controller tick as one JSON object per line.
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// List the built-in suites and their scenarios.
    Suites,
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Eval { suite, seed, runs, json, threads } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("starting the thread pool")?;
            }
            let suite = suite.load()?;
            let started = std::time::Instant::now();
            let reports = evaluate(&suite, EvalOptions { seed, runs }, &constant_from_config).map_err(anyhow::Error::msg)?;
            let episodes: usize = reports.iter().map(|r| r.episodes.len()).sum();
            let wall = started.elapsed().as_secs_f64();
            println!("suite {} (seed {seed}): {}", suite.name, suite.description);
            print!("{}", table(&reports));
            println!("{episodes} episodes in {wall:.2} s wall ({:.0} episodes/s)", episodes as f64 / wall);
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&reports)?;
                std::fs::write(&path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
            }
        }
        Command::Episode { suite, scenario, seed, run, trace } => {
            let suite = suite.load()?;
            let Some(index) = suite.scenarios.iter().position(|s| s.name == scenario) else {
                let names: Vec<_> = suite.scenarios.iter().map(|s| s.name.as_str()).collect();
                bail!("suite {} has no scenario '{scenario}' (it has: {})", suite.name, names.join(", "));
            };
            let s = &suite.scenarios[index];
            let mut writer = match &trace {
                Some(p) => Some(std::io::BufWriter::new(
                    std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
                )),
                None => None,
            };
            let mut error: Option<std::io::Error> = None;
            let mut sink = |r: &TickRecord| {
                if let Some(w) = writer.as_mut() {
                    if let Err(e) = serde_json::to_writer(&mut *w, r).map_err(std::io::Error::from).and_then(|_| w.write_all(b"\n")) {
                        error.get_or_insert(e);
                    }
                }
            };
            let result = run_episode(s, constant_from_config(s), run_seed(seed, &s.base_name, run), Some(&mut sink))
                .map_err(anyhow::Error::msg)?;
            if let Some(e) = error {
                return Err(e).context("writing the trace");
            }
            if let Some(mut w) = writer {
                w.flush().context("writing the trace")?;
            }
            println!("{}", serde_json::to_string_pretty(&result)?);
        }
        Command::Suites => {
            for (name, _) in BUILTIN_SUITES {
                let s = Suite::builtin(name)?;
                println!("{name}: {}", s.description);
                for sc in &s.scenarios {
                    println!("  {} ({} runs)", sc.name, sc.runs);
                }
            }
        }
    }
    Ok(())
}
