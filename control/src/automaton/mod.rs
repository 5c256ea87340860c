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
use crate::params::{AutomatonKind, Params};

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

/// The sliding automaton's switch budget: a transition of the automaton's own choice (an
/// obstacle guard, leaving FAILSAFE, arriving) fires only while fewer than three transitions
/// happened in the last [`ObstacleParams::switch_window_ticks`] ticks; entering FAILSAFE (and
/// the commanded IDLE and BLOCKED) always fires at once.
///
/// This is average-dwell-time switching (Hespanha and Morse 1999) sized to the Zeno-burst metric
/// of spec §7.5 (5 transitions within 1 s): among 5 transitions within the window, the last one
/// the automaton chose had at most 2 before it in its window, so the 4th and 5th were both
/// entries into FAILSAFE, and two entries cannot follow each other. Lost data can therefore not
/// make the modes chatter either (FAILSAFE, recovery, the obstacle transition that follows).
/// A held-back transition keeps the current mode for at most the window (the safety filter
/// keeps the robot safe meanwhile). The naive baseline has no budget.
///
/// [`ObstacleParams::switch_window_ticks`]: crate::params::ObstacleParams::switch_window_ticks
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwitchBudget {
    /// Ticks since each of the last three transitions, newest first (saturating).
    ago: [u32; 3],
}

impl Default for SwitchBudget {
    /// No transition yet.
    fn default() -> Self {
        Self { ago: [u32::MAX; 3] }
    }
}

impl SwitchBudget {
    /// One tick passed (called once at the start of every step).
    pub fn tick(&mut self) {
        for a in &mut self.ago {
            *a = a.saturating_add(1);
        }
    }

    /// True while a chosen transition may fire: the third last transition is more than
    /// `window` ticks old.
    pub fn allows(&self, window: u32) -> bool {
        self.ago[2] > window
    }

    /// A transition fired this tick.
    pub fn record(&mut self) {
        self.ago = [0, self.ago[0], self.ago[1]];
    }

    /// Records the transition of one step's output, if it has one.
    pub(crate) fn note(&mut self, out: &StepOutput) {
        if out.transition.is_some() {
            self.record();
        }
    }

    /// True while the automaton of `params` must hold back its chosen transitions: the sliding
    /// automaton with its budget spent (the naive baseline is never held).
    pub(crate) fn holds(&self, params: &Params) -> bool {
        params.automaton == AutomatonKind::Sliding && !self.allows(params.obstacle.switch_window_ticks)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chatter::chatter_stats;
    use crate::kinematics::{Frame, Pose};
    use crate::laws::LeaderState;
    use crate::laws::lpsi::LPsiSlot;
    use crate::test_support::{rng, uniform};

    /// The budget alone: forced entries whenever the model allows one, chosen transitions at
    /// random; never 5 transitions within the window.
    #[test]
    fn the_switch_budget_never_allows_five_transitions_in_a_window() {
        let window = 20;
        for seed in 0..50 {
            let mut g = rng(seed);
            let (p_forced, p_chosen) = (uniform(&mut g, 0.05, 0.9), uniform(&mut g, 0.05, 0.9));
            let mut budget = SwitchBudget::default();
            // In FAILSAFE, no further entry can be forced until a chosen transition leaves it.
            let mut in_failsafe = false;
            let mut times = Vec::new();
            for tick in 0..5000u32 {
                budget.tick();
                let fired = if !in_failsafe && uniform(&mut g, 0.0, 1.0) < p_forced {
                    in_failsafe = true;
                    true
                } else if uniform(&mut g, 0.0, 1.0) < p_chosen && budget.allows(window) {
                    in_failsafe = false;
                    true
                } else {
                    false
                };
                if fired {
                    budget.record();
                    times.push(f64::from(tick));
                }
            }
            let stats = chatter_stats(&times, 5, f64::from(window));
            assert_eq!(stats.bursts, 0, "seed {seed}: {stats:?}");
            assert!(stats.max_in_window <= 4 && times.len() > 200, "seed {seed}: {stats:?}");
        }
    }

    /// A follower whose leader's messages go stale at random (as lost packets make them):
    /// FAILSAFE and back. The sliding automaton's budget keeps it from chattering; the naive
    /// baseline chatters (the test can fail).
    #[test]
    fn lost_messages_make_no_zeno_burst_with_the_sliding_automaton() {
        let spec = FormationSpec::LPsi(LPsiSlot { l_d: 1.0, psi_d: core::f64::consts::PI });
        let dt = 0.05;
        let mut bursts = [0; 2];
        for (k, kind) in [AutomatonKind::Sliding, AutomatonKind::Naive].into_iter().enumerate() {
            let params = Params { automaton: kind, ..Params::default() };
            let mut g = rng(7);
            let mut f = FollowerAutomaton::in_formation(spec);
            let mut times = Vec::new();
            for tick in 0..4000 {
                // Stale for one tick now and then, fresh otherwise.
                let age = if uniform(&mut g, 0.0, 1.0) < 0.2 { 0.3 } else { 0.05 };
                let state = LeaderState { pose: Pose::new(1.0, 0.0, 0.0), twist: Default::default() };
                let view = LeaderView::new(state, age, true);
                let input = FollowerInput {
                    frame: Frame::new(Pose::new(0.0, 0.0, 0.0)),
                    data_age: 0.05,
                    obstacle: None,
                    leaders: [Some(&view), None],
                };
                if f.step(&input, &params).transition.is_some() {
                    times.push(tick as f64 * dt);
                }
            }
            bursts[k] = chatter_stats(&times, 5, 1.0).bursts;
            assert!(times.len() > 50, "{kind:?}: {} transitions", times.len());
        }
        assert_eq!(bursts[0], 0, "sliding");
        assert!(bursts[1] > 0, "naive: {bursts:?}");
    }
}
