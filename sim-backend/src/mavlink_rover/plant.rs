//! The simulated rover's drive: the autopilot's speed and turn-rate target, turned into wheel
//! speeds, saturated at the wheel-speed limit (keeping the curvature), ramped at the wheel
//! acceleration limit (which is also the deceleration of a stop), and integrated exactly.
//!
//! This is the drive half of the spec §8 pipeline (`formation_control::drive`) without the
//! offset-point speed limit, which belongs to the controller, not to the autopilot.

use formation_control::drive::{WheelSpeeds, limit_wheel_accel, saturate_wheels, twist_from_wheels, wheels_from_twist};
use formation_control::kinematics::{Pose, Twist, integrate};
use formation_control::params::RobotParams;

/// One rover's body and wheels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    params: RobotParams,
    pose: Pose,
    wheels: WheelSpeeds,
}

impl Plant {
    /// A rover at rest at `pose`.
    pub fn new(params: RobotParams, pose: Pose) -> Self {
        Self { params, pose, wheels: WheelSpeeds::default() }
    }

    /// The pose (map frame).
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The applied (v, omega), from the wheels.
    pub fn twist(&self) -> Twist {
        twist_from_wheels(self.wheels, &self.params)
    }

    /// Advances by `dt` toward `target` (a non-finite target is zero).
    pub fn step(&mut self, target: Twist, dt: f64) {
        let target = if target.is_finite() { target } else { Twist::ZERO };
        let w = saturate_wheels(wheels_from_twist(target, &self.params), self.params.max_wheel_speed);
        self.wheels = limit_wheel_accel(w, self.wheels, self.params.max_wheel_accel, dt);
        self.pose = integrate(&self.pose, self.twist(), dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramps_up_and_down_at_the_wheel_limits() {
        let p = RobotParams::default();
        let mut plant = Plant::new(p, Pose::new(0.0, 0.0, 0.0));
        plant.step(Twist::new(0.3, 0.0), 0.01);
        // 30 rad/s^2 * 0.01 s * 0.05 m = 0.015 m/s after one step.
        assert!((plant.twist().v - 0.015).abs() < 1e-12);
        for _ in 0..100 {
            plant.step(Twist::new(0.3, 0.0), 0.01);
        }
        assert!((plant.twist().v - 0.3).abs() < 1e-12 && plant.pose().x > 0.2);
        plant.step(Twist::new(5.0, 0.0), 0.01);
        for _ in 0..100 {
            plant.step(Twist::new(5.0, 0.0), 0.01);
        }
        assert!((plant.twist().v - p.max_wheel_speed * p.wheel_radius).abs() < 1e-12, "saturated");
        for _ in 0..100 {
            plant.step(Twist::new(f64::NAN, 0.0), 0.01);
        }
        assert_eq!(plant.twist().v, 0.0, "a NaN target stops");
    }
}
