//! Solving `G q = r` for two unit rows, with the damped-least-squares fallback of spec §4.

use crate::vec2::{Vec2, cross};
use nalgebra::Matrix2;

/// Result of [`solve_rows`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSolve {
    /// The solution (an offset-point velocity), m/s.
    pub q: Vec2,
    /// `det G` of the two rows.
    pub det: f64,
    /// True when `|det G| < eps_sing` and damped least squares was used.
    pub damped: bool,
}

/// Solves `[g1; g2] q = r`. Below `|det| < eps_sing` uses `q = G^T (G G^T + lambda^2 I)^-1 r`
/// with `lambda^2 = lambda0^2 (1 - (det/eps_sing)^2)`, continuous at the threshold and finite
/// even for parallel rows.
#[inline]
pub fn solve_rows(g1: Vec2, g2: Vec2, r: Vec2, eps_sing: f64, lambda0: f64) -> RowSolve {
    let g = Matrix2::new(g1.x, g1.y, g2.x, g2.y);
    let det = cross(&g1, &g2);
    if det.abs() >= eps_sing {
        // Cramer's rule for the 2x2 system.
        let q = Vec2::new((r.x * g2.y - g1.y * r.y) / det, (g1.x * r.y - r.x * g2.x) / det);
        return RowSolve { q, det, damped: false };
    }
    let ratio = det / eps_sing;
    let lambda2 = lambda0 * lambda0 * (1.0 - ratio * ratio);
    let ggt = g * g.transpose() + Matrix2::identity() * lambda2;
    // G G^T + lambda^2 I is symmetric positive definite when lambda^2 > 0 or det != 0.
    let q = match ggt.try_inverse() {
        Some(inv) => g.transpose() * (inv * r),
        None => Vec2::zeros(),
    };
    RowSolve { q, det, damped: true }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_solve_is_exact() {
        let g1 = Vec2::new(1.0, 0.0);
        let g2 = Vec2::new(0.6, 0.8);
        let r = Vec2::new(0.3, -0.2);
        let s = solve_rows(g1, g2, r, 0.1, 0.1);
        assert!(!s.damped);
        assert!((g1.dot(&s.q) - r.x).abs() < 1e-14 && (g2.dot(&s.q) - r.y).abs() < 1e-14);
    }

    #[test]
    fn parallel_rows_give_finite_damped_solution() {
        let g = Vec2::new(0.0, 1.0);
        for r in [Vec2::new(1.0, 1.0), Vec2::new(1.0, -1.0), Vec2::new(1e3, 0.0)] {
            let s = solve_rows(g, g, r, 0.1, 0.1);
            assert!(s.damped && s.q.x.is_finite() && s.q.y.is_finite());
        }
        let anti = solve_rows(g, -g, Vec2::new(1.0, -1.0), 0.1, 0.1);
        assert!(anti.damped && (anti.q.y - 1.0).abs() < 0.02, "{:?}", anti.q);
    }

    #[test]
    fn damped_solution_is_continuous_at_threshold() {
        let eps = 0.1;
        let g1 = Vec2::new(1.0, 0.0);
        let r = Vec2::new(0.4, -0.3);
        let at = |det: f64| {
            let ang = det.asin();
            solve_rows(g1, Vec2::new(ang.cos(), ang.sin()), r, eps, 0.1)
        };
        let below = at(eps - 1e-9);
        let above = at(eps + 1e-9);
        assert!(below.damped && !above.damped);
        assert!((below.q - above.q).norm() < 1e-6, "{:?} {:?}", below.q, above.q);
    }
}
