//! Lock-step simulation of a scenario.

use super::metrics::{ContactCounts, Metrics, RobotMetrics, formation_error};
use crate::planning::{self, MissionPlanner, StallReplans};
use crate::record::live::RecordTap;
use crate::rt::goal_port::GoalList;
use formation_config::geometry::MapGeometry;
use formation_config::{Config, Role};
use formation_control::automaton::Mode;
use formation_control::chatter::chatter_stats;
use formation_control::drive::DriveCommand;
use formation_control::fleet::{FleetController, Observation, RobotCommand};
use formation_control::params::AutomatonKind;
use formation_control::safety::SafetyOutcome;
use formation_control::vec2::Vec2;
use formation_sim::{Collision, CollisionKind, SimError, SimWorld};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Options of one run.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Override the configured automaton.
    pub automaton: Option<AutomatonKind>,
    /// Override the simulator seed.
    pub seed: Option<u64>,
    /// Keep running this long after every leader arrived, so followers settle, s.
    pub settle_time: f64,
    /// Record a trace row per robot every `trace_every` ticks (0: no trace).
    pub trace_every: usize,
    /// Keep to the wall clock: tick `k` ends no earlier than `k` periods after the start
    /// (absolute deadlines), so a live view shows the fleet at its real speed.
    pub realtime: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { automaton: None, seed: None, settle_time: 5.0, trace_every: 1, realtime: false }
    }
}

/// What watches a run while it goes; both parts are optional.
#[derive(Default)]
pub struct Watch<'a> {
    /// Takes every tick's records and each new plan, as it does from the real-time loop (the
    /// live view's ring).
    pub tap: Option<&'a mut RecordTap>,
    /// Ends the run at the next tick when set (SIGINT, SIGTERM): what ran so far is the result.
    pub stop: Option<&'a AtomicBool>,
}

/// Why a scenario could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The simulated world could not be built (a robot cannot start where it is).
    #[error("scenario cannot start: {0}")]
    Start(#[from] SimError),
    /// The planner found no way to the goal.
    #[error("planning failed: {0}")]
    Plan(String),
}

/// One row of `trace.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Simulation time, s.
    pub time: f64,
    /// Robot index.
    pub robot: usize,
    /// True pose x, m.
    pub x: f64,
    /// True pose y, m.
    pub y: f64,
    /// True heading, rad.
    pub theta: f64,
    /// Applied forward speed, m/s.
    pub v: f64,
    /// Applied yaw rate, rad/s.
    pub omega: f64,
    /// Mode after the tick.
    pub mode: Mode,
    /// Formation error (0 for leaders), m.
    pub formation_error: f64,
    /// The command sent this tick: the wheel speeds and the (v, omega) they give.
    pub command: DriveCommand,
    /// What the safety filter did to it.
    pub safety: SafetyOutcome,
    /// Distance from P to the nearest sensed obstacle boundary (or side of the map), m
    /// (infinite: nothing within the sensor's range).
    pub nearest_obstacle: f64,
}

/// A mode change of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionEvent {
    /// Time, s.
    pub time: f64,
    /// Robot index.
    pub robot: usize,
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// True position of the robot, m.
    pub position: Vec2,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The summary written to `metrics.json`.
    pub metrics: Metrics,
    /// Trace rows (robot-major within a tick).
    pub trace: Vec<TraceRow>,
    /// Every mode change.
    pub transitions: Vec<TransitionEvent>,
    /// Sub-goals of each robot (empty for followers).
    pub subgoals: Vec<Vec<Vec2>>,
    /// Every contact.
    pub collisions: Vec<Collision>,
    /// Time at which every leader had arrived, s.
    pub arrival_time: Option<f64>,
    /// Control period, s.
    pub period: f64,
}

/// A leader's mission and its roadmap, for replanning from where it stands when it stalls.
struct Replanner {
    planner: MissionPlanner,
    geometry: MapGeometry,
    robot: usize,
    subgoals: Vec<Vec2>,
    /// For each goal of the current plan, the index of its sub-goal.
    ends: Vec<usize>,
    /// Index in the mission's goals of the current plan's first goal (a replan plans only the
    /// goals not yet reached).
    first_goal: usize,
    /// The replans so far, and whether one more can help.
    replans: StallReplans,
}

impl Replanner {
    /// The first plan of leader `robot` (straight legs when the mission does not plan).
    fn new(cfg: &Config, robot: usize) -> Result<Self, RunError> {
        let r = &cfg.robots[robot];
        let planner = MissionPlanner::new(cfg, r).map_err(|e| RunError::Plan(format!("roadmap: {e}")))?;
        let geometry = MapGeometry::new(&cfg.map);
        let used = cfg.mission.plan.then_some(&planner);
        let start = r.start.ok_or_else(|| RunError::Plan(format!("robot `{}` has no start", r.id)))?;
        // From P, as every replan (the point the navigation law drives).
        let from = start.offset_point(r.params.robot.a);
        let (subgoals, ends) = planning::plan_legs(cfg, &geometry, r, used, from, &cfg.mission.goals)
            .map_err(|e| RunError::Plan(e.to_string()))?;
        Ok(Self { planner, geometry, robot, subgoals, ends, first_goal: 0, replans: StallReplans::default() })
    }

    /// Replans from where the leader's P stands (`fleet[leader]`, with every robot's P in
    /// `fleet`) through the goals not yet reached at sub-goal index `subgoal`, on the roadmap
    /// (also for a reactive mission: its stall falls back to the planner). An error is the
    /// reason to block ([`StallReplans::next`]).
    fn replan(&mut self, cfg: &Config, fleet: &[Vec2], subgoal: usize) -> Result<(), String> {
        let stall = cfg.robots[self.robot].params.nav.stall_ticks as f64 / cfg.control.rate_hz;
        self.replans = self.replans.next(fleet, self.robot, stall)?;
        let from = fleet[self.robot];
        // The current plan's goal at `subgoal`, as an index into the whole mission.
        let leg = self.ends.iter().position(|&e| e >= subgoal).unwrap_or(self.ends.len().saturating_sub(1));
        let first_goal = (self.first_goal + leg).min(cfg.mission.goals.len());
        let remaining = &cfg.mission.goals[first_goal..];
        let r = &cfg.robots[self.robot];
        let (subgoals, ends) = planning::plan_legs(cfg, &self.geometry, r, Some(&self.planner), from, remaining)
            .map_err(|e| {
                format!("no progress for {stall:.0} s and no path from ({:.2}, {:.2}): {e}", from.x, from.y)
            })?;
        tracing::info!(
            robot = r.id,
            replans = self.replans.count(),
            "no progress for {stall:.0} s: replanned from ({:.2}, {:.2})",
            from.x,
            from.y
        );
        self.subgoals = subgoals;
        self.ends = ends;
        self.first_goal = first_goal;
        Ok(())
    }
}

/// Robot `i`'s contacts by kind.
fn contact_counts(collisions: &[Collision], i: usize) -> ContactCounts {
    let mut c = ContactCounts::default();
    for k in collisions {
        match k.kind {
            CollisionKind::Obstacle(_) if k.robot == i => c.obstacle += 1,
            CollisionKind::Bounds if k.robot == i => c.bounds += 1,
            // A pair is listed once, under its lower index: it counts for both robots.
            CollisionKind::Robot(j) if k.robot == i || j == i => c.robot += 1,
            _ => {}
        }
    }
    c
}

/// Contacts of the whole run by kind, a robot-robot contact once per pair.
pub fn run_contact_counts(collisions: &[Collision]) -> ContactCounts {
    let mut c = ContactCounts::default();
    for k in collisions {
        match k.kind {
            CollisionKind::Obstacle(_) => c.obstacle += 1,
            CollisionKind::Bounds => c.bounds += 1,
            CollisionKind::Robot(_) => c.robot += 1,
        }
    }
    c
}

/// Sub-goals of every robot: the mission's goals for leaders (planned when the mission says so).
pub fn subgoals(cfg: &Config) -> Result<Vec<Vec<Vec2>>, RunError> {
    cfg.robots
        .iter()
        .map(|r| match r.role {
            Role::Leader => crate::planning::mission_subgoals(cfg, r).map_err(|e| RunError::Plan(e.to_string())),
            Role::Follower => Ok(Vec::new()),
        })
        .collect()
}

/// Runs `cfg`'s scenario to arrival (plus the settle time) or to its time limit;
/// `progress(t, limit)` every 200 ticks.
pub fn run_scenario(cfg: &Config, opts: &RunOptions, progress: impl FnMut(f64, f64)) -> Result<RunResult, RunError> {
    run_watched(cfg, opts, Watch::default(), progress)
}

/// [`run_scenario`] with a [`Watch`]: records for a live view, a flag that stops it early.
pub fn run_watched(
    cfg: &Config,
    opts: &RunOptions,
    mut watch: Watch<'_>,
    mut progress: impl FnMut(f64, f64),
) -> Result<RunResult, RunError> {
    let mut cfg = cfg.clone();
    if let Some(a) = opts.automaton {
        cfg.control.automaton = a;
        for r in &mut cfg.robots {
            r.params.automaton = a;
        }
    }
    if let Some(s) = opts.seed {
        cfg.sim.seed = s;
    }
    let mut world = SimWorld::new(&cfg)?;
    let mut replanners = (0..cfg.robots.len())
        .map(|i| (cfg.robots[i].role == Role::Leader).then(|| Replanner::new(&cfg, i)).transpose())
        .collect::<Result<Vec<_>, _>>()?;
    let mut goals: Vec<Vec<Vec2>> =
        replanners.iter().map(|r| r.as_ref().map_or_else(Vec::new, |r| r.subgoals.clone())).collect();
    let first_goals = goals.clone();
    let mut blocked: Option<String> = None;
    let n = cfg.robots.len();
    let mut controller = FleetController::new(&cfg.robot_setups(), &cfg.control_order());
    // A recording shows every follower's slot error, not only those that set a pace.
    controller.measure_slot_errors(watch.tap.is_some());
    let dt = cfg.control.period();
    let mut obs = vec![Observation::default(); n];
    let mut cmds = vec![RobotCommand::default(); n];
    let mut trace = Vec::new();
    let mut transitions = Vec::new();
    let mut err_sum = vec![0.0; n];
    let mut err_last = vec![0.0; n];
    let mut interventions = vec![0u64; n];
    let mut infeasible = vec![0u64; n];
    let mut ticks = 0usize;
    let mut arrival: Option<f64> = None;
    let mut end_of_mission: Option<f64> = None;
    let leaders: Vec<usize> = (0..n).filter(|&i| cfg.robots[i].role == Role::Leader).collect();
    let limit = cfg.scenario.time_limit;
    let wall = Instant::now();
    loop {
        let now = ticks as f64 * dt;
        for (i, o) in obs.iter_mut().enumerate() {
            o.is_new = false;
            if let Some(m) = world.measure(i) {
                let a = cfg.robots[i].params.robot.a;
                *o = Observation {
                    valid: true,
                    stamp: m.stamp,
                    pose: m.pose,
                    twist: m.twist,
                    obstacle: m.obstacle.map(|r| r.to_observation(&m.pose, a)),
                    boundaries: m.boundaries,
                    is_new: true,
                    unhealthy: false,
                };
            }
        }
        controller.tick(now, dt, &obs, &goals, &mut cmds);
        for (i, c) in cmds.iter().enumerate() {
            if let (Some(step), Some(r)) = (c.step.filter(|s| s.stalled), replanners[i].as_mut()) {
                let fleet: Vec<Vec2> =
                    obs.iter().zip(&cfg.robots).map(|(o, rc)| o.pose.offset_point(rc.params.robot.a)).collect();
                match r.replan(&cfg, &fleet, step.subgoal) {
                    Ok(()) => {
                        goals[i].clone_from(&r.subgoals);
                        controller.restart_leader(i);
                        if let (Some(tap), Some(list)) = (watch.tap.as_deref_mut(), GoalList::new(&goals[i])) {
                            tap.push_goals(now, i, &list);
                        }
                    }
                    Err(why) => {
                        tracing::warn!(robot = cfg.robots[i].id, "BLOCKED: {why}");
                        blocked.get_or_insert(format!("{}: {why}", cfg.robots[i].id));
                        controller.block(i);
                    }
                }
            }
            world.command(i, c.drive.wheels);
            match c.safety {
                SafetyOutcome::Modified => interventions[i] += 1,
                SafetyOutcome::Braked => {
                    interventions[i] += 1;
                    infeasible[i] += 1;
                }
                SafetyOutcome::Off | SafetyOutcome::Nominal => {}
            }
            if let Some(t) = c.step.and_then(|s| s.transition) {
                let p = world.true_pose(i);
                let fault = c.step.and_then(|s| s.fault);
                tracing::debug!(robot = cfg.robots[i].id, ?fault, "{:.2} s: {} -> {}", now, t.from.name(), t.to.name());
                transitions.push(TransitionEvent { time: now, robot: i, from: t.from, to: t.to, position: p.origin() });
            }
        }
        if let Some(tap) = watch.tap.as_deref_mut() {
            tap.push_tick(now, &controller, &obs, &cmds);
        }
        world.advance(dt);
        ticks += 1;
        let t = ticks as f64 * dt;
        if opts.realtime {
            let due = wall + Duration::from_secs_f64(t);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        for i in 0..n {
            let e = formation_error(&cfg, &world, i);
            err_sum[i] += e * e;
            err_last[i] = e;
            if opts.trace_every > 0 && (ticks - 1).is_multiple_of(opts.trace_every) {
                let p = world.true_pose(i);
                let u = world.true_twist(i);
                trace.push(TraceRow {
                    time: t,
                    robot: i,
                    x: p.x,
                    y: p.y,
                    theta: p.theta,
                    v: u.v,
                    omega: u.omega,
                    mode: cmds[i].mode(),
                    formation_error: e,
                    command: cmds[i].drive,
                    safety: cmds[i].safety,
                    nearest_obstacle: obs[i].boundaries.as_slice().first().map_or(f64::INFINITY, |b| b.distance),
                });
            }
        }
        if arrival.is_none() && leaders.iter().all(|&i| controller.mode(i) == Mode::Arrived) {
            arrival = Some(t);
        }
        let stopped = |m: Mode| matches!(m, Mode::Arrived | Mode::Blocked);
        if end_of_mission.is_none() && leaders.iter().all(|&i| stopped(controller.mode(i))) {
            end_of_mission = Some(t);
        }
        if ticks.is_multiple_of(200) {
            progress(t, limit);
        }
        let settled = end_of_mission.is_some_and(|a| t >= a + opts.settle_time);
        let interrupted = watch.stop.is_some_and(|s| s.load(Ordering::Relaxed));
        if settled || interrupted || t >= limit - 1e-9 {
            break;
        }
    }
    let sim_time = ticks as f64 * dt;
    let robots = (0..n)
        .map(|i| {
            let times: Vec<f64> = transitions.iter().filter(|e| e.robot == i).map(|e| e.time).collect();
            let stats = chatter_stats(&times, 5, 1.0);
            RobotMetrics {
                id: cfg.robots[i].id.clone(),
                role: cfg.robots[i].role.name().to_string(),
                formation_error_final_m: err_last[i],
                formation_error_rms_m: (err_sum[i] / ticks.max(1) as f64).sqrt(),
                min_obstacle_clearance_m: world.min_obstacle_clearance(i).min(world.min_bounds_clearance(i)),
                min_robot_clearance_m: world.min_robot_clearance(i),
                min_bounds_clearance_m: world.min_bounds_clearance(i),
                collisions: world.collision_count(i),
                contacts: contact_counts(world.collisions(), i),
                safety_interventions: interventions[i],
                safety_infeasible: infeasible[i],
                mode_transitions: stats.transitions,
                zeno_bursts: stats.bursts,
                max_transitions_per_s: stats.max_in_window,
                path_length_m: world.path_length(i),
            }
        })
        .collect();
    let metrics = Metrics {
        scenario: cfg.scenario.name.clone(),
        goal_reached: arrival.is_some(),
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        automaton: match cfg.control.automaton {
            AutomatonKind::Sliding => "sliding",
            AutomatonKind::Naive => "naive",
        }
        .to_string(),
        seed: cfg.sim.seed,
        rate_hz: cfg.control.rate_hz,
        arrival_time_s: arrival,
        blocked,
        robots,
    };
    Ok(RunResult {
        metrics,
        trace,
        transitions,
        subgoals: first_goals,
        collisions: world.collisions().to_vec(),
        arrival_time: arrival,
        period: dt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::MAX_REPLANS;

    /// A leader alone on an open site with three goals.
    const THREE_GOALS: &str = r#"
[fleet]
name = "replan"

[[robots]]
id = "leader"
role = "leader"
start = [2.0, 2.0, 0.0]

[map.bounds]
min = [0.0, 0.0]
max = [30.0, 20.0]

[[map.obstacles]]
circle = { center = [15.0, 10.0], radius = 1.0 }

[mission]
goals = [[8.0, 4.0], [20.0, 6.0], [26.0, 16.0]]
plan = true
"#;

    #[test]
    fn every_replan_plans_only_the_goals_not_yet_reached() {
        let cfg = formation_config::load_str(THREE_GOALS, "replan.toml", None).unwrap();
        let mut r = Replanner::new(&cfg, 0).unwrap();
        assert_eq!(r.ends.len(), 3);
        let last = *cfg.mission.goals.last().unwrap();
        // Stalls on the way to the third goal, again and again: each replan keeps to that goal
        // (an earlier replanner went back through the first two from the second replan on).
        // Each stall is somewhere else (a stall where the last replan found the fleet blocks).
        for k in 1..=MAX_REPLANS {
            let subgoal = *r.ends.last().unwrap();
            r.replan(&cfg, &[Vec2::new(17.0 + 1.5 * k as f64, 9.0)], subgoal).unwrap();
            assert_eq!(r.ends.len(), 1, "replan {k}: {:?}", r.subgoals);
            assert_eq!(*r.subgoals.last().unwrap(), last, "replan {k}");
            assert_eq!(r.first_goal, 2, "replan {k}");
        }
        let subgoal = *r.ends.last().unwrap();
        let why = r.replan(&cfg, &[Vec2::new(22.0, 12.0)], subgoal).unwrap_err();
        assert!(why.contains("after 5 replans"), "{why}");
    }

    #[test]
    fn stalls_with_the_fleet_where_a_replan_found_it_block() {
        let cfg = formation_config::load_str(THREE_GOALS, "replan.toml", None).unwrap();
        let mut r = Replanner::new(&cfg, 0).unwrap();
        let subgoal = *r.ends.last().unwrap();
        r.replan(&cfg, &[Vec2::new(22.0, 9.0)], subgoal).unwrap();
        let subgoal = *r.ends.last().unwrap();
        r.replan(&cfg, &[Vec2::new(22.4, 9.3)], subgoal).unwrap();
        let subgoal = *r.ends.last().unwrap();
        let why = r.replan(&cfg, &[Vec2::new(21.9, 8.8)], subgoal).unwrap_err();
        assert_eq!(why, "no progress for 20 s; the fleet stood still since the replan at (22.0, 9.0)");
    }

    #[test]
    fn a_replan_on_the_second_leg_keeps_the_second_and_third_goals() {
        let cfg = formation_config::load_str(THREE_GOALS, "replan.toml", None).unwrap();
        let mut r = Replanner::new(&cfg, 0).unwrap();
        // Stalled before the second goal: the plan goes through goals 2 and 3.
        let subgoal = r.ends[0] + 1;
        r.replan(&cfg, &[Vec2::new(12.0, 5.0)], subgoal).unwrap();
        assert_eq!((r.first_goal, r.ends.len()), (1, 2));
        assert_eq!(r.subgoals[r.ends[0]], cfg.mission.goals[1]);
        // Then stalled before the third: only goal 3 is left.
        let subgoal = r.ends[1];
        r.replan(&cfg, &[Vec2::new(21.0, 8.0)], subgoal).unwrap();
        assert_eq!((r.first_goal, r.ends.len()), (2, 1));
    }
}
