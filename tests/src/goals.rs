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
pub(crate) fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The demo configuration with its own fleet name, goal-server port and optional extras.
pub(crate) fn config(tag: &str, extra_goal_server: &str) -> (PathBuf, u16) {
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

pub(crate) struct Daemon(Child, PathBuf);

impl Daemon {
    pub(crate) fn start(cfg: &std::path::Path) -> Self {
        Self::start_with(cfg, &[])
    }
    /// [`Daemon::start`] with more arguments of `run`.
    pub(crate) fn start_with(cfg: &std::path::Path, extra: &[&str]) -> Self {
        // The log goes to a file: a pipe nobody reads would block the daemon once full.
        let log = cfg.with_extension("log");
        let child = Command::new(formationd())
            .args(["run", "--config", cfg.to_str().unwrap()])
            .args(extra)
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
    pub(crate) fn stop(mut self) -> String {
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

pub(crate) fn python() -> PathBuf {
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
    // A goal of more than 15 s (the server forgets a client silent for 15 s): the example
    // sends heartbeats while it waits.
    let t0 = Instant::now();
    let (code, out) = example("goto.py", port, &["--x", "14", "--y", "8.5", "--timeout", "90", "--mavlink1"]);
    assert_eq!(code, 0, "goto: {out}");
    assert!(t0.elapsed() > Duration::from_secs(15), "the goal took only {:?}", t0.elapsed());
    assert!(out.contains("reached item 0") && out.contains("arrived"), "{out}");
    // A mission through the mission protocol, started with MISSION_START.
    let (code, out) = example("mission.py", port, &["--points", "7.5,9", "9,8", "--timeout", "60"]);
    assert_eq!(code, 0, "mission: {out}");
    assert!(out.contains("reached item 1") && out.contains("mission complete"), "{out}");
    daemon.stop();
}

/// `run --record` with a ground station: the goal it sends is in the recording (on `/goals`,
/// as the leader's new path and as a log line), the goal it was denied is a warning on `/log`,
/// and the fleet status is there at 10 Hz; read back by PyPI's `mcap`.
#[test]
fn a_recorded_run_holds_the_goals_it_was_sent_its_denials_and_the_fleet_status() {
    let (cfg, port) = config("rec", "");
    let file = cfg.with_extension("mcap");
    let daemon = Daemon::start_with(&cfg, &["--record", file.to_str().unwrap()]);
    let (code, out) = example("goto.py", port, &["--x", "20", "--y", "8.4", "--timeout", "10"]);
    assert_eq!(code, 2, "a goal inside an obstacle is denied: {out}");
    let (code, out) = example("goto.py", port, &["--x", "7.5", "--y", "9", "--timeout", "60"]);
    assert_eq!(code, 0, "goto: {out}");
    daemon.stop();
    let check = Command::new(python())
        .arg(workspace().join("tests/python/mcap_check.py"))
        .args(["--mcap", file.to_str().unwrap(), "--ids", "leader,left,right,tail", "--goals", "1"])
        .args(["--denials", "1"])
        .output()
        .unwrap();
    let report = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert_eq!(check.status.code(), Some(0), "{report}");
    for step in ["counts", "scene", "status", "goals", "denials"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    assert!(report.contains("the last to (7.50, 9.00)"), "{report}");
    let _ = std::fs::remove_file(&file);
}

pub(crate) fn frame(version: MavlinkVersion, sys: u8, msg: &MavMessage) -> Vec<u8> {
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
pub(crate) fn wait_for(
    sock: &UdpSocket,
    timeout: Duration,
    mut pred: impl FnMut(&MavMessage) -> bool,
) -> Option<MavMessage> {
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

pub(crate) fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        mavtype: apm::MavType::MAV_TYPE_GCS,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: apm::MavModeFlag::empty(),
        ..Default::default()
    })
}

pub(crate) fn text_of(m: &MavMessage) -> Option<String> {
    match m {
        MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_string()),
        _ => None,
    }
}

#[test]
fn malformed_and_hostile_frames_change_nothing() {
    let (cfg, port) = config("b", "");
    let mut daemon = Daemon::start(&cfg);
    let sock = connect(port);
    sock.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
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
    drain(&sock);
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

/// Connects to the goal server on `port` (heartbeats until it answers).
pub(crate) fn connect(port: u16) -> UdpSocket {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let t0 = Instant::now();
    while wait_for(&sock, Duration::from_millis(300), |m| matches!(m, MavMessage::HEARTBEAT(_))).is_none() {
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
        assert!(t0.elapsed() < Duration::from_secs(20), "no heartbeat from the daemon");
    }
    sock
}

fn param_set(name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 191,
        param_id: name.into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// Empties `sock`'s receive buffer. The server streams about 76 datagrams a second to a
/// client; the kernel holds at most 256 (212 992 bytes on loopback), so after a quiet wait of
/// a few seconds the buffer is full and an answer to the next request would be dropped if
/// it arrived before the test read the backlog.
pub(crate) fn drain(sock: &UdpSocket) {
    sock.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 2048];
    while sock.recv(&mut buf).is_ok() {}
    sock.set_nonblocking(false).unwrap();
}

/// Every message from `sock` for `d`.
pub(crate) fn collect(sock: &UdpSocket, d: Duration) -> Vec<MavMessage> {
    let t0 = Instant::now();
    let mut out = Vec::new();
    let mut buf = [0u8; 2048];
    while t0.elapsed() < d {
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
        while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
            out.push(m);
        }
    }
    out
}

#[test]
fn a_burst_of_requests_is_answered_only_with_what_the_loop_does() {
    use crate::procs::modes;
    use formation_control::automaton::Mode;
    let (cfg, port) = config("t", "");
    let fleet = crate::procs::quoted_after(&cfg, "name = \"");
    let daemon = Daemon::start(&cfg);
    let observer = formation_hal::channels::Channels::open(&fleet, "test-observer-t").unwrap();
    let status = observer.status_subscriber().unwrap();
    let (leader, tail) = (observer.state_subscriber("leader").unwrap(), observer.state_subscriber("tail").unwrap());
    let sock = connect(port);
    // The demo drives its mission; then, in one burst, 100 parameter sets (99 gains and a
    // slot) with a pause in the middle (what `param load` of a tuned file and a pause do).
    let gain = |k: usize| frame(MavlinkVersion::V2, 200, &param_set("FORM_K_L", 1.0 + 0.01 * k as f32));
    let pause = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        command: apm::MavCmd::MAV_CMD_DO_PAUSE_CONTINUE,
        param1: 0.0,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    let mut burst: Vec<Vec<u8>> = (0..49).map(gain).collect();
    burst.push(frame(MavlinkVersion::V2, 200, &pause));
    burst.extend((49..99).map(gain));
    burst.push(frame(MavlinkVersion::V2, 200, &param_set("F3_L_D", 2.4)));
    for b in &burst {
        let _ = sock.send(b);
    }
    let got = collect(&sock, Duration::from_secs(3));
    // Every PARAM_SET is answered by one PARAM_VALUE; the pause by one COMMAND_ACK.
    let echoes: Vec<(String, f32)> = got
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => Some((p.param_id.to_str().unwrap_or("").to_string(), p.param_value)),
            _ => None,
        })
        .collect();
    assert_eq!(echoes.len(), 100, "{echoes:?}");
    let ack = got.iter().find_map(|m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == apm::MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => Some(a.result),
        _ => None,
    });
    let slot = echoes.iter().find(|(n, _)| n == "F3_L_D").map(|e| e.1).expect("the slot's echo");
    let applied = echoes.iter().filter(|(n, v)| n == "FORM_K_L" && *v != 1.0).count();
    eprintln!("burst: {applied} of 99 gain sets applied, slot echo {slot}, pause {ack:?}");
    // What was echoed is what the loop does: a refused request says so, and the value in
    // force afterwards is the last one echoed.
    let texts: Vec<String> = got.iter().filter_map(text_of).collect();
    let gains: Vec<f32> = echoes.iter().filter(|(n, _)| n == "FORM_K_L").map(|e| e.1).collect();
    let refused = texts.iter().filter(|t| t.contains("FORM_K_L not set")).count();
    let asked: Vec<f32> = (0..99).map(|k| 1.0 + 0.01 * k as f32).collect();
    let mismatched = gains.iter().zip(&asked).filter(|(g, a)| g != a).count();
    assert!(mismatched <= refused, "{mismatched} echoes differ from the set, {refused} refusals said");
    let read = apm::PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "FORM_K_L".into(),
    };
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &MavMessage::PARAM_REQUEST_READ(read)));
    let now = wait_for(
        &sock,
        Duration::from_secs(2),
        |m| matches!(m, MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok("FORM_K_L")),
    );
    let Some(MavMessage::PARAM_VALUE(now)) = now else { panic!("no FORM_K_L") };
    assert_eq!(Some(&now.param_value), gains.last(), "the value in force is the last echoed");
    if slot != 2.4 {
        assert!(texts.iter().any(|t| t.contains("F3_L_D not set: the control loop is busy")), "{texts:?}");
    }
    match ack {
        Some(apm::MavResult::MAV_RESULT_ACCEPTED) => {
            assert!(texts.iter().any(|t| t.contains("paused: leader holds")), "{texts:?}");
            std::thread::sleep(Duration::from_millis(1500));
            drain(&sock);
            let v = leader.newest().unwrap().expect("a leader state").v;
            assert!(v.abs() < 0.02, "acknowledged pause, yet the leader drives at {v} m/s");
        }
        Some(apm::MavResult::MAV_RESULT_TEMPORARILY_REJECTED) => {
            assert!(texts.iter().any(|t| t.contains("MAV_CMD_DO_PAUSE_CONTINUE not done")), "{texts:?}")
        }
        other => panic!("the pause was answered {other:?}"),
    }
    // Once the burst is through, the slot is set (echo 2.4) and the tail does keep it.
    let resume = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA { param1: 1.0, ..pause_data(&pause) });
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &resume));
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &param_set("F3_L_D", 2.4)));
    let echo = wait_for(
        &sock,
        Duration::from_secs(3),
        |m| matches!(m, MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok("F3_L_D")),
    );
    let Some(MavMessage::PARAM_VALUE(p)) = echo else { panic!("no echo of F3_L_D") };
    assert_eq!(p.param_value, 2.4);
    std::thread::sleep(Duration::from_secs(6));
    drain(&sock);
    let s = status.newest().unwrap().expect("a status");
    assert!(modes(&s)[3] == Mode::Formation, "tail mode {:?}", modes(&s)[3]);
    let (l, t) = (leader.newest().unwrap().unwrap(), tail.newest().unwrap().unwrap());
    let p_tail = (t.x + 0.1 * t.theta.cos(), t.y + 0.1 * t.theta.sin());
    let d = (p_tail.0 - l.x).hypot(p_tail.1 - l.y);
    assert!((d - 2.4).abs() < 0.1, "the loop keeps the tail at {d:.2} m after the echo said 2.4");
    // A slot whose point would lie off the map at the leader's pose is refused, old value kept:
    // the shortest whole-metre F1 distance (its bearing is +120 deg) whose point is 2 m off the
    // 30 x 16 m map where the leader was last seen (the server's view of it may be older).
    let bearing = l.theta + 2.0 * std::f64::consts::PI / 3.0;
    let off = |d: f64| {
        let (x, y) = (l.x + d * bearing.cos(), l.y + d * bearing.sin());
        !(-2.0..=32.0).contains(&x) || !(-2.0..=18.0).contains(&y)
    };
    let far = (5..=34).map(f64::from).find(|&d| off(d)).expect("some distance leaves the map");
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &param_set("F1_L_D", far as f32)));
    let got = collect(&sock, Duration::from_secs(1));
    assert_eq!(values_of(&got, "F1_L_D"), vec![1.0], "F1_L_D = {far}: {got:?}");
    let texts: Vec<String> = got.iter().filter_map(text_of).collect();
    // (Longer than 50 bytes: two STATUSTEXT chunks.)
    let joined = texts.concat();
    assert!(joined.contains("F1_L_D denied: F1 slot point") && joined.contains("off the map"), "{texts:?}");
    daemon.stop();
}

fn pause_data(m: &MavMessage) -> apm::COMMAND_LONG_DATA {
    match m {
        MavMessage::COMMAND_LONG(d) => d.clone(),
        _ => unreachable!("a COMMAND_LONG"),
    }
}

/// The demo's goal server in this process on a free port, the loop's side of its port (which
/// nothing services unless the test does), and a client socket connected to it.
fn in_process_server() -> (formationd::goal_server::GoalServer, formationd::rt::goal_port::LoopSide, UdpSocket) {
    in_process_server_with(|_| {})
}

/// [`in_process_server`] with the demo configuration changed by `edit` first.
fn in_process_server_with(
    edit: impl FnOnce(&mut formation_config::Config),
) -> (formationd::goal_server::GoalServer, formationd::rt::goal_port::LoopSide, UdpSocket) {
    let mut cfg = formation_config::embedded_default().unwrap();
    cfg.goal_server.url = "udpin:127.0.0.1:0".to_string();
    edit(&mut cfg);
    let (loop_side, server_side) = formationd::rt::goal_port::port(cfg.robots.len());
    let server = formationd::goal_server::GoalServer::new(std::sync::Arc::new(cfg), server_side).unwrap();
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(("127.0.0.1", server.local_addr().unwrap().port())).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    (server, loop_side, sock)
}

/// The values of every PARAM_VALUE of `name` in `got`, in order.
fn values_of(got: &[MavMessage], name: &str) -> Vec<f32> {
    got.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str() == Ok(name) => Some(p.param_value),
            _ => None,
        })
        .collect()
}

/// The loop's side applying the oldest waiting request.
fn apply_one(loop_side: &mut formationd::rt::goal_port::LoopSide) {
    let t = loop_side.requests.pop().expect("a request");
    let _ = loop_side.replies.push(formationd::rt::goal_port::Reply {
        ticket: t.ticket,
        outcome: formationd::rt::goal_port::Outcome::Applied,
    });
}

#[test]
fn a_loop_that_takes_no_requests_gets_none_acknowledged() {
    // The goal server in this process, with a loop side that never services the port.
    let (mut server, mut loop_side, sock) = in_process_server();
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
    // 10 slot sets (one loop request each) and a pause.
    for k in 0..10 {
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &param_set("F3_L_D", 1.7 + 0.1 * k as f32)));
    }
    let pause = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        command: apm::MavCmd::MAV_CMD_DO_PAUSE_CONTINUE,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &pause));
    for _ in 0..20 {
        server.step();
    }
    // Nothing is answered while the loop has not replied.
    let got = collect(&sock, Duration::from_millis(300));
    assert!(!got.iter().any(|m| matches!(m, MavMessage::PARAM_VALUE(_) | MavMessage::COMMAND_ACK(_))), "{got:?}");
    // The loop applies the first three only, and replies.
    for _ in 0..3 {
        apply_one(&mut loop_side);
    }
    for _ in 0..5 {
        server.step();
    }
    let got = collect(&sock, Duration::from_millis(300));
    let echoes = values_of(&got, "F3_L_D");
    let sent: Vec<f32> = (0..3).map(|k| 1.7 + 0.1 * k as f32).collect();
    assert_eq!(echoes, sent, "exactly the applied sets are echoed, in order");
    assert!(!got.iter().any(|m| matches!(m, MavMessage::COMMAND_ACK(_))), "the pause is not applied yet");
    // A 33rd request finds the queue full: refused after the wait, with the value in force.
    for k in 0..30 {
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &param_set("F3_L_D", 2.0 + 0.01 * k as f32)));
    }
    for _ in 0..40 {
        server.step();
    }
    let got = collect(&sock, Duration::from_millis(300));
    let refused = values_of(&got, "F3_L_D");
    // 8 in flight + 24 new fill 32; the other 6 are refused, each echoing the value in force.
    assert_eq!(refused, vec![sent[2]; 6], "{refused:?}");
    assert!(got.iter().filter_map(text_of).any(|t| t.contains("F3_L_D not set: the control loop is busy")));
}

#[test]
fn fence_and_rally_uploads_leave_the_mission_alone() {
    let (mut server, mut loop_side, sock) = in_process_server();
    for t in [apm::MavMissionType::MAV_MISSION_TYPE_FENCE, apm::MavMissionType::MAV_MISSION_TYPE_RALLY] {
        let count = apm::MISSION_COUNT_DATA { count: 0, target_system: 1, mission_type: t, ..Default::default() };
        let clear = apm::MISSION_CLEAR_ALL_DATA { target_system: 1, mission_type: t, ..Default::default() };
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &MavMessage::MISSION_COUNT(count)));
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &MavMessage::MISSION_CLEAR_ALL(clear)));
        for _ in 0..5 {
            server.step();
        }
        let acks: Vec<(apm::MavMissionResult, apm::MavMissionType)> = collect(&sock, Duration::from_millis(200))
            .iter()
            .filter_map(|m| match m {
                MavMessage::MISSION_ACK(a) => Some((a.mavtype, a.mission_type)),
                _ => None,
            })
            .collect();
        assert_eq!(acks, vec![(apm::MavMissionResult::MAV_MISSION_UNSUPPORTED, t); 2], "{t:?}");
        assert!(loop_side.requests.pop().is_err(), "{t:?} reached the loop");
    }
    // An empty mission of the mission type clears it, answered once the loop did.
    let count = apm::MISSION_COUNT_DATA { count: 0, target_system: 1, ..Default::default() };
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &MavMessage::MISSION_COUNT(count)));
    for _ in 0..5 {
        server.step();
    }
    assert!(!collect(&sock, Duration::from_millis(200)).iter().any(|m| matches!(m, MavMessage::MISSION_ACK(_))));
    apply_one(&mut loop_side);
    for _ in 0..5 {
        server.step();
    }
    let got = collect(&sock, Duration::from_millis(200));
    assert!(
        got.iter().any(
            |m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_ACCEPTED)
        )
    );
}

/// Sends `m` to an in-process `server`, steps it three times and returns what came back.
fn exchange_with(
    server: &mut formationd::goal_server::GoalServer,
    sock: &UdpSocket,
    m: &MavMessage,
) -> Vec<MavMessage> {
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, m));
    for _ in 0..3 {
        server.step();
    }
    collect(sock, Duration::from_millis(100))
}

#[test]
fn a_mission_uploaded_is_downloaded_as_it_was() {
    let (mut server, _loop_side, sock) = in_process_server();
    let mut exchange = |m: MavMessage| exchange_with(&mut server, &sock, &m);
    // Upload two local waypoints: (north, east) x 1e4.
    let points = [(85_000, 70_000), (95_000, 120_000)];
    let count = apm::MISSION_COUNT_DATA { count: 2, target_system: 1, ..Default::default() };
    let mut got = exchange(MavMessage::MISSION_COUNT(count));
    for (seq, (x, y)) in points.iter().enumerate() {
        assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_REQUEST_INT(r) if r.seq == seq as u16)), "{got:?}");
        let item = apm::MISSION_ITEM_INT_DATA {
            x: *x,
            y: *y,
            seq: seq as u16,
            command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            autocontinue: 1,
            ..Default::default()
        };
        got = exchange(MavMessage::MISSION_ITEM_INT(item));
    }
    assert!(
        got.iter().any(
            |m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_ACCEPTED)
        )
    );
    // Download it.
    let list = apm::MISSION_REQUEST_LIST_DATA { target_system: 1, ..Default::default() };
    let got = exchange(MavMessage::MISSION_REQUEST_LIST(list));
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_COUNT(c) if c.count == 2)), "{got:?}");
    for (seq, (x, y)) in points.iter().enumerate() {
        let req = apm::MISSION_REQUEST_INT_DATA { seq: seq as u16, target_system: 1, ..Default::default() };
        let got = exchange(MavMessage::MISSION_REQUEST_INT(req));
        let item = got.iter().find_map(|m| match m {
            MavMessage::MISSION_ITEM_INT(i) => Some(i.clone()),
            _ => None,
        });
        let item = item.unwrap_or_else(|| panic!("no item {seq}: {got:?}"));
        assert_eq!((item.seq, item.x, item.y, item.frame), (seq as u16, *x, *y, apm::MavFrame::MAV_FRAME_LOCAL_NED));
        assert_eq!(item.command, apm::MavCmd::MAV_CMD_NAV_WAYPOINT);
    }
    let req = apm::MISSION_REQUEST_INT_DATA { seq: 2, target_system: 1, ..Default::default() };
    let got = exchange(MavMessage::MISSION_REQUEST_INT(req));
    assert!(got.iter().any(
        |m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
    ));
    let fence = apm::MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        mission_type: apm::MavMissionType::MAV_MISSION_TYPE_FENCE,
        ..Default::default()
    };
    let got = exchange(MavMessage::MISSION_REQUEST_LIST(fence));
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_COUNT(c) if c.count == 0 && c.mission_type == apm::MavMissionType::MAV_MISSION_TYPE_FENCE)));
    // A goal driven in GUIDED leaves the stored mission alone, as ArduPilot's does.
    exchange(goal(8.0, 12.0));
    let list = apm::MISSION_REQUEST_LIST_DATA { target_system: 1, ..Default::default() };
    let got = exchange(MavMessage::MISSION_REQUEST_LIST(list));
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_COUNT(c) if c.count == 2)), "{got:?}");
    let req = apm::MISSION_REQUEST_INT_DATA { seq: 1, target_system: 1, ..Default::default() };
    let got = exchange(MavMessage::MISSION_REQUEST_INT(req));
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_ITEM_INT(i) if (i.x, i.y) == points[1])), "{got:?}");
}

#[test]
fn every_component_numbers_its_own_messages() {
    let (cfg, port) = config("q", "");
    let daemon = Daemon::start(&cfg);
    let sock = connect(port);
    // Per (system, component): the sequence numbers of 3 s of telemetry on loopback.
    let t0 = Instant::now();
    let mut last: std::collections::HashMap<(u32, u8), u8> = std::collections::HashMap::new();
    let (mut messages, mut gaps) = (0u32, 0u32);
    let mut buf = [0u8; 2048];
    while t0.elapsed() < Duration::from_secs(3) {
        if t0.elapsed().as_millis() % 1000 < 20 {
            let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
        }
        let Ok(n) = sock.recv(&mut buf) else { continue };
        let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
        while let Ok((h, _)) = r.read_any_message::<MavMessage>() {
            messages += 1;
            if let Some(prev) = last.insert((h.system_id, h.component_id), h.sequence) {
                gaps += u32::from(h.sequence.wrapping_sub(prev).wrapping_sub(1));
            }
        }
    }
    assert!(messages > 100 && last.len() >= 5, "{messages} messages from {} components", last.len());
    assert_eq!(gaps, 0, "{gaps} sequence gaps in {messages} messages from {:?}", last.keys());
    daemon.stop();
}

#[test]
fn a_dead_hal_stops_the_telemetry_and_the_heartbeat_says_critical() {
    use crate::procs::Proc;
    let (cfg, port) = config("d", "");
    let c = cfg.to_str().unwrap();
    let _control = Proc::spawn(&["run", "--config", c, "--no-hal"]);
    let mut hal = Proc::spawn(&["hal", "--config", c]);
    let sock = connect(port);
    let positions = |sock: &UdpSocket, d: Duration| {
        collect(sock, d).into_iter().filter(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_))).count()
    };
    let t0 = Instant::now();
    while positions(&sock, Duration::from_millis(500)) == 0 {
        assert!(t0.elapsed() < Duration::from_secs(20), "no telemetry with the HAL up");
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
    }
    hal.kill9();
    // What was sent while the states were still fresh (0.25 s) is in the socket: drop it.
    std::thread::sleep(Duration::from_millis(800));
    drain(&sock);
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &heartbeat()));
    let got = collect(&sock, Duration::from_millis(2500));
    let stale = got.iter().filter(|m| matches!(m, MavMessage::LOCAL_POSITION_NED(_))).count();
    assert_eq!(stale, 0, "{stale} LOCAL_POSITION_NED from frozen states after the HAL died");
    let status = got.iter().find_map(|m| match m {
        MavMessage::HEARTBEAT(h) => Some(h.system_status),
        _ => None,
    });
    assert_eq!(status, Some(apm::MavState::MAV_STATE_CRITICAL), "the heartbeat hides the failsafe");
}

#[test]
#[allow(deprecated)] // MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: superseded, still sent by older ground stations.
fn command_int_global_positions_are_degrees_e7_in_every_global_frame() {
    // The map origin at the demo's south-west corner; a goal at map (6, 8).
    let origin = formation_config::GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };
    let (mut server, mut loop_side, sock) =
        in_process_server_with(|cfg| cfg.frame = formation_config::MapFrame::Local(Some(origin)));
    let goal =
        formation_hal::geo::MapProjection::new(origin).to_geodetic(formation_control::vec2::Vec2::new(6.0, 8.0), 488.0);
    for frame_kind in [apm::MavFrame::MAV_FRAME_GLOBAL, apm::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT] {
        let cmd = apm::COMMAND_INT_DATA {
            x: (goal.lat * 1e7).round() as i32,
            y: (goal.lon * 1e7).round() as i32,
            command: apm::MavCmd::MAV_CMD_DO_REPOSITION,
            target_system: 1,
            frame: frame_kind,
            ..Default::default()
        };
        let _ = sock.send(&frame(MavlinkVersion::V2, 200, &MavMessage::COMMAND_INT(cmd)));
        for _ in 0..5 {
            server.step();
        }
        let t = loop_side.requests.pop().unwrap_or_else(|_| panic!("{frame_kind:?}: no goal reached the loop"));
        let formationd::rt::goal_port::LoopRequest::SetGoals { goals, .. } = t.request else { panic!("{t:?}") };
        let last = *goals.as_slice().last().expect("sub-goals");
        assert!((last - formation_control::vec2::Vec2::new(6.0, 8.0)).norm() < 0.02, "{frame_kind:?}: {last:?}");
        let _ = loop_side.replies.push(formationd::rt::goal_port::Reply {
            ticket: t.ticket,
            outcome: formationd::rt::goal_port::Outcome::Applied,
        });
        for _ in 0..3 {
            server.step();
        }
        let got = collect(&sock, Duration::from_millis(100));
        assert!(
            got.iter()
                .any(|m| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == apm::MavResult::MAV_RESULT_ACCEPTED)),
            "{frame_kind:?}: {got:?}"
        );
    }
    // A frame it does not take: MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME, nothing driven.
    let cmd = apm::COMMAND_INT_DATA {
        x: 1,
        y: 2,
        command: apm::MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        frame: apm::MavFrame::MAV_FRAME_BODY_FRD,
        ..Default::default()
    };
    let got = exchange_with(&mut server, &sock, &MavMessage::COMMAND_INT(cmd));
    assert_eq!(
        acks_of(&got, apm::MavCmd::MAV_CMD_DO_REPOSITION),
        [apm::MavResult::MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME],
        "{got:?}"
    );
    assert!(loop_side.requests.pop().is_err());
}

#[test]
fn a_flood_of_new_clients_does_not_push_out_a_ground_station() {
    let (mut server, _loop_side, gcs) = in_process_server();
    let port = server.local_addr().unwrap().port();
    // The ground station commands us (a parameter list): it is trusted from then on.
    let list = apm::PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 };
    gcs.send(&frame(MavlinkVersion::V2, 255, &MavMessage::PARAM_REQUEST_LIST(list))).unwrap();
    for _ in 0..5 {
        server.step();
    }
    // 400 new source ports from this host, each with one HEARTBEAT (what evicted the ground
    // station from a 32-place table before).
    let hb = frame(MavlinkVersion::V2, 200, &heartbeat());
    let flood: Vec<UdpSocket> = (0..400).map(|_| UdpSocket::bind("127.0.0.1:0").unwrap()).collect();
    for s in &flood {
        s.send_to(&hb, ("127.0.0.1", port)).unwrap();
        server.step();
    }
    for _ in 0..20 {
        server.step();
    }
    assert!(server.clients() <= 32, "{} clients", server.clients());
    // The ground station still gets the broadcasts: the next heartbeats reach it.
    let _ = collect(&gcs, Duration::from_millis(50));
    let t0 = Instant::now();
    let mut beats = 0;
    let mut buf = [0u8; 2048];
    while t0.elapsed() < Duration::from_millis(2500) {
        server.step();
        while let Ok(n) = gcs.recv(&mut buf) {
            let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
            while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                beats += usize::from(h.system_id == 1 && h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_)));
            }
        }
    }
    assert!(beats >= 2, "the ground station got {beats} fleet heartbeats in 2.5 s after the flood");
    // Most of the flood was never broadcast to: 4 untrusted places per host, each heartbeat
    // round (about 3 in this test) reaching the 4 newcomers then present.
    let reached = flood
        .iter()
        .filter(|s| {
            s.set_read_timeout(Some(Duration::from_millis(1))).unwrap();
            s.recv(&mut buf).is_ok()
        })
        .count();
    assert!(reached <= 12, "{reached} flooding sockets got broadcasts");
}

/// Every STATUSTEXT text in `got`, chunks (same non-zero id) joined as ground stations join
/// them.
fn texts(got: &[MavMessage]) -> Vec<String> {
    let mut out: Vec<(u16, String)> = Vec::new();
    for m in got {
        let MavMessage::STATUSTEXT(t) = m else { continue };
        let piece = t.text.to_str().unwrap_or("").to_string();
        match out.last_mut() {
            Some((id, text)) if t.id != 0 && *id == t.id => text.push_str(&piece),
            _ => out.push((t.id, piece)),
        }
    }
    out.into_iter().map(|(_, t)| t).collect()
}

/// Steps `server` for `d`, collecting what `sock` receives.
fn serve(server: &mut formationd::goal_server::GoalServer, sock: &UdpSocket, d: Duration) -> Vec<MavMessage> {
    let t0 = Instant::now();
    let mut got = Vec::new();
    while t0.elapsed() < d {
        server.step();
        got.extend(collect(sock, Duration::from_millis(1)));
    }
    got
}

fn reposition_local(north: f64, east: f64) -> MavMessage {
    MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
        x: (north * 1e4).round() as i32,
        y: (east * 1e4).round() as i32,
        command: apm::MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        target_component: 1,
        frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    })
}

#[test]
fn denials_say_the_real_reason_to_the_client_that_asked() {
    // A walled pocket around (5, 3): four rectangles, a goal inside is unreachable.
    let (mut server, mut loop_side, sock) = in_process_server_with(|cfg| {
        use formation_config::map::Obstacle;
        let rect = |x0: f64, y0: f64, x1: f64, y1: f64| Obstacle::Polygon {
            vertices: vec![Vec2::new(x0, y0), Vec2::new(x1, y0), Vec2::new(x1, y1), Vec2::new(x0, y1)],
        };
        cfg.map.obstacles.push(rect(3.0, 1.0, 7.0, 1.5));
        cfg.map.obstacles.push(rect(3.0, 4.5, 7.0, 5.0));
        cfg.map.obstacles.push(rect(3.0, 1.0, 3.5, 5.0));
        cfg.map.obstacles.push(rect(6.5, 1.0, 7.0, 5.0));
    });
    use formation_control::vec2::Vec2;
    sock.send(&frame(MavlinkVersion::V2, 255, &heartbeat())).unwrap();
    let send = |m: &MavMessage| sock.send(&frame(MavlinkVersion::V2, 255, m)).unwrap();
    // 0.1 m outside circle 0 (centre (9, 10.2), radius 1.0): closer than the radius 0.2 m.
    send(&reposition_local(11.3, 9.0));
    // 0.1 m from the map's west edge.
    send(&reposition_local(5.0, 0.1));
    let got = texts(&serve(&mut server, &sock, Duration::from_millis(300)));
    assert!(
        got.iter().any(|t| t.contains("(9.0, 11.3) 0.10 m closer to obstacle 0 than the radius 0.20 m")),
        "{got:?}"
    );
    assert!(
        got.iter().any(|t| t.contains("(0.1, 5.0) 0.10 m closer to the map edge than the radius 0.20 m")),
        "{got:?}"
    );
    // An unreachable item is refused at upload, with its index.
    send(&MavMessage::MISSION_COUNT(apm::MISSION_COUNT_DATA { count: 2, target_system: 1, ..Default::default() }));
    for (seq, (north, east)) in [(8.0, 12.0), (3.0, 5.0)].into_iter().enumerate() {
        let _ = serve(&mut server, &sock, Duration::from_millis(50));
        send(&local_item(seq as u16, north, east));
    }
    let got = serve(&mut server, &sock, Duration::from_millis(500));
    let acks: Vec<_> = got
        .iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
        .collect();
    assert_eq!(acks, [apm::MavMissionResult::MAV_MISSION_INVALID], "{got:?}");
    assert!(texts(&got).iter().any(|t| t.contains("item 1: (5.0, 3.0) unreachable")), "{:?}", texts(&got));
    // A leader that stands outside the map: said so, not "unreachable".
    let report = formationd::rt::goal_port::RobotReport {
        robot: 0,
        t_ns: 1,
        valid: true,
        fresh: true,
        pose: formation_control::kinematics::Pose::new(0.02, -0.02, 0.0),
        twist: formation_control::kinematics::Twist::default(),
        mode: formation_control::automaton::Mode::Idle,
        subgoal: 0,
    };
    let _ = loop_side.reports.push(formationd::rt::goal_port::LoopReport::Robot(report));
    let _ = serve(&mut server, &sock, Duration::from_millis(50));
    send(&reposition_local(8.0, 12.0));
    let got = texts(&serve(&mut server, &sock, Duration::from_millis(300)));
    // Its offset point P (a = 0.1 m ahead of the axle), where plans start.
    assert!(got.iter().any(|t| t.contains("the leader at (0.12, -0.02) is outside the map")), "{got:?}");
    // Beyond the rate limit (10 a second to everyone) the asker still hears every reason.
    for _ in 0..25 {
        send(&reposition_local(8.4, 20.0));
    }
    let raw = serve(&mut server, &sock, Duration::from_millis(1500));
    let acks = raw.iter().filter(|m| matches!(m, MavMessage::COMMAND_ACK(_))).count();
    let got = texts(&raw);
    let n = got.iter().filter(|t| t.contains("(20.0, 8.4) inside obstacle 2")).count();
    assert_eq!(n, 25, "{acks} acks {got:?}");
}

#[test]
fn a_stream_of_set_points_is_tracked_as_one_target() {
    use formationd::rt::goal_port::{LoopRequest, Outcome, Reply};
    let (mut server, mut loop_side, sock) = in_process_server();
    let send = |m: &MavMessage| sock.send(&frame(MavlinkVersion::V2, 255, m)).unwrap();
    send(&heartbeat());
    // The loop's side: applies every request at once; returns the leader's last planned goal
    // of each SetGoals.
    let mut serve_loop = |server: &mut formationd::goal_server::GoalServer, d: Duration| {
        let mut plans = Vec::new();
        let t0 = Instant::now();
        while t0.elapsed() < d {
            server.step();
            while let Ok(t) = loop_side.requests.pop() {
                if let LoopRequest::SetGoals { goals, .. } = t.request {
                    plans.push(*goals.as_slice().last().unwrap());
                }
                let _ = loop_side.replies.push(Reply { ticket: t.ticket, outcome: Outcome::Applied });
            }
            let _ = collect(&sock, Duration::from_millis(1));
        }
        plans
    };
    // 40 set-points at 20 Hz to one point: planned once.
    let mut plans = Vec::new();
    for _ in 0..40 {
        send(&goal(8.0, 12.0));
        plans.extend(serve_loop(&mut server, Duration::from_millis(50)));
    }
    assert_eq!(plans.len(), 1, "{plans:?}");
    // A target moving east at 2 m/s for 2 s: planned every 0.5 s at most, ending at its last
    // point.
    let mut plans = Vec::new();
    let t0 = Instant::now();
    for k in 1..=40 {
        send(&goal(8.0, 12.0 + 0.1 * k as f32));
        plans.extend(serve_loop(&mut server, Duration::from_millis(50)));
    }
    let streamed = t0.elapsed().as_secs_f64();
    plans.extend(serve_loop(&mut server, Duration::from_millis(700)));
    // One plan per 0.5 s of the stream, and the newest point after it.
    let most = (streamed / 0.5).floor() as usize + 2;
    assert!((3..=most).contains(&plans.len()), "{} plans for a {streamed:.2} s stream: {plans:?}", plans.len());
    let last = plans.last().unwrap();
    assert!(
        (last.x - 16.0).abs() < 1e-3 && (last.y - 8.0).abs() < 1e-3,
        "the last plan ends at the last set-point: {last:?}"
    );
}

/// MAVProxy's `wp load` writes local MISSION_ITEM_INT x, y scaled by 1e7, not 1e4: where only
/// that reading lies on the map, it is the one taken (and downloaded in the specification's
/// 1e4).
#[test]
fn local_items_scaled_by_1e7_as_mavproxy_writes_them_are_read_as_meant() {
    let (mut server, _loop_side, sock) = in_process_server();
    let mut exchange = |m: MavMessage| exchange_with(&mut server, &sock, &m);
    let count = apm::MISSION_COUNT_DATA { count: 2, target_system: 1, ..Default::default() };
    exchange(MavMessage::MISSION_COUNT(count));
    // North 8.5 m, east 7 m (1e7), then north 9.5, east 12 (1e4): both on the 30 x 16 m map.
    for (seq, (x, y)) in [(85_000_000, 70_000_000), (95_000, 120_000)].into_iter().enumerate() {
        let item = apm::MISSION_ITEM_INT_DATA {
            x,
            y,
            seq: seq as u16,
            command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        };
        let got = exchange(MavMessage::MISSION_ITEM_INT(item));
        if seq == 1 {
            assert!(
                got.iter().any(|m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == apm::MavMissionResult::MAV_MISSION_ACCEPTED)),
                "{got:?}"
            );
        }
    }
    for (seq, want) in [(0u16, (85_000, 70_000)), (1, (95_000, 120_000))] {
        let req = apm::MISSION_REQUEST_INT_DATA { seq, target_system: 1, ..Default::default() };
        let got = exchange(MavMessage::MISSION_REQUEST_INT(req));
        let item = got.iter().find_map(|m| match m {
            MavMessage::MISSION_ITEM_INT(i) => Some((i.x, i.y)),
            _ => None,
        });
        assert_eq!(item, Some(want), "item {seq}");
    }
}

/// COMMAND_LONG `command` with these parameters to the fleet's autopilot component.
fn fleet_command(command: apm::MavCmd, param1: f32, param2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        command,
        param1,
        param2,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// The COMMAND_ACK results of `command` in `got`.
fn acks_of(got: &[MavMessage], command: apm::MavCmd) -> Vec<apm::MavResult> {
    got.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
            _ => None,
        })
        .collect()
}

/// MISSION_ITEM_INT `seq`: a local waypoint at (north, east), m.
fn local_item(seq: u16, north: f64, east: f64) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(apm::MISSION_ITEM_INT_DATA {
        x: (north * 1e4) as i32,
        y: (east * 1e4) as i32,
        seq,
        command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
        autocontinue: 1,
        ..Default::default()
    })
}

/// Uploads local waypoints (north, east in m) to an in-process server; panics unless accepted.
fn upload_local(server: &mut formationd::goal_server::GoalServer, sock: &UdpSocket, points: &[(f64, f64)]) {
    let count = apm::MISSION_COUNT_DATA { count: points.len() as u16, target_system: 1, ..Default::default() };
    let mut got = exchange_with(server, sock, &MavMessage::MISSION_COUNT(count));
    for (seq, (north, east)) in points.iter().enumerate() {
        assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_REQUEST_INT(r) if r.seq == seq as u16)), "{got:?}");
        got = exchange_with(server, sock, &local_item(seq as u16, *north, *east));
    }
    let accepted = apm::MavMissionResult::MAV_MISSION_ACCEPTED;
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == accepted)), "{got:?}");
}

#[test]
#[allow(deprecated)] // MISSION_SET_CURRENT: superseded by MAV_CMD_DO_SET_MISSION_CURRENT, still sent by clients.
fn mission_set_current_starts_nothing_and_auto_begins_there() {
    use formationd::rt::goal_port::LoopRequest;
    let (mut server, mut loop_side, sock) = in_process_server_with(|cfg| cfg.goal_server.start_disarmed = true);
    // Two reachable waypoints of the demo map: map (12, 8) then (5, 4).
    upload_local(&mut server, &sock, &[(8.0, 12.0), (4.0, 5.0)]);
    let set_current = |seq| {
        MavMessage::MISSION_SET_CURRENT(apm::MISSION_SET_CURRENT_DATA { seq, target_system: 1, ..Default::default() })
    };
    // Disarmed: item 1 becomes current; nothing is sent to the loop. A local mission has no
    // home item: its total is its two items.
    let got = exchange_with(&mut server, &sock, &set_current(1));
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_CURRENT(c) if c.seq == 1 && c.total == 2)), "{got:?}");
    assert!(loop_side.requests.pop().is_err(), "MISSION_SET_CURRENT reached the loop while disarmed");
    // Armed, then HOLD: still nothing moves.
    exchange_with(&mut server, &sock, &fleet_command(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0));
    apply_one(&mut loop_side);
    exchange_with(&mut server, &sock, &fleet_command(apm::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0));
    apply_one(&mut loop_side);
    // The command form (MAV_CMD_DO_SET_MISSION_CURRENT): an item that does not exist is
    // denied; item 1 accepted, and nothing moves.
    let do_set_current = |seq| fleet_command(apm::MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT, seq, 0.0);
    let got = exchange_with(&mut server, &sock, &do_set_current(5.0));
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT), [apm::MavResult::MAV_RESULT_DENIED]);
    let got = exchange_with(&mut server, &sock, &do_set_current(1.0));
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT), [apm::MavResult::MAV_RESULT_ACCEPTED]);
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_CURRENT(c) if c.seq == 1)), "{got:?}");
    assert!(loop_side.requests.pop().is_err(), "DO_SET_MISSION_CURRENT reached the loop in HOLD");
    // AUTO runs the mission from item 1: its sub-goals end at (5, 4) and never pass (12, 8).
    let got = exchange_with(&mut server, &sock, &fleet_command(apm::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 10.0));
    assert!(acks_of(&got, apm::MavCmd::MAV_CMD_DO_SET_MODE).is_empty(), "answered before the loop did: {got:?}");
    let t = loop_side.requests.pop().expect("AUTO sends the mission");
    let LoopRequest::SetGoals { goals, .. } = t.request else { panic!("{:?}", t.request) };
    let goals = goals.as_slice();
    let last = goals.last().unwrap();
    assert!((last.x - 5.0).abs() < 1e-6 && (last.y - 4.0).abs() < 1e-6, "{goals:?}");
    assert!(goals.iter().all(|g| (g.x - 12.0).hypot(g.y - 8.0) > 0.5), "item 0 driven: {goals:?}");
}

#[test]
fn mission_current_total_leaves_out_the_home_item() {
    // A global mission as ArduPilot's ground stations upload it: item 0 the home, then two
    // waypoints, map (12, 8) and (5, 4). MISSION_CURRENT's total is 2 (common.xml: home
    // excluded, so that on the last item seq == total), not 3.
    let origin = formation_config::GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };
    let (mut server, _loop_side, sock) = in_process_server_with(|cfg| {
        cfg.frame = formation_config::MapFrame::Local(Some(origin));
        cfg.goal_server.start_disarmed = true;
    });
    let projection = formation_hal::geo::MapProjection::new(origin);
    let item = |seq: u16, east: f64, north: f64| {
        let g = projection.to_geodetic(formation_control::vec2::Vec2::new(east, north), 488.0);
        MavMessage::MISSION_ITEM_INT(apm::MISSION_ITEM_INT_DATA {
            x: (g.lat * 1e7).round() as i32,
            y: (g.lon * 1e7).round() as i32,
            seq,
            command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            frame: apm::MavFrame::MAV_FRAME_GLOBAL,
            autocontinue: 1,
            ..Default::default()
        })
    };
    let count = apm::MISSION_COUNT_DATA { count: 3, target_system: 1, ..Default::default() };
    exchange_with(&mut server, &sock, &MavMessage::MISSION_COUNT(count));
    exchange_with(&mut server, &sock, &item(0, 1.0, 1.0));
    exchange_with(&mut server, &sock, &item(1, 12.0, 8.0));
    let got = exchange_with(&mut server, &sock, &item(2, 5.0, 4.0));
    let accepted = apm::MavMissionResult::MAV_MISSION_ACCEPTED;
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == accepted)), "{got:?}");
    let set_current = apm::MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT;
    let got = exchange_with(&mut server, &sock, &fleet_command(set_current, 2.0, 0.0));
    assert_eq!(acks_of(&got, set_current), [apm::MavResult::MAV_RESULT_ACCEPTED], "{got:?}");
    let totals: Vec<(u16, u16)> = got
        .iter()
        .filter_map(|m| match m {
            MavMessage::MISSION_CURRENT(c) => Some((c.seq, c.total)),
            _ => None,
        })
        .collect();
    assert!(!totals.is_empty() && totals.iter().all(|&t| t == (2, 2)), "{totals:?}");
}

#[test]
fn a_disarm_right_after_an_arm_is_carried_out_not_taken_as_done() {
    // ARM then DISARM within one control period: the DISARM is queued behind the ARM (the
    // fleet ends disarmed), not answered "already disarmed" while the ARM is still in flight.
    let (mut server, mut loop_side, sock) = in_process_server_with(|cfg| cfg.goal_server.start_disarmed = true);
    let arm = |a: f32| fleet_command(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, a, 0.0);
    let _ = sock.send(&frame(MavlinkVersion::V2, 200, &arm(1.0)));
    let got = exchange_with(&mut server, &sock, &arm(0.0));
    assert!(acks_of(&got, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_empty(), "{got:?}");
    apply_one(&mut loop_side);
    apply_one(&mut loop_side);
    for _ in 0..3 {
        server.step();
    }
    let got = collect(&sock, Duration::from_millis(100));
    let acks = acks_of(&got, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    assert_eq!(acks, [apm::MavResult::MAV_RESULT_ACCEPTED; 2], "{got:?}");
    let said = texts(&got);
    let (armed, disarmed) = (
        said.iter().position(|t| t.contains("armed: robots may move")),
        said.iter().position(|t| t.contains("disarmed: every robot stopped")),
    );
    assert!(matches!((armed, disarmed), (Some(a), Some(d)) if a < d), "{said:?}");
    // Continue with nothing paused is refused, not accepted.
    let got = exchange_with(&mut server, &sock, &fleet_command(apm::MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0, 0.0));
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_DO_PAUSE_CONTINUE), [apm::MavResult::MAV_RESULT_DENIED]);
    assert!(loop_side.requests.pop().is_err());
}

#[test]
fn one_upload_at_a_time_and_a_lost_last_ack_is_sent_again() {
    let (mut server, _loop_side, sock) = in_process_server();
    let other = UdpSocket::bind("127.0.0.1:0").unwrap();
    other.connect(("127.0.0.1", server.local_addr().unwrap().port())).unwrap();
    other.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let item = local_item;
    let ack_of = |got: &[MavMessage]| {
        got.iter().find_map(|m| match m {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
    };
    let count = MavMessage::MISSION_COUNT(apm::MISSION_COUNT_DATA { count: 2, target_system: 1, ..Default::default() });
    exchange_with(&mut server, &sock, &count);
    exchange_with(&mut server, &sock, &item(0, 8.0, 12.0));
    // A second ground station starts an upload meanwhile: denied; the first is not disturbed.
    let _ = other.send(&frame(MavlinkVersion::V2, 201, &count));
    for _ in 0..3 {
        server.step();
    }
    let theirs = collect(&other, Duration::from_millis(100));
    assert_eq!(ack_of(&theirs), Some(apm::MavMissionResult::MAV_MISSION_DENIED), "{theirs:?}");
    let got = exchange_with(&mut server, &sock, &item(1, 4.0, 5.0));
    assert_eq!(ack_of(&got), Some(apm::MavMissionResult::MAV_MISSION_ACCEPTED), "{got:?}");
    // The ACK was lost: the client sends its last item again and is answered again.
    let got = exchange_with(&mut server, &sock, &item(1, 4.0, 5.0));
    assert_eq!(ack_of(&got), Some(apm::MavMissionResult::MAV_MISSION_ACCEPTED), "{got:?}");
    // Now the other station may upload.
    let _ = other.send(&frame(MavlinkVersion::V2, 201, &count));
    for _ in 0..3 {
        server.step();
    }
    let theirs = collect(&other, Duration::from_millis(100));
    assert!(theirs.iter().any(|m| matches!(m, MavMessage::MISSION_REQUEST_INT(r) if r.seq == 0)), "{theirs:?}");
}

#[test]
fn a_parameter_set_is_echoed_to_every_ground_station() {
    let (mut server, mut loop_side, sock) = in_process_server();
    let other = UdpSocket::bind("127.0.0.1:0").unwrap();
    other.connect(("127.0.0.1", server.local_addr().unwrap().port())).unwrap();
    other.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let _ = other.send(&frame(MavlinkVersion::V2, 201, &heartbeat()));
    exchange_with(&mut server, &sock, &param_set("F3_L_D", 2.1));
    apply_one(&mut loop_side);
    let got = exchange_with(&mut server, &sock, &heartbeat());
    assert_eq!(values_of(&got, "F3_L_D"), [2.1], "{got:?}");
    let theirs = collect(&other, Duration::from_millis(100));
    assert_eq!(values_of(&theirs, "F3_L_D"), [2.1], "the other station's list: {theirs:?}");
}

#[test]
fn a_robots_own_system_answers_the_parameter_and_mission_protocols() {
    // A ground station that heard system 2's HEARTBEAT loads its parameters and its mission.
    let (mut server, mut loop_side, sock) = in_process_server();
    let list = MavMessage::PARAM_REQUEST_LIST(apm::PARAM_REQUEST_LIST_DATA { target_system: 2, target_component: 1 });
    let got = exchange_with(&mut server, &sock, &list);
    let params: Vec<(String, f32, u16)> = got
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => {
                Some((p.param_id.to_str().unwrap_or("").to_string(), p.param_value, p.param_count))
            }
            _ => None,
        })
        .collect();
    assert_eq!(params, [("SYSID_THISMAV".to_string(), 2.0, 1)], "{got:?}");
    let missions =
        MavMessage::MISSION_REQUEST_LIST(apm::MISSION_REQUEST_LIST_DATA { target_system: 2, ..Default::default() });
    let got = exchange_with(&mut server, &sock, &missions);
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_COUNT(c) if c.count == 0)), "{got:?}");
    // Setting one or uploading a mission there is refused, and nothing reaches the loop.
    let set = apm::PARAM_SET_DATA {
        param_value: 7.0,
        target_system: 2,
        param_id: "SYSID_THISMAV".into(),
        ..Default::default()
    };
    let got = exchange_with(&mut server, &sock, &MavMessage::PARAM_SET(set));
    assert!(got.iter().any(|m| matches!(m, MavMessage::PARAM_VALUE(p) if p.param_value == 2.0)), "{got:?}");
    let count = MavMessage::MISSION_COUNT(apm::MISSION_COUNT_DATA { count: 1, target_system: 2, ..Default::default() });
    let got = exchange_with(&mut server, &sock, &count);
    let denied = apm::MavMissionResult::MAV_MISSION_DENIED;
    assert!(got.iter().any(|m| matches!(m, MavMessage::MISSION_ACK(a) if a.mavtype == denied)), "{got:?}");
    // A fleet command there is denied (with a pointer to the fleet); one no system takes is
    // unsupported, as on the fleet's system.
    let to_robot = |command| {
        MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            command,
            param1: 1.0,
            target_system: 2,
            target_component: 1,
            ..Default::default()
        })
    };
    let got = exchange_with(&mut server, &sock, &to_robot(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), [apm::MavResult::MAV_RESULT_DENIED]);
    let got = exchange_with(&mut server, &sock, &to_robot(apm::MavCmd::MAV_CMD_DO_SET_SERVO));
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_DO_SET_SERVO), [apm::MavResult::MAV_RESULT_UNSUPPORTED]);
    assert!(loop_side.requests.pop().is_err());
}

#[test]
fn an_upload_during_a_running_auto_mission_replaces_it() {
    use formationd::rt::goal_port::LoopRequest;
    let (mut server, mut loop_side, sock) = in_process_server();
    upload_local(&mut server, &sock, &[(8.0, 12.0), (4.0, 5.0)]);
    let got = exchange_with(&mut server, &sock, &fleet_command(apm::MavCmd::MAV_CMD_MISSION_START, 0.0, 0.0));
    assert!(acks_of(&got, apm::MavCmd::MAV_CMD_MISSION_START).is_empty(), "{got:?}");
    apply_one(&mut loop_side);
    let got = exchange_with(&mut server, &sock, &heartbeat());
    assert_eq!(acks_of(&got, apm::MavCmd::MAV_CMD_MISSION_START), [apm::MavResult::MAV_RESULT_ACCEPTED]);
    // A new mission while the first runs: the leader drives the new one, not the old.
    upload_local(&mut server, &sock, &[(3.0, 9.0), (10.0, 4.0)]);
    let t = loop_side.requests.pop().expect("the new mission sent to the loop");
    let LoopRequest::SetGoals { goals, .. } = t.request else { panic!("{:?}", t.request) };
    let last = *goals.as_slice().last().unwrap();
    assert!((last.x - 4.0).abs() < 1e-6 && (last.y - 10.0).abs() < 1e-6, "{:?}", goals.as_slice());
}
