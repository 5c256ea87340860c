//! Distance queries on the map with parry2d: nearest obstacle boundary, clearance of points
//! and segments. Built once per map; queries allocate nothing.

use crate::map::{Bounds, Map, Obstacle, point_in_polygon, signed_area2};
use formation_control::laws::obstacle::{FLAT_RADIUS, ObstacleObs};
use formation_control::safety::{Boundary, BoundarySet};
use formation_control::vec2::Vec2;
use parry2d_f64::math::{Isometry, Point};
use parry2d_f64::query::{self, PointQuery};
use parry2d_f64::shape::{Ball, FeatureId, Polyline, Segment};

/// Below this distance from a polygon vertex the nearest feature counts as the vertex, m.
const VERTEX_EPS: f64 = 1e-9;

enum Shape {
    Circle { center: Vec2, radius: f64, ball: Ball },
    Polygon { vertices: Vec<Vec2>, line: Polyline },
}

/// The nearest obstacle boundary point from a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// Index of the obstacle in the map.
    pub id: u32,
    /// Nearest boundary point, m.
    pub point: Vec2,
    /// Signed distance to the boundary (negative inside), m.
    pub distance: f64,
    /// Local radius of curvature there: the circle's radius, 0 at a polygon vertex,
    /// [`FLAT_RADIUS`] on a polygon edge.
    pub radius: f64,
}

impl Nearest {
    /// The obstacle as the control laws see it from `p` (its local osculating circle).
    pub fn observation(&self, p: Vec2) -> ObstacleObs {
        if self.distance < 0.0 {
            // Inside: the centre lies beyond the boundary point as seen from the outside.
            let d = p - self.point;
            let n = d.norm().max(1e-12);
            let center = self.point + d * (self.radius / n);
            return ObstacleObs { id: self.id, center, radius: self.radius };
        }
        ObstacleObs::from_nearest_point(self.id, p, self.point, self.radius)
    }
}

/// Obstacle id of the map's south side in [`MapGeometry::sense`]; west, north and east follow
/// (`BOUNDS_ID + 1` to `BOUNDS_ID + 3`). Obstacles are numbered from 0 in map order.
pub const BOUNDS_ID: u32 = u32::MAX - 3;

/// Collision geometry of a map's obstacles and bounds.
pub struct MapGeometry {
    shapes: Vec<Shape>,
    bounds: Bounds,
}

impl std::fmt::Debug for MapGeometry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MapGeometry").field("obstacles", &self.shapes.len()).finish()
    }
}

fn pt(v: Vec2) -> Point<f64> {
    Point::new(v.x, v.y)
}

impl MapGeometry {
    /// Builds parry shapes for every obstacle of `map`.
    pub fn new(map: &Map) -> Self {
        let shapes = map
            .obstacles
            .iter()
            .map(|o| match o {
                Obstacle::Circle { center, radius } => {
                    Shape::Circle { center: *center, radius: *radius, ball: Ball::new(*radius) }
                }
                Obstacle::Polygon { vertices } => {
                    let mut vs = vertices.clone();
                    if signed_area2(&vs) < 0.0 {
                        vs.reverse();
                    }
                    let n = vs.len() as u32;
                    let indices = (0..n).map(|i| [i, (i + 1) % n]).collect();
                    let line = Polyline::new(vs.iter().map(|v| pt(*v)).collect(), Some(indices));
                    Shape::Polygon { vertices: vs, line }
                }
            })
            .collect();
        Self { shapes, bounds: map.bounds }
    }

    /// Number of obstacles.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// True when the map has no obstacles.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// Nearest boundary point of obstacle `id` from `p`.
    pub fn nearest_of(&self, id: usize, p: Vec2) -> Nearest {
        match &self.shapes[id] {
            Shape::Circle { center, radius, .. } => {
                let w = p - center;
                let n = w.norm();
                let dir = if n > 0.0 { w / n } else { Vec2::new(1.0, 0.0) };
                Nearest { id: id as u32, point: center + dir * *radius, distance: n - radius, radius: *radius }
            }
            Shape::Polygon { vertices, line } => {
                let (proj, feature) = line.project_local_point_and_get_feature(&pt(p));
                let q = Vec2::new(proj.point.x, proj.point.y);
                let inside = point_in_polygon(p, vertices);
                let dist = (p - q).norm();
                let at_vertex =
                    matches!(feature, FeatureId::Vertex(_)) || vertices.iter().any(|v| (v - q).norm() < VERTEX_EPS);
                let radius = if at_vertex && !inside { 0.0 } else { FLAT_RADIUS };
                Nearest { id: id as u32, point: q, distance: if inside { -dist } else { dist }, radius }
            }
        }
    }

    /// Nearest obstacle boundary from `p` within `range` (signed distance `<= range`).
    pub fn nearest(&self, p: Vec2, range: f64) -> Option<Nearest> {
        let mut best: Option<Nearest> = None;
        for id in 0..self.shapes.len() {
            let n = self.nearest_of(id, p);
            if n.distance <= range && best.is_none_or(|b| n.distance < b.distance) {
                best = Some(n);
            }
        }
        best
    }

    /// The sides of the bounds as boundary pieces seen from `p`: (id, signed distance inward,
    /// unit normal toward the outside).
    fn sides(&self, p: Vec2) -> [(u32, f64, Vec2); 4] {
        let (lo, hi) = (self.bounds.min, self.bounds.max);
        [
            (BOUNDS_ID, p.y - lo.y, Vec2::new(0.0, -1.0)),
            (BOUNDS_ID + 1, p.x - lo.x, Vec2::new(-1.0, 0.0)),
            (BOUNDS_ID + 2, hi.y - p.y, Vec2::new(0.0, 1.0)),
            (BOUNDS_ID + 3, hi.x - p.x, Vec2::new(1.0, 0.0)),
        ]
    }

    /// What the obstacle sensor reports to the automaton: the nearest obstacle boundary or side
    /// of the map from `p` within `range`, as its local circle (a side is a flat edge, id
    /// [`BOUNDS_ID`] + side).
    pub fn sense(&self, p: Vec2, range: f64) -> Option<ObstacleObs> {
        let mut best = self.nearest(p, range).map(|n| (n.distance, n.observation(p)));
        for (id, d, normal) in self.sides(p) {
            if d <= range && best.is_none_or(|(b, _)| d < b) {
                // The local circle of a side: radius FLAT_RADIUS, centre beyond it.
                let center = p + normal * (d + FLAT_RADIUS);
                best = Some((d, ObstacleObs { id, center, radius: FLAT_RADIUS }));
            }
        }
        best.map(|(_, o)| o)
    }

    /// What the safety filter's sensor reports from `p`: the nearest convex boundary pieces
    /// within `range` (each circle, each polygon edge, each side of the bounds), in the map
    /// frame. Inside an obstacle a piece has a negative distance and a normal that points away
    /// from its nearest boundary point (the way out is against the normal).
    pub fn boundaries(&self, p: Vec2, range: f64) -> BoundarySet {
        let mut set = BoundarySet::empty(range);
        let mut offer = |point: Vec2, inside: bool| {
            let w = point - p;
            let d = w.norm();
            if d > 0.0 {
                let (distance, normal) = if inside { (-d, -w / d) } else { (d, w / d) };
                set.offer(Boundary { distance, normal });
            }
        };
        for s in &self.shapes {
            match s {
                Shape::Circle { center, radius, .. } => {
                    let w = p - center;
                    let n = w.norm();
                    if n - radius > range {
                        continue;
                    }
                    let dir = if n > 0.0 { w / n } else { Vec2::new(1.0, 0.0) };
                    offer(center + dir * *radius, n < *radius);
                }
                Shape::Polygon { vertices, .. } => {
                    let inside = point_in_polygon(p, vertices);
                    for k in 0..vertices.len() {
                        let (a, b) = (vertices[k], vertices[(k + 1) % vertices.len()]);
                        let ab = b - a;
                        let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                        offer(a + ab * t, inside);
                    }
                }
            }
        }
        for (_, d, normal) in self.sides(p) {
            set.offer(Boundary { distance: d, normal });
        }
        set
    }

    /// Signed distance from `p` to the nearest obstacle (infinity without obstacles).
    pub fn clearance(&self, p: Vec2) -> f64 {
        self.nearest(p, f64::INFINITY).map_or(f64::INFINITY, |n| n.distance)
    }

    /// Smallest distance from the segment `a-b` to any obstacle (0 if it touches or crosses one).
    pub fn segment_clearance(&self, a: Vec2, b: Vec2) -> f64 {
        let seg = Segment::new(pt(a), pt(b));
        let id = Isometry::identity();
        let mut best = f64::INFINITY;
        for s in &self.shapes {
            let d = match s {
                Shape::Circle { center, ball, .. } => {
                    query::distance(&id, &seg, &Isometry::translation(center.x, center.y), ball).unwrap_or(0.0)
                }
                Shape::Polygon { vertices, line } => {
                    if point_in_polygon(a, vertices) || point_in_polygon(b, vertices) {
                        0.0
                    } else {
                        query::distance(&id, &seg, &id, line).unwrap_or(0.0)
                    }
                }
            };
            best = best.min(d);
        }
        best
    }

    /// True when the segment keeps at least `clearance` from every obstacle.
    pub fn segment_is_clear(&self, a: Vec2, b: Vec2, clearance: f64) -> bool {
        self.segment_clearance(a, b) >= clearance
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Bounds;

    fn map() -> Map {
        Map {
            bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(10.0, 10.0) },
            obstacles: vec![
                Obstacle::Circle { center: Vec2::new(2.0, 2.0), radius: 1.0 },
                Obstacle::Polygon {
                    vertices: vec![Vec2::new(6.0, 6.0), Vec2::new(6.0, 8.0), Vec2::new(8.0, 8.0), Vec2::new(8.0, 6.0)],
                },
            ],
        }
    }

    #[test]
    fn nearest_circle_and_edge_and_vertex() {
        let g = MapGeometry::new(&map());
        let n = g.nearest(Vec2::new(2.0, 4.0), 10.0).unwrap();
        assert_eq!(n.id, 0);
        assert!((n.distance - 1.0).abs() < 1e-12 && (n.radius - 1.0).abs() < 1e-12);
        let e = g.nearest_of(1, Vec2::new(7.0, 5.0));
        assert!((e.distance - 1.0).abs() < 1e-12 && e.radius == FLAT_RADIUS);
        let v = g.nearest_of(1, Vec2::new(5.0, 5.0));
        assert!((v.distance - 2f64.sqrt()).abs() < 1e-12 && v.radius == 0.0);
        let inside = g.nearest_of(1, Vec2::new(7.0, 6.5));
        assert!((inside.distance + 0.5).abs() < 1e-12);
        let obs = e.observation(Vec2::new(7.0, 5.0));
        assert!((obs.distance(Vec2::new(7.0, 5.0)) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn segment_clearance() {
        let g = MapGeometry::new(&map());
        assert!((g.segment_clearance(Vec2::new(0.0, 4.0), Vec2::new(4.0, 4.0)) - 1.0).abs() < 1e-9);
        assert_eq!(g.segment_clearance(Vec2::new(0.0, 2.0), Vec2::new(4.0, 2.0)), 0.0);
        assert!((g.segment_clearance(Vec2::new(5.0, 0.0), Vec2::new(5.0, 9.0)) - 1.0).abs() < 1e-9);
        assert_eq!(g.segment_clearance(Vec2::new(7.0, 7.0), Vec2::new(7.5, 7.5)), 0.0);
        assert!(g.nearest(Vec2::new(9.5, 0.5), 0.5).is_none());
    }
}
