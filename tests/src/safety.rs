//! The safety layer end to end: `formationd sweep` on random scenarios of both follower laws,
//! with and without noise, and every reproduction of a failure found before the layer existed.

use crate::{formationd, workspace};
use std::path::{Path, PathBuf};
use std::process::Command;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("formation-safety-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `formationd sweep` and returns its `sweep.json`.
fn sweep(seed: u64, count: usize, followers: &str, noise: &str) -> serde_json::Value {
    sweep_with(seed, count, &["--followers", followers, "--noise", noise])
}

/// Runs `formationd sweep` with more arguments and returns its `sweep.json`.
fn sweep_with(seed: u64, count: usize, args: &[&str]) -> serde_json::Value {
    let out = out_dir(&format!("sweep-{seed}"));
    let (c, s) = (count.to_string(), seed.to_string());
    let run = Command::new(formationd())
        .args(["sweep", "--count", &c, "--seed", &s])
        .args(args)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("running formationd sweep");
    let text = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(
        run.status.success(),
        "sweep seed {seed} exited {:?}:\n{text}{}",
        run.status,
        String::from_utf8_lossy(&run.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).expect("sweep.json")).expect("JSON")
}

/// The acceptance of the safety issue on one sweep: no contact of any kind, no Zeno burst, at
/// least 97 % of the missions arrive and every other one is BLOCKED with a reason.
fn assert_safe(label: &str, j: &serde_json::Value) {
    let t = &j["totals"];
    for kind in ["contacts_obstacle", "contacts_bounds", "contacts_robot"] {
        assert_eq!(t[kind]["contacts"], 0, "{label}: {kind} {}", t[kind]);
    }
    assert_eq!(t["zeno_bursts"], 0, "{label}: Zeno bursts");
    assert_eq!(t["rejected"], 0, "{label}: scenarios that did not run");
    let runs = t["runs"].as_u64().unwrap();
    let arrived = t["arrived"].as_u64().unwrap();
    assert!(arrived * 100 >= runs * 97, "{label}: {arrived} of {runs} arrived");
    for r in j["runs"].as_array().unwrap() {
        if r["goal_reached"] != true {
            let why = r["blocked"].as_str().unwrap_or_default();
            assert!(!why.is_empty(), "{label}: {} neither arrived nor BLOCKED with a reason: {r}", r["name"]);
        }
        assert!(r["min_obstacle_clearance_m"].as_f64().unwrap() > 0.0, "{label}: {r}");
        assert!(r["min_robot_clearance_m"].as_f64().unwrap() > 0.0, "{label}: {r}");
    }
}

#[test]
fn sweep_lpsi_without_noise_is_safe() {
    assert_safe("l-psi, no noise", &sweep(101, 80, "lpsi", "off"));
}

#[test]
fn sweep_lpsi_with_noise_is_safe() {
    assert_safe("l-psi, noise", &sweep(102, 80, "lpsi", "on"));
}

#[test]
fn sweep_mixed_laws_without_noise_is_safe() {
    assert_safe("mixed, no noise", &sweep(103, 80, "mixed", "off"));
}

#[test]
fn sweep_mixed_laws_with_noise_is_safe() {
    assert_safe("mixed, noise", &sweep(104, 80, "mixed", "on"));
}

/// The demo fleet (a leader and three followers) on the ArduPilot example's vehicles, which lag
/// their set-points (0.6 s speed lag, 50 ms delay): random obstacles and goals round it, with
/// and without noise. Before the filter held lagging vehicles off by their response time, one
/// run of each of these two sweeps ended in a contact (`sweep-6-5` a robot coasting into an
/// obstacle, `sweep-7-1` two robots into each other), and 8 of 800 runs of seeds 1 and 2.
#[test]
fn sweep_on_lagging_vehicles_is_safe() {
    let dir = out_dir("lagging-base");
    std::fs::create_dir_all(&dir).unwrap();
    let examples = workspace().join("config/examples");
    let demo = std::fs::read_to_string(examples.join("demo.toml")).unwrap();
    let rovers = std::fs::read_to_string(examples.join("ardupilot-rovers.toml")).unwrap();
    let start = rovers.find("[vehicle]").expect("the ArduPilot example has a [vehicle]");
    let vehicle = &rovers[start..start + rovers[start..].find("\n\n").unwrap()];
    let base = dir.join("lagging-demo.toml");
    std::fs::write(&base, format!("{demo}\n{vehicle}\n")).unwrap();
    for seed in [6, 7] {
        let j = sweep_with(seed, 10, &["--base", base.to_str().unwrap()]);
        assert_safe(&format!("demo fleet on lagging vehicles, seed {seed}"), &j);
    }
}

fn repro_dir() -> PathBuf {
    workspace().join("../shared/repro/safety")
}

fn simulate(file: &Path, automaton: &str) -> (i32, String, Option<serde_json::Value>) {
    let out = out_dir(file.file_stem().unwrap().to_str().unwrap());
    let run = Command::new(formationd())
        .args(["simulate", "--automaton", automaton, "--scenario"])
        .arg(file)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("running formationd simulate");
    let text = format!("{}{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    let metrics = std::fs::read_to_string(out.join("metrics.json")).ok().map(|s| serde_json::from_str(&s).unwrap());
    (run.status.code().unwrap_or(-1), text, metrics)
}

/// Every reproduction in `shared/repro/safety/`: the slot file is refused with a located
/// error, every other one runs without contact and without Zeno bursts, and arrives or ends
/// BLOCKED with a reason.
#[test]
fn every_safety_reproduction_is_safe_or_refused() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repro_dir())
        .expect("shared/repro/safety beside the checkout")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 11, "{files:?}");
    for f in &files {
        let name = f.file_stem().unwrap().to_str().unwrap();
        let (code, text, metrics) = simulate(f, "sliding");
        if name.starts_with("slot_too_close") {
            assert_eq!(code, 2, "{name}: {text}");
            assert!(text.contains("robots[1].slot") && text.contains("closer to leader"), "{name}: {text}");
            continue;
        }
        assert_eq!(code, 0, "{name}: {text}");
        let m = metrics.unwrap();
        assert!(m["goal_reached"] == true || m["blocked"].as_str().is_some_and(|s| !s.is_empty()), "{name}: {m}");
        for r in m["robots"].as_array().unwrap() {
            assert_eq!(r["collisions"], 0, "{name}: {r}");
            assert_eq!(r["zeno_bursts"], 0, "{name}: {r}");
            assert!(r["min_obstacle_clearance_m"].as_f64().unwrap() > 0.0, "{name}: {r}");
        }
    }
}

/// The filter allocates nothing, on its fast path and through the quadratic program and the
/// brake, and neither does a fleet tick whose robots crowd each other and an obstacle.
#[test]
fn filter_and_crowded_fleet_tick_allocate_nothing() {
    use formation_control::automaton::FormationSpec;
    use formation_control::drive::{DriveLimiter, WheelSpeeds};
    use formation_control::fleet::{FleetController, Observation, RobotCommand, RobotRole, RobotSetup};
    use formation_control::kinematics::{Frame, Pose, Twist};
    use formation_control::laws::lpsi::LPsiSlot;
    use formation_control::params::Params;
    use formation_control::safety::{Boundary, BoundarySet, Neighbour, SafetyInput, SafetyOutcome, filter};
    use formation_control::vec2::Vec2;
    let p = Params::default();
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.0));
    let mut wall = BoundarySet::empty(3.0);
    wall.offer(Boundary { distance: 0.36, normal: Vec2::new(1.0, 0.0) });
    let others = [Neighbour { point: Vec2::new(0.0, 0.9), reach: 0.35, velocity: Vec2::zeros() }];
    let input = SafetyInput {
        me: 9,
        frame: &frame,
        reach: 0.34,
        turn_drift: 0.0,
        lagging: None,
        velocity: Vec2::zeros(),
        boundaries: &wall,
        fleet_reach: 0.35,
        fleet_speed: 0.0,
    };
    let mut outcomes = Vec::with_capacity(16);
    let before = crate::alloc_count::allocations();
    for (v, wheels) in [(0.0, 0.0), (0.4, 0.5), (0.4, 8.0)] {
        let limiter = DriveLimiter::with_wheels(WheelSpeeds { left: wheels, right: wheels });
        let nominal = limiter.limit(Twist::new(v, 0.0), &p.robot, 0.05);
        outcomes.push(filter(nominal, &limiter, &input, &others[..], &p.robot, &p.safety, 0.05).1);
    }
    let filter_allocations = crate::alloc_count::allocations() - before;
    assert_eq!(outcomes, [SafetyOutcome::Nominal, SafetyOutcome::Modified, SafetyOutcome::Braked]);
    assert_eq!(filter_allocations, 0);
    // A leader and 12 followers packed around it, next to a wall: neighbours and the QP in use.
    let mut setups = vec![RobotSetup { params: p, role: RobotRole::Leader }];
    let mut obs = vec![Observation {
        valid: true,
        pose: Pose::new(0.0, 0.0, 0.0),
        boundaries: wall,
        is_new: true,
        ..Observation::default()
    }];
    for k in 1..13 {
        let a = k as f64 * 0.5;
        let spec = FormationSpec::LPsi(LPsiSlot { l_d: 1.2, psi_d: a });
        setups.push(RobotSetup { params: p, role: RobotRole::Follower { spec, leaders: [Some(0), None] } });
        obs.push(Observation { pose: Pose::new(0.8 * a.cos(), 0.8 * a.sin(), a), ..obs[0] });
    }
    let order: Vec<usize> = (0..setups.len()).collect();
    let mut fleet = FleetController::new(&setups, &order);
    let goals: Vec<Vec<Vec2>> =
        (0..setups.len()).map(|i| if i == 0 { vec![Vec2::new(9.0, 0.0)] } else { vec![] }).collect();
    let mut out = vec![RobotCommand::default(); setups.len()];
    let before = crate::alloc_count::allocations();
    let mut intervened = 0;
    for k in 0..200 {
        let now = k as f64 * 0.05;
        for o in &mut obs {
            o.stamp = now;
        }
        fleet.tick(now, 0.05, &obs, &goals, &mut out);
        intervened += out.iter().filter(|c| c.safety.intervened()).count();
    }
    assert_eq!(crate::alloc_count::allocations() - before, 0, "allocations in 200 crowded ticks");
    assert!(intervened > 100, "the crowd must make the filter work: {intervened}");
}
