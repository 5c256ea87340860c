//! One simulated ArduPilot Rover: modes, arming, EKF readiness, requested streams, GUIDED
//! set-points with their timeout. No I/O: messages in, messages out, time as numbers.

use super::plant::Plant;
use super::{SimRoverOptions, Steering};
use formation_config::GeoPoint;
use formation_control::kinematics::{Pose, Twist};
use formation_hal::clock::secs_to_ns;
use formation_hal::geo::ardupilot_offset;
use formation_hal::mavlink::frames;
use formation_hal::mavlink::messages::{self, ACCEL_IGNORE_BITS, POSITION_IGNORE_BITS, msg_id, rover_mode};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// ArduPilot Rover's default speed when WP_SPEED is 0, m/s.
const DEFAULT_WP_SPEED: f64 = 2.0;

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
    streams: [Stream; 4],
    next_heartbeat_ns: u64,
    last_text: Option<(String, u64)>,
    /// GPS_GLOBAL_ORIGIN was sent once the EKF got its position (ArduPilot's set_home).
    origin_announced: bool,
    /// Receive time of every set-point taken, and whether it asked to move.
    setpoints: Vec<(u64, bool)>,
}

/// How a rover's set-points arrived: what a link budget is checked with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetPointStats {
    /// Set-points taken (in GUIDED, armed).
    pub count: usize,
    /// The most taken in any one second (windows starting at each set-point).
    pub max_per_second: usize,
    /// The longest time without a set-point after one that asked to move, s.
    pub longest_gap_while_moving: f64,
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
            streams: [
                stream(msg_id::LOCAL_POSITION_NED),
                stream(msg_id::ATTITUDE),
                stream(msg_id::EKF_STATUS_REPORT),
                stream(msg_id::GLOBAL_POSITION_INT),
            ],
            next_heartbeat_ns: now,
            last_text: None,
            origin_announced: false,
            setpoints: Vec::new(),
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

    /// True pose in the rover's local frame (x east, y north of its EKF origin).
    pub fn pose(&self) -> Pose {
        self.plant.pose()
    }

    /// True position on the Earth (by ArduPilot's rule about the EKF origin).
    pub fn position(&self) -> GeoPoint {
        let p = self.plant.pose();
        ardupilot_offset(self.o.ekf_origin, p.y, p.x)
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

    fn text(&mut self, now: u64, severity: apm::MavSeverity, text: &str, out: &mut Vec<MavMessage>) {
        if let Some((last, at)) = &self.last_text
            && last == text
            && now.saturating_sub(*at) < TEXT_REPEAT_NS
        {
            return;
        }
        self.last_text = Some((text.to_string(), now));
        out.push(messages::status_text(severity, text));
    }

    fn global_position(&self, ms: u32) -> MavMessage {
        let p = self.position();
        let pose = self.plant.pose();
        let v = self.plant.twist().v;
        let (vn, ve) = frames::enu_velocity_to_ned(v * pose.theta.cos(), v * pose.theta.sin());
        let (_, _, yaw) = frames::enu_to_ned(pose.x, pose.y, pose.theta);
        MavMessage::GLOBAL_POSITION_INT(apm::GLOBAL_POSITION_INT_DATA {
            time_boot_ms: ms,
            lat: (p.lat * 1e7).round() as i32,
            lon: (p.lon * 1e7).round() as i32,
            alt: (p.alt * 1e3).round() as i32,
            relative_alt: 0,
            vx: (vn * 100.0).round() as i16,
            vy: (ve * 100.0).round() as i16,
            vz: 0,
            hdg: (yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000,
        })
    }

    /// MAV_CMD_REQUEST_MESSAGE: ACCEPTED for the messages it knows, sent at once if it has
    /// them (GPS_GLOBAL_ORIGIN only once the EKF has its position, as ArduPilot).
    fn request_message(&mut self, now: u64, id: f32, out: &mut Vec<MavMessage>) -> apm::MavResult {
        let ms = self.time_boot_ms(now);
        match id as u32 {
            msg_id::GPS_GLOBAL_ORIGIN if id == msg_id::GPS_GLOBAL_ORIGIN as f32 => {
                if self.ekf_ready(now) {
                    out.push(messages::gps_global_origin(self.o.ekf_origin));
                }
                apm::MavResult::MAV_RESULT_ACCEPTED
            }
            msg_id::GLOBAL_POSITION_INT if id == msg_id::GLOBAL_POSITION_INT as f32 => {
                if self.ekf_ready(now) {
                    out.push(self.global_position(ms));
                }
                apm::MavResult::MAV_RESULT_ACCEPTED
            }
            _ => apm::MavResult::MAV_RESULT_UNSUPPORTED,
        }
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
            apm::MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                // The ACK first, then the message (ArduPilot's order).
                let mut reply = Vec::new();
                let result = self.request_message(now, c.param1, &mut reply);
                out.push(messages::command_ack(c.command, result, from.system_id as u8, from.component_id));
                out.append(&mut reply);
                return;
            }
            _ => apm::MavResult::MAV_RESULT_UNSUPPORTED,
        };
        out.push(messages::command_ack(c.command, result, from.system_id as u8, from.component_id));
    }

    fn guided(&self) -> bool {
        self.mode == rover_mode::GUIDED && self.armed
    }

    /// How the set-points taken so far arrived.
    pub fn setpoint_stats(&self) -> SetPointStats {
        let t = &self.setpoints;
        let mut max_per_second = 0;
        let mut end = 0;
        for (i, &(start, _)) in t.iter().enumerate() {
            while end < t.len() && t[end].0 < start + 1_000_000_000 {
                end += 1;
            }
            max_per_second = max_per_second.max(end - i);
        }
        let longest = t.windows(2).filter(|w| w[0].1).map(|w| w[1].0 - w[0].0).max().unwrap_or(0);
        SetPointStats { count: t.len(), max_per_second, longest_gap_while_moving: longest as f64 * 1e-9 }
    }

    /// The value of parameter `name`, as ArduPilot would answer it.
    fn param(&self, name: &str) -> Option<(f32, apm::MavParamType)> {
        let int = apm::MavParamType::MAV_PARAM_TYPE_INT16;
        let real = apm::MavParamType::MAV_PARAM_TYPE_REAL32;
        match name {
            "ATC_STR_RAT_MAX" => Some((self.o.steer_rate_max_deg as f32, real)),
            "WP_SPEED" => Some((self.o.wp_speed as f32, real)),
            _ => {
                let n: u32 = name.strip_prefix("SERVO")?.strip_suffix("_FUNCTION")?.parse().ok()?;
                // A small board: 16 outputs.
                let f = match (self.o.steering, n) {
                    (_, 17..) | (_, 0) => return None,
                    (Steering::Skid, 1) => 73,
                    (Steering::Skid, 3) => 74,
                    (Steering::Car { .. }, 1) => 26,
                    (Steering::Car { .. }, 3) => 70,
                    _ => 0,
                };
                Some((f as f32, int))
            }
        }
    }

    fn param_request(&self, r: &apm::PARAM_REQUEST_READ_DATA, out: &mut Vec<MavMessage>) {
        if !addressed(r.target_system, r.target_component, &self.o) {
            return;
        }
        let Ok(name) = r.param_id.to_str() else { return };
        // ArduPilot answers nothing for a name it does not have.
        let Some((value, kind)) = self.param(name) else { return };
        out.push(MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
            param_value: value,
            param_count: 18,
            param_index: u16::MAX,
            param_id: name.into(),
            param_type: kind,
        }));
    }

    /// `target` as the rover's own controllers allow it: speed capped at WP_SPEED, turn rate
    /// at ATC_STR_RAT_MAX, and a car's turn at its radius.
    fn limited(&self, target: Twist) -> Twist {
        let mut t = target;
        if self.o.wp_speed > 0.0 {
            t.v = t.v.clamp(-self.o.wp_speed, self.o.wp_speed);
        }
        let mut max_turn =
            if self.o.steer_rate_max_deg > 0.0 { self.o.steer_rate_max_deg.to_radians() } else { f64::INFINITY };
        if let Steering::Car { min_turn_radius } = self.o.steering {
            max_turn = max_turn.min(t.v.abs() / min_turn_radius);
        }
        t.omega = t.omega.clamp(-max_turn, max_turn);
        t
    }

    fn accept_target(&mut self, now: u64, target: Twist) {
        self.setpoints.push((now, target.v.abs() > 1e-3 || target.omega.abs() > 1e-3));
        let target = if target.is_finite() { target } else { Twist::ZERO };
        self.target = self.limited(target);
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
        // ArduPilot Rover: a throttle of 1 is the default speed, WP_SPEED.
        let full_throttle = if self.o.wp_speed > 0.0 { self.o.wp_speed } else { DEFAULT_WP_SPEED };
        let v = thrust * full_throttle;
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
            MavMessage::PARAM_REQUEST_READ(r) => self.param_request(r, out),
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
            // ArduPilot Rover's words (mode_guided.cpp), sent only if the rover was asked to move.
            if self.target != Twist::ZERO {
                let text = format!("target not received last {}secs, stopping", self.o.guided_timeout_s.round());
                self.text(now, apm::MavSeverity::MAV_SEVERITY_WARNING, &text, out);
            }
            self.stop_target();
        }
        self.plant.step(self.target, dt);

        if now >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now + secs_to_ns(1.0 / self.o.heartbeat_hz);
            out.push(messages::rover_heartbeat(self.mode, self.armed));
        }
        let ready = self.ekf_ready(now);
        let ms = self.time_boot_ms(now);
        if ready && !self.origin_announced {
            // ArduPilot sets its home and EKF origin at the first fix and says so.
            self.origin_announced = true;
            out.push(messages::gps_global_origin(self.o.ekf_origin));
        }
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
                msg_id::GLOBAL_POSITION_INT if ready => out.push(self.global_position(ms)),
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
