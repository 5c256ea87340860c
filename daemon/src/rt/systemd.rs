//! systemd integration (Type=notify): READY=1 once the channels are up, WATCHDOG=1 from a
//! helper thread only while the loop keeps finishing ticks on time, STATUS= with a mode
//! summary, STOPPING=1 on shutdown. Outside systemd (no NOTIFY_SOCKET) every call is a no-op.
//!
//! `sd_notify` formats and opens a socket per call, so nothing here runs in the loop itself:
//! the loop only bumps atomics that the helper thread reads.

use formation_control::automaton::Mode;
use sd_notify::NotifyState;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Counters the loop publishes for the watchdog and STATUS.
#[derive(Debug)]
pub struct LoopHealth {
    /// Ticks that finished on time.
    pub on_time_ticks: AtomicU64,
    /// Ticks that missed their deadline.
    pub missed_ticks: AtomicU64,
    /// Mode of each robot (as u8).
    pub modes: Vec<AtomicU8>,
    /// Set when the daemon shuts down.
    pub stopping: AtomicBool,
}

impl LoopHealth {
    /// Counters for `robots` robots.
    pub fn new(robots: usize) -> Arc<Self> {
        Arc::new(Self {
            on_time_ticks: AtomicU64::new(0),
            missed_ticks: AtomicU64::new(0),
            modes: (0..robots).map(|_| AtomicU8::new(0)).collect(),
            stopping: AtomicBool::new(false),
        })
    }

    /// A one-line summary such as `4 robots: NAV 1, FORMATION 3; 0 missed ticks`.
    pub fn summary(&self) -> String {
        let mut counts = [0usize; Mode::ALL.len()];
        for m in &self.modes {
            counts[m.load(Ordering::Relaxed) as usize % counts.len()] += 1;
        }
        let parts: Vec<String> =
            Mode::ALL.iter().zip(counts).filter(|(_, c)| *c > 0).map(|(m, c)| format!("{} {c}", m.name())).collect();
        format!(
            "{} robots: {}; {} missed ticks",
            self.modes.len(),
            parts.join(", "),
            self.missed_ticks.load(Ordering::Relaxed)
        )
    }
}

/// Sends READY=1 with a first STATUS.
pub fn ready(status: &str) {
    if let Err(e) = sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(status)]) {
        tracing::warn!("sd_notify READY failed: {e}");
    }
}

/// Sends STOPPING=1.
pub fn stopping() {
    let _ = sd_notify::notify(&[NotifyState::Stopping, NotifyState::Status("stopping: sending zero commands")]);
}

/// Starts the watchdog/STATUS thread. With `WatchdogSec` set it pings at half the interval,
/// and only if the loop finished at least one tick on time since the previous ping; STATUS is
/// refreshed every second either way.
pub fn spawn_watchdog(health: Arc<LoopHealth>) -> Watchdog {
    let interval = sd_notify::watchdog_enabled().map(|d| d / 2);
    let watched = Arc::clone(&health);
    let thread = std::thread::Builder::new()
        .name("formationd-watchdog".into())
        .spawn(move || {
            let step = interval.unwrap_or(Duration::from_secs(1)).min(Duration::from_secs(1));
            let mut last_on_time = watched.on_time_ticks.load(Ordering::Relaxed);
            let mut since_status = Duration::ZERO;
            let mut next = Instant::now() + step;
            while !watched.stopping.load(Ordering::Relaxed) {
                // Parked, not asleep: the loop unparks this thread when it stops, so shutting
                // down does not wait out the step.
                let now = Instant::now();
                if now < next {
                    std::thread::park_timeout(next - now);
                    continue;
                }
                // One ping per step, not a burst to catch up after the thread was held up.
                next = (next + step).max(now + step / 2);
                let on_time = watched.on_time_ticks.load(Ordering::Relaxed);
                let progressed = on_time > last_on_time;
                last_on_time = on_time;
                since_status += step;
                let mut states = Vec::with_capacity(2);
                if interval.is_some() && progressed {
                    states.push(NotifyState::Watchdog);
                }
                let summary;
                if since_status >= Duration::from_secs(1) {
                    since_status = Duration::ZERO;
                    summary = watched.summary();
                    states.push(NotifyState::Status(&summary));
                }
                if !states.is_empty() {
                    let _ = sd_notify::notify(&states);
                }
            }
        })
        .expect("spawning the watchdog thread");
    Watchdog { health, thread }
}

/// The watchdog/STATUS thread of [`spawn_watchdog`].
pub struct Watchdog {
    health: Arc<LoopHealth>,
    thread: std::thread::JoinHandle<()>,
}

impl Watchdog {
    /// Stops the pings (the daemon shuts down) and waits for the thread, which wakes at once.
    pub fn stop(self) {
        self.health.stopping.store(true, Ordering::Relaxed);
        self.thread.thread().unpark();
        let _ = self.thread.join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_stops_without_waiting_out_its_step() {
        let watchdog = spawn_watchdog(LoopHealth::new(1));
        std::thread::sleep(Duration::from_millis(20));
        let t = Instant::now();
        watchdog.stop();
        // Without WatchdogSec the step is 1 s: a thread that slept it out would take ~980 ms.
        assert!(t.elapsed() < Duration::from_millis(500), "stopping took {:?}", t.elapsed());
    }
}
