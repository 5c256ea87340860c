//! What the simulated sensors report.

use formation_control::kinematics::{Pose, Twist};
use formation_control::laws::obstacle::ObstacleObs;
use formation_control::safety::BoundarySet;
use formation_control::vec2::Vec2;

/// The obstacle range sensor's reading, relative to the robot, measured from its offset point P.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeReading {
    /// Which obstacle (map index).
    pub id: u32,
    /// Signed distance from P to the boundary, m (negative inside: a collision).
    pub distance: f64,
    /// Bearing of the obstacle's local centre direction `n` in the robot frame (`phi` of spec §5.1), rad.
    pub bearing: f64,
    /// Local radius of curvature of the boundary, m (0 at a vertex, large on an edge).
    pub radius: f64,
}

impl RangeReading {
    /// A reading from the obstacle's local circle seen from a robot at `pose` with offset `a`.
    pub fn from_observation(obs: &ObstacleObs, pose: &Pose, a: f64) -> Self {
        let (distance, bearing) = obs.range_from(pose, a);
        Self { id: obs.id, distance, bearing, radius: obs.radius }
    }

    /// The obstacle in the map frame, placed with the (possibly noisy) measured `pose`.
    pub fn to_observation(&self, pose: &Pose, a: f64) -> ObstacleObs {
        ObstacleObs::from_range(self.id, pose, a, self.distance, self.bearing, self.radius)
    }
}

/// One state measurement of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time the measured state refers to, s (earlier than now by the state delay).
    pub stamp: f64,
    /// Measured pose (with noise).
    pub pose: Pose,
    /// Applied velocity (from the wheel encoders: exact).
    pub twist: Twist,
    /// Nearest obstacle (or side of the map) within the sensing range.
    pub obstacle: Option<RangeReading>,
    /// The nearest boundary pieces and map sides within the sensing range, normals in the
    /// robot frame (rotate by the measured heading for the map frame).
    pub boundaries: BoundarySet,
    /// Distance between this body outline and the nearest other robot's, m.
    pub nearest_robot: Option<f64>,
}

impl Measurement {
    /// The measured position of the axle centre.
    pub fn origin(&self) -> Vec2 {
        self.pose.origin()
    }
}
