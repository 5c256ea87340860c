//! The real-time side of `formationd`: the fixed-rate control loop over the iceoryx2 channels,
//! its timing statistics, real-time set-up, systemd integration and the event log.

pub mod control_loop;
pub mod events;
pub mod goal_port;
pub mod pacing;
pub mod realtime;
pub mod round_trip;
pub mod systemd;
pub mod timing;
