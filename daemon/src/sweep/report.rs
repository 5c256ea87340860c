//! The sweep's totals, its table, `sweep.json` and the saved failures.

use super::generator::{FollowerLaws, NoiseMode};
use super::{Outcome, RunSummary, Sweep};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The options of a sweep, as `sweep.json` records them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepOptions {
    /// Scenarios.
    pub count: u64,
    /// Sweep seed.
    pub seed: u64,
    /// Base configuration, if any.
    pub base: Option<PathBuf>,
    /// Worker threads.
    pub jobs: usize,
    /// Follower laws of generated fleets.
    pub followers: FollowerLaws,
    /// Noise.
    pub noise: NoiseMode,
    /// Failures are saved as TOML.
    pub save_failures: bool,
}

/// Contacts of one kind over the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ContactTotals {
    /// Runs with at least one.
    pub runs: usize,
    /// Contacts (start of a touch; see `metrics.json`).
    pub contacts: usize,
}

/// The smallest value of a clearance over the sweep and the run that had it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Extreme {
    /// Clearance, m.
    pub value_m: f64,
    /// Run name.
    pub run: String,
}

/// Runs, arrivals and contacts of one group of runs (by planning, noise, follower laws).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Group {
    /// Runs.
    pub runs: usize,
    /// Of which reached the goal.
    pub arrived: usize,
    /// Of which ended BLOCKED.
    pub blocked: usize,
    /// Of which had a contact.
    pub with_contacts: usize,
}

/// The totals of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Totals {
    /// Runs.
    pub runs: usize,
    /// Runs whose leaders reached the last goal.
    pub arrived: usize,
    /// `arrived` in percent of `runs`.
    pub arrived_percent: f64,
    /// Runs that ended BLOCKED.
    pub blocked: usize,
    /// BLOCKED runs by reason, numbers replaced by `#` ([`reason_kind`]).
    pub blocked_reasons: BTreeMap<String, usize>,
    /// Runs that neither arrived nor ended BLOCKED (time limit).
    pub timeout: usize,
    /// Runs that could not be generated, started or planned.
    pub rejected: usize,
    /// Robot-obstacle contacts.
    pub contacts_obstacle: ContactTotals,
    /// Robot-bounds contacts.
    pub contacts_bounds: ContactTotals,
    /// Robot-robot contacts.
    pub contacts_robot: ContactTotals,
    /// Runs with a contact of any kind.
    pub runs_with_contacts: usize,
    /// Smallest clearance to an obstacle or the bounds (`min_obstacle_clearance_m`).
    pub min_obstacle_clearance: Option<Extreme>,
    /// Smallest clearance to the bounds.
    pub min_bounds_clearance: Option<Extreme>,
    /// Smallest clearance between robots.
    pub min_robot_clearance: Option<Extreme>,
    /// Runs with a Zeno burst.
    pub zeno_runs: usize,
    /// Zeno bursts.
    pub zeno_bursts: usize,
    /// Mode transitions.
    pub mode_transitions: usize,
    /// Ticks in which the safety filter changed a command.
    pub safety_interventions: u64,
    /// Runs in which it did.
    pub safety_intervention_runs: usize,
    /// Ticks in which the safety filter found no safe command.
    pub safety_infeasible: u64,
    /// Runs in which it did not.
    pub safety_infeasible_runs: usize,
    /// Runs by planning, noise and follower laws.
    pub groups: BTreeMap<String, Group>,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time, s.
    pub wall_time_s: f64,
    /// Runs per second of wall time.
    pub runs_per_s: f64,
    /// Worker threads.
    pub jobs: usize,
}

/// A BLOCKED reason with every number replaced by `#`, so that reasons group by kind:
/// `no path from (3.20, 4.10)` becomes `no path from (#, #)`.
pub fn reason_kind(reason: &str) -> String {
    let mut out = String::with_capacity(reason.len());
    let chars: Vec<char> = reason.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let starts_number = c.is_ascii_digit()
            || (c == '-'
                && chars.get(i + 1).is_some_and(char::is_ascii_digit)
                && !out.ends_with(|p: char| p.is_alphanumeric()));
        if starts_number {
            i += 1;
            while i < chars.len()
                && (chars[i].is_ascii_digit()
                    || (chars[i] == '.' && chars.get(i + 1).is_some_and(char::is_ascii_digit)))
            {
                i += 1;
            }
            out.push('#');
        } else {
            out.push(c);
            i += 1;
        }
    }
    out
}

fn lower(slot: &mut Option<Extreme>, value: Option<f64>, run: &str) {
    if let Some(v) = value
        && slot.as_ref().is_none_or(|e| v < e.value_m)
    {
        *slot = Some(Extreme { value_m: v, run: run.to_string() });
    }
}

/// The totals of `sweep`.
pub fn totals(sweep: &Sweep) -> Totals {
    let runs = &sweep.runs;
    let mut t = Totals {
        runs: runs.len(),
        arrived: 0,
        arrived_percent: 0.0,
        blocked: 0,
        blocked_reasons: BTreeMap::new(),
        timeout: 0,
        rejected: 0,
        contacts_obstacle: ContactTotals::default(),
        contacts_bounds: ContactTotals::default(),
        contacts_robot: ContactTotals::default(),
        runs_with_contacts: 0,
        min_obstacle_clearance: None,
        min_bounds_clearance: None,
        min_robot_clearance: None,
        zeno_runs: 0,
        zeno_bursts: 0,
        mode_transitions: 0,
        safety_interventions: 0,
        safety_intervention_runs: 0,
        safety_infeasible: 0,
        safety_infeasible_runs: 0,
        groups: BTreeMap::new(),
        sim_time_s: 0.0,
        wall_time_s: sweep.wall_time_s,
        runs_per_s: runs.len() as f64 / sweep.wall_time_s.max(1e-9),
        jobs: sweep.jobs,
    };
    for r in runs {
        match r.outcome {
            Outcome::Arrived => t.arrived += 1,
            Outcome::Blocked => {
                t.blocked += 1;
                *t.blocked_reasons.entry(reason_kind(r.blocked.as_deref().unwrap_or(""))).or_default() += 1;
            }
            Outcome::Timeout => t.timeout += 1,
            Outcome::Rejected => t.rejected += 1,
        }
        for (kind, n) in [
            (&mut t.contacts_obstacle, r.contacts.obstacle),
            (&mut t.contacts_bounds, r.contacts.bounds),
            (&mut t.contacts_robot, r.contacts.robot),
        ] {
            kind.contacts += n;
            kind.runs += usize::from(n > 0);
        }
        t.runs_with_contacts += usize::from(r.total_contacts() > 0);
        lower(&mut t.min_obstacle_clearance, r.min_obstacle_clearance_m, &r.name);
        lower(&mut t.min_bounds_clearance, r.min_bounds_clearance_m, &r.name);
        lower(&mut t.min_robot_clearance, r.min_robot_clearance_m, &r.name);
        t.zeno_runs += usize::from(r.zeno_bursts > 0);
        t.zeno_bursts += r.zeno_bursts;
        t.mode_transitions += r.mode_transitions;
        t.safety_interventions += r.safety_interventions;
        t.safety_intervention_runs += usize::from(r.safety_interventions > 0);
        t.safety_infeasible += r.safety_infeasible;
        t.safety_infeasible_runs += usize::from(r.safety_infeasible > 0);
        t.sim_time_s += r.sim_time_s;
        if r.outcome != Outcome::Rejected {
            let keys = [
                if r.plan { "planned" } else { "reactive" },
                if r.noise.is_some() { "noise" } else { "no noise" },
                if r.ll_followers > 0 { "with l-l" } else { "l-psi only" },
            ];
            for k in keys {
                let g = t.groups.entry(k.to_string()).or_default();
                g.runs += 1;
                g.arrived += usize::from(r.outcome == Outcome::Arrived);
                g.blocked += usize::from(r.outcome == Outcome::Blocked);
                g.with_contacts += usize::from(r.total_contacts() > 0);
            }
        }
    }
    t.arrived_percent = 100.0 * t.arrived as f64 / t.runs.max(1) as f64;
    t
}

fn extreme(e: &Option<Extreme>) -> String {
    match e {
        Some(e) => format!("{:.3} m ({})", e.value_m, e.run),
        None => "-".to_string(),
    }
}

fn pct(n: usize, of: usize) -> f64 {
    100.0 * n as f64 / of.max(1) as f64
}

/// The table printed at the end of a sweep.
pub fn table(options: &SweepOptions, t: &Totals) -> String {
    let mut s = String::new();
    let base = options.base.as_ref().map_or(String::new(), |b| format!(", base {}", b.display()));
    let laws = match options.followers {
        FollowerLaws::Lpsi => "lpsi",
        FollowerLaws::Mixed => "mixed",
    };
    let noise = match options.noise {
        NoiseMode::Off => "off",
        NoiseMode::On => "on",
        NoiseMode::Mixed => "mixed",
    };
    let _ =
        writeln!(s, "sweep: seed {}, {} scenarios, followers {laws}, noise {noise}{base}", options.seed, options.count);
    let row = |s: &mut String, k: &str, v: String| {
        let _ = writeln!(s, "  {k:<30} {v}");
    };
    row(&mut s, "runs", t.runs.to_string());
    row(&mut s, "goals reached", format!("{} ({:.1} %)", t.arrived, t.arrived_percent));
    row(&mut s, "BLOCKED", format!("{} ({:.1} %)", t.blocked, pct(t.blocked, t.runs)));
    for (reason, n) in &t.blocked_reasons {
        let _ = writeln!(s, "  {:<30} {n:>4}  {}", "", if reason.is_empty() { "(no reason given)" } else { reason });
    }
    row(&mut s, "neither arrived nor BLOCKED", t.timeout.to_string());
    row(&mut s, "rejected (did not run)", t.rejected.to_string());
    let c = |k: &ContactTotals| format!("{} runs, {} contacts", k.runs, k.contacts);
    row(&mut s, "contacts robot-obstacle", c(&t.contacts_obstacle));
    row(&mut s, "contacts robot-bounds", c(&t.contacts_bounds));
    row(&mut s, "contacts robot-robot", c(&t.contacts_robot));
    row(&mut s, "min clearance obstacle/bounds", extreme(&t.min_obstacle_clearance));
    row(&mut s, "min clearance bounds", extreme(&t.min_bounds_clearance));
    row(&mut s, "min clearance robot-robot", extreme(&t.min_robot_clearance));
    row(
        &mut s,
        "Zeno bursts",
        format!("{} runs, {} bursts ({} transitions)", t.zeno_runs, t.zeno_bursts, t.mode_transitions),
    );
    row(
        &mut s,
        "filter interventions",
        format!("{} ticks, in {} runs", t.safety_interventions, t.safety_intervention_runs),
    );
    row(&mut s, "filter infeasible", format!("{} ticks, in {} runs", t.safety_infeasible, t.safety_infeasible_runs));
    for (k, g) in &t.groups {
        row(
            &mut s,
            &format!("  {k}"),
            format!(
                "{} runs: {} arrived ({:.1} %), {} BLOCKED, {} with contacts",
                g.runs,
                g.arrived,
                pct(g.arrived, g.runs),
                g.blocked,
                g.with_contacts
            ),
        );
    }
    row(
        &mut s,
        "wall time",
        format!(
            "{:.2} s on {} threads, {:.1} scenarios/s ({:.0} s simulated)",
            t.wall_time_s, t.jobs, t.runs_per_s, t.sim_time_s
        ),
    );
    s
}

/// One line per run with a contact (and per rejected run), for the end of the report.
pub fn problem_lines(runs: &[RunSummary]) -> Vec<String> {
    let mut out = Vec::new();
    for r in runs {
        if r.total_contacts() > 0 {
            let m = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
            out.push(format!(
                "contact: {} (robot-obstacle {}, robot-bounds {}, robot-robot {}; min clearance obstacle/bounds {}, bounds {}, robot {} m)",
                r.name,
                r.contacts.obstacle,
                r.contacts.bounds,
                r.contacts.robot,
                m(r.min_obstacle_clearance_m),
                m(r.min_bounds_clearance_m),
                m(r.min_robot_clearance_m)
            ));
        }
        if let Some(why) = &r.rejected {
            out.push(format!("rejected: {} ({why})", r.name));
        }
    }
    out
}

/// `sweep.json`: the options, the totals and every run.
#[derive(Debug, Serialize)]
pub struct SweepJson<'a> {
    /// The options.
    pub options: &'a SweepOptions,
    /// The totals.
    pub totals: &'a Totals,
    /// Every run, by index.
    pub runs: &'a [RunSummary],
}

/// `sweep.json` text (pretty, newline-terminated).
pub fn sweep_json(options: &SweepOptions, totals: &Totals, runs: &[RunSummary]) -> String {
    let mut s = serde_json::to_string_pretty(&SweepJson { options, totals, runs }).expect("sweep serializes");
    s.push('\n');
    s
}

/// Why `r` was saved, as a comment line.
fn failure_note(r: &RunSummary) -> String {
    let mut why = Vec::new();
    if r.total_contacts() > 0 {
        why.push(format!(
            "contacts robot-obstacle {}, robot-bounds {}, robot-robot {}",
            r.contacts.obstacle, r.contacts.bounds, r.contacts.robot
        ));
    }
    if r.zeno_bursts > 0 {
        why.push(format!("{} Zeno bursts", r.zeno_bursts));
    }
    match r.outcome {
        Outcome::Timeout => why.push(format!("goal neither reached nor BLOCKED in {:.0} s", r.time_limit_s)),
        Outcome::Rejected => why.push(format!("did not run: {}", r.rejected.as_deref().unwrap_or(""))),
        Outcome::Blocked => {
            why.push(format!("BLOCKED after {:.1} s: {}", r.sim_time_s, r.blocked.as_deref().unwrap_or("")))
        }
        _ => {}
    }
    format!("# saved by formationd sweep: {}\n", why.join("; "))
}

/// Writes the TOML of every failure ([`RunSummary::is_failure`]) to `dir/<name>.toml`, after
/// removing the `sweep-*.toml` files of an earlier sweep there. Returns the number written.
pub fn save_failures(dir: &Path, runs: &[RunSummary]) -> std::io::Result<usize> {
    save_runs(dir, runs, RunSummary::is_failure)
}

/// Writes the TOML of every BLOCKED run (without contacts or Zeno bursts: those are failures)
/// to `dir/<name>.toml`, so that a user can re-run the missions that ended stuck; as
/// [`save_failures`] otherwise.
pub fn save_blocked(dir: &Path, runs: &[RunSummary]) -> std::io::Result<usize> {
    save_runs(dir, runs, |r| r.outcome == Outcome::Blocked && !r.is_failure())
}

/// Writes the TOML of every run that `keep` picks, with a comment line saying what happened.
fn save_runs(dir: &Path, runs: &[RunSummary], keep: impl Fn(&RunSummary) -> bool) -> std::io::Result<usize> {
    if dir.is_dir() {
        for entry in std::fs::read_dir(dir)? {
            let p = entry?.path();
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("sweep-") && name.ends_with(".toml") {
                std::fs::remove_file(&p)?;
            }
        }
    }
    let mut n = 0;
    for r in runs.iter().filter(|r| keep(r)) {
        let Some(toml) = &r.toml else { continue };
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join(format!("{}.toml", r.name)), format!("{}{toml}", failure_note(r)))?;
        n += 1;
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_group_without_numbers() {
        assert_eq!(reason_kind("no path from (3.20, -4.1) to goal 2"), "no path from (#, #) to goal #");
        assert_eq!(reason_kind("leader-1 boxed in"), "leader-# boxed in");
        assert_eq!(reason_kind("v1.5x"), "v#x");
        assert_eq!(reason_kind(""), "");
    }
}
