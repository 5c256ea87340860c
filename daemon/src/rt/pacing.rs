//! Fixed-rate pacing on absolute deadlines: tick k is due at `start + k * period`. A late tick
//! does not shift the schedule; ticks more than one period behind are skipped and counted.

use formation_hal::clock::{now_ns, sleep_until_ns};

/// The deadline schedule of a fixed-rate loop.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    start: u64,
    period: u64,
    next: u64,
    skipped: u64,
}

impl Pacer {
    /// A schedule with period `period_ns` starting one period from now.
    pub fn new(period_ns: u64) -> Self {
        let start = now_ns() + period_ns;
        Self { start, period: period_ns, next: start, skipped: 0 }
    }

    /// The period, ns.
    pub fn period(&self) -> u64 {
        self.period
    }

    /// The start of the schedule, ns.
    pub fn start(&self) -> u64 {
        self.start
    }

    /// Ticks skipped because the loop fell more than a period behind.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Sleeps until the next deadline and returns (deadline, wake-up time).
    #[inline]
    pub fn wait(&mut self) -> (u64, u64) {
        let deadline = self.next;
        sleep_until_ns(deadline);
        let wake = now_ns();
        self.next += self.period;
        if wake > self.next {
            let behind = (wake - self.next) / self.period + 1;
            self.skipped += behind;
            self.next += behind * self.period;
        }
        (deadline, wake)
    }
}
