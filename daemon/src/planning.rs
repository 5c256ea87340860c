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
    /// The map's roadmaps could not be built (the planner's error: a map too large to sample,
    /// an obstacle it cannot use).
    #[error("the map's roadmap cannot be built: {0}")]
    Roadmap(PlanError),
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
            MissionError::Roadmap(_) => "no roadmap of the map".to_string(),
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

/// Half the lateral extent of leader `leader`'s formation, m: its followers, followers of
/// followers included, with their radii, in the steady shape (driving straight); the planner
/// keeps this much more clearance so the formation can stay together. An l-psi slot puts its
/// follower `l_d sin(psi_d)` beside its leader; an l-l follower lies within its distances of
/// both leaders (the band both allow). Followers of other leaders do not count.
pub fn formation_half_width(cfg: &Config, leader: usize) -> f64 {
    let n = cfg.robots.len();
    // The band (lowest, highest) of each robot's axle beside the leader's, once known.
    let mut band: Vec<Option<(f64, f64)>> = vec![None; n];
    if leader < n {
        band[leader] = Some((0.0, 0.0));
    }
    // A follower is placed once a leader of it is: at most one pass per robot of the chain.
    for _ in 0..n {
        let mut changed = false;
        for (i, r) in cfg.robots.iter().enumerate() {
            let (None, Some(f)) = (band[i], r.formation) else { continue };
            let of = |j: Option<usize>| j.and_then(|j| band.get(j).copied().flatten());
            let placed = match f.spec {
                FormationSpec::LPsi(s) => {
                    let y = s.l_d * s.psi_d.sin();
                    of(f.leaders[0]).map(|(lo, hi)| (lo + y, hi + y))
                }
                FormationSpec::Ll(s) => {
                    let around = |b: Option<(f64, f64)>, d: f64| b.map(|(lo, hi)| (lo - d, hi + d));
                    match (around(of(f.leaders[0]), s.l13_d), around(of(f.leaders[1]), s.l23_d)) {
                        (Some(a), Some(b)) if a.0.max(b.0) <= a.1.min(b.1) => Some((a.0.max(b.0), a.1.min(b.1))),
                        (a, b) => a.or(b),
                    }
                }
            };
            if placed.is_some() {
                band[i] = placed;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    cfg.robots
        .iter()
        .zip(&band)
        .enumerate()
        .filter(|(i, _)| *i != leader)
        .filter_map(|(_, (r, b))| b.map(|(lo, hi)| lo.abs().max(hi.abs()) + r.params.robot.radius))
        .fold(0.0, f64::max)
}

/// Roadmaps of one map, built once, tried in turn for each leg:
///
/// 1. one that keeps the whole formation clear of obstacles;
/// 2. one that keeps only the leader clear, by the disc its safety filter keeps free around its
///    offset point (`R + a + margin`) plus [`PLAN_MARGIN`], so that the leader can drive the
///    path without the filter stopping it in a passage;
/// 3. one that keeps only the leader's body clear (`R` plus [`PLAN_MARGIN`]): for a start or a
///    goal nearer than that to an obstacle, or the only way through; the filter may stop the
///    leader in a passage of it, which then ends BLOCKED.
pub struct MissionPlanner {
    tiers: Vec<Roadmap>,
    /// The clearance of roadmap 2, m.
    filtered: f64,
}

impl std::fmt::Debug for MissionPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MissionPlanner").field("tiers", &self.tiers.len()).finish()
    }
}

/// Safety margin of planned paths beyond the robot's own radius, m.
const PLAN_MARGIN: f64 = 0.1;

/// The radius around the offset point that leader `robot`'s safety filter keeps free of
/// obstacles even at rest (`R + a`, plus the filter's margin when it runs), m.
pub fn filter_body(robot: &RobotConfig) -> f64 {
    let p = &robot.params;
    p.robot.radius + p.robot.a + if p.safety.enabled { p.safety.margin } else { 0.0 }
}

impl MissionPlanner {
    /// Builds the roadmaps for leader `robot` of `cfg`.
    pub fn new(cfg: &Config, robot: &RobotConfig) -> Result<Self, PlanError> {
        let radius = robot.params.robot.radius;
        let filtered = RoadmapConfig::for_robot(filter_body(robot), PLAN_MARGIN, 0.0);
        let index = cfg.robots.iter().position(|r| r.id == robot.id).unwrap_or(usize::MAX);
        let formation = RoadmapConfig::for_robot(radius, PLAN_MARGIN, 2.0 * formation_half_width(cfg, index));
        let formation = if formation.clearance > filtered.clearance { formation } else { filtered };
        let body = RoadmapConfig::for_robot(radius, PLAN_MARGIN, 0.0);
        let mut tiers = Vec::with_capacity(3);
        let mut last = f64::INFINITY;
        for c in [formation, filtered, body] {
            if c.clearance < last - 1e-9 {
                tiers.push(Roadmap::build(&cfg.map, &c)?);
                last = c.clearance;
            }
        }
        Ok(Self { tiers, filtered: filtered.clearance })
    }

    /// The roadmap that keeps the formation clear.
    pub fn roadmap(&self) -> &Roadmap {
        &self.tiers[0]
    }

    /// One leg: the widest roadmap that has a way (see [`MissionPlanner`]). A start nearer than
    /// a roadmap's clearance to an obstacle is first left by a straight step ([`escape`]).
    fn leg(&self, from: Vec2, to: Vec2) -> Result<Vec<Vec2>, PlanError> {
        let mut last = None;
        for (k, r) in self.tiers.iter().enumerate() {
            let planned = match r.plan(from, to) {
                Err(e @ PlanError::StartBlocked { .. }) => match escape(r, from, to) {
                    Some(step) => r.plan(step, to).map(|mut plan| {
                        plan.subgoals.insert(0, step);
                        plan
                    }),
                    None => Err(e),
                },
                other => other,
            };
            match planned {
                Ok(plan) => {
                    if r.config().clearance < self.filtered - 1e-9 {
                        tracing::warn!(
                            clearance = r.config().clearance,
                            "only a path that keeps the leader's body clear: its safety filter may stop it in a passage"
                        );
                    } else if k > 0 {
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
}

/// Longest straight step that [`escape`] takes from a start too near an obstacle, m.
const ESCAPE_MAX: f64 = 1.0;
/// Directions [`escape`] tries at each step length.
const ESCAPE_DIRECTIONS: usize = 16;

/// Where a start nearer than `roadmap`'s clearance to an obstacle (a leader stopped beside one,
/// replanning) can step to first: the shortest straight step (at most [`ESCAPE_MAX`]) to a
/// point that keeps the clearance, along which nothing comes nearer than it is now, and of the
/// steps of that length the one ending nearest to `to`. None for a start that keeps the
/// clearance, lies inside an obstacle, or has no such step.
pub fn escape(roadmap: &Roadmap, from: Vec2, to: Vec2) -> Option<Vec2> {
    let need = roadmap.config().clearance;
    let here = roadmap.clearance_at(from);
    if !(here > 0.0 && here < need) {
        return None;
    }
    let mut step = need - here + 0.02;
    while step <= ESCAPE_MAX {
        let best = (0..ESCAPE_DIRECTIONS)
            .map(|k| {
                let angle = std::f64::consts::TAU * k as f64 / ESCAPE_DIRECTIONS as f64;
                from + Vec2::new(angle.cos(), angle.sin()) * step
            })
            .filter(|&p| roadmap.clearance_at(p) >= need && roadmap.segment_clearance(from, p) >= here - 1e-9)
            .min_by(|a, b| (a - to).norm().total_cmp(&(b - to).norm()));
        if best.is_some() {
            return best;
        }
        step += 0.1;
    }
    None
}

impl MissionPlanner {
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
        Some(MissionPlanner::new(cfg, robot).map_err(MissionError::Roadmap)?)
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
    // From its offset point: the point the navigation law drives through the sub-goals.
    let from = start.offset_point(robot.params.robot.a);
    plan_legs(cfg, &geometry, robot, planner.as_ref(), from, &cfg.mission.goals).map(|(s, _)| s)
}

/// Most replans of one mission after stalls before the leader is BLOCKED.
pub const MAX_REPLANS: usize = 5;

/// A robot nearer than this to where it stood at a replan has stood still since, m.
pub const SAME_PLACE: f64 = 1.0;

/// Stalls in a row that find the whole fleet standing where a replan found it (every robot
/// within [`SAME_PLACE`]) before the leader is BLOCKED. The planner is deterministic, so such a
/// replan gives the way the leader has just failed on; one is still allowed, because a replan
/// also restarts the leader's automaton, which can end a standoff (sweeps of the demo fleet
/// found leaders that arrived after one).
pub const STILL_REPLANS: usize = 2;

/// One mission's replans after stalls, and when one more cannot help: after [`MAX_REPLANS`],
/// or after [`STILL_REPLANS`] stalls in a row with the whole fleet where it stood at the replan
/// before them.
///
/// A leader stuck with its fleet (in a dead end, its followers behind it) is so BLOCKED three
/// stall times after it got stuck, not six; while its followers still move (clearing the
/// way), it keeps its replans.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StallReplans {
    count: usize,
    /// Replans in a row that found the fleet where the one before had found it.
    still: usize,
    /// Where the fleet's robots stood at the last replan (the leader's entry is where the
    /// replan started), m.
    last_fleet: Vec<Vec2>,
    /// Index of the leader in `last_fleet`.
    leader: usize,
}

impl StallReplans {
    /// Replans so far (0 for a mission as commanded).
    pub fn count(&self) -> usize {
        self.count
    }

    /// The leader (`fleet[leader]`) stalled after no progress for `stall_time` s, the fleet's
    /// robots standing at `fleet` (in one order from stall to stall): the replan to make
    /// (counted, from the leader's place), or why none can help (a short reason for the status,
    /// the log and STATUSTEXT).
    pub fn next(&self, fleet: &[Vec2], leader: usize, stall_time: f64) -> Result<StallReplans, String> {
        if self.count >= MAX_REPLANS {
            return Err(format!("no progress for {stall_time:.0} s after {MAX_REPLANS} replans"));
        }
        let unmoved = self.count > 0
            && self.last_fleet.len() == fleet.len()
            && self.leader == leader
            && fleet.iter().zip(&self.last_fleet).all(|(now, then)| (now - then).norm() < SAME_PLACE);
        let still = if unmoved { self.still + 1 } else { 0 };
        if let (true, Some(from)) = (still >= STILL_REPLANS, self.last_fleet.get(leader)) {
            return Err(format!(
                "no progress for {stall_time:.0} s; the fleet stood still since the replan at ({:.1}, {:.1})",
                from.x, from.y
            ));
        }
        // The place of the first replan of a still series is kept: the series is measured from it.
        let last_fleet = if unmoved { self.last_fleet.clone() } else { fleet.to_vec() };
        Ok(StallReplans { count: self.count + 1, still, last_fleet, leader })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fleet(points: &[(f64, f64)]) -> Vec<Vec2> {
        points.iter().map(|&(x, y)| Vec2::new(x, y)).collect()
    }

    #[test]
    fn stalls_with_the_fleet_where_it_stood_block_after_one_more_replan() {
        let at_first = fleet(&[(10.0, 5.0), (9.0, 5.0), (8.0, 5.5)]);
        let first = StallReplans::default().next(&at_first, 0, 20.0).unwrap();
        assert_eq!(first.count(), 1);
        // Everyone within half a metre of where they were: nothing changed. One more replan
        // (it restarts the automaton), then BLOCKED.
        let still = fleet(&[(10.3, 5.4), (9.2, 4.9), (8.0, 5.9)]);
        let second = first.next(&still, 0, 20.0).unwrap();
        assert_eq!(second.count(), 2);
        let why = second.next(&still, 0, 20.0).unwrap_err();
        assert_eq!(why, "no progress for 20 s; the fleet stood still since the replan at (10.0, 5.0)");
        // The leader elsewhere, or a follower that moved out of the way: a replan may help.
        let leader_moved = fleet(&[(11.2, 5.0), (9.0, 5.0), (8.0, 5.5)]);
        assert_eq!(first.next(&leader_moved, 0, 20.0).unwrap().count(), 2);
        let follower_moved = fleet(&[(10.0, 5.0), (9.0, 3.8), (8.0, 5.5)]);
        assert_eq!(first.next(&follower_moved, 0, 20.0).unwrap().count(), 2);
        // A move between still stalls starts the series again.
        let moved = second.next(&follower_moved, 0, 20.0).unwrap();
        assert!(moved.next(&follower_moved, 0, 20.0).is_ok());
    }

    /// A wall across the site with a 0.7 m gap in it (R 0.2, a 0.1, margin 0.03: the filter
    /// keeps 0.33 m free round P) and a 2 m passage at its northern end.
    const GAP: &str = r#"
[fleet]
name = "gap"

[[robots]]
id = "leader"
role = "leader"
start = [2.0, 5.0, 0.0]

[map.bounds]
min = [0.0, 0.0]
max = [20.0, 10.0]

[[map.obstacles]]
polygon = [[9.0, 0.0], [11.0, 0.0], [11.0, 4.65], [9.0, 4.65]]

[[map.obstacles]]
polygon = [[9.0, 5.35], [11.0, 5.35], [11.0, 8.0], [9.0, 8.0]]

[mission]
goals = [[18.0, 5.0]]
plan = true
"#;

    /// The smallest clearance along `from` and the sub-goals.
    fn path_clearance(cfg: &Config, from: Vec2, subgoals: &[Vec2]) -> f64 {
        let geometry = MapGeometry::new(&cfg.map);
        let mut points = vec![from];
        points.extend_from_slice(subgoals);
        points.windows(2).map(|w| geometry.segment_clearance(w[0], w[1])).fold(f64::INFINITY, f64::min)
    }

    /// The site of [`GAP`] and its leader's planner.
    fn gap_site() -> (Config, MissionPlanner) {
        let cfg = formation_config::load_str(GAP, "gap.toml", None).unwrap();
        let planner = MissionPlanner::new(&cfg, &cfg.robots[0]).unwrap();
        (cfg, planner)
    }

    #[test]
    fn the_leader_is_planned_round_a_gap_its_filter_would_stop_it_in() {
        let (cfg, planner) = gap_site();
        let leader = &cfg.robots[0];
        let start = Vec2::new(2.0, 5.0);
        let (subgoals, _) = planner.plan_legs(start, &cfg.mission.goals).unwrap();
        // The gap's half-width 0.35 m fits the body (0.3 m) but not the filter's 0.43 m.
        assert!(subgoals.iter().any(|p| p.y > 7.9), "through the gap: {subgoals:?}");
        assert!(path_clearance(&cfg, start, &subgoals) >= filter_body(leader) + PLAN_MARGIN - 1e-6);
    }

    #[test]
    fn a_start_beside_an_obstacle_steps_away_first() {
        let (cfg, planner) = gap_site();
        let leader = &cfg.robots[0];
        // 0.35 m from the wall: the body's roadmap would take it through the gap, the filter's
        // roadmap (0.43 m) only after a step back.
        let start = Vec2::new(8.65, 2.0);
        let (subgoals, _) = planner.plan_legs(start, &cfg.mission.goals).unwrap();
        let step = subgoals[0];
        assert!((step - start).norm() <= 0.2 && step.x < start.x, "step {step:?}");
        assert!(subgoals.iter().any(|p| p.y > 7.9), "through the gap: {subgoals:?}");
        assert!(path_clearance(&cfg, step, &subgoals[1..]) >= filter_body(leader) + PLAN_MARGIN - 1e-6);
        // Inside the wall there is no step to take.
        assert_eq!(escape(planner.roadmap(), Vec2::new(10.0, 2.0), Vec2::new(18.0, 5.0)), None);
    }

    #[test]
    fn the_formation_width_adds_up_a_chain_and_leaves_out_other_leaders() {
        use formation_config::FormationConfig;
        use formation_control::laws::{ll::LlSlot, lpsi::LPsiSlot};
        let mut cfg = formation_config::embedded_default().unwrap();
        let radius = cfg.robots[1].params.robot.radius;
        let right = |l_d: f64| FormationSpec::LPsi(LPsiSlot { l_d, psi_d: -std::f64::consts::FRAC_PI_2 });
        // Robot 1 1 m right of the leader, robot 2 1 m right of robot 1: 2 m beside it.
        cfg.robots[1].formation = Some(FormationConfig { leaders: [Some(0), None], spec: right(1.0) });
        cfg.robots[2].formation = Some(FormationConfig { leaders: [Some(1), None], spec: right(1.0) });
        // Robot 3 an l-l follower 0.5 m from robot 2 and 2.2 m from the leader: within 2.2 m.
        let ll = FormationSpec::Ll(LlSlot { l13_d: 2.2, l23_d: 0.5 });
        cfg.robots[3].formation = Some(FormationConfig { leaders: [Some(0), Some(2)], spec: ll });
        let width = formation_half_width(&cfg, 0);
        assert!((width - (2.2 + radius)).abs() < 1e-9, "{width}");
        // Robot 3 behind robot 2 only, 0.5 m off: 2.5 m.
        cfg.robots[3].formation = Some(FormationConfig { leaders: [Some(2), None], spec: right(0.5) });
        assert!((formation_half_width(&cfg, 0) - (2.5 + radius)).abs() < 1e-9);
        // A leader of its own (robot 2 made one): its follower 3 counts for it, not for robot 0.
        cfg.robots[2].formation = None;
        assert!((formation_half_width(&cfg, 0) - (1.0 + radius)).abs() < 1e-9);
        assert!((formation_half_width(&cfg, 2) - (0.5 + radius)).abs() < 1e-9);
        assert_eq!(formation_half_width(&cfg, 1), 0.0);
    }

    #[test]
    fn replans_while_the_fleet_moves_end_after_the_budget() {
        let mut r = StallReplans::default();
        for k in 0..MAX_REPLANS {
            r = r.next(&fleet(&[(3.0 * k as f64, 0.0)]), 0, 12.0).unwrap();
        }
        assert_eq!(r.count(), MAX_REPLANS);
        let why = r.next(&fleet(&[(100.0, 0.0)]), 0, 12.0).unwrap_err();
        assert_eq!(why, format!("no progress for 12 s after {MAX_REPLANS} replans"));
    }
}
