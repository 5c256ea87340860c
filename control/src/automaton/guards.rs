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

/// `|u_nom| > 0 && s > 0 && p_perp < rho_inf && s - sqrt(rho_inf^2 - p_perp^2) < l_ahead`.
pub fn blocked(p: Vec2, u_nom: Vec2, obstacle: &ObstacleObs, d_safe: f64, l_ahead: f64) -> bool {
    let Some((s, p_perp, _)) = geometry(p, u_nom, obstacle) else {
        return false;
    };
    let rho_inf = obstacle.radius + d_safe;
    s > 0.0 && p_perp < rho_inf && s - (rho_inf * rho_inf - p_perp * p_perp).sqrt() < l_ahead
}

/// `|u_nom| = 0 || s <= -eta_b |w| || p_perp >= rho_inf + h_p || s - sqrt(max(0, rho_inf^2 - p_perp^2)) > l_ahead + h_p`.
pub fn clear(p: Vec2, u_nom: Vec2, obstacle: &ObstacleObs, d_safe: f64, l_ahead: f64, eta_b: f64, h_p: f64) -> bool {
    let Some((s, p_perp, w)) = geometry(p, u_nom, obstacle) else {
        return true;
    };
    let rho_inf = obstacle.radius + d_safe;
    s <= -eta_b * w.norm()
        || p_perp >= rho_inf + h_p
        || s - (rho_inf * rho_inf - p_perp * p_perp).max(0.0).sqrt() > l_ahead + h_p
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

    #[test]
    fn still_robot_is_clear() {
        assert!(clear(Vec2::new(3.0, 0.0), Vec2::zeros(), &ob(), 0.4, 1.0, 0.05, 0.1));
        assert!(!blocked(Vec2::new(3.0, 0.0), Vec2::zeros(), &ob(), 0.4, 1.0));
    }
}
