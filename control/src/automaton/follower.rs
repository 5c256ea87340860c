//! The follower automaton: FORMATION, AVOID, SLIDE, FAILSAFE (spec §7.3).

use super::guard_table::{AvoidMemory, ObstacleView, Phase, next_phase};
use super::{Mode, StepOutput, SwitchBudget, fresh, transition};
use crate::error::ControlError;
use crate::kinematics::{Frame, Pose, Twist, integrate};
use crate::laws::ll::{LlSlot, ll_control_frames};
use crate::laws::lpsi::{LPsiMemory, LPsiSlot, LPsiTarget, lpsi_point_velocity_frames};
use crate::laws::obstacle::{AvoidReference, ObstacleObs, avoid};
use crate::laws::park::Park;
use crate::laws::slide::{follower_slide_speed, slide};
use crate::laws::{LawOutput, LeaderFrame, LeaderState};
use crate::params::Params;
use crate::vec2::Vec2;

/// The geometric formation a follower keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FormationSpec {
    /// Distance and bearing to one leader.
    LPsi(LPsiSlot),
    /// Distances to two leaders.
    Ll(LlSlot),
}

impl FormationSpec {
    /// Number of leaders the formation needs.
    pub fn leader_count(&self) -> usize {
        match self {
            FormationSpec::LPsi(_) => 1,
            FormationSpec::Ll(_) => 2,
        }
    }

    /// Distance to keep from the first leader's origin (used by AVOID and SLIDE).
    pub fn first_distance(&self) -> f64 {
        match self {
            FormationSpec::LPsi(s) => s.l_d,
            FormationSpec::Ll(s) => s.l13_d,
        }
    }

    /// How far a follower whose offset point is at `p` is from its slot, given its leaders'
    /// poses, m: for l-psi the distance from P to the slot point `p_L + l_d e(theta_L + psi_d)`,
    /// for l-l the norm of the two distance errors. None without the leaders it needs.
    pub fn slot_error(&self, p: Vec2, leaders: [Option<&Pose>; 2]) -> Option<f64> {
        let frames = leaders.map(|l| l.map(|l| Frame::new(*l)));
        let target = lpsi_target(self);
        slot_error(self, target.as_ref(), p, [frames[0].as_ref(), frames[1].as_ref()])
    }
}

/// The last message of one leader as the follower holds it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderView {
    /// Pose and applied velocity at the message time.
    pub state: LeaderState,
    /// Age of the message now, s. The follower dead-reckons the pose over it.
    pub age: f64,
    /// The message arrived since the previous tick.
    pub is_new: bool,
    /// `state` dead-reckoned over `age`, with its heading (computed once, shared by every
    /// follower of the leader).
    predicted: LeaderFrame,
}

impl LeaderView {
    /// The view of a message `state` that is `age` s old.
    pub fn new(state: LeaderState, age: f64, is_new: bool) -> Self {
        let predicted = LeaderState { pose: integrate(&state.pose, state.twist, age), twist: state.twist };
        Self { state, age, is_new, predicted: LeaderFrame::new(&predicted) }
    }

    /// The leader state dead-reckoned with its last (v, omega) to now, with its heading's unit
    /// vector.
    pub fn now(&self) -> &LeaderFrame {
        &self.predicted
    }
}

/// What the follower automaton sees in one tick.
#[derive(Debug, Clone, Copy)]
pub struct FollowerInput<'a> {
    /// Own pose with its heading (computed once per tick, shared with the safety filter).
    pub frame: Frame,
    /// Age of the own pose and obstacle data, s.
    pub data_age: f64,
    /// Nearest obstacle within sensing range, if any.
    pub obstacle: Option<ObstacleObs>,
    /// Leader 1 and (for l-l) leader 2; `None` when no message was ever received.
    pub leaders: [Option<&'a LeaderView>; 2],
}

/// State of one follower's automaton.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerAutomaton {
    spec: FormationSpec,
    /// The l-psi slot of `spec` with its unit vector (unused for l-l).
    lpsi_target: Option<LPsiTarget>,
    mode: Mode,
    fresh_ticks: u32,
    memory: AvoidMemory,
    lpsi: LPsiMemory,
    /// Stopped in its slot beside a still leader (see [`FollowerAutomaton::settles`]).
    resting: bool,
    /// While resting with `align_at_rest`: the heading alignment ([`crate::laws::park`]).
    park: Option<Park>,
    /// How many transitions the sliding automaton may still choose ([`SwitchBudget`]).
    budget: SwitchBudget,
}

/// A leader slower than this (m/s) and turning slower than [`REST_LEADER_TURN`] stands still.
pub const REST_LEADER_SPEED: f64 = 0.01;
/// See [`REST_LEADER_SPEED`], rad/s.
pub const REST_LEADER_TURN: f64 = 0.01;
/// Beside a still leader, a follower whose law asks P for less than this (m/s: its slot error
/// times the gain) stops...
pub const REST_ENTER: f64 = 0.01;
/// ... and moves again when the law asks more than this, m/s (or when a leader moves).
pub const REST_LEAVE: f64 = 0.03;

impl FollowerAutomaton {
    /// A follower that starts in FAILSAFE until its leaders' messages are fresh.
    pub fn new(spec: FormationSpec) -> Self {
        Self {
            spec,
            lpsi_target: lpsi_target(&spec),
            mode: Mode::Failsafe,
            fresh_ticks: 0,
            memory: AvoidMemory::default(),
            lpsi: LPsiMemory::default(),
            resting: false,
            park: None,
            budget: SwitchBudget::default(),
        }
    }

    /// A follower that starts directly in FORMATION (data assumed fresh).
    pub fn in_formation(spec: FormationSpec) -> Self {
        Self { mode: Mode::Formation, ..Self::new(spec) }
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The formation this follower keeps.
    pub fn spec(&self) -> FormationSpec {
        self.spec
    }

    /// [`FormationSpec::slot_error`] from the leaders' frames (no trigonometry).
    #[inline]
    pub fn slot_error(&self, p: Vec2, leaders: [Option<&Frame>; 2]) -> Option<f64> {
        slot_error(&self.spec, self.lpsi_target.as_ref(), p, leaders)
    }

    /// Changes the slot at run time (the automaton's mode is kept).
    pub fn set_spec(&mut self, spec: FormationSpec) {
        self.spec = spec;
        self.lpsi_target = lpsi_target(&spec);
        // A new slot: a heading alignment under way was for the old one.
        self.park = None;
    }

    fn phase(&self) -> Phase {
        match self.mode {
            Mode::Avoid => Phase::Avoid,
            Mode::Slide => Phase::Slide,
            _ => Phase::Nominal,
        }
    }

    /// One tick: F0/F1 failsafe guards, then rows L3 to L7 with FORMATION for NAV; the
    /// sliding automaton's chosen transitions within its [`SwitchBudget`].
    pub fn step(&mut self, input: &FollowerInput, params: &Params) -> StepOutput {
        self.budget.tick();
        let out = self.transit(input, params);
        self.budget.note(&out);
        out
    }

    /// [`FollowerAutomaton::step`] without the budget's bookkeeping.
    fn transit(&mut self, input: &FollowerInput, params: &Params) -> StepOutput {
        let from = self.mode;
        let need = self.spec.leader_count();
        let fault = validate(input, need);
        let stale_after = params.failsafe.stale_after;
        let leaders_fresh = input.leaders[..need].iter().all(|l| l.is_some_and(|l| l.age <= stale_after));
        // F0: any leader message (or own data) stale, or invalid input.
        if fault.is_some() || !fresh(input.data_age, stale_after) || !leaders_fresh {
            self.fresh_ticks = 0;
            self.mode = Mode::Failsafe;
            return StepOutput::stopped(Mode::Failsafe, transition(from, Mode::Failsafe), 0, fault);
        }
        let leaders = [input.leaders[0].map(LeaderView::now), input.leaders[1].map(LeaderView::now)];
        let frame = input.frame;
        // F1: recovery after N consecutive fresh ticks that brought new messages.
        if self.mode == Mode::Failsafe {
            if input.leaders[..need].iter().all(|l| l.is_some_and(|l| l.is_new)) {
                self.fresh_ticks += 1;
            }
            if self.fresh_ticks < params.failsafe.fresh_ticks || self.budget.holds(params) {
                return StepOutput::stopped(Mode::Failsafe, None, 0, None);
            }
            self.mode = Mode::Formation;
            self.memory = AvoidMemory::default();
            let out = self.nominal(&frame, &leaders, params);
            return self.finish(from, out);
        }
        let nominal = self.nominal(&frame, &leaders, params);
        let u_nom = match nominal {
            Ok(o) => o.q,
            Err(e) => return self.finish(from, Err(e)),
        };
        let p = frame.offset_point(params.robot.a);
        let view = input.obstacle.map(|o| ObstacleView::new(o, p, frame.pose.theta));
        let hold = self.budget.holds(params);
        let phase = next_phase(
            self.phase(),
            &mut self.memory,
            view.as_ref(),
            p,
            u_nom,
            params.obstacle.look_ahead * u_nom.norm().min(params.robot.max_point_speed),
            &params.obstacle,
            params.automaton,
            hold,
        );
        self.mode = match phase {
            Phase::Nominal => Mode::Formation,
            Phase::Avoid => Mode::Avoid,
            Phase::Slide => Mode::Slide,
        };
        let out = match (self.mode, input.obstacle, leaders[0].map(LeaderFrame::state)) {
            (Mode::Avoid, Some(ob), Some(l1)) => avoid(
                &frame.pose,
                &ob,
                &AvoidReference::Leader { leader: l1, l_d: self.spec.first_distance() },
                self.memory.side,
                &params.robot,
                &params.obstacle,
                &params.formation,
                params.slide.speed,
            ),
            (Mode::Slide, Some(ob), Some(l1)) => {
                let l = (p - l1.pose.origin()).norm();
                let speed = follower_slide_speed(
                    l1.twist.v,
                    l,
                    self.spec.first_distance(),
                    params.formation.k_l,
                    params.slide.min_follower_speed,
                    params.robot.max_point_speed,
                );
                slide(&frame.pose, &ob, self.memory.side, speed, params.slide.k_s, params.robot.a)
            }
            _ => nominal,
        };
        // At rest: beside a still leader, a follower in its slot stops instead of turning its
        // body around P on the smallest error (the law controls P, not the heading); if so
        // configured it first turns to its leader's heading, P kept on the slot.
        let out = match (out, leaders[0]) {
            (Ok(o), Some(l1)) if self.mode == Mode::Formation && self.settles(&leaders[..need], o.q) => {
                if params.formation.align_at_rest && self.park.is_none() {
                    let (a, tolerance) = (params.robot.a, params.formation.align_tolerance);
                    self.park = Some(Park::new(&frame, p, l1.frame.pose.theta, a, tolerance));
                }
                let twist = self.park.as_mut().map_or(Twist::default(), |park| park.command(&frame));
                Ok(LawOutput { twist, q: frame.offset_point_velocity(params.robot.a, twist), guarded: o.guarded })
            }
            (other, _) => {
                self.resting &= self.mode == Mode::Formation;
                if !self.resting {
                    self.park = None;
                }
                other
            }
        };
        self.finish(from, out)
    }

    /// True while the follower rests: every leader stands still and the law asks P for less
    /// than [`REST_ENTER`] (to start resting) or [`REST_LEAVE`] (to keep resting; while it
    /// aligns its heading, P leaves the slot on purpose and only a leader's motion ends the
    /// rest).
    fn settles(&mut self, leaders: &[Option<&LeaderFrame>], q: Vec2) -> bool {
        let still = leaders
            .iter()
            .all(|l| l.is_some_and(|l| l.twist.v.abs() < REST_LEADER_SPEED && l.twist.omega.abs() < REST_LEADER_TURN));
        // The norm only beside a still leader (a moving one ends every rest).
        self.resting = still && {
            let asked = q.norm();
            let aligning = self.park.is_some_and(|park| !park.done());
            asked < REST_ENTER || (self.resting && (aligning || asked < REST_LEAVE))
        };
        if !self.resting {
            self.park = None;
        }
        self.resting
    }

    /// True while the follower rests in its slot beside a still leader.
    pub fn resting(&self) -> bool {
        self.resting
    }

    fn nominal(
        &mut self,
        frame: &Frame,
        leaders: &[Option<&LeaderFrame>; 2],
        params: &Params,
    ) -> Result<LawOutput, ControlError> {
        match (self.spec, self.lpsi_target, leaders) {
            (FormationSpec::LPsi(_), Some(target), [Some(l1), _]) => {
                let (q, guarded) =
                    lpsi_point_velocity_frames(frame, l1, &target, &params.robot, &params.formation, &mut self.lpsi)?;
                Ok(LawOutput::from_frame_velocity(frame, params.robot.a, q, guarded))
            }
            (FormationSpec::Ll(slot), _, [Some(l1), Some(l2)]) => {
                ll_control_frames(frame, l1, l2, &slot, &params.robot, &params.formation)
            }
            _ => Err(ControlError::Degenerate("missing leader state")),
        }
    }

    fn finish(&mut self, from: Mode, out: Result<LawOutput, ControlError>) -> StepOutput {
        match out {
            Ok(o) => StepOutput {
                mode: self.mode,
                twist: o.twist,
                transition: transition(from, self.mode),
                guarded: o.guarded,
                subgoal: 0,
                subgoal_advanced: false,
                stalled: false,
                fault: None,
            },
            Err(e) => {
                self.mode = Mode::Failsafe;
                self.fresh_ticks = 0;
                StepOutput::stopped(Mode::Failsafe, transition(from, Mode::Failsafe), 0, Some(e))
            }
        }
    }
}

/// [`FormationSpec::slot_error`] from the leaders' frames, with the l-psi slot's unit vector.
fn slot_error(spec: &FormationSpec, target: Option<&LPsiTarget>, p: Vec2, leaders: [Option<&Frame>; 2]) -> Option<f64> {
    match (spec, target, leaders) {
        (FormationSpec::LPsi(_), Some(t), [Some(l), _]) => {
            // e(theta_L + psi_d) = e(theta_L) rotated by e(psi_d).
            let (h, u) = (l.heading, t.psi_d_unit);
            let slot = l.origin() + t.l_d * Vec2::new(h.x * u.x - h.y * u.y, h.y * u.x + h.x * u.y);
            Some((slot - p).norm())
        }
        (FormationSpec::Ll(s), _, [Some(l1), Some(l2)]) => {
            let e1 = (p - l1.origin()).norm() - s.l13_d;
            let e2 = (p - l2.origin()).norm() - s.l23_d;
            Some(e1.hypot(e2))
        }
        _ => None,
    }
}

fn lpsi_target(spec: &FormationSpec) -> Option<LPsiTarget> {
    match spec {
        FormationSpec::LPsi(slot) => Some(LPsiTarget::new(slot)),
        FormationSpec::Ll(_) => None,
    }
}

fn validate(input: &FollowerInput, need: usize) -> Option<ControlError> {
    if !input.frame.pose.is_finite() || !input.frame.heading.x.is_finite() || !input.frame.heading.y.is_finite() {
        return Some(ControlError::NonFinite("pose"));
    }
    if input.obstacle.is_some_and(|o| !o.is_finite()) {
        return Some(ControlError::NonFinite("obstacle"));
    }
    for l in input.leaders[..need].iter().flatten() {
        if !l.state.is_finite() || l.age.is_nan() {
            return Some(ControlError::NonFinite("leader state"));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slot_error_is_the_distance_to_the_slot_point_from_poses_and_frames_alike() {
        let leader = Pose::new(1.0, 2.0, 0.7);
        let spec = FormationSpec::LPsi(LPsiSlot { l_d: 2.0, psi_d: 2.5 });
        let slot = leader.origin() + 2.0 * crate::vec2::e(0.7 + 2.5);
        let f = FollowerAutomaton::in_formation(spec);
        let lf = Frame::new(leader);
        for off in [Vec2::zeros(), Vec2::new(0.3, -0.4)] {
            let by_pose = spec.slot_error(slot + off, [Some(&leader), None]).unwrap();
            let by_frame = f.slot_error(slot + off, [Some(&lf), None]).unwrap();
            assert!((by_pose - off.norm()).abs() < 1e-12 && (by_frame - by_pose).abs() < 1e-12);
        }
        let ll = FormationSpec::Ll(LlSlot { l13_d: 1.0, l23_d: 2.0 });
        let (l1, l2) = (Pose::new(0.0, 0.0, 0.0), Pose::new(3.0, 0.0, 0.0));
        let e = ll.slot_error(Vec2::new(0.0, 4.0), [Some(&l1), Some(&l2)]).unwrap();
        assert!((e - 3.0f64.hypot(3.0)).abs() < 1e-12, "{e}");
        assert_eq!(ll.slot_error(Vec2::zeros(), [Some(&l1), None]), None, "l-l needs both leaders");
    }
}
