//! The scenario runner: a configuration's fleet on the simulated backend in lock-step virtual
//! time, with metrics, a trace and a plot.

pub mod metrics;
pub mod output;
pub mod plot;
mod runner;

pub use metrics::{ContactCounts, Metrics, RobotMetrics};
pub use runner::{
    RunError, RunOptions, RunResult, TraceRow, TransitionEvent, Watch, run_contact_counts, run_scenario, run_watched,
    subgoals as runner_subgoals,
};
