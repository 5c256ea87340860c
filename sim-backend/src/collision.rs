//! Collision events.

/// What a robot's body touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollisionKind {
    /// The obstacle with this map index.
    Obstacle(u32),
    /// The robot with this index.
    Robot(usize),
    /// The map bounds.
    Bounds,
}

/// The start of a contact (reported once until the contact ends).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// Simulation time, s.
    pub time: f64,
    /// The robot.
    pub robot: usize,
    /// What it hit.
    pub kind: CollisionKind,
    /// Penetration depth at detection, m (positive).
    pub depth: f64,
}
