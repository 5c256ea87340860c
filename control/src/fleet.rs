//! One control tick for a whole fleet: every robot's automaton, law and drive limits.
//!
//! The controller is built once (all allocation happens in [`FleetController::new`]); a tick
//! reads observations, writes commands into caller-provided slots and allocates nothing.

use crate::automaton::{
    FollowerAutomaton, FollowerInput, FormationSpec, LeaderAutomaton, LeaderInput, LeaderView, Mode, StepOutput,
};
use crate::drive::{DriveCommand, DriveLimiter, limit_point_speed};
use crate::kinematics::{Frame, Pose, Twist};
use crate::laws::LeaderState;
use crate::laws::obstacle::ObstacleObs;
use crate::pace::pace;
use crate::params::Params;
use crate::safety::neighbours::NeighbourGrid;
use crate::safety::{BoundarySet, Lagging, Neighbour, ReachModel, SafetyInput, SafetyOutcome, filter};
use crate::vec2::Vec2;

/// Side of the neighbour grid's cells, m: somewhat less than the distance within which another
/// robot can constrain a command (two reaches and the speeds over the barrier gain), so that a
/// query's runs of cells hold few robots beyond its radius (`neighbour_grid_query`: 1.5 m 40 ns,
/// 1.0 m 36 ns, 0.75 m 37 ns).
const GRID_CELL: f64 = 1.0;

/// How one robot is controlled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobotRole {
    /// Navigates the mission's sub-goals.
    Leader,
    /// Keeps `spec` relative to the robots at these indices (leader 2 only for l-l).
    Follower {
        /// The slot.
        spec: FormationSpec,
        /// Indices of leader 1 and leader 2.
        leaders: [Option<usize>; 2],
    },
}

/// Configuration of one robot's controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSetup {
    /// Gains, limits and thresholds.
    pub params: Params,
    /// Leader or follower.
    pub role: RobotRole,
}

/// The newest state of one robot, as the loop holds it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    /// False until a first state arrived.
    pub valid: bool,
    /// Time the state refers to, s (same clock as `now` of [`FleetController::tick`]).
    pub stamp: f64,
    /// Measured pose.
    pub pose: Pose,
    /// Applied velocity.
    pub twist: Twist,
    /// Nearest obstacle in the map frame, if one is within range (what the automaton sees).
    pub obstacle: Option<ObstacleObs>,
    /// The nearest obstacle-boundary pieces and map sides, normals in the robot frame (what the
    /// safety filter sees).
    pub boundaries: BoundarySet,
    /// The state arrived since the previous tick.
    pub is_new: bool,
    /// The source reports itself unhealthy (link loss, EKF not ready): treat as stale.
    pub unhealthy: bool,
}

/// What the tick decided for one robot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotCommand {
    /// Limited wheel speeds and the (v, omega) they give.
    pub drive: DriveCommand,
    /// The automaton's output (mode, raw command, events).
    pub step: Option<StepOutput>,
    /// What the safety filter did to the command.
    pub safety: SafetyOutcome,
}

impl RobotCommand {
    /// Mode after the tick (IDLE before the first tick).
    pub fn mode(&self) -> Mode {
        self.step.map_or(Mode::Idle, |s| s.mode)
    }
}

#[derive(Debug, Clone, Copy)]
enum Automaton {
    Leader(LeaderAutomaton),
    Follower { automaton: FollowerAutomaton, leaders: [Option<usize>; 2] },
}

/// The response time of a robot's vehicle when it lags its set-points (None: it follows them).
fn lag_of(params: &Params) -> Option<f64> {
    (!params.vehicle.is_ideal()).then(|| params.vehicle.response_time())
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    params: Params,
    /// The parameter-only part of the robot's reach.
    reach: ReachModel,
    /// Its vehicle lags its set-points (`params.vehicle` is not ideal): its
    /// [`crate::vehicle::VehicleModel::response_time`], s.
    lag: Option<f64>,
    automaton: Automaton,
    limiter: DriveLimiter,
    /// What the safety filter did to its last command.
    last_safety: SafetyOutcome,
}

/// The fleet's automata and limiters, stepped in leader-before-follower order.
#[derive(Debug, Clone)]
pub struct FleetController {
    slots: Vec<Slot>,
    order: Vec<usize>,
    /// Robots some follower keeps its slot relative to.
    leaders: Vec<usize>,
    /// Per robot: how its followers see it this tick (filled for `leaders` only).
    views: Vec<Option<LeaderView>>,
    /// Per robot: its offset point and reach this tick, for the safety filter (None: no state).
    reaches: Vec<Option<Neighbour>>,
    /// Per robot: its [`crate::safety::Reach::turn_drift`] this tick, m (with its reach).
    turn_drifts: Vec<f64>,
    /// Per robot: its measured pose with its heading this tick (None: no usable pose).
    frames: Vec<Option<Frame>>,
    /// Per robot: the pace it keeps this tick ([`crate::pace`]; 1 but for leaders whose
    /// followers are far from their slots).
    paces: Vec<f64>,
    /// Per robot: its distance from its slot at the start of this tick, m (0 for a leader,
    /// NaN for a follower whose own or leaders' pose is unknown, or that sets no pace while
    /// `measure_slot_errors` is off).
    slot_errors: Vec<f64>,
    /// Measure every follower's slot error, not only those that set their leader's pace.
    measure_slot_errors: bool,
    /// Some robot runs the safety filter (else the reaches and the grid are not computed).
    any_filter: bool,
    /// The largest reach of the fleet this tick, m.
    fleet_reach: f64,
    /// The largest measured P speed of the fleet this tick, m/s.
    fleet_speed: f64,
    /// The offset points of the fleet, for each robot's nearest neighbours.
    grid: NeighbourGrid,
    /// Every robot brakes to a stop at its wheel-acceleration limit (a disarmed fleet); the
    /// automata keep stepping, so modes and formation errors stay current.
    halted: bool,
}

impl FleetController {
    /// Builds a controller; `order` lists robot indices with every leader before its followers.
    /// Followers start in FORMATION and fall back to FAILSAFE if their leaders are stale.
    pub fn new(setups: &[RobotSetup], order: &[usize]) -> Self {
        let slots = setups
            .iter()
            .map(|s| Slot {
                params: s.params,
                reach: ReachModel::new(&s.params.robot, &s.params.safety, &s.params.vehicle),
                lag: lag_of(&s.params),
                automaton: match s.role {
                    RobotRole::Leader => Automaton::Leader(LeaderAutomaton::new()),
                    RobotRole::Follower { spec, leaders } => {
                        Automaton::Follower { automaton: FollowerAutomaton::in_formation(spec), leaders }
                    }
                },
                limiter: DriveLimiter::new(),
                last_safety: SafetyOutcome::Off,
            })
            .collect::<Vec<_>>();
        let mut leaders: Vec<usize> = setups
            .iter()
            .filter_map(|s| match s.role {
                RobotRole::Follower { leaders, .. } => Some(leaders),
                RobotRole::Leader => None,
            })
            .flatten()
            .flatten()
            .collect();
        leaders.sort_unstable();
        leaders.dedup();
        let views = vec![None; slots.len()];
        let grid = NeighbourGrid::new(slots.len(), GRID_CELL);
        let reaches = vec![None; slots.len()];
        let turn_drifts = vec![0.0; slots.len()];
        let frames = vec![None; slots.len()];
        let paces = vec![1.0; slots.len()];
        let slot_errors = vec![0.0; slots.len()];
        let any_filter = slots.iter().any(|s| s.params.safety.enabled);
        Self {
            slots,
            order: order.to_vec(),
            leaders,
            views,
            reaches,
            turn_drifts,
            frames,
            paces,
            slot_errors,
            measure_slot_errors: false,
            any_filter,
            fleet_reach: 0.0,
            fleet_speed: 0.0,
            grid,
            halted: false,
        }
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// True without robots.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Restarts every leader's mission from its first sub-goal.
    pub fn start_mission(&mut self) {
        for s in &mut self.slots {
            if let Automaton::Leader(l) = &mut s.automaton {
                l.start_mission();
            }
        }
    }

    /// Restarts leader `i`'s mission from its first sub-goal (after a replan); followers are
    /// left alone.
    pub fn restart_leader(&mut self, i: usize) {
        if let Automaton::Leader(l) = &mut self.slots[i].automaton {
            l.start_mission();
        }
    }

    /// Halts (true) or releases (false) the whole fleet: while halted every robot's nominal
    /// command is a stop, braked at its wheel-acceleration limit and still passed through the
    /// safety filter.
    pub fn set_halted(&mut self, halted: bool) {
        self.halted = halted;
    }

    /// True while the fleet is halted (see [`FleetController::set_halted`]).
    pub fn halted(&self) -> bool {
        self.halted
    }

    /// Stops leader `i` in BLOCKED until its next mission; followers are left alone.
    pub fn block(&mut self, i: usize) {
        if let Automaton::Leader(l) = &mut self.slots[i].automaton {
            l.block();
        }
    }

    /// Current mode of robot `i`.
    pub fn mode(&self, i: usize) -> Mode {
        match &self.slots[i].automaton {
            Automaton::Leader(l) => l.mode(),
            Automaton::Follower { automaton, .. } => automaton.mode(),
        }
    }

    /// Parameters of robot `i`.
    pub fn params(&self, i: usize) -> &Params {
        &self.slots[i].params
    }

    /// Replaces the parameters of robot `i` (validated by the caller).
    pub fn set_params(&mut self, i: usize, params: Params) {
        self.slots[i].params = params;
        self.slots[i].reach = ReachModel::new(&params.robot, &params.safety, &params.vehicle);
        self.slots[i].lag = lag_of(&params);
        self.any_filter = self.slots.iter().any(|s| s.params.safety.enabled);
    }

    /// Replaces the formation slot of follower `i`; leaders are ignored.
    pub fn set_formation(&mut self, i: usize, spec: FormationSpec) {
        if let Automaton::Follower { automaton, .. } = &mut self.slots[i].automaton {
            automaton.set_spec(spec);
        }
    }

    /// Robot `i`'s distance from its slot at the start of the last tick, m: 0 for a leader,
    /// NaN for a follower whose own or leaders' pose was unknown. Measured for the followers in
    /// FORMATION that the safety filter did not hold (they set their leader's pace), and for
    /// every follower after [`FleetController::measure_slot_errors`]`(true)`.
    pub fn slot_error(&self, i: usize) -> f64 {
        self.slot_errors[i]
    }

    /// Measures every follower's slot error each tick (a recording wants them all), or only
    /// those the leaders' pace needs (the default).
    pub fn measure_slot_errors(&mut self, all: bool) {
        self.measure_slot_errors = all;
    }

    /// The formation slot of follower `i`.
    pub fn formation(&self, i: usize) -> Option<FormationSpec> {
        match &self.slots[i].automaton {
            Automaton::Follower { automaton, .. } => Some(automaton.spec()),
            Automaton::Leader(_) => None,
        }
    }

    /// One control tick at time `now` (s) with period `dt`. `goals[i]` are robot `i`'s
    /// sub-goals (used by leaders). Writes one command per robot into `out`.
    ///
    /// Allocation-free. Panics only if the slices are shorter than the fleet.
    pub fn tick<G: AsRef<[Vec2]>>(
        &mut self,
        now: f64,
        dt: f64,
        observations: &[Observation],
        goals: &[G],
        out: &mut [RobotCommand],
    ) {
        self.begin_tick(now, dt, observations);
        for k in 0..self.order.len() {
            let i = self.order[k];
            out[i] = self.step_robot(i, now, dt, &observations[i], goals[i].as_ref());
        }
    }

    /// The first half of [`FleetController::tick`]: how every follower sees its leaders this
    /// tick, dead-reckoned once per leader from `observations`, and where every robot is for
    /// the others' safety filters (its offset point and reach, in a neighbour grid).
    ///
    /// After it, the robots are independent: [`FleetController::step_robot`] may run them in any
    /// order (a follower uses its leader's observed state, not the leader's new command), for
    /// example interleaved with writing each command into a loaned sample.
    pub fn begin_tick(&mut self, now: f64, dt: f64, observations: &[Observation]) {
        self.fleet_reach = 0.0;
        self.fleet_speed = 0.0;
        for (i, (slot, ob)) in self.slots.iter().zip(observations).enumerate() {
            let frame = (ob.valid && ob.pose.is_finite()).then(|| Frame::new(ob.pose));
            self.frames[i] = frame;
            self.reaches[i] = frame.filter(|_| self.any_filter).map(|frame| {
                let w = slot.limiter.wheels();
                let age = if ob.unhealthy { f64::INFINITY } else { now - ob.stamp };
                let a = slot.params.robot.a;
                let velocity = frame.offset_point_velocity(a, ob.twist);
                let parts = match slot.lag {
                    None => slot.reach.reach(w, age, dt),
                    Some(_) => slot.reach.reach_lagging(w, velocity.norm(), age, dt),
                };
                self.turn_drifts[i] = parts.turn_drift;
                let reach = parts.total();
                self.fleet_reach = self.fleet_reach.max(reach);
                self.fleet_speed = self.fleet_speed.max(velocity.norm_squared());
                Neighbour { point: frame.offset_point(a), reach, velocity }
            });
        }
        // The squares' maximum, then one root.
        self.fleet_speed = self.fleet_speed.sqrt();
        self.update_paces();
        if self.any_filter {
            self.grid.rebuild(&self.reaches);
        }
        for &j in &self.leaders {
            let lo = &observations[j];
            self.views[j] = lo.valid.then(|| {
                let age = if lo.unhealthy { f64::INFINITY } else { (now - lo.stamp).max(0.0) };
                LeaderView::new(LeaderState { pose: lo.pose, twist: lo.twist }, age, lo.is_new)
            });
        }
    }

    /// Each follower's slot error and each leader's pace from its followers' slot errors in
    /// this tick's frames.
    fn update_paces(&mut self) {
        self.paces.fill(1.0);
        for (i, slot) in self.slots.iter().enumerate() {
            let Automaton::Follower { automaton, leaders } = &slot.automaton else { continue };
            self.slot_errors[i] = f64::NAN;
            // A follower going round an obstacle (AVOID, SLIDE), stopped by its failsafe, or held
            // back by its safety filter (another robot or an obstacle in its way) is not helped
            // by a slower leader: its error is measured only when asked for.
            let sets_pace = automaton.mode() == Mode::Formation && !slot.last_safety.intervened();
            let (true, Some(me)) = (sets_pace || self.measure_slot_errors, &self.frames[i]) else { continue };
            let frame = |j: Option<usize>| j.and_then(|j| self.frames[j].as_ref());
            let p = me.offset_point(slot.params.robot.a);
            let Some(error) = automaton.slot_error(p, [frame(leaders[0]), frame(leaders[1])]) else { continue };
            self.slot_errors[i] = error;
            if !sets_pace {
                continue;
            }
            for &j in leaders.iter().flatten() {
                if matches!(self.slots[j].automaton, Automaton::Leader(_)) {
                    self.paces[j] = self.paces[j].min(pace(error, &self.slots[j].params.nav));
                }
            }
        }
    }

    /// Robot `i`'s automaton, law and drive limits for the tick begun by
    /// [`FleetController::begin_tick`] at `now`; `obs` is its own observation, `goals` its
    /// sub-goals.
    #[inline]
    pub fn step_robot(&mut self, i: usize, now: f64, dt: f64, obs: &Observation, goals: &[Vec2]) -> RobotCommand {
        // Field by field: the slot is borrowed mutably beside the others.
        let world = Surroundings::of(
            &self.grid,
            &self.frames,
            (&self.reaches, &self.turn_drifts),
            &self.paces,
            (self.fleet_reach, self.fleet_speed),
            i,
        );
        self.slots[i].step(&self.views, &world, self.halted, now, dt, obs, goals)
    }

    /// Where the others are, as robot `i`'s safety filter needs it.
    #[inline]
    fn world(&self, i: usize) -> Surroundings<'_> {
        let fleet = (self.fleet_reach, self.fleet_speed);
        Surroundings::of(&self.grid, &self.frames, (&self.reaches, &self.turn_drifts), &self.paces, fleet, i)
    }

    /// What [`FleetController::step_robot`] would return now (with the leader views of the
    /// last [`FleetController::begin_tick`]), computed on a copy of robot `i`'s automaton and
    /// limiter: nothing changes. A loop that waits for its states can rehearse with the last
    /// ones, so that the real step finds its code and data in the caches.
    #[inline]
    pub fn rehearse_robot(&self, i: usize, now: f64, dt: f64, obs: &Observation, goals: &[Vec2]) -> RobotCommand {
        let mut copy = self.slots[i];
        copy.step(&self.views, &self.world(i), self.halted, now, dt, obs, goals)
    }
}

/// Robot `i`'s view of the rest of the fleet in one tick.
struct Surroundings<'a> {
    grid: &'a NeighbourGrid,
    /// The robot's pose and heading as `begin_tick` saw it (None: no usable pose).
    frame: Option<Frame>,
    me: Option<Neighbour>,
    /// Its [`crate::safety::Reach::turn_drift`] this tick, m.
    turn_drift: f64,
    index: usize,
    fleet_reach: f64,
    fleet_speed: f64,
    /// The pace it keeps ([`crate::pace`]).
    pace: f64,
}

impl<'a> Surroundings<'a> {
    /// Robot `i`'s surroundings from the controller's per-tick data: `reaches` the robots'
    /// points and reaches with their turn drifts, `fleet` the fleet's largest reach and speed.
    #[inline]
    fn of(
        grid: &'a NeighbourGrid,
        frames: &[Option<Frame>],
        reaches: (&[Option<Neighbour>], &[f64]),
        paces: &[f64],
        fleet: (f64, f64),
        i: usize,
    ) -> Self {
        let (me, turn_drift, frame, pace) = (reaches.0[i], reaches.1[i], frames[i], paces[i]);
        Self { grid, frame, me, turn_drift, index: i, fleet_reach: fleet.0, fleet_speed: fleet.1, pace }
    }
}

impl Slot {
    /// One step of this robot; `views` are the leaders as [`FleetController::begin_tick`] saw
    /// them; a `halted` robot's nominal command is a stop.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        views: &[Option<LeaderView>],
        world: &Surroundings<'_>,
        halted: bool,
        now: f64,
        dt: f64,
        ob: &Observation,
        goals: &[Vec2],
    ) -> RobotCommand {
        let age = if ob.valid && !ob.unhealthy { now - ob.stamp } else { f64::INFINITY };
        let step = match &mut self.automaton {
            Automaton::Leader(l) => {
                let input = LeaderInput { pose: ob.pose, data_age: age, obstacle: ob.obstacle, goals };
                l.step(&input, &self.params)
            }
            Automaton::Follower { automaton, leaders } => {
                let view = |j: Option<usize>| views[j?].as_ref();
                // begin_tick computed the heading of every robot with a usable pose.
                let frame = world.frame.unwrap_or_else(|| Frame::new(ob.pose));
                let input = FollowerInput {
                    frame,
                    data_age: age,
                    obstacle: ob.obstacle,
                    leaders: [view(leaders[0]), view(leaders[1])],
                };
                automaton.step(&input, &self.params)
            }
        };
        // Within the point-speed limit (direction kept), a leader keeps its followers' pace, and
        // every robot keeps to what its vehicle can follow.
        let robot = &self.params.robot;
        let wanted = if halted { Twist::default() } else { limit_point_speed(step.twist, robot) };
        let paced = Twist::new(wanted.v * world.pace, wanted.omega * world.pace);
        let wanted = if self.params.unshaped {
            paced
        } else {
            self.params.vehicle.followable(paced, robot.a, robot.max_point_speed)
        };
        let nominal = self.limiter.limit(wanted, &self.params.robot, dt);
        let (drive, safety) = match (world.me, &world.frame) {
            (Some(me), Some(frame)) if self.params.safety.enabled && step.mode != Mode::Failsafe => {
                let input = SafetyInput {
                    me: world.index,
                    frame,
                    reach: me.reach,
                    turn_drift: world.turn_drift,
                    lagging: self.lag.map(|response_time| Lagging { ramp: self.reach.ramp_drift(dt), response_time }),
                    velocity: me.velocity,
                    boundaries: &ob.boundaries,
                    fleet_reach: world.fleet_reach,
                    fleet_speed: world.fleet_speed,
                };
                filter(nominal, &self.limiter, &input, world.grid, &self.params.robot, &self.params.safety, dt)
            }
            _ => (nominal, SafetyOutcome::Off),
        };
        self.limiter.commit(&drive);
        self.last_safety = safety;
        RobotCommand { drive, step: Some(step), safety }
    }
}
