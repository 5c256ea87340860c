//! The sliding law on the switching surface (spec §6, paper 4 restated with wrapping).
//!
//! `s = wrap(sigma_O - side pi/2)` with `sigma_O = wrap(theta - alpha_O)` taken from the robot
//! origin; `omega = -k_s s - V sin(sigma_O)/rho_O` gives `s' = -k_s s` exactly [A13], so the origin
//! circles the obstacle at constant radius.

use super::LawOutput;
use super::obstacle::{ObstacleObs, Side};
use crate::angle::wrap;
use crate::error::{ControlError, ensure_finite};
use crate::kinematics::{Pose, Twist, offset_point_velocity};
use core::f64::consts::FRAC_PI_2;

/// Sliding error `s = wrap(sigma_O - side pi/2)` and `(sigma_O, rho_O)` of `pose` w.r.t. `obstacle`.
pub fn slide_error(pose: &Pose, obstacle: &ObstacleObs, side: Side) -> (f64, f64, f64) {
    let w = obstacle.center - pose.origin();
    let (sin_t, cos_t) = pose.theta.sin_cos();
    // sigma = theta - atan2(w): one atan2 of (cross(w, h), w.h) with h = e(theta).
    let sigma = (w.x * sin_t - w.y * cos_t).atan2(w.x * cos_t + w.y * sin_t);
    (wrap(sigma - side * FRAC_PI_2), sigma, w.norm())
}

/// The spec slide law: speed `speed` along the obstacle, heading held tangent on `side`.
pub fn slide(
    pose: &Pose,
    obstacle: &ObstacleObs,
    side: Side,
    speed: f64,
    k_s: f64,
    a: f64,
) -> Result<LawOutput, ControlError> {
    ensure_finite("pose", &[pose.x, pose.y, pose.theta])?;
    ensure_finite("slide speed", &[speed, k_s])?;
    if !obstacle.is_finite() {
        return Err(ControlError::NonFinite("obstacle"));
    }
    let (s, sigma, rho) = slide_error(pose, obstacle, side);
    if rho <= 0.0 {
        return Err(ControlError::Degenerate("robot origin at the obstacle centre"));
    }
    let omega = -k_s * s - speed * sigma.sin() / rho;
    let twist = Twist::new(speed, omega);
    Ok(LawOutput { twist, q: offset_point_velocity(pose.theta, a, twist), guarded: false })
}

/// The follower's distance-keeping slide speed: `clip(v_L + k_l (l - l_d), min, max)` (spec §6).
/// `max` wins over `min` (the configuration keeps `min <= max`; `f64::clamp` would panic), and
/// a NaN speed becomes `min`.
#[inline]
pub fn follower_slide_speed(v_leader: f64, l: f64, l_d: f64, k_l: f64, min: f64, max: f64) -> f64 {
    (v_leader + k_l * (l - l_d)).max(min).min(max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::integrate;
    use crate::test_support::*;
    use crate::vec2::Vec2;
    use crate::vec2::bearing;
    use proptest::prelude::*;

    #[test]
    fn the_follower_slide_speed_never_panics_and_keeps_the_speed_limit() {
        assert!((follower_slide_speed(0.3, 1.2, 1.0, 1.0, 0.1, 0.6) - 0.5).abs() < 1e-12);
        assert_eq!(follower_slide_speed(0.0, 0.5, 1.0, 1.0, 0.1, 0.6), 0.1);
        // A least speed above the limit (f64::clamp panicked): the limit.
        assert_eq!(follower_slide_speed(0.3, 1.0, 1.0, 1.0, 0.1, 0.08), 0.08);
        assert_eq!(follower_slide_speed(f64::NAN, 1.0, 1.0, 1.0, 0.1, 0.6), 0.1);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [A12] `sigma_P' = omega + (v sin sigma_P + a omega cos sigma_P)/rho_P`;
        /// [A13] `sigma_O' = omega + v sin sigma_O / rho_O`, and the slide law gives `s' = -k_s s`.
        #[test]
        fn a12_a13_sigma_rates(pose in pose_strategy(), u in twist_strategy(), cx in -4.0f64..4.0, cy in -4.0f64..4.0, side in prop::bool::ANY) {
            let a = 0.1;
            let ob = ObstacleObs { id: 0, center: Vec2::new(cx, cy), radius: 0.3 };
            prop_assume!((ob.center - pose.origin()).norm() > 0.3 && (ob.center - pose.offset_point(a)).norm() > 0.3);
            let h = 1e-6;
            let minus = Twist::new(-u.v, -u.omega);
            let sig_p = |p: &Pose| wrap(p.theta - bearing(&(ob.center - p.offset_point(a))));
            let sig_o = |p: &Pose| wrap(p.theta - bearing(&(ob.center - p.origin())));
            let (f, b) = (integrate(&pose, u, h), integrate(&pose, minus, h));
            let fd_p = wrap(sig_p(&f) - sig_p(&b)) / (2.0 * h);
            let fd_o = wrap(sig_o(&f) - sig_o(&b)) / (2.0 * h);
            let rho_p = (ob.center - pose.offset_point(a)).norm();
            let rho_o = (ob.center - pose.origin()).norm();
            let sp = sig_p(&pose);
            let so = sig_o(&pose);
            prop_assert!((fd_p - (u.omega + (u.v * sp.sin() + a * u.omega * sp.cos()) / rho_p)).abs() < 1e-6);
            prop_assert!((fd_o - (u.omega + u.v * so.sin() / rho_o)).abs() < 1e-6);
            let side = if side { 1.0 } else { -1.0 };
            let out = slide(&pose, &ob, side, 0.25, 2.0, a).unwrap();
            let (s, _, _) = slide_error(&pose, &ob, side);
            let (sf, _, _) = slide_error(&integrate(&pose, out.twist, h), &ob, side);
            let (sb, _, _) = slide_error(&integrate(&pose, Twist::new(-out.twist.v, -out.twist.omega), h), &ob, side);
            prop_assume!(s.abs() < 3.0);
            prop_assert!((wrap(sf - sb) / (2.0 * h) + 2.0 * s).abs() < 1e-6);
        }
    }

    /// [B2] The sigma-based region test works across the +-pi seam where the printed raw test fails.
    #[test]
    fn b2_region_test_at_seam() {
        let (theta, alpha): (f64, f64) = (-2.5, 2.0);
        let sigma = wrap(theta - alpha);
        assert!((FRAC_PI_2..=core::f64::consts::PI).contains(&sigma), "sigma {sigma}");
        let raw_r = alpha + FRAC_PI_2 <= theta && theta <= alpha + core::f64::consts::PI;
        let raw_l = alpha - core::f64::consts::PI <= theta && theta <= alpha - FRAC_PI_2;
        assert!(!raw_r && !raw_l, "the printed test misses this case");
        // Inside region R the paper's |.| law equals -k_s wrap(sigma - pi/2).
        for sigma in [1.7, 2.2, 3.0, core::f64::consts::PI] {
            let paper = -(sigma - FRAC_PI_2).abs();
            assert!((paper - (-wrap(sigma - FRAC_PI_2))).abs() < 1e-12);
        }
    }

    #[test]
    fn slide_keeps_constant_radius() {
        let ob = ObstacleObs { id: 0, center: Vec2::new(0.0, 0.0), radius: 0.5 };
        // Origin at radius 1, heading tangent clockwise (obstacle on the right).
        let mut pose = Pose::new(0.0, 1.0, 0.0);
        for _ in 0..400 {
            let u = slide(&pose, &ob, 1.0, 0.25, 2.0, 0.1).unwrap().twist;
            pose = integrate(&pose, u, 0.005);
        }
        assert!(((pose.origin()).norm() - 1.0).abs() < 1e-3, "{pose:?}");
        assert!(pose.x > 0.4, "moved clockwise: {pose:?}");
    }
}
