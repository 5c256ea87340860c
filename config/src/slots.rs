//! The formation slots' spacing: a slot may not put a follower closer to its leader, or to a
//! sibling's slot, than the safety filter keeps them apart (else the filter would hold the
//! follower off its slot for ever, or the slot would be a contact).
//!
//! One rule for the configuration and for PARAM_SET alike. The filter keeps the offset points
//! of two robots at least their reaches apart; at rest a reach is `R + a + margin`. A follower's
//! slot is measured from its leader's axle, whose offset point is `a_L` ahead, so its distance
//! must exceed both reaches plus `a_L`, plus [`SLOT_MARGIN`]. Two l-psi followers of one leader
//! have slot points `l_d e(psi_d)` in the leader's frame, which must be both reaches apart.
//!
//! Beyond one leader's followers, the formation's steady shape (driving straight, every heading
//! the root leader's) places every robot reached through l-psi slots from a leader; any two of
//! them must be both reaches apart too (a follower of a follower can land on another robot). An
//! l-l follower whose two leaders are so placed must be able to close its triangle, with
//! [`TRIANGLE_MARGIN`] to spare; two l-l followers of the same leaders with the same distances
//! would share their slot point.

use crate::RobotConfig;
use formation_control::automaton::FormationSpec;
use formation_control::params::Params;
use formation_control::vec2::{Vec2, e};

/// Room beyond the filter's reaches that a slot keeps, m.
pub const SLOT_MARGIN: f64 = 0.1;
/// Room an l-l slot's triangle keeps from the collinear (singular) cases, m.
pub const TRIANGLE_MARGIN: f64 = 0.05;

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
    shape_problem(robots, &slot_of)
}

/// Each robot's offset point in the formation's steady shape, with the index of its root leader:
/// driving straight, every heading 0, the root's axle at the origin. Placed through l-psi slots
/// only (`None` for l-l followers and every robot behind one, or behind a leader cycle).
fn lpsi_shape(robots: &[RobotConfig], slot_of: &impl Fn(usize) -> Option<FormationSpec>) -> Vec<Option<(usize, Vec2)>> {
    let n = robots.len();
    let mut shape: Vec<Option<(usize, Vec2)>> = vec![None; n];
    let mut settled = vec![false; n];
    // A robot is placed once its leader is: at most one pass per robot of the longest chain.
    for _ in 0..n {
        let mut changed = false;
        for i in 0..n {
            if settled[i] {
                continue;
            }
            let a = robots[i].params.robot.a;
            let place = match (robots[i].formation, slot_of(i)) {
                (None, _) => Some(Some((i, Vec2::new(a, 0.0)))),
                (Some(f), Some(FormationSpec::LPsi(s))) => match f.leaders[0] {
                    Some(l) if l < n && settled[l] => Some(shape[l].map(|(root, p)| {
                        let axle = p - Vec2::new(robots[l].params.robot.a, 0.0);
                        (root, axle + s.l_d * e(s.psi_d))
                    })),
                    Some(l) if l < n => None,
                    _ => Some(None),
                },
                _ => Some(None),
            };
            if let Some(p) = place {
                shape[i] = p;
                settled[i] = true;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    shape
}

/// Problems of the formation as a whole (see the module): two placed robots closer than their
/// reaches, an l-l triangle that cannot close, two l-l slots that are one point.
fn shape_problem(robots: &[RobotConfig], slot_of: &impl Fn(usize) -> Option<FormationSpec>) -> Option<SlotProblem> {
    let shape = lpsi_shape(robots, slot_of);
    for i in 0..robots.len() {
        let Some((root_i, p_i)) = shape[i] else { continue };
        for j in 0..i {
            let Some((root_j, p_j)) = shape[j] else { continue };
            let gap = (p_i - p_j).norm();
            let min = rest_reach(&robots[i].params) + rest_reach(&robots[j].params);
            if root_i == root_j && (gap.is_nan() || gap < min) {
                let message = format!(
                    "in the formation's shape (driving straight), `{}` keeps its slot {gap:.3} m from `{}`, closer than {min:.3} m (both robots' radius, offset and safety margin)",
                    robots[i].id, robots[j].id
                );
                return Some(SlotProblem { robot: i, distance: gap, min, message });
            }
        }
    }
    for (i, r) in robots.iter().enumerate() {
        let (Some(f), Some(FormationSpec::Ll(s))) = (r.formation, slot_of(i)) else { continue };
        let [Some(l1), Some(l2)] = f.leaders else { continue };
        // Its two leaders, where they are in the shape: their axles' distance.
        if let (Some(Some((root1, p1))), Some(Some((root2, p2)))) = (shape.get(l1), shape.get(l2))
            && root1 == root2
        {
            let axle = |l: usize, p: Vec2| p - Vec2::new(robots[l].params.robot.a, 0.0);
            let d = (axle(l1, *p1) - axle(l2, *p2)).norm();
            let closes = (s.l13_d - s.l23_d).abs() + TRIANGLE_MARGIN < d && d < s.l13_d + s.l23_d - TRIANGLE_MARGIN;
            if !closes {
                let message = format!(
                    "l-l slot of `{}` (l13_d = {:.3} m, l23_d = {:.3} m) cannot be kept: its leaders `{}` and `{}` are {d:.3} m apart in the formation's shape, and a triangle needs |l13_d - l23_d| < {d:.3} m < l13_d + l23_d, with {TRIANGLE_MARGIN} m to spare",
                    r.id, s.l13_d, s.l23_d, robots[l1].id, robots[l2].id
                );
                return Some(SlotProblem { robot: i, distance: d, min: (s.l13_d - s.l23_d).abs(), message });
            }
        }
        for (j, other) in robots.iter().enumerate().take(i) {
            let (Some(of), Some(FormationSpec::Ll(t))) = (other.formation, slot_of(j)) else { continue };
            let same = |a: f64, b: f64| (a - b).abs() < 1e-9;
            let twin = (of.leaders == f.leaders && same(t.l13_d, s.l13_d) && same(t.l23_d, s.l23_d))
                || (of.leaders == [f.leaders[1], f.leaders[0]] && same(t.l13_d, s.l23_d) && same(t.l23_d, s.l13_d));
            if twin {
                let message = format!(
                    "l-l slots of `{}` and `{}` are the same point: the same leaders at the same distances",
                    r.id, other.id
                );
                return Some(SlotProblem {
                    robot: i,
                    distance: 0.0,
                    min: rest_reach(&r.params) + rest_reach(&other.params),
                    message,
                });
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
