//! The generalized Voronoi diagram of the free space, approximated from boundary samples: the
//! Delaunay triangulation of the samples (delaunator: a sweep-hull triangulation with an exact
//! orientation test; its in-circle test is in floating point), whose dual (Voronoi) edges, once
//! those between consecutive samples of one boundary are dropped, follow the set of points
//! equidistant from the two nearest boundaries. Each kept edge gets its exact clearance from
//! the obstacle index; edges below the required clearance are dropped.
//!
//! The in-circle test can decide wrongly only for four samples cocircular to within its
//! rounding, and then either diagonal leaves the two triangles' circumcentres almost on one
//! point: the dual edge between them is a few nanometres long, so the diagram's course and its
//! passages are the same as the exact triangulation's, and every edge's clearance is exact
//! anyhow. (Measured against spade's exact triangulation, used before, on 140 random maps of
//! the bench's kind, 5 to 1000 obstacles at clearances 0.3 to 0.8 m: the same numbers of
//! triangles, nodes and edges and the same plans to the micrometre; a 1000-obstacle build takes
//! 20 % fewer instructions.)

use crate::error::PlanError;
use crate::geom::point_segment_distance;
use crate::index::ObstacleIndex;
use crate::retract;
use crate::sampling::{Boundaries, Site};
use delaunator::{EMPTY, Point, next_halfedge, triangulate};
use formation_control::vec2::Vec2;

/// The part of the diagram that admits the required clearance.
#[derive(Debug, Clone, Default)]
pub(crate) struct Diagram {
    /// Voronoi vertices used by some kept edge, m.
    pub nodes: Vec<Vec2>,
    /// Kept edges: node indices and the exact clearance of the segment, m.
    pub edges: Vec<(u32, u32, f64)>,
    /// Number of Delaunay triangles.
    pub triangles: usize,
}

/// Builds the Voronoi edges of `sites` that belong to the generalized diagram and keep at least
/// `clearance` from every obstacle and bounds' side.
///
/// Edges that the sampling put less than [`retract::slack`] below the clearance (for the sample
/// `spacing`) are repaired onto the exact medial axis ([`retract::repair`]).
pub(crate) fn diagram(
    sites: Vec<Site>,
    boundaries: &Boundaries,
    index: &ObstacleIndex,
    clearance: f64,
    spacing: f64,
) -> Result<Diagram, PlanError> {
    let points: Vec<Point> = sites.iter().map(|s| Point { x: s.pos.x, y: s.pos.y }).collect();
    let tri = triangulate(&points);
    if tri.triangles.is_empty() {
        return Err(PlanError::InvalidMap("cannot triangulate the boundary samples: all are collinear".into()));
    }
    let bounds = *index.bounds();
    let centres: Vec<Vec2> = tri
        .triangles
        .chunks_exact(3)
        .map(|t| circumcenter(sites[t[0]].pos, sites[t[1]].pos, sites[t[2]].pos))
        .collect();
    let mut node_of = vec![u32::MAX; centres.len()];
    let mut out = Diagram { triangles: tri.len(), ..Diagram::default() };
    let node = |f: usize, node_of: &mut [u32], out: &mut Diagram| {
        if node_of[f] == u32::MAX {
            node_of[f] = out.nodes.len() as u32;
            out.nodes.push(centres[f]);
        }
        node_of[f]
    };
    let slack = retract::slack(spacing, clearance);
    let low = clearance - slack;
    let mut near_misses = Vec::new();
    // Each edge between two triangles once (a hull edge has one: its dual is unbounded).
    for (e, &twin) in tri.halfedges.iter().enumerate() {
        if twin == EMPTY || twin < e {
            continue;
        }
        let (f1, f2) = (e / 3, twin / 3);
        let (s, t) = (sites[tri.triangles[e]], sites[tri.triangles[next_halfedge(e)]]);
        if !boundaries.is_generalized(&s, &t) {
            continue;
        }
        let (a, b) = (centres[f1], centres[f2]);
        let side = bounds.inner_distance(a).min(bounds.inner_distance(b));
        if side.is_nan() || side < low {
            continue;
        }
        // Every point of the edge is as far from s as from t, and s lies in its obstacle (on
        // its boundary or a few micrometres inside) or beyond a side of the bounds: the distance
        // to s bounds the clearance from above, so the search for the nearest boundary can stop
        // there. (Were that bound ever low, the clearance found would be low too: never high.)
        let upper = point_segment_distance(s.pos, a, b);
        if upper.is_nan() || upper < low {
            continue;
        }
        let c = index.segment_clearance_below(a, b, upper.min(side));
        if c >= clearance {
            let (i, j) = (node(f1, &mut node_of, &mut out), node(f2, &mut node_of, &mut out));
            out.edges.push((i, j, c));
        } else if c >= low && (s.pos - t.pos).norm() >= 2.0 * clearance {
            // The medial axis crosses the segment s-t (s and t are boundary points on its two
            // sides) at a point no farther than |st| / 2 from one of them: closer sites leave
            // nothing to repair.
            near_misses.push((f1, f2));
        }
    }
    retract::repair(&near_misses, &centres, &node_of, index, clearance, slack, &mut out);
    Ok(out)
}

/// The centre of the circle through `a`, `b` and `c` (not collinear), relative to `a` for
/// precision.
fn circumcenter(a: Vec2, b: Vec2, c: Vec2) -> Vec2 {
    let (d, e) = (b - a, c - a);
    let (dl, el) = (d.norm_squared(), e.norm_squared());
    let k = 0.5 / (d.x * e.y - d.y * e.x);
    a + Vec2::new((e.y * dl - d.y * el) * k, (d.x * el - e.x * dl) * k)
}
