//! The physical ranges of the values an operator may set at run time, one table for the
//! configuration (`check-config`, `run`) and the goal server's PARAM_SET alike.
//!
//! Gains are rates (1/s): below [`MIN_GAIN`] a goal is "accepted" and never driven, above
//! [`MAX_GAIN`], or above the loop's rate (`k T < 1`: the sampled P-velocity laws overshoot and
//! oscillate beyond it), the loop cannot follow them. Speeds lie between [`MIN_SPEED`] and the
//! fastest the offset point can move on the robot's wheels. Distances of the obstacle law lie
//! between the body radius and [`MAX_OBSTACLE_DISTANCE`], `d_safe` above the safety filter's
//! body reach `R + a + margin` (nearer, the law would steer into the filter's barrier). Slot distances must fit the map
//! ([`max_slot_distance`]); their lower bounds (two reaches and margins) are in [`crate::slots`].

use crate::map::Bounds;
use formation_control::params::Params;

/// Smallest gain of a law, 1/s.
pub const MIN_GAIN: f64 = 0.05;
/// Largest gain of a law, 1/s.
pub const MAX_GAIN: f64 = 20.0;
/// Slowest speed limit, m/s.
pub const MIN_SPEED: f64 = 0.01;
/// Largest distance of the obstacle law (d_safe, d_act, d_off), m.
pub const MAX_OBSTACLE_DISTANCE: f64 = 50.0;

/// A value outside its range: which, where, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct OutOfRange {
    /// The configuration key (`control.nav.c1`).
    pub config: &'static str,
    /// The run-time parameter name (`NAV_GAIN`).
    pub param: &'static str,
    /// What is wrong, with the range and its unit.
    pub message: String,
}

/// The fastest the offset point moves on these wheels: `r w_max sqrt(1 + (2a/b)^2)`, m/s.
pub fn top_point_speed(p: &Params) -> f64 {
    let r = &p.robot;
    r.wheel_radius * r.max_wheel_speed * (1.0 + (2.0 * r.a / r.track_width).powi(2)).sqrt()
}

/// The longest slot distance that fits the map: its diagonal, m.
pub fn max_slot_distance(bounds: &Bounds) -> f64 {
    (bounds.max - bounds.min).norm()
}

/// The largest gain a loop of period `period` (s) follows, 1/s: [`MAX_GAIN`], or less than
/// its rate (`k T < 1`).
pub fn max_gain(period: f64) -> f64 {
    MAX_GAIN.min(0.99 / period)
}

/// The first of a robot's run-time-settable values outside its range, if any, for a control
/// loop of period `period` (s).
pub fn check_params(p: &Params, period: f64) -> Result<(), OutOfRange> {
    let top = top_point_speed(p);
    let radius = p.robot.radius;
    let reach = p.robot.radius + p.robot.a + p.safety.margin;
    let k = max_gain(period);
    let rows: [(&'static str, &'static str, f64, f64, f64, &str); 11] = [
        ("control.nav.c1", "NAV_GAIN", p.nav.c1, MIN_GAIN, k, "1/s"),
        ("control.nav.c2", "NAV_GAIN", p.nav.c2, MIN_GAIN, k, "1/s"),
        ("control.formation.k_l", "FORM_K_L", p.formation.k_l, MIN_GAIN, k, "1/s"),
        ("control.formation.k_psi", "FORM_K_PSI", p.formation.k_psi, MIN_GAIN, k, "1/s"),
        ("control.formation.k_ll", "FORM_K_LL", p.formation.k_ll, MIN_GAIN, k, "1/s"),
        ("control.slide.k_s", "SLIDE_K_S", p.slide.k_s, MIN_GAIN, k, "1/s"),
        ("control.slide.speed", "SLIDE_SPEED", p.slide.speed, MIN_SPEED, top, "m/s"),
        ("body.max_point_speed", "NAV_SPEED_MAX", p.robot.max_point_speed, MIN_SPEED, top, "m/s"),
        ("control.obstacle.d_safe", "OBS_D_SAFE", p.obstacle.d_safe, reach, MAX_OBSTACLE_DISTANCE, "m"),
        ("control.obstacle.d_act", "OBS_D_ACT", p.obstacle.d_act, radius, MAX_OBSTACLE_DISTANCE, "m"),
        ("control.obstacle.d_off", "OBS_D_OFF", p.obstacle.d_off, radius, MAX_OBSTACLE_DISTANCE, "m"),
    ];
    for (config, param, v, lo, hi, unit) in rows {
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(OutOfRange { config, param, message: format!("{v} is outside {lo:.3} to {hi:.3} {unit}") });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_control::vec2::Vec2;

    #[test]
    fn defaults_fit_and_each_bound_is_enforced() {
        let p = Params::default();
        assert_eq!(check_params(&p, 0.01), Ok(()));
        // 0.05 m x 14 rad/s x sqrt(1 + (0.2/0.3)^2) = 0.841 m/s.
        assert!((top_point_speed(&p) - 0.8413).abs() < 1e-3);
        let mut q = p;
        q.nav.c1 = 1e-30;
        assert_eq!(check_params(&q, 0.01).unwrap_err().param, "NAV_GAIN");
        let mut q = p;
        q.robot.max_point_speed = 5.0;
        assert!(check_params(&q, 0.01).unwrap_err().message.contains("outside 0.010 to 0.841 m/s"));
        let mut q = p;
        q.slide.speed = 1.4e-45;
        assert_eq!(check_params(&q, 0.01).unwrap_err().param, "SLIDE_SPEED");
        let mut q = p;
        q.obstacle.d_safe = 1e-30;
        assert_eq!(check_params(&q, 0.01).unwrap_err().config, "control.obstacle.d_safe");
        // d_safe at the body's radius is inside the filter's reach R + a + margin (0.33 m).
        q.obstacle.d_safe = 0.2;
        assert!(check_params(&q, 0.01).unwrap_err().message.contains("outside 0.330 to"));
        // A gain of 20 1/s is followed at 100 Hz, not at 5 Hz (k T = 4: it oscillates).
        let mut q = p;
        q.formation.k_l = 20.0;
        assert_eq!(check_params(&q, 0.01), Ok(()));
        let e = check_params(&q, 0.2).unwrap_err();
        assert_eq!(e.param, "FORM_K_L");
        assert!(e.message.contains("outside 0.050 to 4.950 1/s"), "{}", e.message);
        let b = Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(30.0, 16.0) };
        assert!((max_slot_distance(&b) - 34.0).abs() < 1e-12);
    }
}
