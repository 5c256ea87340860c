//! The filter's quadratic program: the point nearest to a target inside a disc and a fixed
//! number of half-planes, in two variables, solved exactly and without allocation.
//!
//! `minimise |q - target|^2  subject to  |q| <= radius,  n_k . q <= b_k  (|n_k| = 1)`.
//!
//! The incremental method of Seidel's linear programming, as RVO2 (van den Berg et al.,
//! "Reciprocal n-body collision avoidance", 2011) uses it for exactly this problem: start from
//! the target clipped to the disc; add the half-planes one by one; when the current optimum
//! violates the new one, the new optimum lies on its line, which is a one-dimensional problem
//! against the disc and the half-planes added before. For a strictly convex objective this is
//! exact, and an empty one-dimensional problem proves the whole problem infeasible. Worst case
//! `O(n^2)` dot products for `n` half-planes (a few hundred for the filter's 24).

use crate::vec2::Vec2;

/// A half-plane `normal . q <= offset` with a unit `normal`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    /// Unit outward normal.
    pub normal: Vec2,
    /// Offset: the half-plane holds the points whose component along `normal` is at most this.
    pub offset: f64,
}

impl HalfPlane {
    /// `a . q <= b` with any non-zero `a`, normalised; `None` for a zero or non-finite `a`.
    pub fn new(a: Vec2, b: f64) -> Option<Self> {
        let n = a.norm();
        (n > 0.0 && n.is_finite() && b.is_finite()).then(|| Self { normal: a / n, offset: b / n })
    }

    /// How far `q` lies outside (positive) or inside (negative), along the normal.
    #[inline]
    pub fn violation(&self, q: Vec2) -> f64 {
        self.normal.dot(&q) - self.offset
    }
}

/// Points closer than this to a line (relative to the problem's scale) count as on it.
const TOLERANCE: f64 = 1e-12;

/// A fixed-capacity set of half-planes: the constraints of one robot's problem.
#[derive(Debug, Clone, Copy)]
pub struct PlaneSet<const N: usize> {
    planes: [HalfPlane; N],
    len: usize,
}

impl<const N: usize> Default for PlaneSet<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> PlaneSet<N> {
    /// An empty set.
    pub fn new() -> Self {
        Self { planes: [HalfPlane { normal: Vec2::new(1.0, 0.0), offset: f64::INFINITY }; N], len: 0 }
    }

    /// Adds a half-plane; returns false (and keeps the set) when it is full.
    #[inline]
    pub fn push(&mut self, plane: HalfPlane) -> bool {
        if self.len == N {
            return false;
        }
        self.planes[self.len] = plane;
        self.len += 1;
        true
    }

    /// The half-planes added so far.
    pub fn as_slice(&self) -> &[HalfPlane] {
        &self.planes[..self.len]
    }

    /// Number of half-planes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Removes every half-plane.
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

/// The point nearest to `target` that lies in the disc `|q| <= radius` and in every half-plane
/// of `planes`, or `None` when no point does.
pub fn nearest_feasible(planes: &[HalfPlane], radius: f64, target: Vec2) -> Option<Vec2> {
    if radius.is_nan() || radius < 0.0 || !target.x.is_finite() || !target.y.is_finite() {
        return None;
    }
    let scale = 1.0 + radius + target.norm();
    let tol = TOLERANCE * scale;
    let t = target.norm();
    let mut q = if t > radius { target * (radius / t) } else { target };
    for (i, plane) in planes.iter().enumerate() {
        if plane.violation(q) > tol {
            q = on_line(plane, &planes[..i], radius, target, tol)?;
        }
    }
    Some(q)
}

/// The point of `line`'s boundary nearest to `target` inside the disc and `earlier`.
fn on_line(line: &HalfPlane, earlier: &[HalfPlane], radius: f64, target: Vec2, tol: f64) -> Option<Vec2> {
    let base = line.normal * line.offset;
    let dir = Vec2::new(-line.normal.y, line.normal.x);
    // The disc: |base + s dir|^2 <= r^2, with base perpendicular to dir.
    let half_chord_sq = radius * radius - line.offset * line.offset;
    if half_chord_sq < -tol * radius.max(1.0) {
        return None;
    }
    let half_chord = half_chord_sq.max(0.0).sqrt();
    let (mut lo, mut hi) = (-half_chord, half_chord);
    for other in earlier {
        let along = other.normal.dot(&dir);
        let room = other.offset - other.normal.dot(&base);
        if along.abs() <= 1e-12 {
            // Parallel lines: either the whole line is inside `other`, or none of it is.
            if room < -tol {
                return None;
            }
            continue;
        }
        let s = room / along;
        if along > 0.0 {
            hi = hi.min(s);
        } else {
            lo = lo.max(s);
        }
        if lo > hi + tol {
            return None;
        }
    }
    let s = (target - base).dot(&dir).clamp(lo, hi.max(lo));
    Some(base + dir * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn plane(nx: f64, ny: f64, b: f64) -> HalfPlane {
        HalfPlane::new(Vec2::new(nx, ny), b).unwrap()
    }

    #[test]
    fn unconstrained_target_is_returned_unchanged() {
        let t = Vec2::new(0.3, -0.1);
        assert_eq!(nearest_feasible(&[plane(1.0, 0.0, 1.0)], 1.0, t), Some(t));
    }

    #[test]
    fn one_plane_projects() {
        let q = nearest_feasible(&[plane(1.0, 0.0, 0.1)], 1.0, Vec2::new(0.5, 0.2)).unwrap();
        assert!((q - Vec2::new(0.1, 0.2)).norm() < 1e-15);
    }

    #[test]
    fn two_planes_meet_at_a_vertex() {
        let planes = [plane(1.0, 0.0, 0.1), plane(0.0, 1.0, -0.2)];
        let q = nearest_feasible(&planes, 1.0, Vec2::new(0.5, 0.5)).unwrap();
        assert!((q - Vec2::new(0.1, -0.2)).norm() < 1e-15);
    }

    #[test]
    fn disjoint_planes_are_infeasible() {
        let planes = [plane(1.0, 0.0, -0.5), plane(-1.0, 0.0, -0.5)];
        assert_eq!(nearest_feasible(&planes, 2.0, Vec2::zeros()), None);
        // A plane beyond the disc.
        assert_eq!(nearest_feasible(&[plane(-1.0, 0.0, -1.5)], 1.0, Vec2::zeros()), None);
    }

    #[test]
    fn target_outside_the_disc_is_clipped() {
        let q = nearest_feasible(&[], 0.4, Vec2::new(3.0, 4.0)).unwrap();
        assert!((q - Vec2::new(0.24, 0.32)).norm() < 1e-15);
    }

    #[test]
    fn capacity_is_fixed() {
        let mut s = PlaneSet::<2>::new();
        assert!(s.push(plane(1.0, 0.0, 1.0)) && s.push(plane(0.0, 1.0, 1.0)));
        assert!(!s.push(plane(1.0, 1.0, 1.0)));
        assert_eq!(s.len(), 2);
    }

    /// Brute force: the best of the target, every projection on a line or the circle, and every
    /// vertex of two lines or a line and the circle, that is feasible.
    fn brute(planes: &[HalfPlane], r: f64, t: Vec2) -> Option<Vec2> {
        let feasible = |q: Vec2| q.norm() <= r * (1.0 + 1e-9) + 1e-9 && planes.iter().all(|p| p.violation(q) <= 1e-9);
        let mut cands = vec![t, if t.norm() > r { t * (r / t.norm()) } else { t }];
        for (i, a) in planes.iter().enumerate() {
            cands.push(t - a.normal * a.violation(t));
            let dir = Vec2::new(-a.normal.y, a.normal.x);
            let h = r * r - a.offset * a.offset;
            if h >= 0.0 {
                cands.push(a.normal * a.offset + dir * h.sqrt());
                cands.push(a.normal * a.offset - dir * h.sqrt());
            }
            for b in &planes[i + 1..] {
                let det = a.normal.x * b.normal.y - a.normal.y * b.normal.x;
                if det.abs() > 1e-12 {
                    let x = (a.offset * b.normal.y - a.normal.y * b.offset) / det;
                    let y = (a.normal.x * b.offset - a.offset * b.normal.x) / det;
                    cands.push(Vec2::new(x, y));
                }
            }
        }
        cands.into_iter().filter(|q| feasible(*q)).min_by(|a, b| (a - t).norm().total_cmp(&(b - t).norm()))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        /// The incremental solution is feasible and as close to the target as the brute-force
        /// optimum; both agree on infeasibility (up to boundary tolerance).
        #[test]
        fn matches_brute_force(
            raw in proptest::collection::vec((-3.2f64..3.2, -1.0f64..1.0), 0..10),
            r in 0.05f64..1.0, tx in -2.0f64..2.0, ty in -2.0f64..2.0,
        ) {
            let planes: Vec<HalfPlane> = raw.iter().map(|(a, b)| plane(a.cos(), a.sin(), *b)).collect();
            let t = Vec2::new(tx, ty);
            let fast = nearest_feasible(&planes, r, t);
            let slow = brute(&planes, r, t);
            match (fast, slow) {
                (Some(f), Some(s)) => {
                    prop_assert!(f.norm() <= r + 1e-9);
                    for p in &planes { prop_assert!(p.violation(f) <= 1e-9, "violates {p:?} by {}", p.violation(f)); }
                    prop_assert!(((f - t).norm() - (s - t).norm()).abs() < 1e-7, "fast {f:?} slow {s:?}");
                }
                (None, None) => {}
                (f, s) => {
                    // Only a feasible set thinner than the tolerance may be judged differently.
                    let q = f.or(s).unwrap();
                    let worst = planes.iter().map(|p| p.violation(q)).fold(q.norm() - r, f64::max);
                    prop_assert!(worst.abs() < 1e-8, "fast {f:?} slow {s:?} worst {worst}");
                }
            }
        }
    }
}
