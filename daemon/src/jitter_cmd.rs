//! `formationd jitter`: the control loop and the simulated HAL in separate processes, talking
//! through the channels, with the loop's timing reported as JSON and an SVG histogram.

use crate::rt::timing::{Percentiles, Timing};
use crate::run_cmd::{RunArgs, run};
use anyhow::{Context, Result, bail};
use formation_config::{ChannelLayout, LoopSync};
use formation_hal::channels::{ChannelError, Channels, SliceSubscriber, Subscriber};
use formation_hal::wire::StateMsg;
use plotters::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The report `jitter` prints and writes.
#[derive(Debug, Serialize)]
pub struct JitterReport {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Robots.
    pub robots: usize,
    /// `per-robot` or `fleet`.
    pub channel_layout: &'static str,
    /// `clock` or `state`.
    pub sync: &'static str,
    /// CPU the control loop was pinned to, if any.
    pub loop_cpu: Option<usize>,
    /// CPU the HAL process was pinned to, if any.
    pub hal_cpu: Option<usize>,
    /// SCHED_FIFO priority the loop ran at, if asked for and permitted.
    pub fifo_priority: Option<u8>,
    /// Seconds the loop spun before each deadline instead of sleeping.
    pub spin_s: f64,
    /// The CPU latency request the loop held, us, if asked for and permitted.
    pub cpu_dma_latency_us: Option<u32>,
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that finished after the next deadline.
    pub deadline_misses: u64,
    /// Ticks skipped because the loop fell a whole period behind.
    pub skipped_ticks: u64,
    /// How many robots were in each mode when the loop stopped (all driving unless the HAL fell
    /// behind and robots went to FAILSAFE).
    pub modes_at_end: BTreeMap<&'static str, usize>,
    /// Wake-up minus deadline.
    pub wakeup_latency_us: Percentiles,
    /// |period - nominal period|.
    pub period_jitter_us: Percentiles,
    /// Start of the computation to commands published.
    pub compute_us: Compute,
    /// Wake-up to the start of the computation (the wait for the states with state sync).
    pub sync_wait_us: Compute,
    /// HAL publish of a state to publish of the command computed from it.
    pub state_to_command_us: Compute,
    /// With state sync: HAL publish of a state to the HAL's receipt of the command computed
    /// from it (through both channels; compare with the ping's round trip). Not measured with
    /// clock sync, where it is about the HAL's lead and the HAL would spin for it.
    pub state_to_command_round_trip_us: Option<Compute>,
    /// States whose command the HAL had not received when its next tick was due, counted
    /// from the loop's first answer to its last (not the HAL's ticks before the loop started
    /// or after it stopped).
    pub round_trip_unanswered: Option<u64>,
    /// With `--record`: what the recording holds and its size.
    pub recording: Option<RecordingReport>,
}

/// The recording of a `jitter --record` run.
#[derive(Debug, Serialize)]
pub struct RecordingReport {
    /// Robot records written.
    pub records: u64,
    /// Records lost because the writer fell behind.
    pub lost: u64,
    /// MCAP messages in the file.
    pub messages: u64,
    /// Size of the file, bytes.
    pub file_bytes: u64,
    /// File size per robot-hour at this rate, MB (10^6 bytes).
    pub mb_per_robot_hour: f64,
}

/// The part of the HAL's round-trip report that `jitter` reads.
#[derive(Debug, serde::Deserialize)]
struct HalRoundTrip {
    round_trip_us: Compute,
    unanswered: u64,
}

/// Percentiles without p999 (as the report format asks).
#[derive(Debug, Serialize, serde::Deserialize)]
pub struct Compute {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest value.
    pub max: f64,
}

impl From<Percentiles> for Compute {
    fn from(p: Percentiles) -> Self {
        Self { p50: p.p50, p99: p.p99, max: p.max }
    }
}

/// A synthetic fleet for timing runs: one leader driving east and `robots - 1` l-psi followers
/// in a grid behind it, each starting in its slot, on an empty map.
pub fn synthetic_config(fleet: &str, robots: usize, rate_hz: f64, layout: ChannelLayout, sync: LoopSync) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "[fleet]\nname = \"{fleet}\"\n\n[control]\nrate_hz = {rate_hz:?}\nchannel_layout = \"{}\"\nsync = \"{}\"\n",
        layout.name(),
        sync.name()
    );
    let _ = writeln!(s, "[control.failsafe]\nstale_after = 0.25\ncommand_timeout = 0.5\n");
    let _ = writeln!(s, "[[robots]]\nid = \"r0\"\nrole = \"leader\"\nstart = [0.0, 0.0, 0.0]\n");
    for k in 1..robots {
        let (row, col) = ((k - 1) / 32, (k - 1) % 32);
        let (dx, dy) = (-1.0 - row as f64, col as f64 - 15.5);
        let l = (dx * dx + dy * dy).sqrt();
        let psi = dy.atan2(dx);
        // The follower's offset point sits on the slot; its axle centre 0.1 m behind.
        let _ = writeln!(
            s,
            "[[robots]]\nid = \"r{k}\"\nrole = \"follower\"\nleaders = [\"r0\"]\nslot = {{ l_d = {l:?}, psi_d = {psi:?} }}\nstart = [{:?}, {dy:?}, 0.0]\n",
            dx - 0.1
        );
    }
    let _ =
        writeln!(s, "[map.bounds]\nmin = [-100.0, -40.0]\nmax = [2000.0, 40.0]\n\n[mission]\ngoals = [[1990.0, 0.0]]");
    s
}

fn spawn_hal(config: &Path, round_trip_json: Option<&Path>, cpu: Option<usize>, fifo: Option<u8>) -> Result<Child> {
    use crate::rt::realtime::{pin_to_cpu, set_fifo};
    use std::os::unix::process::CommandExt as _;
    let exe = std::env::current_exe().context("locating the formationd binary")?;
    let mut command = Command::new(exe);
    command.args(["hal", "--config"]).arg(config).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::inherit());
    if let Some(p) = round_trip_json {
        command.arg("--round-trip-json").arg(p);
    }
    // SAFETY: the hook makes at most two system calls (sched_setaffinity, sched_setscheduler),
    // both async-signal-safe, and allocates nothing (an OS error is a plain code).
    unsafe {
        command.pre_exec(move || {
            if let Some(c) = cpu
                && !pin_to_cpu(c)
            {
                let beyond = c >= libc::CPU_SETSIZE as usize;
                return Err(if beyond {
                    std::io::Error::from_raw_os_error(libc::EINVAL)
                } else {
                    std::io::Error::last_os_error()
                });
            }
            // Without the rights the HAL runs SCHED_OTHER; the loop warns for both.
            if let Some(p) = fifo {
                let _ = set_fifo(p);
            }
            Ok(())
        })
    };
    command.spawn().with_context(|| match cpu {
        Some(c) => format!("starting the HAL process on CPU {c} (does the CPU exist?)"),
        None => "starting the HAL process".to_string(),
    })
}

fn stop_child(child: &mut Child) {
    // SAFETY: kill with a valid pid of our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// What `formationd jitter` measures.
#[derive(Debug, Clone)]
pub struct JitterArgs {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Robots in the synthetic fleet.
    pub robots: usize,
    /// Seconds to measure.
    pub duration: f64,
    /// Channel layout of states and commands.
    pub layout: ChannelLayout,
    /// What starts a tick's computation.
    pub sync: LoopSync,
    /// Pin the control loop to this CPU.
    pub loop_cpu: Option<usize>,
    /// Pin the HAL process to this CPU.
    pub hal_cpu: Option<usize>,
    /// Run the loop (with its memory locked) and the HAL at this SCHED_FIFO priority.
    pub fifo: Option<u8>,
    /// The loop spins this long before each deadline instead of sleeping, s.
    pub spin: f64,
    /// The loop holds a CPU latency request of this many microseconds.
    pub cpu_dma_latency_us: Option<u32>,
    /// Record every tick to this MCAP file (as `run --record`).
    pub record: Option<std::path::PathBuf>,
}

/// Watches the first robot's state, to see when the HAL publishes.
enum Probe {
    PerRobot(Subscriber<StateMsg>),
    Fleet(SliceSubscriber<StateMsg>),
}

impl Probe {
    fn open(channels: &Channels, layout: ChannelLayout, robots: usize) -> Result<Self, ChannelError> {
        Ok(match layout {
            ChannelLayout::PerRobot => Self::PerRobot(channels.state_subscriber("r0")?),
            ChannelLayout::Fleet => Self::Fleet(channels.fleet_state_subscriber(robots)?),
        })
    }

    /// True once a state of the first robot arrived.
    fn seen(&self) -> Result<bool, ChannelError> {
        Ok(match self {
            Self::PerRobot(s) => s.newest()?.is_some(),
            Self::Fleet(s) => s.newest()?.is_some_and(|s| s.payload()[0].seq > 0),
        })
    }
}

/// Runs the measurement.
pub fn jitter(args: JitterArgs, json: Option<&Path>, svg: Option<&Path>) -> Result<JitterReport> {
    let JitterArgs {
        rate_hz,
        robots,
        duration,
        layout,
        sync,
        loop_cpu,
        hal_cpu,
        fifo,
        spin,
        cpu_dma_latency_us,
        record,
    } = args;
    if !(1.0..=2000.0).contains(&rate_hz) {
        bail!("--rate must be 1 to 2000 Hz, got {rate_hz}");
    }
    if robots == 0 || robots > formation_hal::wire::MAX_STATUS_ROBOTS {
        bail!("--robots must be 1 to {}, got {robots}", formation_hal::wire::MAX_STATUS_ROBOTS);
    }
    if !(spin.is_finite() && spin >= 0.0 && spin <= 1.0 / rate_hz) {
        bail!("--spin must be between 0 and the period ({} s), got {spin}", 1.0 / rate_hz);
    }
    if !(duration > 0.0 && duration <= 3600.0) {
        bail!("--duration must be in (0, 3600] s, got {duration}");
    }
    let fleet = format!("jitter{}", std::process::id());
    let mut text = synthetic_config(&fleet, robots, rate_hz, layout, sync);
    // The HAL process reads the spin from the file; the loop's other real-time settings are
    // its own (the HAL gets its CPU and priority from `--hal-cpu` and `--fifo`).
    let _ = writeln!(text, "\n[control.realtime]\nspin = {spin:?}");
    let mut cfg = formation_config::load_str(&text, "<jitter fleet>", None).map_err(|e| anyhow::anyhow!("{e}"))?;
    cfg.control.realtime.cpu = loop_cpu;
    cfg.control.realtime.fifo_priority = fifo;
    cfg.control.realtime.lock_memory = fifo.is_some();
    cfg.control.realtime.cpu_dma_latency_us = cpu_dma_latency_us;
    let dir = std::env::temp_dir().join(format!("formationd-{fleet}"));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("fleet.toml");
    std::fs::write(&path, &text)?;
    let round_trip_path = (sync == LoopSync::State).then(|| dir.join("round_trip.json"));
    let mut child = spawn_hal(&path, round_trip_path.as_deref(), hal_cpu, fifo)?;
    // Wait until the HAL publishes, so the measurement starts with data flowing.
    let probe = Channels::open(&fleet, &format!("jitter-probe-{}", std::process::id()))?;
    let watch = Probe::open(&probe, layout, robots)?;
    let t0 = Instant::now();
    loop {
        if watch.seen()? {
            break;
        }
        if let Ok(Some(status)) = child.try_wait() {
            bail!("the HAL process exited early: {status}");
        }
        if t0.elapsed() > Duration::from_secs(20) {
            stop_child(&mut child);
            bail!("the HAL process published no state within 20 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(watch);
    drop(probe);
    let outcome = run(
        &cfg,
        RunArgs {
            no_hal: true,
            config_path: None,
            exit_after_arrival: None,
            duration: Some(duration),
            goal_server: false,
            record_response: None,
            record: record.clone(),
            foxglove: None,
        },
    );
    stop_child(&mut child);
    let round_trip = round_trip_path
        .map(|p| {
            std::fs::read_to_string(p)
                .context("the HAL process wrote no round-trip report (did it stop cleanly?)")
                .and_then(|text| {
                    serde_json::from_str::<HalRoundTrip>(&text).context("reading the HAL's round-trip report")
                })
        })
        .transpose();
    let _ = std::fs::remove_dir_all(&dir);
    let outcome = outcome?;
    let round_trip = round_trip?;
    let t = &outcome.timing;
    let report = JitterReport {
        rate_hz,
        robots,
        channel_layout: layout.name(),
        sync: sync.name(),
        loop_cpu: outcome.loop_cpu,
        hal_cpu,
        fifo_priority: outcome.fifo_priority,
        spin_s: spin,
        cpu_dma_latency_us: outcome.cpu_dma_latency_us,
        ticks: t.ticks,
        deadline_misses: t.deadline_misses,
        skipped_ticks: outcome.skipped,
        modes_at_end: outcome.modes.iter().fold(BTreeMap::new(), |mut m, mode| {
            *m.entry(mode.name()).or_default() += 1;
            m
        }),
        wakeup_latency_us: Timing::percentiles(&t.wakeup),
        period_jitter_us: Timing::percentiles(&t.jitter),
        compute_us: Timing::percentiles(&t.compute).into(),
        sync_wait_us: Timing::percentiles(&t.sync_wait).into(),
        state_to_command_us: Timing::percentiles(&t.state_to_command).into(),
        round_trip_unanswered: round_trip.as_ref().map(|r| r.unanswered),
        state_to_command_round_trip_us: round_trip.map(|r| r.round_trip_us),
        recording: outcome.recording.zip(record.as_deref()).map(|(r, path)| {
            let file_bytes = std::fs::metadata(path).map_or(0, |m| m.len());
            let robot_hours = r.records as f64 / rate_hz / 3600.0;
            RecordingReport {
                records: r.records,
                lost: r.lost,
                messages: r.messages,
                file_bytes,
                mb_per_robot_hour: if robot_hours > 0.0 { file_bytes as f64 / robot_hours / 1e6 } else { 0.0 },
            }
        }),
    };
    if let Some(p) = json {
        std::fs::write(p, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = svg {
        histogram_svg(t, &report, p)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(report)
}

fn histogram_svg(t: &Timing, r: &JitterReport, path: &Path) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let hi = (r.wakeup_latency_us.p999 * 1.5).max(10.0);
    let bins = 60usize;
    let width = hi / bins as f64;
    let mut counts = vec![0u64; bins];
    for v in t.wakeup.iter_recorded() {
        let us = v.value_iterated_to() as f64 / 1e3;
        let b = ((us / width) as usize).min(bins - 1);
        counts[b] += v.count_at_value();
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("wake-up latency, {} robots at {} Hz ({} ticks)", r.robots, r.rate_hz, r.ticks),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..hi, (0.5..top * 2.0).log_scale())?;
    chart.configure_mesh().x_desc("wake-up latency [us] (last bin: everything above)").y_desc("ticks").draw()?;
    chart.draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, c)| {
        let x0 = i as f64 * width;
        Rectangle::new([(x0, 0.5), (x0 + width * 0.9, *c as f64)], BLUE.mix(0.6).filled())
    }))?;
    for (label, v, color) in [
        ("p50", r.wakeup_latency_us.p50, GREEN),
        ("p99", r.wakeup_latency_us.p99, RED),
        ("p99.9", r.wakeup_latency_us.p999, MAGENTA),
    ] {
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(v, 0.5), (v, top * 2.0)], color.stroke_width(2))))?
            .label(format!("{label} {v:.1} us"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
