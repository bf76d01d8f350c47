//! Pair exposures of a statistics window, from what the window carries.
//!
//! The exposure of an unordered class pair over [t0, t1) is
//! E_ij = ∫ N_i N_j dt (i ≠ j) and E_ii = ∫ N_i (N_i − 1)/2 dt, the number of
//! distinct pairs integrated over time [T4.3, docs/model.md §2.4]; with no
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

impl Exposures {
    /// Reconstructs the exposures of `w` from `counts_t0` and `merges`.
    ///
    /// Each class c keeps its own row: while N_c is constant,
    /// ∫ N_c N_b dt = N_c ΔS_b with S_b = ∫ N_b dt, so when N_c changes its
    /// row takes N_c (S_b(now) − S_b(then)) for every b at once. A merge
    /// changes three classes: cost O(C) per merge in contiguous rows (they
    /// vectorise), plus O(C²) once, C the largest class seen. The diagonal
    /// is ∫ N_c (N_c − 1)/2 dt = (∫ N_c² dt − S_c)/2.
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
        // class c is index c − 1
        let mut n = vec![0.0f64; max];
        for c in &w.counts_t0 {
            n[c.class as usize - 1] = c.count as f64;
        }
        // S_b at its class's last change, and the time of that change
        let mut s_last = vec![0.0f64; max];
        let mut t_last = vec![w.t0_s; max];
        // row c: ∫ N_c N_b dt so far, and S_b when N_c last changed
        let mut rows = vec![0.0f64; max * max];
        let mut seen = vec![0.0f64; max * max];
        let mut s_now = vec![0.0f64; max];
        let fill_s = |s_now: &mut [f64], n: &[f64], s_last: &[f64], t_last: &[f64], t: f64| {
            for b in 0..s_now.len() {
                s_now[b] = s_last[b] + n[b] * (t - t_last[b]);
            }
        };
        let flush = |rows: &mut [f64], seen: &mut [f64], s_now: &[f64], c: usize, nc: f64| {
            let row = &mut rows[c * max..(c + 1) * max];
            let then = &mut seen[c * max..(c + 1) * max];
            for ((r, t), s) in row.iter_mut().zip(then.iter()).zip(s_now) {
                *r += nc * (s - t);
            }
            then.copy_from_slice(s_now);
        };
        for m in &w.merges {
            let (i, j, k) = (m.i as usize - 1, m.j as usize - 1, (m.i + m.j) as usize - 1);
            fill_s(&mut s_now, &n, &s_last, &t_last, m.t_s);
            for c in [i, j, k] {
                flush(&mut rows, &mut seen, &s_now, c, n[c]);
            }
            for c in [i, j, k] {
                s_last[c] = s_now[c];
                t_last[c] = m.t_s;
            }
            n[i] -= 1.0;
            n[j] -= 1.0;
            n[k] += 1.0;
        }
        fill_s(&mut s_now, &n, &s_last, &t_last, w.t1_s);
        for (c, &nc) in n.iter().enumerate() {
            flush(&mut rows, &mut seen, &s_now, c, nc);
        }
        let size = max * (max + 1) / 2;
        let mut e = vec![0.0; size];
        for i in 1..=max {
            for j in i..=max {
                let v = rows[(i - 1) * max + (j - 1)];
                e[tri(max, i, j)] = if i == j { 0.5 * (v - s_now[i - 1]) } else { v };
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
            cpu_s: 0.0,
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

    /// Against the definition: every pair summed over every interval
    /// between merges, on 2000 merges over 12 classes.
    #[test]
    fn rows_equal_the_interval_by_interval_sum() {
        let mut state = 12345u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let counts: Vec<(u32, u64)> = (1..=6).map(|c| (c, 3000 / c as u64)).collect();
        let mut n = [0.0f64; 13];
        for &(c, k) in &counts {
            n[c as usize] = k as f64;
        }
        let mut merges = Vec::new();
        let mut t = 1.0;
        while merges.len() < 2000 {
            let (i, j) = (1 + next() % 6, 1 + next() % 6);
            let (i, j) = (i.min(j) as usize, i.max(j) as usize);
            if n[i] < 2.0 || n[j] < 1.0 {
                continue;
            }
            t += 0.9e-3 * (next() % 1000) as f64 / 1000.0;
            merges.push((t, i as u32, j as u32));
            n[i] -= 1.0;
            n[j] -= 1.0;
            n[i + j] += 1.0;
        }
        let w = window(&counts, &merges);
        let x = Exposures::from_window(&w);
        // brute force
        let mut n = vec![0.0f64; 13];
        for &(c, k) in &counts {
            n[c as usize] = k as f64;
        }
        let mut e = vec![vec![0.0f64; 13]; 13];
        let mut last = w.t0_s;
        let add = |n: &[f64], dt: f64, e: &mut Vec<Vec<f64>>| {
            for i in 1..13 {
                for j in i..13 {
                    e[i][j] += if i == j {
                        n[i] * (n[i] - 1.0) / 2.0
                    } else {
                        n[i] * n[j]
                    } * dt;
                }
            }
        };
        for &(t, i, j) in &merges {
            add(&n, t - last, &mut e);
            last = t;
            n[i as usize] -= 1.0;
            n[j as usize] -= 1.0;
            n[(i + j) as usize] += 1.0;
        }
        add(&n, w.t1_s - last, &mut e);
        for i in 1..13u32 {
            for j in i..13u32 {
                let want = e[i as usize][j as usize];
                let got = x.get(i, j);
                assert!(
                    (got - want).abs() <= 1e-11 * want.max(1.0),
                    "({i}, {j}): {got} against {want}"
                );
            }
        }
    }
}
