//! # formationd
//!
//! The daemon and tools of Formation: `check-config`, `simulate` (the scenario runner),
//! `sweep` (many random scenarios), `plan`, and (with the real-time loop) `run`, `hal` and
//! `jitter`. The library part holds everything the binary does, so the end-to-end tests can
//! drive it in-process.

pub mod check_config;
pub mod cli;
pub mod goal_server;
pub mod hal_process;
pub mod identify_cmd;
pub mod jitter_cmd;
pub mod logging;
pub mod mavbench_cmd;
pub mod ping_cmd;
pub mod plan_cmd;
pub mod planning;
pub mod preflight;
pub mod record;
pub mod rt;
pub mod run_cmd;
pub mod simulate;
pub mod simulate_cmd;
pub mod sweep;
