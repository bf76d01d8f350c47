#!/usr/bin/env python3
"""High-precision reference values for the coupler's exact intervals.

Writes coupler/tests/data/interval_reference.csv: Garwood (Poisson mean),
Clopper–Pearson (binomial proportion) and Student t quantiles computed with
mpmath at 40 significant digits, the tails by tanh-sinh quadrature of the
density on breakpoints at the local scale (no series whose length grows
with the counts), each quantile by bracketed Newton on the logarithm of the
small tail. The Rust test `interval_reference` holds the coupler's
double-precision answers to these.

    python3 scripts/reference-intervals.py     # needs mpmath (pip install mpmath)
"""

import csv
import os
import sys

import mpmath as mp

mp.mp.dps = 40


def breakpoints(x, scale, toward, limit):
    """x, x ± scale·2^j towards `limit` (excluded), then the limit."""
    pts = [x]
    j = 0
    while True:
        p = x + toward * scale * mp.mpf(2) ** j
        if (toward < 0 and p <= limit) or (toward > 0 and p >= limit):
            break
        pts.append(p)
        j += 1
        if j > 200:
            break
    pts.append(limit)
    return pts if toward > 0 else pts[::-1]


def integrate(f, pts):
    return mp.fsum(mp.quad(f, [pts[i], pts[i + 1]]) for i in range(len(pts) - 1))


def gamma_tail(a, x, lower):
    """P(a, x) if lower else Q(a, x)."""
    a, x = mp.mpf(a), mp.mpf(x)
    lg = mp.loggamma(a)

    def dens(t):
        return mp.exp((a - 1) * mp.log(t) - t - lg) if t > 0 else mp.mpf(0)

    slope = abs((a - 1) / x - 1)
    scale = min(mp.sqrt(a), 1 / slope if slope > 0 else mp.sqrt(a), x / 4)
    if lower:
        return integrate(dens, breakpoints(x, scale, -1, mp.mpf(0)))
    return integrate(dens, breakpoints(x, scale, +1, mp.inf)[:-1] + [mp.inf])


def beta_tail(a, b, x, lower):
    """I_x(a, b) if lower else 1 − I_x(a, b)."""
    a, b, x = mp.mpf(a), mp.mpf(b), mp.mpf(x)
    lb = mp.loggamma(a) + mp.loggamma(b) - mp.loggamma(a + b)

    def dens(t):
        if t <= 0 or t >= 1:
            return mp.mpf(0)
        return mp.exp((a - 1) * mp.log(t) + (b - 1) * mp.log1p(-t) - lb)

    sd = mp.sqrt(a * b / ((a + b) ** 2 * (a + b + 1)))
    slope = abs((a - 1) / x - (b - 1) / (1 - x))
    scale = min(sd, 1 / slope if slope > 0 else sd, x / 4, (1 - x) / 4)
    if lower:
        return integrate(dens, breakpoints(x, scale, -1, mp.mpf(0)))
    return integrate(dens, breakpoints(x, scale, +1, mp.mpf(1)))


def solve(tail, dens, target, lower, x0, lo, hi):
    """x with tail(x) = target; tail rises with x when `lower`."""
    target = mp.mpf(target)
    x = mp.mpf(x0)
    for _ in range(200):
        f = tail(x)
        g = mp.log(f) - mp.log(target)
        if (g < 0) == lower:
            lo = x
        else:
            hi = x
        # Newton on ln(tail) in ln x
        dg = x * dens(x) / f * (1 if lower else -1)
        nxt = x * mp.exp(-g / dg) if dg != 0 else (lo + hi) / 2
        if g == 0 or abs(nxt - x) < mp.mpf(10) ** -32 * x:
            return nxt
        if not (lo < nxt < hi):
            nxt = (lo + hi) / 2 if hi != mp.inf else 2 * x
        if abs(nxt - x) < mp.mpf(10) ** -32 * x:
            return nxt
        x = nxt
    raise RuntimeError("no convergence")


def garwood(n, alpha):
    n = mp.mpf(n)

    def dens_for(a):
        lg = mp.loggamma(a)
        return lambda t: mp.exp((a - 1) * mp.log(t) - t - lg)

    if n == 0:
        lo = mp.mpf(0)
    else:
        lo = solve(lambda x: gamma_tail(n, x, True), dens_for(n), alpha / 2, True,
                   max(n - 2 * mp.sqrt(n), n / 10), mp.mpf(0), mp.inf)
    a = n + 1
    hi = solve(lambda x: gamma_tail(a, x, False), dens_for(a), alpha / 2, False,
               a + 2 * mp.sqrt(a) + 2, mp.mpf(0), mp.inf)
    return lo, hi


def clopper_pearson(k, n, alpha):
    k, n = mp.mpf(k), mp.mpf(n)

    def dens_for(a, b):
        lb = mp.loggamma(a) + mp.loggamma(b) - mp.loggamma(a + b)
        return lambda t: mp.exp((a - 1) * mp.log(t) + (b - 1) * mp.log1p(-t) - lb)

    def start(a, b, sign):
        m = a / (a + b)
        sd = mp.sqrt(a * b / ((a + b) ** 2 * (a + b + 1)))
        return min(max(m + sign * 2 * sd, m / 10), (1 + m) / 2)

    if k == 0:
        lo = mp.mpf(0)
    else:
        a, b = k, n - k + 1
        lo = solve(lambda x: beta_tail(a, b, x, True), dens_for(a, b), alpha / 2, True,
                   start(a, b, -1), mp.mpf(0), mp.mpf(1))
    if k == n:
        hi = mp.mpf(1)
    else:
        a, b = k + 1, n - k
        hi = solve(lambda x: beta_tail(a, b, x, False), dens_for(a, b), alpha / 2, False,
                   start(a, b, +1), mp.mpf(0), mp.mpf(1))
    return lo, hi


def student_t(nu, alpha):
    # P(|T| > t) = I_x(ν/2, ½) at x = ν/(ν + t²)
    a, b = mp.mpf(nu) / 2, mp.mpf(1) / 2
    lb = mp.loggamma(a) + mp.loggamma(b) - mp.loggamma(a + b)
    dens = lambda t: mp.exp((a - 1) * mp.log(t) + (b - 1) * mp.log1p(-t) - lb)
    x = solve(lambda x: beta_tail(a, b, x, True), dens, alpha, True,
              mp.mpf(nu) / (nu + 4), mp.mpf(0), mp.mpf(1))
    return mp.sqrt(nu * (1 - x) / x)


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = os.path.join(root, "coupler", "tests", "data", "interval_reference.csv")
    rows = []
    counts = [0, 1, 2, 5, 10, 100, 999, 1000, 1001, 10**4, 10**5, 10**6, 10**7,
              10**8, 10**9, 10**10]
    for alpha in ["0.05", "1e-6"]:
        for n in counts:
            lo, hi = garwood(n, mp.mpf(alpha))
            rows.append(["poisson", n, "", alpha, mp.nstr(lo, 25), mp.nstr(hi, 25)])
            print(rows[-1], file=sys.stderr)
    pairs = []
    for k in [0, 1, 2, 5, 10, 100, 1000, 10**4, 10**5, 10**6]:
        for n in [k, 2 * k + 1, 20, 1000, 10**5, 10**7, 2 * 10**7, 10**8, 10**9, 10**10]:
            if n >= k and n > 0 and (k, n) not in pairs:
                pairs.append((k, n))
    for alpha in ["0.05", "1e-6"]:
        for k, n in pairs:
            lo, hi = clopper_pearson(k, n, mp.mpf(alpha))
            rows.append(["binomial", k, n, alpha, mp.nstr(lo, 25), mp.nstr(hi, 25)])
            print(rows[-1], file=sys.stderr)
    for nu in [1, 2, 3, 4, 9, 29, 99]:
        t = student_t(nu, mp.mpf("0.05"))
        rows.append(["student_t", nu, "", "0.05", mp.nstr(t, 25), ""])
        print(rows[-1], file=sys.stderr)
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kind", "k", "n", "alpha", "lo", "hi"])
        w.writerows(rows)
    print(f"wrote {len(rows)} rows to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
