//! Interop with independent MAVLink implementations (tests/interop/*.py, in the venv that
//! `scripts/setup-interop.sh` makes under target/interop-venv): pymavlink's mavgen compiles our
//! dialect and talks to the mock; MAVSDK flies the mock; mavutil / mavlogdump read a `.tlog` our
//! link wrote. Without the venv the tests skip with a message, unless BOATLAND_REQUIRE_INTEROP=1
//! (CI), where they fail.

mod autopilot_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use autopilot_common::{link_to, wait_state, MockProcess};
use boatland::link::frame::{Decoder, LinkStats};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The venv's python, or `None` (skip) when it is missing and not required.
fn python() -> Option<PathBuf> {
    let py = std::env::var_os("BOATLAND_INTEROP_PYTHON").map(PathBuf::from).unwrap_or_else(|| root().join("target/interop-venv/bin/python"));
    if py.exists() {
        return Some(py);
    }
    if std::env::var("BOATLAND_REQUIRE_INTEROP").as_deref() == Ok("1") {
        panic!("{} missing: run scripts/setup-interop.sh", py.display());
    }
    eprintln!("SKIPPED: {} missing (run scripts/setup-interop.sh, or set BOATLAND_REQUIRE_INTEROP=1 to fail)", py.display());
    None
}

/// Runs a script to completion within `limit`; returns its stdout. Panics with its output on failure.
fn run_py(py: &Path, args: &[&str], limit: Duration) -> String {
    let mut child = Command::new(py).args(args).current_dir(root()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("python");
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            let (so, se) = (String::from_utf8_lossy(&out.stdout).to_string(), String::from_utf8_lossy(&out.stderr).to_string());
            assert!(status.success(), "{args:?} failed ({status}):\n{so}\n{se}");
            return so;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("{args:?} timed out after {limit:?}:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// pymavlink's mavgen compiles dialects/boatland.xml (once per test run).
fn dialect(py: &Path) {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        let out = run_py(py, &["tests/interop/gen_dialect.py", "dialects"], Duration::from_secs(120));
        println!("{out}");
    });
}

#[test]
fn pymavlink_compiles_our_dialect_decodes_the_mock_and_gets_one_ack_per_command() {
    let Some(py) = python() else { return };
    dialect(&py);
    let bench = root().join("tests/interop/bench.toml");
    let mock = MockProcess::spawn(&["--suite-file", bench.to_str().unwrap(), "--scenario", "hover-1.5m-static-calm"]);
    let out = run_py(&py, &["tests/interop/pymavlink_mock.py", &mock.addr.port().to_string()], Duration::from_secs(60));
    let v: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(v["ok"], true, "{out}");
    assert_eq!(v["commands"], v["acks"], "{out}");
    let s = mock.terminate();
    assert_eq!(s["commands"], s["acks"], "{s}");
}

#[test]
fn mavsdk_arms_takes_off_flies_offboard_lands_and_disarms() {
    let Some(py) = python() else { return };
    let mock = MockProcess::spawn(&[]);
    let grpc = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let out = run_py(&py, &["tests/interop/mavsdk_flight.py", &mock.addr.port().to_string(), &grpc.to_string()], Duration::from_secs(120));
    println!("{out}");
    assert!(out.contains("landed and disarmed"), "{out}");
    let s = mock.terminate();
    assert_eq!(s["armed"], false, "{s}");
}

#[test]
fn pymavlink_reads_the_tlog_our_link_writes() {
    let Some(py) = python() else { return };
    dialect(&py);
    let dir = std::env::temp_dir().join(format!("boatland-tlog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("link.tlog");
    let mock = MockProcess::spawn(&[]);
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let p = path.clone();
        let link = link_to(mock.addr, move |c| c.tlog = Some(p)).await;
        wait_state(&link, "the heartbeat", Duration::from_secs(5), |s| s.heartbeat.is_some()).await;
        assert!(link.command(boatland::link::px4::arm(true, false)).await.unwrap().is_accepted());
        tokio::time::sleep(Duration::from_secs(2)).await;
        drop(link);
        tokio::time::sleep(Duration::from_millis(100)).await;
    });
    drop(mock);
    // Our own count: strip the 8-byte timestamps record by record.
    let bytes = std::fs::read(&path).unwrap();
    let stats = std::sync::Arc::new(LinkStats::default());
    let mut dec = Decoder::new(stats.clone(), None);
    let mut frames = Vec::new();
    let mut i = 0;
    while i + 8 + 12 <= bytes.len() {
        let len = bytes[i + 8 + 1] as usize;
        let signed = bytes[i + 8 + 2] & 1 != 0;
        let n = 12 + len + if signed { 13 } else { 0 };
        dec.push_datagram(&bytes[i + 8..i + 8 + n], &mut frames);
        i += 8 + n;
    }
    assert_eq!(i, bytes.len(), "records end on the file's end");
    let mut ours = std::collections::BTreeMap::<String, u64>::new();
    for f in &frames {
        let name = format!("{:?}", f.message);
        let name = name.split('(').next().unwrap().to_string();
        *ours.entry(name).or_default() += 1;
    }
    let out = run_py(&py, &["tests/interop/tlog_count.py", path.to_str().unwrap()], Duration::from_secs(60));
    let theirs: std::collections::BTreeMap<String, u64> = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(theirs, ours, "pymavlink's count per message type = ours");
    assert!(ours.get("BOATLAND_SIM_TRUTH").copied().unwrap_or(0) >= 15, "{ours:?}");
    // And mavlogdump itself, the tool integrators use.
    let dump = Command::new(py.parent().unwrap().join("mavlogdump.py"))
        .args(["--dialect", "boatland", "--types", "BOATLAND_SIM_TRUTH,COMMAND_ACK", path.to_str().unwrap()])
        .output()
        .expect("mavlogdump.py");
    let text = String::from_utf8_lossy(&dump.stdout);
    assert!(dump.status.success(), "{text}");
    let lines = text.lines().filter(|l| l.contains("BOATLAND_SIM_TRUTH")).count() as u64;
    assert_eq!(lines, ours["BOATLAND_SIM_TRUTH"], "{text}");
    assert!(text.contains("COMMAND_ACK"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
