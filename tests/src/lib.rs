//! # formation-tests
//!
//! End-to-end tests of Formation: scenario runs through the whole stack, the `formationd`
//! binary's commands and exit codes, and (with the daemon) tests across processes.
//! Everything is in this one crate so the suite links few test binaries.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ lives in the workspace")
}

/// A file under `config/scenarios/`.
pub fn scenario(name: &str) -> PathBuf {
    workspace().join("config/scenarios").join(format!("{name}.toml"))
}

/// Path of the `formationd` binary, built (once per test run) with the profile of this test binary.
pub fn formationd() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
        let release = !cfg!(debug_assertions);
        let mut cmd = std::process::Command::new(cargo);
        cmd.current_dir(workspace()).args(["build", "-q", "-p", "formationd", "--bin", "formationd"]);
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("running cargo build for formationd");
        assert!(status.success(), "building formationd failed");
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> -> target/<profile>/formationd
        let dir = exe.parent().and_then(Path::parent).expect("target profile directory");
        let bin = dir.join("formationd");
        assert!(bin.exists(), "{} missing", bin.display());
        bin
    })
}

#[cfg(test)]
mod alloc_count;
#[cfg(test)]
mod autopilot;
#[cfg(test)]
mod cli;
#[cfg(test)]
mod foxglove_app;
#[cfg(test)]
mod goals;
#[cfg(test)]
mod procs;
#[cfg(test)]
mod rovers;
#[cfg(test)]
mod rt;
#[cfg(test)]
mod safety;
#[cfg(test)]
mod scenarios;
