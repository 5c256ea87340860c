//! Any-angle search over the roadmap (Lazy Theta*): the corridor chosen by the length of its
//! shortened path, not by the length of its Voronoi edges.
//!
//! A* over the roadmap minimises the length along the edges, which run midway between
//! obstacles; shortcutting afterwards cannot leave the corridor it chose, and in open sites that
//! corridor can be on the wrong side of an obstacle. Lazy Theta* relaxes each node's neighbours
//! from the node's own parent (a straight segment, assumed clear), and checks that line of sight
//! once, when the node is expanded; if it is blocked, the node takes the best expanded neighbour
//! as its parent instead (an edge of the roadmap, clear by construction, or a corner point's
//! link once it is checked). Every segment of the result is thus a roadmap edge, an end's link,
//! or a checked line of sight at the clearance.
//!
//! Turning only at roadmap nodes, which lie midway between obstacles, the search reads a corridor
//! that passes close by a vertex as longer than it is. The corner points ([`crate::corners`]) are
//! search nodes too: linked to their nearest roadmap nodes and their neighbours round the same
//! obstacle, they let the path turn where a shortest path turns. On the random sites of the tests
//! they took the median ratio to the exact shortest path from 1.0085 to 1.0001.

use crate::roadmap::Roadmap;
use crate::search::{GOAL, Query, START};
use formation_control::vec2::Vec2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A neighbour in the any-angle search: its id, and whether the segment to it is known to be
/// clear (a roadmap edge or an end's link) or must be checked (a corner point's link).
type Linked = (u32, bool);

impl Roadmap {
    /// Whether `s` is on the roadmap (a node, the start or the goal), and the corner points it
    /// is linked to.
    fn corner_links(&self, s: u32) -> (bool, &[u32]) {
        let n = self.nodes.len();
        match s {
            START | GOAL => (true, &[]),
            _ if (s as usize) < n => (true, self.corners.of_node(s as usize)),
            _ => (false, self.corners.links(s as usize - n)),
        }
    }

    /// The neighbours of `s` in the any-angle search: its roadmap edges, its corner points
    /// ([`crate::corners`]), the goal when linked.
    fn any_successors<'a>(&'a self, q: &'a Query, s: u32) -> impl Iterator<Item = u32> + 'a {
        let (on_roadmap, corners) = self.corner_links(s);
        let roadmap = on_roadmap.then(|| self.successors(q, s).map(|(m, _)| m));
        roadmap.into_iter().flatten().chain(corners.iter().copied())
    }

    /// The nodes from which the search may have reached `s`, each with whether that segment is
    /// known to be clear.
    fn any_predecessors<'a>(&'a self, q: &'a Query, s: u32) -> impl Iterator<Item = Linked> + 'a {
        let (on_roadmap, corners) = self.corner_links(s);
        let roadmap = on_roadmap.then(|| self.predecessors(q, s).map(|m| (m, true)));
        roadmap.into_iter().flatten().chain(corners.iter().map(|&m| (m, false)))
    }

    /// The any-angle path from the query's start to its goal (start and goal included), or None
    /// when the goal cannot be reached through the roadmap by a path of at most `bound` m (the
    /// search leaves out the nodes that only a longer path could pass).
    pub(crate) fn search_any_angle(&self, q: &Query, bound: f64) -> Option<Vec<Vec2>> {
        let n = self.nodes.len() + self.corners.points.len();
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
        while let Some(Reverse((key, s))) = open.pop() {
            let si = slot(s);
            if closed[si] || g[si] == f64::INFINITY {
                continue;
            }
            // A stale entry (the node was relaxed again since).
            if (g[si] + (at(s) - q.goal).norm()).to_bits() != key {
                continue;
            }
            let p = parent[si];
            if p != s && !self.segment_is_clear(at(p), at(s)) {
                // The assumed line of sight is blocked: the best expanded neighbour instead (a
                // corner point's link only once its segment is checked; of a node with more
                // than 16 such links, the first 16 are tried).
                let mut best: Option<(f64, u32)> = None;
                let mut unchecked: [(f64, u32); 16] = [(f64::INFINITY, u32::MAX); 16];
                let mut n_unchecked = 0;
                for (m, known) in self.any_predecessors(q, s) {
                    if !closed[slot(m)] {
                        continue;
                    }
                    let value = g[slot(m)] + (at(s) - at(m)).norm();
                    if known {
                        if best.is_none_or(|b| value < b.0) {
                            best = Some((value, m));
                        }
                    } else if n_unchecked < unchecked.len() {
                        unchecked[n_unchecked] = (value, m);
                        n_unchecked += 1;
                    }
                }
                for &(value, m) in &unchecked[..n_unchecked] {
                    if best.is_none_or(|b| value < b.0) && self.segment_is_clear(at(m), at(s)) {
                        best = Some((value, m));
                    }
                }
                let Some(best) = best else {
                    // Not reachable from what is expanded: it waits for another relaxation.
                    (g[si], parent[si]) = (f64::INFINITY, u32::MAX);
                    continue;
                };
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
            for m in self.any_successors(q, s) {
                let mi = slot(m);
                if closed[mi] {
                    continue;
                }
                let candidate = gp + (at(m) - at(p)).norm();
                let f = candidate + (at(m) - q.goal).norm();
                if candidate < g[mi] && f <= bound {
                    g[mi] = candidate;
                    parent[mi] = p;
                    open.push(Reverse((f.to_bits(), m)));
                }
            }
        }
        None
    }
}
