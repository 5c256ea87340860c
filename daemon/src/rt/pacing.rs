//! Fixed-rate pacing on absolute deadlines: tick k is due at `start + k * period`. A late tick
//! does not shift the schedule; ticks more than one period behind are skipped and counted.

use formation_hal::clock::{now_ns, sleep_then_spin_until_ns};

/// The deadline schedule of a fixed-rate loop.
#[derive(Debug, Clone, Copy)]
pub struct Pacer {
    start: u64,
    period: u64,
    next: u64,
    skipped: u64,
    spin: u64,
}

impl Pacer {
    /// A schedule with period `period_ns` whose deadlines are multiples of the period on the
    /// monotonic clock (so processes with the same rate tick in phase), the first at least one
    /// period from now.
    pub fn new(period_ns: u64) -> Self {
        Self::with_phase(period_ns, 0)
    }

    /// Like [`Pacer::new`], with every deadline `lead_ns` earlier. The HAL runs a quarter
    /// period ahead of the control loop, so the loop reads states that are a quarter period old
    /// instead of up to a whole period.
    pub fn with_phase(period_ns: u64, lead_ns: u64) -> Self {
        let period = period_ns.max(1);
        let lead = lead_ns % period;
        let start = (now_ns() / period + 2) * period - lead;
        Self { start, period, next: start, skipped: 0, spin: 0 }
    }

    /// The same schedule, spinning the last `spin_ns` before each deadline instead of sleeping.
    pub fn spinning(self, spin_ns: u64) -> Self {
        Self { spin: spin_ns, ..self }
    }

    /// The period, ns.
    pub fn period(&self) -> u64 {
        self.period
    }

    /// The start of the schedule, ns.
    pub fn start(&self) -> u64 {
        self.start
    }

    /// The deadline the next [`Pacer::wait`] sleeps until, ns.
    pub fn next_deadline(&self) -> u64 {
        self.next
    }

    /// Ticks skipped because the loop fell more than a period behind.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Sleeps until the next deadline and returns (deadline, wake-up time).
    #[inline]
    pub fn wait(&mut self) -> (u64, u64) {
        let deadline = self.next;
        sleep_then_spin_until_ns(deadline, self.spin);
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
