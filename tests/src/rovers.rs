//! Real rover fleets (issue 15) against `formationd sim-rover`, which behaves as ArduPilot Rover
//! does: every vehicle has its own home and EKF origin, sends GPS_GLOBAL_ORIGIN and
//! GLOBAL_POSITION_INT, and stops by itself 3 s after its last GUIDED set-point.
//!
//! The truth comes from the simulated rovers themselves: a test client asks each for
//! GLOBAL_POSITION_INT and HEARTBEAT, and the positions are put on the map with `map_3d`
//! directly (not through the daemon's code).

use crate::procs::{Proc, modes, wait_status};
use formation_config::GeoPoint;
use formation_control::angle::wrap;
use formation_control::automaton::Mode;
use formation_control::vec2::Vec2;
use formation_hal::channels::Channels;
use formation_hal::geo::MapProjection;
use formation_hal::mavlink::messages::{self, msg_id};
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavHeader, MavlinkVersion};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The map origin of these tests.
const ORIGIN: GeoPoint = GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A test fleet: the demo under its own name and goal-server port, with `edits` applied
/// (each `(from, to)` must occur), written to a temp directory.
fn fleet(tag: &str, edits: &[(&str, String)]) -> (String, PathBuf) {
    let name = format!("r{tag}{}", std::process::id());
    let mut text = formation_config::EMBEDDED_DEFAULT
        .replacen("name = \"demo\"", &format!("name = \"{name}\""), 1)
        .replacen("udpin:127.0.0.1:14550", &format!("udpin:127.0.0.1:{}", free_port()), 1);
    for (from, to) in edits {
        assert!(text.contains(from), "`{from}` is not in the demo");
        text = text.replacen(from, to, 1);
    }
    let dir = std::env::temp_dir().join(format!("formation-rovers-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fleet.toml");
    std::fs::write(&path, text).unwrap();
    (name, path)
}

const LEADER: &str = "id = \"leader\"\nrole = \"leader\"\nstart = [3.0, 8.0, 0.0]";
const TAIL_START: &str = "start = [1.3, 8.0, 0.0]";
const MAP: &str = "[map.bounds]";
const MISSION: &str = "goals = [[27.0, 8.0]]";

fn geodetic_map() -> (&'static str, String) {
    (MAP, format!("[map]\norigin = {{ lat = {}, lon = {}, alt = {} }}\n\n{MAP}", ORIGIN.lat, ORIGIN.lon, ORIGIN.alt))
}

fn local_map() -> (&'static str, String) {
    (MAP, format!("[map]\nframe = \"local\"\n\n{MAP}"))
}

fn mavlink_leader(port: u16, extra: &str) -> (&'static str, String) {
    (
        LEADER,
        format!("{LEADER}\nhal = {{ kind = \"mavlink\", url = \"udpout:127.0.0.1:{port}\", system_id = 1{extra} }}"),
    )
}

/// `formationd sim-rover` for robot `robot` of `cfg` (placed at its start by the map origin)
/// on `udpin:127.0.0.1:PORT`, with extra arguments.
fn sim_rover(cfg: &Path, robot: &str, port: u16, sysid: u8, extra: &[&str]) -> Proc {
    let url = format!("udpin:127.0.0.1:{port}");
    let sysid = sysid.to_string();
    let mut args = vec!["sim-rover", "--url", &url, "--sysid", &sysid, "--config", cfg.to_str().unwrap()];
    args.extend(["--robot", robot, "--ekf-delay", "0.5"]);
    args.extend_from_slice(extra);
    Proc::spawn(&args)
}

/// A MAVLink client of one simulated rover: it asks for GLOBAL_POSITION_INT and
/// LOCAL_POSITION_NED at 25 Hz and keeps the newest of each, with the newest HEARTBEAT.
struct Watcher {
    sock: UdpSocket,
    sysid: u8,
    global: Option<(Instant, apm::GLOBAL_POSITION_INT_DATA)>,
    local: Option<(Instant, apm::LOCAL_POSITION_NED_DATA)>,
    heartbeat: Option<apm::HEARTBEAT_DATA>,
    asked: Option<Instant>,
}

impl Watcher {
    fn new(port: u16, sysid: u8) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.connect(("127.0.0.1", port)).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        Self { sock, sysid, global: None, local: None, heartbeat: None, asked: None }
    }

    fn send(&self, m: &MavMessage) {
        let mut buf = Vec::new();
        let header = MavHeader { system_id: 254, component_id: 190, sequence: 0 };
        mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V2, header, m).unwrap();
        let _ = self.sock.send(&buf);
    }

    /// Reads for `d`, asking for the streams every second.
    fn pump(&mut self, d: Duration) {
        let t0 = Instant::now();
        let mut buf = [0u8; 2048];
        while t0.elapsed() < d {
            if self.asked.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
                self.asked = Some(Instant::now());
                for id in [msg_id::GLOBAL_POSITION_INT, msg_id::LOCAL_POSITION_NED] {
                    let p = messages::message_interval_params(id, 40_000.0);
                    let cmd = apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
                    self.send(&messages::command_long(self.sysid, 1, cmd, p, 0));
                }
            }
            let Ok(n) = self.sock.recv(&mut buf) else { continue };
            let mut r = mavlink::MavlinkReader::with_capacity(n, &buf[..n]);
            while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                if h.system_id != u32::from(self.sysid) {
                    continue;
                }
                match m {
                    MavMessage::GLOBAL_POSITION_INT(g) => self.global = Some((Instant::now(), g)),
                    MavMessage::LOCAL_POSITION_NED(l) => self.local = Some((Instant::now(), l)),
                    MavMessage::HEARTBEAT(hb) => self.heartbeat = Some(hb),
                    _ => {}
                }
            }
        }
    }

    /// The rover's true map position (axle centre) and heading, from its newest
    /// GLOBAL_POSITION_INT, projected with map_3d.
    fn map_pose(&self) -> Option<(Vec2, f64)> {
        let (_, g) = self.global.as_ref()?;
        let (e, n, _) = map_3d::geodetic2enu(
            (f64::from(g.lat) * 1e-7).to_radians(),
            (f64::from(g.lon) * 1e-7).to_radians(),
            f64::from(g.alt) * 1e-3,
            ORIGIN.lat.to_radians(),
            ORIGIN.lon.to_radians(),
            ORIGIN.alt,
            map_3d::Ellipsoid::WGS84,
        );
        // hdg: centidegrees from north, clockwise.
        let heading = wrap(core::f64::consts::FRAC_PI_2 - (f64::from(g.hdg) * 0.01).to_radians());
        Some((Vec2::new(e, n), heading))
    }

    /// Ground speed from the newest LOCAL_POSITION_NED, m/s.
    fn speed(&self) -> Option<f64> {
        self.local.as_ref().map(|(_, l)| f64::from(l.vx).hypot(f64::from(l.vy)))
    }
}

#[test]
fn rovers_with_their_own_homes_hold_the_slot_in_the_map_frame() {
    // The leader and the tail are ArduPilot-style rovers whose homes (and EKF origins) are
    // 2 m apart: each reports LOCAL_POSITION_NED about its own home, both starting at (0, 0).
    let (pl, pt) = (free_port(), free_port());
    let tail = "id = \"tail\"\nrole = \"follower\"";
    let (name, path) = fleet(
        "h",
        &[
            geodetic_map(),
            mavlink_leader(pl, ""),
            (tail, format!("{tail}\nhal = {{ kind = \"mavlink\", url = \"udpout:127.0.0.1:{pt}\", system_id = 4 }}")),
            (TAIL_START, "start = [1.0, 8.0, 0.0]".to_string()),
            (MISSION, "goals = [[8.0, 8.0]]".to_string()),
        ],
    );
    let _leader_rover = sim_rover(&path, "leader", pl, 1, &[]);
    let _tail_rover = sim_rover(&path, "tail", pt, 4, &[]);
    // The HAL process also records what it sent the rovers and what they reported.
    let record = path.with_extension("csv");
    let args = ["run", "--config", path.to_str().unwrap(), "--record-response", record.to_str().unwrap()];
    let mut daemon = Proc::spawn_logged(&args, Some(&path.with_extension("log")));
    let observer = Channels::open(&name, "test-observer-h").unwrap();
    let status = observer.status_subscriber().unwrap();
    let tail_state = observer.state_subscriber("tail").unwrap();
    wait_status(&status, Duration::from_secs(60), "the leader arriving", |s| modes(s)[0] == Mode::Arrived);
    let (mut wl, mut wt) = (Watcher::new(pl, 1), Watcher::new(pt, 4));
    // Settle, then read both rovers' true poses.
    for _ in 0..30 {
        wl.pump(Duration::from_millis(50));
        wt.pump(Duration::from_millis(50));
    }
    let (ol, hl) = wl.map_pose().expect("the leader's GLOBAL_POSITION_INT");
    let (ot, ht) = wt.map_pose().expect("the tail's GLOBAL_POSITION_INT");
    let log = std::fs::read_to_string(path.with_extension("log")).unwrap_or_default();
    // The slot: P of the tail (a = 0.1 m ahead of its axle) 1.6 m straight behind the leader.
    let p = ot + 0.1 * Vec2::new(ht.cos(), ht.sin());
    let d = p - ol;
    let (l, psi) = (d.norm(), wrap(d.y.atan2(d.x) - hl));
    eprintln!("slot in the map frame: l = {l:.4} m, psi = {psi:.4} rad");
    assert!((l - 1.6).abs() < 0.08, "slot distance {l:.3} m (leader {ol:?}, tail {ot:?})\n{log}");
    assert!(wrap(psi - core::f64::consts::PI).abs() < 0.1, "slot bearing {psi:.3} rad\n{log}");
    assert!((ol - Vec2::new(8.0, 8.0)).norm() < 0.5, "the leader is not at its goal: {ol:?}");
    // What the daemon believes of the tail is where it is (GLOBAL_POSITION_INT: 1e-7 degrees).
    let s = tail_state.newest().unwrap().expect("a tail state");
    let believed = Vec2::new(s.x, s.y);
    assert!((believed - ot).norm() < 0.03, "daemon {believed:?}, truth {ot:?}");
    assert_eq!(daemon.term(), Some(0));
    // The recording: set-points and responses of both MAVLink rovers, the drive in it, and a
    // fit that explains it better than the ideal vehicle.
    let rows = std::fs::read_to_string(&record).expect("the HAL process wrote the recording");
    for robot in ["leader", "tail"] {
        for kind in ["setpoint", "response"] {
            let n = rows.lines().filter(|l| l.contains(&format!(",{robot},{kind},"))).count();
            assert!(n > 100, "{n} {kind} rows of {robot}");
        }
    }
    let fastest = rows
        .lines()
        .filter(|l| l.contains(",leader,response,"))
        .filter_map(|l| l.split(',').nth(3)?.parse::<f64>().ok())
        .fold(0.0, f64::max);
    assert!(fastest > 0.3, "the recorded leader never drove ({fastest} m/s)");
    let fit = Command::new(crate::formationd())
        .args(["identify", "--log", record.to_str().unwrap(), "--robot", "leader"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&fit.stdout);
    assert!(fit.status.success(), "{text}{}", String::from_utf8_lossy(&fit.stderr));
    let rms = text.lines().find(|l| l.starts_with("# forward speed RMS error")).unwrap_or_else(|| panic!("{text}"));
    let numbers: Vec<f64> =
        rms.split(|c: char| !(c.is_ascii_digit() || c == '.')).filter_map(|w| w.parse().ok()).collect();
    assert!(numbers[0] <= numbers[1], "the fit explains less than the ideal vehicle: {rms}");
}

#[test]
fn a_start_that_disagrees_with_the_vehicle_is_refused() {
    // The rover's home is 3 m north of the leader's configured start.
    let pl = free_port();
    let (name, path) = fleet("s", &[geodetic_map(), mavlink_leader(pl, "")]);
    let home = MapProjection::new(ORIGIN).to_geodetic(Vec2::new(3.0, 11.0), ORIGIN.alt);
    let at = format!("{:.9},{:.9},0", home.lat, home.lon);
    let _rover = sim_rover(&path, "leader", pl, 1, &["--home", &at]);
    let log = path.with_extension("log");
    let mut daemon = Proc::spawn_logged(&["run", "--config", path.to_str().unwrap()], Some(&log));
    let observer = Channels::open(&name, "test-observer-s").unwrap();
    let status = observer.status_subscriber().unwrap();
    let t0 = Instant::now();
    let mut text = String::new();
    while !text.contains("first measured pose") && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
        text = std::fs::read_to_string(&log).unwrap_or_default();
    }
    for want in ["robot `leader`", "(3.00, 11.00", "(3.00, 8.00, 0.00 rad)", "3.00 m", "geodetic map frame"] {
        assert!(text.contains(want), "`{want}` not in the log:\n{text}");
    }
    // The vehicle is never switched to GUIDED, armed or driven, and nobody drives.
    let mut w = Watcher::new(pl, 1);
    for _ in 0..30 {
        w.pump(Duration::from_millis(100));
        let s = status.newest().unwrap();
        assert!(
            s.is_none_or(|s| !modes(&s).iter().any(|m| matches!(m, Mode::Navigate | Mode::Formation))),
            "the fleet drives with a refused leader"
        );
    }
    let hb = w.heartbeat.clone().expect("the rover's HEARTBEAT");
    assert_eq!(hb.custom_mode, messages::rover_mode::MANUAL, "mode changed");
    assert!(!hb.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED), "armed");
    assert!(w.speed().is_some_and(|v| v < 1e-3), "moved");
    assert_eq!(daemon.term(), Some(0));
}

#[test]
fn a_car_like_rover_is_refused_with_how_to_make_it_skid_steer() {
    let pl = free_port();
    let (_, path) = fleet("c", &[local_map(), mavlink_leader(pl, "")]);
    let _rover = sim_rover(&path, "leader", pl, 1, &["--steering", "car"]);
    let log = path.with_extension("log");
    let mut daemon = Proc::spawn_logged(&["run", "--config", path.to_str().unwrap()], Some(&log));
    let t0 = Instant::now();
    let mut text = String::new();
    while !text.contains("steers like a car") && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
        text = std::fs::read_to_string(&log).unwrap_or_default();
    }
    assert!(text.contains("robot `leader`") && text.contains("SERVO1_FUNCTION = 73"), "{text}");
    let mut w = Watcher::new(pl, 1);
    w.pump(Duration::from_secs(2));
    let hb = w.heartbeat.clone().expect("the rover's HEARTBEAT");
    assert!(!hb.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED), "a car was armed");
    assert_ne!(hb.custom_mode, messages::rover_mode::GUIDED, "a car was put in GUIDED");
    assert_eq!(daemon.term(), Some(0));
}

#[test]
fn a_link_that_never_came_up_is_not_called_lost_and_the_hal_runs_apart() {
    // No rover behind the leader's link at all.
    let (_, path) = fleet("n", &[local_map(), mavlink_leader(free_port(), "")]);
    let log = path.with_extension("log");
    let mut daemon = Proc::spawn_logged(&["run", "--config", path.to_str().unwrap()], Some(&log));
    std::thread::sleep(Duration::from_secs(4));
    assert_eq!(daemon.term(), Some(0));
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("no HEARTBEAT from the vehicle yet"), "{text}");
    assert!(!text.contains("link lost"), "a link that never came up was called lost:\n{text}");
    assert!(text.contains("hal=\"own process (pid ") && !text.contains("sim (in process)"), "{text}");
}

#[test]
fn killing_the_loop_stops_the_rovers_within_the_command_timeout() {
    let pl = free_port();
    let (_, path) = fleet("k", &[local_map(), mavlink_leader(pl, "")]);
    let _rover = sim_rover(&path, "leader", pl, 1, &[]);
    let log = path.with_extension("log");
    let mut daemon = Proc::spawn_logged(&["run", "--config", path.to_str().unwrap()], Some(&log));
    let mut w = Watcher::new(pl, 1);
    let t0 = Instant::now();
    while w.speed().is_none_or(|v| v < 0.25) {
        assert!(t0.elapsed() < Duration::from_secs(30), "the MAVLink leader never drove");
        w.pump(Duration::from_millis(50));
    }
    daemon.kill9();
    let killed = Instant::now();
    while w.speed().is_none_or(|v| v > 0.02) {
        assert!(killed.elapsed() < Duration::from_secs(4), "the rover drove on after the loop died");
        w.pump(Duration::from_millis(10));
    }
    let stopped = killed.elapsed().as_secs_f64();
    eprintln!("rover below 0.02 m/s {stopped:.3} s after SIGKILL of the loop");
    // The demo's command timeout is 0.5 s; braking from 0.4 m/s at 1.5 m/s^2 takes 0.27 s and
    // the telemetry comes every 40 ms. ArduPilot's own GUIDED timeout alone would take 3 s.
    assert!(stopped < 0.5 + 0.27 + 0.08, "stopped {stopped:.2} s after SIGKILL of the loop");
    // The HAL stopped it (HOLD), not the GUIDED timeout, and the HAL process is gone.
    w.pump(Duration::from_millis(1500));
    assert_eq!(w.heartbeat.map(|h| h.custom_mode), Some(messages::rover_mode::HOLD), "not held by the HAL");
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    let pid = text
        .lines()
        .find(|l| l.contains("HAL bridge started in its own process"))
        .and_then(|l| l.split("pid=").nth(1))
        .and_then(|p| p.split_whitespace().next())
        .and_then(|p| p.parse::<u32>().ok())
        .unwrap_or_else(|| panic!("no HAL process in the log:\n{text}"));
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    assert!(status.is_empty() || status.contains("State:\tZ"), "HAL process {pid} still runs:\n{status}");
}

#[test]
fn set_points_keep_to_the_link_rate_and_keep_alive() {
    let pl = free_port();
    let (name, path) = fleet(
        "r",
        &[
            local_map(),
            mavlink_leader(pl, ", command_rate_hz = 5.0, keep_alive = 0.5"),
            (MISSION, "goals = [[8.0, 8.0]]".to_string()),
        ],
    );
    let stats = path.with_extension("stats.json");
    let mut rover = sim_rover(&path, "leader", pl, 1, &["--stats-json", stats.to_str().unwrap()]);
    let mut daemon = Proc::spawn(&["run", "--config", path.to_str().unwrap()]);
    let observer = Channels::open(&name, "test-observer-r").unwrap();
    let status = observer.status_subscriber().unwrap();
    wait_status(&status, Duration::from_secs(60), "the leader arriving", |s| modes(s)[0] == Mode::Arrived);
    // Standing: at most a few more set-points.
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(daemon.term(), Some(0));
    assert_eq!(rover.term(), Some(0));
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    let r = &report[0];
    let (count, max, gap) = (
        r["setpoints"].as_u64().unwrap(),
        r["max_per_second"].as_u64().unwrap(),
        r["longest_gap_while_moving_s"].as_f64().unwrap(),
    );
    eprintln!("set-points: {r}");
    // About 12 s of driving at 5 Hz; never more than 5 in a second (6 with receive jitter at
    // the window's edges), never more than the keep-alive without one while moving.
    assert!(count >= 20, "{count} set-points: {r}");
    assert!(max <= 6, "{max} set-points in one second at command_rate_hz = 5: {r}");
    assert!(gap <= 0.5 + 0.15, "{gap:.2} s without a set-point while moving (keep_alive 0.5 s): {r}");
}

/// The process ids of the HAL children started so far, from the loop's log.
fn hal_pids(log: &Path) -> Vec<u32> {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines()
        .filter(|l| l.contains("HAL bridge started in its own process"))
        .filter_map(|l| l.split("pid=").nth(1)?.split_whitespace().next()?.parse().ok())
        .collect()
}

/// The scheduling policy of process `pid` (0 SCHED_OTHER, 1 SCHED_FIFO), from /proc.
fn sched_policy(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Field 41; the fields after the command's closing parenthesis start at field 3.
    stat.rsplit_once(')')?.1.split_whitespace().nth(41 - 3)?.parse().ok()
}

/// The CPUs process `pid` may run on ("0-1"), from /proc.
fn cpus_allowed(pid: u32) -> Option<String> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).map(|v| v.trim().to_string())
}

#[test]
fn a_restarted_hal_process_runs_without_the_loops_priority_and_cpu() {
    // The loop runs SCHED_FIFO on CPU 0; the HAL is killed and started again by the loop thread.
    let realtime = "# [control.realtime]\n# fifo_priority = 50   # SCHED_FIFO priority\n# lock_memory = true   # mlockall\n# cpu = 1              # pin the loop to this CPU";
    let (_, path) = fleet(
        "p",
        &[
            local_map(),
            mavlink_leader(free_port(), ""),
            (realtime, "[control.realtime]\nfifo_priority = 10\ncpu = 0".into()),
        ],
    );
    let log = path.with_extension("log");
    let mut daemon = Proc::spawn_logged(&["run", "--config", path.to_str().unwrap()], Some(&log));
    let wait_for_hal = |n: usize| {
        let t0 = Instant::now();
        while hal_pids(&log).len() < n {
            assert!(
                t0.elapsed() < Duration::from_secs(15),
                "HAL process {n} not started:\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        hal_pids(&log)[n - 1]
    };
    let first = wait_for_hal(1);
    std::thread::sleep(Duration::from_millis(500));
    let loop_pid = daemon.0.id();
    assert_eq!(sched_policy(loop_pid), Some(1), "the loop is not SCHED_FIFO (run the tests as root)");
    assert_eq!(cpus_allowed(loop_pid).as_deref(), Some("0"));
    // SAFETY: killing the daemon's child, found in its log.
    unsafe { libc::kill(first as libc::pid_t, libc::SIGKILL) };
    let second = wait_for_hal(2);
    assert_ne!(second, first);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(sched_policy(second), Some(0), "the restarted HAL runs at the loop's real-time priority");
    assert_eq!(cpus_allowed(second), cpus_allowed(std::process::id()), "the restarted HAL is pinned to the loop's CPU");
    assert_eq!(daemon.term(), Some(0));
}
