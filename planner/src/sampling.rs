//! Sites of the Voronoi construction: points sampled along every obstacle boundary and around
//! the bounds, each tagged with its boundary (a closed chain) and its position in the chain.

use crate::index::ObstacleIndex;
use formation_config::map::{Map, Obstacle, signed_area2};
use formation_control::vec2::Vec2;
use std::f64::consts::TAU;

/// Fewest samples on a circle.
const MIN_CIRCLE_SAMPLES: usize = 8;

/// One sampled boundary point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Site {
    /// Position, m.
    pub pos: Vec2,
    /// Boundary id: the obstacle index, or the number of obstacles for the bounds.
    pub boundary: u32,
    /// Position of the sample in its boundary's closed chain (counted before any sample is
    /// dropped).
    pub index: u32,
}

/// How many samples each boundary chain has, for telling real Voronoi edges from spurious ones.
#[derive(Debug, Clone)]
pub(crate) struct Boundaries {
    /// Samples of each chain (obstacles, then the bounds), before any is dropped.
    pub len: Vec<u32>,
}

impl Boundaries {
    /// True when the Voronoi edge between two sites belongs to the generalized Voronoi diagram of
    /// the boundaries rather than being an artefact of the sampling: when the sites are not
    /// consecutive samples of one boundary chain.
    ///
    /// The Voronoi edge between two consecutive samples crosses the boundary piece between them
    /// (it is their perpendicular bisector): it only separates two samples of the same piece.
    /// Every other Voronoi edge separates samples that are distinct boundary points (of different
    /// obstacles, across a pocket of one obstacle, or on the two sides of a corner of the free
    /// space, whose bisector is a real branch of the diagram and may be the only link to
    /// an obstacle in that corner). Edges of the second kind that touch an obstacle, such as the
    /// ones around a convex obstacle corner, are removed by the exact clearance test.
    pub(crate) fn is_generalized(&self, a: &Site, b: &Site) -> bool {
        if a.boundary != b.boundary {
            return true;
        }
        let n = self.len[a.boundary as usize];
        let d = a.index.abs_diff(b.index);
        d != 1 && d + 1 != n
    }
}

/// Fraction of the spacing by which interior samples are moved along the boundary.
const SHIFT: f64 = 0.2;

/// Fraction of the spacing by which interior samples are moved off the boundary, into the
/// obstacle (or out of the bounds), at most.
const DEPTH: f64 = 1e-4;

/// A deterministic number in `[0, 1)` for sample `j` of chain `chain`.
fn unit_hash(chain: u64, j: u64) -> f64 {
    let mut z = chain.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(j.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Deterministic perturbation of sample `j` of chain `chain`: a shift along the boundary in
/// `[-SHIFT / 2, SHIFT / 2)` of the spacing and a depth in `[0, DEPTH)` of the spacing.
///
/// Evenly spaced samples on straight edges are collinear and those on parallel walls or on a
/// circle cocircular; the Delaunay triangulation of such points is not unique, and the
/// in-circle test of a floating-point triangulator decides each such quadruple by its rounding
/// (spade's exact predicates took their 2.5x slower adaptive path on them). Moving the samples a
/// little along the boundary
/// and a few tens of micrometres *into* the obstacle breaks the symmetry, keeps the builds
/// reproducible, and keeps every sample inside its (closed) obstacle, so that the distance to a
/// sample still bounds the distance to the obstacle from above.
fn perturbation(chain: u64, j: u64) -> (f64, f64) {
    ((unit_hash(chain, j) - 0.5) * SHIFT, unit_hash(!chain, j) * DEPTH)
}

/// Appends the samples of one closed chain.
struct Chain<'a> {
    out: &'a mut Vec<Site>,
    boundary: u32,
    next: u32,
}

impl Chain<'_> {
    fn push(&mut self, pos: Vec2) {
        self.out.push(Site { pos, boundary: self.boundary, index: self.next });
        self.next += 1;
    }

    /// Samples the piece `a-b` at spacing at most about `h`, excluding `b`. `a` itself is the
    /// first sample; the others are perturbed (see [`perturbation`]) towards `inward`, a unit
    /// normal pointing into the obstacle (or out of the bounds).
    fn segment(&mut self, a: Vec2, b: Vec2, inward: Vec2, h: f64) {
        let k = (((b - a).norm() / h).ceil() as usize).max(1);
        for j in 0..k {
            let (shift, depth) =
                if j == 0 { (0.0, 0.0) } else { perturbation(u64::from(self.boundary), u64::from(self.next)) };
            let t = (j as f64 + shift) / k as f64;
            self.push(a + (b - a) * t + inward * (depth * h));
        }
    }
}

/// Unit normal of `a-b` on its left (the inside of a counter-clockwise polygon).
fn left_normal(a: Vec2, b: Vec2) -> Vec2 {
    let d = b - a;
    let n = d.norm();
    if n > 0.0 { Vec2::new(-d.y, d.x) / n } else { Vec2::zeros() }
}

/// Number of sites that [`sample`] would produce (to refuse absurd spacings before allocating).
pub(crate) fn count(map: &Map, h: f64) -> f64 {
    let per = |len: f64| (len / h).ceil().max(1.0);
    let size = map.bounds.size();
    let mut n = 2.0 * per(size.x) + 2.0 * per(size.y);
    for o in &map.obstacles {
        n += match o {
            Obstacle::Circle { radius, .. } => per(TAU * radius).max(MIN_CIRCLE_SAMPLES as f64),
            Obstacle::Polygon { vertices } => {
                let m = vertices.len();
                (0..m).map(|i| per((vertices[(i + 1) % m] - vertices[i]).norm())).sum()
            }
        };
    }
    n
}

/// Samples every boundary at spacing at most about `h`. Obstacle samples that lie inside
/// another obstacle are dropped (they are not on the boundary of the free space).
pub(crate) fn sample(map: &Map, index: &ObstacleIndex, h: f64) -> (Vec<Site>, Boundaries) {
    let mut sites = Vec::new();
    let mut len = Vec::with_capacity(map.obstacles.len() + 1);
    for (i, o) in map.obstacles.iter().enumerate() {
        let start = sites.len();
        let mut chain = Chain { out: &mut sites, boundary: i as u32, next: 0 };
        match o {
            Obstacle::Circle { center, radius } => {
                let k = ((TAU * radius / h).ceil() as usize).max(MIN_CIRCLE_SAMPLES);
                for j in 0..k {
                    let (shift, depth) = perturbation(i as u64, j as u64);
                    let phi = TAU * (j as f64 + shift) / k as f64;
                    let r = (radius - depth * h).max(0.0);
                    chain.push(center + Vec2::new(phi.cos(), phi.sin()) * r);
                }
            }
            Obstacle::Polygon { vertices } => {
                let m = vertices.len();
                let side = if signed_area2(vertices) >= 0.0 { 1.0 } else { -1.0 };
                for j in 0..m {
                    let (a, b) = (vertices[j], vertices[(j + 1) % m]);
                    chain.segment(a, b, left_normal(a, b) * side, h);
                }
            }
        }
        len.push(chain.next);
        // Drop the samples buried in other obstacles.
        let mut w = start;
        for r in start..sites.len() {
            if index.obstacle_at(sites[r].pos, Some(i)).is_none() {
                sites[w] = sites[r];
                w += 1;
            }
        }
        sites.truncate(w);
    }
    let (lo, hi) = (map.bounds.min, map.bounds.max);
    let corners = [lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)];
    let mut chain = Chain { out: &mut sites, boundary: map.obstacles.len() as u32, next: 0 };
    for k in 0..4 {
        let (a, b) = (corners[k], corners[(k + 1) % 4]);
        // Counter-clockwise: the outside of the bounds is on the right.
        chain.segment(a, b, -left_normal(a, b), h);
    }
    len.push(chain.next);
    (sites, Boundaries { len })
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_config::map::Bounds;

    fn map() -> Map {
        Map {
            bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(10.0, 10.0) },
            obstacles: vec![
                Obstacle::Circle { center: Vec2::new(3.0, 3.0), radius: 1.0 },
                Obstacle::Polygon { vertices: vec![Vec2::new(3.5, 2.5), Vec2::new(7.0, 2.5), Vec2::new(7.0, 7.0)] },
            ],
        }
    }

    #[test]
    fn spacing_perturbation_and_burial() {
        let m = map();
        let idx = ObstacleIndex::new(&m);
        let (sites, b) = sample(&m, &idx, 0.5);
        // Circle: 2 pi / 0.5 -> 13; triangle: 7 + 9 + 12 pieces of 0.5 m at most; bounds: 4 x 20.
        assert_eq!(b.len, vec![13, 7 + 9 + 12, 80]);
        assert_eq!(sites.iter().filter(|s| s.boundary == 2).count(), 80);
        for s in &sites {
            // Within the perturbation of the boundary, inside the obstacle or out of the bounds.
            match s.boundary {
                0 => assert!(((s.pos - Vec2::new(3.0, 3.0)).norm() - 1.0).abs() <= 0.5 * DEPTH),
                1 => assert!(idx.point_clearance(s.pos) <= 0.0),
                _ => assert!(m.bounds.inner_distance(s.pos) <= 0.0 && m.bounds.inner_distance(s.pos) > -0.5 * DEPTH),
            }
            // No sample lies inside another obstacle.
            if s.boundary < 2 {
                assert!(idx.obstacle_at(s.pos, Some(s.boundary as usize)).is_none());
            }
        }
        // The circle's samples near angle 0 (around (4, 3)) are inside the triangle: dropped.
        assert!(!sites.iter().any(|s| s.boundary == 0 && (s.pos - Vec2::new(4.0, 3.0)).norm() < 0.1));
        assert!(sites.iter().filter(|s| s.boundary == 0).count() < 13);
        // Polygon vertices are exact.
        assert!(sites.iter().any(|s| s.boundary == 1 && s.pos == Vec2::new(7.0, 2.5)));
        assert!(count(&m, 0.5) >= sites.len() as f64);
        // Consecutive samples stay within about the spacing.
        for w in sites.windows(2) {
            if w[0].boundary == 2 && w[1].boundary == 2 {
                assert!((w[1].pos - w[0].pos).norm() <= 0.5 * (1.0 + SHIFT) + 1e-9);
            }
        }
    }

    #[test]
    fn generalized_filter() {
        let b = Boundaries { len: vec![10, 40] };
        let s = |boundary, index| Site { pos: Vec2::zeros(), boundary, index };
        // Different chains.
        assert!(b.is_generalized(&s(0, 3), &s(1, 3)));
        assert!(b.is_generalized(&s(0, 3), &s(1, 4)));
        // Consecutive in a chain (and across its wrap-around) versus farther apart.
        assert!(!b.is_generalized(&s(1, 7), &s(1, 8)));
        assert!(!b.is_generalized(&s(1, 8), &s(1, 7)));
        assert!(!b.is_generalized(&s(1, 0), &s(1, 39)));
        assert!(!b.is_generalized(&s(0, 9), &s(0, 0)));
        assert!(b.is_generalized(&s(1, 7), &s(1, 9)));
        assert!(b.is_generalized(&s(1, 0), &s(1, 38)));
    }
}
