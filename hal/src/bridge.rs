//! The HAL bridge: backend states to the state channels, command channels to the backend
//! (through [`HalPorts`], whichever the channel layout), and the HAL-side failsafe: a robot that
//! gets no command for `command_timeout` is stopped by the bridge itself, so a dead control loop
//! never leaves rovers driving.

use crate::backend::{Backend, BackendError, Health, WheelCommand};
use crate::channels::ChannelError;
use crate::clock::now_ns;
use crate::ports::HalPorts;
use crate::wire::{StateMsg, command_flags, state_flags};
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
    /// Slot of the robot in the [`HalPorts`] (its configuration index).
    slot: usize,
    last_command_ns: u64,
    timed_out: bool,
    stopped_by_command: bool,
    health: Health,
    seq: u64,
}

/// Moves data between one backend and the channels of the robots it serves. Several bridges
/// (one per kind of backend) may share one [`HalPorts`].
pub struct Bridge<B: Backend> {
    backend: B,
    ports: Vec<Port>,
    command_timeout_ns: u64,
    events: Vec<BridgeEvent>,
}

impl<B: Backend> Bridge<B> {
    /// A bridge for `backend`, whose robot `i` is slot `slots[i]` of the ports.
    pub fn new(backend: B, slots: &[usize], command_timeout_ns: u64) -> Self {
        let start = now_ns();
        let ports = slots
            .iter()
            .map(|&slot| Port {
                slot,
                last_command_ns: start,
                timed_out: false,
                stopped_by_command: false,
                health: Health::NotReady,
                seq: 0,
            })
            .collect();
        let events = Vec::with_capacity(slots.len() * 4 + 4);
        Self { backend, ports, command_timeout_ns, events }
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

    /// One bridge step at monotonic time `now_ns`: apply the commands `ports` received (or
    /// stop robots whose commands timed out), advance the backend, put new states. The caller
    /// receives before and flushes after the steps of every bridge on `ports`.
    pub fn step(&mut self, now_ns: u64, channels: &mut HalPorts) -> Result<(), ChannelError> {
        for i in 0..self.ports.len() {
            let newest = channels.take_command(self.ports[i].slot);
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
                msg.set_boundaries(&s.boundaries);
                msg.publish_ns = now_ns.max(crate::clock::now_ns());
                channels.put_state(port.slot, msg)?;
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
