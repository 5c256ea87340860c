//! Lock-step simulation of a scenario.

use super::metrics::{ContactCounts, Metrics, RobotMetrics, formation_error};
use formation_config::{Config, Role};
use formation_control::automaton::Mode;
use formation_control::chatter::chatter_stats;
use formation_control::fleet::{FleetController, Observation, RobotCommand};
use formation_control::params::AutomatonKind;
use formation_control::safety::SafetyOutcome;
use formation_control::vec2::Vec2;
use formation_sim::{Collision, CollisionKind, SimError, SimWorld};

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
}

impl Default for RunOptions {
    fn default() -> Self {
        Self { automaton: None, seed: None, settle_time: 5.0, trace_every: 1 }
    }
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

/// Robot `i`'s contacts by kind.
fn contact_counts(collisions: &[Collision], i: usize) -> ContactCounts {
    let mut c = ContactCounts::default();
    for k in collisions.iter().filter(|k| k.robot == i) {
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

/// Runs `cfg`'s scenario to arrival (plus the settle time) or to its time limit.
pub fn run_scenario(
    cfg: &Config,
    opts: &RunOptions,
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
    let goals = subgoals(&cfg)?;
    let goal_refs: Vec<&[Vec2]> = goals.iter().map(|g| g.as_slice()).collect();
    let n = cfg.robots.len();
    let mut controller = FleetController::new(&cfg.robot_setups(), &cfg.control_order());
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
    let leaders: Vec<usize> = (0..n).filter(|&i| cfg.robots[i].role == Role::Leader).collect();
    let limit = cfg.scenario.time_limit;
    let wall = std::time::Instant::now();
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
        controller.tick(now, dt, &obs, &goal_refs, &mut cmds);
        for (i, c) in cmds.iter().enumerate() {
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
                transitions.push(TransitionEvent { time: now, robot: i, from: t.from, to: t.to, position: p.origin() });
            }
        }
        world.advance(dt);
        ticks += 1;
        let t = ticks as f64 * dt;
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
                });
            }
        }
        if arrival.is_none() && leaders.iter().all(|&i| controller.mode(i) == Mode::Arrived) {
            arrival = Some(t);
        }
        if ticks.is_multiple_of(200) {
            progress(t, limit);
        }
        let settled = arrival.is_some_and(|a| t >= a + opts.settle_time);
        if settled || t >= limit - 1e-9 {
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
        blocked: None,
        robots,
    };
    Ok(RunResult {
        metrics,
        trace,
        transitions,
        subgoals: goals,
        collisions: world.collisions().to_vec(),
        arrival_time: arrival,
        period: dt,
    })
}
