//! Repair of the Voronoi edges that the sampling put just below the clearance: their ends are
//! moved onto the exact medial axis (the ridge of the clearance), and the segment between them
//! is split at retracted midpoints until every piece keeps the clearance.
//!
//! The sampled diagram strays from the true one by up to about `h^2 / (8 w)` in a passage of
//! width `w` (sample spacing `h`): 10 mm in a 3 m passage at `h = 0.5 m`, so a passage only a
//! millimetre wider than twice the clearance would read as closed. The true medial axis of such
//! a passage keeps the clearance, and so do straight pieces between its points once they are
//! short enough (a chord of length `L` of a ridge of curvature `k` strays by `L^2 k / 8`). Only
//! edges within [`slack`] of the clearance are repaired; every piece added is checked exactly,
//! so the repair can add passages but never an unsafe edge.

use crate::index::ObstacleIndex;
use crate::voronoi::Diagram;
use formation_control::vec2::Vec2;
use std::collections::HashMap;

/// Times an edge is halved at most (a 0.25 m Voronoi edge becomes pieces of 16 mm).
const MAX_SPLITS: u32 = 4;

/// Newton steps of the retraction at most (two or three suffice: exact in one for a straight
/// boundary across the passage, quadratic for a disc).
const NEWTON_STEPS: u32 = 8;

/// The retraction stops when the clearances from both sides agree this closely, m.
const RIDGE_TOLERANCE: f64 = 1e-9;

/// How far below the clearance a Voronoi edge may be and still be repaired, m: four times the
/// sampling's displacement in the narrowest passage that admits the clearance (`w = 2 c`),
/// within `[1 mm, c / 2]`.
pub(crate) fn slack(spacing: f64, clearance: f64) -> f64 {
    (spacing * spacing / (4.0 * clearance)).clamp(1e-3, 0.5 * clearance)
}

/// The point of the medial axis that `p` reaches by moving straight away from its nearest
/// boundary point (the retraction of the generalized Voronoi diagram), if that is within
/// `reach`; `p` itself when it is inside an obstacle, already on the ridge, or farther than
/// `reach` from it. With the point comes its clearance as the retraction measured it (exact up
/// to [`RIDGE_TOLERANCE`]).
///
/// Along the ray from the nearest boundary point through `p`, the distance to that point grows
/// as the step `t`; the ridge is where it meets the distance to the nearest boundary ahead
/// (whose nearest point lies in the ray's direction). Their difference is solved for by
/// Newton's method, its slope being the ray's direction against the direction from the point
/// ahead.
pub(crate) fn retract(index: &ObstacleIndex, p: Vec2, reach: f64) -> (Vec2, f64) {
    let f0 = index.point_clearance(p);
    if !(f0 > 0.0 && f0.is_finite() && reach > 0.0) {
        return (p, f0);
    }
    let Some((d0, q0)) = index.nearest_boundary_point(p, f0 * (1.0 + 1e-9) + 1e-12) else { return (p, f0) };
    if d0.is_nan() || d0 <= 0.0 {
        return (p, f0);
    }
    let away = (p - q0) / d0;
    let range = f0 + 2.0 * reach;
    let mut t = 0.0;
    for _ in 0..NEWTON_STEPS {
        let x = p + away * t;
        let ahead = index.nearest_boundary_point_where(x, range, |q| (q - x).dot(&away) > 0.0);
        let Some((d, q)) = ahead else { return (p, f0) };
        let gap = d - (f0 + t);
        if gap.abs() <= RIDGE_TOLERANCE {
            return (x, d.min(f0 + t));
        }
        let slope = away.dot(&((x - q) / d)) - 1.0;
        if slope.is_nan() || slope >= -1e-12 {
            return (p, f0);
        }
        t -= gap / slope;
        if !(t >= 0.0 && t <= reach) {
            return (p, f0);
        }
    }
    (p, f0)
}

/// Adds to `out` the repaired versions of the `near_misses` (pairs of Voronoi vertices, as
/// indices into `centres`, whose edge fell short of `clearance` by at most `slack`).
///
/// Each vertex is retracted once; the retracted vertex becomes a node, linked to the original
/// vertex when that is a node of the roadmap (`node_of[f]`, `u32::MAX` if not) and the link
/// keeps the clearance. An edge whose retracted ends keep the clearance is added as a chain of
/// pieces split at retracted midpoints, if some chain of at most `2^MAX_SPLITS` pieces keeps it.
pub(crate) fn repair(
    near_misses: &[(usize, usize)],
    centres: &[Vec2],
    node_of: &[u32],
    index: &ObstacleIndex,
    clearance: f64,
    slack: f64,
    out: &mut Diagram,
) {
    let reach = 2.0 * slack;
    let mut moved: HashMap<usize, Option<u32>> = HashMap::new();
    let mut node = |f: usize, out: &mut Diagram| -> Option<u32> {
        *moved.entry(f).or_insert_with(|| {
            // The retraction's own estimate filters; every edge's clearance is exact.
            let (p, estimate) = retract(index, centres[f], reach);
            if estimate.is_nan() || estimate < clearance {
                return None;
            }
            let id = out.nodes.len() as u32;
            out.nodes.push(p);
            if node_of[f] != u32::MAX {
                let c = index.segment_clearance(centres[f], p);
                if c >= clearance {
                    out.edges.push((node_of[f], id, c));
                }
            }
            Some(id)
        })
    };
    let mut pieces = Vec::new();
    for &(fa, fb) in near_misses {
        let (Some(a), Some(b)) = (node(fa, out), node(fb, out)) else { continue };
        if a == b {
            continue;
        }
        let (pa, pb) = (out.nodes[a as usize], out.nodes[b as usize]);
        pieces.clear();
        if !split(index, pa, pb, clearance, reach, MAX_SPLITS, &mut pieces) {
            continue;
        }
        // Each piece's end and exact clearance; the last ends at b.
        let mut prev = a;
        for (k, &(p, c)) in pieces.iter().enumerate() {
            let id = if k + 1 == pieces.len() {
                b
            } else {
                out.nodes.push(p);
                out.nodes.len() as u32 - 1
            };
            out.edges.push((prev, id, c));
            prev = id;
        }
    }
}

/// True when `a-b` keeps `clearance`, or halves of it do, split at retracted midpoints up to
/// `splits` times; each piece's end and exact clearance are appended to `pieces` in order from
/// `a` (the last piece ends at `b`).
fn split(
    index: &ObstacleIndex,
    a: Vec2,
    b: Vec2,
    clearance: f64,
    reach: f64,
    splits: u32,
    pieces: &mut Vec<(Vec2, f64)>,
) -> bool {
    let c = index.segment_clearance(a, b);
    if c >= clearance {
        pieces.push((b, c));
        return true;
    }
    if splits == 0 {
        return false;
    }
    let (m, estimate) = retract(index, (a + b) * 0.5, reach);
    if estimate.is_nan() || estimate < clearance {
        return false;
    }
    let mark = pieces.len();
    let ok = split(index, a, m, clearance, reach, splits - 1, pieces)
        && split(index, m, b, clearance, reach, splits - 1, pieces);
    if !ok {
        pieces.truncate(mark);
    }
    ok
}
