//! The planner's integration tests, in one test binary.

mod common;
mod errors;
mod known_maps;
mod passages;
mod random_maps;
mod reference;
mod suite;
