//! The HAL bridge: backend states to the state channels, command channels to the backend, and
//! the HAL-side failsafe: a robot that gets no command for `command_timeout` is stopped by the
//! bridge itself, so a dead control loop never leaves rovers driving.

use crate::backend::{Backend, BackendError, Health, WheelCommand};
use crate::channels::{ChannelError, Channels, Publisher, Subscriber};
use crate::clock::now_ns;
use crate::wire::{CommandMsg, StateMsg, command_flags, state_flags};
use formation_control::drive::WheelSpeeds;
use formation_control::kinematics::Twist;

/// Something the bridge did that deserves a log line (collected, logged by the caller outside
/// the timed part of its loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeEvent {
    /// No command within the timeout: the robot was stopped.
    CommandTimeout {
        /// Index among the served robots.
        robot: usize,
    },
    /// Commands arrive again after a timeout.
    CommandsResumed {
        /// Index among the served robots.
        robot: usize,
    },
    /// The backend's health of a robot changed.
    Health {
        /// Index among the served robots.
        robot: usize,
        /// New health.
        health: Health,
    },
    /// A backend call failed (the robot is stopped where possible).
    BackendFailed {
        /// Index among the served robots.
        robot: usize,
    },
}

struct Port {
    state: Publisher<StateMsg>,
    command: Subscriber<CommandMsg>,
    last_command_ns: u64,
    timed_out: bool,
    stopped_by_command: bool,
    health: Health,
    seq: u64,
}

/// Moves data between one backend and the channels of the robots it serves.
pub struct Bridge<B: Backend> {
    backend: B,
    ports: Vec<Port>,
    command_timeout_ns: u64,
    events: Vec<BridgeEvent>,
}

impl<B: Backend> Bridge<B> {
    /// A bridge for `backend`, whose robot `i` has id `ids[i]`.
    pub fn new(channels: &Channels, backend: B, ids: &[&str], command_timeout_ns: u64) -> Result<Self, ChannelError> {
        let start = now_ns();
        let ports = ids
            .iter()
            .map(|id| {
                Ok(Port {
                    state: channels.state_publisher(id)?,
                    command: channels.command_subscriber(id)?,
                    last_command_ns: start,
                    timed_out: false,
                    stopped_by_command: false,
                    health: Health::NotReady,
                    seq: 0,
                })
            })
            .collect::<Result<Vec<_>, ChannelError>>()?;
        let events = Vec::with_capacity(ids.len() * 4 + 4);
        Ok(Self { backend, ports, command_timeout_ns, events })
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, mutably (tests, shutdown).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    fn push(&mut self, e: BridgeEvent) {
        if self.events.len() < self.events.capacity() {
            self.events.push(e);
        }
    }

    /// One bridge step at monotonic time `now_ns`: apply new commands (or stop robots whose
    /// commands timed out), advance the backend, publish new states.
    pub fn step(&mut self, now_ns: u64) -> Result<(), ChannelError> {
        for i in 0..self.ports.len() {
            let newest = self.ports[i].command.newest()?;
            let port = &mut self.ports[i];
            match newest {
                Some(c) => {
                    port.last_command_ns = now_ns;
                    let resumed = std::mem::replace(&mut port.timed_out, false);
                    port.stopped_by_command = c.flags & command_flags::STOP != 0;
                    let result = if port.stopped_by_command {
                        self.backend.stop(i)
                    } else {
                        let command = WheelCommand {
                            wheels: WheelSpeeds { left: c.left, right: c.right },
                            twist: Twist::new(c.v, c.omega),
                        };
                        self.backend.write_command(i, &command)
                    };
                    if resumed {
                        self.push(BridgeEvent::CommandsResumed { robot: i });
                    }
                    if result.is_err() {
                        let _ = self.backend.stop(i);
                        self.push(BridgeEvent::BackendFailed { robot: i });
                    }
                }
                None => {
                    if !port.timed_out && now_ns.saturating_sub(port.last_command_ns) > self.command_timeout_ns {
                        port.timed_out = true;
                        let _ = self.backend.stop(i);
                        // After an explicit STOP the silence is expected: no warning.
                        if !port.stopped_by_command {
                            self.push(BridgeEvent::CommandTimeout { robot: i });
                        }
                    }
                }
            }
        }
        if self.backend.poll(now_ns).is_err() {
            for i in 0..self.ports.len() {
                let _ = self.backend.stop(i);
            }
        }
        for i in 0..self.ports.len() {
            let health = self.backend.health(i);
            if health != self.ports[i].health {
                self.ports[i].health = health;
                self.push(BridgeEvent::Health { robot: i, health });
            }
            if let Some(s) = self.backend.take_state(i) {
                let port = &mut self.ports[i];
                port.seq += 1;
                let mut msg = StateMsg {
                    stamp_ns: s.stamp_ns,
                    publish_ns: now_ns,
                    seq: port.seq,
                    x: s.pose.x,
                    y: s.pose.y,
                    theta: s.pose.theta,
                    v: s.twist.v,
                    omega: s.twist.omega,
                    flags: if health == Health::Ok { state_flags::HEALTHY } else { 0 },
                    ..StateMsg::default()
                };
                if let Some(o) = s.obstacle {
                    msg.obstacle_distance = o.distance;
                    msg.obstacle_bearing = o.bearing;
                    msg.obstacle_radius = o.radius;
                    msg.obstacle_id = o.id;
                    msg.flags |= state_flags::OBSTACLE;
                }
                msg.publish_ns = now_ns.max(crate::clock::now_ns());
                port.state.send(msg)?;
            }
        }
        Ok(())
    }

    /// Events since the last call (the buffer is reused).
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, BridgeEvent> {
        self.events.drain(..)
    }

    /// Stops every robot (shutdown).
    pub fn stop_all(&mut self) -> Result<(), BackendError> {
        for i in 0..self.ports.len() {
            self.backend.stop(i)?;
        }
        Ok(())
    }
}
