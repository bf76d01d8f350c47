//! The coupler's checkpoint: its estimators and counters at a boundary.

use super::*;

/// What the coupler's checkpoint holds: the estimators and the run's
/// counters at a boundary (where every window before it has been fitted,
/// sent and answered, and nothing after it has been fitted).
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct CouplerState {
    pub(super) feeder: Feeder,
    pub(super) run: Option<RunDescription>,
    pub(super) micro_counts_by_window: BTreeMap<u32, Vec<ClassCount>>,
    pub(super) windows_seen: u32,
    pub(super) psd_seen: u32,
    pub(super) kernel_sent: u32,
    pub(super) sim_time_s: f64,
    pub(super) versions: BTreeMap<String, String>,
    pub(super) recorder_t_ns: u64,
    pub(super) acks_t_ns: u64,
    pub(super) convergence: Option<coupler::estimators::convergence::Convergence>,
}

impl CouplerState {
    pub(super) fn of(state: &RunState, feeder: &Feeder, rec: &Recorder, acks: &Acks) -> Self {
        CouplerState {
            feeder: feeder.clone(),
            run: state.run.clone(),
            micro_counts_by_window: state.micro_counts_by_window.clone(),
            windows_seen: state.windows_seen,
            psd_seen: state.psd_seen,
            kernel_sent: state.kernel_sent,
            sim_time_s: state.sim_time_s,
            versions: state.versions.clone(),
            recorder_t_ns: rec.t_ns,
            acks_t_ns: acks.t_ns,
            convergence: state.convergence.clone(),
        }
    }

    /// Puts the checkpoint's state back.
    pub(super) fn restore(
        self,
        state: &mut RunState,
        feeder: &mut Feeder,
        rec: &mut Recorder,
        acks: &mut Acks,
    ) {
        *feeder = self.feeder;
        state.run = self.run;
        state.micro_counts_by_window = self.micro_counts_by_window;
        state.windows_seen = self.windows_seen;
        state.psd_seen = self.psd_seen;
        state.kernel_sent = self.kernel_sent;
        state.sim_time_s = self.sim_time_s;
        state.versions.extend(self.versions);
        rec.t_ns = self.recorder_t_ns;
        acks.t_ns = self.acks_t_ns;
        state.convergence = self.convergence;
    }
}

/// Writes the coupler's checkpoint of boundary `windows_done`, once
/// everything recorded so far is in the file.
pub(super) fn write_checkpoint(
    ck: &Checkpointer<CouplerState>,
    windows_done: u32,
    state: &RunState,
    feeder: &Feeder,
    rec: &mut Recorder,
    acks: &Acks,
) -> Result<()> {
    rec.flush()?;
    let published = CHANNELS
        .iter()
        .filter(|c| c.publisher == Process::Coupler)
        .map(|c| TopicCount {
            topic: c.topic.into(),
            count: rec.counts.get(c.topic).copied().unwrap_or(0),
        })
        .collect();
    let s = CouplerState::of(state, feeder, rec, acks);
    if ck.write(windows_done, state.sim_time_s, published, &s)
        && let Some(dir) = ck.dir()
    {
        schemas::checkpoint::prune(dir);
    }
    Ok(())
}
