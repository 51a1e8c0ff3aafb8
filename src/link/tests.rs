//! Tests of the running link against a fake autopilot (a few lines speaking the same dialect):
//! real UDP sockets on 127.0.0.1 port 0, an in-memory duplex under `tokio::time::pause()` where
//! time matters, and a pty pair for serial. Every wait is bounded.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use boatland_dialect::boatland::*;
use boatland_dialect::MavMessage;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::time::{timeout, Instant};

use super::frame::{Decoder, Encoder, Frame, LinkStats};
use super::*;
use crate::types::Setpoint;

/// Longest any single wait may take before the test fails (real time).
const BOUND: Duration = Duration::from_secs(5);

enum Io {
    Udp { sock: UdpSocket, peer: Option<SocketAddr> },
    Stream { r: Box<dyn AsyncRead + Send + Unpin>, w: Box<dyn AsyncWrite + Send + Unpin> },
}

/// The fake autopilot: system 1, component 1.
struct Fake {
    io: Io,
    enc: Encoder,
    dec: Decoder,
    pending: std::collections::VecDeque<Frame>,
    stats: Arc<LinkStats>,
}

impl Fake {
    fn with_io(io: Io, key: Option<SigningKey>) -> Self {
        let stats = Arc::new(LinkStats::default());
        let sd = key.map(|k| Arc::new(k.signing_data()));
        Fake {
            io,
            enc: Encoder::new(1, 1, sd.clone()),
            dec: Decoder::new(Arc::clone(&stats), sd.map(|s| (s, true))),
            pending: Default::default(),
            stats,
        }
    }

    async fn udp(key: Option<SigningKey>) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        Self::with_io(Io::Udp { sock, peer: None }, key)
    }

    fn stream<S: AsyncRead + AsyncWrite + Send + 'static>(s: S) -> Self {
        let (r, w) = tokio::io::split(s);
        Self::with_io(Io::Stream { r: Box::new(r), w: Box::new(w) }, None)
    }

    /// The address a link uses to reach this fake.
    fn address(&self) -> Address {
        let Io::Udp { sock, .. } = &self.io else { panic!("not UDP") };
        format!("udpout:{}", sock.local_addr().unwrap()).parse().unwrap()
    }

    /// Next frame from the link (panics after `BOUND`).
    async fn recv(&mut self) -> Frame {
        timeout(BOUND, self.recv_inner()).await.expect("fake autopilot: nothing received in time")
    }

    async fn recv_inner(&mut self) -> Frame {
        let mut buf = vec![0u8; 4096];
        loop {
            if let Some(f) = self.pending.pop_front() {
                return f;
            }
            let mut out = Vec::new();
            match &mut self.io {
                Io::Udp { sock, peer } => {
                    let (n, from) = sock.recv_from(&mut buf).await.unwrap();
                    *peer = Some(from);
                    self.dec.push_datagram(&buf[..n], &mut out);
                }
                Io::Stream { r, .. } => {
                    let n = r.read(&mut buf).await.unwrap();
                    assert!(n > 0, "link closed its stream");
                    self.dec.push_stream(&buf[..n], &mut out);
                }
            }
            self.pending.extend(out);
        }
    }

    /// Next frame whose message satisfies `pred`.
    async fn recv_where(&mut self, pred: impl Fn(&MavMessage) -> bool) -> Frame {
        loop {
            let f = self.recv().await;
            if pred(&f.message) {
                return f;
            }
        }
    }

    async fn send_raw(&mut self, bytes: &[u8]) {
        match &mut self.io {
            Io::Udp { sock, peer } => {
                let to = peer.expect("fake autopilot: the link has not spoken yet");
                sock.send_to(bytes, to).await.unwrap();
            }
            Io::Stream { w, .. } => {
                w.write_all(bytes).await.unwrap();
                w.flush().await.unwrap();
            }
        }
    }

    fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        self.enc.encode(msg)
    }

    async fn send(&mut self, msg: &MavMessage) {
        let b = self.encode(msg);
        self.send_raw(&b).await;
    }

    async fn ack(&mut self, command: MavCmd, result: MavResult) {
        self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: 1,
            target_component: ONBOARD_COMPUTER_COMPONENT,
            ..Default::default()
        }))
        .await;
    }
}

fn px4_heartbeat(armed: bool, mode: Px4Mode) -> MavMessage {
    px4::heartbeat(armed, mode)
}

fn attitude(t_ms: u32, roll: f32) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t_ms, roll, ..Default::default() })
}

/// A quiet config: no stream requests, short command timeouts.
fn config(address: Address) -> LinkConfig {
    let mut c = LinkConfig::new(address);
    c.streams.clear();
    c.command = CommandConfig { ack_timeout: Duration::from_millis(100), retries: 3, in_progress_timeout: Duration::from_millis(500), final_ack_window: Duration::from_millis(30) };
    c
}

/// Link + fake over UDP; the fake has heard the link's first heartbeat.
async fn udp_pair(cfg: impl FnOnce(Address) -> LinkConfig, key: Option<SigningKey>) -> (Link, Fake) {
    let mut fake = Fake::udp(key).await;
    let link = Link::connect(cfg(fake.address())).await.unwrap();
    fake.recv_where(|m| matches!(m, MavMessage::HEARTBEAT(_))).await;
    (link, fake)
}

async fn wait_state(link: &LinkHandle, pred: impl FnMut(&VehicleState) -> bool) -> VehicleState {
    let mut rx = link.state();
    let r = timeout(BOUND, rx.wait_for(pred)).await.expect("state not reached in time").unwrap();
    r.clone()
}

#[test]
fn defaults_follow_the_spec() {
    let c = LinkConfig::new("udpin:0.0.0.0:14540".parse().unwrap());
    assert_eq!((c.system_id, c.component_id, c.target_system, c.target_component), (1, 191, 1, 1));
    assert_eq!(c.heartbeat_period, Duration::from_secs(1));
    let rates: Vec<_> = c.streams.iter().map(|s| (s.message_id, s.rate_hz)).collect();
    assert_eq!(rates, vec![(30, 50.0), (32, 30.0), (132, 20.0), (245, 5.0)]);
    assert_eq!(c.setpoint_frame, SetpointFrame::BodyNed);
}

#[tokio::test(start_paused = true)]
async fn heartbeat_at_1_hz_as_onboard_controller() {
    let (a, b) = tokio::io::duplex(1 << 16);
    let _link = Link::over_stream(LinkConfig::new("serial:/dev/null:1".parse().unwrap()), a).unwrap();
    let mut fake = Fake::stream(b);
    let mut times = Vec::new();
    let t0 = Instant::now();
    while times.len() < 5 {
        let f = fake.recv_where(|m| matches!(m, MavMessage::HEARTBEAT(_))).await;
        let MavMessage::HEARTBEAT(hb) = &f.message else { unreachable!() };
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
        assert_eq!((f.header.system_id, f.header.component_id), (1, 191));
        times.push(Instant::now() - t0);
    }
    for (i, t) in times.iter().enumerate() {
        let expected = Duration::from_secs(i as u64);
        assert!(t.abs_diff(expected) < Duration::from_millis(10), "heartbeat {i} at {t:?}");
    }
}

#[tokio::test]
async fn command_accepted() {
    let (link, mut fake) = udp_pair(config, None).await;
    let (outcome, ()) = tokio::join!(link.command(px4::arm(true, false)), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        assert_eq!((c.command, c.param1, c.target_system, c.target_component, c.confirmation), (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 1, 1, 0));
        // An ack for another command first: must be ignored.
        fake.ack(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED).await;
        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
    });
    assert_eq!(outcome.unwrap(), CommandOutcome::Accepted);
}

#[tokio::test]
async fn command_refused_with_its_result() {
    let (link, mut fake) = udp_pair(config, None).await;
    let (outcome, ()) = tokio::join!(link.command(px4::set_mode(Px4Mode::OFFBOARD)), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        assert_eq!((c.param1, c.param2, c.param3), (1.0, 6.0, 0.0), "custom mode, main 6");
        fake.ack(c.command, MavResult::MAV_RESULT_TEMPORARILY_REJECTED).await;
    });
    assert_eq!(
        outcome.unwrap(),
        CommandOutcome::Refused { result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED, result_param2: 0 }
    );
}

#[tokio::test]
async fn the_last_of_two_final_acks_is_the_outcome() {
    // PX4 main: DO_SET_MODE gets an unconditional ACCEPTED from the MAVLink receiver, then
    // commander's real answer 2-4 ms later (AUTOPILOTS.md). The second one is the truth.
    let (link, mut fake) = udp_pair(config, None).await;
    let (outcome, ()) = tokio::join!(link.command(px4::set_mode(Px4Mode::OFFBOARD)), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
        tokio::time::sleep(Duration::from_millis(3)).await;
        fake.ack(c.command, MavResult::MAV_RESULT_TEMPORARILY_REJECTED).await;
    });
    assert_eq!(outcome.unwrap(), CommandOutcome::Refused { result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED, result_param2: 0 });
    // And the other way round: a refusal corrected by an ACCEPTED is accepted.
    let (outcome, ()) = tokio::join!(link.command(px4::set_mode(Px4Mode::HOLD)), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        fake.ack(c.command, MavResult::MAV_RESULT_TEMPORARILY_REJECTED).await;
        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
    });
    assert_eq!(outcome.unwrap(), CommandOutcome::Accepted);
    // A single ack still ends the command, one window (30 ms here) after it.
    let t0 = Instant::now();
    let (outcome, ()) = tokio::join!(link.command(px4::arm(true, false)), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
    });
    assert_eq!(outcome.unwrap(), CommandOutcome::Accepted);
    assert!(t0.elapsed() >= Duration::from_millis(30), "the window was waited");
}

#[tokio::test]
async fn command_in_progress_then_accepted_without_resend() {
    let (link, mut fake) = udp_pair(config, None).await;
    let (outcome, longs) = tokio::join!(link.command(Command::new(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7])), async {
        let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
        let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
        fake.ack(c.command, MavResult::MAV_RESULT_IN_PROGRESS).await;
        // Longer than ack_timeout (100 ms), shorter than in_progress_timeout (500 ms).
        let until = Instant::now() + Duration::from_millis(300);
        let mut longs = 1;
        while let Ok(f) = tokio::time::timeout_at(until, fake.recv_inner()).await {
            longs += matches!(f.message, MavMessage::COMMAND_LONG(_)) as u32;
        }
        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
        longs
    });
    assert_eq!(outcome.unwrap(), CommandOutcome::Accepted);
    assert_eq!(longs, 1, "no re-send while IN_PROGRESS");
}

#[tokio::test]
async fn command_without_ack_retries_with_confirmation_then_times_out() {
    let (link, mut fake) = udp_pair(config, None).await;
    let t0 = Instant::now();
    let (outcome, confirmations) = tokio::join!(link.command(px4::arm(true, false)), async {
        let mut seen = Vec::new();
        while seen.len() < 4 {
            let f = fake.recv_where(|m| matches!(m, MavMessage::COMMAND_LONG(_))).await;
            let MavMessage::COMMAND_LONG(c) = f.message else { unreachable!() };
            seen.push(c.confirmation);
        }
        seen
    });
    assert_eq!(confirmations, vec![0, 1, 2, 3]);
    assert_eq!(outcome.unwrap(), CommandOutcome::TimedOut { attempts: 4, in_progress: false });
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(400) && took < Duration::from_secs(2), "{took:?}");
}

/// Sends valid ATTITUDE frames with garbage, truncated and CRC-bad frames between them; checks
/// that every valid one arrives and the rest is counted.
async fn garbage_mix(link: &LinkHandle, fake: &mut Fake, datagrams: bool) {
    let mut frames = link.frames();
    let n_valid = 20u32;
    let mut expected_truncated = 0;
    for i in 0..n_valid {
        let good = fake.encode(&attitude(1000 + i, i as f32 * 0.01));
        let mut bad_crc = fake.encode(&attitude(5000, 0.5));
        let k = bad_crc.len() - 1;
        bad_crc[k] ^= 0x5A;
        let truncated = fake.encode(&attitude(6000, 0.6));
        let noise: Vec<u8> = (0..(i as usize % 7 + 3)).map(|j| (j as u8).wrapping_mul(37) ^ 0xFD).collect();
        if datagrams {
            // The noise starts with 0xFD and is shorter than a header: a truncated frame too.
            fake.send_raw(&noise).await;
            expected_truncated += 1;
            fake.send_raw(&bad_crc).await;
            fake.send_raw(&truncated[..truncated.len() / 2]).await;
            expected_truncated += 1;
            // One datagram with garbage around a valid frame.
            let mut dg = noise.clone();
            dg.extend_from_slice(&good);
            dg.extend_from_slice(&[0xFD, 0x01]);
            fake.send_raw(&dg).await;
            expected_truncated += 1;
        } else {
            let mut s = noise.clone();
            s.extend_from_slice(&bad_crc);
            s.extend_from_slice(&truncated[..truncated.len() / 2]);
            s.extend_from_slice(&good);
            fake.send_raw(&s).await;
        }
    }
    let mut got = 0;
    while got < n_valid {
        let f = timeout(BOUND, frames.recv()).await.expect("valid frames lost").unwrap();
        if let MavMessage::ATTITUDE(a) = &f.message {
            assert_eq!(a.time_boot_ms, 1000 + got, "in order, none lost");
            got += 1;
        }
    }
    let s = link.stats();
    assert_eq!(s.rx_frames, n_valid as u64, "{s:?}");
    assert!(s.crc_errors >= n_valid as u64, "{s:?}");
    assert!(s.garbage_bytes > 0, "{s:?}");
    if datagrams {
        assert_eq!(s.truncated_frames, expected_truncated, "{s:?}");
    }
}

#[tokio::test]
async fn garbage_truncated_and_crc_bad_datagrams_are_skipped_and_counted() {
    let (link, mut fake) = udp_pair(config, None).await;
    garbage_mix(&link, &mut fake, true).await;
    // The link still works both ways afterwards.
    fake.send(&px4_heartbeat(false, Px4Mode::HOLD)).await;
    wait_state(&link, |s| s.link == LinkStatus::Up).await;
}

#[tokio::test]
async fn garbage_on_a_serial_pty_is_skipped_and_counted() {
    let (a, b) = tokio_serial::SerialStream::pair().expect("pty pair");
    let link = Link::over_stream(config("serial:/dev/pts/x:921600".parse().unwrap()), a).unwrap();
    let mut fake = Fake::stream(b);
    garbage_mix(&link, &mut fake, false).await;
}

#[tokio::test(start_paused = true)]
async fn link_loss_and_return_and_reboot_re_ask_streams() {
    let (a, b) = tokio::io::duplex(1 << 16);
    let mut cfg = LinkConfig::new("serial:/dev/null:1".parse().unwrap());
    cfg.streams = vec![StreamRequest { message_id: 30, rate_hz: 50.0 }];
    let link = Link::over_stream(cfg, a).unwrap();
    let mut events = link.events();
    let mut fake = Fake::stream(b);

    // The fake autopilot: heartbeats at 1 Hz, acks SET_MESSAGE_INTERVAL; returns the number of
    // interval requests it answered.
    async fn beat_for(fake: &mut Fake, beats: u32, t_boot_ms: u32) -> u32 {
        let mut asked = 0;
        for i in 0..beats {
            fake.send(&px4_heartbeat(false, Px4Mode::HOLD)).await;
            fake.send(&attitude(t_boot_ms + i * 1000, 0.0)).await;
            let until = Instant::now() + Duration::from_secs(1);
            while let Ok(f) = tokio::time::timeout_at(until, fake.recv_inner()).await {
                if let MavMessage::COMMAND_LONG(c) = &f.message {
                    assert_eq!((c.command, c.param1, c.param2), (MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 20_000.0));
                    fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
                    asked += 1;
                }
            }
        }
        asked
    }

    assert_eq!(beat_for(&mut fake, 3, 10_000).await, 1, "asked once on first heartbeat");
    assert_eq!(events.recv().await.unwrap(), LinkEvent::Found);
    // Silence: lost 3 s after the last heartbeat (which was 1 s ago), within one 50 ms tick.
    let last_hb = Instant::now() - Duration::from_secs(1);
    assert_eq!(timeout(BOUND, events.recv()).await.unwrap().unwrap(), LinkEvent::Lost);
    let lost_after = Instant::now() - last_hb;
    assert!(lost_after >= Duration::from_secs(3) && lost_after <= Duration::from_millis(3060), "{lost_after:?}");
    assert_eq!(link.state().borrow().link, LinkStatus::Lost);
    // Back (same boot): regained, streams asked again.
    assert_eq!(beat_for(&mut fake, 2, 20_000).await, 1);
    assert_eq!(events.recv().await.unwrap(), LinkEvent::Regained);
    // A reboot within the loss time: time_boot_ms goes backwards.
    assert_eq!(beat_for(&mut fake, 2, 100).await, 1);
    assert_eq!(events.recv().await.unwrap(), LinkEvent::Rebooted);
    assert_eq!(link.state().borrow().boots, 2);
    let reqs = link.stream_requests().borrow().clone();
    assert_eq!(reqs.len(), 1);
    assert!(reqs[0].1.is_accepted());
}

#[tokio::test]
async fn signed_link_rejects_unsigned_and_wrong_key_and_signs_what_it_sends() {
    let key = SigningKey::new([0x42; 32]);
    let k2 = key.clone();
    let mut fake = Fake::udp(Some(key.clone())).await;
    let mut cfg = config(fake.address());
    cfg.signing = Some(k2);
    let link = Link::connect(cfg).await.unwrap();
    let hb = fake.recv_where(|m| matches!(m, MavMessage::HEARTBEAT(_))).await;
    assert!(hb.signed, "our heartbeat is signed");
    assert_eq!(fake.stats.snapshot().bad_signature_rejected, 0, "and verifies with the key");

    let mut unsigned = Encoder::new(1, 1, None);
    let mut wrong = Encoder::new(1, 1, Some(Arc::new(SigningKey::new([0x43; 32]).signing_data())));
    for i in 0..3 {
        let u = unsigned.encode(&attitude(i, 0.9));
        fake.send_raw(&u).await;
        let w = wrong.encode(&attitude(i, 0.9));
        fake.send_raw(&w).await;
    }
    fake.send(&attitude(77, 0.25)).await; // signed with the right key
    let s = wait_state(&link, |s| s.attitude.is_some()).await;
    assert_eq!(s.attitude.unwrap().time_boot_ms, Some(77), "only the signed frame got through");
    let st = link.stats();
    assert_eq!((st.unsigned_rejected, st.bad_signature_rejected, st.rx_frames), (3, 3, 1), "{st:?}");
}

#[tokio::test]
async fn setpoint_type_mask_and_frame_on_the_wire() {
    let (link, mut fake) = udp_pair(config, None).await;
    let sp = Setpoint { velocity_level_mps: [1.5, -0.5, 0.3], yaw_rate_radps: 0.2 };
    link.send_setpoint(&sp).await.unwrap();
    let f = fake.recv_where(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))).await;
    // On the wire (MAVLink 2 payload, fields sorted by size): type_mask is the u16 at payload
    // offset 48, then target_system, target_component, coordinate_frame.
    let p = &f.raw[10..];
    assert_eq!(u16::from_le_bytes([p[48], p[49]]), 0x05C7);
    assert_eq!((p[50], p[51], p[52]), (1, 1, 8), "target 1/1, MAV_FRAME_BODY_NED");
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) = f.message else { unreachable!() };
    assert_eq!((m.vx, m.vy, m.vz, m.yaw_rate), (1.5, -0.5, 0.3, 0.2));

    // Streaming: at 20 Hz, intervals measured at the fake within 20 % at the median.
    assert!(matches!(link.stream_setpoints(sp, 5.0), Err(LinkError::RateTooLow(_))));
    let stream = link.stream_setpoints(sp, 20.0).unwrap();
    let mut times = Vec::new();
    while times.len() < 12 {
        fake.recv_where(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))).await;
        times.push(Instant::now());
    }
    let mut dts: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).collect();
    dts.sort_by(f64::total_cmp);
    let p50 = dts[dts.len() / 2];
    assert!((p50 - 0.05).abs() < 0.01, "p50 interval {p50}");
    assert!(stream.sent() >= 12);
    drop(stream);
}

#[tokio::test]
async fn landing_target_becomes_a_level_observation() {
    let (link, mut fake) = udp_pair(config, None).await;
    let mut targets = link.landing_targets();
    fake.send(&attitude(100, 0.0)).await;
    wait_state(&link, |s| s.attitude.is_some()).await;
    // Unsupported frame: counted, no observation.
    fake.send(&MavMessage::LANDING_TARGET(LANDING_TARGET_DATA { frame: MavFrame::MAV_FRAME_GLOBAL, ..Default::default() })).await;
    fake.send(&MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
        frame: MavFrame::MAV_FRAME_BODY_FRD,
        x: 0.4,
        y: -0.2,
        z: 2.0,
        position_valid: MavBool::MAV_BOOL_TRUE,
        ..Default::default()
    }))
    .await;
    let obs = timeout(BOUND, targets.recv()).await.unwrap().unwrap();
    assert!((obs.position_level_m - nalgebra::Vector3::new(0.4, -0.2, 2.0)).norm() < 1e-6);
    assert_eq!(obs.stamp, crate::link::landing_target::CaptureStamp::Arrival, "time_usec 0");
    assert!(link.seconds(obs.received) > 0.0 && link.seconds(obs.received) < 5.0);
    assert_eq!(link.stats().landing_target_rejected, 1);

    // LOCAL_NED stamped on the boot clock: the drone's position at the capture, not the newest.
    // The drone at x = 0 at boot 1.000 s and x = 1 at 1.100 s; the target captured at 1.050 s.
    for (t, x) in [(1000, 0.0), (1100, 1.0)] {
        fake.send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: t, x, ..Default::default() })).await;
    }
    fake.send(&attitude(1100, 0.0)).await;
    wait_state(&link, |s| s.position_ned_m.is_some_and(|p| p.value.x == 1.0)).await;
    fake.send(&MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
        time_usec: 1_050_000,
        frame: MavFrame::MAV_FRAME_LOCAL_NED,
        x: 2.0,
        z: 3.0,
        position_valid: MavBool::MAV_BOOL_TRUE,
        ..Default::default()
    }))
    .await;
    let obs = timeout(BOUND, targets.recv()).await.unwrap().unwrap();
    assert_eq!(obs.stamp, crate::link::landing_target::CaptureStamp::Boot(1.05));
    assert!((obs.position_level_m - nalgebra::Vector3::new(1.5, 0.0, 3.0)).norm() < 1e-5, "{:?}", obs.position_level_m);
}

#[tokio::test(start_paused = true)]
async fn px4_offboard_refused_without_stream_engaged_with_one_and_loss_detected() {
    let (a, b) = tokio::io::duplex(1 << 16);
    let mut cfg = LinkConfig::new("serial:/dev/null:1".parse().unwrap());
    cfg.streams.clear();
    let link = Link::over_stream(cfg, a).unwrap();
    let mut fake = Fake::stream(b);
    // A minimal PX4: OFFBOARD accepted only after > 1 s of setpoints; leaves to RTL 1 s after
    // the last one. Runs until the test ends.
    let px4 = tokio::spawn(async move {
        let mut mode = Px4Mode::HOLD;
        let mut first_sp: Option<Instant> = None;
        let mut last_sp: Option<Instant> = None;
        let mut next_hb = Instant::now();
        loop {
            let now = Instant::now();
            if mode.is_offboard() && last_sp.is_some_and(|t| now - t > Duration::from_secs(1)) {
                mode = Px4Mode::RTL;
            }
            if now >= next_hb {
                fake.send(&px4_heartbeat(true, mode)).await;
                next_hb += Duration::from_secs(1);
            }
            let Ok(f) = tokio::time::timeout_at(next_hb.min(now + Duration::from_millis(100)), fake.recv_inner()).await else { continue };
            match f.message {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => {
                    if last_sp.is_none_or(|t| now - t > Duration::from_millis(500)) {
                        first_sp = Some(now);
                    }
                    last_sp = Some(now);
                }
                MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => {
                    let streaming = first_sp.is_some_and(|t| now - t > Duration::from_secs(1))
                        && last_sp.is_some_and(|t| now - t < Duration::from_millis(500));
                    if streaming && c.param2 == 6.0 {
                        mode = Px4Mode::OFFBOARD;
                        fake.ack(c.command, MavResult::MAV_RESULT_ACCEPTED).await;
                        fake.send(&px4_heartbeat(true, mode)).await;
                    } else {
                        fake.ack(c.command, MavResult::MAV_RESULT_TEMPORARILY_REJECTED).await;
                    }
                }
                _ => {}
            }
        }
    });
    wait_state(&link, |s| s.px4_mode == Some(Px4Mode::HOLD)).await;
    let refused = link.command(px4::set_mode(Px4Mode::OFFBOARD)).await.unwrap();
    assert!(matches!(refused, CommandOutcome::Refused { result: MavResult::MAV_RESULT_TEMPORARILY_REJECTED, .. }));

    let stream = link.stream_setpoints(Setpoint::default(), 20.0).unwrap();
    let t0 = Instant::now();
    let outcome = px4::enter_offboard(&link, &stream, &px4::OffboardConfig::default()).await.unwrap();
    assert_eq!(outcome, px4::OffboardOutcome::Engaged);
    assert!(Instant::now() - t0 >= Duration::from_millis(1200), "streamed first");

    let mut state = link.state();
    drop(stream);
    let stopped = Instant::now();
    let loss = timeout(Duration::from_secs(5), px4::offboard_lost(&mut state)).await.unwrap().unwrap();
    assert_eq!(loss, px4::OffboardLoss::ModeChanged(Px4Mode::RTL));
    let after = Instant::now() - stopped;
    assert!(after > Duration::from_secs(1) && after < Duration::from_millis(2100), "{after:?}");
    px4.abort();
}

#[tokio::test]
async fn tlog_records_everything_in_pymavlink_format() {
    let dir = std::env::temp_dir().join(format!("boatland-tlog-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("link.tlog");
    let p2 = path.clone();
    let (link, mut fake) = udp_pair(
        move |a| {
            let mut c = config(a);
            c.tlog = Some(p2);
            c
        },
        None,
    )
    .await;
    for i in 0..5 {
        fake.send(&attitude(i, 0.0)).await;
    }
    wait_state(&link, |s| s.attitude.is_some_and(|a| a.time_boot_ms == Some(4))).await;
    let before = link.stats();
    tokio::time::sleep(Duration::from_millis(120)).await; // the receive task flushes every 50 ms
    let bytes = std::fs::read(&path).unwrap();
    let after = link.stats();
    // Records: 8-byte big-endian µs timestamp + one frame.
    let (mut pos, mut n, mut last_ts) = (0, 0u64, 0u64);
    let stats = Arc::new(LinkStats::default());
    let mut dec = Decoder::new(Arc::clone(&stats), None);
    while pos < bytes.len() {
        let ts = u64::from_be_bytes(bytes[pos..pos + 8].try_into().unwrap());
        assert!(ts >= last_ts && ts > 1_600_000_000_000_000, "unix µs, monotone: {ts}");
        last_ts = ts;
        let len = 12 + bytes[pos + 9] as usize + if bytes[pos + 10] & 1 != 0 { 13 } else { 0 };
        let mut out = Vec::new();
        dec.push_datagram(&bytes[pos + 8..pos + 8 + len], &mut out);
        assert_eq!(out.len(), 1);
        pos += 8 + len;
        n += 1;
    }
    // Every frame sent and received (a heartbeat may go out between the two snapshots).
    assert!(n >= before.tx_frames + before.rx_frames && n <= after.tx_frames + after.rx_frames, "{n} {before:?}");
    drop(link);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 12's forged HEARTBEAT: sys/comp 1/1, AUTO.LOITER, sent to a `udpout` link's port from
/// another socket. The link reads only its autopilot's address: the state stays OFFBOARD and the
/// datagrams are counted, not decoded.
#[tokio::test]
async fn a_udpout_link_ignores_datagrams_from_other_addresses() {
    let (link, mut fake) = udp_pair(config, None).await;
    let h = link.handle();
    fake.send(&px4_heartbeat(true, Px4Mode::OFFBOARD)).await;
    wait_state(&h, |s| s.px4_mode == Some(Px4Mode::OFFBOARD)).await;
    let port = link.local_addr().expect("a udp link's local address").port();
    let forger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut enc = Encoder::new(1, 1, None);
    let forged = enc.encode(&px4_heartbeat(true, Px4Mode::HOLD));
    for _ in 0..5 {
        forger.send_to(&forged, ("127.0.0.1", port)).await.unwrap();
    }
    // The real autopilot still speaks (its frames are read), the forger's are not.
    let rx_before = h.stats().rx_frames;
    for _ in 0..20 {
        fake.send(&px4_heartbeat(true, Px4Mode::OFFBOARD)).await;
        tokio::time::sleep(Duration::from_millis(5)).await;
        if h.stats().foreign_datagrams == 5 && h.stats().rx_frames > rx_before {
            break;
        }
    }
    let stats = h.stats();
    assert_eq!(stats.foreign_datagrams, 5);
    assert!(stats.rx_frames > rx_before);
    assert_eq!(h.state().borrow().px4_mode, Some(Px4Mode::OFFBOARD));
}

#[tokio::test]
async fn a_udpin_link_pins_its_autopilot_and_trusts_targets_from_its_system_only() {
    let link = Link::connect(config("udpin:127.0.0.1:0".parse().unwrap())).await.unwrap();
    let h = link.handle();
    let mut targets = h.landing_targets();
    let port = link.local_addr().expect("a udp link's local address").port();
    let autopilot = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let forger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (mut ap, mut fg) = (Encoder::new(1, 1, None), Encoder::new(1, 1, None));
    autopilot.send_to(&ap.encode(&px4_heartbeat(true, Px4Mode::OFFBOARD)), ("127.0.0.1", port)).await.unwrap();
    wait_state(&h, |s| s.px4_mode == Some(Px4Mode::OFFBOARD)).await;

    // The autopilot's ids from another address, while the autopilot is heard: dropped.
    for _ in 0..5 {
        forger.send_to(&fg.encode(&px4_heartbeat(true, Px4Mode::HOLD)), ("127.0.0.1", port)).await.unwrap();
    }
    let t0 = Instant::now();
    while h.stats().foreign_datagrams < 5 {
        assert!(t0.elapsed() < BOUND, "forged datagrams not counted: {:?}", h.stats());
        autopilot.send_to(&ap.encode(&px4_heartbeat(true, Px4Mode::OFFBOARD)), ("127.0.0.1", port)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert_eq!(h.state().borrow().px4_mode, Some(Px4Mode::OFFBOARD), "a forged heartbeat changed the mode");

    // LANDING_TARGET from another system, even through the autopilot's address: ignored; from
    // the autopilot's system (a detector component of the vehicle): taken.
    let target = |x: f32| {
        MavMessage::LANDING_TARGET(LANDING_TARGET_DATA {
            frame: MavFrame::MAV_FRAME_BODY_FRD,
            x,
            z: 2.0,
            position_valid: MavBool::MAV_BOOL_TRUE,
            ..Default::default()
        })
    };
    autopilot.send_to(&ap.encode(&attitude(100, 0.0)), ("127.0.0.1", port)).await.unwrap();
    wait_state(&h, |s| s.attitude.is_some()).await;
    let mut stranger = Encoder::new(99, 1, None);
    autopilot.send_to(&stranger.encode(&target(9.0)), ("127.0.0.1", port)).await.unwrap();
    let mut detector = Encoder::new(1, 100, None);
    autopilot.send_to(&detector.encode(&target(0.5)), ("127.0.0.1", port)).await.unwrap();
    let obs = timeout(BOUND, targets.recv()).await.unwrap().unwrap();
    assert!((obs.position_level_m.x - 0.5).abs() < 1e-6, "the first observation is the vehicle's own: {obs:?}");
    assert_eq!(h.stats().landing_target_untrusted, 1);
}
