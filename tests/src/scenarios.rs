//! The shipped scenarios through the whole stack (config -> planner -> automata -> simulator).

use crate::scenario;
use formation_control::params::AutomatonKind;
use formationd::simulate::{RunOptions, RunResult, output, run_scenario};

fn run(name: &str, automaton: Option<AutomatonKind>) -> (formation_config::Config, RunResult) {
    let cfg = formation_config::load_file(&scenario(name)).unwrap_or_else(|e| panic!("{e}"));
    let opts = RunOptions { automaton, ..RunOptions::default() };
    let r = run_scenario(&cfg, &opts, |_, _| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
    (cfg, r)
}

fn assert_no_collision(name: &str, r: &RunResult) {
    assert!(r.collisions.is_empty(), "{name}: collisions {:?}", r.collisions);
    for m in &r.metrics.robots {
        assert_eq!(m.collisions, 0, "{name}: {}", m.id);
        assert!(m.min_obstacle_clearance_m > 0.0 && m.min_robot_clearance_m > 0.0, "{name}: {m:?}");
    }
}

#[test]
fn fig2_reaches_the_goal_in_formation_without_collision() {
    let (cfg, r) = run("fig2", None);
    assert!(r.metrics.goal_reached, "fig2 did not arrive");
    assert_no_collision("fig2", &r);
    for (i, m) in r.metrics.robots.iter().enumerate() {
        let p = cfg.robots[i].params.robot;
        // Spec: d_obs >= 2R keeps the body at least R - a from obstacles.
        assert!(m.min_obstacle_clearance_m >= p.radius - p.a, "{}: clearance {}", m.id, m.min_obstacle_clearance_m);
        if cfg.robots[i].formation.is_some() {
            assert!(m.formation_error_final_m < 0.05, "{}: final error {}", m.id, m.formation_error_final_m);
        }
    }
    // On straight stretches (leader yaw rate ~0 for at least 8 s) every follower is within 5 cm
    // at the end of the stretch.
    let leader = cfg.first_leader().unwrap();
    let mut start = None;
    let mut checked = 0;
    let rows: Vec<_> = r.trace.iter().filter(|t| t.robot == leader).collect();
    for (k, row) in rows.iter().enumerate() {
        let straight = row.omega.abs() < 1e-3 && row.v > 0.1;
        match (straight, start) {
            (true, None) => start = Some(row.time),
            (false, Some(s)) => {
                if row.time - s >= 8.0 {
                    let t_end = rows[k - 1].time;
                    for f in r.trace.iter().filter(|t| (t.time - t_end).abs() < 1e-9 && t.robot != leader) {
                        assert!(
                            f.formation_error < 0.05,
                            "follower {} error {} at t = {t_end}",
                            f.robot,
                            f.formation_error
                        );
                        checked += 1;
                    }
                }
                start = None;
            }
            _ => {}
        }
    }
    assert!(checked >= 3, "no straight stretch long enough was found ({checked} checks)");
}

/// The spec's baseline of §7.4: the naive automaton of the paper's laws alone, without the
/// safety filter (which is not part of the automaton and damps its chatter too).
fn run_naive_without_filter(name: &str) -> RunResult {
    let mut cfg = formation_config::load_file(&scenario(name)).unwrap_or_else(|e| panic!("{e}"));
    for r in &mut cfg.robots {
        r.params.safety.enabled = false;
    }
    let opts = RunOptions { automaton: Some(AutomatonKind::Naive), ..RunOptions::default() };
    run_scenario(&cfg, &opts, |_, _| {}).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn chatter_sliding_removes_zeno_bursts() {
    let (_, s) = run("chatter", Some(AutomatonKind::Sliding));
    let n = run_naive_without_filter("chatter");
    // With the filter on, the naive baseline still chatters.
    let (_, filtered) = run("chatter", Some(AutomatonKind::Naive));
    assert!(filtered.metrics.robots[0].zeno_bursts >= 1, "naive with the filter: {:?}", filtered.metrics.robots[0]);
    assert!(s.metrics.goal_reached);
    let (sl, nl) = (&s.metrics.robots[0], &n.metrics.robots[0]);
    assert_eq!(sl.zeno_bursts, 0, "sliding bursts");
    assert!(sl.mode_transitions <= 6, "sliding transitions {}", sl.mode_transitions);
    assert!(nl.zeno_bursts >= 1, "naive shows no burst: {nl:?}");
    assert!(
        nl.mode_transitions >= 5 * sl.mode_transitions,
        "naive {} vs sliding {}",
        nl.mode_transitions,
        sl.mode_transitions
    );
    assert_no_collision("chatter", &s);
}

#[test]
fn two_leader_corridor_and_wall_arrive_without_collision() {
    for name in ["two-leader", "corridor", "wall"] {
        let (cfg, r) = run(name, None);
        assert!(r.metrics.goal_reached, "{name} did not arrive");
        assert_no_collision(name, &r);
        for (i, m) in r.metrics.robots.iter().enumerate() {
            let p = cfg.robots[i].params.robot;
            assert!(
                m.min_obstacle_clearance_m >= p.radius - p.a,
                "{name}/{}: clearance {}",
                m.id,
                m.min_obstacle_clearance_m
            );
            if cfg.robots[i].formation.is_some() {
                assert!(m.formation_error_final_m < 0.05, "{name}/{}: final error {}", m.id, m.formation_error_final_m);
            }
        }
    }
}

#[test]
fn noisy_has_no_collision() {
    let (_, r) = run("noisy", None);
    assert_no_collision("noisy", &r);
    assert!(r.metrics.goal_reached);
}

fn without_wall_time(json: &str) -> String {
    json.lines().filter(|l| !l.contains("\"wall_time_s\"")).collect::<Vec<_>>().join("\n")
}

#[test]
fn same_seed_gives_identical_metrics() {
    let cfg = formation_config::load_file(&scenario("noisy")).unwrap();
    let go = |seed| {
        let opts = RunOptions { seed: Some(seed), ..RunOptions::default() };
        without_wall_time(&output::metrics_json(&run_scenario(&cfg, &opts, |_, _| {}).unwrap()))
    };
    let a = go(5);
    assert_eq!(a, go(5));
    assert_ne!(a, go(6), "a different seed should change the noisy run");
}

/// What a corner did to one follower: from the trace of `rover-corner` (the corner is the
/// first time the leader is 0.5 m short of the north leg's end).
struct Corner {
    /// Largest slot error on the straight leg before it (from 15 s to 2 s before), m.
    straight_max: f64,
    /// Largest slot error after it, m.
    peak: f64,
    /// From the corner to the last time the error was 0.2 m or more, s.
    settle: f64,
    /// Sign changes of the follower's yaw rate (beyond 0.1 rad/s) within 30 s after it.
    reversals: usize,
}

fn corner_of(r: &RunResult) -> Corner {
    let at = r.trace.iter().find(|t| t.robot == 0 && t.y >= 22.5).expect("the leader reached the corner").time;
    let tail: Vec<_> = r.trace.iter().filter(|t| t.robot == 1).collect();
    let straight_max =
        tail.iter().filter(|t| t.time > at - 15.0 && t.time < at - 2.0).map(|t| t.formation_error).fold(0.0, f64::max);
    let after: Vec<_> = tail.iter().filter(|t| t.time >= at).collect();
    let peak = after.iter().map(|t| t.formation_error).fold(0.0, f64::max);
    let settle = after.iter().filter(|t| t.formation_error >= 0.2).map(|t| t.time - at).fold(0.0, f64::max);
    let signs: Vec<f64> =
        after.iter().filter(|t| t.time < at + 30.0 && t.omega.abs() > 0.1).map(|t| t.omega.signum()).collect();
    let reversals = signs.windows(2).filter(|w| w[0] != w[1]).count();
    Corner { straight_max, peak, settle, reversals }
}

/// Issue 18: a leader and an l-psi follower on ArduPilot-Rover-like vehicles (delay, lags, the
/// vehicle's turn-rate cap) take a 90 degree corner and re-form within 8 s with at most one yaw
/// reversal, slot straight behind and at 120 degrees; straight legs stay within 1 cm.
#[test]
fn rover_corner_re_forms_within_8_s_without_yaw_oscillation() {
    let base = formation_config::load_file(&scenario("rover-corner")).unwrap_or_else(|e| panic!("{e}"));
    for psi_d in [std::f64::consts::PI, 2.0 * std::f64::consts::PI / 3.0] {
        let cfg = with_tail_at(&base, psi_d);
        let r = run_scenario(&cfg, &RunOptions::default(), |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.metrics.goal_reached, "psi_d {psi_d}: did not arrive");
        assert_no_collision("rover-corner", &r);
        let c = corner_of(&r);
        assert!(c.straight_max < 0.01, "psi_d {psi_d}: straight-leg error {} m", c.straight_max);
        assert!(c.settle <= 8.0, "psi_d {psi_d}: settled after {} s (peak {} m)", c.settle, c.peak);
        assert!(c.reversals <= 1, "psi_d {psi_d}: {} yaw reversals", c.reversals);
        assert!(c.peak < 2.5, "psi_d {psi_d}: peak error {} m", c.peak);
    }
}

/// `base` with its follower (robot 1) in an l-psi slot 2 m from its leader at bearing `psi_d`.
fn with_tail_at(base: &formation_config::Config, psi_d: f64) -> formation_config::Config {
    let mut cfg = base.clone();
    let f = cfg.robots[1].formation.as_mut().unwrap();
    f.spec =
        formation_control::automaton::FormationSpec::LPsi(formation_control::laws::lpsi::LPsiSlot { l_d: 2.0, psi_d });
    cfg
}

/// How the leader took the corner: its heading's overshoot past east (rad) and the time from
/// the start of its turn until its heading stays within 5 degrees of east (s).
fn leader_turn_of(r: &RunResult) -> (f64, f64) {
    let at = r.trace.iter().find(|t| t.robot == 0 && t.y >= 22.5).expect("the leader reached the corner").time;
    let turn: Vec<_> = r.trace.iter().filter(|t| t.robot == 0 && t.time >= at - 2.0 && t.time < at + 15.0).collect();
    let overshoot = -turn.iter().map(|t| t.theta).fold(f64::INFINITY, f64::min);
    let start = turn.iter().find(|t| t.omega.abs() > 0.2).expect("the leader turned").time;
    let off = turn.iter().filter(|t| t.theta.abs() > 5f64.to_radians()).map(|t| t.time).fold(start, f64::max);
    (overshoot, off - start)
}

/// Issue 18: the rover-corner vehicle model reproduces the ArduPilot Rover SITL corner within
/// 30 %: driven by the paper's controller, as SITL was (no command shaping, no pace), the
/// follower's peak slot error and settle time for both slots, and the leader's heading
/// overshoot (33 deg) and settle (2.5 s), are within 30 % of the measurements.
#[test]
fn rover_corner_model_reproduces_the_sitl_corner_within_30_percent() {
    let mut base = formation_config::load_file(&scenario("rover-corner")).unwrap_or_else(|e| panic!("{e}"));
    for robot in &mut base.robots {
        robot.params.unshaped = true;
        robot.params.nav.pace_floor = 1.0;
    }
    let within = |what: &str, got: f64, sitl: f64| {
        assert!((got / sitl - 1.0).abs() <= 0.3, "{what}: model {got:.2}, SITL {sitl} (more than 30 % apart)");
    };
    // (psi_d, SITL's peak slot error m, SITL's settle time s): the table.
    for (psi_d, peak, settle) in [(std::f64::consts::PI, 2.47, 17.0), (2.0 * std::f64::consts::PI / 3.0, 2.65, 21.7)] {
        let cfg = with_tail_at(&base, psi_d);
        let r = run_scenario(&cfg, &RunOptions::default(), |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        let c = corner_of(&r);
        within(&format!("psi_d {psi_d:.2}: peak slot error"), c.peak, peak);
        within(&format!("psi_d {psi_d:.2}: settle time"), c.settle, settle);
        let (overshoot, turn_settle) = leader_turn_of(&r);
        within("leader heading overshoot, deg", overshoot.to_degrees(), 33.0);
        within("leader heading settle, s", turn_settle, 2.5);
    }
}

/// Issue 18: on the rover-corner vehicles with pose noise, a follower that reached its slot
/// beside a still leader stays still (heading drift under 1 deg over 60 s); with
/// `align_at_rest` it first turns to its leader's heading with P kept on the slot.
#[test]
fn a_rover_follower_rests_in_its_slot_and_aligns_when_configured() {
    let mut base = formation_config::load_file(&scenario("rover-corner")).unwrap_or_else(|e| panic!("{e}"));
    // A 2 m leg; the follower starts 0.3 m off its slot, turned 0.8 rad.
    base.mission.goals = vec![formation_control::vec2::Vec2::new(3.0, 5.0)];
    base.robots[1].start = Some(formation_control::kinematics::Pose::new(3.3, 1.2, 2.4));
    base.sim.pose_noise = 0.005;
    base.sim.heading_noise = 0.002;
    let opts = RunOptions { settle_time: 75.0, ..RunOptions::default() };
    for align in [false, true] {
        let mut cfg = base.clone();
        cfg.robots[1].params.formation.align_at_rest = align;
        let r = run_scenario(&cfg, &opts, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        assert!(r.metrics.goal_reached, "align {align}: the leader did not arrive");
        assert_no_collision("rover rest", &r);
        let end = r.trace.last().unwrap().time;
        let last_minute = |robot: usize| r.trace.iter().filter(move |t| t.robot == robot && t.time >= end - 60.0);
        let leader_moved = last_minute(0).map(|t| t.v.abs()).fold(0.0, f64::max);
        assert!(leader_moved < 1e-6, "the leader stands still in the last minute: {leader_moved} m/s");
        let headings: Vec<f64> = last_minute(1).map(|t| t.theta).collect();
        let drift = headings.iter().fold(f64::NEG_INFINITY, |m, &h| m.max(h))
            - headings.iter().fold(f64::INFINITY, |m, &h| m.min(h));
        assert!(drift.to_degrees() < 1.0, "align {align}: heading drift {:.3} deg over 60 s", drift.to_degrees());
        let last = |robot: usize| r.trace.iter().rev().find(|t| t.robot == robot).unwrap();
        let (leader, tail) = (last(0), last(1));
        assert!(tail.formation_error < 0.05, "align {align}: {} m off the slot at rest", tail.formation_error);
        let misalignment = formation_control::angle::wrap(tail.theta - leader.theta).abs();
        eprintln!("align {align}: misalignment {misalignment:.3} rad, slot error {:.3} m", tail.formation_error);
        if align {
            assert!(misalignment < 0.05, "aligned: heading {:.3} rad off the leader's", misalignment);
        }
    }
}
