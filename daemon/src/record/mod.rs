//! Recordings of a run as MCAP files that Foxglove (and any MCAP reader) opens: the map, the
//! robots' bodies and planned paths as a `foxglove.SceneUpdate` scene, each robot's pose as a
//! `foxglove.FrameTransform`, mode changes as `foxglove.Log`, and each robot's full state per
//! tick (pose, applied and commanded (v, omega), wheel speeds, mode, formation error, nearest
//! obstacle, what the safety filter did) on `/robots/<id>/state`.
//!
//! [`RobotRecord`] is the fixed-size record of one robot in one tick; [`simulation`] writes a
//! finished `formationd simulate` run, [`live`] records `formationd run` from a wait-free ring.

pub mod encode;
pub mod foxglove;
pub mod live;
pub mod scene;
pub mod schemas;
pub mod session;
pub mod simulation;
mod writer;

pub use encode::{Channel, Channels, LOG_TOPIC, LogLevel, METRICS_TOPIC, SCENE_TOPIC, TF_TOPIC, robot_topic};
pub use writer::McapRecorder;

use formation_control::automaton::Mode;
use formation_control::safety::SafetyOutcome;

/// Why a recording could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{0}: {1}")]
    Io(String, #[source] std::io::Error),
    /// The MCAP writer failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A record named a robot the recording has no channel for.
    #[error("no robot with index {0} in this recording")]
    UnknownRobot(u32),
    /// A message named a channel the recording does not have.
    #[error("no channel {0} in this recording")]
    UnknownChannel(usize),
}

/// One robot in one tick, as recorded: fixed size, no pointers, so the real-time loop can hand
/// it over through a ring.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotRecord {
    /// Time of the tick, s.
    pub time: f64,
    /// Pose in the map frame: x, m.
    pub x: f64,
    /// Pose in the map frame: y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
    /// Applied forward speed, m/s.
    pub v: f64,
    /// Applied yaw rate, rad/s.
    pub omega: f64,
    /// Commanded forward speed, m/s.
    pub cmd_v: f64,
    /// Commanded yaw rate, rad/s.
    pub cmd_omega: f64,
    /// Commanded left wheel speed, rad/s.
    pub wheel_left: f64,
    /// Commanded right wheel speed, rad/s.
    pub wheel_right: f64,
    /// Distance from the slot, m (0 for a leader).
    pub formation_error: f64,
    /// Distance from P to the nearest sensed boundary, m (infinite: none sensed).
    pub nearest_obstacle: f64,
    /// Index of the robot in the fleet.
    pub robot: u32,
    /// [`Mode`] as its `u8`.
    pub mode: u8,
    /// [`SafetyOutcome`] as its `u8`.
    pub safety: u8,
    /// A state of the robot has arrived: false before its first one (the pose and velocity
    /// are then not measured, and no transform or state of it is written).
    pub valid: bool,
}

impl RobotRecord {
    /// The recorded mode.
    pub fn mode(&self) -> Mode {
        Mode::from_u8(self.mode).unwrap_or(Mode::Failsafe)
    }

    /// The safety filter's outcome as the recording names it.
    pub fn safety_name(&self) -> &'static str {
        match self.safety {
            s if s == SafetyOutcome::Nominal as u8 => "nominal",
            s if s == SafetyOutcome::Modified as u8 => "modified",
            s if s == SafetyOutcome::Braked as u8 => "braked",
            _ => "off",
        }
    }
}
