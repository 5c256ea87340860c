//! The `blocked` and `clear` predicates of spec §7.1.
//!
//! "blocked": the straight nominal motion of P would come closer than `d_safe` to the obstacle
//! (inflated circle `rho_inf = rho_o + d_safe`) within `l_ahead`. "clear" is the same test with
//! hysteresis margins, so a state can be neither.

use crate::laws::obstacle::ObstacleObs;
use crate::vec2::{Vec2, cross};

/// Below this speed the nominal motion counts as zero, m/s.
const STILL: f64 = 1e-9;

/// Along-track distance `s`, miss distance `p_perp` and `w = c - P` of the nominal motion.
fn geometry(p: Vec2, u_nom: Vec2, obstacle: &ObstacleObs) -> Option<(f64, f64, Vec2)> {
    let speed = u_nom.norm();
    if speed <= STILL {
        return None;
    }
    let u_hat = u_nom / speed;
    let w = obstacle.center - p;
    Some((w.dot(&u_hat), cross(&u_hat, &w).abs(), w))
}

/// Distance along the nominal motion from P to where it enters the circle of radius `rho_inf`
/// (`s - sqrt(rho_inf^2 - p_perp^2)`), written without the cancellation of two large numbers:
/// `(|w|^2 - rho_inf^2) / (s + sqrt(rho_inf^2 - p_perp^2))`. For the 1 km circle of a flat edge
/// the textbook form loses every digit to rounding and flips on 0.005 rad of heading noise;
/// this one keeps the distance to a few micrometres. Infinite when the line misses the circle.
fn entry_distance(s: f64, p_perp: f64, w: Vec2, rho_inf: f64) -> f64 {
    let h2 = rho_inf * rho_inf - p_perp * p_perp;
    if h2 < 0.0 {
        return f64::INFINITY;
    }
    let h = h2.sqrt();
    if s + h <= 0.0 {
        return s - h;
    }
    let wn = w.norm();
    (wn - rho_inf) * (wn + rho_inf) / (s + h)
}

/// `|u_nom| > 0 && s > 0 && p_perp < rho_inf && s - sqrt(rho_inf^2 - p_perp^2) < l_ahead`.
pub fn blocked(p: Vec2, u_nom: Vec2, obstacle: &ObstacleObs, d_safe: f64, l_ahead: f64) -> bool {
    let Some((s, p_perp, w)) = geometry(p, u_nom, obstacle) else {
        return false;
    };
    let rho_inf = obstacle.radius + d_safe;
    s > 0.0 && p_perp < rho_inf && entry_distance(s, p_perp, w, rho_inf) < l_ahead
}

/// `|u_nom| = 0 || s <= -eta_b |w| || p_perp >= rho_inf + h_p || s - sqrt(max(0, rho_inf^2 - p_perp^2)) > l_ahead + h_p`.
pub fn clear(p: Vec2, u_nom: Vec2, obstacle: &ObstacleObs, d_safe: f64, l_ahead: f64, eta_b: f64, h_p: f64) -> bool {
    let Some((s, p_perp, w)) = geometry(p, u_nom, obstacle) else {
        return true;
    };
    let rho_inf = obstacle.radius + d_safe;
    let entry = if p_perp >= rho_inf { s } else { entry_distance(s, p_perp, w, rho_inf) };
    s <= -eta_b * w.norm() || p_perp >= rho_inf + h_p || entry > l_ahead + h_p
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ob() -> ObstacleObs {
        ObstacleObs { id: 0, center: Vec2::new(4.0, 0.25), radius: 0.5 }
    }

    #[test]
    fn head_on_is_blocked_and_not_clear() {
        let p = Vec2::new(2.0, 0.0);
        let u = Vec2::new(1.0, 0.0);
        assert!(blocked(p, u, &ob(), 0.4, f64::INFINITY));
        assert!(!clear(p, u, &ob(), 0.4, f64::INFINITY, 0.05, 0.1));
    }

    #[test]
    fn passing_wide_is_clear_and_not_blocked() {
        let p = Vec2::new(2.0, 1.5);
        let u = Vec2::new(1.0, 0.0);
        assert!(!blocked(p, u, &ob(), 0.4, f64::INFINITY));
        assert!(clear(p, u, &ob(), 0.4, f64::INFINITY, 0.05, 0.1));
    }

    #[test]
    fn goal_before_obstacle_is_not_blocked() {
        let p = Vec2::new(2.0, 0.0);
        let u = Vec2::new(1.0, 0.0);
        assert!(!blocked(p, u, &ob(), 0.4, 0.5));
        assert!(clear(p, u, &ob(), 0.4, 0.5, 0.05, 0.1));
    }

    #[test]
    fn hysteresis_band_is_neither() {
        // Miss distance between rho_inf and rho_inf + h_p.
        let p = Vec2::new(2.0, 0.25 + 0.95);
        let u = Vec2::new(1.0, 0.0);
        assert!(!blocked(p, u, &ob(), 0.4, f64::INFINITY));
        assert!(!clear(p, u, &ob(), 0.4, f64::INFINITY, 0.05, 0.1));
    }

    /// Riding 0.2 m outside d_safe along a flat edge (a 1 km circle), heading noise of a few
    /// milliradians toward the wall must not make it blocked within a few metres.
    #[test]
    fn flat_edge_grazing_is_not_blocked_by_noise() {
        let radius = crate::laws::obstacle::FLAT_RADIUS;
        let edge = ObstacleObs { id: 0, center: Vec2::new(0.0, 0.6 + radius), radius };
        for k in -10..=10 {
            let angle = k as f64 * 0.001;
            let u = Vec2::new(angle.cos(), angle.sin()) * 0.3;
            assert!(!blocked(Vec2::zeros(), u, &edge, 0.4, 1.0), "angle {angle}");
        }
        // Heading at it is blocked.
        assert!(blocked(Vec2::zeros(), Vec2::new(0.0, 0.3), &edge, 0.4, 1.0));
        // The stable form agrees with the textbook one where both are accurate.
        let (s, p_perp, w) = geometry(Vec2::new(2.0, 0.0), Vec2::new(1.0, 0.0), &ob()).unwrap();
        let rho = 0.9;
        assert!((entry_distance(s, p_perp, w, rho) - (s - (rho * rho - p_perp * p_perp).sqrt())).abs() < 1e-12);
    }

    #[test]
    fn still_robot_is_clear() {
        assert!(clear(Vec2::new(3.0, 0.0), Vec2::zeros(), &ob(), 0.4, 1.0, 0.05, 0.1));
        assert!(!blocked(Vec2::new(3.0, 0.0), Vec2::zeros(), &ob(), 0.4, 1.0));
    }
}
