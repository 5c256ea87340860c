//! The `Backend` trait: the hardware (or simulated hardware) of a set of robots, as a lifecycle
//! of read -> write with health. The control loop never holds a backend; the bridge does.

use formation_control::drive::WheelSpeeds;
use formation_control::kinematics::{Pose, Twist};
use formation_control::safety::BoundarySet;

/// An obstacle range reading, relative to the robot (see `wire::StateMsg`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleReading {
    /// Map index of the obstacle.
    pub id: u32,
    /// Signed distance from P to the boundary, m.
    pub distance: f64,
    /// Bearing of the obstacle's centre direction in the robot frame, rad.
    pub bearing: f64,
    /// Local radius of curvature, m.
    pub radius: f64,
}

/// One state sample of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BackendState {
    /// Monotonic time the state refers to, ns.
    pub stamp_ns: u64,
    /// Pose in the map frame.
    pub pose: Pose,
    /// Applied velocity.
    pub twist: Twist,
    /// Nearest obstacle (or side of the map), if one is in sensing range.
    pub obstacle: Option<ObstacleReading>,
    /// The safety filter's scan: nearest boundary pieces, normals in the robot frame.
    pub boundaries: BoundarySet,
}

/// Health of one robot's backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    /// Usable.
    Ok,
    /// Not yet usable (for example the estimator is not ready); commands are not applied.
    NotReady,
    /// Link lost; the backend reconnects by itself.
    LinkLost,
    /// The vehicle cannot be driven as configured (its measured pose disagrees with the map
    /// frame and start, or it cannot steer as the laws assume): never commanded; the reason is
    /// in the log.
    Refused,
}

/// A wheel command for one robot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelCommand {
    /// Wheel speeds, rad/s.
    pub wheels: WheelSpeeds,
    /// The (v, omega) they give (for backends that take velocities, such as ArduPilot Rover).
    pub twist: Twist,
}

/// Why a backend call failed.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The robot index is not served by this backend.
    #[error("robot index {0} is not served by this backend")]
    UnknownRobot(usize),
    /// An I/O error on the link.
    #[error("link error: {0}")]
    Link(String),
    /// Anything else the backend reports.
    #[error("{0}")]
    Other(String),
}

/// The hardware side of a set of robots. Construction opens the backend; dropping it closes.
pub trait Backend {
    /// Number of robots served.
    fn robots(&self) -> usize;

    /// Advances to monotonic time `now_ns`: integrates a simulator, polls a link.
    fn poll(&mut self, now_ns: u64) -> Result<(), BackendError>;

    /// The newest state of robot `i` that arrived since the last call, if any.
    fn take_state(&mut self, i: usize) -> Option<BackendState>;

    /// Applies a wheel command to robot `i`.
    fn write_command(&mut self, i: usize, command: &WheelCommand) -> Result<(), BackendError>;

    /// Stops robot `i` (zero velocity; the hardware ramps down at its own limits).
    fn stop(&mut self, i: usize) -> Result<(), BackendError>;

    /// Health of robot `i`.
    fn health(&self, i: usize) -> Health;
}
