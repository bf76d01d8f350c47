//! Verlet neighbour lists in a walled box [MODEL.md §2.3.1]: every pair of
//! live spheres closer than R_a + R_b + skin, found through a cell list
//! whose cells are the largest diameter plus the skin wide. Both the
//! hard-sphere and the soft-sphere steps use it; the hard spheres also
//! search the cells directly for the few fast particles that outrun their
//! lists.

use crate::collision::Vec3;

/// A neighbour list in CSR form, both directions: the neighbours of i are
/// `nbr[start[i]..start[i + 1]]`, ascending in index within a cell.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NeighbourList {
    pub start: Vec<usize>,
    pub nbr: Vec<u32>,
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
    pub fn new(x: &[Vec3], alive: &[bool], size: Vec3, width: f64) -> Self {
        let dims = [0, 1, 2].map(|a| ((size[a] / width).floor() as usize).max(1));
        let mut grid = CellGrid {
            size,
            dims,
            cell_start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            order: Vec::new(),
        };
        let ncell = grid.cell_start.len() - 1;
        let cells: Vec<usize> = (0..x.len())
            .map(|i| {
                if alive[i] {
                    grid.flat(grid.cell_of(&x[i]))
                } else {
                    usize::MAX
                }
            })
            .collect();
        for &c in &cells {
            if c != usize::MAX {
                grid.cell_start[c + 1] += 1;
            }
        }
        for c in 0..ncell {
            grid.cell_start[c + 1] += grid.cell_start[c];
        }
        let mut fill = grid.cell_start.clone();
        grid.order = vec![0u32; grid.cell_start[ncell]];
        for (i, &c) in cells.iter().enumerate() {
            if c != usize::MAX {
                grid.order[fill[c]] = i as u32;
                fill[c] += 1;
            }
        }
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

    /// Calls `f` with every sphere in the 27 cells around `p`, cell by cell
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

/// Particles per parallel task of a build (a fixed size, so that the list
/// does not depend on the number of threads).
const CHUNK: usize = 1024;

/// The pairs of live spheres (`alive`) in the box `size` whose gap is
/// below `skin`; the particles' lists are found in parallel.
pub fn build(x: &[Vec3], radius: &[f64], alive: &[bool], size: Vec3, skin: f64) -> NeighbourList {
    use rayon::prelude::*;
    let n = x.len();
    let r_max = radius
        .iter()
        .zip(alive)
        .filter(|(_, a)| **a)
        .map(|(r, _)| *r)
        .fold(0.0, f64::max);
    let grid = CellGrid::new(x, alive, size, 2.0 * r_max + skin);
    let parts: Vec<(Vec<u32>, Vec<usize>)> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|chunk| {
            let range = chunk * CHUNK..((chunk + 1) * CHUNK).min(n);
            let mut nbr = Vec::with_capacity(range.len() * 16);
            let mut ends = Vec::with_capacity(range.len());
            for i in range {
                if alive[i] {
                    grid.for_each_near(&x[i], |j| {
                        let reach = radius[i] + radius[j] + skin;
                        if j != i && (x[i] - x[j]).norm_squared() < reach * reach {
                            nbr.push(j as u32);
                        }
                    });
                }
                ends.push(nbr.len());
            }
            (nbr, ends)
        })
        .collect();
    let mut list = NeighbourList {
        start: Vec::with_capacity(n + 1),
        nbr: Vec::with_capacity(parts.iter().map(|p| p.0.len()).sum()),
    };
    list.start.push(0);
    for (nbr, ends) in parts {
        let base = list.nbr.len();
        list.start.extend(ends.iter().map(|e| base + e));
        list.nbr.extend(nbr);
    }
    list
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
        let list = build(&x, &radius, &alive, size, skin);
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
    }
}
