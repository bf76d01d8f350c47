//! The run as the coupler sees it.

use super::*;

/// State of the run as the coupler sees it.
#[derive(Default)]
pub(super) struct RunState {
    pub(super) run: Option<RunDescription>,
    pub(super) micro_counts_by_window: BTreeMap<u32, Vec<ClassCount>>,
    pub(super) windows_seen: u32,
    pub(super) psd_seen: u32,
    pub(super) micro_finished: Option<Lifecycle>,
    pub(super) macro_finished: Option<Lifecycle>,
    pub(super) failure: Option<String>,
    pub(super) versions: BTreeMap<String, String>,
    pub(super) sim_time_s: f64,
    /// One-way bus latency of each statistics window (publish → receive), ns.
    pub(super) stats_latency_ns: Vec<u64>,
    /// Kernel updates made but not yet sent (flow control, see
    /// [`KERNEL_IN_FLIGHT`]), with their log times.
    pub(super) pending_kernel: std::collections::VecDeque<(u64, schemas::messages::KernelUpdate)>,
    pub(super) kernel_sent: u32,
    /// Statistics windows recorded but not yet fitted.
    pub(super) pending_stats: std::collections::VecDeque<Sent>,
    /// Since when an exited peer's messages have been seen missing.
    pub(super) short_since: Option<Instant>,
    /// The checkpoint boundary (windows done) waiting for its last PSD
    /// snapshot; no further window is fitted meanwhile.
    pub(super) ckpt_wait: Option<u32>,
    /// What each peer's `started` must say: "" for a fresh run, "resumed
    /// from checkpoint wNNNNNN" for a resumed one.
    pub(super) expect_started: String,
    /// The last window's estimates, η and K0 with their intervals.
    pub(super) last_estimates: Option<String>,
    /// Whether a window's enduring contacts have been warned of (once a run).
    pub(super) warned_enduring: bool,
    /// `coupler.micro_policy = "until-converged"`: the test of each window.
    pub(super) convergence: Option<coupler::estimators::convergence::Convergence>,
    /// Verdicts made but not yet sent to the micro side: the window's end,
    /// whether it stops, why.
    pub(super) pending_verdicts: Vec<(f64, LifecycleEvent, String)>,
    /// The window after which the micro side was told to stop.
    pub(super) micro_stopped_after: Option<u32>,
    /// `coupler.micro_policy = "bursts"`: where the micro side is.
    pub(super) bursts: Option<super::bursts::Bursts>,
}

impl RunState {
    /// The micro side sends a window for each of the macro side's, as it
    /// did from the start: no stop or pause yet. Checkpoints are written
    /// only then (after it the three sides are at different windows).
    pub(super) fn lockstep(&self) -> bool {
        self.micro_stopped_after.is_none()
            && self
                .bursts
                .as_ref()
                .is_none_or(|b| b.phase == super::bursts::Phase::Lockstep)
    }

    /// The statistics windows the micro side sends: all of the scene's,
    /// or those up to the one it was told to stop after.
    pub(super) fn micro_windows(&self, windows: u32) -> u32 {
        self.micro_stopped_after.map_or(windows, |k| k + 1)
    }
}
