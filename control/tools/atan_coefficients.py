#!/usr/bin/env python3
"""Coefficients of `control/src/atan.rs`: a near-minimax polynomial for
g(t) = (atan(sqrt t) - sqrt t) / t^(3/2) on [0, 1], so that atan(s) = s + s^3 g(s^2).

Chebyshev interpolation (mpmath.chebyfit) at 60 digits, 20 coefficients (degree 19).
Prints the coefficients, lowest degree first, and the worst error of atan(s) evaluated in
double precision with Estrin's scheme, as the Rust code does, in units of the last place.
Run: python3 control/tools/atan_coefficients.py (needs mpmath).
"""
import math
import random

import mpmath

mpmath.mp.dps = 60


def g(t):
    if t == 0:
        return mpmath.mpf(-1) / 3
    s = mpmath.sqrt(t)
    return (mpmath.atan(s) - s) / (t * s)


c = [float(p) for p in reversed(mpmath.chebyfit(g, [0, 1], 20))]


def estrin(t):
    t2 = t * t
    t4 = t2 * t2
    t8 = t4 * t4
    t16 = t8 * t8
    p = [c[k] + c[k + 1] * t for k in range(0, 20, 2)]
    q = [p[k] + p[k + 1] * t2 for k in range(0, 10, 2)]
    r = [q[0] + q[1] * t4, q[2] + q[3] * t4]
    return (r[0] + r[1] * t8) + q[4] * t16


random.seed(1)
worst = 0.0
for i in range(100_000):
    s = random.random() if i % 2 else 10 ** random.uniform(-8, 0)
    exact = float(mpmath.atan(s))
    t = s * s
    worst = max(worst, abs((s + s * t * estrin(t)) - exact) / math.ulp(exact))
for x in c:
    print(f"    {x!r},")
print(f"worst error of atan(s), s in [0, 1]: {worst:.2f} ulp")
