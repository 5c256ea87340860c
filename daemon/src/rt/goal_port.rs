//! The wait-free link between the goal server thread and the control loop: fixed-size
//! requests in (goals, pause, parameters), one reply out per request (applied, or refused with
//! the reason), reports out (robot states, events). The loop services it between ticks at the
//! status rate; nothing crossing it allocates.
//!
//! The goal server acknowledges nothing before the loop's reply: an ACK, a PARAM_VALUE echo
//! or "paused" states what the loop now uses. It keeps at most [`REQUEST_CAPACITY`] requests
//! unanswered, so neither ring can overflow; a request beyond that is refused to the client
//! at once (MAV_RESULT_TEMPORARILY_REJECTED), never dropped.

use super::events::LoopEvent;
use formation_control::automaton::{FormationSpec, Mode};
use formation_control::kinematics::{Pose, Twist};
use formation_control::params::Params;
use formation_control::vec2::Vec2;

/// Most sub-goals a leader's mission holds.
pub const MAX_SUBGOALS: usize = 256;

/// A fixed-capacity list of sub-goals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalList {
    len: usize,
    points: [Vec2; MAX_SUBGOALS],
}

impl GoalList {
    /// A list of `points`, or `None` if there are more than [`MAX_SUBGOALS`].
    pub fn new(points: &[Vec2]) -> Option<Self> {
        if points.len() > MAX_SUBGOALS {
            return None;
        }
        let mut list = Self { len: points.len(), points: [Vec2::zeros(); MAX_SUBGOALS] };
        list.points[..points.len()].copy_from_slice(points);
        Some(list)
    }

    /// The points.
    pub fn as_slice(&self) -> &[Vec2] {
        &self.points[..self.len]
    }
}

/// What the goal server asks of the loop.
///
/// Goal lists are carried by value (4 KiB) on purpose: the ring holds fixed-size values, so
/// nothing crossing it allocates or frees in the loop thread.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopRequest {
    /// Replace robot's sub-goals and start them.
    SetGoals {
        /// Robot index.
        robot: usize,
        /// The sub-goals.
        goals: GoalList,
    },
    /// Hold every leader where it is (followers keep formation).
    Pause,
    /// Continue after a pause.
    Resume,
    /// Replace a robot's parameters (validated by the sender).
    SetParams {
        /// Robot index.
        robot: usize,
        /// The parameters.
        params: Params,
    },
    /// Replace a follower's slot.
    SetFormation {
        /// Robot index.
        robot: usize,
        /// The slot.
        spec: FormationSpec,
    },
    /// Arm (true: robots may move) or disarm (false: every robot brakes to a stop and holds)
    /// the fleet.
    Arm(bool),
    /// Stop a leader in BLOCKED (no path from where it stands) until its next mission.
    Block {
        /// Robot index.
        robot: usize,
        /// Why, for the status service.
        reason: Reason,
    },
}

/// Most requests the goal server has in flight (sent, not yet answered by the loop).
pub const REQUEST_CAPACITY: usize = 32;

/// A request with the number its reply carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ticketed {
    /// Matches the [`Reply`].
    pub ticket: u32,
    /// What to do.
    pub request: LoopRequest,
}

/// What the loop did with one request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Applied: the loop uses it from its next tick on.
    Applied,
    /// Not applied, and why.
    Refused(Reason),
}

/// The loop's answer to the request with `ticket`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reply {
    /// The request's ticket.
    pub ticket: u32,
    /// What the loop did.
    pub outcome: Outcome,
}

/// Bytes of a [`Reason`].
pub const REASON_BYTES: usize = formation_hal::wire::BLOCKED_REASON_BYTES;

/// A fixed-size UTF-8 text (cut at a character boundary), so that it crosses the ring without
/// allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reason {
    len: usize,
    bytes: [u8; REASON_BYTES],
}

impl Reason {
    /// `s`, cut to at most [`REASON_BYTES`] bytes.
    pub fn new(s: &str) -> Self {
        let mut len = s.len().min(REASON_BYTES);
        while !s.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0; REASON_BYTES];
        bytes[..len].copy_from_slice(&s.as_bytes()[..len]);
        Self { len, bytes }
    }

    /// The bytes, zero-padded to [`REASON_BYTES`].
    pub fn bytes(&self) -> &[u8; REASON_BYTES] {
        &self.bytes
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

/// A robot's state as the loop last saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotReport {
    /// Robot index.
    pub robot: usize,
    /// Monotonic time, ns.
    pub t_ns: u64,
    /// True once a state was received.
    pub valid: bool,
    /// The state is fresh: healthy and younger than the robot's `stale_after` (telemetry is
    /// sent only from fresh states).
    pub fresh: bool,
    /// Pose (map frame).
    pub pose: Pose,
    /// Applied velocity.
    pub twist: Twist,
    /// Automaton mode.
    pub mode: Mode,
    /// Current sub-goal index (leaders).
    pub subgoal: usize,
}

/// What the loop tells the goal server.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopReport {
    /// A robot's state.
    Robot(RobotReport),
    /// A mode change or arrival.
    Event(LoopEvent),
}

/// The loop's side of the port.
pub struct LoopSide {
    /// Requests from the goal server.
    pub requests: rtrb::Consumer<Ticketed>,
    /// One reply per request, in order.
    pub replies: rtrb::Producer<Reply>,
    /// Reports to the goal server.
    pub reports: rtrb::Producer<LoopReport>,
}

/// The goal server's side of the port.
pub struct ServerSide {
    /// Requests to the loop.
    pub requests: rtrb::Producer<Ticketed>,
    /// The loop's replies.
    pub replies: rtrb::Consumer<Reply>,
    /// Reports from the loop.
    pub reports: rtrb::Consumer<LoopReport>,
}

/// Creates a connected pair of port sides.
pub fn port(robots: usize) -> (LoopSide, ServerSide) {
    let (rq_tx, rq_rx) = rtrb::RingBuffer::new(REQUEST_CAPACITY);
    let (re_tx, re_rx) = rtrb::RingBuffer::new(REQUEST_CAPACITY);
    let (rp_tx, rp_rx) = rtrb::RingBuffer::new(robots * 8 + 256);
    (
        LoopSide { requests: rq_rx, replies: re_tx, reports: rp_tx },
        ServerSide { requests: rq_tx, replies: re_rx, reports: rp_rx },
    )
}
