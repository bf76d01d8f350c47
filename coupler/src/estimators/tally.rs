//! Cumulative collision statistics over the windows seen so far.

use std::collections::BTreeMap;

use schemas::exposure::Exposures;
use schemas::messages::StatsWindow;

/// Per unordered class pair (i ≤ j), summed over windows.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct PairTally {
    pub collisions: u64,
    /// The collisions of windows in which aggregation was on.
    pub active_collisions: u64,
    pub aggregations: u64,
    pub refusals: u64,
    /// Σ_windows E_ij / V_bed, in s/m³: the collisions expected per unit
    /// kernel (m³/s) [docs/model.md §2.4].
    pub exposure_per_volume: f64,
    /// The same over windows in which aggregation was on.
    pub active_exposure_per_volume: f64,
}

/// The coupler's memory of the micro side's windows.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Default)]
pub struct Tally {
    pub pairs: BTreeMap<(u32, u32), PairTally>,
    pub windows: u32,
    pub collisions: u64,
    pub active_collisions: u64,
    pub aggregations: u64,
    pub refusals: u64,
}

impl Tally {
    /// Adds a window. `aggregation_on`: collisions in it could merge.
    pub fn add(&mut self, w: &StatsWindow, aggregation_on: bool) {
        let x = Exposures::from_window(w);
        for (i, j, e) in x.nonzero() {
            let p = self.pairs.entry((i, j)).or_default();
            p.exposure_per_volume += e / w.bed_volume_m3;
            if aggregation_on {
                p.active_exposure_per_volume += e / w.bed_volume_m3;
            }
        }
        for pc in &w.pairs {
            let p = self.pairs.entry((pc.i, pc.j)).or_default();
            p.collisions += pc.collisions;
            p.aggregations += pc.aggregations;
            p.refusals += pc.refusals;
            self.collisions += pc.collisions;
            if aggregation_on {
                p.active_collisions += pc.collisions;
                self.active_collisions += pc.collisions;
            }
            self.aggregations += pc.aggregations;
            self.refusals += pc.refusals;
        }
        self.windows += 1;
    }

    /// Adds everything tallied in `other`.
    pub fn merge(&mut self, other: &Tally) {
        for (k, o) in &other.pairs {
            let p = self.pairs.entry(*k).or_default();
            p.collisions += o.collisions;
            p.active_collisions += o.active_collisions;
            p.aggregations += o.aggregations;
            p.refusals += o.refusals;
            p.exposure_per_volume += o.exposure_per_volume;
            p.active_exposure_per_volume += o.active_exposure_per_volume;
        }
        self.windows += other.windows;
        self.collisions += other.collisions;
        self.active_collisions += other.active_collisions;
        self.aggregations += other.aggregations;
        self.refusals += other.refusals;
    }
}
