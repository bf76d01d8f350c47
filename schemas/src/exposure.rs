//! Pair exposures of a statistics window, from what the window carries.
//!
//! The exposure of an unordered class pair over [t0, t1) is
//! E_ij = ∫ N_i N_j dt (i ≠ j) and E_ii = ∫ N_i (N_i − 1)/2 dt, the number of
//! distinct pairs integrated over time [T4.3, MODEL.md §2.4]; with no
//! aggregation it is N_i N_j (t1 − t0). The class numbers are piecewise
//! constant between the window's merges, so the integral is exact.

use crate::messages::StatsWindow;

/// Exposures of every class pair up to `max_class`, upper triangle.
#[derive(Debug, Clone, PartialEq)]
pub struct Exposures {
    max_class: usize,
    /// Row-major upper triangle, (i, j) with 1 ≤ i ≤ j ≤ max_class.
    e: Vec<f64>,
}

fn tri(max: usize, i: usize, j: usize) -> usize {
    debug_assert!(1 <= i && i <= j && j <= max);
    let (i, j) = (i - 1, j - 1);
    i * max - i * (i + 1) / 2 + j
}

fn pairs_of(ni: f64, nj: f64, same: bool) -> f64 {
    if same { ni * (ni - 1.0) / 2.0 } else { ni * nj }
}

impl Exposures {
    /// Reconstructs the exposures of `w` from `counts_t0` and `merges`.
    /// Cost: O(C) per merge plus O(C²) once, C the largest class seen.
    pub fn from_window(w: &StatsWindow) -> Self {
        let mut max = w
            .counts_t0
            .iter()
            .map(|c| c.class as usize)
            .max()
            .unwrap_or(1);
        for m in &w.merges {
            max = max.max((m.i + m.j) as usize);
        }
        let mut n = vec![0.0f64; max + 1];
        for c in &w.counts_t0 {
            n[c.class as usize] = c.count as f64;
        }
        let size = max * (max + 1) / 2;
        let mut e = vec![0.0; size];
        let mut last = vec![w.t0_s; size];
        let flush_class = |n: &[f64], e: &mut [f64], last: &mut [f64], c: usize, t: f64| {
            for b in 1..=max {
                let (i, j) = if c <= b { (c, b) } else { (b, c) };
                let k = tri(max, i, j);
                e[k] += pairs_of(n[i], n[j], i == j) * (t - last[k]);
                last[k] = t;
            }
        };
        for m in &w.merges {
            let (i, j, k) = (m.i as usize, m.j as usize, (m.i + m.j) as usize);
            for c in [i, j, k] {
                flush_class(&n, &mut e, &mut last, c, m.t_s);
            }
            n[i] -= 1.0;
            n[j] -= 1.0;
            n[k] += 1.0;
        }
        for i in 1..=max {
            for j in i..=max {
                let k = tri(max, i, j);
                e[k] += pairs_of(n[i], n[j], i == j) * (w.t1_s - last[k]);
            }
        }
        Exposures { max_class: max, e }
    }

    pub fn max_class(&self) -> usize {
        self.max_class
    }

    /// E_ij (order of i, j does not matter), in pair·s; 0 outside the table.
    pub fn get(&self, i: u32, j: u32) -> f64 {
        let (i, j) = if i <= j {
            (i as usize, j as usize)
        } else {
            (j as usize, i as usize)
        };
        if i == 0 || j > self.max_class {
            return 0.0;
        }
        self.e[tri(self.max_class, i, j)]
    }

    /// Pairs (i ≤ j) with positive exposure.
    pub fn nonzero(&self) -> impl Iterator<Item = (u32, u32, f64)> + '_ {
        (1..=self.max_class).flat_map(move |i| {
            (i..=self.max_class).filter_map(move |j| {
                let v = self.e[tri(self.max_class, i, j)];
                (v > 0.0).then_some((i as u32, j as u32, v))
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{ClassCount, Merge};

    fn window(counts: &[(u32, u64)], merges: &[(f64, u32, u32)]) -> StatsWindow {
        StatsWindow {
            window: 0,
            t0_s: 1.0,
            t1_s: 3.0,
            counts_t0: counts
                .iter()
                .map(|&(class, count)| ClassCount { class, count })
                .collect(),
            merges: merges
                .iter()
                .map(|&(t_s, i, j)| Merge { t_s, i, j })
                .collect(),
            pairs: vec![],
            counts_t1: vec![],
            bed_volume_m3: 1.0,
            mean_bed_height_m: 1.0,
            pressure_drop_pa: 0.0,
            events: 0,
            wall_s: 0.0,
        }
    }

    #[test]
    fn without_merges_exposure_is_pairs_times_duration() {
        let x = Exposures::from_window(&window(&[(1, 10), (2, 4)], &[]));
        assert_eq!(x.get(1, 1), 45.0 * 2.0);
        assert_eq!(x.get(1, 2), 40.0 * 2.0);
        assert_eq!(x.get(2, 1), 40.0 * 2.0);
        assert_eq!(x.get(2, 2), 6.0 * 2.0);
        assert_eq!(x.nonzero().count(), 3);
    }

    #[test]
    fn a_merge_splits_the_integral_exactly() {
        // 3 of class 1; at t = 1.5 two merge into a class 2.
        let x = Exposures::from_window(&window(&[(1, 3)], &[(1.5, 1, 1)]));
        assert_eq!(x.get(1, 1), 3.0 * 0.5 + 0.0 * 1.5);
        assert_eq!(x.get(1, 2), 0.0 * 0.5 + 1.0 * 1.5);
        assert_eq!(x.get(2, 2), 0.0);
    }
}
