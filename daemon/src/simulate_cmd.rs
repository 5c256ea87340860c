//! `formationd simulate`: run a scenario and write its files, with a progress bar on a terminal;
//! with `--realtime`, at the wall clock's pace and served to the live view.

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAILURE};
use crate::simulate::{RunError, RunOptions, Watch, output, run_watched};
use anyhow::Result;
use formation_config::Config;
use formation_control::params::AutomatonKind;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

/// How a run is watched while it goes.
#[derive(Debug, Clone, Copy, Default)]
pub struct Live {
    /// Keep to the wall clock; SIGINT and SIGTERM end the run early (its files are written).
    pub realtime: bool,
    /// Serve the live view here (only with `realtime`: a lock-step run is over in moments).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// Runs the scenario, writes `out/`, prints a one-line summary per robot.
pub fn run(
    cfg: &Config,
    automaton: Option<AutomatonKind>,
    seed: Option<u64>,
    out: &Path,
    live: Live,
) -> Result<ExitCode> {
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
    let opts = RunOptions { automaton, seed, realtime: live.realtime, ..RunOptions::default() };
    let stop = if live.realtime { Some(crate::run_cmd::termination_flag()?) } else { None };
    let viewer = match (live.realtime, live.foxglove) {
        (true, Some(addr)) => {
            let goals = match crate::simulate::runner_subgoals(cfg) {
                Ok(g) => g,
                Err(e) => {
                    eprintln!("formationd: {e}");
                    return Ok(ExitCode::from(EXIT_BAD_INPUT));
                }
            };
            crate::record::session::start(cfg, &goals, None, Some(addr), 0)?
        }
        _ => None,
    };
    let (mut tap, writer) = match viewer {
        Some((tap, writer, _notes)) => (Some(tap), Some(writer)),
        None => (None, None),
    };
    let watch = Watch { tap: tap.as_mut(), stop: stop.as_deref() };
    let result = run_watched(cfg, &opts, watch, |t, _| {
        if let Some(b) = &bar {
            b.set_position((t * 10.0) as u64);
        }
    });
    // The tap's end closes the ring: the writer sends what is left and stops.
    drop(tap);
    let viewed = writer.map(|w| crate::record::session::finish(w, None).0);
    let result = match result {
        Ok(r) => r,
        Err(e @ (RunError::Start(_) | RunError::Plan(_))) => {
            eprintln!("formationd: {e}");
            return Ok(ExitCode::from(EXIT_BAD_INPUT));
        }
    };
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
        println!("stopped by a signal at {:.2} s of sim time", result.metrics.sim_time_s);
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
    if let Some(line) = viewed {
        println!("{}", line.trim_start());
    }
    println!("wrote {}/metrics.json, trace.csv, plot.svg, run.mcap", out.display());
    let contacts = crate::simulate::run_contact_counts(&result.collisions);
    let total = contacts.obstacle + contacts.bounds + contacts.robot;
    if total > 0 {
        eprintln!(
            "formationd: {total} contacts (robot-obstacle {}, robot-bounds {}, robot-robot {}): see {}/metrics.json",
            contacts.obstacle,
            contacts.bounds,
            contacts.robot,
            out.display()
        );
        return Ok(ExitCode::from(EXIT_FAILURE));
    }
    Ok(ExitCode::SUCCESS)
}
