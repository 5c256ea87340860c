//! The MCAP file: the channels of [`Channels`] over the `mcap` crate's writer (LZ4 chunks, with
//! the summary and indexes that let Foxglove and `mcap` readers seek).

use super::encode::{Channel, Channels, LogLevel, log_message};
use super::scene::nanos;
use super::{RecordError, RobotRecord};
use serde_json::Value;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// An MCAP recording being written.
pub struct McapRecorder {
    writer: mcap::Writer<BufWriter<File>>,
    table: Channels,
    /// The MCAP channel id of each channel of the table.
    ids: Vec<u16>,
    sequence: u32,
    buf: Vec<u8>,
    /// Log time of the last flush, ns: a crash loses at most [`FLUSH_EVERY_NS`] of recording.
    flushed_ns: u64,
}

/// How much recording (log time, ns) is written out at least: the chunk under way is closed
/// and the file flushed once this much has passed (a chunk is otherwise held in memory until
/// it holds 1 MiB, seconds of a small fleet).
pub const FLUSH_EVERY_NS: u64 = 1_000_000_000;

impl McapRecorder {
    /// Creates `path` with the channels of a fleet whose robots are `ids` (in index order).
    pub fn create(path: &Path, ids: &[String]) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::Io(path.display().to_string(), e))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .library(concat!("formationd ", env!("CARGO_PKG_VERSION")));
        let mut writer = options.create(BufWriter::new(file))?;
        let table = Channels::new(ids);
        let mut channel_ids = Vec::with_capacity(table.specs.len());
        for spec in &table.specs {
            let schema_id = writer.add_schema(spec.schema_name, "jsonschema", spec.schema.as_bytes())?;
            channel_ids.push(writer.add_channel(schema_id, &spec.topic, "json", &BTreeMap::new())?);
        }
        Ok(Self { writer, table, ids: channel_ids, sequence: 0, buf: Vec::with_capacity(1024), flushed_ns: 0 })
    }

    /// The channel table.
    pub fn channels(&self) -> &Channels {
        &self.table
    }

    /// Writes an encoded `message` on `channel` at `time_ns`.
    pub fn write_raw(&mut self, channel: Channel, time_ns: u64, message: &[u8]) -> Result<(), RecordError> {
        let Some(&channel_id) = self.ids.get(channel.index()) else {
            return Err(RecordError::UnknownChannel(channel.index()));
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, message)?;
        if time_ns >= self.flushed_ns.saturating_add(FLUSH_EVERY_NS) {
            self.writer.flush()?;
            self.flushed_ns = time_ns;
        }
        Ok(())
    }

    fn write(&mut self, channel: Channel, t: f64, message: &Value) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        serde_json::to_writer(&mut buf, message).expect("a JSON value serializes");
        let result = self.write_raw(channel, nanos(t), &buf);
        self.buf = buf;
        result
    }

    /// One `foxglove.SceneUpdate` (see [`super::scene`]).
    pub fn scene(&mut self, t: f64, update: &Value) -> Result<(), RecordError> {
        self.write(Channel::Scene, t, update)
    }

    /// One robot's tick: its `foxglove.FrameTransform` and its `formation.RobotState`.
    pub fn robot(&mut self, r: &RobotRecord) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        let ns = nanos(r.time);
        let result = match self.table.transform(r, &mut buf) {
            None => Err(RecordError::UnknownRobot(r.robot)),
            Some(()) => self.write_raw(Channel::Tf, ns, &buf).and_then(|()| {
                self.table.state(r, &mut buf);
                self.write_raw(Channel::Robot(r.robot), ns, &buf)
            }),
        };
        self.buf = buf;
        result
    }

    /// One `foxglove.Log` line, `name` saying who (a robot's id, or `formationd`).
    pub fn log(&mut self, t: f64, level: LogLevel, name: &str, message: &str) -> Result<(), RecordError> {
        self.write(Channel::Log, t, &log_message(t, level, name, message))
    }

    /// The run's summary; fields without a value (`null`) are left out, as its schema says.
    pub fn metrics(&mut self, t: f64, metrics: &Value) -> Result<(), RecordError> {
        self.write(Channel::Metrics, t, &without_nulls(metrics))
    }

    /// Writes the summary section and closes the file; returns the messages written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        let summary = self.writer.finish()?;
        let mut file = self.writer.into_inner();
        file.flush().map_err(|e| RecordError::Io("the recording".into(), e))?;
        Ok(summary.stats.map_or(0, |s| s.message_count))
    }
}

/// `v` with every `null` member of its objects left out, at any depth.
fn without_nulls(v: &Value) -> Value {
    match v {
        Value::Object(m) => {
            Value::Object(m.iter().filter(|(_, x)| !x.is_null()).map(|(k, x)| (k.clone(), without_nulls(x))).collect())
        }
        Value::Array(a) => Value::Array(a.iter().map(without_nulls).collect()),
        other => other.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_record_becomes_a_transform_and_a_state() {
        let path = std::env::temp_dir().join(format!("formation-writer-{}.mcap", std::process::id()));
        let mut rec = McapRecorder::create(&path, &["r0".to_string()]).unwrap();
        let r =
            RobotRecord { time: 1.5, x: 2.0, theta: f64::NAN, nearest_obstacle: f64::INFINITY, ..Default::default() };
        rec.robot(&r).unwrap();
        let unknown = RobotRecord { robot: 1, ..r };
        assert!(matches!(rec.robot(&unknown), Err(RecordError::UnknownRobot(1))));
        assert!(matches!(rec.write_raw(Channel::Robot(1), 0, b"{}"), Err(RecordError::UnknownChannel(7))));
        assert_eq!(rec.finish().unwrap(), 2);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn null_members_are_left_out_at_any_depth() {
        let v = serde_json::json!({"a": null, "b": 1, "c": [{"d": null, "e": "x"}], "f": {"g": null}});
        assert_eq!(without_nulls(&v), serde_json::json!({"b": 1, "c": [{"e": "x"}], "f": {}}));
    }
}
