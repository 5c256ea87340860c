//! A visibility-graph search over the corner points, for maps with few of them.
//!
//! The any-angle search ([`crate::anyangle`]) may only take as a parent the parent of the node
//! it expands from, so it can miss a corridor whose shortest path turns at corner points its
//! parents' chain never sees (measured: a 3-obstacle site whose path went round the wrong side
//! of a disc, 1.9 % longer than the shortest). Where the map has at most
//! [`MAX_VISIBILITY_POINTS`] corner points, a plan also runs A* over the complete visibility graph
//! of start, goal and corner points: every pair joined by a segment that keeps the clearance is
//! an edge. The corner points lie on polygons circumscribed about the arcs that shortest paths
//! follow round the obstacles grown by the clearance, so this graph holds a path in the
//! shortest path's corridor, whatever the roadmap's shape.

use crate::roadmap::Roadmap;
use formation_control::vec2::Vec2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Most corner points for which a plan also searches their visibility graph (A* relaxes up to
/// this many edges per expansion, each tested for a clear segment only when it would improve a
/// path shorter than the bound): about 50 random obstacles, where it costs about 0.1 ms; 100
/// have about 700 points, and their query keeps within its 0.5 ms without it.
pub(crate) const MAX_VISIBILITY_POINTS: usize = 400;

impl Roadmap {
    /// The shortest path from `start` to `goal` in the visibility graph of the corner points,
    /// if it is shorter than `bound` (m); None when the map has more than
    /// [`MAX_VISIBILITY_POINTS`] corner points or no such path exists. Every segment of the path
    /// has been tested at the roadmap's clearance.
    pub(crate) fn search_visibility(&self, start: Vec2, goal: Vec2, bound: f64) -> Option<Vec<Vec2>> {
        let points = &self.corners.points;
        let n = points.len();
        if n > MAX_VISIBILITY_POINTS {
            return None;
        }
        // Ids: the corner points, then the start (n) and the goal (n + 1).
        let (s, t) = (n, n + 1);
        let at = |i: usize| match i {
            _ if i < n => points[i],
            _ if i == s => start,
            _ => goal,
        };
        let h = |i: usize| (at(i) - goal).norm();
        let mut g = vec![f64::INFINITY; n + 2];
        let mut parent = vec![usize::MAX; n + 2];
        let mut closed = vec![false; n + 2];
        let mut open = BinaryHeap::new();
        g[s] = 0.0;
        // Non-negative f64 order as their bit patterns.
        open.push(Reverse((h(s).to_bits(), s)));
        while let Some(Reverse((key, u))) = open.pop() {
            if closed[u] || (g[u] + h(u)).to_bits() != key {
                continue;
            }
            if u == t {
                let mut path = vec![goal];
                let mut k = t;
                while k != s {
                    k = parent[k];
                    path.push(at(k));
                }
                path.reverse();
                return Some(path);
            }
            closed[u] = true;
            let pu = at(u);
            for v in 0..n + 2 {
                if closed[v] || v == s {
                    continue;
                }
                let gv = g[u] + (at(v) - pu).norm();
                if gv >= g[v] || gv + h(v) >= bound || !self.segment_is_clear(pu, at(v)) {
                    continue;
                }
                g[v] = gv;
                parent[v] = u;
                open.push(Reverse(((gv + h(v)).to_bits(), v)));
            }
        }
        None
    }
}
