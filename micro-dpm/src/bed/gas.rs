//! The gas phase of the beds: volume-averaged continuity and momentum on a
//! staggered grid, one pressure-correction (projection) per flow step
//! [docs/model.md §2.1, T3.7–T3.9]. The pseudo-3D bed resolves the gas in 2D
//! (one cell across the depth, ny = 1: no v, no y derivatives); the 3D bed
//! in 3D (ny > 1, no slip on the front and back walls too) [docs/model.md §4].
//!
//! Constant density. The pressure drop over these beds is ~10³ Pa against
//! 1 atm, so the ideal-gas density varies by ΔP/p ≈ 1 % over the bed; drag
//! depends on ρ_g only through the inertial (Re) terms, which makes the
//! difference below 1 % of the drag (tests/pressure_drop.rs runs the mini
//! bed with a gas 1.5 % denser: drag and pressure drop +0.6 to +0.9 %).
//!
//! Grid: nx × ny × nz cells of dx × dy × dz; pressure and porosity at cell
//! centres, u on the x faces ((nx+1) × ny × nz), v on the y faces
//! (nx × (ny+1) × nz, 3D only), w on the z faces (nx × ny × (nz+1)).
//! Boundaries: no slip on the side walls (and the front and back walls in
//! 3D), superficial inflow ε w = U_in on the bottom, p = 0 on the top face,
//! zero-gradient velocity at the outlet.
//!
//! One step n → n+1 with the new porosity ε¹ (from the moved particles):
//!
//! ```text
//! predictor   ρ ε_f (u* − uⁿ)/δt = −ρ ε_f (u·∇)u + μ ε_f ∇²u − ε_f ∇pⁿ + ε_f ρ g − B_f u* + C_f
//! correction  u = u* − a_f ∇p',   a_f = δt ε_f / (ρ ε_f + δt B_f)
//! continuity  (ε¹ − ε⁰)/δt + ∇·(ε_f u) = 0   ⇒   −∇·(ε_f a_f ∇p') = −∇·(ε_f u*) − (ε¹ − ε⁰)/δt
//! ```
//!
//! The drag source S = B u − C is implicit in the gas velocity (B and C
//! are the particles' V β/(1−ε) and V β/(1−ε) v summed onto each face with
//! the area weights of [`crate::bed::coupling`], per unit volume): with β ~ 10³
//! kg/(m³ s) in the dense bed an explicit drag would limit δt to ~1e-4 s.
//! Convection is first-order upwind (the study: second order); the
//! pressure system is solved by ICCG ([`crate::bed::pressure_solve`]).

use crate::bed::pressure_solve::PressureMatrix;

/// The staggered grid. Cells are numbered c = (k ny + j) nx + i.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct GasGrid {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
    pub dx: f64,
    pub dy: f64,
    pub dz: f64,
}

impl GasGrid {
    /// A pseudo-3D grid: nx × nz cells, one across the `depth`.
    pub fn pseudo3d(nx: usize, nz: usize, dx: f64, dz: f64, depth: f64) -> Self {
        GasGrid {
            nx,
            ny: 1,
            nz,
            dx,
            dy: depth,
            dz,
        }
    }
    pub fn is_3d(&self) -> bool {
        self.ny > 1
    }
    pub fn cell(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.ny + j) * self.nx + i
    }
    pub fn u_face(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.ny + j) * (self.nx + 1) + i
    }
    pub fn v_face(&self, i: usize, j: usize, k: usize) -> usize {
        (k * (self.ny + 1) + j) * self.nx + i
    }
    pub fn w_face(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.ny + j) * self.nx + i
    }
    /// (i, j, k) of a cell.
    pub fn ijk(&self, c: usize) -> (usize, usize, usize) {
        (
            c % self.nx,
            (c / self.nx) % self.ny,
            c / (self.nx * self.ny),
        )
    }
    pub fn cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }
    pub fn u_faces(&self) -> usize {
        (self.nx + 1) * self.ny * self.nz
    }
    /// y faces: none on a pseudo-3D grid.
    pub fn v_faces(&self) -> usize {
        if self.is_3d() {
            self.nx * (self.ny + 1) * self.nz
        } else {
            0
        }
    }
    pub fn w_faces(&self) -> usize {
        self.nx * self.ny * (self.nz + 1)
    }
    pub fn cell_volume(&self) -> f64 {
        self.dx * self.dy * self.dz
    }
    pub fn width(&self) -> f64 {
        self.nx as f64 * self.dx
    }
    pub fn depth(&self) -> f64 {
        self.ny as f64 * self.dy
    }
    pub fn height(&self) -> f64 {
        self.nz as f64 * self.dz
    }
    /// 1/dx², 1/dy², 1/dz²: the Laplacian's weights, 1/m².
    fn inverse_squares(&self) -> [f64; 3] {
        [
            1.0 / (self.dx * self.dx),
            1.0 / (self.dy * self.dy),
            1.0 / (self.dz * self.dz),
        ]
    }
}

/// First-order upwind difference of a face velocity along `vel`: the
/// backward difference (centre − minus)/h when `vel` > 0, else the forward one.
fn upwind(vel: f64, minus: f64, centre: f64, plus: f64, h: f64) -> f64 {
    if vel > 0.0 {
        vel * (centre - minus) / h
    } else {
        vel * (plus - centre) / h
    }
}

/// A neighbour across a no-slip wall: the mirror value, so the wall sees 0.
fn across(inside: Option<f64>, centre: f64) -> f64 {
    inside.unwrap_or(-centre)
}

/// A failure of the gas solve, naming the step, the cell and the quantity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GasError {
    #[error(
        "flow step {step}: the gas Courant number |u|δt/dx + |v|δt/dy + |w|δt/dz = {courant:.3} > 1 in cell (i = {i}, j = {j}, k = {k}) (u = {u:.3} m/s, v = {v:.3} m/s, w = {w:.3} m/s): the time step is too large for the flow; lower `bed.flow_step_s`"
    )]
    Courant {
        step: u64,
        i: usize,
        j: usize,
        k: usize,
        u: f64,
        v: f64,
        w: f64,
        courant: f64,
    },
    #[error(
        "flow step {step}: the pressure solve diverged ({iterations} ICCG iterations, relative residual {residual:.3e}; worst cell i = {i}, j = {j}, k = {k}, porosity {porosity:.3})"
    )]
    PressureDiverged {
        step: u64,
        iterations: usize,
        residual: f64,
        i: usize,
        j: usize,
        k: usize,
        porosity: f64,
    },
    #[error(
        "flow step {step}: the gas {quantity} is not finite in cell (i = {i}, j = {j}, k = {k}); the gas solve blew up (lower `bed.flow_step_s`)"
    )]
    NonFinite {
        step: u64,
        quantity: &'static str,
        i: usize,
        j: usize,
        k: usize,
    },
}

/// Gas state and the per-step work arrays.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone)]
pub struct Gas {
    pub grid: GasGrid,
    pub density_kg_m3: f64,
    pub viscosity_pa_s: f64,
    pub gravity_m_s2: f64,
    pub inflow_m_s: f64,
    /// Porosity at the cell centres: the current (new) and the previous step's.
    pub eps: Vec<f64>,
    pub eps_old: Vec<f64>,
    /// Porosity on the u, v and w faces in the momentum equations (−ε ∇p,
    /// inertia, weight): by default the mean of the two cells; the
    /// coupling sets it from the particles with the faces' own weights, so
    /// that the pressure force the gas feels and the −V ∇p the particles
    /// feel add up to −∫∇p exactly.
    pub eps_um: Vec<f64>,
    pub eps_vm: Vec<f64>,
    pub eps_wm: Vec<f64>,
    /// Pressure at the cell centres relative to the outlet, Pa.
    pub p: Vec<f64>,
    /// Gas velocity on the x, y and z faces, m/s (v is empty on a
    /// pseudo-3D grid).
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub w: Vec<f64>,
    /// Implicit drag coefficients B (kg/(m³ s)) and explicit parts C
    /// (N/m³) on the u, v and w faces; set by the coupling before each step.
    pub bu: Vec<f64>,
    pub cu: Vec<f64>,
    pub bv: Vec<f64>,
    pub cv: Vec<f64>,
    pub bw: Vec<f64>,
    pub cw: Vec<f64>,
    matrix: PressureMatrix,
    rhs: Vec<f64>,
    dp: Vec<f64>,
    au: Vec<f64>,
    av: Vec<f64>,
    aw: Vec<f64>,
    /// ICCG iterations of the last step, and of all steps.
    pub last_iterations: usize,
    pub total_iterations: u64,
    pub max_iterations: usize,
}

impl Gas {
    pub fn new(
        grid: GasGrid,
        density_kg_m3: f64,
        viscosity_pa_s: f64,
        gravity_m_s2: f64,
        inflow_m_s: f64,
        eps: Vec<f64>,
    ) -> Self {
        let (nc, nu, nv, nw) = (grid.cells(), grid.u_faces(), grid.v_faces(), grid.w_faces());
        let mut g = Gas {
            grid,
            density_kg_m3,
            viscosity_pa_s,
            gravity_m_s2,
            inflow_m_s,
            eps_old: eps.clone(),
            eps,
            eps_um: vec![1.0; nu],
            eps_vm: vec![1.0; nv],
            eps_wm: vec![1.0; nw],
            p: vec![0.0; nc],
            u: vec![0.0; nu],
            v: vec![0.0; nv],
            w: vec![0.0; nw],
            bu: vec![0.0; nu],
            cu: vec![0.0; nu],
            bv: vec![0.0; nv],
            cv: vec![0.0; nv],
            bw: vec![0.0; nw],
            cw: vec![0.0; nw],
            matrix: PressureMatrix::new(grid.nx, grid.ny, grid.nz),
            rhs: vec![0.0; nc],
            dp: vec![0.0; nc],
            au: vec![0.0; nu],
            av: vec![0.0; nv],
            aw: vec![0.0; nw],
            last_iterations: 0,
            total_iterations: 0,
            max_iterations: 2000,
        };
        g.average_face_porosity();
        // plug flow ε w = U_in everywhere, hydrostatic gas pressure
        for k in 0..=grid.nz {
            for j in 0..grid.ny {
                for i in 0..grid.nx {
                    let c = grid.cell(i, j, k.min(grid.nz - 1));
                    g.w[grid.w_face(i, j, k)] = inflow_m_s / g.eps[c];
                }
            }
        }
        for c in 0..nc {
            let k = grid.ijk(c).2;
            g.p[c] = density_kg_m3 * gravity_m_s2 * (grid.height() - (k as f64 + 0.5) * grid.dz);
        }
        g
    }

    /// Porosity on the u face (i, j, k), the v face and the w face: the
    /// mean of the two cells (the one cell at a wall).
    fn eps_u(&self, i: usize, j: usize, k: usize) -> f64 {
        let g = &self.grid;
        let l = self.eps[g.cell(i.saturating_sub(1), j, k)];
        let r = self.eps[g.cell(i.min(g.nx - 1), j, k)];
        0.5 * (l + r)
    }
    fn eps_v(&self, i: usize, j: usize, k: usize) -> f64 {
        let g = &self.grid;
        let b = self.eps[g.cell(i, j.saturating_sub(1), k)];
        let f = self.eps[g.cell(i, j.min(g.ny - 1), k)];
        0.5 * (b + f)
    }
    fn eps_w(&self, i: usize, j: usize, k: usize) -> f64 {
        let g = &self.grid;
        let s = self.eps[g.cell(i, j, k.saturating_sub(1))];
        let n = self.eps[g.cell(i, j, k.min(g.nz - 1))];
        0.5 * (s + n)
    }

    /// The gas velocity at the centre of cell (i, j, k), m/s.
    pub fn centre_velocity(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let g = &self.grid;
        let u = 0.5 * (self.u[g.u_face(i, j, k)] + self.u[g.u_face(i + 1, j, k)]);
        let v = if g.is_3d() {
            0.5 * (self.v[g.v_face(i, j, k)] + self.v[g.v_face(i, j + 1, k)])
        } else {
            0.0
        };
        let w = 0.5 * (self.w[g.w_face(i, j, k)] + self.w[g.w_face(i, j, k + 1)]);
        [u, v, w]
    }

    /// Largest gas Courant number, the cell (i, j, k) and its velocity.
    pub fn courant(&self, dt: f64) -> (f64, [usize; 3], [f64; 3]) {
        let g = &self.grid;
        let mut worst = (0.0, [0; 3], [0.0; 3]);
        for c in 0..g.cells() {
            let (i, j, k) = g.ijk(c);
            let [u, v, w] = self.centre_velocity(i, j, k);
            let c = u.abs() * dt / g.dx + w.abs() * dt / g.dz + v.abs() * dt / g.dy;
            if c > worst.0 || c.is_nan() {
                worst = (c, [i, j, k], [u, v, w]);
            }
        }
        worst
    }

    /// Sets the porosity of the next step (from the moved particles); the
    /// momentum porosity on the faces becomes the mean of the cells.
    pub fn set_porosity(&mut self, eps: &[f64]) {
        std::mem::swap(&mut self.eps_old, &mut self.eps);
        self.eps.copy_from_slice(eps);
        self.average_face_porosity();
    }

    fn average_face_porosity(&mut self) {
        let g = self.grid;
        for k in 0..g.nz {
            for j in 0..g.ny {
                for i in 0..=g.nx {
                    self.eps_um[g.u_face(i, j, k)] = self.eps_u(i, j, k);
                }
            }
        }
        if g.is_3d() {
            for k in 0..g.nz {
                for j in 0..=g.ny {
                    for i in 0..g.nx {
                        self.eps_vm[g.v_face(i, j, k)] = self.eps_v(i, j, k);
                    }
                }
            }
        }
        for k in 0..=g.nz {
            for j in 0..g.ny {
                for i in 0..g.nx {
                    self.eps_wm[g.w_face(i, j, k)] = self.eps_w(i, j, k);
                }
            }
        }
    }

    /// The bed's pressure drop: the pressure of the lowest cell layer,
    /// averaged over the cross-section, relative to the outlet, Pa. The gas
    /// momentum equations start at the faces above that layer (the inflow
    /// face's velocity is imposed), and the coupling hands the support of
    /// the particles below the layer's centre to those faces, so this is
    /// the pressure that balances the whole bed.
    pub fn bottom_pressure(&self) -> f64 {
        let layer = self.grid.nx * self.grid.ny;
        self.p[..layer].iter().sum::<f64>() / layer as f64
    }

    /// Net gas momentum flux out of the column per unit area,
    /// ρ (ε w² at the outlet − ε w² at the inflow), averaged over the
    /// cross-section, Pa: the part of the pressure drop that accelerates
    /// the gas.
    pub fn momentum_flux_pa(&self) -> f64 {
        let g = &self.grid;
        let rho = self.density_kg_m3;
        let mut sum = 0.0;
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (wt, wb) = (self.w[g.w_face(i, j, g.nz)], self.w[g.w_face(i, j, 0)]);
                sum += rho * (self.eps_w(i, j, g.nz) * wt * wt - self.inflow_m_s * wb);
            }
        }
        sum / (g.nx * g.ny) as f64
    }

    /// Advances the gas by `dt`; `step` names the step in errors.
    pub fn step(&mut self, dt: f64, step: u64) -> Result<(), GasError> {
        self.check_courant(dt, step)?;
        let ustar = self.predict_u(dt);
        let vstar = self.predict_v(dt);
        let wstar = self.predict_w(dt);
        self.assemble_pressure_correction(dt, &ustar, &vstar, &wstar);
        self.solve_pressure_correction(step)?;
        self.correct(ustar, vstar, wstar);
        self.check_finite(step)
    }

    /// Refuses a step whose gas Courant number exceeds 1, naming the cell.
    fn check_courant(&self, dt: f64, step: u64) -> Result<(), GasError> {
        let (courant, [i, j, k], [u, v, w]) = self.courant(dt);
        if courant > 1.0 || courant.is_nan() {
            return Err(GasError::Courant {
                step,
                i,
                j,
                k,
                u,
                v,
                w,
                courant,
            });
        }
        Ok(())
    }

    /// Predictor on the interior u faces: u* (and a_f into `au`).
    fn predict_u(&mut self, dt: f64) -> Vec<f64> {
        let g = self.grid;
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let (rho, mu) = (self.density_kg_m3, self.viscosity_pa_s);
        let [idx2, idy2, idz2] = g.inverse_squares();
        let mut ustar = vec![0.0; g.u_faces()];
        for k in 0..nz {
            for j in 0..ny {
                for i in 1..nx {
                    let f = g.u_face(i, j, k);
                    let uc = self.u[f];
                    let (ue, uw) = (self.u[g.u_face(i + 1, j, k)], self.u[g.u_face(i - 1, j, k)]);
                    let us = across((k > 0).then(|| self.u[g.u_face(i, j, k - 1)]), uc);
                    let un = if k + 1 < nz {
                        self.u[g.u_face(i, j, k + 1)]
                    } else {
                        uc
                    };
                    let wbar = 0.25
                        * (self.w[g.w_face(i - 1, j, k)]
                            + self.w[g.w_face(i, j, k)]
                            + self.w[g.w_face(i - 1, j, k + 1)]
                            + self.w[g.w_face(i, j, k + 1)]);
                    let mut conv = upwind(uc, uw, uc, ue, g.dx) + upwind(wbar, us, uc, un, g.dz);
                    let mut lap = (ue - 2.0 * uc + uw) * idx2 + (un - 2.0 * uc + us) * idz2;
                    if g.is_3d() {
                        let ub = across((j > 0).then(|| self.u[g.u_face(i, j - 1, k)]), uc);
                        let uf = across((j + 1 < ny).then(|| self.u[g.u_face(i, j + 1, k)]), uc);
                        let vbar = 0.25
                            * (self.v[g.v_face(i - 1, j, k)]
                                + self.v[g.v_face(i, j, k)]
                                + self.v[g.v_face(i - 1, j + 1, k)]
                                + self.v[g.v_face(i, j + 1, k)]);
                        conv += upwind(vbar, ub, uc, uf, g.dy);
                        lap += (uf - 2.0 * uc + ub) * idy2;
                    }
                    let ef = self.eps_um[f];
                    let dpdx = (self.p[g.cell(i, j, k)] - self.p[g.cell(i - 1, j, k)]) / g.dx;
                    let explicit = -rho * ef * conv + mu * ef * lap - ef * dpdx + self.cu[f];
                    let denom = rho * ef + dt * self.bu[f];
                    ustar[f] = (rho * ef * uc + dt * explicit) / denom;
                    self.au[f] = dt * ef / denom;
                }
            }
        }
        ustar
    }

    /// Predictor on the interior v faces (3D only; empty on a pseudo-3D
    /// grid): v* (and a_f into `av`).
    fn predict_v(&mut self, dt: f64) -> Vec<f64> {
        let g = self.grid;
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let (rho, mu) = (self.density_kg_m3, self.viscosity_pa_s);
        let [idx2, idy2, idz2] = g.inverse_squares();
        let mut vstar = vec![0.0; g.v_faces()];
        if !g.is_3d() {
            return vstar;
        }
        for k in 0..nz {
            for j in 1..ny {
                for i in 0..nx {
                    let f = g.v_face(i, j, k);
                    let vc = self.v[f];
                    let (vf, vb) = (self.v[g.v_face(i, j + 1, k)], self.v[g.v_face(i, j - 1, k)]);
                    let ve = across((i + 1 < nx).then(|| self.v[g.v_face(i + 1, j, k)]), vc);
                    let vw = across((i > 0).then(|| self.v[g.v_face(i - 1, j, k)]), vc);
                    let vs = across((k > 0).then(|| self.v[g.v_face(i, j, k - 1)]), vc);
                    let vn = if k + 1 < nz {
                        self.v[g.v_face(i, j, k + 1)]
                    } else {
                        vc
                    };
                    let ubar = 0.25
                        * (self.u[g.u_face(i, j - 1, k)]
                            + self.u[g.u_face(i + 1, j - 1, k)]
                            + self.u[g.u_face(i, j, k)]
                            + self.u[g.u_face(i + 1, j, k)]);
                    let wbar = 0.25
                        * (self.w[g.w_face(i, j - 1, k)]
                            + self.w[g.w_face(i, j, k)]
                            + self.w[g.w_face(i, j - 1, k + 1)]
                            + self.w[g.w_face(i, j, k + 1)]);
                    let conv = upwind(ubar, vw, vc, ve, g.dx)
                        + upwind(wbar, vs, vc, vn, g.dz)
                        + upwind(vc, vb, vc, vf, g.dy);
                    let lap = (ve - 2.0 * vc + vw) * idx2
                        + (vn - 2.0 * vc + vs) * idz2
                        + (vf - 2.0 * vc + vb) * idy2;
                    let ef = self.eps_vm[f];
                    let dpdy = (self.p[g.cell(i, j, k)] - self.p[g.cell(i, j - 1, k)]) / g.dy;
                    let explicit = -rho * ef * conv + mu * ef * lap - ef * dpdy + self.cv[f];
                    let denom = rho * ef + dt * self.bv[f];
                    vstar[f] = (rho * ef * vc + dt * explicit) / denom;
                    self.av[f] = dt * ef / denom;
                }
            }
        }
        vstar
    }

    /// Predictor on the w faces: the inflow imposed on the bottom ones,
    /// w* on the interior and outlet ones (and a_f into `aw`).
    fn predict_w(&mut self, dt: f64) -> Vec<f64> {
        let g = self.grid;
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let (rho, mu) = (self.density_kg_m3, self.viscosity_pa_s);
        let [idx2, idy2, idz2] = g.inverse_squares();
        let mut wstar = vec![0.0; g.w_faces()];
        for j in 0..ny {
            for i in 0..nx {
                let f0 = g.w_face(i, j, 0);
                wstar[f0] = self.inflow_m_s / self.eps[g.cell(i, j, 0)];
            }
        }
        for k in 1..=nz {
            for j in 0..ny {
                for i in 0..nx {
                    let f = g.w_face(i, j, k);
                    let wc = self.w[f];
                    let we = across((i + 1 < nx).then(|| self.w[g.w_face(i + 1, j, k)]), wc);
                    let ww = across((i > 0).then(|| self.w[g.w_face(i - 1, j, k)]), wc);
                    let ws = self.w[g.w_face(i, j, k - 1)];
                    let wn = if k < nz {
                        self.w[g.w_face(i, j, k + 1)]
                    } else {
                        wc
                    };
                    let kk = k.min(nz - 1);
                    let ubar = 0.25
                        * (self.u[g.u_face(i, j, k - 1)]
                            + self.u[g.u_face(i + 1, j, k - 1)]
                            + self.u[g.u_face(i, j, kk)]
                            + self.u[g.u_face(i + 1, j, kk)]);
                    let mut conv = upwind(ubar, ww, wc, we, g.dx) + upwind(wc, ws, wc, wn, g.dz);
                    let mut lap = (we - 2.0 * wc + ww) * idx2 + (wn - 2.0 * wc + ws) * idz2;
                    if g.is_3d() {
                        let wb = across((j > 0).then(|| self.w[g.w_face(i, j - 1, k)]), wc);
                        let wf = across((j + 1 < ny).then(|| self.w[g.w_face(i, j + 1, k)]), wc);
                        let vbar = 0.25
                            * (self.v[g.v_face(i, j, k - 1)]
                                + self.v[g.v_face(i, j + 1, k - 1)]
                                + self.v[g.v_face(i, j, kk)]
                                + self.v[g.v_face(i, j + 1, kk)]);
                        conv += upwind(vbar, wb, wc, wf, g.dy);
                        lap += (wf - 2.0 * wc + wb) * idy2;
                    }
                    let ef = self.eps_wm[f];
                    let p_below = self.p[g.cell(i, j, k - 1)];
                    let p_above = if k < nz {
                        self.p[g.cell(i, j, k)]
                    } else {
                        -p_below
                    };
                    let dpdz = (p_above - p_below) / g.dz;
                    let explicit =
                        -rho * ef * conv + mu * ef * lap - ef * dpdz - ef * rho * self.gravity_m_s2
                            + self.cw[f];
                    let denom = rho * ef + dt * self.bw[f];
                    wstar[f] = (rho * ef * wc + dt * explicit) / denom;
                    self.aw[f] = dt * ef / denom;
                }
            }
        }
        wstar
    }

    /// The pressure-correction system A p' = −(∇·(ε_f u*) + ∂ε/∂t): the
    /// matrix from the predictors' a_f, the right-hand side into `rhs`.
    fn assemble_pressure_correction(
        &mut self,
        dt: f64,
        ustar: &[f64],
        vstar: &[f64],
        wstar: &[f64],
    ) {
        let g = self.grid;
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        let [idx2, idy2, idz2] = g.inverse_squares();
        let mut matrix = std::mem::replace(&mut self.matrix, PressureMatrix::new(0, 0, 0));
        let m = &mut matrix;
        m.diag.iter_mut().for_each(|d| *d = 0.0);
        let plane = nx * ny;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let c = g.cell(i, j, k);
                    let cw = if i > 0 {
                        self.eps_u(i, j, k) * self.au[g.u_face(i, j, k)] * idx2
                    } else {
                        0.0
                    };
                    let cs = if k > 0 {
                        self.eps_w(i, j, k) * self.aw[g.w_face(i, j, k)] * idz2
                    } else {
                        0.0
                    };
                    m.west[c] = cw;
                    m.south[c] = cs;
                    m.diag[c] += cw + cs;
                    if i > 0 {
                        m.diag[c - 1] += cw;
                    }
                    if k > 0 {
                        m.diag[c - plane] += cs;
                    }
                    if k + 1 == nz {
                        m.diag[c] +=
                            2.0 * self.eps_w(i, j, nz) * self.aw[g.w_face(i, j, nz)] * idz2;
                    }
                    let flux_x = self.eps_u(i + 1, j, k) * ustar[g.u_face(i + 1, j, k)]
                        - self.eps_u(i, j, k) * ustar[g.u_face(i, j, k)];
                    let flux_z = self.eps_w(i, j, k + 1) * wstar[g.w_face(i, j, k + 1)]
                        - self.eps_w(i, j, k) * wstar[g.w_face(i, j, k)];
                    let mut div = flux_x / g.dx + flux_z / g.dz;
                    if g.is_3d() {
                        let cb = if j > 0 {
                            self.eps_v(i, j, k) * self.av[g.v_face(i, j, k)] * idy2
                        } else {
                            0.0
                        };
                        m.back[c] = cb;
                        m.diag[c] += cb;
                        if j > 0 {
                            m.diag[c - nx] += cb;
                        }
                        let flux_y = self.eps_v(i, j + 1, k) * vstar[g.v_face(i, j + 1, k)]
                            - self.eps_v(i, j, k) * vstar[g.v_face(i, j, k)];
                        div += flux_y / g.dy;
                    }
                    self.rhs[c] = -(div + (self.eps[c] - self.eps_old[c]) / dt);
                }
            }
        }
        self.matrix = matrix;
    }

    /// Solves the assembled system for p' into `dp` (ICCG), counting the
    /// iterations; a solve that does not converge names its worst cell.
    fn solve_pressure_correction(&mut self, step: u64) -> Result<(), GasError> {
        let g = self.grid;
        self.dp.iter_mut().for_each(|x| *x = 0.0);
        let scale = self.inflow_m_s.max(1e-3) / g.dz;
        let solved = self.matrix.solve(
            &self.rhs,
            &mut self.dp,
            1e-7,
            1e-7 * scale,
            self.max_iterations,
        );
        match solved {
            Ok(its) => {
                self.last_iterations = its;
                self.total_iterations += its as u64;
                Ok(())
            }
            Err(f) => {
                let (i, j, k) = g.ijk(f.worst_cell);
                Err(GasError::PressureDiverged {
                    step,
                    iterations: f.iterations,
                    residual: f.relative_residual,
                    i,
                    j,
                    k,
                    porosity: self.eps[f.worst_cell],
                })
            }
        }
    }

    /// Corrects the predicted velocities with p' (u = u* − a_f ∇p') and
    /// the pressure (p += p'), and makes them the gas's.
    fn correct(&mut self, mut ustar: Vec<f64>, mut vstar: Vec<f64>, mut wstar: Vec<f64>) {
        let g = self.grid;
        let (nx, ny, nz) = (g.nx, g.ny, g.nz);
        for k in 0..nz {
            for j in 0..ny {
                for i in 1..nx {
                    let f = g.u_face(i, j, k);
                    ustar[f] -= self.au[f]
                        * (self.dp[g.cell(i, j, k)] - self.dp[g.cell(i - 1, j, k)])
                        / g.dx;
                }
            }
        }
        if g.is_3d() {
            for k in 0..nz {
                for j in 1..ny {
                    for i in 0..nx {
                        let f = g.v_face(i, j, k);
                        vstar[f] -= self.av[f]
                            * (self.dp[g.cell(i, j, k)] - self.dp[g.cell(i, j - 1, k)])
                            / g.dy;
                    }
                }
            }
        }
        for k in 1..=nz {
            for j in 0..ny {
                for i in 0..nx {
                    let f = g.w_face(i, j, k);
                    let below = self.dp[g.cell(i, j, k - 1)];
                    let above = if k < nz {
                        self.dp[g.cell(i, j, k)]
                    } else {
                        -below
                    };
                    wstar[f] -= self.aw[f] * (above - below) / g.dz;
                }
            }
        }
        for (p, d) in self.p.iter_mut().zip(&self.dp) {
            *p += d;
        }
        self.u = ustar;
        self.v = vstar;
        self.w = wstar;
    }

    fn check_finite(&self, step: u64) -> Result<(), GasError> {
        let g = &self.grid;
        let bad = |quantity: &'static str, (i, j, k): (usize, usize, usize)| GasError::NonFinite {
            step,
            quantity,
            i,
            j,
            k,
        };
        if let Some(c) = self.p.iter().position(|x| !x.is_finite()) {
            return Err(bad("pressure", g.ijk(c)));
        }
        if let Some(f) = self.u.iter().position(|x| !x.is_finite()) {
            let (i, row) = (f % (g.nx + 1), f / (g.nx + 1));
            return Err(bad("x velocity", (i, row % g.ny, row / g.ny)));
        }
        if let Some(f) = self.v.iter().position(|x| !x.is_finite()) {
            let (i, row) = (f % g.nx, f / g.nx);
            return Err(bad("y velocity", (i, row % (g.ny + 1), row / (g.ny + 1))));
        }
        if let Some(f) = self.w.iter().position(|x| !x.is_finite()) {
            return Err(bad("vertical velocity", g.ijk(f)));
        }
        Ok(())
    }

    /// Largest |∇·(ε u) + ∂ε/∂t| over the cells, 1/s (a test quantity).
    pub fn continuity_residual(&self, dt: f64) -> f64 {
        let g = &self.grid;
        let mut worst: f64 = 0.0;
        for c in 0..g.cells() {
            let (i, j, k) = g.ijk(c);
            let fx = self.eps_u(i + 1, j, k) * self.u[g.u_face(i + 1, j, k)]
                - self.eps_u(i, j, k) * self.u[g.u_face(i, j, k)];
            let fz = self.eps_w(i, j, k + 1) * self.w[g.w_face(i, j, k + 1)]
                - self.eps_w(i, j, k) * self.w[g.w_face(i, j, k)];
            let mut r = fx / g.dx + fz / g.dz + (self.eps[c] - self.eps_old[c]) / dt;
            if g.is_3d() {
                r += (self.eps_v(i, j + 1, k) * self.v[g.v_face(i, j + 1, k)]
                    - self.eps_v(i, j, k) * self.v[g.v_face(i, j, k)])
                    / g.dy;
            }
            worst = worst.max(r.abs());
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GasGrid {
        GasGrid::pseudo3d(6, 20, 5e-3, 5e-3, 0.01)
    }

    /// A 3D column: 5 × 4 × 20 cells.
    fn grid_3d() -> GasGrid {
        GasGrid {
            nx: 5,
            ny: 4,
            nz: 20,
            dx: 5e-3,
            dy: 5e-3,
            dz: 5e-3,
        }
    }

    /// Empty column, pseudo-3D and 3D: plug flow at U_in, pressure
    /// hydrostatic (ρ g per m). The viscosity is tiny here: air's wall
    /// shear over this narrow column adds ~0.05 Pa (4 %) in 20 ms.
    #[test]
    fn an_empty_column_keeps_plug_flow_and_a_hydrostatic_pressure() {
        for g in [grid(), grid_3d()] {
            let mut gas = Gas::new(g, 1.21, 1e-9, 9.81, 1.0, vec![1.0; g.cells()]);
            for s in 0..200 {
                gas.step(1e-4, s).unwrap();
            }
            // the ICCG stops at 1e-7 of the inflow rate per cell volume
            assert!(gas.continuity_residual(1e-4) < 1e-6 / g.dz);
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let w = gas.w[g.w_face(i, j, g.nz / 2)];
                    // no slip at the walls bends the profile a little over 20 ms
                    assert!((w - 1.0).abs() < 0.05, "w = {w}");
                }
            }
            // nothing pushes the gas sideways (the solve's tolerance aside)
            let lateral = gas
                .u
                .iter()
                .chain(&gas.v)
                .map(|x| x.abs())
                .fold(0.0, f64::max);
            assert!(lateral < 1e-6, "lateral gas speed {lateral:e} m/s");
            // the lowest cell centre is dz/2 above the bottom
            let expected = 1.21 * 9.81 * (g.height() - 0.5 * g.dz);
            let dp = gas.bottom_pressure();
            assert!(
                (dp - expected).abs() < 1e-3 * expected,
                "{dp} vs {expected}"
            );
        }
    }

    /// A fixed uniform porous column with a uniform drag B (particles at
    /// rest), pseudo-3D and 3D: in steady state −ε dp/dz = B w with ε w =
    /// U, so the pressure drop up to the lowest cell centre is
    /// B U (H − dz/2)/ε². (The drag, 3000 kg/(m³ s), dwarfs the walls'
    /// viscous shear, so the profile stays flat.)
    #[test]
    fn a_fixed_porous_column_gives_its_darcy_pressure_drop() {
        for g in [grid(), grid_3d()] {
            let eps_bed = 0.45;
            let mut gas = Gas::new(g, 1.21, 1.82e-5, 0.0, 0.5, vec![eps_bed; g.cells()]);
            let b = 3.0e3;
            for field in [&mut gas.bu, &mut gas.bv, &mut gas.bw] {
                field.iter_mut().for_each(|x| *x = b);
            }
            for s in 0..3000 {
                gas.step(1e-4, s).unwrap();
            }
            let expected = b * 0.5 * (g.height() - 0.5 * g.dz) / (eps_bed * eps_bed);
            let dp = gas.bottom_pressure();
            assert!(
                (dp - expected).abs() < 0.01 * expected,
                "{}×{}×{}: {dp} vs {expected}",
                g.nx,
                g.ny,
                g.nz
            );
            // the ICCG stops at 1e-7 of the inflow rate per cell volume
            assert!(gas.continuity_residual(1e-4) < 1e-6 / g.dz);
        }
    }

    /// 3D: a dense block off-centre in a column deflects the gas around
    /// it; the flow keeps continuity with the porosity changing, and a
    /// column symmetric front to back stays so (v antisymmetric, w
    /// symmetric about the mid-plane).
    #[test]
    fn a_3d_column_keeps_continuity_and_its_front_back_symmetry() {
        let g = grid_3d();
        let mut eps = vec![1.0; g.cells()];
        let mut gas = Gas::new(g, 1.21, 1.82e-5, 9.81, 1.0, eps.clone());
        for s in 0..300 {
            // a block that fills in over the steps: ε falls in cells
            // i = 1..3, all j, k = 4..8, and in the two middle j at i = 3
            let fill = (s as f64 / 300.0).min(1.0);
            for k in 4..8 {
                for j in 0..g.ny {
                    for i in 1..3 {
                        eps[g.cell(i, j, k)] = 1.0 - 0.5 * fill;
                    }
                }
                for j in 1..3 {
                    eps[g.cell(3, j, k)] = 1.0 - 0.3 * fill;
                }
            }
            gas.set_porosity(&eps);
            gas.step(1e-4, s).unwrap();
            assert!(
                gas.continuity_residual(1e-4) < 1e-6 / g.dz,
                "step {s}: {}",
                gas.continuity_residual(1e-4)
            );
        }
        let lateral: f64 = gas
            .u
            .iter()
            .chain(&gas.v)
            .map(|x| x.abs())
            .fold(0.0, f64::max);
        assert!(
            lateral > 1e-3,
            "the block should deflect the gas: {lateral}"
        );
        for k in 0..g.nz {
            for i in 0..g.nx {
                for j in 0..g.ny {
                    let (wa, wb) = (
                        gas.w[g.w_face(i, j, k)],
                        gas.w[g.w_face(i, g.ny - 1 - j, k)],
                    );
                    // to the solve's tolerance (1e-7 of the inflow rate)
                    assert!((wa - wb).abs() < 1e-6, "w at ({i}, {j}, {k}): {wa} vs {wb}");
                    let (va, vb) = (gas.v[g.v_face(i, j, k)], gas.v[g.v_face(i, g.ny - j, k)]);
                    assert!((va + vb).abs() < 1e-6, "v at ({i}, {j}, {k}): {va} vs {vb}");
                }
            }
        }
    }

    /// A pressure solve that does not converge (here: allowed 2 ICCG
    /// iterations for a column with a dense layer) stops the step with the
    /// step, the worst cell and its porosity.
    #[test]
    fn a_pressure_solve_that_does_not_converge_names_the_cell() {
        let g = grid();
        let mut eps = vec![1.0; g.cells()];
        eps[..3 * g.nx].fill(0.4);
        let mut gas = Gas::new(g, 1.21, 1.82e-5, 9.81, 2.4, eps.clone());
        eps[g.cell(2, 0, 1)] = 0.55; // a porosity change the solve must absorb
        gas.set_porosity(&eps);
        gas.max_iterations = 2;
        let e = gas.step(1e-4, 41).unwrap_err();
        let msg = e.to_string();
        // the worst residual is where the porosity changed: the cell the
        // solve could not absorb, named with its porosity
        let GasError::PressureDiverged {
            step,
            iterations,
            i,
            j,
            k,
            porosity,
            ..
        } = e
        else {
            panic!("{msg}");
        };
        assert_eq!((step, iterations, i, j, k), (41, 2, 2, 0, 1), "{msg}");
        assert_eq!(porosity, 0.55, "{msg}");
        assert!(
            msg.contains("worst cell i = 2, j = 0, k = 1, porosity 0.550"),
            "{msg}"
        );
    }

    #[test]
    fn a_huge_time_step_is_refused_with_the_cell() {
        let g = grid();
        let mut gas = Gas::new(g, 1.21, 1.82e-5, 9.81, 2.4, vec![1.0; g.cells()]);
        let e = gas.step(0.01, 7).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("flow step 7")
                && msg.contains("Courant")
                && msg.contains("bed.flow_step_s"),
            "{msg}"
        );
    }
}
