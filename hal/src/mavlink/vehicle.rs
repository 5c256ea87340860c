//! One vehicle as the link thread sees it: a state machine without I/O, fed with received
//! messages and ticks, producing the messages to send, the state samples and the health.
//!
//! Per session (from the first heartbeat after a link loss): request the streams (and again
//! when one does not show up), wait for the EKF, then (per configuration) switch to GUIDED and
//! arm, each with COMMAND_ACK, retries and a back-off after a refusal. Set-points go out only in
//! GUIDED. Mode and arming are automated once per vehicle, not once per session: if someone else
//! changes the mode or disarms afterwards (a pilot, a ground station, the autopilot's own
//! failsafe), before or during a link loss, the vehicle is reported `NotReady` and left alone
//! until someone switches it back to GUIDED and arms it, except that a HOLD we entered ourselves
//! on a stop is left again by the next moving command.

use super::capabilities::{Capabilities, Limits, Verdict};
use super::frames;
use super::mailbox::Desired;
use super::messages::{self, msg_id, rover_mode};
use super::options::Timing;
use crate::backend::{BackendState, Health, ObstacleReading};
use crate::clock::secs_to_ns;
use crate::geo::{MapProjection, VehicleFrame};
use formation_config::geometry::MapGeometry;
use formation_config::{CommandMessage, GeoPoint, MapFrame, MavlinkHalConfig};
use formation_control::angle::wrap;
use formation_control::kinematics::{Pose, Twist};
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
/// A set-point that differs from the last one sent by less than this (m/s, rad/s) is no
/// change: it goes out only as the keep-alive.
const SET_POINT_DEADBAND: f64 = 1e-3;
/// The autopilot's `time_boot_ms` going back by more than this within a session means it
/// rebooted, ms (older datagrams arrive late by far less). The first telemetry after a link loss
/// needs no margin: a running autopilot's clock went on during the silence.
const REBOOT_BACKSTEP_MS: u32 = 1000;
/// Index of EKF_STATUS_REPORT in [`Session::streams`].
const EKF_STREAM: usize = 2;
/// A vehicle that does not answer the parameter requests within this is refused, ns.
const VEHICLE_CHECK_GIVE_UP_NS: u64 = 15_000_000_000;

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
    /// How the fleet's map frame relates to the vehicle's LOCAL_NED.
    pub frame: MapFrame,
    /// The configured start (map frame), checked against the first measured pose.
    pub start: Option<Pose>,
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
    disarmed_logged: bool,
    interval_refusal_logged: bool,
    /// Receive time, north, east, down, vn, ve.
    position: Option<(u64, [f32; 5])>,
    /// Receive time, yaw, yaw rate (NED).
    attitude: Option<(u64, [f32; 2])>,
    /// The vehicle's EKF origin (GPS_GLOBAL_ORIGIN), once received.
    ekf_origin: Option<GeoPoint>,
    /// When GPS_GLOBAL_ORIGIN was last asked for.
    origin_requested_ns: Option<u64>,
    /// The set-point last sent.
    last_sent: Option<Twist>,
    /// The vehicle's parameters as read so far.
    capabilities: Capabilities,
    /// Its steering-rate and speed limits, once its parameters showed skid steering (or
    /// without the check: none).
    limits: Option<Limits>,
    driving: bool,
    last_seq: Option<u32>,
    last_sent_ns: Option<u64>,
    zero_until_ns: u64,
}

impl Session {
    fn new(t: &Timing, telemetry_interval_us: u32) -> Self {
        let stream = |id, interval_us| Stream { id, interval_us, requested_ns: None, seen_ns: None };
        Self {
            streams: [
                stream(msg_id::LOCAL_POSITION_NED, telemetry_interval_us),
                stream(msg_id::ATTITUDE, telemetry_interval_us),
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
            disarmed_logged: false,
            interval_refusal_logged: false,
            position: None,
            attitude: None,
            ekf_origin: None,
            origin_requested_ns: None,
            last_sent: None,
            capabilities: Capabilities::default(),
            limits: None,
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
    /// This link's telemetry interval, us.
    telemetry_interval_us: u32,
    /// New set-points go out at most this often, ns.
    min_command_interval: u64,
    /// An unchanged set-point is repeated this often while driving, ns.
    keep_alive: u64,
    /// The first measured pose was compared with the configured start.
    start_checked: bool,
    /// Why the vehicle is not driven at all (a wrong frame or start): it is never commanded.
    refused: Option<String>,
    our_system: u8,
    created_ns: u64,
    last_heartbeat_ns: Option<u64>,
    last_telemetry_ns: Option<u64>,
    lost: bool,
    wrong_type_logged: bool,
    /// The newest `time_boot_ms` of its ATTITUDE or LOCAL_POSITION_NED (a reboot restarts it).
    boot_ms: Option<u32>,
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
        let telemetry_interval_us = (1e6 / spec.link.telemetry_rate_hz).round() as u32;
        let session = Session::new(&timing, telemetry_interval_us);
        Self {
            telemetry_interval_us,
            min_command_interval: secs_to_ns(1.0 / spec.link.command_rate_hz),
            keep_alive: secs_to_ns(spec.link.keep_alive),
            start_checked: false,
            refused: None,
            spec,
            timing,
            our_system,
            created_ns: now,
            last_heartbeat_ns: None,
            last_telemetry_ns: None,
            lost: false,
            wrong_type_logged: false,
            boot_ms: None,
            session,
        }
    }

    /// Robot id.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// True once a HEARTBEAT from this vehicle was ever received.
    pub fn heard(&self) -> bool {
        self.last_heartbeat_ns.is_some()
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
        if self.refused.is_some() {
            return Health::Refused;
        }
        if self.is_lost(now) {
            return Health::LinkLost;
        }
        let s = &self.session;
        if self.last_heartbeat_ns.is_none() || self.last_telemetry_ns.is_none() {
            return Health::NotReady;
        }
        // An EKF report older than two stream retries no longer says the EKF is ready.
        let ekf_seen = s.streams[EKF_STREAM].seen_ns.is_some_and(|t| elapsed(now, t) <= 2 * self.timing.stream_retry);
        if !(s.ekf_ready && ekf_seen) || s.position.is_none() || s.attitude.is_none() || self.frame().is_none() {
            return Health::NotReady;
        }
        if self.spec.link.vehicle_check && s.limits.is_none() {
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
                self.note_boot_time(p.time_boot_ms);
                self.last_telemetry_ns = Some(now);
                self.session.saw(msg_id::LOCAL_POSITION_NED, now);
                self.session.position = Some((now, [p.x, p.y, p.z, p.vx, p.vy]));
                let state = self.state(map)?;
                // Positions before the EKF is ready may be metres off while it converges: the
                // start is checked on the first one after.
                if self.session.ekf_ready {
                    self.check_start(&state.pose);
                }
                self.refused.is_none().then_some(state)
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.on_origin(o);
                None
            }
            MavMessage::PARAM_VALUE(p) => {
                self.session.capabilities.on_param(now, p);
                None
            }
            MavMessage::ATTITUDE(a) => {
                self.note_boot_time(a.time_boot_ms);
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

    /// Notes the autopilot's boot time of a message. When it went back, the autopilot rebooted:
    /// it is disarmed in its initial mode, its streams are off, and no one chose that mode or
    /// disarmed it, so the session starts over with the mode and arming automated again, as at
    /// start.
    fn note_boot_time(&mut self, ms: u32) {
        let first_of_session = self.session.position.is_none() && self.session.attitude.is_none();
        let margin = if first_of_session { 0 } else { REBOOT_BACKSTEP_MS };
        if let Some(last) = self.boot_ms
            && ms.saturating_add(margin) < last
        {
            tracing::warn!(
                robot = %self.spec.name,
                time_boot_ms = ms,
                before = last,
                "the autopilot rebooted: its streams, GUIDED and arming are set up again as at start"
            );
            self.session = Session::new(&self.timing, self.telemetry_interval_us);
        }
        self.boot_ms = Some(ms);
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
            s.disarmed_logged = false;
        } else if s.arm_done && self.spec.link.arm && !s.disarmed_logged {
            s.disarmed_logged = true;
            tracing::warn!(robot = %self.spec.name, "vehicle disarmed by someone else: not arming it again");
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
        let (tp, [n, e, d, vn, ve]) = self.session.position?;
        let (ta, [yaw, yaw_rate]) = self.session.attitude?;
        if tp.abs_diff(ta) > ATTITUDE_MATCH_NS {
            return None;
        }
        let dt = (tp as f64 - ta as f64) * 1e-9;
        let yaw = f64::from(yaw) + f64::from(yaw_rate) * dt;
        let frame = self.frame()?;
        let pose = frame.pose(f64::from(n), f64::from(e), f64::from(d), yaw);
        // The forward speed is the velocity along the heading, the same in the vehicle's NED
        // frame as in the map (both turn by the same angle).
        let twist = frames::twist_from_ned(
            wrap(core::f64::consts::FRAC_PI_2 - yaw),
            f64::from(vn),
            f64::from(ve),
            f64::from(yaw_rate),
        );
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

    /// How this vehicle's LOCAL_NED maps onto the map now (`None`: its EKF origin is not known
    /// yet in a geodetic frame).
    fn frame(&self) -> Option<VehicleFrame> {
        match self.spec.frame {
            MapFrame::Geodetic(origin) => self
                .session
                .ekf_origin
                .map(|ekf_origin| VehicleFrame::Geodetic { ekf_origin, map: MapProjection::new(origin) }),
            MapFrame::Local(_) | MapFrame::Unspecified => Some(VehicleFrame::Shared),
        }
    }

    fn on_origin(&mut self, o: &apm::GPS_GLOBAL_ORIGIN_DATA) {
        let Some(origin) = messages::geo_from_origin(o) else {
            tracing::warn!(robot = %self.spec.name, ?o, "GPS_GLOBAL_ORIGIN outside the Earth: ignored");
            return;
        };
        match self.session.ekf_origin {
            None => {
                tracing::info!(robot = %self.spec.name, lat = origin.lat, lon = origin.lon, alt = origin.alt, "EKF origin received")
            }
            Some(old) if old != origin => tracing::warn!(
                robot = %self.spec.name,
                lat = origin.lat,
                lon = origin.lon,
                old_lat = old.lat,
                old_lon = old.lon,
                "the vehicle's EKF origin changed: its positions now refer to the new one"
            ),
            Some(_) => {}
        }
        self.session.ekf_origin = Some(origin);
    }

    /// Compares the first measured pose with the configured start; refuses the vehicle for
    /// good when they disagree beyond the tolerances.
    fn check_start(&mut self, measured: &Pose) {
        if self.start_checked {
            return;
        }
        self.start_checked = true;
        let Some(start) = self.spec.start else { return };
        let distance = (measured.origin() - start.origin()).norm();
        let turn = wrap(measured.theta - start.theta).abs();
        let link = &self.spec.link;
        if distance <= link.start_tolerance && turn <= link.start_heading_tolerance {
            tracing::info!(robot = %self.spec.name, distance, heading_difference = turn, "first measured pose agrees with the configured start");
            return;
        }
        let frame = match self.spec.frame {
            MapFrame::Geodetic(o) => format!("geodetic map frame (origin {:.7}, {:.7})", o.lat, o.lon),
            MapFrame::Local(_) => "local map frame (the vehicle's EKF origin is the map origin)".to_string(),
            MapFrame::Unspecified => "unspecified map frame".to_string(),
        };
        let reason = format!(
            "robot `{}`: first measured pose ({:.2}, {:.2}, {:.2} rad) in the {frame} is {distance:.2} m and {turn:.2} rad from its configured start ({:.2}, {:.2}, {:.2} rad), beyond the tolerances ({} m, {} rad); the vehicle is not driven. Check `[map] origin`, the vehicle's EKF origin and `start` (or remove `start`)",
            self.spec.name,
            measured.x,
            measured.y,
            measured.theta,
            start.x,
            start.y,
            start.theta,
            link.start_tolerance,
            link.start_heading_tolerance,
        );
        tracing::error!("{reason}");
        self.refused = Some(reason);
    }

    fn send_action(&mut self, now: u64, action: Action, out: &mut Vec<MavMessage>) {
        let (system, component) = self.target();
        let (command, params) = action.command();
        out.push(messages::command_long(system, component, command, params, 0));
        self.session.pending = Some(Pending { action, sent_ns: now, attempts: 1 });
    }

    /// The vehicle steers on skid and has these limits: its set-points are scaled to them.
    fn accept_limits(&mut self, limits: Limits) {
        let p = &self.spec.params;
        let turn = 2.0 * p.wheel_radius * p.max_wheel_speed / p.track_width;
        let speed = p.max_wheel_speed * p.wheel_radius;
        tracing::info!(
            robot = %self.spec.name,
            turn_rate_limit = limits.turn_rate,
            speed_limit = limits.speed,
            "vehicle steers on skid (SERVOn_FUNCTION 73 and 74)"
        );
        if turn > limits.turn_rate || speed > limits.speed {
            tracing::warn!(
                robot = %self.spec.name,
                "the body's limits ({turn:.2} rad/s, {speed:.2} m/s) exceed the vehicle's (ATC_STR_RAT_MAX {:.2} rad/s, WP_SPEED {:.2} m/s): faster set-points are scaled down keeping their curvature; lower `max_wheel_speed` in the robot's body to match",
                limits.turn_rate,
                limits.speed
            );
        }
        self.session.limits = Some(limits);
    }

    fn set_point(&self, now: u64, twist: Twist) -> MavMessage {
        let (system, component) = self.target();
        let twist = self.session.limits.map_or(twist, |l| l.clamp(twist));
        let ms = self.time_boot_ms(now);
        match self.spec.link.command {
            CommandMessage::PositionTarget => messages::velocity_target(system, component, ms, twist),
            // Full throttle is WP_SPEED, which the vehicle check read (the configuration asks
            // for the check with this message); without it, no throttle.
            CommandMessage::AttitudeTarget => {
                let full_throttle = self.session.limits.map_or(0.0, |l| l.speed);
                messages::rate_thrust_target(system, component, ms, twist, full_throttle)
            }
        }
    }

    /// One link-thread tick at `now` with the newest command (`None` if none was ever written):
    /// pushes the messages to send onto `out`.
    pub fn tick(&mut self, now: u64, desired: Option<(u32, Desired)>, out: &mut Vec<MavMessage>) {
        let lost = self.is_lost(now);
        if lost && !self.lost {
            // Start over on the next heartbeat: streams, EKF, parameters and origin are redone.
            // What we did to the mode and arming is not: a vehicle that someone else took out of
            // GUIDED or disarmed (before the loss, or during it, as ArduPilot's GCS failsafe
            // does) is not switched back or re-armed when the link returns.
            let s = &self.session;
            let automated = (s.guided_done, s.arm_done, s.holding_by_us);
            self.session = Session::new(&self.timing, self.telemetry_interval_us);
            let s = &mut self.session;
            (s.guided_done, s.arm_done, s.holding_by_us) = automated;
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

        // The EKF origin, for a geodetic map frame: ArduPilot answers MAV_CMD_REQUEST_MESSAGE
        // with an ACK even before it has an origin, but then sends nothing: ask until it comes.
        let s = &mut self.session;
        if matches!(self.spec.frame, MapFrame::Geodetic(_))
            && s.ekf_origin.is_none()
            && s.origin_requested_ns.is_none_or(|r| elapsed(now, r) >= t.stream_retry)
        {
            let params = messages::request_message_params(msg_id::GPS_GLOBAL_ORIGIN);
            out.push(messages::command_long(system, component, apm::MavCmd::MAV_CMD_REQUEST_MESSAGE, params, 0));
            s.origin_requested_ns = Some(now);
        }

        if self.spec.link.vehicle_check && self.session.limits.is_none() && self.refused.is_none() {
            self.session.capabilities.requests(now, t.stream_retry, (system, component), out);
            match self.session.capabilities.verdict(now, VEHICLE_CHECK_GIVE_UP_NS, &self.spec.name) {
                Verdict::Pending => {}
                Verdict::Usable(limits) => self.accept_limits(limits),
                Verdict::Refused(reason) => {
                    tracing::error!("{reason}");
                    self.refused = Some(reason);
                }
            }
        }

        if self.refused.is_some() {
            return; // Never commanded.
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
        // GUIDED and arming only after the first measured pose was placed on the map and
        // checked against the start, and the vehicle's steering was checked: a vehicle in the
        // wrong frame, or one that cannot turn in place, is never armed.
        let checked = self.start_checked && (s.limits.is_some() || !self.spec.link.vehicle_check);
        if s.pending.is_none() && now >= s.next_action_ns && s.ekf_ready && checked {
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
                // A vehicle found in GUIDED that this session never commanded (a restarted HAL,
                // a returned link) may still run an old set-point: it is stopped like one we
                // drove, not left to ArduPilot's 3 s GUIDED timeout.
                let unknown_set_point = usable && self.session.last_sent.is_none();
                if self.session.driving || unknown_set_point {
                    self.session.driving = false;
                    self.session.zero_until_ns = now + self.timing.stop_repeat;
                    if usable {
                        out.push(self.set_point(now, Twist::ZERO));
                        self.session.last_sent_ns = Some(now);
                        self.session.last_sent = Some(Twist::ZERO);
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
                    // On change, at most at the link's command rate; unchanged, as a keep-alive
                    // while moving (a standing rover needs none: the GUIDED timeout only stops it).
                    let s = &self.session;
                    let since = s.last_sent_ns.map_or(u64::MAX, |t| elapsed(now, t));
                    let changed = s.last_sent.is_none_or(|l| {
                        (l.v - twist.v).abs() > SET_POINT_DEADBAND || (l.omega - twist.omega).abs() > SET_POINT_DEADBAND
                    });
                    let moving_target = s.last_sent.is_some_and(moving);
                    // A new zero is repeated at the resend period (within the link's rate) until
                    // `zero_until`, like a stop.
                    let repeat_zero = !moving(twist)
                        && now < s.zero_until_ns
                        && since >= self.timing.resend.max(self.min_command_interval);
                    let send = (changed && since >= self.min_command_interval)
                        || (moving_target && since >= self.keep_alive)
                        || repeat_zero;
                    if send {
                        out.push(self.set_point(now, twist));
                        let s = &mut self.session;
                        // A new zero is repeated for a while, like a stop (UDP may drop one).
                        if !moving(twist) && s.last_sent.is_some_and(moving) {
                            s.zero_until_ns = now + self.timing.stop_repeat;
                        }
                        s.last_sent_ns = Some(now);
                        s.last_sent = Some(twist);
                        s.last_seq = Some(seq);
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
            // The parameter check has its own test below.
            link: MavlinkHalConfig {
                arm,
                set_guided,
                vehicle_check: false,
                ..MavlinkHalConfig::new("udpout:127.0.0.1:5760", 2)
            },
            params: RobotParams::default(),
            sensing_range: 2.0,
            frame: MapFrame::Local(None),
            start: None,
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
        // The autopilot's clock runs with the test's.
        let ms = (t / MS) as u32;
        v.handle(t, &hb(mode, armed), None);
        v.handle(t, &ekf(0x33F), None);
        v.handle(t, &MavMessage::ATTITUDE(apm::ATTITUDE_DATA { time_boot_ms: ms, ..Default::default() }), None);
        let MavMessage::LOCAL_POSITION_NED(p) = position(1.0, 2.0, 0.0, 0.0) else { unreachable!() };
        v.handle(t, &MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA { time_boot_ms: ms, ..p }), None);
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
        // The same command again (a new sequence number, the same twist) is no change: it is
        // repeated only as the keep-alive, 1 s after it was sent.
        for t in [50, 300, 1000] {
            let out = feed(&mut v, t * MS, rover_mode::GUIDED, true, drive(4 + t as u32));
            assert!(out.is_empty(), "{t} ms: {out:?}");
        }
        let out = feed(&mut v, 1010 * MS, rover_mode::GUIDED, true, drive(5));
        assert_eq!(out.len(), 1, "keep-alive");
        // New commands faster than the 10 Hz of a network link: the newest goes out 100 ms
        // after the last one.
        let fast = |seq, v| Some((seq, Desired::Drive(Twist::new(v, 0.0))));
        assert!(feed(&mut v, 1050 * MS, rover_mode::GUIDED, true, fast(20, 0.1)).is_empty());
        assert!(feed(&mut v, 1100 * MS, rover_mode::GUIDED, true, fast(22, 0.2)).is_empty());
        let out = feed(&mut v, 1110 * MS, rover_mode::GUIDED, true, fast(22, 0.2));
        assert!(matches!(&out[..], [MavMessage::SET_POSITION_TARGET_LOCAL_NED(p)] if p.vx == 0.2), "{out:?}");
        // Stop: zero velocity and HOLD; still healthy (our own HOLD).
        let out = feed(&mut v, 1115 * MS, rover_mode::GUIDED, true, Some((6, Desired::Stop)));
        assert!(matches!(&out[0], MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) if p.vx == 0.0 && p.yaw_rate == 0.0));
        assert!(matches!(&out[1], MavMessage::SET_MODE(m) if m.custom_mode == rover_mode::HOLD));
        // Repeated for a while (zero and HOLD), in case a datagram is lost.
        let out = feed(&mut v, 1220 * MS, rover_mode::GUIDED, true, Some((6, Desired::Stop)));
        assert_eq!(out.len(), 2, "{out:?}");
        let out = feed(&mut v, 1700 * MS, rover_mode::HOLD, true, Some((6, Desired::Stop)));
        assert!(out.is_empty(), "{out:?}");
        let out = feed(&mut v, 2200 * MS, rover_mode::HOLD, true, Some((6, Desired::Stop)));
        assert!(out.is_empty());
        assert_eq!(v.health(2200 * MS), Health::Ok);
        // A zero command stays in HOLD; a moving one asks for GUIDED again.
        let out = feed(&mut v, 2300 * MS, rover_mode::HOLD, true, Some((8, Desired::Drive(Twist::ZERO))));
        assert!(out.is_empty());
        let out = feed(&mut v, 2400 * MS, rover_mode::HOLD, true, drive(10));
        assert_eq!(commands(&out), vec![(apm::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 15.0)]);
    }

    #[test]
    fn a_standing_rover_gets_no_set_points_beyond_the_stop_repeat() {
        // The loop's zero commands while the leader waits for a goal: one zero after driving,
        // repeated every 100 ms for `stop_repeat` (one lost datagram must not leave the rover
        // on its last speed until GUID_TIMEOUT), then silence (ArduPilot's GUIDED timeout only
        // stops a stopped rover).
        let mut v = vehicle(true, true);
        let zero = |seq| Some((seq, Desired::Drive(Twist::ZERO)));
        feed(&mut v, 0, rover_mode::GUIDED, true, Some((1, Desired::Drive(Twist::new(0.2, 0.0)))));
        let mut sent = Vec::new();
        for k in 1..=300u32 {
            let t = u64::from(k) * 10 * MS;
            let out = feed(&mut v, t, rover_mode::GUIDED, true, zero(1 + k));
            for m in &out {
                if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) = m {
                    assert_eq!((p.vx, p.yaw_rate), (0.0, 0.0));
                    sent.push(t / MS);
                }
            }
        }
        // 3 s of 100 Hz zeros: the first at 100 ms (the link's 10 Hz after the moving one),
        // then every 100 ms until 0.5 s after it, then nothing.
        assert_eq!(sent, [100, 200, 300, 400, 500], "zero set-points (ms) in 3 s of standing");
    }

    #[test]
    fn a_serial_link_sends_at_most_its_rate() {
        let mut spec = spec(true, true);
        spec.link = MavlinkHalConfig { vehicle_check: false, ..MavlinkHalConfig::new("serial:/dev/ttyUSB0:57600", 2) };
        let mut v = Vehicle::new(spec, Timing::from_options(&LinkOptions::default()), 250, 0);
        let mut sent = 0;
        // 10 s of a command that changes every 10 ms.
        for k in 0..1000u32 {
            let tw = Twist::new(0.2 + 0.01 * f64::from(k % 7), 0.0);
            let out = feed(&mut v, u64::from(k) * 10 * MS, rover_mode::GUIDED, true, Some((k + 1, Desired::Drive(tw))));
            sent += out.iter().filter(|m| matches!(m, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))).count();
        }
        assert!((28..=31).contains(&sent), "{sent} set-points in 10 s at the serial default of 3 Hz");
    }

    #[test]
    fn a_first_pose_far_from_the_start_refuses_the_vehicle_for_good() {
        // The feed puts the vehicle at north 1, east 2, facing north: map (2, 1, pi/2).
        let mut near = spec(true, true);
        near.start = Some(Pose::new(2.5, 1.0, 1.3));
        let mut v = Vehicle::new(near, Timing::from_options(&LinkOptions::default()), 250, 0);
        let out = feed(&mut v, 0, rover_mode::MANUAL, false, None);
        assert_eq!(
            commands(&out).last().map(|c| c.0),
            Some(apm::MavCmd::MAV_CMD_DO_SET_MODE),
            "within 1 m and 0.5 rad"
        );
        let mut far = spec(true, true);
        far.start = Some(Pose::new(2.0, 3.5, core::f64::consts::FRAC_PI_2));
        let mut v = Vehicle::new(far, Timing::from_options(&LinkOptions::default()), 250, 0);
        for k in 0..20 {
            let out =
                feed(&mut v, k * 100 * MS, rover_mode::MANUAL, false, Some((1, Desired::Drive(Twist::new(0.3, 0.0)))));
            assert!(out.iter().all(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)), "{out:?}");
            assert_eq!(v.health(k * 100 * MS), Health::Refused);
        }
        let reason = v.refused.as_deref().unwrap();
        assert!(
            reason.contains("2.50 m")
                && reason.contains("(2.00, 1.00, 1.57 rad)")
                && reason.contains("(2.00, 3.50, 1.57 rad)"),
            "{reason}"
        );
    }

    #[test]
    fn a_geodetic_frame_waits_for_the_ekf_origin_and_asks_for_it() {
        let origin = GeoPoint { lat: 47.397742, lon: 8.545594, alt: 488.0 };
        let mut geo = spec(true, true);
        geo.frame = MapFrame::Geodetic(origin);
        let mut v = Vehicle::new(geo, Timing::from_options(&LinkOptions::default()), 250, 0);
        let out = feed(&mut v, 0, rover_mode::MANUAL, false, None);
        let asked = |out: &[MavMessage]| {
            out.iter().any(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == apm::MavCmd::MAV_CMD_REQUEST_MESSAGE && c.param1 == 49.0))
        };
        assert!(asked(&out), "GPS_GLOBAL_ORIGIN requested: {out:?}");
        assert_eq!(v.health(0), Health::NotReady, "no frame without the origin");
        assert!(v.handle(10 * MS, &position(1.0, 2.0, 0.0, 0.0), None).is_none(), "no state without the origin");
        assert!(!asked(&feed(&mut v, 500 * MS, rover_mode::MANUAL, false, None)), "not again within the retry");
        assert!(asked(&feed(&mut v, 2100 * MS, rover_mode::MANUAL, false, None)), "again after it");
        // The vehicle's origin 10 m north of the map's: its LOCAL_NED (1, 2) is map (2, 11).
        let home = crate::geo::ardupilot_offset(origin, 10.0, 0.0);
        v.handle(2200 * MS, &messages::gps_global_origin(home), None);
        let MavMessage::LOCAL_POSITION_NED(p) = position(1.0, 2.0, 0.0, 0.0) else { unreachable!() };
        let p = MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA { time_boot_ms: 2210, ..p });
        let s = v.handle(2210 * MS, &p, None).expect("a state");
        assert!((s.pose.x - 2.0).abs() < 0.01 && (s.pose.y - 11.0).abs() < 0.02, "{:?}", s.pose);
    }

    #[test]
    fn parameters_are_read_before_arming_and_limit_the_set_points() {
        let mut checked = spec(true, true);
        checked.link.vehicle_check = true;
        let mut v = Vehicle::new(checked, Timing::from_options(&LinkOptions::default()), 250, 0);
        let out = feed(&mut v, 0, rover_mode::GUIDED, false, None);
        let reads = out.iter().filter(|m| matches!(m, MavMessage::PARAM_REQUEST_READ(_))).count();
        assert_eq!(reads, 34, "{out:?}");
        assert!(commands(&out).iter().all(|c| c.0 != apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), "not armed before");
        assert_eq!(v.health(0), Health::NotReady);
        let param = |name: &str, value: f32| {
            MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
                param_value: value,
                param_id: name.into(),
                ..Default::default()
            })
        };
        for n in 1..=16 {
            let f = match n {
                1 => 73.0,
                3 => 74.0,
                _ => 0.0,
            };
            v.handle(10 * MS, &param(&format!("SERVO{n}_FUNCTION"), f), None);
        }
        v.handle(10 * MS, &param("ATC_STR_RAT_MAX", 90.0), None);
        v.handle(10 * MS, &param("WP_SPEED", 0.25), None);
        let out = feed(&mut v, 20 * MS, rover_mode::GUIDED, false, None);
        assert!(commands(&out).contains(&(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)), "{out:?}");
        feed(&mut v, 30 * MS, rover_mode::GUIDED, true, None);
        assert_eq!(v.health(30 * MS), Health::Ok);
        // 0.4 m/s at 2 rad/s is scaled to the 90 deg/s and 0.25 m/s of the vehicle.
        let out = feed(&mut v, 40 * MS, rover_mode::GUIDED, true, Some((1, Desired::Drive(Twist::new(0.4, 2.0)))));
        let Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(p)) = out.last() else { panic!("{out:?}") };
        let scale = (90f64.to_radians() / 2.0).min(0.25 / 0.4);
        assert!(
            (f64::from(p.vx) - 0.4 * scale).abs() < 1e-6 && (f64::from(p.yaw_rate) + 2.0 * scale).abs() < 1e-6,
            "{p:?}"
        );
        // With SET_ATTITUDE_TARGET, a throttle of 1 is WP_SPEED: 0.2 m/s is 0.8 of 0.25 m/s.
        v.spec.link.command = CommandMessage::AttitudeTarget;
        let MavMessage::SET_ATTITUDE_TARGET(a) = v.set_point(50 * MS, Twist::new(0.2, 0.0)) else { panic!() };
        assert!((a.thrust - 0.8).abs() < 1e-6, "{a:?}");
        // Before the parameters are known, no throttle.
        let mut unchecked = vehicle(true, true);
        unchecked.spec.link.command = CommandMessage::AttitudeTarget;
        let MavMessage::SET_ATTITUDE_TARGET(a) = unchecked.set_point(0, Twist::new(0.2, 0.0)) else { panic!() };
        assert_eq!(a.thrust, 0.0);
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

    /// Our vehicle in GUIDED and armed by us (at 0 to 300 ms), as `handshake` leaves it.
    fn automated() -> Vehicle {
        let mut v = vehicle(true, true);
        feed(&mut v, 0, rover_mode::MANUAL, false, None);
        v.handle(50 * MS, &ack(apm::MavCmd::MAV_CMD_DO_SET_MODE, apm::MavResult::MAV_RESULT_ACCEPTED), None);
        feed(&mut v, 100 * MS, rover_mode::GUIDED, false, None);
        v.handle(150 * MS, &ack(apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, apm::MavResult::MAV_RESULT_ACCEPTED), None);
        feed(&mut v, 300 * MS, rover_mode::GUIDED, true, None);
        assert_eq!(v.health(300 * MS), Health::Ok);
        v
    }

    /// Every mode change and arming command sent from `from` s to `to` s of heartbeats in
    /// `mode` (armed or not) with a moving command, 100 ms apart.
    fn automation_sent(v: &mut Vehicle, from: u64, to: u64, mode: u32, armed: bool) -> Vec<apm::MavCmd> {
        let drive = Some((9, Desired::Drive(Twist::new(0.3, 0.0))));
        (from * 10..to * 10)
            .flat_map(|k| commands(&feed(v, k * 100 * MS, mode, armed, drive)))
            .map(|c| c.0)
            .filter(|c| *c != apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
            .collect()
    }

    #[test]
    fn a_link_loss_does_not_undo_someone_elses_mode_or_disarm() {
        // A pilot switches to MANUAL, then the link drops for 3 s: when it returns, the rover is
        // neither switched back to GUIDED nor armed again.
        let mut v = automated();
        assert!(automation_sent(&mut v, 1, 2, rover_mode::MANUAL, true).is_empty());
        let mut out = Vec::new();
        v.tick(5 * S, None, &mut out);
        assert_eq!(v.health(5 * S), Health::LinkLost);
        assert!(automation_sent(&mut v, 5, 15, rover_mode::MANUAL, false).is_empty());
        assert_eq!(v.health(15 * S), Health::NotReady);
        // A failsafe during the loss (GUIDED before it, HOLD after it, not ours) is kept too.
        let mut v = automated();
        v.tick(3 * S, None, &mut out);
        assert_eq!(v.health(3 * S), Health::LinkLost);
        assert!(automation_sent(&mut v, 3, 13, rover_mode::HOLD, true).is_empty());
        assert_eq!(v.health(13 * S), Health::NotReady);
        // Someone who switches it back to GUIDED and arms it gives it back to the fleet.
        assert!(automation_sent(&mut v, 13, 14, rover_mode::GUIDED, true).is_empty());
        assert_eq!(v.health(14 * S), Health::Ok);
    }

    #[test]
    fn a_rebooted_autopilot_is_set_up_again() {
        // Taken over by a pilot (MANUAL), then the autopilot reboots: its clock starts again, and
        // the rover is switched to GUIDED as at start.
        let mut v = automated();
        assert!(automation_sent(&mut v, 1, 2, rover_mode::MANUAL, false).is_empty());
        let mut out = Vec::new();
        v.tick(5 * S, None, &mut out);
        v.handle(8 * S, &hb(rover_mode::MANUAL, false), None);
        v.handle(8 * S, &MavMessage::ATTITUDE(apm::ATTITUDE_DATA { time_boot_ms: 500, ..Default::default() }), None);
        let sent = automation_sent(&mut v, 8, 9, rover_mode::MANUAL, false);
        assert_eq!(sent, [apm::MavCmd::MAV_CMD_DO_SET_MODE], "GUIDED asked again (then its ACK is awaited)");
    }

    #[test]
    fn a_vehicle_found_in_guided_is_stopped_by_a_stop() {
        // A restarted HAL finds the rover in GUIDED, maybe on an old set-point: a stop sends zero
        // (and HOLD), repeated, rather than leaving it to the 3 s GUIDED timeout.
        let mut v = vehicle(false, false);
        let out = feed(&mut v, 0, rover_mode::GUIDED, true, Some((1, Desired::Stop)));
        assert!(matches!(&out[0], MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) if p.vx == 0.0 && p.yaw_rate == 0.0));
        assert!(matches!(&out[1], MavMessage::SET_MODE(m) if m.custom_mode == rover_mode::HOLD), "{out:?}");
        let out = feed(&mut v, 100 * MS, rover_mode::GUIDED, true, Some((1, Desired::Stop)));
        assert!(!out.is_empty(), "repeated");
        // Not in GUIDED: nothing to stop (and no set-point is taken anyway).
        let mut v = vehicle(false, false);
        assert!(feed(&mut v, 0, rover_mode::MANUAL, true, Some((1, Desired::Stop))).is_empty());
    }

    #[test]
    fn ekf_reports_that_stop_coming_make_the_vehicle_not_ready() {
        let mut v = automated();
        for k in 4..=50u64 {
            let t = k * 100 * MS;
            v.handle(t, &hb(rover_mode::GUIDED, true), None);
            let ms = (t / MS) as u32;
            v.handle(t, &MavMessage::ATTITUDE(apm::ATTITUDE_DATA { time_boot_ms: ms, ..Default::default() }), None);
            let MavMessage::LOCAL_POSITION_NED(p) = position(1.0, 2.0, 0.0, 0.0) else { unreachable!() };
            v.handle(t, &MavMessage::LOCAL_POSITION_NED(apm::LOCAL_POSITION_NED_DATA { time_boot_ms: ms, ..p }), None);
        }
        // The last report came at 300 ms: ready within two stream retries (4 s), not after.
        assert_eq!(v.health(4300 * MS), Health::Ok);
        assert_eq!(v.health(4400 * MS), Health::NotReady);
    }

    #[test]
    fn a_link_loss_keeps_our_own_hold() {
        // Stopped in our own HOLD, link lost for 3 s: the next moving command asks for GUIDED.
        let mut v = automated();
        feed(&mut v, 400 * MS, rover_mode::GUIDED, true, Some((1, Desired::Drive(Twist::new(0.3, 0.0)))));
        let out = feed(&mut v, 600 * MS, rover_mode::GUIDED, true, Some((2, Desired::Stop)));
        assert!(out.iter().any(|m| matches!(m, MavMessage::SET_MODE(m) if m.custom_mode == rover_mode::HOLD)));
        let mut out = Vec::new();
        v.tick(4 * S, None, &mut out);
        assert_eq!(v.health(4 * S), Health::LinkLost);
        let sent = automation_sent(&mut v, 5, 6, rover_mode::HOLD, true);
        assert_eq!(sent, [apm::MavCmd::MAV_CMD_DO_SET_MODE], "GUIDED asked once (then its ACK is awaited)");
    }

    #[test]
    fn the_start_is_checked_on_the_first_pose_after_the_ekf_is_ready() {
        // Before the EKF is ready, the pose is 2.5 m from the start (still converging); the first
        // pose after agrees: the vehicle is not refused.
        let mut near = spec(true, true);
        near.start = Some(Pose::new(2.0, 1.0, core::f64::consts::FRAC_PI_2));
        let mut v = Vehicle::new(near, Timing::from_options(&LinkOptions::default()), 250, 0);
        v.handle(0, &hb(rover_mode::MANUAL, false), None);
        v.handle(0, &attitude(0.0, 0.0), None);
        v.handle(0, &ekf(0x81), None);
        v.handle(0, &position(1.0, 4.5, 0.0, 0.0), None);
        assert_eq!(v.refused, None);
        v.handle(10 * MS, &ekf(0x33F), None);
        v.handle(20 * MS, &position(1.0, 2.0, 0.0, 0.0), None);
        let mut out = Vec::new();
        v.tick(20 * MS, None, &mut out);
        assert_eq!(v.refused, None);
        assert_eq!(commands(&out).last().map(|c| c.0), Some(apm::MavCmd::MAV_CMD_DO_SET_MODE));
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
