//! The fixed pivot technique (Kumar & Ramakrishna 1996) [docs/model.md §1.1]:
//! a newborn of volume v with x_a ≤ v < x_{a+1} goes to x_a with fraction
//! (x_{a+1} − v)/(x_{a+1} − x_a) and to x_{a+1} with the rest, which keeps
//! number and volume. A newborn past the last pivot leaves the grid.

use crate::scheme::OUT;

/// (lower pivot index, fraction to it) for a newborn of volume `v`.
pub(crate) fn split(pivots: &[f64], v: f64) -> (u32, f64) {
    let last = pivots.len() - 1;
    if v > pivots[last] {
        return (OUT, 0.0);
    }
    if v == pivots[last] {
        return (last as u32, 1.0);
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
        for v in [2.0, 3.0, 5.5, 7.999, 8.0] {
            let (a, f) = split(&x, v);
            let a = a as usize;
            let hi = if f < 1.0 { x[a + 1] } else { 0.0 };
            assert!((f * x[a] + (1.0 - f) * hi - v).abs() < 1e-12, "v = {v}");
        }
        assert_eq!(split(&x, 8.5).0, OUT);
    }
}
