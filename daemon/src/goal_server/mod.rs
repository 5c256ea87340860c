//! The MAVLink goal server of `formationd run`: the fleet as a ground-rover autopilot
//! (`[goal_server] system_id`, component 1, see [`autopilot`]; component 191,
//! MAV_COMP_ID_ONBOARD_COMPUTER, answers too) that takes goals, missions, modes, arming and
//! parameters from pymavlink, MAVProxy, MAVSDK or QGroundControl, and reports the fleet back.
//!
//! - Identity: HEARTBEAT (MAV_TYPE_GROUND_ROVER, ArduPilot Rover's mode numbers, armed flag),
//!   AUTOPILOT_VERSION, PING, MAV_CMD_REQUEST_MESSAGE, SET_MESSAGE_INTERVAL and
//!   GET_MESSAGE_INTERVAL for its streams; modes HOLD, AUTO, GUIDED, RTL by MAV_CMD_DO_SET_MODE
//!   or SET_MODE; MAV_CMD_COMPONENT_ARM_DISARM (a disarmed fleet brakes every robot to a stop);
//!   MAV_CMD_NAV_RETURN_TO_LAUNCH. Commands are answered from the component addressed.
//! - Robots: the leader is the fleet's own system; every other robot, in configuration order,
//!   is system `system_id + k` with its own HEARTBEAT (mode FOLLOW), SYS_STATUS, ATTITUDE,
//!   LOCAL_POSITION_NED and GLOBAL_POSITION_INT, so a multi-vehicle view draws the fleet.
//!
//! - Goals: SET_POSITION_TARGET_LOCAL_NED (position, MAV_FRAME_LOCAL_NED), COMMAND_INT or
//!   COMMAND_LONG with MAV_CMD_DO_REPOSITION or MAV_CMD_NAV_WAYPOINT (COMMAND_INT local frames:
//!   x, y in metres x 1e4; COMMAND_INT global frames: degE7; COMMAND_LONG: degrees; global
//!   positions need `[map] origin`). A goal is a one-item mission and starts at once.
//! - Missions: upload (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT or MISSION_ITEM
//!   / MISSION_ACK) and download (MISSION_REQUEST_LIST / MISSION_COUNT / MISSION_REQUEST_INT or
//!   MISSION_REQUEST / MISSION_ITEM_INT), MISSION_CLEAR_ALL, MISSION_SET_CURRENT; fence and
//!   rally points are answered MAV_MISSION_UNSUPPORTED and leave the mission alone;
//!   MAV_CMD_MISSION_START runs it and MAV_CMD_DO_PAUSE_CONTINUE (param1 0 pause, 1 continue)
//!   holds and resumes the leader.
//! - Parameters: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, PARAM_VALUE (see [`params`]).
//! - Reports: per robot system SYS_STATUS (1 Hz), ATTITUDE and LOCAL_POSITION_NED (10 Hz), with
//!   an origin GLOBAL_POSITION_INT (10 Hz) and the fleet's HOME_POSITION (1 Hz), each re-rated
//!   by SET_MESSAGE_INTERVAL; MISSION_CURRENT at 1 Hz, MISSION_ITEM_REACHED as the
//!   leader reaches items, STATUSTEXT for mode changes, failsafes and every denial, COMMAND_ACK
//!   and MISSION_ACK with the denial's result.
//!
//! Nothing is acknowledged before the loop did it: a goal's or a command's COMMAND_ACK
//! ACCEPTED, a PARAM_SET's PARAM_VALUE echo, "paused: leader holds", a cleared mission's
//! MISSION_ACK all wait for the loop's reply to the request ([`pending`]). A request that finds
//! the loop's queue full for 250 ms is answered MAV_RESULT_TEMPORARILY_REJECTED (a PARAM_SET:
//! the value in force and a STATUSTEXT), never dropped.
//!
//! The server runs in its own thread; it talks to the control loop only through the
//! wait-free [`crate::rt::goal_port`].

// MISSION_ITEM and MISSION_SET_CURRENT are deprecated in the XML but still sent by MAVProxy and
// older ground stations; the server accepts them on purpose.
#![allow(deprecated)]

pub mod autopilot;
pub mod geo;
pub mod mission;
pub mod params;
pub mod pending;
pub mod transport;

use crate::planning::{MissionError, MissionPlanner, StallReplans, check_goals, plan_legs};
use crate::rt::events::LoopEvent;
use crate::rt::goal_port::{
    GoalList, LoopReport, LoopRequest, Outcome, REQUEST_CAPACITY, Reason, RobotReport, ServerSide, Ticketed,
};
use autopilot::{AUTOPILOT_COMPONENT, FleetMode, Stream, Streams};
use formation_config::Config;
use formation_config::geometry::MapGeometry;
use formation_control::automaton::Mode;
use formation_control::vec2::Vec2;
use formation_hal::mavlink::messages;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::types::CharArray;
use mission::{ActiveMission, MAX_ITEMS, MAX_RETRIES, RETRY_AFTER, StoredMission, Upload};
use params::ParamTable;
use pending::{Answer, Asker, Followup, Pending};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use transport::{Incoming, Transport};

/// Our second component id: MAV_COMP_ID_ONBOARD_COMPUTER (the companion computer that
/// formationd is); it answers what is addressed to it, as component 1 does.
pub const COMPANION_COMPONENT: u8 = 191;
/// Denials logged and announced per second at most.
const DENIALS_PER_SECOND: u32 = 10;

/// One robot as a MAVLink system of its own.
#[derive(Debug, Clone)]
struct RobotSystem {
    /// Its system id.
    system_id: u8,
    /// The robot (index in the configuration).
    robot: usize,
    /// Its streams.
    streams: Streams,
}

/// Counters of the server, for tests and the shutdown summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Goals and missions accepted.
    pub goals_accepted: u64,
    /// Goals and missions denied.
    pub goals_denied: u64,
    /// Parameters set.
    pub params_set: u64,
    /// What the transport counted.
    pub transport: transport::TransportStats,
}

/// The goal server.
pub struct GoalServer {
    cfg: Arc<Config>,
    geometry: MapGeometry,
    planner: Option<MissionPlanner>,
    transport: Transport,
    port: ServerSide,
    system_id: u8,
    leader: usize,
    reports: Vec<Option<RobotReport>>,
    mission: ActiveMission,
    upload: Option<Upload>,
    /// The last upload that completed: its client (address, system, component), its item
    /// count and when, so that a resent last item (its MISSION_ACK lost) is acknowledged again.
    uploaded: Option<(SocketAddr, u8, u8, u16, Instant)>,
    /// The parameters the loop uses (its replies commit them).
    params: ParamTable,
    /// The parameters after every set still in flight (new sets build on them).
    params_staged: ParamTable,
    /// Requests sent to the loop and not yet answered, oldest first.
    pending: VecDeque<Pending>,
    next_ticket: u32,
    started: Instant,
    last_heartbeat: Option<Instant>,
    last_telemetry: Instant,
    last_current: Instant,
    incoming: Vec<Incoming>,
    stats: ServerStats,
    text_id: u16,
    denial_window: Instant,
    denials_in_window: u32,
    denials_suppressed: u32,
    /// Replans of the running mission after stalls.
    replans: StallReplans,
    /// The mission as uploaded (downloads, AUTO).
    stored: StoredMission,
    /// The fleet's mode.
    mode: FleetMode,
    /// The mode the running mission was started in (GUIDED, AUTO or RTL).
    running: FleetMode,
    /// Robots may move.
    armed: bool,
    /// The leader's home: its configured start, else its first measured position.
    home: Option<Vec2>,
    /// The fleet's systems: the leader's (the fleet's own id) first.
    systems: Vec<RobotSystem>,
    /// The position target being driven and when it was planned.
    target_planned: Option<(Vec2, Instant)>,
    /// The newest position target not yet planned (REPLAN_INTERVAL had not passed).
    target_next: Option<(Vec2, SocketAddr)>,
    /// Where what the server tells ground stations (denials, warnings) is also recorded.
    notes: Option<crate::record::live::NoteSender>,
}

/// A request that finds the loop's queue full waits this long for room before it is refused.
const QUEUE_WAIT: Duration = Duration::from_millis(250);

/// Position targets nearer than this to the one being driven are the same target, m.
const SAME_TARGET: f64 = 0.05;
/// A moving position target is planned again at most this often.
const REPLAN_INTERVAL: Duration = Duration::from_millis(500);

impl std::fmt::Debug for GoalServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GoalServer").field("transport", &self.transport).finish()
    }
}

/// `s` as STATUSTEXT: one message, or MAVLink 2 chunks (same non-zero id, the next of
/// `text_id`, increasing `chunk_seq`) beyond 50 bytes.
fn statustext_messages(severity: apm::MavSeverity, s: &str, text_id: &mut u16) -> Vec<MavMessage> {
    if s.len() <= 50 {
        return vec![MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA { severity, text: text(s), ..Default::default() })];
    }
    *text_id = text_id.wrapping_add(1).max(1);
    let id = *text_id;
    s.as_bytes()
        .chunks(50)
        .enumerate()
        .map(|(k, chunk)| {
            let piece = String::from_utf8_lossy(chunk);
            MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA { severity, text: text(&piece), id, chunk_seq: k as u8 })
        })
        .collect()
}

fn text(s: &str) -> CharArray<50> {
    let mut b = [0u8; 50];
    let n = s.len().min(50);
    b[..n].copy_from_slice(&s.as_bytes()[..n]);
    CharArray::new(b)
}

fn param_id(s: &str) -> CharArray<16> {
    let mut b = [0u8; 16];
    let n = s.len().min(16);
    b[..n].copy_from_slice(&s.as_bytes()[..n]);
    CharArray::new(b)
}

fn id_str(c: &CharArray<16>) -> String {
    let bytes: &[u8] = &c[..];
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

impl GoalServer {
    /// Opens the endpoint of `cfg.goal_server` and connects to the loop through `port`.
    pub fn new(cfg: Arc<Config>, port: ServerSide) -> anyhow::Result<Self> {
        let key = match &cfg.goal_server.signing_key_file {
            Some(p) => Some(transport::read_key(p).map_err(anyhow::Error::msg)?),
            None => None,
        };
        let transport = Transport::open(&cfg.goal_server.url, key)?;
        let leader = cfg.first_leader().unwrap_or(0);
        let params = ParamTable::new(&cfg);
        let geometry = MapGeometry::new(&cfg.map);
        let planner = match MissionPlanner::new(&cfg, &cfg.robots[leader]) {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::warn!("no roadmap for this map ({e}): goals will be driven on straight legs");
                None
            }
        };
        let n = cfg.robots.len();
        let now = Instant::now();
        let system_id = cfg.goal_server.system_id;
        let others = (0..n).filter(|&i| i != leader);
        let systems = std::iter::once(leader)
            .chain(others)
            .enumerate()
            .map_while(|(k, robot)| {
                let id = usize::from(system_id) + k;
                (id <= 255).then(|| RobotSystem { system_id: id as u8, robot, streams: Streams::default() })
            })
            .collect::<Vec<_>>();
        if systems.len() < n {
            tracing::warn!(
                robots = n,
                systems = systems.len(),
                "system ids end at 255: only the first robots are MAVLink systems of their own"
            );
        }
        let armed = !cfg.goal_server.start_disarmed;
        let mode = if cfg.mission.goals.is_empty() { FleetMode::Hold } else { FleetMode::Auto };
        let home = cfg.robots[leader].start.map(|s| s.origin());
        Ok(Self {
            system_id: cfg.goal_server.system_id,
            cfg,
            geometry,
            planner,
            transport,
            port,
            leader,
            reports: vec![None; n],
            mission: ActiveMission::default(),
            upload: None,
            uploaded: None,
            params_staged: params.clone(),
            params,
            pending: VecDeque::with_capacity(REQUEST_CAPACITY),
            next_ticket: 1,
            started: now,
            last_heartbeat: None,
            last_telemetry: now,
            last_current: now,
            incoming: Vec::with_capacity(16),
            stats: ServerStats::default(),
            text_id: 0,
            notes: None,
            denial_window: now,
            denials_in_window: 0,
            denials_suppressed: 0,
            replans: StallReplans::default(),
            // The configured mission runs from the start, as an AUTO mission.
            mode,
            running: FleetMode::Auto,
            stored: StoredMission::default(),
            armed,
            home,
            systems,
            target_planned: None,
            target_next: None,
        })
    }

    /// The bound address (tests bind port 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.transport.local_addr()
    }

    /// Clients in the broadcast table now.
    pub fn clients(&self) -> usize {
        self.transport.clients()
    }

    /// Counters so far.
    pub fn stats(&self) -> ServerStats {
        ServerStats { transport: self.transport.stats, ..self.stats }
    }

    /// Serves until `stop` is set; returns the final counters.
    pub fn run(mut self, stop: &AtomicBool) -> ServerStats {
        while !stop.load(Ordering::Relaxed) {
            self.step();
        }
        self.stats()
    }

    /// Starts [`GoalServer::run`] in its own thread.
    pub fn spawn(self, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<ServerStats> {
        std::thread::Builder::new()
            .name("formationd-goals".into())
            .spawn(move || self.run(&stop))
            .expect("spawning the goal server thread")
    }

    /// One iteration: receive (up to 20 ms), handle, drain loop reports, periodic output.
    pub fn step(&mut self) {
        let mut incoming = std::mem::take(&mut self.incoming);
        self.transport.receive(&mut incoming);
        for m in incoming.drain(..) {
            self.handle(m);
        }
        self.incoming = incoming;
        self.drain_replies();
        self.drain_reports();
        self.periodic();
    }

    fn ms(&self) -> u32 {
        self.started.elapsed().as_millis() as u32
    }

    /// Sends `msg` to one client from the autopilot component.
    fn send(&mut self, to: SocketAddr, msg: MavMessage) {
        self.transport.send_to(to, self.system_id, AUTOPILOT_COMPONENT, &msg);
    }

    /// Sends `msg` to one client from our component `ours` of system `system`.
    fn send_from(&mut self, to: SocketAddr, system: u8, ours: u8, msg: MavMessage) {
        self.transport.send_to(to, system, ours, &msg);
    }

    fn broadcast(&mut self, msg: MavMessage) {
        self.transport.broadcast(self.system_id, AUTOPILOT_COMPONENT, &msg);
    }

    /// Records what the server tells ground stations (`run --record`, the live view) from now on.
    pub fn record_notes(&mut self, notes: crate::record::live::NoteSender) {
        self.notes = Some(notes);
    }

    /// A note for the recording, if one is made: a warning for a denial, else information.
    fn note(&self, severity: apm::MavSeverity, s: &str) {
        if let Some(n) = &self.notes {
            let warning = matches!(
                severity,
                apm::MavSeverity::MAV_SEVERITY_WARNING
                    | apm::MavSeverity::MAV_SEVERITY_ERROR
                    | apm::MavSeverity::MAV_SEVERITY_CRITICAL
                    | apm::MavSeverity::MAV_SEVERITY_ALERT
                    | apm::MavSeverity::MAV_SEVERITY_EMERGENCY
            );
            n.send(warning, s);
        }
    }

    /// Sends `s` as STATUSTEXT; longer than 50 bytes it goes out in MAVLink 2 chunks (same
    /// non-zero `id`, increasing `chunk_seq`), as MAVProxy and QGroundControl reassemble them.
    fn statustext(&mut self, severity: apm::MavSeverity, s: &str) {
        self.note(severity, s);
        for m in statustext_messages(severity, s, &mut self.text_id) {
            self.broadcast(m);
        }
    }

    fn for_us(&self, target_system: u8) -> bool {
        target_system == 0 || target_system == self.system_id
    }

    /// The index in `systems` of another robot's system `target_system` (not the fleet's).
    fn robot_system(&self, target_system: u8) -> Option<usize> {
        self.systems.iter().skip(1).position(|s| s.system_id == target_system).map(|k| k + 1)
    }

    fn handle(&mut self, m: Incoming) {
        let from = m.from;
        let (sys, comp) = (m.header.system_id.min(255) as u8, m.header.component_id);
        // The answer comes from the component that was addressed.
        let asker = |target_component: u8| Asker {
            addr: from,
            system_id: sys,
            component_id: comp,
            ours: if target_component == COMPANION_COMPONENT { COMPANION_COMPONENT } else { AUTOPILOT_COMPONENT },
        };
        // A client that commands us is a ground station: a flood of newcomers never evicts it.
        if command_target(&m.message).is_some_and(|t| self.for_us(t) || self.robot_system(t).is_some()) {
            self.transport.trust(from);
        }
        match m.message {
            MavMessage::PING(d) if d.target_system == 0 && d.target_component == 0 => {
                // A ping request: answered with its own time and sequence, addressed back.
                let pong =
                    apm::PING_DATA { time_usec: d.time_usec, seq: d.seq, target_system: sys, target_component: comp };
                self.send(from, MavMessage::PING(pong));
            }
            MavMessage::TIMESYNC(d) if d.tc1 == 0 => {
                // A time-sync request: our clock (ns since start) with the asker's stamp.
                let tc1 = self.started.elapsed().as_nanos().min(i64::MAX as u128) as i64;
                let sync = apm::TIMESYNC_DATA { tc1, ts1: d.ts1, target_system: sys, target_component: comp };
                self.send(from, MavMessage::TIMESYNC(sync));
            }
            MavMessage::SET_MODE(d) if self.for_us(d.target_system) => {
                if let Some(result) =
                    self.on_set_mode(asker(AUTOPILOT_COMPONENT), apm::MavCmd::MAV_CMD_DO_SET_MODE, d.custom_mode)
                {
                    // SET_MODE has no answer of its own: ArduPilot and MAVProxy use DO_SET_MODE's ACK.
                    self.send(from, messages::command_ack(apm::MavCmd::MAV_CMD_DO_SET_MODE, result, sys, comp));
                }
            }
            MavMessage::COMMAND_LONG(d) if self.robot_system(d.target_system).is_some() => {
                let k = self.robot_system(d.target_system).unwrap_or(1);
                let a = asker(d.target_component);
                if let Some(result) = self.robot_command(k, a, d.command, [d.param1, d.param2, d.param3, d.param4]) {
                    self.send_from(from, d.target_system, a.ours, messages::command_ack(d.command, result, sys, comp));
                }
            }
            MavMessage::COMMAND_INT(d) if self.robot_system(d.target_system).is_some() => {
                let k = self.robot_system(d.target_system).unwrap_or(1);
                let a = asker(d.target_component);
                if let Some(result) = self.robot_command(k, a, d.command, [d.param1, d.param2, d.param3, d.param4]) {
                    self.send_from(from, d.target_system, a.ours, messages::command_ack(d.command, result, sys, comp));
                }
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) if self.for_us(d.target_system) => {
                self.on_position_target(from, &d)
            }
            MavMessage::COMMAND_LONG(d) if self.for_us(d.target_system) => {
                let a = asker(d.target_component);
                let p = [d.param1, d.param2, d.param3, d.param4];
                // `None`: the answer comes with the loop's reply.
                if let Some(result) = self.on_command(a, d.command, p, None, d.param5 as f64, d.param6 as f64) {
                    self.send_from(from, self.system_id, a.ours, messages::command_ack(d.command, result, sys, comp));
                }
            }
            MavMessage::COMMAND_INT(d) if self.for_us(d.target_system) => {
                let a = asker(d.target_component);
                let p = [d.param1, d.param2, d.param3, d.param4];
                if let Some(result) = self.on_command(a, d.command, p, Some(d.frame), d.x as f64, d.y as f64) {
                    self.send_from(from, self.system_id, a.ours, messages::command_ack(d.command, result, sys, comp));
                }
            }
            MavMessage::MISSION_COUNT(d) if self.for_us(d.target_system) => {
                self.on_mission_count(from, sys, comp, d.count, d.mission_type)
            }
            MavMessage::MISSION_ITEM_INT(d) if self.for_us(d.target_system) => {
                let pos = self.item_position(d.frame, d.x as f64, d.y as f64, true);
                self.on_mission_item(from, d.seq, d.command, is_global(d.frame), pos);
            }
            MavMessage::MISSION_ITEM(d) if self.for_us(d.target_system) => {
                let pos = self.item_position(d.frame, d.x as f64, d.y as f64, false);
                self.on_mission_item(from, d.seq, d.command, is_global(d.frame), pos);
            }
            MavMessage::MISSION_REQUEST_LIST(d) if self.for_us(d.target_system) => {
                // Download: the mission's items; no fence or rally points.
                let mission = d.mission_type == apm::MavMissionType::MAV_MISSION_TYPE_MISSION;
                let count = if mission { self.stored.items.len() as u16 } else { 0 };
                let m = apm::MISSION_COUNT_DATA {
                    count,
                    target_system: sys,
                    target_component: comp,
                    mission_type: d.mission_type,
                    ..Default::default()
                };
                self.send(from, MavMessage::MISSION_COUNT(m));
            }
            MavMessage::MISSION_REQUEST_INT(d) if self.for_us(d.target_system) => {
                self.send_item(from, sys, comp, d.seq, d.mission_type)
            }
            MavMessage::MISSION_REQUEST(d) if self.for_us(d.target_system) => {
                self.send_item(from, sys, comp, d.seq, d.mission_type)
            }
            MavMessage::MISSION_CLEAR_ALL(d) if self.for_us(d.target_system) => {
                self.clear_mission(asker(AUTOPILOT_COMPONENT), d.mission_type)
            }
            MavMessage::MISSION_SET_CURRENT(d) if self.for_us(d.target_system) => {
                let asker = asker(AUTOPILOT_COMPONENT);
                self.set_current(usize::from(d.seq), asker, Answer::Current(asker, d.seq));
            }
            MavMessage::PARAM_REQUEST_LIST(d) if self.for_us(d.target_system) => {
                let ours = asker(d.target_component).ours;
                for i in 0..self.params.len() {
                    self.send_param(from, ours, i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(d) if self.for_us(d.target_system) => {
                let index = if d.param_index >= 0 {
                    Some(d.param_index as usize)
                } else {
                    self.params.index_of(&id_str(&d.param_id))
                };
                match index.filter(|&i| i < self.params.len()) {
                    Some(i) => self.send_param(from, asker(d.target_component).ours, i),
                    None => self.statustext(
                        apm::MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("unknown parameter {}", id_str(&d.param_id)),
                    ),
                }
            }
            MavMessage::PARAM_SET(d) if self.for_us(d.target_system) => {
                self.on_param_set(asker(d.target_component), &id_str(&d.param_id), d.param_value)
            }
            // A robot's own system, as a ground station that found its HEARTBEAT asks it.
            MavMessage::PARAM_REQUEST_LIST(d) if self.robot_system(d.target_system).is_some() => {
                self.send_robot_param(from, d.target_system, asker(d.target_component).ours)
            }
            // Its one parameter, by index 0 or by name (others are not answered, as ArduPilot).
            MavMessage::PARAM_REQUEST_READ(d)
                if self.robot_system(d.target_system).is_some()
                    && (d.param_index == 0 || (d.param_index < 0 && id_str(&d.param_id) == ROBOT_PARAM)) =>
            {
                self.send_robot_param(from, d.target_system, asker(d.target_component).ours);
            }
            MavMessage::PARAM_SET(d) if self.robot_system(d.target_system).is_some() => {
                self.send_robot_param(from, d.target_system, asker(d.target_component).ours);
                let t = format!(
                    "system {} follows its leader: set parameters on the fleet, system {}",
                    d.target_system, self.system_id
                );
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &t);
            }
            MavMessage::MISSION_REQUEST_LIST(d) if self.robot_system(d.target_system).is_some() => {
                let count = apm::MISSION_COUNT_DATA {
                    count: 0,
                    target_system: sys,
                    target_component: comp,
                    mission_type: d.mission_type,
                    ..Default::default()
                };
                self.send_from(from, d.target_system, AUTOPILOT_COMPONENT, MavMessage::MISSION_COUNT(count));
            }
            MavMessage::MISSION_COUNT(d) if self.robot_system(d.target_system).is_some() => {
                let ack = typed_mission_ack(apm::MavMissionResult::MAV_MISSION_DENIED, d.mission_type, sys, comp);
                self.send_from(from, d.target_system, AUTOPILOT_COMPONENT, ack);
                let t = format!(
                    "system {} follows its leader: upload missions to the fleet, system {}",
                    d.target_system, self.system_id
                );
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &t);
            }
            _ => {}
        }
    }

    /// Sends `requests` to the loop as one group: `followup` becomes true and `answer` is sent
    /// when the loop has applied the last of them. With no room for the whole group (the loop
    /// is slow, or a burst outran it) nothing is sent and the asker is told so at once.
    fn request(&mut self, requests: &[LoopRequest], followup: Followup, answer: Answer) -> bool {
        // The loop takes requests every tick: a full queue frees within a few periods. Wait
        // that long (this thread is not the loop's), then refuse.
        let room = |s: &Self| {
            s.pending.len() + requests.len() <= REQUEST_CAPACITY && s.port.requests.slots() >= requests.len()
        };
        let deadline = Instant::now() + QUEUE_WAIT;
        while !room(self) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
            self.drain_replies();
        }
        if !room(self) {
            self.refused(answer, "the control loop is busy; try again");
            return false;
        }
        if requests.is_empty() {
            self.applied(Pending { ticket: 0, followup, answer });
            return true;
        }
        let last = requests.len() - 1;
        let (mut followup, mut answer) = (Some(followup), Some(answer));
        for (k, r) in requests.iter().enumerate() {
            let ticket = self.next_ticket;
            self.next_ticket = self.next_ticket.wrapping_add(1).max(1);
            // Room was checked above.
            let _ = self.port.requests.push(Ticketed { ticket, request: *r });
            let (f, a) = if k == last {
                (followup.take().unwrap_or(Followup::Nothing), answer.take().unwrap_or(Answer::Nobody))
            } else {
                (Followup::Nothing, Answer::Nobody)
            };
            self.pending.push_back(Pending { ticket, followup: f, answer: a });
        }
        true
    }

    /// The loop's replies: what they confirm becomes true and is answered.
    fn drain_replies(&mut self) {
        while let Ok(reply) = self.port.replies.pop() {
            let Some(k) = self.pending.iter().position(|p| p.ticket == reply.ticket) else { continue };
            let Some(p) = self.pending.remove(k) else { continue };
            match reply.outcome {
                Outcome::Applied => self.applied(p),
                Outcome::Refused(why) => {
                    // A refused parameter set leaves the staged table where the loop is.
                    if matches!(p.followup, Followup::Param(_)) {
                        self.params_staged = self.params.clone();
                    }
                    // A refused mission drives nothing: a position target is planned again.
                    if matches!(p.followup, Followup::Mission { .. }) {
                        self.target_planned = None;
                    }
                    tracing::warn!("the control loop refused a request: {}", why.as_str());
                    self.refused(p.answer, why.as_str());
                }
            }
        }
    }

    /// A request the loop applied: its followup becomes true, its asker is answered.
    fn applied(&mut self, p: Pending) {
        match p.followup {
            Followup::Nothing | Followup::Blocked => {}
            Followup::Mission { mission, replans, text, mode } => {
                self.mission = mission;
                self.stats.goals_accepted += u64::from(replans.count() == 0);
                self.replans = replans;
                self.set_mode(mode);
                self.running = mode;
                if let Some(t) = text {
                    self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, &t);
                }
            }
            Followup::Pause { paused, mode } => {
                self.mission.paused = paused;
                self.set_mode(mode);
                let t = if paused { "paused: leader holds" } else { "continuing" };
                self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, t);
            }
            Followup::Armed(armed) => {
                self.armed = armed;
                let t = if armed { "armed: robots may move" } else { "disarmed: every robot stopped" };
                self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, t);
            }
            Followup::Cleared => {
                self.mission = ActiveMission::default();
                self.stored = StoredMission::default();
                self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, "mission cleared: leader holds");
            }
            Followup::Param(table) => {
                self.params = *table;
                self.stats.params_set += 1;
            }
        }
        match p.answer {
            Answer::Nobody => {}
            Answer::Command(a, command) => {
                let ack =
                    messages::command_ack(command, apm::MavResult::MAV_RESULT_ACCEPTED, a.system_id, a.component_id);
                self.send_from(a.addr, self.system_id, a.ours, ack);
            }
            Answer::Mission(a) => {
                self.send(a.addr, mission_ack(apm::MavMissionResult::MAV_MISSION_ACCEPTED, a.system_id, a.component_id))
            }
            Answer::Current(a, seq) => {
                let current = apm::MISSION_CURRENT_DATA { seq, total: self.stored.total(), ..Default::default() };
                self.send(a.addr, MavMessage::MISSION_CURRENT(current));
            }
            Answer::Param(a, index) => self.broadcast_param(a.addr, a.ours, index),
        }
    }

    /// Tells the asker that its request was not carried out, and why.
    fn refused(&mut self, answer: Answer, why: &str) {
        match answer {
            Answer::Nobody => tracing::warn!("goal server: a request of its own was not carried out: {why}"),
            Answer::Command(a, command) => {
                let result = apm::MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
                let ack = messages::command_ack(command, result, a.system_id, a.component_id);
                self.send_from(a.addr, self.system_id, a.ours, ack);
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("{command:?} not done: {why}"));
            }
            Answer::Mission(a) => {
                let ack = mission_ack(apm::MavMissionResult::MAV_MISSION_ERROR, a.system_id, a.component_id);
                self.send(a.addr, ack);
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("mission not changed: {why}"));
            }
            Answer::Current(_, seq) => {
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("item {seq} not started: {why}"))
            }
            Answer::Param(a, index) => {
                let name = self.params.name(index).unwrap_or("?").to_string();
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("{name} not set: {why}"));
                // The value in force, as after a denial.
                self.send_param(a.addr, a.ours, index);
            }
        }
    }

    /// Fence and rally points are not taken: answered MAV_MISSION_UNSUPPORTED, the mission
    /// left alone. True for the mission itself.
    fn mission_type_supported(&mut self, from: SocketAddr, sys: u8, comp: u8, t: apm::MavMissionType) -> bool {
        if t == apm::MavMissionType::MAV_MISSION_TYPE_MISSION {
            return true;
        }
        self.send(from, typed_mission_ack(apm::MavMissionResult::MAV_MISSION_UNSUPPORTED, t, sys, comp));
        false
    }

    /// Item `seq` of the mission for a download, as MISSION_ITEM_INT: global (degE7) with a map
    /// origin, else MAV_FRAME_LOCAL_NED (north, east in metres x 1e4).
    fn send_item(&mut self, to: SocketAddr, sys: u8, comp: u8, seq: u16, t: apm::MavMissionType) {
        let mission = t == apm::MavMissionType::MAV_MISSION_TYPE_MISSION;
        let Some(&p) = self.stored.items.get(seq as usize).filter(|_| mission) else {
            self.send(to, typed_mission_ack(apm::MavMissionResult::MAV_MISSION_INVALID_SEQUENCE, t, sys, comp));
            return;
        };
        let (frame, x, y) = match self.cfg.frame.origin() {
            Some(o) => {
                let (lat, lon) = geo::to_global(p, o);
                // A home item is absolute (MAV_FRAME_GLOBAL), as ArduPilot sends its home.
                let home = seq == 0 && self.stored.home_item;
                (
                    if home {
                        apm::MavFrame::MAV_FRAME_GLOBAL
                    } else {
                        apm::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                    },
                    (lat * 1e7).round() as i32,
                    (lon * 1e7).round() as i32,
                )
            }
            None => {
                let (n, e) = geo::to_local_ned(p);
                (apm::MavFrame::MAV_FRAME_LOCAL_NED, (n * 1e4).round() as i32, (e * 1e4).round() as i32)
            }
        };
        let subgoal = self.reports[self.leader].map_or(0, |r| r.subgoal);
        let current = self.running == FleetMode::Auto
            && self.mission.started
            && self.mission.current_item(subgoal) == seq as usize;
        let item = apm::MISSION_ITEM_INT_DATA {
            x,
            y,
            seq,
            command: apm::MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: sys,
            target_component: comp,
            frame,
            current: u8::from(current),
            autocontinue: 1,
            mission_type: t,
            ..Default::default()
        };
        self.send(to, MavMessage::MISSION_ITEM_INT(item));
    }

    /// MISSION_CLEAR_ALL (or an empty upload): the leader holds, answered when it does.
    fn clear_mission(&mut self, asker: Asker, t: apm::MavMissionType) {
        if !self.mission_type_supported(asker.addr, asker.system_id, asker.component_id, t) {
            return;
        }
        // An upload under way is cancelled, and its client told.
        if let Some(up) = self.upload.take() {
            let cancelled = apm::MavMissionResult::MAV_MISSION_OPERATION_CANCELLED;
            self.send(up.client, mission_ack(cancelled, up.system_id, up.component_id));
        }
        let clear = LoopRequest::SetGoals { robot: self.leader, goals: GoalList::new(&[]).expect("empty list") };
        self.request(&[clear], Followup::Cleared, Answer::Mission(asker));
    }

    /// Where the leader's offset point P is (what the navigation law drives and plans start from),
    /// measured, or at its configured start before its first state.
    fn leader_position(&self) -> Result<Vec2, MissionError> {
        let leader = &self.cfg.robots[self.leader];
        let a = leader.params.robot.a;
        match self.reports[self.leader].filter(|r| r.valid) {
            Some(r) => Ok(r.pose.offset_point(a)),
            None => leader
                .start
                .map(|s| s.offset_point(a))
                .ok_or_else(|| MissionError::NoStart { robot: leader.id.clone() }),
        }
    }

    /// Validates and plans `items` (from item `first`) for the leader, then sends them; `text`
    /// is announced and `answer` sent once the loop runs them. A plan that fails is the error
    /// (nothing sent); a loop that cannot take it answers the asker itself (`Ok(false)`).
    fn drive(
        &mut self,
        items: Vec<Vec2>,
        first: usize,
        replans: StallReplans,
        text: Option<String>,
        mode: FleetMode,
        answer: Answer,
    ) -> Result<bool, MissionError> {
        // Anything driven replaces a stream of position targets.
        self.target_planned = None;
        self.target_next = None;
        let robot = &self.cfg.robots[self.leader];
        let start = self.leader_position()?;
        let (subgoals, ends) =
            plan_legs(&self.cfg, &self.geometry, robot, self.planner.as_ref(), start, &items[first..])?;
        let Some(list) = GoalList::new(&subgoals) else {
            return Err(MissionError::Unreachable {
                leg: first,
                x: items[first].x,
                y: items[first].y,
                reason: "too many sub-goals".into(),
            });
        };
        let mission = ActiveMission {
            items,
            item_end: ends,
            first,
            reached: first,
            started: true,
            paused: false,
            complete: false,
            // Item 0 of a global mission is its home (kept for download, not driven).
            home_item: mode == FleetMode::Auto && self.stored.home_item,
        };
        let set = LoopRequest::SetGoals { robot: self.leader, goals: list };
        Ok(self.request(&[set], Followup::Mission { mission, replans, text, mode }, answer))
    }

    /// True when another denial may be logged and announced now: at most
    /// [`DENIALS_PER_SECOND`] per second, so a flood of bad goals floods neither the log nor
    /// the clients (the count still grows).
    fn may_report_denial(&mut self) -> bool {
        let now = Instant::now();
        if now.duration_since(self.denial_window) >= Duration::from_secs(1) {
            if self.denials_suppressed > 0 {
                tracing::warn!(suppressed = self.denials_suppressed, "goal server: further denials not shown");
            }
            self.denial_window = now;
            self.denials_in_window = 0;
            self.denials_suppressed = 0;
        }
        self.denials_in_window += 1;
        if self.denials_in_window > DENIALS_PER_SECOND {
            self.denials_suppressed += 1;
            return false;
        }
        true
    }

    fn deny(&mut self, e: &MissionError, asker: Option<SocketAddr>) {
        self.stats.goals_denied += 1;
        self.announce_denial(asker, &format!("goal denied: {e}"), &format!("denied: {}", e.short()));
    }

    /// A denial's reason: always to the client that asked (sent to it directly when it would
    /// miss the broadcast), to the log and everyone else at most [`DENIALS_PER_SECOND`].
    fn announce_denial(&mut self, asker: Option<SocketAddr>, log: &str, text: &str) {
        let everyone = self.may_report_denial();
        if everyone {
            tracing::warn!("{log}");
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, text);
        }
        if !everyone {
            // Told the asker only (a flood of denials): recorded all the same.
            self.note(apm::MavSeverity::MAV_SEVERITY_WARNING, text);
        }
        if let Some(a) = asker
            && !(everyone && self.transport.is_client(a))
        {
            for m in statustext_messages(apm::MavSeverity::MAV_SEVERITY_WARNING, text, &mut self.text_id) {
                self.send(a, m);
            }
        }
    }

    fn on_position_target(&mut self, from: SocketAddr, d: &apm::SET_POSITION_TARGET_LOCAL_NED_DATA) {
        let ignore_pos = apm::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | apm::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE;
        if d.type_mask.intersects(ignore_pos) {
            self.statustext(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                "SET_POSITION_TARGET_LOCAL_NED without a position is not a goal",
            );
            return;
        }
        if d.coordinate_frame != apm::MavFrame::MAV_FRAME_LOCAL_NED {
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "goals need MAV_FRAME_LOCAL_NED");
            return;
        }
        if self.deny_disarmed() {
            return;
        }
        let goal = geo::from_local_ned(d.x as f64, d.y as f64);
        // A stream of set-points is one target that moves: the same point is not planned
        // again, a moved one at most every REPLAN_INTERVAL (the newest wins). The target is
        // tracked from its plan on, also while the loop has yet to apply it (leaving GUIDED or
        // a refusal forgets it).
        if let Some((last, at)) = self.target_planned {
            if (goal - last).norm() < SAME_TARGET {
                self.target_next = None;
                return;
            }
            if at.elapsed() < REPLAN_INTERVAL {
                self.target_next = Some((goal, from));
                return;
            }
        }
        self.drive_target(goal, from);
    }

    /// Plans and drives position target `goal` (from a SET_POSITION_TARGET_LOCAL_NED of `from`).
    fn drive_target(&mut self, goal: Vec2, from: SocketAddr) {
        let text = format!("goal ({:.1}, {:.1}) accepted", goal.x, goal.y);
        match self.drive(vec![goal], 0, StallReplans::default(), Some(text), FleetMode::Guided, Answer::Nobody) {
            Ok(true) => self.target_planned = Some((goal, Instant::now())),
            Ok(false) => {}
            Err(e) => self.deny(&e, Some(from)),
        }
    }

    /// A position from a command: COMMAND_INT local frames in metres x 1e4, COMMAND_INT global
    /// frames (with or without the `_INT` suffix: its x and y are always integers) in degE7,
    /// COMMAND_LONG (`frame` None) in degrees; global ones relative to the map origin.
    fn command_position(&self, frame: Option<apm::MavFrame>, x: f64, y: f64) -> Result<Vec2, String> {
        match frame {
            Some(apm::MavFrame::MAV_FRAME_LOCAL_NED) => Ok(geo::from_local_ned(x / 1e4, y / 1e4)),
            Some(f) if position_frame_supported(f) => self.global(x / 1e7, y / 1e7),
            None => self.global(x, y),
            Some(f) => Err(format!("frame {f:?} is not supported; use MAV_FRAME_LOCAL_NED or a global frame")),
        }
    }

    fn global(&self, lat: f64, lon: f64) -> Result<Vec2, String> {
        match self.cfg.frame.origin() {
            Some(_) if !(lat.is_finite() && lon.is_finite()) => Err("latitude/longitude not finite".into()),
            Some(_) if lat.abs() > 90.0 || lon.abs() > 180.0 => Err("latitude/longitude outside the Earth".into()),
            Some(o) => Ok(geo::from_global(lat, lon, o)),
            None => Err("global positions need [map] origin in the configuration".into()),
        }
    }

    /// One command; `Some(result)` is the answer now, `None` means the loop's reply brings it.
    fn on_command(
        &mut self,
        asker: Asker,
        command: apm::MavCmd,
        p: [f32; 4],
        frame: Option<apm::MavFrame>,
        x: f64,
        y: f64,
    ) -> Option<apm::MavResult> {
        use apm::MavCmd::*;
        use apm::MavResult::*;
        let later = Answer::Command(asker, command);
        match command {
            MAV_CMD_DO_REPOSITION | MAV_CMD_NAV_WAYPOINT if self.deny_disarmed() => Some(MAV_RESULT_DENIED),
            MAV_CMD_DO_REPOSITION | MAV_CMD_NAV_WAYPOINT => match self.command_position(frame, x, y) {
                Err(reason) => {
                    self.stats.goals_denied += 1;
                    self.announce_denial(
                        Some(asker.addr),
                        &format!("goal denied: {reason}"),
                        &format!("denied: {reason}"),
                    );
                    // A frame we do not take has its own result (common.xml MAV_RESULT 9).
                    let unsupported_frame = frame.is_some_and(|f| !position_frame_supported(f));
                    Some(if unsupported_frame { MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME } else { MAV_RESULT_DENIED })
                }
                Ok(goal) => {
                    let text = format!("goal ({:.1}, {:.1}) accepted", goal.x, goal.y);
                    match self.drive(vec![goal], 0, StallReplans::default(), Some(text), FleetMode::Guided, later) {
                        Ok(_) => None,
                        Err(e) => {
                            self.deny(&e, Some(asker.addr));
                            Some(MAV_RESULT_DENIED)
                        }
                    }
                }
            },
            MAV_CMD_MISSION_START => self.run_mission(p[0].max(0.0) as usize, later),
            // param1 -1: no change of item (there are no jump counters to reset).
            MAV_CMD_DO_SET_MISSION_CURRENT if p[0] == -1.0 => Some(MAV_RESULT_ACCEPTED),
            MAV_CMD_DO_SET_MISSION_CURRENT if p[0] >= 0.0 && p[0].fract() == 0.0 => {
                self.set_current(p[0] as usize, asker, later)
            }
            MAV_CMD_DO_SET_MISSION_CURRENT => Some(MAV_RESULT_DENIED),
            MAV_CMD_DO_PAUSE_CONTINUE => {
                let paused = p[0] == 0.0;
                if !paused {
                    let m = &self.mission;
                    let paused = m.paused && m.started && !m.complete;
                    if !(paused || self.mode_change_pending()) {
                        self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "continue: nothing is paused");
                        return Some(MAV_RESULT_DENIED);
                    }
                    if self.deny_disarmed() {
                        return Some(MAV_RESULT_DENIED);
                    }
                }
                let r = if paused { LoopRequest::Pause } else { LoopRequest::Resume };
                let mode = if paused { FleetMode::Hold } else { self.running };
                self.request(&[r], Followup::Pause { paused, mode }, later);
                None
            }
            MAV_CMD_DO_SET_MODE => self.on_set_mode(asker, command, p[1] as u32),
            MAV_CMD_COMPONENT_ARM_DISARM => {
                let arm = p[0] == 1.0;
                if !arm && p[0] != 0.0 {
                    return Some(MAV_RESULT_DENIED);
                }
                // Already so, with no other arming in flight (that would change it after this).
                let arming_pending = self.pending.iter().any(|p| matches!(p.followup, Followup::Armed(_)));
                if arm == self.armed && !arming_pending {
                    return Some(MAV_RESULT_ACCEPTED);
                }
                self.request(&[LoopRequest::Arm(arm)], Followup::Armed(arm), later);
                None
            }
            MAV_CMD_NAV_RETURN_TO_LAUNCH => self.return_home(later),
            _ => self.identity_command(0, asker, command, p),
        }
    }

    /// True (and the denial announced) while the fleet is disarmed: nothing would move.
    fn deny_disarmed(&mut self) -> bool {
        if self.armed_after_pending() {
            return false;
        }
        self.stats.goals_denied += 1;
        self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "denied: disarmed; arm the fleet first");
        true
    }

    /// Runs the uploaded mission from item `first` (after a home item 0) in AUTO.
    fn run_mission(&mut self, first: usize, later: Answer) -> Option<apm::MavResult> {
        use apm::MavResult::*;
        let driven = usize::from(self.stored.home_item);
        if self.stored.items.len() <= driven {
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "AUTO: no mission uploaded");
            return Some(MAV_RESULT_DENIED);
        }
        if self.deny_disarmed() {
            return Some(MAV_RESULT_DENIED);
        }
        // From item 0: from the item MISSION_SET_CURRENT made current, if any.
        let first = if first <= driven { self.stored.next.take().unwrap_or(first) } else { first };
        let first = first.clamp(driven, self.stored.items.len() - 1);
        let later_addr = answer_addr(&later);
        match self.drive(self.stored.items.clone(), first, StallReplans::default(), None, FleetMode::Auto, later) {
            Ok(_) => None,
            Err(e) => {
                self.deny(&e, later_addr);
                Some(MAV_RESULT_DENIED)
            }
        }
    }

    /// RTL: the leader drives back to its home.
    fn return_home(&mut self, later: Answer) -> Option<apm::MavResult> {
        use apm::MavResult::*;
        let Some(home) = self.home else {
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "RTL: no home yet (no start, no position)");
            return Some(MAV_RESULT_DENIED);
        };
        if self.deny_disarmed() {
            return Some(MAV_RESULT_DENIED);
        }
        let text = format!("RTL: returning to ({:.1}, {:.1})", home.x, home.y);
        let later_addr = answer_addr(&later);
        match self.drive(vec![home], 0, StallReplans::default(), Some(text), FleetMode::Rtl, later) {
            Ok(_) => None,
            Err(e) => {
                self.deny(&e, later_addr);
                Some(MAV_RESULT_DENIED)
            }
        }
    }

    /// DO_SET_MODE or SET_MODE to Rover mode `custom_mode`.
    fn on_set_mode(&mut self, asker: Asker, command: apm::MavCmd, custom_mode: u32) -> Option<apm::MavResult> {
        use apm::MavResult::*;
        let later = Answer::Command(asker, command);
        let Some(mode) = FleetMode::from_custom(custom_mode) else {
            self.statustext(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                &format!("mode {custom_mode} not available: HOLD (4), AUTO (10), RTL (11) or GUIDED (15)"),
            );
            return Some(MAV_RESULT_DENIED);
        };
        // Already in it, with no other change in flight (that would change it after this).
        if mode == self.mode && !(mode == FleetMode::Auto && self.mission.complete) && !self.mode_change_pending() {
            return Some(MAV_RESULT_ACCEPTED);
        }
        match mode {
            // GUIDED with no goal yet holds, as ArduPilot's does.
            FleetMode::Hold | FleetMode::Guided => {
                self.request(&[LoopRequest::Pause], Followup::Pause { paused: true, mode }, later);
                None
            }
            FleetMode::Auto
                if self.running == FleetMode::Auto
                    && self.mission.started
                    && !self.mission.complete
                    && self.stored.next.is_none() =>
            {
                if self.deny_disarmed() {
                    return Some(MAV_RESULT_DENIED);
                }
                self.request(&[LoopRequest::Resume], Followup::Pause { paused: false, mode }, later);
                None
            }
            FleetMode::Auto => self.run_mission(0, later),
            FleetMode::Rtl => self.return_home(later),
        }
    }

    /// The fleet's mode becomes `mode` (announced when it changes).
    fn set_mode(&mut self, mode: FleetMode) {
        if mode != self.mode {
            self.mode = mode;
            tracing::info!(mode = mode.name(), "fleet mode");
        }
        // A position target is tracked only while GUIDED drives it.
        if mode != FleetMode::Guided {
            self.target_planned = None;
            self.target_next = None;
        }
    }

    /// A command to robot system `k` (not the fleet's): what a vehicle's identity answers; a
    /// command the fleet's system takes is refused with a pointer to it; any other is
    /// MAV_RESULT_UNSUPPORTED, as on the fleet's system.
    fn robot_command(&mut self, k: usize, asker: Asker, command: apm::MavCmd, p: [f32; 4]) -> Option<apm::MavResult> {
        use apm::MavCmd::*;
        let fleets = matches!(
            command,
            MAV_CMD_COMPONENT_ARM_DISARM
                | MAV_CMD_DO_SET_MODE
                | MAV_CMD_DO_REPOSITION
                | MAV_CMD_NAV_WAYPOINT
                | MAV_CMD_MISSION_START
                | MAV_CMD_DO_PAUSE_CONTINUE
                | MAV_CMD_NAV_RETURN_TO_LAUNCH
                | MAV_CMD_DO_SET_MISSION_CURRENT
        );
        match self.identity_command(k, asker, command, p) {
            Some(apm::MavResult::MAV_RESULT_UNSUPPORTED) if fleets => {
                let id = self.cfg.robots[self.systems[k].robot].id.clone();
                let t = format!("{id} follows its leader: command the fleet, system {}", self.system_id);
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &t);
                Some(apm::MavResult::MAV_RESULT_DENIED)
            }
            answer => answer,
        }
    }

    /// The commands of a vehicle's identity, for system `k` of `systems`: REQUEST_MESSAGE,
    /// SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES; anything else
    /// is MAV_RESULT_UNSUPPORTED. `Some(result)` is the answer to send; `None`: answered here
    /// (a requested message goes out after its ACK, as the specification orders them).
    fn identity_command(
        &mut self,
        k: usize,
        asker: Asker,
        command: apm::MavCmd,
        p: [f32; 4],
    ) -> Option<apm::MavResult> {
        use apm::MavCmd::*;
        use apm::MavResult::*;
        let system = self.systems.get(k).map_or(self.system_id, |s| s.system_id);
        let ack = |result| messages::command_ack(command, result, asker.system_id, asker.component_id);
        match command {
            MAV_CMD_REQUEST_MESSAGE | MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                let id = if command == MAV_CMD_REQUEST_MESSAGE { p[0] as u32 } else { 148 };
                let Some(msg) = self.requested_message(k, id) else {
                    return Some(if p[0].is_finite() { MAV_RESULT_DENIED } else { MAV_RESULT_FAILED });
                };
                self.send_from(asker.addr, system, asker.ours, ack(MAV_RESULT_ACCEPTED));
                self.send_from(asker.addr, system, asker.ours, msg);
                // Answered: the ACK went out before the message.
                None
            }
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let streams = &mut self.systems.get_mut(k)?.streams;
                match streams.set(p[0] as u32, p[1]) {
                    Ok(_) => Some(MAV_RESULT_ACCEPTED),
                    Err(e) => {
                        self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("SET_MESSAGE_INTERVAL: {e}"));
                        Some(MAV_RESULT_DENIED)
                    }
                }
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval_us = match Stream::of_message(id) {
                    Some(st) => self.systems.get(k)?.streams.interval_us(st),
                    // HEARTBEAT at 1 Hz; anything else is not streamed.
                    None if id == 0 => 1_000_000,
                    None => 0,
                };
                self.send_from(asker.addr, system, asker.ours, ack(MAV_RESULT_ACCEPTED));
                let m = apm::MESSAGE_INTERVAL_DATA { interval_us, message_id: id as u16 };
                self.send_from(asker.addr, system, asker.ours, MavMessage::MESSAGE_INTERVAL(m));
                None
            }
            _ => Some(MAV_RESULT_UNSUPPORTED),
        }
    }

    fn item_position(&self, frame: apm::MavFrame, x: f64, y: f64, int: bool) -> Result<Vec2, String> {
        use apm::MavFrame::*;
        match (frame, int) {
            (MAV_FRAME_LOCAL_NED, true) => {
                // The specification scales local x, y by 1e4; MAVProxy's `wp load` by 1e7.
                // Where only the 1e7 reading lies on the map, it is the one meant.
                let spec = geo::from_local_ned(x / 1e4, y / 1e4);
                let mavproxy = geo::from_local_ned(x / 1e7, y / 1e7);
                let bounds = &self.cfg.map.bounds;
                Ok(if !bounds.contains(spec) && bounds.contains(mavproxy) { mavproxy } else { spec })
            }
            (MAV_FRAME_LOCAL_NED, false) => Ok(geo::from_local_ned(x, y)),
            (
                MAV_FRAME_GLOBAL_INT
                | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                | MAV_FRAME_GLOBAL
                | MAV_FRAME_GLOBAL_RELATIVE_ALT,
                true,
            ) => self.global(x / 1e7, y / 1e7),
            (MAV_FRAME_GLOBAL | MAV_FRAME_GLOBAL_RELATIVE_ALT, false) => self.global(x, y),
            (f, _) => Err(format!("frame {f:?} is not supported")),
        }
    }

    fn on_mission_count(&mut self, from: SocketAddr, sys: u8, comp: u8, count: u16, t: apm::MavMissionType) {
        if !self.mission_type_supported(from, sys, comp, t) {
            return;
        }
        if count == 0 {
            // An empty mission: as MISSION_CLEAR_ALL.
            let asker = Asker { addr: from, system_id: sys, component_id: comp, ours: AUTOPILOT_COMPONENT };
            self.clear_mission(asker, t);
            return;
        }
        if count > MAX_ITEMS {
            self.send(from, mission_ack(apm::MavMissionResult::MAV_MISSION_NO_SPACE, sys, comp));
            self.statustext(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                &format!("mission of {count} items denied: at most {MAX_ITEMS}"),
            );
            return;
        }
        if let Some(up) = &self.upload
            && up.client != from
        {
            // One upload at a time, as ArduPilot: the first is not silently taken over.
            self.send(from, mission_ack(apm::MavMissionResult::MAV_MISSION_DENIED, sys, comp));
            self.statustext(
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                "mission upload denied: another ground station is uploading one",
            );
            return;
        }
        self.upload = Some(Upload::new(from, sys, comp, count));
        self.send(from, request_item(0, sys, comp));
    }

    /// One uploaded item. Item 0 of a global mission is its home, as ArduPilot and MAVProxy's
    /// WPL files have it: kept for the download, never driven, not checked against the map.
    fn on_mission_item(
        &mut self,
        from: SocketAddr,
        seq: u16,
        command: apm::MavCmd,
        global: bool,
        pos: Result<Vec2, String>,
    ) {
        let Some(mut up) = self.upload.take() else {
            // The last item again after its upload completed: its MISSION_ACK was lost.
            if let Some((client, sys, comp, count, at)) = self.uploaded
                && client == from
                && u32::from(seq) + 1 == u32::from(count)
                && at.elapsed() < RETRY_AFTER * u32::from(MAX_RETRIES)
            {
                self.send(from, mission_ack(apm::MavMissionResult::MAV_MISSION_ACCEPTED, sys, comp));
            }
            return;
        };
        if up.client != from {
            self.upload = Some(up);
            return;
        }
        let (sys, comp) = (up.system_id, up.component_id);
        if seq != up.next_seq() {
            // Out of order or a duplicate: ask again for the one we need.
            self.send(from, request_item(up.next_seq(), sys, comp));
            self.upload = Some(up);
            return;
        }
        let fail = |s: &mut Self, result: apm::MavMissionResult, why: String| {
            s.send(from, mission_ack(result, sys, comp));
            s.stats.goals_denied += 1;
            s.announce_denial(
                Some(from),
                &format!("mission item {seq} denied: {why}"),
                &format!("item {seq} denied: {why}"),
            );
        };
        if command != apm::MavCmd::MAV_CMD_NAV_WAYPOINT {
            return fail(
                self,
                apm::MavMissionResult::MAV_MISSION_UNSUPPORTED,
                format!("{command:?} (only NAV_WAYPOINT)"),
            );
        }
        let p = match pos {
            Ok(p) => p,
            Err(why) => return fail(self, apm::MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME, why),
        };
        let home = seq == 0 && global;
        if !home && let Err(e) = check_goals(&self.cfg, &self.geometry, &self.cfg.robots[self.leader], &[p]) {
            return fail(self, apm::MavMissionResult::MAV_MISSION_INVALID, e.to_string());
        }
        up.home_item |= home;
        up.items.push(p);
        up.requested_at = Instant::now();
        up.retries = 0;
        if up.complete() {
            // Planned now, from where the leader is: an unreachable item is refused at upload
            // (MISSION_START plans again from where the leader then is).
            let driven = usize::from(up.home_item);
            if let Ok(start) = self.leader_position() {
                let robot = &self.cfg.robots[self.leader];
                let planned =
                    plan_legs(&self.cfg, &self.geometry, robot, self.planner.as_ref(), start, &up.items[driven..]);
                if let Err(e) = planned {
                    let item = match &e {
                        MissionError::Unreachable { leg, .. } => format!("item {}: ", leg + driven),
                        _ => String::new(),
                    };
                    return fail(self, apm::MavMissionResult::MAV_MISSION_INVALID, format!("{item}{}", e.short()));
                }
            }
            let n = up.items.len();
            // Stored for AUTO and downloads. A goal (GUIDED) or RTL keeps running; an AUTO
            // mission under way is replaced, as ArduPilot's: it goes on with the item of the
            // same number (the last, if the new mission is shorter), at once if it drives,
            // else when AUTO resumes.
            let subgoal = self.reports[self.leader].map_or(0, |r| r.subgoal);
            let m = &self.mission;
            let under_way = self.running == FleetMode::Auto && m.started && !m.complete;
            let current = under_way.then(|| m.current_item(subgoal).min(n - 1).max(usize::from(up.home_item)));
            let drives = self.mode == FleetMode::Auto && !m.paused && self.armed;
            self.stored = StoredMission { items: up.items, home_item: up.home_item, next: None };
            self.uploaded = Some((from, sys, comp, up.count, Instant::now()));
            self.send(from, mission_ack(apm::MavMissionResult::MAV_MISSION_ACCEPTED, sys, comp));
            let text = match current {
                Some(k) if drives => {
                    self.start_mission(k, from, Answer::Nobody);
                    format!("mission of {n} items received: AUTO goes on with item {k}")
                }
                Some(k) => {
                    self.stored.next = Some(k);
                    format!("mission of {n} items received: AUTO resumes with item {k}")
                }
                None => format!("mission of {n} items received; MISSION_START runs it"),
            };
            self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, &text);
        } else {
            self.send(from, request_item(up.next_seq(), sys, comp));
            self.upload = Some(up);
        }
    }

    /// MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT: a running AUTO mission jumps to
    /// item `seq` (`answer` once the loop runs it); otherwise nothing starts ("not in mission
    /// mode, this command must not trigger a switch to mission mode", common.xml): `seq`
    /// becomes the item that AUTO or MISSION_START begins with, and MISSION_CURRENT says so.
    /// The result for a command: `None` when the loop's reply brings it.
    fn set_current(&mut self, seq: usize, asker: Asker, answer: Answer) -> Option<apm::MavResult> {
        let total = self.stored.items.len();
        if seq >= total {
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("mission item {seq} does not exist"));
            return Some(apm::MavResult::MAV_RESULT_DENIED);
        }
        let seq = seq.max(usize::from(self.stored.home_item));
        let m = &self.mission;
        let running = self.running == FleetMode::Auto && m.started && !m.complete && !m.paused;
        if self.mode == FleetMode::Auto && running && self.armed && !self.mode_change_pending() {
            return self.start_mission(seq, asker.addr, answer);
        }
        self.stored.next = Some(seq);
        let current = apm::MISSION_CURRENT_DATA { seq: seq as u16, total: self.stored.total(), ..Default::default() };
        self.send(asker.addr, MavMessage::MISSION_CURRENT(current));
        self.statustext(
            apm::MavSeverity::MAV_SEVERITY_INFO,
            &format!("mission item {seq} is current: AUTO starts there"),
        );
        Some(apm::MavResult::MAV_RESULT_ACCEPTED)
    }

    /// A request that changes the fleet's mode (a mission, a goal, a pause) is in flight.
    fn mode_change_pending(&self) -> bool {
        self.pending.iter().any(|p| matches!(p.followup, Followup::Mission { .. } | Followup::Pause { .. }))
    }

    /// Armed as the fleet will be once the requests in flight are applied.
    fn armed_after_pending(&self) -> bool {
        let armed = self.pending.iter().rev().find_map(|p| match p.followup {
            Followup::Armed(a) => Some(a),
            _ => None,
        });
        armed.unwrap_or(self.armed)
    }

    /// The stored mission in AUTO from item `first`; `answer` once the loop runs it. `None`,
    /// or DENIED (announced to `addr`) when it cannot be planned.
    fn start_mission(&mut self, first: usize, addr: SocketAddr, answer: Answer) -> Option<apm::MavResult> {
        let first = first.max(usize::from(self.stored.home_item));
        let items = self.stored.items.clone();
        match self.drive(items, first, StallReplans::default(), None, FleetMode::Auto, answer) {
            Ok(_) => None,
            Err(e) => {
                self.deny(&e, Some(addr));
                Some(apm::MavResult::MAV_RESULT_DENIED)
            }
        }
    }

    /// The one parameter of a robot's own system, [`ROBOT_PARAM`] (its system id, read-only),
    /// to `to` from `system` and our component `ours`: a ground station that loads every
    /// vehicle's parameters gets a complete list; the fleet's are on the fleet's system.
    fn send_robot_param(&mut self, to: SocketAddr, system: u8, ours: u8) {
        let msg = apm::PARAM_VALUE_DATA {
            param_value: f32::from(system),
            param_count: 1,
            param_index: 0,
            param_id: param_id(ROBOT_PARAM),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        self.send_from(to, system, ours, MavMessage::PARAM_VALUE(msg));
    }

    /// PARAM_VALUE of parameter `index` to `to`, from our component `ours`.
    fn send_param(&mut self, to: SocketAddr, ours: u8, index: usize) {
        if let Some(msg) = self.param_value(index) {
            self.send_from(to, self.system_id, ours, msg);
        }
    }

    /// PARAM_VALUE of parameter `index` to every ground station, from our component `ours`: a
    /// PARAM_SET that was carried out is acknowledged so, so that every station's list stays
    /// current (common.xml, PARAM_SET).
    fn broadcast_param(&mut self, asker: SocketAddr, ours: u8, index: usize) {
        if let Some(msg) = self.param_value(index) {
            self.transport.broadcast(self.system_id, ours, &msg);
            // The asker is answered even if it is not (or no longer) in the client table.
            if !self.transport.is_client(asker) {
                self.send_from(asker, self.system_id, ours, msg);
            }
        }
    }

    /// PARAM_VALUE of parameter `index` as it is in force.
    fn param_value(&self, index: usize) -> Option<MavMessage> {
        let (name, value) = (self.params.name(index)?, self.params.value(index)?);
        Some(MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
            param_value: value as f32,
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: param_id(name),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
        }))
    }

    /// Every changed l-psi slot's point, at its leader's current pose, lies inside the map by
    /// the follower's radius.
    fn slots_fit(&self, change: &params::Change) -> Result<(), String> {
        for &(robot, spec) in &change.slots {
            let (formation_control::automaton::FormationSpec::LPsi(s), Some(f)) =
                (spec, self.cfg.robots[robot].formation)
            else {
                continue;
            };
            let Some(leader) = f.leaders[0].and_then(|l| self.reports[l]).filter(|r| r.valid) else { continue };
            let p = leader.pose.origin() + s.l_d * formation_control::vec2::e(leader.pose.theta + s.psi_d);
            let radius = self.cfg.robots[robot].params.robot.radius;
            let inside = self.cfg.map.bounds.inner_distance(p);
            if inside.is_nan() || inside < radius {
                return Err(format!("F{robot} slot point ({:.1}, {:.1}) off the map", p.x, p.y));
            }
        }
        Ok(())
    }

    /// PARAM_SET: validated against the table with every set still in flight; the PARAM_VALUE
    /// echo comes when the loop uses the new value (the value in force when denied or refused).
    fn on_param_set(&mut self, asker: Asker, name: &str, value: f32) {
        let Some(index) = self.params.index_of(name) else {
            tracing::warn!("PARAM_SET of unknown parameter {name}");
            self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("unknown parameter {name}"));
            return;
        };
        let mut next = self.params_staged.clone();
        match next.set(name, f64::from(value)).and_then(|change| self.slots_fit(&change).map(|()| change)) {
            Ok(change) => {
                let requests: Vec<LoopRequest> = change
                    .params
                    .iter()
                    .map(|&(robot, params)| LoopRequest::SetParams { robot, params })
                    .chain(change.slots.iter().map(|&(robot, spec)| LoopRequest::SetFormation { robot, spec }))
                    .collect();
                let followup = Followup::Param(Box::new(next.clone()));
                if self.request(&requests, followup, Answer::Param(asker, index)) {
                    self.params_staged = next;
                    tracing::info!("parameter {name} = {value} sent to the loop");
                }
            }
            Err(why) => {
                tracing::warn!("PARAM_SET {name} = {value} denied: {why}");
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("{name} denied: {why}"));
                self.send_param(asker.addr, asker.ours, index);
            }
        }
    }

    fn drain_reports(&mut self) {
        while let Ok(r) = self.port.reports.pop() {
            match r {
                LoopReport::Robot(rep) => {
                    if rep.robot == self.leader {
                        self.track_mission(&rep);
                        // The configured mission (not the server's) ended: AUTO holds, as
                        // ArduPilot's does at a mission's end.
                        if rep.mode == Mode::Arrived && self.mode == FleetMode::Auto && !self.mission.started {
                            self.set_mode(FleetMode::Hold);
                        }
                    }
                    if let Some(slot) = self.reports.get_mut(rep.robot) {
                        *slot = Some(rep);
                    }
                }
                LoopReport::Event(LoopEvent::Transition { robot, from, to, fault, .. }) => {
                    let id = self.cfg.robots.get(robot).map_or("?", |r| r.id.as_str()).to_string();
                    let (sev, s) = match (to, fault) {
                        (Mode::Failsafe, Some(f)) => {
                            (apm::MavSeverity::MAV_SEVERITY_WARNING, format!("{id} FAILSAFE: {f}"))
                        }
                        (Mode::Failsafe, None) => {
                            (apm::MavSeverity::MAV_SEVERITY_WARNING, format!("{id} FAILSAFE: stale data, stopping"))
                        }
                        _ => (apm::MavSeverity::MAV_SEVERITY_INFO, format!("{id} {} -> {}", from.name(), to.name())),
                    };
                    self.statustext(sev, &s);
                }
                LoopReport::Event(LoopEvent::Arrived { .. }) => {}
                LoopReport::Event(LoopEvent::Stalled { robot, .. }) => self.on_stall(robot),
            }
        }
    }

    /// A leader made no progress for the stall time: replan the running mission from where it
    /// stands, or stop it in BLOCKED with the reason (after [`crate::planning::MAX_REPLANS`]
    /// replans, or at a stall that finds the fleet where the last replan found it:
    /// [`StallReplans::next`]).
    fn on_stall(&mut self, robot: usize) {
        let id = self.cfg.robots.get(robot).map_or("?", |r| r.id.as_str()).to_string();
        let active = robot == self.leader && self.mission.started && !self.mission.complete;
        let why = if !active {
            Err("no progress, and no mission of the goal server to replan".to_string())
        } else {
            let stall_time = self.cfg.robots[robot].params.nav.stall_ticks as f64 / self.cfg.control.rate_hz;
            self.leader_position()
                .map_err(|e| e.to_string())
                .and_then(|at| {
                    // A robot without a state counts as moved (NaN is never near).
                    let fleet: Vec<Vec2> = (0..self.reports.len())
                        .map(|k| match self.reports[k].filter(|r| r.valid) {
                            _ if k == robot => at,
                            Some(r) => r.pose.origin(),
                            None => Vec2::repeat(f64::NAN),
                        })
                        .collect();
                    self.replans.next(&fleet, robot, stall_time)
                })
                .and_then(|replans| {
                    let n = replans.count();
                    let subgoal = self.reports[robot].map_or(0, |r| r.subgoal);
                    let item = self.mission.current_item(subgoal);
                    let items = self.mission.items.clone();
                    let text = format!("{id} no progress: replanned");
                    self.drive(items, item, replans, Some(text), self.running, Answer::Nobody)
                        .map(|_| n)
                        .map_err(|e| format!("no progress, no path: {e}"))
                })
        };
        match why {
            Ok(n) => {
                tracing::warn!(
                    robot = id,
                    replans = n,
                    "no progress for the stall time: replanning from where it stands"
                );
            }
            Err(reason) => {
                tracing::warn!(robot = id, "BLOCKED: {reason}");
                let block = LoopRequest::Block { robot, reason: Reason::new(&reason) };
                self.request(&[block], Followup::Blocked, Answer::Nobody);
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, &format!("{id} BLOCKED: {reason}"));
            }
        }
    }

    fn track_mission(&mut self, rep: &RobotReport) {
        if !self.mission.started || self.mission.complete {
            return;
        }
        let arrived = rep.mode == Mode::Arrived;
        let total = self.mission.first + self.mission.item_end.len();
        while self.mission.reached < total {
            let k = self.mission.reached - self.mission.first;
            let passed = rep.subgoal > self.mission.item_end[k];
            if !(passed || arrived) {
                break;
            }
            let seq = self.mission.reached as u16;
            self.broadcast(MavMessage::MISSION_ITEM_REACHED(apm::MISSION_ITEM_REACHED_DATA { seq }));
            self.mission.reached += 1;
        }
        if arrived && self.mission.reached >= total {
            self.mission.complete = true;
            // At the end of a mission or a return, ArduPilot holds.
            if matches!(self.mode, FleetMode::Auto | FleetMode::Rtl) {
                self.set_mode(FleetMode::Hold);
            }
            self.statustext(apm::MavSeverity::MAV_SEVERITY_INFO, "mission complete: leader arrived");
        }
    }

    /// Robot `robot`'s report when it is fresh (a dead HAL's last pose is not live telemetry).
    fn fresh_report(&self, robot: usize) -> Option<RobotReport> {
        self.reports.get(robot).copied().flatten().filter(|r| r.valid && r.fresh)
    }

    /// Message `id` of system `k`, as a stream or a MAV_CMD_REQUEST_MESSAGE sends it (None:
    /// not one of ours, or nothing to say yet).
    fn requested_message(&self, k: usize, id: u32) -> Option<MavMessage> {
        let sys = self.systems.get(k)?;
        let t = self.ms();
        let origin = self.cfg.frame.origin();
        match id {
            0 => Some(self.heartbeat_of(k)),
            148 => Some(autopilot::autopilot_version(u64::from(sys.system_id))),
            49 => origin.map(messages::gps_global_origin),
            242 if k == 0 => {
                let (home, o) = (self.home?, origin?);
                Some(autopilot::home_position(geo::to_local_ned(home), geo::to_global(home, o), o))
            }
            1 => Some(autopilot::sys_status(self.fresh_report(sys.robot).is_some(), 0)),
            30 => self.fresh_report(sys.robot).map(|r| autopilot::attitude(t, &r.pose, r.twist)),
            32 => self.fresh_report(sys.robot).map(|r| messages::local_position_ned(t, &r.pose, r.twist)),
            33 => {
                let (r, o) = (self.fresh_report(sys.robot)?, origin?);
                let (sin, cos) = r.pose.theta.sin_cos();
                let (vn, ve) = geo::to_local_ned(Vec2::new(r.twist.v * cos, r.twist.v * sin));
                let (lat, lon) = geo::to_global(r.pose.origin(), o);
                let (_, _, yaw) = formation_hal::mavlink::frames::enu_to_ned(0.0, 0.0, r.pose.theta);
                Some(MavMessage::GLOBAL_POSITION_INT(apm::GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: t,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: (o.alt * 1000.0).round() as i32,
                    relative_alt: 0,
                    vx: (vn * 100.0).round() as i16,
                    vy: (ve * 100.0).round() as i16,
                    vz: 0,
                    hdg: ((yaw.to_degrees().rem_euclid(360.0) * 100.0) as u16).min(35999),
                }))
            }
            _ => None,
        }
    }

    /// System `k`'s HEARTBEAT: the fleet's mode for the leader's system, FOLLOW for the
    /// others; CRITICAL while a robot of it is in FAILSAFE or BLOCKED or its state is stale.
    fn heartbeat_of(&self, k: usize) -> MavMessage {
        let trouble =
            |r: &Option<RobotReport>| r.is_some_and(|r| !r.fresh || matches!(r.mode, Mode::Failsafe | Mode::Blocked));
        let (mode, bad) = if k == 0 {
            (self.mode.custom_mode(), self.reports.iter().any(trouble))
        } else {
            let robot = self.systems.get(k).map_or(0, |s| s.robot);
            (formation_hal::mavlink::messages::rover_mode::FOLLOW, self.reports.get(robot).is_some_and(trouble))
        };
        let status = if bad {
            apm::MavState::MAV_STATE_CRITICAL
        } else if self.armed {
            apm::MavState::MAV_STATE_ACTIVE
        } else {
            apm::MavState::MAV_STATE_STANDBY
        };
        autopilot::heartbeat(mode, self.armed, status)
    }

    fn periodic(&mut self) {
        let now = Instant::now();
        if let Some((goal, from)) = self.target_next
            && self.target_planned.is_none_or(|(_, at)| now.duration_since(at) >= REPLAN_INTERVAL)
        {
            self.target_next = None;
            self.drive_target(goal, from);
        }
        if self.home.is_none() {
            self.home = self.fresh_report(self.leader).map(|r| r.pose.origin());
        }
        if self.last_heartbeat.is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1)) {
            self.last_heartbeat = Some(now);
            // The fleet's first: a ground station takes the first vehicle it hears as its target.
            for k in 0..self.systems.len() {
                let hb = self.heartbeat_of(k);
                self.transport.broadcast(self.systems[k].system_id, AUTOPILOT_COMPONENT, &hb);
            }
            let mut companion = messages::companion_heartbeat();
            if let (MavMessage::HEARTBEAT(h), MavMessage::HEARTBEAT(fleet)) = (&mut companion, self.heartbeat_of(0)) {
                h.system_status = fleet.system_status;
            }
            self.transport.broadcast(self.system_id, COMPANION_COMPONENT, &companion);
        }
        if now.duration_since(self.last_telemetry) >= Duration::from_millis(10) {
            self.last_telemetry = now;
            for k in 0..self.systems.len() {
                for stream in autopilot::STREAMS {
                    if !self.systems[k].streams.due(stream, now) {
                        continue;
                    }
                    if let Some(msg) = self.requested_message(k, stream.message_id()) {
                        self.transport.broadcast(self.systems[k].system_id, AUTOPILOT_COMPONENT, &msg);
                    }
                }
            }
        }
        if now.duration_since(self.last_current) >= Duration::from_secs(1) && !self.stored.items.is_empty() {
            self.last_current = now;
            let subgoal = self.reports[self.leader].map_or(0, |r| r.subgoal);
            let auto = self.running == FleetMode::Auto && self.mission.started;
            let seq = match self.stored.next {
                Some(next) => next,
                None if auto => self.mission.current_item(subgoal),
                None => 0,
            };
            let state = if !auto {
                apm::MissionState::MISSION_STATE_NOT_STARTED
            } else if self.mission.complete {
                apm::MissionState::MISSION_STATE_COMPLETE
            } else if self.mission.paused {
                apm::MissionState::MISSION_STATE_PAUSED
            } else if self.mission.started {
                apm::MissionState::MISSION_STATE_ACTIVE
            } else {
                apm::MissionState::MISSION_STATE_NOT_STARTED
            };
            let cur = apm::MISSION_CURRENT_DATA {
                seq: seq as u16,
                total: self.stored.total(),
                mission_state: state,
                ..Default::default()
            };
            self.broadcast(MavMessage::MISSION_CURRENT(cur));
        }
        // Re-request a missing mission item; give up after a few tries.
        if let Some(up) = self.upload.as_mut()
            && up.requested_at.elapsed() >= RETRY_AFTER
        {
            if up.retries >= MAX_RETRIES {
                let (client, sys, comp) = (up.client, up.system_id, up.component_id);
                self.upload = None;
                self.send(client, mission_ack(apm::MavMissionResult::MAV_MISSION_OPERATION_CANCELLED, sys, comp));
                self.statustext(apm::MavSeverity::MAV_SEVERITY_WARNING, "mission upload timed out");
            } else {
                up.retries += 1;
                up.requested_at = Instant::now();
                let (client, seq, sys, comp) = (up.client, up.next_seq(), up.system_id, up.component_id);
                self.send(client, request_item(seq, sys, comp));
            }
        }
    }
}

/// The parameter a robot's own system has: its system id (ArduPilot's name for it).
const ROBOT_PARAM: &str = "SYSID_THISMAV";

/// A COMMAND_INT position in this frame is taken: MAV_FRAME_LOCAL_NED, or a global frame with
/// or without the `_INT` suffix.
fn position_frame_supported(frame: apm::MavFrame) -> bool {
    use apm::MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_LOCAL_NED
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
    )
}

/// The address of whoever an answer goes to.
fn answer_addr(a: &Answer) -> Option<SocketAddr> {
    match a {
        Answer::Nobody => None,
        Answer::Command(a, _) | Answer::Mission(a) | Answer::Current(a, _) | Answer::Param(a, _) => Some(a.addr),
    }
}

/// The target system of a command, parameter, mission or mode message (None: not one).
fn command_target(m: &MavMessage) -> Option<u8> {
    match m {
        MavMessage::COMMAND_LONG(d) => Some(d.target_system),
        MavMessage::COMMAND_INT(d) => Some(d.target_system),
        MavMessage::PARAM_SET(d) => Some(d.target_system),
        MavMessage::PARAM_REQUEST_LIST(d) => Some(d.target_system),
        MavMessage::PARAM_REQUEST_READ(d) => Some(d.target_system),
        MavMessage::MISSION_COUNT(d) => Some(d.target_system),
        MavMessage::MISSION_REQUEST_LIST(d) => Some(d.target_system),
        MavMessage::SET_MODE(d) => Some(d.target_system),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => Some(d.target_system),
        _ => None,
    }
}

/// True for the global frames (positions in latitude and longitude).
fn is_global(frame: apm::MavFrame) -> bool {
    use apm::MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_GLOBAL | MAV_FRAME_GLOBAL_RELATIVE_ALT | MAV_FRAME_GLOBAL_INT | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

fn mission_ack(result: apm::MavMissionResult, sys: u8, comp: u8) -> MavMessage {
    typed_mission_ack(result, apm::MavMissionType::MAV_MISSION_TYPE_MISSION, sys, comp)
}

fn typed_mission_ack(result: apm::MavMissionResult, t: apm::MavMissionType, sys: u8, comp: u8) -> MavMessage {
    MavMessage::MISSION_ACK(apm::MISSION_ACK_DATA {
        target_system: sys,
        target_component: comp,
        mavtype: result,
        mission_type: t,
        ..Default::default()
    })
}

fn request_item(seq: u16, sys: u8, comp: u8) -> MavMessage {
    MavMessage::MISSION_REQUEST_INT(apm::MISSION_REQUEST_INT_DATA {
        seq,
        target_system: sys,
        target_component: comp,
        ..Default::default()
    })
}
