//! The real-time daemon: allocation-free ticks, processes talking only through the channels,
//! crash recovery, graceful stop, systemd notify, the jitter report.

use crate::alloc_count::allocations;
use crate::procs::{Proc, modes, wait_status};
use crate::{formationd, workspace};
use formation_config::{ChannelLayout, LoopSync};
use formation_control::automaton::Mode;
use formation_hal::bridge::Bridge;
use formation_hal::channels::Channels;
use formation_hal::clock::secs_to_ns;
use formation_hal::ports::HalPorts;
use formation_hal::wire::StatusMsg;
use formationd::rt::control_loop::ControlLoop;
use formationd::rt::events::ring;
use formationd::rt::systemd::LoopHealth;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The demo configuration under a fleet name of its own, written to a temp file.
fn demo_config(tag: &str) -> (String, PathBuf) {
    demo_config_with(tag, ChannelLayout::PerRobot)
}

/// [`demo_config`] with the given channel layout.
fn demo_config_with(tag: &str, layout: ChannelLayout) -> (String, PathBuf) {
    let fleet = format!("t{tag}{}", std::process::id());
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let layout_line = "channel_layout = \"per-robot\"";
    assert!(formation_config::EMBEDDED_DEFAULT.contains(layout_line), "the demo's layout line changed");
    let text = formation_config::EMBEDDED_DEFAULT
        .replacen("name = \"demo\"", &format!("name = \"{fleet}\""), 1)
        .replacen("udpin:127.0.0.1:14550", &format!("udpin:127.0.0.1:{port}"), 1)
        .replacen(layout_line, &format!("channel_layout = \"{}\"", layout.name()), 1);
    let dir = std::env::temp_dir().join(format!("formation-rt-{fleet}"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fleet.toml");
    std::fs::write(&path, text).unwrap();
    (fleet, path)
}

/// Puts the demo leader of the configuration at `path` behind a MAVLink link at `url`, in one
/// shared local frame (the simulated rover's EKF origin is the map origin).
fn mavlink_leader(path: &std::path::Path, url: &str, extra: &str) {
    let leader = "id = \"leader\"\nrole = \"leader\"\nstart = [3.0, 8.0, 0.0]";
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(leader) && text.contains("[map.bounds]"), "the demo leader or map changed");
    let with_link = format!("{leader}\nhal = {{ kind = \"mavlink\", url = \"{url}\", system_id = 1{extra} }}");
    let text =
        text.replacen(leader, &with_link, 1).replacen("[map.bounds]", "[map]\nframe = \"local\"\n\n[map.bounds]", 1);
    std::fs::write(path, text).unwrap();
}

/// A simulated ArduPilot Rover (system id 1) for the demo leader of `cfg`, listening on `url`.
fn sim_rover(url: &str, cfg: &str) -> Proc {
    Proc::spawn(&[
        "sim-rover",
        "--url",
        url,
        "--sysid",
        "1",
        "--config",
        cfg,
        "--robot",
        "leader",
        "--ekf-delay",
        "0.5",
    ])
}

fn driving(s: &StatusMsg) -> bool {
    s.robots == 4 && modes(s).iter().all(|m| matches!(m, Mode::Navigate | Mode::Formation | Mode::Avoid | Mode::Slide))
}

#[test]
fn processes_talk_through_channels_and_survive_kill_9() {
    let (fleet, cfg) = demo_config("x");
    let cfg = cfg.to_str().unwrap();
    let mut leader_hal = Proc::spawn(&["hal", "--config", cfg, "--robot", "leader"]);
    let mut follower_hal =
        Proc::spawn(&["hal", "--config", cfg, "--robot", "left", "--robot", "right", "--robot", "tail"]);
    let mut control = Proc::spawn(&["run", "--no-hal", "--config", cfg]);
    let observer = Channels::open(&fleet, "test-observer").unwrap();
    let status = observer.status_subscriber().unwrap();
    let left_state = observer.state_subscriber("left").unwrap();
    wait_status(&status, Duration::from_secs(20), "the fleet driving", driving);

    // The leader's HAL dies: the leader and its followers (whose own HAL lives) stop.
    leader_hal.kill9();
    wait_status(&status, Duration::from_secs(5), "every robot in FAILSAFE", |s| {
        modes(s).iter().all(|m| *m == Mode::Failsafe)
    });
    // A new leader HAL process works at once (stale iceoryx2 resources cleaned up).
    let _leader_hal2 = Proc::spawn(&["hal", "--config", cfg, "--robot", "leader"]);
    wait_status(&status, Duration::from_secs(20), "recovery after the HAL restart", driving);

    // The control loop dies: the HAL stops the followers by itself within command_timeout.
    let before = wait_status(&status, Duration::from_secs(5), "status", |_| true).ticks;
    control.kill9();
    std::thread::sleep(Duration::from_millis(2500));
    let s = left_state.newest().unwrap().expect("the HAL keeps publishing");
    assert!(s.v.abs() < 1e-6 && s.omega.abs() < 1e-6, "left still moving after the loop died: v {} w {}", s.v, s.omega);
    // A new control loop takes over.
    let mut control2 = Proc::spawn(&["run", "--no-hal", "--config", cfg]);
    let s = wait_status(&status, Duration::from_secs(20), "a new loop driving", driving);
    assert!(s.ticks < before, "status should come from the new loop");
    // SIGTERM stops gracefully with exit code 0 and zero commands.
    assert_eq!(control2.term(), Some(0));
    std::thread::sleep(Duration::from_millis(300));
    let s = left_state.newest().unwrap().unwrap();
    assert!(s.v.abs() < 0.75, "{}", s.v);
    assert_eq!(follower_hal.term(), Some(0));
}

#[test]
fn fleet_layout_across_processes_survives_kill_9() {
    let (fleet, cfg) = demo_config_with("fl", ChannelLayout::Fleet);
    let cfg = cfg.to_str().unwrap();
    // One HAL process serves the whole fleet: serving a part is refused with a clear error.
    let out = Command::new(formationd()).args(["hal", "--config", cfg, "--robot", "leader"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("serves every robot of the fleet"), "{err}");

    let mut hal = Proc::spawn(&["hal", "--config", cfg]);
    let mut control = Proc::spawn(&["run", "--no-hal", "--config", cfg]);
    let observer = Channels::open(&fleet, "test-fleet-observer").unwrap();
    let status = observer.status_subscriber().unwrap();
    let states = observer.fleet_state_subscriber(4).unwrap();
    wait_status(&status, Duration::from_secs(20), "the fleet driving", driving);

    // The HAL dies: every robot goes to FAILSAFE; a new HAL process works at once.
    hal.kill9();
    wait_status(&status, Duration::from_secs(5), "every robot in FAILSAFE", |s| {
        modes(s).iter().all(|m| *m == Mode::Failsafe)
    });
    let mut hal2 = Proc::spawn(&["hal", "--config", cfg]);
    wait_status(&status, Duration::from_secs(20), "recovery after the HAL restart", driving);

    // The loop dies: the HAL stops every robot by itself within command_timeout.
    control.kill9();
    std::thread::sleep(Duration::from_millis(2500));
    // The subscriber still holds one sample of the killed HAL's publisher: keep the newest.
    let mut newest: Option<Vec<formation_hal::wire::StateMsg>> = None;
    while let Some(sample) = states.newest().unwrap() {
        if newest.as_ref().is_none_or(|n| n[0].publish_ns < sample.payload()[0].publish_ns) {
            newest = Some(sample.payload().to_vec());
        }
    }
    for (i, s) in newest.expect("the HAL keeps publishing").iter().enumerate() {
        assert!(s.seq > 0 && s.v.abs() < 1e-6 && s.omega.abs() < 1e-6, "robot {i} moving after the loop died: {s:?}");
    }
    let mut control2 = Proc::spawn(&["run", "--no-hal", "--config", cfg]);
    wait_status(&status, Duration::from_secs(20), "a new loop driving", driving);
    assert_eq!(control2.term(), Some(0));
    assert_eq!(hal2.term(), Some(0));
}

/// `(tid, scheduling policy)` of every thread of process `pid` (0 SCHED_OTHER, 1 SCHED_FIFO).
fn thread_policies(pid: u32) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else { continue };
        // Fields after the parenthesised name start at field 3; the policy is field 41.
        let rest = &stat[stat.rfind(')').unwrap() + 1..];
        let policy = rest.split_whitespace().nth(41 - 3).unwrap().parse().unwrap();
        out.push((entry.file_name().to_str().unwrap().parse().unwrap(), policy));
    }
    out
}

/// Voluntary context switches of the main thread of process `pid` so far.
fn voluntary_switches(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/status")).unwrap();
    status.lines().find_map(|l| l.strip_prefix("voluntary_ctxt_switches:")).unwrap().trim().parse().unwrap()
}

#[test]
fn hal_bridge_spins_instead_of_sleeping_when_configured() {
    // A HAL bridge that sleeps to each deadline gives up its CPU once per tick (100 Hz in the
    // demo); one that spins the whole period never does (load can only preempt it, which the
    // kernel counts apart). Counted on the bridge's own thread, over one second.
    let switches_per_second = |spin: Option<f64>| {
        let (_fleet, path) = demo_config(if spin.is_some() { "hs" } else { "hn" });
        if let Some(s) = spin {
            let mut text = std::fs::read_to_string(&path).unwrap();
            text.push_str(&format!("\n[control.realtime]\nspin = {s:?}\n"));
            std::fs::write(&path, text).unwrap();
        }
        let mut hal = Proc::spawn(&["hal", "--config", path.to_str().unwrap()]);
        std::thread::sleep(Duration::from_millis(1500));
        let pid = hal.0.id();
        let before = voluntary_switches(pid);
        std::thread::sleep(Duration::from_secs(1));
        let after = voluntary_switches(pid);
        assert_eq!(hal.term(), Some(0), "the HAL bridge did not stop cleanly");
        after - before
    };
    let sleeping = switches_per_second(None);
    assert!(sleeping >= 50, "a sleeping 100 Hz bridge switched out only {sleeping} times in 1 s");
    let spinning = switches_per_second(Some(0.01));
    assert!(spinning <= 10, "a bridge spinning the whole period switched out {spinning} times in 1 s");
}

/// `run --record`: a real-time run of the demo fleet recorded to MCAP and read back with the
/// `mcap` package from PyPI: every tick of every robot (none lost at 100 Hz), transforms and
/// states that agree, no gap longer than a few periods, the scene.
#[test]
fn run_records_every_tick_to_an_mcap_file() {
    let (_fleet, path) = demo_config("rec");
    let file = path.with_extension("mcap");
    let out = Command::new(formationd())
        .args(["run", "--no-goal-server", "--duration", "4", "--config", path.to_str().unwrap()])
        .args(["--record", file.to_str().unwrap()])
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let line =
        stdout.lines().find(|l| l.contains("recording ")).unwrap_or_else(|| panic!("no recording line: {stdout}"));
    let number_before = |word: &str| -> u64 {
        let head = &line[..line.find(word).unwrap_or_else(|| panic!("{word}: {line}"))];
        head.trim_end().rsplit([' ', '(']).next().unwrap().parse().unwrap()
    };
    let (records, lost) = (number_before(" robot records"), number_before(" lost"));
    assert_eq!(lost, 0, "{line}");
    // 4 s at 100 Hz, 4 robots.
    assert!((4 * 350..=4 * 420).contains(&records), "{line}");
    let check = Command::new(crate::goals::python())
        .arg(workspace().join("tests/python/mcap_check.py"))
        .args(["--mcap", file.to_str().unwrap(), "--ids", "leader,left,right,tail"])
        .args(["--records", &records.to_string(), "--max-gap", "0.05"])
        .output()
        .unwrap();
    let report = format!("{}{}", String::from_utf8_lossy(&check.stdout), String::from_utf8_lossy(&check.stderr));
    assert_eq!(check.status.code(), Some(0), "{report}");
    assert!(report.contains("ok counts:") && report.contains("ok scene:"), "{report}");
    let _ = std::fs::remove_file(&file);
}

/// `run --foxglove ADDR`: a Foxglove WebSocket client (Python `websockets`) connects to the
/// running daemon on loopback, reads the advertised channels, subscribes, gets the scene at
/// once and every robot's pose at the loop's rate, and unsubscribes; the daemon then stops
/// cleanly and says what the live view sent.
/// `tests/python/foxglove_live.py` against the demo fleet's live view on `addr` for 3 s: its
/// exit status and everything it printed.
fn watch_live_view(addr: &str) -> (std::process::ExitStatus, String) {
    let client = Command::new(crate::goals::python())
        .arg(workspace().join("tests/python/foxglove_live.py"))
        .args(["--url", &format!("ws://{addr}"), "--ids", "leader,left,right,tail", "--rate", "100"])
        .args(["--seconds", "3"])
        .output()
        .unwrap();
    let report = format!("{}{}", String::from_utf8_lossy(&client.stdout), String::from_utf8_lossy(&client.stderr));
    (client.status, report)
}

#[test]
fn the_live_view_streams_the_fleet_over_the_foxglove_websocket_protocol() {
    let (_fleet, path) = demo_config("fox");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let log = path.with_extension("log");
    let cfg = path.to_str().unwrap();
    let mut daemon = Proc::spawn_logged(
        &["run", "--no-goal-server", "--duration", "30", "--config", cfg, "--foxglove", &addr],
        Some(&log),
    );
    let (client, report) = watch_live_view(&addr);
    let code = daemon.term();
    let log = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(client.code(), Some(0), "{report}\ndaemon log:\n{log}");
    for step in ["connect", "advertise", "scene", "rate", "status", "unsubscribe"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    assert_eq!(code, Some(0), "the daemon did not stop cleanly: {log}");
    assert!(log.contains("live view (Foxglove WebSocket) listening") && log.contains("client connected"), "{log}");
}

#[test]
fn simulate_realtime_keeps_to_the_wall_clock_and_serves_the_live_view() {
    let (_fleet, path) = demo_config("simrt");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let out = path.with_file_name("simulate-out");
    let (log, summary) = (path.with_extension("log"), path.with_extension("stdout"));
    let mut sim = Command::new(formationd())
        .args(["simulate", "--realtime", "--foxglove", &addr, "--scenario", path.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap()])
        .env("NO_COLOR", "1")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&summary).unwrap())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let (client, report) = watch_live_view(&addr);
    // Ctrl-C ends the run early; its files are still written.
    // SAFETY: signalling our own child.
    unsafe { libc::kill(sim.id() as libc::pid_t, libc::SIGINT) };
    let code = sim.wait().unwrap().code();
    let log = std::fs::read_to_string(&log).unwrap_or_default();
    let summary = std::fs::read_to_string(&summary).unwrap_or_default();
    assert_eq!(client.code(), Some(0), "{report}\nsimulate log:\n{log}");
    for step in ["connect", "advertise", "scene", "rate", "unsubscribe"] {
        assert!(report.contains(&format!("ok {step}:")), "{step} not checked: {report}");
    }
    assert_eq!(code, Some(0), "simulate did not stop cleanly:\n{summary}\n{log}");
    assert!(summary.contains("stopped by a signal") && summary.contains("the live view: "), "{summary}");
    assert!(summary.contains(", 0 lost"), "records lost: {summary}");
    // Paced by absolute deadlines: the wall clock never runs behind the simulated one, and the
    // run lasted as long as the client watched (3 s of rate, then the other checks).
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let (sim_s, wall_s) = (metrics["sim_time_s"].as_f64().unwrap(), metrics["wall_time_s"].as_f64().unwrap());
    assert!(wall_s >= sim_s, "ran ahead of the wall clock: {sim_s} s simulated in {wall_s} s");
    assert!(sim_s >= 3.0 && metrics["goal_reached"] == false, "{metrics}");
    for f in ["trace.csv", "plot.svg", "run.mcap"] {
        assert!(out.join(f).is_file(), "{f} not written");
    }
}

#[test]
fn realtime_settings_apply_to_the_loop_thread_only_or_warn() {
    let (_fleet, path) = demo_config("rt");
    let mut text = std::fs::read_to_string(&path).unwrap();
    assert!(!text.lines().any(|l| l.starts_with("[control.realtime]")), "the demo sets real-time options itself");
    text.push_str("\n[control.realtime]\nfifo_priority = 10\nlock_memory = true\ncpu_dma_latency_us = 7\n");
    std::fs::write(&path, text).unwrap();
    // What this machine allows: root in CI may or may not hold CAP_SYS_NICE / CAP_IPC_LOCK,
    // and only root may write the CPU latency device (opening it for writing adds a request
    // without a constraint, dropped again when the file closes).
    let fifo_allowed = Command::new("chrt").args(["-f", "10", "true"]).status().unwrap().success();
    let latency_allowed = std::fs::File::options().write(true).open(CPU_LATENCY_DEVICE).is_ok();
    let log = path.with_extension("log");
    let mut child = Command::new(formationd())
        .args(["run", "--no-goal-server", "--duration", "3", "--config", path.to_str().unwrap()])
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let pid = child.id();
    let latency_during = latency_allowed.then(cpu_latency_us);
    let policies = thread_policies(pid);
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let locked_kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmLck:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(0));
    let latency_after = latency_allowed.then(cpu_latency_us);
    let log = std::fs::read_to_string(&log).unwrap();
    let fifo: Vec<u32> = policies.iter().filter(|(_, p)| *p == 1).map(|(t, _)| *t).collect();
    assert!(policies.len() > 1, "the daemon has helper threads: {policies:?}");
    if fifo_allowed {
        // Only the loop (the main thread) is real-time: the logger, watchdog and backend
        // threads must not compete with it at its priority.
        assert_eq!(fifo, [pid], "threads and policies: {policies:?}");
        assert!(locked_kb > 0, "mlockall did not lock memory: {status}");
        assert!(!log.contains("cannot switch") && !log.contains("cannot lock memory"), "{log}");
    } else {
        assert!(fifo.is_empty(), "{policies:?}");
        assert!(log.contains("cannot switch to SCHED_FIFO priority 10"), "{log}");
    }
    // The CPU latency request holds while the loop runs (the system-wide value is the
    // smallest request: another process may hold a smaller one) and goes with the process.
    if let (Some(during), Some(after)) = (latency_during, latency_after) {
        assert!(during <= 7, "CPU latency limit {during} us while the loop asked for 7 us");
        assert_ne!(after, 7, "the CPU latency request outlived the process");
        assert!(!log.contains("cannot hold a CPU latency request"), "{log}");
    } else {
        assert!(log.contains("cannot hold a CPU latency request of 7 us"), "{log}");
    }
}

const CPU_LATENCY_DEVICE: &str = "/dev/cpu_dma_latency";

/// The system-wide CPU latency limit now, us (the smallest request in force).
fn cpu_latency_us() -> i32 {
    use std::io::Read;
    let mut value = [0u8; 4];
    std::fs::File::open(CPU_LATENCY_DEVICE).unwrap().read_exact(&mut value).unwrap();
    i32::from_ne_bytes(value)
}

#[test]
fn systemd_notify_ready_watchdog_stopping_in_order() {
    use std::os::unix::net::UnixDatagram;
    let (_fleet, cfg) = demo_config("n");
    let sock_path = std::env::temp_dir().join(format!("formation-notify-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&sock_path);
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let mut child = Command::new(formationd())
        .args(["run", "--config", cfg.to_str().unwrap()])
        .env("NOTIFY_SOCKET", &sock_path)
        .env("WATCHDOG_USEC", "200000")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut msgs = Vec::new();
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    let mut termed = false;
    loop {
        if let Ok(n) = sock.recv(&mut buf) {
            msgs.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        if !termed && t0.elapsed() > Duration::from_secs(3) {
            // SAFETY: signalling our own child.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            termed = true;
        }
        if let Ok(Some(status)) = child.try_wait() {
            while let Ok(n) = sock.recv(&mut buf) {
                msgs.push(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
            assert_eq!(status.code(), Some(0), "SIGTERM should exit 0");
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "daemon did not stop: {msgs:?}");
    }
    let pos = |what: &str| msgs.iter().position(|m| m.lines().any(|l| l == what));
    let ready = pos("READY=1").expect("READY=1 sent");
    let watchdog = pos("WATCHDOG=1").expect("WATCHDOG=1 sent");
    let stopping = pos("STOPPING=1").expect("STOPPING=1 sent");
    assert!(ready < watchdog && watchdog < stopping, "{msgs:?}");
    assert!(msgs.iter().any(|m| m.contains("STATUS=4 robots:")), "{msgs:?}");
    let _ = std::fs::remove_file(&sock_path);
}

#[test]
fn systemd_unit_verifies() {
    let unit = std::fs::read_to_string(workspace().join("daemon/systemd/formationd.service")).unwrap();
    for needed in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "LimitRTPRIO=",
        "LimitMEMLOCK=infinity",
        "RemoveIPC=no",
        "NoNewPrivileges=yes",
        "/etc/formation/",
    ] {
        assert!(unit.contains(needed), "unit lacks {needed}");
    }
    assert!(!unit.contains("DynamicUser=yes") && !unit.contains("PrivateTmp=yes"), "breaks iceoryx2");
    let dir = std::env::temp_dir().join(format!("formation-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("formationd.service");
    std::fs::write(&path, unit.replace("/usr/local/bin/formationd", formationd().to_str().unwrap())).unwrap();
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&path)
        .output()
        .expect("systemd-analyze (installed by .ci/provision)");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !err.contains("formationd.service:"), "systemd-analyze verify: {err}");
}

/// Runs a short `formationd jitter` in `layout` and checks the report.
fn check_jitter_report(layout: ChannelLayout, sync: LoopSync) {
    let dir = std::env::temp_dir().join(format!("formation-jitter-{}-{}", layout.name(), std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (json, svg) = (dir.join("j.json"), dir.join("j.svg"));
    let out = Command::new(formationd())
        .args([
            "jitter",
            "--rate",
            "200",
            "--robots",
            "6",
            "--duration",
            "2",
            "--layout",
            layout.name(),
            "--sync",
            sync.name(),
            "--json",
            json.to_str().unwrap(),
            "--svg",
            svg.to_str().unwrap(),
            // The tests run in parallel on few cores: under SCHED_FIFO (where permitted; CI
            // runs as root) both processes run when their deadlines come, as on a robot
            // computer, so the bounds below hold on a busy machine too. Not permitted: a
            // warning, and the run goes on at normal priority.
            "--fifo",
            "50",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["rate_hz"], 200.0);
    assert_eq!(r["robots"], 6);
    assert_eq!(r["channel_layout"], layout.name());
    assert_eq!(r["sync"], sync.name());
    let modes = r["modes_at_end"].as_object().unwrap();
    assert_eq!(modes.values().map(|n| n.as_u64().unwrap()).sum::<u64>(), 6, "{modes:?}");
    let ticks = r["ticks"].as_u64().unwrap();
    let skipped = r["skipped_ticks"].as_u64().unwrap();
    // 2 s at 200 Hz: every deadline is either run or counted as skipped.
    assert!((400..=403).contains(&(ticks + skipped)), "ticks {ticks} + skipped {skipped}");
    assert!(r["deadline_misses"].as_u64().unwrap() <= ticks);
    for key in ["wakeup_latency_us", "period_jitter_us"] {
        let p = &r[key];
        let (a, b, c, d) = (
            p["p50"].as_f64().unwrap(),
            p["p99"].as_f64().unwrap(),
            p["p999"].as_f64().unwrap(),
            p["max"].as_f64().unwrap(),
        );
        assert!(0.0 <= a && a <= b && b <= c && c <= d, "{key}: {p}");
    }
    for key in ["compute_us", "sync_wait_us", "state_to_command_us"] {
        let p = &r[key];
        let (a, b, d) = (p["p50"].as_f64().unwrap(), p["p99"].as_f64().unwrap(), p["max"].as_f64().unwrap());
        assert!(0.0 < a && a <= b && b <= d, "{key}: {p}");
        // Loose sanity bound only: this machine is shared.
        assert!(a < 100_000.0, "{key} median {a} us");
    }
    let (wait_p50, wait_max) = (r["sync_wait_us"]["p50"].as_f64().unwrap(), r["sync_wait_us"]["max"].as_f64().unwrap());
    let s2c = r["state_to_command_us"]["p50"].as_f64().unwrap();
    match sync {
        // Clock sync never waits for data, and the HAL does not measure the round trip.
        LoopSync::Clock => {
            assert!(wait_max < 1.0, "clock sync waited {wait_max} us");
            assert!(r["state_to_command_round_trip_us"].is_null() && r["round_trip_unanswered"].is_null());
        }
        // State sync waits at most the window (a quarter period, 1250 us; the median, as a
        // preempted spin can take longer in wall time), and the command follows the state of its
        // own tick instead of one published a quarter period before the deadline. The bound is
        // loose on purpose: half the clock mode's lead.
        LoopSync::State => {
            assert!(wait_p50 < 1250.0 + 500.0, "state sync waited {wait_p50} us (median)");
            assert!(s2c < 625.0, "state sync: state-to-command median {s2c} us");
            // The HAL's round trip (its state out, the command computed from that state back
            // in): ordered percentiles, within the same bound, and most states answered before
            // the HAL's next tick.
            let rt = &r["state_to_command_round_trip_us"];
            let (a, b, d) = (rt["p50"].as_f64().unwrap(), rt["p99"].as_f64().unwrap(), rt["max"].as_f64().unwrap());
            assert!(0.0 < a && a <= b && b <= d, "round trip: {rt}");
            assert!(a < 625.0, "state sync: round trip median {a} us");
            let unanswered = r["round_trip_unanswered"].as_u64().unwrap();
            assert!(unanswered < ticks * 6 / 2, "{unanswered} of about {} states unanswered", ticks * 6);
        }
    }
    assert!(std::fs::read_to_string(&svg).unwrap().contains("wake-up latency"));
}

#[test]
fn jitter_report_is_complete_and_consistent() {
    check_jitter_report(ChannelLayout::PerRobot, LoopSync::Clock);
    check_jitter_report(ChannelLayout::Fleet, LoopSync::State);
}

/// Runs 3000 ticks of the demo fleet with the simulated HAL in process; returns the allocations
/// of ingest (with a rehearsal of every robot, as a loop waiting for its states makes) and of
/// compute + publish over the last 2900 ticks. With `record`, every tick is recorded into that
/// MCAP file by the writer thread of `run --record` (whose allocations are its own thread's).
fn tick_allocations(layout: ChannelLayout, tag: &str, record: Option<&std::path::Path>) -> (u64, u64) {
    let (fleet, path) = demo_config_with(tag, layout);
    let cfg = formation_config::load_file(&path).unwrap();
    let channels = Channels::open(&fleet, &format!("alloc-test-{tag}")).unwrap();
    let ids: Vec<&str> = cfg.robots.iter().map(|r| r.id.as_str()).collect();
    let all: Vec<usize> = (0..ids.len()).collect();
    let mut ports = HalPorts::open(&channels, layout, &ids, &all).unwrap();
    let backend = formation_sim::SimBackend::new(&cfg, None).unwrap();
    let mut bridge = Bridge::new(backend, &all, secs_to_ns(0.5));
    let goals = formationd::simulate::runner_subgoals(&cfg).unwrap();
    let (tx, _rx) = ring();
    let mut control = ControlLoop::new(&cfg, &channels, goals, tx, LoopHealth::new(cfg.robots.len()), 0).unwrap();
    let writer = record.map(|path| {
        let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
        let rec = formationd::record::McapRecorder::create(path, &ids).unwrap();
        let (tap, sink) = formationd::record::live::channel(&cfg);
        control.attach_recorder(tap);
        let outputs = formationd::record::live::Outputs::new(Some(rec), None, Default::default());
        formationd::record::live::spawn_writer(sink, outputs, ids).unwrap()
    });
    let period = secs_to_ns(cfg.control.period());
    let mut now = 1_000_000_000u64;
    let (mut ingest_allocs, mut publish_allocs) = (0, 0);
    for k in 0..3000 {
        now += period;
        ports.receive_commands().unwrap();
        bridge.step(now, &mut ports).unwrap();
        ports.flush_states().unwrap();
        let a0 = allocations();
        control.ingest().unwrap();
        for _ in 0..control.len() {
            control.rehearse_next(now);
        }
        let a1 = allocations();
        control.compute_and_publish(now).unwrap();
        let a2 = allocations();
        if k >= 100 {
            ingest_allocs += a1 - a0;
            publish_allocs += a2 - a1;
        }
    }
    assert!((0..4).all(|i| control.mode(i) != Mode::Failsafe), "{layout:?}: the fleet should be driving");
    if let Some(writer) = writer {
        control.detach_recorder();
        let summary = writer.join().unwrap().unwrap();
        // The ticks run back to back here, far faster than real time: the writer may fall
        // behind, but every tick is either recorded whole or counted as lost.
        assert_eq!(summary.records + summary.lost, 3000 * 4, "{summary:?}");
        assert!(summary.records > 0 && summary.records % 4 == 0, "{summary:?}");
        // A transform and a state per record, plus at most one fleet status per tick and the
        // mode changes' log lines.
        let extra = summary.messages.checked_sub(2 * summary.records).expect("fewer messages than records");
        assert!(extra <= summary.records / 4 + 16, "{summary:?}");
    }
    (ingest_allocs, publish_allocs)
}

#[test]
fn state_sync_counts_only_states_of_this_tick() {
    let (fleet, path) = demo_config_with("sy", ChannelLayout::Fleet);
    let cfg = formation_config::load_file(&path).unwrap();
    let channels = Channels::open(&fleet, "sync-test").unwrap();
    let ids: Vec<&str> = cfg.robots.iter().map(|r| r.id.as_str()).collect();
    let all: Vec<usize> = (0..ids.len()).collect();
    let mut hal = HalPorts::open(&channels, ChannelLayout::Fleet, &ids, &all).unwrap();
    let (tx, _rx) = ring();
    let mut control = ControlLoop::new(&cfg, &channels, vec![], tx, LoopHealth::new(ids.len()), 0).unwrap();
    // Times relative to a base in the future: a flush stamps the states it publishes with the
    // time of publication, but never earlier than the time they were staged with.
    let base = formation_hal::clock::now_ns() + 3_600_000_000_000;
    let state = |seq: u64, t: u64| formation_hal::wire::StateMsg { seq, publish_ns: base + t, ..Default::default() };
    // Robots 0 and 1 published before this tick's HAL deadline (t = 1000), 2 and 3 after.
    for (i, t) in [(0, 900), (1, 999), (2, 1000), (3, 1200)] {
        hal.put_state(i, state(1, t)).unwrap();
    }
    hal.flush_states().unwrap();
    control.begin_tick(base + 1000);
    control.poll_states().unwrap();
    assert_eq!(control.fresh_count(), 2, "only the states of this tick count");
    // Newer states of robots 0 and 1 arrive while the loop waits; robot 2's repeats.
    for (i, seq, t) in [(0, 2, 1100), (1, 2, 1150), (2, 1, 1000)] {
        hal.put_state(i, state(seq, t)).unwrap();
    }
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    assert_eq!(control.fresh_count(), 4);
    // A new tick starts from zero.
    control.begin_tick(base + 2000);
    control.poll_states().unwrap();
    assert_eq!(control.fresh_count(), 0);
    // A state is new from its ingest until its robot is stepped or the next tick begins.
    assert!((0..4).all(|i| !control.observation(i).is_new), "a new tick: nothing new yet");
    hal.put_state(0, state(3, 2100)).unwrap();
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    assert!(control.observation(0).is_new && !control.observation(1).is_new);
    control.compute_and_publish(base + 2100).unwrap();
    assert!(!control.observation(0).is_new, "stepped: not new any more");
    hal.put_state(1, state(3, 2200)).unwrap();
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    assert!(control.observation(1).is_new);
    control.begin_tick(base + 3000);
    assert!(!control.observation(1).is_new, "not stepped, but a new tick began");
    // Robot 1 at (5, 6); then a restarted HAL whose first fleet sample carries robot 0 only:
    // robot 1's entry, never written by it (sequence 0), is not a state at the origin.
    hal.put_state(1, formation_hal::wire::StateMsg { x: 5.0, y: 6.0, ..state(4, 3100) }).unwrap();
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    assert_eq!((control.observation(1).pose.x, control.observation(1).pose.y), (5.0, 6.0));
    drop(hal);
    let mut hal = HalPorts::open(&channels, ChannelLayout::Fleet, &ids, &all).unwrap();
    hal.put_state(0, state(1, 4000)).unwrap();
    hal.flush_states().unwrap();
    control.begin_tick(base + 4000);
    control.poll_states().unwrap();
    assert_eq!(control.fresh_count(), 1, "only robot 0's state is new");
    let o = control.observation(1);
    assert_eq!((o.pose.x, o.pose.y, o.is_new), (5.0, 6.0, false), "robot 1 taken to the origin");
    // A state with a NaN position or an infinite speed is no state: robot 1's last one stands,
    // its source taken as unhealthy (FAILSAFE at once); the next good one clears that.
    let healthy = formation_hal::wire::state_flags::HEALTHY;
    hal.put_state(1, formation_hal::wire::StateMsg { x: 5.0, y: 6.0, flags: healthy, ..state(5, 4050) }).unwrap();
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    assert!(!control.observation(1).unhealthy);
    for bad in [
        formation_hal::wire::StateMsg { x: f64::NAN, y: 6.0, flags: healthy, ..state(6, 4100) },
        formation_hal::wire::StateMsg { x: 5.5, y: 6.0, v: f64::INFINITY, flags: healthy, ..state(7, 4200) },
    ] {
        hal.put_state(1, bad).unwrap();
        hal.flush_states().unwrap();
        control.poll_states().unwrap();
        let o = control.observation(1);
        assert_eq!((o.pose.x, o.pose.y, o.twist.v, o.unhealthy), (5.0, 6.0, 0.0, true), "{o:?}");
    }
    hal.put_state(1, formation_hal::wire::StateMsg { x: 5.5, y: 6.0, flags: healthy, ..state(8, 4300) }).unwrap();
    hal.flush_states().unwrap();
    control.poll_states().unwrap();
    let o = control.observation(1);
    assert_eq!((o.pose.x, o.unhealthy), (5.5, false), "{o:?}");
}

#[test]
fn control_tick_allocates_nothing() {
    // iceoryx2 0.10 allocates one Rc per loaned sample; nothing else in a tick may allocate:
    // one per robot and tick with per-robot services, one per tick with the fleet layout. The
    // automata and laws run while the sample is loaned, so any allocation of theirs would
    // exceed these counts.
    let (ingest, publish) = tick_allocations(ChannelLayout::PerRobot, "a", None);
    assert_eq!(ingest, 0, "per-robot: ingest allocated");
    assert!(publish <= 2900 * 4, "per-robot: compute + publish allocated {publish} times for {} samples", 2900 * 4);
    let (ingest, publish) = tick_allocations(ChannelLayout::Fleet, "af", None);
    assert_eq!(ingest, 0, "fleet: ingest allocated");
    assert!(publish <= 2900, "fleet: compute + publish allocated {publish} times for 2900 samples");
    // Recording every tick (`run --record`) adds no allocation to the tick.
    let file = std::env::temp_dir().join(format!("formation-alloc-{}.mcap", std::process::id()));
    let (ingest, publish) = tick_allocations(ChannelLayout::Fleet, "ar", Some(&file));
    assert_eq!(ingest, 0, "recording: ingest allocated");
    assert!(publish <= 2900, "recording: compute + publish allocated {publish} times for 2900 samples");
    let _ = std::fs::remove_file(&file);
}

#[test]
fn mavlink_rover_link_loss_stops_the_followers_and_they_resume() {
    let (fleet, path) = demo_config("m");
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    // The leader is an ArduPilot-style rover behind MAVLink; the followers are simulated.
    mavlink_leader(&path, &format!("udpout:127.0.0.1:{port}"), "");
    let cfg = path.to_str().unwrap();
    let rover_url = format!("udpin:127.0.0.1:{port}");
    let mut rover = sim_rover(&rover_url, cfg);
    let mut control = Proc::spawn(&["run", "--config", cfg]);
    let observer = Channels::open(&fleet, "test-observer-m").unwrap();
    let status = observer.status_subscriber().unwrap();
    wait_status(&status, Duration::from_secs(30), "the fleet driving behind the MAVLink leader", driving);
    // The pymavlink examples work the same with a MAVLink leader: telemetry and a goal.
    let gs_port = crate::procs::quoted_after(&path, "udpin:127.0.0.1:");
    let py = |script: &str, args: &[&str]| {
        let out = Command::new(workspace().join(".venv/bin/python"))
            .arg(workspace().join("examples/pymavlink").join(script))
            .args(["--url", &format!("udpout:127.0.0.1:{gs_port}")])
            .args(args)
            .output()
            .expect("pymavlink in .venv (bash .ci/provision)");
        (out.status.code(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
    };
    let (code, out) = py("telemetry.py", &["--seconds", "2", "--robots", "4"]);
    assert_eq!(code, Some(0), "{out}");
    let (code, out) = py("goto.py", &["--x", "5.5", "--y", "8.5", "--timeout", "60"]);
    assert_eq!(code, Some(0), "{out}");
    // Link loss: the leader's autopilot goes silent; the leader and its followers stop.
    rover.kill9();
    wait_status(&status, Duration::from_secs(8), "every robot in FAILSAFE", |s| {
        modes(s).iter().all(|m| *m == Mode::Failsafe)
    });
    // The autopilot comes back on the same port: the link reconnects by itself.
    let _rover2 = sim_rover(&rover_url, cfg);
    wait_status(&status, Duration::from_secs(30), "recovery after the link came back", driving);
    assert_eq!(control.term(), Some(0));
}

#[test]
fn mavlink_rover_over_a_serial_link() {
    // Two linked pseudo-terminals stand in for a telemetry radio pair.
    let dir = std::env::temp_dir().join(format!("formation-serial-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (dir.join("ttyA"), dir.join("ttyB"));
    let mut socat = Proc(
        Command::new("socat")
            .args([format!("pty,raw,echo=0,link={}", a.display()), format!("pty,raw,echo=0,link={}", b.display())])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("socat (installed by .ci/provision)"),
    );
    let t0 = Instant::now();
    while !(a.exists() && b.exists()) {
        assert!(t0.elapsed() < Duration::from_secs(5), "socat made no pty pair");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (fleet, path) = demo_config("s");
    // One rover on the radio: telemetry at 10 Hz, within the demo's stale_after of 0.25 s.
    mavlink_leader(&path, &format!("serial:{}:57600", b.display()), ", telemetry_rate_hz = 10.0");
    let cfg = path.to_str().unwrap();
    let _rover = sim_rover(&format!("serial:{}:57600", a.display()), cfg);
    let mut control = Proc::spawn(&["run", "--config", cfg]);
    let observer = Channels::open(&fleet, "test-observer-s").unwrap();
    let status = observer.status_subscriber().unwrap();
    let leader = observer.state_subscriber("leader").unwrap();
    wait_status(&status, Duration::from_secs(30), "the fleet driving behind a leader on a serial link", driving);
    let t0 = Instant::now();
    let mut moving = false;
    while !moving && t0.elapsed() < Duration::from_secs(10) {
        moving = leader.newest().unwrap().is_some_and(|s| s.v > 0.1);
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(moving, "the serial-linked leader does not drive");
    assert_eq!(control.term(), Some(0));
    socat.kill9();
}

#[test]
fn ping_reports_one_way_as_half_the_round_trip_and_the_echos_relay() {
    for spin in [false, true] {
        let mut args = vec!["ping", "--samples", "300"];
        if spin {
            args.push("--spin");
        }
        let out = Command::new(formationd()).args(&args).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let (one_way, round_trip, relay) = (&r["one_way_latency_us"], &r["round_trip_us"], &r["relay_us"]);
        for p in [one_way, round_trip, relay] {
            let (a, b, c, d) = (
                p["p50"].as_f64().unwrap(),
                p["p99"].as_f64().unwrap(),
                p["p999"].as_f64().unwrap(),
                p["max"].as_f64().unwrap(),
            );
            assert!(0.0 < a && a <= b && b <= c && c <= d, "{p}");
        }
        // The same samples, halved (histograms keep three significant digits).
        let (ow, rt) = (one_way["p50"].as_f64().unwrap(), round_trip["p50"].as_f64().unwrap());
        assert!((rt - 2.0 * ow).abs() <= 0.002 * rt + 0.002, "one way {ow} us, round trip {rt} us");
        // The echo's relay ends when its send returns, before the echo can come back.
        let rl = relay["p50"].as_f64().unwrap();
        assert!(rl < rt, "relay {rl} us, round trip {rt} us");
    }
}
