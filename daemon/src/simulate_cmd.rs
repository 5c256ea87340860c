//! `formationd simulate`: run a scenario and write its files, with a progress bar on a terminal.

use crate::cli::EXIT_BAD_INPUT;
use crate::simulate::{RunError, RunOptions, output, run_scenario};
use anyhow::Result;
use formation_config::Config;
use formation_control::params::AutomatonKind;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

/// Runs the scenario, writes `out/`, prints a one-line summary per robot.
pub fn run(cfg: &Config, automaton: Option<AutomatonKind>, seed: Option<u64>, out: &Path) -> Result<ExitCode> {
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new((cfg.scenario.time_limit * 10.0) as u64);
        b.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} (0.1 s of sim time)").expect("template"),
        );
        b.set_message(cfg.scenario.name.clone());
        Some(b)
    } else {
        None
    };
    let opts = RunOptions { automaton, seed, ..RunOptions::default() };
    let result = match run_scenario(cfg, &opts, |t, _| {
        if let Some(b) = &bar {
            b.set_position((t * 10.0) as u64);
        }
    }) {
        Ok(r) => r,
        Err(e @ (RunError::Start(_) | RunError::Plan(_))) => {
            eprintln!("formationd: {e}");
            return Ok(ExitCode::from(EXIT_BAD_INPUT));
        }
    };
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    output::write_all(&result, cfg, out)?;
    let m = &result.metrics;
    println!(
        "{}: {} in {:.2} s sim time ({:.3} s wall, {:.0}x real time), {} automaton",
        m.scenario,
        if m.goal_reached { "goal reached" } else { "goal NOT reached" },
        m.sim_time_s,
        m.wall_time_s,
        m.sim_time_s / m.wall_time_s.max(1e-9),
        m.automaton
    );
    for r in &m.robots {
        println!(
            "  {:<10} {:<8} err final {:.3} m rms {:.3} m | clearance obst {:.3} m robots {:.3} m | collisions {} | transitions {} bursts {}",
            r.id,
            r.role,
            r.formation_error_final_m,
            r.formation_error_rms_m,
            r.min_obstacle_clearance_m,
            r.min_robot_clearance_m,
            r.collisions,
            r.mode_transitions,
            r.zeno_bursts
        );
    }
    println!("wrote {}/metrics.json, trace.csv, plot.svg, run.mcap", out.display());
    Ok(ExitCode::SUCCESS)
}
