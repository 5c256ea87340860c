//! # formation-control
//!
//! The pure mathematics of Formation: unicycle and offset-point kinematics, the
//! feedback-linearized control laws of the seed paper (goal navigation, l-psi and
//! l-l formation keeping, obstacle avoidance, sliding), the differential-drive
//! limit pipeline, and the hybrid automata that switch between the laws.
//!
//! The equations follow `shared/design/control-laws.md` (the corrected
//! specification); section numbers in the docs (`§3`) refer to it.
//!
//! ## Architecture invariants
//! - No I/O, no clocks, no IPC, no serde: time enters as an argument.
//! - No heap allocation in any law or automaton step; everything is `Copy` data.
//! - Every input is checked for finiteness; a non-finite input gives
//!   [`ControlError::NonFinite`], never a NaN command.
//! - SI units; angles in radians, wrapped to (-pi, pi] by [`angle::wrap`].
//!
//! ```
//! use formation_control::{kinematics::Pose, laws::nav, params::Params, vec2::Vec2};
//! let p = Params::default();
//! let pose = Pose::new(0.0, 0.0, 0.0);
//! let u = nav::navigate(&pose, Vec2::new(2.0, 0.0), &p.robot, &p.nav).unwrap().twist;
//! assert!(u.v > 0.0 && u.omega.abs() < 1e-12);
//! ```

pub mod angle;
pub mod atan;
pub mod automaton;
pub mod chatter;
pub mod drive;
pub mod error;
pub mod fleet;
pub mod identify;
pub mod kinematics;
pub mod laws;
pub mod pace;
pub mod params;
pub mod safety;
pub mod solve;
pub mod vec2;
pub mod vehicle;

#[cfg(test)]
mod test_support;

#[cfg(test)]
mod scenario_tests;

pub use error::ControlError;
