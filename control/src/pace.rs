//! The leader's pace: a leader slows while one of its followers is far from its slot, so that
//! after a corner the formation closes up instead of a follower chasing its slot at its speed
//! limit while the leader drives on (issue 18: a follower capped at 0.60 m/s behind a leader
//! at 0.40 m/s closes a gap at 0.2 m/s).
//!
//! The law: the leader's commanded twist `(v, omega)` is scaled by
//!
//! ```text
//! pace(e) = 1                                              e <= near
//!         = 1 - (1 - floor) (e - near) / (far - near)      near < e < far
//!         = floor                                          e >= far
//! ```
//!
//! where `e` is the largest slot error of the followers in FORMATION that keep a slot relative
//! to it (measured this tick, [`crate::automaton::FormationSpec::slot_error`]; a follower going
//! round an obstacle, in FAILSAFE, or whose last command its safety filter changed does not
//! count: waiting does not help it), with `near` 0.2 m,
//! `far` 1 m and `floor` 0.25 by default (`[control.nav] pace_near`, `pace_far`, `pace_floor`). Both
//! components are scaled, so the leader keeps its path and only its speed along it changes; it
//! never stops for a follower (the floor), so a follower that cannot reach its slot (an
//! obstacle in the way) does not hold the mission. A follower without a usable state does not
//! count: its failsafe stops it, and the leader's own failsafe policy decides for the fleet.

use crate::params::NavParams;

/// The fraction of its commanded twist a leader keeps when its farthest follower is `error`
/// (m) from its slot. A non-finite error counts as far.
#[inline]
pub fn pace(error: f64, nav: &NavParams) -> f64 {
    let floor = nav.pace_floor.clamp(0.0, 1.0);
    if error.is_nan() {
        return floor;
    }
    let span = nav.pace_far - nav.pace_near;
    if error <= nav.pace_near {
        1.0
    } else if error >= nav.pace_far || span <= 0.0 {
        floor
    } else {
        1.0 - (1.0 - floor) * (error - nav.pace_near) / span
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_pace_near_the_slot_floor_far_from_it_linear_between() {
        let nav = NavParams::default();
        assert_eq!(pace(0.0, &nav), 1.0);
        assert_eq!(pace(0.2, &nav), 1.0);
        assert!((pace(0.6, &nav) - 0.625).abs() < 1e-12);
        assert_eq!(pace(1.0, &nav), 0.25);
        assert_eq!(pace(50.0, &nav), 0.25);
        assert_eq!(pace(f64::NAN, &nav), 0.25);
        assert_eq!(pace(f64::INFINITY, &nav), 0.25);
        // Never faster as the error grows.
        let mut last = 1.0;
        for k in 0..200 {
            let p = pace(k as f64 * 0.01, &nav);
            assert!(p <= last && p >= 0.25);
            last = p;
        }
        // A floor of 1 turns the law off.
        assert_eq!(pace(5.0, &NavParams { pace_floor: 1.0, ..nav }), 1.0);
    }
}
