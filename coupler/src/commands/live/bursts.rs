//! The `bursts` policy in the live loop: the micro side runs in lockstep
//! until the estimates converge, then pauses while the macro side goes on
//! alone for `burst_every_s`, runs again for `burst_windows` windows, and
//! pauses again if the burst is what the model predicts
//! ([`coupler::estimators::burst_check`]), or keeps running until a block
//! of windows is. The micro side's clock then lags the macro side's: its
//! windows are the bed's own next ones, fitted with the others, and the
//! macro side is fed the model they give, carried on to its own windows.

use super::*;

use coupler::estimators::burst_check::Reference;
use schemas::messages::KernelUpdate;

/// Where the micro side is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Phase {
    /// A window for each of the macro side's, as under `full`.
    Lockstep,
    /// Waiting after the window ending at `window_t1_s` (its own clock)
    /// until the macro side has answered `until_psd` windows.
    Paused { window_t1_s: f64, until_psd: u32 },
    /// Running: a burst, or the windows after a drift.
    Running,
    /// Told to stop: the macro side has all its windows.
    Stopped,
}

pub(super) struct Bursts {
    pub(super) phase: Phase,
    /// The macro side's next window without a kernel update queued.
    pub(super) next_macro: u32,
    /// What the running block is judged against.
    reference: Option<Reference>,
    /// The running block's windows: (N_k, E_k) and their updates.
    block: Vec<((u64, f64), KernelUpdate)>,
}

impl Bursts {
    /// In lockstep, `windows_done` windows in (a resumed run's).
    pub(super) fn new(windows_done: u32) -> Self {
        Bursts {
            phase: Phase::Lockstep,
            next_macro: windows_done,
            reference: None,
            block: Vec::new(),
        }
    }
}

/// A statistics window fitted into `update`; `exposures` are every
/// window's (N_k, E_k) so far, this one last.
pub(super) fn on_window(
    state: &mut RunState,
    exposures: &[(u64, f64)],
    update: KernelUpdate,
    scene: &schemas::scene::Scene,
    log_time_ns: u64,
) -> Result<()> {
    let Some(b) = state.bursts.as_mut() else {
        return Ok(());
    };
    let windows = scene.windows();
    let k = update.window;
    let at = format!("window {k} (t = {} s)", secs(update.t1_s));
    let last_micro = k + 1 >= windows;
    match b.phase {
        Phase::Lockstep => {
            b.next_macro = k + 1;
            state
                .pending_kernel
                .push_back((log_time_ns, update.clone()));
            let test = state
                .convergence
                .as_mut()
                .context("the bursts policy runs without its convergence test")?;
            let v = test.judge(&update);
            if v.converged && !last_micro {
                let why = format!("{at}: every estimate within its tolerance: {}", v.reason);
                pause(state, &update, exposures, scene, why);
            } else {
                continue_after(state, &update, format!("{at}: {}", v.reason));
            }
        }
        Phase::Running => {
            let own = *exposures.last().context("a window without exposure")?;
            b.block.push((own, update.clone()));
            if last_micro {
                // the bed has reached the scene's end: the macro side gets
                // the rest from this window's model
                let from = b.next_macro;
                b.next_macro = windows;
                b.phase = Phase::Stopped;
                super::handle::carry_on(state, scene, &update, from, windows);
                continue_after(
                    state,
                    &update,
                    format!("{at}: the micro side has reached the scene's end"),
                );
                return Ok(());
            }
            let m = scene.coupler.burst_windows as usize;
            if b.block.len() < m {
                let why = format!("{at}: window {} of the {m} of this block", b.block.len());
                continue_after(state, &update, why);
                return Ok(());
            }
            let verdict = b.reference.as_ref().map(|r| {
                let (seen, updates): (Vec<(u64, f64)>, Vec<KernelUpdate>) =
                    b.block.iter().cloned().unzip();
                r.judge(&seen, &updates, scene.time.aggregation_from_s)
            });
            match verdict {
                Some(v) if v.predicted => {
                    let why = format!("{at}: the block is what the model predicts: {}", v.reason);
                    pause(state, &update, exposures, scene, why);
                }
                other => {
                    b.reference = Reference::new(exposures, &update);
                    b.block.clear();
                    let reason = other.map_or("no reference".into(), |v| v.reason);
                    continue_after(
                        state,
                        &update,
                        format!(
                            "{at}: the block is not what the model predicts ({reason}); the micro side goes on until a block of {} is",
                            count_windows(m as u32)
                        ),
                    );
                }
            }
        }
        Phase::Paused { .. } | Phase::Stopped => {
            bail!(
                "micro-dpm sent window {k} while it was told to {}",
                if b.phase == Phase::Stopped {
                    "stop"
                } else {
                    "pause"
                }
            );
        }
    }
    Ok(())
}

/// After a PSD snapshot: a pause whose macro windows are all answered
/// ends, and the next burst begins.
pub(super) fn on_psd(state: &mut RunState, scene: &schemas::scene::Scene) {
    let Some(b) = state.bursts.as_mut() else {
        return;
    };
    if let Phase::Paused {
        window_t1_s,
        until_psd,
    } = b.phase
        && state.psd_seen >= until_psd
    {
        b.phase = Phase::Running;
        state.pending_verdicts.push((
            window_t1_s,
            LifecycleEvent::MicroContinue,
            format!(
                "burst: the macro side has reached {} s; the micro side runs {} from its t = {} s",
                secs(scene.window_start_s(until_psd)),
                count_windows(scene.coupler.burst_windows),
                secs(window_t1_s)
            ),
        ));
    }
}

/// The micro side pauses after `update`'s window, or stops when the
/// macro side has no more than a pause's worth of windows left.
fn pause(
    state: &mut RunState,
    update: &KernelUpdate,
    exposures: &[(u64, f64)],
    scene: &schemas::scene::Scene,
    why: String,
) {
    let Some(b) = state.bursts.as_mut() else {
        return;
    };
    let windows = scene.windows();
    let every = scene.burst_every_windows();
    b.reference = Reference::new(exposures, update);
    b.block.clear();
    let from = b.next_macro;
    if windows - from <= every || b.reference.is_none() {
        b.next_macro = windows;
        b.phase = Phase::Stopped;
        state.micro_stopped_after = Some(update.window);
        state.pending_verdicts.push((
            update.t1_s,
            LifecycleEvent::MicroStop,
            format!(
                "{why}; the micro side stops here, the macro side goes on alone to {} s with this η and K0(t)",
                scene.time.end_s
            ),
        ));
        super::handle::carry_on(state, scene, update, from, windows);
    } else {
        let to = from + every;
        b.next_macro = to;
        b.phase = Phase::Paused {
            window_t1_s: update.t1_s,
            until_psd: to,
        };
        state.pending_verdicts.push((
            update.t1_s,
            LifecycleEvent::MicroPause,
            format!(
                "{why}; the micro side pauses at its t = {} s while the macro side goes on alone to {} s",
                secs(update.t1_s),
                secs(scene.window_start_s(to))
            ),
        ));
        super::handle::carry_on(state, scene, update, from, to);
    }
}

fn continue_after(state: &mut RunState, update: &KernelUpdate, why: String) {
    state.pending_verdicts.push((
        update.t1_s,
        LifecycleEvent::MicroContinue,
        format!("{why}: the micro side goes on"),
    ));
}

/// A time for the verdicts' words: `0.9`, not `0.9000000000000001`.
fn secs(t_s: f64) -> f64 {
    (t_s * 1e9).round() / 1e9
}

fn count_windows(n: u32) -> String {
    if n == 1 {
        "1 window".into()
    } else {
        format!("{n} windows")
    }
}
