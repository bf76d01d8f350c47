#!/usr/bin/env python3
"""Does a size-dependent aggregation efficiency explain where PBE and DPM part?

    scripts/size-efficiency.py RUN_FOLDER_OR_MCAP [--at 10,20,30]

Reads an aggregation run's recording (/micro/run, /micro/stats,
/coupler/kernel; pip install mcap numpy) and, in hindsight over the whole
run:

1. fits the efficiency per merged volume v (merges per collision, with
   the DPM's collisions as exposure) as E(v) = E1 (v/V0)^-alpha by Poisson
   maximum likelihood, alpha's 95 % interval by the profile likelihood;
2. integrates the discrete population balance (Smoluchowski's equation on
   the integer volumes k V0 the DPM's particles have: no grid error) from
   the DPM's counts at the first window's start, through the run's windows
   with each window's bed volume, for three kernels:
   - "K0 · shear": the study's factorisation, K0 the run's merges per
     collision, times eta (x^1/3 + y^1/3)^3 with the run's final eta;
   - "E(v) · shear": the fitted E(v) in place of K0;
   - "E(v) · measured": E(v) times the DPM's measured collision
     coefficient of each class pair (the run's final collision surface;
     the shear fit where a pair has under 100 collisions);
3. prints each against the DPM's counts at the chosen times: mu0 and mu2
   (PBE - DPM, relative), L1 over the DPM's Poisson noise
   (sum |dN_k| / sum sqrt(N_k)), and the smallest and the initial largest
   class.

Every rate is the recorded one; nothing is tuned to the distributions.
"""
import argparse
import importlib.util
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location(
    "aggregation_tables", os.path.join(HERE, "aggregation-tables.py")
)
tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tables)

VMAX = 200  # largest volume followed, V0 (the runs reach ~40)
STEPS_PER_WINDOW = 200


def by_merged_volume(stats):
    coll, merged = {}, {}
    for w in stats:
        for p in w["pairs"]:
            v = p["i"] + p["j"]
            coll[v] = coll.get(v, 0) + p["collisions"]
            merged[v] = merged.get(v, 0) + p["aggregations"]
    vs = np.array(sorted(coll), float)
    return vs, np.array([coll[v] for v in sorted(coll)], float), np.array(
        [merged[v] for v in sorted(coll)], float
    )


def fit_power(vs, c, m):
    """E(v) = E1 v^-alpha, Poisson ML: for each alpha E1 is closed-form."""

    def profile(alpha):
        e1 = m.sum() / (c * vs**-alpha).sum()
        mu = c * e1 * vs**-alpha
        keep = m > 0
        return (m[keep] * np.log(mu[keep])).sum() - mu.sum(), e1

    grid = np.linspace(0.0, 4.0, 4001)
    ll = np.array([profile(a)[0] for a in grid])
    k = int(ll.argmax())
    inside = grid[ll >= ll[k] - 1.92]
    return grid[k], profile(grid[k])[1], (inside.min(), inside.max())


def solve(stats, coeff, efficiency):
    """Discrete Smoluchowski: dN_k/dt = 1/2 sum_{i+j=k} R_ij - sum_j R_kj,
    R_ij = coeff_ij E(i+j) N_i N_j / V_bed (RK2, fixed steps)."""
    idx = np.arange(VMAX + 1)
    i, j = np.meshgrid(idx, idx, indexing="ij")
    k = np.where((i > 0) & (j > 0) & (i + j <= VMAX), coeff * efficiency(np.maximum(i + j, 1)), 0.0)
    target = (i + j).ravel()
    n = np.zeros(VMAX + 1)
    for c in stats[0]["counts_t0"]:
        n[c["class"]] = c["count"]

    def rate(n, volume):
        r = k * np.outer(n, n) / volume
        gain = 0.5 * np.bincount(target, weights=r.ravel(), minlength=2 * VMAX + 1)[: VMAX + 1]
        return gain - r.sum(axis=1)

    out = {}
    for w in stats:
        volume = w["bed_volume_m3"]
        dt = (w["t1_s"] - w["t0_s"]) / STEPS_PER_WINDOW
        for _ in range(STEPS_PER_WINDOW):
            half = n + 0.5 * dt * rate(n, volume)
            n = n + dt * rate(half, volume)
        out[round(w["t1_s"], 6)] = n.copy()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("--at", default="10,20,30")
    args = ap.parse_args()
    msgs = tables.messages(args.run)
    stats = msgs["/micro/stats"]
    last = msgs["/coupler/kernel"][-1]
    v0 = msgs["/micro/run"][0]["v0_m3"]
    eta = last["eta_per_s"]
    vs, c, m = by_merged_volume(stats)
    k0 = m.sum() / c.sum()
    alpha, e1, (lo, hi) = fit_power(vs, c, m)
    print(f"eta {eta:.2f} 1/s (ML, whole run); K0 {k0:.3e} merges per collision")
    print(f"E(v) = {e1:.3e} (v/V0)^-{alpha:.3f}, alpha 95 % [{lo:.3f}, {hi:.3f}] (Poisson ML over {int(m.sum())} merges)")
    print()
    print("| merged volume (V0) | collisions | merged | merged per collision | E(v) fitted |")
    print("|---|---|---|---|---|")
    for v, cv, mv in zip(vs, c, m):
        if v <= 30:
            print(f"| {int(v)} | {cv:.3g} | {int(mv)} | {mv / cv:.2e} | {e1 * v**-alpha:.2e} |")
    idx = np.arange(VMAX + 1)
    i, j = np.meshgrid(idx, idx, indexing="ij")
    with np.errstate(divide="ignore", invalid="ignore"):
        shear = eta * v0 * (np.cbrt(i) + np.cbrt(j)) ** 3
    measured = shear.copy()
    for s in last["surface"]:
        if s["collisions"] >= 100:
            a, b = s["i"], s["j"]
            if a <= VMAX and b <= VMAX:
                measured[a, b] = measured[b, a] = s["measured_m3_per_s"]
    power = lambda v: e1 * np.power(v, -alpha)
    models = {
        "K0 · shear": solve(stats, shear, lambda v: k0 + 0.0 * v),
        "E(v) · shear": solve(stats, shear, power),
        "E(v) · measured": solve(stats, measured, power),
    }
    dpm = {round(w["t1_s"], 6): {x["class"]: x["count"] for x in w["counts_t1"]} for w in stats}
    top = max(x["class"] for x in stats[0]["counts_t0"])
    moment = lambda counts, p: sum(n * v**p for v, n in counts.items())
    print()
    print(f"| t | kernel | μ0 | μ2 | L1 / Poisson | class 1 | class {top} |")
    print("|---|---|---|---|---|---|---|")
    for t in [float(x) for x in args.at.split(",")]:
        key = min(dpm, key=lambda k: abs(k - t))
        d = dpm[key]
        print(f"| {key:g} s | DPM | {moment(d, 0)} | {moment(d, 2):.4g} | | {d.get(1, 0)} | {d.get(top, 0)} |")
        noise = sum(math.sqrt(x) for x in d.values())
        for name, sol in models.items():
            n = sol[key]
            p = {v: n[v] for v in range(1, VMAX + 1)}
            l1 = sum(abs(p[v] - d.get(v, 0)) for v in range(1, VMAX + 1)) / noise
            print(
                f"| | {name} | {100 * (moment(p, 0) / moment(d, 0) - 1):+.2f} % | "
                f"{100 * (moment(p, 2) / moment(d, 2) - 1):+.1f} % | {l1:.2f} | {n[1]:.0f} | {n[top]:.0f} |"
            )


if __name__ == "__main__":
    main()
