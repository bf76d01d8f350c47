#!/usr/bin/env python3
"""The tables of an aggregation run's reading in docs/results/study:
merges and refusals by merged volume, and DPM against PBE at chosen times.

    scripts/aggregation-tables.py RUN_FOLDER_OR_MCAP [--at 10,20,30]
    scripts/aggregation-tables.py RUN --against OTHER_RUN [--at 10,20,30]

With --against, the two runs must share their micro side (the same scene
and seed with another feed): the script checks that every statistics
window is the same in both, then sets their PBEs side by side.

Reads the recording's JSON channels (/micro/stats, /macro/psd,
/coupler/comparison, /coupler/kernel) with the Python `mcap` package
(pip install mcap); a folder's segments are read in order.
"""
import argparse
import glob
import json
import math
import os
import re

from mcap.reader import make_reader


def segments(path):
    if os.path.isfile(path):
        return [path]
    files = glob.glob(os.path.join(path, "run*.mcap"))
    def index(f):
        m = re.search(r"run\.(\d+)\.mcap$", f)
        return int(m.group(1)) if m else 0
    return sorted(files, key=index)


def messages(path):
    out = {}
    for f in segments(path):
        with open(f, "rb") as fh:
            for _, ch, m in make_reader(fh).iter_messages():
                out.setdefault(ch.topic, []).append(json.loads(m.data))
    return out


BINS = [(2, 5), (6, 10), (11, 15), (16, 20), (21, 10**9)]


def refusals(stats):
    rows = {b: [0, 0, 0, 0] for b in BINS}
    total = [0, 0, 0, 0]
    for w in stats:
        for p in w["pairs"]:
            v = p["i"] + p["j"]
            attempts = p["aggregations"] + p["refusals"]
            for b in BINS:
                if b[0] <= v <= b[1]:
                    r = rows[b]
                    for k, x in enumerate([p["collisions"], attempts, p["aggregations"], p["refusals"]]):
                        r[k] += x
                        total[k] += x
    print("| merged volume (V0) | collisions | merge attempts | merged | refused for room | merged / attempts |")
    print("|---|---|---|---|---|---|")
    for b in BINS:
        c, a, m, r = rows[b]
        label = f"{b[0]}–{b[1]}" if b[1] < 10**9 else f"{b[0]} and more"
        share = f"{100 * m / a:.2f} %" if a else "–"
        print(f"| {label} | {c:.3g} | {a} | {m} | {r} | {share} |")
    c, a, m, r = total
    print(f"| all | {c:.3g} | {a} | {m} | {r} | {100 * m / a:.2f} % |")
    return total


def count(counts, cls):
    return next((c["count"] for c in counts if c["class"] == cls), 0)


def nearest(msgs, t):
    """The window end nearest t with a comparison, its comparison, PSD and
    statistics window."""
    comp = {round(c["t_s"], 9): c for c in msgs.get("/coupler/comparison", [])}
    key = min(comp, key=lambda k: abs(k - t))
    psd = next(s for s in msgs["/macro/psd"] if round(s["t_s"], 9) == key)
    stats = next(w for w in msgs["/micro/stats"] if round(w["t1_s"], 9) == key)
    return key, comp[key], psd, stats


def versus(msgs, times):
    classes = max(c["class"] for c in msgs["/micro/stats"][0]["counts_t0"])
    print(f"| t | μ0 | μ2 | L1 / Poisson | class 1: DPM, PBE | class {classes}: DPM, PBE |")
    print("|---|---|---|---|---|---|")
    for t in times:
        key, c, s, w = nearest(msgs, t)
        pbe = lambda k: s["numbers"][k - 1]
        print(
            f"| {key:g} s | {100 * c['rel_diff_mu0']:+.2f} % | {100 * c['rel_diff_mu2']:+.1f} % | "
            f"{c['l1_over_poisson']:.1f} | {count(w['counts_t1'], 1)}, {pbe(1):.0f} | "
            f"{count(w['counts_t1'], classes)}, {pbe(classes):.0f} |"
        )


def summary(msgs):
    stats = msgs["/micro/stats"]
    per_window = [len(w["merges"]) for w in stats]
    last = msgs["/coupler/kernel"][-1]
    walls = sum(w["wall_s"] for w in stats)
    print(f"aggregations: {sum(per_window)} over {stats[0]['t0_s']:g}–{stats[-1]['t1_s']:g} s; "
          f"first window {per_window[0]}, last {per_window[-1]}; micro wall {walls:.0f} s")
    fits = last["rate_fits"]
    for i, f in enumerate(fits):
        mark = " (chosen)" if i == last["rate_fit_chosen"] else ""
        print(f"  fit {f['rate']['kind']} {f['rate']['coefficients']} rel_err {f['rel_err']:.3f}{mark}")
    k0 = msgs["/coupler/kernel"]
    print(f"K0 first {k0[0]['k0']['coefficients'][0]:.3e}, last {last['k0']['coefficients'][0]:.3e} "
          f"[{last['k0_ci95']['lo']:.3e}, {last['k0_ci95']['hi']:.3e}]")
    print(f"η {last['eta_per_s']:.1f} 1/s, batch means [{last['eta_batch_ci95']['lo']:.1f}, "
          f"{last['eta_batch_ci95']['hi']:.1f}]")
    c0 = stats[0]["counts_t0"]
    c1 = stats[-1]["counts_t1"]
    n0 = sum(c["count"] for c in c0)
    v0 = sum(c["count"] * c["class"] for c in c0)
    m2 = lambda cs: sum(c["count"] * c["class"] ** 2 for c in cs)
    print(f"DPM μ0 {n0} → {sum(c['count'] for c in c1)}, μ1 {v0} V0 → {sum(c['count'] * c['class'] for c in c1)} V0, "
          f"μ2 {m2(c0)} → {m2(c1)} V0²")


MICRO_KEYS = ["t0_s", "t1_s", "counts_t0", "pairs", "merges", "counts_t1", "pressure_drop_pa", "events"]


def side_by_side(msgs, other, times):
    """The PBE of `msgs` beside that of `other`, whose micro side is the same."""
    a, b = msgs["/micro/stats"], other["/micro/stats"]
    if len(a) > len(b):
        raise SystemExit(f"the runs have {len(a)} and {len(b)} statistics windows")
    for wa, wb in zip(a, b):
        for k in MICRO_KEYS:
            if wa[k] != wb[k]:
                raise SystemExit(f"window {wa['window']}: the micro sides differ in {k}")
    print(f"the micro side is the same in both: {len(a)} windows (of {len(b)}), "
          f"{sum(p['collisions'] for w in a for p in w['pairs'])} collisions, "
          f"{sum(len(w['merges']) for w in a)} merges")
    classes = max(c["class"] for c in a[0]["counts_t0"])
    def alpha(m, t):
        fed = [k for k in m["/coupler/kernel"] if k["t1_s"] <= t + 1e-9]
        return fed[-1].get("k0_size_exponent", 0.0) if fed else 0.0
    # each run named by what it fed
    def label(m):
        sized = any(k.get("k0_size_exponent", 0.0) != 0.0 for k in m["/coupler/kernel"])
        return "size law" if sized else "one K0"
    A, B = label(other), label(msgs)
    print(f"| t | α fed | μ2: {A}, {B} | L1 / Poisson: {A}, {B} | class 1: DPM, {A}, {B} | class {classes}: DPM, {A}, {B} |")
    print("|---|---|---|---|---|---|")
    for t in times:
        key, ca, pa, w = nearest(other, t)
        _, cb, pb, _ = nearest(msgs, t)
        n = lambda s, k: s["numbers"][k - 1]
        print(
            f"| {key:g} s | {alpha(msgs, key):.2f} | {100 * ca['rel_diff_mu2']:+.1f} %, {100 * cb['rel_diff_mu2']:+.1f} % | "
            f"{ca['l1_over_poisson']:.1f}, {cb['l1_over_poisson']:.1f} | "
            f"{count(w['counts_t1'], 1)}, {n(pa, 1):.0f}, {n(pb, 1):.0f} | "
            f"{count(w['counts_t1'], classes)}, {n(pa, classes):.0f}, {n(pb, classes):.0f} |"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--at", default="10,20,30")
    ap.add_argument("--against", help="a run with the same micro side, whose PBE goes beside this one's")
    a = ap.parse_args()
    msgs = messages(a.recording)
    times = [float(t) for t in a.at.split(",")]
    if a.against:
        side_by_side(msgs, messages(a.against), times)
        return
    summary(msgs)
    print()
    refusals(msgs["/micro/stats"])
    print()
    versus(msgs, times)


if __name__ == "__main__":
    main()
