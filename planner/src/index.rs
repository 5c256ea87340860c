//! Exact clearance queries against the map (obstacle boundaries and the bounds' sides), with a
//! uniform-grid index so that a query touches only the obstacles near it.

use crate::geom::{
    box_box_distance2, closest_on_segment, point_box_distance, point_segment_distance, segment_disc_distance,
    segment_segment_distance,
};
use crate::grid::Grid;
use formation_config::map::{Bounds, Map, Obstacle, point_in_polygon};
use formation_control::vec2::Vec2;

/// One piece of an obstacle boundary.
#[derive(Debug, Clone, Copy)]
enum Piece {
    /// A polygon edge.
    Segment(Vec2, Vec2),
    /// A whole circle (as a disc: points inside count as distance 0 for segments).
    Disc(Vec2, f64),
}

#[derive(Debug, Clone, Copy)]
struct Feature {
    piece: Piece,
    lo: Vec2,
    hi: Vec2,
}

impl Feature {
    #[inline]
    fn segment_distance(&self, a: Vec2, b: Vec2) -> f64 {
        match self.piece {
            Piece::Segment(c, d) => segment_segment_distance(a, b, c, d),
            Piece::Disc(c, r) => segment_disc_distance(a, b, c, r),
        }
    }

    /// The point of the piece's boundary nearest to `p` (a circle's centre gives its rightmost
    /// point).
    #[inline]
    fn closest_point(&self, p: Vec2) -> Vec2 {
        match self.piece {
            Piece::Segment(c, d) => closest_on_segment(p, c, d),
            Piece::Disc(c, r) => {
                let w = p - c;
                let n = w.norm();
                c + if n > 0.0 { w * (r / n) } else { Vec2::new(r, 0.0) }
            }
        }
    }

    /// Distance from `p`, negative inside a disc.
    #[inline]
    fn point_distance(&self, p: Vec2) -> f64 {
        match self.piece {
            Piece::Segment(c, d) => point_segment_distance(p, c, d),
            Piece::Disc(c, r) => (p - c).norm() - r,
        }
    }

    #[inline]
    fn overlaps(&self, lo: Vec2, hi: Vec2) -> bool {
        self.lo.x <= hi.x && self.hi.x >= lo.x && self.lo.y <= hi.y && self.hi.y >= lo.y
    }
}

/// Grid-indexed obstacle boundaries of a map.
#[derive(Debug, Clone)]
pub(crate) struct ObstacleIndex {
    bounds: Bounds,
    obstacles: Vec<Obstacle>,
    obstacle_boxes: Vec<(Vec2, Vec2)>,
    features: Vec<Feature>,
    /// Buckets of `features`.
    feature_grid: Grid,
    /// Buckets of `obstacles` (for containment).
    obstacle_grid: Grid,
}

impl ObstacleIndex {
    /// Indexes every obstacle boundary of `map`.
    pub(crate) fn new(map: &Map) -> Self {
        let mut features = Vec::new();
        for o in &map.obstacles {
            match o {
                Obstacle::Circle { center, radius } => features.push(Feature {
                    piece: Piece::Disc(*center, *radius),
                    lo: center - Vec2::repeat(*radius),
                    hi: center + Vec2::repeat(*radius),
                }),
                Obstacle::Polygon { vertices } => {
                    let n = vertices.len();
                    for i in 0..n {
                        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
                        features.push(Feature { piece: Piece::Segment(a, b), lo: a.inf(&b), hi: a.sup(&b) });
                    }
                }
            }
        }
        let size = map.bounds.size();
        let area = size.x * size.y;
        let cell = (area / features.len().max(1) as f64).sqrt() * 1.5;
        let boxes: Vec<(Vec2, Vec2)> = features.iter().map(|f| (f.lo, f.hi)).collect();
        let feature_grid = Grid::build(map.bounds.min, map.bounds.max, cell, &boxes);
        let obstacle_boxes: Vec<(Vec2, Vec2)> = map.obstacles.iter().map(Obstacle::aabb).collect();
        let ocell = (area / map.obstacles.len().max(1) as f64).sqrt();
        let obstacle_grid = Grid::build(map.bounds.min, map.bounds.max, ocell, &obstacle_boxes);
        ObstacleIndex {
            bounds: map.bounds,
            obstacles: map.obstacles.clone(),
            obstacle_boxes,
            features,
            feature_grid,
            obstacle_grid,
        }
    }

    /// The map bounds.
    pub(crate) fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// The first obstacle other than `skip` that contains `p` (boundary included), if any.
    pub(crate) fn obstacle_at(&self, p: Vec2, skip: Option<usize>) -> Option<usize> {
        let (ix, iy) = self.obstacle_grid.cell_of(p);
        self.obstacle_grid.items(ix, iy).iter().map(|&i| i as usize).find(|&i| {
            let (lo, hi) = self.obstacle_boxes[i];
            Some(i) != skip && p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y && self.obstacles[i].contains(p)
        })
    }

    /// True when `p` is inside some polygon obstacle (discs are handled by the distances).
    fn in_polygon(&self, p: Vec2) -> bool {
        let (ix, iy) = self.obstacle_grid.cell_of(p);
        self.obstacle_grid.items(ix, iy).iter().any(|&i| {
            let (lo, hi) = self.obstacle_boxes[i as usize];
            match &self.obstacles[i as usize] {
                Obstacle::Polygon { vertices } => {
                    p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y && point_in_polygon(p, vertices)
                }
                Obstacle::Circle { .. } => false,
            }
        })
    }

    /// True when the segment `a-b` stays at least `clearance` (> 0) from every obstacle and from
    /// the bounds' sides.
    pub(crate) fn segment_is_clear(&self, a: Vec2, b: Vec2, clearance: f64) -> bool {
        // The distance to the sides is concave along a segment: its minimum is at an endpoint.
        if !(self.bounds.inner_distance(a) >= clearance && self.bounds.inner_distance(b) >= clearance) {
            return false;
        }
        if self.in_polygon(a) {
            return false;
        }
        let r = Vec2::repeat(clearance);
        let (lo, hi) = (a.inf(&b) - r, a.sup(&b) + r);
        // A feature whose box is farther than the clearance from the segment's line is far
        // enough from the segment: one dot product instead of the exact distance (most of the
        // features of a long line of sight's cells).
        let d = b - a;
        let length = d.norm();
        let normal = if length > 0.0 { Vec2::new(-d.y, d.x) / length } else { Vec2::zeros() };
        let line = normal.dot(&a);
        let (nx, ny) = (normal.x.abs(), normal.y.abs());
        self.feature_grid.visit_near_segment(a, b, clearance, |items| {
            items.iter().all(|&f| {
                let f = &self.features[f as usize];
                if !f.overlaps(lo, hi) {
                    return true;
                }
                let (centre, half) = ((f.lo + f.hi) * 0.5, (f.hi - f.lo) * 0.5);
                (normal.dot(&centre) - line).abs() > clearance + nx * half.x + ny * half.y
                    || f.segment_distance(a, b) >= clearance
            })
        })
    }

    /// Smallest distance from the segment to the obstacle boundaries within `range` of it
    /// (infinity when there is none; exact whenever the result is at most `range`).
    fn segment_distance_within(&self, a: Vec2, b: Vec2, range: f64) -> f64 {
        let (lo, hi) = (a.inf(&b), a.sup(&b));
        // Features farther than `best` (or than `range`) cannot lower it.
        let mut best = f64::INFINITY;
        let mut reach2 = range * range;
        self.feature_grid.visit_near_segment(a, b, range, |items| {
            for &f in items {
                let f = &self.features[f as usize];
                if box_box_distance2(f.lo, f.hi, lo, hi) <= reach2 {
                    let d = f.segment_distance(a, b);
                    if d < best {
                        best = d;
                        reach2 = reach2.min(d * d);
                    }
                }
            }
            best > 0.0
        });
        best
    }

    /// Exact clearance of the segment `a-b`: its smallest distance to any obstacle and to the
    /// bounds' sides; 0 when it touches, crosses or lies in an obstacle, negative when an endpoint
    /// is outside the bounds.
    pub(crate) fn segment_clearance(&self, a: Vec2, b: Vec2) -> f64 {
        let side = self.bounds.inner_distance(a).min(self.bounds.inner_distance(b));
        if side.is_nan() || side <= 0.0 {
            return side;
        }
        if self.in_polygon(a) || self.in_polygon(b) {
            return 0.0;
        }
        self.expanding(side, |range| self.segment_distance_within(a, b, range))
    }

    /// Exact clearance of the segment `a-b` (as [`Self::segment_clearance`]) when it is known to
    /// be at most `cap`, which must be no more than the distance of both ends to the bounds'
    /// sides: only the boundaries within `cap` are examined.
    pub(crate) fn segment_clearance_below(&self, a: Vec2, b: Vec2, cap: f64) -> f64 {
        if self.in_polygon(a) || self.in_polygon(b) {
            return 0.0;
        }
        self.segment_distance_within(a, b, cap).min(cap)
    }

    /// Searches ever larger ranges (up to `cap`) until the nearest boundary is found.
    fn expanding(&self, cap: f64, query: impl Fn(f64) -> f64) -> f64 {
        let mut range = self.feature_grid.cell_size();
        loop {
            let r = range.min(cap);
            let d = query(r);
            if d <= r {
                return d.min(cap);
            }
            if r >= cap {
                return cap;
            }
            range *= 2.0;
        }
    }

    /// Smallest distance from the point to the obstacle boundaries within `range` (negative
    /// inside a disc; infinity when there is none).
    fn point_distance_within(&self, p: Vec2, range: f64) -> f64 {
        let r = Vec2::repeat(range);
        let (x0, x1, y0, y1) = self.feature_grid.range(p - r, p + r);
        let mut best = f64::INFINITY;
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &f in self.feature_grid.items(ix, iy) {
                    let f = &self.features[f as usize];
                    if point_box_distance(p, f.lo, f.hi) <= range {
                        best = best.min(f.point_distance(p));
                    }
                }
            }
        }
        best
    }

    /// The nearest point to `p` of the obstacle boundaries within `range` and of the bounds'
    /// sides, with its (unsigned) distance; None when none is within `range`.
    pub(crate) fn nearest_boundary_point(&self, p: Vec2, range: f64) -> Option<(f64, Vec2)> {
        self.nearest_boundary_point_where(p, range, |_| true)
    }

    /// [`Self::nearest_boundary_point`] among the pieces whose nearest point `q` passes
    /// `keep(q)`.
    pub(crate) fn nearest_boundary_point_where(
        &self,
        p: Vec2,
        range: f64,
        keep: impl Fn(Vec2) -> bool,
    ) -> Option<(f64, Vec2)> {
        let b = &self.bounds;
        let sides = [
            (p.x - b.min.x, Vec2::new(b.min.x, p.y)),
            (b.max.x - p.x, Vec2::new(b.max.x, p.y)),
            (p.y - b.min.y, Vec2::new(p.x, b.min.y)),
            (b.max.y - p.y, Vec2::new(p.x, b.max.y)),
        ];
        let mut best: Option<(f64, Vec2)> = None;
        let mut offer = |d: f64, q: Vec2| {
            if d <= range && best.is_none_or(|(bd, _)| d < bd) && keep(q) {
                best = Some((d, q));
            }
        };
        for (d, q) in sides {
            offer(d.abs(), q);
        }
        let r = Vec2::repeat(range);
        let (x0, x1, y0, y1) = self.feature_grid.range(p - r, p + r);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for &f in self.feature_grid.items(ix, iy) {
                    let f = &self.features[f as usize];
                    if point_box_distance(p, f.lo, f.hi) <= range {
                        let q = f.closest_point(p);
                        offer((p - q).norm(), q);
                    }
                }
            }
        }
        best
    }

    /// Signed clearance of the point `p`: distance to the nearest obstacle boundary or bounds'
    /// side, negative inside an obstacle or outside the bounds.
    pub(crate) fn point_clearance(&self, p: Vec2) -> f64 {
        let side = self.bounds.inner_distance(p);
        if side.is_nan() || side < 0.0 {
            return side;
        }
        let d = self.expanding(side, |range| self.point_distance_within(p, range));
        if self.in_polygon(p) { -d.abs() } else { d }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_config::geometry::MapGeometry;

    fn map() -> Map {
        Map {
            bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(20.0, 10.0) },
            obstacles: vec![
                Obstacle::Circle { center: Vec2::new(4.0, 5.0), radius: 1.0 },
                Obstacle::Polygon {
                    vertices: vec![
                        Vec2::new(10.0, 2.0),
                        Vec2::new(14.0, 2.0),
                        Vec2::new(14.0, 8.0),
                        Vec2::new(10.0, 8.0),
                    ],
                },
            ],
        }
    }

    #[test]
    fn matches_parry_on_a_sweep() {
        let m = map();
        let idx = ObstacleIndex::new(&m);
        let geo = MapGeometry::new(&m);
        let pts: Vec<Vec2> =
            (0..15).flat_map(|i| (0..8).map(move |j| Vec2::new(0.5 + i as f64 * 1.3, 0.6 + j as f64 * 1.2))).collect();
        for &a in &pts {
            let side = m.bounds.inner_distance(a);
            let want = geo.clearance(a).min(side);
            let got = idx.point_clearance(a);
            if want >= 0.0 {
                assert!((got - want).abs() < 1e-9, "point {a:?}: {got} vs {want}");
            } else {
                assert!(got < 0.0);
            }
            for &b in pts.iter().step_by(7) {
                let want = geo.segment_clearance(a, b).min(side).min(m.bounds.inner_distance(b));
                let got = idx.segment_clearance(a, b);
                assert!((got - want).abs() < 1e-9, "segment {a:?}-{b:?}: {got} vs {want}");
                for c in [0.3, 1.0, 2.5] {
                    assert_eq!(idx.segment_is_clear(a, b, c), want >= c, "{a:?}-{b:?} at {c}");
                }
            }
        }
    }

    #[test]
    fn containment() {
        let idx = ObstacleIndex::new(&map());
        assert_eq!(idx.obstacle_at(Vec2::new(12.0, 5.0), None), Some(1));
        assert_eq!(idx.obstacle_at(Vec2::new(12.0, 5.0), Some(1)), None);
        assert_eq!(idx.obstacle_at(Vec2::new(4.5, 5.0), None), Some(0));
        assert!(idx.point_clearance(Vec2::new(12.0, 5.0)) < 0.0);
        assert!(idx.point_clearance(Vec2::new(4.0, 5.5)) < 0.0);
        assert_eq!(idx.segment_clearance(Vec2::new(11.0, 3.0), Vec2::new(13.0, 7.0)), 0.0);
        assert!(idx.point_clearance(Vec2::new(-1.0, 5.0)) < 0.0);
    }
}
