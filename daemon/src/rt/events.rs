//! Events from the real-time loop, passed through a wait-free ring buffer to a logger thread,
//! so the loop never formats, allocates or blocks to log.

use formation_control::ControlError;
use formation_control::automaton::Mode;

/// Something that happened in a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEvent {
    /// A robot changed mode.
    Transition {
        /// Monotonic time, ns.
        t_ns: u64,
        /// Robot index.
        robot: usize,
        /// Mode before.
        from: Mode,
        /// Mode after.
        to: Mode,
        /// The invalid input that caused a FAILSAFE, if that was the cause.
        fault: Option<ControlError>,
    },
    /// A leader reached its last goal.
    Arrived {
        /// Monotonic time, ns.
        t_ns: u64,
        /// Robot index.
        robot: usize,
    },
    /// A leader made no progress toward its sub-goal for the stall time: the goal server
    /// replans from where it stands, or blocks it.
    Stalled {
        /// Monotonic time, ns.
        t_ns: u64,
        /// Robot index.
        robot: usize,
    },
}

/// Capacity of the event ring.
pub const RING: usize = 4096;

/// Creates the ring: the loop keeps the producer, the logger thread the consumer.
pub fn ring() -> (rtrb::Producer<LoopEvent>, rtrb::Consumer<LoopEvent>) {
    rtrb::RingBuffer::new(RING)
}

/// Logs events until the producer is dropped. `ids` names the robots.
pub fn spawn_logger(mut rx: rtrb::Consumer<LoopEvent>, ids: Vec<String>) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("formationd-log".into())
        .spawn(move || {
            loop {
                while let Ok(e) = rx.pop() {
                    log(&e, &ids);
                }
                if rx.is_abandoned() {
                    while let Ok(e) = rx.pop() {
                        log(&e, &ids);
                    }
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        })
        .expect("spawning the logger thread")
}

fn log(e: &LoopEvent, ids: &[String]) {
    match *e {
        LoopEvent::Transition { robot, from, to, fault, .. } => {
            let id = ids.get(robot).map_or("?", |s| s.as_str());
            match (to, fault) {
                (Mode::Failsafe, Some(f)) => tracing::warn!(robot = id, from = from.name(), "FAILSAFE: {f}"),
                (Mode::Failsafe, None) => {
                    tracing::warn!(robot = id, from = from.name(), "FAILSAFE: stale or unhealthy data, stopping")
                }
                (Mode::Blocked, _) => {
                    tracing::warn!(robot = id, from = from.name(), "BLOCKED: holding until a new mission")
                }
                _ => tracing::info!(robot = id, "{} -> {}", from.name(), to.name()),
            }
        }
        LoopEvent::Arrived { robot, .. } => {
            tracing::info!(robot = ids.get(robot).map_or("?", |s| s.as_str()), "reached the last goal");
        }
        LoopEvent::Stalled { robot, .. } => {
            tracing::warn!(
                robot = ids.get(robot).map_or("?", |s| s.as_str()),
                "no progress toward the sub-goal for the stall time ([control.nav] stall_time)"
            );
        }
    }
}
