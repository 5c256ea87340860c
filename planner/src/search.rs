//! One query on the roadmap: validating the start and goal, linking them to the roadmap with
//! collision-free segments, and the minimum-cost search (A*, with Dijkstra as a reference).

use crate::error::{Endpoint, PlanError};
use crate::roadmap::{COST_SCALE, MAX_HEURISTIC, Roadmap};
use formation_control::vec2::Vec2;

/// Virtual node id of the start.
pub(crate) const START: u32 = u32::MAX - 1;
/// Virtual node id of the goal.
pub(crate) const GOAL: u32 = u32::MAX;

/// Roadmap nodes linked to each query end, at most.
const MAX_LINKS: usize = 8;
/// Once one link is found, stop after this many candidates.
const ENOUGH_TESTS: usize = 32;
/// Give up linking after this many candidates without a clear segment.
const MAX_TESTS: usize = 512;
/// Candidates this close to an already linked node are skipped, m.
const SAME_NODE: f64 = 1e-6;

/// The search graph of one query: the roadmap plus the start and goal and their links.
#[derive(Debug)]
pub(crate) struct Query {
    pub start: Vec2,
    pub goal: Vec2,
    /// Roadmap nodes reachable from the start, with the segment costs.
    start_links: Vec<(u32, u64)>,
    /// Roadmap nodes from which the goal is reachable, with the segment costs.
    goal_links: Vec<(u32, u64)>,
    /// Cost of the straight segment start-goal, when it is clear.
    direct: Option<u64>,
}

/// What a query found.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Found {
    /// Start, roadmap nodes, goal.
    pub path: Vec<Vec2>,
    /// Search cost, µm (length weighted by low clearance).
    pub cost: u64,
}

impl Roadmap {
    /// Checks one end of a query: finite, inside the bounds, and not blocked.
    fn check_end(&self, p: Vec2, which: Endpoint) -> Result<(), PlanError> {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(PlanError::InvalidInput { which, x: p.x, y: p.y });
        }
        let b = self.bounds();
        if !b.contains(p) {
            let (min, max) = (b.min, b.max);
            return Err(match which {
                Endpoint::Start => PlanError::StartOutOfBounds { point: p, min, max },
                Endpoint::Goal => PlanError::GoalOutOfBounds { point: p, min, max },
            });
        }
        let clearance = self.clearance_at(p);
        let required = self.cfg.clearance;
        if clearance.is_nan() || clearance < required {
            return Err(match which {
                Endpoint::Start => PlanError::StartBlocked { point: p, clearance, required },
                Endpoint::Goal => PlanError::GoalBlocked { point: p, clearance, required },
            });
        }
        Ok(())
    }

    /// Validates both ends (start first, then goal).
    pub(crate) fn check_ends(&self, start: Vec2, goal: Vec2) -> Result<(), PlanError> {
        self.check_end(start, Endpoint::Start)?;
        self.check_end(goal, Endpoint::Goal)
    }

    /// The error for an unreachable goal.
    pub(crate) fn no_path(&self, start: Vec2, goal: Vec2) -> PlanError {
        PlanError::NoPath { start, goal, clearance: self.cfg.clearance }
    }

    /// Up to [`MAX_LINKS`] nearest roadmap nodes that `p` reaches by a clear segment, with costs.
    fn links(&self, p: Vec2) -> Vec<(u32, u64)> {
        let mut links: Vec<(u32, u64)> = Vec::new();
        if self.nodes.is_empty() {
            return links;
        }
        let grid = &self.node_grid;
        let (cx, cy) = grid.cell_of(p);
        let (nx, ny) = grid.dims();
        let s = grid.cell_size();
        let max_ring = cx.max(nx - 1 - cx).max(cy).max(ny - 1 - cy);
        let mut pending: Vec<(f64, u32)> = Vec::new();
        let mut tested = 0;
        for ring in 0..=max_ring {
            let (y0, y1) = (cy.saturating_sub(ring), (cy + ring).min(ny - 1));
            let (x0, x1) = (cx.saturating_sub(ring), (cx + ring).min(nx - 1));
            for iy in y0..=y1 {
                let edge_row = iy + ring == cy || iy == cy + ring;
                let mut visit = |ix: usize| {
                    for &n in grid.items(ix, iy) {
                        pending.push(((self.nodes[n as usize] - p).norm(), n));
                    }
                };
                if edge_row {
                    (x0..=x1).for_each(&mut visit);
                } else {
                    if cx >= ring {
                        visit(cx - ring);
                    }
                    if ring > 0 && cx + ring < nx {
                        visit(cx + ring);
                    }
                }
            }
            // Nearest last. Nodes of the next rings are at least `ring * s` away.
            pending.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
            let safe = if ring == max_ring { f64::INFINITY } else { ring as f64 * s };
            while let Some(&(d, n)) = pending.last() {
                if d > safe {
                    break;
                }
                pending.pop();
                let q = self.nodes[n as usize];
                if links.iter().any(|&(m, _)| (self.nodes[m as usize] - q).norm() < SAME_NODE) {
                    continue;
                }
                tested += 1;
                if self.segment_is_clear(p, q) {
                    links.push((n, self.segment_cost(p, q)));
                }
                let enough = !links.is_empty() && (links.len() >= MAX_LINKS || tested >= ENOUGH_TESTS);
                if enough || tested >= MAX_TESTS {
                    return links;
                }
            }
        }
        links
    }

    /// The search graph of a query whose ends are valid.
    pub(crate) fn query(&self, start: Vec2, goal: Vec2) -> Query {
        let direct = self.segment_is_clear(start, goal).then(|| self.segment_cost(start, goal));
        Query { start, goal, start_links: self.links(start), goal_links: self.links(goal), direct }
    }

    pub(crate) fn position(&self, q: &Query, n: u32) -> Vec2 {
        match n {
            START => q.start,
            GOAL => q.goal,
            _ if (n as usize) < self.nodes.len() => self.nodes[n as usize],
            _ => self.corners.points[n as usize - self.nodes.len()],
        }
    }

    pub(crate) fn successors<'a>(&'a self, q: &'a Query, n: u32) -> impl Iterator<Item = (u32, u64)> + 'a {
        let (base, to_goal): (&[(u32, u64)], Option<u64>) = match n {
            START => (&q.start_links, q.direct),
            GOAL => (&[], None),
            _ => (self.neighbours(n), q.goal_links.iter().find(|&&(m, _)| m == n).map(|&(_, c)| c)),
        };
        base.iter().copied().chain(to_goal.map(|c| (GOAL, c)))
    }

    /// The nodes that have `n` among their successors (the graph is undirected but for the
    /// ends' links, which only leave the start and only enter the goal).
    pub(crate) fn predecessors<'a>(&'a self, q: &'a Query, n: u32) -> impl Iterator<Item = u32> + 'a {
        let (base, from_start): (&[(u32, u64)], bool) = match n {
            START => (&[], false),
            GOAL => (&q.goal_links, q.direct.is_some()),
            _ => (self.neighbours(n), q.start_links.iter().any(|&(m, _)| m == n)),
        };
        base.iter().map(|&(m, _)| m).chain(from_start.then_some(START))
    }

    /// Straight-line distance to the goal in µm, rounded down with a little slack for rounding:
    /// never above the remaining cost, so A* stays optimal. (The conversion of a non-negative
    /// number truncates: the floor, without a call to `floor`.)
    fn heuristic(&self, q: &Query, n: u32) -> u64 {
        let d = (self.position(q, n) - q.goal).norm() * COST_SCALE;
        ((d * (1.0 - 1e-9)) as u64).min(MAX_HEURISTIC)
    }

    fn found(&self, q: &Query, ids: Vec<u32>, cost: u64) -> Found {
        Found { path: ids.into_iter().map(|n| self.position(q, n)).collect(), cost }
    }

    /// Minimum-cost path by A*.
    pub(crate) fn search_astar(&self, q: &Query) -> Option<Found> {
        let (ids, cost) =
            pathfinding::prelude::astar(&START, |&n| self.successors(q, n), |&n| self.heuristic(q, n), |&n| n == GOAL)?;
        Some(self.found(q, ids, cost))
    }

    /// Minimum-cost path by Dijkstra (the reference for A*).
    pub(crate) fn search_dijkstra(&self, q: &Query) -> Option<Found> {
        let (ids, cost) = pathfinding::prelude::dijkstra(&START, |&n| self.successors(q, n), |&n| n == GOAL)?;
        Some(self.found(q, ids, cost))
    }

    /// Cost (µm, length weighted by low clearance) of the minimum-cost path from `start` to
    /// `goal` through the roadmap (or straight, when clear), found by A*. The same checks and
    /// errors as [`Roadmap::plan`].
    pub fn astar_cost(&self, start: Vec2, goal: Vec2) -> Result<u64, PlanError> {
        self.check_ends(start, goal)?;
        let q = self.query(start, goal);
        self.search_astar(&q).map(|f| f.cost).ok_or_else(|| self.no_path(start, goal))
    }

    /// The same cost as [`Roadmap::astar_cost`], found by Dijkstra's algorithm on the same graph:
    /// a reference to check A* against.
    pub fn dijkstra_cost(&self, start: Vec2, goal: Vec2) -> Result<u64, PlanError> {
        self.check_ends(start, goal)?;
        let q = self.query(start, goal);
        self.search_dijkstra(&q).map(|f| f.cost).ok_or_else(|| self.no_path(start, goal))
    }
}
