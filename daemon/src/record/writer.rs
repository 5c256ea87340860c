//! The MCAP file: Formation's channels over the `mcap` crate's writer (LZ4 chunks, with the
//! summary and indexes that let Foxglove and `mcap` readers seek).

use super::scene::{MAP_FRAME, nanos, stamp};
use super::{RecordError, RobotRecord, schemas};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Topic of every robot's `foxglove.FrameTransform`.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the scene (map, bodies, paths).
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the log (mode changes, failsafes, BLOCKED).
pub const LOG_TOPIC: &str = "/log";
/// Topic of the run's summary.
pub const METRICS_TOPIC: &str = "/metrics";

/// The topic of robot `id`'s state.
pub fn robot_topic(id: &str) -> String {
    format!("/robots/{id}/state")
}

/// Severity of a `foxglove.Log` message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    /// Routine (a mode change).
    Info = 2,
    /// Needs attention (a failsafe, a denied command).
    Warning = 3,
    /// A mission stopped (BLOCKED).
    Error = 4,
}

impl LogLevel {
    /// The level of a robot's change into `mode`: FAILSAFE warns, BLOCKED is an error.
    pub fn of_change_to(mode: formation_control::automaton::Mode) -> Self {
        use formation_control::automaton::Mode;
        match mode {
            Mode::Failsafe => Self::Warning,
            Mode::Blocked => Self::Error,
            _ => Self::Info,
        }
    }
}

/// `x` to a millionth of its unit (a micrometre, a microradian): every recorded quantity is
/// far coarser than that, and the shorter JSON numbers compress about three times better.
fn micro(x: f64) -> f64 {
    if x.is_finite() { (x * 1e6).round() / 1e6 } else { x }
}

/// A number as JSON: to a millionth (see [`micro`]); not finite: `null`.
struct Num(f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_finite() { write!(f, "{}", micro(self.0)) } else { f.write_str("null") }
    }
}

/// A quaternion component as JSON, to 1e-9 (a millionth would blur the yaw by 2e-6 rad).
struct Unit(f64);

impl std::fmt::Display for Unit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_finite() { write!(f, "{}", (self.0 * 1e9).round() / 1e9) } else { f.write_str("null") }
    }
}

/// Appends `s` as a JSON string.
fn json_str(b: &mut Vec<u8>, s: &str) {
    serde_json::to_writer(&mut *b, s).expect("a string serializes");
}

/// Writes `message` on `channel_id` at `time` ns, numbering it from `sequence`.
fn emit(
    writer: &mut mcap::Writer<BufWriter<File>>,
    sequence: &mut u32,
    channel_id: u16,
    time: u64,
    message: &[u8],
) -> Result<(), RecordError> {
    let header = mcap::records::MessageHeader { channel_id, sequence: *sequence, log_time: time, publish_time: time };
    *sequence = sequence.wrapping_add(1);
    Ok(writer.write_to_known_channel(&header, message)?)
}

/// An MCAP recording being written.
pub struct McapRecorder {
    writer: mcap::Writer<BufWriter<File>>,
    tf: u16,
    scene: u16,
    log: u16,
    metrics: u16,
    robots: Vec<(String, u16)>,
    sequence: u32,
    buf: Vec<u8>,
}

impl McapRecorder {
    /// Creates `path` with the channels of a fleet whose robots are `ids` (in index order).
    pub fn create(path: &Path, ids: &[String]) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::Io(path.display().to_string(), e))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .library(concat!("formationd ", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(file))?;
        let mut channel = |name: &str, schema: Value, topic: &str| -> Result<u16, RecordError> {
            let data = serde_json::to_vec(&schema).expect("a schema serializes");
            let schema_id = writer.add_schema(name, "jsonschema", &data)?;
            Ok(writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?)
        };
        let tf = channel("foxglove.FrameTransform", schemas::frame_transform(), TF_TOPIC)?;
        let scene = channel("foxglove.SceneUpdate", schemas::scene_update(), SCENE_TOPIC)?;
        let log = channel("foxglove.Log", schemas::log(), LOG_TOPIC)?;
        let metrics = channel("formation.Metrics", schemas::metrics(), METRICS_TOPIC)?;
        let mut robots = Vec::with_capacity(ids.len());
        for id in ids {
            robots.push((id.clone(), channel("formation.RobotState", schemas::robot_state(), &robot_topic(id))?));
        }
        Ok(Self { writer, tf, scene, log, metrics, robots, sequence: 0, buf: Vec::with_capacity(1024) })
    }

    fn write(&mut self, channel_id: u16, t: f64, message: &Value) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message).expect("a JSON value serializes");
        emit(&mut self.writer, &mut self.sequence, channel_id, nanos(t), &self.buf)
    }

    /// One `foxglove.SceneUpdate` (see [`super::scene`]).
    pub fn scene(&mut self, t: f64, update: &Value) -> Result<(), RecordError> {
        self.write(self.scene, t, update)
    }

    /// One robot's tick: its `foxglove.FrameTransform` and its `formation.RobotState`.
    ///
    /// Both are formatted straight into the message buffer (no JSON tree): the writer thread of
    /// a live recording keeps up with 64 robots at 1 kHz this way.
    pub fn robot(&mut self, r: &RobotRecord) -> Result<(), RecordError> {
        let Some(channel) = self.robots.get(r.robot as usize).map(|(_, c)| *c) else {
            return Err(RecordError::UnknownRobot(r.robot));
        };
        let Self { writer, tf, robots, sequence, buf, .. } = self;
        let id = &robots[r.robot as usize].0;
        let ns = nanos(r.time);
        let (sec, nsec) = (ns / 1_000_000_000, ns % 1_000_000_000);
        let half = 0.5 * micro(r.theta);
        buf.clear();
        let b = &mut *buf;
        let _ = write!(
            b,
            r#"{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"parent_frame_id":"{MAP_FRAME}","child_frame_id":"#
        );
        json_str(b, id);
        let _ = write!(b, r#","translation":{{"x":{},"y":{},"z":0}},"#, Num(r.x), Num(r.y));
        let _ = write!(b, r#""rotation":{{"x":0,"y":0,"z":{},"w":{}}}}}"#, Unit(half.sin()), Unit(half.cos()));
        emit(writer, sequence, *tf, ns, buf)?;
        buf.clear();
        let b = &mut *buf;
        let _ = write!(b, r#"{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"robot":"#);
        json_str(b, id);
        let _ = write!(
            b,
            r#","x":{},"y":{},"theta":{},"v":{},"omega":{},"cmd_v":{},"cmd_omega":{},"wheel_left":{},"wheel_right":{},"#,
            Num(r.x),
            Num(r.y),
            Num(r.theta),
            Num(r.v),
            Num(r.omega),
            Num(r.cmd_v),
            Num(r.cmd_omega),
            Num(r.wheel_left),
            Num(r.wheel_right),
        );
        let _ = write!(
            b,
            r#""mode":"{}","formation_error":{},"nearest_obstacle":{},"safety":"{}"}}"#,
            r.mode().name(),
            Num(r.formation_error),
            Num(r.nearest_obstacle),
            r.safety_name()
        );
        emit(writer, sequence, channel, ns, buf)
    }

    /// One `foxglove.Log` line, `name` saying who (a robot's id, or `formationd`).
    pub fn log(&mut self, t: f64, level: LogLevel, name: &str, message: &str) -> Result<(), RecordError> {
        let log = json!({"timestamp": stamp(t), "level": level as u8, "message": message, "name": name,
                         "file": "", "line": 0});
        self.write(self.log, t, &log)
    }

    /// The run's summary.
    pub fn metrics(&mut self, t: f64, metrics: &Value) -> Result<(), RecordError> {
        self.write(self.metrics, t, metrics)
    }

    /// Writes the summary section and closes the file; returns the messages written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        let summary = self.writer.finish()?;
        let mut file = self.writer.into_inner();
        file.flush().map_err(|e| RecordError::Io("the recording".into(), e))?;
        Ok(summary.stats.map_or(0, |s| s.message_count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_json_to_a_millionth_and_null_when_not_finite() {
        assert_eq!(Num(1.234_567_89).to_string(), "1.234568");
        assert_eq!(Num(-3.0).to_string(), "-3");
        assert_eq!(Num(f64::NAN).to_string(), "null");
        assert_eq!(Num(f64::INFINITY).to_string(), "null");
        assert_eq!(Unit(std::f64::consts::FRAC_1_SQRT_2).to_string(), "0.707106781");
        assert_eq!(Unit(f64::NAN).to_string(), "null");
        let mut b = Vec::new();
        json_str(&mut b, "a\"b");
        assert_eq!(b, br#""a\"b""#);
    }

    #[test]
    fn a_robot_record_becomes_a_transform_and_a_state() {
        let path = std::env::temp_dir().join(format!("formation-writer-{}.mcap", std::process::id()));
        let mut rec = McapRecorder::create(&path, &["r0".to_string()]).unwrap();
        let r =
            RobotRecord { time: 1.5, x: 2.0, theta: f64::NAN, nearest_obstacle: f64::INFINITY, ..Default::default() };
        rec.robot(&r).unwrap();
        let unknown = RobotRecord { robot: 1, ..r };
        assert!(matches!(rec.robot(&unknown), Err(RecordError::UnknownRobot(1))));
        assert_eq!(rec.finish().unwrap(), 2);
        let _ = std::fs::remove_file(&path);
    }
}
