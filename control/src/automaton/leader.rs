//! The leader automaton: IDLE, NAV, AVOID, SLIDE, ARRIVED, FAILSAFE (spec §7.2).

use super::guard_table::{AvoidMemory, ObstacleView, Phase, next_phase};
use super::{Mode, StepOutput, SwitchBudget, fresh, transition};
use crate::error::ControlError;
use crate::kinematics::Pose;
use crate::laws::nav::{advance_subgoal, nav_point_velocity};
use crate::laws::obstacle::{AvoidReference, ObstacleObs, avoid};
use crate::laws::slide::slide;
use crate::laws::{LawOutput, nav};
use crate::params::Params;
use crate::vec2::Vec2;

/// What the leader automaton sees in one tick.
#[derive(Debug, Clone, Copy)]
pub struct LeaderInput<'a> {
    /// Own pose (axle centre, heading).
    pub pose: Pose,
    /// Age of the pose and obstacle data, s.
    pub data_age: f64,
    /// Nearest obstacle within sensing range, if any.
    pub obstacle: Option<ObstacleObs>,
    /// The mission's sub-goals, last one the final goal. Empty: no mission.
    pub goals: &'a [Vec2],
}

/// State of one leader's automaton.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderAutomaton {
    mode: Mode,
    subgoal: usize,
    fresh_ticks: u32,
    memory: AvoidMemory,
    progress: Progress,
    /// [`LeaderAutomaton::block`] was called: the next step goes to BLOCKED.
    block_requested: bool,
    /// How many transitions the sliding automaton may still choose ([`SwitchBudget`]).
    budget: SwitchBudget,
}

/// The closest the leader came to its current sub-goal, and the ticks since it last came
/// `progress_step` closer.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Progress {
    best: f64,
    ticks: u32,
}

impl Progress {
    const NEW: Progress = Progress { best: f64::INFINITY, ticks: 0 };

    /// One tick at distance `d` from the sub-goal; true once per `limit` ticks without progress.
    fn update(&mut self, d: f64, step: f64, limit: u32) -> bool {
        if d < self.best - step {
            *self = Progress { best: d, ticks: 0 };
            return false;
        }
        self.ticks += 1;
        if limit > 0 && self.ticks >= limit {
            self.ticks = 0;
            return true;
        }
        false
    }
}

impl Default for LeaderAutomaton {
    fn default() -> Self {
        Self::new()
    }
}

impl LeaderAutomaton {
    /// A leader that starts navigating its first sub-goal (or idles without goals).
    pub fn new() -> Self {
        Self {
            mode: Mode::Navigate,
            subgoal: 0,
            fresh_ticks: 0,
            memory: AvoidMemory::default(),
            progress: Progress::NEW,
            block_requested: false,
            budget: SwitchBudget::default(),
        }
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Index of the current sub-goal.
    pub fn subgoal(&self) -> usize {
        self.subgoal
    }

    /// Starts a new mission from its first sub-goal. A FAILSAFE stays until data is fresh.
    pub fn start_mission(&mut self) {
        self.subgoal = 0;
        self.progress = Progress::NEW;
        self.block_requested = false;
        if self.mode != Mode::Failsafe {
            self.mode = Mode::Navigate;
        }
    }

    /// Stops in BLOCKED (no path from where the leader stands) from the next step on, until
    /// the next mission.
    pub fn block(&mut self) {
        self.block_requested = true;
    }

    fn phase(&self) -> Phase {
        match self.mode {
            Mode::Avoid => Phase::Avoid,
            Mode::Slide => Phase::Slide,
            _ => Phase::Nominal,
        }
    }

    /// One tick: guards in the priority order of spec §7.2, then the new mode's flow; the
    /// sliding automaton's chosen transitions (leaving FAILSAFE or IDLE, the obstacle guards,
    /// arriving) within its [`SwitchBudget`].
    pub fn step(&mut self, input: &LeaderInput<'_>, params: &Params) -> StepOutput {
        self.budget.tick();
        let out = self.transit(input, params);
        self.budget.note(&out);
        out
    }

    /// [`LeaderAutomaton::step`] without the budget's bookkeeping.
    fn transit(&mut self, input: &LeaderInput<'_>, params: &Params) -> StepOutput {
        let from = self.mode;
        let fault = validate(input);
        // L0: stale or invalid data.
        if fault.is_some() || !fresh(input.data_age, params.failsafe.stale_after) {
            self.fresh_ticks = 0;
            self.mode = Mode::Failsafe;
            return StepOutput::stopped(Mode::Failsafe, transition(from, Mode::Failsafe), self.subgoal, fault);
        }
        // L1: recovery after N fresh ticks.
        if self.mode == Mode::Failsafe {
            self.fresh_ticks += 1;
            if self.fresh_ticks < params.failsafe.fresh_ticks || self.budget.holds(params) {
                return StepOutput::stopped(Mode::Failsafe, None, self.subgoal, None);
            }
            self.mode = if input.goals.is_empty() { Mode::Idle } else { Mode::Navigate };
            self.memory = AvoidMemory::default();
            let out = self.flow(input, params);
            return self.finish(from, out, false);
        }
        if self.block_requested {
            self.mode = Mode::Blocked;
        }
        if input.goals.is_empty() && self.mode != Mode::Blocked {
            self.mode = Mode::Idle;
            return StepOutput::stopped(Mode::Idle, transition(from, Mode::Idle), 0, None);
        }
        if matches!(self.mode, Mode::Arrived | Mode::Blocked) {
            return StepOutput::stopped(self.mode, transition(from, self.mode), self.subgoal, None);
        }
        if self.mode == Mode::Idle {
            if self.budget.holds(params) {
                return StepOutput::stopped(Mode::Idle, None, self.subgoal, None);
            }
            // Resuming (goals came back after a pause) keeps the progress; a new mission
            // restarts through `start_mission`.
            self.mode = Mode::Navigate;
        }
        let a = params.robot.a;
        let p = input.pose.offset_point(a);
        self.subgoal = self.subgoal.min(input.goals.len() - 1);
        let before = self.subgoal;
        self.subgoal = advance_subgoal(self.subgoal, input.goals, p, params.nav.subgoal_distance);
        let advanced = self.subgoal != before;
        if advanced {
            self.progress = Progress::NEW;
        }
        let goal = input.goals[self.subgoal];
        let stalled = self.progress.update((goal - p).norm(), params.nav.progress_step, params.nav.stall_ticks);
        let last = self.subgoal + 1 == input.goals.len();
        // L2: arrival at the last goal (the budget may hold it back a little: the flow of the
        // mode keeps driving to the goal meanwhile).
        let hold = self.budget.holds(params);
        if last && (goal - p).norm() <= params.nav.arrive_tolerance && !hold {
            self.mode = Mode::Arrived;
            return StepOutput::stopped(Mode::Arrived, transition(from, Mode::Arrived), self.subgoal, None);
        }
        // L3 to L7.
        let u_nom = nav_point_velocity(p, goal, &params.nav);
        let view = input.obstacle.map(|o| ObstacleView::new(o, p, input.pose.theta));
        let l_ahead = (goal - p).norm();
        let phase = next_phase(
            self.phase(),
            &mut self.memory,
            view.as_ref(),
            p,
            u_nom,
            l_ahead,
            &params.obstacle,
            params.automaton,
            hold,
        );
        self.mode = match phase {
            Phase::Nominal => Mode::Navigate,
            Phase::Avoid => Mode::Avoid,
            Phase::Slide => Mode::Slide,
        };
        let out = self.flow(input, params);
        let mut step = self.finish(from, out, advanced);
        step.stalled = stalled;
        step
    }

    fn finish(&mut self, from: Mode, out: Result<LawOutput, ControlError>, advanced: bool) -> StepOutput {
        match out {
            Ok(o) => StepOutput {
                mode: self.mode,
                twist: o.twist,
                transition: transition(from, self.mode),
                guarded: o.guarded,
                subgoal: self.subgoal,
                subgoal_advanced: advanced,
                stalled: false,
                fault: None,
            },
            Err(e) => {
                self.mode = Mode::Failsafe;
                self.fresh_ticks = 0;
                StepOutput::stopped(Mode::Failsafe, transition(from, Mode::Failsafe), self.subgoal, Some(e))
            }
        }
    }

    fn flow(&self, input: &LeaderInput<'_>, params: &Params) -> Result<LawOutput, ControlError> {
        let Some(&goal) = input.goals.get(self.subgoal) else {
            return Ok(LawOutput { twist: Default::default(), q: Vec2::zeros(), guarded: false });
        };
        match (self.mode, input.obstacle) {
            (Mode::Avoid, Some(ob)) => avoid(
                &input.pose,
                &ob,
                &AvoidReference::Goal(goal),
                self.memory.side,
                &params.robot,
                &params.obstacle,
                &params.formation,
                params.slide.speed,
            ),
            (Mode::Slide, Some(ob)) => {
                slide(&input.pose, &ob, self.memory.side, params.slide.speed, params.slide.k_s, params.robot.a)
            }
            (Mode::Idle | Mode::Arrived | Mode::Failsafe, _) => {
                Ok(LawOutput { twist: Default::default(), q: Vec2::zeros(), guarded: false })
            }
            _ => nav::navigate(&input.pose, goal, &params.robot, &params.nav),
        }
    }
}

fn validate(input: &LeaderInput<'_>) -> Option<ControlError> {
    if !input.pose.is_finite() {
        return Some(ControlError::NonFinite("pose"));
    }
    if input.obstacle.is_some_and(|o| !o.is_finite()) {
        return Some(ControlError::NonFinite("obstacle"));
    }
    if input.goals.iter().any(|g| !g.x.is_finite() || !g.y.is_finite()) {
        return Some(ControlError::NonFinite("goal"));
    }
    None
}
