#!/usr/bin/env python3
"""Independent cross-check of `settle probe` (pure Python, standard library only).

Implements the regularized Stokeslet and the regularized Blakelet in the *paper's grouping*
(docs/FORMULAS.md section 2.2: the printed D_{i2l}, R and R^d, and P^d with the corrected sign
and last term), which is a different formulation from the one the Rust code uses (section 2.1),
then compares the two on random cases: targets on the wall, at the source, near and far from
the wall, several kappa and eta.

usage: scripts/probe_check.py [path/to/settle]     exit status 1 on any mismatch
"""
import json
import math
import random
import subprocess
import sys

SQPI = math.sqrt(math.pi)


def kd(a, b):
    return 1.0 if a == b else 0.0


def eps(i, j, k):
    return (i - j) * (j - k) * (k - i) / 2.0


def stokeslet_tensor(kappa, eta, r):
    rho = math.sqrt(sum(c * c for c in r))
    if rho == 0.0:
        return [[kd(i, j) * kappa / (2.0 * math.pi ** 1.5 * eta) for j in range(3)] for i in range(3)]
    e = math.exp(-kappa * kappa * rho * rho)
    erf = math.erf(kappa * rho)
    a = erf / rho + 2 * kappa * e / SQPI
    c = erf / rho - 2 * kappa * e / SQPI
    return [[(a * kd(i, j) + c * r[i] * r[j] / rho ** 2) / (8 * math.pi * eta) for j in range(3)] for i in range(3)]


def blakelet_tensor(kappa, eta, x, x0):
    y0 = x0[1]
    r = [x[k] - x0[k] for k in range(3)]
    big = [x[0] - x0[0], x[1] + y0, x[2] - x0[2]]
    g_r = stokeslet_tensor(kappa, eta, r)
    if y0 == 0.0:
        return [[0.0] * 3 for _ in range(3)]
    g_big = stokeslet_tensor(kappa, eta, big)
    rho = math.sqrt(sum(c * c for c in big))
    e = math.exp(-kappa * kappa * rho * rho)
    erf = math.erf(kappa * rho)
    bracket = erf / rho - 2 * kappa * e / SQPI

    def d_i2l(i, l):
        t1 = bracket / rho ** 2 * (kd(1, l) * big[i] - kd(i, 1) * big[l]
                                   + big[1] * (kd(i, l) - 3 * big[i] * big[l] / rho ** 2))
        t2 = -2 * kappa ** 2 * (2 * kappa * e / SQPI) * (kd(i, 1) * big[l] - big[1] * big[i] * big[l] / rho ** 2)
        return (t1 + t2) / (8 * math.pi * eta)

    def p_d(i, l):
        t1 = (erf / rho - 2 * kappa * (2 * kappa ** 2 * rho ** 2 + 1) * e / SQPI) / rho ** 2 \
            * (kd(i, l) - 3 * big[i] * big[l] / rho ** 2)
        t2 = -(8 * kappa ** 3 * e / SQPI) * big[i] * big[l] / rho ** 2
        return (t1 + t2) / (4 * math.pi)

    rot = erf / (4 * math.pi * rho ** 3) + kappa * (kappa ** 2 * rho ** 2 - 1) * e / (2 * math.pi ** 1.5 * rho ** 2)
    rot_d = erf / (4 * math.pi * rho ** 3) - kappa * e / (2 * math.pi ** 1.5 * rho ** 2)

    def rotlet(coef, i, l):
        return coef * sum(eps(i, l, m) * big[m] for m in range(3))

    out = [[0.0] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            v = g_r[i][j] - g_big[i][j]
            for l in range(3):
                m_jl = kd(j, l) - 2 * kd(j, 1) * kd(1, l)
                v -= 2 * y0 * m_jl * (d_i2l(i, l) - y0 / (2 * eta) * p_d(i, l))
                v += 2 * y0 / eta * (rotlet(rot, i, l) - rotlet(rot_d, i, l)) * eps(j, l, 1)
            out[i][j] = v
    return out


def velocities(req):
    tensor = stokeslet_tensor if req["kernel"] == "stokeslet" else None
    out = []
    for x in req["targets"]:
        u = [0.0, 0.0, 0.0]
        for s in req["sources"]:
            if tensor:
                t = stokeslet_tensor(req["kappa"], req["eta"], [x[k] - s["x"][k] for k in range(3)])
            else:
                t = blakelet_tensor(req["kappa"], req["eta"], x, s["x"])
            for i in range(3):
                u[i] += sum(t[i][j] * s["f"][j] for j in range(3))
        out.append(u)
    return out


def case(rng, kernel):
    kappa = 10 ** rng.uniform(-0.5, 1.7)
    eta = rng.choice([1.0, 0.37, 4.0])
    sources = []
    for _ in range(rng.randint(1, 4)):
        h = rng.choice([0.0, 0.3 / kappa, 2.0 / kappa, rng.uniform(0.05, 1.0), 10.0])
        sources.append({"x": [rng.uniform(-1, 1), h, rng.uniform(-1, 1)], "f": [rng.uniform(-1, 1) for _ in range(3)]})
    targets = [list(s["x"]) for s in sources]  # at the sources themselves
    for _ in range(4):
        targets.append([rng.uniform(-1, 1), 0.0, rng.uniform(-1, 1)])  # on the wall
        targets.append([rng.uniform(-1, 1), rng.uniform(0.01, 2.0), rng.uniform(-1, 1)])  # near
        targets.append([rng.uniform(-30, 30), rng.uniform(5.0, 40.0), rng.uniform(-30, 30)])  # far
    return {"kernel": kernel, "kappa": kappa, "eta": eta, "sources": sources, "targets": targets}


def main():
    exe = sys.argv[1] if len(sys.argv) > 1 else "target/release/settle"
    rng = random.Random(20261214)
    worst = 0.0
    for n in range(60):
        req = case(rng, "stokeslet" if n % 3 == 0 else "blakelet")
        got = json.loads(subprocess.run([exe, "probe"], input=json.dumps(req), capture_output=True,
                                        text=True, check=True).stdout)["velocities"]
        want = velocities(req)
        fscale = sum(math.sqrt(sum(c * c for c in s["f"])) for s in req["sources"])
        floor = 1e-13 * req["kappa"] * fscale / req["eta"]  # for velocities that vanish (wall points)
        for g, w, x in zip(got, want, req["targets"]):
            size = math.sqrt(sum(c * c for c in w))
            err = math.sqrt(sum((a - b) ** 2 for a, b in zip(g, w)))
            rel = err / max(size, floor / 1e-10)
            worst = max(worst, rel)
            if rel > 1e-10:
                print(f"MISMATCH {req['kernel']} kappa={req['kappa']} eta={req['eta']} x={x}: {g} vs {w}")
                return 1
    print(f"probe_check: 60 requests, worst relative difference {worst:.2e} (tolerance 1e-10)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
