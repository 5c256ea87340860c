//! Unicycle and offset-point kinematics (spec §2).
//!
//! `P = (x + a cos theta, y + a sin theta)` is the offset point; `Pdot = M(theta) [v; omega]`
//! with `M = [[cos, -a sin], [sin, a cos]]` and `det M = a`.

use crate::angle::wrap;
use crate::vec2::{Vec2, e, e_perp};

/// Robot pose: axle centre ("origin") in the map frame and heading from +x, counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// East coordinate of the axle centre, m.
    pub x: f64,
    /// North coordinate of the axle centre, m.
    pub y: f64,
    /// Heading, rad, in (-pi, pi].
    pub theta: f64,
}

impl Pose {
    /// A pose with its heading wrapped.
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta: wrap(theta) }
    }

    /// The axle centre as a vector.
    #[inline]
    pub fn origin(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// The offset point `P` at distance `a` ahead of the axle centre.
    #[inline]
    pub fn offset_point(&self, a: f64) -> Vec2 {
        self.origin() + a * e(self.theta)
    }

    /// True when every coordinate is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// A pose with the unit vector of its heading, `e(theta)`, computed once.
///
/// Every law of one tick needs `cos theta` and `sin theta` of the same robot (for its offset
/// point, for `M(theta)^-1`, for the bearings relative to it); a frame computes them once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// The pose.
    pub pose: Pose,
    /// `e(pose.theta) = (cos theta, sin theta)`.
    pub heading: Vec2,
}

impl Frame {
    /// The frame of `pose`.
    #[inline]
    pub fn new(pose: Pose) -> Self {
        Self { pose, heading: e(pose.theta) }
    }

    /// The axle centre as a vector.
    #[inline]
    pub fn origin(&self) -> Vec2 {
        self.pose.origin()
    }

    /// The offset point `P` at distance `a` ahead of the axle centre.
    #[inline]
    pub fn offset_point(&self, a: f64) -> Vec2 {
        self.origin() + a * self.heading
    }

    /// [`offset_point_velocity`] without recomputing the heading: `q = M(theta) u`.
    #[inline]
    pub fn offset_point_velocity(&self, a: f64, u: Twist) -> Vec2 {
        let (c, s) = (self.heading.x, self.heading.y);
        Vec2::new(c * u.v - s * a * u.omega, s * u.v + c * a * u.omega)
    }

    /// [`twist_for_offset_velocity`] without recomputing the heading.
    #[inline]
    pub fn twist_for_offset_velocity(&self, a: f64, q: Vec2) -> Twist {
        let (c, s) = (self.heading.x, self.heading.y);
        // `1/a` depends on the parameter only: its division runs beside the law's computation.
        let inv_a = 1.0 / a;
        Twist { v: c * q.x + s * q.y, omega: (c * q.y - s * q.x) * inv_a }
    }
}

/// Unicycle input: forward speed `v` (m/s) and yaw rate `omega` (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub omega: f64,
}

impl Twist {
    /// A twist from its parts.
    pub const fn new(v: f64, omega: f64) -> Self {
        Self { v, omega }
    }

    /// Standing still.
    pub const ZERO: Twist = Twist { v: 0.0, omega: 0.0 };

    /// True when both parts are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.v.is_finite() && self.omega.is_finite()
    }
}

/// Velocity of the offset point: `Pdot = M(theta) u`.
#[inline]
pub fn offset_point_velocity(theta: f64, a: f64, u: Twist) -> Vec2 {
    u.v * e(theta) + a * u.omega * e_perp(theta)
}

/// Inverse of [`offset_point_velocity`]: the unicycle input that moves `P` with velocity `q`.
///
/// `M^-1 = [[cos, sin], [-sin/a, cos/a]]`; `a > 0` is a configuration invariant.
#[inline]
pub fn twist_for_offset_velocity(theta: f64, a: f64, q: Vec2) -> Twist {
    Frame::new(Pose { x: 0.0, y: 0.0, theta }).twist_for_offset_velocity(a, q)
}

/// Exact integration of the unicycle over `dt` with the input held constant (zero-order hold).
pub fn integrate(pose: &Pose, u: Twist, dt: f64) -> Pose {
    let th = pose.theta;
    let dth = u.omega * dt;
    let (dx, dy) = if dth.abs() < 1e-9 {
        // Second-order series of the arc for tiny turns; exact to rounding.
        let mid = th + 0.5 * dth;
        (u.v * dt * mid.cos(), u.v * dt * mid.sin())
    } else {
        let r = u.v / u.omega;
        (r * ((th + dth).sin() - th.sin()), -r * ((th + dth).cos() - th.cos()))
    };
    Pose { x: pose.x + dx, y: pose.y + dy, theta: wrap(th + dth) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [A1] `Pdot = M u` against central differences of the geometry; closed-form inverse.
        #[test]
        fn a1_offset_point_velocity(pose in pose_strategy(), u in twist_strategy(), a in 0.05f64..0.19) {
            let h = 1e-6;
            let fwd = integrate(&pose, u, h).offset_point(a);
            let back = integrate(&pose, Twist::new(-u.v, -u.omega), h).offset_point(a);
            let fd = (fwd - back) / (2.0 * h);
            let an = offset_point_velocity(pose.theta, a, u);
            prop_assert!((fd - an).norm() < 1e-6, "fd {fd:?} an {an:?}");
            let back_u = twist_for_offset_velocity(pose.theta, a, an);
            prop_assert!((back_u.v - u.v).abs() < 1e-9 && (back_u.omega - u.omega).abs() < 1e-9);
            let m = nalgebra::Matrix2::new(pose.theta.cos(), -a * pose.theta.sin(), pose.theta.sin(), a * pose.theta.cos());
            prop_assert!((m.determinant() - a).abs() < 1e-12);
        }

        /// A frame gives the same offset point and inverse map as the pose it was made of.
        #[test]
        fn frame_matches_pose(pose in pose_strategy(), q in twist_strategy(), a in 0.05f64..0.19) {
            let f = Frame::new(pose);
            prop_assert_eq!(f.offset_point(a), pose.offset_point(a));
            let qv = Vec2::new(q.v, q.omega);
            let (s, c) = pose.theta.sin_cos();
            let u = f.twist_for_offset_velocity(a, qv);
            prop_assert_eq!(u.v, c * qv.x + s * qv.y);
            let omega = (c * qv.y - s * qv.x) / a;
            prop_assert!((u.omega - omega).abs() <= 2.0 * f64::EPSILON * omega.abs(), "{} vs {}", u.omega, omega);
        }

        /// The exact integrator matches a fine RK4 integration.
        #[test]
        fn integrate_matches_rk4(pose in pose_strategy(), u in twist_strategy()) {
            let dt = 0.05;
            let exact = integrate(&pose, u, dt);
            let rk = rk4_unicycle(&pose, u, dt, 100);
            prop_assert!((exact.x - rk.x).abs() < 1e-9 && (exact.y - rk.y).abs() < 1e-9);
            prop_assert!(wrap(exact.theta - rk.theta).abs() < 1e-9);
        }
    }
}
