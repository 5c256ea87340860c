//! Obstacle avoidance with two outputs: reference distance `l` and obstacle distance `d_obs`
//! (spec §5, paper 3.3 corrected: `A^-1`, RHS sign `c2 (2R - d)` in the `d` row, angles from P).

use super::{LawOutput, LeaderState};
use crate::angle::wrap;
use crate::error::{ControlError, ensure_finite};
use crate::kinematics::Pose;
use crate::params::{FormationParams, ObstacleParams, RobotParams};
use crate::solve::solve_rows;
use crate::vec2::{Vec2, bearing, e};

/// Radius used for a locally flat boundary (a polygon edge), m. Large enough that the
/// curvature terms vanish, small enough that `|c - P| - rho` keeps sub-micrometre precision.
pub const FLAT_RADIUS: f64 = 1.0e3;

/// The nearest obstacle as sensed from P, as its local osculating circle.
///
/// A circular obstacle is itself; a polygon vertex or a point is a circle of radius 0 at the
/// vertex; a polygon edge is a circle of radius [`FLAT_RADIUS`] tangent to the edge at the
/// nearest point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleObs {
    /// Identifier of the obstacle (index in the map); a change re-latches the side.
    pub id: u32,
    /// Centre of the local circle, m.
    pub center: Vec2,
    /// Radius of the local circle, m (0 for a point).
    pub radius: f64,
}

impl ObstacleObs {
    /// An obstacle from the nearest boundary point `nearest` seen from `p`, with local radius
    /// of curvature `radius` (0 for a vertex, [`FLAT_RADIUS`] for an edge).
    pub fn from_nearest_point(id: u32, p: Vec2, nearest: Vec2, radius: f64) -> Self {
        let d = nearest - p;
        let n = d.norm();
        let center = if n > 0.0 { nearest + d * (radius / n) } else { nearest };
        Self { id, center, radius }
    }

    /// The obstacle from a range reading taken at `pose` (offset `a`): signed distance from P,
    /// bearing of the centre direction in the robot frame, local radius of curvature.
    pub fn from_range(id: u32, pose: &Pose, a: f64, distance: f64, bearing: f64, radius: f64) -> Self {
        let p = pose.offset_point(a);
        Self { id, center: p + (distance + radius) * e(pose.theta + bearing), radius }
    }

    /// The range reading of this obstacle from `pose`: (signed distance from P, bearing of the
    /// centre direction in the robot frame), the inverse of [`ObstacleObs::from_range`].
    pub fn range_from(&self, pose: &Pose, a: f64) -> (f64, f64) {
        let p = pose.offset_point(a);
        let (_, alpha) = self.normal(p);
        (self.distance(p), wrap(alpha - pose.theta))
    }

    /// Distance from `p` to the boundary, `|c - p| - rho` (negative inside).
    #[inline]
    pub fn distance(&self, p: Vec2) -> f64 {
        (self.center - p).norm() - self.radius
    }

    /// Unit vector from `p` toward the obstacle, `n = (c - p)/|c - p|`, and its bearing `alpha`.
    #[inline]
    pub fn normal(&self, p: Vec2) -> (Vec2, f64) {
        let w = self.center - p;
        let n = w.norm();
        if n > 0.0 { (w / n, bearing(&w)) } else { (Vec2::new(1.0, 0.0), 0.0) }
    }

    /// True when centre and radius are finite.
    pub fn is_finite(&self) -> bool {
        self.center.x.is_finite() && self.center.y.is_finite() && self.radius.is_finite()
    }
}

/// What the distance row of the avoidance law tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AvoidReference {
    /// Leader: the current sub-goal, `l_d = 0`, no feed-forward.
    Goal(Vec2),
    /// Follower: the (first) leader's origin at formation distance `l_d`, feed-forward `v_L cos psi`.
    Leader {
        /// The leader's state.
        leader: LeaderState,
        /// Desired distance to the leader origin, m.
        l_d: f64,
    },
}

/// Side of the obstacle to pass on: `+1` keeps it on the right (clockwise), `-1` on the left.
pub type Side = f64;

/// The avoidance law in P form: `G q = r` with `G = [e(beta); -n]`,
/// `r = [clip(c1_obs (l_d - l), +-r1_max) + v_L cos psi; c2_obs (2R - d_obs)]`, then `u = M^-1 q`.
///
/// Gives `l' = c1_obs (l_d - l)` and `d_obs' = c2_obs (2R - d_obs)` while unclamped [A10], [C4].
/// Near the singularity (reference, P and obstacle collinear) damped least squares is used and a
/// tie-break of magnitude `(1 - |det|/eps_sing) * tie_speed` pushes P around the obstacle on `side`.
#[allow(clippy::too_many_arguments)]
pub fn avoid(
    pose: &Pose,
    obstacle: &ObstacleObs,
    reference: &AvoidReference,
    side: Side,
    robot: &RobotParams,
    obs: &ObstacleParams,
    formation: &FormationParams,
    tie_speed: f64,
) -> Result<LawOutput, ControlError> {
    ensure_finite("pose", &[pose.x, pose.y, pose.theta])?;
    if !obstacle.is_finite() {
        return Err(ControlError::NonFinite("obstacle"));
    }
    let p = pose.offset_point(robot.a);
    let (ref_point, l_d, feed_forward) = match reference {
        AvoidReference::Goal(g) => {
            ensure_finite("goal", &[g.x, g.y])?;
            (*g, 0.0, 0.0)
        }
        AvoidReference::Leader { leader, l_d } => {
            if !leader.is_finite() || !l_d.is_finite() {
                return Err(ControlError::NonFinite("leader reference"));
            }
            let beta = bearing(&(p - leader.pose.origin()));
            (leader.pose.origin(), *l_d, leader.twist.v * wrap(beta - leader.pose.theta).cos())
        }
    };
    let r_vec = p - ref_point;
    let l = r_vec.norm();
    // Unit radial direction e(beta); at the reference itself any direction will do.
    let radial = if l > 0.0 { r_vec / l } else { Vec2::new(1.0, 0.0) };
    let (n, _) = obstacle.normal(p);
    let d = obstacle.distance(p);
    let row1 = (obs.c1_obs * (l_d - l)).clamp(-obs.r1_max, obs.r1_max) + feed_forward;
    let row2 = obs.c2_obs * (obs.d_safe - d);
    let s = solve_rows(radial, -n, Vec2::new(row1, row2), formation.eps_sing, formation.lambda0);
    let mut q = s.q;
    if s.damped {
        // Near-parallel rows: the goal is behind the obstacle. Blend, with weight
        // w = 1 - |det|/eps_sing (0 at the threshold, so the command stays continuous), from the
        // damped solution to "hold the distance row exactly and go around on `side`". The spec's
        // additive tie-break (§5.2) deadlocks at flat boundaries: there the damped solution
        // trades the distance row against the clamped l row (settling at d = 2R - r1_max) and
        // pulls P back onto the reference-obstacle line, cancelling the tie-break; so the part
        // of the damped solution that opposes `side` is dropped as well, by the same weight
        // (dropped whole at the threshold, it made the command jump there).
        let w = 1.0 - s.det.abs() / formation.eps_sing;
        // e(alpha_P + side pi/2), with n = e(alpha_P).
        let around = side * Vec2::new(-n.y, n.x);
        let against = q.dot(&around).min(0.0);
        q = (1.0 - w) * (q - w * against * around) + w * (-row2 * n + tie_speed * around);
    }
    Ok(LawOutput::from_point_velocity(pose, robot.a, q, s.damped))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{Twist, integrate, offset_point_velocity};
    use crate::test_support::*;
    use nalgebra::Matrix2;
    use proptest::prelude::*;

    fn circle(c: Vec2, r: f64) -> ObstacleObs {
        ObstacleObs { id: 0, center: c, radius: r }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [A8] `d_obs' = -(v cos phi + a omega sin phi)` with phi from P; [A9] det A = a sin(phi - gamma).
        #[test]
        fn a8_a9_obstacle_distance_rate(pose in pose_strategy(), u in twist_strategy(),
                                       cx in -4.0f64..4.0, cy in -4.0f64..4.0, rho in 0.0f64..1.0,
                                       gx in -4.0f64..4.0, gy in -4.0f64..4.0) {
            let a = 0.1;
            let ob = circle(Vec2::new(cx, cy), rho);
            let p = pose.offset_point(a);
            prop_assume!((ob.center - p).norm() > 0.1);
            let h = 1e-6;
            let fd = (ob.distance(integrate(&pose, u, h).offset_point(a))
                - ob.distance(integrate(&pose, Twist::new(-u.v, -u.omega), h).offset_point(a))) / (2.0 * h);
            let (_, alpha) = ob.normal(p);
            let phi = wrap(alpha - pose.theta);
            let model = -(u.v * phi.cos() + a * u.omega * phi.sin());
            prop_assert!((fd - model).abs() < 1e-6, "fd {fd} model {model}");
            let goal = Vec2::new(gx, gy);
            prop_assume!((p - goal).norm() > 0.1);
            let beta = bearing(&(p - goal));
            let gamma = wrap(beta - pose.theta);
            let am = Matrix2::new(gamma.cos(), a * gamma.sin(), phi.cos(), a * phi.sin());
            prop_assert!((am.determinant() - a * (phi - gamma).sin()).abs() < 1e-12);
            prop_assert!((am.determinant() - a * (alpha - beta).sin()).abs() < 1e-12);
        }

        /// [A10] The corrected law gives l' = c1 (l_d - l) and d' = c2 (2R - d) exactly when unclamped
        /// and regular; [A11] the printed sign would give d' = -c2 (2R - d).
        #[test]
        fn a10_a11_avoidance_rows(pose in pose_strategy(), cx in -4.0f64..4.0, cy in -4.0f64..4.0, rho in 0.0f64..1.0,
                                 lx in -4.0f64..4.0, ly in -4.0f64..4.0, lth in -3.2f64..3.2, vl in -0.5f64..0.5, ld in 0.5f64..1.5) {
            let robot = RobotParams::default();
            let obs = ObstacleParams { r1_max: 1e9, ..ObstacleParams::default() };
            let formation = FormationParams::default();
            let ob = circle(Vec2::new(cx, cy), rho);
            let p = pose.offset_point(robot.a);
            prop_assume!((ob.center - p).norm() > 0.1);
            let leader = LeaderState { pose: Pose::new(lx, ly, lth), twist: Twist::new(vl, 0.0) };
            prop_assume!((p - leader.pose.origin()).norm() > 0.1);
            let reference = AvoidReference::Leader { leader, l_d: ld };
            let out = avoid(&pose, &ob, &reference, 1.0, &robot, &obs, &formation, 0.25).unwrap();
            prop_assume!(!out.guarded);
            let pdot = offset_point_velocity(pose.theta, robot.a, out.twist);
            let r_vec = p - leader.pose.origin();
            let l = r_vec.norm();
            let ldot = (r_vec / l).dot(&(pdot - vl * e(lth)));
            let (n, _) = ob.normal(p);
            let ddot = -n.dot(&pdot);
            let d = ob.distance(p);
            prop_assert!((ldot - obs.c1_obs * (ld - l)).abs() < 1e-7, "ldot {ldot}");
            prop_assert!((ddot - obs.c2_obs * (obs.d_safe - d)).abs() < 1e-7, "ddot {ddot}");
            // The paper's printed sign, c2 (2R - d) in the n.q row, inverts the d row.
            let printed = -obs.c2_obs * (obs.d_safe - d);
            prop_assert!((obs.d_safe - d).abs() < 1e-3 || (ddot - printed).abs() > 1e-4);
        }
    }

    /// [C4] Exactness of the obstacle law's rows in closed loop (no limits, no clamping, regular).
    #[test]
    fn c4_avoid_exactness() {
        let robot = RobotParams::default();
        let obs = ObstacleParams { r1_max: 1e9, ..ObstacleParams::default() };
        let formation = FormationParams::default();
        for seed in 0..5u64 {
            let mut rng = rng(seed);
            let ob = circle(Vec2::new(2.0, uniform(&mut rng, 0.5, 1.0)), 0.5);
            let goal = Vec2::new(4.0, 0.0);
            let mut pose = Pose::new(0.8, uniform(&mut rng, -0.3, 0.3), uniform(&mut rng, -0.5, 0.5));
            let p0 = pose.offset_point(robot.a);
            let (l0, d0) = ((p0 - goal).norm(), ob.distance(p0));
            let h = 5e-4;
            let mut worst: f64 = 0.0;
            for i in 1..=1000 {
                pose = rk4_closed_loop(&pose, h, |p| {
                    let out = avoid(p, &ob, &AvoidReference::Goal(goal), 1.0, &robot, &obs, &formation, 0.25).unwrap();
                    assert!(!out.guarded);
                    out.twist
                });
                let t = i as f64 * h;
                let p = pose.offset_point(robot.a);
                let decay1 = (-obs.c1_obs * t).exp();
                let decay2 = (-obs.c2_obs * t).exp();
                worst = worst.max(((p - goal).norm() - l0 * decay1).abs());
                worst = worst.max((ob.distance(p) - (obs.d_safe + (d0 - obs.d_safe) * decay2)).abs());
            }
            assert!(worst < 1e-9, "seed {seed}: deviation {worst}");
        }
    }

    #[test]
    fn head_on_deadlock_is_broken_by_tie_break() {
        let robot = RobotParams::default();
        let ob = circle(Vec2::new(2.0, 0.0), 0.5);
        // Goal straight behind the obstacle: rows parallel.
        let pose = Pose::new(0.9, 0.0, 0.0);
        let out = avoid(
            &pose,
            &ob,
            &AvoidReference::Goal(Vec2::new(4.0, 0.0)),
            1.0,
            &robot,
            &ObstacleParams::default(),
            &FormationParams::default(),
            0.25,
        )
        .unwrap();
        assert!(out.guarded && out.twist.is_finite());
        // side = +1 keeps the obstacle on the right: P is pushed to +y, left of its path.
        assert!(out.q.y > 0.1, "{:?}", out.q);
    }

    /// The damped blend is continuous where the rows turn near-parallel (|det| = eps_sing): P
    /// swept across that threshold, in millimetre steps, never makes the command jump. The
    /// part against the latched side was dropped whole there, a jump of up to 0.9 m/s.
    #[test]
    fn the_command_is_continuous_across_the_damping_threshold() {
        let robot = RobotParams::default();
        let (obs, formation) = (ObstacleParams::default(), FormationParams::default());
        let goal = Vec2::new(10.0, 0.0);
        for (centre, radius, x) in [(Vec2::new(5.0, 0.0), 0.8, 3.415), (Vec2::new(5.0, 0.0), 0.5, 3.9)] {
            let ob = circle(centre, radius);
            let (mut last, mut crossings, mut worst): (Option<(bool, Vec2)>, u32, f64) = (None, 0, 0.0);
            for k in 0..=600 {
                let y = -0.3 + 1e-3 * k as f64;
                let pose = Pose::new(x - robot.a, y, 0.0);
                let out = avoid(&pose, &ob, &AvoidReference::Goal(goal), 1.0, &robot, &obs, &formation, 0.25).unwrap();
                if let Some((damped, q)) = last {
                    crossings += u32::from(damped != out.guarded);
                    worst = worst.max((out.q - q).norm());
                }
                last = Some((out.guarded, out.q));
            }
            assert!(crossings >= 1, "the sweep never crossed the threshold");
            assert!(worst < 0.05, "radius {radius}: the command jumped {worst} m/s in a 1 mm step");
        }
    }

    #[test]
    fn flat_edge_from_nearest_point() {
        let p = Vec2::new(0.0, 0.0);
        let ob = ObstacleObs::from_nearest_point(3, p, Vec2::new(0.0, 0.5), FLAT_RADIUS);
        assert!((ob.distance(p) - 0.5).abs() < 1e-12);
        assert!((ob.distance(Vec2::new(5.0, 0.0)) - 0.5).abs() < 0.02);
    }
}
