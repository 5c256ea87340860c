//! The safety filter: control barrier functions on the offset point P, applied to every
//! robot's command after its law and its drive limits, so that no robot touches an obstacle,
//! the map bounds or another robot.
//!
//! Through the feedback linearization the offset point is a single integrator, `P' = q` with
//! `q = M(theta) (v, omega)` (spec §2). The body (radius R around the axle) lies inside the disc
//! of radius `R + a` around P, so a robot is safe while every obstacle boundary is farther than
//! its *reach* from P, and every other robot's P farther than the sum of their reaches. The
//! reach ([`Reach`]) is `R + a` plus a static margin, the distance P can move in one period
//! beyond the straight-line model (the arc of a turning robot and the ramp of its wheels), the
//! distance it needs to stop at the wheel-acceleration limit from the fastest speed it can reach
//! in this period, and the data's age times that speed.
//!
//! For each constraint with barrier `D >= 0` (distance minus reach) and unit normal `n` toward
//! the danger, the filter asks `n . q_mean dt <= gamma_d D - turn_drift` with `gamma_d = min(1,
//! gain dt)`: the discrete exponential barrier condition of Ames et al., in the form the
//! Robotarium's barrier certificates use (Wang, Ames and Egerstedt 2017). `q_mean` is P's mean
//! velocity over the period while the wheels ramp from their last speeds to the new ones (it
//! lies between `(q_last + q) / 2` and `q`, so the condition is asked of both: one half-plane
//! in `q`), and `turn_drift` ([`Reach::turn_drift`]) the most the arc of the turn makes P stray
//! from that line, so that `D` stays non-negative at the next tick. An obstacle piece is convex
//! (a circle, a polygon edge, a side of the map), so its tangent half-plane at the nearest
//! point bounds it, and the condition keeps the true distance. A pair of robots splits the
//! condition, each taking half (`n . q_i dt <= gamma_d D / 2`), so every robot's problem needs
//! only its neighbours' positions and reaches.
//!
//! The problem is the quadratic program of [`qp`]: the point nearest to the nominal `q` inside
//! the barrier half-planes, the drive limits of this period (the wheel-speed limit and the
//! wheel-acceleration box around the last wheel speeds, as half-planes in `q`) and the disc of
//! the point-speed limit. Its solution is therefore a command the limiter passes unchanged. When
//! the nominal command is already safe it is returned bit for bit; when the program is
//! infeasible the robot brakes at its limit (it never trades safety for progress): the braking
//! distance in the reach guarantees that braking from the last feasible command stops in time.
//! Sensing has a fixed capacity and a range; a robot never moves farther in one period than the
//! nearest piece it may not have been told about (the speed cap of [`filter`]).

pub mod neighbours;
pub mod qp;

use crate::drive::{DriveCommand, DriveLimiter, WheelSpeeds, twist_from_wheels};
use crate::kinematics::{Frame, Twist};
use crate::params::{RobotParams, SafetyParams};
use crate::vec2::Vec2;
use crate::vehicle::VehicleModel;
use neighbours::{NeighbourList, NeighbourSource};
use qp::{HalfPlane, PlaneSet, nearest_feasible};

/// Most obstacle-boundary pieces one robot senses per tick.
pub const MAX_BOUNDARIES: usize = 8;
/// Most other robots one robot's filter takes into account per tick.
pub const MAX_NEIGHBOURS: usize = 8;
/// Half-planes of one robot's problem: boundaries, neighbours and the four drive-limit sides.
const MAX_PLANES: usize = MAX_BOUNDARIES + MAX_NEIGHBOURS + 4;

/// One sensed piece of obstacle boundary (or one side of the map), as seen from P.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Boundary {
    /// Signed distance from P to the piece, m (negative: P is inside the obstacle).
    pub distance: f64,
    /// Unit vector from P toward the obstacle (away from free space): in the robot frame (x
    /// forward, y left) as a range sensor reports it, or in the map frame after
    /// [`BoundarySet::rotated`] by the heading.
    pub normal: Vec2,
}

impl Default for Boundary {
    fn default() -> Self {
        Self { distance: f64::INFINITY, normal: Vec2::new(1.0, 0.0) }
    }
}

/// The nearest boundary pieces a range sensor found, nearest first, and how far it looked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundarySet {
    items: [Boundary; MAX_BOUNDARIES],
    len: usize,
    /// Every piece nearer than this was reported (unless the set is full), m.
    pub range: f64,
}

impl Default for BoundarySet {
    fn default() -> Self {
        Self::empty(0.0)
    }
}

impl BoundarySet {
    /// No piece found within `range`.
    pub fn empty(range: f64) -> Self {
        Self { items: [Boundary::default(); MAX_BOUNDARIES], len: 0, range }
    }

    /// Offers a piece; the set keeps the [`MAX_BOUNDARIES`] nearest, sorted. Pieces beyond the
    /// range are ignored. A piece whose distance is NaN or minus infinity, or whose normal is
    /// not finite, says the scan is broken: the set then knows nothing (range 0, which holds
    /// the robot still), not merely one piece less.
    pub fn offer(&mut self, b: Boundary) {
        if b.distance.is_nan() || b.distance == f64::NEG_INFINITY || !b.normal.x.is_finite() || !b.normal.y.is_finite()
        {
            *self = Self::empty(0.0);
            return;
        }
        if b.distance > self.range {
            return;
        }
        let mut k = self.len;
        if k == MAX_BOUNDARIES {
            if b.distance >= self.items[k - 1].distance {
                return;
            }
            k -= 1;
        } else {
            self.len += 1;
        }
        while k > 0 && self.items[k - 1].distance > b.distance {
            self.items[k] = self.items[k - 1];
            k -= 1;
        }
        self.items[k] = b;
    }

    /// The pieces, nearest first.
    pub fn as_slice(&self) -> &[Boundary] {
        &self.items[..self.len]
    }

    /// True when the set holds [`MAX_BOUNDARIES`] pieces (a farther one may have been left out).
    pub fn is_full(&self) -> bool {
        self.len == MAX_BOUNDARIES
    }

    /// The distance beyond which a piece may be unknown to the filter, m: the range, or the
    /// farthest piece of a full set.
    pub fn horizon(&self) -> f64 {
        if self.is_full() { self.items[MAX_BOUNDARIES - 1].distance } else { self.range }
    }

    /// The same pieces with their normals rotated by the angle whose unit vector is `by`
    /// (`(cos, sin)`): from the robot frame to the map frame with the robot's heading, back
    /// with its conjugate. A range sensor reports in the robot frame (its bearings are relative
    /// to the body), the filter works in the map frame.
    pub fn rotated(&self, by: Vec2) -> Self {
        let mut out = *self;
        for b in &mut out.items[..self.len] {
            let n = b.normal;
            b.normal = Vec2::new(by.x * n.x - by.y * n.y, by.y * n.x + by.x * n.y);
        }
        out
    }

    /// True when every stored value is finite.
    pub fn is_finite(&self) -> bool {
        self.as_slice().iter().all(|b| b.distance.is_finite() && b.normal.x.is_finite() && b.normal.y.is_finite())
    }
}

/// Another robot as one robot's filter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Its offset point P, m.
    pub point: Vec2,
    /// Its reach ([`Reach::total`]), m.
    pub reach: f64,
    /// The velocity of its P as last measured, m/s.
    pub velocity: Vec2,
}

/// The disc around P that a robot may occupy before it can stop, and its parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// Fastest P speed reachable in this period, m/s.
    pub speed: f64,
    /// Distance P covers while braking from that speed at the wheel-acceleration limit, or at
    /// the vehicle's own acceleration cap when that is lower, m.
    pub braking: f64,
    /// `R + a + margin` plus the one-period drift, m.
    pub body: f64,
    /// How far P may stray in one period from the straight line `q dt` of its commanded
    /// velocity (the arc of its turn and the ramp of its wheels from their last speeds), m.
    pub drift: f64,
    /// The part of `drift` that the turn makes (the arc), m: the filter takes the ramp itself
    /// into account exactly ([`filter`]), the arc only through this bound.
    pub turn_drift: f64,
    /// The data's age times `speed`, m.
    pub age: f64,
}

impl Reach {
    /// The reach of a robot whose wheels last turned at `wheels`, with data `age` s old, for a
    /// period `dt`.
    pub fn new(robot: &RobotParams, safety: &SafetyParams, wheels: WheelSpeeds, age: f64, dt: f64) -> Self {
        ReachModel::new(robot, safety, &VehicleModel::IDEAL).reach(wheels, age, dt)
    }

    /// The whole reach, m.
    pub fn total(&self) -> f64 {
        self.body + self.braking + self.age
    }
}

/// The parts of a robot's [`Reach`] that depend on its parameters only, computed once (the
/// square root and divisions stay out of the tick).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachModel {
    /// `r sqrt(1 + (2a/b)^2)`: the largest P speed per rad/s of wheel speed, m/rad.
    speed_per_wheel: f64,
    max_wheel_speed: f64,
    max_wheel_accel: f64,
    inv_2_wheel_accel: f64,
    /// `1 / (2 a_v)` for the vehicle's acceleration cap `a_v` (0 for none), s^2/m.
    inv_2_vehicle_accel: f64,
    max_point_speed: f64,
    /// Fastest turn at full wheel speed, rad/s.
    max_turn: f64,
    /// `r / b`: turn rate per unit of wheel-speed difference (rad/s per rad/s).
    turn_per_wheel: f64,
    /// Largest P acceleration, m/s^2.
    max_accel: f64,
    /// `R + a + margin`, m.
    rest: f64,
    max_age: f64,
}

impl ReachModel {
    /// The model of a robot with these parameters, on this vehicle.
    pub fn new(robot: &RobotParams, safety: &SafetyParams, vehicle: &VehicleModel) -> Self {
        let r = robot.wheel_radius;
        // |q| <= r m sqrt(1 + (2a/b)^2) for wheel speeds of at most m.
        let speed_per_wheel = r * (1.0 + (2.0 * robot.a / robot.track_width).powi(2)).sqrt();
        Self {
            speed_per_wheel,
            max_wheel_speed: robot.max_wheel_speed,
            max_wheel_accel: robot.max_wheel_accel,
            inv_2_wheel_accel: 1.0 / (2.0 * robot.max_wheel_accel),
            inv_2_vehicle_accel: if vehicle.max_accel.is_finite() { 0.5 / vehicle.max_accel } else { 0.0 },
            max_point_speed: robot.max_point_speed,
            max_turn: 2.0 * r * robot.max_wheel_speed / robot.track_width,
            turn_per_wheel: r / robot.track_width,
            max_accel: speed_per_wheel * robot.max_wheel_accel,
            rest: robot.radius + robot.a + safety.margin,
            max_age: safety.max_age,
        }
    }

    /// The reach of a robot whose wheels last turned at `wheels`, with data `age` s old, for a
    /// period `dt`.
    #[inline]
    pub fn reach(&self, wheels: WheelSpeeds, age: f64, dt: f64) -> Reach {
        let (wheel, speed) = self.reachable(wheels, dt);
        // Braking scales both wheels down linearly: P's speed falls linearly to zero.
        self.reach_with(speed, speed * wheel * self.inv_2_wheel_accel, wheels, age, dt)
    }

    /// The reach of a vehicle that lags its set-points, whose P was last measured moving at
    /// `measured_speed` (m/s): it may be faster than its commands (slowing down behind them),
    /// so it is taken at least that fast.
    #[inline]
    pub fn reach_lagging(&self, wheels: WheelSpeeds, measured_speed: f64, age: f64, dt: f64) -> Reach {
        let (wheel, speed) = self.reachable(wheels, dt);
        let speed = if measured_speed.is_finite() { speed.max(measured_speed) } else { self.max_point_speed };
        // The wheels' braking, no faster than the vehicle's own cap allows.
        let braking = (speed * wheel * self.inv_2_wheel_accel).max(speed * speed * self.inv_2_vehicle_accel);
        self.reach_with(speed, braking, wheels, age, dt)
    }

    /// The reach of P at `speed` with this braking distance.
    #[inline]
    fn reach_with(&self, speed: f64, braking: f64, wheels: WheelSpeeds, age: f64, dt: f64) -> Reach {
        let (turn_drift, ramp_drift) = self.drift_at(wheels, speed, dt);
        let drift = turn_drift + ramp_drift;
        // Since the data was taken P may have gone faster than now: its speed changes by at
        // most max_accel per second, so it covered at most `speed age + max_accel age^2 / 2`.
        let age = age.clamp(0.0, self.max_age);
        let age = age * (speed + 0.5 * self.max_accel * age);
        Reach { speed, braking, body: self.rest + drift, age, drift, turn_drift }
    }

    /// The part of the drift that the ramp of the wheels makes in a period `dt`, bounded in
    /// every direction (`|q'| dt^2 / 2`), m: what a vehicle that lags its set-points is held to.
    #[inline]
    pub fn ramp_drift(&self, dt: f64) -> f64 {
        0.5 * dt * dt * self.max_accel
    }

    /// The fastest wheel speed (rad/s) and P speed (m/s) reachable in one period.
    #[inline]
    fn reachable(&self, wheels: WheelSpeeds, dt: f64) -> (f64, f64) {
        let wheel = (wheels.left.abs().max(wheels.right.abs()) + self.max_wheel_accel * dt).min(self.max_wheel_speed);
        (wheel, (self.speed_per_wheel * wheel).min(self.max_point_speed))
    }

    /// How far P strays from `q dt` in one period, as (turn, ramp): the turn rotates q
    /// (`|q| |omega| dt^2 / 2` at most, with the fastest turn the wheels reach in the period)
    /// and the wheels ramp from their last speeds (`|q'| dt^2 / 2` at most).
    #[inline]
    fn drift_at(&self, wheels: WheelSpeeds, speed: f64, dt: f64) -> (f64, f64) {
        let spread = (wheels.right - wheels.left).abs() + 2.0 * self.max_wheel_accel * dt;
        let turn = (self.turn_per_wheel * spread).min(self.max_turn);
        (0.5 * dt * dt * speed * turn, self.ramp_drift(dt))
    }
}

/// What the filter did to one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum SafetyOutcome {
    /// The filter did not run (disabled, or the robot is stopping anyway).
    #[default]
    Off = 0,
    /// The nominal command was safe and passed unchanged.
    Nominal = 1,
    /// The nominal command was replaced by the nearest safe one.
    Modified = 2,
    /// No safe command existed within the drive limits: the robot brakes at its limit.
    Braked = 3,
}

impl SafetyOutcome {
    /// True when the filter changed the command.
    pub fn intervened(self) -> bool {
        matches!(self, SafetyOutcome::Modified | SafetyOutcome::Braked)
    }
}

/// Everything one robot's filter needs in one tick, besides the other robots.
#[derive(Debug, Clone, Copy)]
pub struct SafetyInput<'a> {
    /// The robot's index in the fleet (it is not its own neighbour).
    pub me: usize,
    /// The robot's measured pose, with its heading's unit vector.
    pub frame: &'a Frame,
    /// Its reach.
    pub reach: f64,
    /// Its [`Reach::turn_drift`] in this period, m.
    pub turn_drift: f64,
    /// None when its wheels follow the limiter's commands (an ideal vehicle: each command
    /// reached within its period, along a straight ramp): the filter then takes the ramp into
    /// account exactly. Some for a vehicle that lags its set-points (`[vehicle]`).
    pub lagging: Option<Lagging>,
    /// The velocity of its P as last measured (what the others see of it), m/s.
    pub velocity: Vec2,
    /// The obstacle pieces its sensor reported, normals in the robot frame.
    pub boundaries: &'a BoundarySet,
    /// The largest reach of any robot of the fleet, m.
    pub fleet_reach: f64,
    /// The largest measured P speed of any robot of the fleet, m/s.
    pub fleet_speed: f64,
}

/// How the filter holds a vehicle that lags its set-points: it is not at its last command when
/// a period starts, and it keeps moving after a stop command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lagging {
    /// The ramp's drift, bounded in every direction ([`ReachModel::ramp_drift`]), m.
    pub ramp: f64,
    /// [`VehicleModel::response_time`], s: each barrier is held this long times the measured
    /// approach speed farther off, as a barrier on `D - T max(0, n . v)` asks (with a first-order
    /// response `v' = (u - v) / T`, `d/dt (D - T n . v) = -n . u`: the condition on the command
    /// is the ideal vehicle's for the smaller barrier). Without a finite measured velocity
    /// the coast is unknown and the robot brakes.
    pub response_time: f64,
}

/// The filtered command of one robot and what the filter did.
///
/// `nominal` is the limiter's output for the law's command (`limiter.limit(raw)`), `limiter`
/// the robot's limiter before this tick, `others` the rest of the fleet. Only robots within
/// `reach + fleet_reach + (2 vP_max + |v| + fleet_speed) / rate` can constrain a command of at
/// most `vP_max`, so the filter looks no farther. Allocation-free;
/// bounded time (one quadratic program of at most 20 half-planes).
pub fn filter<S: NeighbourSource + ?Sized>(
    nominal: DriveCommand,
    limiter: &DriveLimiter,
    input: &SafetyInput<'_>,
    others: &S,
    robot: &RobotParams,
    safety: &SafetyParams,
    dt: f64,
) -> (DriveCommand, SafetyOutcome) {
    // Two copies: the ideal vehicle's carries none of the lagging vehicle's terms.
    match input.lagging {
        None => filter_as::<false, S>(nominal, limiter, input, others, robot, safety, dt),
        Some(_) => filter_as::<true, S>(nominal, limiter, input, others, robot, safety, dt),
    }
}

/// [`filter`] for a vehicle that follows its commands (`LAGS = false`, `input.lagging` None) or
/// lags them (`LAGS = true`, `input.lagging` Some).
fn filter_as<const LAGS: bool, S: NeighbourSource + ?Sized>(
    nominal: DriveCommand,
    limiter: &DriveLimiter,
    input: &SafetyInput<'_>,
    others: &S,
    robot: &RobotParams,
    safety: &SafetyParams,
    dt: f64,
) -> (DriveCommand, SafetyOutcome) {
    let frame = input.frame;
    let p = frame.offset_point(robot.a);
    let q_nom = point_velocity(frame, robot.a, nominal.twist);
    // P's velocity as the period starts: the last command's, which the wheels have reached
    // (the limiter keeps every step within what they reach in one period).
    // A vehicle that lags its set-points is not at its last command: its ramp is bounded by
    // its drift in every direction instead (`q_last` stays zero and the ramp terms below are
    // left out).
    let q_last =
        if LAGS { Vec2::zeros() } else { point_velocity(frame, robot.a, twist_from_wheels(limiter.wheels(), robot)) };
    let follows = !LAGS;
    // A lagging vehicle keeps moving for about `lag` times its speed after a stop command: a
    // barrier with normal `n` is held `lag max(0, n . v)` farther off (v: P's measured
    // velocity), at most `lag |v|` in any direction.
    let (lag, ramp) = match input.lagging {
        Some(l) if LAGS => (l.response_time, l.ramp),
        _ => (0.0, 0.0),
    };
    let v_me = input.velocity;
    let brake = || (limiter.limit(Twist::ZERO, robot, dt), SafetyOutcome::Braked);
    if !(v_me.x.is_finite() && v_me.y.is_finite()) {
        // Its own velocity is unknown (its pairs' split and, lagging, its coast): stop.
        return brake();
    }
    // `x` less `k` coasts along `n` (the ideal vehicle's `x` as it is).
    let coasted = |x: f64, n: Vec2, k: f64| if LAGS { x - k * lag * n.dot(&v_me).max(0.0) } else { x };
    let coast_any = if LAGS { lag * v_me.norm() } else { 0.0 };
    let rate = (safety.gain * dt).min(1.0) / dt;
    let inv_rate = 1.0 / rate;
    let (c, s) = (frame.heading.x, frame.heading.y);
    // The wheels ramp from their last speeds to the new ones along a straight line in wheel
    // space (as the limiter commands and the simulator drives them), so P's mean velocity
    // over the period lies between `(q_last + q) / 2` and `q`: a barrier `n . q <= b` holds
    // over the period when it holds for both, `n . q <= b - max(0, n . q_last - b)`. A robot
    // at rest is so held to its barrier only, not to a standing distance more.
    let ramped = |n: Vec2, b: f64| if follows { b - (n.dot(&q_last) - b).max(0.0) } else { b };
    // The arc of the turn makes P stray up to `turn_drift` from that line; asking `n . q dt
    // <= gamma_d D - turn_drift` keeps the barrier itself, not only the body inside it. That
    // is the barrier of a reach larger by `turn_drift / gamma_d` (a pair: each robot adds its
    // own twice, to its half).
    let guard = if LAGS { (input.turn_drift + ramp) * inv_rate / dt } else { input.turn_drift * inv_rate / dt };
    let reach = input.reach + guard;
    let pair_reach = input.reach + 2.0 * guard;
    let obstacle_plane = |b: &Boundary| {
        let n = Vec2::new(c * b.normal.x - s * b.normal.y, s * b.normal.x + c * b.normal.y);
        HalfPlane::new(n, ramped(n, rate * coasted(b.distance - reach, n, 1.0)))
    };
    // Each robot of a pair takes half of the change that the pair's barrier asks of their
    // measured velocities (reciprocal, as ORCA splits it): `n . q_i <= rate D / 2 + n . (v_i +
    // v_j) / 2`. The two halves add up to `n . (q_i - q_j) <= rate D`; two robots that keep
    // their distance (a column at one speed) are left alone. A lagging vehicle takes its own
    // coast off its half in full (so the sum keeps both robots' coasts without knowing the
    // other's vehicle).
    let robot_plane = |nb: &Neighbour, dist: f64| {
        // Coincident points: any direction is as good; this one is deterministic.
        let n = if dist > 1e-9 { (nb.point - p) / dist } else { Vec2::new(1.0, 0.0) };
        let shared = 0.5 * n.dot(&(input.velocity + nb.velocity));
        HalfPlane::new(n, ramped(n, 0.5 * rate * coasted(dist - pair_reach - nb.reach, n, 2.0) + shared))
    };
    // Pieces the sensor may have left out lie beyond its horizon (NaN counts as nothing known).
    let mut cap_obstacles = rate * (input.boundaries.horizon().max(0.0) - reach);
    if LAGS {
        cap_obstacles -= rate * coast_any;
    }
    // The fast path: is the nominal command inside every barrier? With `m = (q_last + q) / 2`
    // and `h = |q - q_last| / 2`, `n . m + h <= b` gives both `n . q <= b` and `n . m <= b`:
    // each test below is the one without the ramp, for `m`, with `h` more taken off. (The
    // normals are unit vectors: the half-planes need no normalising for this test.)
    let (mean, half_step) =
        if follows { (0.5 * (q_nom + q_last), 0.5 * (q_nom - q_last).norm()) } else { (q_nom, 0.0) };
    let fast_cap = cap_obstacles - half_step;
    let mut safe = fast_cap >= 0.0
        && mean.norm_squared() <= fast_cap * fast_cap
        && input.boundaries.as_slice().iter().all(|b| {
            let n = Vec2::new(c * b.normal.x - s * b.normal.y, s * b.normal.x + c * b.normal.y);
            n.dot(&mean) + half_step <= rate * coasted(b.distance - reach, n, 1.0)
        });
    if safe {
        // The pairs' test for `m` with `2 h / rate` more reach: `n . m + h <= rate (|w| - rr) /
        // 2 + n . (v_i + v_j) / 2` is the test for `m` with `rr + 2 h / rate`.
        let fast_reach = pair_reach + 2.0 * half_step * inv_rate;
        // Only robots nearer than this can be in the way of the nominal command itself:
        // `|2 m - v_i - v_j| <= |2 m - v_i| + fleet_speed` (and the coast, twice: it is off a
        // half).
        let mut near =
            fast_reach + input.fleet_reach + ((2.0 * mean - input.velocity).norm() + input.fleet_speed) * inv_rate;
        if LAGS {
            near += 2.0 * coast_any;
        }
        others.for_each_within(input.me, p, near, |nb, d2| {
            let w = nb.point - p;
            // n . m <= rate (D / 2 - coast) + n . (v_i + v_j) / 2 times 2 |w|: `g <= rate
            // (|w|^2 - rr |w|)` (a coast of 0 but for a lagging vehicle).
            let mut g = w.dot(&(2.0 * mean - input.velocity - nb.velocity));
            if LAGS {
                g += 2.0 * rate * lag * w.dot(&v_me).max(0.0);
            }
            let rr = fast_reach + nb.reach;
            // rr |w| <= (rr^2 + |w|^2) / 2: a sufficient test without the root, then the exact one.
            safe &= d2 > 1e-18 && (g <= 0.5 * rate * (d2 - rr * rr) || g <= rate * (d2 - rr * d2.sqrt()));
        });
    }
    if safe {
        return (nominal, SafetyOutcome::Nominal);
    }
    // Farther than this, a robot's barrier allows every command of at most vP_max (and, with
    // the ramp, of at most the last speed).
    let speeds = input.velocity.norm() + input.fleet_speed;
    let last_speed = q_last.norm();
    let top = robot.max_point_speed.max(last_speed);
    let mut relevance = pair_reach + input.fleet_reach + (2.0 * top + speeds) * inv_rate;
    if LAGS {
        relevance += 2.0 * coast_any;
    }
    // A constraint that is not a number (a neighbour's velocity unknown, a reach not finite)
    // cannot be kept or left out: stop.
    let mut planes = PlaneSet::<MAX_PLANES>::new();
    for b in input.boundaries.as_slice() {
        let Some(h) = obstacle_plane(b) else { return brake() };
        planes.push(h);
    }
    let mut nearest = NeighbourList::default();
    others.for_each_within(input.me, p, relevance, |nb, d2| nearest.offer(nb, d2.sqrt()));
    let horizon = nearest.horizon(relevance);
    for nb in nearest.as_slice() {
        let Some(h) = robot_plane(nb, (nb.point - p).norm()) else { return brake() };
        planes.push(h);
    }
    // Robots beyond the horizon (left out of a full list) bound the speed.
    let mut cap_robots = 0.5 * (rate * (horizon - pair_reach - input.fleet_reach) - speeds);
    if LAGS {
        cap_robots -= rate * coast_any;
    }
    push_drive_limits(&mut planes, frame, robot, limiter, dt);
    // Every direction held to `cap`, with the ramp (`|q| <= cap` and `|q + q_last| <= 2 cap`).
    let cap = cap_obstacles.min(cap_robots);
    let radius = (cap - (last_speed - cap).max(0.0)).clamp(0.0, robot.max_point_speed);
    // The nominal command may be inside every half-plane although the fast path's sufficient
    // test could not tell (a command that changes much within the period): then it passes bit
    // for bit.
    if q_nom.norm_squared() <= radius * radius && planes.as_slice().iter().all(|h| h.violation(q_nom) <= 0.0) {
        return (nominal, SafetyOutcome::Nominal);
    }
    match nearest_feasible(planes.as_slice(), radius, q_nom) {
        Some(q) => {
            let twist = frame.twist_for_offset_velocity(robot.a, q);
            (limiter.limit(twist, robot, dt), SafetyOutcome::Modified)
        }
        None => (limiter.limit(Twist::ZERO, robot, dt), SafetyOutcome::Braked),
    }
}

/// `q = M(theta) u`.
#[inline]
fn point_velocity(frame: &Frame, a: f64, u: Twist) -> Vec2 {
    let e = frame.heading;
    let e_perp = Vec2::new(-e.y, e.x);
    e * u.v + e_perp * (a * u.omega)
}

/// The wheel-speed limit and this period's wheel-acceleration box as half-planes in `q`:
/// `omega_R = (e + (b/2a) e_perp) . q / r` and `omega_L = (e - (b/2a) e_perp) . q / r`.
fn push_drive_limits<const N: usize>(
    planes: &mut PlaneSet<N>,
    frame: &Frame,
    robot: &RobotParams,
    limiter: &DriveLimiter,
    dt: f64,
) {
    let e = frame.heading;
    let e_perp = Vec2::new(-e.y, e.x) * (robot.track_width / (2.0 * robot.a));
    let prev = limiter.wheels();
    let step = robot.max_wheel_accel * dt;
    let w_max = robot.max_wheel_speed;
    let r = robot.wheel_radius;
    for (g, last) in [(e + e_perp, prev.right), (e - e_perp, prev.left)] {
        let hi = (last + step).min(w_max);
        let lo = (last - step).max(-w_max);
        if let Some(h) = HalfPlane::new(g, r * hi) {
            planes.push(h);
        }
        if let Some(h) = HalfPlane::new(-g, -r * lo) {
            planes.push(h);
        }
    }
}

#[cfg(test)]
mod tests;
