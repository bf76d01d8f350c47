//! What each message the coupler receives does: the run description,
//! a statistics window fitted and answered, a PSD snapshot compared, a
//! peer's lifecycle; and the flow control of the kernel updates.

use super::*;

use schemas::messages::KernelUpdate;

/// Kernel updates sent ahead of the PSD snapshots that answer them. The
/// coupler sends an update only while fewer than this are unanswered, so
/// that macro-pbe's kernel buffer and the coupler's PSD buffer (each
/// [`schemas::bus::SUBSCRIBER_BUFFER`]) never fill: a full one would block
/// the coupler's send while macro-pbe blocks on its PSD send, a deadlock
/// that a fast micro side with more than 256 windows used to reach.
pub(super) const KERNEL_IN_FLIGHT: u32 = (schemas::bus::SUBSCRIBER_BUFFER / 2) as u32;

/// Sends the pending kernel updates that flow control allows.
pub(super) fn send_kernel_updates(
    state: &mut RunState,
    kernel_pub: &mut Publisher<schemas::messages::KernelUpdate>,
    rec: &mut Recorder,
) -> Result<bool> {
    let mut sent = false;
    while state.kernel_sent < state.psd_seen + KERNEL_IN_FLIGHT
        && let Some((log_time_ns, update)) = state.pending_kernel.pop_front()
    {
        rec.publish(kernel_pub, log_time_ns, &update)?;
        state.kernel_sent += 1;
        sent = true;
    }
    Ok(sent)
}

/// What handling a message may write to: the estimators, the coupler's
/// publishers and the recording.
pub(super) struct Outputs<'a> {
    pub(super) feeder: &'a mut Feeder,
    pub(super) kernel_pub: &'a mut Publisher<schemas::messages::KernelUpdate>,
    pub(super) comparison_pub: &'a mut Publisher<schemas::messages::Comparison>,
    pub(super) rec: &'a mut Recorder,
}

/// The first window of a bed that collides more than
/// [`ENDURING_CONTACTS`](crate::commands::enduring_contacts::ENDURING_CONTACTS)
/// times per particle per flow step is warned of, on stderr and in the
/// recording's log: its η counts enduring contacts, not a shear rate.
fn warn_of_enduring_contacts(
    state: &mut RunState,
    rec: &mut Recorder,
    w: &schemas::messages::StatsWindow,
    scene: &schemas::scene::Scene,
) -> Result<()> {
    use crate::commands::enduring_contacts::{per_particle_step, warning_if};
    let Some(dt_s) = scene.bed.as_ref().map(|b| b.flow_step_s) else {
        return Ok(());
    };
    if state.warned_enduring {
        return Ok(());
    }
    let Some(warning) = per_particle_step(std::slice::from_ref(w), dt_s).and_then(warning_if)
    else {
        return Ok(());
    };
    state.warned_enduring = true;
    let text = format!("window {} ({}–{} s): {warning}", w.window, w.t0_s, w.t1_s);
    eprintln!("coupler: warning: {text}");
    rec.log("coupler", schemas::foxglove::WARNING, &text)
}

/// The estimates after a window, as the closing summary prints them: η
/// with its interval and least squares, the cumulative K0 with its
/// interval, and what was fed when that is not the cumulative K0 (a
/// window's K0, the rate fit's K0(t) at the window's end, the size law's
/// E1 and α, whose E1 is the efficiency at V0, not a K0 for every pair, or
/// the power collision kernel with the K0 against its collisions).
fn estimates_line(
    update: &KernelUpdate,
    cumulative: &coupler::estimators::efficiency::Efficiency,
) -> String {
    use schemas::messages::K0Feed;
    let mut line = format!(
        "η = {:.4} 1/s (95 % [{:.4}, {:.4}]; least squares {:.4}), K0 = {:.4e} (95 % [{:.4e}, {:.4e}]) over {} collisions and {} aggregations",
        update.eta_per_s,
        update.eta_ci95.lo,
        update.eta_ci95.hi,
        update.eta_ls_per_s,
        cumulative.k0,
        cumulative.ci95.lo,
        cumulative.ci95.hi,
        update.collisions,
        update.aggregations
    );
    if update.collision_scale_per_s > 0.0 {
        line += &format!(
            "; fed the power kernel a (i^⅓ + j^⅓)^b with a = {:.4} 1/s, b = {:.4}, and K0 = {:.4e}, the merges over the collisions it predicts",
            update.collision_scale_per_s,
            update.collision_exponent,
            update.k0.at(update.t1_s)
        );
    } else if update.k0_size_exponent != 0.0 {
        line += &format!(
            "; fed the size law E(v) = E1 (v/V0)^-α with E1 = {:.4e} (the efficiency at V0), α = {:.4}",
            update.k0.at(update.t1_s),
            update.k0_size_exponent
        );
        let (lo, hi) = update
            .pair_efficiency
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), p| {
                (a.min(p.factor), b.max(p.factor))
            });
        if !update.pair_efficiency.is_empty() {
            line += &format!(
                ", times each of {} class pairs' own efficiency over it ({lo:.3}–{hi:.3})",
                update.pair_efficiency.len()
            );
        }
    } else if update.k0.at(update.t1_s) != cumulative.k0 {
        // a fitted feed falls back to the cumulative K0 until its fit has
        // enough windows: then there is nothing else to say
        let what = match update.k0_feed {
            K0Feed::Latest => "the last window's K0",
            _ => "the rate fit's K0(t) at the end",
        };
        line += &format!("; fed {what}, {:.4e}", update.k0.at(update.t1_s));
    }
    line
}

pub(super) fn handle(
    topic: &str,
    sent: &Sent,
    state: &mut RunState,
    out: &mut Outputs,
    scene: &schemas::scene::Scene,
    feeding: bool,
) -> Result<()> {
    let v0_m3 = scene.v0_m3();
    let Outputs {
        feeder,
        kernel_pub,
        comparison_pub,
        rec,
    } = out;
    if topic == RUN.name {
        state.run = Some(decode(topic, &sent.postcard)?);
    } else if topic == STATS.name {
        let w: schemas::messages::StatsWindow = decode(topic, &sent.postcard)?;
        rec.record_local(
            COLLISION_GRID,
            sent.header.log_time_ns,
            &schemas::foxglove::collision_grid(&w, sent.header.log_time_ns),
        )?;
        warn_of_enduring_contacts(state, rec, &w, scene)?;
        let (update, estimates, lines) = feeder.feed(&w, &scene.coupler);
        for line in &lines {
            rec.log("coupler", schemas::foxglove::INFO, line)?;
        }
        state.last_estimates = Some(estimates_line(&update, &estimates.efficiency));
        if feeding {
            if state.bursts.is_some() {
                let exposures = feeder.window_exposures();
                super::bursts::on_window(
                    state,
                    &exposures,
                    update,
                    scene,
                    sent.header.log_time_ns,
                )?;
            } else {
                let stop = judge(state, &update, scene);
                state
                    .pending_kernel
                    .push_back((sent.header.log_time_ns, update));
                if stop {
                    extrapolate(state, scene);
                }
            }
            send_kernel_updates(state, kernel_pub, rec)?;
        }
        state
            .micro_counts_by_window
            .insert(w.window, w.counts_t1.clone());
        state.windows_seen += 1;
        // under `bursts` the micro side's clock lags the macro side's
        state.sim_time_s = state.sim_time_s.max(w.t1_s);
    } else if topic == PSD.name {
        let snap: schemas::messages::PsdSnapshot = decode(topic, &sent.postcard)?;
        if let Some(micro) = state.micro_counts_by_window.remove(&snap.window)
            && feeding
        {
            let c = compare(&snap, &micro, v0_m3);
            rec.publish(comparison_pub, sent.header.log_time_ns, &c)?;
        }
        state.psd_seen += 1;
        // once the micro side has left lockstep, the macro side's time is the run's
        if !state.lockstep() {
            state.sim_time_s = state.sim_time_s.max(snap.t_s);
        }
        super::bursts::on_psd(state, scene);
    } else if topic == MICRO_LIFECYCLE.name || topic == MACRO_LIFECYCLE.name {
        let l: Lifecycle = decode(topic, &sent.postcard)?;
        state.versions.insert(l.process.clone(), l.version.clone());
        match l.event {
            LifecycleEvent::Finished if topic == MICRO_LIFECYCLE.name => {
                state.micro_finished = Some(l)
            }
            LifecycleEvent::Finished => state.macro_finished = Some(l),
            LifecycleEvent::Failed if state.failure.is_none() => {
                state.failure = Some(format!("{} failed: {}", l.process, l.reason));
            }
            LifecycleEvent::Started
                if l.reason != state.expect_started && state.failure.is_none() =>
            {
                let said = if l.reason.is_empty() {
                    "started afresh".to_owned()
                } else {
                    l.reason.clone()
                };
                let want = if state.expect_started.is_empty() {
                    "a fresh run (start it without --resume)".to_owned()
                } else {
                    format!(
                        "{} (start it with --resume on that boundary)",
                        state.expect_started
                    )
                };
                state.failure = Some(format!("{} {said}, but this run is {want}", l.process));
            }
            // the micro side's sim time within a long window, for the bar
            LifecycleEvent::Heartbeat if topic == MICRO_LIFECYCLE.name => {
                state.sim_time_s = state.sim_time_s.max(l.sim_time_s);
            }
            _ => {}
        }
    }
    Ok(())
}

/// Under `until-converged`, the verdict on the window `update` answers
/// (queued for the micro side); returns whether the micro side stops.
fn judge(state: &mut RunState, update: &KernelUpdate, scene: &schemas::scene::Scene) -> bool {
    let Some(test) = state.convergence.as_mut() else {
        return false;
    };
    if state.micro_stopped_after.is_some() {
        return false;
    }
    let v = test.judge(update);
    let last_window = update.window + 1 >= scene.windows();
    let stop = v.converged && !last_window;
    let reason = if stop {
        format!(
            "window {} (t = {} s): every estimate within its tolerance: {}; the micro side stops here, the macro side goes on alone to {} s with this η and K0(t)",
            update.window, update.t1_s, v.reason, scene.time.end_s
        )
    } else {
        format!(
            "window {} (t = {} s): {}: the micro side goes on",
            update.window, update.t1_s, v.reason
        )
    };
    let event = if stop {
        LifecycleEvent::MicroStop
    } else {
        LifecycleEvent::MicroContinue
    };
    state.pending_verdicts.push((update.t1_s, event, reason));
    if stop {
        state.micro_stopped_after = Some(update.window);
    }
    stop
}

/// The windows after the micro side's stop: its last update (the one
/// just queued) carried on, η as it was and K0(t) as fitted, each marked
/// `extrapolated`.
fn extrapolate(state: &mut RunState, scene: &schemas::scene::Scene) {
    let last = state
        .pending_kernel
        .back()
        .expect("the stopping window's update was just queued")
        .1
        .clone();
    carry_on(state, scene, &last, last.window + 1, scene.windows());
}

/// Queues `last` carried on to the macro side's windows `from..to`: η as
/// it was, K0(t) as fitted, each marked `extrapolated`, with its window's
/// times.
pub(super) fn carry_on(
    state: &mut RunState,
    scene: &schemas::scene::Scene,
    last: &KernelUpdate,
    from: u32,
    to: u32,
) {
    for k in from..to {
        let mut u = last.clone();
        u.window = k;
        u.t0_s = scene.window_start_s(k);
        u.t1_s = scene.window_start_s(k + 1);
        u.extrapolated = true;
        state
            .pending_kernel
            .push_back((schemas::sim_time_ns(u.t1_s), u));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use coupler::synthetic::{Scale, window};
    use schemas::messages::{K0Feed, RateFitChoice};
    use schemas::scene::K0Size;

    const V0: f64 = 1e-9;

    /// The closing line names the cumulative K0 as K0 in every mode, and
    /// says what was fed where that differs: the size law's E1 and α,
    /// or a window's K0; a cumulative feed adds nothing.
    #[test]
    fn the_closing_line_says_what_was_fed() {
        let scale = Scale {
            classes: 6,
            collisions: 200_000,
            aggregations: 300,
        };
        let line = |feed: K0Feed, size: K0Size| {
            let mut f =
                Feeder::with_options(V0, 0.0, feed, 5.0, RateFitChoice::Aicc).with_k0_size(size);
            let mut out = None;
            for k in 0..4 {
                let (u, e) = f.window(&window(k, scale, V0, 1e-3));
                out = Some((estimates_line(&u, &e.efficiency), u, e.efficiency));
            }
            out.expect("four windows")
        };
        let (plain, _, cumulative) = line(K0Feed::Cumulative, K0Size::Constant);
        assert!(
            plain.contains(&format!("K0 = {:.4e}", cumulative.k0)),
            "{plain}"
        );
        assert!(!plain.contains("fed"), "{plain}");

        let (sized, u, same) = line(K0Feed::Cumulative, K0Size::PowerLaw);
        assert_eq!(
            same.k0, cumulative.k0,
            "the size law leaves the cumulative K0"
        );
        assert!(u.k0_size_exponent != 0.0);
        assert!(
            sized.contains(&format!("K0 = {:.4e}", cumulative.k0)),
            "{sized}"
        );
        assert!(
            sized.contains(&format!("E1 = {:.4e}", u.k0.at(u.t1_s)))
                && sized.contains(&format!("α = {:.4}", u.k0_size_exponent)),
            "{sized}"
        );

        let (latest, u, _) = line(K0Feed::Latest, K0Size::Constant);
        assert_ne!(u.k0.at(u.t1_s), cumulative.k0);
        assert!(
            latest.contains(&format!(
                "fed the last window's K0, {:.4e}",
                u.k0.at(u.t1_s)
            )),
            "{latest}"
        );
    }
}
