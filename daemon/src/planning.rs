//! Turning goals into a leader's sub-goals: validation against the map, then the roadmap
//! planner for each leg (when the mission asks for planning).

use formation_config::geometry::MapGeometry;
use formation_config::{Config, RobotConfig};
use formation_control::automaton::FormationSpec;
use formation_control::vec2::Vec2;
use formation_planner::{PlanError, Roadmap, RoadmapConfig};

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
    /// A goal lies inside an obstacle, or nearer to one (or to the map's edge) than the
    /// robot's radius.
    #[error("goal {index} ({x:.2}, {y:.2}) {}", too_near(*clearance, *radius, *obstacle))]
    InObstacle {
        /// Index of the goal.
        index: usize,
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
        /// Its clearance, m (negative inside the obstacle).
        clearance: f64,
        /// The robot's radius, m.
        radius: f64,
        /// The obstacle (its index in the map), or None for the map's edge.
        obstacle: Option<u32>,
    },
    /// The leader stands outside the map: no path starts there.
    #[error("the leader at ({x:.2}, {y:.2}) is outside the map")]
    LeaderOutside {
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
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
    /// The leader's position is not known: no state arrived yet and no start is configured.
    #[error("the position of leader `{robot}` is not known yet (no state, no configured start)")]
    NoStart {
        /// The leader's id.
        robot: String,
    },
}

impl MissionError {
    /// A form short enough for one STATUSTEXT (50 bytes with a `denied: ` prefix).
    pub fn short(&self) -> String {
        match self {
            MissionError::NonFinite { .. } => "goal not finite".to_string(),
            MissionError::OutOfBounds { x, y, .. } => format!("({x:.1}, {y:.1}) outside map"),
            MissionError::InObstacle { x, y, clearance, radius, obstacle, .. } => {
                format!("({x:.1}, {y:.1}) {}", too_near(*clearance, *radius, *obstacle))
            }
            MissionError::LeaderOutside { x, y } => format!("the leader at ({x:.2}, {y:.2}) is outside the map"),
            MissionError::Unreachable { x, y, .. } => format!("({x:.1}, {y:.1}) unreachable"),
            MissionError::NoStart { .. } => "leader position unknown".to_string(),
        }
    }
}

/// What is wrong with a point `clearance` from `obstacle` (None: the map's edge) for a robot
/// of `radius`: inside it, or how much too near.
fn too_near(clearance: f64, radius: f64, obstacle: Option<u32>) -> String {
    match obstacle {
        Some(k) if clearance <= 0.0 => format!("inside obstacle {k}"),
        Some(k) => format!("{:.2} m closer to obstacle {k} than the radius {radius:.2} m", radius - clearance),
        None => format!("{:.2} m closer to the map edge than the radius {radius:.2} m", radius - clearance),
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
        let radius = robot.params.robot.radius;
        let edge = cfg.map.bounds.inner_distance(*g);
        let (clearance, obstacle) = match geometry.nearest(*g, f64::INFINITY) {
            Some(n) if n.distance < edge => (n.distance, Some(n.id)),
            _ => (edge, None),
        };
        if clearance < radius {
            return Err(MissionError::InObstacle { index, x: g.x, y: g.y, clearance, radius, obstacle });
        }
    }
    Ok(())
}

/// Half the lateral extent of the formation around its leader (followers' slots plus their
/// radius), m: the planner keeps this much more clearance so the formation can stay together.
pub fn formation_half_width(cfg: &Config) -> f64 {
    cfg.robots
        .iter()
        .filter_map(|r| {
            let f = r.formation?;
            let lateral = match f.spec {
                FormationSpec::LPsi(s) => (s.l_d * s.psi_d.sin()).abs(),
                FormationSpec::Ll(s) => s.l13_d.max(s.l23_d),
            };
            Some(lateral + r.params.robot.radius)
        })
        .fold(0.0, f64::max)
}

/// Roadmaps of one map, built once: one that keeps the whole formation clear of obstacles and
/// one that keeps only the leader clear (used when the first finds no way through).
pub struct MissionPlanner {
    tiers: Vec<Roadmap>,
}

impl std::fmt::Debug for MissionPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MissionPlanner").field("tiers", &self.tiers.len()).finish()
    }
}

/// Safety margin of planned paths beyond the robot's own radius, m.
const PLAN_MARGIN: f64 = 0.1;

impl MissionPlanner {
    /// Builds the roadmaps for leader `robot` of `cfg`.
    pub fn new(cfg: &Config, robot: &RobotConfig) -> Result<Self, PlanError> {
        let radius = robot.params.robot.radius;
        let mut tiers = Vec::with_capacity(2);
        let formation = RoadmapConfig::for_robot(radius, PLAN_MARGIN, 2.0 * formation_half_width(cfg));
        let alone = RoadmapConfig::for_robot(radius, PLAN_MARGIN, 0.0);
        tiers.push(Roadmap::build(&cfg.map, &formation)?);
        if formation.clearance > alone.clearance + 1e-9 {
            tiers.push(Roadmap::build(&cfg.map, &alone)?);
        }
        Ok(Self { tiers })
    }

    /// The roadmap that keeps the formation clear.
    pub fn roadmap(&self) -> &Roadmap {
        &self.tiers[0]
    }

    /// One leg: the formation-wide roadmap first, the leader-only one if that finds nothing.
    fn leg(&self, from: Vec2, to: Vec2) -> Result<Vec<Vec2>, PlanError> {
        let mut last = None;
        for (k, r) in self.tiers.iter().enumerate() {
            match r.plan(from, to) {
                Ok(plan) => {
                    if k > 0 {
                        tracing::warn!(
                            "no path keeps the whole formation clear; planned for the leader alone (followers avoid on the way)"
                        );
                    }
                    return Ok(plan.subgoals);
                }
                Err(e) => last = Some(e),
            }
        }
        Err(last.expect("at least one roadmap"))
    }

    /// Sub-goals from `start` through `goals`, and for each goal the index of its sub-goal.
    pub fn plan_legs(&self, start: Vec2, goals: &[Vec2]) -> Result<(Vec<Vec2>, Vec<usize>), MissionError> {
        let mut subgoals = Vec::new();
        let mut ends = Vec::with_capacity(goals.len());
        let mut from = start;
        for (leg, g) in goals.iter().enumerate() {
            let part = self.leg(from, *g).map_err(|e| MissionError::Unreachable {
                leg,
                x: g.x,
                y: g.y,
                reason: e.to_string(),
            })?;
            subgoals.extend(part);
            ends.push(subgoals.len() - 1);
            from = *g;
        }
        Ok((subgoals, ends))
    }
}

/// Sub-goals from `start` through `goals` (checked first), and for each goal the index of the
/// sub-goal that is that goal: planned on the roadmap when a planner is given, straight legs
/// otherwise (the automaton still avoids obstacles on the way).
pub fn plan_legs(
    cfg: &Config,
    geometry: &MapGeometry,
    robot: &RobotConfig,
    planner: Option<&MissionPlanner>,
    start: Vec2,
    goals: &[Vec2],
) -> Result<(Vec<Vec2>, Vec<usize>), MissionError> {
    check_goals(cfg, geometry, robot, goals)?;
    if !cfg.map.bounds.contains(start) {
        return Err(MissionError::LeaderOutside { x: start.x, y: start.y });
    }
    match planner {
        Some(p) => p.plan_legs(start, goals),
        None => Ok((goals.to_vec(), (0..goals.len()).collect())),
    }
}

/// The sub-goals of leader `robot` for the configured mission (planned when `[mission] plan`).
pub fn mission_subgoals(cfg: &Config, robot: &RobotConfig) -> Result<Vec<Vec2>, MissionError> {
    let geometry = MapGeometry::new(&cfg.map);
    let planner = if cfg.mission.plan && !cfg.mission.goals.is_empty() {
        Some(MissionPlanner::new(cfg, robot).map_err(|e| MissionError::Unreachable {
            leg: 0,
            x: f64::NAN,
            y: f64::NAN,
            reason: format!("roadmap: {e}"),
        })?)
    } else {
        None
    };
    let Some(start) = robot.start else {
        // Validation asks for a start when the mission has goals.
        return if cfg.mission.goals.is_empty() {
            Ok(Vec::new())
        } else {
            Err(MissionError::NoStart { robot: robot.id.clone() })
        };
    };
    plan_legs(cfg, &geometry, robot, planner.as_ref(), start.origin(), &cfg.mission.goals).map(|(s, _)| s)
}
