//! The recording as the report reads it: the run, its windows, kernels and
//! snapshots, and what the scene sets.

use std::path::Path;

use anyhow::{Context, Result};
use schemas::messages::{KernelUpdate, PsdSnapshot, RunDescription, StatsWindow};
use schemas::reader::Recording;
use schemas::topics::{KERNEL, PSD, RUN, STATS};

pub(super) struct Data {
    pub(super) run: RunDescription,
    pub(super) stats: Vec<StatsWindow>,
    pub(super) kernels: Vec<KernelUpdate>,
    pub(super) psd: Vec<PsdSnapshot>,
    pub(super) summary: std::collections::BTreeMap<String, String>,
    /// What the well-mixed scene sets (the truth its measurements are
    /// held against), from the recording's scene attachment.
    pub(super) truth: Option<schemas::scene::WellMixed>,
    /// A bed scene's flow step, s (for its collisions per particle per step).
    pub(super) flow_step_s: Option<f64>,
    /// Times at which the distributions figure also shows micro and macro, s.
    pub(super) at: Vec<f64>,
    /// The windows tallied as the coupler tallies them (aggregation on
    /// from the run's `aggregation_from_s`): what the kernel fits read.
    pub(super) tally: coupler::estimators::tally::Tally,
}

pub(super) fn load(path: &Path) -> Result<Data> {
    let rec = Recording::open(path)?;
    let run = rec
        .messages(RUN)?
        .into_iter()
        .next()
        .with_context(|| format!("{}: no run description (/micro/run)", path.display()))?
        .1;
    let scene = rec.scene().and_then(Result::ok);
    let stats: Vec<StatsWindow> = rec.payloads(STATS)?;
    let mut tally = coupler::estimators::tally::Tally::default();
    for w in &stats {
        tally.add(w, w.t0_s >= run.aggregation_from_s);
    }
    Ok(Data {
        run,
        stats,
        tally,
        kernels: rec.payloads(KERNEL)?,
        psd: rec.payloads(PSD)?,
        summary: rec.metadata.get("summary").cloned().unwrap_or_default(),
        flow_step_s: scene
            .as_ref()
            .and_then(|s| s.bed.as_ref())
            .map(|b| b.flow_step_s),
        truth: scene.and_then(|scene| scene.well_mixed),
        at: Vec::new(),
    })
}

/// A bed whose collisions are enduring contacts, when it is one: its η is
/// not a shear collision rate ([`crate::commands::enduring_contacts`]).
pub(super) fn enduring_contacts(d: &Data) -> Option<String> {
    use crate::commands::enduring_contacts::{per_particle_step, warning_if};
    warning_if(per_particle_step(&d.stats, d.flow_step_s?)?)
}

/// The window that ends nearest `t_s` and the macro snapshot at its end.
/// The window end nearest `t_s` among the micro side's windows and the
/// macro side's snapshots (which go on alone after an `until-converged`
/// stop), with what each side has there.
pub(super) fn at_time(
    d: &Data,
    t_s: f64,
) -> Option<(f64, Option<&StatsWindow>, Option<&PsdSnapshot>)> {
    let t = d
        .stats
        .iter()
        .map(|w| w.t1_s)
        .chain(d.psd.iter().map(|p| p.t_s))
        .min_by(|a, b| (a - t_s).abs().total_cmp(&(b - t_s).abs()))?;
    let w = d.stats.iter().find(|w| (w.t1_s - t).abs() < 1e-9);
    let p = d.psd.iter().find(|p| (p.t_s - t).abs() < 1e-9);
    Some((t, w, p))
}

/// The last time the recording has a window or a snapshot for, s.
pub(super) fn last_time(d: &Data) -> Option<f64> {
    d.stats
        .iter()
        .map(|w| w.t1_s)
        .chain(d.psd.iter().map(|p| p.t_s))
        .max_by(f64::total_cmp)
}
