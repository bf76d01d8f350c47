//! Initial placement of a bed's spheres without overlaps: random sequential
//! addition, largest spheres first, inside the walls and below a fill
//! height, with a cell grid for the overlap test. A seed fixes the result.

use rand::Rng;
use rand_pcg::Pcg64;

use crate::collision::Vec3;

/// Why the spheres did not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "cannot place sphere {placed} of {total} (radius {radius:.3e} m) without overlap below the fill height {fill_m:.3} m after {attempts} tries (solid fraction {fraction:.2}); raise `bed.fill_height_m` or lower the particle numbers"
)]
pub struct PlacementError {
    pub placed: usize,
    pub total: usize,
    pub radius: f64,
    pub fill_m: f64,
    pub attempts: usize,
    pub fraction: f64,
}

/// Centres for spheres of the given radii (in input order) in the box
/// [0, size.x] × [0, size.y] × [0, fill_m], no two closer than the sum of
/// their radii plus `gap`.
pub fn place(
    radii: &[f64],
    size: Vec3,
    fill_m: f64,
    gap: f64,
    rng: &mut Pcg64,
) -> Result<Vec<Vec3>, PlacementError> {
    let r_max = radii.iter().copied().fold(0.0, f64::max);
    let cell = 2.0 * r_max + gap;
    let dims = [
        ((size.x / cell).floor() as usize).max(1),
        ((size.y / cell).floor() as usize).max(1),
        ((fill_m / cell).floor() as usize).max(1),
    ];
    let extent = [size.x, size.y, fill_m];
    let cell_of = |p: &Vec3| -> [usize; 3] {
        [0, 1, 2].map(|a| ((p[a] / extent[a] * dims[a] as f64) as usize).min(dims[a] - 1))
    };
    let mut grid: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
    let flat = |c: [usize; 3]| (c[0] * dims[1] + c[1]) * dims[2] + c[2];
    let mut order: Vec<usize> = (0..radii.len()).collect();
    order.sort_by(|&a, &b| radii[b].total_cmp(&radii[a]).then(a.cmp(&b)));
    let mut centres = vec![Vec3::zeros(); radii.len()];
    let box_volume = size.x * size.y * fill_m;
    let mut solid = 0.0;
    const ATTEMPTS: usize = 20_000;
    for (placed, &i) in order.iter().enumerate() {
        let r = radii[i];
        let mut ok = false;
        for _ in 0..ATTEMPTS {
            let p = Vec3::new(
                rng.random_range(r..size.x - r),
                rng.random_range(r..size.y - r),
                rng.random_range(r..(fill_m - r).max(r * 1.000001)),
            );
            let c = cell_of(&p);
            let mut free = true;
            'search: for da in -1isize..=1 {
                for db in -1isize..=1 {
                    for dc in -1isize..=1 {
                        let q = [c[0] as isize + da, c[1] as isize + db, c[2] as isize + dc];
                        if (0..3).any(|a| q[a] < 0 || q[a] >= dims[a] as isize) {
                            continue;
                        }
                        for &j in &grid[flat([q[0] as usize, q[1] as usize, q[2] as usize])] {
                            let j = j as usize;
                            let reach = r + radii[j] + gap;
                            if (p - centres[j]).norm_squared() < reach * reach {
                                free = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if free {
                centres[i] = p;
                grid[flat(c)].push(i as u32);
                solid += 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(PlacementError {
                placed,
                total: radii.len(),
                radius: r,
                fill_m,
                attempts: ATTEMPTS,
                fraction: solid / box_volume,
            });
        }
    }
    Ok(centres)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn placed_spheres_do_not_overlap_and_stay_inside() {
        let mut rng = Pcg64::seed_from_u64(1);
        let radii: Vec<f64> = (0..600)
            .map(|k| 0.5e-3 * (1.0 + (k % 5) as f64).cbrt())
            .collect();
        let size = Vec3::new(0.03, 0.01, 0.1);
        let c = place(&radii, size, 0.05, 1e-6, &mut rng).unwrap();
        for i in 0..c.len() {
            assert!(c[i].iter().all(|&x| x >= radii[i]));
            assert!(c[i].x <= size.x - radii[i] && c[i].y <= size.y - radii[i]);
            assert!(c[i].z <= 0.05 - radii[i] + 1e-12);
            for j in i + 1..c.len() {
                assert!((c[i] - c[j]).norm() >= radii[i] + radii[j], "{i} {j}");
            }
        }
    }

    #[test]
    fn an_overfull_box_is_refused_with_the_fix() {
        let mut rng = Pcg64::seed_from_u64(1);
        let radii = vec![1e-3; 2000];
        let e = place(&radii, Vec3::new(0.01, 0.01, 0.1), 0.01, 0.0, &mut rng).unwrap_err();
        assert!(e.to_string().contains("bed.fill_height_m"), "{e}");
    }
}
