//! Property tests of the safety filter alone: random robots, obstacles and nominal commands.

use super::*;
use crate::drive::{WheelSpeeds, limit_wheel_accel, twist_from_wheels};
use crate::kinematics::{Pose, integrate};
use crate::test_support::{rng, uniform};
use crate::vehicle::VehicleModel;
use proptest::prelude::*;

/// A convex obstacle piece of the test world.
#[derive(Debug, Clone, Copy)]
enum Piece {
    Circle { c: Vec2, r: f64 },
    Segment { a: Vec2, b: Vec2 },
}

impl Piece {
    fn nearest(&self, p: Vec2) -> Vec2 {
        match *self {
            Piece::Circle { c, r } => {
                let w = p - c;
                c + w * (r / w.norm())
            }
            Piece::Segment { a, b } => {
                let ab = b - a;
                let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                a + ab * t
            }
        }
    }

    fn distance(&self, p: Vec2) -> f64 {
        match *self {
            Piece::Circle { c, r } => (p - c).norm() - r,
            Piece::Segment { .. } => (p - self.nearest(p)).norm(),
        }
    }

    fn boundary(&self, p: Vec2) -> Boundary {
        let q = self.nearest(p);
        Boundary { distance: self.distance(p), normal: (q - p) / (q - p).norm() }
    }
}

fn robot() -> RobotParams {
    RobotParams { max_point_speed: 0.6, ..RobotParams::default() }
}

/// Moves the robot for one period as the simulator does: the wheels ramp toward the command at
/// the acceleration limit in small steps, the unicycle integrated exactly in each.
fn drive(pose: Pose, from: WheelSpeeds, to: WheelSpeeds, robot: &RobotParams, dt: f64) -> (Pose, WheelSpeeds) {
    let n = 20;
    let h = dt / n as f64;
    let (mut pose, mut w) = (pose, from);
    for _ in 0..n {
        w = limit_wheel_accel(to, w, robot.max_wheel_accel, h);
        pose = integrate(&pose, twist_from_wheels(w, robot), h);
    }
    (pose, w)
}

fn reach_of(robot: &RobotParams, wheels: WheelSpeeds, dt: f64) -> Reach {
    Reach::new(robot, &SafetyParams::default(), wheels, 0.0, dt)
}

fn input<'a>(frame: &'a Frame, reach: &Reach, b: &'a BoundarySet) -> SafetyInput<'a> {
    SafetyInput {
        me: 0,
        frame,
        reach: reach.total(),
        turn_drift: reach.turn_drift,
        lagging: None,
        velocity: Vec2::zeros(),
        boundaries: b,
        fleet_reach: reach.total(),
        fleet_speed: 0.0,
    }
}

/// One case of `filtered_command_keeps_every_obstacle_barrier`: up to 11 random pieces from
/// `seed` around a robot at heading `theta` whose wheels turn at `prev`, the law asking `raw`.
fn obstacle_case(seed: u64, theta: f64, prev: WheelSpeeds, raw: Twist, dt: f64) -> Result<(), TestCaseError> {
    let robot = robot();
    let mut g = rng(seed);
    let pose = Pose::new(0.0, 0.0, theta);
    let p = Frame::new(pose).offset_point(robot.a);
    let reach = reach_of(&robot, prev, dt).total();
    let mut pieces = Vec::new();
    for _ in 0..(seed % 12) {
        let c = Vec2::new(uniform(&mut g, -2.5, 2.5), uniform(&mut g, -2.5, 2.5));
        let piece = if uniform(&mut g, 0.0, 1.0) < 0.5 {
            Piece::Circle { c, r: uniform(&mut g, 0.05, 1.0) }
        } else {
            let d = Vec2::new(uniform(&mut g, -1.5, 1.5), uniform(&mut g, -1.5, 1.5));
            Piece::Segment { a: c, b: c + d }
        };
        // Only situations whose barriers hold now.
        if piece.distance(p) < reach {
            continue;
        }
        pieces.push(piece);
    }
    pieces_case(pose, prev, raw, dt, &pieces)
}

/// The filter's command for a robot at `pose` whose wheels turn at `prev`, the law asking `raw`,
/// among `pieces` (all beyond its reach): it is the nominal one when called so, the limiter's
/// stop when braking, one the limiter passes otherwise; unless braking, every piece within the
/// sensor's horizon is still beyond the reach after one period.
fn pieces_case(pose: Pose, prev: WheelSpeeds, raw: Twist, dt: f64, pieces: &[Piece]) -> Result<(), TestCaseError> {
    let robot = robot();
    let safety = SafetyParams::default();
    let theta = pose.theta;
    let frame = Frame::new(pose);
    let p = frame.offset_point(robot.a);
    let reached = reach_of(&robot, prev, dt);
    let reach = reached.total();
    let mut set = BoundarySet::empty(3.0);
    for piece in pieces {
        set.offer(piece.boundary(p));
    }
    let set = set.rotated(crate::vec2::e(-theta));
    let limiter = DriveLimiter::with_wheels(prev);
    let nominal = limiter.limit(raw, &robot, dt);
    let (out, outcome) = filter(nominal, &limiter, &input(&frame, &reached, &set), &NOBODY[..], &robot, &safety, dt);
    prop_assert!(out.twist.is_finite());
    match outcome {
        SafetyOutcome::Nominal => prop_assert_eq!(out, nominal),
        SafetyOutcome::Braked => prop_assert_eq!(out, limiter.limit(Twist::ZERO, &robot, dt)),
        SafetyOutcome::Modified => {
            // The limiter passes the filtered command unchanged.
            let again = limiter.limit(out.twist, &robot, dt);
            prop_assert!((again.wheels.left - out.wheels.left).abs() < 1e-9);
            prop_assert!((again.wheels.right - out.wheels.right).abs() < 1e-9);
        }
        SafetyOutcome::Off => prop_assert!(false, "filter reported Off"),
    }
    if outcome != SafetyOutcome::Braked {
        let (next, _) = drive(pose, prev, out.wheels, &robot, dt);
        let p1 = next.offset_point(robot.a);
        for piece in pieces.iter().filter(|pc| pc.distance(p) <= set.horizon()) {
            let d1 = piece.distance(p1);
            prop_assert!(
                d1 - reach >= -1e-9,
                "{piece:?}: barrier {} -> {} ({outcome:?})",
                piece.distance(p) - reach,
                d1 - reach
            );
        }
    }
    Ok(())
}

const NOBODY: [Neighbour; 0] = [];

fn wheels_strategy() -> impl Strategy<Value = WheelSpeeds> {
    (-12.0f64..12.0, -12.0f64..12.0).prop_map(|(l, r)| WheelSpeeds { left: l, right: r })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// For random obstacles around a robot whose barriers hold, the filtered command keeps
    /// every barrier non-negative over the next period (margins included), with the wheels
    /// ramping as on the real drive; a command the filter calls safe is the nominal one, bit for
    /// bit; a braking robot gets the limiter's stop.
    #[test]
    fn filtered_command_keeps_every_obstacle_barrier(
        seed in 0u64..1_000_000, theta in -3.2f64..3.2, prev in wheels_strategy(),
        v in -1.0f64..1.0, w in -6.0f64..6.0, dt_i in 0usize..3,
    ) {
        obstacle_case(seed, theta, prev, Twist::new(v, w), [0.001, 0.01, 0.05][dt_i])?;
    }

    /// A robot within 1 mm of its barrier, its wheels still turning in any direction (toward
    /// the wall, too), keeps the barrier over the period whatever the law asks, unless it
    /// brakes: the filter allows for the ramp of the wheels from their last speeds (a filter
    /// that held only the new command to the barrier lets the mean velocity cross it).
    #[test]
    fn a_robot_on_its_barrier_keeps_it_while_its_wheels_ramp(
        theta in -3.2f64..3.2, side in -3.2f64..3.2, slack in 0.0f64..1e-3, prev in wheels_strategy(),
        v in -1.0f64..1.0, w in -6.0f64..6.0, dt_i in 0usize..3,
    ) {
        let dt = [0.001, 0.01, 0.05][dt_i];
        let robot = robot();
        let pose = Pose::new(0.0, 0.0, theta);
        let p = Frame::new(pose).offset_point(robot.a);
        let toward = crate::vec2::e(side);
        let foot = p + toward * (reach_of(&robot, prev, dt).total() + slack);
        let along = Vec2::new(-toward.y, toward.x) * 20.0;
        let wall = Piece::Segment { a: foot - along, b: foot + along };
        pieces_case(pose, prev, Twist::new(v, w), dt, &[wall])?;
    }

    /// Two robots that both run the filter, each taking half of their pair's barrier, keep it.
    #[test]
    fn pair_barrier_holds_when_both_filter(
        seed in 0u64..1_000_000, t1 in -3.2f64..3.2, t2 in -3.2f64..3.2,
        w1 in wheels_strategy(), w2 in wheels_strategy(), dt_i in 0usize..3,
    ) {
        let dt = [0.001, 0.01, 0.05][dt_i];
        let mut g = rng(seed);
        let poses = [Pose::new(0.0, 0.0, t1), Pose::new(uniform(&mut g, -2.0, 2.0), uniform(&mut g, -2.0, 2.0), t2)];
        let reach = [w1, w2].map(|w| reach_of(&robot(), w, dt).total());
        let points = poses.map(|pose| Frame::new(pose).offset_point(robot().a));
        prop_assume!((points[1] - points[0]).norm() - reach[0] - reach[1] >= 0.0);
        pair_case(poses, [w1, w2], dt)?;
    }

    /// Two robots within 1 mm of their pair's barrier, their wheels still turning in any
    /// direction (toward each other, too), both driving straight at the other: each keeps its
    /// half over the period unless one brakes (each allows for the ramp of its own wheels).
    #[test]
    fn a_pair_on_its_barrier_keeps_it_while_their_wheels_ramp(
        t1 in -3.2f64..3.2, t2 in -3.2f64..3.2, side in -3.2f64..3.2, slack in 0.0f64..1e-3,
        w1 in wheels_strategy(), w2 in wheels_strategy(), dt_i in 0usize..3,
    ) {
        let dt = [0.001, 0.01, 0.05][dt_i];
        let a = robot().a;
        let reach = [w1, w2].map(|w| reach_of(&robot(), w, dt).total());
        let first = Pose::new(0.0, 0.0, t1);
        let other_point = Frame::new(first).offset_point(a) + crate::vec2::e(side) * (reach[0] + reach[1] + slack);
        let axle = other_point - crate::vec2::e(t2) * a;
        pair_case([first, Pose::new(axle.x, axle.y, t2)], [w1, w2], dt)?;
    }
}

/// Two robots at `poses` whose wheels turn at `wheels` (their pair's barrier holding), each
/// filtering a command straight at the other: after one period the barrier still holds, unless
/// one of them braked.
fn pair_case(poses: [Pose; 2], wheels: [WheelSpeeds; 2], dt: f64) -> Result<(), TestCaseError> {
    let robot = robot();
    let safety = SafetyParams::default();
    let frames = poses.map(Frame::new);
    let pts = frames.map(|f| f.offset_point(robot.a));
    let reached = wheels.map(|w| reach_of(&robot, w, dt));
    let reach = reached.map(|r| r.total());
    let gap = (pts[1] - pts[0]).norm() - reach[0] - reach[1];
    let empty = BoundarySet::empty(3.0);
    let mut next = [Vec2::zeros(); 2];
    let mut braked = false;
    // Both robots see the same measured velocities (those of their wheels now).
    let vel = [0, 1].map(|k| frames[k].offset_point_velocity(robot.a, twist_from_wheels(wheels[k], &robot)));
    for k in 0..2 {
        let other = [Neighbour { point: pts[1 - k], reach: reach[1 - k], velocity: vel[1 - k] }];
        let limiter = DriveLimiter::with_wheels(wheels[k]);
        // Nominal: straight at the other robot, fast.
        let toward = pts[1 - k] - pts[k];
        let nominal = limiter.limit(frames[k].twist_for_offset_velocity(robot.a, toward * 10.0), &robot, dt);
        let fleet = SafetyInput {
            fleet_reach: reach[0].max(reach[1]),
            velocity: vel[k],
            fleet_speed: vel[0].norm().max(vel[1].norm()),
            ..input(&frames[k], &reached[k], &empty)
        };
        let (out, outcome) = filter(nominal, &limiter, &fleet, &other[..], &robot, &safety, dt);
        braked |= outcome == SafetyOutcome::Braked;
        next[k] = drive(poses[k], wheels[k], out.wheels, &robot, dt).0.offset_point(robot.a);
    }
    let gap1 = (next[1] - next[0]).norm() - reach[0] - reach[1];
    // A braking robot leaves its half undone: the braking distances in the reaches cover
    // that over the following periods (tested in closed loop), not within this one.
    prop_assert!(braked || gap1 >= -1e-9, "gap {gap} -> {gap1}");
    Ok(())
}

/// A robot ordered at full speed into a wall, at every rate, head-on or oblique, never touches
/// it: head-on it stops short, oblique it slides along; the filter works from the first tick
/// the wall is in range.
#[test]
fn full_speed_into_a_wall_stops_short() {
    for (&dt, &heading) in [0.001, 0.01, 0.05, 0.1].iter().flat_map(|dt| [(dt, &0.0), (dt, &0.4)]) {
        let robot = robot();
        let safety = SafetyParams::default();
        let wall = Piece::Segment { a: Vec2::new(2.0, -5.0), b: Vec2::new(2.0, 5.0) };
        let mut pose = Pose::new(-2.0, 0.3, heading);
        let mut limiter = DriveLimiter::new();
        let mut min_gap = f64::INFINITY;
        let mut gap = f64::INFINITY;
        for _ in 0..(20.0 / dt) as usize {
            let frame = Frame::new(pose);
            let p = frame.offset_point(robot.a);
            let prev = limiter.wheels();
            let reach = reach_of(&robot, prev, dt);
            let mut set = BoundarySet::empty(3.0);
            set.offer(wall.boundary(p));
            let set = set.rotated(crate::vec2::e(-pose.theta));
            let nominal = limiter.limit(Twist::new(2.0, 0.0), &robot, dt);
            let (out, _) = filter(nominal, &limiter, &input(&frame, &reach, &set), &NOBODY[..], &robot, &safety, dt);
            limiter.commit(&out);
            pose = drive(pose, prev, out.wheels, &robot, dt).0;
            // Body clearance: the axle's distance to the wall minus R.
            min_gap = min_gap.min(2.0 - pose.x - robot.radius);
            gap = gap.min(2.0 - pose.offset_point(robot.a).x);
        }
        assert!(min_gap > 0.0, "dt {dt}: body reached the wall ({min_gap})");
        // It came close, it was not held back far from the wall: P within 5 cm of what the
        // filter keeps at full speed (the reach, and the drift over gamma_d that keeps the
        // barrier itself); oblique, it slid along.
        let full = WheelSpeeds { left: robot.max_wheel_speed, right: robot.max_wheel_speed };
        let fast = Reach::new(&robot, &safety, full, 0.0, dt);
        let kept = fast.total() + fast.drift / (safety.gain * dt).min(1.0);
        assert!(gap < kept + 0.05, "dt {dt}: P stayed {gap} from the wall (kept at full speed {kept})");
        if heading != 0.0 {
            assert!(pose.y > 3.0, "dt {dt}: did not slide along the wall: {pose:?}");
        }
    }
}

/// Far from everything the filter passes the nominal command through unchanged.
#[test]
fn nothing_near_leaves_the_command_alone() {
    let robot = robot();
    let mut g = rng(5);
    for _ in 0..1000 {
        let pose = Pose::new(0.0, 0.0, uniform(&mut g, -3.0, 3.0));
        let prev = WheelSpeeds { left: uniform(&mut g, -12.0, 12.0), right: uniform(&mut g, -12.0, 12.0) };
        let limiter = DriveLimiter::with_wheels(prev);
        let nominal = limiter.limit(Twist::new(uniform(&mut g, -1.0, 1.0), uniform(&mut g, -5.0, 5.0)), &robot, 0.05);
        let frame = Frame::new(pose);
        let empty = BoundarySet::empty(3.0);
        let far = [Neighbour { point: Vec2::new(2.9, 0.0), reach: 0.4, velocity: Vec2::zeros() }];
        let (out, outcome) = filter(
            nominal,
            &limiter,
            &input(&frame, &reach_of(&robot, prev, 0.05), &empty),
            &far[..],
            &robot,
            &SafetyParams::default(),
            0.05,
        );
        assert_eq!((out, outcome), (nominal, SafetyOutcome::Nominal));
    }
}

#[test]
fn boundary_set_keeps_the_nearest_sorted() {
    let mut s = BoundarySet::empty(5.0);
    for d in [4.0, 1.0, 3.0, 6.0, 0.5, 2.0, 2.5, 3.5, 1.5, 0.7, f64::INFINITY] {
        s.offer(Boundary { distance: d, normal: Vec2::new(1.0, 0.0) });
    }
    let got: Vec<f64> = s.as_slice().iter().map(|b| b.distance).collect();
    assert_eq!(got, vec![0.5, 0.7, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5]);
    assert!(s.is_full() && s.horizon() == 3.5);
}

/// A piece that is not a number (its distance NaN or minus infinity, its normal not finite)
/// makes the scan know nothing (horizon 0): dropping just that piece left the wall it stood
/// for unseen, with the whole range still trusted.
#[test]
fn a_broken_piece_makes_the_scan_know_nothing() {
    let (robot, dt) = (robot(), 0.05);
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.0));
    let wheels = WheelSpeeds { left: 8.0, right: 8.0 };
    let limiter = DriveLimiter::with_wheels(wheels);
    let nominal = limiter.limit(Twist::new(0.4, 0.0), &robot, dt);
    let reach = reach_of(&robot, wheels, dt);
    for broken in [
        Boundary { distance: f64::NAN, normal: Vec2::new(1.0, 0.0) },
        Boundary { distance: f64::NEG_INFINITY, normal: Vec2::new(1.0, 0.0) },
        Boundary { distance: 0.5, normal: Vec2::new(f64::NAN, 0.0) },
    ] {
        let mut scan = BoundarySet::empty(3.0);
        scan.offer(Boundary { distance: 2.5, normal: Vec2::new(0.0, 1.0) });
        scan.offer(broken);
        assert_eq!((scan.as_slice().len(), scan.horizon()), (0, 0.0), "{broken:?}");
        let out =
            filter(nominal, &limiter, &input(&frame, &reach, &scan), &NOBODY[..], &robot, &SafetyParams::default(), dt);
        assert_ne!(out.1, SafetyOutcome::Nominal, "{broken:?}: {out:?}");
        assert!(out.0.twist.v < nominal.twist.v, "{broken:?}: not slowed: {out:?}");
    }
}

/// A robot whose own measured velocity, or a near neighbour's, is not a number brakes: the
/// pair's split is unknown (the ideal vehicle's filter took NaN for safe and passed the
/// nominal command; a neighbour's plane was dropped).
#[test]
fn an_unknown_velocity_brakes() {
    let (robot, safety, dt) = (robot(), SafetyParams::default(), 0.05);
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.0));
    let wheels = WheelSpeeds { left: 8.0, right: 8.0 };
    let limiter = DriveLimiter::with_wheels(wheels);
    let nominal = limiter.limit(Twist::new(0.4, 0.0), &robot, dt);
    let reach = reach_of(&robot, wheels, dt);
    let empty = BoundarySet::empty(3.0);
    let braked = (limiter.limit(Twist::ZERO, &robot, dt), SafetyOutcome::Braked);
    let own = SafetyInput { velocity: Vec2::new(f64::NAN, 0.0), ..input(&frame, &reach, &empty) };
    assert_eq!(filter(nominal, &limiter, &own, &NOBODY[..], &robot, &safety, dt), braked);
    // A neighbour ahead, 0.9 m off, at rest: held back, never driven on.
    let p = frame.offset_point(robot.a);
    let ahead = |velocity| [Neighbour { point: p + Vec2::new(0.9, 0.0), reach: reach.total(), velocity }];
    let mine =
        SafetyInput { velocity: point_velocity(&frame, robot.a, nominal.twist), ..input(&frame, &reach, &empty) };
    let known = filter(nominal, &limiter, &mine, &ahead(Vec2::zeros())[..], &robot, &safety, dt);
    assert!(known.0.twist.v <= nominal.twist.v, "{known:?}");
    let unknown = filter(nominal, &limiter, &mine, &ahead(Vec2::new(f64::NAN, 0.0))[..], &robot, &safety, dt);
    assert_eq!(unknown, braked);
}

/// The reach's age term covers the faster speeds of the past: P's speed changes by at most its
/// acceleration bound per second, so data `age` old leaves it at most `speed age + accel age^2
/// / 2` from where it was seen (a robot braking since then was taken at its slower speed).
#[test]
fn the_age_term_covers_the_speed_before_the_robot_slowed() {
    let (robot, safety, dt) = (robot(), SafetyParams::default(), 0.05);
    let model = ReachModel::new(&robot, &safety, &VehicleModel::IDEAL);
    let rest = WheelSpeeds::default();
    let (speed, accel) = (model.reachable(rest, dt).1, model.max_accel);
    for age in [0.0, 0.05, 0.25, 0.6] {
        let r = model.reach(rest, age, dt);
        assert!((r.age - (speed * age + 0.5 * accel * age * age)).abs() < 1e-12, "age {age}: {r:?}");
    }
    // Capped at max_age.
    let capped = model.reach(rest, 10.0, dt).age;
    let m = safety.max_age;
    assert!((capped - (speed * m + 0.5 * accel * m * m)).abs() < 1e-12);
}

/// The case a random run found: a robot exactly on its barrier (1.7 um inside it) with its
/// wheels still turning toward a segment crossed it by 38 um while they ramped down, before the
/// filter asked for the drift.
#[test]
fn a_robot_on_its_barrier_does_not_cross_it_while_its_wheels_ramp() {
    let prev = WheelSpeeds { left: -2.92766138811402, right: 2.0022235534594324 };
    obstacle_case(809660, 2.6996399029579154, prev, Twist::ZERO, 0.01).unwrap();
}

/// Next to a wall, inside the distance that a bound on the ramp in every direction would
/// keep, a robot at rest may drive along the wall when its wheels follow the limiter (their
/// ramp is known), but is pushed away from it when its vehicle lags its set-points (the ramp
/// bounded by the drift, as for every vehicle before the ramp was taken exactly).
#[test]
fn a_lagging_vehicle_keeps_the_ramp_drift_from_a_wall_a_following_one_need_not() {
    let (robot, safety, dt) = (robot(), SafetyParams::default(), 0.05);
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.0));
    let rest = WheelSpeeds::default();
    let reach = reach_of(&robot, rest, dt);
    let ramp = reach.drift - reach.turn_drift;
    // The wall to the left (+y), 5 mm beyond the reach: less than ramp / gamma_d (22 mm).
    assert!(0.005 < ramp / (safety.gain * dt));
    let mut wall = BoundarySet::empty(3.0);
    wall.offer(Boundary { distance: reach.total() + 0.005, normal: Vec2::new(0.0, 1.0) });
    let limiter = DriveLimiter::with_wheels(rest);
    let nominal = limiter.limit(Twist::new(0.05, 0.0), &robot, dt);
    let run = |lagging| {
        let input = SafetyInput { lagging, ..input(&frame, &reach, &wall) };
        filter(nominal, &limiter, &input, &NOBODY[..], &robot, &safety, dt)
    };
    assert_eq!(run(None), (nominal, SafetyOutcome::Nominal));
    let (lagging, outcome) = run(Some(Lagging { ramp, response_time: 0.65 }));
    assert_eq!(outcome, SafetyOutcome::Modified);
    let q = point_velocity(&frame, robot.a, lagging.twist);
    assert!(q.y < 0.0, "not pushed from the wall: {q:?}");
}

/// A lagging vehicle whose measured velocity is not a number brakes: how far it would coast is
/// unknown.
#[test]
fn a_lagging_vehicle_without_a_measured_velocity_brakes() {
    let (robot, safety, dt) = (robot(), SafetyParams::default(), 0.05);
    let frame = Frame::new(Pose::new(0.0, 0.0, 0.0));
    let wheels = WheelSpeeds { left: 4.0, right: 4.0 };
    let reach = reach_of(&robot, wheels, dt);
    let empty = BoundarySet::empty(3.0);
    let limiter = DriveLimiter::with_wheels(wheels);
    let nominal = limiter.limit(Twist::new(0.2, 0.0), &robot, dt);
    let lagging = Some(Lagging { ramp: reach.drift - reach.turn_drift, response_time: 0.65 });
    let input = SafetyInput { lagging, velocity: Vec2::new(f64::NAN, 0.0), ..input(&frame, &reach, &empty) };
    let out = filter(nominal, &limiter, &input, &NOBODY[..], &robot, &safety, dt);
    assert_eq!(out, (limiter.limit(Twist::ZERO, &robot, dt), SafetyOutcome::Braked));
    let known = SafetyInput { velocity: Vec2::new(0.2, 0.0), ..input };
    assert_eq!(filter(nominal, &limiter, &known, &NOBODY[..], &robot, &safety, dt), (nominal, SafetyOutcome::Nominal));
}

/// The ArduPilot example's vehicle (`config/examples/ardupilot-rovers.toml`): 50 ms of delay,
/// a 0.6 s speed lag within 1 m/s^2, an underdamped 0.12 s turn-rate loop.
const LAGGING_ROVER: VehicleModel = VehicleModel {
    delay: 0.05,
    speed_time_constant: 0.6,
    turn_time_constant: 0.12,
    turn_damping: 0.6,
    max_turn_rate: 2.06,
    max_accel: 1.0,
    max_turn_accel: 3.0,
};

/// The closed loop of one robot on `vehicle` whose law asks `raw` all along, in front of a wall
/// at `x = 2` (from 3.5 m, beyond the sensor's 3 m), the filter told `lagging` (None: the
/// ideal vehicle's filter): the vehicle answers the delayed set-points in 1 ms steps. Returns
/// the body's least clearance from the wall and P's distance to it at the end, m.
fn lagging_run(vehicle: &VehicleModel, lagging: Option<f64>, heading: f64, raw: Twist, dt: f64) -> (f64, f64) {
    let robot = robot();
    let safety = SafetyParams::default();
    let model = ReachModel::new(&robot, &safety, vehicle);
    let wall = Piece::Segment { a: Vec2::new(2.0, -10.0), b: Vec2::new(2.0, 10.0) };
    let mut pose = Pose::new(-1.5, 0.3, heading);
    let mut limiter = DriveLimiter::new();
    let mut state = crate::vehicle::VehicleState::default();
    let h = 0.001;
    let steps = (dt / h).round() as usize;
    // Set-points in flight: (time it takes effect, twist).
    let mut flight: std::collections::VecDeque<(f64, Twist)> = std::collections::VecDeque::new();
    let mut applied = Twist::ZERO;
    let (mut t, mut min_gap) = (0.0, f64::INFINITY);
    for _ in 0..(25.0 / dt) as usize {
        let frame = Frame::new(pose);
        let p = frame.offset_point(robot.a);
        let velocity = frame.offset_point_velocity(robot.a, Twist::new(state.v, state.omega));
        let reach = match lagging {
            Some(_) => model.reach_lagging(limiter.wheels(), velocity.norm(), 0.0, dt),
            None => model.reach(limiter.wheels(), 0.0, dt),
        };
        let mut set = BoundarySet::empty(3.0);
        if wall.distance(p) <= 3.0 {
            set.offer(wall.boundary(p));
        }
        let set = set.rotated(crate::vec2::e(-pose.theta));
        let input = SafetyInput {
            lagging: lagging.map(|response_time| Lagging { ramp: model.ramp_drift(dt), response_time }),
            velocity,
            ..input(&frame, &reach, &set)
        };
        let wanted = vehicle.followable(raw, robot.a, robot.max_point_speed);
        let nominal = limiter.limit(wanted, &robot, dt);
        let (out, _) = filter(nominal, &limiter, &input, &NOBODY[..], &robot, &safety, dt);
        limiter.commit(&out);
        flight.push_back((t + vehicle.delay, out.twist));
        for _ in 0..steps {
            while flight.front().is_some_and(|&(at, _)| at <= t + 1e-9) {
                applied = flight.pop_front().unwrap().1;
            }
            let twist = state.step(vehicle, applied, h);
            pose = integrate(&pose, twist, h);
            t += h;
            min_gap = min_gap.min(2.0 - pose.x - robot.radius);
        }
    }
    (min_gap, 2.0 - pose.offset_point(robot.a).x)
}

/// A vehicle that lags its set-points (0.65 s of response time), ordered at full speed into a
/// wall forward, obliquely and in reverse (turning, too), never touches it and ends near it, at
/// 50 and 20 Hz: its filter holds every barrier farther off by the response time times the
/// measured approach speed. Without that, the same filter lets it coast into the wall in
/// reverse (checked below, so that the case is one the lag decides): backing up, its axle
/// leads and the disc round P has no slack behind the body.
#[test]
fn a_lagging_vehicle_ordered_into_a_wall_stops_short() {
    let lag = LAGGING_ROVER.response_time();
    let pi = std::f64::consts::PI;
    for dt in [0.02, 0.05] {
        for (heading, raw) in [
            (0.0, Twist::new(2.0, 0.0)),
            (0.4, Twist::new(2.0, 0.0)),
            (pi, Twist::new(-2.0, 0.0)),
            (2.8, Twist::new(-2.0, 0.0)),
            (pi, Twist::new(-2.0, -1.0)),
            (1.6, Twist::new(-2.0, 1.0)),
        ] {
            let (min_gap, end) = lagging_run(&LAGGING_ROVER, Some(lag), heading, raw, dt);
            assert!(min_gap > 0.0, "dt {dt}, heading {heading}, {raw:?}: body reached the wall ({min_gap})");
            // It stands within 30 cm of its reach (R + a + margin = 0.33 m), or slides along.
            assert!(end < 0.65, "dt {dt}, heading {heading}, {raw:?}: held {end} m off the wall");
        }
        let (unaware, _) = lagging_run(&LAGGING_ROVER, Some(0.0), pi, Twist::new(-2.0, 0.0), dt);
        assert!(unaware < 0.0, "dt {dt}: without the response time the rover stops short too ({unaware})");
    }
}
