//! The MAVLink ground-rover backend (ArduPilot Rover style).
//!
//! - [`frames`]: map ENU <-> MAVLink LOCAL_NED, the one tested conversion (and
//!   [`crate::geo`] for vehicles with their own EKF origins);
//! - [`budget`]: the bytes per second of a link against a serial link's capacity;
//! - [`capabilities`]: the vehicle's steering and limits, read from its parameters;
//! - [`messages`]: the message subset both ends speak (constants and builders);
//! - [`transport`]: one endpoint behind a URL (multi-peer UDP, TCP, serial);
//! - `mailbox`: the lock-free cells between the real-time thread and a link thread;
//! - `vehicle`: one vehicle's handshake and command state machine, without I/O;
//! - `link`: the I/O thread of one URL;
//! - [`rover`]: [`MavlinkBackend`], the `Backend` implementation, and [`RoverSpec`];
//! - [`options`]: our system id and the link timing.
//!
//! Per vehicle: wait for its HEARTBEAT; ask for LOCAL_POSITION_NED and ATTITUDE (25 Hz) and
//! EKF_STATUS_REPORT (2 Hz) with SET_MESSAGE_INTERVAL; once the EKF is ready, GUIDED and arm
//! (per configuration, each acknowledged); then set-points (SET_POSITION_TARGET_LOCAL_NED in
//! BODY_NED with mask 0x5C7, or SET_ATTITUDE_TARGET) on every new command and at least every
//! 100 ms while driving. States are the LOCAL_POSITION_NED position with the ATTITUDE heading,
//! stamped with the monotonic receive time, and a virtual range reading from the map.

pub mod budget;
pub mod capabilities;
pub mod frames;
mod link;
mod mailbox;
pub mod messages;
pub mod options;
pub mod rover;
pub mod transport;
mod vehicle;

pub use options::LinkOptions;
pub use rover::{MavlinkBackend, MavlinkError, RoverSpec};
pub use transport::{Endpoint, EndpointUrl, Received, TransportError};
