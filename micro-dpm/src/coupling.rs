//! Particle ↔ gas coupling of the beds: porosity, gas values at a
//! particle, and the drag source spread back to the grid, all with the same
//! area (bilinear; trilinear in 3D) weights [T3.10–T3.11, T3.32].
//!
//! Porosity: each particle's volume is spread over the four nearest cell
//! centres in (x, z) with bilinear weights (the eight nearest in (x, y, z)
//! on a 3D grid); weights that fall outside a wall are mirrored back into
//! the cell next to it, as Link et al. mirror their porous cubes
//! [T3.12–T3.14]. This is a smoothing over 2 × 2 (× 2) cells, so it stays
//! well-posed when cells are only a few particle diameters wide (one
//! 2.5 mm sphere in a 5 × 5 × 10 mm cell is 3 % of it); ε is floored at
//! [`EPS_FLOOR`] for the closures.
//!
//! Velocities are read with the weights of their own staggered grid (u on
//! the x faces, v on the y faces, w on the z faces), and each particle's
//! drag is spread onto the same faces with the same weights, so the gas
//! loses exactly the momentum the particles gain (but for weights on the
//! side walls, where u = 0 is imposed).

use crate::gas::GasGrid;

/// Lowest porosity the drag closures are evaluated at.
pub const EPS_FLOOR: f64 = 0.25;

/// Four grid points (eight in 3D) and their weights; the first `len` are
/// used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stencil {
    pub index: [usize; 8],
    pub weight: [f64; 8],
    pub len: usize,
}

/// Bilinear weights on a lattice of `n` points spaced `h` with the first at
/// `offset·h`; points off the lattice fold onto the end points.
#[inline]
fn axis(pos: f64, h: f64, offset: f64, n: usize) -> ([usize; 2], [f64; 2]) {
    let s = pos / h - offset;
    let i0 = floor(s);
    let f = s - i0;
    let clamp = |k: f64| (k.max(0.0) as usize).min(n - 1);
    ([clamp(i0), clamp(i0 + 1.0)], [1.0 - f, f])
}

/// `x.floor()` for |x| < 2⁶³, inlined: on the x86-64 baseline (no SSE4.1)
/// `f64::floor` is a call into libm, and three stencils per particle per
/// step made it a few percent of a bed's run.
#[inline]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x { t - 1.0 } else { t }
}

/// A lattice along one axis: spacing, offset of the first point (in
/// spacings) and number of points.
type Lattice = (f64, f64, usize);

/// The weights at (x, y, z) on a lattice of points numbered
/// (k · ny + j) · row + i; `y` is `None` on a grid one point deep.
#[inline]
fn stencil(
    x: f64,
    y: Option<(f64, Lattice)>,
    z: f64,
    lx: Lattice,
    lz: Lattice,
    row: usize,
) -> Stencil {
    let (ix, wx) = axis(x, lx.0, lx.1, lx.2);
    let (iz, wz) = axis(z, lz.0, lz.1, lz.2);
    let mut st = Stencil {
        index: [0; 8],
        weight: [0.0; 8],
        len: 4,
    };
    match y {
        None => {
            st.index[..4].copy_from_slice(&[
                iz[0] * row + ix[0],
                iz[0] * row + ix[1],
                iz[1] * row + ix[0],
                iz[1] * row + ix[1],
            ]);
            st.weight[..4].copy_from_slice(&[
                wx[0] * wz[0],
                wx[1] * wz[0],
                wx[0] * wz[1],
                wx[1] * wz[1],
            ]);
        }
        Some((y, ly)) => {
            let (iy, wy) = axis(y, ly.0, ly.1, ly.2);
            let ny = ly.2;
            st.len = 8;
            let mut n = 0;
            for c in 0..2 {
                for b in 0..2 {
                    for a in 0..2 {
                        st.index[n] = (iz[c] * ny + iy[b]) * row + ix[a];
                        st.weight[n] = wx[a] * wy[b] * wz[c];
                        n += 1;
                    }
                }
            }
        }
    }
    st
}

impl GasGrid {
    fn y_lattice(&self, y: f64, offset: f64, n: usize) -> Option<(f64, Lattice)> {
        self.is_3d().then_some((y, (self.dy, offset, n)))
    }

    /// Weights on the cell centres.
    pub fn centre_stencil(&self, x: f64, y: f64, z: f64) -> Stencil {
        stencil(
            x,
            self.y_lattice(y, 0.5, self.ny),
            z,
            (self.dx, 0.5, self.nx),
            (self.dz, 0.5, self.nz),
            self.nx,
        )
    }

    /// Weights on the u faces (x = i dx, y = (j + ½) dy, z = (k + ½) dz).
    pub fn u_stencil(&self, x: f64, y: f64, z: f64) -> Stencil {
        stencil(
            x,
            self.y_lattice(y, 0.5, self.ny),
            z,
            (self.dx, 0.0, self.nx + 1),
            (self.dz, 0.5, self.nz),
            self.nx + 1,
        )
    }

    /// Weights on the v faces (y = j dy; 3D grids only).
    pub fn v_stencil(&self, x: f64, y: f64, z: f64) -> Stencil {
        stencil(
            x,
            Some((y, (self.dy, 0.0, self.ny + 1))),
            z,
            (self.dx, 0.5, self.nx),
            (self.dz, 0.5, self.nz),
            self.nx,
        )
    }

    /// Weights on the w faces (z = k dz).
    pub fn w_stencil(&self, x: f64, y: f64, z: f64) -> Stencil {
        stencil(
            x,
            self.y_lattice(y, 0.5, self.ny),
            z,
            (self.dx, 0.5, self.nx),
            (self.dz, 0.0, self.nz + 1),
            self.nx,
        )
    }
}

impl Stencil {
    pub fn sample(&self, field: &[f64]) -> f64 {
        (0..self.len)
            .map(|k| self.weight[k] * field[self.index[k]])
            .sum()
    }

    pub fn deposit(&self, field: &mut [f64], value: f64) {
        for k in 0..self.len {
            field[self.index[k]] += self.weight[k] * value;
        }
    }
}

/// Pressure gradients on the u, v and w faces, Pa/m: interior faces by
/// the difference of their cells, wall and inflow faces copied from their
/// neighbour, the outlet face with p = 0 on it.
pub fn pressure_gradients(grid: &GasGrid, p: &[f64]) -> [Vec<f64>; 3] {
    let (nx, ny, nz) = (grid.nx, grid.ny, grid.nz);
    let mut gx = vec![0.0; grid.u_faces()];
    let mut gy = vec![0.0; grid.v_faces()];
    let mut gz = vec![0.0; grid.w_faces()];
    for k in 0..nz {
        for j in 0..ny {
            for i in 1..nx {
                gx[grid.u_face(i, j, k)] =
                    (p[grid.cell(i, j, k)] - p[grid.cell(i - 1, j, k)]) / grid.dx;
            }
            let (first, last) = if nx > 1 {
                (gx[grid.u_face(1, j, k)], gx[grid.u_face(nx - 1, j, k)])
            } else {
                (0.0, 0.0)
            };
            gx[grid.u_face(0, j, k)] = first;
            gx[grid.u_face(nx, j, k)] = last;
        }
    }
    if grid.is_3d() {
        for k in 0..nz {
            for i in 0..nx {
                for j in 1..ny {
                    gy[grid.v_face(i, j, k)] =
                        (p[grid.cell(i, j, k)] - p[grid.cell(i, j - 1, k)]) / grid.dy;
                }
                gy[grid.v_face(i, 0, k)] = gy[grid.v_face(i, 1, k)];
                gy[grid.v_face(i, ny, k)] = gy[grid.v_face(i, ny - 1, k)];
            }
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            for k in 1..nz {
                gz[grid.w_face(i, j, k)] =
                    (p[grid.cell(i, j, k)] - p[grid.cell(i, j, k - 1)]) / grid.dz;
            }
            gz[grid.w_face(i, j, nz)] = -2.0 * p[grid.cell(i, j, nz - 1)] / grid.dz;
            gz[grid.w_face(i, j, 0)] = gz[grid.w_face(i, j, 1.min(nz))];
        }
    }
    [gx, gy, gz]
}

/// Particles per parallel task when spreading onto the grid: a fixed
/// size, so that the sums (chunk by chunk, then the chunks in order) do not
/// depend on the number of threads.
pub const CHUNK: usize = 4096;

/// Sums, per chunk of [`CHUNK`] particles in parallel, what `spread` puts
/// on fields of the given lengths, then adds the chunks in order. `spread`
/// may also note what it likes per chunk in a `T` (made by `start`); those
/// come back in chunk order.
pub fn spread_chunked<const F: usize, T: Send>(
    particles: usize,
    lengths: [usize; F],
    start: impl Fn() -> T + Sync,
    spread: impl Fn(usize, &mut [Vec<f64>; F], &mut T) + Sync,
) -> ([Vec<f64>; F], Vec<T>) {
    use rayon::prelude::*;
    let parts: Vec<([Vec<f64>; F], T)> = (0..particles.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut fields = lengths.map(|n| vec![0.0; n]);
            let mut notes = start();
            for i in c * CHUNK..((c + 1) * CHUNK).min(particles) {
                spread(i, &mut fields, &mut notes);
            }
            (fields, notes)
        })
        .collect();
    let mut total = lengths.map(|n| vec![0.0; n]);
    let mut notes = Vec::with_capacity(parts.len());
    for (part, note) in parts {
        for (t, p) in total.iter_mut().zip(part) {
            t.iter_mut().zip(p).for_each(|(a, b)| *a += b);
        }
        notes.push(note);
    }
    (total, notes)
}

/// Porosity at the cell centres and on the u, v and w faces, from the
/// particles `(x, y, z, volume)`. Each porosity spreads the particle
/// volumes with its own grid's weights (the part on the imposed inflow
/// face goes to the face above, as the drag does); all are floored at
/// [`EPS_FLOOR`]. The v faces are empty on a pseudo-3D grid.
pub fn porosities(grid: &GasGrid, particles: &[[f64; 4]]) -> [Vec<f64>; 4] {
    let three_d = grid.is_3d();
    let (mut solid, _) = spread_chunked(
        particles.len(),
        [grid.cells(), grid.u_faces(), grid.v_faces(), grid.w_faces()],
        || (),
        |i, [c, u, v, w], _| {
            let [x, y, z, vol] = particles[i];
            grid.centre_stencil(x, y, z).deposit(c, vol);
            grid.u_stencil(x, y, z).deposit(u, vol);
            if three_d {
                grid.v_stencil(x, y, z).deposit(v, vol);
            }
            grid.w_stencil(x, y, z).deposit(w, vol);
        },
    );
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            let moved = std::mem::take(&mut solid[3][grid.w_face(i, j, 0)]);
            solid[3][grid.w_face(i, j, 1)] += moved;
        }
    }
    let vc = grid.cell_volume();
    solid.map(|s| s.iter().map(|s| (1.0 - s / vc).max(EPS_FLOOR)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GasGrid {
        GasGrid::pseudo3d(4, 6, 0.01, 0.01, 0.01)
    }

    fn grid_3d() -> GasGrid {
        GasGrid {
            nx: 4,
            ny: 3,
            nz: 6,
            dx: 0.01,
            dy: 0.01,
            dz: 0.01,
        }
    }

    #[test]
    fn the_inlined_floor_is_floor() {
        for x in [
            -2.5,
            -1.0,
            -0.5,
            -1e-300,
            0.0,
            1e-300,
            0.5,
            1.0,
            2.999_999,
            1e15 + 0.5,
        ] {
            assert_eq!(floor(x), x.floor(), "{x}");
        }
    }

    #[test]
    fn porosity_keeps_the_particle_volume_even_next_to_a_wall() {
        for g in [grid(), grid_3d()] {
            let pts = [
                [0.0005, 0.0005, 0.0005, 1e-8],
                [0.0213, 0.0171, 0.0377, 2e-8],
                [0.0399, 0.0099, 0.0599, 3e-8],
            ];
            let eps = porosities(&g, &pts);
            let fields = if g.is_3d() {
                vec![0, 1, 2, 3]
            } else {
                vec![0, 1, 3]
            };
            for f in fields {
                let solid: f64 = eps[f].iter().map(|e| (1.0 - e) * g.cell_volume()).sum();
                assert!((solid - 6e-8).abs() < 1e-20, "field {f}: {solid}");
            }
        }
    }

    /// Bilinear (trilinear) weights reproduce a linear field inside the
    /// grid, on every staggered lattice, and sum to one.
    #[test]
    fn sampling_a_linear_field_is_exact_inside() {
        let linear = |x: f64, y: f64, z: f64| 2.0 * x - 1.5 * y + 3.0 * z;
        let (x, y, z) = (0.0237, 0.0143, 0.0311);
        for g in [grid(), grid_3d()] {
            // the points of each lattice: (first x, first y, first z) in
            // spacings, and the points per row and per column
            let mut lattices = vec![
                (g.centre_stencil(x, y, z), (0.5, 0.5, 0.5), g.nx, g.ny),
                (g.u_stencil(x, y, z), (0.0, 0.5, 0.5), g.nx + 1, g.ny),
                (g.w_stencil(x, y, z), (0.5, 0.5, 0.0), g.nx, g.ny),
            ];
            if g.is_3d() {
                lattices.push((g.v_stencil(x, y, z), (0.5, 0.0, 0.5), g.nx, g.ny + 1));
            }
            for (st, (ox, oy, oz), row, deep) in lattices {
                let field: Vec<f64> = (0..row * deep * (g.nz + 1))
                    .map(|f| {
                        let (i, j, k) = (f % row, (f / row) % deep, f / (row * deep));
                        // a pseudo-3D grid has one point across the depth
                        let py = if g.is_3d() { (j as f64 + oy) * g.dy } else { y };
                        linear((i as f64 + ox) * g.dx, py, (k as f64 + oz) * g.dz)
                    })
                    .collect();
                assert!((st.sample(&field) - linear(x, y, z)).abs() < 1e-12);
                let w: f64 = st.weight[..st.len].iter().sum();
                assert!((w - 1.0).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn gradients_of_a_hydrostatic_field_are_uniform() {
        for g in [grid(), grid_3d()] {
            let p: Vec<f64> = (0..g.cells())
                .map(|c| 5.0 * (g.height() - (g.ijk(c).2 as f64 + 0.5) * g.dz))
                .collect();
            let [gx, gy, gz] = pressure_gradients(&g, &p);
            assert!(gx.iter().chain(&gy).all(|v| v.abs() < 1e-9));
            assert!(gz.iter().all(|v| (v + 5.0).abs() < 1e-9), "{gz:?}");
        }
    }
}
