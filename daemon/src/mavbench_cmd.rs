//! `formationd mavlink-bench`: N simulated ArduPilot Rovers, each on its own UDP link, at a
//! telemetry rate, driven by the MAVLink backend from a fixed-rate loop. Reports the messages
//! received and lost (gaps in each rover's MAVLink sequence numbers) and the loop's timing.

use crate::rt::pacing::Pacer;
use crate::rt::timing::{Percentiles, Timing};
use anyhow::{Context, Result, bail};
use formation_config::MavlinkHalConfig;
use formation_control::kinematics::{Pose, Twist};
use formation_control::params::RobotParams;
use formation_hal::backend::{Backend, Health, WheelCommand};
use formation_hal::clock::{now_ns, secs_to_ns};
use formation_hal::mavlink::{LinkOptions, MavlinkBackend, RoverSpec};
use formation_sim::mavlink_rover::{SimRoverOptions, SimRoverThread};
use serde::Serialize;
use std::net::UdpSocket;

/// The report.
#[derive(Debug, Serialize)]
pub struct MavBenchReport {
    /// Rovers.
    pub rovers: usize,
    /// Requested telemetry rate (LOCAL_POSITION_NED and ATTITUDE each), Hz.
    pub telemetry_hz: f64,
    /// Loop rate, Hz.
    pub loop_hz: f64,
    /// Measured seconds (after every rover was ready).
    pub duration_s: f64,
    /// Messages received from all rovers in that time.
    pub received: u64,
    /// Messages lost (sequence gaps) in that time.
    pub lost: u64,
    /// Fewest messages per second from one rover.
    pub min_rate_hz: f64,
    /// Loop ticks and deadline misses.
    pub ticks: u64,
    /// Ticks that finished after the next deadline.
    pub deadline_misses: u64,
    /// Compute time of a loop tick (poll, take states, write commands).
    pub compute_us: Percentiles,
}

/// Runs the benchmark.
pub fn run(rovers: usize, telemetry_hz: f64, loop_hz: f64, duration: f64) -> Result<MavBenchReport> {
    let rate_ok = telemetry_hz > 0.0 && telemetry_hz <= 200.0;
    if rovers == 0 || rovers > 64 || !rate_ok || duration.is_nan() || duration <= 0.0 {
        bail!("--rovers 1..=64, --rate (0, 200] Hz and --duration > 0 please");
    }
    let params = RobotParams::default();
    let mut sims = Vec::new();
    let mut specs = Vec::new();
    for k in 0..rovers {
        let port = UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
        let sysid = (k + 1) as u8;
        let start = Pose::new(2.0 * k as f64, 0.0, 0.0);
        let mut o = SimRoverOptions::new(format!("udpin:127.0.0.1:{port}"), sysid, start, params);
        o.rate_cap_hz = telemetry_hz;
        o.ekf_ready_after_s = 0.2;
        sims.push(SimRoverThread::spawn(vec![o]).context("starting a simulated rover")?);
        let mut link = MavlinkHalConfig::new(format!("udpout:127.0.0.1:{port}"), sysid);
        link.hold_on_stop = false;
        link.telemetry_rate_hz = telemetry_hz;
        specs.push(RoverSpec::new(format!("r{k}"), link, params, 3.0));
    }
    let options = LinkOptions::with_system_id(245);
    let mut backend = MavlinkBackend::new(specs, None, options).context("starting the MAVLink backend")?;
    let period = secs_to_ns(1.0 / loop_hz);
    let mut pacer = Pacer::new(period);
    // Wait until every rover is ready (GUIDED, armed, streaming).
    let t0 = now_ns();
    while (0..rovers).any(|i| backend.health(i) != Health::Ok) {
        let (_, wake) = pacer.wait();
        let _ = backend.poll(wake);
        if wake - t0 > secs_to_ns(30.0) {
            bail!("not every rover became ready within 30 s");
        }
    }
    let base: Vec<(u64, u64)> = (0..rovers).map(|i| backend.message_counts(i).unwrap_or_default()).collect();
    let mut timing = Timing::new();
    let start = now_ns();
    let cmd = WheelCommand { twist: Twist::new(0.2, 0.1), ..WheelCommand::default() };
    loop {
        let (deadline, wake) = pacer.wait();
        let _ = backend.poll(wake);
        for i in 0..rovers {
            let _ = backend.take_state(i);
            let _ = backend.write_command(i, &cmd);
        }
        let end = now_ns();
        timing.record_tick(deadline, wake, wake, end, period);
        if end - start >= secs_to_ns(duration) {
            break;
        }
    }
    let elapsed = (now_ns() - start) as f64 * 1e-9;
    let counts: Vec<(u64, u64)> = (0..rovers)
        .map(|i| {
            let (r, l) = backend.message_counts(i).unwrap_or_default();
            (r - base[i].0, l - base[i].1)
        })
        .collect();
    for i in 0..rovers {
        let _ = backend.stop(i);
    }
    drop(backend);
    for s in sims {
        let _ = s.stop();
    }
    Ok(MavBenchReport {
        rovers,
        telemetry_hz,
        loop_hz,
        duration_s: elapsed,
        received: counts.iter().map(|c| c.0).sum(),
        lost: counts.iter().map(|c| c.1).sum(),
        min_rate_hz: counts.iter().map(|c| c.0 as f64 / elapsed).fold(f64::INFINITY, f64::min),
        ticks: timing.ticks,
        deadline_misses: timing.deadline_misses,
        compute_us: Timing::percentiles(&timing.compute),
    })
}
