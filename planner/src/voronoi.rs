//! The generalized Voronoi diagram of the free space, approximated from boundary samples: the
//! Delaunay triangulation of the samples (spade, exact predicates), whose dual (Voronoi) edges,
//! once those between consecutive samples of one boundary are dropped, follow the set of points
//! equidistant from the two nearest boundaries. Each kept edge gets its exact clearance from
//! the obstacle index; edges below the required clearance are dropped.

use crate::error::PlanError;
use crate::geom::point_segment_distance;
use crate::index::ObstacleIndex;
use crate::retract;
use crate::sampling::{Boundaries, Site};
use formation_control::vec2::Vec2;
use spade::handles::FixedFaceHandle;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

/// A site as a spade vertex.
#[derive(Debug, Clone, Copy)]
struct SiteVertex(Site);

impl HasPosition for SiteVertex {
    type Scalar = f64;

    fn position(&self) -> Point2<f64> {
        Point2::new(self.0.pos.x, self.0.pos.y)
    }
}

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
    let vertices: Vec<SiteVertex> = sites.into_iter().map(SiteVertex).collect();
    let tri: DelaunayTriangulation<SiteVertex> = DelaunayTriangulation::bulk_load(vertices)
        .map_err(|e| PlanError::InvalidMap(format!("cannot triangulate the boundary samples: {e:?}")))?;
    let bounds = *index.bounds();
    let mut centres = vec![Vec2::new(f64::NAN, f64::NAN); tri.num_all_faces()];
    for f in tri.inner_faces() {
        let c = f.circumcenter();
        centres[f.fix().index()] = Vec2::new(c.x, c.y);
    }
    let mut node_of = vec![u32::MAX; centres.len()];
    let mut out = Diagram { triangles: tri.num_inner_faces(), ..Diagram::default() };
    let node = |f: FixedFaceHandle<spade::handles::InnerTag>, node_of: &mut [u32], out: &mut Diagram| {
        let i = f.index();
        if node_of[i] == u32::MAX {
            node_of[i] = out.nodes.len() as u32;
            out.nodes.push(centres[i]);
        }
        node_of[i]
    };
    let slack = retract::slack(spacing, clearance);
    let low = clearance - slack;
    let mut near_misses = Vec::new();
    for e in tri.undirected_edges() {
        let d = e.as_directed();
        let (Some(f1), Some(f2)) = (d.face().as_inner(), d.rev().face().as_inner()) else {
            continue;
        };
        let (s, t) = (d.from().data().0, d.to().data().0);
        if !boundaries.is_generalized(&s, &t) {
            continue;
        }
        let (a, b) = (centres[f1.fix().index()], centres[f2.fix().index()]);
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
            let (i, j) = (node(f1.fix(), &mut node_of, &mut out), node(f2.fix(), &mut node_of, &mut out));
            out.edges.push((i, j, c));
        } else if c >= low && (s.pos - t.pos).norm() >= 2.0 * clearance {
            // The medial axis crosses the segment s-t (s and t are boundary points on its two
            // sides) at a point no farther than |st| / 2 from one of them: closer sites leave
            // nothing to repair.
            near_misses.push((f1.fix().index(), f2.fix().index()));
        }
    }
    retract::repair(&near_misses, &centres, &node_of, index, clearance, slack, &mut out);
    Ok(out)
}
