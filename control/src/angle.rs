//! Angle wrapping and circular means (spec §1).

use core::f64::consts::{PI, TAU};

/// Wraps an angle to (-pi, pi]: `wrap(pi) = wrap(-pi) = pi`.
///
/// Angles already in range come back unchanged; one turn off is one addition; farther ones take
/// the remainder (`rem_euclid` can return exactly `2 pi` for tiny negative arguments, hence the
/// guard).
#[inline]
pub fn wrap(x: f64) -> f64 {
    if x > -PI && x <= PI {
        return x;
    }
    let mut r = if x > PI && x <= 3.0 * PI {
        x - TAU
    } else if x <= -PI && x > -3.0 * PI {
        x + TAU
    } else {
        PI - (PI - x).rem_euclid(TAU)
    };
    if r > PI {
        r -= TAU;
    }
    if r <= -PI {
        r += TAU;
    }
    r
}

/// Circular mean of two angles, `a + wrap(b - a)/2`, wrapped. Never `(a + b)/2` raw.
#[inline]
pub fn circular_mean(a: f64, b: f64) -> f64 {
    wrap(a + wrap(b - a) / 2.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn b1_wrap_fixed_points() {
        assert_eq!(wrap(PI), PI);
        assert_eq!(wrap(-PI), PI);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        let x = wrap(PI + 1e-12);
        assert!((x - (-PI + 1e-12)).abs() < 1e-9, "{x}");
        assert_eq!(wrap(0.0), 0.0);
        assert!(wrap(-1e-300) <= PI && wrap(-1e-300) > -PI);
    }

    #[test]
    fn circular_mean_across_seam() {
        let m = circular_mean(3.0, -3.0);
        assert!((m.abs() - PI).abs() < 1e-12, "{m}");
        assert!((circular_mean(0.2, 0.4) - 0.3).abs() < 1e-12);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100_000))]
        #[test]
        fn b1_wrap_range(x in -1e5f64..1e5) {
            let w = wrap(x);
            prop_assert!(w > -PI && w <= PI);
            let k = ((x - w) / TAU).round();
            prop_assert!((x - w - k * TAU).abs() < 1e-9);
        }

        #[test]
        fn b1_wrap_keeps_angles_in_range_and_is_idempotent(x in -PI..=PI, turns in -3i32..=3) {
            let x = if x == -PI { PI } else { x };
            prop_assert_eq!(wrap(x), x);
            let w = wrap(x + f64::from(turns) * TAU);
            prop_assert!(w > -PI && w <= PI);
            prop_assert_eq!(wrap(w), w);
            prop_assert!((w - x).abs() < 1e-12 || ((w - x).abs() - TAU).abs() < 1e-12, "{} vs {}", w, x);
        }
    }
}
