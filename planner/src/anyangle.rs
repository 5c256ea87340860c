//! Any-angle search over the roadmap (Lazy Theta*): the corridor chosen by the length of its
//! shortened path, not by the length of its Voronoi edges.
//!
//! A* over the roadmap minimises the length along the edges, which run midway between
//! obstacles; shortcutting afterwards cannot leave the corridor it chose, and in open sites that
//! corridor can be on the wrong side of an obstacle. Lazy Theta* relaxes each node's neighbours
//! from the node's own parent (a straight segment, assumed clear), and checks that line of sight
//! once, when the node is expanded; if it is blocked, the node takes the best expanded neighbour
//! as its parent instead (an edge of the roadmap, clear by construction). Every segment of the
//! result is thus a roadmap edge, an end's link, or a checked line of sight at the clearance.

use crate::roadmap::Roadmap;
use crate::search::{GOAL, Query, START};
use formation_control::vec2::Vec2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

impl Roadmap {
    /// The any-angle path from the query's start to its goal (start and goal included), or None
    /// when the goal cannot be reached through the roadmap.
    pub(crate) fn search_any_angle(&self, q: &Query) -> Option<Vec<Vec2>> {
        let n = self.nodes.len();
        let slot = |id: u32| match id {
            START => n,
            GOAL => n + 1,
            _ => id as usize,
        };
        let at = |id: u32| self.position(q, id);
        let mut g = vec![f64::INFINITY; n + 2];
        let mut parent = vec![u32::MAX; n + 2];
        let mut closed = vec![false; n + 2];
        let mut open = BinaryHeap::new();
        g[slot(START)] = 0.0;
        parent[slot(START)] = START;
        // Non-negative f64 order as their bit patterns.
        open.push(Reverse(((at(START) - q.goal).norm().to_bits(), START)));
        while let Some(Reverse((_, s))) = open.pop() {
            let si = slot(s);
            if closed[si] {
                continue;
            }
            let p = parent[si];
            if p != s && !self.segment_is_clear(at(p), at(s)) {
                // The assumed line of sight is blocked: the best expanded neighbour instead.
                let best = self
                    .predecessors(q, s)
                    .filter(|&m| closed[slot(m)])
                    .map(|m| (g[slot(m)] + (at(s) - at(m)).norm(), m))
                    .min_by(|a, b| a.0.total_cmp(&b.0))?;
                (g[si], parent[si]) = best;
            }
            closed[si] = true;
            if s == GOAL {
                let mut path = vec![q.goal];
                let mut k = s;
                while k != START {
                    k = parent[slot(k)];
                    path.push(at(k));
                }
                path.reverse();
                return Some(path);
            }
            let (p, gp) = (parent[si], g[slot(parent[si])]);
            for (m, _) in self.successors(q, s) {
                let mi = slot(m);
                if closed[mi] {
                    continue;
                }
                let candidate = gp + (at(m) - at(p)).norm();
                if candidate < g[mi] {
                    g[mi] = candidate;
                    parent[mi] = p;
                    open.push(Reverse(((candidate + (at(m) - q.goal).norm()).to_bits(), m)));
                }
            }
        }
        None
    }
}
