//! A visibility-graph search over the corner points, for maps with up to about ten thousand.
//!
//! The any-angle search ([`crate::anyangle`]) may only take as a parent the parent of the node
//! it expands from, so it can miss a corridor whose shortest path turns at corner points its
//! parents' chain never sees (measured: a 3-obstacle site whose path went round the wrong side
//! of a disc, 1.9 % longer than the shortest). Where the map has at most
//! [`MAX_VISIBILITY_POINTS`] corner points, a plan also runs A* over the tangent visibility
//! graph of start, goal and corner points: every pair joined by a segment that keeps the
//! clearance and supports the cones of its corner points ([`crate::corners::Wedge`]) is an edge.
//! The corner points lie on polygons circumscribed about the arcs that shortest paths follow
//! round the obstacles grown by the clearance, so this graph holds a path in the shortest
//! path's corridor, whatever the roadmap's shape; and a shortest path among those polygons
//! bends only along such tangent segments, so the others need no line-of-sight test (at 1000
//! random obstacles: 15 000 to 30 000 tests per query instead of about 310 000).
//!
//! It is also what keeps the length from growing as the clearance shrinks: on random fields
//! of 30 to 2000 obstacles, from clearances of 1.3 or 1.0 m down to 0.2 m, no step grew with
//! it, while the any-angle searches alone grew by up to 0.6 % (they can settle in another
//! corridor).

use crate::corners::Wedge;
use crate::roadmap::Roadmap;
use formation_control::vec2::Vec2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Most corner points for which a plan also searches their visibility graph: about 2000
/// random obstacles of the bench's kind. Measured (single plans, release build, random fields
/// of 100 m x 100 m): 1 to 2 ms a plan at 300 obstacles (about 1900 points), 12 to 41 ms at
/// 1000 (5566), 108 ms at 2000 (9602).
pub(crate) const MAX_VISIBILITY_POINTS: usize = 10_000;

/// Most line-of-sight tests of one visibility search: beyond them it gives up and the plan
/// keeps the any-angle searches' path, so that a map whose corner points all lie in the
/// search's ellipse (a maze, a long detour) cannot make a query slow. Measured (release, random
/// perfect mazes of 4 m cells, walls 0.2 m thick, corner to corner at 0.5 m): 20 x 20 cells
/// (1668 points, a 298 m path) 52 400 tests, 29 ms a plan; 25 x 25 (2642 points, 732 m) 236 900
/// tests, 111 ms; random fields of 1000 obstacles 15 600 to 30 200.
pub(crate) const MAX_VISIBILITY_CHECKS: usize = 300_000;

/// Most candidate edges one visibility search looks at (each expansion looks at every open
/// point of the ellipse, most of them rejected by the cones alone): the same guard for the
/// pairs that need no line-of-sight test. The 25 x 25 maze above looks at 6.5 M; a 30 x 30 one
/// (3876 points, a 954 m path) gives up here after about 0.2 s.
pub(crate) const MAX_VISIBILITY_PAIRS: usize = 10_000_000;

impl Roadmap {
    /// The shortest path from `start` to `goal` in the visibility graph of the corner points,
    /// if it is shorter than `bound` (m); None when the map has more than
    /// [`MAX_VISIBILITY_POINTS`] corner points, when no such path exists, or when the search
    /// would take more than [`MAX_VISIBILITY_CHECKS`] line-of-sight tests or look at more than
    /// [`MAX_VISIBILITY_PAIRS`] candidate edges. Every segment of the path has been tested at
    /// the roadmap's clearance.
    ///
    /// Only the corner points inside the ellipse `|start - p| + |p - goal| < bound` can lie on
    /// such a path (a path through `p` is at least that long), so the search runs over them
    /// alone: the same path as over all of them, at a fraction of the cost when the bound is
    /// near the straight line.
    pub(crate) fn search_visibility(&self, start: Vec2, goal: Vec2, bound: f64) -> Option<Vec<Vec2>> {
        self.search_visibility_within(start, goal, bound, (MAX_VISIBILITY_CHECKS, MAX_VISIBILITY_PAIRS))
    }

    /// [`Roadmap::search_visibility`] with at most `budget.0` line-of-sight tests and
    /// `budget.1` candidate edges.
    fn search_visibility_within(
        &self,
        start: Vec2,
        goal: Vec2,
        bound: f64,
        (max_checks, max_pairs): (usize, usize),
    ) -> Option<Vec<Vec2>> {
        let all = &self.corners.points;
        if all.len() > MAX_VISIBILITY_POINTS {
            return None;
        }
        // The nodes: the corner points in the ellipse, then the start and the goal; with each
        // its distance to the goal (the heuristic) and its cone (none for the start and goal).
        let mut points: Vec<(Vec2, f64)> = Vec::new();
        let mut wedges: Vec<Option<Wedge>> = Vec::new();
        for (&p, &w) in all.iter().zip(&self.corners.wedges) {
            let to_goal = (p - goal).norm();
            if (p - start).norm() + to_goal < bound {
                points.push((p, to_goal));
                wedges.push(Some(w));
            }
        }
        let n = points.len();
        points.push((start, (start - goal).norm()));
        points.push((goal, 0.0));
        wedges.extend([None, None]);
        let (s, t) = (n, n + 1);
        let mut g = vec![f64::INFINITY; n + 2];
        let mut parent = vec![usize::MAX; n + 2];
        let mut closed = vec![false; n + 2];
        let mut open = BinaryHeap::new();
        let mut checks = 0usize;
        let mut pairs = 0usize;
        g[s] = 0.0;
        // Non-negative f64 order as their bit patterns.
        open.push(Reverse((points[s].1.to_bits(), s)));
        while let Some(Reverse((key, u))) = open.pop() {
            if closed[u] || (g[u] + points[u].1).to_bits() != key {
                continue;
            }
            if u == t {
                let mut path = vec![goal];
                let mut k = t;
                while k != s {
                    k = parent[k];
                    path.push(points[k].0);
                }
                path.reverse();
                return Some(path);
            }
            closed[u] = true;
            let (pu, wu) = (points[u].0, wedges[u]);
            pairs += n + 2;
            if pairs > max_pairs {
                return None;
            }
            for v in 0..n + 2 {
                if closed[v] || v == s {
                    continue;
                }
                let (pv, hv) = points[v];
                // Only tangent segments: a shortest path bends at a corner point along a line
                // that supports its cone, and leaves the start or reaches the goal anyhow.
                let dir = pv - pu;
                if wu.is_some_and(|w| !w.supports(dir)) || wedges[v].is_some_and(|w| !w.supports(dir)) {
                    continue;
                }
                let gv = g[u] + dir.norm();
                if gv >= g[v] || gv + hv >= bound {
                    continue;
                }
                checks += 1;
                if checks > max_checks {
                    return None;
                }
                if !self.segment_is_clear(pu, pv) {
                    continue;
                }
                g[v] = gv;
                parent[v] = u;
                open.push(Reverse(((gv + hv).to_bits(), v)));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RoadmapConfig;
    use formation_config::map::{Bounds, Map, Obstacle};

    /// A wall across the middle with a door at its north end: the shortest path turns twice at
    /// the door's corner points.
    fn wall_map() -> Map {
        let wall = |x0: f64, y0: f64, x1: f64, y1: f64| Obstacle::Polygon {
            vertices: vec![Vec2::new(x0, y0), Vec2::new(x1, y0), Vec2::new(x1, y1), Vec2::new(x0, y1)],
        };
        Map {
            bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(20.0, 10.0) },
            obstacles: vec![wall(9.5, 0.0, 10.5, 7.0), Obstacle::Circle { center: Vec2::new(5.0, 8.5), radius: 0.5 }],
        }
    }

    #[test]
    fn the_search_goes_through_the_door_and_gives_up_beyond_its_budget() {
        let cfg = RoadmapConfig { clearance: 0.5, ..RoadmapConfig::default() };
        let roadmap = Roadmap::build(&wall_map(), &cfg).unwrap();
        let (start, goal) = (Vec2::new(2.0, 2.0), Vec2::new(18.0, 2.0));
        let path = roadmap.search_visibility(start, goal, f64::INFINITY).expect("a path through the door");
        assert_eq!((path[0], *path.last().unwrap()), (start, goal));
        // Over the wall's top (7 m) with the clearance, every segment clear.
        assert!(path.iter().any(|p| p.y > 7.5), "{path:?}");
        assert!(path.windows(2).all(|w| roadmap.segment_is_clear(w[0], w[1])));
        let length: f64 = path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        // Longer than the path over the wall's bare top corners (no path is shorter); at most
        // the path through the points 0.5 m above them (one that keeps the clearance) and what
        // the corner points add over the arcs: 2 r tan(d/2) - r d = 2.2 cm for each of the four
        // pieces of d = 45 degrees round the two corners.
        let over_corners = 2.0 * (Vec2::new(9.5, 7.0) - start).norm() + 1.0;
        let above_corners = 2.0 * (Vec2::new(9.5, 7.5) - start).norm() + 1.0;
        let excess = 4.0 * 0.5 * (2.0 * (std::f64::consts::PI / 8.0).tan() - std::f64::consts::PI / 4.0);
        assert!(length > over_corners && length <= above_corners + excess, "{length}: {over_corners}, {above_corners}");
        // Nothing shorter than a bound below any path, and nothing within a budget of one
        // line-of-sight test.
        assert!(roadmap.search_visibility(start, goal, over_corners).is_none());
        let unlimited = (usize::MAX, usize::MAX);
        assert!(roadmap.search_visibility_within(start, goal, f64::INFINITY, (1, usize::MAX)).is_none());
        // Nor within a budget of candidate edges smaller than one expansion's, while the whole
        // budget finds the same path as no budget.
        assert!(roadmap.search_visibility_within(start, goal, f64::INFINITY, (usize::MAX, 2)).is_none());
        assert_eq!(roadmap.search_visibility_within(start, goal, f64::INFINITY, unlimited), Some(path));
        // The plan still finds its way with the any-angle searches alone.
        assert!(roadmap.plan(start, goal).is_ok());
    }
}
