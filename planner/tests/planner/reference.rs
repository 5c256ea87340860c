//! The exact shortest path that keeps a clearance, as the reference for the planner's path
//! lengths: a visibility graph over the obstacles inflated by the clearance.
//!
//! The free space is the bounds shrunk by the clearance `c` minus every obstacle grown by `c`: a
//! disc of radius `r` becomes one of `r + c`, a polygon becomes its edges offset by `c` joined by
//! arcs of radius `c` around its vertices. A shortest path is made of straight pieces tangent to
//! these circles (or ending at the start and goal) and arcs along them. The graph holds every
//! such tangent that keeps the clearance (checked by parry2d through `MapGeometry`, independently
//! of the planner) and the arcs between consecutive tangent points of each circle that keep it
//! too (checked at points 1 cm apart); Dijkstra's algorithm gives the length. Every edge is a
//! feasible curve, so the result is the length of a feasible path, and it is the shortest one.

use crate::common::*;
use formation_config::geometry::MapGeometry;
use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::{Roadmap, RoadmapConfig};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::f64::consts::{PI, TAU};

/// Slack of the clearance checks on curves that touch the inflated obstacles exactly, m.
const TOUCH: f64 = 1e-7;

/// Spacing of the checked points along an arc, m.
const ARC_STEP: f64 = 0.01;

/// A circle the shortest path may wrap around.
#[derive(Debug, Clone, Copy)]
struct Circle {
    center: Vec2,
    radius: f64,
}

/// A point of the graph: the start, the goal, or a tangent point on circle `on`.
#[derive(Debug, Clone, Copy)]
struct Node {
    p: Vec2,
    on: Option<usize>,
}

/// The circles of the obstacles grown by `c`.
fn circles(map: &Map, c: f64) -> Vec<Circle> {
    let mut out = Vec::new();
    for o in &map.obstacles {
        match o {
            Obstacle::Circle { center, radius } => out.push(Circle { center: *center, radius: radius + c }),
            Obstacle::Polygon { vertices } => {
                out.extend(vertices.iter().map(|v| Circle { center: *v, radius: c }));
            }
        }
    }
    out
}

/// The unit normals `n` of the lines tangent to both circles with `n . x = n . c1 + r1 = n . c2
/// + s r2` (`s = 1`: both circles on the same side, `s = -1`: crossing between them).
fn bitangent_normals(a: &Circle, b: &Circle, s: f64) -> Vec<Vec2> {
    let d = b.center - a.center;
    let len = d.norm();
    if len <= 0.0 {
        return Vec::new();
    }
    let v = d / len;
    let cos = (a.radius - s * b.radius) / len;
    if cos.abs() > 1.0 {
        return Vec::new();
    }
    let sin = (1.0 - cos * cos).sqrt();
    let perp = Vec2::new(-v.y, v.x);
    vec![v * cos + perp * sin, v * cos - perp * sin]
}

/// The tangent points on `circle` of the lines through `p` (none when `p` is inside it).
fn tangent_points(p: Vec2, circle: &Circle) -> Vec<Vec2> {
    let point = Circle { center: p, radius: 0.0 };
    bitangent_normals(&point, circle, 1.0).into_iter().map(|n| circle.center + n * circle.radius).collect()
}

/// The clearance checks of the reference: parry2d through one `MapGeometry` per obstacle, asked
/// only for the obstacles whose box grown by the clearance overlaps the query's box (a bucket
/// grid finds them), so that maps of a thousand obstacles stay affordable. Exact: an obstacle
/// whose grown box misses the query's box is farther than the clearance from it.
struct Oracle {
    bounds: formation_config::map::Bounds,
    c: f64,
    /// One geometry per obstacle, with its box grown by `c`.
    parts: Vec<(MapGeometry, Vec2, Vec2)>,
    /// Bucket grid of the parts' boxes: `cells[iy * nx + ix]`.
    cells: Vec<Vec<usize>>,
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// The number of the last query, and per part the query that last looked at it (each part
    /// once per query).
    stamp: std::cell::RefCell<(u64, Vec<u64>)>,
}

impl Oracle {
    fn new(map: &Map, c: f64) -> Self {
        let grow = Vec2::repeat(c + 1e-6);
        let parts: Vec<(MapGeometry, Vec2, Vec2)> = map
            .obstacles
            .iter()
            .map(|o| {
                let (lo, hi) = o.aabb();
                let single = Map { bounds: map.bounds, obstacles: vec![o.clone()] };
                (MapGeometry::new(&single), lo - grow, hi + grow)
            })
            .collect();
        let size = map.bounds.size();
        let cell = (size.x * size.y / parts.len().max(1) as f64).sqrt().max(1e-3);
        let nx = ((size.x / cell).ceil() as usize).clamp(1, 512);
        let ny = ((size.y / cell).ceil() as usize).clamp(1, 512);
        let mut oracle = Oracle {
            bounds: map.bounds,
            c,
            parts: Vec::new(),
            cells: vec![Vec::new(); nx * ny],
            origin: map.bounds.min,
            cell: (size.x / nx as f64).max(size.y / ny as f64),
            nx,
            ny,
            stamp: std::cell::RefCell::new((0, vec![0; parts.len()])),
        };
        for (k, (_, lo, hi)) in parts.iter().enumerate() {
            let (x0, x1, y0, y1) = oracle.range(*lo, *hi);
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    oracle.cells[iy * nx + ix].push(k);
                }
            }
        }
        oracle.parts = parts;
        oracle
    }

    /// The cells that the box `[lo, hi]` overlaps (clamped into the grid).
    fn range(&self, lo: Vec2, hi: Vec2) -> (usize, usize, usize, usize) {
        let i = |v: f64, o: f64, n: usize| (((v - o) / self.cell).floor().max(0.0) as usize).min(n - 1);
        (
            i(lo.x, self.origin.x, self.nx),
            i(hi.x, self.origin.x, self.nx),
            i(lo.y, self.origin.y, self.ny),
            i(hi.y, self.origin.y, self.ny),
        )
    }

    /// True when `test` holds for every part whose grown box overlaps `[lo, hi]`.
    fn all_near(&self, lo: Vec2, hi: Vec2, mut test: impl FnMut(&MapGeometry) -> bool) -> bool {
        let mut guard = self.stamp.borrow_mut();
        let (query, seen) = &mut *guard;
        *query += 1;
        let (x0, x1, y0, y1) = self.range(lo, hi);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &k in &self.cells[iy * self.nx + ix] {
                    if seen[k] == *query {
                        continue;
                    }
                    seen[k] = *query;
                    let (geo, plo, phi) = &self.parts[k];
                    let overlaps = plo.x <= hi.x && phi.x >= lo.x && plo.y <= hi.y && phi.y >= lo.y;
                    if overlaps && !test(geo) {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// True when the point keeps the clearance (up to [`TOUCH`]).
    fn point_clear(&self, p: Vec2) -> bool {
        self.bounds.inner_distance(p) >= self.c - TOUCH && self.all_near(p, p, |g| g.clearance(p) >= self.c - TOUCH)
    }

    /// True when the segment keeps the clearance (up to [`TOUCH`]).
    fn segment_clear(&self, a: Vec2, b: Vec2) -> bool {
        let side = self.bounds.inner_distance(a).min(self.bounds.inner_distance(b));
        side >= self.c - TOUCH && self.all_near(a.inf(&b), a.sup(&b), |g| g.segment_clearance(a, b) >= self.c - TOUCH)
    }
}

/// The length of the shortest path from `start` to `goal` that keeps `c` from every obstacle
/// and side of `map`, or None when there is none.
pub fn shortest_length(map: &Map, c: f64, start: Vec2, goal: Vec2) -> Option<f64> {
    shortest_length_within(map, c, start, goal, f64::INFINITY)
}

/// [`shortest_length`] when a feasible path of length `bound` is known: the circles and tangents
/// that only a longer path could use are left out (a path through `x` is at least `|start - x| +
/// |x - goal|` long), which keeps large maps affordable and the result exact.
pub fn shortest_length_within(map: &Map, c: f64, start: Vec2, goal: Vec2, bound: f64) -> Option<f64> {
    let oracle = Oracle::new(map, c);
    if !oracle.point_clear(start) || !oracle.point_clear(goal) {
        return None;
    }
    if oracle.segment_clear(start, goal) {
        return Some((goal - start).norm());
    }
    let bound = bound * (1.0 + 1e-9) + 1e-9;
    let circles: Vec<Circle> = circles(map, c)
        .into_iter()
        .filter(|k| (k.center - start).norm() + (goal - k.center).norm() - 2.0 * k.radius <= bound)
        .collect();
    let mut nodes = vec![Node { p: start, on: None }, Node { p: goal, on: None }];
    let mut edges: Vec<(usize, usize, f64)> = Vec::new();
    let mut add_segment = |nodes: &mut Vec<Node>, a: Node, b: Node, a_id: Option<usize>| {
        // A path along a-b (either way) is at least this long.
        let along = |x: Vec2, y: Vec2| (x - start).norm() + (y - x).norm() + (goal - y).norm();
        if along(a.p, b.p).min(along(b.p, a.p)) > bound || !oracle.segment_clear(a.p, b.p) {
            return;
        }
        let ia = a_id.unwrap_or_else(|| {
            nodes.push(a);
            nodes.len() - 1
        });
        nodes.push(b);
        let ib = nodes.len() - 1;
        edges.push((ia, ib, (b.p - a.p).norm()));
    };
    // Start and goal to every circle.
    for (k, circle) in circles.iter().enumerate() {
        for (id, p) in [(0, start), (1, goal)] {
            for t in tangent_points(p, circle) {
                add_segment(&mut nodes, Node { p, on: None }, Node { p: t, on: Some(k) }, Some(id));
            }
        }
    }
    // Every pair of circles.
    for i in 0..circles.len() {
        for j in i + 1..circles.len() {
            let (a, b) = (&circles[i], &circles[j]);
            for s in [1.0, -1.0] {
                for n in bitangent_normals(a, b, s) {
                    let (pa, pb) = (a.center + n * a.radius, b.center + n * (s * b.radius));
                    add_segment(&mut nodes, Node { p: pa, on: Some(i) }, Node { p: pb, on: Some(j) }, None);
                }
            }
        }
    }
    // Arcs between consecutive tangent points of each circle.
    let mut on_circle: Vec<Vec<(f64, usize)>> = vec![Vec::new(); circles.len()];
    for (id, node) in nodes.iter().enumerate() {
        if let Some(k) = node.on {
            let d = node.p - circles[k].center;
            on_circle[k].push((d.y.atan2(d.x), id));
        }
    }
    for (k, points) in on_circle.iter_mut().enumerate() {
        points.sort_by(|x, y| x.0.total_cmp(&y.0));
        let circle = circles[k];
        let n = points.len();
        for m in 0..n {
            let (a0, ia) = points[m];
            let (mut a1, ib) = points[(m + 1) % n];
            if m + 1 == n {
                a1 += TAU;
            }
            if n < 2 || a1 - a0 < 0.0 {
                continue;
            }
            if a1 == a0 {
                // Tangent points that coincide (several tangents touch the circle at one point,
                // as collinear edges of a maze's walls do): one node in effect.
                edges.push((ia, ib, 0.0));
                continue;
            }
            let sweep = a1 - a0;
            let steps = ((circle.radius * sweep / ARC_STEP).ceil() as usize).max(2);
            let free = (0..=steps).all(|s| {
                let a = a0 + sweep * s as f64 / steps as f64;
                oracle.point_clear(circle.center + Vec2::new(a.cos(), a.sin()) * circle.radius)
            });
            if free {
                edges.push((ia, ib, circle.radius * sweep));
            }
        }
    }
    dijkstra(nodes.len(), &edges, 0, 1)
}

/// Shortest distance from `from` to `to` over undirected `edges`.
fn dijkstra(n: usize, edges: &[(usize, usize, f64)], from: usize, to: usize) -> Option<f64> {
    let mut adj = vec![Vec::new(); n];
    for &(a, b, w) in edges {
        adj[a].push((b, w));
        adj[b].push((a, w));
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    dist[from] = 0.0;
    // Non-negative f64 order as their bit patterns.
    heap.push(Reverse((0u64, from)));
    while let Some(Reverse((bits, u))) = heap.pop() {
        let d = f64::from_bits(bits);
        if d > dist[u] {
            continue;
        }
        if u == to {
            return Some(d);
        }
        for &(v, w) in &adj[u] {
            let nd = d + w;
            if nd < dist[v] {
                dist[v] = nd;
                heap.push(Reverse((nd.to_bits(), v)));
            }
        }
    }
    None
}

#[test]
fn the_reference_wraps_a_disc_by_its_tangents_and_arc() {
    // A disc of radius 1 grown by 0.5 between start and goal 10 m apart.
    let m = map(20.0, 10.0, vec![Obstacle::Circle { center: Vec2::new(10.0, 5.0), radius: 1.0 }]);
    let (l, r) = (5.0f64, 1.5f64);
    let want = 2.0 * (l * l - r * r).sqrt() + r * (PI - 2.0 * (r / l).acos());
    let got = shortest_length(&m, 0.5, Vec2::new(5.0, 5.0), Vec2::new(15.0, 5.0)).unwrap();
    assert!((got - want).abs() < 1e-6, "{got} against {want}");
    // Nothing in the way: the straight segment.
    let got = shortest_length(&m, 0.5, Vec2::new(5.0, 8.0), Vec2::new(15.0, 8.0)).unwrap();
    assert!((got - 10.0).abs() < 1e-12);
}

#[test]
fn the_reference_goes_round_a_wall_end_on_its_corner_arc() {
    // A wall from the bottom to y = 6: round its top corners at clearance 0.5.
    let m = map(20.0, 10.0, vec![rect(9.0, 0.0, 11.0, 6.0)]);
    let (start, goal) = (Vec2::new(5.0, 2.0), Vec2::new(15.0, 2.0));
    let got = shortest_length(&m, 0.5, start, goal).unwrap();
    // The tangent from the start to the arc around the corner (9, 6), which the path keeps on
    // its right; the arc turns the heading from the tangent's direction to east at (9, 6.5);
    // 2 m along the offset top edge, then the mirror image.
    let (corner, r) = (Vec2::new(9.0, 6.0), 0.5);
    let d = (corner - start).norm();
    let heading = PI / 4.0 + (r / d).asin();
    let want = 2.0 * ((d * d - r * r).sqrt() + r * heading) + 2.0;
    assert!((got - want).abs() < 1e-6, "{got} against {want}");
    // 4 m of room above the wall: 1.95 m of clearance passes, 2.05 m does not.
    let (start, goal) = (Vec2::new(5.0, 3.0), Vec2::new(15.0, 3.0));
    assert!(shortest_length(&m, 1.95, start, goal).is_some());
    assert_eq!(shortest_length(&m, 2.05, start, goal), None);
}

/// The planner's path length over the exact shortest and the shortest length, on a map at
/// clearance `c` (default sampling); None when either finds no path.
pub fn ratio(m: &Map, c: f64, start: Vec2, goal: Vec2) -> Option<(f64, f64)> {
    let cfg = RoadmapConfig { clearance: c, ..RoadmapConfig::default() };
    let plan = Roadmap::build(m, &cfg).unwrap().plan(start, goal).ok()?;
    let best = shortest_length_within(m, c, start, goal, plan.length_m)
        .expect("the planner's path is feasible, so the reference finds one at most as long");
    Some((plan.length_m / best, best))
}

/// Median and worst of `ratios`.
pub fn median_and_worst(mut ratios: Vec<f64>) -> (f64, f64) {
    ratios.sort_by(f64::total_cmp);
    (ratios[ratios.len() / 2], ratios[ratios.len() - 1])
}

#[test]
fn through_a_single_passage_the_planner_is_within_2_percent_of_the_shortest() {
    let mut ratios = Vec::new();
    for p in crate::passages::passages() {
        for c in [p.width / 2.0 - 0.05, p.width / 2.0 - 0.4] {
            let (r, best) = ratio(&p.map, c, p.start, p.goal).expect("both find the passage");
            eprintln!("{:>28} c {c:.3}: {r:.5} of {best:.3} m", p.name);
            assert!(r >= 1.0 - 1e-9, "{}: the planner's path is shorter than the shortest: {r}", p.name);
            assert!(r <= 1.02, "{} at clearance {c}: {r} of the shortest {best} m", p.name);
            ratios.push(r);
        }
    }
    let (median, worst) = median_and_worst(ratios);
    eprintln!("single passages: median {median:.5}, worst {worst:.5}");
}

/// `n` discs and convex polygons (radius 0.5 to 2 m) in a 30 m x 20 m site, from `rng`.
fn random_site(rng: &mut impl rand::Rng, n: usize) -> Map {
    map(30.0, 20.0, discs_and_polygons(rng, n, 0.5..2.0, |_| 4.0..26.0, 20.0, 6))
}

/// On random sites the planner's paths are feasible, so never shorter than the exact shortest,
/// and within 2 % of it (before the corner points and the search in both directions, 4 of
/// these 12 sites were 4.6 to 8 % longer).
#[test]
fn on_random_sites_the_planner_is_within_2_percent_of_the_shortest() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut ratios = Vec::new();
    for n in 4..16 {
        let m = random_site(&mut rng, n);
        let c = 0.5;
        let (s, g) = (free_near(&m, Vec2::new(1.5, 10.0), c), free_near(&m, Vec2::new(28.5, 10.0), c));
        if let Some((r, best)) = ratio(&m, c, s, g) {
            eprintln!("{n:>2} obstacles: {r:.5} of {best:.3} m");
            assert!(r >= 1.0 - 1e-9, "{n} obstacles: the planner's path is shorter than the shortest: {r}");
            ratios.push(r);
        }
    }
    assert!(ratios.len() >= 10, "most sites have a path: {}", ratios.len());
    let (median, worst) = median_and_worst(ratios);
    eprintln!("random sites: median {median:.5}, worst {worst:.5}");
    assert!(worst <= 1.02, "a site's path is {worst} of the shortest");
}
