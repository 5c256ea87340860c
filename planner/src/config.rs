//! Settings of the roadmap.

use crate::error::PlanError;

/// Settings of a [`Roadmap`](crate::Roadmap): the clearance it guarantees and how finely it
/// samples the obstacle boundaries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadmapConfig {
    /// Required clearance from the robot's centre (point P) to every obstacle and to the bounds'
    /// sides, m: the robot radius plus a margin, plus half the formation's width to keep the
    /// formation together (see [`RoadmapConfig::for_robot`]). Must be positive.
    pub clearance: f64,
    /// Spacing of the boundary samples that generate the Voronoi diagram, m. Smaller follows the
    /// true generalized Voronoi diagram more closely (between two walls `w` apart the sampled
    /// diagram strays from the midline by about `sample_spacing^2 / (8 w)`, so a passage exactly
    /// as wide as the robot needs may be missed) at the cost of build time, linear in the number
    /// of samples. The clearance of every edge is computed exactly whatever the spacing.
    pub sample_spacing: f64,
    /// Weight of low clearance in the search cost, m: an edge of length `l` and clearance `c`
    /// costs `l * (1 + clearance_weight / c)`. 0 searches for the shortest roadmap path.
    pub clearance_weight: f64,
}

impl Default for RoadmapConfig {
    /// 0.5 m of clearance (a 0.3 m rover with a 0.2 m margin), 0.5 m sample spacing, pure length.
    fn default() -> Self {
        RoadmapConfig { clearance: 0.5, sample_spacing: 0.5, clearance_weight: 0.0 }
    }
}

impl RoadmapConfig {
    /// Settings for a robot of radius `robot_radius` with a safety `margin`, leading a formation
    /// of total width `formation_width` (0 for a lone robot) that should stay together: the
    /// clearance is `robot_radius + margin + formation_width / 2`. Other fields are defaults.
    pub fn for_robot(robot_radius: f64, margin: f64, formation_width: f64) -> Self {
        RoadmapConfig { clearance: robot_radius + margin + formation_width / 2.0, ..RoadmapConfig::default() }
    }

    /// Checks that every field is finite and in range.
    pub fn validate(&self) -> Result<(), PlanError> {
        if !(self.clearance.is_finite() && self.clearance > 0.0) {
            return Err(PlanError::InvalidConfig(format!(
                "clearance must be a positive number of metres, got {}",
                self.clearance
            )));
        }
        if !(self.sample_spacing.is_finite() && self.sample_spacing > 0.0) {
            return Err(PlanError::InvalidConfig(format!(
                "sample_spacing must be a positive number of metres, got {}",
                self.sample_spacing
            )));
        }
        if !(self.clearance_weight.is_finite() && self.clearance_weight >= 0.0) {
            return Err(PlanError::InvalidConfig(format!(
                "clearance_weight must be a non-negative number of metres, got {}",
                self.clearance_weight
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation() {
        assert!(RoadmapConfig::default().validate().is_ok());
        let c = RoadmapConfig::for_robot(0.3, 0.2, 2.0);
        assert!((c.clearance - 1.5).abs() < 1e-12);
        for bad in [
            RoadmapConfig { clearance: 0.0, ..c },
            RoadmapConfig { clearance: f64::NAN, ..c },
            RoadmapConfig { sample_spacing: -1.0, ..c },
            RoadmapConfig { sample_spacing: f64::INFINITY, ..c },
            RoadmapConfig { clearance_weight: -0.1, ..c },
        ] {
            let e = bad.validate().unwrap_err();
            assert!(matches!(e, PlanError::InvalidConfig(_)), "{e}");
        }
    }
}
