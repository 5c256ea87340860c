//! One evaluation of each control law and of the drive pipeline (issue target: <= 100 ns each).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use formation_control::automaton::{
    FollowerAutomaton, FollowerInput, FormationSpec, LeaderAutomaton, LeaderInput, LeaderView,
};
use formation_control::drive::DriveLimiter;
use formation_control::drive::wheels_from_twist;
use formation_control::fleet::{FleetController, Observation, RobotCommand, RobotRole, RobotSetup};
use formation_control::kinematics::Frame;
use formation_control::kinematics::{Pose, Twist};
use formation_control::laws::LeaderState;
use formation_control::laws::ll::{LlSlot, ll_control};
use formation_control::laws::lpsi::{LPsiMemory, LPsiSlot, lpsi_control};
use formation_control::laws::nav::navigate;
use formation_control::laws::obstacle::{AvoidReference, ObstacleObs, avoid};
use formation_control::laws::slide::slide;
use formation_control::params::Params;
use formation_control::safety::neighbours::{NeighbourGrid, NeighbourSource};
use formation_control::safety::{Boundary, BoundarySet, Neighbour, SafetyInput, SafetyOutcome, filter};
use formation_control::vec2::Vec2;
use std::hint::black_box;

fn laws(c: &mut Criterion) {
    let p = Params::default();
    let pose = Pose::new(1.0, 2.0, 0.3);
    let leader = LeaderState { pose: Pose::new(2.0, 2.5, 0.1), twist: Twist::new(0.3, 0.1) };
    let leader2 = LeaderState { pose: Pose::new(2.0, 1.3, 0.1), twist: Twist::new(0.3, 0.1) };
    let ob = ObstacleObs { id: 0, center: Vec2::new(2.0, 3.0), radius: 0.5 };
    let goal = Vec2::new(8.0, 2.0);
    c.bench_function("nav", |b| b.iter(|| navigate(black_box(&pose), black_box(goal), &p.robot, &p.nav)));
    let slot = LPsiSlot { l_d: 1.0, psi_d: 2.5 };
    c.bench_function("lpsi", |b| {
        let mut m = LPsiMemory::default();
        b.iter(|| lpsi_control(black_box(&pose), black_box(&leader), &slot, &p.robot, &p.formation, &mut m))
    });
    let ll = LlSlot { l13_d: 1.2, l23_d: 1.2 };
    c.bench_function("ll", |b| {
        b.iter(|| ll_control(black_box(&pose), black_box(&leader), &leader2, &ll, &p.robot, &p.formation))
    });
    c.bench_function("avoid", |b| {
        b.iter(|| {
            avoid(
                black_box(&pose),
                black_box(&ob),
                &AvoidReference::Goal(goal),
                1.0,
                &p.robot,
                &p.obstacle,
                &p.formation,
                0.25,
            )
        })
    });
    c.bench_function("slide", |b| b.iter(|| slide(black_box(&pose), black_box(&ob), 1.0, 0.25, 2.0, 0.1)));
    c.bench_function("drive_pipeline", |b| {
        let mut lim = DriveLimiter::new();
        b.iter(|| lim.apply(black_box(Twist::new(0.5, 1.0)), &p.robot, 0.01))
    });
    let goals = [goal];
    c.bench_function("leader_automaton_step", |b| {
        let mut a = LeaderAutomaton::new();
        b.iter(|| a.step(black_box(&LeaderInput { pose, data_age: 0.0, obstacle: Some(ob), goals: &goals }), &p))
    });
    c.bench_function("follower_automaton_step", |b| {
        let mut a = FollowerAutomaton::in_formation(FormationSpec::LPsi(slot));
        let view = LeaderView::new(leader, 0.01, true);
        b.iter(|| {
            a.step(
                black_box(&FollowerInput {
                    frame: Frame::new(pose),
                    data_age: 0.0,
                    obstacle: Some(ob),
                    leaders: [Some(&view), None],
                }),
                &p,
            )
        })
    });
}

/// One tick of a 1024-robot fleet (one leader, 1023 l-psi followers in a grid behind it, as
/// `formationd jitter` builds it): the control loop's compute without the channels.
fn fleet_tick(c: &mut Criterion) {
    fleet_tick_with(c, "fleet_tick_1024", true);
    fleet_tick_with(c, "fleet_tick_1024_filter_off", false);
}

/// [`fleet_tick`] with the safety filter on or off.
fn fleet_tick_with(c: &mut Criterion, name: &str, filter_on: bool) {
    let n = 1024;
    let mut p = Params::default();
    p.safety.enabled = filter_on;
    let mut setups = vec![RobotSetup { params: p, role: RobotRole::Leader }];
    let mut observations = vec![Observation {
        valid: true,
        stamp: 0.0,
        pose: Pose::new(0.0, 0.0, 0.0),
        twist: Twist::new(0.3, 0.0),
        obstacle: None,
        // An open site: the scan found nothing within 3 m.
        boundaries: BoundarySet::empty(3.0),
        is_new: true,
        unhealthy: false,
    }];
    for k in 1..n {
        let (row, col) = ((k - 1) / 32, (k - 1) % 32);
        let (dx, dy) = (-1.0 - row as f64, col as f64 - 15.5);
        let spec = FormationSpec::LPsi(LPsiSlot { l_d: dx.hypot(dy), psi_d: dy.atan2(dx) });
        setups.push(RobotSetup { params: p, role: RobotRole::Follower { spec, leaders: [Some(0), None] } });
        observations.push(Observation { pose: Pose::new(dx - 0.1, dy, 0.0), ..observations[0] });
    }
    let order: Vec<usize> = (0..n).collect();
    let mut fleet = FleetController::new(&setups, &order);
    let goals: Vec<Vec<Vec2>> = (0..n).map(|i| if i == 0 { vec![Vec2::new(1000.0, 0.0)] } else { vec![] }).collect();
    let mut out = vec![RobotCommand::default(); n];
    fleet.start_mission();
    let mut now = 0.0;
    c.bench_function(name, |b| {
        b.iter(|| {
            now += 1e-3;
            for o in &mut observations {
                o.stamp = now - 1e-3;
            }
            fleet.tick(now, 1e-3, black_box(&observations), &goals, &mut out);
        })
    });
}

/// The safety filter of one robot with 8 boundary pieces and 8 neighbours (issue target:
/// <= 1 us): a nominal command that is safe (the check alone), and one that drives into the
/// nearest wall (the check, then the quadratic program of 20 half-planes).
fn safety_filter(c: &mut Criterion) {
    let p = Params {
        robot: formation_control::params::RobotParams { max_point_speed: 0.6, ..Default::default() },
        ..Params::default()
    };
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.3));
    let mut boundaries = BoundarySet::empty(3.0);
    for k in 0..8 {
        let a = k as f64 * 0.785 + 0.1;
        boundaries.offer(Boundary { distance: 0.6 + 0.15 * k as f64, normal: Vec2::new(a.cos(), a.sin()) });
    }
    let neighbours: Vec<Neighbour> = (0..8)
        .map(|k| {
            // Beside and behind the robot (heading 0.3 rad), 1.0 to 1.35 m away.
            let a = 0.3 + core::f64::consts::FRAC_PI_2 + k as f64 * core::f64::consts::PI / 8.0;
            Neighbour {
                point: Vec2::new(a.cos(), a.sin()) * (1.0 + 0.05 * k as f64),
                reach: 0.35,
                velocity: Vec2::zeros(),
            }
        })
        .collect();

    let input = SafetyInput {
        me: usize::MAX,
        frame: &frame,
        reach: 0.35,
        // The drift only moves the half-planes' offsets; none keeps the QP's geometry here.
        turn_drift: 0.0,
        lagging: None,
        velocity: Vec2::zeros(),
        boundaries: &boundaries,
        fleet_reach: 0.35,
        fleet_speed: 0.0,
    };
    let dt = 0.01;
    let mut run = |name: &str, twist: Twist, expect: SafetyOutcome| {
        // Wheels already at the command: the limiter passes it as the nominal.
        let limiter = DriveLimiter::with_wheels(wheels_from_twist(twist, &p.robot));
        let nominal = limiter.limit(twist, &p.robot, dt);
        let (_, outcome) = filter(nominal, &limiter, &input, &neighbours[..], &p.robot, &p.safety, dt);
        assert_eq!(outcome, expect, "{name}");
        c.bench_function(name, |b| {
            b.iter(|| filter(black_box(nominal), &limiter, black_box(&input), &neighbours[..], &p.robot, &p.safety, dt))
        });
    };
    run("safety_filter_8_8_nominal", Twist::new(0.02, 0.0), SafetyOutcome::Nominal);
    run("safety_filter_8_8_qp", Twist::new(0.51, 0.0), SafetyOutcome::Modified);
}

/// The neighbour grid of `fleet_tick_1024`'s fleet: one rebuild, one refresh in place, and one
/// robot's query.
fn neighbour_grid(c: &mut Criterion) {
    let points: Vec<Option<Neighbour>> = (0..1024)
        .map(|k| {
            let (row, col) = (k / 32, k % 32);
            let point = Vec2::new(-(row as f64), col as f64 - 15.5);
            Some(Neighbour { point, reach: 0.37, velocity: Vec2::new(0.3, 0.0) })
        })
        .collect();
    // The same fleet half a cell over: every robot changes its cell, so each call rebuilds.
    let shifted: Vec<Option<Neighbour>> =
        points.iter().map(|n| n.map(|n| Neighbour { point: n.point + Vec2::new(0.5, 0.0), ..n })).collect();
    let mut grid = NeighbourGrid::new(points.len(), 1.0);
    let mut flip = false;
    c.bench_function("neighbour_grid_rebuild_1024", |b| {
        b.iter(|| {
            flip = !flip;
            grid.rebuild(black_box(if flip { &shifted } else { &points }))
        })
    });
    // No robot changes its cell: the members are refreshed in place.
    grid.rebuild(&points);
    c.bench_function("neighbour_grid_refresh_1024", |b| b.iter(|| grid.rebuild(black_box(&points))));
    let mut k = 0;
    c.bench_function("neighbour_grid_query_1_04m", |b| {
        b.iter(|| {
            k = (k + 37) % 1024;
            let mut sum = 0.0;
            grid.for_each_within(k, points[k].unwrap().point, black_box(1.04), |n, d2| sum += n.reach + d2);
            sum
        })
    });
}

criterion_group!(benches, laws, fleet_tick, safety_filter, neighbour_grid);
criterion_main!(benches);
