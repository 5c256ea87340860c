//! Recording the real-time loop (`formationd run --record FILE.mcap`, the live view of
//! `--foxglove ADDR`) without ever delaying a tick: the loop pushes one fixed-size
//! [`RobotRecord`] per robot per tick into a wait-free ring ([`RecordTap`]); a writer thread
//! ([`spawn_writer`]) encodes them once for the MCAP file and the live view.
//!
//! A tick's records go in whole or not at all: when the ring has no room for the whole fleet,
//! the tick is not recorded and its records are counted as lost (reported in the status and
//! at the end), the loop does not wait.

use super::encode::{Channel, Channels, LogLevel, log_message};
use super::foxglove::LiveFeed;
use super::scene::nanos;
use super::{McapRecorder, RecordError, RobotRecord};
use formation_config::Config;
use formation_control::automaton::Mode;
use formation_control::fleet::{FleetController, Observation, RobotCommand};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long the ring holds the fleet's records while the writer is busy, s.
const RING_SECONDS: f64 = 0.5;
/// Nice value of the writer thread.
const WRITER_NICE: i32 = 10;
/// How often the writer thread looks into the ring when it found it empty.
const WRITER_POLL: Duration = Duration::from_millis(5);

/// The loop's end of a recording.
pub struct RecordTap {
    ring: rtrb::Producer<RobotRecord>,
    lost: Arc<AtomicU64>,
}

/// The writer's end: the ring and what the writer counts.
pub struct RecordSink {
    ring: rtrb::Consumer<RobotRecord>,
    lost: Arc<AtomicU64>,
}

/// Capacity of the ring of a fleet of `robots` ticking at `rate_hz`: [`RING_SECONDS`] of
/// records (at least four ticks).
pub fn ring_capacity(robots: usize, rate_hz: f64) -> usize {
    let ticks = (rate_hz * RING_SECONDS).ceil().max(4.0) as usize;
    robots.max(1) * ticks
}

/// The two ends of a recording of the fleet of `cfg`.
pub fn channel(cfg: &Config) -> (RecordTap, RecordSink) {
    let (tx, rx) = rtrb::RingBuffer::new(ring_capacity(cfg.robots.len(), cfg.control.rate_hz));
    let lost = Arc::new(AtomicU64::new(0));
    let tap = RecordTap { ring: tx, lost: Arc::clone(&lost) };
    (tap, RecordSink { ring: rx, lost })
}

impl RecordTap {
    /// Records one tick at `t` (s): every robot's measured pose and velocity, its command,
    /// mode, formation error (as the controller measured it this tick), nearest sensed
    /// boundary and the safety filter's outcome. Allocation-free, wait-free.
    #[inline]
    pub fn push_tick(&mut self, t: f64, controller: &FleetController, obs: &[Observation], cmds: &[RobotCommand]) {
        let n = obs.len();
        if self.ring.slots() < n {
            self.lost.fetch_add(n as u64, Ordering::Relaxed);
            return;
        }
        let Ok(chunk) = self.ring.write_chunk_uninit(n) else {
            self.lost.fetch_add(n as u64, Ordering::Relaxed);
            return;
        };
        let records = (0..n).map(|i| {
            let o = &obs[i];
            let c = &cmds[i];
            RobotRecord {
                time: t,
                x: o.pose.x,
                y: o.pose.y,
                theta: o.pose.theta,
                v: o.twist.v,
                omega: o.twist.omega,
                cmd_v: c.drive.twist.v,
                cmd_omega: c.drive.twist.omega,
                wheel_left: c.drive.wheels.left,
                wheel_right: c.drive.wheels.right,
                formation_error: controller.slot_error(i),
                nearest_obstacle: o.boundaries.as_slice().first().map_or(f64::INFINITY, |b| b.distance),
                robot: i as u32,
                mode: c.mode() as u8,
                safety: c.safety as u8,
            }
        });
        chunk.fill_from_iter(records);
    }

    /// Records lost so far (the ring was full).
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecordSummary {
    /// Robot records written (each is a transform and a state message).
    pub records: u64,
    /// Records lost because the ring was full.
    pub lost: u64,
    /// MCAP messages in the file (0 without a file).
    pub messages: u64,
    /// Messages the live view dropped (its queue or a client's socket was full).
    pub live_dropped: u64,
}

/// Where the writer thread puts the records: an MCAP file, the live view, or both.
pub struct Outputs {
    /// The MCAP file.
    pub file: Option<McapRecorder>,
    /// The live view's feed.
    pub live: Option<LiveFeed>,
}

impl Outputs {
    fn write(&mut self, channel: Channel, time_ns: u64, message: &[u8]) -> Result<(), RecordError> {
        if let Some(live) = &self.live {
            live.send(channel, time_ns, message);
        }
        match &mut self.file {
            Some(file) => file.write_raw(channel, time_ns, message),
            None => Ok(()),
        }
    }

    /// True when someone takes `channel`'s messages of robot records (encoding them is
    /// skipped otherwise).
    fn wanted(&self) -> bool {
        self.file.is_some() || self.live.as_ref().is_some_and(LiveFeed::wanted)
    }
}

/// Starts the writer thread: it drains `sink` into `outputs` (a mode change of a robot
/// becomes a `/log` line) until the tap is dropped, then finishes the file.
pub fn spawn_writer(
    mut sink: RecordSink,
    mut outputs: Outputs,
    ids: Vec<String>,
) -> std::io::Result<JoinHandle<Result<RecordSummary, RecordError>>> {
    std::thread::Builder::new().name("formationd-record".into()).spawn(move || {
        // Encoding is bulk work: on a small computer it must not take the CPU from the loop or
        // the HAL (the ring gives it half a second of slack).
        if !crate::rt::realtime::be_nice(WRITER_NICE) {
            tracing::debug!("the recording's writer keeps the default priority");
        }
        let table = Channels::new(&ids);
        let result = drain(&mut sink, &mut outputs, &table, &ids).and_then(|records| {
            let live_dropped = outputs.live.as_ref().map_or(0, LiveFeed::dropped);
            let messages = outputs.file.take().map(McapRecorder::finish).transpose()?.unwrap_or(0);
            Ok(RecordSummary { records, lost: sink.lost.load(Ordering::Relaxed), messages, live_dropped })
        });
        if let Err(e) = &result {
            // Said at once; the tap keeps counting what it cannot hand over as lost.
            tracing::error!("recording stopped: {e}");
        }
        result
    })
}

/// Writes the records of `sink` until the tap is dropped and the ring is empty; returns the
/// records taken.
fn drain(sink: &mut RecordSink, out: &mut Outputs, table: &Channels, ids: &[String]) -> Result<u64, RecordError> {
    let mut modes: Vec<Option<Mode>> = vec![None; ids.len()];
    let mut records = 0u64;
    let mut buf = Vec::with_capacity(1024);
    loop {
        let abandoned = sink.ring.is_abandoned();
        let ready = sink.ring.slots();
        if ready == 0 {
            if abandoned {
                break;
            }
            std::thread::sleep(WRITER_POLL);
            continue;
        }
        let Ok(chunk) = sink.ring.read_chunk(ready) else { continue };
        let (a, b) = chunk.as_slices();
        for r in a.iter().chain(b) {
            let (Some(slot), Some(id)) = (modes.get_mut(r.robot as usize), ids.get(r.robot as usize)) else {
                return Err(RecordError::UnknownRobot(r.robot));
            };
            let mode = r.mode();
            let ns = nanos(r.time);
            if let Some(from) = slot.filter(|&m| m != mode) {
                let text = format!("{id}: {} -> {} at ({:.2}, {:.2})", from.name(), mode.name(), r.x, r.y);
                let log = log_message(r.time, LogLevel::of_change_to(mode), id, &text);
                buf.clear();
                serde_json::to_writer(&mut buf, &log).expect("a JSON value serializes");
                out.write(Channel::Log, ns, &buf)?;
            }
            *slot = Some(mode);
            if out.wanted() {
                table.transform(r, &mut buf);
                out.write(Channel::Tf, ns, &buf)?;
                table.state(r, &mut buf);
                out.write(Channel::Robot(r.robot), ns, &buf)?;
            }
        }
        records += ready as u64;
        chunk.commit_all();
    }
    Ok(records)
}
