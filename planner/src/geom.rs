//! Exact distance primitives between points, segments and discs (no allocation, no spatial index).

use formation_control::vec2::{Vec2, cross};

/// Squared distance from `p` to the closed segment `a-b` (a point when `a == b`).
#[inline]
fn point_segment_distance2(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    (closest_on_segment(p, a, b) - p).norm_squared()
}

/// The point of the closed segment `a-b` nearest to `p`.
#[inline]
pub fn closest_on_segment(p: Vec2, a: Vec2, b: Vec2) -> Vec2 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 { ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    a + ab * t
}

/// Distance from `p` to the closed segment `a-b` (a point when `a == b`).
#[inline]
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    point_segment_distance2(p, a, b).sqrt()
}

/// True when the closed segments `a-b` and `c-d` cross at an interior point of both (a strict
/// crossing; touching and collinear overlaps are caught by the endpoint distances instead).
#[inline]
fn segments_cross(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> bool {
    let d1 = cross(&(b - a), &(c - a));
    let d2 = cross(&(b - a), &(d - a));
    let d3 = cross(&(d - c), &(a - c));
    let d4 = cross(&(d - c), &(b - c));
    ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
}

/// Distance between the closed segments `a-b` and `c-d` (0 when they touch or cross).
#[inline]
pub fn segment_segment_distance(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> f64 {
    if segments_cross(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance2(a, c, d)
        .min(point_segment_distance2(b, c, d))
        .min(point_segment_distance2(c, a, b))
        .min(point_segment_distance2(d, a, b))
        .sqrt()
}

/// Distance from the segment `a-b` to the disc of `center` and `radius` (0 when it enters the disc).
#[inline]
pub fn segment_disc_distance(a: Vec2, b: Vec2, center: Vec2, radius: f64) -> f64 {
    (point_segment_distance(center, a, b) - radius).max(0.0)
}

/// Squared distance between the axis-aligned boxes `[lo1, hi1]` and `[lo2, hi2]` (0 when they
/// overlap).
#[inline]
pub fn box_box_distance2(lo1: Vec2, hi1: Vec2, lo2: Vec2, hi2: Vec2) -> f64 {
    let dx = (lo1.x - hi2.x).max(lo2.x - hi1.x).max(0.0);
    let dy = (lo1.y - hi2.y).max(lo2.y - hi1.y).max(0.0);
    dx * dx + dy * dy
}

/// Distance between a point and an axis-aligned box `[lo, hi]` (0 inside).
#[inline]
pub fn point_box_distance(p: Vec2, lo: Vec2, hi: Vec2) -> f64 {
    let dx = (lo.x - p.x).max(0.0).max(p.x - hi.x);
    let dy = (lo.y - p.y).max(0.0).max(p.y - hi.y);
    dx.hypot(dy)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    #[test]
    fn point_segment() {
        assert!((point_segment_distance(v(1.0, 1.0), v(0.0, 0.0), v(2.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance(v(3.0, 0.0), v(0.0, 0.0), v(2.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance(v(3.0, 4.0), v(0.0, 0.0), v(0.0, 0.0)) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn segment_segment() {
        // Crossing.
        assert_eq!(segment_segment_distance(v(0.0, 0.0), v(2.0, 2.0), v(0.0, 2.0), v(2.0, 0.0)), 0.0);
        // Parallel, 1 apart.
        let d = segment_segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(0.0, 1.0), v(2.0, 1.0));
        assert!((d - 1.0).abs() < 1e-12);
        // T touching.
        assert_eq!(segment_segment_distance(v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.0), v(1.0, 3.0)), 0.0);
        // Skew, endpoint to endpoint.
        let d = segment_segment_distance(v(0.0, 0.0), v(1.0, 0.0), v(4.0, 4.0), v(5.0, 9.0));
        assert!((d - 5.0).abs() < 1e-12);
    }

    #[test]
    fn disc_and_box() {
        assert!((segment_disc_distance(v(-5.0, 3.0), v(5.0, 3.0), v(0.0, 0.0), 1.0) - 2.0).abs() < 1e-12);
        assert_eq!(segment_disc_distance(v(-5.0, 0.5), v(5.0, 0.5), v(0.0, 0.0), 1.0), 0.0);
        assert_eq!(point_box_distance(v(0.5, 0.5), v(0.0, 0.0), v(1.0, 1.0)), 0.0);
        assert!((point_box_distance(v(4.0, 5.0), v(0.0, 0.0), v(1.0, 1.0)) - 5.0).abs() < 1e-12);
        assert_eq!(box_box_distance2(v(0.0, 0.0), v(2.0, 2.0), v(1.0, 1.0), v(3.0, 3.0)), 0.0);
        let d = box_box_distance2(v(0.0, 0.0), v(1.0, 1.0), v(4.0, 5.0), v(6.0, 6.0));
        assert!((d - 25.0).abs() < 1e-12);
        assert!((box_box_distance2(v(4.0, 5.0), v(6.0, 6.0), v(0.0, 0.0), v(1.0, 1.0)) - 25.0).abs() < 1e-12);
    }
}
