//! The continuous control laws of the seed paper, corrected (spec §2 to §6).
//!
//! Every law computes the velocity `q` of the offset point P and maps it to the unicycle
//! input with `M(theta)^-1`, except the slide law, which sets (v, omega) directly.

pub mod ll;
pub mod lpsi;
pub mod nav;
pub mod obstacle;
pub mod park;
pub mod slide;

use crate::kinematics::{Frame, Pose, Twist, twist_for_offset_velocity};
use crate::vec2::Vec2;

/// What a law commands, and whether a singularity guard shaped it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Unicycle input (before the drive limits of spec §8).
    pub twist: Twist,
    /// Commanded velocity of the offset point P, m/s.
    pub q: Vec2,
    /// True when a guard was active: Cartesian fallback, damped least squares or tie-break.
    pub guarded: bool,
}

impl LawOutput {
    /// The law output for a commanded P-velocity.
    #[inline]
    pub(crate) fn from_point_velocity(pose: &Pose, a: f64, q: Vec2, guarded: bool) -> Self {
        Self { twist: twist_for_offset_velocity(pose.theta, a, q), q, guarded }
    }

    /// [`LawOutput::from_point_velocity`] with the heading of `frame`.
    #[inline]
    pub(crate) fn from_frame_velocity(frame: &Frame, a: f64, q: Vec2, guarded: bool) -> Self {
        Self { twist: frame.twist_for_offset_velocity(a, q), q, guarded }
    }
}

/// State of a leader as its followers see it: pose, and the velocity it applied after limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LeaderState {
    /// Leader pose (axle centre and heading).
    pub pose: Pose,
    /// Applied leader velocity (spec §7.3: after the §8 limits).
    pub twist: Twist,
}

impl LeaderState {
    /// True when pose and twist are finite.
    pub fn is_finite(&self) -> bool {
        self.pose.is_finite() && self.twist.is_finite()
    }
}

/// A leader state with the unit vector of its heading, computed once per leader and tick and
/// shared by all its followers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderFrame {
    /// Pose and heading.
    pub frame: Frame,
    /// Applied leader velocity.
    pub twist: Twist,
}

impl LeaderFrame {
    /// The frame of `state`.
    #[inline]
    pub fn new(state: &LeaderState) -> Self {
        Self { frame: Frame::new(state.pose), twist: state.twist }
    }

    /// The state without the heading.
    #[inline]
    pub fn state(&self) -> LeaderState {
        LeaderState { pose: self.frame.pose, twist: self.twist }
    }
}
