//! Requests the goal server has sent to the control loop and not yet seen answered, with what
//! becomes true and what the client is told once the loop replies. Nothing is acknowledged
//! before that reply (see [`crate::rt::goal_port`]).

use super::autopilot::FleetMode;
use super::mission::ActiveMission;
use super::params::ParamTable;
use crate::planning::StallReplans;
use mavlink::dialects::ardupilotmega as apm;
use std::net::SocketAddr;

/// Who asked, for the answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Asker {
    /// Its address.
    pub addr: SocketAddr,
    /// Its system id.
    pub system_id: u8,
    /// Its component id.
    pub component_id: u8,
    /// Our component it addressed (the answer comes from there).
    pub ours: u8,
}

/// What becomes the server's state when the loop applied a request.
#[derive(Debug, Clone)]
pub enum Followup {
    /// Nothing (a part of a group; the group's last request carries its followup).
    Nothing,
    /// The leader runs this mission now; `text` is announced.
    Mission {
        /// The mission.
        mission: ActiveMission,
        /// Replans after stalls so far (none for a new mission).
        replans: StallReplans,
        /// STATUSTEXT to announce.
        text: Option<String>,
        /// The fleet's mode once it runs (GUIDED for goals, AUTO for missions, RTL).
        mode: FleetMode,
    },
    /// The leader holds (true) or drives on (false); the fleet is in `mode` then.
    Pause {
        /// Holding.
        paused: bool,
        /// The mode after it.
        mode: FleetMode,
    },
    /// The fleet armed (true) or disarmed.
    Armed(bool),
    /// The mission cleared, the leader holding.
    Cleared,
    /// A parameter set: the table after it.
    Param(Box<ParamTable>),
    /// A leader stopped in BLOCKED (already announced).
    Blocked,
}

/// The message that answers the asker once the loop replied.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// Nobody to answer (the server's own request).
    Nobody,
    /// COMMAND_ACK for this command.
    Command(Asker, apm::MavCmd),
    /// MISSION_ACK.
    Mission(Asker),
    /// MISSION_CURRENT with this item (MISSION_SET_CURRENT's answer).
    Current(Asker, u16),
    /// PARAM_VALUE of this parameter index.
    Param(Asker, usize),
}

/// One request in flight.
#[derive(Debug, Clone)]
pub struct Pending {
    /// Its ticket.
    pub ticket: u32,
    /// What becomes true when applied.
    pub followup: Followup,
    /// Who is told.
    pub answer: Answer,
}
