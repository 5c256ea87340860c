//! Line-of-sight shortcutting: from a polyline whose consecutive segments are clear, keep only the
//! turning points needed so that every remaining segment is still clear, then pull them taut.

use crate::geom::closest_on_segment;
use formation_control::vec2::{Vec2, cross};

/// Indices of the points of `path` kept as turning points, excluding the first and ending with
/// the last. `clear(i, j)` says whether the straight segment from point `i` to point `j` is
/// clear; it is assumed (never asked) for consecutive points.
///
/// From each kept point the last point is tried first; otherwise the next one is found by galloping (`i+2, i+4, i+8, ...`) until a
/// segment is blocked, then by bisection between the last clear and the first blocked probe, so
/// a path of `n` points with `k` turns costs `O(k log n)` clearance tests. Every returned segment
/// has been tested (or is an original segment).
pub(crate) fn shortcut(n: usize, mut clear: impl FnMut(usize, usize) -> bool) -> Vec<usize> {
    let mut out = Vec::new();
    if n < 2 {
        return out;
    }
    let last = n - 1;
    let mut i = 0;
    while i < last {
        // `lo` is reachable from `i`; `hi`, when set, is not.
        if i + 1 < last && clear(i, last) {
            out.push(last);
            break;
        }
        let mut lo = i + 1;
        let mut hi = None;
        let mut step = 2;
        while lo < last {
            let probe = (i + step).min(last);
            if clear(i, probe) {
                lo = probe;
                step *= 2;
            } else {
                hi = Some(probe);
                break;
            }
        }
        if let Some(mut hi) = hi {
            while hi - lo > 1 {
                let mid = lo + (hi - lo) / 2;
                if clear(i, mid) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
        }
        out.push(lo);
        i = lo;
    }
    out
}

/// Moves each turn of `keep` (from [`shortcut`], indices into a path of points `point`) back
/// along the path to the earliest point, found by bisection, that still sees both neighbouring
/// turns, when that shortens the polyline. The greedy shortcut turns at the *farthest* visible
/// point, which in a corridor is the corridor's far end rather than the corner that forces the
/// turn; this brings the turn back to the corner.
pub(crate) fn slide_back(
    keep: &mut [usize],
    point: impl Fn(usize) -> Vec2,
    mut clear: impl FnMut(usize, usize) -> bool,
) {
    for k in 0..keep.len().saturating_sub(1) {
        let a = if k == 0 { 0 } else { keep[k - 1] };
        let (b, c) = (keep[k], keep[k + 1]);
        // `hi` sees a and c; `lo` is not known to.
        let (mut lo, mut hi) = (a, b);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if clear(mid, c) && clear(a, mid) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let len = |j: usize| (point(j) - point(a)).norm() + (point(c) - point(j)).norm();
        if hi < b && len(hi) < len(b) {
            keep[k] = hi;
        }
    }
}

/// Pulls the polyline `start, points...` taut: each interior point moves towards the nearest
/// point of the segment joining its neighbours, as far as `clear` allows (found by bisection,
/// `depth` halvings), for `passes` sweeps. A point that reaches that segment is dropped. The
/// first and last points never move; every changed segment has been tested.
///
/// Greedy line-of-sight shortcutting turns at the *farthest* visible point, which can be far
/// past the obstacle that forces the turn (it follows a corridor to its end); pulling the turns
/// back towards the chord removes most of that detour.
pub(crate) fn pull_taut(
    start: Vec2,
    points: &mut Vec<Vec2>,
    passes: usize,
    depth: usize,
    mut clear: impl FnMut(Vec2, Vec2) -> bool,
) {
    for _ in 0..passes {
        let mut moved = false;
        let mut i = 0;
        while i + 1 < points.len() {
            let a = if i == 0 { start } else { points[i - 1] };
            let (b, c) = (points[i], points[i + 1]);
            let target = closest_on_segment(b, a, c);
            if (target - b).norm() < PULL_TOLERANCE {
                i += 1;
                continue;
            }
            if clear(a, target) && clear(target, c) {
                points.remove(i);
                moved = true;
                continue;
            }
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..depth {
                let mid = 0.5 * (lo + hi);
                let q = b + (target - b) * mid;
                if clear(a, q) && clear(q, c) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            if lo > 0.0 {
                points[i] = b + (target - b) * lo;
                moved = true;
            }
            i += 1;
        }
        if !moved {
            break;
        }
    }
}

/// Moves shorter than this are not worth a clearance test, m.
const PULL_TOLERANCE: f64 = 0.01;

/// Cuts the corners of the taut polyline `start, points...`: each interior point whose path
/// turns by more than `min_turn` (rad) is replaced by two, one on each of its segments, as far
/// from it (a fraction of the shorter segment, found by bisection, `depth` halvings) as keeps the
/// segment between them clear. Returns whether any corner was cut.
///
/// A taut polyline turns round an obstacle at a single point, outside the obstacle grown by the
/// clearance, while the shortest path follows that grown obstacle's arc: one point costs
/// `2 r tan(phi / 2) - r phi` over an arc of radius `r` and turn `phi` (0.43 m round a 1 m
/// radius at 90 deg). Two points cost about a quarter of that; cutting, pulling taut and cutting
/// again approaches the arc. The first and last points never move; every new segment has been
/// tested.
pub(crate) fn cut_corners(
    start: Vec2,
    points: &mut Vec<Vec2>,
    min_turn: f64,
    depth: usize,
    mut clear: impl FnMut(Vec2, Vec2) -> bool,
) -> bool {
    let mut cut = false;
    let mut i = 0;
    while i + 1 < points.len() {
        let a = if i == 0 { start } else { points[i - 1] };
        let (b, c) = (points[i], points[i + 1]);
        let (ab, bc) = (b - a, c - b);
        let turn = cross(&ab, &bc).atan2(ab.dot(&bc)).abs();
        if !turn.is_finite() || turn <= min_turn {
            i += 1;
            continue;
        }
        // The new points lie within the half of the shorter segment next to b.
        let reach = 0.5 * ab.norm().min(bc.norm());
        let (ua, uc) = (-ab.normalize(), bc.normalize());
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..depth {
            let mid = 0.5 * (lo + hi);
            if clear(b + ua * (reach * mid), b + uc * (reach * mid)) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        if lo * reach < PULL_TOLERANCE {
            i += 1;
            continue;
        }
        points[i] = b + ua * (reach * lo);
        points.insert(i + 1, b + uc * (reach * lo));
        cut = true;
        i += 2;
    }
    cut
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_collapses() {
        assert_eq!(shortcut(10, |_, _| true), vec![9]);
        assert_eq!(shortcut(2, |_, _| false), vec![1]);
        assert!(shortcut(1, |_, _| true).is_empty());
    }

    #[test]
    fn blocked_keeps_every_point() {
        assert_eq!(shortcut(5, |i, j| j == i + 1), vec![1, 2, 3, 4]);
    }

    #[test]
    fn one_corner() {
        // Points 0..=4 see each other, 4..=9 see each other, nothing crosses the corner at 4.
        let side = |k: usize| if k <= 4 { 0 } else { 1 };
        let clear = |i: usize, j: usize| side(i) == side(j) || i == 4 || j == 4;
        assert_eq!(shortcut(10, clear), vec![4, 9]);
    }

    #[test]
    fn pulling_taut_cuts_the_corridor_detour() {
        // A wall on x = 10 below y = 9 blocks the chord from the start to (20, 0); the turn at
        // (12, 14) is pulled down until the first leg grazes the wall's end, (12, 10.8).
        let blocked = |a: Vec2, b: Vec2| {
            if (a.x - 10.0) * (b.x - 10.0) > 0.0 || a.x == b.x {
                return false;
            }
            let t = (10.0 - a.x) / (b.x - a.x);
            a.y + t * (b.y - a.y) < 9.0
        };
        let start = Vec2::new(0.0, 0.0);
        let mut pts = vec![Vec2::new(12.0, 14.0), Vec2::new(20.0, 0.0)];
        pull_taut(start, &mut pts, 8, 20, |a, b| !blocked(a, b));
        assert_eq!(pts.len(), 2);
        assert!((pts[0].x - 12.0).abs() < 1e-9 && (pts[0].y - 10.8).abs() < 1e-3, "{pts:?}");
        assert_eq!(pts[1], Vec2::new(20.0, 0.0));
        // Nothing in the way: the turns go.
        let mut straight = vec![Vec2::new(5.0, 1.0), Vec2::new(7.0, 3.0), Vec2::new(8.0, 0.0)];
        pull_taut(start, &mut straight, 2, 8, |_, _| true);
        assert_eq!(straight, vec![Vec2::new(8.0, 0.0)]);
    }

    #[test]
    fn cutting_corners_follows_the_arc_round_a_disc() {
        // A disc of radius 1 at the origin; the path goes round it from (-3, 0) to (3, 0) over
        // one corner at (0, 3): 2 sqrt(18) = 8.49 m. The shortest is the two tangents, sqrt(8)
        // each, and the arc of 2 asin(1/3) between their tangent points: 6.34 m.
        let clear = |a: Vec2, b: Vec2| (closest_on_segment(Vec2::zeros(), a, b)).norm() >= 1.0;
        let start = Vec2::new(-3.0, 0.0);
        let mut pts = vec![Vec2::new(0.0, 3.0), Vec2::new(3.0, 0.0)];
        let length = |pts: &[Vec2]| {
            let mut prev = start;
            pts.iter().map(|&p| (p - std::mem::replace(&mut prev, p)).norm()).sum::<f64>()
        };
        let before = length(&pts);
        for _ in 0..4 {
            cut_corners(start, &mut pts, 0.05, 12, clear);
            pull_taut(start, &mut pts, 3, 12, clear);
        }
        let shortest = 2.0 * 8f64.sqrt() + 2.0 * (1.0f64 / 3.0).asin();
        let after = length(&pts);
        assert!(before > shortest + 1.0 && after < shortest * 1.005, "{before} -> {after} (shortest {shortest})");
        let mut prev = start;
        for &p in &pts {
            assert!(clear(prev, p), "a segment enters the disc: {pts:?}");
            prev = p;
        }
        // A straight path has no corner to cut.
        let mut straight = vec![Vec2::new(1.0, 0.0), Vec2::new(2.0, 0.0)];
        assert!(!cut_corners(start, &mut straight, 0.05, 12, |_, _| true));
    }

    #[test]
    fn sliding_back_brings_the_turn_to_the_corner() {
        // A corridor along y = 0 from x = 0 to x = 10 (points 0..=10), then up to (10, 5)
        // (points 11..=15). Only points with x <= 3 are hidden from the top: the greedy turn at
        // the far end (10, 0) slides back to (4, 0).
        let point = |i: usize| {
            if i <= 10 { Vec2::new(i as f64, 0.0) } else { Vec2::new(10.0, (i - 10) as f64) }
        };
        let clear = |i: usize, j: usize| {
            let (i, j) = (i.min(j), i.max(j));
            j <= 10 || i >= 4
        };
        let mut keep = shortcut(16, clear);
        assert_eq!(keep, vec![10, 15]);
        slide_back(&mut keep, point, clear);
        assert_eq!(keep, vec![4, 15]);
        // Another visibility: only from x >= 6.
        let mut keep = vec![10, 15];
        let see = |i: usize, j: usize| {
            let (i, j) = (i.min(j), i.max(j));
            j <= 10 || (i >= 6 && j == 15) || i >= 10
        };
        slide_back(&mut keep, point, see);
        assert_eq!(keep, vec![6, 15]);
    }
}
