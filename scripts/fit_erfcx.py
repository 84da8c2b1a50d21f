#!/usr/bin/env python3
"""Derives the polynomial for erfcx(s) = exp(s^2) erfc(s) on [1, 6.5] used by the fast
near-field kernels (crates/sheet-core/src/kernels/vmath.rs), with mpmath at 50 digits.

With t = 2/(2 + s) mapped linearly onto x in [-1, 1] (endpoints 4/17 and 2/3 as doubles),
h(x) = erfcx(s)/t is interpolated at the Chebyshev points by a polynomial of the given
degree in the monomial basis (Horner form: one multiply-add per coefficient). Prints the
worst relative error of the double-precision evaluation against mpmath on a 4001-point
grid, the largest coefficient, and the coefficients (constant term first).

usage: pip install mpmath; python3 scripts/fit_erfcx.py [degree]     (the code uses 15)
"""
import sys

import mpmath as mp

mp.mp.dps = 50
T_LO = float(2 / (2 + mp.mpf("6.5")))
T_HI = float(2 / (2 + mp.mpf(1)))


def h(t):
    s = 2 / t - 2
    return mp.erfc(s) * mp.exp(s * s) / t


def main():
    deg = int(sys.argv[1]) if len(sys.argv) > 1 else 15
    n = deg + 1
    nodes = [mp.cos(mp.pi * (k + mp.mpf(1) / 2) / n) for k in range(n)]
    vals = [h(mp.mpf(T_LO) + (x + 1) * (mp.mpf(T_HI) - mp.mpf(T_LO)) / 2) for x in nodes]
    vandermonde = mp.matrix([[x ** j for j in range(n)] for x in nodes])
    coef = [float(c) for c in mp.lu_solve(vandermonde, mp.matrix(vals))]
    scale = 1 / (T_HI - T_LO)
    worst = 0
    for k in range(4001):
        s = 1 + 5.5 * k / 4000
        t = 2 / (2 + s)
        x = (2 * t - (T_LO + T_HI)) * scale
        p = coef[-1]
        for c in reversed(coef[:-1]):
            p = p * x + c
        want = mp.erfc(s) * mp.exp(mp.mpf(s) ** 2)
        worst = max(worst, abs((t * p - want) / want))
    print(f"degree {deg}: worst relative error {float(worst):.2e}, largest coefficient {max(map(abs, coef)):.3f}")
    for c in coef:
        print(f"    {c!r},")


if __name__ == "__main__":
    main()
