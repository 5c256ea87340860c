//! `formationd sweep`: many random scenarios ([`generator`]), each run in lock-step time on the
//! simulated backend.

pub mod generator;
