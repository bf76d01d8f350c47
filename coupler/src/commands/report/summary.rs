//! The report's summary table: η, K0, counts, refusals, the size law.

use coupler::estimators::collision_models::{CollisionModel, compare};
use coupler::estimators::efficiency_models;
use coupler::estimators::size_efficiency::{MergedVolume, SizeLaw, by_merged_volume, fit_size_law};

use std::fmt::Write as _;

use super::recording::Data;

/// The merge attempts refused for lack of room, when there were any: why a
/// bed's K0 (merges per collision) lies below its scene's p.
pub(super) fn refusals_row(d: &Data) -> String {
    let (mut merged, mut refused) = (0u64, 0u64);
    for p in d.stats.iter().flat_map(|w| &w.pairs) {
        merged += p.aggregations;
        refused += p.refusals;
    }
    if refused == 0 {
        return String::new();
    }
    format!(
        "<tr><th>merge attempts refused for lack of room</th><td>{refused} of {} ({:.1} %): \
         K0 counts the merges per collision, so it lies below the merge probability by this share</td></tr>",
        merged + refused,
        100.0 * refused as f64 / (merged + refused) as f64
    )
}

/// The efficiency as a power of the merged volume, when the run merged at
/// two merged volumes at least ([`coupler::estimators::size_efficiency`]).
pub(super) fn size_law(d: &Data) -> Option<(Vec<MergedVolume>, SizeLaw)> {
    let data = by_merged_volume(&d.stats, d.run.aggregation_from_s);
    let law = fit_size_law(&data)?;
    Some((data, law))
}

pub(super) fn size_law_row(d: &Data) -> String {
    let Some((_, law)) = size_law(d) else {
        return String::new();
    };
    format!(
        "<tr><th>efficiency by merged size</th><td>E(v) = {:.3e} (v/V0)<sup>−α</sup>, \
         α = {:.2}, 95 % [{:.2}, {:.2}] over {} merges (Poisson ML, merges per collision by merged volume v: \
         efficiency.svg); α ≠ 0 means K0 depends on size, which a K0(t) · shear kernel cannot follow</td></tr>",
        law.e1, law.alpha, law.alpha_ci95.lo, law.alpha_ci95.hi, law.merges
    )
}

/// The collision kernel's shape, by AICc over the run's class pairs
/// ([`coupler::estimators::collision_models`]): each model's parameters,
/// its AICc above the best and its deviance from one kernel value a pair.
pub(super) fn collision_models_row(d: &Data) -> String {
    let t = &d.tally;
    let fits = compare(t, d.run.v0_m3);
    let Some(best) = fits.first().map(|f| f.aicc) else {
        return String::new();
    };
    let models: Vec<String> = fits
        .iter()
        .filter(|f| f.model != CollisionModel::Free)
        .map(|f| {
            let params: Vec<String> = f
                .parameters
                .iter()
                .map(|p| {
                    format!(
                        "{} = {:.4} [{:.4}, {:.4}]",
                        p.name, p.value, p.ci95.lo, p.ci95.hi
                    )
                })
                .collect();
            format!(
                "{}: {}, ΔAICc {:.1}, deviance {:.0}",
                f.model.name(),
                params.join(", "),
                f.aicc - best,
                f.deviance
            )
        })
        .collect();
    format!(
        "<tr><th>collision kernel by AICc</th><td>{}; over {} class pairs (Poisson ML of each \
         kernel shape: the shear kernel (i<sup>⅓</sup> + j<sup>⅓</sup>)³, kinetic theory's \
         (i<sup>⅓</sup> + j<sup>⅓</sup>)² √(1/i + 1/j), a power (i<sup>⅓</sup> + j<sup>⅓</sup>)<sup>b</sup>; \
         the deviance is the lack of fit against one kernel value a pair, about the pairs' number for a right shape; \
         intervals and AICc take the counts as independent Poisson draws, and a bed's come in bursts: read which \
         shape wins and by how much, not the intervals' width)</td></tr>",
        models.join("; "),
        fits.first().map_or(0, |f| f.pairs)
    )
}

/// The efficiency's form, by AICc over the pairs' merges while
/// aggregation was on ([`coupler::estimators::efficiency_models`]).
pub(super) fn efficiency_models_row(d: &Data) -> String {
    let t = &d.tally;
    let fits = efficiency_models::compare(t);
    let Some(best) = fits.first().map(|f| f.aicc) else {
        return String::new();
    };
    let models: Vec<String> = fits
        .iter()
        .filter(|f| f.model != efficiency_models::EfficiencyModel::PerPair)
        .map(|f| {
            let alpha = f.alpha.map_or(String::new(), |(a, ci)| {
                format!(", α = {a:.3} [{:.3}, {:.3}]", ci.lo, ci.hi)
            });
            format!(
                "{}: e = {:.3e} [{:.3e}, {:.3e}]{alpha}, ΔAICc {:.1}, deviance {:.0}",
                f.model.name(),
                f.e,
                f.e_ci95.lo,
                f.e_ci95.hi,
                f.aicc - best,
                f.deviance
            )
        })
        .collect();
    format!(
        "<tr><th>efficiency by AICc</th><td>{}; over {} class pairs that collided while aggregation was on \
         (binomial ML of the merges among their collisions: one e for all pairs, the study's K0, or \
         e (i + j)<sup>−α</sup> by merged volume; the deviance is the lack of fit against one efficiency a pair)</td></tr>",
        models.join("; "),
        fits.first().map_or(0, |f| f.pairs)
    )
}

/// Text for HTML: a scene name is the user's and may hold markup.
pub(super) fn html_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// The page's head and summary table: the run, η both ways, K0, the counts
/// and whatever the reader must be warned of.
pub(super) fn page_head(d: &Data, enduring: Option<&str>) -> String {
    let mut html = String::new();
    let k = d.kernels.last();
    let _ = write!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>{0} — fbagg report</title>\
<style>body{{font-family:sans-serif;max-width:1050px;margin:2em auto}} td,th{{padding:2px 10px;text-align:left}}</style></head><body>\
<h1>Run {0}: scene {1} ({2}, seed {3})</h1>",
        html_escape(&d.run.run_id),
        html_escape(&d.run.scene_name),
        html_escape(&d.run.model),
        d.run.seed
    );
    if let Some(k) = k {
        let _ = write!(
            html,
            "<table><tr><th>η (ML)</th><td>{:.5} 1/s, 95 % [{:.5}, {:.5}] (Poisson), [{:.5}, {:.5}] (batch means)</td></tr>\
<tr><th>η (least squares)</th><td>{:.5} 1/s; the fit's relative residual ‖K′ − ηK‖/‖K′‖ over the class pairs {:.3} (how far the measured kernel is from the shear kernel's shape, not an uncertainty of η){}</td></tr>\
<tr><th>K0 fed (last window)</th><td>{} ({}), 95 % [{:.3e}, {:.3e}]</td></tr>\
<tr><th>collisions, aggregations</th><td>{}, {}</td></tr>{}{}{}{}{}{}</table>",
            k.eta_per_s,
            k.eta_ci95.lo,
            k.eta_ci95.hi,
            k.eta_batch_ci95.lo,
            k.eta_batch_ci95.hi,
            k.eta_ls_per_s,
            k.eta_ls_rel_err,
            if k.aggregations > 0 {
                " (over every pair seen, the classes merging made among them: the \
                 least squares weighs each pair alike, so their few collisions move it \
                 far more than the ML, which weighs by exposure; `coupler table` \
                 measures a scene with aggregation off, the collision kernel alone, \
                 and its η differs from this run's by that)"
            } else {
                ""
            },
            k.k0,
            format!("{:?}", k.k0.kind).to_lowercase(),
            k.k0_ci95.lo,
            k.k0_ci95.hi,
            k.collisions,
            k.aggregations,
            refusals_row(d),
            size_law_row(d),
            collision_models_row(d),
            efficiency_models_row(d),
            enduring.map_or(String::new(), |w| format!(
                "<tr><th>warning: enduring contacts</th><td>{}</td></tr>",
                html_escape(w)
            )),
            d.truth.as_ref().map_or(String::new(), |t| format!(
                "<tr><th>set by the scene ([well_mixed])</th><td>η = {} 1/s (eta_true_per_s), \
                 K0 = p = {} (success_probability)</td></tr>",
                t.eta_true_per_s, t.success_probability
            ))
        );
    }
    html
}

#[cfg(test)]
mod escape_tests {
    #[test]
    fn markup_in_a_name_is_shown_not_run() {
        assert_eq!(
            super::html_escape("<script>alert('x&y')</script>"),
            "&lt;script&gt;alert(&#39;x&amp;y&#39;)&lt;/script&gt;"
        );
    }
}
