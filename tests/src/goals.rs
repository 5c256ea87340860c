//! The MAVLink goal server end to end: the pymavlink examples against `formationd run` on the
//! simulated backend, malformed and hostile input, MAVLink 2 signing.

use crate::{formationd, workspace};
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavHeader, MavlinkVersion};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A free UDP port on loopback (bound, read, released).
fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The demo configuration with its own fleet name, goal-server port and optional extras.
fn config(tag: &str, extra_goal_server: &str) -> (PathBuf, u16) {
    let port = free_port();
    let fleet = format!("g{tag}{}", std::process::id());
    let text =
        formation_config::EMBEDDED_DEFAULT.replacen("name = \"demo\"", &format!("name = \"{fleet}\""), 1).replacen(
            "url = \"udpin:127.0.0.1:14550\"",
            &format!("url = \"udpin:127.0.0.1:{port}\"\n{extra_goal_server}"),
            1,
        );
    let dir = std::env::temp_dir().join(format!("formation-goals-{fleet}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fleet.toml");
    std::fs::write(&path, text).unwrap();
    (path, port)
}

struct Daemon(Child, PathBuf);

impl Daemon {
    fn start(cfg: &std::path::Path) -> Self {
        // The log goes to a file: a pipe nobody reads would block the daemon once full.
        let log = cfg.with_extension("log");
        let child = Command::new(formationd())
            .args(["run", "--config", cfg.to_str().unwrap()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        Daemon(child, log)
    }
    fn alive(&mut self) -> bool {
        matches!(self.0.try_wait(), Ok(None))
    }
    fn stop(mut self) -> String {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let status = self.0.wait().unwrap();
        assert_eq!(status.code(), Some(0), "daemon exit");
        std::fs::read_to_string(&self.1).unwrap_or_default()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn python() -> PathBuf {
    let p = workspace().join(".venv/bin/python");
    assert!(p.exists(), "{} missing: run `bash .ci/provision` (installs pymavlink)", p.display());
    p
}

/// Runs an example script; returns (exit code, stdout + stderr).
fn example(script: &str, port: u16, args: &[&str]) -> (i32, String) {
    let out = Command::new(python())
        .arg(workspace().join("examples/pymavlink").join(script))
        .args(["--url", &format!("udpout:127.0.0.1:{port}")])
        .args(args)
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code().unwrap_or(-1), text)
}

#[test]
fn pymavlink_examples_drive_the_fleet() {
    let (cfg, port) = config("p", "");
    let daemon = Daemon::start(&cfg);
    let (code, out) = example("telemetry.py", port, &["--seconds", "2", "--robots", "4"]);
    assert_eq!(code, 0, "telemetry: {out}");
    assert!(out.contains("robot 0: east"), "{out}");
    // Parameters: accepted, then refused (overlap) with the old value kept.
    let (code, out) = example("spacing.py", port, &["--value", "1.2"]);
    assert_eq!(code, 0, "spacing: {out}");
    let (code, out) = example("spacing.py", port, &["--value", "0.1"]);
    assert_eq!(code, 2, "spacing 0.1 should be refused: {out}");
    assert!(
        out.contains("FORM_SPACING = 1.2") && out.contains("FORM_SPACING denied: F1 slot 0.10 m < 0.86 m"),
        "{out}"
    );
    // A goal inside an obstacle is denied with its reason; one in the open is reached
    // (spoken in MAVLink 1, as pymavlink does by default).
    let (code, out) = example("goto.py", port, &["--x", "20", "--y", "8.4", "--timeout", "10"]);
    assert_eq!(code, 2, "goal in obstacle: {out}");
    assert!(out.contains("denied: (20.0, 8.4) inside obstacle"), "{out}");
    let (code, out) = example("goto.py", port, &["--x", "6", "--y", "8.5", "--timeout", "60", "--mavlink1"]);
    assert_eq!(code, 0, "goto: {out}");
    assert!(out.contains("reached item 0") && out.contains("arrived"), "{out}");
    // A mission through the mission protocol, started with MISSION_START.
    let (code, out) = example("mission.py", port, &["--points", "7.5,9", "9,8", "--timeout", "60"]);
    assert_eq!(code, 0, "mission: {out}");
    assert!(out.contains("reached item 1") && out.contains("mission complete"), "{out}");
    daemon.stop();
}

fn frame(version: MavlinkVersion, sys: u8, msg: &MavMessage) -> Vec<u8> {
    let mut v = Vec::new();
    mavlink::write_versioned_msg(
        &mut v,
        version,
        MavHeader { system_id: u32::from(sys), component_id: 190, sequence: 0 },
        msg,
    )
    .unwrap();
    v
}

/// Reads messages from `sock` until `pred` accepts one or `timeout` passes.
fn wait_for(sock: &UdpSocket, timeout: Duration, mut pred: impl FnMut(&MavMessage) -> bool) -> Option<MavMessage> {
    let t0 = Instant::now();
    let mut buf = [0u8; 2048];
    while t0.elapsed() < timeout {
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
        while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
            if pred(&m) {
                return Some(m);
            }
        }
    }
    None
}

fn goal(north: f32, east: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
        x: north,
        y: east,
        type_mask: apm::PositionTargetTypemask::from_bits_retain(0x0FF8),
        coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        mavtype: apm::MavType::MAV_TYPE_GCS,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: apm::MavModeFlag::empty(),
        ..Default::default()
    })
}

fn text_of(m: &MavMessage) -> Option<String> {
    match m {
        MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
        _ => None,
    }
}

#[test]
fn malformed_and_hostile_frames_change_nothing() {
    let (cfg, port) = config("b", "");
    let mut daemon = Daemon::start(&cfg);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let t0 = Instant::now();
    while wait_for(&sock, Duration::from_millis(300), |m| matches!(m, MavMessage::HEARTBEAT(_))).is_none() {
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
        assert!(t0.elapsed() < Duration::from_secs(20), "no heartbeat from the daemon");
    }
    // Random datagrams, truncated and corrupted frames, unknown ids.
    let mut x: u64 = 0x2545F4914F6CDD1D;
    let mut rnd = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let good = frame(MavlinkVersion::V2, 200, &goal(8.0, 30.0));
    for i in 0..3000 {
        let mut d: Vec<u8> = match i % 6 {
            0 => (0..(rnd() % 300) as usize).map(|_| rnd() as u8).collect(),
            1 => good[..(rnd() as usize % good.len())].to_vec(),
            2 => {
                let mut g = good.clone();
                let k = rnd() as usize % g.len();
                g[k] ^= 1 + (rnd() as u8 % 255);
                g
            }
            3 => {
                let mut g = good.clone();
                g[7] = 0xEE;
                g[8] = 0xEE;
                g
            }
            4 => frame(MavlinkVersion::V1, 200, &goal(f32::NAN, f32::INFINITY)),
            _ => [0xFD, 0xFE].iter().copied().chain((0..(rnd() % 40) as usize).map(|_| rnd() as u8)).collect(),
        };
        if d.is_empty() {
            d.push(0xFD);
        }
        let _ = sock.send(&d);
    }
    // UDP drops what does not fit the server's socket buffer: let it drain the flood, and
    // forget what it sent us meanwhile.
    std::thread::sleep(Duration::from_millis(1500));
    let drain = Instant::now();
    let mut scratch = [0u8; 2048];
    while drain.elapsed() < Duration::from_millis(300) {
        let _ = sock.recv(&mut scratch);
    }
    // A NaN goal is denied with a reason.
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &goal(f32::NAN, 1.0)));
    assert!(wait_for(&sock, Duration::from_secs(5), |m| text_of(m).is_some_and(|t| t.contains("denied"))).is_some());
    // Mission protocol abuse: a huge count, items out of order and duplicated.
    let count = |n: u16| {
        frame(
            MavlinkVersion::V2,
            200,
            &MavMessage::MISSION_COUNT(apm::MISSION_COUNT_DATA { count: n, ..Default::default() }),
        )
    };
    let item = |seq: u16, east: f64, north: f64| {
        frame(
            MavlinkVersion::V2,
            200,
            &MavMessage::MISSION_ITEM_INT(apm::MISSION_ITEM_INT_DATA {
                seq,
                command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
                frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
                x: (north * 1e4) as i32,
                y: (east * 1e4) as i32,
                ..Default::default()
            }),
        )
    };
    let _ = sock.send(&count(60000));
    let nack = wait_for(&sock, Duration::from_secs(3), |m| matches!(m, MavMessage::MISSION_ACK(_)))
        .expect("ack for huge count");
    assert!(
        matches!(&nack, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_NO_SPACE),
        "{nack:?}"
    );
    let _ = sock.send(&count(2));
    let _ = sock.send(&item(1, 7.0, 8.0)); // out of order
    let _ = sock.send(&item(0, 6.0, 9.0));
    let _ = sock.send(&item(0, 6.0, 9.0)); // duplicate
    let req =
        wait_for(&sock, Duration::from_secs(3), |m| matches!(m, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1));
    assert!(req.is_some(), "the server should ask for item 1");
    let _ = sock.send(&item(1, 7.0, 8.0));
    let ack =
        wait_for(&sock, Duration::from_secs(3), |m| matches!(m, MavMessage::MISSION_ACK(_))).expect("mission ack");
    assert!(
        matches!(&ack, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_ACCEPTED),
        "{ack:?}"
    );
    assert!(daemon.alive(), "the daemon died");
    // A valid goal afterwards still works: accepted and reached.
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &goal(8.5, 5.5)));
    assert!(
        wait_for(&sock, Duration::from_secs(5), |m| text_of(m).is_some_and(|t| t.contains("accepted"))).is_some(),
        "goal not accepted"
    );
    let reached = wait_for(&sock, Duration::from_secs(40), |m| {
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
        matches!(m, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 0)
    });
    assert!(reached.is_some(), "goal not reached after the abuse");
    daemon.stop();
}

#[test]
fn signing_rejects_unsigned_and_wrongly_signed_messages() {
    let key = [7u8; 32];
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    let key_file = std::env::temp_dir().join(format!("formation-key-{}", std::process::id()));
    std::fs::write(&key_file, &hex).unwrap();
    let (cfg, port) = config("s", &format!("signing_key_file = \"{}\"", key_file.display()));
    let daemon = Daemon::start(&cfg);
    let open = || {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.connect(("127.0.0.1", port)).unwrap();
        s.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
        s
    };
    let signed = |k: [u8; 32], msg: &MavMessage| {
        let sd = mavlink::SigningData::from_config(mavlink::SigningConfig::new(k, 1, true, false));
        let mut v = Vec::new();
        let h = MavHeader { system_id: 200, component_id: 190, sequence: 0 };
        mavlink::write_versioned_msg_signed(&mut v, MavlinkVersion::V2, h, msg, Some(&sd)).unwrap();
        v
    };
    std::thread::sleep(Duration::from_millis(500));
    // Unsigned and wrongly signed clients get nothing back, and their goals do nothing.
    let unsigned = open();
    let wrong = open();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        let _ = unsigned.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
        let _ = unsigned.send(&frame(MavlinkVersion::V1, 200, &goal(8.0, 6.0)));
        let _ = wrong.send(&signed([9u8; 32], &heartbeat()));
        std::thread::sleep(Duration::from_millis(200));
    }
    let mut buf = [0u8; 512];
    assert!(unsigned.recv(&mut buf).is_err(), "an unsigned client was answered");
    assert!(wrong.recv(&mut buf).is_err(), "a wrongly signed client was answered");
    // A client with the key is served.
    let good = open();
    let t0 = Instant::now();
    let mut got = None;
    while got.is_none() && t0.elapsed() < Duration::from_secs(10) {
        let _ = good.send(&signed(key, &heartbeat()));
        got = wait_for(&good, Duration::from_millis(500), |m| matches!(m, MavMessage::HEARTBEAT(_)));
    }
    assert!(got.is_some(), "a correctly signed client was not served");
    let _ = good.send(&signed(key, &goal(8.5, 5.0)));
    assert!(wait_for(&good, Duration::from_secs(5), |m| text_of(m).is_some_and(|t| t.contains("accepted"))).is_some());
    let log = daemon.stop();
    assert!(!log.contains(&hex), "the key must never be logged");
    assert!(log.contains("rejected_unsigned") && !log.contains("rejected_unsigned: 0"), "{log}");
}
