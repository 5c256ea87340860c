//! The checks `formationd run` makes before it drives anything, shared with `formationd
//! check-config` so that a configuration it calls good is one `run` starts with (both exit 2
//! on a failure). What only the running system can tell (a port in use, a vehicle that does
//! not answer) is left to `run`.

use formation_config::{ChannelLayout, Config, HalConfig};
use formation_sim::SimBackend;

/// Most robots of the per-robot channel layout: two iceoryx2 services per robot (the fleet
/// layout has two for the whole fleet), opened by the loop and by the HAL. Measured on a
/// 2-core machine (vm.max_map_count 65530, 20000 descriptors): 1024 robots run with the HAL
/// in the loop's process; 2500 fail opening their 6000th service port ("InternalFailure"), 5000
/// and 10000 fail at the HAL's 5710th: about 11 memory mappings a port, the map count's limit.
pub const MAX_PER_ROBOT_LAYOUT: usize = 1024;

/// Why `run` would not start.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The configured mission cannot be planned.
    #[error("the mission: {0}")]
    Mission(crate::simulate::RunError),
    /// A simulated robot cannot start where it is configured.
    #[error("the simulated robots: {0}")]
    Start(formation_sim::SimError),
    /// The goal server's signing key cannot be read.
    #[error("[goal_server] signing_key_file: {0}")]
    SigningKey(String),
    /// Too many robots for the per-robot layout.
    #[error(
        "{robots} robots in the per-robot channel layout (at most {MAX_PER_ROBOT_LAYOUT}): set `[control] channel_layout = \"fleet\"`"
    )]
    Layout {
        /// Robots configured.
        robots: usize,
    },
}

/// Every check `run` makes before it drives.
pub fn check(cfg: &Config) -> Result<(), PreflightError> {
    if cfg.control.channel_layout == ChannelLayout::PerRobot && cfg.robots.len() > MAX_PER_ROBOT_LAYOUT {
        return Err(PreflightError::Layout { robots: cfg.robots.len() });
    }
    if let Some(path) = &cfg.goal_server.signing_key_file {
        crate::goal_server::transport::read_key(path).map_err(PreflightError::SigningKey)?;
    }
    let sim: Vec<usize> = (0..cfg.robots.len()).filter(|&i| matches!(cfg.robots[i].hal, HalConfig::Sim)).collect();
    if !sim.is_empty() {
        SimBackend::new(cfg, Some(&sim)).map_err(PreflightError::Start)?;
    }
    crate::simulate::runner_subgoals(cfg).map_err(PreflightError::Mission)?;
    Ok(())
}
