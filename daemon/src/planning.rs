//! Turning a mission into a leader's sub-goals.

use formation_config::{Config, RobotConfig};
use formation_control::vec2::Vec2;

/// Why a mission could not be turned into sub-goals.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The planner rejected a leg.
    #[error("leg {leg} to ({x:.2}, {y:.2}): {reason}")]
    Leg {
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

/// The sub-goals of leader `robot`: the mission's goals as listed.
pub fn mission_subgoals(cfg: &Config, robot: &RobotConfig) -> Result<Vec<Vec2>, MissionError> {
    let _ = robot;
    Ok(cfg.mission.goals.clone())
}
