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

use crate::bed::gas::GasGrid;

/// Lowest porosity the drag closures are evaluated at.
pub const EPS_FLOOR: f64 = 0.25;

/// The grid points and weights of one lattice: `N` = 4 on a grid one cell
/// deep (bilinear in x and z), 8 on a 3D grid (trilinear).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stencil<const N: usize> {
    pub index: [usize; N],
    pub weight: [f64; N],
}

/// A particle's weights on every lattice of the grid: cell centres, u, v
/// (3D grids only) and w faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stencils<const N: usize> {
    pub centre: Stencil<N>,
    pub u: Stencil<N>,
    pub v: Option<Stencil<N>>,
    pub w: Stencil<N>,
}

/// The two lattice points either side of a position along one axis and
/// their weights.
type Axis = ([usize; 2], [f64; 2]);

/// Bilinear weights on a lattice of `n` points spaced `h` with the first at
/// `offset·h`; points off the lattice fold onto the end points.
/// The two points are clamped as integers (the floor kept as an `i64`
/// beside its `f64`): the same points as clamping the floats, in fewer
/// instructions (a float-to-`usize` cast and a float `max` per point were
/// a few percent of a bed's run).
#[inline]
fn axis(pos: f64, h: f64, offset: f64, n: usize) -> Axis {
    let s = pos / h - offset;
    let (i0, lower) = floor(s);
    let f = s - lower;
    let last = n as i64 - 1;
    let clamp = |k: i64| k.clamp(0, last) as usize;
    ([clamp(i0), clamp(i0.saturating_add(1))], [1.0 - f, f])
}

/// `x.floor()` for |x| < 2⁶³, as an integer and as a float, inlined: on
/// the x86-64 baseline (no SSE4.1) `f64::floor` is a call into libm, and
/// three stencils per particle per step made it a few percent of a bed's
/// run. NaN gives 0.
#[inline]
fn floor(x: f64) -> (i64, f64) {
    let k = x as i64;
    let t = k as f64;
    if t > x {
        (k.saturating_sub(1), t - 1.0)
    } else {
        (k, t)
    }
}

/// The weights on a lattice of points numbered (k · deep + j) · row + i,
/// from its axes; `y` is unused when `N` = 4 (one point deep).
#[inline(always)]
fn combine<const N: usize>(x: &Axis, y: &Axis, z: &Axis, row: usize, deep: usize) -> Stencil<N> {
    let mut st = Stencil {
        index: [0; N],
        weight: [0.0; N],
    };
    let mut n = 0;
    for c in 0..2 {
        for b in 0..N / 4 {
            for a in 0..2 {
                if N == 4 {
                    st.index[n] = z.0[c] * row + x.0[a];
                    st.weight[n] = x.1[a] * z.1[c];
                } else {
                    st.index[n] = (z.0[c] * deep + y.0[b]) * row + x.0[a];
                    st.weight[n] = x.1[a] * y.1[b] * z.1[c];
                }
                n += 1;
            }
        }
    }
    st
}

impl GasGrid {
    /// The stencil size of this grid: 4 one cell deep, 8 in 3D.
    pub fn stencil_len(&self) -> usize {
        if self.is_3d() { 8 } else { 4 }
    }

    fn centre_axes(&self, x: f64, y: f64, z: f64) -> [Axis; 3] {
        let ay = if self.is_3d() {
            axis(y, self.dy, 0.5, self.ny)
        } else {
            ([0, 0], [1.0, 0.0])
        };
        [
            axis(x, self.dx, 0.5, self.nx),
            ay,
            axis(z, self.dz, 0.5, self.nz),
        ]
    }

    /// Weights on the cell centres; `N` must be [`Self::stencil_len`].
    #[inline]
    pub fn centre_stencil<const N: usize>(&self, x: f64, y: f64, z: f64) -> Stencil<N> {
        debug_assert_eq!(N, self.stencil_len());
        let [ax, ay, az] = self.centre_axes(x, y, z);
        combine(&ax, &ay, &az, self.nx, self.ny)
    }

    /// Weights at (x, y, z) on every lattice, the axes they share computed
    /// once: cell centres; u faces (x = i dx); v faces (y = j dy, 3D only);
    /// w faces (z = k dz). `N` must be [`Self::stencil_len`].
    #[inline]
    pub fn stencils<const N: usize>(&self, x: f64, y: f64, z: f64) -> Stencils<N> {
        debug_assert_eq!(N, self.stencil_len());
        let [ax, ay, az] = self.centre_axes(x, y, z);
        let ux = axis(x, self.dx, 0.0, self.nx + 1);
        let wz = axis(z, self.dz, 0.0, self.nz + 1);
        let (nx, ny) = (self.nx, self.ny);
        Stencils {
            centre: combine(&ax, &ay, &az, nx, ny),
            u: combine(&ux, &ay, &az, nx + 1, ny),
            v: (N == 8).then(|| {
                let vy = axis(y, self.dy, 0.0, ny + 1);
                combine(&ax, &vy, &az, nx, ny + 1)
            }),
            w: combine(&ax, &ay, &wz, nx, ny),
        }
    }
}

impl<const N: usize> Stencil<N> {
    #[inline]
    pub fn sample(&self, field: &[f64]) -> f64 {
        (0..N).map(|k| self.weight[k] * field[self.index[k]]).sum()
    }

    #[inline]
    pub fn deposit(&self, field: &mut [f64], value: f64) {
        for k in 0..N {
            field[self.index[k]] += self.weight[k] * value;
        }
    }
}

/// Beetstra's local mixture diameter ⟨d⟩ per cell [T3.5]: 1/⟨d⟩ =
/// Σ_i ξ_i/d_i with ξ_i the particles' mass fractions, that is ⟨d⟩ =
/// Σ m / Σ (m/d), each particle spread onto the cell centres by its
/// stencil's weights; 0 in a cell without particles. Each particle is
/// (position, mass, diameter).
pub fn mixture_diameters<const N: usize>(
    grid: &GasGrid,
    particles: impl Iterator<Item = ([f64; 3], f64, f64)>,
) -> Vec<f64> {
    let mut m = vec![0.0; grid.cells()];
    let mut md = vec![0.0; grid.cells()];
    for ([x, y, z], mass, d) in particles {
        let st = grid.centre_stencil::<N>(x, y, z);
        st.deposit(&mut m, mass);
        st.deposit(&mut md, mass / d);
    }
    m.iter()
        .zip(&md)
        .map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 })
        .collect()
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
    if grid.is_3d() {
        porosities_n::<8>(grid, particles)
    } else {
        porosities_n::<4>(grid, particles)
    }
}

fn porosities_n<const N: usize>(grid: &GasGrid, particles: &[[f64; 4]]) -> [Vec<f64>; 4] {
    let (mut solid, _) = spread_chunked(
        particles.len(),
        [grid.cells(), grid.u_faces(), grid.v_faces(), grid.w_faces()],
        || (),
        |i, [c, u, v, w], _| {
            let [x, y, z, vol] = particles[i];
            let st = grid.stencils::<N>(x, y, z);
            st.centre.deposit(c, vol);
            st.u.deposit(u, vol);
            if let Some(sv) = st.v {
                sv.deposit(v, vol);
            }
            st.w.deposit(w, vol);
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

    /// ⟨d⟩ = Σm / Σ(m/d): two sizes at one cell centre give the mass-
    /// weighted harmonic mean there (and nothing elsewhere); one size gives
    /// that size wherever its particles' weights fall.
    #[test]
    fn the_mixture_diameter_is_the_mass_weighted_harmonic_mean() {
        let g = grid();
        let centre = [1.5 * g.dx, 0.005, 2.5 * g.dz];
        let (m1, d1, m2, d2) = (2.0e-6, 1.0e-3, 5.0e-6, 1.6e-3);
        let md = mixture_diameters::<4>(&g, [(centre, m1, d1), (centre, m2, d2)].into_iter());
        let c = g.cell(1, 0, 2);
        let want = (m1 + m2) / (m1 / d1 + m2 / d2);
        assert!((md[c] - want).abs() < 1e-15, "{} vs {want}", md[c]);
        assert!(md.iter().enumerate().all(|(k, &v)| k == c || v == 0.0));
        // one size, anywhere: that size in every cell it reaches
        let one = (0..40).map(|k| {
            let f = k as f64 / 40.0;
            (
                [0.005 + 0.03 * f, 0.005, 0.005 + 0.05 * (1.0 - f)],
                3.0e-6,
                1.2e-3,
            )
        });
        let md = mixture_diameters::<4>(&g, one);
        assert!(md.iter().filter(|&&v| v > 0.0).count() > 4);
        assert!(md.iter().all(|&v| v == 0.0 || (v - 1.2e-3).abs() < 1e-15));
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
            let (k, t) = floor(x);
            assert_eq!(t, x.floor(), "{x}");
            assert_eq!(k as f64, x.floor(), "{x}");
        }
    }

    /// The axis's points and weights are those of clamping the floats (the
    /// form they had before), bit for bit, inside the lattice, off both its
    /// ends, on its points and for NaN.
    #[test]
    fn the_axis_clamps_as_the_floats_did() {
        fn by_floats(pos: f64, h: f64, offset: f64, n: usize) -> Axis {
            let s = pos / h - offset;
            let t = s as i64 as f64;
            let i0 = if t > s { t - 1.0 } else { t };
            let f = s - i0;
            let clamp = |k: f64| (k.max(0.0) as usize).min(n - 1);
            ([clamp(i0), clamp(i0 + 1.0)], [1.0 - f, f])
        }
        let h = 0.005;
        let mut positions: Vec<f64> = (-40..=440).map(|k| k as f64 * 2.5e-4 + 1e-7).collect();
        positions.extend((0..=20).map(|k| k as f64 * h));
        positions.extend([f64::NAN, -1e300, 1e300, -0.0]);
        for n in [1, 2, 20, 21] {
            for offset in [0.0, 0.5] {
                for &p in &positions {
                    let (a, b) = (axis(p, h, offset, n), by_floats(p, h, offset, n));
                    assert_eq!(a.0, b.0, "points at {p}, offset {offset}, n {n}");
                    assert_eq!(
                        a.1.map(f64::to_bits),
                        b.1.map(f64::to_bits),
                        "weights at {p}, offset {offset}, n {n}"
                    );
                }
            }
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
        linear_fields_are_exact::<4>(grid());
        linear_fields_are_exact::<8>(grid_3d());
    }

    fn linear_fields_are_exact<const N: usize>(g: GasGrid) {
        let linear = |x: f64, y: f64, z: f64| 2.0 * x - 1.5 * y + 3.0 * z;
        let (x, y, z) = (0.0237, 0.0143, 0.0311);
        let st = g.stencils::<N>(x, y, z);
        assert_eq!(g.centre_stencil::<N>(x, y, z), st.centre);
        assert_eq!(st.v.is_some(), g.is_3d());
        // the points of each lattice: (first x, first y, first z) in
        // spacings, and the points per row and per column
        let mut lattices = vec![
            (st.centre, (0.5, 0.5, 0.5), g.nx, g.ny),
            (st.u, (0.0, 0.5, 0.5), g.nx + 1, g.ny),
            (st.w, (0.5, 0.5, 0.0), g.nx, g.ny),
        ];
        if let Some(sv) = st.v {
            lattices.push((sv, (0.5, 0.0, 0.5), g.nx, g.ny + 1));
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
            let w: f64 = st.weight.iter().sum();
            assert!((w - 1.0).abs() < 1e-15);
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
