//! `formationd sweep`: many random scenarios ([`generator`]), each run in lock-step time on the
//! simulated backend, spread over the machine's cores; a summary of every run and the totals
//! ([`report`]).
//!
//! A user runs it on the generator's own fleets, or with `--base FILE` on random maps around
//! their own fleet, to see how safe a configuration is: contacts, clearances, Zeno bursts, the
//! safety filter's work and the missions that ended BLOCKED.

pub mod cmd;
pub mod generator;
pub mod report;

use crate::simulate::{ContactCounts, RunOptions, RunResult, run_scenario};
use generator::{Generator, NoiseSettings, Scenario};
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

/// How one run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Every leader reached its last goal.
    Arrived,
    /// A leader stopped in BLOCKED (no path from where it stood), with a reason.
    Blocked,
    /// The time limit came first, without a BLOCKED reason.
    Timeout,
    /// The scenario could not be generated or could not start or plan: a generator bug.
    Rejected,
}

/// What one run of a sweep measured (sums and minima over its robots).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Scenario name, `sweep-<seed>-<index>`.
    pub name: String,
    /// Sweep seed.
    pub seed: u64,
    /// Index in the sweep.
    pub index: u64,
    /// The generator's attempt that met every constraint (0: the first draw).
    pub attempt: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Every leader reached its last goal.
    pub goal_reached: bool,
    /// The BLOCKED reason, if a leader stopped in BLOCKED.
    pub blocked: Option<String>,
    /// Why the scenario did not run (generation, start or planning error).
    pub rejected: Option<String>,
    /// Followers.
    pub followers: usize,
    /// Of which l-l.
    pub ll_followers: usize,
    /// Obstacles.
    pub obstacles: usize,
    /// Goals.
    pub goals: usize,
    /// The mission planned its sub-goals.
    pub plan: bool,
    /// Noise settings, if any.
    pub noise: Option<NoiseSettings>,
    /// Contacts of every robot, by kind.
    pub contacts: ContactCounts,
    /// Smallest clearance of any robot to an obstacle or the bounds, m (as `metrics.json`'s
    /// `min_obstacle_clearance_m`; < 0: contact).
    pub min_obstacle_clearance_m: Option<f64>,
    /// Smallest clearance of any robot to the bounds, m.
    pub min_bounds_clearance_m: Option<f64>,
    /// Smallest clearance between two robots, m (none with a single robot).
    pub min_robot_clearance_m: Option<f64>,
    /// Zeno bursts, over every robot.
    pub zeno_bursts: usize,
    /// Mode transitions, over every robot.
    pub mode_transitions: usize,
    /// Ticks in which the safety filter changed a command, over every robot.
    pub safety_interventions: u64,
    /// Ticks in which the safety filter found no safe command, over every robot.
    pub safety_infeasible: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// When every leader had arrived, s.
    pub arrival_time_s: Option<f64>,
    /// The scenario's time limit, s.
    pub time_limit_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_time_s: f64,
    /// The scenario's TOML (not in `sweep.json`; saved for failures).
    #[serde(skip)]
    pub toml: Option<String>,
}

impl RunSummary {
    /// Contacts of every kind.
    pub fn total_contacts(&self) -> usize {
        self.contacts.obstacle + self.contacts.bounds + self.contacts.robot
    }

    /// True when the run is worth saving: a contact, a Zeno burst, a mission neither arrived nor
    /// BLOCKED, or a scenario that did not run.
    pub fn is_failure(&self) -> bool {
        self.total_contacts() > 0
            || self.zeno_bursts > 0
            || matches!(self.outcome, Outcome::Timeout | Outcome::Rejected)
    }

    fn rejected(name: String, seed: u64, index: u64, why: String, scenario: Option<&Scenario>) -> Self {
        Self {
            name,
            seed,
            index,
            attempt: scenario.map_or(0, |s| s.attempt),
            outcome: Outcome::Rejected,
            goal_reached: false,
            blocked: None,
            rejected: Some(why),
            followers: scenario.map_or(0, |s| s.info.followers),
            ll_followers: scenario.map_or(0, |s| s.info.ll_followers),
            obstacles: scenario.map_or(0, |s| s.info.obstacles),
            goals: scenario.map_or(0, |s| s.info.goals),
            plan: scenario.is_some_and(|s| s.info.plan),
            noise: scenario.and_then(|s| s.info.noise),
            contacts: ContactCounts::default(),
            min_obstacle_clearance_m: None,
            min_bounds_clearance_m: None,
            min_robot_clearance_m: None,
            zeno_bursts: 0,
            mode_transitions: 0,
            safety_interventions: 0,
            safety_infeasible: 0,
            sim_time_s: 0.0,
            arrival_time_s: None,
            time_limit_s: scenario.map_or(0.0, |s| s.info.time_limit_s),
            wall_time_s: 0.0,
            toml: scenario.map(|s| s.toml.clone()),
        }
    }

    /// The summary of a finished run of `scenario`.
    pub fn from_result(scenario: &Scenario, result: &RunResult) -> Self {
        let m = &result.metrics;
        let contacts = crate::simulate::run_contact_counts(&result.collisions);
        let finite_min = |f: &dyn Fn(&crate::simulate::RobotMetrics) -> f64| {
            let v = m.robots.iter().map(f).fold(f64::INFINITY, f64::min);
            v.is_finite().then_some(v)
        };
        let outcome = if m.goal_reached {
            Outcome::Arrived
        } else if m.blocked.is_some() {
            Outcome::Blocked
        } else {
            Outcome::Timeout
        };
        let info = &scenario.info;
        Self {
            name: scenario.name.clone(),
            seed: scenario.seed,
            index: scenario.index,
            attempt: scenario.attempt,
            outcome,
            goal_reached: m.goal_reached,
            blocked: m.blocked.clone(),
            rejected: None,
            followers: info.followers,
            ll_followers: info.ll_followers,
            obstacles: info.obstacles,
            goals: info.goals,
            plan: info.plan,
            noise: info.noise,
            contacts,
            min_obstacle_clearance_m: finite_min(&|r| r.min_obstacle_clearance_m),
            min_bounds_clearance_m: finite_min(&|r| r.min_bounds_clearance_m),
            min_robot_clearance_m: finite_min(&|r| r.min_robot_clearance_m),
            zeno_bursts: m.robots.iter().map(|r| r.zeno_bursts).sum(),
            mode_transitions: m.robots.iter().map(|r| r.mode_transitions).sum(),
            safety_interventions: m.robots.iter().map(|r| r.safety_interventions).sum(),
            safety_infeasible: m.robots.iter().map(|r| r.safety_infeasible).sum(),
            sim_time_s: m.sim_time_s,
            arrival_time_s: m.arrival_time_s,
            time_limit_s: scenario.config.scenario.time_limit,
            wall_time_s: m.wall_time_s,
            toml: Some(scenario.toml.clone()),
        }
    }
}

/// Generates and runs scenario `index`.
pub fn run_one(generator: &Generator, index: u64) -> RunSummary {
    let scenario = match generator.generate(index) {
        Ok(s) => s,
        Err(e) => {
            let toml = match &e {
                generator::GenerateError::Invalid { toml, .. } => Some(toml.clone()),
                _ => None,
            };
            let mut r = RunSummary::rejected(generator.name(index), generator.seed(), index, e.to_string(), None);
            r.toml = toml;
            return r;
        }
    };
    let opts = RunOptions { trace_every: 0, ..RunOptions::default() };
    match run_scenario(&scenario.config, &opts, |_, _| {}) {
        Ok(result) => RunSummary::from_result(&scenario, &result),
        Err(e) => RunSummary::rejected(scenario.name.clone(), scenario.seed, index, e.to_string(), Some(&scenario)),
    }
}

/// The runs of a sweep, in index order, and its wall time.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Every run, by index.
    pub runs: Vec<RunSummary>,
    /// Worker threads used.
    pub jobs: usize,
    /// Wall-clock time of the whole sweep, s.
    pub wall_time_s: f64,
}

/// Runs scenarios `0..count` on `jobs` threads (each takes the next index when it is free);
/// `done` is called after every run (from the worker threads). With `quiet` the workers log
/// nothing (the planner's warnings of every run would drown the table; the report has the
/// outcomes).
pub fn run_sweep(
    generator: &Generator,
    count: u64,
    jobs: usize,
    quiet: bool,
    done: impl Fn(&RunSummary) + Sync,
) -> Sweep {
    let jobs = jobs.clamp(1, usize::try_from(count).unwrap_or(usize::MAX).max(1));
    let next = AtomicU64::new(0);
    let runs = Mutex::new(Vec::with_capacity(usize::try_from(count).unwrap_or(0)));
    let start = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                let work = || {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= count {
                            break;
                        }
                        let r = run_one(generator, i);
                        done(&r);
                        runs.lock().expect("no worker panics (panic = abort)").push(r);
                    }
                };
                if quiet {
                    tracing::subscriber::with_default(tracing::subscriber::NoSubscriber::default(), work);
                } else {
                    work();
                }
            });
        }
    });
    let mut runs = runs.into_inner().expect("no worker panics");
    runs.sort_by_key(|r| r.index);
    Sweep { runs, jobs, wall_time_s: start.elapsed().as_secs_f64() }
}

/// Counts of runs so far, for a progress message.
#[derive(Debug, Default)]
pub struct Tally {
    /// Runs done.
    pub done: AtomicUsize,
    /// Runs with a contact.
    pub contacts: AtomicUsize,
    /// Runs that reached the goal.
    pub arrived: AtomicUsize,
    /// Runs that did not run.
    pub rejected: AtomicUsize,
}

impl Tally {
    /// Adds one run.
    pub fn add(&self, r: &RunSummary) {
        self.done.fetch_add(1, Ordering::Relaxed);
        if r.total_contacts() > 0 {
            self.contacts.fetch_add(1, Ordering::Relaxed);
        }
        if r.goal_reached {
            self.arrived.fetch_add(1, Ordering::Relaxed);
        }
        if r.outcome == Outcome::Rejected {
            self.rejected.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// `arrived 12, contacts 1, rejected 0`.
    pub fn message(&self) -> String {
        format!(
            "arrived {}, with contacts {}, rejected {}",
            self.arrived.load(Ordering::Relaxed),
            self.contacts.load(Ordering::Relaxed),
            self.rejected.load(Ordering::Relaxed)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use generator::GeneratorOptions;

    #[test]
    fn a_small_sweep_runs_every_scenario_once_in_order() {
        let g = Generator::new(11, GeneratorOptions::default(), None);
        let calls = AtomicUsize::new(0);
        let sweep = run_sweep(&g, 4, 2, true, |_| {
            calls.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(calls.load(Ordering::Relaxed), 4);
        assert_eq!(sweep.runs.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 1, 2, 3]);
        for r in &sweep.runs {
            assert_ne!(r.outcome, Outcome::Rejected, "{}: {:?}", r.name, r.rejected);
            assert!(r.sim_time_s > 0.0 && r.min_robot_clearance_m.is_some());
            assert_eq!(r.name, format!("sweep-11-{}", r.index));
        }
        // The same scenario alone gives the same run (lock-step, seeded).
        let again = run_one(&g, 2);
        assert_eq!(again.contacts, sweep.runs[2].contacts);
        assert_eq!(again.sim_time_s, sweep.runs[2].sim_time_s);
        let totals = report::totals(&sweep);
        assert_eq!(totals.runs, 4);
        assert_eq!(totals.arrived + totals.blocked + totals.timeout + totals.rejected, 4);
        let options = report::SweepOptions {
            count: 4,
            seed: 11,
            base: None,
            jobs: 2,
            followers: generator::FollowerLaws::Mixed,
            noise: generator::NoiseMode::Mixed,
            save_failures: true,
        };
        let json: serde_json::Value =
            serde_json::from_str(&report::sweep_json(&options, &totals, &sweep.runs)).unwrap();
        assert_eq!(json["runs"].as_array().unwrap().len(), 4);
        assert_eq!(json["totals"]["runs"], 4);
        let table = report::table(&options, &totals);
        assert!(table.contains("contacts robot-obstacle") && table.contains("goals reached"), "{table}");
        let dir = std::env::temp_dir().join(format!("formationd-sweep-test-{}", std::process::id()));
        let n = report::save_failures(&dir, &sweep.runs).unwrap();
        assert_eq!(n, sweep.runs.iter().filter(|r| r.is_failure()).count());
        for r in sweep.runs.iter().filter(|r| r.is_failure()) {
            let text = std::fs::read_to_string(dir.join(format!("{}.toml", r.name))).unwrap();
            assert!(text.starts_with("# saved by formationd sweep: "));
            formation_config::load_str(&text, "saved.toml", None).unwrap();
        }
        let blocked = dir.join("blocked");
        let b = report::save_blocked(&blocked, &sweep.runs).unwrap();
        assert_eq!(b, sweep.runs.iter().filter(|r| r.outcome == Outcome::Blocked && !r.is_failure()).count());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
