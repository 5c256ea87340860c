//! Strategies, random helpers and RK4 integrators shared by the unit tests.

use crate::kinematics::{Pose, Twist};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random poses in a 10 m square with any heading.
pub fn pose_strategy() -> impl Strategy<Value = Pose> {
    (-5.0f64..5.0, -5.0f64..5.0, -3.2f64..3.2).prop_map(|(x, y, t)| Pose::new(x, y, t))
}

/// Random unicycle inputs.
pub fn twist_strategy() -> impl Strategy<Value = Twist> {
    (-1.0f64..1.0, -2.0f64..2.0).prop_map(|(v, w)| Twist::new(v, w))
}

/// A seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Uniform sample in `[lo, hi)`.
pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..hi)
}

/// A random pose within `half` metres of the origin.
pub fn random_pose(rng: &mut ChaCha8Rng, half: f64) -> Pose {
    Pose::new(uniform(rng, -half, half), uniform(rng, -half, half), uniform(rng, -3.1, 3.1))
}

type State = [f64; 3];

fn deriv(p: &State, u: Twist) -> State {
    [u.v * p[2].cos(), u.v * p[2].sin(), u.omega]
}

fn axpy(p: &State, k: &State, h: f64) -> State {
    [p[0] + h * k[0], p[1] + h * k[1], p[2] + h * k[2]]
}

fn to_pose(s: &State) -> Pose {
    Pose { x: s[0], y: s[1], theta: s[2] }
}

fn from_pose(p: &Pose) -> State {
    [p.x, p.y, p.theta]
}

fn combine(p: &State, k: [State; 4], h: f64) -> Pose {
    let mut out = *p;
    for i in 0..3 {
        out[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
    Pose::new(out[0], out[1], out[2])
}

/// RK4 of the open-loop unicycle with a constant input, `n` sub-steps.
pub fn rk4_unicycle(pose: &Pose, u: Twist, dt: f64, n: usize) -> Pose {
    let mut p = *pose;
    for _ in 0..n {
        p = rk4_closed_loop(&p, dt / n as f64, |_| u);
    }
    p
}

/// One RK4 step of the closed loop `x' = f(x, law(x))`.
pub fn rk4_closed_loop(pose: &Pose, h: f64, law: impl Fn(&Pose) -> Twist) -> Pose {
    let s = from_pose(pose);
    let k1 = deriv(&s, law(&to_pose(&s)));
    let s2 = axpy(&s, &k1, h / 2.0);
    let k2 = deriv(&s2, law(&to_pose(&s2)));
    let s3 = axpy(&s, &k2, h / 2.0);
    let k3 = deriv(&s3, law(&to_pose(&s3)));
    let s4 = axpy(&s, &k3, h);
    let k4 = deriv(&s4, law(&to_pose(&s4)));
    combine(&s, [k1, k2, k3, k4], h)
}

/// One RK4 step of a follower/leader pair; `law(f, l, t)` gives (follower input, leader input).
pub fn rk4_pair(f: &Pose, l: &Pose, t: f64, h: f64, law: impl Fn(&Pose, &Pose, f64) -> (Twist, Twist)) -> (Pose, Pose) {
    let (sf, sl) = (from_pose(f), from_pose(l));
    let eval = |af: &State, al: &State, tt: f64| {
        let (uf, ul) = law(&to_pose(af), &to_pose(al), tt);
        (deriv(af, uf), deriv(al, ul))
    };
    let (k1f, k1l) = eval(&sf, &sl, t);
    let (k2f, k2l) = eval(&axpy(&sf, &k1f, h / 2.0), &axpy(&sl, &k1l, h / 2.0), t + h / 2.0);
    let (k3f, k3l) = eval(&axpy(&sf, &k2f, h / 2.0), &axpy(&sl, &k2l, h / 2.0), t + h / 2.0);
    let (k4f, k4l) = eval(&axpy(&sf, &k3f, h), &axpy(&sl, &k3l, h), t + h);
    (combine(&sf, [k1f, k2f, k3f, k4f], h), combine(&sl, [k1l, k2l, k3l, k4l], h))
}

/// One RK4 step of a follower and two leaders; `law` gives (follower, leader 1, leader 2) inputs.
pub fn rk4_triple(
    f: &Pose,
    l1: &Pose,
    l2: &Pose,
    t: f64,
    h: f64,
    law: impl Fn(&Pose, &Pose, &Pose, f64) -> (Twist, Twist, Twist),
) -> (Pose, Pose, Pose) {
    let s = [from_pose(f), from_pose(l1), from_pose(l2)];
    let eval = |st: &[State; 3], tt: f64| {
        let (a, b, c) = law(&to_pose(&st[0]), &to_pose(&st[1]), &to_pose(&st[2]), tt);
        [deriv(&st[0], a), deriv(&st[1], b), deriv(&st[2], c)]
    };
    let step = |k: &[State; 3], hh: f64| [axpy(&s[0], &k[0], hh), axpy(&s[1], &k[1], hh), axpy(&s[2], &k[2], hh)];
    let k1 = eval(&s, t);
    let k2 = eval(&step(&k1, h / 2.0), t + h / 2.0);
    let k3 = eval(&step(&k2, h / 2.0), t + h / 2.0);
    let k4 = eval(&step(&k3, h), t + h);
    (
        combine(&s[0], [k1[0], k2[0], k3[0], k4[0]], h),
        combine(&s[1], [k1[1], k2[1], k3[1], k4[1]], h),
        combine(&s[2], [k1[2], k2[2], k3[2], k4[2]], h),
    )
}

/// What a range sensor of `range` reports about one circular obstacle to a robot at `pose`
/// (offset `a`): normals in the robot frame.
pub fn circle_boundaries(
    ob: &crate::laws::obstacle::ObstacleObs,
    pose: &Pose,
    a: f64,
    range: f64,
) -> crate::safety::BoundarySet {
    let mut set = crate::safety::BoundarySet::empty(range);
    let p = pose.offset_point(a);
    let (normal, _) = ob.normal(p);
    set.offer(crate::safety::Boundary { distance: ob.distance(p), normal });
    set.rotated(crate::vec2::e(-pose.theta))
}
