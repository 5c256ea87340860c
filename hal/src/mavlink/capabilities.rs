//! What an ArduPilot Rover says about itself, read with PARAM_REQUEST_READ before it is armed:
//! how it steers, how fast its own controller lets it turn, how fast GUIDED lets it go.
//!
//! - Skid steering: some `SERVOn_FUNCTION` is 73 (ThrottleLeft) and another 74 (ThrottleRight).
//!   Without both the vehicle steers like a car (ground steering, function 26): it cannot turn
//!   in place, which the formation laws ask for, and it is refused.
//! - `ATC_STR_RAT_MAX` (deg/s, 0: no limit): the turn rate its steering controller allows.
//! - `WP_SPEED` (m/s, 0: the default of 2 m/s): the cap of GUIDED velocity set-points.
//!
//! `SERVO1..16_FUNCTION` exist on every board, 17 to 32 only on large ones (and SITL): those
//! are asked for too but not waited on beyond [`OPTIONAL_WAIT_NS`].

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};

/// Servo function: left throttle of a skid-steering vehicle.
pub const THROTTLE_LEFT: u16 = 73;
/// Servo function: right throttle of a skid-steering vehicle.
pub const THROTTLE_RIGHT: u16 = 74;
/// Servo channels every ArduPilot board has.
const REQUIRED_SERVOS: usize = 16;
/// Servo channels of large boards.
const ALL_SERVOS: usize = 32;
/// After the required answers, channels 17 to 32 are waited on this long, ns.
pub const OPTIONAL_WAIT_NS: u64 = 1_000_000_000;
/// ArduPilot Rover's WP_SPEED when the parameter is 0, m/s.
const DEFAULT_WP_SPEED: f64 = 2.0;

/// A parameter the backend asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Param {
    Servo(usize),
    SteerRateMax,
    WpSpeed,
}

impl Param {
    fn name(self) -> String {
        match self {
            Param::Servo(n) => format!("SERVO{n}_FUNCTION"),
            Param::SteerRateMax => "ATC_STR_RAT_MAX".to_string(),
            Param::WpSpeed => "WP_SPEED".to_string(),
        }
    }

    fn parse(name: &str) -> Option<Self> {
        match name {
            "ATC_STR_RAT_MAX" => Some(Param::SteerRateMax),
            "WP_SPEED" => Some(Param::WpSpeed),
            _ => {
                let n: usize = name.strip_prefix("SERVO")?.strip_suffix("_FUNCTION")?.parse().ok()?;
                (1..=ALL_SERVOS).contains(&n).then_some(Param::Servo(n))
            }
        }
    }
}

/// How the vehicle may be driven, once known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Turn-rate limit of its steering controller, rad/s (infinite: none).
    pub turn_rate: f64,
    /// Speed cap of GUIDED velocity set-points, m/s.
    pub speed: f64,
}

impl Limits {
    /// `twist` scaled down (curvature kept, so the path is the same, only slower) to the
    /// limits.
    pub fn clamp(&self, twist: formation_control::kinematics::Twist) -> formation_control::kinematics::Twist {
        let mut scale: f64 = 1.0;
        if twist.omega.abs() > self.turn_rate {
            scale = scale.min(self.turn_rate / twist.omega.abs());
        }
        if twist.v.abs() > self.speed {
            scale = scale.min(self.speed / twist.v.abs());
        }
        formation_control::kinematics::Twist { v: twist.v * scale, omega: twist.omega * scale }
    }
}

/// The outcome of reading the parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Still asking.
    Pending,
    /// Skid steering, with these limits.
    Usable(Limits),
    /// Not drivable by the formation laws; the reason says what to change.
    Refused(String),
}

/// The parameter answers of one session.
#[derive(Debug, Clone)]
pub struct Capabilities {
    servos: [Option<u16>; ALL_SERVOS],
    steer_rate_max_deg: Option<f64>,
    wp_speed: Option<f64>,
    requested_ns: Option<u64>,
    first_request_ns: Option<u64>,
    required_done_ns: Option<u64>,
}

impl Default for Capabilities {
    fn default() -> Self {
        Self {
            servos: [None; ALL_SERVOS],
            steer_rate_max_deg: None,
            wp_speed: None,
            requested_ns: None,
            first_request_ns: None,
            required_done_ns: None,
        }
    }
}

impl Capabilities {
    fn missing(&self, optional: bool) -> impl Iterator<Item = Param> + '_ {
        let servos = if optional { ALL_SERVOS } else { REQUIRED_SERVOS };
        (1..=servos)
            .filter(|&n| self.servos[n - 1].is_none())
            .map(Param::Servo)
            .chain(self.steer_rate_max_deg.is_none().then_some(Param::SteerRateMax))
            .chain(self.wp_speed.is_none().then_some(Param::WpSpeed))
    }

    /// Takes in a PARAM_VALUE from the vehicle at `now`.
    pub fn on_param(&mut self, now: u64, p: &apm::PARAM_VALUE_DATA) {
        let Some(param) = p.param_id.to_str().ok().and_then(Param::parse) else { return };
        let v = f64::from(p.param_value);
        if !v.is_finite() {
            return;
        }
        match param {
            Param::Servo(n) => self.servos[n - 1] = Some(v.max(0.0) as u16),
            Param::SteerRateMax => self.steer_rate_max_deg = Some(v),
            Param::WpSpeed => self.wp_speed = Some(v),
        }
        if self.required_done_ns.is_none() && self.missing(false).next().is_none() {
            self.required_done_ns = Some(now);
        }
    }

    /// The PARAM_REQUEST_READs due at `now` (everything not answered, every `retry_ns`).
    pub fn requests(&mut self, now: u64, retry_ns: u64, target: (u8, u8), out: &mut Vec<MavMessage>) {
        if self.requested_ns.is_some_and(|t| now.saturating_sub(t) < retry_ns) {
            return;
        }
        let missing: Vec<Param> = self.missing(true).collect();
        if missing.is_empty() {
            return;
        }
        self.requested_ns = Some(now);
        self.first_request_ns.get_or_insert(now);
        for p in missing {
            out.push(MavMessage::PARAM_REQUEST_READ(apm::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: target.0,
                target_component: target.1,
                param_id: p.name().as_str().into(),
            }));
        }
    }

    /// What is known at `now`; `give_up_ns` after the first request without the required
    /// answers, the vehicle is refused.
    pub fn verdict(&self, now: u64, give_up_ns: u64, robot: &str) -> Verdict {
        let functions = || self.servos.iter().flatten();
        let skid = functions().any(|&f| f == THROTTLE_LEFT) && functions().any(|&f| f == THROTTLE_RIGHT);
        let Some(done) = self.required_done_ns else {
            return match self.first_request_ns {
                Some(t) if now.saturating_sub(t) > give_up_ns => Verdict::Refused(format!(
                    "robot `{robot}`: the vehicle did not answer PARAM_REQUEST_READ for {} within {:.0} s: its steering cannot be checked (an ArduPilot Rover answers; set `vehicle_check = false` in the robot's `hal` only if you checked it yourself)",
                    self.missing(false).map(Param::name).collect::<Vec<_>>().join(", "),
                    give_up_ns as f64 * 1e-9
                )),
                _ => Verdict::Pending,
            };
        };
        if !skid && self.missing(true).next().is_some() && now.saturating_sub(done) < OPTIONAL_WAIT_NS {
            return Verdict::Pending;
        }
        if !skid {
            return Verdict::Refused(format!(
                "robot `{robot}`: the vehicle steers like a car (no SERVOn_FUNCTION is 73 ThrottleLeft and 74 ThrottleRight): it cannot turn in place as the formation laws ask. Configure skid steering on the vehicle: SERVO1_FUNCTION = 73, SERVO3_FUNCTION = 74 (the outputs wired to the left and right motors), then reboot it"
            ));
        }
        let rate = self.steer_rate_max_deg.unwrap_or(0.0);
        let speed = self.wp_speed.unwrap_or(0.0);
        Verdict::Usable(Limits {
            turn_rate: if rate > 0.0 { rate.to_radians() } else { f64::INFINITY },
            speed: if speed > 0.0 { speed } else { DEFAULT_WP_SPEED },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_control::kinematics::Twist;

    fn value(name: &str, v: f32) -> apm::PARAM_VALUE_DATA {
        apm::PARAM_VALUE_DATA {
            param_value: v,
            param_id: name.into(),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_INT16,
            ..Default::default()
        }
    }

    fn answer_all(c: &mut Capabilities, now: u64, servo: impl Fn(usize) -> f32, upto: usize) {
        for n in 1..=upto {
            c.on_param(now, &value(&format!("SERVO{n}_FUNCTION"), servo(n)));
        }
        c.on_param(now, &value("ATC_STR_RAT_MAX", 120.0));
        c.on_param(now, &value("WP_SPEED", 0.0));
    }

    #[test]
    fn skid_steering_is_found_and_limits_are_read() {
        let mut c = Capabilities::default();
        let mut out = Vec::new();
        c.requests(0, 1_000_000_000, (2, 1), &mut out);
        assert_eq!(out.len(), 34, "32 servo functions and two limits");
        out.clear();
        c.requests(500_000_000, 1_000_000_000, (2, 1), &mut out);
        assert!(out.is_empty(), "not again within the retry");
        assert_eq!(c.verdict(0, 10_000_000_000, "r"), Verdict::Pending);
        answer_all(
            &mut c,
            10,
            |n| {
                if n == 1 {
                    73.0
                } else if n == 3 {
                    74.0
                } else {
                    0.0
                }
            },
            16,
        );
        let Verdict::Usable(l) = c.verdict(20, 10_000_000_000, "r") else { panic!("{:?}", c.verdict(20, 0, "r")) };
        assert!((l.turn_rate - 120f64.to_radians()).abs() < 1e-12 && l.speed == 2.0, "{l:?}");
        // The clamp keeps the curvature: 3.99 rad/s at 0.2 m/s becomes 2.09 rad/s at 0.105 m/s.
        let t = l.clamp(Twist::new(0.2, 3.99));
        assert!((t.omega - 120f64.to_radians()).abs() < 1e-9 && (t.v / t.omega - 0.2 / 3.99).abs() < 1e-12, "{t:?}");
        assert_eq!(l.clamp(Twist::new(0.3, 0.5)), Twist::new(0.3, 0.5));
    }

    #[test]
    fn a_car_is_refused_with_how_to_configure_skid_steering() {
        let mut c = Capabilities::default();
        c.requests(0, 1_000_000_000, (2, 1), &mut Vec::new());
        // A small board: channels 1 to 16 only, ground steering on 1, throttle on 3.
        answer_all(
            &mut c,
            0,
            |n| {
                if n == 1 {
                    26.0
                } else if n == 3 {
                    70.0
                } else {
                    0.0
                }
            },
            16,
        );
        assert_eq!(c.verdict(500_000_000, 10_000_000_000, "r"), Verdict::Pending, "waits for 17..32");
        let Verdict::Refused(why) = c.verdict(1_100_000_000, 10_000_000_000, "r") else { panic!() };
        assert!(why.contains("steers like a car") && why.contains("SERVO1_FUNCTION = 73"), "{why}");
        // Silence is refused too, after the give-up time.
        let mut silent = Capabilities::default();
        silent.requests(0, 1_000_000_000, (2, 1), &mut Vec::new());
        assert_eq!(silent.verdict(5_000_000_000, 10_000_000_000, "r"), Verdict::Pending);
        assert!(
            matches!(silent.verdict(10_500_000_000, 10_000_000_000, "r"), Verdict::Refused(w) if w.contains("did not answer"))
        );
    }
}
