//! A simulated ArduPilot Rover speaking the MAVLink subset the MAVLink backend uses, to test
//! the backend (and the daemon) without hardware or SITL.
//!
//! What it imitates: HEARTBEAT (type GROUND_ROVER, autopilot ARDUPILOTMEGA, 1 Hz, custom mode,
//! armed and custom-mode flags); modes MANUAL (the boot mode), HOLD and GUIDED by
//! MAV_CMD_DO_SET_MODE (acknowledged) or SET_MODE (not acknowledged, as ArduPilot's ACK carries
//! command id 11, no MAV_CMD); arming by MAV_CMD_COMPONENT_ARM_DISARM, refused with
//! MAV_RESULT_FAILED and a "PreArm" STATUSTEXT before the EKF is ready (GUIDED too, as it needs
//! a position); EKF_STATUS_REPORT that turns ready after `ekf_ready_after_s`;
//! MAV_CMD_SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED, ATTITUDE and EKF_STATUS_REPORT, capped
//! at `rate_cap_hz` (nothing is streamed unrequested besides HEARTBEAT); SET_POSITION_TARGET_LOCAL_NED
//! (forward velocity and yaw rate, BODY or LOCAL frames) and SET_ATTITUDE_TARGET (yaw rate and
//! throttle times WP_SPEED, 2 m/s when it is 0) taken only in GUIDED and armed, silently ignored otherwise; a
//! mask that does not ignore acceleration (or uses position) is rejected with a STATUSTEXT; the
//! last set-point is held for `guided_timeout_s`, then the rover stops with ArduPilot's warning
//! "target not received last 3secs, stopping".
//!
//! Its place on the Earth, as ArduPilot's: an EKF origin (`ekf_origin`, by default its home),
//! about which LOCAL_NED is measured; GPS_GLOBAL_ORIGIN when the EKF gets its position and on
//! MAV_CMD_REQUEST_MESSAGE (acknowledged before that too, with nothing sent, as ArduPilot does);
//! GLOBAL_POSITION_INT by ArduPilot's own flat-earth rule about the EKF origin
//! ([`formation_hal::geo::ardupilot_offset`]).
//!
//! Its parameters, answered to PARAM_REQUEST_READ as ArduPilot does: SERVO1..16_FUNCTION (skid
//! steering 73/74 on outputs 1 and 3, or a car's 26/70), ATC_STR_RAT_MAX and WP_SPEED, which
//! also limit what it does: its turn rate is capped at ATC_STR_RAT_MAX, its speed at WP_SPEED,
//! and a car turns no tighter than its radius (not at all when standing).
//!
//! Physics: [`plant::Plant`], the drive half of the spec §8 pipeline (wheel map, wheel-speed
//! saturation, wheel-acceleration ramp, exact unicycle integration) at `step_hz`, in the
//! rover's own local frame: x east and y north of its EKF origin.
//!
//! Transport: any URL of [`formation_hal::mavlink::Endpoint`]; `udpin:` serves every client
//! that talks to it. Several rovers may share one endpoint ([`run_sim_rovers`]), as vehicles
//! behind mavlink-router do.

pub mod plant;
pub mod vehicle;

#[cfg(test)]
mod tests;

use formation_config::{GeoPoint, MapFrame};
use formation_control::angle::wrap;
use formation_control::kinematics::Pose;
use formation_control::params::RobotParams;
use formation_hal::clock::{now_ns, secs_to_ns};
use formation_hal::geo::{MapProjection, VehicleFrame, ardupilot_offset};
use formation_hal::mavlink::messages::rover_mode;
use formation_hal::mavlink::{Endpoint, TransportError};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
pub use vehicle::SimVehicle;

/// ArduPilot SITL's default home (CMAC, Canberra), the EKF origin of a rover placed nowhere else.
pub const SITL_HOME: GeoPoint = GeoPoint { lat: -35.363_261, lon: 149.165_230, alt: 584.0 };

/// Receive wait of the simulator loop.
const POLL: Duration = Duration::from_millis(2);
/// A loop that falls further behind than this many steps drops the lost time.
const MAX_CATCH_UP_STEPS: u64 = 10;

/// How a simulated rover steers, as ArduPilot Rover's frame and servo functions say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Steering {
    /// Skid steering: SERVO1_FUNCTION = 73 (ThrottleLeft), SERVO3_FUNCTION = 74
    /// (ThrottleRight); turns in place.
    Skid,
    /// Car-like: SERVO1_FUNCTION = 26 (GroundSteering), SERVO3_FUNCTION = 70 (Throttle); turns
    /// no tighter than this radius, m, and not at all when standing.
    Car {
        /// Tightest turn, m.
        min_turn_radius: f64,
    },
}

/// Settings of one simulated rover.
#[derive(Debug, Clone, PartialEq)]
pub struct SimRoverOptions {
    /// Endpoint URL, typically `udpin:127.0.0.1:PORT`.
    pub url: String,
    /// Its system id.
    pub system_id: u8,
    /// Its component id (1, the autopilot).
    pub component_id: u8,
    /// The EKF reports a usable position this long after boot, s (ArduPilot on hardware: ~40 s).
    pub ekf_ready_after_s: f64,
    /// Highest stream rate served, Hz (ArduPilot: 25 on most links).
    pub rate_cap_hz: f64,
    /// A GUIDED set-point is held this long, then the rover stops, s (ArduPilot GUID_TIMEOUT).
    pub guided_timeout_s: f64,
    /// Physics and telemetry step rate, Hz.
    pub step_hz: f64,
    /// Heartbeat rate, Hz.
    pub heartbeat_hz: f64,
    /// Mode at boot (ArduPilot Rover: MANUAL).
    pub initial_mode: u32,
    /// Pose at boot in the rover's local frame: x east and y north of its EKF origin, m, and
    /// the heading from east, counter-clockwise, rad.
    pub start: Pose,
    /// The EKF origin: LOCAL_NED is measured from it (ArduPilot: the first GPS fix, its home).
    pub ekf_origin: GeoPoint,
    /// Body, wheels and their limits.
    pub params: RobotParams,
    /// Write how the set-points arrived here as JSON when the simulator stops (the first
    /// rover's setting counts for a shared endpoint).
    pub stats_json: Option<std::path::PathBuf>,
    /// How it steers.
    pub steering: Steering,
    /// ATC_STR_RAT_MAX: the turn-rate limit of its steering controller, deg/s (0: none).
    pub steer_rate_max_deg: f64,
    /// WP_SPEED: the cap of GUIDED velocity set-points and the speed of full throttle of
    /// SET_ATTITUDE_TARGET, m/s (0: no cap, and 2 m/s of full throttle, ArduPilot's default).
    pub wp_speed: f64,
}

impl SimRoverOptions {
    /// A rover at `start` about the EKF origin [`SITL_HOME`] with the defaults: EKF ready after
    /// 2 s, 25 Hz cap, 3 s GUIDED timeout, 100 Hz steps, 1 Hz heartbeat, MANUAL at boot, skid
    /// steering, ArduPilot's defaults
    /// ATC_STR_RAT_MAX = 120 deg/s and WP_SPEED = 2 m/s.
    pub fn new(url: impl Into<String>, system_id: u8, start: Pose, params: RobotParams) -> Self {
        Self {
            url: url.into(),
            system_id,
            component_id: 1,
            ekf_ready_after_s: 2.0,
            rate_cap_hz: 25.0,
            guided_timeout_s: 3.0,
            step_hz: 100.0,
            heartbeat_hz: 1.0,
            initial_mode: rover_mode::MANUAL,
            start,
            ekf_origin: SITL_HOME,
            params,
            stats_json: None,
            steering: Steering::Skid,
            steer_rate_max_deg: 120.0,
            wp_speed: 2.0,
        }
    }

    /// The same rover booting at `home`, heading `heading` (from east, counter-clockwise, rad),
    /// with its EKF origin there (what ArduPilot does at its first fix).
    pub fn at_home(mut self, home: GeoPoint, heading: f64) -> Self {
        self.ekf_origin = home;
        self.start = Pose::new(0.0, 0.0, heading);
        self
    }

    /// Where the rover is at boot on the Earth.
    pub fn home(&self) -> GeoPoint {
        ardupilot_offset(self.ekf_origin, self.start.y, self.start.x)
    }

    fn check(&self) -> Result<(), String> {
        let positive = [
            ("rate_cap_hz", self.rate_cap_hz),
            ("guided_timeout_s", self.guided_timeout_s),
            ("step_hz", self.step_hz),
            ("heartbeat_hz", self.heartbeat_hz),
            ("wheel_radius", self.params.wheel_radius),
            ("track_width", self.params.track_width),
            ("max_wheel_speed", self.params.max_wheel_speed),
            ("max_wheel_accel", self.params.max_wheel_accel),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("sim rover {}: {name} = {v} must be finite and positive", self.system_id));
            }
        }
        if !(self.steer_rate_max_deg.is_finite() && self.steer_rate_max_deg >= 0.0) {
            return Err(format!("sim rover {}: ATC_STR_RAT_MAX must be finite and >= 0", self.system_id));
        }
        if !(self.wp_speed.is_finite() && self.wp_speed >= 0.0) {
            return Err(format!("sim rover {}: WP_SPEED must be finite and >= 0", self.system_id));
        }
        if let Steering::Car { min_turn_radius } = self.steering
            && !(min_turn_radius.is_finite() && min_turn_radius > 0.0)
        {
            return Err(format!("sim rover {}: the turn radius must be finite and positive", self.system_id));
        }
        if !(self.ekf_ready_after_s.is_finite() && self.ekf_ready_after_s >= 0.0) {
            return Err(format!("sim rover {}: ekf_ready_after_s must be finite and >= 0", self.system_id));
        }
        if !self.start.is_finite() {
            return Err(format!("sim rover {}: start pose must be finite", self.system_id));
        }
        let o = self.ekf_origin;
        if !(o.lat.is_finite() && o.lon.is_finite() && o.alt.is_finite()) || o.lat.abs() > 89.0 || o.lon.abs() > 180.0 {
            return Err(format!("sim rover {}: EKF origin {o:?} is not a point on the Earth", self.system_id));
        }
        if self.system_id == 0 {
            return Err("sim rover: system id 0 is the broadcast id".into());
        }
        Ok(())
    }
}

/// The URL a simulated rover serves so that a backend configured with `url` reaches it:
/// `udpout:H:P` -> `udpin:H:P`, `tcpout:H:P` -> `tcpin:H:P`, `udpin:H:P` -> `udpout:H:P` and
/// `tcpin:H:P` -> `tcpout:H:P` (a wildcard host becomes 127.0.0.1), `udpbcast:H:P` ->
/// `udpin:0.0.0.0:P`. `None` for serial ports and malformed URLs.
pub fn mirror_url(url: &str) -> Option<String> {
    let (scheme, rest) = url.split_once(':')?;
    let (host, port) = rest.rsplit_once(':')?;
    port.parse::<u16>().ok()?;
    let local = if host == "0.0.0.0" || host == "[::]" || host == "::" { "127.0.0.1" } else { host };
    match scheme {
        "udpout" => Some(format!("udpin:{host}:{port}")),
        "tcpout" => Some(format!("tcpin:{host}:{port}")),
        "udpin" => Some(format!("udpout:{local}:{port}")),
        "tcpin" => Some(format!("tcpout:{local}:{port}")),
        "udpbcast" => Some(format!("udpin:0.0.0.0:{port}")),
        _ => None,
    }
}

/// Simulated rovers for the MAVLink robots of `cfg` among `robots`, at their start poses with
/// their bodies, grouped by endpoint (one [`run_sim_rovers`] or [`SimRoverThread`] per group),
/// each serving the [`mirror_url`] of the robot's URL. Robots without a MAVLink backend, without
/// a start or with a URL that cannot be mirrored (serial) are skipped.
///
/// Each rover is where its start is on the Earth: with `[map] origin` its EKF origin is its own
/// home (as every ArduPilot vehicle's is), so each reports LOCAL_NED about a different point;
/// with `frame = "local"` every EKF origin is the map origin (or [`SITL_HOME`] without one).
pub fn sim_rovers_for_config(cfg: &formation_config::Config, robots: &[usize]) -> Vec<Vec<SimRoverOptions>> {
    let mut groups: Vec<Vec<SimRoverOptions>> = Vec::new();
    for &i in robots {
        let Some(r) = cfg.robots.get(i) else { continue };
        let formation_config::HalConfig::Mavlink(m) = &r.hal else { continue };
        let Some(url) = mirror_url(&m.url) else { continue };
        let Some(o) = sim_rover_for_robot(cfg, i, url) else { continue };
        match groups.iter_mut().find(|g| g[0].url == o.url) {
            Some(g) => g.push(o),
            None => groups.push(vec![o]),
        }
    }
    groups
}

/// A simulated rover for robot `i` of `cfg` serving `url`: its body, system and component
/// id, placed at its start as [`sim_rovers_for_config`] places it. `None` without a start.
pub fn sim_rover_for_robot(cfg: &formation_config::Config, i: usize, url: String) -> Option<SimRoverOptions> {
    let r = cfg.robots.get(i)?;
    let start = r.start?;
    let mut o = SimRoverOptions::new(url, 1, start, r.params.robot);
    if let formation_config::HalConfig::Mavlink(m) = &r.hal {
        o.system_id = m.system_id;
        o.component_id = m.component_id;
    }
    if let MapFrame::Geodetic(origin) = cfg.frame {
        let map = MapProjection::new(origin);
        let home = map.to_geodetic(start.origin(), origin.alt);
        o = o.at_home(home, wrap(start.theta - meridian_convergence(map, home)));
    } else if let Some(origin) = cfg.frame.origin() {
        o.ekf_origin = origin;
    }
    Some(o)
}

/// The angle from the map's y axis to true north at `at`, rad (counter-clockwise positive).
fn meridian_convergence(map: MapProjection, at: GeoPoint) -> f64 {
    let north = VehicleFrame::Geodetic { ekf_origin: at, map }.pose(0.0, 0.0, 0.0, 0.0);
    wrap(north.theta - core::f64::consts::FRAC_PI_2)
}

/// Why a simulated rover stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum SimRoverError {
    /// The options are unusable.
    #[error("{0}")]
    Options(String),
    /// The endpoint could not be opened or failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The simulator thread could not be started or panicked.
    #[error("sim rover thread: {0}")]
    Thread(String),
}

/// Runs one simulated rover until `stop` is set.
pub fn run_sim_rover(opts: &SimRoverOptions, stop: &AtomicBool) -> Result<(), SimRoverError> {
    run_sim_rovers(std::slice::from_ref(opts), stop)
}

/// Runs several simulated rovers on one endpoint (they must share `url` and have distinct
/// system ids) until `stop` is set. The loop steps every rover at the first one's `step_hz`.
pub fn run_sim_rovers(opts: &[SimRoverOptions], stop: &AtomicBool) -> Result<(), SimRoverError> {
    let first = opts.first().ok_or_else(|| SimRoverError::Options("no sim rover to run".into()))?;
    for (i, o) in opts.iter().enumerate() {
        o.check().map_err(SimRoverError::Options)?;
        if o.url != first.url {
            return Err(SimRoverError::Options(format!(
                "sim rovers on one endpoint need one URL: {} and {}",
                first.url, o.url
            )));
        }
        if opts[..i].iter().any(|p| p.system_id == o.system_id) {
            return Err(SimRoverError::Options(format!("two sim rovers with system id {}", o.system_id)));
        }
    }
    let mut endpoint = Endpoint::open(&first.url, POLL)?;
    let now = now_ns();
    let mut rovers: Vec<SimVehicle> = opts.iter().map(|o| SimVehicle::new(o.clone(), now)).collect();
    let ids: Vec<u8> = opts.iter().map(|o| o.system_id).collect();
    tracing::info!(url = %first.url, system_ids = ?ids, "sim rover up");
    let period = secs_to_ns(1.0 / first.step_hz).max(1);
    let dt = period as f64 * 1e-9;
    let mut next_step = now + period;
    let mut out = Vec::with_capacity(32);
    while !stop.load(Ordering::Relaxed) {
        if let Some(r) = endpoint.recv()? {
            let now = now_ns();
            for rover in &mut rovers {
                rover.handle(now, &r.header, &r.message, &mut out);
                flush(&mut endpoint, rover, &mut out)?;
            }
        }
        let now = now_ns();
        if now >= next_step {
            for rover in &mut rovers {
                rover.step(now, dt, &mut out);
                flush(&mut endpoint, rover, &mut out)?;
            }
            next_step += period;
            if now > next_step + MAX_CATCH_UP_STEPS * period {
                next_step = now + period;
            }
        }
    }
    tracing::info!(url = %first.url, "sim rover down");
    if let Some(path) = &first.stats_json {
        let report: Vec<serde_json::Value> = rovers
            .iter()
            .map(|r| {
                let s = r.setpoint_stats();
                serde_json::json!({
                    "system_id": r.system_id(),
                    "setpoints": s.count,
                    "max_per_second": s.max_per_second,
                    "longest_gap_while_moving_s": s.longest_gap_while_moving,
                })
            })
            .collect();
        let text = serde_json::to_string_pretty(&report).map_err(|e| SimRoverError::Options(e.to_string()))?;
        std::fs::write(path, text + "\n")
            .map_err(|e| SimRoverError::Options(format!("writing {}: {e}", path.display())))?;
    }
    Ok(())
}

fn flush(
    endpoint: &mut Endpoint,
    rover: &SimVehicle,
    out: &mut Vec<mavlink::dialects::ardupilotmega::MavMessage>,
) -> Result<(), SimRoverError> {
    for m in out.drain(..) {
        endpoint.send(rover.system_id(), rover.component_id(), &m)?;
    }
    Ok(())
}

/// Simulated rovers running in their own thread (tests, demos).
#[derive(Debug)]
pub struct SimRoverThread {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<(), SimRoverError>>>,
}

impl SimRoverThread {
    /// Starts [`run_sim_rovers`] with `opts` in a new thread.
    pub fn spawn(opts: Vec<SimRoverOptions>) -> Result<Self, SimRoverError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("sim-rover".into())
            .spawn(move || run_sim_rovers(&opts, &flag))
            .map_err(|e| SimRoverError::Thread(e.to_string()))?;
        Ok(Self { stop, thread: Some(thread) })
    }

    /// True while the simulator runs (false after it failed).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops the simulator and returns how it ended.
    pub fn stop(mut self) -> Result<(), SimRoverError> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> Result<(), SimRoverError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| SimRoverError::Thread("panicked".into()))?,
            None => Ok(()),
        }
    }
}

impl Drop for SimRoverThread {
    fn drop(&mut self) {
        let _ = self.stop_inner();
    }
}
