//! The one place where the map frame (ENU) meets MAVLink's LOCAL_NED.
//!
//! Map frame: x east, y north, heading `theta` from +x counter-clockwise, in (-pi, pi].
//! LOCAL_NED: x north, y east, z down, yaw from north clockwise (about the down axis).
//! Hence `n = y`, `e = x`, `yaw_ned = wrap(pi/2 - theta)`, and a counter-clockwise turn rate
//! `omega` is the NED yaw rate `-omega`. Forward speed in the body frame is the same in both.
//! The map origin is the EKF origin of the vehicle.

use core::f64::consts::FRAC_PI_2;
use formation_control::angle::wrap;
use formation_control::kinematics::{Pose, Twist};

/// Map (ENU) position and heading to LOCAL_NED: `(north, east, yaw_ned)`.
#[inline]
pub fn enu_to_ned(x: f64, y: f64, theta: f64) -> (f64, f64, f64) {
    (y, x, wrap(FRAC_PI_2 - theta))
}

/// LOCAL_NED position and yaw to the map frame: `(x, y, theta)`, the inverse of [`enu_to_ned`].
#[inline]
pub fn ned_to_enu(north: f64, east: f64, yaw_ned: f64) -> (f64, f64, f64) {
    (east, north, wrap(FRAC_PI_2 - yaw_ned))
}

/// Map-frame velocity `(vx east, vy north)` to LOCAL_NED `(vn, ve)`.
#[inline]
pub fn enu_velocity_to_ned(vx: f64, vy: f64) -> (f64, f64) {
    (vy, vx)
}

/// LOCAL_NED velocity `(vn, ve)` to the map frame `(vx east, vy north)`.
#[inline]
pub fn ned_velocity_to_enu(vn: f64, ve: f64) -> (f64, f64) {
    (ve, vn)
}

/// Counter-clockwise (ENU) yaw rate to the NED yaw rate (clockwise positive about down).
#[inline]
pub fn yaw_rate_enu_to_ned(omega: f64) -> f64 {
    -omega
}

/// NED yaw rate (clockwise positive) to the counter-clockwise (ENU) yaw rate.
#[inline]
pub fn yaw_rate_ned_to_enu(yaw_rate: f64) -> f64 {
    -yaw_rate
}

/// The map-frame pose of a vehicle at LOCAL_NED `(north, east)` with NED yaw `yaw_ned`.
#[inline]
pub fn pose_from_ned(north: f64, east: f64, yaw_ned: f64) -> Pose {
    let (x, y, theta) = ned_to_enu(north, east, yaw_ned);
    Pose { x, y, theta }
}

/// The applied unicycle velocity of a vehicle heading `theta` (map frame) that moves with
/// LOCAL_NED velocity `(vn, ve)` and turns at NED yaw rate `yaw_rate`: the forward speed is the
/// velocity projected on the heading (sideways slip is dropped), `omega = -yaw_rate`.
#[inline]
pub fn twist_from_ned(theta: f64, vn: f64, ve: f64, yaw_rate: f64) -> Twist {
    let (vx, vy) = ned_velocity_to_enu(vn, ve);
    let (s, c) = theta.sin_cos();
    Twist { v: c * vx + s * vy, omega: yaw_rate_ned_to_enu(yaw_rate) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn east_is_yaw_ned_half_pi_and_north_is_zero() {
        let (n, e, yaw) = enu_to_ned(3.0, 8.0, 0.0);
        assert_eq!((n, e), (8.0, 3.0));
        assert!((yaw - FRAC_PI_2).abs() < 1e-12, "{yaw}");
        let (_, _, yaw_north) = enu_to_ned(0.0, 0.0, FRAC_PI_2);
        assert!(yaw_north.abs() < 1e-12);
        // West is yaw_ned = -pi/2, south is pi.
        let (_, _, yaw_west) = enu_to_ned(0.0, 0.0, PI);
        assert!((yaw_west + FRAC_PI_2).abs() < 1e-12);
        let (_, _, yaw_south) = enu_to_ned(0.0, 0.0, -FRAC_PI_2);
        assert!((yaw_south - PI).abs() < 1e-12);
    }

    #[test]
    fn north_moving_is_positive_ned_vx_and_ccw_is_negative_ned_rate() {
        let (vn, ve) = enu_velocity_to_ned(0.0, 0.5);
        assert_eq!((vn, ve), (0.5, 0.0));
        assert_eq!(yaw_rate_enu_to_ned(0.3), -0.3);
        // A rover heading north at 0.5 m/s, turning left (CCW) at 0.3 rad/s.
        let t = twist_from_ned(FRAC_PI_2, 0.5, 0.0, -0.3);
        assert!((t.v - 0.5).abs() < 1e-12 && (t.omega - 0.3).abs() < 1e-12, "{t:?}");
        // Reversing east-facing rover: velocity west is negative forward speed.
        let back = twist_from_ned(0.0, 0.0, -0.2, 0.0);
        assert!((back.v + 0.2).abs() < 1e-12);
    }

    #[test]
    fn round_trips_both_ways() {
        for i in 0..200 {
            let x = -20.0 + 0.37 * i as f64;
            let y = 15.0 - 0.21 * i as f64;
            let theta = wrap(-PI + 0.0317 * i as f64 + 1e-3);
            let (n, e, yaw) = enu_to_ned(x, y, theta);
            let (x2, y2, th2) = ned_to_enu(n, e, yaw);
            assert!((x - x2).abs() < 1e-12 && (y - y2).abs() < 1e-12, "{x} {y}");
            assert!(wrap(theta - th2).abs() < 1e-12, "{theta} {th2}");
            let (n2, e2, yaw2) = enu_to_ned(x2, y2, th2);
            assert!((n - n2).abs() < 1e-12 && (e - e2).abs() < 1e-12 && wrap(yaw - yaw2).abs() < 1e-12);
            let (vn, ve) = enu_velocity_to_ned(x, y);
            assert_eq!(ned_velocity_to_enu(vn, ve), (x, y));
            assert_eq!(yaw_rate_ned_to_enu(yaw_rate_enu_to_ned(theta)), theta);
            let p = pose_from_ned(n, e, yaw);
            assert!(p.theta > -PI && p.theta <= PI);
        }
    }
}
