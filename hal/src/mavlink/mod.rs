//! The MAVLink ground-rover backend (ArduPilot Rover style).

pub mod frames;
