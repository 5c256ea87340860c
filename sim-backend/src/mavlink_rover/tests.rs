//! The simulated rover alone (messages in, messages out), then with the MAVLink backend over
//! UDP: handshake, driving, stop, link loss and reconnection, a shared link.

use super::*;
use formation_config::{GeoPoint, MavlinkHalConfig};
use formation_control::kinematics::Twist;
use formation_hal::backend::{Backend, BackendState, Health, WheelCommand};
use formation_hal::mavlink::messages::{self, msg_id};
use formation_hal::mavlink::{LinkOptions, MavlinkBackend, RoverSpec};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

const MS: u64 = 1_000_000;
const GCS: MavHeader = MavHeader { system_id: 250, component_id: 191, sequence: 0 };

fn opts(url: &str, system_id: u8, ekf_s: f64) -> SimRoverOptions {
    let mut o = SimRoverOptions::new(url, system_id, Pose::new(1.0, 2.0, 0.0), RobotParams::default());
    o.ekf_ready_after_s = ekf_s;
    o
}

fn command(v: &mut SimVehicle, now: u64, cmd: apm::MavCmd, params: [f32; 7]) -> Vec<MavMessage> {
    let mut out = Vec::new();
    v.handle(now, &GCS, &messages::command_long(v.system_id(), 1, cmd, params, 0), &mut out);
    out
}

fn ack_result(out: &[MavMessage]) -> Option<apm::MavResult> {
    out.iter().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) => Some(a.result),
        _ => None,
    })
}

fn texts(out: &[MavMessage]) -> Vec<String> {
    out.iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect()
}

/// Steps `v` for `secs` at 100 Hz from `t`, returning the end time and everything sent.
fn run(v: &mut SimVehicle, t: u64, secs: f64) -> (u64, Vec<MavMessage>) {
    let mut out = Vec::new();
    let steps = (secs * 100.0).round() as u64;
    for k in 1..=steps {
        v.step(t + k * 10 * MS, 0.01, &mut out);
    }
    (t + steps * 10 * MS, out)
}

fn guided_and_armed(v: &mut SimVehicle, now: u64) {
    let out = command(v, now, apm::MavCmd::MAV_CMD_DO_SET_MODE, messages::set_mode_params(rover_mode::GUIDED));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_ACCEPTED));
    let out = command(v, now, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, messages::arm_params(true));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_ACCEPTED));
}

#[test]
fn commands_before_guided_are_ignored() {
    let mut v = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 0.0), 0);
    let sp = messages::velocity_target(1, 1, 0, Twist::new(0.3, 0.0));
    let mut out = Vec::new();
    // MANUAL and disarmed.
    v.handle(0, &GCS, &sp, &mut out);
    let (t, _) = run(&mut v, 0, 1.0);
    assert_eq!(v.pose(), Pose::new(1.0, 2.0, 0.0));
    // Armed but still MANUAL.
    let out = command(&mut v, t, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, messages::arm_params(true));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_ACCEPTED));
    let mut out = Vec::new();
    v.handle(t, &GCS, &sp, &mut out);
    assert!(out.is_empty(), "silently ignored: {out:?}");
    let (t, _) = run(&mut v, t, 1.0);
    assert_eq!(v.pose(), Pose::new(1.0, 2.0, 0.0));
    // GUIDED: now it drives (east, the start heading), then stops by itself after 3 s.
    guided_and_armed(&mut v, t);
    v.handle(t, &GCS, &sp, &mut out);
    let (t, _) = run(&mut v, t, 2.0);
    assert!((v.twist().v - 0.3).abs() < 1e-6 && v.pose().x > 1.5 && (v.pose().y - 2.0).abs() < 1e-9, "{:?}", v.pose());
    let (_, _) = run(&mut v, t, 1.5);
    assert_eq!(v.twist().v, 0.0, "GUIDED timeout");
}

#[test]
fn bad_type_mask_is_rejected_with_a_statustext() {
    let mut v = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 0.0), 0);
    guided_and_armed(&mut v, 0);
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut p) = messages::velocity_target(1, 1, 0, Twist::new(0.3, 0.0))
    else {
        unreachable!()
    };
    p.type_mask = apm::PositionTargetTypemask::from_bits_retain(0x5C7 & !0x1C0);
    let mut out = Vec::new();
    v.handle(0, &GCS, &MavMessage::SET_POSITION_TARGET_LOCAL_NED(p.clone()), &mut out);
    let t = texts(&out);
    assert!(t.len() == 1 && t[0].contains("acceleration"), "{t:?}");
    assert_eq!(v.target(), Twist::ZERO);
    // A position target is refused too; the good mask is taken.
    p.type_mask = apm::PositionTargetTypemask::from_bits_retain(0x5C0);
    out.clear();
    v.handle(0, &GCS, &MavMessage::SET_POSITION_TARGET_LOCAL_NED(p.clone()), &mut out);
    assert!(texts(&out)[0].contains("position"));
    p.type_mask = apm::PositionTargetTypemask::from_bits_retain(0x5C7);
    v.handle(0, &GCS, &MavMessage::SET_POSITION_TARGET_LOCAL_NED(p), &mut out);
    assert!((v.target().v - 0.3).abs() < 1e-6 && v.target().omega == 0.0, "{:?}", v.target());
}

#[test]
fn arming_and_guided_wait_for_the_ekf() {
    let mut v = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 5.0), 0);
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, messages::arm_params(true));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_FAILED));
    assert!(texts(&out)[0].starts_with("PreArm"), "{:?}", texts(&out));
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_DO_SET_MODE, messages::set_mode_params(rover_mode::GUIDED));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_FAILED));
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_DO_SET_MODE, messages::set_mode_params(rover_mode::HOLD));
    assert_eq!((ack_result(&out), v.mode()), (Some(apm::MavResult::MAV_RESULT_ACCEPTED), rover_mode::HOLD));
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_DO_SET_MODE, messages::set_mode_params(99));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_UNSUPPORTED));
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 7]);
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_UNSUPPORTED));
    // After the delay both work.
    guided_and_armed(&mut v, 5_000 * MS);
    assert!(v.armed() && v.mode() == rover_mode::GUIDED);
}

#[test]
fn ekf_origin_and_global_position_as_ardupilot_sends_them() {
    // Home 3 m east and 4 m north of the EKF origin, heading north.
    let origin = GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };
    let mut o = opts("udpin:127.0.0.1:1", 1, 2.0);
    o.ekf_origin = origin;
    o.start = Pose::new(3.0, 4.0, core::f64::consts::FRAC_PI_2);
    let mut v = SimVehicle::new(o, 0);
    // Before the EKF has a position: ACCEPTED, and nothing sent (as ArduPilot does).
    let params = messages::request_message_params(msg_id::GPS_GLOBAL_ORIGIN);
    let out = command(&mut v, 0, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, params);
    assert!(
        matches!(&out[..], [MavMessage::COMMAND_ACK(a)] if a.result == apm::MavResult::MAV_RESULT_ACCEPTED),
        "{out:?}"
    );
    let out = command(&mut v, 2_000 * MS, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, params);
    let Some(MavMessage::GPS_GLOBAL_ORIGIN(g)) = out.get(1) else { panic!("{out:?}") };
    assert_eq!((g.latitude, g.longitude, g.altitude), (473_977_420, 85_455_940, 488_000));
    let p = messages::request_message_params(msg_id::GLOBAL_POSITION_INT);
    let out = command(&mut v, 2_000 * MS, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, p);
    let Some(MavMessage::GLOBAL_POSITION_INT(gp)) = out.get(1) else { panic!("{out:?}") };
    let (n, e) = formation_hal::geo::ardupilot_distance_ne(
        origin,
        GeoPoint { lat: f64::from(gp.lat) * 1e-7, lon: f64::from(gp.lon) * 1e-7, alt: 488.0 },
    );
    assert!((n - 4.0).abs() < 0.012 && (e - 3.0).abs() < 0.012, "{n} {e}");
    assert_eq!(gp.hdg, 0, "heading north");
}

#[test]
fn parameters_say_how_it_steers_and_limit_it() {
    let read = |v: &mut SimVehicle, name: &str| {
        let mut out = Vec::new();
        let r = apm::PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        };
        v.handle(0, &GCS, &MavMessage::PARAM_REQUEST_READ(r), &mut out);
        out.iter().find_map(|m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok(name) => Some(p.param_value),
            _ => None,
        })
    };
    let mut skid = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 0.0), 0);
    assert_eq!((read(&mut skid, "SERVO1_FUNCTION"), read(&mut skid, "SERVO3_FUNCTION")), (Some(73.0), Some(74.0)));
    assert_eq!((read(&mut skid, "ATC_STR_RAT_MAX"), read(&mut skid, "WP_SPEED")), (Some(120.0), Some(2.0)));
    assert_eq!(read(&mut skid, "SERVO17_FUNCTION"), None, "a 16-output board");
    assert_eq!(read(&mut skid, "NO_SUCH_PARAM"), None);
    // The steering controller caps the turn rate at ATC_STR_RAT_MAX.
    guided_and_armed(&mut skid, 0);
    let mut out = Vec::new();
    skid.handle(0, &GCS, &messages::velocity_target(1, 1, 0, Twist::new(0.0, 3.9)), &mut out);
    assert!((skid.target().omega - 120f64.to_radians()).abs() < 1e-9, "{:?}", skid.target());
    // A car: ground steering, no turn in place.
    let mut o = opts("udpin:127.0.0.1:1", 1, 0.0);
    o.steering = Steering::Car { min_turn_radius: 1.0 };
    let mut car = SimVehicle::new(o, 0);
    assert_eq!((read(&mut car, "SERVO1_FUNCTION"), read(&mut car, "SERVO3_FUNCTION")), (Some(26.0), Some(70.0)));
    guided_and_armed(&mut car, 0);
    car.handle(0, &GCS, &messages::velocity_target(1, 1, 0, Twist::new(0.0, 1.0)), &mut out);
    assert_eq!(car.target(), Twist::ZERO, "a car does not turn standing");
    car.handle(0, &GCS, &messages::velocity_target(1, 1, 0, Twist::new(0.3, 1.0)), &mut out);
    assert!((car.target().omega - 0.3).abs() < 1e-6, "{:?}", car.target());
}

#[test]
fn guided_timeout_stops_with_ardupilots_warning() {
    let mut v = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 0.0), 0);
    guided_and_armed(&mut v, 0);
    let mut out = Vec::new();
    v.handle(0, &GCS, &messages::velocity_target(1, 1, 0, Twist::new(0.3, 0.0)), &mut out);
    let (_, out) = run(&mut v, 0, 2.9);
    assert!(texts(&out).is_empty() && v.twist().v > 0.29);
    let (_, out) = run(&mut v, 2_900 * MS, 0.2);
    assert_eq!(texts(&out), vec!["target not received last 3secs, stopping".to_string()]);
    assert_eq!(v.target(), Twist::ZERO);
}

#[test]
fn streams_only_when_requested_and_capped() {
    let mut v = SimVehicle::new(opts("udpin:127.0.0.1:1", 1, 0.0), 0);
    let (t, out) = run(&mut v, 0, 1.0);
    // Unrequested: the heartbeat, and the EKF origin once it is set (ArduPilot's set_home).
    assert!(matches!(&out[..], [MavMessage::HEARTBEAT(_), MavMessage::GPS_GLOBAL_ORIGIN(_)]), "{out:?}");
    let out = command(
        &mut v,
        t,
        apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        messages::message_interval_params(msg_id::ATTITUDE, 10_000.0),
    );
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_ACCEPTED));
    let (t, out) = run(&mut v, t, 2.0);
    let n = out.iter().filter(|m| matches!(m, MavMessage::ATTITUDE(_))).count();
    assert!((49..=51).contains(&n), "100 Hz asked, 25 Hz served: {n} in 2 s");
    command(&mut v, t, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, messages::message_interval_params(30, -1.0));
    let (_, out) = run(&mut v, t, 1.0);
    assert!(!out.iter().any(|m| matches!(m, MavMessage::ATTITUDE(_))), "disabled");
    let out = command(&mut v, t, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, messages::message_interval_params(24, 1e5));
    assert_eq!(ack_result(&out), Some(apm::MavResult::MAV_RESULT_UNSUPPORTED));
}

#[test]
fn attitude_target_drives_with_throttle_and_yaw_rate() {
    // Full throttle is WP_SPEED (2 m/s by default; 0 also means 2 m/s, as in ArduPilot).
    for (wp_speed, throttle_of_1) in [(2.0, 2.0), (1.5, 1.5), (0.0, 2.0)] {
        let o = SimRoverOptions { wp_speed, ..opts("udpin:127.0.0.1:1", 1, 0.0) };
        let mut v = SimVehicle::new(o, 0);
        guided_and_armed(&mut v, 0);
        let mut out = Vec::new();
        v.handle(0, &GCS, &messages::rate_thrust_target(1, 1, 0, Twist::new(0.35, 0.5), throttle_of_1), &mut out);
        let t = v.target();
        assert!((t.v - 0.35).abs() < 1e-6 && (t.omega - 0.5).abs() < 1e-6, "WP_SPEED {wp_speed}: {t:?}");
    }
}

#[test]
fn mirrors_urls_and_groups_config_robots() {
    assert_eq!(mirror_url("udpout:127.0.0.1:14560").as_deref(), Some("udpin:127.0.0.1:14560"));
    assert_eq!(mirror_url("udpin:0.0.0.0:14550").as_deref(), Some("udpout:127.0.0.1:14550"));
    assert_eq!(mirror_url("tcpout:10.0.0.2:5760").as_deref(), Some("tcpin:10.0.0.2:5760"));
    assert_eq!(mirror_url("serial:/dev/ttyACM0:57600"), None);
    let mut cfg = formation_config::embedded_default().unwrap();
    cfg.robots[1].hal = formation_config::HalConfig::Mavlink(hal("udpout:127.0.0.1:15000", 2));
    cfg.robots[2].hal = formation_config::HalConfig::Mavlink(hal("udpout:127.0.0.1:15000", 3));
    cfg.robots[3].hal = formation_config::HalConfig::Mavlink(hal("udpout:127.0.0.1:15001", 4));
    let groups = sim_rovers_for_config(&cfg, &[0, 1, 2, 3]);
    assert_eq!(groups.len(), 2);
    assert_eq!(groups[0].iter().map(|o| o.system_id).collect::<Vec<_>>(), vec![2, 3]);
    assert_eq!(groups[0][0].url, "udpin:127.0.0.1:15000");
    assert_eq!(Some(groups[1][0].start), cfg.robots[3].start);
}

// ---- over UDP, with the backend ----

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn hal(url: &str, system_id: u8) -> MavlinkHalConfig {
    MavlinkHalConfig::new(url, system_id)
}

fn backend(urls_ids: &[(&str, u8)]) -> MavlinkBackend {
    let specs = urls_ids
        .iter()
        .enumerate()
        .map(|(i, (url, id))| RoverSpec::new(format!("r{i}"), hal(url, *id), RobotParams::default(), 2.0))
        .collect();
    MavlinkBackend::new(specs, None, LinkOptions::with_system_id(250)).unwrap()
}

/// Polls `b` every 10 ms (writing `cmd` to every robot if given) until `done` or `secs` pass;
/// returns the newest state of each robot.
fn poll_until(
    b: &mut MavlinkBackend,
    secs: f64,
    cmd: Option<Twist>,
    mut done: impl FnMut(&MavlinkBackend, &[Option<BackendState>]) -> bool,
) -> (bool, Vec<Option<BackendState>>) {
    let deadline = now_ns() + secs_to_ns(secs);
    let mut states = vec![None; b.robots()];
    while now_ns() < deadline {
        let now = now_ns();
        b.poll(now).unwrap();
        for (i, s) in states.iter_mut().enumerate() {
            if let Some(c) = cmd {
                b.write_command(i, &WheelCommand { twist: c, ..WheelCommand::default() }).unwrap();
            }
            if let Some(n) = b.take_state(i) {
                *s = Some(n);
            }
        }
        if done(b, &states) {
            return (true, states);
        }
        formation_hal::clock::sleep_until_ns(now + 10 * MS);
    }
    (false, states)
}

fn all_ok(b: &MavlinkBackend, _: &[Option<BackendState>]) -> bool {
    (0..b.robots()).all(|i| b.health(i) == Health::Ok)
}

#[test]
fn backend_handshake_drive_and_stop() {
    let port = free_port();
    let mut o = opts(&format!("udpin:127.0.0.1:{port}"), 1, 0.5);
    o.start = Pose::new(2.0, 3.0, 0.6);
    let sim = SimRoverThread::spawn(vec![o]).unwrap();
    let mut b = backend(&[(&format!("udpout:127.0.0.1:{port}"), 1)]);
    let (ok, states) = poll_until(&mut b, 10.0, None, |b, s| all_ok(b, s) && s[0].is_some());
    assert!(ok, "health {:?}", b.health(0));
    let s0 = states[0].unwrap();
    assert!((s0.pose.x - 2.0).abs() < 1e-3 && (s0.pose.y - 3.0).abs() < 1e-3, "{s0:?}");
    assert!((s0.pose.theta - 0.6).abs() < 1e-3);

    // Drive forward at 0.3 m/s for ~1.5 s: the pose moves along the heading.
    let (_, states) = poll_until(&mut b, 1.5, Some(Twist::new(0.3, 0.0)), |_, _| false);
    let s1 = states[0].unwrap();
    let (dx, dy) = (s1.pose.x - s0.pose.x, s1.pose.y - s0.pose.y);
    let dist = dx.hypot(dy);
    assert!(dist > 0.25, "moved {dist} m: {s1:?}");
    assert!((dy.atan2(dx) - 0.6).abs() < 0.02, "along the heading: {dx} {dy}");
    assert!((s1.twist.v - 0.3).abs() < 0.02, "{s1:?}");
    assert!(s1.stamp_ns > s0.stamp_ns && s1.stamp_ns <= now_ns());

    // Stop: v -> 0, the rover holds, health stays Ok (our own HOLD).
    b.stop(0).unwrap();
    let (stopped, states) = poll_until(&mut b, 2.0, None, |_, s| s[0].is_some_and(|s| s.twist.v.abs() < 1e-3));
    assert!(stopped, "{:?}", states[0]);
    let (_, _) = poll_until(&mut b, 1.2, None, |_, _| false);
    assert_eq!(b.health(0), Health::Ok);

    // Moving again leaves HOLD for GUIDED.
    let (_, states) = poll_until(&mut b, 2.0, Some(Twist::new(0.2, 0.0)), |_, s| {
        s[0].is_some_and(|s| (s.twist.v - 0.2).abs() < 0.01)
    });
    assert!(states[0].is_some_and(|s| (s.twist.v - 0.2).abs() < 0.01), "{:?}", states[0]);
    drop(b);
    sim.stop().unwrap();
}

#[test]
fn backend_link_loss_and_reconnect() {
    let port = free_port();
    let url = format!("udpin:127.0.0.1:{port}");
    let sim = SimRoverThread::spawn(vec![opts(&url, 3, 0.2)]).unwrap();
    let mut b = backend(&[(&format!("udpout:127.0.0.1:{port}"), 3)]);
    assert!(poll_until(&mut b, 10.0, None, all_ok).0, "health {:?}", b.health(0));
    // The rover runs 3 s before it reboots, so that its clock (time_boot_ms) goes back by more
    // than a second (a real autopilot's first position after a boot comes 10 s after it): that
    // is how the backend tells a rebooted autopilot, which it sets up again, from a link loss,
    // after which it leaves mode and arming as it finds them.
    assert!(!poll_until(&mut b, 3.0, None, |b, _| b.health(0) != Health::Ok).0, "health {:?}", b.health(0));
    sim.stop().unwrap();
    let t0 = now_ns();
    let (lost, _) = poll_until(&mut b, 4.0, None, |b, _| b.health(0) == Health::LinkLost);
    assert!(lost, "health {:?}", b.health(0));
    assert!(now_ns() - t0 < 3_100 * MS, "lost after {} ms", (now_ns() - t0) / MS);
    // A fresh rover on the same port: MANUAL and disarmed again, the backend redoes it all.
    let sim = SimRoverThread::spawn(vec![opts(&url, 3, 0.2)]).unwrap();
    assert!(poll_until(&mut b, 10.0, None, all_ok).0, "health {:?}", b.health(0));
    drop(b);
    sim.stop().unwrap();
}

#[test]
fn backend_shares_one_link_between_vehicles() {
    let port = free_port();
    let url = format!("udpin:127.0.0.1:{port}");
    let mut a = opts(&url, 1, 0.2);
    let mut c = opts(&url, 2, 0.2);
    a.start = Pose::new(0.0, 0.0, 0.0);
    c.start = Pose::new(5.0, 5.0, 1.0);
    let sim = SimRoverThread::spawn(vec![a, c]).unwrap();
    let out = format!("udpout:127.0.0.1:{port}");
    let mut b = backend(&[(&out, 1), (&out, 2)]);
    assert_eq!(b.links(), 1);
    let (ok, states) = poll_until(&mut b, 10.0, None, |b, s| all_ok(b, s) && s.iter().all(Option::is_some));
    assert!(ok, "health {:?} {:?}", b.health(0), b.health(1));
    assert!(states[0].unwrap().pose.x.abs() < 1e-3 && (states[1].unwrap().pose.x - 5.0).abs() < 1e-3);
    drop(b);
    sim.stop().unwrap();
}

#[test]
fn backend_from_config_reads_the_map_range_sensor() {
    let port = free_port();
    let mut cfg = formation_config::embedded_default().unwrap();
    // 2 m west of the circle (9, 10.2) of radius 1, facing it: P is 0.9 m from its boundary.
    cfg.robots[0].start = Some(Pose::new(7.0, 10.2, 0.0));
    cfg.robots[0].hal = formation_config::HalConfig::Mavlink(hal(&format!("udpout:127.0.0.1:{port}"), 5));
    let mut groups = sim_rovers_for_config(&cfg, &[0]);
    assert_eq!(groups.len(), 1);
    groups[0][0].ekf_ready_after_s = 0.2;
    let sim = SimRoverThread::spawn(groups.remove(0)).unwrap();
    let mut b = MavlinkBackend::from_config(&cfg, &[0], 250).unwrap();
    let (ok, states) = poll_until(&mut b, 10.0, None, |b, s| all_ok(b, s) && s[0].is_some());
    assert!(ok, "health {:?}", b.health(0));
    let o = states[0].unwrap().obstacle.expect("the circle is within the sensing range");
    assert!((o.distance - 0.9).abs() < 1e-3 && o.bearing.abs() < 1e-3 && o.radius == 1.0, "{o:?}");
    drop(b);
    sim.stop().unwrap();
}
