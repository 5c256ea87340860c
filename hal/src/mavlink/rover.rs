//! [`MavlinkBackend`]: ArduPilot-Rover-style vehicles behind the [`Backend`] trait.
//!
//! Each distinct URL gets one link thread (vehicles behind one URL, as behind mavlink-router,
//! are told apart by system id). The `Backend` methods only touch lock-free cells: they never
//! block, allocate or do I/O.

use super::budget;
use super::link::{Link, LinkShared, RobotShared};
use super::mailbox::Desired;
use super::options::{LinkOptions, Timing};
use super::transport::EndpointUrl;
use super::vehicle::{Vehicle, VehicleSpec};
use crate::backend::{Backend, BackendError, BackendState, Health, WheelCommand};
use crate::clock::now_ns;
use formation_config::geometry::MapGeometry;
use formation_config::{Config, HalConfig, MapFrame, MavlinkHalConfig};
use formation_control::kinematics::Pose;
use formation_control::params::RobotParams;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

/// Why a MAVLink backend could not be built.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    /// The robot index is not in the configuration.
    #[error("robot index {0} is not in the configuration")]
    UnknownRobot(usize),
    /// The robot's backend is not MAVLink.
    #[error("robot `{0}` does not use the MAVLink backend")]
    NotMavlink(String),
    /// A robot's settings are unusable.
    #[error("robot `{robot}`: {reason}")]
    BadSpec {
        /// Robot id.
        robot: String,
        /// What is wrong.
        reason: String,
    },
    /// Two robots name the same vehicle.
    #[error("robots `{first}` and `{second}` both use system id {system_id} on `{url}`")]
    DuplicateVehicle {
        /// First robot id.
        first: String,
        /// Second robot id.
        second: String,
        /// The URL.
        url: String,
        /// The system id.
        system_id: u8,
    },
    /// The link options are unusable.
    #[error("{0}")]
    Options(String),
    /// A link thread could not be started.
    #[error("cannot start the MAVLink link thread for `{url}`: {source}")]
    Spawn {
        /// The URL.
        url: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

/// One robot served by a [`MavlinkBackend`].
#[derive(Debug, Clone, PartialEq)]
pub struct RoverSpec {
    /// Robot id, for logs.
    pub name: String,
    /// Its MAVLink settings (URL, system and component id, arming, GUIDED, set-point message,
    /// HOLD on stop).
    pub link: MavlinkHalConfig,
    /// Body and limits: the offset `a` places the virtual range sensor.
    pub params: RobotParams,
    /// Range of the map-based obstacle sensor, m.
    pub sensing_range: f64,
    /// The fleet's map frame: how the vehicle's LOCAL_NED is placed on the map.
    pub frame: MapFrame,
    /// The configured start in the map frame, checked against the first measured pose.
    pub start: Option<Pose>,
}

impl RoverSpec {
    /// A spec in a local map frame (the vehicle's EKF origin is the map origin), without a start
    /// to check.
    pub fn new(name: impl Into<String>, link: MavlinkHalConfig, params: RobotParams, sensing_range: f64) -> Self {
        Self { name: name.into(), link, params, sensing_range, frame: MapFrame::Local(None), start: None }
    }

    fn check(&self) -> Result<(), MavlinkError> {
        let bad = |reason: String| MavlinkError::BadSpec { robot: self.name.clone(), reason };
        EndpointUrl::parse(&self.link.url).map_err(|e| bad(e.to_string()))?;
        if self.link.system_id == 0 {
            return Err(bad("system id 0 is the broadcast id".into()));
        }
        if !(self.sensing_range.is_finite() && self.sensing_range >= 0.0) {
            return Err(bad(format!("sensing range {} must be finite and non-negative", self.sensing_range)));
        }
        if !self.params.a.is_finite() {
            return Err(bad("offset a must be finite".into()));
        }
        let l = &self.link;
        for (name, v) in [
            ("command_rate_hz", l.command_rate_hz),
            ("keep_alive", l.keep_alive),
            ("telemetry_rate_hz", l.telemetry_rate_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} = {v} must be finite and positive")));
            }
        }
        if self.start.is_some_and(|s| !s.is_finite()) {
            return Err(bad("start must be finite".into()));
        }
        Ok(())
    }
}

/// Warns once per serial link whose vehicles' rates exceed [`budget::WARN_SHARE`] of its
/// capacity.
fn warn_about_link_budgets(robots: &[RoverSpec], options: &LinkOptions) {
    let mut urls: Vec<&str> = robots.iter().map(|r| r.link.url.as_str()).collect();
    urls.sort_unstable();
    urls.dedup();
    for url in urls {
        let Some(capacity) = budget::serial_capacity(url) else { continue };
        let on_link: Vec<&RoverSpec> = robots.iter().filter(|r| r.link.url == url).collect();
        let load = budget::link_bytes_per_second(&on_link, options);
        if load > budget::WARN_SHARE * capacity {
            tracing::warn!(
                url,
                vehicles = on_link.len(),
                bytes_per_second = load.round(),
                capacity = capacity.round(),
                "the set-points and telemetry of this serial link need {:.0} % of its capacity: lower command_rate_hz or telemetry_rate_hz (README, \"Link budget\")",
                100.0 * load / capacity
            );
        }
    }
}

struct Port {
    shared: Arc<RobotShared>,
    last_state_seq: u32,
}

struct LinkHandle {
    url: String,
    shared: Arc<LinkShared>,
    thread: Option<JoinHandle<()>>,
}

/// ArduPilot-Rover-style vehicles over MAVLink. Construction starts the link threads (it does
/// not wait for the vehicles: health is `NotReady`, then `LinkLost` after the link timeout
/// without a heartbeat); dropping the backend stops the vehicles that were driving and joins
/// the threads.
pub struct MavlinkBackend {
    ports: Vec<Port>,
    links: Vec<LinkHandle>,
}

impl std::fmt::Debug for MavlinkBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let urls: Vec<&str> = self.links.iter().map(|l| l.url.as_str()).collect();
        f.debug_struct("MavlinkBackend").field("robots", &self.ports.len()).field("links", &urls).finish()
    }
}

impl MavlinkBackend {
    /// Serves `robots` (robot `i` of the backend is `robots[i]`), with obstacle readings from
    /// `map` (none without a map), as system `options.system_id`.
    pub fn new(
        robots: Vec<RoverSpec>,
        map: Option<Arc<MapGeometry>>,
        options: LinkOptions,
    ) -> Result<Self, MavlinkError> {
        options.check().map_err(MavlinkError::Options)?;
        for (i, r) in robots.iter().enumerate() {
            r.check()?;
            if let Some(first) =
                robots[..i].iter().find(|o| o.link.url == r.link.url && o.link.system_id == r.link.system_id)
            {
                return Err(MavlinkError::DuplicateVehicle {
                    first: first.name.clone(),
                    second: r.name.clone(),
                    url: r.link.url.clone(),
                    system_id: r.link.system_id,
                });
            }
        }
        warn_about_link_budgets(&robots, &options);
        let timing = Timing::from_options(&options);
        let now = now_ns();
        let mut urls: Vec<String> = Vec::new();
        let mut groups: Vec<Vec<(Vehicle, Arc<RobotShared>)>> = Vec::new();
        let mut ports = Vec::with_capacity(robots.len());
        for r in robots {
            let link = match urls.iter().position(|u| *u == r.link.url) {
                Some(k) => k,
                None => {
                    urls.push(r.link.url.clone());
                    groups.push(Vec::new());
                    urls.len() - 1
                }
            };
            let shared = Arc::new(RobotShared::default());
            let spec = VehicleSpec {
                name: r.name,
                link: r.link,
                params: r.params,
                sensing_range: r.sensing_range,
                frame: r.frame,
                start: r.start,
            };
            groups[link].push((Vehicle::new(spec, timing, options.system_id, now), shared.clone()));
            ports.push(Port { shared, last_state_seq: 0 });
        }
        let mut backend = Self { ports, links: Vec::with_capacity(urls.len()) };
        for (k, (url, vehicles)) in urls.into_iter().zip(groups).enumerate() {
            let shared = Arc::new(LinkShared::new(now));
            let link = Link::new(
                url.clone(),
                timing,
                (options.system_id, options.component_id),
                vehicles,
                shared.clone(),
                map.clone(),
            );
            // On error, the backend built so far is dropped, which stops the started threads.
            let thread = link.spawn(k).map_err(|source| MavlinkError::Spawn { url: url.clone(), source })?;
            backend.links.push(LinkHandle { url, shared, thread: Some(thread) });
        }
        Ok(backend)
    }

    /// Serves the robots of `cfg` with these indices (in that order), each of which must use
    /// the MAVLink backend, with the map's obstacles and the loop's sensing range, as system
    /// `our_system_id` with the default link options.
    pub fn from_config(cfg: &Config, robots: &[usize], our_system_id: u8) -> Result<Self, MavlinkError> {
        let specs = robots
            .iter()
            .map(|&i| {
                let r = cfg.robots.get(i).ok_or(MavlinkError::UnknownRobot(i))?;
                match &r.hal {
                    HalConfig::Mavlink(m) => Ok(RoverSpec {
                        frame: cfg.frame,
                        start: r.start,
                        ..RoverSpec::new(r.id.clone(), m.clone(), r.params.robot, cfg.control.sensing_range)
                    }),
                    HalConfig::Sim => Err(MavlinkError::NotMavlink(r.id.clone())),
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        let map = Arc::new(MapGeometry::new(&cfg.map));
        Self::new(specs, Some(map), LinkOptions::with_system_id(our_system_id))
    }

    /// Messages received from robot `i`'s vehicle, and messages it sent that never arrived
    /// (gaps in its MAVLink sequence numbers).
    pub fn message_counts(&self, i: usize) -> Option<(u64, u64)> {
        let p = self.ports.get(i)?;
        Some((p.shared.received.load(Ordering::Relaxed), p.shared.lost.load(Ordering::Relaxed)))
    }

    /// Number of link threads (distinct URLs).
    pub fn links(&self) -> usize {
        self.links.len()
    }

    fn port(&self, i: usize) -> Result<&Port, BackendError> {
        self.ports.get(i).ok_or(BackendError::UnknownRobot(i))
    }
}

impl Backend for MavlinkBackend {
    fn robots(&self) -> usize {
        self.ports.len()
    }

    /// Feeds the link threads' watchdog (if `poll` stops being called for
    /// [`LinkOptions::rt_watchdog_s`], they stop the vehicles). The links run by themselves.
    fn poll(&mut self, _now_ns: u64) -> Result<(), BackendError> {
        let now = now_ns();
        for l in &self.links {
            l.shared.last_poll_ns.store(now, Ordering::Relaxed);
        }
        Ok(())
    }

    fn take_state(&mut self, i: usize) -> Option<BackendState> {
        let port = self.ports.get_mut(i)?;
        let (seq, state) = port.shared.state.read()?;
        if seq == port.last_state_seq {
            return None;
        }
        port.last_state_seq = seq;
        Some(state)
    }

    /// Sends `command.twist` (forward m/s, counter-clockwise rad/s); a non-finite one is a stop.
    fn write_command(&mut self, i: usize, command: &WheelCommand) -> Result<(), BackendError> {
        self.port(i)?.shared.command.write(Desired::Drive(command.twist));
        Ok(())
    }

    fn stop(&mut self, i: usize) -> Result<(), BackendError> {
        self.port(i)?.shared.command.write(Desired::Stop);
        Ok(())
    }

    fn health(&self, i: usize) -> Health {
        self.ports.get(i).map_or(Health::LinkLost, |p| p.shared.health.get())
    }
}

impl Drop for MavlinkBackend {
    fn drop(&mut self) {
        for l in &self.links {
            l.shared.shutdown.store(true, Ordering::Release);
        }
        for l in &mut self.links {
            if let Some(t) = l.thread.take()
                && t.join().is_err()
            {
                tracing::error!(url = %l.url, "MAVLink link thread panicked");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(url: &str, system_id: u8) -> MavlinkHalConfig {
        MavlinkHalConfig::new(url, system_id)
    }

    #[test]
    fn groups_robots_by_url_and_rejects_duplicates() {
        let p = RobotParams::default();
        let specs = vec![
            RoverSpec::new("a", link("udpout:127.0.0.1:1", 1), p, 2.0),
            RoverSpec::new("b", link("udpout:127.0.0.1:1", 2), p, 2.0),
            RoverSpec::new("c", link("udpout:127.0.0.1:2", 1), p, 2.0),
        ];
        let mut b = MavlinkBackend::new(specs.clone(), None, LinkOptions::with_system_id(200)).unwrap();
        assert_eq!((b.robots(), b.links()), (3, 2));
        assert_eq!(b.health(0), Health::NotReady);
        assert_eq!(b.health(7), Health::LinkLost);
        assert!(b.take_state(0).is_none() && b.take_state(9).is_none());
        assert!(matches!(b.write_command(3, &WheelCommand::default()), Err(BackendError::UnknownRobot(3))));
        b.write_command(0, &WheelCommand::default()).unwrap();
        b.stop(1).unwrap();
        b.poll(0).unwrap();
        drop(b);

        let mut dup = specs.clone();
        dup[1].link.system_id = 1;
        assert!(matches!(
            MavlinkBackend::new(dup, None, LinkOptions::default()),
            Err(MavlinkError::DuplicateVehicle { system_id: 1, .. })
        ));
        let mut bad = specs;
        bad[2].link.url = "carrier-pigeon:1".into();
        assert!(matches!(MavlinkBackend::new(bad, None, LinkOptions::default()), Err(MavlinkError::BadSpec { .. })));
    }

    #[test]
    fn from_config_needs_mavlink_robots() {
        let mut cfg = formation_config::embedded_default().unwrap();
        assert!(matches!(MavlinkBackend::from_config(&cfg, &[0], 200), Err(MavlinkError::NotMavlink(_))));
        assert!(matches!(MavlinkBackend::from_config(&cfg, &[9], 200), Err(MavlinkError::UnknownRobot(9))));
        cfg.robots[1].hal = HalConfig::Mavlink(link("udpout:127.0.0.1:9", 3));
        let b = MavlinkBackend::from_config(&cfg, &[1], 200).unwrap();
        assert_eq!(b.robots(), 1);
    }
}
