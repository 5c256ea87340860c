//! The l-psi follower: distance and bearing to one leader (spec §3, paper 3.2).
//!
//! `l` and `psi` are measured from the leader's **origin** to the follower's offset point P.

use super::{LawOutput, LeaderFrame, LeaderState};
use crate::angle::wrap;
use crate::atan::atan2;
use crate::error::{ControlError, ensure_finite};
use crate::kinematics::{Frame, Pose};
use crate::params::{FormationParams, RobotParams};
use crate::vec2::{Vec2, bearing, cross, e, e_perp, length_and_direction};

/// A follower's place relative to its leader.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LPsiSlot {
    /// Desired distance from the leader origin to the follower's P, m.
    pub l_d: f64,
    /// Desired bearing of P in the leader frame, rad (pi: directly behind).
    pub psi_d: f64,
}

/// An l-psi slot with `e(psi_d)` computed once, when the slot is set, instead of every tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LPsiTarget {
    /// Desired distance from the leader origin to the follower's P, m.
    pub l_d: f64,
    /// Desired bearing of P in the leader frame, rad.
    pub psi_d: f64,
    /// `e(psi_d) = (cos psi_d, sin psi_d)`.
    pub psi_d_unit: Vec2,
}

impl LPsiTarget {
    /// The target of `slot`.
    pub fn new(slot: &LPsiSlot) -> Self {
        Self { l_d: slot.l_d, psi_d: slot.psi_d, psi_d_unit: e(slot.psi_d) }
    }
}

/// The relative geometry of spec §3.
///
/// The law needs `l` and the unit vectors `e(beta)` and `e(psi) = (cos psi, sin psi)`; from the
/// two robots' frames they take one square root and no trigonometry. The angles of the spec
/// (`psi`, `beta`, `gamma`, `theta_ls`) are methods, computed on demand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LPsiGeometry {
    /// Distance leader origin -> follower P, m.
    pub l: f64,
    /// `(cos beta, sin beta)`: the unit vector leader origin -> P.
    pub radial: Vec2,
    /// `e(psi) = (cos psi, sin psi)`: the direction to P in the leader frame.
    pub psi_unit: Vec2,
    theta_f: f64,
    theta_l: f64,
}

impl LPsiGeometry {
    /// Computes the geometry of `follower` (with offset `a`) relative to `leader`.
    pub fn new(follower: &Pose, leader: &Pose, a: f64) -> Self {
        Self::of_frames(&Frame::new(*follower), &Frame::new(*leader), a)
    }

    /// [`LPsiGeometry::new`] from frames whose headings are already known.
    #[inline]
    pub fn of_frames(follower: &Frame, leader: &Frame, a: f64) -> Self {
        let (l, radial) = length_and_direction(follower.offset_point(a) - leader.origin());
        // e(beta - theta_L) is e(beta) seen from the leader's heading.
        let h = leader.heading;
        let psi_unit = Vec2::new(h.dot(&radial), cross(&h, &radial));
        Self { l, radial, psi_unit, theta_f: follower.pose.theta, theta_l: leader.pose.theta }
    }

    /// Bearing of P in the leader frame, `wrap(beta - theta_L)`, rad.
    pub fn psi(&self) -> f64 {
        wrap(bearing(&self.psi_unit))
    }

    /// World bearing of P from the leader origin, rad.
    pub fn beta(&self) -> f64 {
        bearing(&self.radial)
    }

    /// `wrap(beta - theta_F)`.
    pub fn gamma(&self) -> f64 {
        wrap(self.beta() - self.theta_f)
    }

    /// `wrap(theta_L - theta_F)`.
    pub fn theta_ls(&self) -> f64 {
        wrap(self.theta_l - self.theta_f)
    }
}

/// Latched state of the l-psi law: whether the Cartesian fallback is active.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LPsiMemory {
    /// True while the follower tracks its Cartesian slot because `l` is too small.
    pub cartesian: bool,
}

/// Offset-point velocity of the follower under the l-psi law.
///
/// P-velocity form [A5]: `q = e(beta)(k_l e_l + v_L cos psi) + e_perp(beta)(l k_psi e_psi + l omega_L - v_L sin psi)`,
/// with the Cartesian fallback of spec §3 while `l < l_min` (hysteresis `l_hys`).
pub fn lpsi_point_velocity(
    follower: &Pose,
    leader: &LeaderState,
    slot: &LPsiSlot,
    robot: &RobotParams,
    gains: &FormationParams,
    memory: &mut LPsiMemory,
) -> Result<(Vec2, bool), ControlError> {
    let target = LPsiTarget::new(slot);
    lpsi_point_velocity_frames(&Frame::new(*follower), &LeaderFrame::new(leader), &target, robot, gains, memory)
}

/// [`lpsi_point_velocity`] from frames whose headings are already known (the automaton's form).
#[inline]
pub fn lpsi_point_velocity_frames(
    follower: &Frame,
    leader: &LeaderFrame,
    slot: &LPsiTarget,
    robot: &RobotParams,
    gains: &FormationParams,
    memory: &mut LPsiMemory,
) -> Result<(Vec2, bool), ControlError> {
    let (fp, lp) = (&follower.pose, &leader.frame.pose);
    ensure_finite("follower pose", &[fp.x, fp.y, fp.theta])?;
    ensure_finite("leader state", &[lp.x, lp.y, lp.theta, leader.twist.v, leader.twist.omega])?;
    ensure_finite("slot", &[slot.l_d, slot.psi_d])?;
    let g = LPsiGeometry::of_frames(follower, &leader.frame, robot.a);
    if memory.cartesian {
        if g.l > gains.l_min + gains.l_hys {
            memory.cartesian = false;
        }
    } else if g.l < gains.l_min {
        memory.cartesian = true;
    }
    let (v_l, w_l) = (leader.twist.v, leader.twist.omega);
    if memory.cartesian {
        let slot_angle = lp.theta + slot.psi_d;
        let target = lp.origin() + slot.l_d * e(slot_angle);
        let target_vel = v_l * leader.frame.heading + slot.l_d * w_l * e_perp(slot_angle);
        let q = target_vel + gains.k_l * (target - follower.offset_point(robot.a));
        return Ok((q, true));
    }
    let e_l = slot.l_d - g.l;
    // e(psi_d - psi) = e(psi_d) e(psi)*: the atan2 of a small angle once the slot is held
    // (the polynomial atan2: the standard one was a sixth of the follower's tick).
    let u = slot.psi_d_unit;
    let e_psi = wrap(atan2(u.y * g.psi_unit.x - u.x * g.psi_unit.y, u.x * g.psi_unit.x + u.y * g.psi_unit.y));
    let (c_psi, s_psi) = (g.psi_unit.x, g.psi_unit.y);
    let (radial, tangential) = (g.radial, Vec2::new(-g.radial.y, g.radial.x));
    let q =
        radial * (gains.k_l * e_l + v_l * c_psi) + tangential * (g.l * gains.k_psi * e_psi + g.l * w_l - v_l * s_psi);
    Ok((q, false))
}

/// The l-psi formation law: `u = J2^-1([k_l e_l; k_psi e_psi] - K2 w)` in P-velocity form.
///
/// Closed loop without limits: `e_l' = -k_l e_l`, `e_psi' = -k_psi e_psi` for any leader motion [C2].
pub fn lpsi_control(
    follower: &Pose,
    leader: &LeaderState,
    slot: &LPsiSlot,
    robot: &RobotParams,
    gains: &FormationParams,
    memory: &mut LPsiMemory,
) -> Result<LawOutput, ControlError> {
    let (q, guarded) = lpsi_point_velocity(follower, leader, slot, robot, gains, memory)?;
    Ok(LawOutput::from_point_velocity(follower, robot.a, q, guarded))
}

/// The closed-form `J2^-1` law of spec §3 (kept to check the P-velocity form [A5]).
pub fn lpsi_control_matrix_form(
    follower: &Pose,
    leader: &LeaderState,
    slot: &LPsiSlot,
    a: f64,
    gains: &FormationParams,
) -> crate::kinematics::Twist {
    let g = LPsiGeometry::new(follower, &leader.pose, a);
    let (v_l, w_l) = (leader.twist.v, leader.twist.omega);
    let r1 = gains.k_l * (slot.l_d - g.l) + v_l * g.psi().cos();
    let r2 = gains.k_psi * wrap(slot.psi_d - g.psi()) - v_l * g.psi().sin() / g.l + w_l;
    let (sg, cg) = g.gamma().sin_cos();
    crate::kinematics::Twist { v: cg * r1 - g.l * sg * r2, omega: (sg * r1 + g.l * cg * r2) / a }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{Twist, integrate};
    use crate::test_support::*;
    use nalgebra::{Matrix2, Matrix3x2, Vector3};
    use proptest::prelude::*;

    /// Outputs (l, psi, theta_ls) of a pair, for finite differences.
    fn outputs(f: &Pose, l: &Pose, a: f64) -> Vector3<f64> {
        let g = LPsiGeometry::new(f, l, a);
        Vector3::new(g.l, g.psi(), g.theta_ls())
    }

    fn jk(g: &LPsiGeometry, a: f64) -> (Matrix3x2<f64>, Matrix3x2<f64>) {
        let (sg, cg) = g.gamma().sin_cos();
        let (sp, cp) = g.psi().sin_cos();
        let j = Matrix3x2::new(cg, a * sg, -sg / g.l, a * cg / g.l, 0.0, -1.0);
        let k = Matrix3x2::new(-cp, 0.0, sp / g.l, -1.0, 0.0, 1.0);
        (j, k)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [A2] `(l, psi, theta_ls)' = J u + K w` against central differences; [A3] the printed K is wrong.
        #[test]
        fn a2_a3_lpsi_state_equations(fp in pose_strategy(), lp in pose_strategy(), u in twist_strategy(), w in twist_strategy()) {
            let a = 0.1;
            let g = LPsiGeometry::new(&fp, &lp, a);
            prop_assume!(g.l > 0.3);
            let h = 1e-6;
            let fwd = outputs(&integrate(&fp, u, h), &integrate(&lp, w, h), a);
            let back = outputs(&integrate(&fp, Twist::new(-u.v, -u.omega), h), &integrate(&lp, Twist::new(-w.v, -w.omega), h), a);
            let mut fd = fwd - back;
            for i in 1..3 { fd[i] = wrap(fd[i]); }
            fd /= 2.0 * h;
            let (j, k) = jk(&g, a);
            let uv = nalgebra::Vector2::new(u.v, u.omega);
            let wv = nalgebra::Vector2::new(w.v, w.omega);
            let model = j * uv + k * wv;
            prop_assert!((fd - model).amax() < 1e-6, "fd {fd:?} model {model:?}");
            // The paper's printed first column of K is (cos psi, -sin psi / l, 0): it misses
            // whenever the leader drives.
            let mut k_paper = k;
            k_paper[(0, 0)] = -k[(0, 0)];
            k_paper[(1, 0)] = -k[(1, 0)];
            let paper = j * uv + k_paper * wv;
            let miss = (fd - paper).amax();
            prop_assert!(w.v.abs() < 0.05 || miss > 1e-3, "paper K should miss, miss {miss}");
        }

        /// `psi` from the leader's heading vector is spec §3's `wrap(beta - theta_L)`, in (-pi, pi],
        /// and `psi_unit` is `(cos psi, sin psi)`.
        #[test]
        fn psi_from_heading_is_the_wrapped_bearing(fp in pose_strategy(), lp in pose_strategy()) {
            let a = 0.1;
            let g = LPsiGeometry::new(&fp, &lp, a);
            let r = fp.offset_point(a) - lp.origin();
            let beta = bearing(&r);
            prop_assert!((g.beta() - beta).abs() < 1e-12);
            prop_assert!(wrap(g.psi() - wrap(beta - lp.theta)).abs() < 1e-12);
            prop_assert!(g.psi() > -std::f64::consts::PI && g.psi() <= std::f64::consts::PI);
            prop_assert!((g.psi_unit - e(g.psi())).norm() < 1e-12);
            prop_assert!(wrap(g.gamma() - wrap(beta - fp.theta)).abs() < 1e-12);
        }

        /// [A4] det J2 = a/l and the closed-form inverse; [A5] the matrix form equals the P form.
        #[test]
        fn a4_a5_inverse_and_point_form(fp in pose_strategy(), lp in pose_strategy(), w in twist_strategy(), ld in 0.5f64..2.0, psid in -3.2f64..3.2) {
            let a = 0.1;
            let g = LPsiGeometry::new(&fp, &lp, a);
            prop_assume!(g.l > 0.3);
            let (j, _) = jk(&g, a);
            let j2 = Matrix2::new(j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]);
            prop_assert!(((j2.determinant() - a / g.l) / (a / g.l)).abs() < 1e-12);
            let (sg, cg) = g.gamma().sin_cos();
            let inv = Matrix2::new(cg, -g.l * sg, sg / a, g.l * cg / a);
            prop_assert!((inv * j2 - Matrix2::identity()).amax() < 1e-12);
            let leader = LeaderState { pose: lp, twist: w };
            let slot = LPsiSlot { l_d: ld, psi_d: psid };
            let gains = FormationParams::default();
            let robot = RobotParams::default();
            let p_form = lpsi_control(&fp, &leader, &slot, &robot, &gains, &mut LPsiMemory::default()).unwrap().twist;
            let m_form = lpsi_control_matrix_form(&fp, &leader, &slot, a, &gains);
            let scale = 1.0 + m_form.v.abs() + m_form.omega.abs();
            prop_assert!((p_form.v - m_form.v).abs() / scale < 1e-12 && (p_form.omega - m_form.omega).abs() / scale < 1e-12);
        }
    }

    /// [C2] Exactness of the linearized loop: e_l and e_psi decay as exp(-k t) while the leader drives a curve.
    #[test]
    fn c2_lpsi_exactness() {
        let robot = RobotParams::default();
        let gains = FormationParams { k_l: 0.8, k_psi: 1.3, ..FormationParams::default() };
        for seed in 0..5u64 {
            let mut rng = rng(seed);
            let slot = LPsiSlot { l_d: 1.2, psi_d: uniform(&mut rng, -3.1, 3.1) };
            let mut leader = Pose::new(0.0, 0.0, uniform(&mut rng, -3.0, 3.0));
            let mut follower =
                Pose::new(uniform(&mut rng, -2.0, 2.0), uniform(&mut rng, -2.0, 2.0), uniform(&mut rng, -3.0, 3.0));
            let g0 = LPsiGeometry::new(&follower, &leader, robot.a);
            assert!(g0.l > 0.5);
            let (el0, epsi0) = (slot.l_d - g0.l, wrap(slot.psi_d - g0.psi()));
            let h = 5e-4;
            let mut worst: f64 = 0.0;
            for i in 0..6000 {
                let t = i as f64 * h;
                let wl = |t: f64| Twist::new(0.3, 0.2 * (2.0 * std::f64::consts::PI * t / 25.0).sin());
                // RK4 of the joint system, the leader's input a known function of time.
                (follower, leader) = rk4_pair(&follower, &leader, t, h, |f, l, t| {
                    let ls = LeaderState { pose: *l, twist: wl(t) };
                    let u = lpsi_control(f, &ls, &slot, &robot, &gains, &mut LPsiMemory::default()).unwrap().twist;
                    (u, wl(t))
                });
                let g = LPsiGeometry::new(&follower, &leader, robot.a);
                let tt = t + h;
                worst = worst.max(((slot.l_d - g.l) - el0 * (-gains.k_l * tt).exp()).abs());
                worst = worst.max((wrap(slot.psi_d - g.psi()) - epsi0 * (-gains.k_psi * tt).exp()).abs());
            }
            assert!(worst < 1e-9, "seed {seed}: deviation {worst}");
        }
    }

    #[test]
    fn cartesian_fallback_near_leader_is_finite_and_latched() {
        let robot = RobotParams::default();
        let gains = FormationParams::default();
        let leader = LeaderState { pose: Pose::new(0.0, 0.0, 0.3), twist: Twist::new(0.3, 0.1) };
        let slot = LPsiSlot { l_d: 1.0, psi_d: std::f64::consts::PI };
        let mut mem = LPsiMemory::default();
        // P exactly on the leader origin: l = 0, psi undefined.
        let f = Pose::new(-robot.a, 0.0, 0.0);
        let out = lpsi_control(&f, &leader, &slot, &robot, &gains, &mut mem).unwrap();
        assert!(out.guarded && mem.cartesian && out.twist.is_finite());
        // Inside the hysteresis band the fallback stays on.
        let f = Pose::new(-0.22 - robot.a, 0.0, 0.0);
        assert!(lpsi_control(&f, &leader, &slot, &robot, &gains, &mut mem).unwrap().guarded);
        let f = Pose::new(-0.3 - robot.a, 0.0, 0.0);
        assert!(!lpsi_control(&f, &leader, &slot, &robot, &gains, &mut mem).unwrap().guarded);
    }

    #[test]
    fn non_finite_leader_is_an_error() {
        let leader = LeaderState { pose: Pose::new(0.0, 0.0, 0.0), twist: Twist::new(f64::NAN, 0.0) };
        let slot = LPsiSlot { l_d: 1.0, psi_d: 3.0 };
        let r = lpsi_control(
            &Pose::new(-1.0, 0.0, 0.0),
            &leader,
            &slot,
            &RobotParams::default(),
            &FormationParams::default(),
            &mut LPsiMemory::default(),
        );
        assert!(matches!(r, Err(ControlError::NonFinite(_))));
    }
}
