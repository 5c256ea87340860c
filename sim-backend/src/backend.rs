//! The simulated backend behind the HAL's `Backend` trait: the world advanced to real
//! (monotonic) time on every poll.

use crate::world::{SimError, SimWorld};
use formation_config::Config;
use formation_control::drive::WheelSpeeds;
use formation_hal::backend::{Backend, BackendError, BackendState, Health, ObstacleReading, WheelCommand};

/// Longest stretch of time one poll integrates; a process that stalled longer does not make
/// its rovers jump, it loses the time.
const MAX_CATCH_UP_S: f64 = 0.5;

/// Simulated rovers of a configuration (or of a subset of its robots).
pub struct SimBackend {
    world: SimWorld,
    origin_ns: Option<u64>,
    pending: Vec<Option<BackendState>>,
    lost_s: f64,
}

impl std::fmt::Debug for SimBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimBackend").field("world", &self.world).finish()
    }
}

impl SimBackend {
    /// Simulates the robots of `cfg` with these indices (all of them for `None`), in that order.
    pub fn new(cfg: &Config, robots: Option<&[usize]>) -> Result<Self, SimError> {
        let world = match robots {
            None => SimWorld::new(cfg)?,
            Some(idx) => {
                let mut sub = cfg.clone();
                sub.robots = idx.iter().map(|&i| cfg.robots[i].clone()).collect();
                for r in &mut sub.robots {
                    r.formation = None;
                }
                SimWorld::new(&sub)?
            }
        };
        let n = world.len();
        Ok(Self { world, origin_ns: None, pending: vec![None; n], lost_s: 0.0 })
    }

    /// The simulated world.
    pub fn world(&self) -> &SimWorld {
        &self.world
    }

    /// Simulated time lost to stalls longer than the catch-up limit, s.
    pub fn lost_time_s(&self) -> f64 {
        self.lost_s
    }
}

impl Backend for SimBackend {
    fn robots(&self) -> usize {
        self.world.len()
    }

    fn poll(&mut self, now_ns: u64) -> Result<(), BackendError> {
        let origin = *self.origin_ns.get_or_insert(now_ns);
        let target = now_ns.saturating_sub(origin) as f64 * 1e-9 - self.lost_s;
        let mut dt = target - self.world.time();
        if dt > MAX_CATCH_UP_S {
            self.lost_s += dt - MAX_CATCH_UP_S;
            dt = MAX_CATCH_UP_S;
        }
        if dt > 0.0 {
            self.world.advance(dt);
        }
        let base = origin as f64 + self.lost_s * 1e9;
        for i in 0..self.world.len() {
            if let Some(m) = self.world.measure(i) {
                self.pending[i] = Some(BackendState {
                    stamp_ns: (base + m.stamp * 1e9).max(0.0) as u64,
                    pose: m.pose,
                    twist: m.twist,
                    obstacle: m.obstacle.map(|r| ObstacleReading {
                        id: r.id,
                        distance: r.distance,
                        bearing: r.bearing,
                        radius: r.radius,
                    }),
                    boundaries: m.boundaries,
                });
            }
        }
        Ok(())
    }

    fn take_state(&mut self, i: usize) -> Option<BackendState> {
        self.pending.get_mut(i)?.take()
    }

    fn write_command(&mut self, i: usize, command: &WheelCommand) -> Result<(), BackendError> {
        if i >= self.world.len() {
            return Err(BackendError::UnknownRobot(i));
        }
        self.world.command(i, command.wheels);
        Ok(())
    }

    fn stop(&mut self, i: usize) -> Result<(), BackendError> {
        if i >= self.world.len() {
            return Err(BackendError::UnknownRobot(i));
        }
        self.world.command(i, WheelSpeeds::default());
        Ok(())
    }

    fn health(&self, _i: usize) -> Health {
        Health::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_control::kinematics::Twist;

    #[test]
    fn advances_to_monotonic_time_and_reports_states() {
        let cfg = formation_config::embedded_default().unwrap();
        let mut b = SimBackend::new(&cfg, None).unwrap();
        b.poll(1_000_000_000).unwrap();
        let s0 = b.take_state(0).unwrap();
        assert_eq!(s0.stamp_ns, 1_000_000_000);
        assert!(b.take_state(0).is_none(), "taken once");
        let p = cfg.robots[0].params.robot;
        let w = formation_control::drive::wheels_from_twist(Twist::new(0.5, 0.0), &p);
        b.write_command(0, &WheelCommand { wheels: w, twist: Twist::new(0.5, 0.0) }).unwrap();
        b.poll(1_400_000_000).unwrap();
        let s1 = b.take_state(0).unwrap();
        assert_eq!(s1.stamp_ns, 1_400_000_000);
        assert!(s1.pose.x > s0.pose.x + 0.1, "{s0:?} {s1:?}");
        // A 10 s stall integrates only the catch-up limit; stamps stay on the monotonic clock.
        b.poll(12_000_000_000).unwrap();
        assert!((b.world().time() - 0.9).abs() < 1e-9);
        assert_eq!(b.take_state(0).unwrap().stamp_ns, 12_000_000_000);
        assert!(b.write_command(9, &WheelCommand::default()).is_err());
    }

    #[test]
    fn subset_simulates_only_the_served_robots() {
        let cfg = formation_config::embedded_default().unwrap();
        let b = SimBackend::new(&cfg, Some(&[2])).unwrap();
        assert_eq!(b.robots(), 1);
        assert_eq!(Some(b.world().true_pose(0)), cfg.robots[2].start);
    }
}
