//! Every transition and timeout of the supervisor, each limit stepped one microsecond before and
//! at it.

use super::*;

const US: f64 = 1e-6;

/// A supervisor with the default limits and a vehicle armed in the air, link up, in Hold.
struct Kit {
    sup: Supervisor,
    vehicle: Vehicle,
    phase: Phase,
}

impl Kit {
    fn new() -> Self {
        Self {
            sup: Supervisor::new(SupervisorConfig::default(), Flavour::Px4),
            vehicle: Vehicle {
                link: LinkState::Up,
                armed: Some(true),
                landed: Some(false),
                in_velocity_mode: Some(false),
                mode_name: Some("AUTO.LOITER".into()),
                height_m: Some(2.0),
            },
            phase: Phase::Idle,
        }
    }

    fn tick(&mut self, now: f64) -> Vec<Action> {
        let v = self.vehicle.clone();
        self.sup.step(Event::Vehicle { vehicle: &v, phase: self.phase }, now)
    }

    fn core(&mut self, now: f64, phase: Phase, active: bool, disarm_request: bool) -> Vec<Action> {
        self.phase = phase;
        let setpoint = Setpoint { velocity_level_mps: [0.5, -0.25, 0.1], yaw_rate_radps: 0.0 };
        self.sup.step(Event::Core(CoreOutput { phase, active, setpoint, disarm_request, boat_speed_mps: Some(1.0) }), now)
    }

    fn in_mode(&mut self, yes: bool) {
        self.vehicle.in_velocity_mode = Some(yes);
        self.vehicle.mode_name = Some(if yes { "OFFBOARD" } else { "AUTO.LOITER" }.into());
    }

    /// `land` at 0; the mode asked for at `min_stream_s`; returns that request's token.
    fn asked(&mut self) -> u64 {
        self.tick(0.0);
        let a = self.sup.step(Event::Land, 0.0);
        assert!(a.contains(&Action::StartStream) && a.contains(&Action::KeepLand), "{a:?}");
        sent(&self.tick(self.sup.cfg.min_stream_s), Request::VelocityMode).expect("mode asked")
    }

    /// Engaged at t = 2 (accepted at 1.5, heartbeat at 2).
    fn engaged(&mut self) {
        let token = self.asked();
        assert!(self.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 1.5).is_empty());
        self.in_mode(true);
        let a = self.tick(2.0);
        assert!(a.contains(&Action::Core(MissionCommand::Start)), "{a:?}");
        self.phase = Phase::Explore;
    }
}

fn sent(actions: &[Action], request: Request) -> Option<u64> {
    actions.iter().find_map(|a| match a {
        Action::Send { token, request: r } if *r == request => Some(*token),
        _ => None,
    })
}

fn error(actions: &[Action]) -> Option<&str> {
    actions.iter().find_map(|a| match a {
        Action::Error(e) => Some(e.as_str()),
        _ => None,
    })
}

fn answer(actions: &[Action]) -> Option<&Result<String, String>> {
    actions.iter().find_map(|a| match a {
        Action::Answer(r) => Some(r),
        _ => None,
    })
}

fn answer_land(actions: &[Action]) -> Option<&Result<String, String>> {
    actions.iter().find_map(|a| match a {
        Action::AnswerLand(r) => Some(r),
        _ => None,
    })
}

#[test]
fn land_is_refused_unless_the_vehicle_flies_and_the_link_is_up() {
    let cases: [(fn(&mut Vehicle), &str); 3] = [
        (|v| v.link = LinkState::Waiting, "land: the autopilot is not connected"),
        (|v| v.armed = Some(false), "land: the vehicle is not armed (arm and take off first)"),
        (|v| v.landed = Some(true), "land: the vehicle is on the ground (take off first)"),
    ];
    for (change, why) in cases {
        let mut k = Kit::new();
        change(&mut k.vehicle);
        k.tick(0.0);
        let a = k.sup.step(Event::Land, 0.0);
        assert_eq!(answer(&a), Some(&Err(why.to_string())));
        assert!(!a.contains(&Action::StartStream));
        assert_eq!(k.sup.offboard(), Offboard::Off);
    }
    // An autopilot that reports no land state is taken as in the air.
    let mut k = Kit::new();
    k.vehicle.landed = None;
    k.tick(0.0);
    assert!(k.sup.step(Event::Land, 0.0).contains(&Action::KeepLand));
}

#[test]
fn the_mode_is_asked_for_after_the_minimum_stream_and_no_sooner() {
    let mut k = Kit::new();
    k.tick(0.0);
    let a = k.sup.step(Event::Land, 0.0);
    assert_eq!(a.first(), Some(&Action::StartStream));
    assert_eq!(k.sup.offboard(), Offboard::Entering);
    assert_eq!(sent(&k.tick(1.2 - US), Request::VelocityMode), None);
    let token = sent(&k.tick(1.2), Request::VelocityMode).expect("asked at the limit");
    // Asked once only.
    assert_eq!(sent(&k.tick(1.25), Request::VelocityMode), None);
    assert!(token > 0);
}

#[test]
fn a_second_land_while_entering_or_running_is_answered_at_once() {
    let mut k = Kit::new();
    k.tick(0.0);
    k.sup.step(Event::Land, 0.0);
    let a = k.sup.step(Event::Land, 0.1);
    assert_eq!(answer(&a), Some(&Ok("the landing mission is starting (OFFBOARD requested)".to_string())));
    assert!(!a.contains(&Action::StartStream));
    let mut k = Kit::new();
    k.engaged();
    let a = k.sup.step(Event::Land, 2.1);
    assert_eq!(answer(&a), Some(&Ok("the landing mission is already running".to_string())));
}

#[test]
fn engaged_once_a_heartbeat_shows_the_mode_within_the_confirmation_time() {
    let mut k = Kit::new();
    let token = k.asked();
    k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 1.5);
    // Accepted but the heartbeat still shows Hold: wait until 1.5 + 2.5.
    assert!(k.tick(4.0 - US).is_empty());
    assert_eq!(k.sup.offboard(), Offboard::Entering);
    k.in_mode(true);
    let a = k.tick(4.0 - US);
    assert_eq!(k.sup.offboard(), Offboard::Engaged);
    assert!(a.contains(&Action::Core(MissionCommand::Start)));
    assert_eq!(answer_land(&a), Some(&Ok("landing mission started (OFFBOARD engaged)".to_string())));
    // Streamed from now on: the core's setpoint.
    let a = k.core(4.05, Phase::Explore, true, false);
    assert!(matches!(a.as_slice(), [Action::Stream(s)] if s.velocity_level_mps == [0.5, -0.25, 0.1]), "{a:?}");
}

#[test]
fn no_heartbeat_showing_the_mode_at_the_confirmation_limit_hands_back() {
    let mut k = Kit::new();
    let token = k.asked();
    k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 1.5);
    assert!(k.tick(4.0 - US).is_empty());
    let a = k.tick(4.0);
    let why = "land refused by the autopilot: OFFBOARD accepted, but the heartbeat still shows AUTO.LOITER";
    assert_eq!(error(&a), Some(why));
    assert_eq!(answer_land(&a), Some(&Err(why.to_string())));
    assert!(sent(&a, Request::Hold).is_some(), "the vehicle may have switched just then: Hold");
    assert!(a.contains(&Action::Stream(Setpoint::default())));
    assert_eq!(k.sup.offboard(), Offboard::Leaving);
}

#[test]
fn a_refused_or_unsent_mode_request_says_why_and_hands_back() {
    for (outcome, why) in [
        (Outcome::NotAccepted("refused (TEMPORARILY_REJECTED)".into()), "land refused by the autopilot: OFFBOARD refused (TEMPORARILY_REJECTED)"),
        (Outcome::NotAccepted("no answer after 4 attempts".into()), "land refused by the autopilot: OFFBOARD no answer after 4 attempts"),
        (Outcome::LinkError("the link is closed".into()), "land refused by the autopilot: OFFBOARD: the link is closed"),
    ] {
        let mut k = Kit::new();
        let token = k.asked();
        let a = k.sup.step(Event::Done { token, outcome }, 1.3);
        assert_eq!(error(&a), Some(why));
        assert_eq!(answer_land(&a), Some(&Err(why.to_string())));
        let hold = sent(&a, Request::Hold).expect("Hold asked");
        // Hold accepted: the stream stops, the vehicle is the autopilot's.
        let a = k.sup.step(Event::Done { token: hold, outcome: Outcome::Accepted }, 1.4);
        assert!(a.contains(&Action::StopStream));
        assert!(a.contains(&Action::AnswerAborts(Ok("landing mission stopped; the vehicle is in Hold (AUTO.LOITER)".into()))));
        assert_eq!(k.sup.offboard(), Offboard::Off);
    }
}

#[test]
fn an_answer_that_no_longer_matters_is_ignored() {
    let mut k = Kit::new();
    let token = k.asked();
    // Aborted while the mode request is out: it is cancelled, and its late answer changes nothing.
    let a = k.sup.step(Event::Abort, 1.3);
    assert!(a.contains(&Action::Cancel { token }));
    assert!(a.contains(&Action::AnswerLand(Err("land: aborted".into()))));
    assert!(a.contains(&Action::KeepAbort));
    let hold = sent(&a, Request::Hold).unwrap();
    assert!(k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 1.35).is_empty());
    assert_eq!(k.sup.offboard(), Offboard::Leaving);
    // A second abort while leaving waits for the same Hold.
    assert_eq!(k.sup.step(Event::Abort, 1.36), vec![Action::KeepAbort]);
    let a = k.sup.step(Event::Done { token: hold, outcome: Outcome::NotAccepted("refused (DENIED)".into()) }, 1.4);
    let why = "landing mission stopped, but Hold refused (DENIED) (the autopilot's failsafe takes over)";
    assert_eq!(error(&a), Some(why));
    assert!(a.contains(&Action::AnswerAborts(Err(why.into()))));
    assert!(a.contains(&Action::StopStream));
    // The same Hold answered twice: nothing more.
    assert!(k.sup.step(Event::Done { token: hold, outcome: Outcome::Accepted }, 1.5).is_empty());
}

#[test]
fn land_while_handing_back_is_refused_until_hold_is_answered() {
    let mut k = Kit::new();
    k.engaged();
    let hold = sent(&k.sup.step(Event::Abort, 3.0), Request::Hold).unwrap();
    let a = k.sup.step(Event::Land, 3.1);
    assert_eq!(answer(&a), Some(&Err("land: the previous mission is still handing over to Hold; try again".to_string())));
    let a = k.sup.step(Event::Done { token: hold, outcome: Outcome::LinkError("the link is closed".into()) }, 3.2);
    assert_eq!(error(&a), Some("landing mission stopped, but Hold could not be sent: the link is closed"));
    k.phase = Phase::Abort;
    assert!(k.sup.step(Event::Land, 3.3).contains(&Action::KeepLand));
}

#[test]
fn abort_without_a_stream_stops_the_core_only_if_it_runs() {
    let mut k = Kit::new();
    k.tick(0.0);
    assert_eq!(k.sup.step(Event::Abort, 0.0), vec![Action::Answer(Ok("no landing mission was running".into()))]);
    k.phase = Phase::Touchdown;
    k.tick(0.1);
    let a = k.sup.step(Event::Abort, 0.1);
    assert_eq!(a, vec![Action::Core(MissionCommand::Abort), Action::Answer(Ok("landing mission stopped".into()))]);
}

#[test]
fn the_core_going_inactive_hands_the_vehicle_back() {
    let mut k = Kit::new();
    k.engaged();
    let a = k.core(5.0, Phase::Abort, false, false);
    assert_eq!(a.first(), Some(&Action::Stream(Setpoint::default())));
    let hold = sent(&a, Request::Hold).unwrap();
    assert_eq!(k.sup.offboard(), Offboard::Leaving);
    // Nothing else is streamed while leaving.
    assert!(k.core(5.05, Phase::Abort, false, false).is_empty());
    let a = k.sup.step(Event::Done { token: hold, outcome: Outcome::Accepted }, 5.1);
    assert!(a.contains(&Action::StopStream));
    // Off and inactive: any abort still kept is answered.
    assert_eq!(k.core(5.15, Phase::Abort, false, false), vec![Action::AnswerAborts(Ok("landing mission stopped".into()))]);
}

#[test]
fn the_autopilot_leaving_the_mode_or_disarming_stops_the_stream_and_the_core() {
    let mut k = Kit::new();
    k.engaged();
    k.in_mode(false);
    let a = k.tick(3.0);
    assert_eq!(a.first(), Some(&Action::StopStream));
    assert_eq!(error(&a), Some("the autopilot left OFFBOARD (now AUTO.LOITER): landing mission stopped"));
    assert!(a.contains(&Action::Core(MissionCommand::Abort)));
    assert_eq!(k.sup.offboard(), Offboard::Off);

    let mut k = Kit::new();
    k.engaged();
    k.vehicle.armed = Some(false);
    let a = k.tick(3.0);
    assert_eq!(error(&a), Some("the vehicle disarmed during the mission: landing mission stopped"));
    assert!(a.contains(&Action::Core(MissionCommand::Abort)));

    // Disarmed in Touchdown: the landing's end, not an error.
    let mut k = Kit::new();
    k.engaged();
    k.phase = Phase::Touchdown;
    k.vehicle.armed = Some(false);
    let a = k.tick(3.0);
    assert_eq!(a, vec![Action::StopStream, Action::Info("touchdown: the vehicle is disarmed".into())]);
}

#[test]
fn a_lost_link_stops_everything_and_answers_every_waiting_request() {
    let mut k = Kit::new();
    let token = k.asked();
    k.vehicle.link = LinkState::Lost;
    let a = k.tick(1.3);
    assert_eq!(a[0], Action::Cancel { token });
    assert_eq!(a[1], Action::StopStream);
    assert_eq!(error(&a), Some("link to the autopilot lost: landing mission stopped"));
    assert!(a.contains(&Action::Core(MissionCommand::Abort)));
    assert!(a.contains(&Action::AnswerLand(Err("land: the link to the autopilot was lost".into()))));
    assert!(a.contains(&Action::AnswerAborts(Ok("landing mission stopped (link lost)".into()))));
    assert_eq!(k.sup.offboard(), Offboard::Off);
    // Lost again, nothing running: nothing to do.
    assert!(k.tick(1.4).is_empty());
    // The core flying without our stream (it cannot, but if it did) is stopped too.
    k.phase = Phase::Land;
    assert!(k.tick(1.5).contains(&Action::Core(MissionCommand::Abort)));
}

#[test]
fn a_stopped_stream_aborts_the_mission() {
    let mut k = Kit::new();
    k.engaged();
    let a = k.sup.step(Event::StreamStopped, 3.0);
    assert_eq!(a[0], Action::StopStream);
    assert_eq!(error(&a), Some("the setpoint stream stopped (link I/O error): landing mission stopped"));
    assert!(a.contains(&Action::Core(MissionCommand::Abort)));
    assert!(k.sup.step(Event::StreamStopped, 3.1).is_empty(), "no stream, nothing stopped");
    // While entering, the waiting `land` hears why.
    let mut k = Kit::new();
    k.asked();
    let a = k.sup.step(Event::StreamStopped, 1.3);
    assert!(a.contains(&Action::AnswerLand(Err("land: the setpoint stream stopped (link I/O error)".into()))));
}

#[test]
fn touchdown_disarms_only_once_the_land_detector_agrees_and_says_so_after_its_patience() {
    let mut k = Kit::new();
    k.engaged();
    k.tick(10.0);
    let a = k.core(10.0, Phase::Touchdown, true, true);
    assert_eq!(sent(&a, Request::Disarm), None, "PX4 still reports in the air");
    assert!(a.contains(&Action::Info("touchdown: pressing down until the autopilot's land detector reports on ground".into())));
    assert_eq!(error(&k.core(15.0 - US, Phase::Touchdown, true, true)), None);
    let a = k.core(15.0, Phase::Touchdown, true, true);
    assert!(error(&a).is_some_and(|e| e.starts_with(
        "touchdown: the autopilot's land detector has not reported ON_GROUND 5 s after touchdown (boat speed 1.0 m/s)"
    )));
    // Said once.
    assert_eq!(error(&k.core(16.0, Phase::Touchdown, true, true)), None);
    // ON_GROUND: the disarm goes out at once.
    k.vehicle.landed = Some(true);
    k.tick(16.5);
    let a = k.core(16.5, Phase::Touchdown, true, true);
    assert!(sent(&a, Request::Disarm).is_some());
    assert_eq!(k.sup.disarm.attempts, 1);
}

#[test]
fn a_refused_disarm_is_retried_a_second_later_up_to_the_attempt_limit() {
    let mut k = Kit::new();
    k.engaged();
    k.vehicle.landed = Some(true);
    k.tick(10.0);
    let mut token = sent(&k.core(10.0, Phase::Touchdown, true, true), Request::Disarm).unwrap();
    // No second request while the first is unanswered.
    assert_eq!(sent(&k.core(10.5, Phase::Touchdown, true, true), Request::Disarm), None);
    let mut t = 11.0;
    for attempt in 1..=5u32 {
        let a = k.sup.step(Event::Done { token, outcome: Outcome::NotAccepted("refused (DENIED)".into()) }, t);
        if attempt < 5 {
            assert_eq!(a, vec![Action::Info("touchdown: disarm refused (DENIED); retrying in 1 s".into())]);
            assert_eq!(sent(&k.core(t + 1.0 - US, Phase::Touchdown, true, true), Request::Disarm), None);
            token = sent(&k.core(t + 1.0, Phase::Touchdown, true, true), Request::Disarm).expect("retried at the limit");
            assert_eq!(k.sup.disarm.attempts, attempt + 1);
            t += 1.5;
        } else {
            assert_eq!(error(&a), Some("touchdown: disarm refused (DENIED) (5 attempts)"));
            assert_eq!(sent(&k.core(t + 10.0, Phase::Touchdown, true, true), Request::Disarm), None);
        }
    }
    // Disarmed by the autopilot's own detector: the stream stops.
    k.vehicle.armed = Some(false);
    k.sup.step(Event::Vehicle { vehicle: &k.vehicle.clone(), phase: Phase::Touchdown }, 30.0);
    assert_eq!(k.sup.offboard(), Offboard::Off);
}

#[test]
fn touchdown_without_a_land_state_disarms_on_the_core_rule_and_leaving_touchdown_resets() {
    let mut k = Kit::new();
    k.engaged();
    k.vehicle.landed = None;
    k.tick(10.0);
    let token = sent(&k.core(10.0, Phase::Touchdown, true, true), Request::Disarm).unwrap();
    assert!(k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 10.2).contains(&Action::Info("touchdown: disarm accepted".into())));
    // Back to Land (a false touchdown): the count starts again.
    k.core(10.3, Phase::Land, true, false);
    assert_eq!(k.sup.disarm.attempts, 0);
    // Not before the core asks.
    assert_eq!(sent(&k.core(10.4, Phase::Touchdown, true, false), Request::Disarm), None);
}

#[test]
fn shutdown_asks_for_hold_only_while_the_vehicle_flies_our_stream() {
    let mut k = Kit::new();
    k.tick(0.0);
    let (hold, a) = k.sup.shutting_down();
    assert!(!hold);
    assert_eq!(a, vec![Action::AnswerLand(Err("land: the daemon is shutting down".into()))]);
    let mut k = Kit::new();
    let token = k.asked();
    let (hold, a) = k.sup.shutting_down();
    assert!(hold);
    assert!(a.contains(&Action::Cancel { token }) && a.contains(&Action::Stream(Setpoint::default())));
    let a = k.sup.stopped();
    assert_eq!(a, vec![Action::StopStream, Action::AnswerAborts(Ok("landing mission stopped (daemon shutting down)".into()))]);
    assert_eq!(k.sup.offboard(), Offboard::Off);
}

#[test]
fn after_the_touchdown_s_disarm_a_new_arm_is_left_alone() {
    let mut k = Kit::new();
    k.engaged();
    k.vehicle.landed = Some(true);
    k.tick(10.0);
    let token = sent(&k.core(10.0, Phase::Touchdown, true, true), Request::Disarm).unwrap();
    k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 10.2);
    k.vehicle.armed = Some(false);
    k.tick(10.3);
    k.core(10.3, Phase::Touchdown, false, true);
    // The pilot arms again for a second flight; the core still says Touchdown until a new `land`.
    k.vehicle.armed = Some(true);
    for t in [11.0, 12.5, 20.0] {
        k.tick(t);
        assert_eq!(sent(&k.core(t, Phase::Touchdown, false, true), Request::Disarm), None, "disarmed the new flight at {t} s");
    }
    // A new landing starts over.
    k.core(21.0, Phase::Explore, true, false);
    k.vehicle.armed = Some(true);
    k.tick(30.0);
    assert!(sent(&k.core(30.0, Phase::Touchdown, true, true), Request::Disarm).is_some());
}

fn infos(actions: &[Action]) -> Vec<&str> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Info(t) => Some(t.as_str()),
            _ => None,
        })
        .collect()
}

/// Engaged, then the link lost at t = 3 while flying (the autopilot's failsafe takes Hold
/// meanwhile); the link is back at 4.
fn lost_and_back() -> Kit {
    let mut k = Kit::new();
    k.engaged();
    k.vehicle.link = LinkState::Lost;
    let a = k.tick(3.0);
    assert!(a.contains(&Action::Core(MissionCommand::Abort)), "{a:?}");
    assert!(infos(&a).iter().any(|i| i.contains("will re-engage")), "{a:?}");
    k.phase = Phase::Abort;
    k.vehicle.link = LinkState::Up;
    k.in_mode(false); // AUTO.LOITER: the offboard-loss failsafe's Hold
    k
}

#[test]
fn after_a_link_loss_it_re_engages_from_the_failsafe_s_hold_and_restarts_the_mission() {
    let mut k = lost_and_back();
    let a = k.tick(4.0);
    assert!(a.contains(&Action::StartStream), "{a:?}");
    assert!(infos(&a).contains(&"re-engaging after the link loss (attempt 1 of 2)"), "{a:?}");
    assert_eq!(k.sup.offboard(), Offboard::Entering);
    // The entry as for `land`: the mode after min_stream_s, then the core starts again.
    let token = sent(&k.tick(4.0 + k.sup.cfg.min_stream_s), Request::VelocityMode).expect("mode asked");
    k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 5.5);
    k.in_mode(true);
    let a = k.tick(5.6);
    assert!(a.contains(&Action::Core(MissionCommand::Start)), "{a:?}");
    assert_eq!(k.sup.offboard(), Offboard::Engaged);
}

#[test]
fn it_does_not_re_engage_near_the_deck_nor_without_a_height() {
    let mut k = lost_and_back();
    let min = k.sup.cfg.reengage_min_height_m;
    k.vehicle.height_m = Some(min - 0.01);
    let a = k.tick(4.0);
    assert!(!a.contains(&Action::StartStream), "{a:?}");
    assert!(infos(&a).iter().any(|i| i.contains("not re-engaging yet") && i.contains("0.49 m high")), "{a:?}");
    // Said once; an unmeasured height waits too.
    k.vehicle.height_m = None;
    assert!(k.tick(4.5).is_empty());
    // The land detector then says ON_GROUND: over.
    k.vehicle.landed = Some(true);
    assert!(infos(&k.tick(5.0)).iter().any(|i| i.contains("on the ground")));
    k.vehicle.landed = Some(false);
    k.vehicle.height_m = Some(2.0);
    assert!(!k.tick(5.5).contains(&Action::StartStream));

    // At exactly the minimum it re-engages.
    let mut k = lost_and_back();
    k.vehicle.height_m = Some(min - 0.01);
    assert!(!k.tick(4.0).contains(&Action::StartStream));
    k.vehicle.height_m = Some(min);
    assert!(k.tick(4.5).contains(&Action::StartStream));
}

#[test]
fn re_engagement_is_bounded_in_attempts_and_time() {
    // Two attempts per `land`: a third loss stays with the autopilot.
    let mut k = Kit::new();
    k.engaged();
    let mut t = 3.0;
    for attempt in 1..=3 {
        k.vehicle.link = LinkState::Lost;
        let a = k.tick(t);
        let waits = infos(&a).iter().any(|i| i.contains("will re-engage"));
        assert_eq!(waits, attempt <= 2, "loss {attempt}: {a:?}");
        k.phase = Phase::Abort;
        k.vehicle.link = LinkState::Up;
        k.in_mode(false);
        let a = k.tick(t + 1.0);
        assert_eq!(a.contains(&Action::StartStream), attempt <= 2, "loss {attempt}: {a:?}");
        if attempt <= 2 {
            let token = sent(&k.tick(t + 1.0 + k.sup.cfg.min_stream_s), Request::VelocityMode).unwrap();
            k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, t + 2.5);
            k.in_mode(true);
            k.tick(t + 2.6);
            k.phase = Phase::Explore;
        }
        t += 10.0;
    }
    // A new `land` gives the attempts back.
    k.tick(t);
    assert!(k.sup.step(Event::Land, t).contains(&Action::KeepLand));

    // The window: the link back, but the vehicle not in Hold until after reengage_window_s.
    let mut k = lost_and_back();
    k.in_mode(false);
    k.vehicle.mode_name = Some("AUTO.RTL".into());
    k.vehicle.mode_name = None; // not reported yet
    let w = k.sup.cfg.reengage_window_s;
    assert!(!k.tick(3.0 + w).contains(&Action::StartStream));
    let a = k.tick(3.0 + w + US);
    assert!(error(&a).is_some_and(|e| e.starts_with("not re-engaged within 30 s")), "{a:?}");
    k.vehicle.mode_name = Some("AUTO.LOITER".into());
    assert!(!k.tick(3.0 + w + 1.0).contains(&Action::StartStream), "the window is over");
}

#[test]
fn a_pilot_s_mode_or_an_abort_is_never_overridden() {
    // The autopilot in another mode than the failsafe's Hold: a pilot's choice.
    let mut k = lost_and_back();
    k.vehicle.mode_name = Some("POSCTL".into());
    let a = k.tick(4.0);
    assert!(!a.contains(&Action::StartStream));
    assert!(infos(&a).iter().any(|i| i.contains("not re-engaging") && i.contains("POSCTL")), "{a:?}");
    k.vehicle.mode_name = Some("AUTO.LOITER".into());
    assert!(!k.tick(5.0).contains(&Action::StartStream), "given up for good");
    // An abort while waiting.
    let mut k = lost_and_back();
    k.vehicle.link = LinkState::Lost;
    k.sup.step(Event::Abort, 3.5);
    k.vehicle.link = LinkState::Up;
    assert!(!k.tick(4.0).contains(&Action::StartStream));
    // Disarmed (or landed) meanwhile.
    let mut k = lost_and_back();
    k.vehicle.armed = Some(false);
    assert!(!k.tick(4.0).contains(&Action::StartStream));
    k.vehicle.armed = Some(true);
    assert!(!k.tick(4.1).contains(&Action::StartStream));
    // The autopilot leaving OFFBOARD while the daemon ran: no re-engagement.
    let mut k = Kit::new();
    k.engaged();
    k.in_mode(false);
    let a = k.tick(3.0);
    assert!(a.contains(&Action::Core(MissionCommand::Abort)));
    assert!(!infos(&a).iter().any(|i| i.contains("will re-engage")), "{a:?}");
    k.phase = Phase::Abort;
    assert!(!k.tick(4.0).contains(&Action::StartStream));
}

#[test]
fn after_a_stall_of_the_daemon_it_re_engages_from_the_failsafe_s_hold() {
    let mut k = Kit::new();
    k.engaged();
    // Stopped for 2 s: the failsafe took Hold meanwhile; the first tick after sees it.
    k.sup.step(Event::Stalled { gap_s: 2.0 }, 5.0);
    k.in_mode(false);
    let a = k.tick(5.0);
    assert!(a.contains(&Action::Core(MissionCommand::Abort)), "{a:?}");
    assert!(infos(&a).iter().any(|i| i.contains("the daemon's stall: will re-engage")), "{a:?}");
    k.phase = Phase::Abort;
    assert!(k.tick(5.05).contains(&Action::StartStream));
    // A stall long ago does not count: the autopilot leaving the mode later is its own.
    let mut k = Kit::new();
    k.engaged();
    k.sup.step(Event::Stalled { gap_s: 0.6 }, 3.0);
    k.in_mode(false);
    let a = k.tick(3.0 + STALL_BLAME_S + US);
    assert!(!infos(&a).iter().any(|i| i.contains("will re-engage")), "{a:?}");
}

#[test]
fn after_a_gap_in_the_link_it_re_engages_from_the_failsafe_s_hold() {
    // A cut of 0.6 s: shorter than the link-loss timeout, longer than COM_OF_LOSS_T; the
    // autopilot's failsafe took Hold, which the first heartbeat after the gap shows.
    let mut k = Kit::new();
    k.engaged();
    k.sup.step(Event::LinkGap { gap_s: 0.6 }, 5.0);
    k.in_mode(false);
    let a = k.tick(5.1);
    assert!(infos(&a).iter().any(|i| i.contains("a gap in the link: will re-engage")), "{a:?}");
    k.phase = Phase::Abort;
    assert!(k.tick(5.15).contains(&Action::StartStream));
}

#[test]
fn after_a_restart_mid_landing_it_re_engages_within_the_window_and_the_shared_attempts() {
    let window = SupervisorConfig::default().reengage_window_s;
    // The daemon before stopped 3 s ago while flying: the vehicle in Hold, armed, in the air.
    let mut k = Kit::new();
    assert!(!k.sup.awaiting_resume());
    let a = k.sup.step(Event::Restarted { ago_s: 3.0, resumes: 0 }, 10.0);
    assert!(infos(&a).iter().any(|i| i.starts_with("the daemon's restart: will re-engage") && i.contains("attempt 1 of 2")), "{a:?}");
    assert!(k.sup.awaiting_resume());
    let a = k.tick(10.1);
    assert!(a.contains(&Action::StartStream), "{a:?}");
    assert!(infos(&a).contains(&"re-engaging after the daemon's restart (attempt 1 of 2)"), "{a:?}");
    let token = sent(&k.tick(10.1 + k.sup.cfg.min_stream_s), Request::VelocityMode).expect("mode asked");
    k.sup.step(Event::Done { token, outcome: Outcome::Accepted }, 11.5);
    k.in_mode(true);
    assert!(k.tick(11.6).contains(&Action::Core(MissionCommand::Start)));

    // The window counts from the old daemon's last word: stopped at 10 - 3 = 7 s, so the vehicle
    // found in Hold only at 7 + window + 1 µs stays with the autopilot; at the limit it is taken.
    for (at, taken) in [(7.0 + window, true), (7.0 + window + US, false)] {
        let mut k = Kit::new();
        k.vehicle.link = LinkState::Waiting;
        k.sup.step(Event::Restarted { ago_s: 3.0, resumes: 0 }, 10.0);
        k.tick(10.0);
        k.vehicle.link = LinkState::Up;
        let a = k.tick(at);
        assert_eq!(a.contains(&Action::StartStream), taken, "{at}: {a:?}");
    }
    // Too old, or the attempts used up by earlier restarts of this landing: no resume, said.
    let mut k = Kit::new();
    let a = k.sup.step(Event::Restarted { ago_s: window + US, resumes: 0 }, 100.0);
    assert!(infos(&a).iter().any(|i| i.contains("not resuming")), "{a:?}");
    assert!(!k.tick(100.1).contains(&Action::StartStream));
    let mut k = Kit::new();
    let a = k.sup.step(Event::Restarted { ago_s: 1.0, resumes: 2 }, 100.0);
    assert!(error(&a).is_some_and(|e| e.contains("resumed 2 times already")), "{a:?}");
    assert!(!k.sup.awaiting_resume());
    assert!(!k.tick(100.1).contains(&Action::StartStream));
    for ago in [f64::NAN, -1.0, f64::INFINITY] {
        let mut k = Kit::new();
        k.sup.step(Event::Restarted { ago_s: ago, resumes: 0 }, 100.0);
        assert!(!k.tick(100.1).contains(&Action::StartStream), "{ago}");
    }
    // One attempt left after one restart: the second resume is the last.
    let mut k = Kit::new();
    let a = k.sup.step(Event::Restarted { ago_s: 1.0, resumes: 1 }, 100.0);
    assert!(infos(&a).iter().any(|i| i.contains("attempt 2 of 2")), "{a:?}");
    // A pilot's mode is never overridden by a restart either.
    let mut k = Kit::new();
    k.vehicle.mode_name = Some("POSCTL".into());
    k.sup.step(Event::Restarted { ago_s: 1.0, resumes: 0 }, 100.0);
    let a = k.tick(100.1);
    assert!(!a.contains(&Action::StartStream) && infos(&a).iter().any(|i| i.contains("a pilot's choice")), "{a:?}");
}
