//! Volume grids [docs/model.md §1.1]: cells [x_{i−½}, x_{i+½}) with pivots x_i.
//!
//! * uniform: pivots k·V0 (k = 1..I), edges (k ± ½)·V0: the micro side's
//!   integer classes exactly;
//! * geometric with ratio r: x_1 = V0, x_{i+1} = r·x_i, edges at the
//!   geometric means of neighbouring pivots (x_{i+½} = sqrt(x_i x_{i+1}), so
//!   x_{i+½} = r·x_{i−½}); the first cell starts at x_1/sqrt(r).

use schemas::messages::ClassCount;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum GridError {
    #[error("grid: {0}")]
    Invalid(String),
    #[error(
        "class {class} (volume {volume_m3:e} m³) is past the grid's last edge {edge_m3:e} m³; raise `macro.cells`"
    )]
    TooShort {
        class: u32,
        volume_m3: f64,
        edge_m3: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GridKind {
    Uniform,
    Geometric { ratio: f64 },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub kind: GridKind,
    pub v0_m3: f64,
    /// Pivot volumes x_1..x_I, m³.
    pub pivots: Vec<f64>,
    /// Edges x_{½}..x_{I+½} (I + 1 of them), m³.
    pub edges: Vec<f64>,
}

impl Grid {
    pub fn uniform(cells: usize, v0_m3: f64) -> Result<Self, GridError> {
        if cells < 2 || !(v0_m3 > 0.0 && v0_m3.is_finite()) {
            return Err(GridError::Invalid(format!(
                "need ≥ 2 cells and V0 > 0 (got {cells}, {v0_m3})"
            )));
        }
        Ok(Grid {
            kind: GridKind::Uniform,
            v0_m3,
            pivots: (1..=cells).map(|k| k as f64 * v0_m3).collect(),
            edges: (0..=cells).map(|k| (k as f64 + 0.5) * v0_m3).collect(),
        })
    }

    pub fn geometric(cells: usize, ratio: f64, v0_m3: f64) -> Result<Self, GridError> {
        if cells < 2 || !(ratio > 1.0 && ratio.is_finite()) || !(v0_m3 > 0.0 && v0_m3.is_finite()) {
            return Err(GridError::Invalid(format!(
                "need ≥ 2 cells, ratio > 1 and V0 > 0 (got {cells}, {ratio}, {v0_m3})"
            )));
        }
        let pivots: Vec<f64> = (0..cells).map(|i| v0_m3 * ratio.powi(i as i32)).collect();
        let edges = (0..=cells)
            .map(|i| v0_m3 * ratio.powf(i as f64 - 0.5))
            .collect();
        Ok(Grid {
            kind: GridKind::Geometric { ratio },
            v0_m3,
            pivots,
            edges,
        })
    }

    pub fn cells(&self) -> usize {
        self.pivots.len()
    }

    /// The cell (0-based) whose [edge_i, edge_{i+1}) holds `v`, if any.
    pub fn cell_of(&self, v: f64) -> Option<usize> {
        if v < self.edges[0] || v >= *self.edges.last().unwrap() {
            return None;
        }
        // edges are sorted: the last edge ≤ v
        let i = self.edges.partition_point(|&e| e <= v);
        Some(i - 1)
    }

    /// The pivot the grid would have next (x_I + V0 on a uniform grid,
    /// r x_I on a geometric one): where the methods' lever rule sends the
    /// share of a newborn past the last pivot, which leaves the grid.
    pub fn beyond(&self) -> f64 {
        let last = *self.pivots.last().unwrap();
        match self.kind {
            GridKind::Uniform => last + self.v0_m3,
            GridKind::Geometric { ratio } => last * ratio,
        }
    }

    /// Whether pivots are the integer classes k·V0 (so that class sums land on pivots).
    pub fn is_integer_classes(&self) -> bool {
        matches!(self.kind, GridKind::Uniform)
    }

    /// Puts the micro side's integer classes on this grid keeping number and
    /// volume: a class of volume v between pivots x_i ≤ v ≤ x_{i+1} is split
    /// in the fractions that keep both (the same lever rule as [docs/model.md §1.1]
    /// step 2); on a uniform grid every class lands on its pivot.
    pub fn transfer(&self, classes: &[ClassCount]) -> Result<Vec<f64>, GridError> {
        let mut n = vec![0.0; self.cells()];
        let last = *self.pivots.last().unwrap();
        for c in classes {
            let v = c.class as f64 * self.v0_m3;
            let count = c.count as f64;
            if c.class == 0 || v > last * (1.0 + 1e-12) {
                return Err(GridError::TooShort {
                    class: c.class,
                    volume_m3: v,
                    edge_m3: last,
                });
            }
            let i = self.pivots.partition_point(|&x| x <= v * (1.0 + 1e-12)) - 1;
            if (v - self.pivots[i]).abs() <= 1e-12 * v || i + 1 == self.cells() {
                n[i] += count;
            } else {
                let (a, b) = (self.pivots[i], self.pivots[i + 1]);
                let to_a = (b - v) / (b - a);
                n[i] += count * to_a;
                n[i + 1] += count * (1.0 - to_a);
            }
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometric_edges_bracket_their_pivots() {
        let g = Grid::geometric(10, 2.0, 1.0).unwrap();
        for i in 0..10 {
            assert!(g.edges[i] < g.pivots[i] && g.pivots[i] < g.edges[i + 1]);
            assert_eq!(g.cell_of(g.pivots[i]), Some(i));
        }
        assert_eq!(g.cell_of(g.edges[10]), None);
        assert!((g.edges[1] / g.edges[0] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn transfer_keeps_number_and_volume() {
        let g = Grid::geometric(12, 1.5, 2.0).unwrap();
        let classes: Vec<ClassCount> = (1..=40)
            .map(|k| ClassCount {
                class: k,
                count: 100 + k as u64,
            })
            .collect();
        let n = g.transfer(&classes).unwrap();
        let num: f64 = classes.iter().map(|c| c.count as f64).sum();
        let vol: f64 = classes
            .iter()
            .map(|c| c.count as f64 * c.class as f64 * 2.0)
            .sum();
        let gn: f64 = n.iter().sum();
        let gv: f64 = n.iter().zip(&g.pivots).map(|(a, x)| a * x).sum();
        assert!((gn - num).abs() < 1e-9 * num && (gv - vol).abs() < 1e-9 * vol);
        let u = Grid::uniform(50, 2.0).unwrap();
        let n = u.transfer(&classes).unwrap();
        assert_eq!(n[39], 140.0);
        assert!(matches!(
            u.transfer(&[ClassCount {
                class: 51,
                count: 1
            }]),
            Err(GridError::TooShort { .. })
        ));
    }
}
