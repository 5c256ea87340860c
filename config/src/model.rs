//! The validated configuration: typed values in SI units, every reference resolved to an index.

use crate::map::Map;
use formation_control::automaton::FormationSpec;
use formation_control::kinematics::Pose;
use formation_control::params::{AutomatonKind, Params};
use formation_control::vec2::Vec2;
pub use formation_control::vehicle::VehicleModel;
use std::path::PathBuf;

/// A robot's role in the fleet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Navigates the mission's sub-goals.
    Leader,
    /// Keeps a formation slot relative to one or two leaders.
    Follower,
}

impl Role {
    /// Lower-case name as in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Role::Leader => "leader",
            Role::Follower => "follower",
        }
    }
}

/// A follower's formation: which robots it follows and its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationConfig {
    /// Indices (into [`Config::robots`]) of leader 1 and, for l-l, leader 2.
    pub leaders: [Option<usize>; 2],
    /// The slot.
    pub spec: FormationSpec,
}

/// Which MAVLink message carries velocity set-points to the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandMessage {
    /// SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_BODY_NED, forward velocity and yaw rate (mask 0x5C7).
    PositionTarget,
    /// SET_ATTITUDE_TARGET with yaw rate and throttle.
    AttitudeTarget,
}

/// Set-point rate of a serial link (a telemetry radio), Hz: with it and
/// [`SERIAL_TELEMETRY_RATE_HZ`] a 57600-baud radio carries 8 rovers at 74 % of its capacity
/// (README, "Link budget").
pub const SERIAL_COMMAND_RATE_HZ: f64 = 3.0;
/// Telemetry rate of a serial link, Hz (see [`SERIAL_COMMAND_RATE_HZ`]).
pub const SERIAL_TELEMETRY_RATE_HZ: f64 = 3.0;
/// Set-point rate of a network link (UDP, TCP), Hz.
pub const NETWORK_COMMAND_RATE_HZ: f64 = 10.0;
/// Telemetry rate of a network link, Hz (ArduPilot's cap on most links).
pub const NETWORK_TELEMETRY_RATE_HZ: f64 = 25.0;
/// An unchanged set-point is repeated this often, s: a third of ArduPilot Rover's hard-coded
/// 3 s GUIDED timeout.
pub const DEFAULT_KEEP_ALIVE_S: f64 = 1.0;
/// The longest keep-alive accepted, s: half of ArduPilot Rover's 3 s GUIDED timeout, so that one
/// lost set-point never stops a rover.
pub const MAX_KEEP_ALIVE_S: f64 = 1.5;

/// The MAVLink link of one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct MavlinkHalConfig {
    /// Connection URL (`udpin:`, `udpout:`, `tcpout:`, `tcpin:`, `serial:PORT:BAUD`).
    pub url: String,
    /// The autopilot's system id.
    pub system_id: u8,
    /// The autopilot's component id (1 for the autopilot).
    pub component_id: u8,
    /// Arm the vehicle once its EKF is ready.
    pub arm: bool,
    /// Switch the vehicle to GUIDED once its EKF is ready.
    pub set_guided: bool,
    /// Set-point message.
    pub command: CommandMessage,
    /// Send HOLD on stop, besides zero velocity.
    pub hold_on_stop: bool,
    /// New set-points go out at most this often, Hz (on change; the newest wins; a stop is
    /// never delayed).
    pub command_rate_hz: f64,
    /// An unchanged set-point is repeated this often while driving, s.
    pub keep_alive: f64,
    /// Requested rate of LOCAL_POSITION_NED and ATTITUDE, Hz (ArduPilot caps it, often at 25).
    pub telemetry_rate_hz: f64,
    /// The first measured pose may be this far from `start`, m.
    pub start_tolerance: f64,
    /// ... and its heading this far from the start heading, rad.
    pub start_heading_tolerance: f64,
    /// Read the vehicle's steering kind and limits (PARAM_REQUEST_READ) before arming it, and
    /// refuse a vehicle that steers like a car.
    pub vehicle_check: bool,
}

impl MavlinkHalConfig {
    /// A link to autopilot `system_id` (component 1) at `url` with the defaults: arm, GUIDED,
    /// velocity set-points, HOLD on stop, the rates of the link's kind, 1 s keep-alive, start
    /// within 1 m and 0.5 rad.
    pub fn new(url: impl Into<String>, system_id: u8) -> Self {
        let url = url.into();
        let serial = url.starts_with("serial:");
        Self {
            url,
            system_id,
            component_id: 1,
            arm: true,
            set_guided: true,
            command: CommandMessage::PositionTarget,
            hold_on_stop: true,
            command_rate_hz: if serial { SERIAL_COMMAND_RATE_HZ } else { NETWORK_COMMAND_RATE_HZ },
            keep_alive: DEFAULT_KEEP_ALIVE_S,
            telemetry_rate_hz: if serial { SERIAL_TELEMETRY_RATE_HZ } else { NETWORK_TELEMETRY_RATE_HZ },
            start_tolerance: 1.0,
            start_heading_tolerance: 0.5,
            vehicle_check: true,
        }
    }
}

/// The hardware behind a robot.
#[derive(Debug, Clone, PartialEq)]
pub enum HalConfig {
    /// The built-in simulated rover.
    Sim,
    /// An ArduPilot-Rover-style autopilot over MAVLink.
    Mavlink(MavlinkHalConfig),
}

/// One robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// Unique id.
    pub id: String,
    /// Leader or follower.
    pub role: Role,
    /// Starting pose, map frame: the simulator's initial state (required for simulated robots);
    /// for a MAVLink robot, optional, and checked against its first measured pose.
    pub start: Option<Pose>,
    /// Body, limits, gains and thresholds of this robot.
    pub params: Params,
    /// The formation of a follower; `None` for leaders.
    pub formation: Option<FormationConfig>,
    /// Its backend.
    pub hal: HalConfig,
}

/// A point on the WGS84 ellipsoid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    /// Latitude, degrees north.
    pub lat: f64,
    /// Longitude, degrees east.
    pub lon: f64,
    /// Altitude above the ellipsoid (as MAVLink's GPS altitudes), m.
    pub alt: f64,
}

/// How MAVLink vehicles' positions are put into the map frame (x east, y north).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MapFrame {
    /// Neither `[map] origin` nor `frame = "local"`: only simulated robots, whose poses are map
    /// poses.
    Unspecified,
    /// `[map] origin`: the map is the east-north plane at this point; each vehicle's position is
    /// placed on it from its own EKF origin (GPS_GLOBAL_ORIGIN) by geodesy.
    Geodetic(GeoPoint),
    /// `[map] frame = "local"`: one shared local frame (motion capture, no GPS); every vehicle's
    /// EKF origin is taken to be the map origin. The optional origin geo-references global goals.
    Local(Option<GeoPoint>),
}

impl MapFrame {
    /// The geodetic origin of the map, if one is configured.
    pub fn origin(&self) -> Option<GeoPoint> {
        match *self {
            MapFrame::Geodetic(o) => Some(o),
            MapFrame::Local(o) => o,
            MapFrame::Unspecified => None,
        }
    }

    /// The name used in messages: `geodetic`, `local` or `unspecified`.
    pub fn name(&self) -> &'static str {
        match self {
            MapFrame::Geodetic(_) => "geodetic",
            MapFrame::Local(_) => "local",
            MapFrame::Unspecified => "unspecified",
        }
    }
}

/// The largest PM QoS CPU latency the kernel takes (`PM_QOS_CPU_LATENCY_DEFAULT_VALUE`), us:
/// the bound of [`RealtimeConfig::cpu_dma_latency_us`].
pub const MAX_CPU_DMA_LATENCY_US: u32 = 2_000_000_000;

/// Real-time options of the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority (1 to 99), or `None` for the default scheduler.
    pub fifo_priority: Option<u8>,
    /// `mlockall` the process.
    pub lock_memory: bool,
    /// Pin the loop to this CPU.
    pub cpu: Option<usize>,
    /// Stop sleeping this long before each deadline and spin to it, s (0: sleep all the way).
    /// A spinning core never idles, so it wakes on time and with warm caches, at the price of
    /// the CPU time spun; a spin of a whole period never sleeps. `formationd hal` paces its
    /// bridge the same way.
    pub spin: f64,
    /// Hold a PM QoS CPU latency request of this many microseconds (`/dev/cpu_dma_latency`)
    /// while the loop runs: idle CPUs stay in states they leave within that time (0: they poll
    /// and never halt), so the loop wakes sooner and with its caches kept, at the price of
    /// power. `None`: no request.
    pub cpu_dma_latency_us: Option<u32>,
}

/// How the states and commands of a fleet travel over iceoryx2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChannelLayout {
    /// One state and one command service per robot (`formation/<fleet>/robot/<id>/...`):
    /// robots can be served by different HAL processes. Two IPC operations per robot and tick.
    #[default]
    PerRobot,
    /// One state and one command service for the whole fleet (`formation/<fleet>/states`,
    /// `.../commands`), each sample an array of every robot in configuration order: one HAL
    /// process serves every robot. Two IPC operations per tick, for large fleets.
    Fleet,
}

impl ChannelLayout {
    /// The name used in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Self::PerRobot => "per-robot",
            Self::Fleet => "fleet",
        }
    }
}

/// What starts a control tick's computation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LoopSync {
    /// The tick computes at its deadline with the newest states; the HAL publishes a quarter
    /// period earlier, so states are about a quarter period old.
    #[default]
    Clock,
    /// The HAL publishes at the tick's deadline; the loop wakes half the sync window earlier
    /// and polls (spinning) until every robot's new state is in, at most for the window, then
    /// computes: the command follows the state within microseconds, at the price of a CPU
    /// spinning for up to the window each tick.
    State,
}

impl LoopSync {
    /// The name used in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clock => "clock",
            Self::State => "state",
        }
    }
}

/// Loop-wide control settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlConfig {
    /// Control rate, Hz (1 to 2000).
    pub rate_hz: f64,
    /// Sliding or naive automaton.
    pub automaton: AutomatonKind,
    /// Channel layout of states and commands.
    pub channel_layout: ChannelLayout,
    /// What starts a tick's computation.
    pub sync: LoopSync,
    /// With [`LoopSync::State`]: longest wait for the states in one tick, s.
    pub sync_window: f64,
    /// Range of the obstacle sensor, m.
    pub sensing_range: f64,
    /// The HAL stops a robot that got no command for this long, s.
    pub command_timeout: f64,
    /// Real-time options.
    pub realtime: RealtimeConfig,
}

impl ControlConfig {
    /// Control period, s.
    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// How far ahead of the control loop's deadlines the HAL publishes, s: a quarter period
    /// with [`LoopSync::Clock`]; with [`LoopSync::State`] the loop is the one ahead, by half
    /// the sync window, so the HAL has no lead of its own.
    pub fn hal_lead(&self) -> f64 {
        match self.sync {
            LoopSync::Clock => self.period() / 4.0,
            LoopSync::State => 0.0,
        }
    }
}

/// The mission: goals for the leader(s).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionConfig {
    /// Goals (sub-goals if `plan` is false), m.
    pub goals: Vec<Vec2>,
    /// Plan sub-goals with the roadmap planner from the leader's start to each goal (the default;
    /// `plan = false` drives the goals on straight legs, the automaton alone avoiding obstacles).
    pub plan: bool,
}

/// Observing the fleet from outside (`[observe]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ObserveConfig {
    /// Serve the live view (the Foxglove WebSocket protocol) on this address (`None`: off).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// The MAVLink goal server.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalServerConfig {
    /// Endpoint URL.
    pub url: String,
    /// The fleet's system id (its leader's; follower k of the configuration order is system
    /// `system_id + k` while that stays at most 255).
    pub system_id: u8,
    /// The system id the MAVLink HAL speaks to the vehicles with (a ground-control id, as
    /// ArduPilot expects of whoever commands it).
    pub hal_system_id: u8,
    /// The fleet starts disarmed (every robot held) until a ground station arms it.
    pub start_disarmed: bool,
    /// MAVLink 2 signing key file (32 bytes, or 64 hex digits), if signing is on.
    pub signing_key_file: Option<PathBuf>,
}

impl GoalServerConfig {
    /// The default fleet system id: 1, as an ArduPilot vehicle's (ground stations use 245 to
    /// 255).
    pub const DEFAULT_SYSTEM_ID: u8 = 1;
    /// The default system id of the MAVLink HAL towards the vehicles.
    pub const DEFAULT_HAL_SYSTEM_ID: u8 = 245;
}

/// Settings of the simulated backend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Integration step, s (no coarser than the control period).
    pub step: f64,
    /// Seed of every random draw.
    pub seed: u64,
    /// Standard deviation of position noise, m.
    pub pose_noise: f64,
    /// Standard deviation of heading noise, rad.
    pub heading_noise: f64,
    /// Delay of the state measurements, s.
    pub state_delay: f64,
    /// Probability that a state update is dropped.
    pub drop_probability: f64,
}

/// Settings of a scenario run.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioConfig {
    /// Name for reports.
    pub name: String,
    /// The run stops here if the goal was not reached, s.
    pub time_limit: f64,
}

/// A validated configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Where it came from.
    pub source: String,
    /// Fleet name (part of the channel names).
    pub fleet_name: String,
    /// Robots; indices are used everywhere else.
    pub robots: Vec<RobotConfig>,
    /// Loop settings.
    pub control: ControlConfig,
    /// The site.
    pub map: Map,
    /// How vehicle positions are put on the map.
    pub frame: MapFrame,
    /// The mission.
    pub mission: MissionConfig,
    /// The goal server.
    pub goal_server: GoalServerConfig,
    /// Observing the fleet from outside.
    pub observe: ObserveConfig,
    /// The simulated backend.
    pub sim: SimConfig,
    /// The scenario run.
    pub scenario: ScenarioConfig,
}

impl Config {
    /// Robot indices with every leader before its followers.
    pub fn control_order(&self) -> Vec<usize> {
        let n = self.robots.len();
        let mut done = vec![false; n];
        let mut order = Vec::with_capacity(n);
        while order.len() < n {
            let before = order.len();
            for (i, r) in self.robots.iter().enumerate() {
                let ready = r.formation.is_none_or(|f| f.leaders.iter().flatten().all(|&l| done[l]));
                if !done[i] && ready {
                    done[i] = true;
                    order.push(i);
                }
            }
            // Validation rejects cycles, so this never stalls; guard anyway.
            if order.len() == before {
                order.extend((0..n).filter(|&i| !done[i]));
                break;
            }
        }
        order
    }

    /// Index of the robot with `id`.
    pub fn robot_index(&self, id: &str) -> Option<usize> {
        self.robots.iter().position(|r| r.id == id)
    }

    /// Index of the first leader.
    pub fn first_leader(&self) -> Option<usize> {
        self.robots.iter().position(|r| r.role == Role::Leader)
    }
}

impl Config {
    /// The control crate's view of every robot (params and role), in robot order.
    pub fn robot_setups(&self) -> Vec<formation_control::fleet::RobotSetup> {
        use formation_control::fleet::{RobotRole, RobotSetup};
        self.robots
            .iter()
            .map(|r| RobotSetup {
                params: r.params,
                role: match r.formation {
                    None => RobotRole::Leader,
                    Some(f) => RobotRole::Follower { spec: f.spec, leaders: f.leaders },
                },
            })
            .collect()
    }
}
