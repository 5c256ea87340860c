//! One simulated ArduPilot Rover: modes, arming, EKF readiness, requested streams, GUIDED
//! set-points with their timeout. No I/O: messages in, messages out, time as numbers.

use super::SimRoverOptions;
use super::plant::Plant;
use formation_control::kinematics::{Pose, Twist};
use formation_hal::clock::secs_to_ns;
use formation_hal::mavlink::frames;
use formation_hal::mavlink::messages::{self, ACCEL_IGNORE_BITS, POSITION_IGNORE_BITS, msg_id, rover_mode};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// EKF flags before the position is known: attitude good, constant-position mode.
const EKF_FLAGS_INIT: u16 = 0x0081;
/// EKF flags once ready: attitude, velocities, positions (relative, absolute, predicted).
const EKF_FLAGS_READY: u16 = 0x033F;
/// The same STATUSTEXT is not repeated within this, ns.
const TEXT_REPEAT_NS: u64 = 1_000_000_000;

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval_ns: Option<u64>,
    next_ns: u64,
}

/// One simulated rover.
#[derive(Debug, Clone)]
pub struct SimVehicle {
    o: SimRoverOptions,
    boot_ns: u64,
    mode: u32,
    armed: bool,
    plant: Plant,
    target: Twist,
    target_until_ns: Option<u64>,
    streams: [Stream; 3],
    next_heartbeat_ns: u64,
    last_text: Option<(&'static str, u64)>,
}

fn addressed(system: u8, component: u8, o: &SimRoverOptions) -> bool {
    (system == 0 || system == o.system_id) && (component == 0 || component == o.component_id)
}

impl SimVehicle {
    /// A rover that boots at `now` at its start pose, disarmed, in its initial mode.
    pub fn new(o: SimRoverOptions, now: u64) -> Self {
        let stream = |id| Stream { id, interval_ns: None, next_ns: now };
        Self {
            boot_ns: now,
            mode: o.initial_mode,
            armed: false,
            plant: Plant::new(o.params, o.start),
            target: Twist::ZERO,
            target_until_ns: None,
            streams: [stream(msg_id::LOCAL_POSITION_NED), stream(msg_id::ATTITUDE), stream(msg_id::EKF_STATUS_REPORT)],
            next_heartbeat_ns: now,
            last_text: None,
            o,
        }
    }

    /// Its system id.
    pub fn system_id(&self) -> u8 {
        self.o.system_id
    }

    /// Its component id.
    pub fn component_id(&self) -> u8 {
        self.o.component_id
    }

    /// True pose (map frame).
    pub fn pose(&self) -> Pose {
        self.plant.pose()
    }

    /// Applied velocity.
    pub fn twist(&self) -> Twist {
        self.plant.twist()
    }

    /// Current custom mode.
    pub fn mode(&self) -> u32 {
        self.mode
    }

    /// Armed or not.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The GUIDED speed and turn-rate target now in force (zero outside GUIDED).
    pub fn target(&self) -> Twist {
        self.target
    }

    /// True once the simulated EKF has a position.
    pub fn ekf_ready(&self, now: u64) -> bool {
        now.saturating_sub(self.boot_ns) >= secs_to_ns(self.o.ekf_ready_after_s)
    }

    fn time_boot_ms(&self, now: u64) -> u32 {
        (now.saturating_sub(self.boot_ns) / 1_000_000) as u32
    }

    fn text(&mut self, now: u64, severity: apm::MavSeverity, text: &'static str, out: &mut Vec<MavMessage>) {
        if let Some((last, at)) = self.last_text
            && last == text
            && now.saturating_sub(at) < TEXT_REPEAT_NS
        {
            return;
        }
        self.last_text = Some((text, now));
        out.push(messages::status_text(severity, text));
    }

    fn stop_target(&mut self) {
        self.target = Twist::ZERO;
        self.target_until_ns = None;
    }

    fn set_mode(&mut self, now: u64, mode: u32, out: &mut Vec<MavMessage>) -> apm::MavResult {
        match mode {
            rover_mode::MANUAL | rover_mode::HOLD => {}
            rover_mode::GUIDED if !self.ekf_ready(now) => {
                self.text(
                    now,
                    apm::MavSeverity::MAV_SEVERITY_WARNING,
                    "Mode change to GUIDED failed: requires position",
                    out,
                );
                return apm::MavResult::MAV_RESULT_FAILED;
            }
            rover_mode::GUIDED => {}
            _ => {
                self.text(now, apm::MavSeverity::MAV_SEVERITY_WARNING, "Mode not supported by the simulator", out);
                return apm::MavResult::MAV_RESULT_UNSUPPORTED;
            }
        }
        if mode != self.mode {
            tracing::debug!(system_id = self.o.system_id, mode = rover_mode::name(mode), "sim rover mode change");
        }
        self.mode = mode;
        self.stop_target();
        apm::MavResult::MAV_RESULT_ACCEPTED
    }

    fn arm(&mut self, now: u64, arm: bool, force: bool, out: &mut Vec<MavMessage>) -> apm::MavResult {
        if !arm {
            self.armed = false;
            self.stop_target();
            return apm::MavResult::MAV_RESULT_ACCEPTED;
        }
        if !self.armed && !force && !self.ekf_ready(now) {
            self.text(now, apm::MavSeverity::MAV_SEVERITY_CRITICAL, "PreArm: EKF not ready", out);
            return apm::MavResult::MAV_RESULT_FAILED;
        }
        self.armed = true;
        apm::MavResult::MAV_RESULT_ACCEPTED
    }

    fn set_interval(&mut self, id: f32, interval_us: f32) -> apm::MavResult {
        let Some(stream) = self.streams.iter_mut().find(|s| s.id as f32 == id) else {
            return apm::MavResult::MAV_RESULT_UNSUPPORTED;
        };
        let min_ns = secs_to_ns(1.0 / self.o.rate_cap_hz);
        if interval_us == -1.0 || interval_us == 0.0 {
            // -1 disables; 0 is "default rate", which is off in this simulator.
            stream.interval_ns = None;
        } else if interval_us > 0.0 && interval_us.is_finite() {
            stream.interval_ns = Some(secs_to_ns(f64::from(interval_us) * 1e-6).max(min_ns));
        } else {
            return apm::MavResult::MAV_RESULT_DENIED;
        }
        apm::MavResult::MAV_RESULT_ACCEPTED
    }

    fn command_long(&mut self, now: u64, from: &MavHeader, c: &apm::COMMAND_LONG_DATA, out: &mut Vec<MavMessage>) {
        if !addressed(c.target_system, c.target_component, &self.o) {
            return;
        }
        let result = match c.command {
            apm::MavCmd::MAV_CMD_DO_SET_MODE => {
                if (c.param1 as u32) & 1 == 0 {
                    apm::MavResult::MAV_RESULT_DENIED
                } else if c.param2.is_finite() && c.param2 >= 0.0 {
                    self.set_mode(now, c.param2 as u32, out)
                } else {
                    apm::MavResult::MAV_RESULT_DENIED
                }
            }
            apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 == 1.0 {
                    self.arm(now, true, c.param2 == messages::FORCE_ARM_MAGIC, out)
                } else if c.param1 == 0.0 {
                    self.arm(now, false, false, out)
                } else {
                    apm::MavResult::MAV_RESULT_UNSUPPORTED
                }
            }
            apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(c.param1, c.param2),
            _ => apm::MavResult::MAV_RESULT_UNSUPPORTED,
        };
        out.push(messages::command_ack(c.command, result, from.system_id as u8, from.component_id));
    }

    fn guided(&self) -> bool {
        self.mode == rover_mode::GUIDED && self.armed
    }

    fn accept_target(&mut self, now: u64, target: Twist) {
        self.target = if target.is_finite() { target } else { Twist::ZERO };
        self.target_until_ns = Some(now + secs_to_ns(self.o.guided_timeout_s));
    }

    #[allow(deprecated)] // MAV_FRAME_BODY_NED and friends: what ArduPilot Rover accepts.
    fn position_target(&mut self, now: u64, p: &apm::SET_POSITION_TARGET_LOCAL_NED_DATA, out: &mut Vec<MavMessage>) {
        if !addressed(p.target_system, p.target_component, &self.o) || !self.guided() {
            return; // Set-points are silently ignored outside GUIDED.
        }
        let mask = p.type_mask.bits();
        if mask & ACCEL_IGNORE_BITS != ACCEL_IGNORE_BITS {
            self.text(now, apm::MavSeverity::MAV_SEVERITY_WARNING, "Guided: acceleration targets not supported", out);
            return;
        }
        if mask & POSITION_IGNORE_BITS != POSITION_IGNORE_BITS {
            self.text(
                now,
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                "Guided: position targets not supported by sim",
                out,
            );
            return;
        }
        let vel_used = mask & apm::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE.bits() == 0;
        let rate_used = mask & apm::PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE.bits() == 0;
        let theta = self.plant.pose().theta;
        let v = if !vel_used {
            0.0
        } else {
            match p.coordinate_frame {
                apm::MavFrame::MAV_FRAME_BODY_NED | apm::MavFrame::MAV_FRAME_BODY_OFFSET_NED => f64::from(p.vx),
                apm::MavFrame::MAV_FRAME_LOCAL_NED | apm::MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => {
                    frames::twist_from_ned(theta, f64::from(p.vx), f64::from(p.vy), 0.0).v
                }
                _ => {
                    self.text(now, apm::MavSeverity::MAV_SEVERITY_WARNING, "Guided: unsupported frame", out);
                    return;
                }
            }
        };
        let omega = if rate_used { frames::yaw_rate_ned_to_enu(f64::from(p.yaw_rate)) } else { 0.0 };
        self.accept_target(now, Twist::new(v, omega));
    }

    fn attitude_target(&mut self, now: u64, a: &apm::SET_ATTITUDE_TARGET_DATA, out: &mut Vec<MavMessage>) {
        if !addressed(a.target_system, a.target_component, &self.o) || !self.guided() {
            return;
        }
        let mask = a.type_mask;
        if mask.contains(apm::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
            return; // ArduPilot Rover needs the throttle.
        }
        let rate_used = !mask.contains(apm::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE);
        if !rate_used {
            self.text(
                now,
                apm::MavSeverity::MAV_SEVERITY_WARNING,
                "Guided: attitude targets not supported by sim",
                out,
            );
            return;
        }
        let thrust = f64::from(a.thrust).clamp(-1.0, 1.0);
        let v = thrust * self.o.cruise_speed;
        self.accept_target(now, Twist::new(v, frames::yaw_rate_ned_to_enu(f64::from(a.body_yaw_rate))));
    }

    /// Handles one message received at `now`, pushing replies onto `out`.
    #[allow(deprecated)] // SET_MODE: deprecated in MAVLink, handled by ArduPilot.
    pub fn handle(&mut self, now: u64, from: &MavHeader, message: &MavMessage, out: &mut Vec<MavMessage>) {
        match message {
            MavMessage::COMMAND_LONG(c) => self.command_long(now, from, c, out),
            // ArduPilot acknowledges SET_MODE with command id 11, which no MAV_CMD carries: no ACK.
            MavMessage::SET_MODE(m)
                if m.target_system == self.o.system_id
                    && m.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) =>
            {
                self.set_mode(now, m.custom_mode, out);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => self.position_target(now, p, out),
            MavMessage::SET_ATTITUDE_TARGET(a) => self.attitude_target(now, a, out),
            _ => {}
        }
    }

    /// Advances the rover by `dt` (ending at `now`) and pushes the due heartbeat and telemetry.
    pub fn step(&mut self, now: u64, dt: f64, out: &mut Vec<MavMessage>) {
        if !self.guided() {
            self.stop_target();
        }
        if self.target_until_ns.is_some_and(|t| now >= t) {
            tracing::debug!(system_id = self.o.system_id, "sim rover: GUIDED set-point timed out, stopping");
            self.stop_target();
        }
        self.plant.step(self.target, dt);

        if now >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now + secs_to_ns(1.0 / self.o.heartbeat_hz);
            out.push(messages::rover_heartbeat(self.mode, self.armed));
        }
        let ready = self.ekf_ready(now);
        let ms = self.time_boot_ms(now);
        let pose = self.plant.pose();
        let twist = self.plant.twist();
        for i in 0..self.streams.len() {
            let s = &mut self.streams[i];
            let Some(interval) = s.interval_ns else { continue };
            if now < s.next_ns {
                continue;
            }
            s.next_ns = if now - s.next_ns > interval { now + interval } else { s.next_ns + interval };
            match s.id {
                msg_id::LOCAL_POSITION_NED if ready => out.push(messages::local_position_ned(ms, &pose, twist)),
                msg_id::ATTITUDE => {
                    let (_, _, yaw) = frames::enu_to_ned(pose.x, pose.y, pose.theta);
                    out.push(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                        time_boot_ms: ms,
                        yaw: yaw as f32,
                        yawspeed: frames::yaw_rate_enu_to_ned(twist.omega) as f32,
                        ..Default::default()
                    }));
                }
                msg_id::EKF_STATUS_REPORT => {
                    let flags = if ready { EKF_FLAGS_READY } else { EKF_FLAGS_INIT };
                    out.push(MavMessage::EKF_STATUS_REPORT(apm::EKF_STATUS_REPORT_DATA {
                        flags: apm::EkfStatusFlags::from_bits_retain(flags),
                        velocity_variance: 0.05,
                        pos_horiz_variance: 0.05,
                        pos_vert_variance: 0.05,
                        compass_variance: 0.05,
                        ..Default::default()
                    }));
                }
                _ => {}
            }
        }
    }
}
