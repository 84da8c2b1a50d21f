#!/usr/bin/env python3
"""Derives the Chebyshev coefficients of erfcx(s) = exp(s^2) erfc(s) on [1, 6.5] used by the
fast near-field kernels (crates/sheet-core/src/kernels/fast.rs), with mpmath at 40 digits.

The variable is t = 2/(2 + s), mapped linearly onto [-1, 1]; the fitted function is
h(t) = erfcx(s) / t. Prints the coefficients and the worst relative error of the
double-precision Clenshaw evaluation against mpmath on a fine grid.

usage: pip install mpmath; python3 scripts/fit_erfcx.py [degree]
"""
import sys

import mpmath as mp

mp.mp.dps = 40
S_LO, S_HI = mp.mpf(1), mp.mpf("6.5")
T_LO, T_HI = 2 / (2 + S_HI), 2 / (2 + S_LO)


def h_of_x(x):
    t = T_LO + (x + 1) * (T_HI - T_LO) / 2
    s = 2 / t - 2
    return mp.erfc(s) * mp.exp(s * s) / t


def chebyshev(n):
    nodes = [mp.cos(mp.pi * (k + mp.mpf(1) / 2) / n) for k in range(n)]
    vals = [h_of_x(x) for x in nodes]
    return [2 * mp.fsum(v * mp.cos(mp.pi * j * (k + mp.mpf(1) / 2) / n) for k, v in enumerate(vals)) / n
            for j in range(n)]


def clenshaw(c, x):
    b1 = b2 = 0.0
    for cj in reversed(c[1:]):
        b1, b2 = 2 * x * b1 - b2 + cj, b1
    return x * b1 - b2 + c[0] / 2


def main():
    deg = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    c = [float(v) for v in chebyshev(deg)]
    worst = 0.0
    t_lo, t_hi = float(T_LO), float(T_HI)
    for k in range(4001):
        s = 1 + 5.5 * k / 4000
        t = 2 / (2 + s)
        x = (2 * t - (t_lo + t_hi)) / (t_hi - t_lo)
        got = t * clenshaw(c, x)
        want = mp.erfc(s) * mp.exp(mp.mpf(s) ** 2)
        worst = max(worst, abs((got - want) / want))
    print(f"degree {deg}: worst relative error {float(worst):.2e}")
    print("t range", repr(t_lo), repr(t_hi))
    for v in c:
        print(f"    {v!r},")


if __name__ == "__main__":
    main()
