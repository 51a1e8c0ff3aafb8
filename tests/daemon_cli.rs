//! The daemon as a real process: bad configs, a missing socket, the socket protocol's error
//! replies, SIGTERM. A fake autopilot on 127.0.0.1:0 stands in for PX4; every wait is bounded.

mod common;

use std::process::Command;

use common::{bin, cli, temp_dir, Conn, Daemon, FakeAutopilot};

#[test]
fn bad_config_names_file_key_and_problem() {
    let dir = temp_dir("badcfg");
    let cases = [
        ("[link]\naddress = \"udp:127.0.0.1:14540\"\n", "link.address", "unknown scheme"),
        ("[link]\nsetpoint_rate_hz = 2.0\n", "link.setpoint_rate_hz = 2", "must be within 10..=50"),
        ("[socket]\npth = \"/tmp/x\"\n", "socket.pth", "unknown field"),
        ("[controller.descent]\nv_max_mps = -1.0\n", "controller.descent.v_max_mps = -1", "must be within"),
        ("[mission]\ntakeoff_alt_m = \"high\"\n", "mission.takeoff_alt_m", "invalid type"),
        // A daemon [camera] section alone is not mistaken for the controller's camera model.
        ("[camera]\nsource = \"stream\"\nstream_address = \"localhost:5600\"\n", "camera.stream_address", "must be IP:PORT"),
        ("[camera.detector]\nthreads = 99\n", "camera.detector.threads = 99", "must be within 1..=16"),
    ];
    for (i, (text, key, problem)) in cases.iter().enumerate() {
        let file = dir.join(format!("bad{i}.toml"));
        std::fs::write(&file, text).unwrap();
        for sub in ["run", "check-config"] {
            let mut c = Command::new(bin());
            c.arg(sub);
            if sub == "run" {
                c.arg("--config");
            }
            let out = c.arg(&file).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{sub} {text:?}: {err}");
            assert_eq!(err.lines().count(), 1, "one line: {err}");
            assert!(err.starts_with(&format!("boatland: {}", file.display())), "{err}");
            assert!(err.contains(key) && err.contains(problem), "{sub} {text:?}: {err}");
        }
    }
    // A missing file.
    let out = Command::new(bin()).args(["run", "--config"]).arg(dir.join("none.toml")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("none.toml: cannot read the config"));
    // The examples are valid; a bare controller config is still checked as one.
    for f in ["config/sitl.toml", "config/sitl-camera.toml"] {
        let out = Command::new(bin()).arg("check-config").arg(f).output().unwrap();
        assert!(out.status.success(), "{f}: {}", String::from_utf8_lossy(&out.stderr));
    }
    // The drone's signs: valid once its key exists (here a key of our own in its place), and
    // without one the error says which file and how to make it.
    let drone = std::fs::read_to_string("config/boatland.toml").unwrap();
    assert!(drone.contains("\nsigning_key_file = \"/etc/boatland/signing.key\""), "the drone config signs");
    if !std::path::Path::new("/etc/boatland/signing.key").exists() {
        let out = Command::new(bin()).arg("check-config").arg("config/boatland.toml").output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("link.signing_key_file") && err.contains("/etc/boatland/signing.key"), "{err}");
    }
    let key = dir.join("signing.key");
    let out = Command::new(bin()).arg("keygen").arg(&key).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let local = dir.join("drone.toml");
    std::fs::write(&local, drone.replace("/etc/boatland/signing.key", &key.display().to_string())).unwrap();
    let out = Command::new(bin()).arg("check-config").arg(&local).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A key others can read is refused.
    std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o644)).unwrap();
    let out = Command::new(bin()).arg("check-config").arg(&local).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("mode 0644") && err.contains("chmod 600"), "{err}");
    let ctl = dir.join("controller.toml");
    std::fs::write(&ctl, "[descent]\nalpha = 2.0\n").unwrap();
    let out = Command::new(bin()).arg("check-config").arg(&ctl).output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("a valid controller config"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn missing_socket_is_a_clear_error() {
    let dir = temp_dir("nosock");
    let sock = dir.join("none.sock");
    for args in [&["status"][..], &["arm"], &["land"], &["takeoff", "--alt", "3"]] {
        let (code, out, err) = cli(&sock, args);
        assert_eq!(code, 3, "{args:?}: {out} {err}");
        assert_eq!(err.trim(), format!("boatland: the daemon is not running: no control socket at {} (start it with `boatland run` or `systemctl start boatland`)", sock.display()));
    }
    // A stale socket file (nobody listening).
    let stale = dir.join("stale.sock");
    drop(std::os::unix::net::UnixListener::bind(&stale).unwrap());
    let (code, _, err) = cli(&stale, &["status"]);
    assert_eq!(code, 3);
    assert!(err.contains("nobody listens on"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn socket_errors_get_replies_and_the_daemon_goes_on() {
    let fake = FakeAutopilot::start().await;
    let d = Daemon::start("proto", &format!("udpout:{}", fake.addr), "");
    let meta = std::fs::metadata(&d.socket).unwrap();
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(meta.permissions().mode() & 0o777, 0o600, "owner only without socket.group");
    let mut c = Conn::open(&d.socket);
    for (line, error) in [
        ("hello", "malformed request"),
        ("{\"cmd\":", "malformed request"),
        ("[1,2]", "malformed request"),
        ("{\"cmd\":\"fly\"}", "unknown command \"fly\""),
        ("{\"command\":\"arm\"}", "missing \"cmd\""),
        ("{\"cmd\":\"arm\",\"force\":true}", "unknown key \"force\""),
        ("{\"cmd\":\"takeoff\",\"alt_m\":\"high\"}", "must be a number"),
        ("{\"cmd\":\"takeoff\",\"alt_m\":1000}", "must be within 0.5..=100"),
        ("{\"cmd\":\"status\",\"cmd\":\"arm\"}", "key \"cmd\" given twice"),
    ] {
        let r = c.send(line);
        assert_eq!(r["ok"], false, "{line}: {r}");
        assert!(r["error"].as_str().unwrap().contains(error), "{line}: {r}");
    }
    // An over-long line is skipped whole.
    let r = c.send(&"x".repeat(10_000));
    assert!(r["error"].as_str().unwrap().starts_with("request too long"), "{r}");
    // Same connection, still served.
    let r = c.send("{\"cmd\":\"status\"}");
    assert_eq!(r["ok"], true, "{r}");
    assert_eq!(r["status"]["phase"], "idle");
    // Status over the socket and through the CLI, once the fake autopilot is heard.
    let s = d.wait_status("link up", |s| s["link"]["status"] == "up" && s["mode"] == "AUTO.LOITER");
    assert_eq!(s["armed"], false);
    assert_eq!(s["landed_state"], "on_ground");
    assert_eq!(s["offboard"], "off");
    assert!(s["gains"]["kp"].as_f64().unwrap() > 0.0);
    let (code, out, err) = d.cli(&["status"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("phase     idle") && out.contains("link      up") && out.contains("AUTO.LOITER"), "{out}");
    let (code, out, _) = d.cli(&["status", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["ok"], true);
    // The CSV and tlog are written.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let csv = std::fs::read_to_string(d.dir.join("logs/controller.csv")).unwrap();
    assert!(csv.starts_with("time_s,phase,"), "{csv}");
    assert!(csv.lines().count() > 5);
    let tlogs: Vec<_> = std::fs::read_dir(d.dir.join("tlog")).unwrap().collect();
    assert_eq!(tlogs.len(), 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigterm_exits_cleanly_and_removes_the_socket() {
    let fake = FakeAutopilot::start().await;
    let mut d = Daemon::start("term", &format!("udpout:{}", fake.addr), "");
    d.wait_status("link up", |s| s["link"]["status"] == "up");
    let t0 = std::time::Instant::now();
    let status = d.terminate();
    assert!(status.success(), "{status:?}: {}", d.log());
    assert!(t0.elapsed() < std::time::Duration::from_secs(5), "{:?}", t0.elapsed());
    assert!(!d.socket.exists(), "socket file left behind");
    let log = d.log();
    assert!(log.contains("shutting down") && log.contains("stopped"), "{log}");
    // The tlog was flushed: it holds frames (8-byte timestamp + MAVLink 2 frame each).
    let tlog = std::fs::read_dir(d.dir.join("tlog")).unwrap().next().unwrap().unwrap().path();
    let bytes = std::fs::read(tlog).unwrap();
    assert!(bytes.len() > 100 && bytes[8] == 0xFD, "{} bytes", bytes.len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_second_daemon_on_the_same_socket_is_refused() {
    let fake = FakeAutopilot::start().await;
    let d = Daemon::start("twice", &format!("udpout:{}", fake.addr), "");
    let out = Command::new(bin()).args(["run", "--config"]).arg(&d.config).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("another daemon is listening there"), "{}", String::from_utf8_lossy(&out.stderr));
    // The first one still answers.
    assert_eq!(d.request("{\"cmd\":\"status\"}")["ok"], true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sd_notify_ready_once_the_autopilot_is_heard_then_watchdog_pings() {
    let dir = temp_dir("notify");
    let path = dir.join("notify.sock");
    let sock = std::os::unix::net::UnixDatagram::bind(&path).unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_millis(200))).unwrap();
    let recv = |sock: &std::os::unix::net::UnixDatagram| {
        let mut buf = [0u8; 512];
        sock.recv(&mut buf).ok().map(|n| String::from_utf8_lossy(&buf[..n]).into_owned())
    };
    // No autopilot yet: no READY, only watchdog pings.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let d = Daemon::start_env("notify", &format!("udpout:{}", silent.local_addr().unwrap()), "", &[("NOTIFY_SOCKET", path.as_os_str())]);
    let t0 = std::time::Instant::now();
    let mut seen = Vec::new();
    while t0.elapsed() < std::time::Duration::from_millis(2500) {
        if let Some(m) = recv(&sock) {
            seen.push(m);
        }
    }
    assert!(seen.iter().all(|m| !m.contains("READY=1")), "{seen:?}");
    assert!(seen.iter().filter(|m| m.contains("WATCHDOG=1")).count() >= 2, "{seen:?}");
    drop(d);
    // With an autopilot: READY.
    let fake = FakeAutopilot::start().await;
    let _d = Daemon::start_env("notify2", &format!("udpout:{}", fake.addr), "", &[("NOTIFY_SOCKET", path.as_os_str())]);
    let t0 = std::time::Instant::now();
    loop {
        if recv(&sock).is_some_and(|m| m.contains("READY=1")) {
            break;
        }
        assert!(t0.elapsed() < common::BOUND, "no READY=1");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_clients_are_closed_and_cannot_lock_out_abort() {
    let fake = FakeAutopilot::start().await;
    let d = Daemon::start_socket("idle", &format!("udpout:{}", fake.addr), "max_clients = 2\nidle_timeout_s = 3.0");
    let socket = d.socket.clone();
    tokio::task::spawn_blocking(move || {
        use std::io::{BufRead, BufReader, Write};
        // Two clients fill the limit: each is served once (so it holds a place; a place still
        // held by a closing connection is retried), then says nothing.
        let mut idle = Vec::new();
        let t0 = std::time::Instant::now();
        while idle.len() < 2 {
            assert!(t0.elapsed() < std::time::Duration::from_secs(20), "no place for an idle client");
            let mut s = std::os::unix::net::UnixStream::connect(&socket).unwrap();
            s.write_all(b"{\"cmd\":\"status\"}\n").unwrap();
            let mut line = String::new();
            BufReader::new(&s).read_line(&mut line).unwrap();
            if line.contains("\"ok\":true") {
                idle.push(s);
            } else {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        }
        // A third is refused for anything but abort; abort is served.
        let r = Conn::open(&socket).send("{\"cmd\":\"status\"}");
        assert_eq!(r["ok"], false, "{r}");
        assert!(r["error"].as_str().unwrap().starts_with("too many clients connected"), "{r}");
        let r = Conn::open(&socket).send("{\"cmd\":\"abort\"}");
        assert_eq!(r["ok"], true, "abort locked out: {r}");
        // The idle ones are told and closed after idle_timeout_s.
        for s in idle {
            s.set_read_timeout(Some(std::time::Duration::from_secs(10))).unwrap();
            let mut line = String::new();
            BufReader::new(&s).read_line(&mut line).unwrap();
            assert!(line.contains("idle_timeout_s"), "{line}");
            let mut rest = String::new();
            assert_eq!(BufReader::new(&s).read_line(&mut rest).unwrap(), 0, "still open: {rest}");
            let _ = (&s).write_all(b"");
        }
        // Room again: a normal request is served.
        let r = Conn::open(&socket).send("{\"cmd\":\"status\"}");
        assert_eq!(r["ok"], true, "{r}");
    })
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_socket_is_shared_only_with_its_group_and_never_in_a_stranger_s_directory() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let fake = FakeAutopilot::start().await;
    // With a group: mode 0660, that group.
    let gid = std::fs::metadata("/proc/self").unwrap().gid();
    let d = Daemon::start_socket("group", &format!("udpout:{}", fake.addr), &format!("group = \"{gid}\""));
    let meta = std::fs::metadata(&d.socket).unwrap();
    assert_eq!((meta.permissions().mode() & 0o777, meta.gid()), (0o660, gid));
    drop(d);

    // A directory another user owns (or anyone may write): refused with the reason.
    let dir = temp_dir("stranger");
    let shared = dir.join("shared");
    std::fs::create_dir_all(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o777)).unwrap();
    let cfg = dir.join("b.toml");
    std::fs::write(&cfg, format!("[link]\naddress = \"udpout:{}\"\n[socket]\npath = \"{}/b.sock\"\n[logs]\ncsv = false\n", fake.addr, shared.display())).unwrap();
    let out = Command::new(bin()).args(["run", "--config"]).arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("is writable by others"), "{err}");
    // A symbolic link for the directory: refused.
    let real = dir.join("real");
    std::fs::create_dir_all(&real).unwrap();
    let link = dir.join("link");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&real, &link).unwrap();
    std::fs::write(&cfg, format!("[link]\naddress = \"udpout:{}\"\n[socket]\npath = \"{}/b.sock\"\n[logs]\ncsv = false\n", fake.addr, link.display())).unwrap();
    let out = Command::new(bin()).args(["run", "--config"]).arg(&cfg).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("is a symbolic link"), "{err}");
    assert!(!real.join("b.sock").exists());
    // Another user's directory (as root, the test can make one: nobody's).
    if std::fs::metadata("/proc/self").unwrap().uid() == 0 {
        let theirs = dir.join("theirs");
        std::fs::create_dir_all(&theirs).unwrap();
        std::os::unix::fs::chown(&theirs, Some(65534), None).unwrap();
        std::fs::write(&cfg, format!("[link]\naddress = \"udpout:{}\"\n[socket]\npath = \"{}/b.sock\"\n[logs]\ncsv = false\n", fake.addr, theirs.display())).unwrap();
        let out = Command::new(bin()).args(["run", "--config"]).arg(&cfg).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("belongs to uid 65534"), "{err}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_watch_ends_quietly_when_its_reader_goes() {
    use std::io::{BufRead, BufReader};
    let fake = FakeAutopilot::start().await;
    let d = Daemon::start("watch", &format!("udpout:{}", fake.addr), "");
    for json in [true, false] {
        let mut args = vec!["status", "--watch"];
        if json {
            args.push("--json");
        }
        let mut child = Command::new(bin())
            .args(&args)
            .arg("--socket")
            .arg(&d.socket)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Like `| head -1`: one line, then the pipe closes.
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        assert!(!line.is_empty());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && !err.contains("panicked"), "json {json}: {:?} {err}", out.status);
    }
}
