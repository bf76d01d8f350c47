//! Verlet neighbour lists in a walled box [docs/model.md §2.3]: every pair of
//! live spheres closer than R_a + R_b + skin, found through a cell list
//! whose cells are the largest diameter plus the skin wide. Both the
//! hard-sphere and the soft-sphere steps use it; the hard spheres also
//! search the cells directly for the few fast particles that outrun their
//! lists.

use crate::bed::particle::Kin;
use crate::collision::Vec3;

/// A neighbour list in CSR form, both directions: the neighbours of i are
/// `nbr[start[i]..start[i + 1]]`.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Default, PartialEq)]
pub struct NeighbourList {
    pub start: Vec<usize>,
    pub nbr: Vec<u32>,
}

impl NeighbourList {
    /// The list of `n` particles holding `entries` (particle, neighbour),
    /// each particle's neighbours in the order they come.
    pub fn from_entries(n: usize, entries: impl Iterator<Item = (usize, u32)> + Clone) -> Self {
        let (start, nbr) = bucket(n, entries);
        NeighbourList { start, nbr }
    }

    /// Each listed pair once (see [`ahead_of`]).
    pub fn ahead(&self) -> Self {
        ahead_of(&self.start, &self.nbr)
    }
}

/// Each pair of the CSR list (`start`, `nbr`) once: the neighbours j > i
/// of every i, in the order they have in the list.
pub fn ahead_of(start: &[usize], nbr: &[u32]) -> NeighbourList {
    let n = start.len().saturating_sub(1);
    let mut out = NeighbourList {
        start: Vec::with_capacity(n + 1),
        nbr: Vec::with_capacity(nbr.len() / 2 + 1),
    };
    out.start.push(0);
    for i in 0..n {
        out.nbr.extend(
            nbr[start[i]..start[i + 1]]
                .iter()
                .filter(|&&j| j as usize > i),
        );
        out.start.push(out.nbr.len());
    }
    out
}

/// A counting sort: the values of `entries` (bin, value) grouped by bin
/// in CSR form (`start` of length bins + 1), in the order they come.
fn bucket(
    bins: usize,
    entries: impl Iterator<Item = (usize, u32)> + Clone,
) -> (Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; bins + 1];
    for (b, _) in entries.clone() {
        start[b + 1] += 1;
    }
    for b in 0..bins {
        start[b + 1] += start[b];
    }
    let mut fill = start.clone();
    let mut values = vec![0u32; start[bins]];
    for (b, v) in entries {
        values[fill[b]] = v;
        fill[b] += 1;
    }
    (start, values)
}

/// The largest radius of the live spheres, m (0 if none).
pub fn largest_live_radius(kin: &[Kin], alive: &[bool]) -> f64 {
    kin.iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .map(|(k, _)| k.radius)
        .fold(0.0, f64::max)
}

/// Live spheres sorted into cells at least `width` wide: the 27 cells
/// around a point hold every sphere whose centre is within `width` of it.
pub struct CellGrid {
    size: Vec3,
    dims: [usize; 3],
    cell_start: Vec<usize>,
    order: Vec<u32>,
}

impl CellGrid {
    pub fn new(kin: &[Kin], alive: &[bool], size: Vec3, width: f64) -> Self {
        let dims = [0, 1, 2].map(|a| ((size[a] / width).floor() as usize).max(1));
        let mut grid = CellGrid {
            size,
            dims,
            cell_start: Vec::new(),
            order: Vec::new(),
        };
        let cells: Vec<(usize, u32)> = (0..kin.len())
            .filter(|&i| alive[i])
            .map(|i| (grid.flat(grid.cell_of(&kin[i].x)), i as u32))
            .collect();
        (grid.cell_start, grid.order) = bucket(dims[0] * dims[1] * dims[2], cells.into_iter());
        grid
    }

    fn cell_of(&self, p: &Vec3) -> [usize; 3] {
        [0, 1, 2].map(|a| {
            // `as` truncates and saturates below at 0: floor for p ≥ 0
            ((p[a] / self.size[a] * self.dims[a] as f64) as usize).min(self.dims[a] - 1)
        })
    }

    fn flat(&self, c: [usize; 3]) -> usize {
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    /// Calls `f` with every sphere in the cells around `p`, cell by cell
    /// in a fixed order.
    pub fn for_each_near(&self, p: &Vec3, mut f: impl FnMut(usize)) {
        let c = self.cell_of(p);
        let span = |a: usize| c[a].saturating_sub(1)..=(c[a] + 1).min(self.dims[a] - 1);
        for qa in span(0) {
            for qb in span(1) {
                for qc in span(2) {
                    let q = self.flat([qa, qb, qc]);
                    for &j in &self.order[self.cell_start[q]..self.cell_start[q + 1]] {
                        f(j as usize);
                    }
                }
            }
        }
    }
}

/// Cells per parallel task of a build (a fixed number, so that the list
/// does not depend on the number of threads).
const CELLS_PER_TASK: usize = 64;

/// The pairs of live spheres (`alive`) in the box `size` whose gap is
/// below `skin`. Each pair is found once, by the half-shell method: the
/// spheres are copied in cell order, and each cell is paired with itself
/// and the 13 neighbour cells ahead of it, so every candidate is read once
/// and from memory in cell order; in parallel over fixed blocks of cells.
/// The lists are then filled in both directions, in pair order.
pub fn build(kin: &[Kin], alive: &[bool], size: Vec3, skin: f64) -> NeighbourList {
    use rayon::prelude::*;
    let r_max = largest_live_radius(kin, alive);
    let grid = CellGrid::new(kin, alive, size, 2.0 * r_max + skin);
    // position and radius in cell order
    let sorted: Vec<[f64; 4]> = grid
        .order
        .iter()
        .map(|&i| {
            let (p, r) = (kin[i as usize].x, kin[i as usize].radius);
            [p.x, p.y, p.z, r + 0.5 * skin]
        })
        .collect();
    let [nx, ny, nz] = grid.dims;
    let ncell = nx * ny * nz;
    // the 13 offsets ahead of a cell, lexicographically
    let mut ahead = Vec::with_capacity(13);
    for da in -1i64..=1 {
        for db in -1i64..=1 {
            for dc in -1i64..=1 {
                if (da, db, dc) > (0, 0, 0) {
                    ahead.push([da, db, dc]);
                }
            }
        }
    }
    let close = |a: &[f64; 4], b: &[f64; 4]| {
        let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
        let reach = a[3] + b[3];
        dx * dx + dy * dy + dz * dz < reach * reach
    };
    let parts: Vec<Vec<(u32, u32)>> = (0..ncell.div_ceil(CELLS_PER_TASK))
        .into_par_iter()
        .map(|task| {
            let mut pairs = Vec::new();
            for c in task * CELLS_PER_TASK..((task + 1) * CELLS_PER_TASK).min(ncell) {
                let (ca, cb, cc) = (c / (ny * nz), (c / nz) % ny, c % nz);
                let own = grid.cell_start[c]..grid.cell_start[c + 1];
                for sa in own.clone() {
                    let a = &sorted[sa];
                    for (b, &j) in sorted[sa + 1..own.end]
                        .iter()
                        .zip(&grid.order[sa + 1..own.end])
                    {
                        if close(a, b) {
                            pairs.push((grid.order[sa], j));
                        }
                    }
                    for d in &ahead {
                        let q = [ca as i64 + d[0], cb as i64 + d[1], cc as i64 + d[2]];
                        if q[0] < 0
                            || q[1] < 0
                            || q[2] < 0
                            || q[0] >= nx as i64
                            || q[1] >= ny as i64
                            || q[2] >= nz as i64
                        {
                            continue;
                        }
                        let f = grid.flat([q[0] as usize, q[1] as usize, q[2] as usize]);
                        let cell = grid.cell_start[f]..grid.cell_start[f + 1];
                        for (b, &j) in sorted[cell.clone()].iter().zip(&grid.order[cell]) {
                            if close(a, b) {
                                pairs.push((grid.order[sa], j));
                            }
                        }
                    }
                }
            }
            pairs
        })
        .collect();
    let both = parts
        .iter()
        .flatten()
        .flat_map(|&(i, j)| [(i as usize, j), (j as usize, i)]);
    NeighbourList::from_entries(kin.len(), both)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    #[test]
    fn the_cell_list_finds_exactly_the_pairs_brute_force_finds() {
        let mut rng = Pcg64::seed_from_u64(3);
        let size = Vec3::new(0.02, 0.004, 0.03);
        let n = 400;
        let x: Vec<Vec3> = (0..n)
            .map(|_| {
                Vec3::new(
                    rng.random::<f64>() * size.x,
                    rng.random::<f64>() * size.y,
                    rng.random::<f64>() * size.z,
                )
            })
            .collect();
        let radius: Vec<f64> = (0..n)
            .map(|k| 5e-4 * (1.0 + (k % 3) as f64).cbrt())
            .collect();
        let alive: Vec<bool> = (0..n).map(|k| k % 7 != 0).collect();
        let skin = 3e-4;
        let kin: Vec<Kin> = (0..n)
            .map(|i| Kin {
                x: x[i],
                t: 0.0,
                v: Vec3::zeros(),
                radius: radius[i],
            })
            .collect();
        let list = build(&kin, &alive, size, skin);
        for i in 0..n {
            let mut got: Vec<u32> = list.nbr[list.start[i]..list.start[i + 1]].to_vec();
            got.sort();
            let want: Vec<u32> = (0..n)
                .filter(|&j| {
                    j != i
                        && alive[i]
                        && alive[j]
                        && (x[i] - x[j]).norm() < radius[i] + radius[j] + skin
                })
                .map(|j| j as u32)
                .collect();
            assert_eq!(got, want, "neighbours of {i}");
        }
        // each pair once, from its lower index, in the list's order
        let ahead = list.ahead();
        assert_eq!(ahead.nbr.len() * 2, list.nbr.len());
        for i in 0..n {
            let want: Vec<u32> = list.nbr[list.start[i]..list.start[i + 1]]
                .iter()
                .copied()
                .filter(|&j| j as usize > i)
                .collect();
            assert_eq!(
                ahead.nbr[ahead.start[i]..ahead.start[i + 1]],
                want[..],
                "pairs ahead of {i}"
            );
        }
    }
}
