//! # formation-config
//!
//! Schema, loading and validation of a Formation configuration: the fleet (robots, roles,
//! formation slots, bodies, HAL backends), the map (bounds, circles, polygons), gains and
//! thresholds, control rate, failsafe timeouts, the mission, the goal server and the simulator.
//!
//! Parsing is raw first (serde with `deny_unknown_fields`; absent values are `None`), then one
//! validation pass produces typed values ([`Config`]). Every error names the file, the line and
//! column and the field path ([`ConfigError`]); a typo never falls back to a default.
//!
//! ```
//! let cfg = formation_config::embedded_default().unwrap();
//! assert_eq!(cfg.robots.len(), 4);
//! let err = formation_config::load_str("[fleet]\nname = 3\n", "bad.toml", None).unwrap_err();
//! assert!(err.to_string().starts_with("bad.toml:2:8: fleet.name:"), "{err}");
//! ```

mod error;
pub mod geometry;
pub mod map;
mod model;
pub mod ranges;
mod raw;
pub mod slots;
mod span;
mod validate;

pub use error::{ConfigError, ConfigErrorKind};
pub use model::*;
pub use validate::{check_mavlink_url, parse_automaton, parse_channel_layout, parse_loop_sync};

use std::path::{Path, PathBuf};
use validate::Source;

/// The built-in demo configuration (the seed's Fig. 2 fleet on a demo map), also shipped as
/// `config/examples/demo.toml`.
pub const EMBEDDED_DEFAULT: &str = include_str!("../examples/demo.toml");

/// Name used for the embedded default in messages.
pub const EMBEDDED_NAME: &str = "<embedded default>";

/// The embedded default configuration, validated.
pub fn embedded_default() -> Result<Config, ConfigError> {
    load_str(EMBEDDED_DEFAULT, EMBEDDED_NAME, None)
}

fn io_error(file: &str, e: std::io::Error) -> ConfigError {
    ConfigError {
        file: file.to_string(),
        location: None,
        path: String::new(),
        kind: ConfigErrorKind::Io(e.to_string()),
    }
}

/// Loads and validates a configuration file; a `[map] file` is resolved next to it.
pub fn load_file(path: &Path) -> Result<Config, ConfigError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| io_error(&name, e))?;
    load_str(&text, &name, path.parent())
}

/// Validates a configuration held in memory. `base_dir` resolves a relative `[map] file`.
pub fn load_str(text: &str, name: &str, base_dir: Option<&Path>) -> Result<Config, ConfigError> {
    let src = Source { file: name, text };
    let raw: raw::RawConfig = validate::parse(&src)?;
    let mut read_map = |file: &str| {
        let p = match base_dir {
            Some(d) => d.join(file),
            None => PathBuf::from(file),
        };
        load_map_file(&p)
    };
    validate::config(&src, raw, &mut read_map)
}

/// Loads and validates a map file (top-level `[bounds]` and `[[obstacles]]`).
pub fn load_map_file(path: &Path) -> Result<map::Map, ConfigError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| io_error(&name, e))?;
    load_map_str(&text, &name)
}

/// Validates a map held in memory.
pub fn load_map_str(text: &str, name: &str) -> Result<map::Map, ConfigError> {
    let src = Source { file: name, text };
    let raw: raw::RawMapFile = validate::parse(&src)?;
    validate::map(&src, &[], &raw.bounds, &raw.obstacles)
}

#[cfg(test)]
mod tests;
