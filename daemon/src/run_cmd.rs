//! `formationd run`: the control loop (and, unless `--no-hal`, the HAL bridge) in real time.
//! `formationd hal`: a HAL bridge only. Both stop gracefully on SIGTERM or SIGINT: zero
//! commands to every robot, a summary, exit 0.

use crate::goal_server::GoalServer;
use crate::hal_process::HalProcess;
use crate::rt::control_loop::ControlLoop;
use crate::rt::events::{ring, spawn_logger};
use crate::rt::goal_port;
use crate::rt::pacing::Pacer;
use crate::rt::realtime;
use crate::rt::round_trip::RoundTrips;
use crate::rt::systemd::{self, LoopHealth};
use crate::rt::timing::Timing;
use anyhow::{Context, Result};
use formation_config::{Config, HalConfig, LoopSync};
use formation_hal::bridge::{Bridge, BridgeEvent};
use formation_hal::channels::Channels;
use formation_hal::clock::{now_ns, secs_to_ns};
use formation_hal::mavlink::MavlinkBackend;
use formation_hal::ports::HalPorts;
use formation_hal::record::{Recorded, ResponseRecorder};
use formation_sim::SimBackend;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Options of `formationd run`.
#[derive(Debug, Clone, Default)]
pub struct RunArgs {
    /// Control loop only; the HAL runs in other processes.
    pub no_hal: bool,
    /// The configuration file (`None`: the embedded demo). With MAVLink robots the HAL runs
    /// as `formationd hal --config` this file, in its own supervised process.
    pub config_path: Option<std::path::PathBuf>,
    /// Stop by itself this long after every leader arrived (the demo), s.
    pub exit_after_arrival: Option<f64>,
    /// Stop by itself after this long, s.
    pub duration: Option<f64>,
    /// Serve MAVLink goals on `[goal_server] url`.
    pub goal_server: bool,
    /// Record the HAL's set-points and the robots' responses to this CSV file.
    pub record_response: Option<std::path::PathBuf>,
    /// Record every tick and the scene to this MCAP file.
    pub record: Option<std::path::PathBuf>,
    /// Serve the live view here (overrides `[observe] foxglove`).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// The flag SIGTERM and SIGINT set.
pub fn termination_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&flag)).context("installing the signal handler")?;
    }
    Ok(flag)
}

/// The bridges of a HAL process: one per kind of backend, chosen once at start-up, sharing the
/// process's HAL ports (so either channel layout works with mixed backends).
struct Bridges {
    ports: HalPorts,
    sim: Option<(Bridge<Recorded<SimBackend>>, Vec<String>)>,
    mavlink: Option<(Bridge<Recorded<MavlinkBackend>>, Vec<String>)>,
}

impl Bridges {
    /// Bridges for `robots` of `cfg`: the simulated ones in one world, the MAVLink ones behind
    /// their links (our system id is the goal server's), recorded into `recorder` if given.
    fn open(cfg: &Config, channels: &Channels, robots: &[usize], recorder: Option<&ResponseRecorder>) -> Result<Self> {
        let timeout = secs_to_ns(cfg.control.command_timeout);
        let fleet_ids: Vec<&str> = cfg.robots.iter().map(|r| r.id.as_str()).collect();
        let ports = HalPorts::open(channels, cfg.control.channel_layout, &fleet_ids, robots)
            .context("opening the HAL channels")?;
        let (sim, mav): (Vec<usize>, Vec<usize>) =
            robots.iter().partition(|&&i| matches!(cfg.robots[i].hal, HalConfig::Sim));
        let ids = |v: &[usize]| v.iter().map(|&i| cfg.robots[i].id.clone()).collect::<Vec<_>>();
        let sim = if sim.is_empty() {
            None
        } else {
            let backend = SimBackend::new(cfg, Some(&sim)).context("starting the simulated backend")?;
            let backend = Recorded::new(backend, sim.clone(), recorder.and_then(ResponseRecorder::handle));
            Some((Bridge::new(backend, &sim, timeout), ids(&sim)))
        };
        let mavlink = if mav.is_empty() {
            None
        } else {
            let backend = MavlinkBackend::from_config(cfg, &mav, cfg.goal_server.hal_system_id)
                .context("starting the MAVLink backend")?;
            let backend = Recorded::new(backend, mav.clone(), recorder.and_then(ResponseRecorder::handle));
            Some((Bridge::new(backend, &mav, timeout), ids(&mav)))
        };
        Ok(Self { ports, sim, mavlink })
    }

    fn step(&mut self, now: u64) -> Result<(), formation_hal::channels::ChannelError> {
        self.ports.receive_commands()?;
        if let Some((b, _)) = self.sim.as_mut() {
            b.step(now, &mut self.ports)?;
        }
        if let Some((b, _)) = self.mavlink.as_mut() {
            b.step(now, &mut self.ports)?;
        }
        self.ports.flush_states()
    }

    /// Loans the samples of the next step's states: called when nothing waits for the HAL
    /// (after the tick, or after the round trip), so that the next step publishes sooner.
    fn loan_next(&mut self) -> Result<(), formation_hal::channels::ChannelError> {
        self.ports.loan_states()
    }

    fn log_events(&mut self) {
        if let Some((b, ids)) = self.sim.as_mut() {
            log_bridge_events(b.drain_events(), ids);
        }
        if let Some((b, ids)) = self.mavlink.as_mut() {
            log_bridge_events(b.drain_events(), ids);
        }
    }

    fn stop_all(&mut self) {
        if let Some((b, _)) = self.sim.as_mut() {
            let _ = b.stop_all();
        }
        if let Some((b, _)) = self.mavlink.as_mut() {
            let _ = b.stop_all();
        }
    }
}

fn log_bridge_events(events: impl Iterator<Item = BridgeEvent>, ids: &[String]) {
    for e in events {
        match e {
            BridgeEvent::CommandTimeout { robot } => {
                tracing::warn!(robot = ids[robot], "no command within the timeout: robot stopped by the HAL")
            }
            BridgeEvent::CommandsResumed { robot } => tracing::info!(robot = ids[robot], "commands resumed"),
            BridgeEvent::Health { robot, health } => tracing::info!(robot = ids[robot], "backend health {health:?}"),
            BridgeEvent::BackendFailed { robot } => {
                tracing::error!(robot = ids[robot], "backend call failed: robot stopped")
            }
        }
    }
}

/// What a run measured.
#[derive(Debug)]
pub struct RunOutcome {
    /// Timing statistics of every tick.
    pub timing: Timing,
    /// Ticks skipped because the loop fell a whole period behind.
    pub skipped: u64,
    /// The CPU the loop ran pinned to, if pinning was asked for and allowed.
    pub loop_cpu: Option<usize>,
    /// The SCHED_FIFO priority the loop ran at, if asked for and allowed.
    pub fifo_priority: Option<u8>,
    /// The CPU latency request that was in force, us.
    pub cpu_dma_latency_us: Option<u32>,
    /// Every robot's mode when the loop stopped (before the final zero commands).
    pub modes: Vec<formation_control::automaton::Mode>,
    /// The human-readable summary.
    pub summary: String,
    /// What the recording holds (`--record`; `None`: none, or it failed).
    pub recording: Option<crate::record::live::RecordSummary>,
}

/// Runs the control loop until a signal (or the demo's end).
pub fn run(cfg: &Config, args: RunArgs) -> Result<RunOutcome> {
    let all: Vec<usize> = (0..cfg.robots.len()).collect();
    for w in crate::check_config::warnings(cfg) {
        tracing::warn!("{w}");
    }
    let goals = crate::simulate::runner_subgoals(cfg).context("planning the mission")?;
    let term = termination_flag()?;
    let pid = std::process::id();
    let channels =
        Channels::open(&cfg.fleet_name, &format!("formationd-{pid}")).context("opening the iceoryx2 node")?;
    let period = secs_to_ns(cfg.control.period());
    // With MAVLink robots the HAL is a child process that outlives a crash of this loop.
    let has_mavlink = cfg.robots.iter().any(|r| matches!(r.hal, HalConfig::Mavlink(_)));
    let mut hal_process = match (&args.config_path, args.no_hal, has_mavlink) {
        (Some(path), false, true) => Some(HalProcess::spawn(path, args.record_response.as_deref())?),
        (None, false, true) => anyhow::bail!("MAVLink robots need a configuration file (--config) for the HAL process"),
        _ => None,
    };
    let external_hal = args.no_hal || hal_process.is_some();
    if args.no_hal && args.record_response.is_some() {
        anyhow::bail!("--record-response records in the HAL: with --no-hal, give it to `formationd hal`");
    }
    // The log of an in-process HAL (a HAL process keeps its own).
    let recorder = match (&args.record_response, external_hal) {
        (Some(path), false) => Some(ResponseRecorder::create(path, robot_names(cfg), false)?),
        _ => None,
    };
    let mut bridge = if external_hal { None } else { Some(Bridges::open(cfg, &channels, &all, recorder.as_ref())?) };
    let (tx, rx) = ring();
    let logger = spawn_logger(rx, cfg.robots.iter().map(|r| r.id.clone()).collect());
    let health = LoopHealth::new(cfg.robots.len());
    let sync_window = secs_to_ns(cfg.control.sync_window);
    // With the HAL in this process the bridge steps right before each tick, so the states are
    // always the tick's; state sync is for a HAL in another process. There the loop wakes half
    // the window before the HAL publishes.
    let sync_state = cfg.control.sync == LoopSync::State && external_hal;
    let mut pacer = Pacer::with_phase(period, if sync_state { sync_window / 2 } else { 0 })
        .spinning(secs_to_ns(cfg.control.realtime.spin));
    let live = args.foxglove.or(cfg.observe.foxglove);
    let recording = crate::record::session::start(cfg, &goals, args.record.as_deref(), live, pacer.start())?;
    let mut control = ControlLoop::new(cfg, &channels, goals, tx, Arc::clone(&health), pacer.start())
        .context("opening the control channels")?;
    let (recording, notes) = match recording {
        Some((tap, writer, notes)) => {
            control.attach_recorder(tap);
            (Some(writer), Some(notes))
        }
        None => (None, None),
    };
    let server_stop = Arc::new(AtomicBool::new(false));
    let server = if args.goal_server {
        let (loop_side, server_side) = goal_port::port(cfg.robots.len());
        control.attach_goal_port(loop_side);
        let mut server = GoalServer::new(Arc::new(cfg.clone()), server_side)
            .with_context(|| format!("starting the MAVLink goal server on {}", cfg.goal_server.url))?;
        if let Some(notes) = notes {
            server.record_notes(notes);
        }
        tracing::info!(addr = ?server.local_addr(), system_id = cfg.goal_server.system_id, "MAVLink goal server listening");
        Some(server.spawn(Arc::clone(&server_stop)))
    } else {
        None
    };
    let hal_where = match (&hal_process, args.no_hal) {
        (Some(p), _) => format!("own process (pid {})", p.pid().unwrap_or(0)),
        (None, true) => "external".to_string(),
        (None, false) => "in process".to_string(),
    };
    systemd::ready(&format!("{} robots at {} Hz, HAL {hal_where}", cfg.robots.len(), cfg.control.rate_hz));
    let watchdog = systemd::spawn_watchdog(Arc::clone(&health));
    // Real-time settings last: the helper threads (logger, watchdog, goal server, MAVLink links)
    // are spawned already, so only this thread runs SCHED_FIFO and is pinned; memory locking
    // is process-wide.
    let rt = realtime::setup(&cfg.control.realtime);
    tracing::info!(
        fleet = cfg.fleet_name.as_str(),
        robots = cfg.robots.len(),
        rate_hz = cfg.control.rate_hz,
        hal = hal_where.as_str(),
        memory_locked = rt.memory_locked,
        fifo = ?rt.fifo_priority,
        cpu_latency_us = ?rt.cpu_latency.as_ref().map(|r| r.us),
        "control loop running; Ctrl-C stops"
    );
    let status_every = ((cfg.control.rate_hz / 10.0).round() as u64).max(1);
    let (mut max_compute, mut max_wakeup) = (0u64, 0u64);
    let mut arrived_at: Option<u64> = None;
    let mut result = Ok(());
    while !term.load(Ordering::Relaxed) {
        let (deadline, wake) = pacer.wait();
        if let Some(b) = bridge.as_mut()
            && let Err(e) = b.step(wake)
        {
            result = Err(anyhow::Error::new(e).context("HAL bridge"));
            break;
        }
        // With state sync: wait for the states the HAL publishes from its deadline of this
        // tick (`deadline + sync_window / 2`) on, until the window closes half a window later.
        let sync = sync_state
            .then(|| StateSync { published_after: deadline + sync_window / 2, until: deadline + sync_window });
        let ready = match sync_and_tick(&mut control, sync, wake) {
            Ok(ready) => ready,
            Err(e) => {
                result = Err(anyhow::Error::new(e).context("control tick"));
                break;
            }
        };
        let end = now_ns();
        if let Some(b) = bridge.as_mut()
            && let Err(e) = b.loan_next()
        {
            result = Err(anyhow::Error::new(e).context("HAL bridge"));
            break;
        }
        control.apply_goal_requests();
        let on_time = control.timing.record_tick(deadline, wake, ready, end, period);
        let counter = if on_time { &health.on_time_ticks } else { &health.missed_ticks };
        counter.fetch_add(1, Ordering::Relaxed);
        max_compute = max_compute.max(end - wake);
        max_wakeup = max_wakeup.max(wake.saturating_sub(deadline));
        if control.timing.ticks.is_multiple_of(status_every) {
            control.service_goal_port(end);
            let _ = control.publish_status(end, max_compute, max_wakeup);
            (max_compute, max_wakeup) = (0, 0);
            if let Some(b) = bridge.as_mut() {
                b.log_events();
            }
            if let Some(h) = hal_process.as_mut() {
                h.supervise();
            }
        }
        if control.all_arrived() {
            let at = *arrived_at.get_or_insert(end);
            if args.exit_after_arrival.is_some_and(|s| end - at >= secs_to_ns(s)) {
                tracing::info!("mission complete");
                break;
            }
        }
        if args.duration.is_some_and(|d| end.saturating_sub(pacer.start()) >= secs_to_ns(d)) {
            break;
        }
    }
    systemd::stopping();
    let modes: Vec<_> = (0..control.len()).map(|i| control.mode(i)).collect();
    let stop_at = now_ns();
    let _ = control.stop_all(stop_at);
    if let Some(b) = bridge.as_mut() {
        let _ = b.step(stop_at);
        b.stop_all();
    }
    if let Some(h) = hal_process.take() {
        // After the zero commands: the HAL stops every robot again on its way out.
        h.stop();
    }
    drop(bridge);
    finish_recording(recorder, args.record_response.as_deref());
    watchdog.stop();
    server_stop.store(true, Ordering::Relaxed);
    if let Some(s) = server
        && let Ok(stats) = s.join()
    {
        tracing::info!(?stats, "goal server stopped");
    }
    let mut summary = summary(cfg, &control, pacer.skipped());
    control.detach_recorder();
    let mut recorded = None;
    if let Some(writer) = recording {
        let (line, outcome) = crate::record::session::finish(writer, args.record.as_deref());
        summary.push_str(&line);
        recorded = outcome;
    }
    let timing = std::mem::take(&mut control.timing);
    drop(control);
    let _ = logger.join();
    result.map(|()| RunOutcome {
        timing,
        skipped: pacer.skipped(),
        loop_cpu: rt.cpu,
        fifo_priority: rt.fifo_priority,
        cpu_dma_latency_us: rt.cpu_latency.as_ref().map(|r| r.us),
        modes,
        summary,
        recording: recorded,
    })
}

/// What a state-synchronous tick waits for.
#[derive(Debug, Clone, Copy)]
struct StateSync {
    /// States published at or after this time (ns) are this tick's.
    published_after: u64,
    /// Give up waiting at this time (ns) and compute with what is in.
    until: u64,
}

/// One tick: the states (with state sync: polling until every robot's state of this tick is in,
/// or the window closed), the automata and laws, the commands. Returns when the computation
/// started.
#[inline]
fn sync_and_tick(
    control: &mut ControlLoop,
    sync: Option<StateSync>,
    wake: u64,
) -> Result<u64, formation_hal::channels::ChannelError> {
    control.begin_tick(sync.map_or(0, |s| s.published_after));
    control.poll_states()?;
    let mut ready = wake;
    if let Some(StateSync { until, .. }) = sync {
        // The loans are the costly part of publishing: take them while the states are coming.
        control.loan_commands()?;
        while control.fresh_count() < control.len() {
            // While the states are not in: a robot's step rehearsed (the tick then finds its
            // code and data cached), then the next poll, timed from right before it.
            control.rehearse_next(ready);
            std::hint::spin_loop();
            ready = now_ns();
            if ready >= until {
                break;
            }
            control.poll_states()?;
        }
    }
    control.compute_and_publish(ready)?;
    Ok(ready)
}

fn summary(cfg: &Config, control: &ControlLoop, skipped: u64) -> String {
    let t = &control.timing;
    let w = Timing::percentiles(&t.wakeup);
    let c = Timing::percentiles(&t.compute);
    let mut s = format!(
        "formationd: {} ticks at {} Hz, {} deadline misses, {} skipped; wake-up latency p50 {:.1} us p99 {:.1} us max {:.1} us; compute p50 {:.1} us p99 {:.1} us max {:.1} us",
        t.ticks, cfg.control.rate_hz, t.deadline_misses, skipped, w.p50, w.p99, w.max, c.p50, c.p99, c.max
    );
    for (i, r) in cfg.robots.iter().enumerate() {
        s.push_str(&format!("\n  {:<10} {}", r.id, control.mode(i).name()));
    }
    if control.dropped_events() > 0 {
        s.push_str(&format!("\n  ({} log events dropped)", control.dropped_events()));
    }
    s
}

/// Runs a HAL bridge for `robots` (all when empty) until a signal. With `round_trip_json`, it
/// also measures the state-to-command round trip after each step (spinning until the commands
/// come, at most until the next deadline) and writes the percentiles there at exit.
pub fn hal(
    cfg: &Config,
    robot_ids: &[String],
    duration: Option<f64>,
    round_trip_json: Option<&Path>,
    record: Option<(&Path, bool)>,
) -> Result<()> {
    let robots: Vec<usize> = if robot_ids.is_empty() {
        (0..cfg.robots.len()).collect()
    } else {
        robot_ids
            .iter()
            .map(|id| cfg.robot_index(id).with_context(|| format!("unknown robot id `{id}` (see check-config)")))
            .collect::<Result<_>>()?
    };
    let term = termination_flag()?;
    let channels = Channels::open(&cfg.fleet_name, &format!("formationd-hal-{}", std::process::id()))
        .context("opening the iceoryx2 node")?;
    let ids: Vec<&str> = robots.iter().map(|&i| cfg.robots[i].id.as_str()).collect();
    let recorder = match record {
        Some((path, append)) => Some(ResponseRecorder::create(path, robot_names(cfg), append)?),
        None => None,
    };
    let mut bridge = Bridges::open(cfg, &channels, &robots, recorder.as_ref())?;
    systemd::ready(&format!("HAL bridge for {} robots", ids.len()));
    tracing::info!(robots = ?ids, "HAL bridge running; Ctrl-C stops");
    let period = secs_to_ns(cfg.control.period());
    // The HAL paces like the loop: with `[control.realtime] spin` it spins before each deadline
    // too, so its states leave on time (a sleeping core on a virtual machine wakes ~100 us late).
    let mut pacer =
        Pacer::with_phase(period, secs_to_ns(cfg.control.hal_lead())).spinning(secs_to_ns(cfg.control.realtime.spin));
    let started = now_ns();
    let mut round_trips = round_trip_json.map(|_| RoundTrips::new(cfg.robots.len()));
    while !term.load(Ordering::Relaxed) {
        let (_, wake) = pacer.wait();
        bridge.step(wake).context("HAL bridge")?;
        if let Some(r) = round_trips.as_mut() {
            r.wait_for_answers(&mut bridge.ports, wake, pacer.next_deadline()).context("HAL bridge")?;
        }
        bridge.loan_next().context("HAL bridge")?;
        bridge.log_events();
        if duration.is_some_and(|d| wake - started >= secs_to_ns(d)) {
            break;
        }
    }
    systemd::stopping();
    bridge.stop_all();
    tracing::info!("HAL bridge stopped; robots commanded to zero");
    drop(bridge);
    finish_recording(recorder, record.map(|r| r.0));
    if let (Some(path), Some(r)) = (round_trip_json, round_trips) {
        std::fs::write(path, serde_json::to_string_pretty(&r.report())? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The fleet's robot ids, in configuration order (the recording's robot column).
fn robot_names(cfg: &Config) -> Vec<String> {
    cfg.robots.iter().map(|r| r.id.clone()).collect()
}

/// Closes a set-point / response log (after its backends are gone) and says how it went.
fn finish_recording(recorder: Option<ResponseRecorder>, path: Option<&Path>) {
    let (Some(r), Some(path)) = (recorder, path) else { return };
    match r.finish() {
        Ok(s) if s.dropped > 0 => tracing::warn!(
            path = %path.display(), rows = s.rows, dropped = s.dropped,
            "set-point / response log written, but rows were dropped (the writer fell behind)"
        ),
        Ok(s) => tracing::info!(path = %path.display(), rows = s.rows, "set-point / response log written"),
        Err(e) => tracing::error!(error = %e, "the set-point / response log is incomplete"),
    }
}
