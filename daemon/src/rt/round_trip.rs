//! The HAL side's measurement of the state-to-command round trip (`formationd hal
//! --round-trip-json`): from a state's publication to the arrival of the command computed from
//! it, through both channels. `jitter` reports it next to the bare ping's round trip.

use super::timing::{Percentiles, Timing, histogram};
use formation_hal::channels::ChannelError;
use formation_hal::clock::now_ns;
use formation_hal::ports::HalPorts;
use hdrhistogram::Histogram;
use serde::Serialize;

/// Round trips measured so far.
pub struct RoundTrips {
    robots: usize,
    waiting: Vec<usize>,
    histogram: Histogram<u64>,
    unanswered: u64,
    /// States unanswered since the last answer: counted once another answer comes (the loop
    /// was running), dropped at the end (the HAL outlived the loop).
    unanswered_since_answer: u64,
    answered_once: bool,
}

/// What `formationd hal --round-trip-json` writes.
#[derive(Debug, Serialize)]
pub struct RoundTripReport {
    /// State published (HAL) to the command computed from it received (HAL), per robot.
    pub round_trip_us: Percentiles,
    /// Round trips measured.
    pub samples: u64,
    /// States whose command had not come when the next tick was due, counted from the loop's
    /// first answer to its last (the HAL's ticks before the loop starts or after it stops do
    /// not count).
    pub unanswered: u64,
}

impl RoundTrips {
    /// A measurement for a fleet of `robots`.
    pub fn new(robots: usize) -> Self {
        Self {
            robots,
            waiting: Vec::with_capacity(robots),
            histogram: histogram(),
            unanswered: 0,
            unanswered_since_answer: 0,
            answered_once: false,
        }
    }

    /// After a bridge step that began at `step_ns`: spins on the command channel until every
    /// robot whose state the step published has the command computed from it, or until
    /// `until_ns`, and records each round trip. The commands stay pending for the next step.
    pub fn wait_for_answers(&mut self, ports: &mut HalPorts, step_ns: u64, until_ns: u64) -> Result<(), ChannelError> {
        self.waiting.clear();
        self.waiting.extend((0..self.robots).filter(|&s| ports.published_ns(s) >= step_ns));
        let published = self.waiting.len();
        while !self.waiting.is_empty() {
            ports.receive_commands()?;
            let now = now_ns();
            let histogram = &mut self.histogram;
            self.waiting.retain(|&s| {
                let answered = ports.answered(s);
                if answered {
                    histogram.saturating_record(now.saturating_sub(ports.published_ns(s)).max(1));
                }
                !answered
            });
            if now >= until_ns {
                break;
            }
            std::hint::spin_loop();
        }
        self.count_unanswered(published - self.waiting.len(), self.waiting.len());
        Ok(())
    }

    /// Books one step's `answered` and `unanswered` states: unanswered ones count only between
    /// two answers, so the HAL's ticks before the loop starts and after it stops do not.
    fn count_unanswered(&mut self, answered: usize, unanswered: usize) {
        if answered > 0 {
            if self.answered_once {
                self.unanswered += self.unanswered_since_answer;
            }
            self.answered_once = true;
            self.unanswered_since_answer = 0;
            self.unanswered += unanswered as u64;
        } else {
            self.unanswered_since_answer += unanswered as u64;
        }
    }

    /// The percentiles so far.
    pub fn report(&self) -> RoundTripReport {
        RoundTripReport {
            round_trip_us: Timing::percentiles(&self.histogram),
            samples: self.histogram.len(),
            unanswered: self.unanswered,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unanswered_states_count_only_while_the_loop_answers() {
        let mut r = RoundTrips::new(2);
        // Before the loop's first answer: not counted.
        r.count_unanswered(0, 2);
        r.count_unanswered(0, 2);
        // The loop answers one of two, misses a whole step, answers again: 1 + 2 counted.
        r.count_unanswered(1, 1);
        r.count_unanswered(0, 2);
        r.count_unanswered(2, 0);
        // After its last answer (it stopped): not counted.
        r.count_unanswered(0, 2);
        r.count_unanswered(0, 2);
        assert_eq!(r.report().unanswered, 3);
    }
}
