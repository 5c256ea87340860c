//! Timing statistics of a fixed-rate loop, in preallocated HDR histograms (recording never
//! allocates: values beyond the range saturate).

use hdrhistogram::Histogram;
use serde::Serialize;

/// Highest value a histogram holds, ns (10 s).
const MAX_NS: u64 = 10_000_000_000;

/// An empty histogram of nanoseconds with the bounds and precision of every timing histogram.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds")
}

/// Percentiles of one histogram, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value.
    pub max: f64,
}

/// Wake-up latency, period jitter, compute time and state-to-command latency of a loop.
pub struct Timing {
    /// Actual wake-up minus the deadline, ns.
    pub wakeup: Histogram<u64>,
    /// |actual period - nominal period|, ns.
    pub jitter: Histogram<u64>,
    /// Start of the computation (wake-up, or the states' arrival with state sync) to commands
    /// published, ns.
    pub compute: Histogram<u64>,
    /// Wake-up to the start of the computation: the wait for the states with state sync, ns.
    pub sync_wait: Histogram<u64>,
    /// HAL publish of a state to publish of the command computed from it, ns.
    pub state_to_command: Histogram<u64>,
    /// Ticks that finished after the next deadline.
    pub deadline_misses: u64,
    /// Ticks run.
    pub ticks: u64,
    last_wake: Option<u64>,
}

impl std::fmt::Debug for Timing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Timing").field("ticks", &self.ticks).field("deadline_misses", &self.deadline_misses).finish()
    }
}

impl Default for Timing {
    fn default() -> Self {
        Self::new()
    }
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

impl Timing {
    /// Empty statistics.
    pub fn new() -> Self {
        Self {
            wakeup: histogram(),
            jitter: histogram(),
            compute: histogram(),
            sync_wait: histogram(),
            state_to_command: histogram(),
            deadline_misses: 0,
            ticks: 0,
            last_wake: None,
        }
    }

    /// Records one tick: it was due at `deadline`, woke at `wake`, started computing at `ready`
    /// and finished at `end` (ns); `period` is the nominal period. Returns true when the tick
    /// was on time.
    #[inline]
    pub fn record_tick(&mut self, deadline: u64, wake: u64, ready: u64, end: u64, period: u64) -> bool {
        self.ticks += 1;
        self.wakeup.saturating_record(wake.saturating_sub(deadline).max(1));
        if let Some(last) = self.last_wake {
            self.jitter.saturating_record(wake.saturating_sub(last).abs_diff(period).max(1));
        }
        self.last_wake = Some(wake);
        self.sync_wait.saturating_record(ready.saturating_sub(wake).max(1));
        self.compute.saturating_record(end.saturating_sub(ready).max(1));
        let late = end > deadline + period;
        self.deadline_misses += late as u64;
        !late
    }

    /// Records `count` robots' state-to-command latency of `ns` each.
    #[inline]
    pub fn record_state_to_command(&mut self, ns: u64, count: u64) {
        self.state_to_command.saturating_record_n(ns.max(1), count);
    }

    /// Records the state-to-command latency `sent_ns - publish_ns[i]` of every robot `i` with
    /// `fresh[i]`. Robots whose states came in one sample share a latency: one record per run
    /// of equal ones (a 1024-robot fleet sample costs one record, not 1024).
    pub fn record_states_to_command(&mut self, sent_ns: u64, publish_ns: &[u64], fresh: &[bool]) {
        let mut run: Option<(u64, u64)> = None;
        for (&p, _) in publish_ns.iter().zip(fresh).filter(|(_, f)| **f) {
            let ns = sent_ns.saturating_sub(p);
            run = match run {
                Some((v, n)) if v == ns => Some((v, n + 1)),
                Some((v, n)) => {
                    self.record_state_to_command(v, n);
                    Some((ns, 1))
                }
                None => Some((ns, 1)),
            };
        }
        if let Some((v, n)) = run {
            self.record_state_to_command(v, n);
        }
    }

    /// Percentiles of a histogram in microseconds.
    pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
        Percentiles { p50: us(h, 0.5), p99: us(h, 0.99), p999: us(h, 0.999), max: h.max() as f64 / 1e3 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_misses_and_jitter() {
        let mut t = Timing::new();
        let p = 1_000_000;
        assert!(t.record_tick(0, 10_000, 10_000, 200_000, p));
        assert!(t.record_tick(p, p + 50_000, p + 60_000, p + 100_000, p));
        assert!(!t.record_tick(2 * p, 2 * p + 10_000, 2 * p + 10_000, 3 * p + 1, p));
        assert_eq!((t.ticks, t.deadline_misses), (3, 1));
        assert_eq!(t.jitter.len(), 2);
        let w = Timing::percentiles(&t.wakeup);
        assert!(w.p50 <= w.p99 && w.p99 <= w.max && (w.max - 50.0).abs() < 0.1, "{w:?}");
        // Compute starts when the states are in; the wait for them is its own histogram.
        assert!((Timing::percentiles(&t.sync_wait).max - 10.0).abs() < 0.1);
        assert!((Timing::percentiles(&t.compute).max - 990.0).abs() < 1.0);
    }

    #[test]
    fn state_to_command_counts_every_fresh_robot_once() {
        let mut t = Timing::new();
        // Robots 0, 1, 3 and 4 share a sample (published at 1000 ns); robot 2 is not fresh;
        // robot 5 came in another sample.
        let publish = [1_000, 1_000, 0, 1_000, 1_000, 7_000];
        let fresh = [true, true, false, true, true, true];
        t.record_states_to_command(11_000, &publish, &fresh);
        let h = &t.state_to_command;
        assert_eq!(h.len(), 5);
        assert_eq!(h.count_at(10_000), 4);
        assert_eq!(h.count_at(4_000), 1);
        t.record_states_to_command(11_000, &publish, &[false; 6]);
        assert_eq!(t.state_to_command.len(), 5);
    }
}
