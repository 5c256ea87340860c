//! The simulated world: rovers, map, sensors and collision detection.

use crate::collision::{Collision, CollisionKind};
use crate::contact::{StepMotion, least_over_step, least_pair_clearance_over_step};
use crate::measurement::{Measurement, RangeReading};
use crate::nearest::{NearestRobots, Neighbour};
use formation_config::geometry::MapGeometry;
use formation_config::map::Bounds;
use formation_config::{Config, SimConfig};
use formation_control::drive::{WheelSpeeds, limit_wheel_accel, saturate_wheels, twist_from_wheels, wheels_from_twist};
use formation_control::kinematics::{Pose, Twist, integrate};
use formation_control::params::RobotParams;
use formation_control::vec2::{Vec2, e};
use formation_control::vehicle::{VehicleModel, VehicleState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::VecDeque;

/// Why a world could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A robot's start pose collides (with an obstacle, another robot or the bounds).
    #[error("robot `{robot}` cannot start at ({x:.2}, {y:.2}): {reason}")]
    BadStart {
        /// Robot id.
        robot: String,
        /// Start x, m.
        x: f64,
        /// Start y, m.
        y: f64,
        /// What it collides with.
        reason: String,
    },
    /// A noise parameter is unusable.
    #[error("invalid simulator setting: {0}")]
    Setting(String),
    /// A robot has no start pose (a MAVLink robot may omit it; the simulator needs it).
    #[error("robot `{0}` has no `start`: the simulator needs one for every robot it simulates")]
    NoStart(String),
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    time: f64,
    pose: Pose,
    twist: Twist,
}

#[derive(Debug, Clone)]
struct Rover {
    params: RobotParams,
    pose: Pose,
    wheels: WheelSpeeds,
    command: WheelSpeeds,
    /// How the vehicle answers its set-points (ideal: the wheels take the command at once).
    vehicle: VehicleModel,
    /// The vehicle controller's state.
    response: VehicleState,
    /// Set-points on their way (time, twist), for the transport delay.
    in_transit: VecDeque<(f64, Twist)>,
    /// The set-point the vehicle has now (after the delay).
    delayed: Twist,
    history: VecDeque<Sample>,
    /// How it moved over the last step.
    motion: StepMotion,
    /// Its body touched an obstacle at the end of the last step.
    touching_obstacle: bool,
    /// Its body touched the bounds at the end of the last step.
    touching_bounds: bool,
    collisions: usize,
    min_obstacle_clearance: f64,
    min_robot_clearance: f64,
    min_bounds_clearance: f64,
    path_length: f64,
}

impl Rover {
    /// The wheel speeds the vehicle's own controllers make of the wheel command `target` at
    /// `now` over a step `h`: the set-point after the transport delay, through the model.
    fn respond(&mut self, target: WheelSpeeds, now: f64, h: f64) -> WheelSpeeds {
        self.in_transit.push_back((now, twist_from_wheels(target, &self.params)));
        while let Some(&(sent, twist)) = self.in_transit.front() {
            if sent > now - self.vehicle.delay + 1e-12 {
                break;
            }
            self.delayed = twist;
            self.in_transit.pop_front();
        }
        let twist = self.response.step(&self.vehicle, self.delayed, h);
        saturate_wheels(wheels_from_twist(twist, &self.params), self.params.max_wheel_speed)
    }
}

/// Side of the neighbour-search cells, in robot radii.
const NEIGHBOUR_CELL_RADII: f64 = 8.0;

/// The simulated rovers and their site.
pub struct SimWorld {
    rovers: Vec<Rover>,
    geometry: MapGeometry,
    bounds: Bounds,
    sensing_range: f64,
    step: f64,
    time: f64,
    settings: SimConfig,
    rng: ChaCha8Rng,
    pose_noise: Option<Normal<f64>>,
    heading_noise: Option<Normal<f64>>,
    collisions: Vec<Collision>,
    /// Robot pairs (lower index first, sorted) whose bodies touched in the last step.
    touching_pairs: Vec<(usize, usize)>,
    /// The pairs touching in this step, with their depth (scratch of `check_contacts`).
    pairs_now: Vec<(usize, usize, f64)>,
    /// Each robot's least body clearance to another over this step (scratch).
    robot_least: Vec<f64>,
    /// Centre and radius of every robot, refreshed each step for the neighbour search.
    discs: Vec<(Vec2, f64)>,
    neighbours: NearestRobots,
    /// The nearest other robot of every robot after the last step.
    nearest: Vec<Option<Neighbour>>,
}

impl std::fmt::Debug for SimWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimWorld").field("robots", &self.rovers.len()).field("time", &self.time).finish()
    }
}

fn normal(sd: f64, what: &str) -> Result<Option<Normal<f64>>, SimError> {
    if sd == 0.0 {
        return Ok(None);
    }
    Normal::new(0.0, sd).map(Some).map_err(|e| SimError::Setting(format!("{what}: {e}")))
}

impl SimWorld {
    /// Builds the world of a validated configuration, every robot at its start pose and at rest.
    pub fn new(cfg: &Config) -> Result<Self, SimError> {
        let max_radius = cfg.robots.iter().map(|r| r.params.robot.radius).fold(0.05, f64::max);
        let geometry = MapGeometry::new(&cfg.map);
        let history_len = (cfg.sim.state_delay / cfg.sim.step).ceil() as usize + 2;
        let rovers: Vec<Rover> = cfg
            .robots
            .iter()
            .map(|r| {
                let pose = r.start.ok_or_else(|| SimError::NoStart(r.id.clone()))?;
                Ok(Rover {
                    params: r.params.robot,
                    pose,
                    wheels: WheelSpeeds::default(),
                    command: WheelSpeeds::default(),
                    vehicle: r.params.vehicle,
                    response: VehicleState::default(),
                    in_transit: VecDeque::with_capacity((r.params.vehicle.delay / cfg.sim.step).ceil() as usize + 2),
                    delayed: Twist::default(),
                    history: VecDeque::with_capacity(history_len + 1),
                    motion: StepMotion::at_rest(pose),
                    touching_obstacle: false,
                    touching_bounds: false,
                    collisions: 0,
                    min_obstacle_clearance: f64::INFINITY,
                    min_robot_clearance: f64::INFINITY,
                    min_bounds_clearance: f64::INFINITY,
                    path_length: 0.0,
                })
            })
            .collect::<Result<_, SimError>>()?;
        let mut world = Self {
            rovers,
            geometry,
            bounds: cfg.map.bounds,
            sensing_range: cfg.control.sensing_range,
            step: cfg.sim.step,
            time: 0.0,
            settings: cfg.sim,
            rng: ChaCha8Rng::seed_from_u64(cfg.sim.seed),
            pose_noise: normal(cfg.sim.pose_noise, "pose noise")?,
            heading_noise: normal(cfg.sim.heading_noise, "heading noise")?,
            collisions: Vec::new(),
            touching_pairs: Vec::new(),
            pairs_now: Vec::new(),
            robot_least: Vec::with_capacity(cfg.robots.len()),
            discs: Vec::with_capacity(cfg.robots.len()),
            neighbours: NearestRobots::new(NEIGHBOUR_CELL_RADII * max_radius),
            nearest: Vec::with_capacity(cfg.robots.len()),
        };
        world.find_neighbours();
        for i in 0..world.rovers.len() {
            if let Some((kind, depth)) = world.contact_of(i) {
                let r = &cfg.robots[i];
                let reason = match kind {
                    CollisionKind::Obstacle(id) => format!("its body overlaps obstacle {id} by {depth:.3} m"),
                    CollisionKind::Robot(j) => {
                        format!("its body overlaps robot `{}` by {depth:.3} m", cfg.robots[j].id)
                    }
                    CollisionKind::Bounds => format!("its body leaves the map bounds by {depth:.3} m"),
                };
                let start = world.rovers[i].pose;
                return Err(SimError::BadStart { robot: r.id.clone(), x: start.x, y: start.y, reason });
            }
            world.record_history(i);
        }
        world.check_contacts();
        Ok(world)
    }

    /// Number of robots.
    pub fn len(&self) -> usize {
        self.rovers.len()
    }

    /// True without robots.
    pub fn is_empty(&self) -> bool {
        self.rovers.is_empty()
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The integration step, s.
    pub fn step(&self) -> f64 {
        self.step
    }

    /// The true pose of robot `i`.
    pub fn true_pose(&self, i: usize) -> Pose {
        self.rovers[i].pose
    }

    /// The wheel speeds robot `i` turns now, rad/s.
    pub fn wheels(&self, i: usize) -> WheelSpeeds {
        self.rovers[i].wheels
    }

    /// The applied velocity of robot `i`.
    pub fn true_twist(&self, i: usize) -> Twist {
        twist_from_wheels(self.rovers[i].wheels, &self.rovers[i].params)
    }

    /// Sets the wheel-speed command of robot `i`; it holds until the next command.
    /// Non-finite commands are taken as zero.
    pub fn command(&mut self, i: usize, wheels: WheelSpeeds) {
        let ok = wheels.left.is_finite() && wheels.right.is_finite();
        self.rovers[i].command = if ok { wheels } else { WheelSpeeds::default() };
    }

    /// Advances the world by `dt` in steps of at most the configured step.
    pub fn advance(&mut self, dt: f64) {
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        let n = (dt / self.step - 1e-9).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            let now = self.time;
            for r in &mut self.rovers {
                let target = saturate_wheels(r.command, r.params.max_wheel_speed);
                let target = if r.vehicle.is_ideal() { target } else { r.respond(target, now, h) };
                r.wheels = limit_wheel_accel(target, r.wheels, r.params.max_wheel_accel, h);
                let u = twist_from_wheels(r.wheels, &r.params);
                // The vehicle's controller sees what the wheels did (no wind-up past them).
                r.response.v = u.v;
                r.response.omega = u.omega;
                r.motion = StepMotion { start: r.pose, twist: u, h };
                let next = integrate(&r.pose, u, h);
                r.path_length += (next.origin() - r.pose.origin()).norm();
                r.pose = next;
            }
            self.time += h;
            self.find_neighbours();
            self.check_contacts();
            for i in 0..self.rovers.len() {
                self.record_history(i);
            }
        }
    }

    fn record_history(&mut self, i: usize) {
        let twist = self.true_twist(i);
        let time = self.time;
        let delay = self.settings.state_delay;
        let r = &mut self.rovers[i];
        r.history.push_back(Sample { time, pose: r.pose, twist });
        // Keep the newest sample at least `delay` old, and everything after it.
        while r.history.len() > 1 && r.history[1].time <= time - delay + 1e-12 {
            r.history.pop_front();
        }
    }

    /// A measurement of robot `i`: the state `state_delay` ago with noise, or `None` when the
    /// update is dropped.
    pub fn measure(&mut self, i: usize) -> Option<Measurement> {
        if self.settings.drop_probability > 0.0 && self.rng.random::<f64>() < self.settings.drop_probability {
            return None;
        }
        let history = &self.rovers[i].history;
        let first = *history.front()?;
        // The state exactly `state_delay` ago: from the newest sample at least that old, along
        // the arc of the step after it (whose velocity the next sample holds). A delay shorter
        // than the step is not rounded up to it.
        let at = self.time - self.settings.state_delay;
        let sample = match history.get(1) {
            Some(next) if at > first.time => {
                Sample { time: at, pose: integrate(&first.pose, next.twist, at - first.time), twist: next.twist }
            }
            _ => first,
        };
        let mut pose = sample.pose;
        if let Some(n) = self.pose_noise {
            pose.x += n.sample(&mut self.rng);
            pose.y += n.sample(&mut self.rng);
        }
        if let Some(n) = self.heading_noise {
            pose = Pose::new(pose.x, pose.y, pose.theta + n.sample(&mut self.rng));
        }
        let a = self.rovers[i].params.a;
        // The range sensor sees the true geometry from the true (delayed) pose, relative to the robot.
        let truth = sample.pose;
        let p = truth.offset_point(a);
        let obstacle =
            self.geometry.sense(p, self.sensing_range).map(|o| RangeReading::from_observation(&o, &truth, a));
        let boundaries = self.geometry.boundaries(p, self.sensing_range).rotated(e(-truth.theta));
        let nearest_robot = self.nearest[i].map(|n| n.clearance);
        Some(Measurement { stamp: sample.time, pose, twist: sample.twist, obstacle, boundaries, nearest_robot })
    }

    /// Refreshes [`SimWorld::nearest`] from the current poses.
    fn find_neighbours(&mut self) {
        self.discs.clear();
        self.discs.extend(self.rovers.iter().map(|r| (r.pose.origin(), r.params.radius)));
        let found = self.neighbours.update(&self.discs);
        self.nearest.clear();
        self.nearest.extend_from_slice(found);
    }

    /// The worst contact of robot `i` now: what and how deep.
    fn contact_of(&self, i: usize) -> Option<(CollisionKind, f64)> {
        let r = &self.rovers[i];
        let o = r.pose.origin();
        let mut worst: Option<(CollisionKind, f64)> = None;
        let mut consider = |kind, clearance: f64| {
            if clearance < 0.0 && worst.is_none_or(|(_, d)| -clearance > d) {
                worst = Some((kind, -clearance));
            }
        };
        if let Some(n) = self.geometry.nearest(o, r.params.radius) {
            consider(CollisionKind::Obstacle(n.id), n.distance - r.params.radius);
        }
        consider(CollisionKind::Bounds, self.bounds.inner_distance(o) - r.params.radius);
        if let Some(n) = self.nearest[i] {
            consider(CollisionKind::Robot(n.index), n.clearance);
        }
        worst
    }

    /// Contacts and clearances over the last step, along each robot's whole arc (not only at
    /// its end; [`crate::contact`]). A contact is recorded when it starts: with an obstacle or
    /// the bounds once per robot, with another robot once per pair (under the lower index).
    fn check_contacts(&mut self) {
        let n = self.rovers.len();
        let longest = self.rovers.iter().map(|r| r.motion.length()).fold(0.0, f64::max);
        self.pairs_now.clear();
        self.robot_least.clear();
        self.robot_least.extend(self.nearest.iter().map(|n| n.map_or(f64::INFINITY, |n| n.clearance)));
        for i in 0..n {
            let (r, geometry, bounds) = (&self.rovers[i], &self.geometry, &self.bounds);
            let (body, motion, centre) = (r.params.radius, r.motion, r.pose.origin());
            let obstacle_at = |c: Vec2| {
                geometry.nearest(c, f64::INFINITY).map_or((f64::INFINITY, u32::MAX), |n| (n.distance - body, n.id))
            };
            let (obstacle, id) = least_over_step(&motion, obstacle_at(centre), obstacle_at);
            let bounds_at = |c: Vec2| (bounds.inner_distance(c) - body, ());
            let (bounds, ()) = least_over_step(&motion, bounds_at(centre), bounds_at);
            // Every other robot is at least the nearest one's clearance away at the step's end,
            // and a pair's clearance changes by at most their two arcs within it.
            if self.robot_least[i] < motion.length() + longest {
                for j in i + 1..n {
                    let other = &self.rovers[j];
                    let radii = body + other.params.radius;
                    let end = (other.pose.origin() - centre).norm() - radii;
                    let least = least_pair_clearance_over_step(&motion, &other.motion, radii, end);
                    self.robot_least[i] = self.robot_least[i].min(least);
                    self.robot_least[j] = self.robot_least[j].min(least);
                    if least < 0.0 {
                        self.pairs_now.push((i, j, -least));
                    }
                }
            }
            let time = self.time;
            let r = &mut self.rovers[i];
            if obstacle < 0.0 && !r.touching_obstacle {
                r.collisions += 1;
                self.collisions.push(Collision { time, robot: i, kind: CollisionKind::Obstacle(id), depth: -obstacle });
            }
            r.touching_obstacle = obstacle < 0.0;
            if bounds < 0.0 && !r.touching_bounds {
                r.collisions += 1;
                self.collisions.push(Collision { time, robot: i, kind: CollisionKind::Bounds, depth: -bounds });
            }
            r.touching_bounds = bounds < 0.0;
            r.min_obstacle_clearance = r.min_obstacle_clearance.min(obstacle);
            r.min_bounds_clearance = r.min_bounds_clearance.min(bounds);
        }
        // Pairs lower the clearances of both their robots.
        for (r, &least) in self.rovers.iter_mut().zip(&self.robot_least) {
            r.min_robot_clearance = r.min_robot_clearance.min(least);
        }
        for &(i, j, depth) in &self.pairs_now {
            if self.touching_pairs.binary_search(&(i, j)).is_err() {
                self.rovers[i].collisions += 1;
                self.rovers[j].collisions += 1;
                self.collisions.push(Collision { time: self.time, robot: i, kind: CollisionKind::Robot(j), depth });
            }
        }
        self.touching_pairs.clear();
        self.touching_pairs.extend(self.pairs_now.iter().map(|&(i, j, _)| (i, j)));
    }

    /// Every contact start so far: per robot with an obstacle or the bounds, once per pair of
    /// robots (listed under the lower index, `kind` naming the other).
    pub fn collisions(&self) -> &[Collision] {
        &self.collisions
    }

    /// Number of contacts of robot `i` so far (a contact with another robot counts for both).
    pub fn collision_count(&self, i: usize) -> usize {
        self.rovers[i].collisions
    }

    /// Smallest body-outline clearance of robot `i` to any obstacle so far, m (negative: collision).
    pub fn min_obstacle_clearance(&self, i: usize) -> f64 {
        self.rovers[i].min_obstacle_clearance
    }

    /// Smallest body-outline clearance of robot `i` to any other robot so far, m.
    pub fn min_robot_clearance(&self, i: usize) -> f64 {
        self.rovers[i].min_robot_clearance
    }

    /// Smallest clearance of robot `i`'s body to the map bounds so far, m.
    pub fn min_bounds_clearance(&self, i: usize) -> f64 {
        self.rovers[i].min_bounds_clearance
    }

    /// Distance the axle centre of robot `i` travelled, m.
    pub fn path_length(&self, i: usize) -> f64 {
        self.rovers[i].path_length
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CollisionKind;
    use formation_control::drive::wheels_from_twist;

    fn demo() -> Config {
        formation_config::embedded_default().unwrap()
    }

    #[test]
    fn a_vehicle_model_delays_lags_and_caps_the_response() {
        let mut cfg = demo();
        cfg.robots[0].params.vehicle =
            VehicleModel { delay: 0.2, speed_time_constant: 0.5, max_turn_rate: 0.5, ..VehicleModel::IDEAL };
        let mut w = SimWorld::new(&cfg).unwrap();
        let p = cfg.robots[0].params.robot;
        w.command(0, wheels_from_twist(Twist::new(0.4, 2.0), &p));
        w.advance(0.19);
        assert_eq!(w.true_twist(0), Twist::default(), "nothing arrives before the 0.2 s delay");
        w.advance(0.51);
        // 0.5 s of a 0.5 s lag after the delay: 63 % of the speed (the wheel limit is far).
        let v = w.true_twist(0).v;
        assert!((v - 0.4 * (1.0 - (-1.0f64).exp())).abs() < 0.01, "v {v}");
        w.advance(3.0);
        let u = w.true_twist(0);
        assert!((u.v - 0.4).abs() < 0.01 && (u.omega - 0.5).abs() < 1e-9, "turns at the vehicle's cap: {u:?}");
        // The other robots keep the ideal response.
        assert_eq!(cfg.robots[1].params.vehicle, VehicleModel::IDEAL);
    }

    #[test]
    fn straight_drive_is_exact_and_limited() {
        let cfg = demo();
        let mut w = SimWorld::new(&cfg).unwrap();
        let p = cfg.robots[0].params.robot;
        w.command(0, wheels_from_twist(Twist::new(0.5, 0.0), &p));
        w.advance(1.0);
        // Accelerates at 30 rad/s^2 * r = 1.5 m/s^2 to 0.5 m/s in 1/3 s, then cruises.
        let t_acc = 0.5 / 1.5;
        let expect = 0.5 * 1.5 * t_acc * t_acc + 0.5 * (1.0 - t_acc);
        let moved = w.true_pose(0).x - 3.0;
        assert!((moved - expect).abs() < 0.01, "moved {moved}, expected {expect}");
        // Wheel speed limit: asking 2 m/s gives 0.7 m/s.
        w.command(0, wheels_from_twist(Twist::new(2.0, 0.0), &p));
        w.advance(2.0);
        assert!((w.true_twist(0).v - 0.7).abs() < 1e-9);
    }

    #[test]
    fn collision_with_obstacle_is_reported_once_per_contact() {
        let cfg = demo();
        let mut w = SimWorld::new(&cfg).unwrap();
        let p = cfg.robots[0].params.robot;
        // Leader drives straight into the circle at (20, 8.4).
        w.command(0, wheels_from_twist(Twist::new(0.7, 0.0), &p));
        for _ in 0..4000 {
            w.advance(0.01);
        }
        let hits: Vec<_> = w.collisions().iter().filter(|c| c.robot == 0).collect();
        assert!(!hits.is_empty());
        assert!(matches!(hits[0].kind, CollisionKind::Obstacle(_)), "{hits:?}");
        assert!(w.min_obstacle_clearance(0) < 0.0);
        assert!(hits.len() <= 3, "one report per contact: {hits:?}");
    }

    /// The demo fleet with robot 0 alone on an empty site (the others parked far apart), one
    /// integration step per `step` s.
    fn lone_robot(step: f64) -> Config {
        let mut cfg = demo();
        cfg.map.obstacles.clear();
        cfg.sim.step = step;
        for (k, r) in cfg.robots.iter_mut().enumerate().skip(1) {
            r.start = Some(Pose::new(2.0 + 3.0 * k as f64, 1.0, 0.0));
        }
        cfg.robots[0].start = Some(Pose::new(2.0, 8.0, 0.0));
        cfg
    }

    /// Robot 0's end-of-step poses while it drives at 0.7 m/s for `steps` steps.
    fn drive(w: &mut SimWorld, steps: usize) -> Vec<Pose> {
        let p = w.rovers[0].params;
        w.command(0, wheels_from_twist(Twist::new(0.7, 0.0), &p));
        (0..steps)
            .map(|_| {
                w.advance(w.step());
                w.true_pose(0)
            })
            .collect()
    }

    #[test]
    fn a_graze_between_two_steps_is_a_contact() {
        // Steps of 0.1 s: at full speed the robot covers 7 cm per step. A post is placed so that
        // the body overlaps it by 0.5 mm halfway between two step ends, where both ends clear it.
        let cfg = lone_robot(0.1);
        let ends = drive(&mut SimWorld::new(&cfg).unwrap(), 40);
        let (a, b) = (ends[30].origin(), ends[31].origin());
        assert!((b - a).norm() > 0.06 && (a.y - b.y).abs() < 1e-9, "{a:?} {b:?}");
        let (post, body) = (0.05, cfg.robots[0].params.robot.radius);
        let centre = Vec2::new(0.5 * (a.x + b.x), a.y + body + post - 0.0005);
        let mut cfg = cfg;
        cfg.map.obstacles.push(formation_config::map::Obstacle::Circle { center: centre, radius: post });
        let mut w = SimWorld::new(&cfg).unwrap();
        for end in [a, b] {
            assert!((end - centre).norm() - post - body > 0.001, "an end touches: {end:?}");
        }
        drive(&mut w, 40);
        let hits: Vec<_> = w.collisions().to_vec();
        assert_eq!(hits.len(), 1, "{hits:?}");
        assert!(
            matches!(hits[0].kind, CollisionKind::Obstacle(_)) && (hits[0].depth - 0.0005).abs() < 1e-5,
            "{hits:?}"
        );
        let least = w.min_obstacle_clearance(0);
        assert!((least + 0.0005).abs() < 1e-5, "{least}");
    }

    #[test]
    fn a_robot_touching_an_obstacle_and_a_robot_at_once_has_both_contacts() {
        // Robot 1 parked just right of a post; robot 0 driven into both: the deeper obstacle
        // contact does not hide the robot one, and the pair is listed once, counted for both.
        let mut cfg = lone_robot(0.01);
        let body = cfg.robots[0].params.robot.radius;
        cfg.map.obstacles.push(formation_config::map::Obstacle::Circle { center: Vec2::new(3.0, 7.5), radius: 0.3 });
        // Robot 0 passes 5 cm into the post and 1 cm into robot 1 at the same time.
        let lane = 7.8 + body - 0.05;
        cfg.robots[0].start = Some(Pose::new(2.0, lane, 0.0));
        cfg.robots[1].start = Some(Pose::new(3.0, lane + 2.0 * body - 0.01, 0.0));
        let mut w = SimWorld::new(&cfg).unwrap();
        drive(&mut w, 300);
        let kinds: Vec<CollisionKind> = w.collisions().iter().filter(|c| c.robot == 0).map(|c| c.kind).collect();
        assert!(kinds.iter().any(|k| matches!(k, CollisionKind::Obstacle(_))), "{kinds:?}");
        assert_eq!(kinds.iter().filter(|k| **k == CollisionKind::Robot(1)).count(), 1, "{kinds:?}");
        assert!(w.collisions().iter().all(|c| c.robot != 1), "a pair listed twice: {:?}", w.collisions());
        assert!(w.collision_count(1) >= 1 && w.min_robot_clearance(1) < 0.0);
    }

    #[test]
    fn delay_noise_and_drops_are_deterministic() {
        let mut cfg = demo();
        cfg.sim.pose_noise = 0.02;
        cfg.sim.heading_noise = 0.01;
        cfg.sim.state_delay = 0.1;
        cfg.sim.drop_probability = 0.2;
        let run = |cfg: &Config| {
            let mut w = SimWorld::new(cfg).unwrap();
            let p = cfg.robots[0].params.robot;
            w.command(0, wheels_from_twist(Twist::new(0.3, 0.1), &p));
            let mut out = Vec::new();
            for _ in 0..200 {
                w.advance(0.01);
                out.push(w.measure(0));
            }
            (out, w.true_pose(0))
        };
        let (a, pa) = run(&cfg);
        let (b, _) = run(&cfg);
        assert_eq!(a, b);
        let drops = a.iter().filter(|m| m.is_none()).count();
        assert!((20..=60).contains(&drops), "drops {drops}");
        let last = a.iter().rev().flatten().next().unwrap();
        assert!((w_time(&a) - last.stamp - 0.1).abs() < 0.011 || last.stamp < 2.0);
        assert!((last.pose.x - pa.x).abs() < 0.2);
        cfg.sim.seed = 7;
        let (c, _) = run(&cfg);
        assert_ne!(a, c);
    }

    #[test]
    fn a_delay_shorter_than_the_step_is_kept_exactly() {
        // Steps of 0.05 s, a delay of 0.012 s: the state is 0.012 s old, on the robot's arc,
        // not the sample of the step before (0.05 s old).
        let mut cfg = lone_robot(0.05);
        cfg.sim.state_delay = 0.012;
        let mut w = SimWorld::new(&cfg).unwrap();
        drive(&mut w, 40);
        let m = w.measure(0).unwrap();
        assert!((m.stamp - (w.time() - 0.012)).abs() < 1e-12, "stamp {} at {}", m.stamp, w.time());
        // At full speed, straight east: 0.7 m/s times 0.012 s behind the true pose.
        assert!((w.true_pose(0).x - m.pose.x - 0.7 * 0.012).abs() < 1e-9, "{:?} {:?}", m.pose, w.true_pose(0));
        assert!((m.twist.v - 0.7).abs() < 1e-9);
    }

    fn w_time(m: &[Option<Measurement>]) -> f64 {
        m.len() as f64 * 0.01
    }

    #[test]
    fn range_reading_round_trips() {
        let cfg = demo();
        let mut w = SimWorld::new(&cfg).unwrap();
        let m = w.measure(0).unwrap();
        // The leader starts 8.4 - 8.0 off the circle (20, 8.4) r 1.2 line; nothing within 3 m.
        assert!(m.obstacle.is_none());
        let p = cfg.robots[0].params.robot;
        w.command(0, wheels_from_twist(Twist::new(0.5, 0.0), &p));
        for _ in 0..3000 {
            w.advance(0.01);
            if w.true_pose(0).x > 16.5 {
                break;
            }
        }
        let m = w.measure(0).unwrap();
        let r = m.obstacle.expect("obstacle in range");
        let obs = r.to_observation(&m.pose, p.a);
        let truth = w.true_pose(0).offset_point(p.a);
        assert!((obs.distance(truth) - r.distance).abs() < 1e-9);
        assert!(r.distance > 0.0 && r.distance < 3.0);
    }

    #[test]
    fn bad_start_is_rejected_with_reason() {
        let mut cfg = demo();
        cfg.robots[1].start = cfg.robots[0].start;
        let e = SimWorld::new(&cfg).unwrap_err();
        assert!(
            e.to_string().contains("robot `leader` cannot start") && e.to_string().contains("overlaps robot `left`"),
            "{e}"
        );
    }
}
