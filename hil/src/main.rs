//! `boatland-sim`: the simulator's command line. Subcommands: `eval` (run a scenario suite in
//! simulated time and report the paper's figures), `episode` (fly one episode and trace it),
//! `suites` (list the built-in suites and their scenarios), `autopilot` (the mock PX4 autopilot:
//! the world in real time behind MAVLink), `bridge` (a virtual boat under a real SITL, between
//! it and the daemon), `demo` (the mock and the daemon as real processes: one landing on the
//! moving boat, through the daemon's control socket).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context};
use boatland_hil::episode::{run_episode, run_seed, TickRecord};
use boatland_hil::eval::{evaluate, schedule_of, table, EvalOptions};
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

/// Which schedule every controller scenario flies instead of its own.
#[derive(Args)]
struct ScheduleArg {
    /// Constant gains for every scenario: `paper` (Kp 1.565 Ki 0.121 Kd 0.245, beta 2.15 s) or
    /// `tuned-px4` (Kp 2.0 Ki 1.0 Kd 0.6, the config's default) or `tuned-sim` (Kp 3.5 Ki 4.0
    /// Kd 0.6, version 1's, for comparison).
    #[arg(long, value_parser = ["paper", "tuned-px4", "tuned-sim"], conflicts_with = "gains_file")]
    gains: Option<String>,
    /// A trained gains file for every scenario (its network and its descent alpha).
    #[arg(long)]
    gains_file: Option<PathBuf>,
}

impl ScheduleArg {
    fn apply(&self, suite: &mut Suite) -> anyhow::Result<()> {
        use boatland::control::Gains;
        use boatland_hil::scenario::ScheduleOverride;
        let o = match (&self.gains, &self.gains_file) {
            (Some(name), _) => ScheduleOverride::Constant(match name.as_str() {
                "paper" => Gains::paper(),
                "tuned-sim" => Gains::tuned_sim(),
                _ => Gains::tuned_px4(),
            }),
            (None, Some(path)) => ScheduleOverride::File(path.clone(), std::sync::Arc::new(boatland::gains::GainsFile::load(path)?)),
            (None, None) => return Ok(()),
        };
        suite.override_schedule(&o);
        Ok(())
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
        #[command(flatten)]
        schedule: ScheduleArg,
        /// The camera: `geometric` (projected corners with noise, the default) or `render`
        /// (rendered frames through the daemon's AprilTag detector, in-process).
        #[arg(long, default_value = "geometric")]
        camera: String,
        /// Render settings for `--camera render` (a TOML file of `RenderConfig` keys).
        #[arg(long)]
        render_config: Option<PathBuf>,
        /// libapriltag's quad decimation for `--camera render` (1 = full resolution; the
        /// daemon's default is 1.5).
        #[arg(long, default_value_t = 1.0)]
        decimation: f32,
        /// Only the scenarios whose name contains this (e.g. `/dual`).
        #[arg(long)]
        only: Option<String>,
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
    /// Train the gain schedule (the paper's NN-PSO): PSO for the descent and at 25 grid points
    /// of (height, boat speed), then the neural network over them; writes the gains file.
    ///
    /// Prints the campaign's wall time and episodes per second. The same seed gives the same
    /// weights, whatever the thread count.
    Train {
        /// Seed of the whole campaign.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Where to write the gains file.
        #[arg(long, default_value = "config/gains/trained.toml")]
        out: PathBuf,
        /// Also draw the PNG plots (Fig. 4, Table I, the network's surfaces) into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
        /// A smoke-test campaign (2 x 2 grid, 4 iterations, one episode per cost): seconds.
        #[arg(long)]
        quick: bool,
        /// Episodes averaged per cost evaluation of a tracking cell (default 2, quick 1; the
        /// descent's PSO averages 8, quick 1).
        #[arg(long)]
        episodes: Option<u32>,
        /// PSO iterations (default 100, quick 4).
        #[arg(long)]
        iterations: Option<usize>,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Cost every episode with the paper's unweighted eq. 3 instead of our weights (the
        /// landing error in cm for the descent, in mm for tracking, the rate sums per second).
        #[arg(long)]
        paper_cost: bool,
    },
    /// List the built-in suites and their scenarios.
    Suites,
    /// Render a still of the board (PGM) and its true pose (JSON) at a height and tilt.
    ///
    /// Writes DIR/NAME.pgm and DIR/NAME.json (true board pose in the camera frame, range, the
    /// camera model, the board, the render settings, each tag's true corners in pixels).
    Render(RenderArgs),
    /// The mock PX4 autopilot: the world in real time behind a MAVLink 2 endpoint.
    ///
    /// Prints `listening ADDRESS` once the endpoint is open, then (with --stats-every) one JSON
    /// summary line per period, and a last one at exit (SIGINT, SIGTERM or --duration).
    Autopilot(AutopilotArgs),
    /// A virtual boat under a real SITL: forwards every datagram between the SITL and the
    /// daemon untouched, moves a virtual deck with the scenario's boat and waves over the
    /// SITL's ground, and gives the daemon that deck's camera from the SITL's own pose
    /// (rendered frames over the frame stream, or LANDING_TARGET).
    ///
    /// Prints `frames ADDRESS` (with the frame stream), `daemon ADDRESS`, `sitl ADDRESS` once
    /// bound; `pose-source SOURCE: WHY` once decided; the touchdown report (with --json, also as
    /// one JSON line); with --stats-every a JSON summary per period, and a last one at exit.
    Bridge(BridgeArgs),
    /// The fault matrix (issue 12): the demo's landing once per cell and seed with one fault
    /// (loss, latency, frame drops, occlusion, gusts, link cuts, a dead camera, the daemon
    /// SIGKILLed or SIGSTOPped in Land, forged heartbeat / target / command / on-ground from
    /// another port); each run landed, safe (holding in the air) or unsafe; prints the table.
    /// Exits 1 if any run was unsafe. The cells run one after another, in real time.
    Faults {
        /// Only the cells whose name contains this.
        #[arg(long)]
        only: Option<String>,
        /// The quick cells only (those `make test` flies).
        #[arg(long)]
        quick: bool,
        /// Seeds, comma-separated.
        #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Also write every run as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// The daemon binary (default: `boatland` next to this executable).
        #[arg(long)]
        boatland: Option<PathBuf>,
        /// Keep every flight's files (daemon log, controller.csv, tlog, mock.jsonl) in this new
        /// directory, one subdirectory CELL-sSEED per flight.
        #[arg(long)]
        keep: Option<PathBuf>,
    },
    /// The whole system: the mock autopilot and the daemon as real processes on loopback UDP;
    /// arms, takes off from the moving deck, triggers the landing over the control socket and
    /// prints the touchdown report.
    Demo {
        /// Print the report as one JSON object on the last line.
        #[arg(long)]
        json: bool,
        /// A built-in suite to take the scenario from (default: the mock's built-in scenario).
        #[arg(long, requires = "scenario")]
        suite: Option<String>,
        /// The scenario (default `deck-linear-1.0`: on the deck of a boat going north at 1 m/s;
        /// `deck-static`: the same boat not moving; others need --suite).
        #[arg(long)]
        scenario: Option<String>,
        /// Seed of the mock's world.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 120.0)]
        timeout: f64,
        /// The daemon binary (default: `boatland` next to this executable).
        #[arg(long)]
        boatland: Option<PathBuf>,
        /// Keep the flight's files in this new directory (the daemon's config, log, .tlog and
        /// controller.csv; the mock's log and summary lines, mock.jsonl) instead of a temporary
        /// directory removed at the end.
        #[arg(long)]
        keep: Option<PathBuf>,
        /// The daemon's target: `camera` (the mock renders frames and serves them over TCP, the
        /// daemon detects the tags) or `landing-target` (the mock's LANDING_TARGET messages).
        #[arg(long, default_value = "camera")]
        target: boatland_hil::demo::TargetPath,
        /// Fly with MAVLink 2 signing: a new key for the mock and the daemon; the mock rejects
        /// whatever is not signed with it.
        #[arg(long)]
        signing: bool,
    },
}

#[derive(Args)]
struct RenderArgs {
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// File stem of the outputs.
    #[arg(long, default_value = "frame")]
    name: String,
    /// Camera height above the board, m (0.1..=50).
    #[arg(long, default_value_t = 1.0)]
    height: f64,
    /// Camera tilt, deg (-60..=60).
    #[arg(long, default_value_t = 0.0)]
    tilt: f64,
    /// Board yaw about its normal, deg.
    #[arg(long, default_value_t = 0.0)]
    yaw: f64,
    /// Board origin offset in the camera frame, x (right) and y (down), m.
    #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true, default_values_t = [0.0, 0.0])]
    offset: Vec<f64>,
    /// Motion blur: the camera moves this far during the exposure, m.
    #[arg(long, default_value_t = 0.0)]
    blur: f64,
    /// Time of the still, s (water and exposure drift).
    #[arg(long, default_value_t = 0.0)]
    time: f64,
    /// The board: dual (default) or single.
    #[arg(long, default_value = "dual")]
    marker: String,
    /// Render settings (a TOML file of `RenderConfig` keys: glare, noise, exposure,
    /// chessboard, ...).
    #[arg(long)]
    render_config: Option<PathBuf>,
    /// Seed of the noise and textures (and of the scenario's world, as `episode --seed`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Render a scenario's world instead: the drone where the scenario starts, hovering with
    /// the boat for --time seconds (needs --scenario; the geometry flags are ignored).
    #[arg(long, requires = "scenario")]
    suite: Option<String>,
    /// The scenario (with --suite).
    #[arg(long, requires = "suite")]
    scenario: Option<String>,
}

#[derive(Args)]
struct BridgeArgs {
    /// The SITL's side: udpin:HOST:PORT (listen as a companion: PX4 SITL's onboard link sends
    /// from 14580 to 14540) or udpout:HOST:PORT (e.g. the mock's udpin port).
    #[arg(long, default_value = "udpin:0.0.0.0:14540")]
    sitl: String,
    /// The daemon's side: udpin:HOST:PORT (the daemon's [link] address = "udpout:127.0.0.1:14541")
    /// or udpout:HOST:PORT (a daemon that listens).
    #[arg(long, default_value = "udpin:127.0.0.1:14541")]
    daemon: String,
    /// A built-in suite to take the scenario from.
    #[arg(long, conflicts_with = "suite_file")]
    suite: Option<String>,
    /// A suite from a TOML file instead.
    #[arg(long)]
    suite_file: Option<PathBuf>,
    /// The boat: a built-in scenario (deck-linear-1.0, the default: a boat going north at
    /// 1 m/s; deck-static), SUITE/NAME (e.g. paper-table/linear-0.2/dual), or NAME with --suite.
    #[arg(long, default_value = "deck-linear-1.0")]
    scenario: String,
    /// Seed of the world (waves, start jitter, camera noise and drops; as `autopilot --seed`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The daemon's camera: `frames` (rendered frames over the frame stream, as the mock's
    /// --frames) or `landing-target` (LANDING_TARGET messages injected towards the daemon).
    #[arg(long, default_value = "frames", value_parser = ["frames", "landing-target"])]
    camera: String,
    /// Where to serve the frame stream (config/sitl-camera.toml's stream_address).
    #[arg(long, default_value = "tcp:127.0.0.1:5600")]
    frames: String,
    /// The renderer's settings (a TOML file of `RenderConfig` keys).
    #[arg(long)]
    render_config: Option<PathBuf>,
    /// Camera latency, ms (default: the scenario's camera, >= 40).
    #[arg(long)]
    frame_latency_ms: Option<f64>,
    /// Camera drop probability (default: the scenario's camera, >= 0.02).
    #[arg(long)]
    frame_drop: Option<f64>,
    /// The pose source: `auto` (ground truth if the SITL offers HIL_STATE_QUATERNION, else the
    /// estimate) or `estimate` (LOCAL_POSITION_NED + ATTITUDE; no request sent).
    #[arg(long, default_value = "auto", value_parser = ["auto", "estimate"])]
    pose: String,
    /// When the boat starts to move: `offboard` (default: once the autopilot's heartbeat shows
    /// OFFBOARD, i.e. when the landing mission starts over the still deck, as the paper's
    /// Table II flights begin hovering over the boat) or `liftoff` (at the take-off: the boat
    /// drives away while the drone climbs, and must be searched for).
    #[arg(long, default_value = "offboard", value_parser = ["offboard", "liftoff"])]
    boat_starts: String,
    /// How long to wait for ground truth after the SITL's first datagram, s.
    #[arg(long, default_value_t = 3.0)]
    truth_wait: f64,
    /// The bridge's own system and component ids (its SET_MESSAGE_INTERVAL request; the acks to
    /// them are swallowed).
    #[arg(long, default_value_t = 1)]
    system_id: u8,
    #[arg(long, default_value_t = 100)]
    component_id: u8,
    /// Component id of the injected LANDING_TARGET and BOATLAND_TOUCHDOWN (100:
    /// MAV_COMP_ID_CAMERA); their system id is the autopilot's.
    #[arg(long, default_value_t = 100)]
    target_component: u8,
    /// Print the touchdown report also as one JSON line.
    #[arg(long)]
    json: bool,
    /// Print a JSON summary line every this many seconds.
    #[arg(long)]
    stats_every: Option<f64>,
    /// Exit after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
}

/// The bridge's scenario: --suite/--suite-file NAME, SUITE/NAME, or a built-in scenario.
/// Resolves on Ctrl-C or SIGTERM (the bridge's and the mock's shutdown).
async fn interrupted() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending::<()>().await } } => {}
    }
}

/// `--frame-latency-ms` and `--frame-drop`, checked: (latency s, drop probability).
fn frame_faults(latency_ms: Option<f64>, drop: Option<f64>) -> anyhow::Result<(Option<f64>, Option<f64>)> {
    if let Some(ms) = latency_ms {
        if !(ms.is_finite() && (0.0..=10_000.0).contains(&ms)) {
            bail!("--frame-latency-ms {ms}: within 0..=10000");
        }
    }
    if let Some(p) = drop {
        if !(0.0..=1.0).contains(&p) {
            bail!("--frame-drop {p}: a probability within 0..=1");
        }
    }
    Ok((latency_ms.map(|ms| ms / 1000.0), drop))
}

fn bridge_scenario(a: &BridgeArgs) -> anyhow::Result<boatland_hil::scenario::Scenario> {
    use boatland_hil::demo::scenario_for;
    if a.suite.is_some() || a.suite_file.is_some() {
        return scenario_for(a.suite.as_deref(), a.suite_file.as_deref(), Some(&a.scenario));
    }
    if boatland_hil::autopilot::builtin_scenario(&a.scenario).is_some() {
        return scenario_for(None, None, Some(&a.scenario));
    }
    match a.scenario.split_once('/') {
        Some((suite, name)) if BUILTIN_SUITES.iter().any(|(n, _)| *n == suite) => scenario_for(Some(suite), None, Some(name)),
        _ => bail!(
            "--scenario {}: a built-in scenario ({}), SUITE/NAME with a built-in suite, or NAME with --suite/--suite-file",
            a.scenario,
            boatland_hil::autopilot::BUILTIN_SCENARIOS.join(", ")
        ),
    }
}

fn bridge(a: BridgeArgs) -> anyhow::Result<()> {
    use boatland_hil::bridge::{self as br, BoatStart, BridgeOptions, CameraOutput, Event, PoseChoice};
    let sitl: boatland::link::Address = a.sitl.parse().context("--sitl")?;
    let daemon: boatland::link::Address = a.daemon.parse().context("--daemon")?;
    let scenario = bridge_scenario(&a)?;
    let camera = if a.camera == "frames" {
        let render = load_render_config(a.render_config.as_deref())?;
        CameraOutput::Frames(boatland_hil::autopilot::frames::FrameStreamOptions::bind(&a.frames, render).with_context(|| format!("--frames {}", a.frames))?)
    } else {
        CameraOutput::LandingTarget
    };
    let mut opts = BridgeOptions::new(sitl, daemon, scenario, camera);
    opts.seed = run_seed(a.seed, &opts.scenario.base_name, 0);
    opts.pose = if a.pose == "estimate" { PoseChoice::Estimate } else { PoseChoice::Auto };
    opts.boat_starts = if a.boat_starts == "liftoff" { BoatStart::Liftoff } else { BoatStart::Offboard };
    (opts.system_id, opts.component_id, opts.target_component) = (a.system_id, a.component_id, a.target_component);
    let positive = |name: &str, v: f64| -> anyhow::Result<f64> {
        if v.is_finite() && v >= 0.0 { Ok(v) } else { bail!("{name} {v}: a finite number of seconds >= 0") }
    };
    opts.truth_wait_s = positive("--truth-wait", a.truth_wait)?;
    (opts.latency_s, opts.drop_probability) = frame_faults(a.frame_latency_ms, a.frame_drop)?;
    opts.stats_every = a.stats_every.map(|d| positive("--stats-every", d)).transpose()?.map(std::time::Duration::from_secs_f64);
    opts.duration = a.duration.map(|d| positive("--duration", d)).transpose()?.map(std::time::Duration::from_secs_f64);
    let json = a.json;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the runtime")?;
    let summary = rt.block_on(async move {
        let shutdown = interrupted();
        br::run(opts, shutdown, |e| {
            match e {
                Event::Ready { sitl, daemon, frames } => {
                    if let Some(f) = frames {
                        println!("frames {f}");
                    }
                    println!("daemon {daemon}");
                    println!("sitl {sitl}");
                }
                Event::PoseSource { source, reason } => println!("pose-source {}: {reason}", source.describe()),
                Event::Touchdown(r) => {
                    println!("{}", r.text());
                    if json {
                        println!("{}", serde_json::to_string(&r).unwrap_or_default());
                    }
                }
                Event::Stats(s) => println!("{}", serde_json::to_string(&s).unwrap_or_default()),
                Event::Warning(w) => eprintln!("boatland-sim bridge: {w}"),
            }
            let _ = std::io::stdout().flush();
        })
        .await
    })?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

#[derive(Args)]
struct AutopilotArgs {
    /// Where to talk MAVLink: udpin:HOST:PORT (listen, as PX4 SITL's companion port 14540),
    /// udpout:HOST:PORT, or serial:DEVICE:BAUD.
    #[arg(long)]
    listen: String,
    /// A built-in suite to take the scenario from (default: the built-in scenario
    /// `deck-linear-1.0`: on the deck of a boat going 1 m/s).
    #[arg(long, conflicts_with = "suite_file", requires = "scenario")]
    suite: Option<String>,
    /// A suite from a TOML file instead.
    #[arg(long, requires = "scenario")]
    suite_file: Option<PathBuf>,
    /// The scenario's name as `suites` lists it.
    #[arg(long)]
    scenario: Option<String>,
    /// Seed of the world (as `episode --seed`, run 0).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Physics rate, Hz (200..=2000).
    #[arg(long, default_value_t = 250.0)]
    physics_hz: f64,
    /// COM_OF_LOSS_T: seconds without setpoints before the offboard-loss failsafe.
    #[arg(long, default_value_t = 1.0)]
    offboard_loss_timeout: f64,
    /// COM_OBL_RC_ACT with no RC: what the failsafe switches to.
    #[arg(long, value_enum, default_value = "rtl")]
    offboard_loss_action: boatland_hil::autopilot::px4::LossAction,
    /// COM_DISARM_LAND: seconds on the ground before the auto-disarm after a landing.
    #[arg(long, default_value_t = 2.0)]
    disarm_land: f64,
    /// COM_DISARM_PRFLT: seconds armed without a take-off before the auto-disarm.
    #[arg(long, default_value_t = 10.0)]
    disarm_preflight: f64,
    /// Arming refused (not ready) for this long after boot.
    #[arg(long, default_value_t = 0.0)]
    prearm_delay: f64,
    /// Altitude above mean sea level of the boot position (home), m: NAV_TAKEOFF's param7 and
    /// GLOBAL_POSITION_INT.alt are on it (PX4 SIH: about 489).
    #[arg(long, default_value_t = 489.0)]
    home_amsl_m: f64,
    /// The boot clock's rate error, e.g. -0.006 (0.6 % slow, the default world's); default: the
    /// scenario's `telemetry.boot_clock_rate_error`.
    #[arg(long)]
    clock_rate_error: Option<f64>,
    /// Fault injection: probability of dropping each incoming datagram / read.
    #[arg(long, default_value_t = 0.0)]
    drop_rx: f64,
    /// Fault injection: probability of dropping each outgoing frame.
    #[arg(long, default_value_t = 0.0)]
    drop_tx: f64,
    /// Fault injection: added one-way latency, both directions, ms.
    #[arg(long, default_value_t = 0.0)]
    latency_ms: f64,
    /// Exit after this many seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// Print a JSON summary line every this many seconds.
    #[arg(long)]
    stats_every: Option<f64>,
    /// Serve rendered camera frames (FrameHeader + GRAY8) over TCP: tcp:HOST:PORT, e.g.
    /// tcp:127.0.0.1:5600. Prints `frames ADDRESS` once bound.
    #[arg(long)]
    frames: Option<String>,
    /// The renderer's settings for the frame stream (a TOML file of `RenderConfig` keys).
    #[arg(long, requires = "frames")]
    render_config: Option<PathBuf>,
    /// Frame stream latency, ms (default: the world's camera latency).
    #[arg(long, requires = "frames")]
    frame_latency_ms: Option<f64>,
    /// Frame stream drop probability (default: the world's camera drop probability).
    #[arg(long, requires = "frames")]
    frame_drop: Option<f64>,
    /// Gusts up to this strength instead of the scenario's (the gust σ scaled with it, as the
    /// floor's 0.8 m/s for 2 m/s), m/s, 0..=20.
    #[arg(long)]
    gust_max_mps: Option<f64>,
    /// Inject a fault once, mid-landing: when the vehicle, in OFFBOARD, first comes down to
    /// --fault-at-height above the deck, for --fault-s seconds (`boatland-sim faults` uses it).
    #[arg(long, value_enum)]
    fault: Option<boatland_hil::autopilot::FaultKind>,
    /// ... the height above the deck that starts it, m.
    #[arg(long, default_value_t = 2.0, requires = "fault")]
    fault_at_height: f64,
    /// ... how long it lasts, s.
    #[arg(long, default_value_t = 5.0, requires = "fault")]
    fault_s: f64,
    /// MAVLink 2 signing with the key in this file (64 hex digits, mode 0600, as `boatland
    /// keygen` writes it), as PX4 with that key provisioned: signs everything it sends and
    /// rejects unsigned or wrongly signed frames (but RADIO_STATUS).
    #[arg(long)]
    signing_key: Option<PathBuf>,
}

fn autopilot(a: AutopilotArgs) -> anyhow::Result<()> {
    use boatland_hil::autopilot::{self as ap, endpoint::Faults, AutopilotOptions};
    let address: boatland::link::Address = a.listen.parse()?;
    let mut opts = AutopilotOptions::new(address);
    if let Some(name) = &a.scenario {
        let suite = match (&a.suite, &a.suite_file) {
            (_, Some(f)) => Suite::load(f)?,
            (Some(n), None) => Suite::builtin(n)?,
            (None, None) if ap::builtin_scenario(name).is_some() => Suite {
                name: "builtin".into(),
                description: String::new(),
                report_max_speed: false,
                scenarios: ap::builtin_scenario(name).into_iter().collect(),
            },
            (None, None) => bail!(
                "--scenario {name} needs --suite NAME or --suite-file PATH (built in without a suite: {})",
                ap::BUILTIN_SCENARIOS.join(", ")
            ),
        };
        let Some(index) = suite.scenarios.iter().position(|s| &s.name == name) else {
            let names: Vec<_> = suite.scenarios.iter().map(|s| s.name.as_str()).collect();
            bail!("suite {} has no scenario '{name}' (it has: {})", suite.name, names.join(", "));
        };
        opts.scenario = suite.scenarios[index].clone();
        opts.seed = run_seed(a.seed, &opts.scenario.base_name, 0);
    } else {
        opts.seed = a.seed;
    }
    for (name, p) in [("--drop-rx", a.drop_rx), ("--drop-tx", a.drop_tx)] {
        if !(0.0..=1.0).contains(&p) {
            bail!("{name} {p}: a probability within 0..=1");
        }
    }
    if !(a.latency_ms.is_finite() && (0.0..=10_000.0).contains(&a.latency_ms)) {
        bail!("--latency-ms {}: within 0..=10000", a.latency_ms);
    }
    let positive = |name: &str, v: f64| -> anyhow::Result<f64> {
        if v.is_finite() && v >= 0.0 { Ok(v) } else { bail!("{name} {v}: a finite number of seconds >= 0") }
    };
    opts.physics_rate_hz = a.physics_hz;
    opts.px4.offboard_loss_timeout_s = positive("--offboard-loss-timeout", a.offboard_loss_timeout)?;
    opts.px4.offboard_loss_action = a.offboard_loss_action;
    opts.px4.disarm_land_s = positive("--disarm-land", a.disarm_land)?;
    opts.px4.disarm_preflight_s = positive("--disarm-preflight", a.disarm_preflight)?;
    opts.px4.prearm_delay_s = positive("--prearm-delay", a.prearm_delay)?;
    if !(a.home_amsl_m.is_finite() && (-500.0..=9000.0).contains(&a.home_amsl_m)) {
        bail!("--home-amsl-m {}: within -500..=9000", a.home_amsl_m);
    }
    opts.px4.home_amsl_m = a.home_amsl_m;
    if let Some(e) = a.clock_rate_error {
        if !(e.is_finite() && (-0.05..=0.05).contains(&e)) {
            bail!("--clock-rate-error {e}: within -0.05..=0.05");
        }
        opts.scenario.world.telemetry.boot_clock_rate_error = e;
    }
    opts.faults = Faults { drop_rx: a.drop_rx, drop_tx: a.drop_tx, latency_s: a.latency_ms / 1000.0 };
    if let Some(g) = a.gust_max_mps {
        if !(g.is_finite() && (0.0..=20.0).contains(&g)) {
            bail!("--gust-max-mps {g}: within 0..=20");
        }
        let w = &mut opts.scenario.world.wind;
        w.gust_sigma_mps = if w.gust_max_mps > 0.0 { w.gust_sigma_mps * g / w.gust_max_mps } else { 0.4 * g };
        w.gust_max_mps = g;
    }
    if let Some(kind) = a.fault {
        if !(a.fault_at_height.is_finite() && (0.1..=50.0).contains(&a.fault_at_height)) {
            bail!("--fault-at-height {}: metres within 0.1..=50", a.fault_at_height);
        }
        opts.fault = Some(boatland_hil::autopilot::TriggeredFault { kind, at_height_m: a.fault_at_height, duration_s: positive("--fault-s", a.fault_s)? });
    }
    if let Some(path) = &a.signing_key {
        opts.signing = Some(boatland::link::SigningKey::load(path).with_context(|| "--signing-key")?);
    }
    opts.duration = a.duration.map(|d| positive("--duration", d)).transpose()?.map(std::time::Duration::from_secs_f64);
    opts.stats_every = a.stats_every.map(|d| positive("--stats-every", d)).transpose()?.map(std::time::Duration::from_secs_f64);
    if let Some(f) = &a.frames {
        let render = load_render_config(a.render_config.as_deref())?;
        let mut fo = boatland_hil::autopilot::frames::FrameStreamOptions::bind(f, render).with_context(|| format!("--frames {f}"))?;
        let (latency_s, drop) = frame_faults(a.frame_latency_ms, a.frame_drop)?;
        fo.latency_s = latency_s.or(fo.latency_s);
        fo.drop_probability = drop.or(fo.drop_probability);
        println!("frames {}", fo.listener.local_addr()?);
        opts.frames = Some(fo);
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the runtime")?;
    let shown = opts.address.to_string();
    let summary = rt.block_on(async move {
        let shutdown = interrupted();
        ap::run(opts, shutdown, |local| {
            match local {
                Some(a) => println!("listening {a}"),
                None => println!("listening {shown}"),
            }
            let _ = std::io::stdout().flush();
        })
        .await
    })?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// `git describe --always --dirty` of the source tree this binary was run from, or "unknown".
fn code_revision() -> String {
    std::process::Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// Now as RFC 3339 UTC (seconds), from the system clock (the civil-from-days algorithm).
fn utc_now() -> String {
    let (y, m, d, h, mi, s) = boatland::clock::utc_civil(std::time::SystemTime::now());
    format!("{y:04}-{m:02}-{d:02}T{h:02}:{mi:02}:{s:02}Z")
}

fn train(
    seed: u64,
    out: PathBuf,
    plots: Option<PathBuf>,
    quick: bool,
    episodes: Option<u32>,
    iterations: Option<usize>,
    threads: Option<usize>,
    paper_cost: bool,
) -> anyhow::Result<()> {
    use boatland_hil::train::campaign::{self, CampaignConfig};
    use std::io::IsTerminal;
    if let Some(n) = threads {
        rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("starting the thread pool")?;
    }
    let mut cfg = if quick { CampaignConfig::quick(seed) } else { CampaignConfig::full(seed) };
    if let Some(k) = episodes {
        if !(1..=100).contains(&k) {
            bail!("--episodes {k}: within 1..=100");
        }
        cfg.episodes_per_cost = k;
    }
    if let Some(n) = iterations {
        if !(1..=10_000).contains(&n) {
            bail!("--iterations {n}: within 1..=10000");
        }
        cfg.iterations = n;
    }
    if paper_cost {
        cfg.cost = boatland_hil::train::cost::CostWeights::paper();
        cfg.tracking_cost = boatland_hil::train::cost::CostWeights::paper();
    }
    let total = cfg.total_episodes();
    let bar = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let result = campaign::run(&cfg, &|n| bar.inc(n)).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let argv: Vec<String> = std::env::args().collect();
    let command = format!("boatland-sim {}", argv.iter().skip(1).cloned().collect::<Vec<_>>().join(" "));
    let file = result.gains_file(utc_now(), code_revision(), command);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = format!(
        "# The trained gain schedule (NN-PSO). Written by `boatland-sim train`; reproduce with the\n# command in provenance.command (same seed: bit-identical [network] and [descent]).\n{}",
        file.to_toml_string()?
    );
    std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "campaign (seed {seed}{}): {} episodes in {wall:.1} s wall ({:.0} episodes/s, {} threads)",
        if quick { ", quick" } else { "" },
        result.episodes,
        result.episodes as f64 / wall,
        rayon::current_num_threads()
    );
    let d = &result.descent;
    println!("descent: Kp {:.3} Ki {:.3} Kd {:.3} alpha {:.3}, cost {:.3}", d.best[0], d.best[1], d.best[2], d.best[3], d.best_cost);
    println!("{:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8}", "h m", "v m/s", "Kp", "Ki", "Kd", "beta s", "cost");
    for c in &result.cells {
        let b = &c.pso.best;
        println!("{:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>8.3}", c.height_m, c.boat_speed_mps, b[0], b[1], b[2], b[3], c.pso.best_cost);
    }
    let r = result.fit_rms;
    println!("network fit RMS at the grid: Kp {:.4} Ki {:.4} Kd {:.4} beta {:.4}", r[0], r[1], r[2], r[3]);
    println!("wrote {}", out.display());
    if let Some(dir) = plots {
        for f in boatland_hil::train::plots::write_all(&dir, &result).map_err(anyhow::Error::msg)? {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// A `RenderConfig` from a TOML file, or the defaults.
fn load_render_config(path: Option<&std::path::Path>) -> anyhow::Result<boatland_hil::render::RenderConfig> {
    let Some(p) = path else { return Ok(Default::default()) };
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let c: boatland_hil::render::RenderConfig = toml::from_str(&text).with_context(|| format!("{}", p.display()))?;
    c.validate().map_err(anyhow::Error::msg).with_context(|| format!("{}", p.display()))?;
    Ok(c)
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Eval { suite, seed, runs, json, threads, schedule, camera, render_config, decimation, only } => {
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new().num_threads(n).build_global().context("starting the thread pool")?;
            }
            let mut suite = suite.load()?;
            if let Some(o) = &only {
                suite.scenarios.retain(|s| s.name.contains(o.as_str()));
                if suite.scenarios.is_empty() {
                    bail!("--only {o}: no scenario of {} matches", suite.name);
                }
            }
            let camera = match camera.as_str() {
                "geometric" => {
                    if render_config.is_some() {
                        bail!("--render-config needs --camera render");
                    }
                    boatland_hil::episode::CameraMode::Geometric
                }
                "render" => {
                    let detector = boatland::vision::detect::DetectorConfig { decimation, ..Default::default() };
                    detector.validate().map_err(|(k, e)| anyhow::anyhow!("--decimation: {k}: {e}"))?;
                    boatland_hil::episode::CameraMode::Render { render: load_render_config(render_config.as_deref())?, detector }
                }
                c => bail!("--camera {c}: geometric or render"),
            };
            schedule.apply(&mut suite)?;
            let started = std::time::Instant::now();
            let reports = evaluate(&suite, EvalOptions { seed, runs, camera }, &schedule_of).map_err(anyhow::Error::msg)?;
            let episodes: usize = reports.iter().map(|r| r.episodes.len()).sum();
            let wall = started.elapsed().as_secs_f64();
            println!("suite {} (seed {seed}): {}", suite.name, suite.description);
            print!("{}", table(&reports));
            println!("{episodes} episodes in {wall:.2} s wall ({} episodes/s)", fmt_rate(episodes as f64 / wall));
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
            let result = run_episode(s, schedule_of(s), run_seed(seed, &s.base_name, run), Some(&mut sink))
                .map_err(anyhow::Error::msg)?;
            if let Some(e) = error {
                return Err(e).context("writing the trace");
            }
            if let Some(mut w) = writer {
                w.flush().context("writing the trace")?;
            }
            println!("{}", serde_json::to_string_pretty(&result)?);
        }
        Command::Autopilot(a) => autopilot(a)?,
        Command::Bridge(a) => bridge(a)?,
        Command::Faults { only, quick, seeds, json, boatland, keep } => {
            use boatland_hil::faults;
            let cells: Vec<_> = faults::cells().into_iter().filter(|c| only.as_ref().is_none_or(|o| c.name.contains(o.as_str())) && (!quick || c.quick)).collect();
            if cells.is_empty() {
                bail!("no cell matches (cells: {})", faults::cells().iter().map(|c| c.name).collect::<Vec<_>>().join(", "));
            }
            let mut runs = Vec::new();
            for c in &cells {
                for &seed in &seeds {
                    let dir = keep.as_ref().map(|k| k.join(format!("{}-s{seed}", c.name)));
                    let r = faults::run_cell_or_not_flown(c, seed, boatland.clone(), dir);
                    eprintln!("{} seed {seed}: {:?} — {}", c.name, r.verdict, r.detail);
                    runs.push(r);
                }
            }
            print!("{}", faults::table(&runs));
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&runs)?).with_context(|| format!("writing {}", p.display()))?;
            }
            if runs.iter().any(|r| matches!(r.verdict, faults::Verdict::Unsafe | faults::Verdict::NotFlown)) {
                std::process::exit(1);
            }
        }
        Command::Demo { json, suite, scenario, seed, timeout, boatland, keep, target, signing } => {
            if !(timeout.is_finite() && timeout > 0.0 && timeout <= 3600.0) {
                bail!("--timeout {timeout}: seconds within (0, 3600]");
            }
            let opts = boatland_hil::demo::DemoOptions {
                suite,
                scenario,
                seed,
                timeout: std::time::Duration::from_secs_f64(timeout),
                boatland,
                keep,
                target,
                signing,
                ..Default::default()
            };
            let report = boatland_hil::demo::run(&opts)?;
            print!("{}", report.text());
            if json {
                println!("{}", serde_json::to_string(&report)?);
            }
            if !report.success {
                std::process::exit(1);
            }
        }
        Command::Train { seed, out, plots, quick, episodes, iterations, threads, paper_cost } => train(seed, out, plots, quick, episodes, iterations, threads, paper_cost)?,
        Command::Render(a) => {
            use boatland_hil::render::shot;
            if !(0.1..=50.0).contains(&a.height) || !(-60.0..=60.0).contains(&a.tilt) || !(0.0..=1.0).contains(&a.blur) {
                bail!("--height within 0.1..=50 m, --tilt within ±60°, --blur within 0..=1 m");
            }
            let layout = match a.marker.as_str() {
                "dual" => boatland::vision::board::BoardLayout::dual(),
                "single" => boatland::vision::board::BoardLayout::single(),
                m => bail!("--marker {m}: dual or single"),
            };
            let cfg = load_render_config(a.render_config.as_deref())?;
            let spec = shot::ShotSpec {
                height_m: a.height,
                tilt_deg: a.tilt,
                yaw_deg: a.yaw,
                offset_m: [a.offset[0], a.offset[1]],
                blur_m: a.blur,
                time_s: a.time,
                seed: a.seed,
                ..Default::default()
            };
            let camera = boatland_hil::world::CameraConfig::default().model;
            let (img, truth) = match (&a.suite, &a.scenario) {
                (Some(su), Some(name)) => {
                    let suite = Suite::builtin(su)?;
                    let Some(sc) = suite.scenarios.iter().find(|s| &s.name == name) else {
                        bail!("suite {su} has no scenario '{name}'");
                    };
                    shot::render_scenario(sc, run_seed(a.seed, &sc.base_name, 0), a.time, &cfg).map_err(anyhow::Error::msg)?
                }
                _ => shot::render(&spec, &cfg, &camera, &layout).map_err(anyhow::Error::msg)?,
            };
            let (pgm, json) = shot::save(&a.out, &a.name, &img, &truth).with_context(|| format!("writing into {}", a.out.display()))?;
            let seen: Vec<String> = truth.tags.iter().map(|t| format!("tag {} {} ({:.0} px)", t.id, if t.in_view { "in view" } else { "cut" }, t.min_edge_px)).collect();
            println!("{} {} range {:.3} m; {}", pgm.display(), json.display(), truth.range_m, seen.join(", "));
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

/// A rate with enough digits to be read: whole numbers from 100 up, three significant digits
/// below (a rendered eval runs fewer than one episode per second).
fn fmt_rate(r: f64) -> String {
    if r >= 100.0 {
        format!("{r:.0}")
    } else {
        format!("{r:.3}").trim_end_matches('0').trim_end_matches('.').to_string()
    }
}
