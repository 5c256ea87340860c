//! Differential drive and the limit pipeline of spec §8.
//!
//! Order: offset-point speed limit, wheel map, curvature-preserving wheel-speed saturation,
//! wheel-acceleration limit, then the applied (v, omega) recomputed from the wheels.

use crate::kinematics::Twist;
use crate::params::RobotParams;

/// Wheel angular speeds, rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelSpeeds {
    /// Left wheel, rad/s.
    pub left: f64,
    /// Right wheel, rad/s.
    pub right: f64,
}

/// Wheel map: `omega_R = (v + omega b/2)/r`, `omega_L = (v - omega b/2)/r`.
#[inline]
pub fn wheels_from_twist(u: Twist, robot: &RobotParams) -> WheelSpeeds {
    // The reciprocal depends on the parameters only, so its division runs beside the law's
    // computation instead of after it (a multiplication is a third of a division's latency).
    let inv_r = 1.0 / robot.wheel_radius;
    let half = 0.5 * robot.track_width * u.omega;
    WheelSpeeds { left: (u.v - half) * inv_r, right: (u.v + half) * inv_r }
}

/// Inverse wheel map: `v = r(omega_R + omega_L)/2`, `omega = r(omega_R - omega_L)/b`.
#[inline]
pub fn twist_from_wheels(w: WheelSpeeds, robot: &RobotParams) -> Twist {
    // `r / b` is off the data's dependency chain, as in `wheels_from_twist`.
    let r_over_b = robot.wheel_radius / robot.track_width;
    Twist { v: robot.wheel_radius * (w.right + w.left) / 2.0, omega: (w.right - w.left) * r_over_b }
}

/// Step 1: scale (v, omega) so that `sqrt(v^2 + a^2 omega^2) <= vP_max`, keeping the path of P.
#[inline]
pub fn limit_point_speed(u: Twist, robot: &RobotParams) -> Twist {
    let speed = (u.v * u.v + robot.a * robot.a * u.omega * u.omega).sqrt();
    if speed > robot.max_point_speed {
        let k = robot.max_point_speed / speed;
        Twist { v: u.v * k, omega: u.omega * k }
    } else {
        u
    }
}

/// Step 3: scale both wheels by `omega_wmax / max(|omega_R|, |omega_L|)` when over the limit.
#[inline]
pub fn saturate_wheels(w: WheelSpeeds, max: f64) -> WheelSpeeds {
    let m = w.left.abs().max(w.right.abs());
    if m > max {
        let k = max / m;
        WheelSpeeds { left: w.left * k, right: w.right * k }
    } else {
        w
    }
}

/// Step 4: limit the change per tick to `alpha_w dt`, scaling both wheels' changes alike.
#[inline]
pub fn limit_wheel_accel(cmd: WheelSpeeds, prev: WheelSpeeds, max_accel: f64, dt: f64) -> WheelSpeeds {
    let (dl, dr) = (cmd.left - prev.left, cmd.right - prev.right);
    let m = dl.abs().max(dr.abs());
    let bound = max_accel * dt;
    if m > bound {
        let k = bound / m;
        WheelSpeeds { left: prev.left + dl * k, right: prev.right + dr * k }
    } else {
        cmd
    }
}

/// Result of the limit pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveCommand {
    /// Wheel speeds to apply, rad/s.
    pub wheels: WheelSpeeds,
    /// The (v, omega) those wheels give: what the robot applies and broadcasts.
    pub twist: Twist,
    /// True when any limit changed the raw command.
    pub limited: bool,
}

/// Stateful limit pipeline of one robot (remembers the last applied wheel speeds).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveLimiter {
    prev: WheelSpeeds,
}

impl DriveLimiter {
    /// A limiter for a robot at rest.
    pub fn new() -> Self {
        Self::default()
    }

    /// A limiter whose robot currently turns its wheels at `wheels`.
    pub fn with_wheels(wheels: WheelSpeeds) -> Self {
        Self { prev: wheels }
    }

    /// The last applied wheel speeds.
    pub fn wheels(&self) -> WheelSpeeds {
        self.prev
    }

    /// Runs the pipeline of spec §8 on a raw law output for one period `dt`.
    ///
    /// A non-finite raw command is treated as a stop request (the ramp to zero is still limited).
    pub fn apply(&mut self, raw: Twist, robot: &RobotParams, dt: f64) -> DriveCommand {
        let out = self.limit(raw, robot, dt);
        self.commit(&out);
        out
    }

    /// What [`DriveLimiter::apply`] would return, without remembering it.
    pub fn limit(&self, raw: Twist, robot: &RobotParams, dt: f64) -> DriveCommand {
        let raw = if raw.is_finite() { raw } else { Twist::ZERO };
        let limited_p = limit_point_speed(raw, robot);
        let wheels = wheels_from_twist(limited_p, robot);
        let saturated = saturate_wheels(wheels, robot.max_wheel_speed);
        let accel = limit_wheel_accel(saturated, self.prev, robot.max_wheel_accel, dt);
        let twist = twist_from_wheels(accel, robot);
        let limited = (twist.v - raw.v).abs() > 1e-12 || (twist.omega - raw.omega).abs() > 1e-12;
        DriveCommand { wheels: accel, twist, limited }
    }

    /// Remembers `out` as the wheel speeds now applied.
    pub fn commit(&mut self, out: &DriveCommand) {
        self.prev = out.wheels;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// [B3] Wheel-map round trip; saturation keeps the curvature; the acceleration bound holds.
        #[test]
        fn b3_wheel_map_and_limits(v in -3.0f64..3.0, w in -20.0f64..20.0, pl in -14.0f64..14.0, pr in -14.0f64..14.0) {
            let robot = RobotParams::default();
            let u = Twist::new(v, w);
            let back = twist_from_wheels(wheels_from_twist(u, &robot), &robot);
            prop_assert!((back.v - v).abs() < 1e-12 && (back.omega - w).abs() < 1e-12);
            let sat = saturate_wheels(wheels_from_twist(u, &robot), robot.max_wheel_speed);
            prop_assert!(sat.left.abs() <= robot.max_wheel_speed + 1e-12 && sat.right.abs() <= robot.max_wheel_speed + 1e-12);
            let us = twist_from_wheels(sat, &robot);
            // Same curvature: v * omega_s == v_s * omega (cross-multiplied), same direction.
            prop_assert!((us.v * w - v * us.omega).abs() < 1e-12 * (1.0 + v.abs() * w.abs()));
            prop_assert!(us.v * v >= 0.0 && us.omega * w >= 0.0);
            let prev = WheelSpeeds { left: pl, right: pr };
            let dt = 0.05;
            let acc = limit_wheel_accel(sat, prev, robot.max_wheel_accel, dt);
            let bound = robot.max_wheel_accel * dt + 1e-12;
            prop_assert!((acc.left - pl).abs() <= bound && (acc.right - pr).abs() <= bound);
            let mut lim = DriveLimiter::with_wheels(prev);
            let out = lim.apply(u, &robot, dt);
            let p_speed = (out.twist.v.powi(2) + (robot.a * out.twist.omega).powi(2)).sqrt();
            let prev_speed = { let t = twist_from_wheels(prev, &robot); (t.v.powi(2) + (robot.a * t.omega).powi(2)).sqrt() };
            prop_assert!(out.twist.is_finite());
            prop_assert!(p_speed <= robot.max_point_speed.max(prev_speed) + 1e-9);
        }
    }

    #[test]
    fn point_speed_limit_keeps_direction() {
        let robot = RobotParams::default();
        let u = limit_point_speed(Twist::new(1.0, 3.0), &robot);
        assert!(((u.v.powi(2) + (robot.a * u.omega).powi(2)).sqrt() - robot.max_point_speed).abs() < 1e-12);
        assert!((u.omega / u.v - 3.0).abs() < 1e-12);
    }

    #[test]
    fn non_finite_raw_command_ramps_to_stop() {
        let robot = RobotParams::default();
        let mut lim = DriveLimiter::with_wheels(WheelSpeeds { left: 8.0, right: 8.0 });
        let out = lim.apply(Twist::new(f64::NAN, 0.0), &robot, 0.05);
        assert!((out.wheels.left - 6.5).abs() < 1e-12 && out.twist.is_finite());
    }
}
