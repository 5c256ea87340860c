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
}

/// What `formationd hal --round-trip-json` writes.
#[derive(Debug, Serialize)]
pub struct RoundTripReport {
    /// State published (HAL) to the command computed from it received (HAL), per robot.
    pub round_trip_us: Percentiles,
    /// Round trips measured.
    pub samples: u64,
    /// States whose command had not come when the next tick was due.
    pub unanswered: u64,
}

impl RoundTrips {
    /// A measurement for a fleet of `robots`.
    pub fn new(robots: usize) -> Self {
        Self { robots, waiting: Vec::with_capacity(robots), histogram: histogram(), unanswered: 0 }
    }

    /// After a bridge step that began at `step_ns`: spins on the command channel until every
    /// robot whose state the step published has the command computed from it, or until
    /// `until_ns`, and records each round trip. The commands stay pending for the next step.
    pub fn wait_for_answers(&mut self, ports: &mut HalPorts, step_ns: u64, until_ns: u64) -> Result<(), ChannelError> {
        self.waiting.clear();
        self.waiting.extend((0..self.robots).filter(|&s| ports.published_ns(s) >= step_ns));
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
                self.unanswered += self.waiting.len() as u64;
                break;
            }
            std::hint::spin_loop();
        }
        Ok(())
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
