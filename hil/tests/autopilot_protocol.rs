//! The mock autopilot's command protocol and streams, against the link layer as the client,
//! over real UDP on loopback: every command acked once as PX4 would (refusals included) except
//! DO_SET_MODE (two acks: ACCEPTED, then the real result), the OFFBOARD rules and the
//! offboard-loss failsafe, REQUEST_MESSAGE ordering, message intervals; an unknown command id
//! answered UNSUPPORTED, messages outside our dialect on the wire, HIL_STATE_QUATERNION on
//! request, the boot clock's rate error, AMSL take-off.

mod autopilot_common;

use std::collections::HashMap;
use std::time::Duration;

use autopilot_common::{link_to, wait_state, MockProcess};
use boatland::link::dialect::{MavAutopilot, MavCmd, MavLandedState, MavResult, MavType};
use boatland::link::px4::{self, OffboardConfig, OffboardLoss, OffboardOutcome};
use boatland::link::{Command, CommandOutcome, MavMessage, Px4Mode, StreamRequest};
use boatland::types::Setpoint;
use tokio::time::Instant;

fn refused(r: MavResult) -> CommandOutcome {
    CommandOutcome::Refused { result: r, result_param2: 0 }
}

#[tokio::test]
async fn commands_acked_once_as_px4_offboard_rules_and_failsafe() {
    let mock = MockProcess::spawn(&[]);
    let link = link_to(mock.addr, |c| c.streams = vec![]).await;
    // Count acks per command, and remember the order of frames for REQUEST_MESSAGE.
    let mut frames = link.frames();
    let log = tokio::spawn(async move {
        let mut acks: HashMap<u32, u32> = HashMap::new();
        let mut order = Vec::new();
        while let Ok(f) = frames.recv().await {
            match &f.message {
                MavMessage::COMMAND_ACK(a) => {
                    *acks.entry(a.command as u32).or_default() += 1;
                    if a.command == MavCmd::MAV_CMD_DO_SET_MODE {
                        SET_MODE_ACK_COUNT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    }
                    order.push(("ack", a.command as u32, a.result as u32, Instant::now()));
                }
                MavMessage::AUTOPILOT_VERSION(_) => order.push(("autopilot_version", 148, 0, Instant::now())),
                _ => {}
            }
            if order.len() > 10_000 {
                break;
            }
        }
        (acks, order)
    });
    let s = wait_state(&link, "the first heartbeat", Duration::from_secs(5), |s| s.heartbeat.is_some()).await;
    let hb = s.heartbeat.unwrap().value;
    assert_eq!((hb.mavtype, hb.autopilot), (MavType::MAV_TYPE_QUADROTOR, MavAutopilot::MAV_AUTOPILOT_PX4));
    assert_eq!(s.px4_mode, Some(Px4Mode::HOLD), "boots in Hold (AUTO.LOITER)");
    assert_eq!(s.armed, Some(false));
    let s = wait_state(&link, "landed state", Duration::from_secs(2), |s| s.landed_state.is_some()).await;
    assert_eq!(s.landed_state.unwrap().value, MavLandedState::MAV_LANDED_STATE_ON_GROUND);

    // DO_SET_MODE gets two acks (the first ACCEPTED); the link returns on the first, so its
    // outcome says nothing: the real results are checked from the frames at the end.
    let sent = std::cell::Cell::new(0u32);
    let set_modes = std::cell::Cell::new(0u32);
    let run = |c: Command| {
        sent.set(sent.get() + 1);
        if c.command == MavCmd::MAV_CMD_DO_SET_MODE {
            set_modes.set(set_modes.get() + 1);
        }
        let link = link.clone();
        async move {
            let t0 = Instant::now();
            let r = link.command(c).await.unwrap();
            (r, t0.elapsed())
        }
    };

    // Disarmed: any mode is accepted, OFFBOARD included; the heartbeat shows it within 0.2 s.
    let (_, rtt) = run(px4::set_mode(Px4Mode::OFFBOARD)).await;
    println!("command round trip (DO_SET_MODE): {:.3} ms", rtt.as_secs_f64() * 1e3);
    wait_state(&link, "OFFBOARD in the heartbeat", Duration::from_millis(200), |s| s.px4_mode == Some(Px4Mode::OFFBOARD)).await;
    // ... but arming there is refused while no setpoints stream; 21196 forces it.
    assert_eq!(run(px4::arm(true, false)).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    assert_eq!(run(px4::arm(true, true)).await.0, CommandOutcome::Accepted);
    wait_state(&link, "armed", Duration::from_millis(200), |s| s.armed == Some(true)).await;
    assert_eq!(run(px4::arm(false, false)).await.0, CommandOutcome::Accepted);
    run(px4::set_mode(Px4Mode::HOLD)).await;
    wait_state(&link, "Hold in the heartbeat", Duration::from_millis(200), |s| s.px4_mode == Some(Px4Mode::HOLD)).await;
    // NAV_TAKEOFF / NAV_LAND need an armed vehicle.
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN])).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7])).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    // Arming in Hold is accepted at once.
    assert_eq!(run(px4::arm(true, false)).await.0, CommandOutcome::Accepted);
    // Armed, OFFBOARD without a stream: ACCEPTED, then TEMPORARILY_REJECTED (checked below).
    run(px4::set_mode(Px4Mode::OFFBOARD)).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(link.state().borrow().px4_mode, Some(Px4Mode::HOLD), "still in Hold");
    // With a 20 Hz stream for 1.2 s: accepted, and the heartbeat shows it.
    let stream = link.stream_setpoints(Setpoint::default(), 20.0).unwrap();
    let before = set_mode_acks();
    let out = px4::enter_offboard(&link, &stream, &OffboardConfig::default()).await.unwrap();
    assert_eq!(out, OffboardOutcome::Engaged);
    // However many DO_SET_MODE enter_offboard sent (it may retry), count them from the acks.
    tokio::time::sleep(Duration::from_millis(50)).await;
    let n = (set_mode_acks() - before) / 2;
    sent.set(sent.get() + n);
    set_modes.set(set_modes.get() + n);
    // The other commands.
    assert_eq!(run(Command::set_message_interval(0, 10.0)).await.0, refused(MavResult::MAV_RESULT_FAILED), "HEARTBEAT's interval is fixed");
    assert_eq!(run(Command::set_message_interval(30, 10.0)).await.0, CommandOutcome::Accepted);
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])).await.0, CommandOutcome::Accepted);
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_DO_SET_SERVO, [1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0])).await.0, refused(MavResult::MAV_RESULT_UNSUPPORTED));
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_BOATLAND_LANDING, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])).await.0, refused(MavResult::MAV_RESULT_UNSUPPORTED), "the landing command is the companion's, not the autopilot's");
    // Addressed to the companion (191): not the autopilot's to ack (PX4 routes, never acks it).
    let r = link.command_to(Command::new(MavCmd::MAV_CMD_BOATLAND_LANDING, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 1, 191).await.unwrap();
    assert!(matches!(r, CommandOutcome::TimedOut { .. }), "{r:?}");

    // Offboard loss: stop the stream; RTL (no RC) is seen 1.2-2 s after the last setpoint.
    let mut state = link.state();
    drop(stream);
    let stopped = Instant::now();
    let loss = tokio::time::timeout(Duration::from_secs(4), px4::offboard_lost(&mut state)).await.expect("failsafe within 4 s").unwrap();
    let after = stopped.elapsed().as_secs_f64();
    assert_eq!(loss, OffboardLoss::ModeChanged(Px4Mode::RTL));
    assert!((1.0..=2.1).contains(&after), "failsafe seen {after:.2} s after the last setpoint");
    println!("offboard-loss failsafe seen {after:.2} s after the last setpoint");

    tokio::time::sleep(Duration::from_millis(100)).await;
    let summary = mock.terminate();
    let (acks, order) = { drop(link); log.await.unwrap() };
    let total: u32 = acks.values().sum();
    assert_eq!(total, sent.get() + set_modes.get(), "one ack per command addressed to the autopilot, two per DO_SET_MODE: {acks:?}");
    assert_eq!(summary["commands"].as_u64().unwrap() + set_modes.get() as u64, summary["acks"].as_u64().unwrap(), "{summary}");
    // DO_SET_MODE: pairs, an unconditional ACCEPTED then the real result, a few ms apart (PX4: 2-4).
    let sm: Vec<_> = order.iter().filter(|o| o.0 == "ack" && o.1 == MavCmd::MAV_CMD_DO_SET_MODE as u32).collect();
    assert_eq!(sm.len() as u32, 2 * set_modes.get(), "{sm:?}");
    let accepted = MavResult::MAV_RESULT_ACCEPTED as u32;
    let results: Vec<(u32, u32)> = sm.chunks(2).map(|p| (p[0].2, p[1].2)).collect();
    assert!(results.iter().all(|r| r.0 == accepted), "{results:?}");
    let gaps: Vec<f64> = sm.chunks(2).map(|p| p[1].3.duration_since(p[0].3).as_secs_f64() * 1e3).collect();
    assert!(gaps.iter().all(|g| (1.0..=25.0).contains(g)), "second acks {gaps:?} ms after the first");
    println!("DO_SET_MODE second ack after {gaps:.1?} ms; results {results:?}");
    // disarmed OFFBOARD, HOLD: accepted; armed OFFBOARD without a stream: TEMPORARILY_REJECTED.
    assert_eq!(results[0].1, accepted);
    assert_eq!(results[1].1, accepted);
    assert_eq!(results[2].1, MavResult::MAV_RESULT_TEMPORARILY_REJECTED as u32);
    assert_eq!(results.last().unwrap().1, accepted, "OFFBOARD with a stream");
    assert_eq!(summary["commands_not_for_us"].as_u64(), Some(2), "both attempts to 191 were not ours");
    // REQUEST_MESSAGE: the message first, its ack ~10 ms later.
    let i = order.iter().position(|o| o.0 == "autopilot_version").expect("AUTOPILOT_VERSION arrived");
    let (_, _, _, t_msg) = order[i];
    let ack = order[i..].iter().find(|o| o.0 == "ack" && o.1 == MavCmd::MAV_CMD_REQUEST_MESSAGE as u32).expect("its ack after it");
    let gap = ack.3.duration_since(t_msg).as_secs_f64() * 1e3;
    assert!((5.0..=30.0).contains(&gap), "ack {gap:.1} ms after the message");
}

#[tokio::test]
async fn message_intervals_honoured_within_20_percent() {
    let mock = MockProcess::spawn(&[]);
    let streams = vec![
        StreamRequest { message_id: 30, rate_hz: 50.0 },
        StreamRequest { message_id: 32, rate_hz: 30.0 },
        StreamRequest { message_id: 132, rate_hz: 20.0 },
        StreamRequest { message_id: 245, rate_hz: 5.0 },
    ];
    let link = link_to(mock.addr, |c| c.streams = streams.clone()).await;
    let mut req = link.stream_requests();
    let r = tokio::time::timeout(Duration::from_secs(5), req.wait_for(|r| r.len() == 4)).await.unwrap().unwrap().clone();
    assert!(r.iter().all(|(_, o)| o.is_accepted()), "{r:?}");
    async fn rates(link: &boatland::link::LinkHandle, secs: f64) -> HashMap<u32, f64> {
        let mut frames = link.frames();
        let mut n: HashMap<u32, u32> = HashMap::new();
        let end = Instant::now() + Duration::from_secs_f64(secs);
        while let Ok(Ok(f)) = tokio::time::timeout_at(end, frames.recv()).await {
            let id = match f.message {
                MavMessage::HEARTBEAT(_) => 0,
                MavMessage::SYS_STATUS(_) => 1,
                MavMessage::ATTITUDE(_) => 30,
                MavMessage::LOCAL_POSITION_NED(_) => 32,
                MavMessage::DISTANCE_SENSOR(_) => 132,
                MavMessage::EXTENDED_SYS_STATE(_) => 245,
                MavMessage::BOATLAND_SIM_TRUTH(_) => 42101,
                _ => continue,
            };
            *n.entry(id).or_default() += 1;
        }
        n.into_iter().map(|(k, v)| (k, v as f64 / secs)).collect()
    }
    let within = |got: Option<&f64>, want: f64| got.is_some_and(|g| (g - want).abs() <= 0.2 * want);
    let m = rates(&link, 4.0).await;
    println!("measured rates (Hz): {m:?}");
    for (id, want) in [(30, 50.0), (32, 30.0), (132, 20.0), (245, 5.0), (1, 5.0), (42101, 10.0)] {
        assert!(within(m.get(&id), want), "message {id}: {:?} Hz, asked {want}", m.get(&id));
    }
    assert!(m.get(&0).is_some_and(|&h| (0.5..=1.5).contains(&h)), "HEARTBEAT at 1 Hz: {:?}", m.get(&0));
    // Change two and disable one.
    assert!(link.command(Command::set_message_interval(30, 10.0)).await.unwrap().is_accepted());
    assert!(link.command(Command::set_message_interval(132, 40.0)).await.unwrap().is_accepted());
    assert!(link.command(Command::set_message_interval(32, -1.0)).await.unwrap().is_accepted());
    let m = rates(&link, 3.0).await;
    assert!(within(m.get(&30), 10.0) && within(m.get(&132), 40.0), "{m:?}");
    // At most the one sample that was already in the telemetry-latency line.
    assert!(m.get(&32).map_or(0.0, |r| r * 3.0) <= 1.0, "LOCAL_POSITION_NED disabled: {m:?}");
    let summary = mock.terminate();
    println!("mock CPU at real time: {:?} % of one core", summary["cpu_percent"]);
}

/// DO_SET_MODE acks the log task has seen so far.
static SET_MODE_ACK_COUNT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

fn set_mode_acks() -> u32 {
    SET_MODE_ACK_COUNT.load(std::sync::atomic::Ordering::SeqCst)
}

/// What a raw client (plain UDP, our codec) saw from the mock.
#[derive(Default)]
struct Seen {
    counts: HashMap<u32, u32>,
    /// `(arrival, time_boot_ms)` of every ATTITUDE.
    attitude_times: Vec<(std::time::Instant, u32)>,
    distance: Option<boatland::link::dialect::DISTANCE_SENSOR_DATA>,
    global_alt_mm: Option<i32>,
    capabilities: Option<u64>,
    /// `(command, result)` of acks that only a raw reading finds (ids our dialect lacks).
    raw_acks: Vec<(u16, u8)>,
}

fn read_for(sock: &std::net::UdpSocket, decoder: &mut boatland::link::frame::Decoder, secs: f64, seen: &mut Seen) {
    let end = std::time::Instant::now() + Duration::from_secs_f64(secs);
    let mut buf = vec![0u8; 65_536];
    let mut frames = Vec::new();
    while std::time::Instant::now() < end {
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let now = std::time::Instant::now();
        let bytes = &buf[..n];
        // Raw scan: every frame's id (also those our dialect does not know), and raw acks.
        let mut i = 0;
        while i + 12 <= n {
            if bytes[i] != 0xFD {
                i += 1;
                continue;
            }
            let len = bytes[i + 1] as usize;
            let id = u32::from_le_bytes([bytes[i + 7], bytes[i + 8], bytes[i + 9], 0]);
            if i + 12 + len > n {
                break;
            }
            *seen.counts.entry(id).or_default() += 1;
            if id == 77 {
                let mut p = [0u8; 10];
                p[..len.min(10)].copy_from_slice(&bytes[i + 10..i + 10 + len.min(10)]);
                seen.raw_acks.push((u16::from_le_bytes([p[0], p[1]]), p[2]));
            }
            i += 12 + len;
        }
        frames.clear();
        decoder.push_datagram(bytes, &mut frames);
        for f in &frames {
            match &f.message {
                MavMessage::ATTITUDE(a) => seen.attitude_times.push((now, a.time_boot_ms)),
                MavMessage::DISTANCE_SENSOR(d) => seen.distance = Some(d.clone()),
                MavMessage::GLOBAL_POSITION_INT(g) => seen.global_alt_mm = Some(g.alt),
                MavMessage::AUTOPILOT_VERSION(v) => seen.capabilities = Some(v.capabilities.bits()),
                _ => {}
            }
        }
    }
}

#[test]
fn px4_quirks_on_the_wire() {
    use boatland::link::dialect::*;
    use boatland::link::frame::{Decoder, Encoder, LinkStats};
    use boatland_hil::autopilot::raw;
    let mock = MockProcess::spawn(&[]);
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(mock.addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let mut enc = Encoder::new(255, 190, None);
    let stats = std::sync::Arc::new(LinkStats::default());
    let mut dec = Decoder::new(std::sync::Arc::clone(&stats), None);
    let command = |enc: &mut Encoder, cmd: MavCmd, p: [f32; 7]| {
        enc.encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: cmd,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }))
    };
    sock.send(&enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))).unwrap();
    let mut seen = Seen::default();
    read_for(&sock, &mut dec, 4.0, &mut seen);
    // Messages outside our dialect, as PX4 streams them; our decoder counts and skips them.
    for id in [8, 380, 411, 436] {
        assert!(seen.counts.get(&id).copied().unwrap_or(0) >= 1, "id {id}: {:?}", seen.counts.get(&id));
    }
    assert!(stats.snapshot().unknown_messages >= 4);
    // And the common ones the daemon ignores.
    for id in [331, 74, 24, 2] {
        assert!(seen.counts.get(&id).copied().unwrap_or(0) >= 1, "id {id} missing: {:?}", seen.counts);
    }
    assert_eq!(seen.counts.get(&115), None, "HIL_STATE_QUATERNION is off by default");
    // On the ground DISTANCE_SENSOR reads 0 cm (below its 5 cm minimum), laser, 5..4000 cm.
    let d = seen.distance.clone().expect("DISTANCE_SENSOR");
    assert_eq!((d.current_distance, d.min_distance, d.max_distance), (0, 5, 4000));
    assert_eq!(d.mavtype, MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER);
    // Home at 489 m AMSL (the estimate's error is centimetres).
    let alt = seen.global_alt_mm.expect("GLOBAL_POSITION_INT") as f64 / 1000.0;
    assert!((alt - 489.0).abs() < 0.5, "alt {alt}");
    // The boot clock runs 0.6 % slow: over the 4 s, ~24 ms short of the wall clock.
    let (a0, b0) = seen.attitude_times[10];
    let (a1, b1) = *seen.attitude_times.last().unwrap();
    let rate = (b1 - b0) as f64 / 1000.0 / a1.duration_since(a0).as_secs_f64() - 1.0;
    println!("boot clock rate error {:.2} % over {:.1} s", rate * 100.0, a1.duration_since(a0).as_secs_f64());
    assert!((-0.0100..=-0.0025).contains(&rate), "{rate}");

    // An unknown command id: UNSUPPORTED (3), one ack.
    let mut p = [0u8; 33];
    p[28..30].copy_from_slice(&31999u16.to_le_bytes());
    p[30] = 1;
    p[31] = 1;
    sock.send(&raw::frame(200, 255, 190, raw::COMMAND_LONG.0, &p, raw::COMMAND_LONG.1)).unwrap();
    // HIL_STATE_QUATERNION on request, and AUTOPILOT_VERSION's capabilities.
    sock.send(&command(&mut enc, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [115.0, 20_000.0, 0.0, 0.0, 0.0, 0.0, 0.0])).unwrap();
    sock.send(&command(&mut enc, MavCmd::MAV_CMD_REQUEST_MESSAGE, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])).unwrap();
    let mut seen = Seen::default();
    read_for(&sock, &mut dec, 1.5, &mut seen);
    let unknown: Vec<_> = seen.raw_acks.iter().filter(|a| a.0 == 31999).collect();
    assert_eq!(unknown, vec![&(31999, 3)]);
    let hil = seen.counts.get(&115).copied().unwrap_or(0);
    assert!((50..=90).contains(&hil), "HIL_STATE_QUATERNION at 50 Hz for ~1.5 s: {hil}");
    assert_eq!(seen.capabilities, Some(0xe8ff));

    // NAV_TAKEOFF param7 is AMSL: 4.0 is below the vehicle: ACCEPTED, no climb.
    sock.send(&command(&mut enc, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])).unwrap();
    sock.send(&command(&mut enc, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, 4.0])).unwrap();
    let mut seen = Seen::default();
    read_for(&sock, &mut dec, 2.0, &mut seen);
    assert!(seen.raw_acks.contains(&(22, 0)), "take-off ACCEPTED: {:?}", seen.raw_acks);
    assert_eq!(seen.distance.expect("DISTANCE_SENSOR").current_distance, 0, "still on the ground");
    drop(mock);
}

/// `--signing-key`: the mock signs everything it sends (hand-built frames of ids outside our
/// dialect included) and rejects unsigned and wrongly signed commands, as PX4 with a key
/// provisioned does; a command signed with the key is answered.
#[test]
fn a_signed_mock_signs_all_and_obeys_only_signed_commands() {
    use boatland::link::dialect::*;
    use boatland::link::frame::{Decoder, Encoder, LinkStats};
    use boatland::link::SigningKey;
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("boatland-signed-mock-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("signing.key");
    let key = SigningKey::new([0x5a; 32]);
    std::fs::write(&key_file, key.to_hex()).unwrap();
    std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o600)).unwrap();
    let mock = MockProcess::spawn(&["--signing-key", key_file.to_str().unwrap()]);
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(mock.addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let arm = |enc: &mut Encoder, command: MavCmd| {
        enc.encode(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }))
    };
    let mut signed = Encoder::new(255, 190, Some(std::sync::Arc::new(key.signing_data())));
    let mut unsigned = Encoder::new(255, 190, None);
    let mut wrong = Encoder::new(255, 190, Some(std::sync::Arc::new(SigningKey::new([0x5b; 32]).signing_data())));
    // A signed heartbeat makes us the mock's peer; then unsigned and wrongly signed commands
    // (arm, and an id our dialect lacks, which PX4 answers UNSUPPORTED when it obeys at all).
    sock.send(&signed.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))).unwrap();
    let unknown = boatland_hil::autopilot::raw::frame(0, 255, 190, 76, &{
        let mut p = [0u8; 33];
        p[28..30].copy_from_slice(&31_999u16.to_le_bytes());
        p[30] = 1;
        p[31] = 1;
        p
    }, boatland_hil::autopilot::raw::COMMAND_LONG.1);
    for _ in 0..3 {
        sock.send(&arm(&mut unsigned, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)).unwrap();
        sock.send(&arm(&mut wrong, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)).unwrap();
        sock.send(&unknown).unwrap();
    }
    let stats = std::sync::Arc::new(LinkStats::default());
    let mut dec = Decoder::new(std::sync::Arc::clone(&stats), Some((std::sync::Arc::new(key.signing_data()), false)));
    let mut seen = Seen::default();
    read_for(&sock, &mut dec, 2.0, &mut seen);
    assert!(seen.raw_acks.is_empty(), "no answer to unsigned or wrongly signed commands: {:?}", seen.raw_acks);
    let s = stats.snapshot();
    assert!(s.rx_frames > 100 && s.unsigned_rejected == 0 && s.bad_signature_rejected == 0, "all the mock sends is signed with the key: {s:?}");
    assert!(seen.counts.get(&8).copied().unwrap_or(0) >= 1, "hand-built frames too (id 8), and they verify: {:?}", seen.counts);
    // Signed: answered (arming on the deck is accepted).
    sock.send(&arm(&mut signed, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)).unwrap();
    read_for(&sock, &mut dec, 1.0, &mut seen);
    assert_eq!(seen.raw_acks, vec![(400, 0)], "one ACCEPTED for the signed arm");
    let summary = mock.terminate();
    assert_eq!(summary["signing"], true, "{summary}");
    assert_eq!(summary["unsigned_rejected"], 6, "3 unsigned arms and 3 unknown commands: {summary}");
    assert_eq!(summary["bad_signature_rejected"], 3, "{summary}");
    assert_eq!(summary["armed"], true, "{summary}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `boatland keygen` then `boatland setup-signing` against a mock without a key: the mock takes
/// the key from SETUP_SIGNING (PX4's rule with no key provisioned), signs from then on, and the
/// command checks that; a second key afterwards, sent unsigned, is refused (the mock's key can
/// only be changed by a message signed with it), so `setup-signing` then fails with a reason.
#[test]
fn setup_signing_gives_the_mock_the_key_and_checks_it() {
    let boatland = std::path::PathBuf::from(env!("CARGO_BIN_EXE_boatland-sim")).with_file_name("boatland");
    assert!(boatland.is_file(), "the daemon binary {} is missing: build the workspace first", boatland.display());
    let dir = std::env::temp_dir().join(format!("boatland-setup-signing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let key = dir.join("signing.key");
    let out = std::process::Command::new(&boatland).arg("keygen").arg(&key).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(std::fs::metadata(&key).unwrap().permissions().mode() & 0o777, 0o600);
    let again = std::process::Command::new(&boatland).arg("keygen").arg(&key).output().unwrap();
    assert!(!again.status.success(), "keygen never overwrites a key");
    let mock = MockProcess::spawn(&[]);
    let config = dir.join("boatland.toml");
    let write_config = |key: &std::path::Path| {
        std::fs::write(
            &config,
            format!("[link]\naddress = \"udpout:127.0.0.1:{}\"\nsigning_key_file = {:?}\n", mock.addr.port(), key.display().to_string()),
        )
        .unwrap()
    };
    write_config(&key);
    let out = std::process::Command::new(&boatland).args(["setup-signing", "--timeout", "10", "--config"]).arg(&config).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("now signs with the key"), "{stdout}");
    // Another key, offered unsigned (setup-signing sends it unsigned): refused.
    let other = dir.join("other.key");
    assert!(std::process::Command::new(&boatland).arg("keygen").arg(&other).output().unwrap().status.success());
    write_config(&other);
    let out = std::process::Command::new(&boatland).args(["setup-signing", "--timeout", "5", "--config"]).arg(&config).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a key change from a sender without the current key must fail: {stderr}");
    assert!(stderr.contains("did not take it") || stderr.contains("no heartbeat"), "{stderr}");
    let summary = mock.terminate();
    assert_eq!(summary["signing"], true, "{summary}");
    // Taken from the first of the three unsigned copies; the later ones are rejected as
    // unsigned once the key is in (or, should the reader not have switched yet, set it again).
    assert!(summary["signing_setups"].as_u64().is_some_and(|n| (1..=3).contains(&n)), "{summary}");
    assert!(summary["unsigned_rejected"].as_u64().is_some_and(|n| n >= 3), "the second key's SETUP_SIGNING and heartbeats: {summary}");
    std::fs::remove_dir_all(&dir).ok();
}
