//! One vehicle as the link thread sees it: a state machine without I/O, fed with received
//! messages and ticks, producing the messages to send, the state samples and the health.
//!
//! Per session (from the first heartbeat after a link loss): request the streams (and again
//! when one does not show up), wait for the EKF, then (per configuration) switch to GUIDED and
//! arm, each with COMMAND_ACK, retries and a back-off after a refusal. Set-points go out only in
//! GUIDED. Mode and arming are automated once per session: if someone else changes the mode or
//! disarms afterwards, the vehicle is reported `NotReady` and left alone, except that a HOLD we
//! entered ourselves on a stop is left again by the next moving command.

use super::frames;
use super::mailbox::Desired;
use super::messages::{self, msg_id, rover_mode};
use super::options::Timing;
use crate::backend::{BackendState, Health, ObstacleReading};
use formation_config::geometry::MapGeometry;
use formation_config::{CommandMessage, MavlinkHalConfig};
use formation_control::kinematics::Twist;
use formation_control::params::RobotParams;
use formation_control::safety::BoundarySet;
use formation_control::vec2::e as unit;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// A position and an attitude further apart than this do not make a state, ns.
const ATTITUDE_MATCH_NS: u64 = 500_000_000;
/// Commands slower than this (m/s and rad/s) do not leave our own HOLD.
const STILL: f64 = 1e-3;
/// After we change the mode or arming, contradicting heartbeats (sent before the change) are
/// ignored for this many heartbeat periods.
const CHANGE_GRACE_PERIODS: u64 = 2;

/// What the link needs to know about one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// Robot id, for logs.
    pub name: String,
    /// Its MAVLink settings.
    pub link: MavlinkHalConfig,
    /// Body and limits (offset `a` for the range sensor).
    pub params: RobotParams,
    /// Range of the map-based obstacle sensor, m.
    pub sensing_range: f64,
    /// The autopilot's default speed for full throttle of SET_ATTITUDE_TARGET, m/s.
    pub cruise_speed: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Action {
    Guided,
    Arm,
}

impl Action {
    fn command(self) -> (apm::MavCmd, [f32; 7]) {
        match self {
            Action::Guided => (apm::MavCmd::MAV_CMD_DO_SET_MODE, messages::set_mode_params(rover_mode::GUIDED)),
            Action::Arm => (apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, messages::arm_params(true)),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    action: Action,
    sent_ns: u64,
    attempts: u8,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    interval_us: u32,
    requested_ns: Option<u64>,
    seen_ns: Option<u64>,
}

#[derive(Debug, Clone)]
struct Session {
    streams: [Stream; 3],
    ekf_ready: bool,
    mode: Option<u32>,
    armed: bool,
    expect_mode: Option<(u32, u64)>,
    expect_armed: Option<(bool, u64)>,
    pending: Option<Pending>,
    next_action_ns: u64,
    guided_done: bool,
    arm_done: bool,
    holding_by_us: bool,
    left_guided_logged: bool,
    interval_refusal_logged: bool,
    /// Receive time, north, east, vn, ve.
    position: Option<(u64, [f32; 4])>,
    /// Receive time, yaw, yaw rate (NED).
    attitude: Option<(u64, [f32; 2])>,
    driving: bool,
    last_seq: Option<u32>,
    last_sent_ns: Option<u64>,
    zero_until_ns: u64,
}

impl Session {
    fn new(t: &Timing) -> Self {
        let stream = |id, interval_us| Stream { id, interval_us, requested_ns: None, seen_ns: None };
        Self {
            streams: [
                stream(msg_id::LOCAL_POSITION_NED, t.telemetry_interval_us),
                stream(msg_id::ATTITUDE, t.telemetry_interval_us),
                stream(msg_id::EKF_STATUS_REPORT, t.ekf_interval_us),
            ],
            ekf_ready: false,
            mode: None,
            armed: false,
            expect_mode: None,
            expect_armed: None,
            pending: None,
            next_action_ns: 0,
            guided_done: false,
            arm_done: false,
            holding_by_us: false,
            left_guided_logged: false,
            interval_refusal_logged: false,
            position: None,
            attitude: None,
            driving: false,
            last_seq: None,
            last_sent_ns: None,
            zero_until_ns: 0,
        }
    }

    fn saw(&mut self, id: u32, now: u64) {
        if let Some(s) = self.streams.iter_mut().find(|s| s.id == id) {
            s.seen_ns = Some(now);
        }
    }
}

/// The link's view of one vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    spec: VehicleSpec,
    timing: Timing,
    our_system: u8,
    created_ns: u64,
    last_heartbeat_ns: Option<u64>,
    last_telemetry_ns: Option<u64>,
    lost: bool,
    wrong_type_logged: bool,
    session: Session,
}

fn elapsed(now: u64, then: u64) -> u64 {
    now.saturating_sub(then)
}

fn moving(t: Twist) -> bool {
    t.v.abs() > STILL || t.omega.abs() > STILL
}

impl Vehicle {
    pub(crate) fn new(spec: VehicleSpec, timing: Timing, our_system: u8, now: u64) -> Self {
        let session = Session::new(&timing);
        Self {
            spec,
            timing,
            our_system,
            created_ns: now,
            last_heartbeat_ns: None,
            last_telemetry_ns: None,
            lost: false,
            wrong_type_logged: false,
            session,
        }
    }

    /// Robot id.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// The autopilot's system id.
    pub fn system_id(&self) -> u8 {
        self.spec.link.system_id
    }

    /// True when a message with this header comes from this vehicle's autopilot.
    pub fn accepts(&self, header: &MavHeader) -> bool {
        header.system_id == u32::from(self.spec.link.system_id) && header.component_id == self.spec.link.component_id
    }

    fn target(&self) -> (u8, u8) {
        (self.spec.link.system_id, self.spec.link.component_id)
    }

    fn time_boot_ms(&self, now: u64) -> u32 {
        (elapsed(now, self.created_ns) / 1_000_000) as u32
    }

    fn heartbeat_fresh(&self, now: u64) -> bool {
        self.last_heartbeat_ns.is_some_and(|t| elapsed(now, t) <= self.timing.link_timeout)
    }

    fn is_lost(&self, now: u64) -> bool {
        let timeout = self.timing.link_timeout;
        match self.last_heartbeat_ns {
            None => elapsed(now, self.created_ns) > timeout,
            Some(t) => elapsed(now, t) > timeout || self.last_telemetry_ns.is_some_and(|t| elapsed(now, t) > timeout),
        }
    }

    /// The health now.
    pub fn health(&self, now: u64) -> Health {
        if self.is_lost(now) {
            return Health::LinkLost;
        }
        let s = &self.session;
        if self.last_heartbeat_ns.is_none() || self.last_telemetry_ns.is_none() {
            return Health::NotReady;
        }
        if !s.ekf_ready || s.position.is_none() || s.attitude.is_none() {
            return Health::NotReady;
        }
        let link = &self.spec.link;
        let mode_ok = match s.mode {
            Some(rover_mode::GUIDED) => true,
            Some(rover_mode::HOLD) => s.holding_by_us,
            _ => false,
        };
        if (link.set_guided && !mode_ok) || (link.arm && !s.armed) {
            return Health::NotReady;
        }
        Health::Ok
    }

    /// Takes in one message from this vehicle (see [`Vehicle::accepts`]) received at `now`;
    /// returns a new state sample when the message completes one.
    pub fn handle(&mut self, now: u64, message: &MavMessage, map: Option<&MapGeometry>) -> Option<BackendState> {
        match message {
            MavMessage::HEARTBEAT(h) => {
                self.on_heartbeat(now, h);
                None
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.last_telemetry_ns = Some(now);
                self.session.saw(msg_id::LOCAL_POSITION_NED, now);
                self.session.position = Some((now, [p.x, p.y, p.vx, p.vy]));
                self.state(map)
            }
            MavMessage::ATTITUDE(a) => {
                self.last_telemetry_ns = Some(now);
                self.session.saw(msg_id::ATTITUDE, now);
                self.session.attitude = Some((now, [a.yaw, a.yawspeed]));
                None
            }
            MavMessage::EKF_STATUS_REPORT(e) => {
                self.session.saw(msg_id::EKF_STATUS_REPORT, now);
                let ready = messages::ekf_ready(e.flags.bits());
                if ready != self.session.ekf_ready {
                    tracing::info!(robot = %self.spec.name, flags = e.flags.bits(), ready, "EKF readiness changed");
                }
                self.session.ekf_ready = ready;
                None
            }
            MavMessage::COMMAND_ACK(a) => {
                self.on_ack(now, a);
                None
            }
            MavMessage::STATUSTEXT(t) => {
                let text = t.text.to_str().unwrap_or("<not UTF-8>");
                if (t.severity as u32) <= apm::MavSeverity::MAV_SEVERITY_WARNING as u32 {
                    tracing::warn!(robot = %self.spec.name, severity = ?t.severity, "vehicle says: {text}");
                } else {
                    tracing::info!(robot = %self.spec.name, severity = ?t.severity, "vehicle says: {text}");
                }
                None
            }
            _ => None,
        }
    }

    fn on_heartbeat(&mut self, now: u64, h: &apm::HEARTBEAT_DATA) {
        if h.mavtype != apm::MavType::MAV_TYPE_GROUND_ROVER && !self.wrong_type_logged {
            self.wrong_type_logged = true;
            tracing::warn!(robot = %self.spec.name, mavtype = ?h.mavtype, "vehicle is not a ground rover");
        }
        self.last_heartbeat_ns = Some(now);
        let s = &mut self.session;
        let armed = h.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        let mode = h.base_mode.contains(apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED).then_some(h.custom_mode);
        // A heartbeat that contradicts a change we just made may predate it.
        match s.expect_mode {
            Some((m, until)) if mode != Some(m) && now < until => {}
            _ => {
                s.expect_mode = None;
                s.mode = mode;
            }
        }
        match s.expect_armed {
            Some((a, until)) if armed != a && now < until => {}
            _ => {
                s.expect_armed = None;
                s.armed = armed;
            }
        }
        match s.mode {
            Some(rover_mode::GUIDED) => {
                s.guided_done = true;
                s.holding_by_us = false;
                s.left_guided_logged = false;
            }
            Some(rover_mode::HOLD) if s.holding_by_us => {}
            other => {
                s.holding_by_us = false;
                if s.guided_done && self.spec.link.set_guided && !s.left_guided_logged {
                    s.left_guided_logged = true;
                    let mode = other.map_or("unknown", rover_mode::name);
                    tracing::warn!(
                        robot = %self.spec.name,
                        mode,
                        custom_mode = ?other,
                        "vehicle left GUIDED by someone else's command: not switching back"
                    );
                }
            }
        }
        if s.armed {
            s.arm_done = true;
        }
        // The outcome is visible: no need to wait for (or resend) the command.
        let done = match s.pending.map(|p| p.action) {
            Some(Action::Guided) => s.mode == Some(rover_mode::GUIDED),
            Some(Action::Arm) => s.armed,
            None => false,
        };
        if done {
            s.pending = None;
        }
    }

    fn on_ack(&mut self, now: u64, a: &apm::COMMAND_ACK_DATA) {
        if a.target_system != 0 && a.target_system != self.our_system {
            return; // Someone else's command.
        }
        let grace = self.timing.heartbeat * CHANGE_GRACE_PERIODS;
        let s = &mut self.session;
        if a.command == apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
            if a.result != apm::MavResult::MAV_RESULT_ACCEPTED && !s.interval_refusal_logged {
                s.interval_refusal_logged = true;
                tracing::warn!(robot = %self.spec.name, result = ?a.result, "vehicle refused a message interval request");
            }
            return;
        }
        let Some(p) = s.pending else { return };
        if p.action.command().0 != a.command {
            return;
        }
        match a.result {
            apm::MavResult::MAV_RESULT_ACCEPTED => {
                s.pending = None;
                s.next_action_ns = now;
                match p.action {
                    Action::Guided => {
                        tracing::info!(robot = %self.spec.name, "vehicle switched to GUIDED");
                        s.mode = Some(rover_mode::GUIDED);
                        s.expect_mode = Some((rover_mode::GUIDED, now + grace));
                        s.guided_done = true;
                        s.holding_by_us = false;
                    }
                    Action::Arm => {
                        tracing::info!(robot = %self.spec.name, "vehicle armed");
                        s.armed = true;
                        s.expect_armed = Some((true, now + grace));
                        s.arm_done = true;
                    }
                }
            }
            apm::MavResult::MAV_RESULT_IN_PROGRESS => {
                if let Some(p) = s.pending.as_mut() {
                    p.sent_ns = now;
                }
            }
            result => {
                s.pending = None;
                s.next_action_ns = now + self.timing.backoff;
                let what = match p.action {
                    Action::Guided => "switch to GUIDED",
                    Action::Arm => "arm",
                };
                tracing::warn!(
                    robot = %self.spec.name,
                    system_id = self.spec.link.system_id,
                    ?result,
                    "vehicle refused to {what}; asking again in {:.0} s",
                    self.timing.backoff as f64 * 1e-9
                );
            }
        }
    }

    /// The state from the newest position and attitude: pose in the map frame (the heading
    /// advanced by the yaw rate over the age difference), applied twist, virtual range reading.
    fn state(&self, map: Option<&MapGeometry>) -> Option<BackendState> {
        let (tp, [n, e, vn, ve]) = self.session.position?;
        let (ta, [yaw, yaw_rate]) = self.session.attitude?;
        if tp.abs_diff(ta) > ATTITUDE_MATCH_NS {
            return None;
        }
        let dt = (tp as f64 - ta as f64) * 1e-9;
        let yaw = f64::from(yaw) + f64::from(yaw_rate) * dt;
        let pose = frames::pose_from_ned(f64::from(n), f64::from(e), yaw);
        let twist = frames::twist_from_ned(pose.theta, f64::from(vn), f64::from(ve), f64::from(yaw_rate));
        if !pose.is_finite() || !twist.is_finite() {
            return None;
        }
        let offset = self.spec.params.a;
        let pp = pose.offset_point(offset);
        let range = self.spec.sensing_range;
        let obstacle = map.and_then(|m| {
            m.sense(pp, range).map(|obs| {
                let (distance, bearing) = obs.range_from(&pose, offset);
                ObstacleReading { id: obs.id, distance, bearing, radius: obs.radius }
            })
        });
        // Without a map nothing is known of the surroundings: an empty scan of range 0, with
        // which the safety filter holds the robot still.
        let boundaries = map.map_or(BoundarySet::empty(0.0), |m| m.boundaries(pp, range).rotated(unit(-pose.theta)));
        Some(BackendState { stamp_ns: tp, pose, twist, obstacle, boundaries })
    }

    fn send_action(&mut self, now: u64, action: Action, out: &mut Vec<MavMessage>) {
        let (system, component) = self.target();
        let (command, params) = action.command();
        out.push(messages::command_long(system, component, command, params, 0));
        self.session.pending = Some(Pending { action, sent_ns: now, attempts: 1 });
    }

    fn set_point(&self, now: u64, twist: Twist) -> MavMessage {
        let (system, component) = self.target();
        let ms = self.time_boot_ms(now);
        match self.spec.link.command {
            CommandMessage::PositionTarget => messages::velocity_target(system, component, ms, twist),
            CommandMessage::AttitudeTarget => {
                messages::rate_thrust_target(system, component, ms, twist, self.spec.cruise_speed)
            }
        }
    }

    /// One link-thread tick at `now` with the newest command (`None` if none was ever written):
    /// pushes the messages to send onto `out`.
    pub fn tick(&mut self, now: u64, desired: Option<(u32, Desired)>, out: &mut Vec<MavMessage>) {
        let lost = self.is_lost(now);
        if lost && !self.lost {
            // Start over on the next heartbeat: streams, mode and arming are redone.
            self.session = Session::new(&self.timing);
        }
        self.lost = lost;
        if !self.heartbeat_fresh(now) {
            return;
        }
        let (system, component) = self.target();
        let t = self.timing;

        for st in &mut self.session.streams {
            let stale = st.seen_ns.is_none_or(|s| elapsed(now, s) > t.stream_retry);
            let due = st.requested_ns.is_none_or(|r| elapsed(now, r) >= t.stream_retry);
            if stale && due {
                let params = messages::message_interval_params(st.id, st.interval_us as f32);
                out.push(messages::command_long(
                    system,
                    component,
                    apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    params,
                    0,
                ));
                st.requested_ns = Some(now);
            }
        }

        if let Some(mut p) = self.session.pending
            && elapsed(now, p.sent_ns) >= t.ack_timeout
        {
            if p.attempts < t.attempts {
                let (command, params) = p.action.command();
                out.push(messages::command_long(system, component, command, params, p.attempts));
                p.attempts += 1;
                p.sent_ns = now;
                self.session.pending = Some(p);
            } else {
                tracing::warn!(
                    robot = %self.spec.name,
                    action = ?p.action,
                    attempts = p.attempts,
                    "no COMMAND_ACK from the vehicle; asking again in {:.0} s",
                    t.backoff as f64 * 1e-9
                );
                self.session.pending = None;
                self.session.next_action_ns = now + t.backoff;
            }
        }

        let wants_to_move = matches!(desired, Some((_, Desired::Drive(tw))) if moving(tw));
        let s = &self.session;
        if s.pending.is_none() && now >= s.next_action_ns && s.ekf_ready {
            let guided = s.mode == Some(rover_mode::GUIDED);
            let link = &self.spec.link;
            let want_guided = !guided && ((link.set_guided && !s.guided_done) || (s.holding_by_us && wants_to_move));
            if want_guided {
                self.send_action(now, Action::Guided, out);
            } else if link.arm && !s.arm_done && !s.armed && (guided || !link.set_guided) {
                self.send_action(now, Action::Arm, out);
            }
        }

        self.command(now, desired, out);
    }

    fn command(&mut self, now: u64, desired: Option<(u32, Desired)>, out: &mut Vec<MavMessage>) {
        let Some((seq, desired)) = desired else { return };
        let usable = self.session.mode == Some(rover_mode::GUIDED);
        let resend_due = self.session.last_sent_ns.is_none_or(|t| elapsed(now, t) >= self.timing.resend);
        match desired {
            Desired::Stop => {
                if self.session.driving {
                    self.session.driving = false;
                    self.session.zero_until_ns = now + self.timing.stop_repeat;
                    if usable {
                        out.push(self.set_point(now, Twist::ZERO));
                        self.session.last_sent_ns = Some(now);
                        if self.spec.link.hold_on_stop {
                            out.push(messages::set_mode(self.spec.link.system_id, rover_mode::HOLD));
                            let grace = self.timing.heartbeat * CHANGE_GRACE_PERIODS;
                            let s = &mut self.session;
                            s.holding_by_us = true;
                            s.mode = Some(rover_mode::HOLD);
                            s.expect_mode = Some((rover_mode::HOLD, now + grace));
                        }
                    }
                } else if (usable || self.session.holding_by_us) && now < self.session.zero_until_ns && resend_due {
                    // Repeat the stop for a while: one lost datagram must not leave it driving
                    // until GUID_TIMEOUT. (HOLD and zero velocity are both idempotent.)
                    out.push(self.set_point(now, Twist::ZERO));
                    if self.session.holding_by_us {
                        out.push(messages::set_mode(self.spec.link.system_id, rover_mode::HOLD));
                    }
                    self.session.last_sent_ns = Some(now);
                }
            }
            Desired::Drive(twist) => {
                if usable {
                    let since = self.session.last_sent_ns.map_or(u64::MAX, |t| elapsed(now, t));
                    let new = self.session.last_seq != Some(seq) && since >= self.timing.min_command_interval;
                    if new || resend_due {
                        out.push(self.set_point(now, twist));
                        self.session.last_sent_ns = Some(now);
                        self.session.last_seq = Some(seq);
                    }
                    self.session.driving = true;
                }
                // A command not sent yet (too soon, or not usable yet) goes out later.
                return;
            }
        }
        self.session.last_seq = Some(seq);
    }

    /// Last words before the link closes: zero velocity (and HOLD if configured) if driving.
    pub fn shutdown(&mut self, now: u64, out: &mut Vec<MavMessage>) {
        if self.session.driving && self.heartbeat_fresh(now) {
            let usable = self.session.mode == Some(rover_mode::GUIDED);
            self.command(now, Some((0, Desired::Stop)), out);
            if usable {
                // No chance to repeat it later: send the zero twice more now.
                out.push(self.set_point(now, Twist::ZERO));
                out.push(self.set_point(now, Twist::ZERO));
            }
        }
    }
}

#[cfg(test)]
#[allow(deprecated)] // SET_MODE and MAV_FRAME_BODY_NED are what ArduPilot Rover uses.
mod tests {
    use super::*;
    use crate::mavlink::options::LinkOptions;

    const S: u64 = 1_000_000_000;
    const MS: u64 = 1_000_000;

    fn spec(set_guided: bool, arm: bool) -> VehicleSpec {
        VehicleSpec {
            name: "r1".into(),
            link: MavlinkHalConfig {
                url: "udpout:127.0.0.1:5760".into(),
                system_id: 2,
                component_id: 1,
                arm,
                set_guided,
                command: CommandMessage::PositionTarget,
                hold_on_stop: true,
            },
            params: RobotParams::default(),
            sensing_range: 2.0,
            cruise_speed: 0.7,
        }
    }

    fn vehicle(set_guided: bool, arm: bool) -> Vehicle {
        Vehicle::new(spec(set_guided, arm), Timing::from_options(&LinkOptions::default()), 250, 0)
    }

    fn hb(mode: u32, armed: bool) -> MavMessage {
        messages::rover_heartbeat(mode, armed)
    }

    fn ekf(flags: u16) -> MavMessage {
        MavMessage::EKF_STATUS_REPORT(apm::EKF_STATUS_REPORT_DATA {
            flags: apm::EkfStatusFlags::from_bits_retain(flags),
            ..Default::default()
        })
    }

    fn ack(command: apm::MavCmd, result: apm::MavResult) -> MavMessage {
        messages::command_ack(command, result, 250, 191)
    }

    fn position(n: f32, e: f32, vn: f32, ve: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA {
            x: n,
            y: e,
            vx: vn,
            vy: ve,
            ..Default::default()
        })
    }

    fn attitude(yaw: f32, yawspeed: f32) -> MavMessage {
        MavMessage::ATTITUDE(apm::ATTITUDE_DATA { yaw, yawspeed, ..Default::default() })
    }

    fn commands(out: &[MavMessage]) -> Vec<(apm::MavCmd, f32, f32)> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) => Some((c.command, c.param1, c.param2)),
                _ => None,
            })
            .collect()
    }

    /// Heartbeat, telemetry and EKF at `t`, then a tick; returns what was sent.
    fn feed(v: &mut Vehicle, t: u64, mode: u32, armed: bool, desired: Option<(u32, Desired)>) -> Vec<MavMessage> {
        v.handle(t, &hb(mode, armed), None);
        v.handle(t, &attitude(0.0, 0.0), None);
        v.handle(t, &position(1.0, 2.0, 0.0, 0.0), None);
        v.handle(t, &ekf(0x33F), None);
        let mut out = Vec::new();
        v.tick(t, desired, &mut out);
        out
    }

    #[test]
    fn handshake_streams_guided_then_arm() {
        let mut v = vehicle(true, true);
        let mut out = Vec::new();
        v.tick(0, None, &mut out);
        assert!(out.is_empty(), "nothing before the first heartbeat");
        assert_eq!(v.health(S), Health::NotReady);
        assert_eq!(v.health(3 * S), Health::LinkLost, "no heartbeat at all");

        v.handle(10 * MS, &hb(rover_mode::MANUAL, false), None);
        v.tick(10 * MS, None, &mut out);
        let c = commands(&out);
        assert_eq!(c.len(), 3, "{c:?}");
        assert!(c.iter().all(|(cmd, _, _)| *cmd == apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL));
        assert_eq!((c[0].1, c[0].2), (32.0, 40_000.0));
        assert_eq!((c[2].1, c[2].2), (193.0, 500_000.0));
        // EKF not ready yet: nothing else is asked.
        v.handle(20 * MS, &ekf(0x81), None);
        out.clear();
        v.tick(20 * MS, None, &mut out);
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(v.health(20 * MS), Health::NotReady);

        // EKF ready: GUIDED is requested (not yet arming).
        let out = feed(&mut v, 100 * MS, rover_mode::MANUAL, false, None);
        assert_eq!(commands(&out), vec![(apm::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 15.0)]);
        let out = feed(&mut v, 200 * MS, rover_mode::MANUAL, false, None);
        assert!(commands(&out).is_empty(), "waits for the ACK");
        v.handle(250 * MS, &ack(apm::MavCmd::MAV_CMD_DO_SET_MODE, apm::MavResult::MAV_RESULT_ACCEPTED), None);
        // A heartbeat sent before the change does not undo it.
        let out = feed(&mut v, 300 * MS, rover_mode::MANUAL, false, None);
        assert_eq!(commands(&out), vec![(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)]);
        assert_eq!(v.health(300 * MS), Health::NotReady, "not armed yet");
        v.handle(350 * MS, &ack(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, apm::MavResult::MAV_RESULT_ACCEPTED), None);
        let out = feed(&mut v, 400 * MS, rover_mode::GUIDED, true, None);
        assert!(commands(&out).is_empty());
        assert_eq!(v.health(400 * MS), Health::Ok);
    }

    #[test]
    fn refusal_keeps_not_ready_and_backs_off() {
        let mut v = vehicle(true, true);
        let out = feed(&mut v, 0, rover_mode::GUIDED, false, None);
        assert!(commands(&out).contains(&(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)));
        v.handle(10 * MS, &ack(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, apm::MavResult::MAV_RESULT_FAILED), None);
        for k in 1..40 {
            let out = feed(&mut v, 10 * MS + k * 100 * MS, rover_mode::GUIDED, false, None);
            assert!(commands(&out).iter().all(|c| c.0 != apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), "backed off");
            assert_eq!(v.health(10 * MS + k * 100 * MS), Health::NotReady);
        }
        let out = feed(&mut v, 5100 * MS, rover_mode::GUIDED, false, None);
        assert!(commands(&out).contains(&(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)), "asks again");
    }

    #[test]
    fn missing_ack_is_retried_then_given_up() {
        let mut v = vehicle(true, false);
        let out = feed(&mut v, 0, rover_mode::HOLD, false, None);
        assert_eq!(commands(&out).iter().filter(|c| c.0 == apm::MavCmd::MAV_CMD_DO_SET_MODE).count(), 1);
        let mut sent = 1;
        for k in 1..=40 {
            let out = feed(&mut v, k * 100 * MS, rover_mode::HOLD, false, None);
            sent += commands(&out).iter().filter(|c| c.0 == apm::MavCmd::MAV_CMD_DO_SET_MODE).count();
        }
        assert_eq!(sent, 3, "three attempts one second apart, then a back-off");
    }

    #[test]
    fn set_points_only_in_guided_and_stop_holds() {
        let mut v = vehicle(true, true);
        let drive = |seq| Some((seq, Desired::Drive(Twist::new(0.3, 0.2))));
        let out = feed(&mut v, 0, rover_mode::MANUAL, true, drive(2));
        assert!(!out.iter().any(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))), "not in MANUAL");
        let out = feed(&mut v, 10 * MS, rover_mode::GUIDED, true, drive(4));
        let sp: Vec<_> = out
            .iter()
            .filter_map(|m| match m {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) => Some(p.clone()),
                _ => None,
            })
            .collect();
        assert_eq!(sp.len(), 1);
        assert_eq!((sp[0].vx, sp[0].yaw_rate, sp[0].type_mask.bits()), (0.3, -0.2, 0x5C7));
        assert_eq!(v.health(10 * MS), Health::Ok);
        // The same command again is re-sent only after the resend period.
        let out = feed(&mut v, 50 * MS, rover_mode::GUIDED, true, drive(4));
        assert!(out.is_empty(), "{out:?}");
        let out = feed(&mut v, 120 * MS, rover_mode::GUIDED, true, drive(4));
        assert_eq!(out.len(), 1);
        // New commands faster than 50 Hz: the newest goes out 20 ms after the last one.
        let fast = |seq, v| Some((seq, Desired::Drive(Twist::new(v, 0.0))));
        assert!(feed(&mut v, 125 * MS, rover_mode::GUIDED, true, fast(20, 0.1)).is_empty());
        assert!(feed(&mut v, 130 * MS, rover_mode::GUIDED, true, fast(22, 0.2)).is_empty());
        let out = feed(&mut v, 140 * MS, rover_mode::GUIDED, true, fast(22, 0.2));
        assert!(matches!(&out[..], [MavMessage::SET_POSITION_TARGET_LOCAL_NED(p)] if p.vx == 0.2), "{out:?}");
        // Stop: zero velocity and HOLD; still healthy (our own HOLD).
        let out = feed(&mut v, 145 * MS, rover_mode::GUIDED, true, Some((6, Desired::Stop)));
        assert!(matches!(&out[0], MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) if p.vx == 0.0 && p.yaw_rate == 0.0));
        assert!(matches!(&out[1], MavMessage::SET_MODE(m) if m.custom_mode == rover_mode::HOLD));
        // Repeated for a while (zero and HOLD), in case a datagram is lost.
        let out = feed(&mut v, 250 * MS, rover_mode::GUIDED, true, Some((6, Desired::Stop)));
        assert_eq!(out.len(), 2, "{out:?}");
        let out = feed(&mut v, 700 * MS, rover_mode::HOLD, true, Some((6, Desired::Stop)));
        assert!(out.is_empty(), "{out:?}");
        let out = feed(&mut v, 1200 * MS, rover_mode::HOLD, true, Some((6, Desired::Stop)));
        assert!(out.is_empty());
        assert_eq!(v.health(1200 * MS), Health::Ok);
        // A zero command stays in HOLD; a moving one asks for GUIDED again.
        let out = feed(&mut v, 1300 * MS, rover_mode::HOLD, true, Some((8, Desired::Drive(Twist::ZERO))));
        assert!(out.is_empty());
        let out = feed(&mut v, 1400 * MS, rover_mode::HOLD, true, drive(10));
        assert_eq!(commands(&out), vec![(apm::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 15.0)]);
    }

    #[test]
    fn someone_else_leaving_guided_is_respected() {
        let mut v = vehicle(true, true);
        feed(&mut v, 0, rover_mode::GUIDED, true, None);
        assert_eq!(v.health(0), Health::Ok);
        let drive = Some((2, Desired::Drive(Twist::new(0.3, 0.0))));
        let out = feed(&mut v, 100 * MS, rover_mode::MANUAL, true, drive);
        assert!(commands(&out).is_empty() && out.is_empty(), "{out:?}");
        assert_eq!(v.health(100 * MS), Health::NotReady);
        feed(&mut v, 200 * MS, rover_mode::GUIDED, true, drive);
        assert_eq!(v.health(200 * MS), Health::Ok);
    }

    #[test]
    fn link_loss_restarts_the_session() {
        let mut v = vehicle(true, true);
        feed(&mut v, 0, rover_mode::GUIDED, true, None);
        assert_eq!(v.health(S), Health::Ok);
        assert_eq!(v.health(2100 * MS), Health::LinkLost);
        let mut out = Vec::new();
        v.tick(2100 * MS, None, &mut out);
        // Heartbeat back, telemetry not yet: still lost, and the streams are requested again.
        v.handle(3 * S, &hb(rover_mode::GUIDED, true), None);
        v.tick(3 * S, None, &mut out);
        assert_eq!(commands(&out).len(), 3);
        assert_eq!(v.health(3 * S), Health::LinkLost);
        feed(&mut v, 3100 * MS, rover_mode::GUIDED, true, None);
        assert_eq!(v.health(3100 * MS), Health::Ok);
    }

    #[test]
    fn state_from_ned_telemetry_with_range_sensor() {
        let map = formation_config::map::Map {
            bounds: formation_config::map::Bounds {
                min: formation_control::vec2::Vec2::new(0.0, 0.0),
                max: formation_control::vec2::Vec2::new(20.0, 20.0),
            },
            obstacles: vec![formation_config::map::Obstacle::Circle {
                center: formation_control::vec2::Vec2::new(3.0, 1.0),
                radius: 0.5,
            }],
        };
        let geometry = MapGeometry::new(&map);
        let mut v = vehicle(true, true);
        // Heading east (yaw_ned = pi/2) at 0.4 m/s, turning left (CCW) at 0.1 rad/s.
        let yaw = core::f32::consts::FRAC_PI_2;
        assert!(v.handle(0, &position(1.0, 1.0, 0.0, 0.4), Some(&geometry)).is_none(), "no attitude yet");
        v.handle(10 * MS, &attitude(yaw, -0.1), Some(&geometry));
        let s = v.handle(20 * MS, &position(1.0, 1.0, 0.0, 0.4), Some(&geometry)).expect("a state");
        assert_eq!(s.stamp_ns, 20 * MS);
        assert!((s.pose.x - 1.0).abs() < 1e-6 && (s.pose.y - 1.0).abs() < 1e-6, "{s:?}");
        assert!((s.pose.theta - 0.001).abs() < 1e-6, "advanced by 10 ms of yaw rate: {s:?}");
        assert!((s.twist.v - 0.4).abs() < 1e-5 && (s.twist.omega - 0.1).abs() < 1e-6, "{s:?}");
        // The nearest obstacle is the map's side 1.0 m to the south (a flat edge, on the right).
        let o = s.obstacle.expect("a side of the map within range");
        assert!(o.id >= formation_config::geometry::BOUNDS_ID && (o.distance - 1.0).abs() < 1e-3, "{o:?}");
        // The filter's scan has the circle 1.4 m ahead of P (straight ahead in the robot frame).
        let ahead = s.boundaries.as_slice().iter().find(|b| (b.distance - (2.0 - 0.1 - 0.5)).abs() < 1e-3);
        let ahead = ahead.unwrap_or_else(|| panic!("circle in the scan: {:?}", s.boundaries));
        assert!((ahead.normal.x - 1.0).abs() < 1e-3 && ahead.normal.y.abs() < 1e-2, "{ahead:?}");
        // Non-finite telemetry never makes a state.
        v.handle(30 * MS, &attitude(f32::NAN, 0.0), None);
        assert!(v.handle(40 * MS, &position(1.0, 1.0, 0.0, 0.4), None).is_none());
    }

    #[test]
    fn acks_for_someone_else_are_ignored() {
        let mut v = vehicle(true, true);
        let out = feed(&mut v, 0, rover_mode::MANUAL, false, None);
        assert_eq!(commands(&out).last().unwrap().0, apm::MavCmd::MAV_CMD_DO_SET_MODE);
        let other =
            messages::command_ack(apm::MavCmd::MAV_CMD_DO_SET_MODE, apm::MavResult::MAV_RESULT_DENIED, 255, 190);
        v.handle(10 * MS, &other, None);
        assert!(v.session.pending.is_some());
    }
}
