//! Why a roadmap could not be built or a plan could not be made.

use formation_config::ConfigError;
use formation_control::vec2::Vec2;

/// Which end of a query.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// The start (the leader's current position).
    Start,
    /// The goal.
    Goal,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

/// A planning failure. Every variant has its own message (with the coordinates involved) and its
/// own non-zero process exit code ([`PlanError::exit_code`]); the planner never panics instead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The map file could not be read or is not a valid map.
    #[error("bad map file: {0}")]
    MapFile(#[from] ConfigError),
    /// The map itself is unusable (non-finite coordinates, a degenerate obstacle).
    #[error("invalid map: {0}")]
    InvalidMap(String),
    /// The roadmap settings are unusable.
    #[error("invalid roadmap settings: {0}")]
    InvalidConfig(String),
    /// A coordinate of the start or goal is NaN or infinite.
    #[error("{which} ({x}, {y}) is not a finite point")]
    InvalidInput {
        /// Start or goal.
        which: Endpoint,
        /// Given x, m.
        x: f64,
        /// Given y, m.
        y: f64,
    },
    /// The start lies outside the map bounds.
    #[error(
        "start ({:.3}, {:.3}) is outside the map bounds [{:.3}, {:.3}] x [{:.3}, {:.3}]",
        .point.x, .point.y, .min.x, .max.x, .min.y, .max.y
    )]
    StartOutOfBounds {
        /// The start, m.
        point: Vec2,
        /// South-west corner of the bounds, m.
        min: Vec2,
        /// North-east corner of the bounds, m.
        max: Vec2,
    },
    /// The goal lies outside the map bounds.
    #[error(
        "goal ({:.3}, {:.3}) is outside the map bounds [{:.3}, {:.3}] x [{:.3}, {:.3}]",
        .point.x, .point.y, .min.x, .max.x, .min.y, .max.y
    )]
    GoalOutOfBounds {
        /// The goal, m.
        point: Vec2,
        /// South-west corner of the bounds, m.
        min: Vec2,
        /// North-east corner of the bounds, m.
        max: Vec2,
    },
    /// The start is inside an obstacle inflated by the required clearance (or that close to the
    /// bounds' sides).
    #[error(
        "start ({:.3}, {:.3}) is blocked: its clearance {:.3} m to the obstacles and bounds is below the required {:.3} m",
        .point.x, .point.y, .clearance, .required
    )]
    StartBlocked {
        /// The start, m.
        point: Vec2,
        /// Its signed clearance (negative inside an obstacle), m.
        clearance: f64,
        /// The required clearance, m.
        required: f64,
    },
    /// The goal is inside an obstacle inflated by the required clearance (or that close to the
    /// bounds' sides).
    #[error(
        "goal ({:.3}, {:.3}) is blocked: its clearance {:.3} m to the obstacles and bounds is below the required {:.3} m",
        .point.x, .point.y, .clearance, .required
    )]
    GoalBlocked {
        /// The goal, m.
        point: Vec2,
        /// Its signed clearance (negative inside an obstacle), m.
        clearance: f64,
        /// The required clearance, m.
        required: f64,
    },
    /// Start and goal are free but no path between them keeps the required clearance.
    #[error(
        "no path from ({:.3}, {:.3}) to ({:.3}, {:.3}) keeps the required clearance of {:.3} m",
        .start.x, .start.y, .goal.x, .goal.y, .clearance
    )]
    NoPath {
        /// The start, m.
        start: Vec2,
        /// The goal, m.
        goal: Vec2,
        /// The required clearance, m.
        clearance: f64,
    },
}

impl PlanError {
    /// The process exit code for this error, non-zero and distinct per kind: 2 bad map file,
    /// 3 invalid map, 4 invalid settings, 5 non-finite input, 6 start out of bounds, 7 goal out of
    /// bounds, 8 start blocked, 9 goal blocked, 10 no path.
    pub fn exit_code(&self) -> u8 {
        match self {
            PlanError::MapFile(_) => 2,
            PlanError::InvalidMap(_) => 3,
            PlanError::InvalidConfig(_) => 4,
            PlanError::InvalidInput { .. } => 5,
            PlanError::StartOutOfBounds { .. } => 6,
            PlanError::GoalOutOfBounds { .. } => 7,
            PlanError::StartBlocked { .. } => 8,
            PlanError::GoalBlocked { .. } => 9,
            PlanError::NoPath { .. } => 10,
        }
    }
}
