//! `formationd ping`: a bare iceoryx2 ping between two processes (the reference for the
//! state-to-command latency in BENCHMARKS.md). The parent publishes a `StateMsg` stamped with
//! the monotonic clock; a child process busy-polls for it and publishes it back at once; the
//! parent busy-polls for the echo, then waits 200 us (sleeping, or with `--spin` spinning) before
//! the next. One-way latency is half the round trip.
//!
//! The echo also measures the relay: from the parent's stamp to the return of its own send of
//! the echo. That is one hop plus one send, what a control loop that computed nothing would
//! score as state-to-command latency, and so that measure's floor.
//!
//! Both sides loan their next sample ahead, as the HAL and the control loop do, so that the
//! reference is the channel's write, send and receive, not its loan.

use crate::rt::timing::{Percentiles, Timing, histogram};
use anyhow::{Context, Result, bail};
use formation_hal::channels::Channels;
use formation_hal::clock::now_ns;
use formation_hal::wire::StateMsg;
use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The sequence number of the message that ends the echo.
const STOP_SEQ: u64 = u64::MAX;
/// The first echoes are left out while the connection settles.
const SETTLE: u64 = 100;

fn names(tag: &str) -> (String, String) {
    (format!("ping{tag}-a"), format!("ping{tag}-b"))
}

/// The echo side: returns every sample on `b` that arrives on `a`, for at most `seconds` or
/// until the stop message, then prints the relay's percentiles as JSON.
pub fn echo(tag: &str, seconds: f64) -> Result<()> {
    let (a, b) = names(tag);
    let ch = Channels::open(&format!("ping{tag}"), &format!("ping-echo-{}", std::process::id()))?;
    let sub = ch.state_subscriber(&a)?;
    let publisher = ch.state_publisher(&b)?;
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut relay = histogram();
    let mut next = publisher.loan()?;
    while Instant::now() < end {
        if let Some(m) = sub.newest()? {
            if m.seq == STOP_SEQ {
                break;
            }
            next.send(m)?;
            let relayed = now_ns();
            if m.seq > SETTLE {
                relay.saturating_record(relayed.saturating_sub(m.publish_ns).max(1));
            }
            next = publisher.loan()?;
        }
        std::hint::spin_loop();
    }
    println!("{}", serde_json::to_string(&Timing::percentiles(&relay))?);
    Ok(())
}

/// The ping's result, in microseconds.
#[derive(Debug, serde::Serialize)]
pub struct PingReport {
    /// Half the round trip.
    pub one_way_latency_us: Percentiles,
    /// Sent to echo received.
    pub round_trip_us: Percentiles,
    /// Sent to the echo's send returned (one hop plus one send), measured by the echo.
    pub relay_us: Percentiles,
}

/// Runs `samples` round trips, 200 us apart (spent spinning with `spin`, else sleeping).
pub fn ping(samples: usize, spin: bool) -> Result<PingReport> {
    let tag = format!("{}", std::process::id());
    let exe = std::env::current_exe()?;
    let mut child = EchoProcess(
        Command::new(exe)
            .args(["ping-echo", "--tag", &tag, "--seconds", "120"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("starting the echo process")?,
    );
    let (a, b) = names(&tag);
    let ch = Channels::open(&format!("ping{tag}"), &format!("ping-{tag}"))?;
    let publisher = ch.state_publisher(&a)?;
    let sub = ch.state_subscriber(&b)?;
    let mut timing = Timing::new();
    let mut round_trip = crate::rt::timing::histogram();
    let t0 = Instant::now();
    let mut seq = 0u64;
    let mut done = 0;
    let mut next = None;
    while done < samples {
        if t0.elapsed() > Duration::from_secs(60) {
            bail!("ping: only {done} of {samples} echoes within 60 s");
        }
        seq += 1;
        let loan = match next.take() {
            Some(l) => l,
            None => publisher.loan()?,
        };
        let sent = now_ns();
        loan.send(StateMsg { seq, publish_ns: sent, ..StateMsg::default() })?;
        let wait = Instant::now();
        loop {
            if let Some(m) = sub.newest()?
                && m.seq == seq
            {
                if seq > SETTLE {
                    let rtt = now_ns() - m.publish_ns;
                    timing.record_state_to_command(rtt / 2, 1);
                    round_trip.saturating_record(rtt.max(1));
                    done += 1;
                }
                break;
            }
            if wait.elapsed() > Duration::from_millis(100) {
                break;
            }
            std::hint::spin_loop();
        }
        // The next ping's sample, loaned before the pause (as the HAL loans after its step).
        next = Some(publisher.loan()?);
        if spin {
            let until = Instant::now() + Duration::from_micros(200);
            while Instant::now() < until {
                std::hint::spin_loop();
            }
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let relay_us = stop_echo(&mut child.0, |seq| {
        let loan = publisher.loan()?;
        loan.send(StateMsg { seq, ..StateMsg::default() })?;
        Ok(())
    })?;
    Ok(PingReport {
        one_way_latency_us: Timing::percentiles(&timing.state_to_command),
        round_trip_us: Timing::percentiles(&round_trip),
        relay_us,
    })
}

/// The echo child, killed if the ping ends early (an error), so it never spins on.
struct EchoProcess(Child);

impl Drop for EchoProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Sends the stop message (`send(STOP_SEQ)`, repeated until the echo exits, at most 5 s) and
/// reads the relay's percentiles the echo prints.
fn stop_echo(child: &mut Child, mut send: impl FnMut(u64) -> Result<()>) -> Result<Percentiles> {
    let t0 = Instant::now();
    let exited = loop {
        send(STOP_SEQ)?;
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if t0.elapsed() > Duration::from_secs(5) {
            bail!("the echo process did not stop within 5 s");
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let mut out = String::new();
    if let Some(mut stdout) = child.stdout.take() {
        stdout.read_to_string(&mut out).context("reading the echo's report")?;
    }
    if !exited.success() {
        bail!("the echo process failed: {exited}");
    }
    serde_json::from_str(out.trim()).with_context(|| format!("the echo's report `{}`", out.trim()))
}
