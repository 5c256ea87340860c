//! A faster `atan2` for the control tick.
//!
//! The standard library's `f64::atan2` (glibc) is correctly rounded in nearly all cases and
//! branches on the argument's range; it costs about 16 ns per call on the development machine,
//! a sixth of an l-psi follower's tick. [`atan2`] reduces the argument to `s in [0, 1]` with one
//! division and evaluates a degree-19 polynomial in `s^2` by Estrin's scheme (short dependency
//! chains, no data-dependent branches): about 10 ns, within 2 ulp of the exact `atan(s)` on the
//! reduced range and within a few ulp of `f64::atan2` overall. The coefficients come from
//! `control/tools/atan_coefficients.py`.

use core::f64::consts::{FRAC_PI_2, PI};

/// `g(t) = (atan(sqrt t) - sqrt t) / t^(3/2)` on `[0, 1]`, lowest degree first.
const C: [f64; 20] = [
    -0.3333333333333333,
    0.1999999999999753,
    -0.14285714285384132,
    0.11111111093490827,
    -0.09090908590891934,
    0.07692298971033217,
    -0.06666564699289104,
    0.05881506877793656,
    -0.052579733342841106,
    0.04737749579527779,
    -0.04260356632601652,
    0.03749486812535247,
    -0.031277189066996385,
    0.023696731580048622,
    -0.015535152475414177,
    0.008368931178450162,
    -0.0034958859739163094,
    0.0010496035084968515,
    -0.00019996189377901382,
    1.806195461861215e-05,
];

/// `sum C[k] t^k` by Estrin's scheme: five levels of multiply-add instead of nineteen.
#[inline(always)]
fn poly(t: f64) -> f64 {
    let t2 = t * t;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let t16 = t8 * t8;
    let p = |k: usize| C[k] + C[k + 1] * t;
    let q = |k: usize| p(k) + p(k + 2) * t2;
    let r0 = q(0) + q(4) * t4;
    let r1 = q(8) + q(12) * t4;
    (r0 + r1 * t8) + q(16) * t16
}

/// The angle of the point `(x, y)`, in `[-pi, pi]`, like `y.atan2(x)`: the same signs and
/// quadrants, including signed zeros; infinities and NaN are passed to `f64::atan2`.
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let steep = ay > ax;
    let (num, den) = if steep { (ax, ay) } else { (ay, ax) };
    // Not taken in a control tick: both zero, an infinity or a NaN.
    if !(den > 0.0 && den < f64::INFINITY) {
        return y.atan2(x);
    }
    let s = num / den;
    let t = s * s;
    let mut r = s + s * t * poly(t);
    if steep {
        r = FRAC_PI_2 - r;
    }
    if x.is_sign_negative() {
        r = PI - r;
    }
    r.copysign(y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Error of `got` against `want` in units of `want`'s last place.
    fn ulps(got: f64, want: f64) -> f64 {
        let ulp = if want == 0.0 { f64::from_bits(1) } else { f64::EPSILON * want.abs() / 2.0 };
        (got - want).abs() / ulp.max(f64::from_bits(1))
    }

    #[test]
    fn special_values_match_the_standard_library() {
        let values = [0.0, -0.0, 1.0, -1.0, 1e-310, -1e-310, 1e300, -1e300, f64::INFINITY, f64::NEG_INFINITY, f64::NAN];
        for &y in &values {
            for &x in &values {
                let (got, want) = (atan2(y, x), y.atan2(x));
                if want.is_nan() {
                    assert!(got.is_nan(), "atan2({y}, {x}) = {got}, want NaN");
                } else {
                    assert!(ulps(got, want) <= 4.0, "atan2({y}, {x}) = {got:e}, want {want:e}");
                    assert_eq!(got.is_sign_negative(), want.is_sign_negative(), "sign of atan2({y}, {x})");
                }
            }
        }
        assert_eq!(atan2(0.0, -1.0), PI);
        assert_eq!(atan2(-0.0, -1.0), -PI);
        assert_eq!(atan2(1.0, 0.0), FRAC_PI_2);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200_000))]
        /// Within 4 ulp of `f64::atan2` over all quadrants and magnitudes from 1e-300 to 1e300 (a skew of up to
        /// 1e30 between the two arguments).
        #[test]
        fn within_four_ulp_of_the_standard_library(
            angle in -PI..=PI,
            radius_exp in -270.0f64..270.0,
            skew_exp in -30.0f64..30.0,
        ) {
            let (s, c) = angle.sin_cos();
            let r = 10f64.powf(radius_exp);
            let (y, x) = (s * r * 10f64.powf(skew_exp), c * r);
            let (got, want) = (atan2(y, x), y.atan2(x));
            prop_assert!(ulps(got, want) <= 4.0, "atan2({:e}, {:e}) = {:e}, want {:e}", y, x, got, want);
        }

        /// Odd in y, and mirrored in x: `atan2(y, -x) = sign(y) pi - atan2(y, x)`.
        #[test]
        fn symmetric_like_the_angle(y in -1e3f64..1e3, x in -1e3f64..1e3) {
            prop_assert_eq!(atan2(-y, x), -atan2(y, x));
            let mirrored = y.signum() * PI - atan2(y, x);
            prop_assert!((atan2(y, -x) - mirrored).abs() <= 4.0 * f64::EPSILON);
        }
    }
}
