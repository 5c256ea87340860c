//! Contacts over a whole integration step, not only at its end.
//!
//! Within a step each rover drives one arc at constant wheel speeds. A body can graze an
//! obstacle, the bounds or another body between the step's two ends (a vertex passed at 3 cm
//! per step cuts 0.5 mm into a 0.2 m body between samples). The clearances here are the least
//! over the arc: a clearance is 1-Lipschitz in the axle centre, so an arc shorter than the
//! clearance at its end cannot touch anything and costs nothing more; otherwise the arc is
//! sampled at most [`SAMPLE_SPACING`] apart, where a body passing a point deviates from the
//! sampled minimum by well under a micrometre (`spacing^2 / 8 R`).

use formation_control::kinematics::{Pose, Twist, integrate};
use formation_control::vec2::Vec2;

/// Largest distance along an arc between two of its samples, m.
pub const SAMPLE_SPACING: f64 = 1e-3;

/// Most samples of one arc (a step longer than 0.256 m is sampled more coarsely).
const MAX_SAMPLES: usize = 256;

/// How one rover moved over the last step: from `start` with `twist` for `h` seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMotion {
    /// Pose at the start of the step.
    pub start: Pose,
    /// Velocity over the step (the wheels are constant within it).
    pub twist: Twist,
    /// Length of the step, s.
    pub h: f64,
}

impl StepMotion {
    /// Standing at `pose` (a step of no length).
    pub fn at_rest(pose: Pose) -> Self {
        Self { start: pose, twist: Twist::default(), h: 0.0 }
    }

    /// Distance the axle centre drove over the step, m.
    pub fn length(&self) -> f64 {
        let l = self.twist.v.abs() * self.h;
        if l.is_finite() { l } else { f64::INFINITY }
    }

    /// The axle centre at fraction `s` (0 to 1) of the step.
    pub fn centre_at(&self, s: f64) -> Vec2 {
        integrate(&self.start, self.twist, s * self.h).origin()
    }
}

/// Samples of an arc of `length` m after its start (the end among them): at most
/// [`SAMPLE_SPACING`] apart, at least 1.
fn samples(length: f64) -> usize {
    if length.is_finite() { ((length / SAMPLE_SPACING).ceil() as usize).clamp(1, MAX_SAMPLES) } else { MAX_SAMPLES }
}

/// The least of a 1-Lipschitz clearance `f` (with its payload) of the axle centre over the
/// step, given `end`, its value where the step ended: `end` itself when the step was shorter
/// than it, else the least over the samples of the arc.
pub fn least_over_step<T: Copy>(m: &StepMotion, end: (f64, T), f: impl Fn(Vec2) -> (f64, T)) -> (f64, T) {
    let length = m.length();
    if end.0 >= length || end.0.is_nan() {
        return end;
    }
    let k = samples(length);
    (1..k).map(|j| f(m.centre_at(j as f64 / k as f64))).fold(end, |best, x| if x.0 < best.0 { x } else { best })
}

/// The least body clearance of two rovers over the step (`radii` their bodies), given `end`,
/// the clearance where the step ended: their centres' distance changes by at most the sum of
/// their arcs, so `end` itself when that is shorter, else the least over common samples.
pub fn least_pair_clearance_over_step(a: &StepMotion, b: &StepMotion, radii: f64, end: f64) -> f64 {
    let reach = a.length() + b.length();
    if end >= reach || end.is_nan() {
        return end;
    }
    let k = samples(reach);
    (1..k)
        .map(|j| {
            let s = j as f64 / k as f64;
            (a.centre_at(s) - b.centre_at(s)).norm() - radii
        })
        .fold(end, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vertex_grazed_between_the_ends_of_a_step_is_found() {
        // A body of 0.2 m drives 4 cm along y = 0.1995 past a point obstacle at (0, 0): at both
        // ends the clearance is positive, in the middle the body overlaps it by 0.5 mm.
        let m = StepMotion { start: Pose::new(-0.02, 0.1995, 0.0), twist: Twist::new(0.8, 0.0), h: 0.05 };
        let clearance = |c: Vec2| (c.norm() - 0.2, ());
        let end = clearance(m.centre_at(1.0));
        assert!(end.0 > 0.0 && clearance(m.start.origin()).0 > 0.0);
        let (least, ()) = least_over_step(&m, end, clearance);
        assert!((least - (-0.0005)).abs() < 1e-6, "{least}");
        // Far from it, nothing is sampled: the end value is the answer.
        let far = |c: Vec2| ((c - Vec2::new(0.0, 5.0)).norm() - 0.2, ());
        assert_eq!(least_over_step(&m, far(m.centre_at(1.0)), far).0, far(m.centre_at(1.0)).0);
    }

    #[test]
    fn two_bodies_crossing_within_a_step_are_found() {
        // Two 0.2 m bodies pass each other head-on 0.39 m apart sideways, at 1 m/s each over
        // 0.1 s: 0.05 m apart in x at both ends, overlapping by 1 cm in the middle.
        let a = StepMotion { start: Pose::new(-0.05, 0.0, 0.0), twist: Twist::new(1.0, 0.0), h: 0.1 };
        let b = StepMotion { start: Pose::new(0.05, 0.39, std::f64::consts::PI), twist: Twist::new(1.0, 0.0), h: 0.1 };
        let end = (a.centre_at(1.0) - b.centre_at(1.0)).norm() - 0.4;
        assert!(end > 0.0);
        let least = least_pair_clearance_over_step(&a, &b, 0.4, end);
        assert!((least - (-0.01)).abs() < 1e-4, "{least}");
        // At rest: the end value.
        let rest = StepMotion::at_rest(Pose::new(0.0, 0.0, 0.0));
        assert_eq!(least_pair_clearance_over_step(&rest, &rest, 0.4, 0.3), 0.3);
    }

    #[test]
    fn a_turning_arc_is_sampled_on_the_arc_not_its_chord() {
        // A quarter circle of radius 1 m about (0, 1), from (0, 0) heading +x to (1, 1). The
        // point (0.5, 0.5) lies on the chord but 0.293 m inside the arc: a chord test would
        // report a contact there.
        let m = StepMotion {
            start: Pose::new(0.0, 0.0, 0.0),
            twist: Twist::new(std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2),
            h: 1.0,
        };
        let obstacle = Vec2::new(0.5, 0.5);
        let arc_distance = 1.0 - (obstacle - Vec2::new(0.0, 1.0)).norm();
        let f = |c: Vec2| ((c - obstacle).norm(), ());
        let (least, ()) = least_over_step(&m, f(m.centre_at(1.0)), f);
        assert!(least >= arc_distance - 1e-12 && least < arc_distance + 1e-4, "{least} vs {arc_distance}");
    }
}
