//! The kernel update's options against windows whose answer is known:
//! the sliding η over a bed whose collision rate doubles, and
//! `k0_feed = "latest"` and `"fitted"` against the window's own
//! efficiency and the aggregation-rate fit.

use coupler::estimators::feed::Feeder;
use coupler::synthetic::{Scale, window};
use schemas::messages::{K0Feed, K0Kind, RateFitChoice};

const V0: f64 = 5.0e-10;
const VOLUME: f64 = 1.0e-6;

fn scale(collisions: u64, aggregations: u64) -> Scale {
    Scale {
        classes: 6,
        collisions,
        aggregations,
    }
}

/// Ten 1 s windows with the same class numbers (so the same exposure),
/// 50 000 collisions in the first five and 100 000 in the last five: the
/// 5 s sliding η is the last five's, twice the first five's, and 4/3 of
/// the cumulative η (it once took six windows: the one ending 5 s before
/// was counted in). Each pair's count is rounded to a whole collision:
/// 21 pairs, so the ratios hold to ~21/50 000 = 4e-4. A sliding length
/// below a window's still takes the current window.
#[test]
fn the_sliding_eta_follows_a_change_the_cumulative_one_averages() {
    let mut f = Feeder::with_options(V0, 100.0, K0Feed::Cumulative, 5.0, RateFitChoice::Aicc);
    let mut first_half = 0.0;
    let mut last = None;
    for k in 0..10 {
        let n = if k < 5 { 50_000 } else { 100_000 };
        let (u, _) = f.window(&window(k, scale(n, 0), V0, VOLUME));
        if k == 4 {
            first_half = u.eta_per_s;
            assert!((u.eta_sliding_per_s / u.eta_per_s - 1.0).abs() < 1e-12);
        }
        last = Some(u);
    }
    let u = last.unwrap();
    assert!(
        (u.eta_sliding_per_s / first_half - 2.0).abs() < 1e-3,
        "{u:?}"
    );
    assert!((u.eta_sliding_per_s / u.eta_per_s - 4.0 / 3.0).abs() < 1e-3);
    // and its interval is the last five windows' alone: narrower than it
    // would be over one window, wider than the cumulative one's
    let rel = |i: schemas::messages::Interval, x: f64| (i.hi - i.lo) / x;
    assert!(rel(u.eta_sliding_ci95, u.eta_sliding_per_s) > rel(u.eta_ci95, u.eta_per_s));

    let mut short = Feeder::with_options(V0, 100.0, K0Feed::Cumulative, 0.5, RateFitChoice::Aicc);
    short.window(&window(0, scale(50_000, 0), V0, VOLUME));
    let (u, _) = short.window(&window(1, scale(100_000, 0), V0, VOLUME));
    assert!(
        (u.eta_sliding_per_s / u.eta_per_s - 4.0 / 3.0).abs() < 1e-3,
        "{u:?}"
    );
}

/// `latest`: the fed K0 is this window's efficiency alone, whatever the
/// windows before said (here 50, then 200 merges a window).
#[test]
fn k0_latest_feeds_the_window_alone() {
    let mut f = Feeder::with_options(V0, 0.0, K0Feed::Latest, 5.0, RateFitChoice::Aicc);
    for k in 0..6 {
        let merges = if k < 3 { 50 } else { 200 };
        let (u, _) = f.window(&window(k, scale(100_000, merges), V0, VOLUME));
        assert_eq!(u.k0.kind, K0Kind::Constant);
        assert_eq!(u.k0.at(0.0), u.k0_window, "window {k}");
        if k == 5 {
            // the cumulative efficiency lags: (3·50 + 3·200)/(6·200) of it
            let cumulative = (u.k0_ci95.lo + u.k0_ci95.hi) / 2.0;
            assert!(
                cumulative < 0.8 * u.k0_window,
                "{cumulative} {}",
                u.k0_window
            );
        }
    }
}

/// `fitted`: merges rising by a fixed step each window, so the straight
/// line fits the rate exactly; the fed K0(t) is that line over the
/// window's predicted collision rate, so it has the chosen form, its
/// ratio to the rate fit is the same at every time, and at the last
/// window's middle it is that window's own efficiency (to the line's
/// round-off and the merges' effect on the exposure, 1e-3).
#[test]
fn k0_fitted_keeps_the_rate_fit_form() {
    let mut f = Feeder::with_options(V0, 0.0, K0Feed::Fitted, 5.0, RateFitChoice::Aicc);
    let mut u = None;
    for k in 0..8 {
        let (x, _) = f.window(&window(
            k,
            scale(200_000, 100 + 40 * u64::from(k)),
            V0,
            VOLUME,
        ));
        if k < 3 {
            // fewer than four windows: no fit yet, the cumulative efficiency
            assert_eq!(x.k0.kind, K0Kind::Constant);
        }
        u = Some(x);
    }
    let u = u.unwrap();
    let fit = &u.rate_fits[u.rate_fit_chosen as usize];
    assert_eq!(u.k0.kind, fit.rate.kind);
    let ratio = |t: f64| u.k0.at(t) / fit.rate.at(t);
    for t in [1.0, 4.0, 7.5, 12.0] {
        assert!((ratio(t) / ratio(0.5) - 1.0).abs() < 1e-9, "t = {t}");
    }
    let mid = 0.5 * (u.t0_s + u.t1_s);
    assert!(
        (u.k0.at(mid) / u.k0_window - 1.0).abs() < 1e-3,
        "{} against {}",
        u.k0.at(mid),
        u.k0_window
    );
}

/// `k0_size = "power-law"`: the fed K0 and α make the PBE expect, over
/// every pair since aggregation began, as many merges as were counted
/// (the ML normalisation, to round-off), where one K0 does the same with
/// α = 0; and a scene feeding one K0 feeds α = 0.
#[test]
fn k0_power_law_expects_the_merges_counted() {
    use coupler::estimators::eta_fit::shear_kernel_m3;
    use schemas::scene::K0Size;
    let mut sized = Feeder::with_options(V0, 0.0, K0Feed::Cumulative, 5.0, RateFitChoice::Aicc)
        .with_k0_size(K0Size::PowerLaw);
    let mut plain = Feeder::with_options(V0, 0.0, K0Feed::Cumulative, 5.0, RateFitChoice::Aicc);
    for k in 0..5 {
        let w = window(k, scale(200_000, 300), V0, VOLUME);
        let (u, _) = sized.window(&w);
        let (p, _) = plain.window(&w);
        assert_eq!(p.k0_size_exponent, 0.0);
        assert!(
            u.k0_size_exponent.is_finite() && u.k0_size_exponent != 0.0,
            "{u:?}"
        );
        // the synthetic merges take classes from the lower half evenly,
        // whatever their collisions: against the shear kernel's
        // collisions, which grow with size, the efficiency falls
        assert!(u.k0_size_exponent > 0.0, "α = {}", u.k0_size_exponent);
        // the merges the fed kernel expects over the tally
        let expected = |f: &Feeder, u: &schemas::messages::KernelUpdate| -> f64 {
            f.tally()
                .pairs
                .iter()
                .map(|(&(i, j), t)| {
                    u.k0.at(0.0)
                        * f64::from(i + j).powf(-u.k0_size_exponent)
                        * u.eta_per_s
                        * shear_kernel_m3(i, j, V0)
                        * t.active_exposure_per_volume
                })
                .sum()
        };
        let counted = sized.tally().aggregations as f64;
        for (what, got) in [
            ("size law", expected(&sized, &u)),
            ("one K0", expected(&plain, &p)),
        ] {
            assert!(
                (got / counted - 1.0).abs() < 1e-9,
                "window {k}, {what}: {got} against {counted}"
            );
        }
    }
}
