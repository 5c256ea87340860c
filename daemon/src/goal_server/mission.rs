//! The mission upload protocol (MISSION_COUNT -> MISSION_REQUEST_INT(seq) -> MISSION_ITEM_INT
//! ... -> MISSION_ACK), as the server side holds it: one upload at a time, items requested in
//! order, out-of-order and duplicate items answered by re-requesting the expected one, a
//! silent client re-requested after 1.5 s and dropped after five tries.

use formation_control::vec2::Vec2;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Most items a mission may have.
pub const MAX_ITEMS: u16 = 64;
/// Re-request an item after this long.
pub const RETRY_AFTER: Duration = Duration::from_millis(1500);
/// Give up after this many re-requests.
pub const MAX_RETRIES: u8 = 5;

/// An upload in progress.
#[derive(Debug, Clone)]
pub struct Upload {
    /// The uploading client.
    pub client: SocketAddr,
    /// Its system id (for target fields).
    pub system_id: u8,
    /// Its component id.
    pub component_id: u8,
    /// Items announced.
    pub count: u16,
    /// Items received so far, in map coordinates.
    pub items: Vec<Vec2>,
    /// When the current item was requested.
    pub requested_at: Instant,
    /// Re-requests of the current item.
    pub retries: u8,
    /// Item 0 is the mission's home (a global mission's, as ArduPilot has it).
    pub home_item: bool,
}

impl Upload {
    /// Starts an upload of `count` items.
    pub fn new(client: SocketAddr, system_id: u8, component_id: u8, count: u16) -> Self {
        Self {
            client,
            system_id,
            component_id,
            count,
            items: Vec::with_capacity(count as usize),
            requested_at: Instant::now(),
            retries: 0,
            home_item: false,
        }
    }

    /// Sequence number expected next.
    pub fn next_seq(&self) -> u16 {
        self.items.len() as u16
    }

    /// True once every item arrived.
    pub fn complete(&self) -> bool {
        self.items.len() == self.count as usize
    }
}

/// The mission as uploaded (what a download returns and AUTO runs); goals driven in GUIDED
/// leave it alone, as ArduPilot's do.
#[derive(Debug, Clone, Default)]
pub struct StoredMission {
    /// The items (waypoints), map frame.
    pub items: Vec<Vec2>,
    /// Item 0 is the mission's home: downloaded, never driven.
    pub home_item: bool,
    /// The item MISSION_SET_CURRENT made current while the mission was not running: AUTO and
    /// MISSION_START (from item 0) begin there.
    pub next: Option<usize>,
}

impl StoredMission {
    /// MISSION_CURRENT's `total`: the items without the home item (common.xml: home is
    /// excluded, so that the last item's sequence equals the total; ArduPilot does the same).
    pub fn total(&self) -> u16 {
        let total = self.items.len().saturating_sub(usize::from(self.home_item));
        u16::try_from(total).unwrap_or(u16::MAX)
    }
}

/// What the leader runs: the stored mission (AUTO), a goal (GUIDED) or its home (RTL).
#[derive(Debug, Clone, Default)]
pub struct ActiveMission {
    /// The mission items (waypoints), map frame.
    pub items: Vec<Vec2>,
    /// Index of the leader's sub-goal that is item k (its end), for the running part.
    pub item_end: Vec<usize>,
    /// First item of the running part (MISSION_SET_CURRENT, MISSION_START).
    pub first: usize,
    /// Items reported reached so far.
    pub reached: usize,
    /// Sent to the leader.
    pub started: bool,
    /// Paused by DO_PAUSE_CONTINUE.
    pub paused: bool,
    /// Every item reached.
    pub complete: bool,
    /// Item 0 is the mission's home: downloaded, never driven.
    pub home_item: bool,
}

impl ActiveMission {
    /// The item the leader is heading for now, given its sub-goal index.
    pub fn current_item(&self, subgoal: usize) -> usize {
        let k = self.item_end.iter().position(|&end| subgoal <= end).unwrap_or(self.item_end.len().saturating_sub(1));
        self.first + k
    }
}
