//! The formation slots' spacing: a slot may not put a follower closer to its leader, or to a
//! sibling's slot, than the safety filter keeps them apart (else the filter would hold the
//! follower off its slot for ever, or the slot would be a contact).
//!
//! One rule for the configuration and for PARAM_SET alike. The filter keeps the offset points
//! of two robots at least their reaches apart; at rest a reach is `R + a + margin`. A follower's
//! slot is measured from its leader's axle, whose offset point is `a_L` ahead, so its distance
//! must exceed both reaches plus `a_L`, plus [`SLOT_MARGIN`]. Two l-psi followers of one leader
//! have slot points `l_d e(psi_d)` in the leader's frame, which must be both reaches apart.

use crate::RobotConfig;
use formation_control::automaton::FormationSpec;
use formation_control::params::Params;
use formation_control::vec2::e;

/// Room beyond the filter's reaches that a slot keeps, m.
pub const SLOT_MARGIN: f64 = 0.1;

/// The safety filter's reach of a robot at rest, m.
fn rest_reach(p: &Params) -> f64 {
    p.robot.radius + p.robot.a + p.safety.margin
}

/// The smallest distance from leader `l`'s axle at which follower `f` may keep its slot, m.
pub fn min_slot_distance(leader: &Params, follower: &Params) -> f64 {
    rest_reach(leader) + rest_reach(follower) + leader.robot.a + SLOT_MARGIN
}

/// Why a slot is refused.
#[derive(Debug, Clone, PartialEq)]
pub struct SlotProblem {
    /// Index of the follower.
    pub robot: usize,
    /// The distance its slot keeps, m.
    pub distance: f64,
    /// The least it must keep, m.
    pub min: f64,
    /// The whole explanation.
    pub message: String,
}

impl SlotProblem {
    /// A form short enough for one STATUSTEXT after a parameter name.
    pub fn short(&self) -> String {
        format!("F{} slot {:.2} m < {:.2} m", self.robot, self.distance, self.min)
    }
}

/// The first follower whose slot (`slot_of(i)`, the configured or a changed one) is too close
/// to its leader or to a sibling's slot.
pub fn slot_problem(robots: &[RobotConfig], slot_of: impl Fn(usize) -> Option<FormationSpec>) -> Option<SlotProblem> {
    for (i, r) in robots.iter().enumerate() {
        let (Some(f), Some(spec)) = (r.formation, slot_of(i)) else { continue };
        let distances = match spec {
            FormationSpec::LPsi(s) => [Some(s.l_d), None],
            FormationSpec::Ll(s) => [Some(s.l13_d), Some(s.l23_d)],
        };
        for (k, (leader, dist)) in f.leaders.iter().zip(distances).enumerate() {
            let (Some(l), Some(d)) = (leader, dist) else { continue };
            let min = min_slot_distance(&robots[*l].params, &r.params);
            if d.is_nan() || d < min {
                let name = match spec {
                    FormationSpec::LPsi(_) => "l_d".to_string(),
                    FormationSpec::Ll(_) => format!("l{}3_d", k + 1),
                };
                let message = format!(
                    "slot {name} = {d:.3} m of `{}` is closer to leader `{}` than {min:.3} m (both robots' radius, offset and safety margin, the leader's offset, and {SLOT_MARGIN} m)",
                    r.id, robots[*l].id
                );
                return Some(SlotProblem { robot: i, distance: d, min, message });
            }
        }
        let FormationSpec::LPsi(mine) = spec else { continue };
        for (j, other) in robots.iter().enumerate().take(i) {
            let (Some(of), Some(FormationSpec::LPsi(theirs))) = (other.formation, slot_of(j)) else { continue };
            if of.leaders[0] != f.leaders[0] || of.leaders[1].is_some() {
                continue;
            }
            let gap = (mine.l_d * e(mine.psi_d) - theirs.l_d * e(theirs.psi_d)).norm();
            let min = rest_reach(&r.params) + rest_reach(&other.params);
            if gap.is_nan() || gap < min {
                let message = format!(
                    "slot of `{}` is {gap:.3} m from the slot of `{}`, closer than {min:.3} m (both robots' radius, offset and safety margin)",
                    r.id, other.id
                );
                return Some(SlotProblem { robot: i, distance: gap, min, message });
            }
        }
    }
    None
}

/// The longest distance a slot asks for, m.
pub fn longest_distance(spec: &FormationSpec) -> f64 {
    match spec {
        FormationSpec::LPsi(s) => s.l_d,
        FormationSpec::Ll(s) => s.l13_d.max(s.l23_d),
    }
}
