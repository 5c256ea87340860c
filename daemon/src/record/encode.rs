//! The channels of a recording and their JSON messages, shared by the MCAP file and the live
//! Foxglove view: a fixed table of channels ([`Channels`]: `/tf`, `/scene`, `/log`,
//! `/metrics`, `/status`, `/goals`, then one `/robots/<id>/state` per robot) and the encoders
//! of their messages.

use super::RobotRecord;
use super::scene::{MAP_FRAME, nanos, stamp};
use super::schemas;
use serde_json::{Value, json};
use std::io::Write;

/// Topic of every robot's `foxglove.FrameTransform`.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the scene (map, bodies, paths).
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the log (mode changes, failsafes, BLOCKED).
pub const LOG_TOPIC: &str = "/log";
/// Topic of the run's summary.
pub const METRICS_TOPIC: &str = "/metrics";
/// Topic of the fleet's status (10 Hz).
pub const STATUS_TOPIC: &str = "/status";
/// Topic of the goals the loop received (a leader's new sub-goals).
pub const GOALS_TOPIC: &str = "/goals";

/// The topic of robot `id`'s state.
pub fn robot_topic(id: &str) -> String {
    format!("/robots/{id}/state")
}

/// A channel of the table: where [`Channels::specs`] lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `/tf`.
    Tf,
    /// `/scene`.
    Scene,
    /// `/log`.
    Log,
    /// `/metrics`.
    Metrics,
    /// `/status`.
    Status,
    /// `/goals`.
    Goals,
    /// `/robots/<id>/state` of the robot with this index.
    Robot(u32),
}

impl Channel {
    /// Position in the table.
    pub fn index(self) -> usize {
        match self {
            Self::Tf => 0,
            Self::Scene => 1,
            Self::Log => 2,
            Self::Metrics => 3,
            Self::Status => 4,
            Self::Goals => 5,
            Self::Robot(i) => 6 + i as usize,
        }
    }
}

/// One channel: its topic, its schema's name and its JSON schema.
#[derive(Debug, Clone)]
pub struct ChannelSpec {
    /// Topic.
    pub topic: String,
    /// Schema name (Foxglove recognises its `foxglove.*` types by it).
    pub schema_name: &'static str,
    /// JSON schema, as text.
    pub schema: String,
}

/// The channels of a fleet, in [`Channel::index`] order.
#[derive(Debug, Clone)]
pub struct Channels {
    /// The table.
    pub specs: Vec<ChannelSpec>,
    /// Robot ids, as JSON strings (quoted, escaped).
    quoted_ids: Vec<String>,
}

impl Channels {
    /// The table of a fleet whose robots are `ids` (in index order).
    pub fn new(ids: &[String]) -> Self {
        let spec = |topic: &str, schema_name, schema: Value| ChannelSpec {
            topic: topic.to_string(),
            schema_name,
            schema: schema.to_string(),
        };
        let mut specs = vec![
            spec(TF_TOPIC, "foxglove.FrameTransform", schemas::frame_transform()),
            spec(SCENE_TOPIC, "foxglove.SceneUpdate", schemas::scene_update()),
            spec(LOG_TOPIC, "foxglove.Log", schemas::log()),
            spec(METRICS_TOPIC, "formation.Metrics", schemas::metrics()),
            spec(STATUS_TOPIC, "formation.FleetStatus", schemas::fleet_status()),
            spec(GOALS_TOPIC, "formation.Goals", schemas::goals()),
        ];
        let state = schemas::robot_state();
        specs.extend(ids.iter().map(|id| spec(&robot_topic(id), "formation.RobotState", state.clone())));
        let quoted_ids = ids.iter().map(|id| Value::from(id.as_str()).to_string()).collect();
        Self { specs, quoted_ids }
    }

    /// Robots in the table.
    pub fn robots(&self) -> usize {
        self.quoted_ids.len()
    }

    /// Encodes robot `r.robot`'s `foxglove.FrameTransform` into `buf` (cleared first);
    /// `None` for a robot the table does not have.
    pub fn transform(&self, r: &RobotRecord, buf: &mut Vec<u8>) -> Option<()> {
        let id = self.quoted_ids.get(r.robot as usize)?;
        let (sec, nsec) = sec_nsec(r.time);
        let half = 0.5 * micro(r.theta);
        buf.clear();
        let _ = write!(
            buf,
            r#"{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"parent_frame_id":"{MAP_FRAME}","child_frame_id":{id},"translation":{{"x":{},"y":{},"z":0}},"rotation":{{"x":0,"y":0,"z":{},"w":{}}}}}"#,
            Num(r.x),
            Num(r.y),
            Unit(half.sin()),
            Unit(half.cos())
        );
        Some(())
    }

    /// Encodes robot `r.robot`'s `formation.RobotState` into `buf` (cleared first); `None` for
    /// a robot the table does not have.
    ///
    /// Formatted straight into the buffer (no JSON tree): the writer thread of a live recording
    /// keeps up with 64 robots at 1 kHz this way.
    pub fn state(&self, r: &RobotRecord, buf: &mut Vec<u8>) -> Option<()> {
        let id = self.quoted_ids.get(r.robot as usize)?;
        let (sec, nsec) = sec_nsec(r.time);
        buf.clear();
        let _ = write!(
            buf,
            r#"{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"robot":{id},"x":{},"y":{},"theta":{},"v":{},"omega":{},"cmd_v":{},"cmd_omega":{},"wheel_left":{},"wheel_right":{},"#,
            Num(r.x),
            Num(r.y),
            Num(toward_zero(r.theta)),
            Num(r.v),
            Num(r.omega),
            Num(r.cmd_v),
            Num(r.cmd_omega),
            Num(r.wheel_left),
            Num(r.wheel_right),
        );
        let _ = write!(buf, r#""mode":"{}","formation_error":{},"#, r.mode().name(), Num(r.formation_error));
        // Nothing sensed (infinite): the field is left out.
        if r.nearest_obstacle.is_finite() {
            let _ = write!(buf, r#""nearest_obstacle":{},"#, Num(r.nearest_obstacle));
        }
        let _ = write!(buf, r#""safety":"{}"}}"#, r.safety_name());
        Some(())
    }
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

/// A `foxglove.Log` message at `t` (s), `name` saying who (a robot's id, or `formationd`).
pub fn log_message(t: f64, level: LogLevel, name: &str, message: &str) -> Value {
    json!({"timestamp": stamp(t), "level": level as u8, "message": message, "name": name, "file": "", "line": 0})
}

fn sec_nsec(t: f64) -> (u64, u64) {
    let ns = nanos(t);
    (ns / 1_000_000_000, ns % 1_000_000_000)
}

/// `x` to a millionth of its unit (a micrometre, a microradian): every recorded quantity is
/// far coarser than that, and the shorter JSON numbers compress about three times better.
fn micro(x: f64) -> f64 {
    if x.is_finite() { (x * 1e6).round() / 1e6 } else { x }
}

/// `x` to a millionth toward zero: a heading in (-pi, pi] stays in it (rounded to the nearest,
/// pi would become 3.141593).
fn toward_zero(x: f64) -> f64 {
    if x.is_finite() { (x * 1e6).trunc() / 1e6 } else { x }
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
        // A heading stays in (-pi, pi]: toward zero, not to the nearest (3.141593 > pi).
        let pi = std::f64::consts::PI;
        assert_eq!(Num(toward_zero(pi)).to_string(), "3.141592");
        assert_eq!(Num(toward_zero(-pi + 1e-9)).to_string(), "-3.141592");
        assert!(toward_zero(f64::NAN).is_nan());
    }

    #[test]
    fn messages_are_json_that_parses_back() {
        let table = Channels::new(&["r\"0".to_string()]);
        assert_eq!(table.specs.len(), 7);
        assert_eq!(table.specs[Channel::Robot(0).index()].topic, "/robots/r\"0/state");
        let r =
            RobotRecord { time: 1.5, x: 2.0, theta: f64::NAN, nearest_obstacle: f64::INFINITY, ..Default::default() };
        let mut buf = Vec::new();
        table.transform(&r, &mut buf).unwrap();
        let tf: Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(tf["child_frame_id"], "r\"0");
        assert_eq!(tf["timestamp"]["nsec"], 500_000_000);
        assert_eq!(tf["translation"]["x"], 2.0);
        table.state(&r, &mut buf).unwrap();
        let state: Value = serde_json::from_slice(&buf).unwrap();
        assert!(state["theta"].is_null() && state.get("nearest_obstacle").is_none(), "{state}");
        table.state(&RobotRecord { nearest_obstacle: 0.25, ..r }, &mut buf).unwrap();
        let state: Value = serde_json::from_slice(&buf).unwrap();
        assert_eq!(state["nearest_obstacle"], 0.25);
        assert!(table.state(&RobotRecord { robot: 1, ..r }, &mut buf).is_none());
    }
}
