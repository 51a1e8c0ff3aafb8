//! The mock autopilot end to end as a real process: a take-off in OFFBOARD from the deck of a
//! moving boat and an AUTO.LAND with auto-disarm, with garbage, truncated and CRC-bad frames mixed
//! into the traffic; the link noticing the mock going silent and coming back; serial over a pty
//! pair.

mod autopilot_common;

use std::time::Duration;

use autopilot_common::{link_to, wait_state, MockProcess};
use boatland::link::dialect::{MavCmd, MavLandedState};
use boatland::link::frame::Encoder;
use boatland::link::px4::{self, OffboardConfig, OffboardOutcome};
use boatland::link::{Command, LinkEvent, LinkStatus, MavMessage, Px4Mode};
use boatland::types::Setpoint;
use tokio::time::Instant;

fn landed(s: &boatland::link::VehicleState) -> Option<MavLandedState> {
    s.landed_state.map(|l| l.value)
}

/// Datagrams that carry no valid frame: noise, a truncated frame, a CRC-bad frame, MAVLink 1.
fn garbage(k: u32) -> Vec<u8> {
    let mut enc = Encoder::new(1, 191, None);
    let hb = enc.encode(&MavMessage::HEARTBEAT(Default::default()));
    match k % 4 {
        0 => (0..40).map(|i| (i * 37 + k) as u8).collect(),
        1 => hb[..hb.len() - 5].to_vec(),
        2 => {
            let mut b = hb.clone();
            b[12] ^= 0x5A;
            b
        }
        _ => vec![0xFE, 9, 0, 1, 1, 0, 0, 0, 0, 0, 2, 3, 81, 4, 3, 0x12, 0x34],
    }
}

#[tokio::test]
async fn offboard_takeoff_from_the_moving_deck_then_auto_land_and_disarm_through_garbage() {
    let mock = MockProcess::spawn(&[]);
    let link = link_to(mock.addr, |_| {}).await;
    // Garbage from another socket to the mock's port, 50 datagrams/s, for the whole flight.
    let target = mock.addr;
    let noise = tokio::spawn(async move {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        for k in 0.. {
            let _ = sock.send_to(&garbage(k), target).await;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let mut frames = link.frames();
    let truth = tokio::spawn(async move {
        let (mut rel_max, mut touchdown) = (f32::MIN, None);
        while let Ok(f) = frames.recv().await {
            match &f.message {
                MavMessage::BOATLAND_SIM_TRUTH(t) => rel_max = rel_max.max(t.boat_z - t.z),
                MavMessage::BOATLAND_TOUCHDOWN(t) => {
                    touchdown = Some(t.clone());
                    break;
                }
                _ => {}
            }
        }
        (rel_max, touchdown)
    });
    let s = wait_state(&link, "ON_GROUND", Duration::from_secs(5), |s| landed(s).is_some() && s.armed.is_some()).await;
    assert_eq!(landed(&s), Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND));
    assert!(link.command(px4::arm(true, false)).await.unwrap().is_accepted());
    let up = Setpoint { velocity_level_mps: [0.0, 0.0, -1.0], yaw_rate_radps: 0.0 };
    let stream = link.stream_setpoints(up, 20.0).unwrap();
    assert_eq!(px4::enter_offboard(&link, &stream, &OffboardConfig::default()).await.unwrap(), OffboardOutcome::Engaged);
    let switched = Instant::now();
    wait_state(&link, "IN_AIR", Duration::from_secs(4), |s| landed(s) == Some(MavLandedState::MAV_LANDED_STATE_IN_AIR)).await;
    println!("ON_GROUND -> IN_AIR {:.2} s after the switch to OFFBOARD", switched.elapsed().as_secs_f64());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    stream.set(Setpoint::default());
    tokio::time::sleep(Duration::from_millis(500)).await;
    // AUTO.LAND: LANDING at once, main 4 sub 6.
    assert!(link.command(Command::new(MavCmd::MAV_CMD_NAV_LAND, [0.0; 7])).await.unwrap().is_accepted());
    wait_state(&link, "AUTO.LAND", Duration::from_millis(300), |s| s.px4_mode == Some(Px4Mode::LAND)).await;
    wait_state(&link, "LANDING", Duration::from_millis(500), |s| landed(s) == Some(MavLandedState::MAV_LANDED_STATE_LANDING)).await;
    drop(stream);
    wait_state(&link, "ON_GROUND after landing", Duration::from_secs(15), |s| landed(s) == Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND)).await;
    let on_ground = Instant::now();
    let (rel_max, td) = tokio::time::timeout(Duration::from_secs(2), truth).await.expect("BOATLAND_TOUCHDOWN").unwrap();
    let td = td.expect("a touchdown report");
    assert!(rel_max > 1.5, "climbed {rel_max} m above the deck");
    assert!(td.vertical_speed > 0.3 && td.vertical_speed < 1.0, "{td:?}");
    wait_state(&link, "auto-disarm", Duration::from_secs(5), |s| s.armed == Some(false)).await;
    let disarm_after = on_ground.elapsed().as_secs_f64();
    // COM_DISARM_LAND: 2 s after the land detector (which itself needs 0.5 s on the ground), seen
    // on the next 1 Hz heartbeat: 2-3 s after ON_GROUND (PX4: 2.4-2.9 s after touchdown).
    assert!((1.8..=3.2).contains(&disarm_after), "disarmed {disarm_after:.2} s after ON_GROUND");
    println!("auto-disarm seen {disarm_after:.2} s after ON_GROUND");
    noise.abort();
    let summary = mock.terminate();
    println!("mock summary: {summary}");
    assert!(summary["crc_errors"].as_u64().unwrap() >= 10, "{summary}");
    assert!(summary["truncated_frames"].as_u64().unwrap() >= 10, "{summary}");
    assert!(summary["garbage_bytes"].as_u64().unwrap() >= 1000, "{summary}");
    assert_eq!(summary["touchdown"]["kind"], "water", "AUTO.LAND holds its position while the boat sails on: {summary}");
}

#[tokio::test]
async fn link_notices_the_mock_going_silent_and_coming_back() {
    let mock = MockProcess::spawn(&[]);
    let addr = mock.addr;
    let link = link_to(addr, |c| c.link_loss_timeout = Duration::from_millis(1500)).await;
    let mut events = link.events();
    wait_state(&link, "the first heartbeat", Duration::from_secs(5), |s| s.link == LinkStatus::Up).await;
    // The old mock's clock well past the reboot tolerance (1 s) plus what the new one's will
    // show when first heard (its start-up; seconds on a loaded machine): a behaviour bound, not
    // a sleep.
    wait_state(&link, "the boot clock at 5 s", Duration::from_secs(15), |s| s.attitude.is_some_and(|a| a.time_boot_ms.is_some_and(|t| t >= 5_000))).await;
    mock.kill();
    let killed = Instant::now();
    wait_state(&link, "link lost", Duration::from_secs(4), |s| s.link == LinkStatus::Lost).await;
    println!("link lost {:.2} s after the kill", killed.elapsed().as_secs_f64());
    let again = MockProcess::spawn_listen(&format!("udpin:{addr}"), &[]);
    let s = wait_state(&link, "link regained", Duration::from_secs(5), |s| s.link == LinkStatus::Up).await;
    assert_eq!(s.link, LinkStatus::Up);
    let s = wait_state(&link, "the reboot seen", Duration::from_secs(3), |s| s.boots >= 2).await;
    assert_eq!(s.boots, 2);
    let mut seen = Vec::new();
    while let Ok(ev) = events.try_recv() {
        seen.push(ev);
    }
    assert!(seen.contains(&LinkEvent::Lost) && seen.contains(&LinkEvent::Regained), "{seen:?}");
    drop(again);
}

#[tokio::test]
async fn serial_end_to_end_over_a_pty_pair() {
    if std::process::Command::new("socat").arg("-V").output().is_err() {
        eprintln!("SKIPPED serial_end_to_end_over_a_pty_pair: socat is not installed (scripts/setup-interop.sh installs it)");
        return;
    }
    let dir = std::env::temp_dir().join(format!("boatland-pty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("autopilot"), dir.join("companion"));
    struct Socat(std::process::Child);
    impl Drop for Socat {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _socat = Socat(
        std::process::Command::new("socat")
            .args([format!("pty,raw,echo=0,link={}", a.display()), format!("pty,raw,echo=0,link={}", b.display())])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("socat"),
    );
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !(a.exists() && b.exists()) {
        assert!(std::time::Instant::now() < deadline, "socat made no pty pair");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mock = MockProcess::spawn_listen(&format!("serial:{}:921600", a.display()), &[]);
    let mut cfg = boatland::link::LinkConfig::new(format!("serial:{}:921600", b.display()).parse().unwrap());
    cfg.command.ack_timeout = Duration::from_millis(500);
    let link = boatland::link::Link::connect(cfg).await.expect("serial link");
    let s = wait_state(&link, "a heartbeat over serial", Duration::from_secs(5), |s| s.heartbeat.is_some() && s.attitude.is_some()).await;
    assert_eq!(s.px4_mode, Some(Px4Mode::HOLD));
    assert!(link.command(px4::arm(true, false)).await.unwrap().is_accepted());
    wait_state(&link, "armed over serial", Duration::from_secs(1), |s| s.armed == Some(true)).await;
    assert!(link.command(px4::arm(false, false)).await.unwrap().is_accepted());
    let mut req = link.stream_requests();
    let r = tokio::time::timeout(Duration::from_secs(5), req.wait_for(|r| !r.is_empty())).await.unwrap().unwrap().clone();
    assert!(r.iter().all(|(_, o)| o.is_accepted()), "{r:?}");
    // The whole telemetry (~400 messages/s) flows over the pty.
    let before = link.stats().rx_frames;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let stats = link.stats();
    assert!(stats.rx_frames - before > 250, "{stats:?}");
    // Nothing rejected but the messages PX4 streams that our dialect does not know (ids 8, 380,
    // 411, 436: counted as unknown and skipped).
    assert!(stats.unknown_messages > 0, "{stats:?}");
    assert_eq!(stats.rejected_total(), 0, "{stats:?}");
    let summary = mock.terminate();
    assert!(summary["acks"].as_u64().unwrap() >= 6, "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}
