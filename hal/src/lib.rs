//! # formation-hal
//!
//! The hardware side of Formation:
//! - [`wire`]: the fixed-size `#[repr(C)]` payloads of the iceoryx2 channels, defined once here;
//! - [`services`]: the channel names, `formation/<fleet>/robot/<id>/state|command` (per-robot
//!   layout), `formation/<fleet>/states|commands` (fleet layout) and `formation/<fleet>/status`;
//! - [`channels`]: opening those services with one set of builder settings for every process;
//! - [`ports`]: the HAL side's and the control side's ports in either channel layout;
//! - [`backend`]: the `Backend` trait every hardware or simulated backend implements;
//! - [`bridge`]: the one bridge that moves states from a backend to the channels and commands
//!   from the channels to the backend, and stops a robot that gets no command in time;
//! - [`clock`]: the only place that reads the monotonic clock or sleeps;
//! - [`geo`]: the map frame on the Earth (WGS84 geodesy, and ArduPilot's LOCAL_NED).

pub mod backend;
pub mod bridge;
pub mod channels;
pub mod clock;
pub mod geo;
pub mod mavlink;
pub mod ports;
pub mod prefetch;
pub mod record;
pub mod services;
pub mod wire;
