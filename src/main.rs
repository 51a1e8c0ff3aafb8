//! `boatland`: the daemon (`run`) and its command-line client (`arm`, `disarm`, `takeoff`,
//! `land`, `abort`, `status`), plus `check-config` and `default-config`.
//!
//! The client talks to the daemon's control socket (line-delimited JSON, see
//! `boatland::daemon::socket`). Its socket is `--socket PATH`, or the `socket.path` of
//! `--config FILE`, or else `/run/boatland/boatland.sock` when that exists (the systemd unit's),
//! or else the embedded bench config's (`/tmp/boatland/boatland.sock`).
//!
//! Exit status: 0 done; 1 refused or failed (the daemon's or the autopilot's reason is printed);
//! 2 bad usage or bad config; 3 the daemon is not running or did not answer in time.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use boatland::config::ControllerConfig;
use boatland::daemon::{self, DaemonConfig};
use clap::{Args, Parser, Subcommand};
use serde_json::Value;

#[derive(Parser)]
#[command(name = "boatland", version, about = "Lands a multirotor on a moving boat over MAVLink")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon (what systemd starts). Without --config: the embedded bench config
    /// (config/sitl.toml: the mock autopilot on udp 127.0.0.1:14540).
    Run {
        /// The daemon config (TOML), e.g. /etc/boatland/boatland.toml.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Arm the vehicle.
    Arm(ClientArgs),
    /// Disarm the vehicle.
    Disarm(ClientArgs),
    /// Take off to --alt metres (default: the config's mission.takeoff_alt_m).
    Takeoff {
        /// Height above the take-off point, m (0.5..=100).
        #[arg(long)]
        alt: Option<f64>,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Start the landing mission (OFFBOARD, then Explore → Align → Land → disarm).
    Land(ClientArgs),
    /// Stop the landing mission; the vehicle holds (AUTO.LOITER).
    Abort(ClientArgs),
    /// Show phase, link, armed/mode, height, target, boat speed, gains.
    Status {
        /// Print the daemon's JSON reply as it is.
        #[arg(long)]
        json: bool,
        /// Keep printing, twice a second, until interrupted.
        #[arg(long)]
        watch: bool,
        #[command(flatten)]
        client: ClientArgs,
    },
    /// Validate a config file and print it with every default filled in. A daemon config by
    /// default; a bare controller config (sections control, descent, ...) is recognised as such.
    CheckConfig {
        /// The file to check.
        file: PathBuf,
        /// Check it as a controller config (the [controller] part of a daemon config).
        #[arg(long)]
        controller: bool,
    },
    /// Compute the camera's intrinsics and distortion from chessboard images (every .png, .jpg
    /// and .pgm in DIR, same size) with OpenCV, and write a ROS/OpenCV camera_info YAML (the
    /// daemon's `camera.calibration_file`).
    Calibrate {
        /// Directory of chessboard images.
        dir: PathBuf,
        /// Inner corners of the chessboard, COLSxROWS (a board of 10x7 squares has 9x6).
        #[arg(long, default_value = "9x6")]
        pattern: String,
        /// Side of one square, millimetres.
        #[arg(long, default_value_t = 25.0)]
        square_mm: f64,
        /// Fewest images in which the board must be found.
        #[arg(long, default_value_t = 5)]
        min_boards: usize,
        /// Where to write the file.
        #[arg(long, short, default_value = "camera.yaml")]
        output: PathBuf,
    },
    /// Write a new random MAVLink 2 signing key (32 bytes from the kernel's random source, as
    /// 64 hex digits) to FILE, readable by its owner only (0600); refuses to overwrite. The
    /// daemon's `link.signing_key_file`; the same key goes to the autopilot (README, "Signing").
    Keygen {
        /// The key file to create.
        file: PathBuf,
    },
    /// Give the autopilot the config's signing key (`link.signing_key_file`) with SETUP_SIGNING
    /// over the config's link, then check that it signs with it. Run it with the daemon
    /// stopped (it holds the link), the vehicle disarmed, once per key. PX4 1.17+ (see the
    /// README's "Signing": its docs also name USB as the link for it).
    SetupSigning {
        /// The daemon config (default: the embedded bench config, which has no key).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Give up after this many seconds without a heartbeat.
        #[arg(long, default_value_t = 10.0)]
        timeout: f64,
    },
    /// Print the embedded default daemon config with every default filled in.
    DefaultConfig {
        /// Print the controller's default config instead.
        #[arg(long)]
        controller: bool,
    },
}

#[derive(Args, Clone)]
struct ClientArgs {
    /// The daemon's control socket.
    #[arg(long, global = true)]
    socket: Option<PathBuf>,
    /// Take the socket path from this daemon config.
    #[arg(long, global = true, conflicts_with = "socket")]
    config: Option<PathBuf>,
    /// Give up after this many seconds without a reply.
    #[arg(long, default_value_t = 30.0)]
    timeout: f64,
}

/// The systemd unit's socket.
const SYSTEM_SOCKET: &str = "/run/boatland/boatland.sock";

/// An error with its exit status.
struct Failure {
    code: u8,
    message: String,
}

fn fail(code: u8, message: impl Into<String>) -> Failure {
    Failure { code, message: message.into() }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.command {
        Command::Run { config } => run_daemon(config),
        Command::CheckConfig { file, controller } => check_config(&file, controller),
        Command::Calibrate { dir, pattern, square_mm, min_boards, output } => calibrate(&dir, &pattern, square_mm, min_boards, &output),
        Command::DefaultConfig { controller } => {
            let text = if controller {
                toml::to_string_pretty(&ControllerConfig::default())
            } else {
                toml::to_string_pretty(&DaemonConfig::embedded())
            };
            match text {
                Ok(t) => {
                    print!("{t}");
                    Ok(())
                }
                Err(e) => Err(fail(1, format!("serialising the config: {e}"))),
            }
        }
        Command::Arm(c) => simple(&c, serde_json::json!({"cmd": "arm"})),
        Command::Disarm(c) => simple(&c, serde_json::json!({"cmd": "disarm"})),
        Command::Takeoff { alt, client } => {
            let mut req = serde_json::json!({"cmd": "takeoff"});
            if let Some(a) = alt {
                req["alt_m"] = serde_json::json!(a);
            }
            simple(&client, req)
        }
        Command::Land(c) => simple(&c, serde_json::json!({"cmd": "land"})),
        Command::Abort(c) => simple(&c, serde_json::json!({"cmd": "abort"})),
        Command::Status { json, watch, client } => status(&client, json, watch),
        Command::Keygen { file } => keygen(&file),
        Command::SetupSigning { config, timeout } => setup_signing(config.as_deref(), timeout),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("boatland: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

fn keygen(file: &Path) -> Result<(), Failure> {
    let key = boatland::link::SigningKey::generate().map_err(|e| fail(1, format!("reading /dev/urandom: {e}")))?;
    key.write_new(file).map_err(|e| fail(1, format!("creating {}: {e}", file.display())))?;
    println!("signing key written to {} (mode 0600)", file.display());
    Ok(())
}

fn setup_signing(config: Option<&Path>, timeout: f64) -> Result<(), Failure> {
    use boatland::link::dialect::SETUP_SIGNING_DATA;
    use boatland::link::{Link, LinkStatus, MavMessage};
    if !(timeout.is_finite() && timeout > 0.0 && timeout <= 600.0) {
        return Err(fail(2, format!("--timeout {timeout}: seconds within (0, 600]")));
    }
    let resolved = load_daemon_config(config)?;
    let Some(key) = resolved.signing.clone() else {
        return Err(fail(2, format!("{}: link.signing_key_file is not set (make a key with `boatland keygen FILE`)", resolved.source_name)));
    };
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(|e| fail(1, format!("starting the runtime: {e}")))?;
    let wait = Duration::from_secs_f64(timeout);
    rt.block_on(async move {
        // Unsigned first: an autopilot without a key (or with signing off) hears it.
        let mut plain = resolved.link_config();
        plain.signing = None;
        plain.streams = Vec::new();
        let (system, component) = (plain.target_system, plain.target_component);
        let address = plain.address.to_string();
        let heard = |link: &Link| {
            let mut state = link.state();
            async move {
                if state.wait_for(|s| s.link == LinkStatus::Up).await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        };
        let link = Link::connect(plain).await.map_err(|e| fail(1, format!("{address}: {e}")))?;
        tokio::time::timeout(wait, heard(&link))
            .await
            .map_err(|_| fail(1, format!("{address}: no heartbeat from the autopilot {system}/{component} in {timeout} s (is the daemon running? it holds the link)")))?;
        if link.state().borrow().armed == Some(true) {
            return Err(fail(1, "the vehicle is armed: autopilots refuse a signing change in flight; disarm first".to_string()));
        }
        let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            initial_timestamp: boatland::link::frame::signing_timestamp(std::time::SystemTime::now()),
            target_system: system,
            target_component: component,
            secret_key: key.secret,
        });
        for _ in 0..3 {
            link.send(&setup).await.map_err(|e| fail(1, format!("{address}: sending SETUP_SIGNING: {e}")))?;
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        drop(link);
        // Then signed only: the autopilot's heartbeat must now verify with the key.
        let mut signed = resolved.link_config();
        signed.streams = Vec::new();
        signed.signing = Some(boatland::link::SigningKey { allow_unsigned: false, ..key });
        let link = Link::connect(signed).await.map_err(|e| fail(1, format!("{address}: {e}")))?;
        match tokio::time::timeout(Duration::from_secs(5), heard(&link)).await {
            Ok(()) => {
                println!("the autopilot {system}/{component} on {address} now signs with the key of {}", resolved.source_name);
                Ok(())
            }
            Err(_) => {
                let s = link.stats();
                Err(fail(
                    1,
                    format!(
                        "SETUP_SIGNING sent to {system}/{component} on {address}, but no heartbeat signed with the key followed in 5 s ({} unsigned, {} badly signed frames rejected): \
                         the autopilot did not take it (PX4 needs 1.17 or later, and some versions take SETUP_SIGNING on a USB link only; see the README's \"Signing\")",
                        s.unsigned_rejected, s.bad_signature_rejected
                    ),
                ))
            }
        }
    })
}

fn calibrate(dir: &Path, pattern: &str, square_mm: f64, min_boards: usize, output: &Path) -> Result<(), Failure> {
    use boatland::vision::calib::{calibrate_directory, save_camera_info, ChessboardSpec};
    let (cols, rows) = pattern
        .split_once(['x', 'X'])
        .and_then(|(c, r)| Some((c.trim().parse::<u32>().ok()?, r.trim().parse::<u32>().ok()?)))
        .filter(|&(c, r)| (2..=50).contains(&c) && (2..=50).contains(&r))
        .ok_or_else(|| fail(2, format!("--pattern {pattern:?}: expected inner corners as COLSxROWS, e.g. 9x6 (2..=50 each)")))?;
    if !(square_mm.is_finite() && square_mm > 0.0) {
        return Err(fail(2, format!("--square-mm {square_mm}: must be a positive length")));
    }
    let spec = ChessboardSpec { inner_cols: cols, inner_rows: rows, square_m: square_mm / 1000.0, min_boards: min_boards.max(3) };
    let c = calibrate_directory(dir, &spec).map_err(|e| fail(1, e.to_string()))?;
    for f in &c.skipped {
        eprintln!("calibrate: no {cols}x{rows} chessboard found in {}", f.display());
    }
    let m = &c.camera;
    let comment = format!(
        "boatland calibrate {}: {} of {} images, {cols}x{rows} inner corners, {square_mm} mm squares, RMS reprojection {:.3} px",
        dir.display(),
        c.used.len(),
        c.used.len() + c.skipped.len(),
        c.rms_px
    );
    save_camera_info(output, m, &comment).map_err(|e| fail(1, e.to_string()))?;
    println!(
        "{}x{}  fx {:.2} fy {:.2}  cx {:.2} cy {:.2}  distortion {:?}\nRMS reprojection {:.3} px over {} images; written to {}",
        m.width_px,
        m.height_px,
        m.fx,
        m.fy,
        m.cx,
        m.cy,
        m.distortion,
        c.rms_px,
        c.used.len(),
        output.display()
    );
    Ok(())
}

fn load_daemon_config(path: Option<&Path>) -> Result<daemon::Resolved, Failure> {
    let (cfg, name) = match path {
        Some(p) => (DaemonConfig::load(p).map_err(|e| fail(2, e.to_string()))?, p.display().to_string()),
        None => (DaemonConfig::embedded(), daemon::config::EMBEDDED_NAME.to_string()),
    };
    cfg.resolve(&name).map_err(|e| fail(2, e.to_string()))
}

fn run_daemon(config: Option<PathBuf>) -> Result<(), Failure> {
    let resolved = load_daemon_config(config.as_deref())?;
    daemon::logging::init(&resolved.config.logs.level);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| fail(1, format!("starting the runtime: {e}")))?;
    let result = rt.block_on(async move {
        let shutdown = async {
            let term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate());
            match term {
                Ok(mut term) => {
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term.recv() => {}
                    }
                }
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        };
        daemon::run(resolved, shutdown).await
    });
    rt.shutdown_timeout(Duration::from_secs(1));
    result.map_err(|e| fail(1, e.to_string()))
}

fn check_config(file: &Path, controller: bool) -> Result<(), Failure> {
    let text = std::fs::read_to_string(file).map_err(|e| fail(2, format!("{}: cannot read the config: {e}", file.display())))?;
    let looks_like_controller = controller || {
        let top: Option<toml::Table> = toml::from_str(&text).ok();
        top.is_some_and(|t| {
            let daemon_keys = ["link", "controller", "socket", "logs"];
            let core_only = ["control", "descent", "ramp", "gains", "schedule", "gains_file", "estimate", "limits", "range", "camera", "mount", "board"];
            // `[camera]` is the daemon's frame source, or the controller's camera model (which
            // has `fx`, `width_px`, ...).
            let daemon_camera = t.get("camera").and_then(|c| c.as_table()).is_some_and(|c| !c.contains_key("fx") && !c.contains_key("width_px"));
            !daemon_camera && !t.keys().any(|k| daemon_keys.contains(&k.as_str())) && t.keys().any(|k| core_only.contains(&k.as_str()))
        })
    };
    let name = file.display().to_string();
    let out = if looks_like_controller {
        let mut cfg = ControllerConfig::from_toml_str(&text, &name).map_err(|e| fail(2, e.to_string()))?;
        cfg.rebase_paths(file.parent().unwrap_or(Path::new("")));
        cfg.load_gains_file(&name, "").map_err(|e| fail(2, e.to_string()))?;
        eprintln!("{name}: a valid controller config");
        toml::to_string_pretty(&cfg)
    } else {
        let mut cfg = DaemonConfig::from_toml_str(&text, &name).map_err(|e| fail(2, e.to_string()))?;
        cfg.controller.rebase_paths(file.parent().unwrap_or(Path::new("")));
        let cfg = cfg.resolve(&name).map_err(|e| fail(2, e.to_string()))?.config;
        eprintln!("{name}: a valid daemon config");
        toml::to_string_pretty(&cfg)
    };
    print!("{}", out.context("serialising the config").map_err(|e| fail(1, e.to_string()))?);
    Ok(())
}

fn socket_path(c: &ClientArgs) -> Result<PathBuf, Failure> {
    if let Some(p) = &c.socket {
        return Ok(p.clone());
    }
    if let Some(cfg) = &c.config {
        return Ok(DaemonConfig::load(cfg).map_err(|e| fail(2, e.to_string()))?.socket.path);
    }
    if Path::new(SYSTEM_SOCKET).exists() {
        return Ok(PathBuf::from(SYSTEM_SOCKET));
    }
    Ok(DaemonConfig::embedded().socket.path)
}

/// A connection to the daemon (the library's client, its errors as the CLI's exit codes: 3 for
/// the socket, 1 for an unreadable reply).
struct Client(daemon::client::Client);

impl Client {
    fn connect(c: &ClientArgs) -> Result<Self, Failure> {
        let path = socket_path(c)?;
        if !(c.timeout.is_finite() && c.timeout > 0.0) {
            return Err(fail(2, format!("--timeout {}: must be a positive number of seconds", c.timeout)));
        }
        daemon::client::Client::connect(&path, Duration::from_secs_f64(c.timeout)).map(Self).map_err(failure)
    }

    fn request(&mut self, req: &Value) -> Result<Value, Failure> {
        self.0.request(req).map_err(failure)
    }
}

fn failure(e: daemon::client::ClientError) -> Failure {
    let code = if matches!(e, daemon::client::ClientError::BadReply(_)) { 1 } else { 3 };
    fail(code, e.to_string())
}

fn check_ok(reply: &Value) -> Result<(), Failure> {
    if reply["ok"] == Value::Bool(true) {
        Ok(())
    } else {
        Err(fail(1, reply["error"].as_str().unwrap_or("the daemon refused the request").to_string()))
    }
}

fn simple(c: &ClientArgs, req: Value) -> Result<(), Failure> {
    let mut client = Client::connect(c)?;
    let reply = client.request(&req)?;
    check_ok(&reply)?;
    println!("{}", reply["message"].as_str().unwrap_or("ok"));
    Ok(())
}

fn status(c: &ClientArgs, json: bool, watch: bool) -> Result<(), Failure> {
    let mut client = Client::connect(c)?;
    loop {
        let reply = client.request(&serde_json::json!({"cmd": "status"}))?;
        check_ok(&reply)?;
        let text = if json { format!("{reply}\n") } else { status_text(&reply["status"]) };
        // A reader that has gone (`status --watch | head -1`) ends the watch quietly.
        let mut out = std::io::stdout().lock();
        if out.write_all(text.as_bytes()).and_then(|_| out.flush()).is_err() {
            return Ok(());
        }
        drop(out);
        if !watch {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(500));
        if !json && std::io::stdout().write_all(b"\n").is_err() {
            return Ok(());
        }
    }
}

fn num(v: &Value, digits: usize) -> String {
    v.as_f64().map(|x| format!("{x:.digits$}")).unwrap_or_else(|| "-".into())
}

/// The status as the text `boatland status` prints.
fn status_text(s: &Value) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let l = &s["link"];
    let _ = writeln!(o, "phase     {} ({} s)   offboard {}", s["phase"].as_str().unwrap_or("?"), num(&s["time_in_phase_s"], 1), s["offboard"].as_str().unwrap_or("?"));
    let _ = writeln!(o, 
        "link      {} {}  heartbeat {} s ago  boots {}  rx {} tx {} frames",
        l["status"].as_str().unwrap_or("?"),
        l["address"].as_str().unwrap_or(""),
        num(&l["heartbeat_age_s"], 1),
        l["boots"],
        l["rx_frames"],
        l["tx_frames"]
    );
    let _ = writeln!(
        o,
        "          signing {}  rejected: unsigned {} bad signature {} future {}  foreign datagrams {}  untrusted targets {} commands {}",
        l["signing"].as_str().unwrap_or("?"),
        l["unsigned_rejected"],
        l["bad_signature_rejected"],
        l["signature_future_rejected"],
        l["foreign_datagrams"],
        l["landing_target_untrusted"],
        l["untrusted_commands"]
    );
    let _ = writeln!(o, "failsafe  offboard loss: {}", s["failsafe"].as_str().unwrap_or("?"));
    let armed = match s["armed"].as_bool() {
        Some(true) => "armed",
        Some(false) => "disarmed",
        None => "-",
    };
    let _ = writeln!(o, "vehicle   {armed}  mode {}  {}", s["mode"].as_str().unwrap_or("-"), s["landed_state"].as_str().unwrap_or("-"));
    let _ = writeln!(o, "height    {} m ({})", num(&s["height_m"], 2), s["height_source"].as_str().unwrap_or("-"));
    let _ = match s["target_level_m"].as_array() {
        Some(t) if t.len() == 3 => writeln!(o, 
            "target    x {} y {} z {} m  {}  age {} s  error {} m  marker {}",
            num(&t[0], 2),
            num(&t[1], 2),
            num(&t[2], 2),
            if s["target_valid"] == Value::Bool(true) { "valid" } else { "stale" },
            num(&s["target_age_s"], 2),
            num(&s["horizontal_error_m"], 3),
            s["marker"].as_str().unwrap_or("-")
        ),
        _ => writeln!(o, "target    none"),
    };
    let _ = writeln!(o, "boat      {} m/s", num(&s["boat_speed_mps"], 2));
    let g = &s["gains"];
    let _ = writeln!(o, "gains     kp {} ki {} kd {} beta {} s", num(&g["kp"], 3), num(&g["ki"], 3), num(&g["kd"], 3), num(&g["beta_s"], 2));
    let c = &s["camera"];
    if c.is_object() {
        let _ = writeln!(o, 
            "camera    {} {}  {} frames/s  {} poses/s  reprojection {} px  tags {}  skipped {}  rejected {}  errors {}",
            c["state"].as_str().unwrap_or("?"),
            c["source"].as_str().unwrap_or(""),
            num(&c["frames_per_s"], 1),
            num(&c["poses_per_s"], 1),
            num(&c["last_reprojection_px"], 2),
            c["last_tags"],
            c["frames_skipped"],
            c["poses_rejected"],
            c["source_errors"]
        );
        if let Some(e) = c["last_error"].as_str() {
            let _ = writeln!(o, "          last camera error: {e}");
        }
    }
    if let Some(e) = s["last_error"].as_str() {
        let _ = writeln!(o, "error     {e}");
    }
    o
}
