//! The mock autopilot's command protocol and streams, against the link layer as the client,
//! over real UDP on loopback: every command acked once as PX4 would (refusals included), the
//! OFFBOARD rules and the offboard-loss failsafe, REQUEST_MESSAGE ordering, message intervals.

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
                    order.push(("ack", a.command as u32, Instant::now()));
                }
                MavMessage::AUTOPILOT_VERSION(_) => order.push(("autopilot_version", 148, Instant::now())),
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

    let sent = std::cell::Cell::new(0u32);
    let run = |c| {
        sent.set(sent.get() + 1);
        let link = link.clone();
        async move {
            let t0 = Instant::now();
            let r = link.command(c).await.unwrap();
            (r, t0.elapsed())
        }
    };

    // Disarmed: any mode is accepted, OFFBOARD included; the heartbeat shows it within 0.2 s.
    let (r, rtt) = run(px4::set_mode(Px4Mode::OFFBOARD)).await;
    assert_eq!(r, CommandOutcome::Accepted);
    println!("command round trip (DO_SET_MODE): {:.3} ms", rtt.as_secs_f64() * 1e3);
    wait_state(&link, "OFFBOARD in the heartbeat", Duration::from_millis(200), |s| s.px4_mode == Some(Px4Mode::OFFBOARD)).await;
    // ... but arming there is refused while no setpoints stream; 21196 forces it.
    assert_eq!(run(px4::arm(true, false)).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    assert_eq!(run(px4::arm(true, true)).await.0, CommandOutcome::Accepted);
    wait_state(&link, "armed", Duration::from_millis(200), |s| s.armed == Some(true)).await;
    assert_eq!(run(px4::arm(false, false)).await.0, CommandOutcome::Accepted);
    assert_eq!(run(px4::set_mode(Px4Mode::HOLD)).await.0, CommandOutcome::Accepted);
    // NAV_TAKEOFF / NAV_LAND need an armed vehicle.
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN])).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    assert_eq!(run(Command::new(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7])).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    // Arming in Hold is accepted at once.
    assert_eq!(run(px4::arm(true, false)).await.0, CommandOutcome::Accepted);
    // Armed, OFFBOARD without a stream: TEMPORARILY_REJECTED.
    assert_eq!(run(px4::set_mode(Px4Mode::OFFBOARD)).await.0, refused(MavResult::MAV_RESULT_TEMPORARILY_REJECTED));
    // With a 20 Hz stream for 1.2 s: accepted, and the heartbeat shows it.
    let stream = link.stream_setpoints(Setpoint::default(), 20.0).unwrap();
    sent.set(sent.get() + 1);
    let out = px4::enter_offboard(&link, &stream, &OffboardConfig::default()).await.unwrap();
    assert_eq!(out, OffboardOutcome::Engaged);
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
    assert_eq!(total, sent.get(), "one ack per command addressed to the autopilot: {acks:?}");
    assert_eq!(summary["commands"], summary["acks"], "{summary}");
    assert_eq!(summary["commands_not_for_us"].as_u64(), Some(2), "both attempts to 191 were not ours");
    // REQUEST_MESSAGE: the message first, its ack ~10 ms later.
    let i = order.iter().position(|o| o.0 == "autopilot_version").expect("AUTOPILOT_VERSION arrived");
    let (_, _, t_msg) = order[i];
    let ack = order[i..].iter().find(|o| o.0 == "ack" && o.1 == MavCmd::MAV_CMD_REQUEST_MESSAGE as u32).expect("its ack after it");
    let gap = ack.2.duration_since(t_msg).as_secs_f64() * 1e3;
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
