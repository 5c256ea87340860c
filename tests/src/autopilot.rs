//! The fleet as ground stations see a vehicle: an ArduPilot-Rover-like autopilot on
//! component 1 and every robot a MAVLink system of its own, against `formationd run` on the
//! simulated backend; then MAVSDK (the native `mavsdk` package) and MAVProxy, scripted.

// PING is deprecated in the XML (for TIMESYNC) but still sent by ground stations.
#![allow(deprecated)]

use crate::goals::{Daemon, free_port, heartbeat, python, text_of};
use crate::workspace;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavHeader, MavlinkVersion};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

/// The map origin of these tests.
const ORIGIN: (f64, f64) = (47.397742, 8.545594);

/// The demo fleet with a map origin and no configured mission (the fleet starts in HOLD),
/// its goal server on a free port; `extra` goes into `[goal_server]`.
fn config(tag: &str, extra: &str) -> (PathBuf, u16) {
    let port = free_port();
    let fleet = format!("a{tag}{}", std::process::id());
    let text = formation_config::EMBEDDED_DEFAULT
        .replacen("name = \"demo\"", &format!("name = \"{fleet}\""), 1)
        .replacen("url = \"udpin:127.0.0.1:14550\"", &format!("url = \"udpin:127.0.0.1:{port}\"\n{extra}"), 1)
        .replacen(
            "[map.bounds]",
            &format!("[map]\norigin = {{ lat = {}, lon = {}, alt = 488.0 }}\n\n[map.bounds]", ORIGIN.0, ORIGIN.1),
            1,
        )
        .replacen("[mission]\ngoals = [[27.0, 8.0]]\n", "[mission]\ngoals = []\n", 1);
    assert!(text.contains("goals = []") && text.contains("origin = {"), "the demo changed: update this test");
    let dir = std::env::temp_dir().join(format!("formation-autopilot-{fleet}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fleet.toml");
    std::fs::write(&path, text).unwrap();
    (path, port)
}

/// Latitude and longitude of map point (east, north), by the flat-earth rule (good to
/// millimetres over the demo's 30 m).
fn global(east: f64, north: f64) -> (f64, f64) {
    let r = 6_378_137.0;
    (ORIGIN.0 + (north / r).to_degrees(), ORIGIN.1 + (east / (r * ORIGIN.0.to_radians().cos())).to_degrees())
}

/// A ground station's socket, as system 255 component 190.
struct Gcs {
    sock: UdpSocket,
    last_heartbeat: Instant,
    /// STATUSTEXTs seen while waiting for COMMAND_ACKs.
    texts: Vec<String>,
}

impl Gcs {
    fn connect(port: u16) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.connect(("127.0.0.1", port)).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let mut g = Gcs { sock, last_heartbeat: Instant::now() - Duration::from_secs(2), texts: Vec::new() };
        let t0 = Instant::now();
        while g
            .wait(Duration::from_millis(300), |h, m| h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_)))
            .is_none()
        {
            assert!(t0.elapsed() < Duration::from_secs(20), "no heartbeat from the daemon");
        }
        g
    }

    fn send(&self, msg: &MavMessage) {
        let mut v = Vec::new();
        let h = MavHeader { system_id: 255, component_id: 190, sequence: 0 };
        mavlink::write_versioned_msg(&mut v, MavlinkVersion::V2, h, msg).unwrap();
        self.sock.send(&v).unwrap();
    }

    /// Every message for `d`, with its header (our heartbeat keeps us known).
    fn collect(&mut self, d: Duration) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        self.wait(d, |h, m| {
            out.push((*h, m.clone()));
            false
        });
        out
    }

    /// Reads until `pred` accepts a message or `d` passes.
    fn wait(
        &mut self,
        d: Duration,
        mut pred: impl FnMut(&MavHeader, &MavMessage) -> bool,
    ) -> Option<(MavHeader, MavMessage)> {
        let t0 = Instant::now();
        let mut buf = [0u8; 2048];
        while t0.elapsed() < d {
            if self.last_heartbeat.elapsed() >= Duration::from_secs(1) {
                self.last_heartbeat = Instant::now();
                self.send(&heartbeat());
            }
            let Ok(n) = self.sock.recv(&mut buf) else { continue };
            let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
            while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                if pred(&h, &m) {
                    return Some((h, m));
                }
            }
        }
        None
    }

    /// Sends a COMMAND_LONG to (system, component) and returns the COMMAND_ACK's header and
    /// result.
    fn command(&mut self, system: u8, component: u8, command: apm::MavCmd, p: [f32; 7]) -> (MavHeader, apm::MavResult) {
        self.send(&MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: system,
            target_component: component,
            confirmation: 0,
        }));
        let mut texts = std::mem::take(&mut self.texts);
        let got = self.wait(Duration::from_secs(3), |_, m| {
            texts.extend(text_of(m));
            matches!(m, MavMessage::COMMAND_ACK(a) if a.command == command)
        });
        self.texts = texts;
        match got {
            Some((h, MavMessage::COMMAND_ACK(a))) => (h, a.result),
            _ => panic!("no COMMAND_ACK for {command:?} to {system}:{component}"),
        }
    }

    /// The latest LOCAL_POSITION_NED speed of every system heard for `d`.
    fn speeds(&mut self, d: Duration) -> std::collections::BTreeMap<u32, f32> {
        let mut out = std::collections::BTreeMap::new();
        for (h, m) in self.collect(d) {
            if let MavMessage::LOCAL_POSITION_NED(p) = m {
                out.insert(h.system_id, p.vx.hypot(p.vy));
            }
        }
        out
    }

    /// The fleet's HEARTBEAT (system 1, component 1).
    fn fleet_heartbeat(&mut self) -> apm::HEARTBEAT_DATA {
        match self.wait(Duration::from_secs(3), |h, m| {
            h.system_id == 1 && h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_))
        }) {
            Some((_, MavMessage::HEARTBEAT(hb))) => hb,
            _ => panic!("no fleet heartbeat"),
        }
    }
}

fn mode_params(custom: u32) -> [f32; 7] {
    [1.0, custom as f32, 0.0, 0.0, 0.0, 0.0, 0.0]
}

#[test]
fn the_fleet_is_a_ground_rover_autopilot_and_each_robot_a_system() {
    let (cfg, port) = config("i", "");
    let daemon = Daemon::start(&cfg);
    let mut gcs = Gcs::connect(port);
    // Identity: one ground rover per robot, the fleet in HOLD and armed, the followers FOLLOW.
    let got = gcs.collect(Duration::from_millis(2500));
    let beats: Vec<_> = got
        .iter()
        .filter_map(|(h, m)| match m {
            MavMessage::HEARTBEAT(hb) if h.component_id == 1 => Some((h.system_id, hb.clone())),
            _ => None,
        })
        .collect();
    for sys in 1..=4u32 {
        let hb = beats
            .iter()
            .find(|(s, _)| *s == sys)
            .map(|(_, hb)| hb.clone())
            .unwrap_or_else(|| panic!("no heartbeat of system {sys}"));
        assert_eq!(hb.mavtype, apm::MavType::MAV_TYPE_GROUND_ROVER);
        assert_eq!(hb.autopilot, apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert!(hb.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED), "system {sys} armed");
        assert_eq!(hb.custom_mode, if sys == 1 { 4 } else { 6 }, "system {sys}: HOLD for the fleet, FOLLOW else");
    }
    // Each robot's own telemetry, at the default 10 Hz; the leader at its start (3, 8).
    for sys in 1..=4u32 {
        let n = got.iter().filter(|(h, m)| h.system_id == sys && matches!(m, MavMessage::ATTITUDE(_))).count();
        assert!((15..=35).contains(&n), "system {sys}: {n} ATTITUDE in 2.5 s");
    }
    let leader_gp = got.iter().rev().find_map(|(h, m)| match m {
        MavMessage::GLOBAL_POSITION_INT(g) if h.system_id == 1 => Some(g.clone()),
        _ => None,
    });
    let gp = leader_gp.expect("the leader's GLOBAL_POSITION_INT");
    let (lat, lon) = global(3.0, 8.0);
    assert!((f64::from(gp.lat) / 1e7 - lat).abs() < 1e-6 && (f64::from(gp.lon) / 1e7 - lon).abs() < 1e-6, "{gp:?}");

    // AUTOPILOT_VERSION on request: the ACK first, from the component asked, then the message.
    gcs.send(&MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: 148.0,
        command: apm::MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    let mut order = Vec::new();
    gcs.wait(Duration::from_secs(3), |h, m| {
        match m {
            MavMessage::COMMAND_ACK(a) if a.command == apm::MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                order.push(("ack", h.component_id, a.result == apm::MavResult::MAV_RESULT_ACCEPTED))
            }
            MavMessage::AUTOPILOT_VERSION(v) => order.push((
                "version",
                h.component_id,
                v.capabilities.contains(apm::MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT),
            )),
            _ => {}
        }
        order.len() == 2
    });
    assert_eq!(order, [("ack", 1, true), ("version", 1, true)]);
    // Addressed to component 191, answered from 191.
    let (h, r) = gcs.command(1, 191, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!((h.system_id, h.component_id, r), (1, 191, apm::MavResult::MAV_RESULT_ACCEPTED));
    // HOME_POSITION and GPS_GLOBAL_ORIGIN.
    gcs.send(&MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: 49.0,
        command: apm::MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    let origin = gcs.wait(Duration::from_secs(3), |_, m| matches!(m, MavMessage::GPS_GLOBAL_ORIGIN(_)));
    let Some((_, MavMessage::GPS_GLOBAL_ORIGIN(o))) = origin else { panic!("no GPS_GLOBAL_ORIGIN") };
    assert_eq!((o.latitude, o.longitude), ((ORIGIN.0 * 1e7).round() as i32, (ORIGIN.1 * 1e7).round() as i32));
    let home = gcs.wait(Duration::from_secs(3), |_, m| matches!(m, MavMessage::HOME_POSITION(_)));
    let Some((_, MavMessage::HOME_POSITION(hp))) = home else { panic!("no HOME_POSITION") };
    assert!((f64::from(hp.latitude) / 1e7 - lat).abs() < 1e-6 && (f64::from(hp.longitude) / 1e7 - lon).abs() < 1e-6);
    // Its local position is NED: x north 8 m, y east 3 m.
    assert!((hp.x - 8.0).abs() < 1e-3 && (hp.y - 3.0).abs() < 1e-3, "{hp:?}");
    // A message it does not have: denied, not silence.
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, [9999.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_DENIED);

    // PING: answered with its own sequence, addressed back.
    gcs.send(&MavMessage::PING(apm::PING_DATA { time_usec: 12345, seq: 77, target_system: 0, target_component: 0 }));
    let pong = gcs.wait(Duration::from_secs(3), |_, m| matches!(m, MavMessage::PING(_)));
    let Some((_, MavMessage::PING(p))) = pong else { panic!("no PING answer") };
    assert_eq!((p.time_usec, p.seq, p.target_system, p.target_component), (12345, 77, 255, 190));

    // SET_MESSAGE_INTERVAL: the leader's ATTITUDE at 4 Hz, a follower's left at 10 Hz; too
    // fast is denied.
    let (_, r) =
        gcs.command(1, 1, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [30.0, 250_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_ACCEPTED);
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [30.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_DENIED);
    let got = gcs.collect(Duration::from_secs(3));
    let count =
        |sys: u32| got.iter().filter(|(h, m)| h.system_id == sys && matches!(m, MavMessage::ATTITUDE(_))).count();
    assert!((9..=15).contains(&count(1)), "leader ATTITUDE at 4 Hz: {} in 3 s", count(1));
    assert!((24..=40).contains(&count(2)), "follower ATTITUDE at 10 Hz: {} in 3 s", count(2));
    // A follower's system is not the fleet's to command: denied, from that system, with why.
    let (h, r) = gcs.command(2, 1, apm::MavCmd::MAV_CMD_DO_SET_MODE, mode_params(15));
    assert_eq!((h.system_id, r), (2, apm::MavResult::MAV_RESULT_DENIED));
    assert!(gcs.texts.iter().any(|t| t.contains("follows its leader")), "the denial says why: {:?}", gcs.texts);
    // Sequence numbers per (system, component): no gaps on loopback.
    let mut last = std::collections::HashMap::new();
    let mut gaps = 0u32;
    for (h, _) in gcs.collect(Duration::from_secs(2)) {
        if let Some(prev) = last.insert((h.system_id, h.component_id), h.sequence) {
            gaps += u32::from(h.sequence.wrapping_sub(prev).wrapping_sub(1));
        }
    }
    assert!(last.len() >= 5 && gaps == 0, "{gaps} gaps over {:?}", last.keys());
    daemon.stop();
}

#[test]
fn modes_and_arming_drive_and_stop_the_fleet() {
    let (cfg, port) = config("m", "");
    let daemon = Daemon::start(&cfg);
    let mut gcs = Gcs::connect(port);
    let (lat, lon) = global(12.0, 8.0);
    let reposition = |gcs: &mut Gcs| {
        gcs.send(&MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
            param1: -1.0,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            command: apm::MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            target_component: 1,
            frame: apm::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        }));
        match gcs.wait(
            Duration::from_secs(3),
            |_, m| matches!(m, MavMessage::COMMAND_ACK(a) if a.command == apm::MavCmd::MAV_CMD_DO_REPOSITION),
        ) {
            Some((_, MavMessage::COMMAND_ACK(a))) => a.result,
            _ => panic!("no ACK of DO_REPOSITION"),
        }
    };
    // A goal: GUIDED, the leader drives.
    assert_eq!(reposition(&mut gcs), apm::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(gcs.fleet_heartbeat().custom_mode, 15, "GUIDED after a goal");
    let moving = gcs.speeds(Duration::from_secs(2));
    assert!(moving[&1] > 0.1, "the leader drives: {moving:?}");
    // HOLD by DO_SET_MODE: the leader stops.
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_DO_SET_MODE, mode_params(4));
    assert_eq!(r, apm::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(gcs.fleet_heartbeat().custom_mode, 4);
    gcs.collect(Duration::from_secs(2));
    let held = gcs.speeds(Duration::from_millis(500));
    assert!(held[&1] < 0.02, "the leader holds: {held:?}");
    // A mode the fleet does not have: denied, and said.
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_DO_SET_MODE, mode_params(0));
    assert_eq!(r, apm::MavResult::MAV_RESULT_DENIED);
    // A goal again, then disarm: every robot brakes to a stop (0.7 m/s at 1.5 m/s^2 takes
    // under 0.5 s) and stays; goals are denied; the heartbeat says disarmed.
    assert_eq!(reposition(&mut gcs), apm::MavResult::MAV_RESULT_ACCEPTED);
    assert!(gcs.speeds(Duration::from_millis(1500))[&1] > 0.1, "driving before the disarm");
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_ACCEPTED);
    gcs.collect(Duration::from_secs(1));
    let stopped = gcs.speeds(Duration::from_secs(2));
    assert_eq!(stopped.len(), 4, "{stopped:?}");
    assert!(stopped.values().all(|&v| v < 0.01), "every robot stopped: {stopped:?}");
    let hb = gcs.fleet_heartbeat();
    assert!(!hb.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED), "{hb:?}");
    assert_eq!(reposition(&mut gcs), apm::MavResult::MAV_RESULT_DENIED);
    // Armed again, a goal drives.
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(reposition(&mut gcs), apm::MavResult::MAV_RESULT_ACCEPTED);
    assert!(gcs.speeds(Duration::from_secs(2))[&1] > 0.1, "driving after arming");
    // RTL: back to the start (3, 8), then HOLD.
    let (_, r) = gcs.command(1, 1, apm::MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0; 7]);
    assert_eq!(r, apm::MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(gcs.fleet_heartbeat().custom_mode, 11, "RTL");
    let back = gcs.wait(Duration::from_secs(60), |h, m| {
        h.system_id == 1 && h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(hb) if hb.custom_mode == 4)
    });
    assert!(back.is_some(), "HOLD at home after RTL");
    let at =
        gcs.wait(Duration::from_secs(2), |h, m| h.system_id == 1 && matches!(m, MavMessage::LOCAL_POSITION_NED(_)));
    let Some((_, MavMessage::LOCAL_POSITION_NED(p))) = at else { panic!("no position") };
    assert!((f64::from(p.y) - 3.0).hypot(f64::from(p.x) - 8.0) < 0.5, "home is (3, 8): at east {} north {}", p.y, p.x);
    daemon.stop();
}

/// Runs a script of `tests/python/`; (exit code, output).
fn script(name: &str, args: &[String]) -> (i32, String) {
    let out = Command::new(python()).arg(workspace().join("tests/python").join(name)).args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code().unwrap_or(-1), text)
}

#[test]
fn mavsdk_discovers_and_drives_the_fleet() {
    let (cfg, port) = config("s", "");
    let daemon = Daemon::start(&cfg);
    let args: Vec<String> = [
        "--url",
        &format!("udpout://127.0.0.1:{port}"),
        "--origin",
        &format!("{},{}", ORIGIN.0, ORIGIN.1),
        "--home",
        "3,8",
        "--goal",
        "7,9",
        "--mission",
        "6,8",
        "7.5,9.5",
        "--robots",
        "4",
        "--timeout",
        "150",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let (code, out) = script("mavsdk_fleet.py", &args);
    eprintln!("{out}");
    let log = daemon.stop();
    assert_eq!(code, 0, "mavsdk_fleet.py:\n{out}\ndaemon log:\n{log}");
}

#[test]
fn mavproxy_drives_the_fleet_without_setting_a_target() {
    let (cfg, port) = config("x", "");
    let daemon = Daemon::start(&cfg);
    // QGC WPL 110: home (item 0), then two waypoints, MAV_FRAME_GLOBAL_RELATIVE_ALT (3).
    let wpl = cfg.with_file_name("mission.waypoints");
    let mut text = String::from("QGC WPL 110\n");
    for (k, (e, n)) in [(3.0, 8.0), (6.0, 8.0), (7.5, 9.5)].into_iter().enumerate() {
        let (lat, lon) = global(e, n);
        let frame = if k == 0 { 0 } else { 3 };
        text += &format!("{k}\t{}\t{frame}\t16\t0\t0\t0\t0\t{lat:.8}\t{lon:.8}\t0\t1\n", u8::from(k == 0));
    }
    std::fs::write(&wpl, text).unwrap();
    let args: Vec<String> =
        ["--url", &format!("udpout:127.0.0.1:{port}"), "--wpl", wpl.to_str().unwrap(), "--timeout", "150"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    let (code, out) = script("mavproxy_fleet.py", &args);
    eprintln!("{out}");
    let log = daemon.stop();
    assert_eq!(code, 0, "mavproxy_fleet.py:\n{out}\ndaemon log:\n{log}");
}
