//! Closed-loop verification scenarios of spec §10 (D1 to D6): 20 Hz zero-order hold, exact
//! unicycle integration, and the drive limits of §8 in every loop.

use crate::angle::wrap;
use crate::automaton::{
    FollowerAutomaton, FollowerInput, FormationSpec, LeaderAutomaton, LeaderInput, LeaderView, Mode,
};
use crate::chatter::chatter_stats;
use crate::drive::DriveLimiter;
use crate::fleet::{FleetController, Observation, RobotCommand, RobotRole, RobotSetup};
use crate::kinematics::{Frame, Pose, Twist, integrate};
use crate::laws::LeaderState;
use crate::laws::ll::{LegGeometry, LlSlot, ll_control};
use crate::laws::lpsi::{LPsiGeometry, LPsiMemory, LPsiSlot, lpsi_control};
use crate::laws::obstacle::ObstacleObs;
use crate::params::{AutomatonKind, Params};
use crate::test_support::{circle_boundaries, rng, uniform};
use crate::vec2::{Vec2, e};
use core::f64::consts::PI;

const DT: f64 = 0.05;

fn leader_params() -> Params {
    Params::default()
}

fn follower_params() -> Params {
    let mut p = Params::default();
    p.robot.max_point_speed = 0.60;
    p
}

/// The D2 leader: v = 0.3, omega = 0.2 sin(2 pi t / 25).
fn curve(t: f64) -> Twist {
    Twist::new(0.3, 0.2 * (2.0 * PI * t / 25.0).sin())
}

/// Drives a leader with an open-loop input through the limits; returns the applied twist.
struct OpenLoop {
    pose: Pose,
    limiter: DriveLimiter,
    applied: Twist,
}

impl OpenLoop {
    fn new(pose: Pose) -> Self {
        Self { pose, limiter: DriveLimiter::new(), applied: Twist::ZERO }
    }
    fn step(&mut self, u: Twist, p: &Params) {
        self.applied = self.limiter.apply(u, &p.robot, DT).twist;
        self.pose = integrate(&self.pose, self.applied, DT);
    }
    fn state(&self) -> LeaderState {
        LeaderState { pose: self.pose, twist: self.applied }
    }
}

fn slot_start(leader: &Pose, slot: &LPsiSlot, a: f64, offset: Vec2, heading: f64) -> Pose {
    let p = leader.origin() + slot.l_d * e(leader.theta + slot.psi_d) + offset;
    Pose::new(p.x - a * heading.cos(), p.y - a * heading.sin(), heading)
}

/// [D1] Goal navigation through five sub-goals with switching at d_sub and arrival.
#[test]
fn d1_navigation_through_subgoals() {
    let p = leader_params();
    let goals =
        [Vec2::new(2.0, 0.0), Vec2::new(3.5, 1.5), Vec2::new(3.5, 3.5), Vec2::new(1.5, 4.5), Vec2::new(0.0, 3.0)];
    let mut aut = LeaderAutomaton::new();
    let mut lim = DriveLimiter::new();
    let mut pose = Pose::new(0.0, 0.0, PI / 2.0);
    let mut arrived_at = None;
    let mut max_v: f64 = 0.0;
    for k in 0..1200 {
        let input = LeaderInput { pose, data_age: 0.0, obstacle: None, goals: &goals };
        let before = aut.subgoal();
        let out = aut.step(&input, &p);
        if out.subgoal_advanced {
            let dist = (goals[before] - pose.offset_point(p.robot.a)).norm();
            assert!(dist <= p.nav.subgoal_distance + 1e-12, "switched at {dist} m");
        }
        if out.mode == Mode::Arrived {
            arrived_at = Some(k as f64 * DT);
            let err = (goals[4] - pose.offset_point(p.robot.a)).norm();
            assert!(err <= p.nav.arrive_tolerance, "final error {err}");
            break;
        }
        let u = lim.apply(out.twist, &p.robot, DT).twist;
        max_v = max_v.max(u.v.abs());
        pose = integrate(&pose, u, DT);
    }
    let t = arrived_at.expect("leader arrived");
    assert!((20.0..40.0).contains(&t), "arrived at {t} s");
    assert!(max_v <= p.robot.max_point_speed + 1e-9);
}

/// Settle time and final errors of one l-psi follower behind a D2 leader.
fn lpsi_run(slot: LPsiSlot, offset: Vec2, heading_offset: f64, straight: bool) -> (f64, f64, f64, f64, usize) {
    let (lp, fp) = (leader_params(), follower_params());
    let mut leader = OpenLoop::new(Pose::new(0.0, 0.0, 0.0));
    let mut f = slot_start(&leader.pose, &slot, fp.robot.a, offset, heading_offset);
    let mut lim = DriveLimiter::new();
    let mut mem = LPsiMemory::default();
    let mut settle = None;
    let mut last_el: f64 = 0.0;
    let mut last_epsi: f64 = 0.0;
    let mut fallback_ticks = 0;
    let n = (60.0 / DT) as usize;
    for k in 0..n {
        let t = k as f64 * DT;
        let out = lpsi_control(&f, &leader.state(), &slot, &fp.robot, &fp.formation, &mut mem).unwrap();
        assert!(out.twist.is_finite());
        fallback_ticks += out.guarded as usize;
        let u = lim.apply(out.twist, &fp.robot, DT).twist;
        f = integrate(&f, u, DT);
        leader.step(if straight { Twist::new(0.3, 0.0) } else { curve(t) }, &lp);
        let g = LPsiGeometry::new(&f, &leader.pose, fp.robot.a);
        let (el, epsi) = ((slot.l_d - g.l).abs(), wrap(slot.psi_d - g.psi()).abs());
        let good = el < 0.02 && epsi < 0.02;
        match (good, settle) {
            (true, None) => settle = Some(t + DT),
            (false, Some(_)) => settle = None,
            _ => {}
        }
        if t > 50.0 {
            last_el = last_el.max(el);
            last_epsi = last_epsi.max(epsi);
        }
    }
    let theta_ls = wrap(leader.pose.theta - f.theta).abs();
    (settle.unwrap_or(f64::INFINITY), last_el, last_epsi, theta_ls, fallback_ticks)
}

/// [D2] Three l-psi followers from 20 random starts each converge while the leader drives a curve.
#[test]
fn d2_lpsi_followers_converge_from_random_starts() {
    let slots = [
        LPsiSlot { l_d: 1.0, psi_d: 2.0 * PI / 3.0 },
        LPsiSlot { l_d: 1.0, psi_d: -2.0 * PI / 3.0 },
        LPsiSlot { l_d: 1.6, psi_d: PI },
    ];
    let mut rng = rng(2);
    let mut settles = Vec::new();
    for slot in slots {
        for _ in 0..20 {
            let off = Vec2::new(uniform(&mut rng, -1.0, 1.0), uniform(&mut rng, -1.0, 1.0));
            let heading = uniform(&mut rng, -PI, PI);
            let (settle, el, epsi, _, _) = lpsi_run(slot, off, heading, false);
            assert!(settle < 20.0, "slot {slot:?} start {off:?}/{heading}: settle {settle}");
            assert!(el < 5e-3 && epsi < 5e-3, "slot {slot:?}: final errors {el} m, {epsi} rad");
            settles.push(settle);
        }
    }
    settles.sort_by(f64::total_cmp);
    assert!(settles[settles.len() / 2] < 10.0, "median settle {}", settles[settles.len() / 2]);
}

/// [D2b] Behind a straight leader the relative heading decays to zero.
#[test]
fn d2b_straight_leader_aligns_headings() {
    let (_, _, _, theta_ls, _) = lpsi_run(LPsiSlot { l_d: 1.6, psi_d: PI }, Vec2::new(0.5, -0.4), 1.0, true);
    assert!(theta_ls < 1e-6, "theta_ls {theta_ls}");
}

/// The D3 setup: leader 1 on the curve, leader 2 an l-psi follower at (1.2, psi12(t)), follower
/// 3 on l-l. Returns (max final error, max |omega3|, damped ticks, same side as start).
fn ll_run(
    f_start: Pose,
    psi12: impl Fn(f64) -> f64,
    l12: impl Fn(f64) -> f64,
    duration: f64,
) -> (f64, f64, usize, bool, f64) {
    let (lp, fp) = (leader_params(), follower_params());
    let mut l1 = OpenLoop::new(Pose::new(0.0, 0.0, 0.0));
    let s12 = |t: f64| LPsiSlot { l_d: l12(t), psi_d: psi12(t) };
    let mut l2 = OpenLoop::new(slot_start(&l1.pose, &s12(0.0), fp.robot.a, Vec2::zeros(), 0.0));
    let mut mem2 = LPsiMemory::default();
    let mut f = f_start;
    let mut lim = DriveLimiter::new();
    let slot = LlSlot { l13_d: 1.2, l23_d: 1.2 };
    let side = |f: &Pose, l1: &Pose, l2: &Pose| {
        let d = l2.origin() - l1.origin();
        crate::vec2::cross(&d, &(f.offset_point(fp.robot.a) - l1.origin())) > 0.0
    };
    let start_side = side(&f, &l1.pose, &l2.pose);
    let (mut worst_final, mut max_w, mut damped) = (0.0f64, 0.0f64, 0usize);
    let mut settle = None;
    let n = (duration / DT) as usize;
    for k in 0..n {
        let t = k as f64 * DT;
        let out = ll_control(&f, &l1.state(), &l2.state(), &slot, &fp.robot, &fp.formation).unwrap();
        assert!(out.twist.is_finite());
        damped += out.guarded as usize;
        let u = lim.apply(out.twist, &fp.robot, DT).twist;
        max_w = max_w.max(u.omega.abs());
        f = integrate(&f, u, DT);
        let u2 = lpsi_control(&l2.pose, &l1.state(), &s12(t), &fp.robot, &fp.formation, &mut mem2).unwrap().twist;
        l2.step(u2, &fp);
        l1.step(curve(t), &lp);
        let e1 = LegGeometry::new(&f, &l1.pose, fp.robot.a).l - slot.l13_d;
        let e2 = LegGeometry::new(&f, &l2.pose, fp.robot.a).l - slot.l23_d;
        let err = e1.abs().max(e2.abs());
        match (err < 0.02, settle) {
            (true, None) => settle = Some(t),
            (false, Some(_)) => settle = None,
            _ => {}
        }
        if t > duration - 10.0 {
            worst_final = worst_final.max(err);
        }
    }
    (worst_final, max_w, damped, start_side == side(&f, &l1.pose, &l2.pose), settle.unwrap_or(f64::INFINITY))
}

fn ll_slot_start(offset: Vec2, heading: f64) -> Pose {
    // Equilateral slot behind-left of the leader pair: leader 2 sits 1.2 m to the right of leader 1.
    let p = Vec2::new(-1.2 * (PI / 6.0).cos() * 1.0, -0.6) + offset;
    let a = 0.1;
    Pose::new(p.x - a * heading.cos(), p.y - a * heading.sin(), heading)
}

/// [D3] The l-l follower converges from random starts behind two moving leaders.
#[test]
fn d3_ll_follower_converges() {
    let mut rng = rng(3);
    for _ in 0..10 {
        let start = ll_slot_start(
            Vec2::new(uniform(&mut rng, -0.4, 0.4), uniform(&mut rng, -0.3, 0.3)),
            uniform(&mut rng, -PI, PI),
        );
        let (err, _, _, same, settle) = ll_run(start, |_| -PI / 2.0, |_| 1.2, 60.0);
        assert!(err < 5e-3, "final error {err}");
        assert!(settle < 20.0, "settle {settle}");
        assert!(same, "mirror side switched");
    }
}

/// [D3b] Starting 2 cm off the leaders' line: damped least squares, finite commands, convergence.
#[test]
fn d3b_near_collinear_start() {
    // Leader 2 at (0.1, -1.2) - its P is at the slot; the line through both origins is x ~ 0.
    let start = Pose::new(-0.02 - 0.1, -0.6, 0.0);
    let (err, max_w, damped, _, _) = ll_run(start, |_| -PI / 2.0, |_| 1.2, 60.0);
    assert!(damped > 0, "DLS never engaged");
    assert!(max_w.is_finite() && max_w <= 4.7);
    assert!(err < 5e-3, "final error {err}");
}

/// [D3c] Leader 2 weaves (psi12_d +- 0.35 rad): the l-l follower stays accurate.
#[test]
fn d3c_weaving_second_leader() {
    let start = ll_slot_start(Vec2::new(0.1, 0.05), 0.0);
    let (err, max_w, _, same, _) = ll_run(start, |t| -PI / 2.0 + 0.35 * (2.0 * PI * t / 10.0).sin(), |_| 1.2, 60.0);
    assert!(err < 5e-3, "error {err}");
    assert!(max_w < 4.7 && same);
}

/// [D3d] Leader 2 drifts out to an infeasible triangle (l12 = 3 m) and back: finite commands,
/// recovery on the original side.
#[test]
fn d3d_infeasible_triangle_and_recovery() {
    let l12 = |t: f64| {
        if t < 10.0 {
            1.2
        } else if t < 20.0 {
            1.2 + 1.8 * (t - 10.0) / 10.0
        } else if t < 30.0 {
            3.0 - 1.8 * (t - 20.0) / 10.0
        } else {
            1.2
        }
    };
    let start = ll_slot_start(Vec2::zeros(), 0.0);
    let (err, max_w, damped, same, _) = ll_run(start, |_| -PI / 2.0, l12, 60.0);
    assert!(damped > 0, "the infeasible stretch should engage DLS");
    assert!(max_w.is_finite() && max_w <= 4.7);
    assert!(same, "follower switched to the mirror solution");
    assert!(err < 5e-3, "error after recovery {err}");
}

/// A leader driving from `start` to `goal` past one circular obstacle; returns
/// (transitions, bursts, arrived, min body clearance, guarded ticks).
fn obstacle_pass(center: Vec2, radius: f64, kind: AutomatonKind) -> (usize, usize, bool, f64, usize) {
    let mut p = leader_params();
    p.automaton = kind;
    let goals = [Vec2::new(8.0, 0.0)];
    let ob = ObstacleObs { id: 0, center, radius };
    let mut aut = LeaderAutomaton::new();
    let mut lim = DriveLimiter::new();
    let mut pose = Pose::new(0.0, 0.0, 0.0);
    let mut times = Vec::new();
    let mut clearance = f64::INFINITY;
    let mut guarded = 0;
    let mut arrived = false;
    for k in 0..1600 {
        let input = LeaderInput { pose, data_age: 0.0, obstacle: Some(ob), goals: &goals };
        let out = aut.step(&input, &p);
        assert!(out.twist.is_finite() && out.fault.is_none());
        guarded += out.guarded as usize;
        if out.transition.is_some() {
            times.push(k as f64 * DT);
        }
        if out.mode == Mode::Arrived {
            arrived = true;
            break;
        }
        pose = integrate(&pose, lim.apply(out.twist, &p.robot, DT).twist, DT);
        clearance = clearance.min((center - pose.origin()).norm() - radius - p.robot.radius);
    }
    let stats = chatter_stats(&times, 5, 1.0);
    (stats.transitions, stats.bursts, arrived, clearance, guarded)
}

/// [D4] Offset and head-on obstacle: the sliding automaton passes with at most 6 transitions and
/// no Zeno burst; the naive baseline chatters.
#[test]
fn d4_sliding_removes_chattering() {
    for center in [Vec2::new(4.0, 0.25), Vec2::new(4.0, 0.0)] {
        let (n, bursts, arrived, clearance, guarded) = obstacle_pass(center, 0.5, AutomatonKind::Sliding);
        assert!(
            arrived && bursts == 0 && n <= 6,
            "sliding at {center:?}: {n} transitions, {bursts} bursts, arrived {arrived}"
        );
        assert!(clearance > 0.1 - 1e-9, "body clearance {clearance} below R - a");
        if center.y == 0.0 {
            assert!(guarded > 0, "head-on needs the tie-break");
        }
        let (nn, nb, _, _, _) = obstacle_pass(center, 0.5, AutomatonKind::Naive);
        assert!(nb >= 1, "naive at {center:?}: {nn} transitions, {nb} bursts");
        assert!(nn >= 2 * n, "naive {nn} vs sliding {n}");
    }
}

/// [D4b] Sweep of offsets and radii: sliding never bursts, stays clear and arrives.
#[test]
fn d4b_sweep() {
    let (mut naive_bursts, mut slide_total) = (0, 0);
    for offset in [0.6, 0.3, 0.1, 0.0, -0.1, -0.3, -0.6] {
        for radius in [0.3, 0.5, 0.8] {
            let c = Vec2::new(4.0, offset);
            let (n, bursts, arrived, clearance, _) = obstacle_pass(c, radius, AutomatonKind::Sliding);
            assert!(
                arrived && bursts == 0 && n <= 6 && clearance > 0.0,
                "offset {offset} r {radius}: {n} tr, {bursts} bursts, clearance {clearance}, arrived {arrived}"
            );
            slide_total += n;
            naive_bursts += obstacle_pass(c, radius, AutomatonKind::Naive).1;
        }
    }
    assert!(naive_bursts >= 1, "the naive baseline should chatter somewhere");
    assert!(slide_total <= 21 * 4, "{slide_total}");
}

/// A D2 formation behind a leader heading for (30, 0) at 0.3 m/s, one circular obstacle.
struct FleetRun {
    transitions: Vec<Vec<f64>>,
    clearance: Vec<f64>,
    min_centre_distance: f64,
    final_errors: Vec<(f64, f64)>,
    failsafe_ticks: usize,
}

fn fleet_run(center: Vec2, radius: f64, kind: AutomatonKind, duration: f64) -> FleetRun {
    let mut lp = leader_params();
    lp.robot.max_point_speed = 0.3;
    lp.automaton = kind;
    // The paper's leader, which does not wait for its followers: these runs compare the
    // automata of a follower passing an obstacle at the leader's full speed.
    lp.nav.pace_floor = 1.0;
    let mut fp = follower_params();
    fp.automaton = kind;
    let slots = [
        LPsiSlot { l_d: 1.0, psi_d: 2.0 * PI / 3.0 },
        LPsiSlot { l_d: 1.0, psi_d: -2.0 * PI / 3.0 },
        LPsiSlot { l_d: 1.6, psi_d: PI },
    ];
    let mut setups = vec![RobotSetup { params: lp, role: RobotRole::Leader }];
    for s in slots {
        setups.push(RobotSetup {
            params: fp,
            role: RobotRole::Follower { spec: FormationSpec::LPsi(s), leaders: [Some(0), None] },
        });
    }
    let mut fleet = FleetController::new(&setups, &[0, 1, 2, 3]);
    // Stepped robot by robot in the reverse order, each step rehearsed first: must command
    // exactly what `tick` commands.
    let mut mirror = fleet.clone();
    let mut poses = vec![Pose::new(0.0, 0.0, 0.0)];
    for s in slots {
        poses.push(slot_start(&poses[0], &s, fp.robot.a, Vec2::zeros(), 0.0));
    }
    let goals = [Vec2::new(30.0, 0.0)];
    let empty: [Vec2; 0] = [];
    let goal_refs: [&[Vec2]; 4] = [&goals, &empty, &empty, &empty];
    let mut obs = [Observation::default(); 4];
    let mut cmds = [RobotCommand::default(); 4];
    let ob = ObstacleObs { id: 0, center, radius };
    let mut run = FleetRun {
        transitions: vec![Vec::new(); 4],
        clearance: vec![f64::INFINITY; 4],
        min_centre_distance: f64::INFINITY,
        final_errors: Vec::new(),
        failsafe_ticks: 0,
    };
    let n = (duration / DT) as usize;
    for k in 0..n {
        let t = k as f64 * DT;
        let last_obs = obs;
        for i in 0..4 {
            let d = ob.distance(poses[i].offset_point(0.1));
            obs[i] = Observation {
                valid: true,
                stamp: t,
                pose: poses[i],
                twist: obs[i].twist,
                obstacle: (d <= 3.0).then_some(ob),
                boundaries: circle_boundaries(&ob, &poses[i], 0.1, 3.0),
                is_new: true,
                unhealthy: false,
            };
        }
        fleet.tick(t, DT, &obs, &goal_refs, &mut cmds);
        mirror.begin_tick(t, DT, &obs);
        for i in (0..4).rev() {
            // A rehearsal changes nothing: one with last tick's data, then one with this tick's,
            // which gives what the step then gives.
            let _ = mirror.rehearse_robot(i, t, DT, &last_obs[i], goal_refs[i]);
            let rehearsed = mirror.rehearse_robot(i, t, DT, &obs[i], goal_refs[i]);
            let stepped = mirror.step_robot(i, t, DT, &obs[i], goal_refs[i]);
            assert_eq!(rehearsed, stepped, "robot {i} at {t}");
            assert_eq!(stepped, cmds[i], "robot {i} at {t}");
        }
        for i in 0..4 {
            let c = cmds[i];
            assert!(c.drive.twist.is_finite());
            if c.step.unwrap().transition.is_some() {
                run.transitions[i].push(t);
            }
            run.failsafe_ticks += (c.mode() == Mode::Failsafe) as usize;
            poses[i] = integrate(&poses[i], c.drive.twist, DT);
            obs[i].twist = c.drive.twist;
            run.clearance[i] = run.clearance[i].min((center - poses[i].origin()).norm() - radius - 0.2);
        }
        for i in 0..4 {
            for j in i + 1..4 {
                run.min_centre_distance = run.min_centre_distance.min((poses[i].origin() - poses[j].origin()).norm());
            }
        }
    }
    for (k, s) in slots.iter().enumerate() {
        let g = LPsiGeometry::new(&poses[k + 1], &poses[0], 0.1);
        run.final_errors.push(((s.l_d - g.l).abs(), wrap(s.psi_d - g.psi()).abs()));
    }
    run
}

/// [D5] An obstacle on follower 2's slot path: it avoids and slides, the formation recovers.
#[test]
fn d5_follower_avoids_and_formation_recovers() {
    let run = fleet_run(Vec2::new(6.0, -0.85), 0.3, AutomatonKind::Sliding, 60.0);
    let f2 = &run.transitions[2];
    let stats = chatter_stats(f2, 5, 1.0);
    assert!(stats.bursts == 0 && (1..=6).contains(&stats.transitions), "follower 2: {f2:?}");
    assert!(run.clearance.iter().all(|&c| c > 0.0), "{:?}", run.clearance);
    for (el, epsi) in &run.final_errors {
        assert!(*el < 0.02 && *epsi < 0.02, "{:?}", run.final_errors);
    }
    assert_eq!(run.failsafe_ticks, 0);
    let naive = fleet_run(Vec2::new(6.0, -0.85), 0.3, AutomatonKind::Naive, 60.0);
    assert!(naive.transitions[2].len() > f2.len(), "naive {:?}", naive.transitions[2]);
}

/// [D5b] An obstacle on the leader's path: leader and one follower pass with few transitions,
/// nobody collides with the obstacle or with each other.
#[test]
fn d5b_obstacle_on_leader_path() {
    let run = fleet_run(Vec2::new(6.0, 0.1), 0.4, AutomatonKind::Sliding, 60.0);
    for (i, t) in run.transitions.iter().enumerate() {
        let s = chatter_stats(t, 5, 1.0);
        assert!(s.bursts == 0 && s.transitions <= 6, "robot {i}: {t:?}");
    }
    assert!(!run.transitions[0].is_empty(), "the leader should avoid");
    assert!(run.clearance.iter().all(|&c| c > 0.0), "{:?}", run.clearance);
    assert!(run.min_centre_distance > 0.4, "robots collided: {}", run.min_centre_distance);
}

/// [D6] Follower 1 gets no leader messages for `gap` seconds from t = 15 s.
fn dropout(gap: f64) -> (Option<f64>, Option<f64>, f64, bool, f64) {
    let (lp, fp) = (leader_params(), follower_params());
    let slot = LPsiSlot { l_d: 1.0, psi_d: 2.0 * PI / 3.0 };
    let mut leader = OpenLoop::new(Pose::new(0.0, 0.0, 0.0));
    let mut f = slot_start(&leader.pose, &slot, fp.robot.a, Vec2::zeros(), 0.0);
    let mut aut = FollowerAutomaton::in_formation(FormationSpec::LPsi(slot));
    let mut lim = DriveLimiter::new();
    let mut last_msg = (0.0, leader.state());
    let (mut failsafe_at, mut recovered_at) = (None, None);
    let mut monotone = true;
    let mut prev_speed = f64::INFINITY;
    let mut max_el_after: f64 = 0.0;
    let mut settled_again = None;
    for k in 0..(40.0 / DT) as usize {
        let t = k as f64 * DT;
        let in_gap = t >= 15.0 && t < 15.0 + gap;
        let is_new = !in_gap;
        if is_new {
            last_msg = (t, leader.state());
        }
        let view = LeaderView::new(last_msg.1, t - last_msg.0, is_new);
        let out = aut.step(
            &FollowerInput { frame: Frame::new(f), data_age: 0.0, obstacle: None, leaders: [Some(&view), None] },
            &fp,
        );
        if out.mode == Mode::Failsafe && failsafe_at.is_none() {
            failsafe_at = Some(t);
        }
        if failsafe_at.is_some() && recovered_at.is_none() && out.mode == Mode::Formation {
            recovered_at = Some(t);
        }
        let u = lim.apply(out.twist, &fp.robot, DT);
        if out.mode == Mode::Failsafe {
            let speed = u.wheels.left.abs().max(u.wheels.right.abs());
            monotone &= speed <= prev_speed + 1e-12;
            prev_speed = speed;
        } else {
            prev_speed = f64::INFINITY;
        }
        f = integrate(&f, u.twist, DT);
        leader.step(curve(t), &lp);
        let el = (slot.l_d - LPsiGeometry::new(&f, &leader.pose, fp.robot.a).l).abs();
        if t > 15.0 && failsafe_at.is_none() {
            max_el_after = max_el_after.max(el);
        }
        if recovered_at.is_some_and(|r| t > r) && settled_again.is_none() && el < 0.02 {
            settled_again = Some(t);
        }
    }
    (failsafe_at, recovered_at, max_el_after, monotone, settled_again.unwrap_or(f64::INFINITY))
}

#[test]
fn d6_failsafe_on_leader_message_loss_and_recovery() {
    let (fs, rec, _, monotone, settled) = dropout(1.5);
    let fs = fs.expect("FAILSAFE entered");
    assert!((15.25..=15.35).contains(&fs), "failsafe at {fs}");
    assert!(monotone, "the stop must ramp down monotonically");
    let rec = rec.expect("recovered");
    // Messages resume at 16.5 s; N_fresh = 3 new messages later.
    assert!((16.5..=16.7).contains(&rec), "recovered at {rec}");
    assert!(settled - rec < 10.0, "re-settled {} s after recovery", settled - rec);
}

#[test]
fn d6b_short_dropout_is_dead_reckoned() {
    let (fs, _, max_el, _, _) = dropout(0.2);
    assert!(fs.is_none(), "no FAILSAFE for a 0.2 s gap");
    assert!(max_el < 0.01, "|e_l| {max_el}");
}

/// A leader held still (as the safety filter holds one that can only go through an obstacle)
/// raises `stalled` once per stall time, and after `block` stops in BLOCKED with the
/// transition reported, until a new mission.
#[test]
fn stalled_leader_is_reported_and_blocks() {
    let mut p = leader_params();
    p.nav.stall_ticks = 40;
    let goals = [Vec2::new(5.0, 0.0)];
    let mut aut = LeaderAutomaton::new();
    let pose = Pose::new(0.0, 0.0, 0.0);
    let input = LeaderInput { pose, data_age: 0.0, obstacle: None, goals: &goals };
    let stalls: Vec<usize> = (0..100).filter(|_| aut.step(&input, &p).stalled).collect();
    assert_eq!(stalls.len(), 2, "{stalls:?}");
    aut.block();
    let out = aut.step(&input, &p);
    assert_eq!(out.mode, Mode::Blocked);
    assert_eq!(out.transition.map(|t| t.to), Some(Mode::Blocked));
    assert_eq!(out.twist, Twist::ZERO);
    assert_eq!(aut.step(&input, &p).transition, None, "BLOCKED holds");
    aut.start_mission();
    assert_eq!(aut.step(&input, &p).mode, Mode::Navigate);
    // A moving leader does not stall.
    let mut aut = LeaderAutomaton::new();
    let mut lim = DriveLimiter::new();
    let mut pose = Pose::new(0.0, 0.0, 0.0);
    for _ in 0..200 {
        let out = aut.step(&LeaderInput { pose, data_age: 0.0, obstacle: None, goals: &goals }, &p);
        assert!(!out.stalled);
        pose = integrate(&pose, lim.apply(out.twist, &p.robot, DT).twist, DT);
    }
}

/// A leader (robot 0) and one l-psi follower at `slot` behind it.
fn leader_and_tail(lp: Params, fp: Params, slot: LPsiSlot) -> (FleetController, [RobotSetup; 2]) {
    let setups = [
        RobotSetup { params: lp, role: RobotRole::Leader },
        RobotSetup {
            params: fp,
            role: RobotRole::Follower { spec: FormationSpec::LPsi(slot), leaders: [Some(0), None] },
        },
    ];
    (FleetController::new(&setups, &[0, 1]), setups)
}

/// A halted fleet (a disarmed ground station's fleet) brakes every robot to a stop at its
/// wheel-acceleration limit, stays stopped with a goal still set, and drives again when
/// released.
#[test]
fn halted_fleet_brakes_at_its_limit_and_resumes() {
    let (lp, fp, slot) = (leader_params(), follower_params(), LPsiSlot { l_d: 1.2, psi_d: PI });
    let (mut fleet, setups) = leader_and_tail(lp, fp, slot);
    let mut poses = [Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 0.0, 0.0)];
    poses[1] = slot_start(&poses[0], &slot, fp.robot.a, Vec2::zeros(), 0.0);
    let goals = [Vec2::new(40.0, 0.0)];
    let empty: [Vec2; 0] = [];
    let goal_refs: [&[Vec2]; 2] = [&goals, &empty];
    let mut obs = [Observation::default(); 2];
    let mut cmds = [RobotCommand::default(); 2];
    let mut prev = [crate::drive::WheelSpeeds::default(); 2];
    let mut run = |fleet: &mut FleetController, t: f64, poses: &mut [Pose; 2]| {
        for i in 0..2 {
            obs[i] = Observation {
                valid: true,
                stamp: t,
                pose: poses[i],
                twist: obs[i].twist,
                // An open field, seen to 5 m.
                boundaries: crate::safety::BoundarySet::empty(5.0),
                is_new: true,
                ..Observation::default()
            };
        }
        fleet.tick(t, DT, &obs, &goal_refs, &mut cmds);
        for i in 0..2 {
            let w = cmds[i].drive.wheels;
            let accel = (w.left - prev[i].left).abs().max((w.right - prev[i].right).abs()) / DT;
            let limit = setups[i].params.robot.max_wheel_accel;
            assert!(accel <= limit * (1.0 + 1e-9), "robot {i} at {t}: wheel acceleration {accel} > {limit}");
            prev[i] = w;
            poses[i] = integrate(&poses[i], cmds[i].drive.twist, DT);
            obs[i].twist = cmds[i].drive.twist;
        }
        [cmds[0].drive.twist.v.abs(), cmds[1].drive.twist.v.abs()]
    };
    let mut t = 0.0;
    while t < 10.0 {
        run(&mut fleet, t, &mut poses);
        t += DT;
    }
    let cruising = run(&mut fleet, t, &mut poses);
    assert!(cruising[0] > 0.1, "the leader drives before the halt: {cruising:?}");
    fleet.set_halted(true);
    assert!(fleet.halted());
    // Braking from the top wheel speed at the acceleration limit takes speed / accel.
    let brake =
        lp.robot.max_wheel_speed.max(fp.robot.max_wheel_speed) / lp.robot.max_wheel_accel.min(fp.robot.max_wheel_accel);
    let halted_at = t;
    let (mut moved_after_stop, mut stopped_at) = (0.0_f64, None);
    while t < halted_at + brake + 5.0 {
        t += DT;
        let before = poses;
        let speeds = run(&mut fleet, t, &mut poses);
        if stopped_at.is_none() && speeds.iter().all(|&v| v < 1e-12) {
            stopped_at = Some(t);
        }
        if stopped_at.is_some() {
            for i in 0..2 {
                moved_after_stop = moved_after_stop.max((poses[i].origin() - before[i].origin()).norm());
            }
        }
    }
    let stopped_at = stopped_at.expect("the halted fleet stops");
    assert!(
        stopped_at - halted_at <= brake + 2.0 * DT,
        "stopped {:.2} s after the halt (brake {brake:.2} s)",
        stopped_at - halted_at
    );
    assert_eq!(moved_after_stop, 0.0, "nothing moves once stopped");
    fleet.set_halted(false);
    let mut resumed = 0.0_f64;
    for _ in 0..40 {
        t += DT;
        resumed = resumed.max(run(&mut fleet, t, &mut poses)[0]);
    }
    assert!(resumed > 0.1, "released, the leader drives on: {resumed}");
}

/// [Issue 18] Beside a leader that stands still, a follower that reached its slot stops (the
/// paper's law keeps turning the body around P on the smallest error), also with 5 mm of
/// pose noise; and it drives again when the leader does.
#[test]
fn a_follower_in_its_slot_rests_beside_a_still_leader() {
    let (lp, fp, slot) = (leader_params(), follower_params(), LPsiSlot { l_d: 1.2, psi_d: PI });
    let (mut fleet, _) = leader_and_tail(lp, fp, slot);
    let mut poses = [Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 0.0, 0.0)];
    // 0.3 m off its slot, turned 1 rad.
    poses[1] = slot_start(&poses[0], &slot, fp.robot.a, Vec2::new(-0.2, 0.22), 1.0);
    let mut rng = rng(18);
    let mut obs = [Observation::default(); 2];
    let mut cmds = [RobotCommand::default(); 2];
    let (mut zero_ticks, mut moved_late) = (0usize, 0.0_f64);
    let empty: [Vec2; 0] = [];
    let goals = [Vec2::new(20.0, 0.0)];
    let n = (25.0 / DT) as usize;
    for k in 0..n {
        let t = k as f64 * DT;
        // The leader stands for 20 s, then drives.
        let goal_refs: [&[Vec2]; 2] = [if t < 20.0 { &empty } else { &goals }, &empty];
        for i in 0..2 {
            let noisy = Pose::new(
                poses[i].x + 0.005 * uniform(&mut rng, -1.0, 1.0),
                poses[i].y + 0.005 * uniform(&mut rng, -1.0, 1.0),
                poses[i].theta,
            );
            obs[i] = Observation {
                valid: true,
                stamp: t,
                pose: noisy,
                twist: obs[i].twist,
                boundaries: crate::safety::BoundarySet::empty(5.0),
                is_new: true,
                ..Observation::default()
            };
        }
        fleet.tick(t, DT, &obs, &goal_refs, &mut cmds);
        let before = poses[1];
        for i in 0..2 {
            poses[i] = integrate(&poses[i], cmds[i].drive.twist, DT);
            obs[i].twist = cmds[i].drive.twist;
        }
        if (15.0..20.0).contains(&t) {
            zero_ticks += usize::from(cmds[1].drive.twist == Twist::default());
            moved_late += (poses[1].origin() - before.origin()).norm() + (poses[1].theta - before.theta).abs() * 0.2;
        }
    }
    let last_5s = (5.0 / DT) as usize;
    assert!(zero_ticks >= last_5s - 2, "the follower stopped: {zero_ticks} of {last_5s} ticks at rest");
    assert!(moved_late < 0.01, "it moved {moved_late:.4} m (body points) in the last 5 s at rest");
    let g = LPsiGeometry::new(&poses[1], &poses[0], 0.1);
    assert!(poses[0].x > 1.0, "the leader drove off at 20 s");
    assert!((g.l - slot.l_d).abs() < 0.3, "and the follower came along: l = {:.2}", g.l);
}

/// The controller's slot error: 0 for a leader, the distance of P from its slot for a follower
/// in FORMATION; a follower whose leader is unknown has none (NaN), and one that sets no pace
/// (here: halted in FAILSAFE by its stale leader) is measured only when asked for.
#[test]
fn the_slot_error_is_measured_where_the_pace_or_a_recording_needs_it() {
    let (lp, fp, slot) = (leader_params(), follower_params(), LPsiSlot { l_d: 1.2, psi_d: PI });
    let (mut fleet, _) = leader_and_tail(lp, fp, slot);
    let leader = Pose::new(0.0, 0.0, 0.0);
    // 0.3 m off its slot, to the side.
    let tail = slot_start(&leader, &slot, fp.robot.a, Vec2::new(0.0, 0.3), 0.0);
    let goals = [Vec2::new(40.0, 0.0)];
    let empty: [Vec2; 0] = [];
    let goal_refs: [&[Vec2]; 2] = [&goals, &empty];
    let mut cmds = [RobotCommand::default(); 2];
    let observe = |t: f64, pose: Pose, valid: bool| Observation {
        valid,
        stamp: t,
        pose,
        boundaries: crate::safety::BoundarySet::empty(5.0),
        is_new: true,
        ..Observation::default()
    };
    fleet.tick(0.0, DT, &[observe(0.0, leader, true), observe(0.0, tail, true)], &goal_refs, &mut cmds);
    assert_eq!(fleet.slot_error(0), 0.0);
    assert!((fleet.slot_error(1) - 0.3).abs() < 1e-9, "{}", fleet.slot_error(1));
    // The leader's state stops coming: the follower goes to FAILSAFE and sets no pace.
    let mut t = 0.0;
    while fleet.mode(1) != Mode::Failsafe {
        t += DT;
        assert!(t < 5.0, "the follower never noticed its stale leader");
        fleet.tick(t, DT, &[observe(0.0, leader, true), observe(t, tail, true)], &goal_refs, &mut cmds);
    }
    fleet.tick(t + DT, DT, &[observe(0.0, leader, true), observe(t + DT, tail, true)], &goal_refs, &mut cmds);
    assert!(fleet.slot_error(1).is_nan(), "not measured by default in FAILSAFE");
    fleet.measure_slot_errors(true);
    fleet.tick(
        t + 2.0 * DT,
        DT,
        &[observe(0.0, leader, true), observe(t + 2.0 * DT, tail, true)],
        &goal_refs,
        &mut cmds,
    );
    assert!((fleet.slot_error(1) - 0.3).abs() < 1e-6, "{}", fleet.slot_error(1));
    // No leader state at all: no error to measure.
    fleet.tick(
        t + 3.0 * DT,
        DT,
        &[observe(0.0, leader, false), observe(t + 3.0 * DT, tail, true)],
        &goal_refs,
        &mut cmds,
    );
    assert!(fleet.slot_error(1).is_nan());
}
