//! The random-scenario generator of `formationd sweep`.
//!
//! Every scenario is TOML text of the usual scenario format (as `formationd simulate --scenario`
//! reads it), validated with [`formation_config::load_str`] like any file, so what the sweep runs
//! is exactly what a saved failure re-runs.
//!
//! # Reproducibility
//!
//! Scenario `index` of seed `seed` draws from `ChaCha8Rng::seed_from_u64(seed)` on stream
//! `index * 256 + attempt` ([`ATTEMPTS`] attempts at most): it depends on nothing else, so any
//! scenario can be regenerated alone ([`Generator::generate`]). An attempt whose draws cannot
//! satisfy the constraints below within a bounded number of tries (or whose mission has no
//! path) is dropped and the next stream is drawn; after the last attempt the generator gives up
//! with [`GenerateError::Exhausted`], it never loops forever. Its name is `sweep-<seed>-<index>`
//! (fleet and scenario).
//!
//! # Distribution
//!
//! Lengths in metres, angles in radians; `U[a, b]` is uniform, `R` the body radius (0.20).
//!
//! | Quantity | Distribution |
//! |---|---|
//! | map bounds | `[0, 0]` to `[W, H]`, `W ~ U[25, 35]`, `H ~ U[14, 20]` |
//! | body | R 0.20, track 0.30, wheel radius 0.05, 14 rad/s, 30 rad/s^2, offset a 0.10 |
//! | control | 20 Hz, `automaton = "sliding"`, other gains the defaults |
//! | leader start | `x ~ U[3, 4]`, `y ~ U[0.35 H, 0.65 H]`, heading towards the first goal (clamped to +-0.6) |
//! | followers | 1 to 6, uniform |
//! | follower law | `--followers lpsi`: all l-psi; `mixed` (default): the first l-psi, each later one l-l with probability 0.3 |
//! | l-psi slot | `l_d ~ U[1.0, 1.8]`, `psi_d ~ +-U[pi/2, pi]` (the rear half-plane) |
//! | l-l slot | leaders: the leader and a uniformly chosen earlier l-psi follower; `l13_d, l23_d ~ U[1.0, 1.8]`; the triangle must close with 0.1 m to spare and the sine of its angle at the follower be at least 0.35 (far from the collinear singularity); the follower starts on the rear solution (either, at random, when both are behind the leader) |
//! | follower start | at its slot (the offset point P on the slot point), heading as the leader |
//! | goals | 1 to 3, uniform; goal k of n at `x = x_L + k (W - 3 - x_L) / n + U[-0.5, 0.5]`, `y ~ U[3, H - 3]` |
//! | obstacles | 2 to 10, uniform; each a circle, an axis-aligned rectangle or a triangle with probability 1/3 |
//! | circle | radius `U[0.3, 1.3]` |
//! | rectangle | width and height `U[0.6, 3.0]` |
//! | triangle | side about `s ~ U[0.6, 3.0]`: vertices at `s / sqrt 3` from the centre, 120 deg +- 0.3 rad apart |
//! | placement | with probability 0.3 on the leader's line (a uniform point of the straight polyline start, goal 1, goal 2, ... beyond its first 2.5 m, +-0.4 m across it); else with probability 0.2 (when there is one) overlapping the previous obstacle (centre `U[0.3, 0.8] (e_prev + e_new)` from its centre, `e` the extent); else uniform in the middle of the map: `x ~ U[x_L + 2.5, x_g + 1]` (`x_g` the last goal's, about `W - 3`), `y ~ U[1.5, H - 1.5]` |
//! | `[mission] plan` | true with probability 0.7 |
//! | noise (`[sim]`) | `--noise off`: none; `on`: always; `mixed` (default): with probability 0.4. `pose_noise ~ U[0, 0.02]`, `heading_noise ~ U[0, 0.01]`, `state_delay ~ U[0, 0.05]`, `drop_probability ~ U[0, 0.1]` |
//! | `[sim] seed` | a uniform 32-bit number of the scenario's stream |
//! | time limit | `60 s + 12 s` per metre of the straight polyline from the leader's start through the goals, rounded up to 10 s (a mission at 0.25 m/s on average ends well within it) |
//!
//! # Constraints (so that every mission is feasible)
//!
//! * every slot point is at least `2 R + 0.3` from the leader's origin, from every other slot
//!   point and from every other start;
//! * every start is clear of every obstacle by its body radius plus [`START_OBSTACLE_MARGIN`]
//!   and inside the bounds by its body radius plus [`START_BOUNDS_MARGIN`];
//! * every goal is at least [`GOAL_OBSTACLE_CLEARANCE`] from every obstacle and
//!   [`GOAL_BOUNDS_CLEARANCE`] inside the bounds;
//! * every obstacle lies inside the bounds; obstacles may overlap each other;
//! * the roadmap planner finds a way from each leader's start through every goal (the formation's
//!   roadmap or, failing that, one of the leader's own: `planning::MissionPlanner`), whether or
//!   not the scenario plans.
//!
//! # `--base FILE`
//!
//! With a base configuration the fleet is the user's: every table but `[map]`, `[mission]`,
//! `[sim]` and `[scenario]` is kept as it is (robots, starts, slots, bodies, control, gains), and
//! so are the map bounds and the `[sim] step`. Obstacles and goals are drawn as above in the
//! base's bounds, around its starts (the same clearance rules, with each robot's own radius);
//! goals run from the first leader's start towards the farther side of the map (east when it
//! starts in the western half, else west), `3 m` (at most a quarter of the map's size, at least
//! 1 m) from the bounds. `plan`, the noise and the time limit are drawn as above; `--followers`
//! does not apply.

use crate::planning;
use formation_config::map::{Bounds, Obstacle, point_in_polygon};
use formation_config::{Config, ConfigError, Role};
use formation_control::vec2::{Vec2, e};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use std::path::Path;

/// Body radius `R` of generated fleets, m.
pub const BODY_RADIUS: f64 = 0.20;
/// Offset `a` of the controlled point of generated fleets, m.
pub const BODY_OFFSET: f64 = 0.10;
/// Slot points keep `2 R` plus this from each other and from the leader, m.
pub const SLOT_SPACING_MARGIN: f64 = 0.3;
/// Starts are clear of obstacles by the body radius plus this, m.
pub const START_OBSTACLE_MARGIN: f64 = 0.3;
/// Starts are inside the bounds by the body radius plus this, m.
pub const START_BOUNDS_MARGIN: f64 = 0.5;
/// Goals are at least this far from every obstacle, m.
pub const GOAL_OBSTACLE_CLEARANCE: f64 = 1.0;
/// Goals are at least this far inside the bounds, m.
pub const GOAL_BOUNDS_CLEARANCE: f64 = 1.0;
/// Attempts (streams) per scenario before the generator gives up.
pub const ATTEMPTS: u64 = 32;
/// Draws per placed item (a follower, an obstacle) before an attempt is dropped.
const TRIES: usize = 200;
/// Draws of a whole set of followers (of one size) before an attempt is dropped.
const FLEET_TRIES: usize = 20;
/// Control rate of generated fleets, Hz.
const RATE_HZ: f64 = 20.0;
/// Probability that a mission plans.
const P_PLAN: f64 = 0.7;
/// Probability of noise with `--noise mixed`.
const P_NOISE: f64 = 0.4;
/// Probability that a later follower is l-l with `--followers mixed`.
const P_LL: f64 = 0.3;
/// Probability that an obstacle is placed on the leader's line.
const P_ON_LINE: f64 = 0.3;
/// Probability that an obstacle overlaps the previous one.
const P_OVERLAP: f64 = 0.2;

/// Which follower laws generated fleets use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FollowerLaws {
    /// Every follower l-psi.
    Lpsi,
    /// l-psi followers and some l-l ones.
    Mixed,
}

/// Whether scenarios have measurement noise, delays and drops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum NoiseMode {
    /// Never.
    Off,
    /// Always.
    On,
    /// With probability 0.4.
    Mixed,
}

/// Options of the generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct GeneratorOptions {
    /// Follower laws (not used with a base fleet).
    pub followers: FollowerLaws,
    /// Noise.
    pub noise: NoiseMode,
}

impl Default for GeneratorOptions {
    fn default() -> Self {
        Self { followers: FollowerLaws::Mixed, noise: NoiseMode::Mixed }
    }
}

/// The simulator's noise settings of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NoiseSettings {
    /// Standard deviation of position noise, m.
    pub pose_noise: f64,
    /// Standard deviation of heading noise, rad.
    pub heading_noise: f64,
    /// Delay of the state measurements, s.
    pub state_delay: f64,
    /// Probability that a state update is dropped.
    pub drop_probability: f64,
}

/// What a generated scenario holds, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioInfo {
    /// Followers.
    pub followers: usize,
    /// Of which l-l.
    pub ll_followers: usize,
    /// Obstacles.
    pub obstacles: usize,
    /// Obstacles placed on the leader's line.
    pub obstacles_on_line: usize,
    /// Obstacles placed over the previous one.
    pub obstacles_overlapping: usize,
    /// Goals.
    pub goals: usize,
    /// `[mission] plan`.
    pub plan: bool,
    /// Noise, if any.
    pub noise: Option<NoiseSettings>,
    /// Length of the straight polyline from the leader's start through the goals, m.
    pub mission_length_m: f64,
    /// `[scenario] time_limit`, s.
    pub time_limit_s: f64,
}

/// One generated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// `sweep-<seed>-<index>`.
    pub name: String,
    /// Sweep seed.
    pub seed: u64,
    /// Index in the sweep.
    pub index: u64,
    /// Attempt (stream offset) that produced it, from 0.
    pub attempt: u64,
    /// The TOML text.
    pub toml: String,
    /// The text, validated.
    pub config: Config,
    /// Summary of its draws.
    pub info: ScenarioInfo,
}

/// Why a scenario could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    /// The base configuration does not load or validate.
    #[error("base configuration: {0}")]
    Base(Box<ConfigError>),
    /// The base configuration's text is unusable otherwise.
    #[error("base configuration {file}: {message}")]
    BaseText {
        /// The file.
        file: String,
        /// What is wrong.
        message: String,
    },
    /// The generated text did not validate: a bug of the generator.
    #[error("scenario {name}: the generated TOML does not validate (a generator bug): {error}")]
    Invalid {
        /// Scenario name.
        name: String,
        /// The validation error.
        error: Box<ConfigError>,
        /// The text.
        toml: String,
    },
    /// No attempt satisfied the constraints.
    #[error("scenario {name}: no valid draw in {attempts} attempts (last: {last})")]
    Exhausted {
        /// Scenario name.
        name: String,
        /// Attempts made.
        attempts: u64,
        /// Why the last one failed.
        last: String,
    },
}

impl From<ConfigError> for GenerateError {
    fn from(e: ConfigError) -> Self {
        Self::Base(Box::new(e))
    }
}

/// A user's configuration whose fleet the generated scenarios keep.
#[derive(Debug, Clone)]
pub struct Base {
    /// Where it came from.
    pub source: String,
    /// The validated base.
    pub config: Config,
    /// The base's TOML without `[map]`, `[mission]`, `[sim]` and `[scenario]`.
    prefix: String,
    /// The base's `[sim] step`, if it sets one.
    sim_step: Option<f64>,
}

impl Base {
    /// Loads and validates a base configuration file.
    pub fn load(path: &Path) -> Result<Self, GenerateError> {
        let config = formation_config::load_file(path)?;
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| GenerateError::BaseText { file: source.clone(), message: e.to_string() })?;
        Self::from_parts(&text, config, source)
    }

    /// A base from TOML held in memory (`[map] file` resolved against `base_dir`).
    pub fn from_str(text: &str, name: &str, base_dir: Option<&Path>) -> Result<Self, GenerateError> {
        let config = formation_config::load_str(text, name, base_dir)?;
        Self::from_parts(text, config, name.to_string())
    }

    fn from_parts(text: &str, config: Config, source: String) -> Result<Self, GenerateError> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| GenerateError::BaseText { file: source.clone(), message: e.to_string() })?;
        let sim_step = table
            .get("sim")
            .and_then(|s| s.get("step"))
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
        for key in ["map", "mission", "sim", "scenario"] {
            table.remove(key);
        }
        // Every robot of a sweep is simulated: from its start, whatever its hardware.
        if let Some(r) = config.robots.iter().find(|r| r.start.is_none()) {
            return Err(GenerateError::BaseText {
                file: source,
                message: format!("robot `{}` has no `start`: a sweep simulates every robot from its start", r.id),
            });
        }
        if let Some(toml::Value::Array(robots)) = table.get_mut("robots") {
            for r in robots.iter_mut().filter_map(|r| r.as_table_mut()) {
                r.remove("hal");
            }
        }
        let prefix = toml::to_string(&table)
            .map_err(|e| GenerateError::BaseText { file: source.clone(), message: e.to_string() })?;
        Ok(Self { source, config, prefix, sim_step })
    }
}

/// Draws scenarios for one sweep seed.
#[derive(Debug, Clone)]
pub struct Generator {
    seed: u64,
    options: GeneratorOptions,
    base: Option<Base>,
}

/// Rounds to 0.1 mm, the precision of the TOML text (so checks see the values written).
fn r4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

fn r4v(v: Vec2) -> Vec2 {
    Vec2::new(r4(v.x), r4(v.y))
}

fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 { ((p - a).dot(&ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + ab * t)).norm()
}

/// Signed distance from `p` to the boundary of `o` (negative inside), m.
pub fn obstacle_distance(o: &Obstacle, p: Vec2) -> f64 {
    match o {
        Obstacle::Circle { center, radius } => (p - center).norm() - radius,
        Obstacle::Polygon { vertices } => {
            let n = vertices.len();
            let d = (0..n)
                .map(|i| point_segment_distance(p, vertices[i], vertices[(i + 1) % n]))
                .fold(f64::INFINITY, f64::min);
            if point_in_polygon(p, vertices) { -d } else { d }
        }
    }
}

/// A robot's start as the clearance checks see it: origin and body radius.
#[derive(Debug, Clone, Copy)]
struct Disc {
    center: Vec2,
    radius: f64,
}

/// The slot of a generated follower.
#[derive(Debug, Clone, Copy)]
enum Slot {
    LPsi { l_d: f64, psi_d: f64 },
    Ll { leader2: usize, l13_d: f64, l23_d: f64 },
}

/// A generated follower: its slot and start origin.
#[derive(Debug, Clone, Copy)]
struct Follower {
    slot: Slot,
    /// Slot point (where P starts).
    point: Vec2,
    /// Start origin.
    origin: Vec2,
}

/// A generated fleet: the leader's start pose and the followers.
#[derive(Debug, Clone)]
struct Fleet {
    leader: Vec2,
    heading: f64,
    followers: Vec<Follower>,
}

/// The draws of one attempt besides the fleet.
#[derive(Debug, Clone)]
struct World {
    bounds: Bounds,
    goals: Vec<Vec2>,
    obstacles: Vec<Obstacle>,
    on_line: usize,
    overlapping: usize,
}

/// Why an attempt was dropped.
type Reject = String;

fn draw_noise(rng: &mut ChaCha8Rng, mode: NoiseMode) -> Option<NoiseSettings> {
    let on = match mode {
        NoiseMode::Off => false,
        NoiseMode::On => true,
        NoiseMode::Mixed => rng.random_bool(P_NOISE),
    };
    on.then(|| NoiseSettings {
        pose_noise: r4(rng.random_range(0.0..=0.02)),
        heading_noise: r4(rng.random_range(0.0..=0.01)),
        state_delay: r4(rng.random_range(0.0..=0.05)),
        drop_probability: r4(rng.random_range(0.0..=0.1)),
    })
}

/// Goals from `from` towards the far side of `bounds`: `n` of them, evenly spread with jitter.
fn draw_goals(rng: &mut ChaCha8Rng, bounds: &Bounds, from: Vec2, n: usize) -> Vec<Vec2> {
    let size = bounds.size();
    let mx = (size.x / 4.0).clamp(GOAL_BOUNDS_CLEARANCE, 3.0);
    let my = (size.y / 4.0).clamp(GOAL_BOUNDS_CLEARANCE, 3.0);
    let east = from.x <= 0.5 * (bounds.min.x + bounds.max.x);
    let x_end = if east { bounds.max.x - mx } else { bounds.min.x + mx };
    let step = (x_end - from.x) / n as f64;
    let jitter = 0.5f64.min(step.abs() / 4.0);
    let (x_lo, x_hi) = (bounds.min.x + GOAL_BOUNDS_CLEARANCE, bounds.max.x - GOAL_BOUNDS_CLEARANCE);
    let (y_lo, y_hi) = (bounds.min.y + my, bounds.max.y - my);
    (1..=n)
        .map(|k| {
            let x = from.x + k as f64 * step + if jitter > 0.0 { rng.random_range(-jitter..=jitter) } else { 0.0 };
            let y = if y_hi > y_lo { rng.random_range(y_lo..=y_hi) } else { 0.5 * (bounds.min.y + bounds.max.y) };
            r4v(Vec2::new(x.clamp(x_lo, x_hi), y))
        })
        .collect()
}

/// The polyline from `start` through `goals`, and its length.
fn polyline_length(start: Vec2, goals: &[Vec2]) -> f64 {
    let mut from = start;
    let mut total = 0.0;
    for g in goals {
        total += (g - from).norm();
        from = *g;
    }
    total
}

/// The point at arc length `s` along the polyline, and the unit direction there.
fn polyline_point(start: Vec2, goals: &[Vec2], s: f64) -> (Vec2, Vec2) {
    let mut from = start;
    let mut left = s;
    let mut dir = Vec2::new(1.0, 0.0);
    for g in goals {
        let d = g - from;
        let l = d.norm();
        if l > 0.0 {
            dir = d / l;
            if left <= l {
                return (from + dir * left, dir);
            }
        }
        left -= l;
        from = *g;
    }
    (from, dir)
}

/// A random obstacle centred at `c`, and its extent (the radius of a disc around `c` holding it).
fn draw_shape(rng: &mut ChaCha8Rng, kind: u8, c: Vec2) -> (Obstacle, f64) {
    match kind {
        0 => {
            let r = r4(rng.random_range(0.3..=1.3));
            (Obstacle::Circle { center: r4v(c), radius: r }, r)
        }
        1 => {
            let (w, h) = (rng.random_range(0.6..=3.0), rng.random_range(0.6..=3.0));
            let (lo, hi) = (r4v(c - Vec2::new(w / 2.0, h / 2.0)), r4v(c + Vec2::new(w / 2.0, h / 2.0)));
            let vertices = vec![lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)];
            (Obstacle::Polygon { vertices }, 0.5 * (w * w + h * h).sqrt())
        }
        _ => {
            let s: f64 = rng.random_range(0.6..=3.0);
            let rho = s / 3f64.sqrt();
            let phi0 = rng.random_range(0.0..TAU);
            let vertices = (0..3)
                .map(|k| {
                    let phi = phi0 + k as f64 * TAU / 3.0 + rng.random_range(-0.3..=0.3);
                    r4v(c + rho * e(phi))
                })
                .collect();
            (Obstacle::Polygon { vertices }, rho)
        }
    }
}

fn inside(bounds: &Bounds, o: &Obstacle, margin: f64) -> bool {
    let (lo, hi) = o.aabb();
    lo.x >= bounds.min.x + margin
        && lo.y >= bounds.min.y + margin
        && hi.x <= bounds.max.x - margin
        && hi.y <= bounds.max.y - margin
}

/// Draws the obstacles around `starts` and `goals`.
fn draw_obstacles(
    rng: &mut ChaCha8Rng,
    bounds: &Bounds,
    leader: Vec2,
    goals: &[Vec2],
    starts: &[Disc],
) -> Result<(Vec<Obstacle>, usize, usize), Reject> {
    let n = rng.random_range(2..=10usize);
    let length = polyline_length(leader, goals);
    let x_end = goals.last().map_or(bounds.max.x, |g| g.x);
    let dir = if x_end >= leader.x { 1.0 } else { -1.0 };
    let (mut x_lo, mut x_hi) = (leader.x + dir * 2.5, x_end + dir * 1.0);
    if x_lo > x_hi {
        std::mem::swap(&mut x_lo, &mut x_hi);
    }
    let (x_lo, x_hi) = (x_lo.max(bounds.min.x + 0.5), x_hi.min(bounds.max.x - 0.5));
    let (y_lo, y_hi) = (bounds.min.y + 1.5, bounds.max.y - 1.5);
    let mut out: Vec<(Obstacle, Vec2, f64)> = Vec::with_capacity(n);
    let (mut on_line, mut overlapping) = (0, 0);
    for k in 0..n {
        let mut placed = false;
        for _ in 0..TRIES {
            let kind = rng.random_range(0..3u8);
            let u: f64 = rng.random();
            let mode = if u < P_ON_LINE && length > 2.5 {
                1
            } else if u < P_ON_LINE + P_OVERLAP && !out.is_empty() {
                2
            } else {
                0
            };
            let c = match mode {
                1 => {
                    let (p, d) = polyline_point(leader, goals, rng.random_range(2.5..=length));
                    p + Vec2::new(-d.y, d.x) * rng.random_range(-0.4..=0.4)
                }
                2 => {
                    let (_, prev_c, prev_ext) = out[out.len() - 1];
                    // The new extent is unknown before the shape: use the typical 1 m.
                    prev_c + e(rng.random_range(0.0..TAU)) * (rng.random_range(0.3..=0.8) * (prev_ext + 1.0))
                }
                _ => {
                    if x_hi <= x_lo || y_hi <= y_lo {
                        return Err("the map has no room for obstacles".to_string());
                    }
                    Vec2::new(rng.random_range(x_lo..=x_hi), rng.random_range(y_lo..=y_hi))
                }
            };
            let (o, ext) = draw_shape(rng, kind, c);
            if !inside(bounds, &o, 0.05) {
                continue;
            }
            if starts.iter().any(|s| obstacle_distance(&o, s.center) < s.radius + START_OBSTACLE_MARGIN) {
                continue;
            }
            if goals.iter().any(|g| obstacle_distance(&o, *g) < GOAL_OBSTACLE_CLEARANCE) {
                continue;
            }
            match mode {
                1 => on_line += 1,
                2 => overlapping += 1,
                _ => {}
            }
            out.push((o, c, ext));
            placed = true;
            break;
        }
        if !placed {
            return Err(format!("no place for obstacle {k} in {TRIES} tries"));
        }
    }
    Ok((out.into_iter().map(|(o, _, _)| o).collect(), on_line, overlapping))
}

/// True when `p` keeps `2 R + margin` from every point of `others`.
fn spaced(p: Vec2, others: impl IntoIterator<Item = Vec2>) -> bool {
    let min = 2.0 * BODY_RADIUS + SLOT_SPACING_MARGIN;
    others.into_iter().all(|q| (p - q).norm() >= min - 1e-9)
}

fn start_in_bounds(bounds: &Bounds, origin: Vec2) -> bool {
    bounds.inner_distance(origin) >= BODY_RADIUS + START_BOUNDS_MARGIN
}

/// The slot point of an l-l follower: the rear intersection of the two circles, if the triangle
/// is well formed.
fn ll_point(rng: &mut ChaCha8Rng, l1: Vec2, l2: Vec2, l13: f64, l23: f64, heading: f64) -> Option<Vec2> {
    let d = (l2 - l1).norm();
    if d < (l13 - l23).abs() + 0.1 || d > l13 + l23 - 0.1 {
        return None;
    }
    let u = (l2 - l1) / d;
    let along = (d * d + l13 * l13 - l23 * l23) / (2.0 * d);
    let h = (l13 * l13 - along * along).max(0.0).sqrt();
    let base = l1 + u * along;
    let n = Vec2::new(-u.y, u.x);
    let cands = [base + n * h, base - n * h];
    let fwd = e(heading);
    let rear: Vec<Vec2> = cands.into_iter().filter(|p| (p - l1).dot(&fwd) < 0.0).collect();
    let p = match rear.len() {
        0 => return None,
        1 => rear[0],
        _ => rear[rng.random_range(0..2usize)],
    };
    // Sine of the angle at P between the legs: |det G| of the l-l law.
    let (a, b) = ((p - l1).normalize(), (p - l2).normalize());
    ((a.x * b.y - a.y * b.x).abs() >= 0.35).then_some(p)
}

/// Draws the followers of a generated fleet: their number once, then their slots (the whole set
/// again, [`FLEET_TRIES`] times at most, when one cannot be placed; so that large fleets are not
/// rarer than small ones).
fn draw_fleet(
    rng: &mut ChaCha8Rng,
    laws: FollowerLaws,
    bounds: &Bounds,
    leader: Vec2,
    heading: f64,
) -> Result<Fleet, Reject> {
    let n = rng.random_range(1..=6usize);
    let mut last = String::new();
    for _ in 0..FLEET_TRIES {
        match place_followers(rng, n, laws, bounds, leader, heading) {
            Ok(followers) => return Ok(Fleet { leader, heading, followers }),
            Err(why) => last = why,
        }
    }
    Err(last)
}

/// Places `n` followers one after the other, each within [`TRIES`] draws.
fn place_followers(
    rng: &mut ChaCha8Rng,
    n: usize,
    laws: FollowerLaws,
    bounds: &Bounds,
    leader: Vec2,
    heading: f64,
) -> Result<Vec<Follower>, Reject> {
    let mut followers: Vec<Follower> = Vec::with_capacity(n);
    let shift = BODY_OFFSET * e(heading);
    for k in 0..n {
        let lpsi: Vec<usize> =
            followers.iter().enumerate().filter(|(_, f)| matches!(f.slot, Slot::LPsi { .. })).map(|(i, _)| i).collect();
        let ll = laws == FollowerLaws::Mixed && !lpsi.is_empty() && rng.random_bool(P_LL);
        let mut placed = None;
        for _ in 0..TRIES {
            let (slot, point) = if ll {
                let j = lpsi[rng.random_range(0..lpsi.len())];
                let (l13_d, l23_d) = (r4(rng.random_range(1.0..=1.8)), r4(rng.random_range(1.0..=1.8)));
                match ll_point(rng, leader, followers[j].origin, l13_d, l23_d, heading) {
                    Some(p) => (Slot::Ll { leader2: j, l13_d, l23_d }, r4v(p)),
                    None => continue,
                }
            } else {
                let l_d = r4(rng.random_range(1.0..=1.8));
                let mag: f64 = rng.random_range(PI / 2.0..=PI);
                let psi_d = r4(if rng.random_bool(0.5) { mag } else { -mag });
                (Slot::LPsi { l_d, psi_d }, r4v(leader + l_d * e(heading + psi_d)))
            };
            let origin = r4v(point - shift);
            let others = followers.iter().flat_map(|f| [f.point, f.origin]).chain([leader]);
            if !spaced(point, others.clone()) || !spaced(origin, others) || !start_in_bounds(bounds, origin) {
                continue;
            }
            placed = Some(Follower { slot, point, origin });
            break;
        }
        match placed {
            Some(f) => followers.push(f),
            None => return Err(format!("no slot for follower {k} of {n} in {TRIES} tries")),
        }
    }
    Ok(followers)
}

/// A number for the TOML text: rounded to 0.1 mm, always with a decimal point (`{:?}` of an
/// f64 keeps the `.0` of whole numbers).
fn fmt_f(x: f64) -> String {
    format!("{:?}", r4(x))
}

fn fmt_point(p: Vec2) -> String {
    format!("[{}, {}]", fmt_f(p.x), fmt_f(p.y))
}

fn obstacles_toml(out: &mut String, obstacles: &[Obstacle]) {
    for o in obstacles {
        out.push_str("\n[[map.obstacles]]\n");
        match o {
            Obstacle::Circle { center, radius } => {
                let _ = writeln!(out, "circle = {{ center = {}, radius = {} }}", fmt_point(*center), fmt_f(*radius));
            }
            Obstacle::Polygon { vertices } => {
                let vs: Vec<String> = vertices.iter().map(|v| fmt_point(*v)).collect();
                let _ = writeln!(out, "polygon = [{}]", vs.join(", "));
            }
        }
    }
}

impl Generator {
    /// A generator for sweep seed `seed`; with `base`, around the base's fleet.
    pub fn new(seed: u64, options: GeneratorOptions, base: Option<Base>) -> Self {
        Self { seed, options, base }
    }

    /// The sweep seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The base configuration, if any.
    pub fn base(&self) -> Option<&Base> {
        self.base.as_ref()
    }

    /// The name of scenario `index`.
    pub fn name(&self, index: u64) -> String {
        format!("sweep-{}-{}", self.seed, index)
    }

    /// Scenario `index`: the first attempt whose draws meet every constraint.
    pub fn generate(&self, index: u64) -> Result<Scenario, GenerateError> {
        let name = self.name(index);
        let mut last = String::new();
        for attempt in 0..ATTEMPTS {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
            rng.set_stream(index.wrapping_mul(256).wrapping_add(attempt));
            match self.attempt(&mut rng, &name, index, attempt)? {
                Ok(s) => return Ok(s),
                Err(why) => last = why,
            }
        }
        Err(GenerateError::Exhausted { name, attempts: ATTEMPTS, last })
    }

    /// One attempt: `Err` for a generator bug, `Ok(Err(why))` for draws to drop.
    fn attempt(
        &self,
        rng: &mut ChaCha8Rng,
        name: &str,
        index: u64,
        attempt: u64,
    ) -> Result<Result<Scenario, Reject>, GenerateError> {
        // Map and fleet.
        let (bounds, leader, base_starts) = match &self.base {
            Some(b) => {
                let cfg = &b.config;
                let li = cfg.first_leader().expect("validation requires a leader");
                // Base::from_parts checked that every robot has a start.
                let start = |i: usize| cfg.robots[i].start.unwrap_or_default().origin();
                let starts: Vec<Disc> = (0..cfg.robots.len())
                    .map(|i| Disc { center: start(i), radius: cfg.robots[i].params.robot.radius })
                    .collect();
                (cfg.map.bounds, start(li), Some(starts))
            }
            None => {
                let w = r4(rng.random_range(25.0..=35.0));
                let h = r4(rng.random_range(14.0..=20.0));
                let bounds = Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(w, h) };
                let leader = r4v(Vec2::new(rng.random_range(3.0..=4.0), rng.random_range(0.35 * h..=0.65 * h)));
                (bounds, leader, None)
            }
        };
        let n_goals = rng.random_range(1..=3usize);
        let goals = draw_goals(rng, &bounds, leader, n_goals);
        let (fleet, starts) = match base_starts {
            Some(starts) => (None, starts),
            None => {
                let to_goal = goals[0] - leader;
                let heading = r4(to_goal.y.atan2(to_goal.x).clamp(-0.6, 0.6));
                let fleet = match draw_fleet(rng, self.options.followers, &bounds, leader, heading) {
                    Ok(f) => f,
                    Err(why) => return Ok(Err(why)),
                };
                let starts = std::iter::once(leader)
                    .chain(fleet.followers.iter().map(|f| f.origin))
                    .map(|c| Disc { center: c, radius: BODY_RADIUS })
                    .collect();
                (Some(fleet), starts)
            }
        };
        let plan = rng.random_bool(P_PLAN);
        let noise = draw_noise(rng, self.options.noise);
        // TOML integers are i64: keep the seed short.
        let sim_seed = u64::from(rng.random::<u32>());
        let (obstacles, on_line, overlapping) = match draw_obstacles(rng, &bounds, leader, &goals, &starts) {
            Ok(o) => o,
            Err(why) => return Ok(Err(why)),
        };
        let world = World { bounds, goals, obstacles, on_line, overlapping };
        let mission_length_m = polyline_length(leader, &world.goals);
        let time_limit_s = ((60.0 + 12.0 * mission_length_m) / 10.0).ceil() * 10.0;
        let info = ScenarioInfo {
            followers: match &fleet {
                Some(f) => f.followers.len(),
                None => self
                    .base
                    .as_ref()
                    .map_or(0, |b| b.config.robots.iter().filter(|r| r.role == Role::Follower).count()),
            },
            ll_followers: match &fleet {
                Some(f) => f.followers.iter().filter(|f| matches!(f.slot, Slot::Ll { .. })).count(),
                None => self.base.as_ref().map_or(0, |b| {
                    b.config.robots.iter().filter(|r| r.formation.is_some_and(|f| f.leaders[1].is_some())).count()
                }),
            },
            obstacles: world.obstacles.len(),
            obstacles_on_line: world.on_line,
            obstacles_overlapping: world.overlapping,
            goals: world.goals.len(),
            plan,
            noise,
            mission_length_m: r4(mission_length_m),
            time_limit_s,
        };
        let text = self.toml(name, index, attempt, fleet.as_ref(), &world, &info, sim_seed);
        let config = formation_config::load_str(&text, &format!("{name}.toml"), None).map_err(|error| {
            GenerateError::Invalid { name: name.to_string(), error: Box::new(error), toml: text.clone() }
        })?;
        // Every leader must have a way through every goal, planned or not.
        let mut planned = config.clone();
        planned.mission.plan = true;
        for r in planned.robots.iter().filter(|r| r.role == Role::Leader) {
            if let Err(e) = planning::mission_subgoals(&planned, r) {
                return Ok(Err(format!("no path for leader `{}`: {e}", r.id)));
            }
        }
        Ok(Ok(Scenario { name: name.to_string(), seed: self.seed, index, attempt, toml: text, config, info }))
    }

    /// The scenario's TOML text.
    #[allow(clippy::too_many_arguments)]
    fn toml(
        &self,
        name: &str,
        index: u64,
        attempt: u64,
        fleet: Option<&Fleet>,
        world: &World,
        info: &ScenarioInfo,
        sim_seed: u64,
    ) -> String {
        let mut s = String::with_capacity(4096);
        let _ = writeln!(
            s,
            "# formationd sweep: seed {}, scenario {index} (attempt {attempt}); re-run with\n# `formationd simulate --scenario {name}.toml`.",
            self.seed
        );
        let _ = writeln!(
            s,
            "# {} followers ({} l-l), {} obstacles ({} on the leader's line, {} overlapping), {} goals, plan {}, noise {}.",
            info.followers,
            info.ll_followers,
            info.obstacles,
            info.obstacles_on_line,
            info.obstacles_overlapping,
            info.goals,
            info.plan,
            if info.noise.is_some() { "on" } else { "off" }
        );
        match (&self.base, fleet) {
            (Some(b), _) => {
                let _ = writeln!(s, "# Fleet, body and control from {}.\n", b.source);
                s.push_str(&b.prefix);
            }
            (None, Some(f)) => {
                let _ = writeln!(s, "\n[fleet]\nname = \"{name}\"\n");
                let _ = writeln!(
                    s,
                    "[body]\nradius = {}\ntrack_width = 0.30\nwheel_radius = 0.05\nmax_wheel_speed = 14.0\nmax_wheel_accel = 30.0\noffset = {}\n",
                    fmt_f(BODY_RADIUS),
                    fmt_f(BODY_OFFSET)
                );
                let _ = writeln!(s, "[control]\nrate_hz = {}\nautomaton = \"sliding\"", fmt_f(RATE_HZ));
                let th = fmt_f(f.heading);
                let _ = writeln!(
                    s,
                    "\n[[robots]]\nid = \"leader\"\nrole = \"leader\"\nstart = [{}, {}, {th}]",
                    fmt_f(f.leader.x),
                    fmt_f(f.leader.y)
                );
                for (k, fo) in f.followers.iter().enumerate() {
                    let _ = writeln!(s, "\n[[robots]]\nid = \"f{k}\"\nrole = \"follower\"");
                    match fo.slot {
                        Slot::LPsi { l_d, psi_d } => {
                            let _ = writeln!(
                                s,
                                "leaders = [\"leader\"]\nslot = {{ l_d = {}, psi_d = {} }}",
                                fmt_f(l_d),
                                fmt_f(psi_d)
                            );
                        }
                        Slot::Ll { leader2, l13_d, l23_d } => {
                            let _ = writeln!(
                                s,
                                "leaders = [\"leader\", \"f{leader2}\"]\nslot = {{ l13_d = {}, l23_d = {} }}",
                                fmt_f(l13_d),
                                fmt_f(l23_d)
                            );
                        }
                    }
                    let _ = writeln!(s, "start = [{}, {}, {th}]", fmt_f(fo.origin.x), fmt_f(fo.origin.y));
                }
            }
            (None, None) => unreachable!("a generated fleet without a base"),
        }
        let b = world.bounds;
        let _ = writeln!(s, "\n[map.bounds]\nmin = {}\nmax = {}", fmt_point(b.min), fmt_point(b.max));
        obstacles_toml(&mut s, &world.obstacles);
        let goals: Vec<String> = world.goals.iter().map(|g| fmt_point(*g)).collect();
        let _ = writeln!(s, "\n[mission]\ngoals = [{}]\nplan = {}", goals.join(", "), info.plan);
        let _ = writeln!(s, "\n[sim]\nseed = {sim_seed}");
        if let Some(step) = self.base.as_ref().and_then(|b| b.sim_step) {
            let _ = writeln!(s, "step = {step:?}");
        }
        if let Some(n) = info.noise {
            let _ = writeln!(
                s,
                "pose_noise = {}\nheading_noise = {}\nstate_delay = {}\ndrop_probability = {}",
                fmt_f(n.pose_noise),
                fmt_f(n.heading_noise),
                fmt_f(n.state_delay),
                fmt_f(n.drop_probability)
            );
        }
        let _ = writeln!(s, "\n[scenario]\nname = \"{name}\"\ntime_limit = {}", fmt_f(info.time_limit_s));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_config::geometry::MapGeometry;
    use formation_control::automaton::FormationSpec;

    fn generator(seed: u64, options: GeneratorOptions) -> Generator {
        Generator::new(seed, options, None)
    }

    /// Checks the stated margins on a validated scenario, independently of the generator's own
    /// geometry (parry's distances).
    fn check_margins(cfg: &Config) {
        let geometry = MapGeometry::new(&cfg.map);
        let b = cfg.map.bounds;
        for (i, r) in cfg.robots.iter().enumerate() {
            let o = r.start.expect("generated robots have a start").origin();
            let rad = r.params.robot.radius;
            let c = geometry.clearance(o);
            assert!(
                c >= rad + START_OBSTACLE_MARGIN - 1e-3,
                "{}: {} clear of obstacles by {c}",
                cfg.scenario.name,
                r.id
            );
            let d = b.inner_distance(o);
            assert!(d >= rad + START_BOUNDS_MARGIN - 1e-3, "{}: {} inside bounds by {d}", cfg.scenario.name, r.id);
            for (j, q) in cfg.robots.iter().enumerate().skip(i + 1) {
                let d = (q.start.expect("generated robots have a start").origin() - o).norm();
                assert!(
                    d >= 2.0 * BODY_RADIUS + SLOT_SPACING_MARGIN - 1e-3,
                    "{}: starts {i} and {j} {d} apart",
                    cfg.scenario.name
                );
            }
        }
        for g in &cfg.mission.goals {
            assert!(geometry.clearance(*g) >= GOAL_OBSTACLE_CLEARANCE - 1e-3, "{}: goal {g:?}", cfg.scenario.name);
            assert!(b.inner_distance(*g) >= GOAL_BOUNDS_CLEARANCE - 1e-9, "{}: goal {g:?}", cfg.scenario.name);
        }
    }

    #[test]
    fn deterministic_per_seed_and_index() {
        let g = generator(7, GeneratorOptions::default());
        let a = g.generate(13).unwrap();
        let b = g.generate(13).unwrap();
        assert_eq!(a.toml, b.toml);
        assert_eq!(a.name, "sweep-7-13");
        // Alone or in another generator: the same.
        let c = generator(7, GeneratorOptions::default()).generate(13).unwrap();
        assert_eq!(a.toml, c.toml);
        assert_ne!(a.toml, g.generate(14).unwrap().toml);
        assert_ne!(a.toml, generator(8, GeneratorOptions::default()).generate(13).unwrap().toml);
        // The text alone reproduces the configuration.
        let again = formation_config::load_str(&a.toml, "again.toml", None).unwrap();
        assert_eq!(again.robots, a.config.robots);
        assert_eq!(again.map, a.config.map);
    }

    #[test]
    fn two_hundred_scenarios_meet_the_distribution_and_margins() {
        let g = generator(1, GeneratorOptions::default());
        let n = 200;
        let (mut plan, mut noise, mut ll, mut on_line, mut overlapping) = (0, 0, 0, 0, 0);
        for i in 0..n {
            let s = g.generate(i).unwrap();
            let cfg = &s.config;
            let followers = cfg.robots.iter().filter(|r| r.role == Role::Follower).count();
            assert!((1..=6).contains(&followers), "{followers}");
            assert_eq!(followers, s.info.followers);
            assert!((2..=10).contains(&cfg.map.obstacles.len()));
            assert!((1..=3).contains(&cfg.mission.goals.len()));
            let size = cfg.map.bounds.size();
            assert!((25.0..=35.0).contains(&size.x) && (14.0..=20.0).contains(&size.y), "{size:?}");
            assert_eq!(cfg.control.rate_hz, 20.0);
            assert_eq!(cfg.scenario.name, s.name);
            for r in &cfg.robots {
                match r.formation.map(|f| f.spec) {
                    Some(FormationSpec::LPsi(slot)) => {
                        assert!((1.0..=1.8).contains(&slot.l_d));
                        assert!(slot.psi_d.abs() >= PI / 2.0 - 1e-3, "{}", slot.psi_d);
                    }
                    Some(FormationSpec::Ll(slot)) => {
                        assert!((1.0..=1.8).contains(&slot.l13_d) && (1.0..=1.8).contains(&slot.l23_d));
                        ll += 1;
                    }
                    None => {}
                }
            }
            check_margins(cfg);
            plan += usize::from(cfg.mission.plan);
            noise += usize::from(cfg.sim.pose_noise > 0.0 || cfg.sim.drop_probability > 0.0);
            assert!(cfg.sim.pose_noise <= 0.02 && cfg.sim.heading_noise <= 0.01);
            assert!(cfg.sim.state_delay <= 0.05 && cfg.sim.drop_probability <= 0.1);
            on_line += s.info.obstacles_on_line;
            overlapping += s.info.obstacles_overlapping;
        }
        assert!((120..=160).contains(&plan), "plan in {plan} of {n}");
        assert!((60..=100).contains(&noise), "noise in {noise} of {n}");
        assert!(ll > 20, "{ll} l-l followers");
        assert!(on_line > 50 && overlapping > 20, "{on_line} on the line, {overlapping} overlapping");
    }

    #[test]
    fn options_restrict_laws_and_noise() {
        let g = generator(3, GeneratorOptions { followers: FollowerLaws::Lpsi, noise: NoiseMode::Off });
        for i in 0..30 {
            let cfg = g.generate(i).unwrap().config;
            assert!(cfg.robots.iter().all(|r| r.formation.is_none_or(|f| f.leaders[1].is_none())));
            assert_eq!((cfg.sim.pose_noise, cfg.sim.state_delay, cfg.sim.drop_probability), (0.0, 0.0, 0.0));
        }
        let g = generator(3, GeneratorOptions { followers: FollowerLaws::Mixed, noise: NoiseMode::On });
        for i in 0..30 {
            assert!(g.generate(i).unwrap().info.noise.is_some());
        }
    }

    #[test]
    fn base_keeps_the_fleet() {
        let text = include_str!("../../../config/scenarios/fig2.toml");
        let base = Base::from_str(text, "fig2.toml", None).unwrap();
        let fleet = base.config.clone();
        let g = Generator::new(5, GeneratorOptions::default(), Some(base));
        for i in 0..20 {
            let s = g.generate(i).unwrap();
            let cfg = &s.config;
            assert_eq!(cfg.robots, fleet.robots, "{}", s.name);
            assert_eq!(cfg.control, fleet.control);
            assert_eq!(cfg.fleet_name, fleet.fleet_name);
            assert_eq!(cfg.map.bounds, fleet.map.bounds);
            assert_ne!(cfg.map.obstacles, fleet.map.obstacles);
            assert!((2..=10).contains(&cfg.map.obstacles.len()));
            assert!((1..=3).contains(&cfg.mission.goals.len()));
            check_margins(cfg);
        }
    }
}
