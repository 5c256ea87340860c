//! The ArduPilot Rover subset of MAVLink that Formation speaks: constants and message builders,
//! shared by the backend and the simulated rover so both ends agree on every field. Every
//! bitflag field is set explicitly (the dialect's defaults are not zero: `base_mode` defaults
//! to SAFETY_ARMED, `type_mask` to X_IGNORE).

use formation_control::kinematics::{Pose, Twist};
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// ArduPilot Rover `custom_mode` numbers.
pub mod rover_mode {
    /// MANUAL.
    pub const MANUAL: u32 = 0;
    /// HOLD: stops and stays.
    pub const HOLD: u32 = 4;
    /// FOLLOW: follows another vehicle.
    pub const FOLLOW: u32 = 6;
    /// AUTO (missions).
    pub const AUTO: u32 = 10;
    /// RTL: returns to its home.
    pub const RTL: u32 = 11;
    /// GUIDED: follows set-points from a companion computer or GCS.
    pub const GUIDED: u32 = 15;

    /// Name of a mode number, for logs.
    pub fn name(mode: u32) -> &'static str {
        match mode {
            MANUAL => "MANUAL",
            HOLD => "HOLD",
            AUTO => "AUTO",
            GUIDED => "GUIDED",
            FOLLOW => "FOLLOW",
            RTL => "RTL",
            _ => "other",
        }
    }
}

/// Message ids the backend asks streams of.
pub mod msg_id {
    /// ATTITUDE.
    pub const ATTITUDE: u32 = 30;
    /// LOCAL_POSITION_NED.
    pub const LOCAL_POSITION_NED: u32 = 32;
    /// EKF_STATUS_REPORT.
    pub const EKF_STATUS_REPORT: u32 = 193;
    /// GLOBAL_POSITION_INT.
    pub const GLOBAL_POSITION_INT: u32 = 33;
    /// GPS_GLOBAL_ORIGIN: the EKF origin (asked with MAV_CMD_REQUEST_MESSAGE).
    pub const GPS_GLOBAL_ORIGIN: u32 = 49;
}

/// `type_mask` of SET_POSITION_TARGET_LOCAL_NED for "forward velocity and yaw rate": ignore
/// position (0x7), acceleration (0x1C0) and yaw (0x400); use vx, vy, vz and yaw_rate.
pub const VELOCITY_YAW_RATE_MASK: u16 = 0x5C7;
/// The acceleration bits of that mask: a set-point must ignore all three.
pub const ACCEL_IGNORE_BITS: u16 = 0x1C0;
/// The position bits of that mask.
pub const POSITION_IGNORE_BITS: u16 = 0x7;
/// `type_mask` of SET_ATTITUDE_TARGET for "yaw rate and throttle": ignore roll rate (1),
/// pitch rate (2) and attitude (128).
pub const YAW_RATE_THRUST_MASK: u8 = 0x83;
/// EKF_STATUS_REPORT flags: horizontal absolute position good.
pub const EKF_POS_HORIZ_ABS: u16 = 0x10;
/// EKF_STATUS_REPORT flags: constant position mode (no position yet).
pub const EKF_CONST_POS_MODE: u16 = 0x80;
/// Our component id: MAV_COMP_ID_ONBOARD_COMPUTER.
pub const ONBOARD_COMPUTER_COMPONENT: u8 = 191;
/// ARM_DISARM param2 magic that skips the pre-arm checks.
pub const FORCE_ARM_MAGIC: f32 = 21196.0;

/// True when EKF flags say the position estimate is usable: absolute horizontal position good
/// and not in constant-position mode.
pub fn ekf_ready(flags: u16) -> bool {
    flags & EKF_POS_HORIZ_ABS != 0 && flags & EKF_CONST_POS_MODE == 0
}

/// The companion computer's 1 Hz HEARTBEAT.
pub fn companion_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: apm::MavModeFlag::empty(),
        system_status: apm::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A rover's HEARTBEAT in `mode`, armed or not.
pub fn rover_heartbeat(mode: u32, armed: bool) -> MavMessage {
    let mut base_mode = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    if mode == rover_mode::GUIDED {
        base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: mode,
        mavtype: apm::MavType::MAV_TYPE_GROUND_ROVER,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status: if armed { apm::MavState::MAV_STATE_ACTIVE } else { apm::MavState::MAV_STATE_STANDBY },
        mavlink_version: 3,
    })
}

/// The EKF origin as GPS_GLOBAL_ORIGIN carries it (degE7, degE7, mm).
pub fn gps_global_origin(origin: formation_config::GeoPoint) -> MavMessage {
    MavMessage::GPS_GLOBAL_ORIGIN(apm::GPS_GLOBAL_ORIGIN_DATA {
        latitude: (origin.lat * 1e7).round() as i32,
        longitude: (origin.lon * 1e7).round() as i32,
        altitude: (origin.alt * 1e3).round() as i32,
        time_usec: 0,
    })
}

/// The point GPS_GLOBAL_ORIGIN describes, or `None` for values outside the Earth.
pub fn geo_from_origin(o: &apm::GPS_GLOBAL_ORIGIN_DATA) -> Option<formation_config::GeoPoint> {
    let (lat, lon) = (f64::from(o.latitude) * 1e-7, f64::from(o.longitude) * 1e-7);
    (lat.abs() <= 90.0 && lon.abs() <= 180.0).then_some(formation_config::GeoPoint {
        lat,
        lon,
        alt: f64::from(o.altitude) * 1e-3,
    })
}

/// MAV_CMD_REQUEST_MESSAGE parameters for message `id`.
pub fn request_message_params(id: u32) -> [f32; 7] {
    [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// A COMMAND_LONG to `system`/`component`.
pub fn command_long(system: u8, component: u8, command: apm::MavCmd, params: [f32; 7], confirmation: u8) -> MavMessage {
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
        command,
        target_system: system,
        target_component: component,
        confirmation,
    })
}

/// Parameters of MAV_CMD_DO_SET_MODE to a custom (ArduPilot) mode.
pub fn set_mode_params(mode: u32) -> [f32; 7] {
    [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// Parameters of MAV_CMD_COMPONENT_ARM_DISARM.
pub fn arm_params(arm: bool) -> [f32; 7] {
    [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// Parameters of MAV_CMD_SET_MESSAGE_INTERVAL: message `id` every `interval_us` (-1 disables).
pub fn message_interval_params(id: u32, interval_us: f32) -> [f32; 7] {
    [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]
}

/// The SET_MODE message (deprecated in MAVLink but what ArduPilot handles without a
/// COMMAND_ACK round trip; no COMMAND_ACK that our dialect can decode comes back: ArduPilot
/// acknowledges it with command id 11, which is not a MAV_CMD; the heartbeat confirms it).
#[allow(deprecated)]
pub fn set_mode(system: u8, mode: u32) -> MavMessage {
    MavMessage::SET_MODE(apm::SET_MODE_DATA {
        custom_mode: mode,
        target_system: system,
        base_mode: apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    })
}

/// SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED with mask 0x5C7: forward velocity
/// `twist.v` and NED yaw rate `-twist.omega`. A non-finite twist gives zero velocity.
/// (MAVLink deprecates BODY_NED for BODY_FRD; ArduPilot Rover documents and handles BODY_NED.)
#[allow(deprecated)]
pub fn velocity_target(system: u8, component: u8, time_boot_ms: u32, twist: Twist) -> MavMessage {
    let t = if twist.is_finite() { twist } else { Twist::ZERO };
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        vx: t.v as f32,
        yaw_rate: super::frames::yaw_rate_enu_to_ned(t.omega) as f32,
        type_mask: apm::PositionTargetTypemask::from_bits_retain(VELOCITY_YAW_RATE_MASK),
        target_system: system,
        target_component: component,
        coordinate_frame: apm::MavFrame::MAV_FRAME_BODY_NED,
        ..Default::default()
    })
}

/// SET_ATTITUDE_TARGET with body yaw rate `-twist.omega` (FRD, clockwise positive) and
/// throttle `twist.v / full_throttle_speed` clamped to [-1, 1]: ArduPilot Rover's speed for a
/// throttle of 1 is its default speed, WP_SPEED. A non-finite twist, or a speed that is not
/// positive, gives zero throttle.
pub fn rate_thrust_target(
    system: u8,
    component: u8,
    time_boot_ms: u32,
    twist: Twist,
    full_throttle_speed: f64,
) -> MavMessage {
    let t = if twist.is_finite() { twist } else { Twist::ZERO };
    let thrust = if full_throttle_speed > 0.0 { (t.v / full_throttle_speed).clamp(-1.0, 1.0) } else { 0.0 };
    MavMessage::SET_ATTITUDE_TARGET(apm::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: [1.0, 0.0, 0.0, 0.0],
        body_yaw_rate: super::frames::yaw_rate_enu_to_ned(t.omega) as f32,
        thrust: thrust as f32,
        target_system: system,
        target_component: component,
        type_mask: apm::AttitudeTargetTypemask::from_bits_retain(YAW_RATE_THRUST_MASK),
        ..Default::default()
    })
}

/// A COMMAND_ACK of `command` with `result`, addressed to the requester.
pub fn command_ack(command: apm::MavCmd, result: apm::MavResult, to_system: u8, to_component: u8) -> MavMessage {
    MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
        command,
        result,
        target_system: to_system,
        target_component: to_component,
        ..Default::default()
    })
}

/// LOCAL_POSITION_NED of a robot at `pose` moving with `twist` (map ENU in, NED out, z = 0).
pub fn local_position_ned(time_boot_ms: u32, pose: &Pose, twist: Twist) -> MavMessage {
    let (n, e, _) = super::frames::enu_to_ned(pose.x, pose.y, pose.theta);
    let (sin, cos) = pose.theta.sin_cos();
    let (vn, ve) = super::frames::enu_velocity_to_ned(twist.v * cos, twist.v * sin);
    MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x: n as f32,
        y: e as f32,
        z: 0.0,
        vx: vn as f32,
        vy: ve as f32,
        vz: 0.0,
    })
}

/// A STATUSTEXT (truncated to 50 bytes).
pub fn status_text(severity: apm::MavSeverity, text: &str) -> MavMessage {
    MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA { severity, text: text.into(), ..Default::default() })
}

#[cfg(test)]
#[allow(deprecated)] // MAV_FRAME_BODY_NED is what ArduPilot Rover uses.
mod tests {
    use super::*;

    #[test]
    fn set_points_carry_explicit_masks_and_frames() {
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) = velocity_target(2, 1, 5, Twist::new(0.3, 0.5)) else {
            panic!("wrong message")
        };
        assert_eq!(p.type_mask.bits(), 0x5C7);
        assert_eq!(p.coordinate_frame, apm::MavFrame::MAV_FRAME_BODY_NED);
        assert_eq!((p.vx, p.vy, p.vz, p.yaw_rate), (0.3, 0.0, 0.0, -0.5));
        assert_eq!((p.target_system, p.target_component), (2, 1));
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) = velocity_target(2, 1, 5, Twist::new(f64::NAN, 0.5)) else {
            panic!("wrong message")
        };
        assert_eq!((p.vx, p.yaw_rate), (0.0, 0.0));
        let MavMessage::SET_ATTITUDE_TARGET(a) = rate_thrust_target(2, 1, 5, Twist::new(2.0, -0.25), 0.7) else {
            panic!("wrong message")
        };
        assert_eq!((a.thrust, a.body_yaw_rate, a.type_mask.bits()), (1.0, 0.25, 0x83));
        let MavMessage::HEARTBEAT(h) = companion_heartbeat() else { panic!("wrong message") };
        assert!(h.base_mode.is_empty(), "never claims to be armed");
        let MavMessage::HEARTBEAT(h) = rover_heartbeat(rover_mode::HOLD, false) else { panic!("wrong message") };
        assert_eq!(h.base_mode.bits(), 1);
    }

    #[test]
    fn ekf_readiness() {
        assert!(ekf_ready(0x33F));
        assert!(!ekf_ready(0x0F));
        assert!(!ekf_ready(0x91));
    }
}
