//! The fleet as ground stations know a vehicle: an ArduPilot-Rover-like autopilot on
//! component 1 (HEARTBEAT with MAV_TYPE_GROUND_ROVER, Rover's mode numbers, the armed flag),
//! AUTOPILOT_VERSION, SYS_STATUS, ATTITUDE, HOME_POSITION and GPS_GLOBAL_ORIGIN, and the
//! message streams a ground station may re-rate with SET_MESSAGE_INTERVAL.
//!
//! Modes map onto the fleet: HOLD holds the leader (followers keep formation), AUTO runs the
//! uploaded mission, GUIDED drives goals, RTL drives the leader back to its home; the
//! followers report FOLLOW. Arming allows motion; a disarmed fleet brakes every robot to a stop
//! and holds it there.

use formation_config::GeoPoint;
use formation_control::kinematics::{Pose, Twist};
use formation_hal::mavlink::frames::enu_to_ned;
use formation_hal::mavlink::messages::rover_mode;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use std::time::{Duration, Instant};

/// MAV_COMP_ID_AUTOPILOT1: the fleet's autopilot, as every ground station addresses it.
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// The fleet's mode, in ArduPilot Rover's numbers on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FleetMode {
    /// The leader holds where it is.
    Hold,
    /// The uploaded mission runs.
    Auto,
    /// Goals (DO_REPOSITION, position targets) are driven.
    Guided,
    /// The leader drives back to its home.
    Rtl,
}

impl FleetMode {
    /// The HEARTBEAT's custom_mode.
    pub fn custom_mode(self) -> u32 {
        match self {
            FleetMode::Hold => rover_mode::HOLD,
            FleetMode::Auto => rover_mode::AUTO,
            FleetMode::Guided => rover_mode::GUIDED,
            FleetMode::Rtl => rover_mode::RTL,
        }
    }

    /// The mode of a custom_mode number (None: a Rover mode the fleet does not have).
    pub fn from_custom(mode: u32) -> Option<Self> {
        match mode {
            rover_mode::HOLD => Some(FleetMode::Hold),
            rover_mode::AUTO => Some(FleetMode::Auto),
            rover_mode::GUIDED => Some(FleetMode::Guided),
            rover_mode::RTL => Some(FleetMode::Rtl),
            _ => None,
        }
    }

    /// The mode's name, as ground stations show it.
    pub fn name(self) -> &'static str {
        rover_mode::name(self.custom_mode())
    }
}

/// A component-1 HEARTBEAT of a ground rover in `custom_mode`, armed or not, with `status`.
pub fn heartbeat(custom_mode: u32, armed: bool, status: apm::MavState) -> MavMessage {
    let mut base_mode = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    match custom_mode {
        rover_mode::GUIDED | rover_mode::FOLLOW => base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED,
        rover_mode::AUTO | rover_mode::RTL => base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED,
        _ => {}
    }
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode,
        mavtype: apm::MavType::MAV_TYPE_GROUND_ROVER,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status: status,
        mavlink_version: 3,
    })
}

/// AUTOPILOT_VERSION: what this autopilot speaks, and formationd's version; `uid` tells the
/// fleet's systems apart.
pub fn autopilot_version(uid: u64) -> MavMessage {
    use apm::MavProtocolCapability as C;
    let capabilities = C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | C::MAV_PROTOCOL_CAPABILITY_MAVLINK2;
    let v = |s: &str| s.parse::<u32>().unwrap_or(0);
    // major.minor.patch, release type FIRMWARE_VERSION_TYPE_OFFICIAL (255).
    let version = (v(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (v(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (v(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | 255;
    MavMessage::AUTOPILOT_VERSION(apm::AUTOPILOT_VERSION_DATA {
        capabilities,
        uid,
        flight_sw_version: version,
        ..Default::default()
    })
}

/// SYS_STATUS: the sensors a rover's ground station looks at (position, heading), present and
/// enabled, healthy while the robot's state is fresh.
pub fn sys_status(healthy: bool, dropped_per_10k: u16) -> MavMessage {
    use apm::MavSysStatusSensor as S;
    let sensors = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S::MAV_SYS_STATUS_AHRS;
    MavMessage::SYS_STATUS(apm::SYS_STATUS_DATA {
        onboard_control_sensors_present: sensors,
        onboard_control_sensors_enabled: sensors,
        onboard_control_sensors_health: if healthy { sensors } else { S::empty() },
        // Unknown battery: UINT16_MAX voltage, -1 current and remaining.
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        drop_rate_comm: dropped_per_10k,
        ..Default::default()
    })
}

/// ATTITUDE of a ground robot: level, its heading and yaw rate in NED.
pub fn attitude(time_boot_ms: u32, pose: &Pose, twist: Twist) -> MavMessage {
    let (_, _, yaw) = enu_to_ned(0.0, 0.0, pose.theta);
    MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
        time_boot_ms,
        yaw: yaw as f32,
        // Counter-clockwise positive (ENU) is clockwise negative (NED).
        yawspeed: -twist.omega as f32,
        ..Default::default()
    })
}

/// HOME_POSITION at `ned` (LOCAL_NED north and east of the map origin, m), `global` (latitude
/// and longitude, degrees), with the map origin `origin`.
pub fn home_position(ned: (f64, f64), global: (f64, f64), origin: GeoPoint) -> MavMessage {
    MavMessage::HOME_POSITION(apm::HOME_POSITION_DATA {
        latitude: (global.0 * 1e7).round() as i32,
        longitude: (global.1 * 1e7).round() as i32,
        altitude: (origin.alt * 1000.0).round() as i32,
        // NED, relative to the local origin: x north, y east.
        x: ned.0 as f32,
        y: ned.1 as f32,
        z: 0.0,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    })
}

/// The periodic messages of one MAVLink system of the fleet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// SYS_STATUS.
    SysStatus,
    /// ATTITUDE.
    Attitude,
    /// LOCAL_POSITION_NED.
    LocalPosition,
    /// GLOBAL_POSITION_INT (with a map origin).
    GlobalPosition,
    /// HOME_POSITION (with a map origin).
    Home,
}

/// Every stream, in the order of [`Streams`]' table.
pub const STREAMS: [Stream; 5] =
    [Stream::SysStatus, Stream::Attitude, Stream::LocalPosition, Stream::GlobalPosition, Stream::Home];

impl Stream {
    /// The stream of a MAVLink message id.
    pub fn of_message(id: u32) -> Option<Self> {
        STREAMS.iter().copied().find(|s| s.message_id() == id)
    }

    /// The MAVLink message id.
    pub fn message_id(self) -> u32 {
        match self {
            Stream::SysStatus => 1,
            Stream::Attitude => 30,
            Stream::LocalPosition => 32,
            Stream::GlobalPosition => 33,
            Stream::Home => 242,
        }
    }

    /// The default interval.
    pub fn default_interval(self) -> Duration {
        match self {
            Stream::SysStatus | Stream::Home => Duration::from_secs(1),
            Stream::Attitude | Stream::LocalPosition | Stream::GlobalPosition => Duration::from_millis(100),
        }
    }
}

/// Fastest rate a ground station may ask of a stream: 50 Hz.
pub const MIN_INTERVAL: Duration = Duration::from_millis(20);

/// The intervals of one system's streams (SET_MESSAGE_INTERVAL) and when each was last sent.
#[derive(Debug, Clone)]
pub struct Streams {
    interval: [Option<Duration>; STREAMS.len()],
    last: [Option<Instant>; STREAMS.len()],
}

impl Default for Streams {
    fn default() -> Self {
        Self { interval: STREAMS.map(|s| Some(s.default_interval())), last: [None; STREAMS.len()] }
    }
}

/// Why a SET_MESSAGE_INTERVAL was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntervalError {
    /// Not one of this system's streams.
    #[error("message {0} is not a stream of this system")]
    NotAStream(u32),
    /// Faster than [`MIN_INTERVAL`] or not a number.
    #[error("interval {0} us: use -1 (off), 0 (default) or at least 20000 us")]
    Interval(f32),
}

impl Streams {
    fn index(s: Stream) -> usize {
        STREAMS.iter().position(|&x| x == s).unwrap_or(0)
    }

    /// SET_MESSAGE_INTERVAL: `interval_us` -1 stops the stream, 0 restores the default, else
    /// the interval (at least [`MIN_INTERVAL`]).
    pub fn set(&mut self, message_id: u32, interval_us: f32) -> Result<Stream, IntervalError> {
        let s = Stream::of_message(message_id).ok_or(IntervalError::NotAStream(message_id))?;
        let interval = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            Some(s.default_interval())
        } else if interval_us.is_finite() && f64::from(interval_us) >= MIN_INTERVAL.as_micros() as f64 {
            Some(Duration::from_micros(interval_us as u64))
        } else {
            return Err(IntervalError::Interval(interval_us));
        };
        self.interval[Self::index(s)] = interval;
        Ok(s)
    }

    /// The interval of `s` in microseconds as MESSAGE_INTERVAL reports it (-1: off).
    pub fn interval_us(&self, s: Stream) -> i32 {
        self.interval[Self::index(s)].map_or(-1, |d| d.as_micros().min(i32::MAX as u128) as i32)
    }

    /// True when `s` is due at `now` (and marks it sent).
    pub fn due(&mut self, s: Stream, now: Instant) -> bool {
        let k = Self::index(s);
        let Some(interval) = self.interval[k] else { return false };
        if self.last[k].is_some_and(|t| now.duration_since(t) < interval) {
            return false;
        }
        self.last[k] = Some(now);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_and_others_are_refused() {
        for m in [FleetMode::Hold, FleetMode::Auto, FleetMode::Guided, FleetMode::Rtl] {
            assert_eq!(FleetMode::from_custom(m.custom_mode()), Some(m));
        }
        assert_eq!(FleetMode::from_custom(rover_mode::MANUAL), None);
        assert_eq!(FleetMode::Auto.name(), "AUTO");
    }

    #[test]
    fn message_intervals() {
        let mut s = Streams::default();
        let t0 = Instant::now();
        assert!(s.due(Stream::Attitude, t0));
        assert!(!s.due(Stream::Attitude, t0 + Duration::from_millis(50)));
        assert!(s.due(Stream::Attitude, t0 + Duration::from_millis(100)));
        assert_eq!(s.set(30, 50_000.0), Ok(Stream::Attitude));
        assert_eq!(s.interval_us(Stream::Attitude), 50_000);
        assert_eq!(s.set(30, 1000.0), Err(IntervalError::Interval(1000.0)));
        assert!(matches!(s.set(30, f32::NAN), Err(IntervalError::Interval(_))));
        assert_eq!(s.set(31, 1e6), Err(IntervalError::NotAStream(31)));
        assert_eq!(s.set(30, -1.0), Ok(Stream::Attitude));
        assert_eq!(s.interval_us(Stream::Attitude), -1);
        assert!(!s.due(Stream::Attitude, t0 + Duration::from_secs(10)));
        assert_eq!(s.set(30, 0.0), Ok(Stream::Attitude));
        assert_eq!(s.interval_us(Stream::Attitude), 100_000);
    }
}
