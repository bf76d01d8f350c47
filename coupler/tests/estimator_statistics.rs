//! The estimators against ground truth: the well-mixed micro model with known
//! η and p, over many seeds. Runs are deterministic (fixed seeds), so these
//! are not flaky: they either hold for these 1000 samples or not.

use coupler::estimators::eta_fit::shear_kernel_m3;
use coupler::estimators::feed::Feeder;
use micro_dpm::well_mixed::{WellMixed, WellMixedParams};
use schemas::messages::StatsWindow;

const ETA: f64 = 50.0;
const P: f64 = 0.005;
const V0: f64 = 5.0e-10;
const VOLUME: f64 = 1.0e-6;
const SEEDS: u64 = 1000;

/// 400 particles over three classes, one 1 s window with aggregation on:
/// thousands of collisions and tens of merges, so the class numbers change
/// within the window.
fn window(seed: u64) -> StatsWindow {
    let mut sim = WellMixed::new(WellMixedParams {
        v0_m3: V0,
        volume_m3: VOLUME,
        eta_per_s: ETA,
        success_probability: P,
        initial_counts: vec![200, 120, 80],
        seed,
        collision_power: 3.0,
    });
    sim.run_window(0, 1.0, true)
}

struct Sample {
    /// Pairs whose interval covers the true ηK_ij, and pairs.
    pairs_covered: (u32, u32),
    eta_covered: bool,
    k0_covered: bool,
    naive_covered: bool,
    ml: f64,
    ls: f64,
    ml_half_width: f64,
    collisions: u64,
    merges: usize,
}

fn sample(seed: u64) -> Sample {
    let w = window(seed);
    let mut f = Feeder::new(V0, 0.0);
    let (update, est) = f.window(&w);
    // the biased estimator: exposure from the class numbers at t0, as if
    // nothing merged within the window
    let naive_expected: f64 = {
        let c = &w.counts_t0;
        let mut s = 0.0;
        for (a, ca) in c.iter().enumerate() {
            for cb in &c[a..] {
                let pairs = if ca.class == cb.class {
                    ca.count as f64 * (ca.count as f64 - 1.0) / 2.0
                } else {
                    ca.count as f64 * cb.count as f64
                };
                s += shear_kernel_m3(ca.class, cb.class, V0) * pairs * (w.t1_s - w.t0_s)
                    / w.bed_volume_m3;
            }
        }
        s
    };
    let n = est.eta.collisions;
    let ci = coupler::stats::intervals::poisson_mean(n, 0.05);
    let naive = schemas::messages::Interval {
        lo: ci.lo / naive_expected,
        hi: ci.hi / naive_expected,
    };
    let truth = |i: u32, j: u32| ETA * shear_kernel_m3(i, j, V0);
    let pairs_covered = update.surface.iter().fold((0, 0), |(c, n), p| {
        (
            c + u32::from(p.measured_ci95.contains(truth(p.i, p.j))),
            n + 1,
        )
    });
    Sample {
        pairs_covered,
        eta_covered: update.eta_ci95.contains(ETA),
        k0_covered: update.k0_ci95.contains(P),
        naive_covered: naive.contains(ETA),
        ml: est.eta.ml_per_s,
        ls: est.eta.ls_per_s,
        ml_half_width: (update.eta_ci95.hi - update.eta_ci95.lo) / 2.0,
        collisions: n,
        merges: w.merges.len(),
    }
}

/// The seeds' samples, made once for the tests that share them.
fn samples() -> &'static [Sample] {
    static SAMPLES: std::sync::OnceLock<Vec<Sample>> = std::sync::OnceLock::new();
    SAMPLES.get_or_init(|| (0..SEEDS).map(|s| sample(1000 + s)).collect())
}

fn rate(v: &[Sample], f: impl Fn(&Sample) -> bool) -> f64 {
    v.iter().filter(|s| f(s)).count() as f64 / v.len() as f64
}

#[test]
fn intervals_cover_the_truth_at_their_level_and_a_biased_estimator_does_not() {
    let v = samples();
    let mean_n = v.iter().map(|s| s.collisions as f64).sum::<f64>() / v.len() as f64;
    let mean_m = v.iter().map(|s| s.merges as f64).sum::<f64>() / v.len() as f64;
    let eta = rate(v, |s| s.eta_covered);
    let k0 = rate(v, |s| s.k0_covered);
    let naive = rate(v, |s| s.naive_covered);
    eprintln!(
        "{SEEDS} seeds, {mean_n:.0} collisions and {mean_m:.1} merges per run: η covered {:.1} %, K0 covered {:.1} %, t0-exposure η covered {:.1} %",
        100.0 * eta,
        100.0 * k0,
        100.0 * naive
    );
    assert!(mean_m > 30.0, "the scene must aggregate within the window");
    // the collision surface: each pair's K'_ij interval covers ηK_ij; the
    // exact (Garwood) intervals are conservative at small counts, as the
    // pairs of merged classes have, so a little above 95 %
    let (c, n) = v.iter().fold((0, 0), |a, s| {
        (a.0 + s.pairs_covered.0, a.1 + s.pairs_covered.1)
    });
    let pairs = c as f64 / n as f64;
    eprintln!(
        "K'_ij intervals cover ηK_ij in {:.1} % of {n} pair estimates",
        100.0 * pairs
    );
    assert!((0.94..=0.985).contains(&pairs), "pair coverage {pairs}");
    // binomial sampling error of a coverage over 1000 seeds: ±0.7 % (1σ)
    assert!((0.93..=0.97).contains(&eta), "η coverage {eta}");
    assert!((0.93..=0.97).contains(&k0), "K0 coverage {k0}");
    assert!(
        naive < 0.80,
        "the t0-exposure estimator should be visibly biased: coverage {naive}"
    );
}

#[test]
fn least_squares_and_maximum_likelihood_agree_within_their_errors() {
    let v = samples();
    let sd = |f: &dyn Fn(&Sample) -> f64| {
        let m = v.iter().map(f).sum::<f64>() / v.len() as f64;
        (
            m,
            (v.iter().map(|s| (f(s) - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt(),
        )
    };
    let (ml_mean, ml_sd) = sd(&|s: &Sample| s.ml);
    let (ls_mean, ls_sd) = sd(&|s: &Sample| s.ls);
    let (d_mean, d_sd) = sd(&|s: &Sample| s.ls - s.ml);
    let half = v.iter().map(|s| s.ml_half_width).sum::<f64>() / v.len() as f64;
    eprintln!(
        "ML {ml_mean:.3} ± {ml_sd:.3}, LS {ls_mean:.3} ± {ls_sd:.3}, LS − ML {d_mean:.3} ± {d_sd:.3}; mean 95 % half-width {half:.3}"
    );
    // ML is unbiased to within its standard error over 1000 seeds
    assert!(
        (ml_mean - ETA).abs() < 4.0 * ml_sd / (SEEDS as f64).sqrt(),
        "ML mean {ml_mean}"
    );
    // the interval's width matches the scatter (half-width ≈ 1.96 σ)
    assert!(
        (half / (1.96 * ml_sd) - 1.0).abs() < 0.1,
        "half-width {half} vs 1.96 σ {}",
        1.96 * ml_sd
    );
    // LS and ML are two estimates from the same counts: held to the
    // scatter of their difference over the seeds (measured 1.94, against
    // ML's 0.34 and LS's 1.97), not to a combined σ that assumes them
    // independent. The difference averages 0 to its standard error, and
    // ML, the efficient estimator for Poisson counts, scatters less than LS
    assert!(
        d_mean.abs() < 4.0 * d_sd / (SEEDS as f64).sqrt(),
        "mean LS − ML {d_mean} ± {d_sd}"
    );
    assert!(
        ml_sd < ls_sd,
        "ML scatters {ml_sd}, LS {ls_sd}: the maximum likelihood should be the tighter"
    );
    let within = rate(v, |s| (s.ls - s.ml - d_mean).abs() < 3.0 * d_sd);
    assert!(within > 0.99, "LS − ML within 3σ of its mean in {within}");
}

/// The batch-means interval of η (from the window-to-window scatter) on
/// the well-mixed scene, where counts are truly Poisson: over 400 seeds of
/// 8 windows its 95 % interval covers the true η in 91–99 % of runs
/// (binomial sd 1.1 %), and it is about as wide as the exact Poisson one.
#[test]
fn the_batch_means_interval_covers_eta_on_poisson_counts() {
    let (mut covered, mut width_ratio) = (0u32, 0.0);
    let seeds = 400;
    for seed in 0..seeds {
        let mut sim = WellMixed::new(WellMixedParams {
            v0_m3: V0,
            volume_m3: VOLUME,
            eta_per_s: ETA,
            success_probability: 0.0,
            initial_counts: vec![200, 120, 80],
            seed: 10_000 + seed,
            collision_power: 3.0,
        });
        let mut f = Feeder::new(V0, 10.0);
        let mut last = None;
        for k in 0..8u32 {
            let w = sim.run_window(k, 0.25 * (k + 1) as f64, false);
            last = Some(f.window(&w).0);
        }
        let u = last.unwrap();
        covered += u32::from(u.eta_batch_ci95.lo <= ETA && ETA <= u.eta_batch_ci95.hi);
        width_ratio +=
            (u.eta_batch_ci95.hi - u.eta_batch_ci95.lo) / (u.eta_ci95.hi - u.eta_ci95.lo);
    }
    let share = covered as f64 / seeds as f64;
    let ratio = width_ratio / seeds as f64;
    eprintln!("well mixed: batch means cover {share}, width / Poisson width {ratio:.3}");
    assert!((0.91..0.99).contains(&share), "covered in {share}");
    // t with 7 degrees of freedom and a scatter estimate: a little wider on average
    assert!((0.9..1.4).contains(&ratio), "width ratio {ratio}");
}

/// K0 as the quickstart scene runs it (2000 particles over five classes,
/// twelve windows of 0.5 s, aggregation from 1 s, p = 0.001, ~750
/// aggregations), over 300 seeds (fixed: the test is deterministic): the
/// Clopper–Pearson interval fed with the last window covers p in
/// 92.5–97.5 % of runs (binomial sd of the coverage: 1.3 %), and its mean
/// half-width is 1.96 standard deviations of the estimates' own scatter
/// to within 12 % (the sd of a sample sd over 300 runs is 4 %).
#[test]
#[ignore = "slow: ~75 s, whole well-mixed runs for the coverage of K0"]
fn k0_interval_covers_p_at_its_level_over_a_whole_run() {
    let v0 = std::f64::consts::PI / 6.0 * 1e-9;
    let p = 0.001;
    let seeds = 300u64;
    let (mut estimates, mut half, mut covered) = (Vec::new(), 0.0, 0u32);
    for seed in 0..seeds {
        let mut sim = WellMixed::new(WellMixedParams {
            v0_m3: v0,
            volume_m3: 5e-5,
            eta_per_s: 400.0,
            success_probability: p,
            initial_counts: vec![400; 5],
            seed: 777_000 + seed,
            collision_power: 3.0,
        });
        let mut f = Feeder::new(v0, 1.0);
        let mut last = None;
        for k in 0..12u32 {
            let (t0, t1) = (0.5 * f64::from(k), 0.5 * f64::from(k + 1));
            let w = sim.run_window(k, t1, t0 >= 1.0 - 1e-12);
            last = Some(f.window(&w).0);
        }
        let u = last.unwrap();
        let k0 = u.k0.coefficients[0];
        estimates.push(k0);
        half += 0.5 * (u.k0_ci95.hi - u.k0_ci95.lo);
        covered += u32::from(u.k0_ci95.lo <= p && p <= u.k0_ci95.hi);
    }
    let n = seeds as f64;
    let mean = estimates.iter().sum::<f64>() / n;
    let sd = (estimates.iter().map(|k| (k - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let (share, ratio) = (f64::from(covered) / n, half / n / (1.96 * sd));
    eprintln!(
        "K0 over {seeds} runs: mean {mean:.4e}, sd {sd:.3e}, covered {share}, half-width / 1.96 sd {ratio:.3}"
    );
    assert!((mean - p).abs() < 4.0 * sd / n.sqrt(), "mean {mean}");
    assert!((0.925..=0.975).contains(&share), "covered in {share}");
    assert!((ratio - 1.0).abs() < 0.12, "half-width / 1.96 sd = {ratio}");
}
