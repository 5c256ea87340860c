//! The l-l follower: distances to two leaders (spec §4, paper 3.2).
//!
//! Follower 3 keeps the distances from its offset point P to the **origins** of leaders 1 and 2.

use super::{LawOutput, LeaderFrame, LeaderState};
use crate::angle::{circular_mean, wrap};
use crate::error::{ControlError, ensure_finite};
use crate::kinematics::{Frame, Pose};
use crate::params::{FormationParams, RobotParams};
use crate::solve::solve_rows;
use crate::vec2::{Vec2, bearing, length_and_direction};

/// A follower's place relative to two leaders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LlSlot {
    /// Desired distance from leader 1's origin to P, m.
    pub l13_d: f64,
    /// Desired distance from leader 2's origin to P, m.
    pub l23_d: f64,
}

/// Geometry of P relative to one leader: `(l_i3, beta_i3, psi_i3, gamma_i3)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    /// Distance, m.
    pub l: f64,
    /// World bearing leader origin -> P, rad.
    pub beta: f64,
    /// `wrap(beta - theta_i)`.
    pub psi: f64,
    /// `wrap(beta - theta_3)`.
    pub gamma: f64,
    /// `e(beta)`: the unit vector leader origin -> P.
    pub radial: Vec2,
}

impl LegGeometry {
    /// Computes the leg from `leader` to `follower`'s offset point.
    pub fn new(follower: &Pose, leader: &Pose, a: f64) -> Self {
        Self::to_point(follower.offset_point(a), follower.theta, leader)
    }

    /// The leg from `leader` to the point `p` of a follower with heading `theta`.
    #[inline]
    pub fn to_point(p: Vec2, theta: f64, leader: &Pose) -> Self {
        let (l, radial) = length_and_direction(p - leader.origin());
        let beta = bearing(&radial);
        Self { l, beta, psi: wrap(beta - leader.theta), gamma: wrap(beta - theta), radial }
    }
}

/// `theta123 = wrap(circmean(theta1, theta2) - theta3)`, the internal heading of spec §4.
pub fn theta123(l1: &Pose, l2: &Pose, f: &Pose) -> f64 {
    wrap(circular_mean(l1.theta, l2.theta) - f.theta)
}

/// The l-l law in P-velocity form: `G q = r` with `G = [e(beta13); e(beta23)]`,
/// `r = [k_ll(l13_d - l13) + v1 cos psi13; k_ll(l23_d - l23) + v2 cos psi23]`, then `u = M^-1 q`.
///
/// Near the collinear singularity (`|det G| < eps_sing`) damped least squares keeps the command
/// finite and sets `guarded`. Closed loop otherwise: `e_i3' = -k_ll e_i3` [C3].
pub fn ll_control(
    follower: &Pose,
    leader1: &LeaderState,
    leader2: &LeaderState,
    slot: &LlSlot,
    robot: &RobotParams,
    gains: &FormationParams,
) -> Result<LawOutput, ControlError> {
    let (l1, l2) = (LeaderFrame::new(leader1), LeaderFrame::new(leader2));
    ll_control_frames(&Frame::new(*follower), &l1, &l2, slot, robot, gains)
}

/// [`ll_control`] from frames whose headings are already known (the automaton's form): the
/// law needs only `l_i3`, `e(beta_i3)` and `cos psi_i3 = e(theta_i) . e(beta_i3)`, no angle.
#[inline]
pub fn ll_control_frames(
    follower: &Frame,
    leader1: &LeaderFrame,
    leader2: &LeaderFrame,
    slot: &LlSlot,
    robot: &RobotParams,
    gains: &FormationParams,
) -> Result<LawOutput, ControlError> {
    let fp = &follower.pose;
    ensure_finite("follower pose", &[fp.x, fp.y, fp.theta])?;
    if !leader1.state().is_finite() || !leader2.state().is_finite() {
        return Err(ControlError::NonFinite("leader state"));
    }
    ensure_finite("slot", &[slot.l13_d, slot.l23_d])?;
    let p = follower.offset_point(robot.a);
    let (l13, e13) = length_and_direction(p - leader1.frame.origin());
    let (l23, e23) = length_and_direction(p - leader2.frame.origin());
    let r = Vec2::new(
        gains.k_ll * (slot.l13_d - l13) + leader1.twist.v * leader1.frame.heading.dot(&e13),
        gains.k_ll * (slot.l23_d - l23) + leader2.twist.v * leader2.frame.heading.dot(&e23),
    );
    let s = solve_rows(e13, e23, r, gains.eps_sing, gains.lambda0);
    Ok(LawOutput::from_frame_velocity(follower, robot.a, s.q, s.damped))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{Twist, integrate};
    use crate::test_support::*;
    use crate::vec2::e;
    use nalgebra::{Matrix2, Vector3};
    use proptest::prelude::*;

    fn outputs(f: &Pose, l1: &Pose, l2: &Pose, a: f64) -> Vector3<f64> {
        Vector3::new(LegGeometry::new(f, l1, a).l, LegGeometry::new(f, l2, a).l, theta123(l1, l2, f))
    }

    fn minus(t: Twist) -> Twist {
        Twist::new(-t.v, -t.omega)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [A6] l-l state equations (with omega_1, not the printed omega_4) against central differences.
        #[test]
        fn a6_ll_state_equations(f in pose_strategy(), l1 in pose_strategy(), l2 in pose_strategy(),
                                 u in twist_strategy(), w1 in twist_strategy(), w2 in twist_strategy()) {
            let a = 0.1;
            let (g1, g2) = (LegGeometry::new(&f, &l1, a), LegGeometry::new(&f, &l2, a));
            prop_assume!(g1.l > 0.2 && g2.l > 0.2);
            // theta123 is not differentiable where the two leader headings are opposite.
            prop_assume!(wrap(l2.theta - l1.theta).abs() < 3.0);
            let h = 1e-6;
            let fwd = outputs(&integrate(&f, u, h), &integrate(&l1, w1, h), &integrate(&l2, w2, h), a);
            let back = outputs(&integrate(&f, minus(u), h), &integrate(&l1, minus(w1), h), &integrate(&l2, minus(w2), h), a);
            let mut fd = fwd - back;
            fd[2] = wrap(fd[2]);
            fd /= 2.0 * h;
            let model = Vector3::new(
                g1.gamma.cos() * u.v + a * g1.gamma.sin() * u.omega - g1.psi.cos() * w1.v,
                g2.gamma.cos() * u.v + a * g2.gamma.sin() * u.omega - g2.psi.cos() * w2.v,
                (w1.omega + w2.omega) / 2.0 - u.omega,
            );
            prop_assert!((fd - model).amax() < 1e-6, "fd {fd:?} model {model:?}");
            // [A7] det J_ll = a sin(gamma23 - gamma13).
            let j = Matrix2::new(g1.gamma.cos(), a * g1.gamma.sin(), g2.gamma.cos(), a * g2.gamma.sin());
            prop_assert!((j.determinant() - a * (g2.gamma - g1.gamma).sin()).abs() < 1e-12);
        }

        /// [A7] Collinear configurations are exactly singular, and the law stays finite and flagged there.
        #[test]
        fn a7_collinear_is_singular(x1 in -3.0f64..3.0, y1 in -3.0f64..3.0, dir in -3.1f64..3.1,
                                    d2 in 0.5f64..2.0, s in -3.0f64..3.0, th in -3.1f64..3.1) {
            prop_assume!(s.abs() > 0.05 && (s - d2).abs() > 0.05);
            let a = 0.1;
            let l1 = Pose::new(x1, y1, 0.3);
            let l2 = Pose::new(x1 + d2 * dir.cos(), y1 + d2 * dir.sin(), -0.2);
            // P on the line through both leader origins.
            let p = l1.origin() + s * e(dir);
            let f = Pose::new(p.x - a * th.cos(), p.y - a * th.sin(), th);
            let (g1, g2) = (LegGeometry::new(&f, &l1, a), LegGeometry::new(&f, &l2, a));
            prop_assert!((a * (g2.gamma - g1.gamma).sin()).abs() < 1e-13);
            let out = ll_control(&f, &LeaderState { pose: l1, twist: Twist::new(0.3, 0.1) },
                &LeaderState { pose: l2, twist: Twist::new(0.3, -0.1) },
                &LlSlot { l13_d: 1.2, l23_d: 1.2 }, &RobotParams::default(), &FormationParams::default()).unwrap();
            prop_assert!(out.guarded && out.twist.is_finite());
        }
    }

    /// [C3] With both leaders driving curves, e_13 and e_23 decay as exp(-k_ll t).
    #[test]
    fn c3_ll_exactness() {
        let robot = RobotParams::default();
        let gains = FormationParams { k_ll: 0.9, ..FormationParams::default() };
        let slot = LlSlot { l13_d: 1.2, l23_d: 1.2 };
        for seed in 0..5u64 {
            let mut rng = rng(seed);
            let l1 = Pose::new(0.0, 0.0, 0.0);
            let l2 = Pose::new(0.0, -1.2, 0.0);
            // Start near the mirror-side-free slot behind and between the leaders.
            let f = Pose::new(
                -1.0 + uniform(&mut rng, -0.3, 0.3),
                -0.6 + uniform(&mut rng, -0.3, 0.3),
                uniform(&mut rng, -1.0, 1.0),
            );
            let (e10, e20) =
                (slot.l13_d - LegGeometry::new(&f, &l1, robot.a).l, slot.l23_d - LegGeometry::new(&f, &l2, robot.a).l);
            let w = |t: f64| Twist::new(0.3, 0.1 * (t * 0.5).sin());
            let h = 5e-4;
            let (mut f, mut l1, mut l2) = (f, l1, l2);
            let mut worst: f64 = 0.0;
            for i in 0..6000 {
                let t = i as f64 * h;
                (f, l1, l2) = rk4_triple(&f, &l1, &l2, t, h, |f, l1, l2, t| {
                    let a1 = LeaderState { pose: *l1, twist: w(t) };
                    let a2 = LeaderState { pose: *l2, twist: w(t) };
                    let out = ll_control(f, &a1, &a2, &slot, &robot, &gains).unwrap();
                    assert!(!out.guarded);
                    (out.twist, w(t), w(t))
                });
                let tt = t + h;
                let d = (-gains.k_ll * tt).exp();
                worst = worst.max((slot.l13_d - LegGeometry::new(&f, &l1, robot.a).l - e10 * d).abs());
                worst = worst.max((slot.l23_d - LegGeometry::new(&f, &l2, robot.a).l - e20 * d).abs());
            }
            assert!(worst < 1e-9, "seed {seed}: deviation {worst}");
        }
    }
}
