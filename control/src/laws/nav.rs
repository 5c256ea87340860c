//! Goal navigation of the offset point (spec §2, paper 3.1) and sub-goal switching.

use super::LawOutput;
use crate::error::{ControlError, ensure_finite};
use crate::kinematics::Pose;
use crate::params::{NavParams, RobotParams};
use crate::vec2::Vec2;

/// Nominal velocity of P toward `goal`: `q_nav = (c1 (x_d - P_x), c2 (y_d - P_y))`.
#[inline]
pub fn nav_point_velocity(p: Vec2, goal: Vec2, nav: &NavParams) -> Vec2 {
    Vec2::new(nav.c1 * (goal.x - p.x), nav.c2 * (goal.y - p.y))
}

/// The navigation law `[v; omega] = M(theta)^-1 q_nav`.
///
/// Closed loop: each coordinate error of P decays as `exp(-c_i t)` (spec [C1]).
pub fn navigate(pose: &Pose, goal: Vec2, robot: &RobotParams, nav: &NavParams) -> Result<LawOutput, ControlError> {
    ensure_finite("pose", &[pose.x, pose.y, pose.theta])?;
    ensure_finite("goal", &[goal.x, goal.y])?;
    let p = pose.offset_point(robot.a);
    Ok(LawOutput::from_point_velocity(pose, robot.a, nav_point_velocity(p, goal, nav), false))
}

/// Advances the sub-goal index while P is within `d_sub` of the current one (never past the last).
#[inline]
pub fn advance_subgoal(mut k: usize, goals: &[Vec2], p: Vec2, d_sub: f64) -> usize {
    while k + 1 < goals.len() && (goals[k] - p).norm() <= d_sub {
        k += 1;
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::offset_point_velocity;
    use crate::test_support::*;

    /// [C1] With no limits the P error decays per axis as exp(-c_i t), with c1 != c2.
    #[test]
    fn c1_navigation_exactness() {
        let robot = RobotParams::default();
        let nav = NavParams { c1: 0.7, c2: 1.3, ..NavParams::default() };
        for seed in 0..5u64 {
            let mut rng = rng(seed);
            let mut pose = random_pose(&mut rng, 3.0);
            let goal = Vec2::new(uniform(&mut rng, -3.0, 3.0), uniform(&mut rng, -3.0, 3.0));
            let e0 = pose.offset_point(robot.a) - goal;
            let h = 5e-4;
            let mut worst: f64 = 0.0;
            for i in 1..=6000 {
                pose = rk4_closed_loop(&pose, h, |p| navigate(p, goal, &robot, &nav).unwrap().twist);
                let t = i as f64 * h;
                let e = pose.offset_point(robot.a) - goal;
                worst = worst.max((e.x - e0.x * (-nav.c1 * t).exp()).abs());
                worst = worst.max((e.y - e0.y * (-nav.c2 * t).exp()).abs());
            }
            assert!(worst < 1e-9, "seed {seed}: deviation {worst}");
        }
    }

    #[test]
    fn point_velocity_is_commanded_velocity() {
        let robot = RobotParams::default();
        let pose = Pose::new(1.0, -2.0, 3.0);
        let out = navigate(&pose, Vec2::new(4.0, 1.0), &robot, &NavParams::default()).unwrap();
        let pdot = offset_point_velocity(pose.theta, robot.a, out.twist);
        assert!((pdot - out.q).norm() < 1e-12);
    }

    #[test]
    fn non_finite_inputs_are_errors() {
        let robot = RobotParams::default();
        let nav = NavParams::default();
        assert!(navigate(&Pose::new(f64::NAN, 0.0, 0.0), Vec2::zeros(), &robot, &nav).is_err());
        assert!(navigate(&Pose::new(0.0, 0.0, 0.0), Vec2::new(f64::INFINITY, 0.0), &robot, &nav).is_err());
    }

    #[test]
    fn subgoals_advance_within_distance_only() {
        let goals = [Vec2::new(0.0, 0.0), Vec2::new(0.1, 0.0), Vec2::new(5.0, 0.0)];
        assert_eq!(advance_subgoal(0, &goals, Vec2::new(0.05, 0.0), 0.2), 2);
        assert_eq!(advance_subgoal(0, &goals, Vec2::new(3.0, 0.0), 0.2), 0);
        assert_eq!(advance_subgoal(2, &goals, Vec2::new(5.0, 0.0), 0.2), 2);
    }
}
