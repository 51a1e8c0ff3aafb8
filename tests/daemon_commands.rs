//! The daemon as a real process commanding a fake PX4 autopilot (tests/common): arm, take-off,
//! land (OFFBOARD entry after the stream), abort (Hold), refusals with the autopilot's reason,
//! the ground station's MAV_CMD_BOATLAND_LANDING, link loss and recovery, SIGTERM in OFFBOARD.
//! Every wait is bounded.

mod common;

use std::time::Duration;

use boatland::link::dialect::*;
use boatland::link::{MavMessage, Px4Mode};
use common::{Daemon, FakeAutopilot};

const TAKEOFF: u32 = 22;
const SET_MODE: u32 = 176;
const LANDING: u32 = 42100;

fn modes(fake: &FakeAutopilot) -> Vec<Px4Mode> {
    fake.with(|s| s.commands.iter().filter(|c| c.0 == SET_MODE).map(|c| Px4Mode { main: c.1[1] as u8, sub: c.1[2] as u8 }).collect())
}

async fn blocking<R: Send + 'static>(f: impl FnOnce() -> R + Send + 'static) -> R {
    tokio::task::spawn_blocking(f).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn arm_takeoff_land_abort() {
    let fake = FakeAutopilot::start().await;
    let d = std::sync::Arc::new(Daemon::start("fly", &format!("udpout:{}", fake.addr), ""));
    d.wait_status("link up", |s| s["link"]["status"] == "up");

    // On connect: the offboard-loss failsafe set to Hold and read back (PX4's COM_OBL_RC_ACT 5,
    // an INT32 travelling byte-wise in the float field).
    let s = d.wait_status("failsafe set", |s| s["failsafe"] != "pending");
    assert_eq!(s["failsafe"], "COM_OBL_RC_ACT = 5 (hold), COM_OF_LOSS_T = 0.5 s, set and read back", "{s}");
    let sets = fake.with(|s| s.param_sets.clone());
    assert_eq!(sets.len(), 2, "{sets:?}");
    assert_eq!((sets[0].0.as_str(), sets[0].1.to_ne_bytes(), sets[0].2), ("COM_OBL_RC_ACT", 5i32.to_ne_bytes(), MavParamType::MAV_PARAM_TYPE_INT32));
    // ... and its timeout, a float (link.offboard_loss_timeout_s).
    assert_eq!((sets[1].0.as_str(), sets[1].1, sets[1].2), ("COM_OF_LOSS_T", 0.5, MavParamType::MAV_PARAM_TYPE_REAL32));

    // Before arming: take-off and land are refused, with the reason.
    let (code, _, err) = d.cli(&["takeoff", "--alt", "3"]);
    assert_eq!(code, 1);
    assert_eq!(err.trim(), "boatland: takeoff to 3 m refused by the autopilot: refused (TEMPORARILY_REJECTED)");
    let (code, _, err) = d.cli(&["land"]);
    assert_eq!((code, err.trim()), (1, "boatland: land: the vehicle is not armed (arm and take off first)"));
    fake.with(|s| s.refuse_arm = true);
    let (code, _, err) = d.cli(&["arm"]);
    assert_eq!((code, err.trim()), (1, "boatland: arm refused by the autopilot: refused (TEMPORARILY_REJECTED)"));
    fake.with(|s| s.refuse_arm = false);

    let (code, out, err) = d.cli(&["arm"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.trim(), "arm: accepted");
    let (code, out, err) = d.cli(&["takeoff", "--alt", "3.5"]);
    assert_eq!(code, 0, "{err}");
    // The reply waits for the climb (the fake PX4 reports its hover height at once).
    assert!(out.trim().starts_with("takeoff to 3.5 m: accepted; climbing ("), "{out}");
    let p7 = fake.with(|s| s.commands.iter().rev().find(|c| c.0 == TAKEOFF).unwrap().1[6]);
    assert_eq!(p7, 3.5, "relative take-off altitude in param7");
    d.wait_status("in air", |s| s["landed_state"] == "in_air" && s["armed"] == true);

    // land: the stream runs > 1 s before DO_SET_MODE OFFBOARD, then the mission starts.
    let d2 = d.clone();
    let t0 = std::time::Instant::now();
    let (code, out, err) = blocking(move || d2.cli(&["land"])).await;
    assert_eq!(code, 0, "{err}\n{}", d.log());
    assert_eq!(out.trim(), "landing mission started (OFFBOARD engaged)");
    assert!(t0.elapsed() >= Duration::from_millis(1200), "{:?}", t0.elapsed());
    let (sent, start) = fake.with(|s| (s.setpoints, s.stream_start.unwrap()));
    assert!(sent >= 20, "{sent} setpoints before OFFBOARD");
    assert!(start.elapsed() >= Duration::from_millis(1200));
    assert_eq!(modes(&fake), vec![Px4Mode::OFFBOARD]);
    let s = d.wait_status("mission running", |s| s["offboard"] == "engaged" && s["phase"] == "explore");
    assert_eq!(s["mode"], "OFFBOARD");
    // Explore climbs (no target): the stream carries the core's setpoint (up = negative z).
    fake.wait_for("a climb setpoint", |s| s.last_setpoint_v[2] < -0.1).await;
    // land again while running: accepted, nothing changes.
    let (code, out, _) = d.cli(&["land"]);
    assert_eq!((code, out.trim()), (0, "the landing mission is already running"));

    // abort: Hold, then the stream stops.
    let (code, out, err) = d.cli(&["abort"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.trim(), "landing mission stopped; the vehicle is in Hold (AUTO.LOITER)");
    assert_eq!(modes(&fake), vec![Px4Mode::OFFBOARD, Px4Mode::HOLD]);
    let s = d.wait_status("aborted", |s| s["phase"] == "abort" && s["offboard"] == "off");
    assert_eq!(s["mode"], "AUTO.LOITER");
    let n = fake.with(|s| s.setpoints);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(fake.with(|s| s.setpoints) <= n + 1, "the stream stopped after Hold");
    let (code, out, _) = d.cli(&["abort"]);
    assert_eq!((code, out.trim()), (0, "landing mission stopped"));

    let (code, out, err) = d.cli(&["disarm"]);
    assert_eq!((code, out.trim()), (0, "disarm: accepted"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn ground_station_starts_and_aborts_the_landing() {
    let fake = FakeAutopilot::start().await;
    let d = Daemon::start("gcs", &format!("udpout:{}", fake.addr), "");
    d.wait_status("link up", |s| s["link"]["status"] == "up");
    let landing = |action: f32, target_component: u8| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_BOATLAND_LANDING,
            param1: action,
            target_system: 1,
            target_component,
            ..Default::default()
        })
    };
    // Not armed: IN_PROGRESS, then TEMPORARILY_REJECTED.
    fake.send_as_gcs(landing(1.0, 191));
    fake.wait_for("a final ack", |s| s.acks.iter().any(|a| a.0 == LANDING && a.1 == MavResult::MAV_RESULT_TEMPORARILY_REJECTED)).await;
    assert_eq!(fake.with(|s| s.acks[0]), (LANDING, MavResult::MAV_RESULT_IN_PROGRESS));
    // A bad action is denied; another command to us is unsupported.
    fake.send_as_gcs(landing(7.0, 191));
    fake.wait_for("DENIED", |s| s.acks.iter().any(|a| a.1 == MavResult::MAV_RESULT_DENIED)).await;
    fake.send_as_gcs(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA { command: MavCmd::MAV_CMD_DO_SET_MODE, target_system: 1, target_component: 191, ..Default::default() }));
    fake.wait_for("UNSUPPORTED", |s| s.acks.iter().any(|a| a.1 == MavResult::MAV_RESULT_UNSUPPORTED)).await;

    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff"]).0, 0);
    d.wait_status("in air", |s| s["landed_state"] == "in_air");
    fake.with(|s| s.acks.clear());
    fake.send_as_gcs(landing(1.0, 191));
    fake.wait_for("ACCEPTED", |s| s.acks.iter().any(|a| a.0 == LANDING && a.1 == MavResult::MAV_RESULT_ACCEPTED)).await;
    d.wait_status("engaged", |s| s["offboard"] == "engaged" && s["phase"] == "explore");
    fake.with(|s| s.acks.clear());
    // An abort from a system not in link.gcs_system_ids: ignored unanswered, counted.
    fake.send_as(42, 190, landing(0.0, 191));
    let s = d.wait_status("counted", |s| s["link"]["untrusted_commands"] == 1);
    assert_eq!(s["offboard"], "engaged", "an untrusted abort stopped the mission");
    assert!(fake.with(|s| s.acks.is_empty()), "an untrusted command was answered");
    fake.send_as_gcs(landing(0.0, 0)); // broadcast to component 0 is ours for this command
    fake.wait_for("ACCEPTED", |s| s.acks.iter().any(|a| a.0 == LANDING && a.1 == MavResult::MAV_RESULT_ACCEPTED)).await;
    d.wait_status("aborted", |s| s["phase"] == "abort" && s["offboard"] == "off" && s["mode"] == "AUTO.LOITER");
}

/// A daemon on `fake` (default config), armed, in the air and in OFFBOARD for `land`.
async fn engaged(tag: &str, fake: &FakeAutopilot) -> std::sync::Arc<Daemon> {
    let d = std::sync::Arc::new(Daemon::start(tag, &format!("udpout:{}", fake.addr), ""));
    d.wait_status("link up", |s| s["link"]["status"] == "up");
    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff"]).0, 0);
    d.wait_status("in air", |s| s["landed_state"] == "in_air");
    let d2 = d.clone();
    assert_eq!(blocking(move || d2.cli(&["land"])).await.0, 0);
    let s = d.wait_status("engaged", |s| s["offboard"] == "engaged");
    assert!(s["last_error"].is_null(), "{s}");
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn link_loss_stops_the_mission_and_the_daemon_recovers() {
    let fake = FakeAutopilot::start().await;
    let d = engaged("loss", &fake).await;

    // The autopilot goes silent: after link_loss_timeout_s (1 s) the mission stops, the stream too.
    fake.with(|s| s.silent = true);
    let s = d.wait_status("link lost", |s| s["link"]["status"] == "lost" && s["phase"] == "abort" && s["offboard"] == "off");
    assert!(s["last_error"].as_str().unwrap().contains("link to the autopilot lost"), "{s}");
    let (code, _, err) = d.cli(&["arm"]);
    assert_eq!(code, 1);
    assert!(err.contains("the link to the autopilot is lost"), "{err}");

    // It comes back: the daemon is still there and commands work again.
    fake.with(|s| s.silent = false);
    d.wait_status("link up again", |s| s["link"]["status"] == "up");
    let (code, out, err) = d.cli(&["disarm"]);
    assert_eq!((code, out.trim()), (0, "disarm: accepted"), "{err}");
    assert!(d.log().contains("autopilot heard again"), "{}", d.log());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_dead_range_sensor_stops_the_mission_with_its_reason() {
    let fake = FakeAutopilot::start().await;
    // The default link.range_dead_timeout_s, 2 s.
    let d = engaged("rangedead", &fake).await;
    // The LiDAR goes silent, everything else goes on: the mission stops with the reason, and
    // the vehicle is handed to Hold.
    fake.with(|s| s.no_range = true);
    let s = d.wait_status("aborted", |s| s["phase"] == "abort" && s["offboard"] == "off");
    let why = s["last_error"].as_str().unwrap_or_default();
    assert!(why.starts_with("range: no DISTANCE_SENSOR for") && why.contains("link.range_dead_timeout_s"), "{s}");
    // ... and told to the autopilot's side as a chunked STATUSTEXT, the whole reason in it.
    fake.wait_for("STATUSTEXT", |s| s.statustexts.iter().any(|t| t.2.is_empty() || t.2.len() < 50)).await;
    let text: String = fake.with(|s| s.statustexts.iter().filter(|t| t.0 != 0).map(|t| t.2.clone()).collect());
    assert_eq!(text, format!("boatland: {why}"));
    assert_eq!(s["link"]["status"], "up", "{s}");
    assert_eq!(modes(&fake).last(), Some(&Px4Mode::HOLD), "{:?}", modes(&fake));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigterm_in_offboard_hands_the_vehicle_to_hold() {
    let fake = FakeAutopilot::start().await;
    let d = std::sync::Arc::new(Daemon::start("termfly", &format!("udpout:{}", fake.addr), ""));
    d.wait_status("link up", |s| s["link"]["status"] == "up");
    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff"]).0, 0);
    d.wait_status("in air", |s| s["landed_state"] == "in_air");
    let d2 = d.clone();
    assert_eq!(blocking(move || d2.cli(&["land"])).await.0, 0);
    d.wait_status("engaged", |s| s["offboard"] == "engaged");
    let mut d = std::sync::Arc::into_inner(d).expect("the only handle");
    let status = blocking(move || {
        let s = d.terminate();
        (s, d)
    })
    .await;
    assert!(status.0.success(), "{}", status.1.log());
    assert_eq!(modes(&fake), vec![Px4Mode::OFFBOARD, Px4Mode::HOLD]);
    assert!(!status.1.socket.exists());
    let log = status.1.log();
    assert!(log.contains("shutdown: the vehicle is in Hold (AUTO.LOITER)"), "{log}");
}

/// An autopilot that does not answer the failsafe's PARAM_SET: the failure is in `status`,
/// `last_error` and a STATUSTEXT, and `land` is refused (losing our stream would leave the
/// vehicle to the autopilot's own failsafe, PX4's RTL, into the water) until a later try
/// sets it; with
/// `offboard_loss_action = "keep"` nothing is set and `land` is not refused for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_failsafe_the_autopilot_does_not_take_refuses_land() {
    let fake = FakeAutopilot::start().await;
    fake.with(|s| s.ignore_params = true);
    let d = std::sync::Arc::new(Daemon::start("nofailsafe", &format!("udpout:{}", fake.addr), ""));
    // Ten PARAM_SETs 0.3 s apart (command_ack_timeout_s; at least 9 re-sends), then FAILED.
    let s = d.wait_status("failsafe failed", |s| s["failsafe"].as_str().is_some_and(|f| f.starts_with("FAILED")));
    assert_eq!(s["failsafe"], "FAILED: no PARAM_VALUE for COM_OBL_RC_ACT after 10 PARAM_SETs (COM_OBL_RC_ACT = 5 (hold))", "{s}");
    assert!(s["last_error"].as_str().is_some_and(|e| e.contains("failsafe") && e.contains("refused")), "{s}");
    assert_eq!(fake.with(|s| s.param_sets.len()), 10);
    fake.wait_for("the STATUSTEXT", |s| s.statustexts.iter().any(|t| t.2.contains("failsafe"))).await;
    assert_eq!(d.cli(&["arm"]).0, 0);
    assert_eq!(d.cli(&["takeoff"]).0, 0);
    d.wait_status("in air", |s| s["landed_state"] == "in_air");
    let d2 = d.clone();
    let (code, _, err) = blocking(move || d2.cli(&["land"])).await;
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("not starting the landing: the offboard-loss failsafe is not set") && err.contains("keep"), "{err}");
    assert!(fake.with(|s| s.setpoints == 0), "no stream started");
    // The autopilot answers again: the next try (every 5 s) sets it, and `land` goes.
    fake.with(|s| s.ignore_params = false);
    let s = d.wait_status("failsafe set on a later try", |s| s["failsafe"] == "COM_OBL_RC_ACT = 5 (hold), COM_OF_LOSS_T = 0.5 s, set and read back");
    assert!(fake.with(|s| s.param_sets.len()) >= 11, "{s}");
    let d2 = d.clone();
    let (code, out, err) = blocking(move || d2.cli(&["land"])).await;
    assert_eq!(code, 0, "{out}{err}");
    drop(d);

    let sets = fake.with(|s| s.param_sets.len());
    let d = Daemon::start_link("keepfailsafe", &format!("udpout:{}", fake.addr), "offboard_loss_action = \"keep\"\noffboard_loss_timeout_s = 0.0");
    let s = d.wait_status("link up", |s| s["link"]["status"] == "up");
    assert!(s["failsafe"].as_str().is_some_and(|f| f.contains("keep")), "{s}");
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert_eq!(fake.with(|s| s.param_sets.len()), sets, "keep sets nothing");
}
