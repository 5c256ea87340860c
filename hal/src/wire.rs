//! Payloads of the iceoryx2 channels: fixed-size `#[repr(C)]`, primitives and arrays only,
//! each with a pinned type name so every binary agrees on it.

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
    /// Map index of the obstacle.
    pub obstacle_id: u32,
    /// [`state_flags`].
    pub flags: u32,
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
    /// Number of robots described.
    pub robots: u32,
    /// Robots in FAILSAFE.
    pub failsafe: u32,
    /// Mode of each robot, in configuration order.
    pub modes: [u8; MAX_STATUS_ROBOTS],
}

impl Default for StatusMsg {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            ticks: 0,
            deadline_misses: 0,
            max_compute_ns: 0,
            max_wakeup_ns: 0,
            robots: 0,
            failsafe: 0,
            modes: [0; MAX_STATUS_ROBOTS],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_have_fixed_sizes_without_implicit_padding() {
        assert_eq!(std::mem::size_of::<StateMsg>(), 8 * 11 + 4 + 4);
        assert_eq!(std::mem::size_of::<CommandMsg>(), 8 * 8 + 8);
        assert_eq!(std::mem::size_of::<StatusMsg>(), 8 * 5 + 4 + 4 + MAX_STATUS_ROBOTS);
    }
}
