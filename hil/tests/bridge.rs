//! `boatland-sim bridge` as a real process on loopback, between:
//! - two raw UDP sockets (a fake SITL and a fake daemon): every datagram forwarded byte for
//!   byte both ways (garbage, several frames, empty, large), only the COMMAND_ACK addressed to
//!   the bridge cut out; the pose source (estimate after a refused request, ground truth when
//!   HIL_STATE_QUATERNION arrives); the touchdown report from a scripted ground-truth flight
//!   (stamps on the fake SITL's clock, so the flight needs no real time); ground truth without
//!   stamps (as PX4 SIH sends it) on a 1 % slow boot clock, frames stamped on that clock;
//! - the mock autopilot as the SITL and a raw daemon peer: forwarding with effect both ways,
//!   the pose source it reports, the frame stream's frames on the mock's boot clock;
//! - the mock, the bridge and the real daemon (`boatland run`): one landing through the bridge,
//!   driven by the `boatland` CLI, judged by the bridge's touchdown report.
//!
//! Every wait is bounded and waits for a behaviour (a datagram, a line), never a fixed time;
//! every process is killed when its guard drops.

mod autopilot_common;

use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use boatland::link::dialect::*;
use boatland::link::frame::{Decoder, Encoder, Frame, LinkStats};
use boatland::link::MavMessage;
use serde_json::Value;

/// The longest any single wait may take.
const BOUND: Duration = Duration::from_secs(30);

/// A child process with its stdout lines; killed when dropped.
struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Proc {
    fn spawn(cmd: &mut Command) -> Proc {
        Proc::spawn_with(cmd.stderr(Stdio::inherit()))
    }

    /// With the stderr `cmd` already has.
    fn spawn_with(cmd: &mut Command) -> Proc {
        let mut child = cmd.stdin(Stdio::null()).stdout(Stdio::piped()).spawn().expect("spawning");
        let lines = autopilot_common::stdout_lines(&mut child);
        Proc { child, lines, seen: Vec::new() }
    }

    /// The next line that satisfies `f` (bounded by `limit`).
    fn wait_line(&mut self, what: &str, limit: Duration, f: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            match self.lines.recv_timeout(limit.saturating_sub(t0.elapsed())) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if f(&l) {
                        return l;
                    }
                }
                Err(_) => panic!("timed out after {limit:?} waiting for {what}; lines so far:\n{}", self.seen.join("\n")),
            }
        }
    }

    fn addr(&mut self, prefix: &str) -> SocketAddr {
        let l = self.wait_line(prefix, BOUND, |l| l.starts_with(prefix));
        l[prefix.len()..].trim().parse().unwrap_or_else(|e| panic!("{l:?}: {e}"))
    }

    /// SIGTERM, then the last JSON line it printed (its summary at exit).
    fn stop(&mut self) -> Value {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let t0 = Instant::now();
        while t0.elapsed() < BOUND && !matches!(self.child.try_wait(), Ok(Some(_))) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut last = Value::Null;
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(2)) {
            if let Ok(v) = serde_json::from_str::<Value>(&l) {
                last = v;
            }
            self.seen.push(l);
        }
        last
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
}

/// A bridge with both sides listening on free loopback ports: (process, SITL side, daemon side).
fn bridge(args: &[&str]) -> (Proc, SocketAddr, SocketAddr) {
    let mut p = Proc::spawn(sim().args(["bridge", "--sitl", "udpin:127.0.0.1:0", "--daemon", "udpin:127.0.0.1:0"]).args(args));
    let daemon = p.addr("daemon ");
    let sitl = p.addr("sitl ");
    (p, sitl, daemon)
}

fn socket() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    s
}

fn frames_of(bytes: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    Decoder::new(Arc::new(LinkStats::default()), None).push_datagram(bytes, &mut out);
    out
}

/// The next datagram on `s` that is not one of the bridge's own (sent from component 100),
/// bounded.
fn recv_forwarded(s: &UdpSocket, what: &str) -> Vec<u8> {
    let t0 = Instant::now();
    let mut buf = vec![0u8; 70_000];
    loop {
        assert!(t0.elapsed() < BOUND, "timed out waiting for {what}");
        let Ok(n) = s.recv(&mut buf) else { continue };
        let d = buf[..n].to_vec();
        if frames_of(&d).iter().any(|f| f.header.component_id == 100) {
            continue;
        }
        return d;
    }
}

/// A disarmed PX4 in Hold, as the mock sends it.
fn heartbeat() -> MavMessage {
    boatland_hil::autopilot::telemetry::heartbeat(false, boatland::link::Px4Mode::HOLD)
}

fn ack(target_component: u8, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        result,
        target_system: 1,
        target_component,
        ..Default::default()
    })
}

/// Waits for the bridge's SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION) at the fake SITL.
fn wait_request(sitl: &UdpSocket) -> Frame {
    let t0 = Instant::now();
    let mut buf = vec![0u8; 70_000];
    loop {
        assert!(t0.elapsed() < BOUND, "no SET_MESSAGE_INTERVAL from the bridge");
        let Ok(n) = sitl.recv(&mut buf) else { continue };
        for f in frames_of(&buf[..n]) {
            if let MavMessage::COMMAND_LONG(c) = &f.message {
                if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.param1 == 115.0 {
                    assert_eq!((f.header.system_id, f.header.component_id, c.target_system, c.target_component), (1, 100, 1, 1));
                    return f;
                }
            }
        }
    }
}

#[test]
fn forwards_every_datagram_untouched_both_ways_and_swallows_only_its_own_ack() {
    let (mut br, sitl_addr, daemon_addr) = bridge(&["--camera", "landing-target", "--scenario", "deck-static", "--truth-wait", "30"]);
    let (sitl, daemon) = (socket(), socket());
    let mut ap = Encoder::new(1, 1, None);
    let mut companion = Encoder::new(1, 191, None);
    // Each side speaks once so that the bridge (udpin both sides) knows where to send.
    let hb = ap.encode(&heartbeat());
    sitl.send_to(&hb, sitl_addr).unwrap();
    let request = wait_request(&sitl);
    let chb = companion.encode(&heartbeat());
    daemon.send_to(&chb, daemon_addr).unwrap();
    assert_eq!(recv_forwarded(&sitl, "the daemon's heartbeat"), chb);

    // SITL → daemon, and daemon → SITL: valid frames, two frames in one datagram, garbage,
    // a truncated frame, an empty datagram, a 9000-byte one.
    let att = ap.encode(&MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: 1000, roll: 0.1, ..Default::default() }));
    let mut two = ap.encode(&heartbeat());
    two.extend_from_slice(&att);
    let garbage: Vec<u8> = (0..300u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    let truncated = att[..att.len() - 3].to_vec();
    let big: Vec<u8> = (0..9000u32).map(|i| (i * 7 + 3) as u8).collect();
    let cases: Vec<Vec<u8>> = vec![hb.clone(), two, garbage, truncated, vec![], big, att.clone()];
    for c in &cases {
        sitl.send_to(c, sitl_addr).unwrap();
    }
    for (i, c) in cases.iter().enumerate() {
        assert_eq!(&recv_forwarded(&daemon, "a SITL datagram"), c, "SITL → daemon datagram {i} differs");
    }
    for c in &cases {
        daemon.send_to(c, daemon_addr).unwrap();
    }
    for (i, c) in cases.iter().enumerate() {
        assert_eq!(&recv_forwarded(&sitl, "a daemon datagram"), c, "daemon → SITL datagram {i} differs");
    }

    // The ack to the daemon's component goes through whole; the bridge's own is cut out of its
    // datagram, the rest forwarded as it came; an ack alone makes no datagram at all.
    let theirs = ap.encode(&ack(191, MavResult::MAV_RESULT_ACCEPTED));
    sitl.send_to(&theirs, sitl_addr).unwrap();
    assert_eq!(recv_forwarded(&daemon, "the daemon's ack"), theirs);
    let ours = ap.encode(&ack(100, MavResult::MAV_RESULT_FAILED));
    let mut mixed = att.clone();
    mixed.extend_from_slice(&ours);
    mixed.extend_from_slice(&hb);
    sitl.send_to(&mixed, sitl_addr).unwrap();
    let mut expected = att.clone();
    expected.extend_from_slice(&hb);
    assert_eq!(recv_forwarded(&daemon, "the datagram around our ack"), expected);
    sitl.send_to(&ours, sitl_addr).unwrap();
    sitl.send_to(&hb, sitl_addr).unwrap();
    assert_eq!(recv_forwarded(&daemon, "the heartbeat after our lone ack"), hb, "a lone ack of ours was forwarded");

    // The refused request: the estimate, said so.
    let l = br.wait_line("the pose source", BOUND, |l| l.starts_with("pose-source "));
    assert!(l.starts_with("pose-source estimate (LOCAL_POSITION_NED + ATTITUDE)") && l.contains("MAV_RESULT_FAILED"), "{l}");
    let _ = request;
    let s = br.stop();
    assert_eq!(s["swallowed_acks"], 2, "{s}");
    assert_eq!(s["pose_source"], "estimate", "{s}");
    assert_eq!(s["sitl"]["forwarded_datagrams"].as_u64(), Some(1 + cases.len() as u64), "{s}");
}

/// HIL_STATE_QUATERNION of a level drone at `h` m above the origin, moving `vz` down.
fn truth(t_s: f64, north_m: f64, h: f64, vz: f64) -> MavMessage {
    let (lat0, lon0, alt0) = (47.397742, 8.545594, 488.0);
    MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
        time_usec: (t_s * 1e6) as u64,
        attitude_quaternion: [1.0, 0.0, 0.0, 0.0],
        lat: ((lat0 + (north_m / 6_378_137.0f64).to_degrees()) * 1e7).round() as i32,
        lon: (lon0 * 1e7) as i32,
        alt: ((alt0 + h) * 1000.0).round() as i32,
        vz: (vz * 100.0).round() as i16,
        ..Default::default()
    })
}

/// A scripted SIH-like flight in ground-truth samples at 50 Hz on the fake SITL's clock: 2 s on
/// the ground, up to 2 m, over to `north_m`, down at 0.4 m/s, 2 s on the ground with
/// EXTENDED_SYS_STATE ON_GROUND. Returns the bridge's touchdown JSON.
fn scripted_landing(scenario: &str, north_m: f64) -> Value {
    // A scripted flight never switches to OFFBOARD: the boat starts at the lift-off.
    let (mut br, sitl_addr, daemon_addr) = bridge(&["--camera", "landing-target", "--scenario", scenario, "--json", "--boat-starts", "liftoff"]);
    let (sitl, daemon) = (socket(), socket());
    let mut ap = Encoder::new(1, 1, None);
    daemon.send_to(&Encoder::new(1, 191, None).encode(&heartbeat()), daemon_addr).unwrap();
    // The fake daemon reads all along (a socket left unread overflows in the burst), keeping what
    // the bridge injected: from the autopilot's system, component 100.
    // It also keeps the autopilot's DISTANCE_SENSORs as they arrive (sequence, reading).
    let (injected_tx, injected) = mpsc::channel::<MavMessage>();
    let (range_tx, ranges) = mpsc::channel::<(u8, u16)>();
    {
        let daemon = daemon.try_clone().unwrap();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 70_000];
            let t0 = Instant::now();
            while t0.elapsed() < 2 * BOUND {
                let Ok(n) = daemon.recv(&mut buf) else { continue };
                for f in frames_of(&buf[..n]) {
                    match (f.header.system_id, f.header.component_id, f.message) {
                        (1, 1, MavMessage::DISTANCE_SENSOR(d)) => {
                            let _ = range_tx.send((f.header.sequence, d.current_distance));
                        }
                        (1, 100, m) => {
                            if injected_tx.send(m).is_err() {
                                return;
                            }
                        }
                        _ => {}
                    }
                }
            }
        });
    }
    sitl.send_to(&ap.encode(&heartbeat()), sitl_addr).unwrap();
    wait_request(&sitl);
    sitl.send_to(&ap.encode(&ack(100, MavResult::MAV_RESULT_ACCEPTED)), sitl_addr).unwrap();
    let landed = |ap: &mut Encoder, s: MavLandedState| ap.encode(&MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA { landed_state: s, ..Default::default() }));
    let mut t = 100.0;
    // Each truth sample comes with the SIH-like range of its height: measured from the vehicle
    // origin, 0 cm on the ground (min 5 cm, max 40 m, as start_px4.sh --lidarlite), and its
    // sequence number kept (the reading in cm by sequence).
    let mut sent_ranges: Vec<(u8, u16)> = Vec::new();
    let mut send = |m: MavMessage, ap: &mut Encoder| {
        let h_cm = match &m {
            MavMessage::HIL_STATE_QUATERNION(q) => Some(((q.alt - 488_000) as f64 / 10.0).round() as u16),
            _ => None,
        };
        sitl.send_to(&ap.encode(&m), sitl_addr).unwrap();
        if let Some(cm) = h_cm {
            let range = MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
                min_distance: 5,
                max_distance: 4000,
                current_distance: cm,
                orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
                ..Default::default()
            });
            let bytes = ap.encode(&range);
            sent_ranges.push((frames_of(&bytes)[0].header.sequence, cm));
            sitl.send_to(&bytes, sitl_addr).unwrap();
        }
        // Loopback keeps up with 50 Hz in a burst only if the bridge reads: pace lightly.
        std::thread::sleep(Duration::from_micros(300));
    };
    for _ in 0..5 {
        send(truth(t, 0.0, 0.0, 0.0), &mut ap);
        t += 0.02;
    }
    let l = br.wait_line("the pose source", BOUND, |l| l.starts_with("pose-source "));
    assert!(l.starts_with("pose-source ground-truth (HIL_STATE_QUATERNION)"), "{l}");
    for _ in 0..100 {
        send(truth(t, 0.0, 0.0, 0.0), &mut ap);
        t += 0.02;
    }
    sitl.send_to(&landed(&mut ap, MavLandedState::MAV_LANDED_STATE_IN_AIR), sitl_addr).unwrap();
    for k in 1..=100 {
        send(truth(t, 0.0, 0.02 * k as f64, -1.0), &mut ap);
        t += 0.02;
    }
    for k in 1..=100 {
        send(truth(t, north_m * k as f64 / 100.0, 2.0, 0.0), &mut ap);
        t += 0.02;
    }
    let mut h: f64 = 2.0;
    while h > 0.0 {
        h = (h - 0.4 * 0.02).max(0.0);
        send(truth(t, north_m, h, if h > 0.0 { 0.4 } else { 0.0 }), &mut ap);
        t += 0.02;
    }
    sitl.send_to(&landed(&mut ap, MavLandedState::MAV_LANDED_STATE_ON_GROUND), sitl_addr).unwrap();
    let line = br.wait_line("the touchdown JSON", BOUND, |l| l.starts_with('{') && l.contains("\"verdict\""));
    let text = br.seen.iter().find(|l| l.starts_with("touchdown: ")).cloned().unwrap_or_default();
    eprintln!("{scenario}: {text}");
    // What the bridge injected towards the daemon, from the autopilot's system and component
    // 100: LANDING_TARGETs while the board was in view, then the BOATLAND_TOUCHDOWN.
    let (mut targets, mut touchdown) = (Vec::new(), None);
    while touchdown.is_none() {
        match injected.recv_timeout(BOUND) {
            Ok(MavMessage::LANDING_TARGET(lt)) => targets.push(lt),
            Ok(MavMessage::BOATLAND_TOUCHDOWN(td)) => touchdown = Some(td),
            Ok(m) => panic!("the bridge injected {m:?}"),
            Err(_) => break,
        }
    }
    let td = touchdown.expect("no BOATLAND_TOUCHDOWN towards the daemon");
    let mut r: Value = serde_json::from_str(&line).unwrap();
    // The ranges went on with their sequence numbers, moved to the world's sensor mount: the
    // world's LiDAR-Lite sits 5 cm below the centre, the centre 12 cm above the feet (the Iris),
    // so 7 cm more than the SIH reading, which read 0 at rest. The first few, before the bridge
    // knew the pose, as they came.
    let summary = br.stop();
    assert_eq!(summary["range_at_rest_m"], 0.0, "{summary}");
    let got: Vec<(u8, u16)> = ranges.try_iter().collect();
    assert!(got.len() > 300, "only {} ranges reached the daemon", got.len());
    // Matched in order (the sequence number wraps at 256).
    let mut cursor = 0;
    let mut moved = 0;
    for (seq, cm) in &got {
        if let Some(k) = sent_ranges[cursor..].iter().position(|(s, _)| s == seq) {
            cursor += k;
            moved += usize::from(*cm == sent_ranges[cursor].1 + 7);
            cursor += 1;
        }
    }
    assert!(moved > got.len() - 20, "{moved} of {} ranges moved by 7 cm: {:?}", got.len(), &got[..20]);
    assert!(summary["range_rewritten"].as_u64().is_some_and(|n| n >= moved as u64), "{summary}");
    assert_eq!(td.on_deck == 1, r["touchdown"]["on_deck"] == true);
    r["landing_targets"] = serde_json::json!(targets.len());
    if let Some(lt) = targets.iter().max_by(|a, b| a.z.total_cmp(&b.z)) {
        // Hovering 2 m over the deck (deck-static: straight above the board): the board ~2 m
        // below in the body frame, captured a UNIX time ago of less than the bound.
        assert_eq!((lt.frame, lt.position_valid), (MavFrame::MAV_FRAME_BODY_FRD, MavBool::MAV_BOOL_TRUE));
        r["landing_target_z_m"] = serde_json::json!(lt.z);
        r["landing_target_xy_m"] = serde_json::json!(lt.x.hypot(lt.y));
        let now_us = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_micros() as u64;
        assert!(lt.time_usec <= now_us && now_us - lt.time_usec < BOUND.as_micros() as u64, "{} vs {now_us}", lt.time_usec);
    }
    r
}

#[test]
fn ground_truth_touchdowns_on_and_off_the_virtual_deck() {
    // A static boat: back down where it took off is on the board.
    let r = scripted_landing("deck-static", 0.0);
    assert_eq!(r["verdict"], "success", "{r}");
    assert_eq!(r["confirmed_by"], "landed_state", "{r}");
    assert_eq!(r["pose_source"], "ground-truth", "{r}");
    let td = &r["touchdown"];
    assert_eq!(td["on_deck"], true, "{td}");
    // The waves (deck-static is not calm) sway the board origin about the rotation centre
    // 0.75 m below the deck (±2.8° of tilt: ±3.7 cm, and the drone's centre 0.12 m higher
    // still), and the start point was set at another wave phase than the contact's: up to ~9 cm.
    assert!(td["error_m"].as_f64().unwrap() < 0.10, "{td}");
    assert!((td["vz_rel_mps"].as_f64().unwrap() - 0.4).abs() < 0.011, "{td}");
    // The geometric camera saw the board below the hover and the bridge injected it.
    assert!(r["landing_targets"].as_u64().unwrap() > 10, "{r}");
    let z = r["landing_target_z_m"].as_f64().expect("no LANDING_TARGET from the hover");
    assert!((1.8..2.4).contains(&z) && r["landing_target_xy_m"].as_f64().unwrap() < 0.3, "{r}");
    // A boat at 1 m/s for ~9 s after the lift-off: 1 m north is metres behind it, off its deck.
    let r = scripted_landing("deck-linear-1.0", 1.0);
    assert_eq!(r["verdict"], "water", "{r}");
    let e = r["touchdown"]["error_m"].as_f64().unwrap();
    assert!(e > 5.0, "{r}");
}

/// The mock autopilot: (process, UDP port).
fn mock(args: &[&str]) -> (Proc, u16) {
    let mut p = Proc::spawn(sim().args(["autopilot", "--listen", "udpin:127.0.0.1:0"]).args(args));
    let a = p.addr("listening ");
    (p, a.port())
}

#[test]
fn over_the_mock_forwarding_pose_source_and_frames() {
    let (mut m, port) = mock(&["--scenario", "deck-static"]);
    let mut br = Proc::spawn(sim().args(["bridge", "--sitl", &format!("udpout:127.0.0.1:{port}"), "--daemon", "udpin:127.0.0.1:0"]).args([
        "--frames",
        "tcp:127.0.0.1:0",
        "--scenario",
        "deck-static",
        "--stats-every",
        "0.5",
    ]));
    let frames = br.addr("frames ");
    let daemon_addr = br.addr("daemon ");
    let peer = socket();
    let mut companion = Encoder::new(1, 191, None);
    let mut sent_bytes = 0u64;
    let mut send = |m: &MavMessage| {
        let b = companion.encode(m);
        sent_bytes += b.len() as u64;
        peer.send_to(&b, daemon_addr).unwrap();
    };
    send(&heartbeat());
    // The mock's stream arrives, valid, from its ids; a command of ours is answered through it.
    let t0 = Instant::now();
    let mut buf = vec![0u8; 70_000];
    let (mut boot_ms, mut truth_seen, mut acked, mut asked) = (None, false, false, false);
    while !(acked && boot_ms.is_some()) {
        assert!(t0.elapsed() < BOUND, "no ack or no ATTITUDE from the mock through the bridge");
        if !asked {
            send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                target_system: 1,
                target_component: 1,
                command: MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
                param1: 30.0,
                ..Default::default()
            }));
            asked = true;
        }
        let Ok(n) = peer.recv(&mut buf) else { continue };
        for f in frames_of(&buf[..n]) {
            match &f.message {
                MavMessage::ATTITUDE(a) => boot_ms = Some(a.time_boot_ms),
                MavMessage::HIL_STATE_QUATERNION(_) => truth_seen = true,
                MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                    assert_eq!((a.target_system, a.target_component, a.result), (1, 191, MavResult::MAV_RESULT_ACCEPTED));
                    acked = true;
                }
                MavMessage::COMMAND_ACK(a) => assert_ne!(a.target_component, 100, "the bridge's own ack was forwarded"),
                _ => {}
            }
        }
    }
    // The pose source: the mock offers HIL_STATE_QUATERNION on request, as PX4 SIH does, so the
    // bridge flies on ground truth (the daemon side may not have seen a sample yet).
    let l = br.wait_line("the pose source", BOUND, |l| l.starts_with("pose-source "));
    eprintln!("over the mock: {l} (truth seen by the daemon side: {truth_seen})");
    assert!(l.starts_with("pose-source ground-truth"), "{l}");
    // Frames: the stream's header and size, sequence numbers rising (gaps = drops), capture times
    // 1/30 s apart on the mock's boot clock (near its ATTITUDE's time_boot_ms).
    let mut tcp = std::net::TcpStream::connect(frames).unwrap();
    tcp.set_read_timeout(Some(BOUND)).unwrap();
    let mut last: Option<(u32, u64)> = None;
    for _ in 0..10 {
        let mut h = [0u8; boatland::vision::frame::FRAME_HEADER_LEN];
        tcp.read_exact(&mut h).expect("a frame header");
        let hdr = boatland::vision::frame::FrameHeader::decode(&h).unwrap();
        let mut px = vec![0u8; hdr.payload_len as usize];
        tcp.read_exact(&mut px).expect("the frame's pixels");
        assert_eq!((hdr.width, hdr.height), (640, 480));
        if let Some((seq, t)) = last {
            assert!(hdr.sequence > seq, "{} after {seq}", hdr.sequence);
            let dt = (hdr.capture_time_us - t) as f64 / (hdr.sequence - seq) as f64;
            assert!((dt - 33_333.0).abs() < 1500.0, "{dt} µs per frame");
        }
        last = Some((hdr.sequence, hdr.capture_time_us));
    }
    let (_, t_us) = last.unwrap();
    let boot = boot_ms.unwrap() as f64 / 1000.0;
    assert!((t_us as f64 / 1e6 - boot).abs() < 10.0, "capture {t_us} µs vs the mock's boot clock {boot} s");
    drop(tcp);
    // Bytes: everything the peer sent reached the mock, plus the bridge's own request(s).
    let bs = br.stop();
    let ms = m.stop();
    let injected = bs["sitl"]["injected_bytes"].as_u64().unwrap();
    assert_eq!(ms["rx_bytes"].as_u64(), Some(sent_bytes + injected), "mock {ms}\nbridge {bs}");
    assert!(bs["frames"]["sent"].as_u64().unwrap() >= 10, "{bs}");
    assert!(bs["daemon"]["forwarded_datagrams"].as_u64().unwrap() > 100, "{bs}");
}

fn boatland() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim")).with_file_name("boatland");
    assert!(p.is_file(), "the daemon binary {} is missing: cargo build --release --bin boatland", p.display());
    p
}

/// The mock's ground under the bridge: a static boat with the largest deck a suite allows
/// (20 x 20 m: the bridge's boat at 0.2 m/s stays on it for 50 s), calm water (a flat ground,
/// as a SITL's), the floor's gusts and sensors.
const GROUND_SUITE: &str = r#"
name = "sitl-ground"
description = "a SITL's flat ground for the bridge: a static 20 m deck on calm water"
runs = 1
time_limit_s = 120
markers = ["dual"]

[world.start]
on_deck = true

[world.boat]
deck_size_m = [20.0, 20.0]

[world.waves]
calm = true

[[scenario]]
name = "ground-calm"
[scenario.world.boat.motion]
kind = "static"
"#;

#[test]
fn the_daemon_lands_through_the_bridge_on_the_mock() {
    let dir = std::env::temp_dir().join(format!("boatland-bridge-flight-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let suite = dir.join("ground.toml");
    std::fs::write(&suite, GROUND_SUITE).unwrap();
    let (mut m, port) = mock(&["--suite-file", suite.to_str().unwrap(), "--scenario", "ground-calm"]);
    let mut br = Proc::spawn(sim().args(["bridge", "--sitl", &format!("udpout:127.0.0.1:{port}"), "--daemon", "udpin:127.0.0.1:0"]).args([
        "--frames",
        "tcp:127.0.0.1:0",
        "--scenario",
        "paper-table/linear-0.2/dual",
        "--json",
    ]));
    let frames = br.addr("frames ");
    let daemon_port = br.addr("daemon ").port();
    let config = dir.join("boatland.toml");
    std::fs::write(&config, boatland_hil::demo::daemon_config(daemon_port, Some(frames), &dir).unwrap()).unwrap();
    let socket = dir.join("boatland.sock");
    let log = std::fs::File::create(dir.join("daemon.log")).unwrap();
    let mut daemon = Proc::spawn_with(Command::new(boatland()).args(["run", "--config"]).arg(&config).stderr(log));
    let daemon_log = || std::fs::read_to_string(dir.join("daemon.log")).unwrap_or_default();
    let cli = |args: &[&str]| -> (i32, String) {
        let o = Command::new(boatland()).args(args).arg("--socket").arg(&socket).arg("--timeout").arg("15").output().unwrap();
        (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr))
    };
    let status = || -> Value {
        let (code, out) = cli(&["status", "--json"]);
        if code != 0 {
            return Value::Null;
        }
        serde_json::from_str::<Value>(out.trim()).map(|v| v["status"].clone()).unwrap_or(Value::Null)
    };
    let wait = |what: &str, f: &dyn Fn(&Value) -> bool| -> Value {
        let t0 = Instant::now();
        loop {
            let s = status();
            if f(&s) {
                return s;
            }
            assert!(t0.elapsed() < BOUND, "timed out waiting for {what}: {s}\ndaemon log:\n{}", daemon_log());
            std::thread::sleep(Duration::from_millis(100));
        }
    };
    let t0 = Instant::now();
    while !boatland::daemon::client::listening(&socket) {
        assert!(t0.elapsed() < BOUND, "the daemon made no socket");
        std::thread::sleep(Duration::from_millis(20));
    }
    wait("the link up, on the ground", &|s| s["link"]["status"] == "up" && s["landed_state"] == "on_ground");
    let src = br.wait_line("the pose source", BOUND, |l| l.starts_with("pose-source "));
    eprintln!("flight through the bridge: {src}");
    let (code, out) = cli(&["arm"]);
    assert_eq!((code, out.trim()), (0, "arm: accepted"));
    let (code, out) = cli(&["takeoff", "--alt", "4"]);
    assert!(code == 0 && out.trim().starts_with("takeoff to 4 m: accepted; climbing ("), "{code} {out}");
    // The demo's rule: `land` once airborne with the board in view, or 4 s after the take-off.
    let t_takeoff = Instant::now();
    wait("airborne with the board in view", &|s| {
        let airborne = (s["landed_state"] == "takeoff" || s["landed_state"] == "in_air") && s["height_m"].as_f64().is_some_and(|h| h >= 0.5);
        (airborne && s["target_valid"] == true) || t_takeoff.elapsed() >= Duration::from_secs(4)
    });
    let (code, out) = cli(&["land"]);
    assert_eq!((code, out.trim()), (0, "landing mission started (OFFBOARD engaged)"), "{}", daemon_log());
    let line = br.wait_line("the bridge's touchdown report", Duration::from_secs(60), |l| l.starts_with('{') && l.contains("\"verdict\""));
    let text = br.seen.iter().find(|l| l.starts_with("touchdown: ")).cloned().unwrap_or_default();
    eprintln!("flight through the bridge: {text}");
    let r: Value = serde_json::from_str(&line).unwrap();
    eprintln!("daemon phases: {}", daemon_log().lines().filter(|l| l.contains("phase ")).map(|l| l.split("phase ").nth(1).unwrap_or("")).collect::<Vec<_>>().join("; "));
    let td = &r["touchdown"];
    assert_eq!(td["on_deck"], true, "{r}");
    assert_eq!(r["touchdown_success"], true, "{r}");
    let e = td["error_m"].as_f64().unwrap();
    assert!(e <= 0.30, "landing error {e} m: {r}");
    // The mock's own ground contact agrees that the vehicle came down (its huge deck).
    let _ = daemon.stop();
    let bs = br.stop();
    let ms = m.stop();
    eprintln!("bridge frames {}; mock touchdown {}", bs["frames"], ms["touchdown"]);
    assert!(!ms["touchdown"].is_null(), "the mock saw no contact: {ms}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The message with `time_usec` 0, as PX4 SIH sends its HIL_STATE_QUATERNION.
fn unstamped(mut m: MavMessage) -> MavMessage {
    if let MavMessage::HIL_STATE_QUATERNION(h) = &mut m {
        h.time_usec = 0;
    }
    m
}

#[test]
fn unstamped_ground_truth_as_px4_sih_sends_it_is_stamped_on_the_boot_clock() {
    // PX4 SIH's HIL_STATE_QUATERNION carries time_usec 0 (measured); its boot clock runs ~1 %
    // slow. A fake SITL streams it at 50 Hz with ATTITUDE and LOCAL_POSITION_NED stamped on a
    // boot clock 1 % slower than real time, in real time; the frames' capture times must be on
    // that clock, in its past at their arrival, by about the camera latency.
    let (mut br, sitl_addr, daemon_addr) = bridge(&["--frames", "tcp:127.0.0.1:0", "--scenario", "deck-static", "--stats-every", "0.5"]);
    // `frames ADDR` came before the lines `bridge()` waited for.
    let frames: SocketAddr = br.seen.iter().find_map(|l| l.strip_prefix("frames ")).unwrap().trim().parse().unwrap();
    let (sitl, daemon) = (socket(), socket());
    daemon.send_to(&Encoder::new(1, 191, None).encode(&heartbeat()), daemon_addr).unwrap();
    let mut ap = Encoder::new(1, 1, None);
    sitl.send_to(&ap.encode(&heartbeat()), sitl_addr).unwrap();
    wait_request(&sitl);
    sitl.send_to(&ap.encode(&ack(100, MavResult::MAV_RESULT_ACCEPTED)), sitl_addr).unwrap();
    let t0 = Instant::now();
    let boot = move || 500.0 + 0.99 * t0.elapsed().as_secs_f64();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sender = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) && t0.elapsed() < BOUND {
                let b = boot();
                let ms = (b * 1000.0) as u32;
                for m in [
                    MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: ms, ..Default::default() }),
                    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: ms, z: -1.0, ..Default::default() }),
                    unstamped(truth(0.0, 0.0, 1.0, 0.0)),
                ] {
                    sitl.send_to(&ap.encode(&m), sitl_addr).unwrap();
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let l = br.wait_line("the pose source", BOUND, |l| l.starts_with("pose-source "));
    assert!(l.starts_with("pose-source ground-truth"), "{l}");
    let mut tcp = std::net::TcpStream::connect(frames).unwrap();
    tcp.set_read_timeout(Some(BOUND)).unwrap();
    let mut ages = Vec::new();
    for _ in 0..20 {
        let mut h = [0u8; boatland::vision::frame::FRAME_HEADER_LEN];
        tcp.read_exact(&mut h).expect("a frame header");
        let now = boot();
        let hdr = boatland::vision::frame::FrameHeader::decode(&h).unwrap();
        let mut px = vec![0u8; hdr.payload_len as usize];
        tcp.read_exact(&mut px).expect("the frame's pixels");
        ages.push(now - hdr.capture_time_us as f64 / 1e6);
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    sender.join().unwrap();
    ages.sort_by(f64::total_cmp);
    eprintln!("unstamped truth: frame age at arrival on the boot clock, min {:.3} median {:.3} max {:.3} s", ages[0], ages[10], ages[19]);
    // Never from the future; the fastest frames arrive after the 45 ms latency (less its 1 % and
    // the 20 ms between samples); none more than a loaded machine's scheduling later.
    assert!(ages[0] >= 0.020, "a frame arrived {} s after its capture", ages[0]);
    assert!(ages[10] <= 0.5, "median age {} s", ages[10]);
    let s = br.stop();
    assert!(s["truth_stamped_at_arrival"].as_u64().unwrap() > 20, "{s}");
}
