//! The fixed pivot technique (Kumar & Ramakrishna 1996) [docs/model.md §1.1]:
//! a newborn of volume v with x_a ≤ v < x_{a+1} goes to x_a with fraction
//! (x_{a+1} − v)/(x_{a+1} − x_a) and to x_{a+1} with the rest, which keeps
//! number and volume.
//!
//! The grid's end: a newborn between the last pivot x_I and the pivot the
//! grid would have next ([`crate::grid::Grid::beyond`]) is split the same
//! way, and the share to that virtual pivot leaves the grid (its volume
//! counted), as cell average does; only a newborn past the virtual pivot
//! leaves whole. Dropping every newborn past x_I instead left the last
//! cell a loss rate of β(x_I, x_k) summed over all k (~x_I N for the sum
//! kernel) with no birth to balance it: a stiff mode (on the sum kernel
//! with an r = 2 grid, 1.3e5 1/s where every other cell's is ~1), which
//! held Tsit45 to 26 630 steps.

use crate::scheme::OUT;

/// (lower pivot index, fraction to it) for a newborn of volume `v`; the
/// rest goes to the next pivot, which for the last pivot is `beyond`
/// (off the grid).
pub(crate) fn split(pivots: &[f64], beyond: f64, v: f64) -> (u32, f64) {
    let last = pivots.len() - 1;
    if v >= beyond {
        return (OUT, 0.0);
    }
    if v >= pivots[last] {
        let x = pivots[last];
        return (last as u32, (beyond - v) / (beyond - x));
    }
    // first pivot > v, minus one
    let a = pivots.partition_point(|&x| x <= v) - 1;
    let (lo, hi) = (pivots[a], pivots[a + 1]);
    (a as u32, (hi - v) / (hi - lo))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_keeps_number_and_volume() {
        let x = [1.0, 2.0, 4.0, 8.0];
        let beyond = 16.0;
        for v in [2.0, 3.0, 5.5, 7.999, 8.0, 9.0, 15.9] {
            let (a, f) = split(&x, beyond, v);
            let a = a as usize;
            let hi = if a + 1 < x.len() { x[a + 1] } else { beyond };
            assert!((f * x[a] + (1.0 - f) * hi - v).abs() < 1e-12, "v = {v}");
            assert!((0.0..=1.0).contains(&f), "v = {v}: fraction {f}");
        }
        assert_eq!(split(&x, beyond, 8.0), (3, 1.0));
        assert_eq!(split(&x, beyond, 16.0).0, OUT);
    }
}
