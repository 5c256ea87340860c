//! The I/O thread of one MAVLink link (one URL, one or more vehicles told apart by system id):
//! opens and re-opens the endpoint, sends our heartbeat, feeds every vehicle's state machine,
//! and moves commands, states and health through the lock-free cells of [`super::mailbox`].

use super::mailbox::{CommandCell, Desired, HealthCell, StateCell};
use super::messages;
use super::options::Timing;
use super::transport::Endpoint;
use super::vehicle::Vehicle;
use crate::backend::Health;
use crate::clock::{now_ns, sleep_until_ns};
use formation_config::geometry::MapGeometry;
use mavlink::dialects::ardupilotmega::MavMessage;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// What the real-time side and the link thread share about one robot.
#[derive(Debug, Default)]
pub(crate) struct RobotShared {
    pub command: CommandCell,
    pub state: StateCell,
    pub health: HealthCell,
    /// Messages received from the vehicle.
    pub received: AtomicU64,
    /// Messages the vehicle sent that never arrived (gaps in its MAVLink sequence numbers).
    pub lost: AtomicU64,
}

/// What the backend and one link thread share.
#[derive(Debug)]
pub(crate) struct LinkShared {
    /// Set by the backend on drop.
    pub shutdown: AtomicBool,
    /// Monotonic time of the newest `Backend::poll`, ns (the real-time watchdog).
    pub last_poll_ns: AtomicU64,
}

impl LinkShared {
    pub fn new(now: u64) -> Self {
        Self { shutdown: AtomicBool::new(false), last_poll_ns: AtomicU64::new(now) }
    }
}

struct Member {
    vehicle: Vehicle,
    shared: Arc<RobotShared>,
    health: Health,
    last_sequence: Option<u8>,
}

/// One link thread's state.
pub(crate) struct Link {
    url: String,
    timing: Timing,
    system_id: u8,
    component_id: u8,
    members: Vec<Member>,
    shared: Arc<LinkShared>,
    map: Option<Arc<MapGeometry>>,
    endpoint: Option<Endpoint>,
    next_open_ns: u64,
    alive_since_ns: u64,
    next_heartbeat_ns: u64,
    open_failures: u32,
    rt_dead_logged: bool,
    out: Vec<MavMessage>,
}

impl Link {
    pub fn new(
        url: String,
        timing: Timing,
        ids: (u8, u8),
        vehicles: Vec<(Vehicle, Arc<RobotShared>)>,
        shared: Arc<LinkShared>,
        map: Option<Arc<MapGeometry>>,
    ) -> Self {
        let members = vehicles
            .into_iter()
            .map(|(vehicle, shared)| Member { vehicle, shared, health: Health::NotReady, last_sequence: None })
            .collect();
        Self {
            url,
            timing,
            system_id: ids.0,
            component_id: ids.1,
            members,
            shared,
            map,
            endpoint: None,
            next_open_ns: 0,
            alive_since_ns: 0,
            next_heartbeat_ns: 0,
            open_failures: 0,
            rt_dead_logged: false,
            out: Vec::with_capacity(64),
        }
    }

    /// Starts the thread.
    pub fn spawn(self, index: usize) -> std::io::Result<std::thread::JoinHandle<()>> {
        std::thread::Builder::new().name(format!("mavlink-link-{index}")).spawn(move || self.run())
    }

    fn run(mut self) {
        let names: Vec<&str> = self.members.iter().map(|m| m.vehicle.name()).collect();
        tracing::info!(url = %self.url, robots = ?names, "MAVLink link thread started");
        loop {
            let now = now_ns();
            if self.shared.shutdown.load(Ordering::Acquire) {
                self.shutdown(now);
                return;
            }
            if self.endpoint.is_none() && now >= self.next_open_ns {
                self.open(now);
            }
            self.receive();
            self.periodic(now_ns());
        }
    }

    fn open(&mut self, now: u64) {
        match Endpoint::open(&self.url, Duration::from_nanos(self.timing.poll)) {
            Ok(ep) => {
                if self.open_failures > 0 {
                    tracing::info!(url = %self.url, "MAVLink endpoint open after {} failed attempts", self.open_failures);
                } else {
                    tracing::debug!(url = %self.url, "MAVLink endpoint open");
                }
                self.open_failures = 0;
                self.endpoint = Some(ep);
                self.alive_since_ns = now;
                self.next_heartbeat_ns = now;
            }
            Err(e) => {
                if self.open_failures == 0 {
                    tracing::warn!(url = %self.url, "{e}; retrying every {:.1} s", self.timing.reconnect as f64 * 1e-9);
                }
                self.open_failures = self.open_failures.saturating_add(1);
                self.next_open_ns = now + self.timing.reconnect;
            }
        }
    }

    fn drop_endpoint(&mut self, now: u64, reopen_at: u64) {
        self.endpoint = None;
        self.next_open_ns = reopen_at;
        self.alive_since_ns = now;
    }

    fn receive(&mut self) {
        let Some(ep) = self.endpoint.as_mut() else {
            sleep_until_ns(now_ns() + self.timing.poll);
            return;
        };
        match ep.recv() {
            Ok(Some(r)) => {
                let now = now_ns();
                for m in &mut self.members {
                    if m.vehicle.accepts(&r.header) {
                        self.alive_since_ns = now;
                        // A gap in the sender's sequence numbers is a lost message (a jump of
                        // 128 or more is taken as a restart, not as loss).
                        let gap = m.last_sequence.map_or(0, |s| r.header.sequence.wrapping_sub(s.wrapping_add(1)));
                        if gap < 128 {
                            m.shared.lost.fetch_add(u64::from(gap), Ordering::Relaxed);
                        }
                        m.last_sequence = Some(r.header.sequence);
                        m.shared.received.fetch_add(1, Ordering::Relaxed);
                        if let Some(s) = m.vehicle.handle(now, &r.message, self.map.as_deref()) {
                            m.shared.state.write(&s);
                        }
                    }
                }
            }
            Ok(None) => {}
            Err(e) => {
                let now = now_ns();
                tracing::warn!(url = %self.url, "{e}; reconnecting");
                self.drop_endpoint(now, now + self.timing.reconnect);
            }
        }
    }

    fn send_out(&mut self, now: u64) {
        if self.out.is_empty() {
            return;
        }
        if let Some(ep) = self.endpoint.as_mut() {
            for msg in &self.out {
                if let Err(e) = ep.send(self.system_id, self.component_id, msg) {
                    tracing::warn!(url = %self.url, "{e}; reconnecting");
                    self.endpoint = None;
                    self.next_open_ns = now + self.timing.reconnect;
                    break;
                }
            }
        }
        self.out.clear();
    }

    fn periodic(&mut self, now: u64) {
        if self.endpoint.is_some() && now >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now + self.timing.heartbeat;
            self.out.push(messages::companion_heartbeat());
            self.send_out(now);
        }
        let last_poll = self.shared.last_poll_ns.load(Ordering::Relaxed);
        let rt_alive = now.saturating_sub(last_poll) <= self.timing.rt_watchdog;
        if !rt_alive && !self.rt_dead_logged {
            tracing::warn!(url = %self.url, "the control side stopped polling: stopping the vehicles");
        }
        self.rt_dead_logged = !rt_alive;
        for i in 0..self.members.len() {
            let m = &mut self.members[i];
            let desired =
                m.shared.command.read().map(|(seq, d)| if rt_alive { (seq, d) } else { (seq, Desired::Stop) });
            m.vehicle.tick(now, desired, &mut self.out);
            let health = m.vehicle.health(now);
            if health != m.health {
                let (name, sys) = (m.vehicle.name(), m.vehicle.system_id());
                match health {
                    Health::LinkLost if !m.vehicle.heard() => tracing::warn!(
                        robot = name,
                        system_id = sys,
                        url = %self.url,
                        "no HEARTBEAT from the vehicle yet: check the URL, the system id and that the vehicle is on"
                    ),
                    Health::LinkLost => tracing::warn!(robot = name, system_id = sys, url = %self.url, "link lost"),
                    Health::Refused => {
                        tracing::error!(robot = name, system_id = sys, "vehicle refused: it is never commanded")
                    }
                    h => tracing::info!(robot = name, system_id = sys, health = ?h, "health changed"),
                }
                m.health = health;
            }
            m.shared.health.set(health);
            self.send_out(now);
        }
        // Nobody heard for a link timeout: reopen a TCP connection (a peer gone without closing)
        // or a serial port. UDP sockets keep their local port (see `reopens_after_silence`).
        let reopens = self.endpoint.as_ref().is_some_and(Endpoint::reopens_after_silence);
        if reopens && now.saturating_sub(self.alive_since_ns) > self.timing.link_timeout {
            tracing::debug!(url = %self.url, "no vehicle heard for {:.1} s: reopening", self.timing.link_timeout as f64 * 1e-9);
            self.drop_endpoint(now, now);
        }
    }

    fn shutdown(&mut self, now: u64) {
        for i in 0..self.members.len() {
            self.members[i].vehicle.shutdown(now, &mut self.out);
            self.send_out(now);
        }
        tracing::info!(url = %self.url, "MAVLink link thread stopped");
    }
}
