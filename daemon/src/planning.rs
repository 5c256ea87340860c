//! Turning goals into a leader's sub-goals: validation against the map, then the roadmap
//! planner for each leg (when the mission asks for planning).

use formation_config::geometry::MapGeometry;
use formation_config::{Config, RobotConfig};
use formation_control::vec2::Vec2;

/// Why goals cannot be driven to.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    /// A goal is NaN or infinite.
    #[error("goal {index} is not a finite position")]
    NonFinite {
        /// Index of the goal.
        index: usize,
    },
    /// A goal lies outside the map.
    #[error("goal {index} ({x:.2}, {y:.2}) lies outside the map bounds")]
    OutOfBounds {
        /// Index of the goal.
        index: usize,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
    },
    /// A goal lies inside an obstacle inflated by the robot's radius.
    #[error(
        "goal {index} ({x:.2}, {y:.2}) lies inside an obstacle (clearance {clearance:.2} m, robot radius {radius:.2} m)"
    )]
    InObstacle {
        /// Index of the goal.
        index: usize,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
        /// Its clearance, m.
        clearance: f64,
        /// The robot's radius, m.
        radius: f64,
    },
    /// The planner found no path for a leg.
    #[error("leg {leg} to ({x:.2}, {y:.2}) is unreachable: {reason}")]
    Unreachable {
        /// Index of the goal.
        leg: usize,
        /// Goal x, m.
        x: f64,
        /// Goal y, m.
        y: f64,
        /// The planner's words.
        reason: String,
    },
}

impl MissionError {
    /// A form short enough for one STATUSTEXT (50 bytes with a `denied: ` prefix).
    pub fn short(&self) -> String {
        match self {
            MissionError::NonFinite { .. } => "goal not finite".to_string(),
            MissionError::OutOfBounds { x, y, .. } => format!("({x:.1}, {y:.1}) outside map"),
            MissionError::InObstacle { x, y, .. } => format!("({x:.1}, {y:.1}) inside obstacle"),
            MissionError::Unreachable { x, y, .. } => format!("({x:.1}, {y:.1}) unreachable"),
        }
    }
}

/// Checks every goal: finite, inside the bounds, clear of obstacles by the robot's radius.
pub fn check_goals(
    cfg: &Config,
    geometry: &MapGeometry,
    robot: &RobotConfig,
    goals: &[Vec2],
) -> Result<(), MissionError> {
    for (index, g) in goals.iter().enumerate() {
        if !(g.x.is_finite() && g.y.is_finite()) {
            return Err(MissionError::NonFinite { index });
        }
        if !cfg.map.bounds.contains(*g) {
            return Err(MissionError::OutOfBounds { index, x: g.x, y: g.y });
        }
        let clearance = geometry.clearance(*g).min(cfg.map.bounds.inner_distance(*g));
        let radius = robot.params.robot.radius;
        if clearance < radius {
            return Err(MissionError::InObstacle { index, x: g.x, y: g.y, clearance, radius });
        }
    }
    Ok(())
}

/// Sub-goals from `start` through `goals`, and for each goal the index of the sub-goal that
/// is that goal. Legs are straight (the automaton avoids obstacles on the way).
pub fn plan_legs(
    cfg: &Config,
    geometry: &MapGeometry,
    robot: &RobotConfig,
    _start: Vec2,
    goals: &[Vec2],
) -> Result<(Vec<Vec2>, Vec<usize>), MissionError> {
    check_goals(cfg, geometry, robot, goals)?;
    let subgoals = goals.to_vec();
    let ends = (0..goals.len()).collect();
    Ok((subgoals, ends))
}

/// The sub-goals of leader `robot` for the configured mission.
pub fn mission_subgoals(cfg: &Config, robot: &RobotConfig) -> Result<Vec<Vec2>, MissionError> {
    let geometry = MapGeometry::new(&cfg.map);
    plan_legs(cfg, &geometry, robot, robot.start.origin(), &cfg.mission.goals).map(|(s, _)| s)
}
