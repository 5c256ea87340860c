//! Aligning a resting follower's heading with its leader's, without leaving its slot.
//!
//! The formation laws control the offset point P, so a follower that rests in its slot holds
//! whatever heading it arrived with. Turning on the spot to the leader's heading `theta_L`
//! would swing P by up to `2 a` off the slot. The manoeuvre therefore moves the *axle* to
//! where it is when P is on the slot point `S` and the heading is `theta_L`,
//! `X* = S - a e(theta_L)`, and turns there:
//!
//! 1. **Face.** If the axle is more than [`PARK_POSITION_TOLERANCE`] from `X*`, turn on the
//!    spot until the body points along the line from where the axle stood to `X*` (or against
//!    it, whichever is the smaller turn: the rover then backs up).
//! 2. **Drive** straight along that line, steering on it, until the axle has covered the
//!    distance. `|X* - X|` is at most `2 a` (0.2 m for a = 0.1 m). The line and the distance are
//!    fixed when the manoeuvre starts, so pose noise of the size of that distance cannot make
//!    the body swing back and forth looking for a bearing.
//! 3. **Turn.** On `X*`, turn on the spot to `theta_L`; P arrives on `S`.
//! 4. **Done** once the heading is within the configured tolerance: the follower stands still.
//!
//! Each phase only moves forward (noise cannot send it back), speeds are small
//! ([`PARK_SPEED`], [`PARK_TURN_RATE`]) and the commands still pass the vehicle shaping, the
//! drive limits and the safety filter. Pure math, no allocation.

use crate::angle::wrap;
use crate::kinematics::{Frame, Twist};
use crate::vec2::Vec2;

/// The axle counts as on its parking point within this distance, m.
pub const PARK_POSITION_TOLERANCE: f64 = 0.01;
/// Largest forward (or backward) speed of the manoeuvre, m/s.
pub const PARK_SPEED: f64 = 0.10;
/// Largest turn rate of the manoeuvre, rad/s.
pub const PARK_TURN_RATE: f64 = 0.5;
/// Gain of the heading loops, 1/s.
const TURN_GAIN: f64 = 2.0;
/// Gain of the drive's distance loop, 1/s.
const SPEED_GAIN: f64 = 1.0;
/// The body faces its line within this angle before it drives, rad.
const FACE_TOLERANCE: f64 = 0.05;

/// Where the manoeuvre stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ParkPhase {
    /// Turning to face the line to the parking point.
    #[default]
    Face,
    /// Driving along it.
    Drive,
    /// Turning on the parking point to the leader's heading.
    Turn,
    /// Aligned: standing still.
    Done,
}

/// One follower's heading alignment at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Park {
    /// The heading to align with, rad.
    pub heading: f64,
    /// Where the manoeuvre stands.
    pub phase: ParkPhase,
    /// The heading counts as aligned within this, rad.
    tolerance: f64,
    /// Where the axle stood when the manoeuvre began, m.
    start: Vec2,
    /// Unit vector from `start` to the parking point.
    line: Vec2,
    /// Distance from `start` to the parking point, m.
    length: f64,
    /// The body drives along `line` backwards (it faces away from the parking point).
    backward: bool,
}

impl Park {
    /// A manoeuvre that brings P onto `slot` with heading `heading` (offset `a`), aligned
    /// within `tolerance` rad. It starts as done when the follower already is.
    pub fn new(frame: &Frame, slot: Vec2, heading: f64, a: f64, tolerance: f64) -> Self {
        let start = frame.origin();
        let to_axle = slot - a * Vec2::new(heading.cos(), heading.sin()) - start;
        let length = to_axle.norm();
        let line = if length > 0.0 { to_axle / length } else { frame.heading };
        let phase = if wrap(heading - frame.pose.theta).abs() <= tolerance {
            ParkPhase::Done
        } else if length <= PARK_POSITION_TOLERANCE || !length.is_finite() {
            ParkPhase::Turn
        } else {
            ParkPhase::Face
        };
        let backward = line.dot(&frame.heading) < 0.0;
        Self { heading, phase, tolerance, start, line, length, backward }
    }

    /// True once aligned.
    pub fn done(&self) -> bool {
        self.phase == ParkPhase::Done
    }

    /// This tick's command for the follower at `frame`; advances the phase.
    pub fn command(&mut self, frame: &Frame) -> Twist {
        let facing = if self.backward { -self.line } else { self.line };
        let face_error = wrap(facing.y.atan2(facing.x) - frame.pose.theta);
        if self.phase == ParkPhase::Face {
            if face_error.abs() > FACE_TOLERANCE {
                return Twist::new(0.0, turn(face_error));
            }
            self.phase = ParkPhase::Drive;
        }
        if self.phase == ParkPhase::Drive {
            let remaining = self.length - (frame.origin() - self.start).dot(&self.line);
            if remaining > 0.5 * PARK_POSITION_TOLERANCE {
                let speed = (SPEED_GAIN * remaining).min(PARK_SPEED);
                return Twist::new(if self.backward { -speed } else { speed }, turn(face_error));
            }
            self.phase = ParkPhase::Turn;
        }
        if self.phase == ParkPhase::Turn {
            let error = wrap(self.heading - frame.pose.theta);
            if error.abs() > self.tolerance {
                return Twist::new(0.0, turn(error));
            }
            self.phase = ParkPhase::Done;
        }
        Twist::default()
    }
}

/// The turn rate that closes a heading error, within [`PARK_TURN_RATE`].
fn turn(error: f64) -> f64 {
    (TURN_GAIN * error).clamp(-PARK_TURN_RATE, PARK_TURN_RATE)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::{Pose, integrate};
    use core::f64::consts::PI;

    /// Runs the manoeuvre on an ideal unicycle; returns the final pose and the ticks it took.
    fn run(start: Pose, slot: Vec2, heading: f64) -> (Pose, usize) {
        let a = 0.1;
        let mut pose = start;
        let mut park = Park::new(&Frame::new(pose), slot, heading, a, 0.02);
        for k in 0..20_000 {
            let u = park.command(&Frame::new(pose));
            if park.done() {
                return (pose, k);
            }
            assert!(u.v.abs() <= PARK_SPEED + 1e-12 && u.omega.abs() <= PARK_TURN_RATE + 1e-12);
            pose = integrate(&pose, u, 0.01);
        }
        panic!("the manoeuvre did not finish from {start:?}");
    }

    #[test]
    fn a_follower_turned_any_way_ends_aligned_with_p_on_its_slot() {
        let slot = Vec2::new(1.0, 2.0);
        for k in 0..24 {
            let theta = -PI + (k as f64 + 0.5) * PI / 12.0;
            for heading in [0.0, 1.0, -2.5, PI] {
                // P on the slot, the body turned to theta.
                let start = Pose::new(slot.x - 0.1 * theta.cos(), slot.y - 0.1 * theta.sin(), theta);
                let (end, ticks) = run(start, slot, heading);
                let p = Frame::new(end).offset_point(0.1);
                assert!(wrap(end.theta - heading).abs() <= 0.02, "heading {} for {heading}", end.theta);
                assert!((p - slot).norm() < 0.012, "P {:.4} m off the slot", (p - slot).norm());
                assert!(ticks < 2000, "{ticks} ticks from {theta:.2} to {heading}");
            }
        }
    }

    #[test]
    fn pose_noise_as_large_as_the_distance_to_drive_does_not_stop_the_manoeuvre() {
        let mut g = crate::test_support::rng(7);
        let (a, slot, heading) = (0.1, Vec2::new(0.0, 0.0), 0.0);
        for start_heading in [0.2, -0.25, 1.0, 2.5, -3.0] {
            let mut pose = Pose::new(-a * f64::cos(start_heading), -a * f64::sin(start_heading), start_heading);
            let measured = |pose: &Pose, g: &mut _| {
                let n = |g: &mut _| crate::test_support::uniform(g, -1.0, 1.0);
                Frame::new(Pose::new(pose.x + 0.005 * n(g), pose.y + 0.005 * n(g), pose.theta + 0.002 * n(g)))
            };
            let mut park = Park::new(&measured(&pose, &mut g), slot, heading, a, 0.03);
            let mut ticks = 0;
            while !park.done() {
                let u = park.command(&measured(&pose, &mut g));
                pose = integrate(&pose, u, 0.01);
                ticks += 1;
                assert!(ticks < 3000, "not done from {start_heading} ({:?})", park.phase);
            }
            let p = Frame::new(pose).offset_point(a);
            assert!(wrap(pose.theta - heading).abs() < 0.04, "heading {} from {start_heading}", pose.theta);
            assert!((p - slot).norm() < 0.02, "P {:.4} m off the slot from {start_heading}", (p - slot).norm());
        }
    }

    #[test]
    fn an_aligned_follower_does_not_move() {
        let pose = Pose::new(0.0, 0.0, 0.7);
        let mut park = Park::new(&Frame::new(pose), Frame::new(pose).offset_point(0.1), 0.71, 0.1, 0.02);
        assert!(park.done());
        assert_eq!(park.command(&Frame::new(pose)), Twist::default());
    }
}
