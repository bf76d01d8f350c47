//! Particle ↔ gas coupling of the pseudo-3D bed: porosity, gas values at a
//! particle, and the drag source spread back to the grid, all with the same
//! area (bilinear) weights [T3.10–T3.11, T3.32].
//!
//! Porosity: each particle's volume is spread over the four nearest cell
//! centres in (x, z) with bilinear weights; weights that fall outside a wall
//! are mirrored back into the cell next to it, as Link et al. mirror their
//! porous cubes [T3.12–T3.14]. This is a smoothing over 2 × 2 cells, so it
//! stays well-posed when cells are only a few particle diameters wide (one
//! 2.5 mm sphere in a 5 × 5 × 10 mm cell is 3 % of it); ε is floored at
//! [`EPS_FLOOR`] for the closures.
//!
//! Velocities are read with the bilinear weights of their own staggered
//! grid (u on vertical faces, w on horizontal faces), and each particle's
//! drag is spread onto the same faces with the same weights, so the gas
//! loses exactly the momentum the particles gain (but for weights on the
//! side walls, where u = 0 is imposed).

use crate::gas::GasGrid;

/// Lowest porosity the drag closures are evaluated at.
pub const EPS_FLOOR: f64 = 0.25;

/// Four grid points and their weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stencil {
    pub index: [usize; 4],
    pub weight: [f64; 4],
}

/// Bilinear weights on a lattice of `n` points spaced `h` with the first at
/// `offset·h`; points off the lattice fold onto the end points.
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

fn stencil(
    x: f64,
    z: f64,
    (hx, ox, nx): (f64, f64, usize),
    (hz, oz, nz): (f64, f64, usize),
    row: usize,
) -> Stencil {
    let (ix, wx) = axis(x, hx, ox, nx);
    let (iz, wz) = axis(z, hz, oz, nz);
    Stencil {
        index: [
            iz[0] * row + ix[0],
            iz[0] * row + ix[1],
            iz[1] * row + ix[0],
            iz[1] * row + ix[1],
        ],
        weight: [wx[0] * wz[0], wx[1] * wz[0], wx[0] * wz[1], wx[1] * wz[1]],
    }
}

impl GasGrid {
    /// Weights on the cell centres.
    pub fn centre_stencil(&self, x: f64, z: f64) -> Stencil {
        stencil(
            x,
            z,
            (self.dx, 0.5, self.nx),
            (self.dz, 0.5, self.nz),
            self.nx,
        )
    }

    /// Weights on the u faces (x = i dx, z = (k + ½) dz).
    pub fn u_stencil(&self, x: f64, z: f64) -> Stencil {
        stencil(
            x,
            z,
            (self.dx, 0.0, self.nx + 1),
            (self.dz, 0.5, self.nz),
            self.nx + 1,
        )
    }

    /// Weights on the w faces (x = (i + ½) dx, z = k dz).
    pub fn w_stencil(&self, x: f64, z: f64) -> Stencil {
        stencil(
            x,
            z,
            (self.dx, 0.5, self.nx),
            (self.dz, 0.0, self.nz + 1),
            self.nx,
        )
    }
}

impl Stencil {
    pub fn sample(&self, field: &[f64]) -> f64 {
        (0..4).map(|k| self.weight[k] * field[self.index[k]]).sum()
    }

    pub fn deposit(&self, field: &mut [f64], value: f64) {
        for k in 0..4 {
            field[self.index[k]] += self.weight[k] * value;
        }
    }
}

/// Pressure gradients on the u and w faces, Pa/m: interior faces by the
/// difference of their cells, wall and inflow faces copied from their
/// neighbour, the outlet face with p = 0 on it.
pub fn pressure_gradients(grid: &GasGrid, p: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (nx, nz) = (grid.nx, grid.nz);
    let mut gx = vec![0.0; grid.u_faces()];
    let mut gz = vec![0.0; grid.w_faces()];
    for k in 0..nz {
        for i in 1..nx {
            gx[grid.u_face(i, k)] = (p[grid.cell(i, k)] - p[grid.cell(i - 1, k)]) / grid.dx;
        }
        gx[grid.u_face(0, k)] = if nx > 1 { gx[grid.u_face(1, k)] } else { 0.0 };
        gx[grid.u_face(nx, k)] = if nx > 1 {
            gx[grid.u_face(nx - 1, k)]
        } else {
            0.0
        };
    }
    for i in 0..nx {
        for k in 1..nz {
            gz[grid.w_face(i, k)] = (p[grid.cell(i, k)] - p[grid.cell(i, k - 1)]) / grid.dz;
        }
        gz[grid.w_face(i, nz)] = -2.0 * p[grid.cell(i, nz - 1)] / grid.dz;
        gz[grid.w_face(i, 0)] = gz[grid.w_face(i, 1.min(nz))];
    }
    (gx, gz)
}

/// Particles per parallel task when spreading onto the grid: a fixed
/// size, so that the sums (chunk by chunk, then the chunks in order) do not
/// depend on the number of threads.
pub const CHUNK: usize = 2048;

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

/// Porosity at the cell centres and on the u and w faces, from the
/// particles `(x, z, volume)`. Each porosity spreads the particle volumes
/// with its own grid's weights (the part on the imposed inflow face goes to
/// the face above, as the drag does); all are floored at [`EPS_FLOOR`].
pub fn porosities(grid: &GasGrid, particles: &[(f64, f64, f64)]) -> [Vec<f64>; 3] {
    let (mut solid, _) = spread_chunked(
        particles.len(),
        [grid.cells(), grid.u_faces(), grid.w_faces()],
        || (),
        |i, [c, u, w], _| {
            let (x, z, v) = particles[i];
            grid.centre_stencil(x, z).deposit(c, v);
            grid.u_stencil(x, z).deposit(u, v);
            grid.w_stencil(x, z).deposit(w, v);
        },
    );
    for i in 0..grid.nx {
        let moved = std::mem::take(&mut solid[2][grid.w_face(i, 0)]);
        solid[2][grid.w_face(i, 1)] += moved;
    }
    let vc = grid.cell_volume();
    solid.map(|s| s.iter().map(|s| (1.0 - s / vc).max(EPS_FLOOR)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GasGrid {
        GasGrid {
            nx: 4,
            nz: 6,
            dx: 0.01,
            dz: 0.01,
            depth: 0.01,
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
        let g = grid();
        let pts = [
            (0.0005, 0.0005, 1e-8),
            (0.0213, 0.0377, 2e-8),
            (0.0399, 0.0599, 3e-8),
        ];
        for eps in porosities(&g, &pts) {
            let solid: f64 = eps.iter().map(|e| (1.0 - e) * g.cell_volume()).sum();
            assert!((solid - 6e-8).abs() < 1e-20, "{solid}");
        }
    }

    #[test]
    fn sampling_a_linear_field_is_exact_inside() {
        let g = grid();
        let field: Vec<f64> = (0..g.u_faces())
            .map(|f| {
                let (i, k) = (f % (g.nx + 1), f / (g.nx + 1));
                2.0 * i as f64 * g.dx + 3.0 * (k as f64 + 0.5) * g.dz
            })
            .collect();
        let (x, z) = (0.0237, 0.0311);
        let s = g.u_stencil(x, z);
        assert!((s.sample(&field) - (2.0 * x + 3.0 * z)).abs() < 1e-12);
        let w: f64 = s.weight.iter().sum();
        assert!((w - 1.0).abs() < 1e-15);
    }

    #[test]
    fn gradients_of_a_hydrostatic_field_are_uniform() {
        let g = grid();
        let p: Vec<f64> = (0..g.cells())
            .map(|c| 5.0 * (g.height() - ((c / g.nx) as f64 + 0.5) * g.dz))
            .collect();
        let (gx, gz) = pressure_gradients(&g, &p);
        assert!(gx.iter().all(|v| v.abs() < 1e-9));
        assert!(gz.iter().all(|v| (v + 5.0).abs() < 1e-9), "{gz:?}");
    }
}
