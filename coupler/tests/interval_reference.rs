//! The exact intervals against 40-digit references (mpmath, tails by
//! quadrature: `scripts/reference-intervals.py` remakes the table), from no
//! count to 10¹⁰, at 95 % and at 1 − 10⁻⁶, and a bound on each call's time.
//!
//! Tolerance: 1e-10 relative. Series, fractions and term-by-term binomial
//! sums are accurate to ~1e-13; above a = 1000 Temme's two-term expansion
//! moves a Poisson bound by ~c₂/a² (c₂(0) = 25/6048: 4e-9 absolute at
//! a = 1000, i.e. 4e-12 relative, the largest error measured, 5.1e-12).

use std::time::Instant;

use coupler::stats::intervals::{binomial_proportion, poisson_mean, student_t_two_sided};

struct Row {
    kind: String,
    k: u64,
    n: u64,
    alpha: f64,
    lo: f64,
    hi: f64,
}

fn rows() -> Vec<Row> {
    let text = include_str!("data/interval_reference.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |s: &str| {
                if s.is_empty() {
                    f64::NAN
                } else {
                    s.parse::<f64>().unwrap()
                }
            };
            Row {
                kind: f[0].to_string(),
                k: f[1].parse().unwrap(),
                n: if f[2].is_empty() {
                    0
                } else {
                    f[2].parse().unwrap()
                },
                alpha: f[3].parse().unwrap(),
                lo: num(f[4]),
                hi: num(f[5]),
            }
        })
        .collect()
}

fn close(got: f64, want: f64, what: &str) -> f64 {
    let err = if want == 0.0 {
        got.abs()
    } else {
        ((got - want) / want).abs()
    };
    assert!(
        err < 1e-10,
        "{what}: {got:e} against {want:e} (relative {err:e})"
    );
    err
}

#[test]
fn intervals_match_high_precision_references() {
    let rows = rows();
    assert!(rows.len() > 200, "{} reference rows", rows.len());
    let mut kinds = [0; 3];
    let mut worst = (0.0f64, String::new());
    let mut note = |e: f64, what: &str| {
        if e > worst.0 {
            worst = (e, what.to_string());
        }
    };
    for r in &rows {
        let what = format!("{} k = {} n = {} alpha = {}", r.kind, r.k, r.n, r.alpha);
        match r.kind.as_str() {
            "poisson" => {
                let i = poisson_mean(r.k, r.alpha);
                note(close(i.lo, r.lo, &format!("{what} lo")), &what);
                note(close(i.hi, r.hi, &format!("{what} hi")), &what);
                kinds[0] += 1;
            }
            "binomial" => {
                let i = binomial_proportion(r.k, r.n, r.alpha);
                note(close(i.lo, r.lo, &format!("{what} lo")), &what);
                note(close(i.hi, r.hi, &format!("{what} hi")), &what);
                kinds[1] += 1;
            }
            "student_t" => {
                note(
                    close(student_t_two_sided(r.k as f64, r.alpha), r.lo, &what),
                    &what,
                );
                kinds[2] += 1;
            }
            other => panic!("unknown kind {other}"),
        }
    }
    assert!(kinds.iter().all(|&c| c > 0), "{kinds:?}");
    eprintln!("largest relative error {:.1e} at {}", worst.0, worst.1);
}

/// The statrs defect: Beta(1, 2e7) did not return within 100 s. A bound
/// that catches a hang or a cost growing with the counts, not a speed
/// claim (`coupler bench-estimators` measures speed): 50 ms a pair of
/// intervals, ~300× the slowest measured (0.16 ms at k = 1e6, n = 1e10).
#[test]
fn every_interval_returns_quickly_at_any_count() {
    let mut worst = (0.0f64, String::new());
    for &n in &[
        1u64,
        10,
        1_000,
        2_000_000,
        20_000_000,
        1_000_000_000,
        10_000_000_000,
    ] {
        for &k in &[0u64, 1, 3, 100, 10_000, 1_000_000] {
            if k > n {
                continue;
            }
            for alpha in [0.05, 1e-6, 1e-12] {
                let t = Instant::now();
                let b = binomial_proportion(k, n, alpha);
                let p = poisson_mean(n, alpha);
                let dt = t.elapsed().as_secs_f64();
                assert!(
                    b.lo <= k as f64 / n as f64 && k as f64 / n as f64 <= b.hi,
                    "{k}/{n}: {b:?}"
                );
                assert!(p.lo <= n as f64 && n as f64 <= p.hi, "{n}: {p:?}");
                if dt > worst.0 {
                    worst = (dt, format!("k = {k}, n = {n}, alpha = {alpha}"));
                }
            }
        }
    }
    eprintln!(
        "slowest pair of intervals: {:.1} µs at {}",
        worst.0 * 1e6,
        worst.1
    );
    assert!(worst.0 < 50e-3, "{:.3} ms at {}", worst.0 * 1e3, worst.1);
}

/// Bounds move the right way with the counts: more successes, higher
/// bounds; more trials at the same rate, a narrower interval.
#[test]
fn bounds_are_monotone_in_the_counts() {
    for n in [100u64, 20_000_000, 10_000_000_000] {
        let mut last = binomial_proportion(0, n, 0.05);
        for k in [1u64, 2, 5, 10, 50, 99] {
            let i = binomial_proportion(k, n, 0.05);
            assert!(
                i.lo > last.lo && i.hi > last.hi,
                "k = {k}, n = {n}: {i:?} after {last:?}"
            );
            last = i;
        }
    }
    let mut last_width = f64::INFINITY;
    for n in [1_000u64, 100_000, 10_000_000, 1_000_000_000] {
        let i = binomial_proportion(n / 1000, n, 0.05);
        let w = i.hi - i.lo;
        assert!(w < last_width, "n = {n}: {i:?}");
        last_width = w;
    }
}
