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
use super::scene::{self, Scene, nanos};
use super::{McapRecorder, RecordError, RobotRecord};
use crate::rt::goal_port::GoalList;
use formation_config::Config;
use formation_control::automaton::Mode;
use formation_control::fleet::{FleetController, Observation, RobotCommand};
use formation_control::safety::SafetyOutcome;
use serde_json::json;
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
    goals: rtrb::Producer<GoalRecord>,
    lost: Arc<AtomicU64>,
}

/// The writer's end: the rings and what the writer counts.
pub struct RecordSink {
    ring: rtrb::Consumer<RobotRecord>,
    goals: rtrb::Consumer<GoalRecord>,
    notes: std::sync::mpsc::Receiver<Note>,
    note_tx: std::sync::mpsc::SyncSender<Note>,
    lost: Arc<AtomicU64>,
}

impl RecordSink {
    /// A sender of notes to this recording, stamped in the loop time of `epoch_ns`.
    pub fn notes(&self, epoch_ns: u64) -> NoteSender {
        NoteSender { tx: self.note_tx.clone(), epoch_ns }
    }
}

/// New sub-goals of one robot (fixed size, as the goal port carries them).
#[derive(Debug, Clone, Copy)]
pub struct GoalRecord {
    /// When the loop took them, s.
    pub time: f64,
    /// Index of the robot.
    pub robot: u32,
    /// The sub-goals.
    pub goals: GoalList,
}

/// A line for the recording's `/log` from outside the loop (the goal server's denials).
#[derive(Debug, Clone)]
pub struct Note {
    /// Loop time, s.
    pub time: f64,
    /// A warning (else information).
    pub warning: bool,
    /// The text.
    pub text: String,
}

/// The goal server's end of the notes: never blocks, drops what does not fit.
#[derive(Debug, Clone)]
pub struct NoteSender {
    tx: std::sync::mpsc::SyncSender<Note>,
    epoch_ns: u64,
}

impl NoteSender {
    /// Queues `text` at the loop time of now.
    pub fn send(&self, warning: bool, text: &str) {
        let time = formation_hal::clock::now_ns().wrapping_sub(self.epoch_ns) as i64 as f64 * 1e-9;
        let _ = self.tx.try_send(Note { time, warning, text: text.to_string() });
    }
}

/// Notes queued while the writer is busy.
const NOTE_QUEUE: usize = 256;

/// New missions the goal ring holds while the writer is busy.
const GOAL_RING: usize = 16;
/// Time between two `/status` messages, s.
const STATUS_PERIOD: f64 = 0.1;

/// The live view's key of the scene: each new one replaces the last for later subscribers.
pub const SCENE_LATCH: &str = "scene";

/// Capacity of the ring of a fleet of `robots` ticking at `rate_hz`: [`RING_SECONDS`] of
/// records (at least four ticks).
pub fn ring_capacity(robots: usize, rate_hz: f64) -> usize {
    let ticks = (rate_hz * RING_SECONDS).ceil().max(4.0) as usize;
    robots.max(1) * ticks
}

/// The two ends of a recording of the fleet of `cfg`.
pub fn channel(cfg: &Config) -> (RecordTap, RecordSink) {
    let (tx, rx) = rtrb::RingBuffer::new(ring_capacity(cfg.robots.len(), cfg.control.rate_hz));
    let (goals_tx, goals_rx) = rtrb::RingBuffer::new(GOAL_RING);
    let lost = Arc::new(AtomicU64::new(0));
    let (note_tx, notes) = std::sync::mpsc::sync_channel(NOTE_QUEUE);
    let tap = RecordTap { ring: tx, goals: goals_tx, lost: Arc::clone(&lost) };
    (tap, RecordSink { ring: rx, goals: goals_rx, notes, note_tx, lost })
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
                valid: o.valid,
            }
        });
        chunk.fill_from_iter(records);
    }

    /// Records robot `robot`'s new sub-goals at `t` (s). Allocation-free and never waits: with
    /// more than 16 new missions unwritten, the newest is not recorded.
    pub fn push_goals(&mut self, t: f64, robot: usize, goals: &GoalList) {
        let _ = self.goals.push(GoalRecord { time: t, robot: robot as u32, goals: *goals });
    }

    /// Records lost so far (the ring was full).
    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }
}

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecordSummary {
    /// Robot records taken from the ring (each a transform and a state message in the file,
    /// and for the live view's subscribers).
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
    /// The scene as written last: a new plan replaces its path and the whole scene is written
    /// again.
    scene: Scene,
    /// Per channel, the last log time written: a note that arrives after the records passed
    /// its time is logged at that time (its message keeps its own timestamp), so every
    /// channel's log times stay in order.
    last_ns: Vec<u64>,
    /// Why the file stopped (a full disk): the live view goes on without it, and the writer
    /// reports this at the end.
    file_error: Option<RecordError>,
}

impl Outputs {
    /// Both outputs, whose `/scene` already holds `scene`.
    pub fn new(file: Option<McapRecorder>, live: Option<LiveFeed>, scene: Scene) -> Self {
        Self { file, live, scene, last_ns: Vec::new(), file_error: None }
    }

    /// `time_ns`, or the channel's last log time if that is later.
    fn in_order(&mut self, channel: Channel, time_ns: u64) -> u64 {
        match self.last_ns.get_mut(channel.index()) {
            Some(last) => {
                *last = (*last).max(time_ns);
                *last
            }
            None => time_ns,
        }
    }

    fn write(&mut self, channel: Channel, time_ns: u64, message: &[u8]) -> Result<(), RecordError> {
        let time_ns = self.in_order(channel, time_ns);
        if let Some(live) = &self.live {
            live.send(channel, time_ns, message);
        }
        self.write_file(channel, time_ns, message)
    }

    /// Writes to the file, if one is still written. A file that fails is given up: with a
    /// live view, that goes on (the error kept for the end), else the error ends the writer.
    fn write_file(&mut self, channel: Channel, time_ns: u64, message: &[u8]) -> Result<(), RecordError> {
        let Some(file) = &mut self.file else { return Ok(()) };
        match file.write_raw(channel, time_ns, message) {
            Err(e) if self.live.is_some() => {
                tracing::error!("recording stopped: {e}; the live view goes on");
                self.file = None;
                self.file_error = Some(e);
                Ok(())
            }
            other => other,
        }
    }

    /// As [`Outputs::write`], the live view keeping it for later subscribers under `key`.
    fn write_latched(&mut self, channel: Channel, key: &str, time_ns: u64, message: &[u8]) -> Result<(), RecordError> {
        let time_ns = self.in_order(channel, time_ns);
        if let Some(live) = &self.live {
            live.latch(channel, key, time_ns, message);
        }
        self.write_file(channel, time_ns, message)
    }

    /// True when someone takes the robot records' messages (encoding them is skipped
    /// otherwise: a live view without subscribers and no file).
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
            if let Some(e) = outputs.file_error.take() {
                return Err(e);
            }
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
    out.last_ns = vec![0; table.specs.len()];
    let mut fleet = FleetView::new(ids.len());
    let mut pending = PendingQueue::default();
    let mut records = 0u64;
    let mut buf = Vec::with_capacity(1024);
    loop {
        // Goals and notes wait until the records reach their time, so every channel's log
        // times stay in order.
        while let Ok(g) = sink.goals.pop() {
            pending.insert(Pending::Goals(Box::new(g)));
        }
        while let Ok(n) = sink.notes.try_recv() {
            pending.insert(Pending::Note(n));
        }
        let abandoned = sink.ring.is_abandoned();
        let ready = sink.ring.slots();
        if ready == 0 {
            if abandoned {
                pending.emit_until(f64::INFINITY, out, ids, &fleet, &mut buf)?;
                break;
            }
            std::thread::sleep(WRITER_POLL);
            continue;
        }
        let Ok(chunk) = sink.ring.read_chunk(ready) else { continue };
        let (a, b) = chunk.as_slices();
        for r in a.iter().chain(b) {
            let (Some(&last), Some(id)) = (fleet.modes.get(r.robot as usize), ids.get(r.robot as usize)) else {
                return Err(RecordError::UnknownRobot(r.robot));
            };
            pending.emit_until(r.time, out, ids, &fleet, &mut buf)?;
            let mode = r.mode();
            let ns = nanos(r.time);
            if let Some(from) = last.filter(|&m| m != mode) {
                let text = if r.valid {
                    format!("{id}: {} -> {} at ({:.2}, {:.2})", from.name(), mode.name(), r.x, r.y)
                } else {
                    format!("{id}: {} -> {} (no state yet)", from.name(), mode.name())
                };
                let log = log_message(r.time, LogLevel::of_change_to(mode), id, &text);
                emit_json(out, Channel::Log, ns, &log, &mut buf)?;
            }
            fleet.take(r);
            // A robot without a state yet has no pose to show (it is not at the origin).
            if out.wanted() && r.valid {
                table.transform(r, &mut buf);
                out.write(Channel::Tf, ns, &buf)?;
                table.state(r, &mut buf);
                out.write(Channel::Robot(r.robot), ns, &buf)?;
            }
            // The last robot of a tick: the fleet's status, at most every STATUS_PERIOD.
            if r.robot as usize + 1 == ids.len() && r.time >= fleet.next_status {
                fleet.next_status = r.time + STATUS_PERIOD;
                let status = fleet.status(r.time, sink.lost.load(Ordering::Relaxed));
                emit_json(out, Channel::Status, ns, &status, &mut buf)?;
            }
        }
        records += ready as u64;
        chunk.commit_all();
    }
    Ok(records)
}

/// A goal or a note waiting for the records to reach its time.
enum Pending {
    /// Boxed: 4 KiB of sub-goals (the writer thread may allocate).
    Goals(Box<GoalRecord>),
    Note(Note),
}

impl Pending {
    fn time(&self) -> f64 {
        match self {
            Self::Goals(g) => g.time,
            Self::Note(n) => n.time,
        }
    }
}

/// Goals and notes in time order.
#[derive(Default)]
struct PendingQueue(std::collections::VecDeque<Pending>);

impl PendingQueue {
    fn insert(&mut self, p: Pending) {
        let at = self.0.iter().position(|q| q.time() > p.time()).unwrap_or(self.0.len());
        self.0.insert(at, p);
    }

    /// Writes every waiting item up to time `t`.
    fn emit_until(
        &mut self,
        t: f64,
        out: &mut Outputs,
        ids: &[String],
        fleet: &FleetView,
        buf: &mut Vec<u8>,
    ) -> Result<(), RecordError> {
        while self.0.front().is_some_and(|p| p.time() <= t) {
            match self.0.pop_front() {
                Some(Pending::Goals(g)) => write_goals(out, &g, ids, fleet, buf)?,
                Some(Pending::Note(n)) => {
                    let level = if n.warning { LogLevel::Warning } else { LogLevel::Info };
                    let log = log_message(n.time, level, "goal server", &n.text);
                    emit_json(out, Channel::Log, nanos(n.time), &log, buf)?;
                }
                None => break,
            }
        }
        Ok(())
    }
}

/// What the writer knows of the fleet from the records so far.
struct FleetView {
    modes: Vec<Option<Mode>>,
    positions: Vec<Option<formation_control::vec2::Vec2>>,
    /// Robots whose last command the safety filter changed.
    intervened: Vec<bool>,
    next_status: f64,
}

impl FleetView {
    fn new(n: usize) -> Self {
        Self { modes: vec![None; n], positions: vec![None; n], intervened: vec![false; n], next_status: 0.0 }
    }

    fn take(&mut self, r: &RobotRecord) {
        let i = r.robot as usize;
        self.modes[i] = Some(r.mode());
        self.positions[i] = r.valid.then(|| formation_control::vec2::Vec2::new(r.x, r.y));
        self.intervened[i] = r.safety == SafetyOutcome::Modified as u8 || r.safety == SafetyOutcome::Braked as u8;
    }

    fn status(&self, t: f64, records_lost: u64) -> serde_json::Value {
        let mut modes = serde_json::Map::new();
        for m in Mode::ALL {
            let n = self.modes.iter().filter(|&&x| x == Some(m)).count();
            modes.insert(m.name().to_string(), n.into());
        }
        json!({
            "timestamp": scene::stamp(t), "robots": self.modes.len(), "modes": modes,
            "failsafe": self.modes.iter().filter(|&&m| m == Some(Mode::Failsafe)).count(),
            "safety_interventions": self.intervened.iter().filter(|&&x| x).count(),
            "records_lost": records_lost,
        })
    }
}

/// A robot's new mission: on `/goals`, as its planned path on `/scene` (from where it stands),
/// and as a log line.
fn write_goals(
    out: &mut Outputs,
    g: &GoalRecord,
    ids: &[String],
    fleet: &FleetView,
    buf: &mut Vec<u8>,
) -> Result<(), RecordError> {
    let Some(id) = ids.get(g.robot as usize) else { return Err(RecordError::UnknownRobot(g.robot)) };
    let ns = nanos(g.time);
    let points = g.goals.as_slice();
    let subgoals: Vec<_> = points.iter().map(|p| json!({"x": p.x, "y": p.y})).collect();
    let goals = json!({"timestamp": scene::stamp(g.time), "robot": id, "subgoals": subgoals});
    emit_json(out, Channel::Goals, ns, &goals, buf)?;
    let start = fleet.positions[g.robot as usize].or(points.first().copied());
    if let Some(start) = start {
        out.scene.put(scene::path_scene(id, start, points, g.time));
        buf.clear();
        serde_json::to_writer(&mut *buf, &out.scene.message()).expect("a JSON value serializes");
        out.write_latched(Channel::Scene, SCENE_LATCH, ns, buf)?;
    }
    let text = match points.last() {
        Some(last) => format!("{id}: new mission, {} sub-goals to ({:.2}, {:.2})", points.len(), last.x, last.y),
        None => format!("{id}: mission cleared"),
    };
    emit_json(out, Channel::Log, ns, &log_message(g.time, LogLevel::Info, id, &text), buf)
}

/// Encodes `message` into `buf` and writes it on `channel`.
fn emit_json(
    out: &mut Outputs,
    channel: Channel,
    ns: u64,
    message: &serde_json::Value,
    buf: &mut Vec<u8>,
) -> Result<(), RecordError> {
    buf.clear();
    serde_json::to_writer(&mut *buf, message).expect("a JSON value serializes");
    out.write(channel, ns, buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::foxglove::LiveServer;
    use std::sync::atomic::AtomicBool;

    /// A recording whose file fails once it is under way, as on a disk that fills: created in
    /// a temporary file, then /dev/full (every write ENOSPC) put under its descriptor.
    fn recorder_that_fails_later(name: &str) -> McapRecorder {
        use std::os::fd::AsRawFd;
        let path = std::env::temp_dir().join(format!("formation-full-{}-{name}.mcap", std::process::id()));
        let recorder = McapRecorder::create(&path, &["r".to_string()]).unwrap();
        let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
        let mut swapped = 0;
        for entry in std::fs::read_dir("/proc/self/fd").unwrap().flatten() {
            let fd: Option<i32> = entry.file_name().to_str().and_then(|n| n.parse().ok());
            if let (Some(fd), Ok(target)) = (fd, std::fs::read_link(entry.path()))
                && target == path
            {
                // SAFETY: both descriptors are open; `fd` is the recorder's file, now /dev/full.
                assert!(unsafe { libc::dup2(full.as_raw_fd(), fd) } >= 0);
                swapped += 1;
            }
        }
        assert_eq!(swapped, 1, "the recorder's descriptor of {}", path.display());
        let _ = std::fs::remove_file(&path);
        recorder
    }

    /// Writes two seconds of one robot's states at 1 kHz (the file is flushed after the first),
    /// stopping at the first error.
    fn write_two_seconds(out: &mut Outputs) -> Result<(), RecordError> {
        (0..2000u64).try_for_each(|k| out.write(Channel::Robot(0), k * 1_000_000, &[b'0'; 64]))
    }

    #[test]
    fn a_robot_without_a_state_yet_is_not_recorded_at_the_origin() {
        // One tick of the demo fleet: robot 0 has no state yet (its observation's default pose
        // is the origin), the others have one. Only the three get a transform and a state.
        let cfg = formation_config::embedded_default().unwrap();
        let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
        let path = std::env::temp_dir().join(format!("formation-invalid-{}.mcap", std::process::id()));
        let (mut tap, sink) = channel(&cfg);
        for i in 0..ids.len() {
            let record =
                RobotRecord { time: 0.5, x: 3.0, y: 2.0, robot: i as u32, valid: i != 0, ..Default::default() };
            tap.ring.push(record).unwrap();
        }
        drop(tap);
        let outputs = Outputs::new(Some(McapRecorder::create(&path, &ids).unwrap()), None, Scene::default());
        let summary = spawn_writer(sink, outputs, ids.clone()).unwrap().join().unwrap().unwrap();
        let _ = std::fs::remove_file(&path);
        // Three transforms, three states and the fleet's status.
        assert_eq!((summary.records, summary.messages), (ids.len() as u64, 2 * (ids.len() as u64 - 1) + 1));
    }

    #[test]
    fn a_full_disk_stops_the_file_not_the_live_view() {
        let server = LiveServer::bind("127.0.0.1:0".parse().unwrap(), &Channels::new(&["r".to_string()])).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let (feed, handle) = server.spawn(Arc::clone(&stop)).unwrap();
        let mut out = Outputs::new(Some(recorder_that_fails_later("live")), Some(feed), Scene::default());
        out.last_ns = vec![0; Channels::new(&["r".to_string()]).specs.len()];
        write_two_seconds(&mut out).expect("the live view goes on");
        assert!(out.file.is_none(), "the failed file is still written to");
        assert!(matches!(out.file_error, Some(RecordError::Io(..) | RecordError::Mcap(_))), "{:?}", out.file_error);
        // Without a live view the error ends the writer, as before.
        let mut alone = Outputs::new(Some(recorder_that_fails_later("alone")), None, Scene::default());
        alone.last_ns = out.last_ns.clone();
        assert!(write_two_seconds(&mut alone).is_err());
        stop.store(true, Ordering::Relaxed);
        drop(out);
        handle.join().unwrap();
    }
}
