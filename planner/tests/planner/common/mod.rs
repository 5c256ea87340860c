//! Shared helpers of the planner's integration tests: random maps (proptest strategies) and an
//! independent oracle (parry2d through `MapGeometry`, and a fine grid search).

#![allow(dead_code)]

use formation_config::geometry::MapGeometry;
use formation_config::map::{Bounds, Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::Plan;
use proptest::prelude::*;
use std::collections::VecDeque;
use std::f64::consts::TAU;

/// Tolerance of the oracle comparisons, m.
pub const EPS: f64 = 1e-6;

/// Axis-aligned rectangle as a polygon.
pub fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Obstacle {
    Obstacle::Polygon { vertices: vec![Vec2::new(x0, y0), Vec2::new(x1, y0), Vec2::new(x1, y1), Vec2::new(x0, y1)] }
}

/// The convex polygon of `sides` vertices on the circle of `radius` round `centre`, the first
/// at angle `phase`.
pub fn regular_polygon(centre: Vec2, radius: f64, sides: usize, phase: f64) -> Obstacle {
    let vertices = (0..sides)
        .map(|j| {
            let a = phase + TAU * j as f64 / sides as f64;
            centre + Vec2::new(a.cos(), a.sin()) * radius
        })
        .collect();
    Obstacle::Polygon { vertices }
}

/// `n` obstacles from `rng`, alternately discs and regular polygons of 3 to `max_sides`
/// vertices, of radius in `radius`, centred at `x` within `x_range(r)` and `y` within `[r, h -
/// r]`.
pub fn discs_and_polygons(
    rng: &mut impl rand::Rng,
    n: usize,
    radius: std::ops::Range<f64>,
    x_range: impl Fn(f64) -> std::ops::Range<f64>,
    h: f64,
    max_sides: usize,
) -> Vec<Obstacle> {
    (0..n)
        .map(|i| {
            let r = rng.random_range(radius.clone());
            let c = Vec2::new(rng.random_range(x_range(r)), rng.random_range(r..h - r));
            if i % 2 == 0 {
                return Obstacle::Circle { center: c, radius: r };
            }
            let sides = rng.random_range(3..=max_sides);
            regular_polygon(c, r, sides, rng.random_range(0.0..TAU))
        })
        .collect()
}

/// A map of bounds `[0, w] x [0, h]`.
pub fn map(w: f64, h: f64, obstacles: Vec<Obstacle>) -> Map {
    Map { bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(w, h) }, obstacles }
}

/// One random obstacle inside `[0, w] x [0, h]`: a disc, a star-shaped (possibly concave)
/// polygon in either orientation, or a wall-like rectangle.
pub fn obstacle(w: f64, h: f64) -> impl Strategy<Value = Obstacle> {
    let disc = (0.3f64..3.0, 0.0f64..1.0, 0.0f64..1.0).prop_map(move |(r, fx, fy)| Obstacle::Circle {
        center: Vec2::new(r + fx * (w - 2.0 * r), r + fy * (h - 2.0 * r)),
        radius: r,
    });
    let star =
        (0.5f64..3.5, 0.0f64..1.0, 0.0f64..1.0, 0.0..TAU, prop::collection::vec(0.35f64..1.0, 3..9), any::<bool>())
            .prop_map(move |(r, fx, fy, phase, radii, cw)| {
                let c = Vec2::new(r + fx * (w - 2.0 * r), r + fy * (h - 2.0 * r));
                let k = radii.len();
                let mut vertices: Vec<Vec2> = radii
                    .iter()
                    .enumerate()
                    .map(|(j, f)| {
                        let a = phase + TAU * j as f64 / k as f64;
                        c + Vec2::new(a.cos(), a.sin()) * (r * f)
                    })
                    .collect();
                if cw {
                    vertices.reverse();
                }
                Obstacle::Polygon { vertices }
            });
    let wall = (0.2f64..12.0, 0.2f64..12.0, 0.0f64..1.0, 0.0f64..1.0).prop_map(move |(sx, sy, fx, fy)| {
        let (sx, sy) = (sx.min(w - 0.2), sy.min(h - 0.2));
        let (x0, y0) = (fx * (w - sx), fy * (h - sy));
        rect(x0, y0, x0 + sx, y0 + sy)
    });
    prop_oneof![disc, star, wall]
}

/// A random map: bounds of 15 m to 50 m a side, up to `max_obstacles` obstacles (which may
/// overlap each other and touch the bounds); a third of them are walls.
pub fn random_map(max_obstacles: usize) -> impl Strategy<Value = Map> {
    (15.0f64..50.0, 15.0f64..50.0).prop_flat_map(move |(w, h)| {
        prop::collection::vec(obstacle(w, h), 0..=max_obstacles).prop_map(move |obs| map(w, h, obs))
    })
}

/// A point of the bounds from two fractions.
pub fn point_in(map: &Map, fx: f64, fy: f64) -> Vec2 {
    let b = &map.bounds;
    Vec2::new(b.min.x + fx * (b.max.x - b.min.x), b.min.y + fy * (b.max.y - b.min.y))
}

/// The first point near `p` (on rings of 0.5 m steps, up to 10 m) with an oracle clearance of
/// `clearance` plus 5 cm, or `p` itself when there is none.
pub fn free_near(map: &Map, p: Vec2, clearance: f64) -> Vec2 {
    let geo = MapGeometry::new(map);
    for ring in 0..=20 {
        let r = ring as f64 * 0.5;
        let n = (ring * 8).max(1);
        for k in 0..n {
            let a = TAU * k as f64 / n as f64;
            let q = p + Vec2::new(a.cos(), a.sin()) * r;
            if map.bounds.contains(q) && point_clearance(&geo, map, q) >= clearance + 0.05 {
                return q;
            }
        }
    }
    p
}

/// Oracle clearance of a point (parry2d, and the bounds' sides).
pub fn point_clearance(geo: &MapGeometry, map: &Map, p: Vec2) -> f64 {
    geo.clearance(p).min(map.bounds.inner_distance(p))
}

/// Oracle clearance of a segment (parry2d, and the bounds' sides).
pub fn segment_clearance(geo: &MapGeometry, map: &Map, a: Vec2, b: Vec2) -> f64 {
    geo.segment_clearance(a, b).min(map.bounds.inner_distance(a)).min(map.bounds.inner_distance(b))
}

/// Checks a plan against the oracle: sub-goals in the bounds and ending at the goal, every
/// segment of the sub-goal polyline and of the raw path clear at `clearance`, and the reported
/// length and minimum clearance right.
pub fn check_plan(map: &Map, plan: &Plan, start: Vec2, goal: Vec2, clearance: f64) -> Result<(), String> {
    let geo = MapGeometry::new(map);
    if plan.subgoals.last() != Some(&goal) {
        return Err(format!("sub-goals do not end at the goal: {:?}", plan.subgoals));
    }
    for s in &plan.subgoals {
        if !map.bounds.contains(*s) || map.bounds.inner_distance(*s) < clearance - EPS {
            return Err(format!("sub-goal {s:?} is outside the bounds (or too close to a side)"));
        }
    }
    let mut prev = start;
    let mut length = 0.0;
    let mut min_c = f64::INFINITY;
    for &s in &plan.subgoals {
        let c = segment_clearance(&geo, map, prev, s);
        if c < clearance - EPS {
            return Err(format!("sub-goal segment {prev:?} -> {s:?} has clearance {c} < {clearance}"));
        }
        length += (s - prev).norm();
        min_c = min_c.min(c);
        prev = s;
    }
    // Coordinates of a planet-sized map carry rounding far above EPS: allow 64 ulps of its size.
    let tol = EPS.max(64.0 * f64::EPSILON * (map.bounds.max - map.bounds.min).norm());
    if (length - plan.length_m).abs() > tol {
        return Err(format!("length {} reported, {length} measured", plan.length_m));
    }
    if (min_c - plan.min_clearance_m).abs() > tol {
        return Err(format!("min clearance {} reported, {min_c} measured", plan.min_clearance_m));
    }
    if plan.path.first() != Some(&start) || plan.path.last() != Some(&goal) {
        return Err("raw path does not run from start to goal".into());
    }
    for w in plan.path.windows(2) {
        let c = segment_clearance(&geo, map, w[0], w[1]);
        if c < clearance - EPS {
            return Err(format!("raw path segment {:?} -> {:?} has clearance {c} < {clearance}", w[0], w[1]));
        }
    }
    if plan.length_m < (goal - start).norm() - EPS {
        return Err("shorter than the straight line".into());
    }
    Ok(())
}

/// A 4-connected grid search over cells of `cell` metres whose centres keep `clearance` (oracle
/// distances): true when the cells of `start` and `goal` are connected. Each step between
/// adjacent free centres keeps at least `clearance - cell / 2`.
pub fn grid_connected(map: &Map, start: Vec2, goal: Vec2, clearance: f64, cell: f64) -> bool {
    let geo = MapGeometry::new(map);
    let size = map.bounds.size();
    let (nx, ny) = ((size.x / cell) as usize, (size.y / cell) as usize);
    let centre = |i: usize, j: usize| map.bounds.min + Vec2::new((i as f64 + 0.5) * cell, (j as f64 + 0.5) * cell);
    let index = |p: Vec2| {
        let d = (p - map.bounds.min) / cell;
        ((d.x as usize).min(nx - 1), (d.y as usize).min(ny - 1))
    };
    let mut free = vec![false; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            free[j * nx + i] = point_clearance(&geo, map, centre(i, j)) >= clearance;
        }
    }
    let (s, g) = (index(start), index(goal));
    let clear_to = |p: Vec2, (i, j): (usize, usize)| {
        free[j * nx + i] && segment_clearance(&geo, map, p, centre(i, j)) >= clearance
    };
    if !clear_to(start, s) || !clear_to(goal, g) {
        return false;
    }
    let mut seen = vec![false; nx * ny];
    let mut queue = VecDeque::from([s]);
    seen[s.1 * nx + s.0] = true;
    while let Some((i, j)) = queue.pop_front() {
        if (i, j) == g {
            return true;
        }
        let mut next = Vec::with_capacity(4);
        if i > 0 {
            next.push((i - 1, j));
        }
        if i + 1 < nx {
            next.push((i + 1, j));
        }
        if j > 0 {
            next.push((i, j - 1));
        }
        if j + 1 < ny {
            next.push((i, j + 1));
        }
        for (a, b) in next {
            let k = b * nx + a;
            if free[k] && !seen[k] {
                seen[k] = true;
                queue.push_back((a, b));
            }
        }
    }
    false
}
