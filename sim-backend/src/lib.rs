//! # formation-sim
//!
//! Simulated differential-drive rovers for Formation: exact unicycle integration at a step no
//! coarser than the control period, the robot's own wheel-speed and wheel-acceleration limits,
//! an obstacle range sensor (nearest boundary point from P, as distance and bearing), sensing of
//! other robots, collision detection (robot-obstacle, robot-robot, leaving the bounds), and
//! measurement noise, delay and drops drawn from one seeded generator, so a run with the same
//! seed is identical.
//!
//! The world knows no clock: time advances only by [`SimWorld::advance`]. Lock-step runs call it
//! as fast as the CPU allows; the daemon calls it from its real-time loop.
//!
//! ```
//! let cfg = formation_config::embedded_default().unwrap();
//! let mut world = formation_sim::SimWorld::new(&cfg).unwrap();
//! world.advance(0.01);
//! let m = world.measure(0).expect("no drops configured");
//! assert!((m.pose.x - 3.0).abs() < 1e-9);
//! ```

pub mod backend;
mod collision;
mod contact;
pub mod mavlink_rover;
mod measurement;
pub mod nearest;
mod world;

pub use backend::SimBackend;
pub use collision::{Collision, CollisionKind};
pub use measurement::{Measurement, RangeReading};
pub use world::{SimError, SimWorld};
