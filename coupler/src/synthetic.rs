//! Synthetic statistics windows of a chosen scale, for the estimators'
//! bench (`coupler bench-estimators`) and tests: `classes` classes, every
//! class pair colliding (C(C + 1)/2 pairs), `collisions` collisions spread
//! over the pairs in proportion to K_ij N_i N_j, and `aggregations` merges
//! at evenly spaced times between classes that are occupied (by the shear
//! kernel's shape, or by any other with [`window_with`]). Deterministic.

use schemas::messages::{ClassCount, Merge, PairCount, StatsWindow};

use crate::estimators::eta_fit::shear_kernel_m3;

/// The scale of a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scale {
    pub classes: u32,
    pub collisions: u64,
    pub aggregations: u64,
}

/// Window `k` (of 1 s, [k, k + 1)) at `scale`, its collisions consistent
/// with η = `eta_per_s` in a bed of `volume_m3`.
pub fn window(k: u32, scale: Scale, v0_m3: f64, volume_m3: f64) -> StatsWindow {
    window_with(k, scale, volume_m3, |i, j| shear_kernel_m3(i, j, v0_m3))
}

/// [`window`] with its collisions spread over the pairs in proportion to
/// `kernel(i, j)` N_i N_j (any kernel shape, m³/s up to a constant).
pub fn window_with(
    k: u32,
    scale: Scale,
    volume_m3: f64,
    kernel: impl Fn(u32, u32) -> f64,
) -> StatsWindow {
    let c = scale.classes.max(2);
    // class numbers ∝ 1/i, at least enough for every merge that takes them
    let floor = 2 * scale.aggregations + 10;
    let counts: Vec<u64> = (1..=c).map(|i| floor + 100_000 / u64::from(i)).collect();
    // merges cycle over pairs whose product class exists
    let mut n = counts.clone();
    let mut merges = Vec::with_capacity(scale.aggregations as usize);
    let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ u64::from(k);
    let half = (c / 2).max(1);
    for m in 0..scale.aggregations {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let i = 1 + (state % u64::from(half)) as u32;
        let j = 1 + ((state >> 32) % u64::from(half)) as u32;
        let (i, j) = (i.min(j), i.max(j));
        let need = if i == j { 2 } else { 1 };
        if n[i as usize - 1] < need || n[j as usize - 1] < 1 {
            continue;
        }
        n[i as usize - 1] -= 1;
        n[j as usize - 1] -= 1;
        n[(i + j) as usize - 1] += 1;
        merges.push(Merge {
            t_s: f64::from(k) + (m as f64 + 0.5) / scale.aggregations as f64,
            i,
            j,
        });
    }
    // collisions ∝ K_ij N_i N_j
    let weight = |i: u32, j: u32| {
        let (a, b) = (counts[i as usize - 1] as f64, counts[j as usize - 1] as f64);
        kernel(i, j) * if i == j { a * (a - 1.0) / 2.0 } else { a * b }
    };
    let total: f64 = (1..=c)
        .flat_map(|i| (i..=c).map(move |j| (i, j)))
        .map(|(i, j)| weight(i, j))
        .sum();
    let mut aggregations_of = std::collections::BTreeMap::new();
    for m in &merges {
        *aggregations_of.entry((m.i, m.j)).or_insert(0u64) += 1;
    }
    let pairs = (1..=c)
        .flat_map(|i| (i..=c).map(move |j| (i, j)))
        .map(|(i, j)| {
            let aggregations = aggregations_of.get(&(i, j)).copied().unwrap_or(0);
            let collisions = ((scale.collisions as f64 * weight(i, j) / total).round() as u64)
                .max(aggregations)
                .max(1);
            PairCount {
                i,
                j,
                collisions,
                aggregations,
                refusals: 0,
            }
        })
        .collect();
    let as_counts = |v: &[u64]| {
        v.iter()
            .enumerate()
            .filter(|(_, x)| **x > 0)
            .map(|(i, &count)| ClassCount {
                class: i as u32 + 1,
                count,
            })
            .collect::<Vec<_>>()
    };
    StatsWindow {
        window: k,
        t0_s: f64::from(k),
        t1_s: f64::from(k + 1),
        counts_t0: as_counts(&counts),
        merges,
        pairs,
        counts_t1: as_counts(&n),
        bed_volume_m3: volume_m3,
        mean_bed_height_m: 0.1,
        pressure_drop_pa: 0.0,
        events: scale.collisions,
        wall_s: 0.0,
        cpu_s: 0.0,
    }
}
