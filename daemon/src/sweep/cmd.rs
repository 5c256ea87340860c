//! The `formationd sweep` command: generate, run, report, save the failures.

use super::generator::{Base, GenerateError, Generator, GeneratorOptions};
use super::report::{self, SweepOptions};
use super::{Tally, run_sweep};
use crate::cli::{EXIT_BAD_INPUT, EXIT_FAILURE};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

/// Runs a sweep with `options`, writes `out/sweep.json` (and `out/failures/`, `out/blocked/`),
/// prints the table.
/// Exit code: 0 without contacts, 1 with a contact or a scenario that did not run, 2 for a bad
/// base configuration.
pub fn run(options: &SweepOptions, out: &Path) -> Result<ExitCode> {
    let base = match &options.base {
        Some(path) => match Base::load(path) {
            Ok(b) => Some(b),
            Err(e @ (GenerateError::Base(_) | GenerateError::BaseText { .. })) => {
                eprintln!("formationd: --base: {e}");
                return Ok(ExitCode::from(EXIT_BAD_INPUT));
            }
            Err(e) => return Err(e).context("loading the base configuration"),
        },
        None => None,
    };
    let generator =
        Generator::new(options.seed, GeneratorOptions { followers: options.followers, noise: options.noise }, base);
    std::fs::create_dir_all(out).with_context(|| format!("creating output directory {}", out.display()))?;
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = ProgressBar::new(options.count);
        b.set_style(
            ProgressStyle::with_template("sweep [{bar:40}] {pos}/{len} {msg} ({elapsed}, {eta} left)")
                .expect("template")
                .progress_chars("=> "),
        );
        b
    });
    let tally = Tally::default();
    // Per-run log messages only with -v (or RUST_LOG at debug).
    let quiet = tracing::level_filters::LevelFilter::current() < tracing::level_filters::LevelFilter::DEBUG;
    let sweep = run_sweep(&generator, options.count, options.jobs, quiet, |r| {
        tally.add(r);
        if let Some(b) = &bar {
            b.inc(1);
            b.set_message(tally.message());
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let totals = report::totals(&sweep);
    let json = out.join("sweep.json");
    std::fs::write(&json, report::sweep_json(options, &totals, &sweep.runs))
        .with_context(|| format!("writing {}", json.display()))?;
    // Files first: the table may go to a pipe that closes early (`| head`).
    let failures = out.join("failures");
    let blocked = out.join("blocked");
    let saved = if options.save_failures {
        let n = report::save_failures(&failures, &sweep.runs)
            .with_context(|| format!("writing failures to {}", failures.display()))?;
        let b = report::save_blocked(&blocked, &sweep.runs)
            .with_context(|| format!("writing BLOCKED runs to {}", blocked.display()))?;
        Some((n, b))
    } else {
        None
    };
    print!("{}", report::table(options, &totals));
    for p in report::problem_lines(&sweep.runs) {
        println!("{p}");
    }
    match saved {
        Some((n, b)) => println!(
            "wrote {}; {n} failure scenarios in {}, {b} BLOCKED ones in {}",
            json.display(),
            failures.display(),
            blocked.display()
        ),
        None => println!("wrote {}", json.display()),
    }
    let contacts = totals.runs_with_contacts > 0;
    if contacts || totals.rejected > 0 {
        if totals.rejected > 0 {
            eprintln!(
                "formationd: {} scenarios did not run (the reasons are above and in sweep.json; without --base that is a generator bug)",
                totals.rejected
            );
        }
        if contacts {
            eprintln!("formationd: contacts in {} of {} runs", totals.runs_with_contacts, totals.runs);
        }
        return Ok(ExitCode::from(EXIT_FAILURE));
    }
    Ok(ExitCode::SUCCESS)
}
