//! Payloads of the iceoryx2 channels: fixed-size `#[repr(C)]`, primitives and arrays only,
//! each with a pinned type name so every binary agrees on it.

use formation_control::safety::{Boundary, BoundarySet, MAX_BOUNDARIES};
use formation_control::vec2::Vec2;
use iceoryx2::prelude::ZeroCopySend;

/// Most robots a status message describes.
pub const MAX_STATUS_ROBOTS: usize = 1024;

/// Flags of [`StateMsg::flags`].
pub mod state_flags {
    /// The source is healthy (link up, estimator ready).
    pub const HEALTHY: u32 = 1 << 0;
    /// The obstacle fields hold a reading.
    pub const OBSTACLE: u32 = 1 << 1;
}

/// Flags of [`CommandMsg::flags`].
pub mod command_flags {
    /// A singularity guard shaped the command.
    pub const GUARDED: u8 = 1 << 0;
    /// A drive limit changed the raw command.
    pub const LIMITED: u8 = 1 << 1;
    /// The robot is to stop (FAILSAFE, ARRIVED, shutdown): wheels zero.
    pub const STOP: u8 = 1 << 2;
    /// The safety filter replaced the nominal command by the nearest safe one.
    pub const SAFETY_MODIFIED: u8 = 1 << 3;
    /// The safety filter found no safe command: the robot brakes at its limit.
    pub const SAFETY_BRAKED: u8 = 1 << 4;
}

/// State of one robot, published by the HAL side on `.../state`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation::StateMsg")]
pub struct StateMsg {
    /// Monotonic time the state refers to, ns.
    pub stamp_ns: u64,
    /// Monotonic time the HAL published it, ns.
    pub publish_ns: u64,
    /// Sequence number, +1 per message of this robot.
    pub seq: u64,
    /// Axle centre, map frame east, m.
    pub x: f64,
    /// Axle centre, map frame north, m.
    pub y: f64,
    /// Heading from east, counter-clockwise, rad in (-pi, pi].
    pub theta: f64,
    /// Applied forward speed, m/s.
    pub v: f64,
    /// Applied yaw rate, rad/s.
    pub omega: f64,
    /// Signed distance from P to the nearest obstacle boundary, m.
    pub obstacle_distance: f64,
    /// Bearing of the obstacle's centre direction in the robot frame, rad.
    pub obstacle_bearing: f64,
    /// Local radius of curvature of the boundary, m.
    pub obstacle_radius: f64,
    /// The safety filter's scan: every boundary piece (obstacle circle or edge, side of the map)
    /// nearer than this was reported, unless all [`MAX_BOUNDARIES`] entries are used, m
    /// (0: no scan, nothing is known).
    pub boundary_range: f64,
    /// Signed distances from P of the nearest boundary pieces, nearest first, m.
    pub boundary_distance: [f64; MAX_BOUNDARIES],
    /// Unit directions from P toward those pieces in the robot frame: forward component.
    pub boundary_normal_x: [f64; MAX_BOUNDARIES],
    /// Unit directions from P toward those pieces in the robot frame: leftward component.
    pub boundary_normal_y: [f64; MAX_BOUNDARIES],
    /// Map index of the obstacle.
    pub obstacle_id: u32,
    /// [`state_flags`].
    pub flags: u32,
    /// Entries used in the `boundary_*` arrays.
    pub boundary_count: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl StateMsg {
    /// Writes a scan (normals in the robot frame) into the `boundary_*` fields.
    pub fn set_boundaries(&mut self, scan: &BoundarySet) {
        let pieces = scan.as_slice();
        self.boundary_range = scan.range;
        self.boundary_count = pieces.len() as u32;
        for (k, b) in pieces.iter().enumerate() {
            self.boundary_distance[k] = b.distance;
            self.boundary_normal_x[k] = b.normal.x;
            self.boundary_normal_y[k] = b.normal.y;
        }
    }

    /// The scan of the `boundary_*` fields. A count beyond the capacity, a non-finite or
    /// negative range and non-finite entries are refused (as no scan, or the entry left out):
    /// a bad message can only make the filter more careful.
    pub fn boundaries(&self) -> BoundarySet {
        let range =
            if self.boundary_range.is_finite() && self.boundary_range > 0.0 { self.boundary_range } else { 0.0 };
        let mut scan = BoundarySet::empty(range);
        if self.boundary_count as usize > MAX_BOUNDARIES {
            return BoundarySet::empty(0.0);
        }
        for k in 0..self.boundary_count as usize {
            let normal = Vec2::new(self.boundary_normal_x[k], self.boundary_normal_y[k]);
            let norm = normal.norm();
            if norm.is_nan() || (norm - 1.0).abs() > 1e-6 {
                return BoundarySet::empty(0.0);
            }
            scan.offer(Boundary { distance: self.boundary_distance[k], normal });
        }
        scan
    }
}

/// Wheel command of one robot, published by the control loop on `.../command`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation::CommandMsg")]
pub struct CommandMsg {
    /// Monotonic time of the tick that computed it, ns.
    pub stamp_ns: u64,
    /// Sequence number, +1 per command of this robot.
    pub seq: u64,
    /// Sequence number of the state it was computed from.
    pub state_seq: u64,
    /// `publish_ns` of that state (for state-to-command latency).
    pub state_publish_ns: u64,
    /// Left wheel speed, rad/s.
    pub left: f64,
    /// Right wheel speed, rad/s.
    pub right: f64,
    /// Forward speed these wheels give, m/s.
    pub v: f64,
    /// Yaw rate these wheels give, rad/s.
    pub omega: f64,
    /// Automaton mode (`formation_control::automaton::Mode` as u8).
    pub mode: u8,
    /// [`command_flags`].
    pub flags: u8,
    /// Padding, zero.
    pub reserved: [u8; 6],
}

/// Fleet status for observers, published by the control loop on `formation/<fleet>/status`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("formation::StatusMsg")]
pub struct StatusMsg {
    /// Monotonic time, ns.
    pub stamp_ns: u64,
    /// Ticks run so far.
    pub ticks: u64,
    /// Ticks that finished after the next deadline.
    pub deadline_misses: u64,
    /// Largest compute time of a tick in the last status period, ns.
    pub max_compute_ns: u64,
    /// Largest wake-up latency in the last status period, ns.
    pub max_wakeup_ns: u64,
    /// Commands the safety filter changed so far (modified or braking), over all robots.
    pub safety_interventions: u64,
    /// Robot records a recording (`run --record`) lost so far because its writer fell behind.
    pub records_lost: u64,
    /// Number of robots described.
    pub robots: u32,
    /// Robots in FAILSAFE.
    pub failsafe: u32,
    /// The robot that went to BLOCKED last ([`NO_ROBOT`]: none).
    pub blocked_robot: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// Why it is BLOCKED: UTF-8, zero-padded.
    pub blocked_reason: [u8; BLOCKED_REASON_BYTES],
    /// Mode of each robot, in configuration order.
    pub modes: [u8; MAX_STATUS_ROBOTS],
}

/// [`StatusMsg::blocked_robot`] when no robot is BLOCKED.
pub const NO_ROBOT: u32 = u32::MAX;

/// Bytes of [`StatusMsg::blocked_reason`].
pub const BLOCKED_REASON_BYTES: usize = 96;

impl Default for StatusMsg {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            ticks: 0,
            deadline_misses: 0,
            max_compute_ns: 0,
            max_wakeup_ns: 0,
            safety_interventions: 0,
            records_lost: 0,
            robots: 0,
            failsafe: 0,
            blocked_robot: NO_ROBOT,
            reserved: 0,
            blocked_reason: [0; BLOCKED_REASON_BYTES],
            modes: [0; MAX_STATUS_ROBOTS],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boundaries_round_trip_and_bad_scans_are_refused() {
        let mut scan = BoundarySet::empty(3.0);
        for k in 0..10 {
            let a = k as f64;
            scan.offer(Boundary { distance: 0.2 * a, normal: Vec2::new(a.cos(), a.sin()) });
        }
        let mut m = StateMsg::default();
        m.set_boundaries(&scan);
        assert_eq!(m.boundaries(), scan);
        let mut bad = m;
        bad.boundary_count = 99;
        assert_eq!(bad.boundaries(), BoundarySet::empty(0.0));
        let mut bad = m;
        bad.boundary_normal_x[2] = f64::NAN;
        assert_eq!(bad.boundaries(), BoundarySet::empty(0.0));
        let mut bad = m;
        bad.boundary_range = f64::NAN;
        assert_eq!(bad.boundaries().horizon(), 0.0);
        // The default message carries no scan: nothing is known.
        assert_eq!(StateMsg::default().boundaries(), BoundarySet::empty(0.0));
    }

    #[test]
    fn payloads_have_fixed_sizes_without_implicit_padding() {
        assert_eq!(std::mem::size_of::<StateMsg>(), 8 * 12 + 3 * 8 * MAX_BOUNDARIES + 4 * 4);
        assert_eq!(std::mem::size_of::<CommandMsg>(), 8 * 8 + 8);
        assert_eq!(std::mem::size_of::<StatusMsg>(), 8 * 7 + 4 * 4 + BLOCKED_REASON_BYTES + MAX_STATUS_ROBOTS);
    }
}
