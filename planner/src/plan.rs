//! A plan: the sub-goals the leader drives through, from one roadmap query.

use crate::error::PlanError;
use crate::roadmap::Roadmap;
use crate::shortcut::{cut_corners, pull_taut, shortcut, slide_back};
use formation_control::vec2::Vec2;

/// Sweeps of [`pull_taut`] over the sub-goals.
const PULL_PASSES: usize = 3;
/// Bisection steps of each pull (the last one moves 1/64 of the way).
const PULL_DEPTH: usize = 6;

/// Rounds of [`cut_corners`] (each followed by [`pull_taut`]): each cuts a corner's excess
/// over the arc it goes round to about a quarter.
const CUT_ROUNDS: usize = 2;
/// Turns smaller than this are left alone by [`cut_corners`], rad (round a 1 m radius, a
/// single point at 0.1 rad costs 0.08 mm over the arc).
const CUT_MIN_TURN: f64 = 0.1;

/// Length of a polyline, m.
fn polyline_length(path: &[Vec2]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Shortest spacing of the points that shortcutting may turn at, m.
const MIN_STEP: f64 = 0.25;

/// `path` with extra points on every segment longer than `step`, evenly spaced.
fn densify(path: &[Vec2], step: f64) -> Vec<Vec2> {
    let mut out = Vec::with_capacity(path.len());
    for (i, &p) in path.iter().enumerate() {
        if let Some(&q) = path.get(i + 1) {
            let k = ((q - p).norm() / step).ceil().min(1e6) as usize;
            out.extend((0..k.max(1)).map(|j| p + (q - p) * (j as f64 / k.max(1) as f64)));
        } else {
            out.push(p);
        }
    }
    out
}

/// The answer to one query.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Sub-goals in driving order: the turning points left after line-of-sight shortcutting of
    /// the roadmap path (points on its edges, every `sample_spacing` or 0.25 m at least, may be
    /// turning points too), pulled taut and with their sharp corners cut (so off the roadmap, and
    /// several round one obstacle's arc). Excludes the start, ends with the goal; every one is inside the bounds
    /// with at least the required clearance. Just `[goal]` when the straight segment is clear
    /// (including when the start is the goal).
    pub subgoals: Vec<Vec2>,
    /// Length of the polyline start, sub-goals, m.
    pub length_m: f64,
    /// Smallest clearance along that polyline (exact), m; at least the required clearance.
    pub min_clearance_m: f64,
    /// The raw path before shortcutting, start and goal included: without a clearance weight
    /// the any-angle search's path (turning at roadmap nodes and corner points), with one the
    /// roadmap's least-cost path (A*).
    pub path: Vec<Vec2>,
    /// Search cost of `path`, µm: its length without a clearance weight, the least weighted
    /// cost along the roadmap with one.
    pub cost: u64,
}

impl Roadmap {
    /// Plans from `start` (for replanning: the leader's current position) to `goal`.
    ///
    /// The straight segment is used when it keeps the clearance; otherwise each end is linked
    /// to up to 8 of its nearest roadmap nodes by clear segments, and a search finds the raw
    /// path. Without a clearance weight it is an any-angle search (Lazy Theta*) over the roadmap
    /// and the corner points round the obstacles grown by the clearance ([`crate::corners`]):
    /// the corridor is chosen by the straight-line length of a path that may turn where
    /// shortest paths turn. It runs from the start, then from the goal for a path shorter than
    /// the first (the search fixes a node's parent when it first expands it, so the two
    /// directions can choose different corridors); both are shortened and the shorter is kept.
    /// On a map of at most 10 000 corner points, A* over
    /// their tangent visibility graph adds a third candidate ([`crate::visibility`]).
    /// With a weight, A* finds the roadmap's least weighted cost.
    /// Line-of-sight shortcutting (at the same clearance) leaves the turning points, each turn
    /// slides back along the path to the earliest point that still sees its neighbours, and
    /// the turns are pulled towards their neighbours' chords while the segments stay clear;
    /// then each sharp turn is split in two ([`cut_corners`]) and pulled taut again, twice, so
    /// that the path follows the arcs round the obstacles grown by the clearance.
    /// A query only reads the roadmap, so queries may run concurrently.
    ///
    /// Errors: [`PlanError::InvalidInput`] for a NaN or infinite coordinate,
    /// [`PlanError::StartOutOfBounds`] / [`PlanError::GoalOutOfBounds`],
    /// [`PlanError::StartBlocked`] / [`PlanError::GoalBlocked`] when an end is closer than the
    /// clearance to an obstacle or a side of the bounds, and [`PlanError::NoPath`]. Never panics.
    pub fn plan(&self, start: Vec2, goal: Vec2) -> Result<Plan, PlanError> {
        self.check_ends(start, goal)?;
        if self.segment_is_clear(start, goal) {
            return Ok(Plan {
                subgoals: vec![goal],
                length_m: (goal - start).norm(),
                min_clearance_m: self.index.segment_clearance(start, goal),
                path: vec![start, goal],
                cost: self.segment_cost(start, goal),
            });
        }
        let q = self.query(start, goal);
        let length_cost = |path: &[Vec2]| path.windows(2).map(|w| self.segment_cost(w[0], w[1])).sum::<u64>();
        // A pure-length search chooses the corridor by straight-line lengths (any-angle, turning
        // at roadmap nodes and at the corner points round the obstacles); a clearance-weighted
        // one by the weighted cost along the roadmap's edges (A*).
        let (path, cost, subgoals, length_m) = if self.cfg.clearance_weight == 0.0 {
            let forward = self.search_any_angle(&q, f64::INFINITY).ok_or_else(|| self.no_path(start, goal))?;
            let (subgoals, length_m) = self.shorten(start, &forward);
            let raw = polyline_length(&forward);
            let mut best = (length_cost(&forward), forward, subgoals, length_m);
            // The search fixes each node's parent when it first expands it, so the other
            // direction can find another corridor. It looks only for paths shorter than this
            // one (before shortening both), and the shorter after shortening is kept.
            if let Some(mut backward) = self.search_any_angle(&self.query(goal, start), raw)
                && polyline_length(&backward) < raw
            {
                backward.reverse();
                let (subgoals, length_m) = self.shorten(start, &backward);
                if length_m < best.3 {
                    best = (length_cost(&backward), backward, subgoals, length_m);
                }
            }
            // On a map with few corner points, the exact shortest path over them too (the
            // any-angle search can miss a corridor, see [`crate::visibility`]).
            if let Some(seen) = self.search_visibility(start, goal, raw) {
                let (subgoals, length_m) = self.shorten(start, &seen);
                if length_m < best.3 {
                    best = (length_cost(&seen), seen, subgoals, length_m);
                }
            }
            let (cost, path, subgoals, length_m) = best;
            (path, cost, subgoals, length_m)
        } else {
            let found = self.search_astar(&q).ok_or_else(|| self.no_path(start, goal))?;
            let (subgoals, length_m) = self.shorten(start, &found.path);
            (found.path, found.cost, subgoals, length_m)
        };
        let mut min_clearance_m = f64::INFINITY;
        let mut prev = start;
        for &p in &subgoals {
            min_clearance_m = min_clearance_m.min(self.index.segment_clearance(prev, p));
            prev = p;
        }
        Ok(Plan { subgoals, length_m, min_clearance_m, path, cost })
    }

    /// The sub-goals left of `path` (start included) after shortcutting, sliding back, pulling
    /// taut and cutting the corners at the roadmap's clearance, and the length of the polyline
    /// start, sub-goals.
    fn shorten(&self, start: Vec2, path: &[Vec2]) -> (Vec<Vec2>, f64) {
        let c = self.cfg.clearance;
        // Points along the long edges too, so that a shortcut may leave the roadmap mid-edge.
        let dense = densify(path, self.cfg.sample_spacing.max(MIN_STEP));
        let clear = |i: usize, j: usize| self.index.segment_is_clear(dense[i], dense[j], c);
        let mut keep = shortcut(dense.len(), clear);
        slide_back(&mut keep, |i| dense[i], clear);
        let mut subgoals: Vec<Vec2> = keep.iter().map(|&i| dense[i]).collect();
        let clear = |a: Vec2, b: Vec2| self.index.segment_is_clear(a, b, c);
        pull_taut(start, &mut subgoals, PULL_PASSES, PULL_DEPTH, clear);
        for _ in 0..CUT_ROUNDS {
            if !cut_corners(start, &mut subgoals, CUT_MIN_TURN, PULL_DEPTH, clear) {
                break;
            }
            pull_taut(start, &mut subgoals, PULL_PASSES, PULL_DEPTH, clear);
        }
        let mut length = 0.0;
        let mut prev = start;
        for &p in &subgoals {
            length += (p - prev).norm();
            prev = p;
        }
        (subgoals, length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn densify_keeps_the_corners_and_spacing() {
        let path = [Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 0.1)];
        let d = densify(&path, 0.25);
        assert_eq!(d.len(), 4 + 1 + 1);
        assert_eq!(d[0], path[0]);
        assert_eq!(d[4], path[1]);
        assert_eq!(*d.last().unwrap(), path[2]);
        assert!(d.windows(2).all(|w| (w[1] - w[0]).norm() <= 0.25 + 1e-12));
        assert_eq!(densify(&path[..1], 0.25), vec![path[0]]);
        assert!(densify(&[], 0.25).is_empty());
    }
}
