//! The control loop over the channels: newest states in, the fleet tick, commands out.
//!
//! Everything is allocated in [`ControlLoop::new`]; [`ControlLoop::ingest`] allocates nothing
//! and the fleet tick in [`ControlLoop::compute_and_publish`] allocates nothing (tested with a
//! counting allocator). Publishing loans one iceoryx2 sample per robot, which in iceoryx2 0.10
//! costs one small allocation per sample inside iceoryx2 (see ARCHITECTURE.md): one per robot in
//! the per-robot channel layout, one per tick in the fleet layout.

use super::events::LoopEvent;
use super::goal_port::{
    LoopReport, LoopRequest, LoopSide, MAX_SUBGOALS, Outcome, Reason, Reply, RobotReport, Ticketed,
};
use super::systemd::LoopHealth;
use super::timing::Timing;
use crate::record::live::RecordTap;
use formation_config::Config;
use formation_control::automaton::{Mode, Transition};
use formation_control::error::ControlError;
use formation_control::fleet::{FleetController, Observation, RobotCommand};
use formation_control::kinematics::{Pose, Twist};
use formation_control::laws::obstacle::ObstacleObs;
use formation_control::safety::SafetyOutcome;
use formation_control::vec2::Vec2;
use formation_hal::channels::{ChannelError, Channels, Publisher};
use formation_hal::ports::LoopPorts;
use formation_hal::wire::{
    BLOCKED_REASON_BYTES, CommandMsg, MAX_STATUS_ROBOTS, NO_ROBOT, StatusMsg, command_flags, state_flags,
};
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// The control loop of a fleet.
pub struct ControlLoop {
    ports: LoopPorts,
    status: Publisher<StatusMsg>,
    controller: FleetController,
    offsets: Vec<f64>,
    observations: Vec<Observation>,
    commands_out: Vec<RobotCommand>,
    state_seq: Vec<u64>,
    state_publish_ns: Vec<u64>,
    fresh_state: Vec<bool>,
    /// Per robot: its observation is new and the robot not stepped since.
    unstepped: Vec<bool>,
    fresh_count: usize,
    fresh_after_ns: u64,
    command_seq: Vec<u64>,
    goals: Vec<Vec<Vec2>>,
    leaders: Vec<usize>,
    epoch_ns: u64,
    period_s: f64,
    events: rtrb::Producer<LoopEvent>,
    dropped_events: u64,
    status_msg: StatusMsg,
    health: Arc<LoopHealth>,
    goal_port: Option<LoopSide>,
    paused: bool,
    no_goals: Vec<Vec<Vec2>>,
    /// The robot [`ControlLoop::rehearse_next`] rehearses next.
    rehearsal: usize,
    /// The recording of every tick, if one was asked for (`run --record`).
    record: Option<RecordTap>,
    /// Timing statistics of the ticks run so far.
    pub timing: Timing,
}

impl ControlLoop {
    /// Opens the ports of every robot of `cfg` and builds the controller. `goals[i]` are robot
    /// `i`'s sub-goals (empty for followers).
    pub fn new(
        cfg: &Config,
        channels: &Channels,
        goals: Vec<Vec<Vec2>>,
        events: rtrb::Producer<LoopEvent>,
        health: Arc<LoopHealth>,
        epoch_ns: u64,
    ) -> Result<Self, ChannelError> {
        let n = cfg.robots.len();
        let ids: Vec<&str> = cfg.robots.iter().map(|r| r.id.as_str()).collect();
        let ports = LoopPorts::open(channels, cfg.control.channel_layout, &ids)?;
        let status = channels.status_publisher()?;
        let leaders = (0..n).filter(|&i| cfg.robots[i].formation.is_none()).collect();
        let mut goals = goals;
        goals.resize_with(n, Vec::new);
        for g in &mut goals {
            g.reserve(MAX_SUBGOALS.saturating_sub(g.len()));
        }
        Ok(Self {
            ports,
            status,
            controller: {
                let mut c = FleetController::new(&cfg.robot_setups(), &cfg.control_order());
                // Held until a ground station arms the fleet.
                c.set_halted(cfg.goal_server.start_disarmed);
                c
            },
            offsets: cfg.robots.iter().map(|r| r.params.robot.a).collect(),
            observations: vec![Observation::default(); n],
            commands_out: vec![RobotCommand::default(); n],
            state_seq: vec![0; n],
            state_publish_ns: vec![0; n],
            fresh_state: vec![false; n],
            unstepped: vec![false; n],
            fresh_count: 0,
            fresh_after_ns: 0,
            command_seq: vec![0; n],
            goals,
            leaders,
            epoch_ns,
            period_s: cfg.control.period(),
            events,
            dropped_events: 0,
            status_msg: StatusMsg::default(),
            health,
            goal_port: None,
            paused: false,
            no_goals: vec![Vec::new(); n],
            rehearsal: 0,
            record: None,
            timing: Timing::new(),
        })
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.observations.len()
    }

    /// True without robots.
    pub fn is_empty(&self) -> bool {
        self.observations.is_empty()
    }

    /// The newest observation of robot `i` (its `is_new` is true from the ingest of a new
    /// state until the robot is stepped).
    pub fn observation(&self, i: usize) -> &Observation {
        &self.observations[i]
    }

    /// Mode of robot `i`.
    pub fn mode(&self, i: usize) -> Mode {
        self.controller.mode(i)
    }

    /// True when every leader has arrived.
    pub fn all_arrived(&self) -> bool {
        !self.leaders.is_empty() && self.leaders.iter().all(|&i| self.controller.mode(i) == Mode::Arrived)
    }

    /// Events that did not fit in the ring.
    pub fn dropped_events(&self) -> u64 {
        self.dropped_events
    }

    /// Replaces the sub-goals of robot `i` and restarts its mission (not in a tick:
    /// allocates); other leaders go on with theirs.
    pub fn set_goals(&mut self, i: usize, goals: Vec<Vec2>) {
        self.goals[i] = goals;
        self.controller.restart_leader(i);
    }

    /// The controller (parameters, slots).
    pub fn controller_mut(&mut self) -> &mut FleetController {
        &mut self.controller
    }

    fn secs(&self, ns: u64) -> f64 {
        secs_since(self.epoch_ns, ns)
    }

    /// Takes the newest state of every robot from the channels (a new tick).
    #[inline]
    pub fn ingest(&mut self) -> Result<(), ChannelError> {
        self.begin_tick(0);
        self.poll_states()
    }

    /// Starts a tick: no state is new yet; [`ControlLoop::fresh_count`] will count the robots
    /// whose state the HAL published at or after `fresh_after_ns`.
    ///
    /// [`ControlLoop::compute_and_publish`] clears each observation's `is_new` right after its
    /// robot is stepped, while the line is in the cache; here only the ones no tick stepped
    /// are cleared (a dense scan instead of a store into every observation).
    #[inline]
    pub fn begin_tick(&mut self, fresh_after_ns: u64) {
        for (o, unstepped) in self.observations.iter_mut().zip(self.unstepped.iter_mut()) {
            if std::mem::take(unstepped) {
                o.is_new = false;
            }
        }
        self.fresh_state.fill(false);
        self.fresh_after_ns = fresh_after_ns;
        self.fresh_count = 0;
    }

    /// Robots whose state of this tick (published at or after the time given to
    /// [`ControlLoop::begin_tick`]) has arrived.
    #[inline]
    pub fn fresh_count(&self) -> usize {
        self.fresh_count
    }

    /// Takes the states that arrived since the last poll into this tick's observations (may be
    /// called repeatedly while waiting for them).
    #[inline]
    pub fn poll_states(&mut self) -> Result<(), ChannelError> {
        let Self {
            ports,
            observations,
            fresh_state,
            unstepped,
            fresh_count,
            fresh_after_ns,
            state_seq,
            state_publish_ns,
            offsets,
            epoch_ns,
            ..
        } = self;
        ports.receive_states(|i, s| {
            // Only samples that arrived since the last call come here, but a repeat of the one
            // already used (an unchanged entry of a fleet sample) is skipped. A restarted HAL
            // counts from 1 again, so sequence numbers are compared for equality, not order.
            // Sequence 0 is an entry never written (a fleet sample of a HAL that has no state
            // of this robot yet): not a state at the origin.
            if s.seq == 0 || (s.seq == state_seq[i] && s.publish_ns == state_publish_ns[i]) {
                return;
            }
            // Counted once per robot and tick: a robot's earlier state this tick was older.
            let was_current = fresh_state[i] && state_publish_ns[i] >= *fresh_after_ns;
            state_seq[i] = s.seq;
            state_publish_ns[i] = s.publish_ns;
            *fresh_count += usize::from(!was_current && s.publish_ns >= *fresh_after_ns);
            fresh_state[i] = true;
            unstepped[i] = true;
            let pose = Pose::new(s.x, s.y, s.theta);
            let twist = Twist::new(s.v, s.omega);
            if !(pose.is_finite() && twist.is_finite()) {
                // No state: the last good one stands, its source taken as unhealthy (the robot
                // goes to FAILSAFE at once; the others' filters see it where it last was).
                observations[i].unhealthy = true;
                observations[i].is_new = false;
                return;
            }
            let obstacle = (s.flags & state_flags::OBSTACLE != 0).then(|| {
                ObstacleObs::from_range(
                    s.obstacle_id,
                    &pose,
                    offsets[i],
                    s.obstacle_distance,
                    s.obstacle_bearing,
                    s.obstacle_radius,
                )
            });
            observations[i] = Observation {
                valid: true,
                stamp: secs_since(*epoch_ns, s.stamp_ns),
                pose,
                twist,
                obstacle,
                boundaries: s.boundaries(),
                is_new: true,
                unhealthy: s.flags & state_flags::HEALTHY == 0,
            };
        })
    }

    /// Rehearses the next robot's step (in turn) with its last observation at `now_ns`,
    /// changing nothing (see [`FleetController::rehearse_robot`]): for a loop waiting for its
    /// states, so that the tick then finds its code and data in the caches instead of where the
    /// wait left them.
    #[inline]
    pub fn rehearse_next(&mut self, now_ns: u64) {
        let n = self.observations.len();
        if n == 0 {
            return;
        }
        let i = self.rehearsal;
        self.rehearsal = if i + 1 == n { 0 } else { i + 1 };
        // A halted (disarmed) fleet holds its leaders as a pause does: no stall is seen.
        let goals = if self.paused || self.controller.halted() { &self.no_goals[i] } else { &self.goals[i] };
        let c = self.controller.rehearse_robot(i, self.secs(now_ns), self.period_s, &self.observations[i], goals);
        std::hint::black_box(c);
    }

    /// Loans the command samples of this tick ahead of [`ControlLoop::compute_and_publish`]
    /// (while waiting for states, so the commands leave sooner after the states come in).
    pub fn loan_commands(&mut self) -> Result<(), ChannelError> {
        self.ports.loan_commands()
    }

    /// Runs the fleet tick at `now_ns`, publishes every robot's command and queues the mode
    /// changes for the logger.
    ///
    /// Each command is written into the loaned sample as soon as its robot is computed, so the
    /// stores into the shared memory (whose cache lines the HAL's core last read) overlap with
    /// the computation instead of following it.
    #[inline]
    pub fn compute_and_publish(&mut self, now_ns: u64) -> Result<(), ChannelError> {
        let now = self.secs(now_ns);
        let Self {
            ports,
            controller,
            observations,
            unstepped,
            commands_out,
            command_seq,
            state_seq,
            state_publish_ns,
            goals,
            no_goals,
            paused,
            period_s,
            events,
            dropped_events,
            goal_port,
            status_msg,
            ..
        } = self;
        let goals = if *paused || controller.halted() { &*no_goals } else { &*goals };
        controller.begin_tick(now, *period_s, observations);
        ports.publish_commands(|i| {
            let c = controller.step_robot(i, now, *period_s, &observations[i], &goals[i]);
            // Not new any more: the next tick's states set it again (see `begin_tick`).
            observations[i].is_new = false;
            unstepped[i] = false;
            commands_out[i] = c;
            status_msg.safety_interventions += u64::from(c.safety.intervened());
            if let Some(step) = c.step {
                if let Some(t) = step.transition {
                    queue_transition(events, goal_port.as_mut(), dropped_events, now_ns, i, t, step.fault);
                }
                // A stalled leader: the goal server replans or blocks it; without a goal
                // server it holds in BLOCKED (the next tick reports the transition).
                if step.stalled {
                    let e = LoopEvent::Stalled { t_ns: now_ns, robot: i };
                    if events.push(e).is_err() {
                        *dropped_events += 1;
                    }
                    match goal_port.as_mut() {
                        Some(p) => {
                            let _ = p.reports.push(LoopReport::Event(e));
                        }
                        None => {
                            controller.block(i);
                            status_msg.blocked_robot = i as u32;
                            status_msg.blocked_reason = *Reason::new("no progress for the stall time").bytes();
                        }
                    }
                }
            }
            command_seq[i] += 1;
            command_msg(&c, now_ns, command_seq[i], state_seq[i], state_publish_ns[i])
        })?;
        let sent = formation_hal::clock::now_ns();
        self.timing.record_states_to_command(sent, &self.state_publish_ns, &self.fresh_state);
        // After the commands left: recording adds nothing to the state-to-command latency.
        if let Some(tap) = self.record.as_mut() {
            tap.push_tick(now, &self.controller, &self.observations, &self.commands_out);
        }
        Ok(())
    }

    /// Records every tick from now on into `tap` (see [`crate::record::live`]).
    pub fn attach_recorder(&mut self, tap: RecordTap) {
        self.record = Some(tap);
        self.controller.measure_slot_errors(true);
    }

    /// Records a recording lost so far (0 without one).
    pub fn records_lost(&self) -> u64 {
        self.record.as_ref().map_or(0, RecordTap::lost)
    }

    /// Ends the recording: the writer thread finishes the file once it drained the ring.
    pub fn detach_recorder(&mut self) {
        self.record = None;
        self.controller.measure_slot_errors(false);
    }

    /// Connects the goal server.
    pub fn attach_goal_port(&mut self, port: LoopSide) {
        self.goal_port = Some(port);
    }

    /// True while the mission is paused.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// Applies the goal server's requests and sends it every robot's state (between ticks;
    /// allocation-free: goal lists are copied into preallocated vectors).
    pub fn service_goal_port(&mut self, now_ns: u64) {
        self.apply_goal_requests();
        let now = self.secs(now_ns);
        let Some(port) = self.goal_port.as_mut() else { return };
        for i in 0..self.observations.len() {
            let o = &self.observations[i];
            let stale_after = self.controller.params(i).failsafe.stale_after;
            let report = RobotReport {
                robot: i,
                t_ns: now_ns,
                valid: o.valid,
                fresh: o.valid && !o.unhealthy && now - o.stamp <= stale_after,
                pose: o.pose,
                twist: o.twist,
                mode: self.controller.mode(i),
                subgoal: self.commands_out[i].step.map_or(0, |s| s.subgoal),
            };
            if port.reports.push(LoopReport::Robot(report)).is_err() {
                break;
            }
        }
    }

    /// Applies the goal server's waiting requests and replies to each (between ticks, every
    /// tick: a burst of parameter sets is through in a few periods).
    pub fn apply_goal_requests(&mut self) {
        loop {
            let Some(port) = self.goal_port.as_mut() else { return };
            let Ok(Ticketed { ticket, request }) = port.requests.pop() else { break };
            let known = match request {
                LoopRequest::Pause | LoopRequest::Resume | LoopRequest::Arm(_) => true,
                LoopRequest::SetGoals { robot, .. }
                | LoopRequest::SetParams { robot, .. }
                | LoopRequest::SetFormation { robot, .. }
                | LoopRequest::Block { robot, .. } => robot < self.controller.len(),
            };
            let outcome = if known { Outcome::Applied } else { Outcome::Refused(Reason::new("no such robot")) };
            if known {
                self.apply(request);
            }
            // The server keeps at most REQUEST_CAPACITY requests in flight: the reply fits.
            if let Some(port) = self.goal_port.as_mut() {
                let _ = port.replies.push(Reply { ticket, outcome });
            }
        }
    }

    /// Applies one request of the goal server (its robot index checked).
    fn apply(&mut self, request: LoopRequest) {
        match request {
            LoopRequest::SetGoals { robot, goals } => {
                if let Some(g) = self.goals.get_mut(robot) {
                    g.clear();
                    g.extend_from_slice(goals.as_slice());
                    if let Some(tap) = self.record.as_mut() {
                        tap.push_goals(secs_since(self.epoch_ns, formation_hal::clock::now_ns()), robot, &goals);
                    }
                    self.paused = false;
                    // This leader's mission only: another leader goes on with its own (and one
                    // BLOCKED stays so).
                    self.controller.restart_leader(robot);
                    if self.status_msg.blocked_robot == robot as u32 {
                        self.status_msg.blocked_robot = NO_ROBOT;
                        self.status_msg.blocked_reason = [0; BLOCKED_REASON_BYTES];
                    }
                }
            }
            LoopRequest::Pause => self.paused = true,
            LoopRequest::Resume => self.paused = false,
            LoopRequest::SetParams { robot, params } => {
                if robot < self.controller.len() {
                    self.controller.set_params(robot, params);
                }
            }
            LoopRequest::SetFormation { robot, spec } => {
                if robot < self.controller.len() {
                    self.controller.set_formation(robot, spec);
                }
            }
            LoopRequest::Arm(armed) => self.controller.set_halted(!armed),
            LoopRequest::Block { robot, reason } => {
                if robot < self.controller.len() {
                    self.controller.block(robot);
                    self.status_msg.blocked_robot = robot as u32;
                    self.status_msg.blocked_reason = *reason.bytes();
                }
            }
        }
    }

    /// Publishes the fleet status and refreshes the watchdog's counters.
    pub fn publish_status(&mut self, now_ns: u64, max_compute_ns: u64, max_wakeup_ns: u64) -> Result<(), ChannelError> {
        let n = self.len().min(MAX_STATUS_ROBOTS);
        let mut failsafe = 0;
        for i in 0..self.len() {
            let m = self.controller.mode(i);
            failsafe += (m == Mode::Failsafe) as u32;
            if i < n {
                self.status_msg.modes[i] = m as u8;
            }
            self.health.modes[i].store(m as u8, Ordering::Relaxed);
        }
        self.status_msg.stamp_ns = now_ns;
        self.status_msg.ticks = self.timing.ticks;
        self.status_msg.deadline_misses = self.timing.deadline_misses;
        self.status_msg.max_compute_ns = max_compute_ns;
        self.status_msg.max_wakeup_ns = max_wakeup_ns;
        self.status_msg.records_lost = self.records_lost();
        self.status_msg.robots = n as u32;
        self.status_msg.failsafe = failsafe;
        self.status.send(self.status_msg)?;
        Ok(())
    }

    /// Publishes a STOP (zero wheels) command to every robot.
    pub fn stop_all(&mut self, now_ns: u64) -> Result<(), ChannelError> {
        let Self { ports, command_seq, state_seq, .. } = self;
        ports.publish_commands(|i| {
            command_seq[i] += 1;
            CommandMsg {
                stamp_ns: now_ns,
                seq: command_seq[i],
                state_seq: state_seq[i],
                mode: Mode::Failsafe as u8,
                flags: command_flags::STOP,
                ..CommandMsg::default()
            }
        })
    }
}

/// The wire command of one robot's tick.
#[inline]
fn command_msg(c: &RobotCommand, now_ns: u64, seq: u64, state_seq: u64, state_publish_ns: u64) -> CommandMsg {
    let mut flags = 0;
    if let Some(s) = c.step {
        flags |= if s.guarded { command_flags::GUARDED } else { 0 };
    }
    flags |= if c.drive.limited { command_flags::LIMITED } else { 0 };
    flags |= match c.safety {
        SafetyOutcome::Modified => command_flags::SAFETY_MODIFIED,
        SafetyOutcome::Braked => command_flags::SAFETY_BRAKED,
        SafetyOutcome::Off | SafetyOutcome::Nominal => 0,
    };
    CommandMsg {
        stamp_ns: now_ns,
        seq,
        state_seq,
        state_publish_ns,
        left: c.drive.wheels.left,
        right: c.drive.wheels.right,
        v: c.drive.twist.v,
        omega: c.drive.twist.omega,
        mode: c.mode() as u8,
        flags,
        reserved: [0; 6],
    }
}

/// Queues one robot's mode change (and its arrival) for the logger and the goal server,
/// counting what a full queue drops. Called as the robot is stepped, so a tick needs no second
/// pass over the fleet's commands.
#[inline]
fn queue_transition(
    events: &mut rtrb::Producer<LoopEvent>,
    goal_port: Option<&mut LoopSide>,
    dropped_events: &mut u64,
    now_ns: u64,
    robot: usize,
    t: Transition,
    fault: Option<ControlError>,
) {
    let e = LoopEvent::Transition { t_ns: now_ns, robot, from: t.from, to: t.to, fault };
    if events.push(e).is_err() {
        *dropped_events += 1;
    }
    if let Some(p) = goal_port {
        let _ = p.reports.push(LoopReport::Event(e));
    }
    if t.to == Mode::Arrived && events.push(LoopEvent::Arrived { t_ns: now_ns, robot }).is_err() {
        *dropped_events += 1;
    }
}

/// Seconds from `epoch_ns` to `ns` (negative before the epoch). Two monotonic times are
/// less than 292 years apart, so their difference fits an `i64` (no 128-bit conversion).
#[inline]
fn secs_since(epoch_ns: u64, ns: u64) -> f64 {
    ns.wrapping_sub(epoch_ns) as i64 as f64 * 1e-9
}
