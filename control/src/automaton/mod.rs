//! Hybrid automata of the leader and the followers (spec §7, replacing the paper's missing Fig. 3).
//!
//! Each automaton is a pure step function: (current mode, robot state, leaders' states, nearest
//! obstacle, sub-goals) -> (next mode, raw (v, omega), events). Guards are evaluated once per tick
//! in priority order; at most one transition fires per tick, and the new mode's flow is applied
//! in the same tick. Time enters only as data ages.

pub mod follower;
mod guard_table;
pub mod guards;
pub mod leader;

pub use follower::{FollowerAutomaton, FollowerInput, FormationSpec, LeaderView};
pub use leader::{LeaderAutomaton, LeaderInput};

use crate::error::ControlError;
use crate::kinematics::Twist;

/// Discrete mode of a robot's automaton.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum Mode {
    /// Leader without a mission: holds still.
    #[default]
    Idle = 0,
    /// Leader drives toward the current sub-goal (§2).
    Navigate = 1,
    /// Follower keeps its slot (l-psi or l-l, §3, §4).
    Formation = 2,
    /// Two-output obstacle-avoidance law (§5).
    Avoid = 3,
    /// Sliding along the obstacle on the switching surface (§6).
    Slide = 4,
    /// Leader reached its last goal: holds still.
    Arrived = 5,
    /// Stale or invalid data: commands zero, the limits ramp the robot down.
    Failsafe = 6,
    /// Leader that made no progress and has no path from where it stands: holds still until a
    /// new mission (the reason is reported by whoever drives the fleet).
    Blocked = 7,
}

impl Mode {
    /// Every mode, in wire order.
    pub const ALL: [Mode; 8] = [
        Mode::Idle,
        Mode::Navigate,
        Mode::Formation,
        Mode::Avoid,
        Mode::Slide,
        Mode::Arrived,
        Mode::Failsafe,
        Mode::Blocked,
    ];

    /// Short upper-case name, as in logs and traces.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Idle => "IDLE",
            Mode::Navigate => "NAV",
            Mode::Formation => "FORMATION",
            Mode::Avoid => "AVOID",
            Mode::Slide => "SLIDE",
            Mode::Arrived => "ARRIVED",
            Mode::Failsafe => "FAILSAFE",
            Mode::Blocked => "BLOCKED",
        }
    }

    /// The mode with wire value `v`, if any.
    pub fn from_u8(v: u8) -> Option<Mode> {
        Mode::ALL.get(v as usize).copied()
    }
}

/// A mode change.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// Mode before the tick.
    pub from: Mode,
    /// Mode after the tick.
    pub to: Mode,
}

/// What one automaton step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// Mode after the step.
    pub mode: Mode,
    /// Raw command of the mode's flow, before the drive limits.
    pub twist: Twist,
    /// The transition that fired this tick, if any.
    pub transition: Option<Transition>,
    /// A singularity guard (DLS, tie-break, Cartesian fallback) shaped the command.
    pub guarded: bool,
    /// Index of the current sub-goal (leaders; 0 for followers).
    pub subgoal: usize,
    /// The sub-goal index advanced this tick.
    pub subgoal_advanced: bool,
    /// A leader made no progress toward its sub-goal for the configured stall time (raised
    /// once per stall time): the driver replans from where it stands, or blocks it.
    pub stalled: bool,
    /// Why the robot is in FAILSAFE because of invalid input, if it is.
    pub fault: Option<ControlError>,
}

impl StepOutput {
    pub(crate) fn stopped(
        mode: Mode,
        transition: Option<Transition>,
        subgoal: usize,
        fault: Option<ControlError>,
    ) -> Self {
        Self {
            mode,
            twist: Twist::ZERO,
            transition,
            guarded: false,
            subgoal,
            subgoal_advanced: false,
            stalled: false,
            fault,
        }
    }
}

/// True when data of age `age` is usable (`age <= limit`; NaN is never fresh).
#[inline]
pub(crate) fn fresh(age: f64, limit: f64) -> bool {
    age <= limit
}

pub(crate) fn transition(from: Mode, to: Mode) -> Option<Transition> {
    (from != to).then_some(Transition { from, to })
}
