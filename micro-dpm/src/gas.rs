//! The gas phase of the pseudo-3D bed: volume-averaged continuity and
//! momentum on a 2D staggered grid, one pressure-correction (projection)
//! per flow step [MODEL.md §2.2, T3.7–T3.9].
//!
//! Constant density. The pressure drop over these beds is ~10³ Pa against
//! 1 atm, so the ideal-gas density varies by ΔP/p ≈ 1 % over the bed; drag
//! depends on ρ_g only through the inertial (Re) terms, which makes the
//! difference below 1 % of the drag (ARCHITECTURE.md: "gas model").
//!
//! Grid: nx × nz cells of dx × dz (× the bed depth); pressure and porosity
//! at cell centres, u on the vertical faces ((nx+1) × nz), w on the
//! horizontal faces (nx × (nz+1)). Boundaries: no slip on the side walls,
//! superficial inflow ε w = U_in on the bottom, p = 0 on the top face,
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
//! the area weights of [`crate::coupling`], per unit volume): with β ~ 10³
//! kg/(m³ s) in the dense bed an explicit drag would limit δt to ~1e-4 s.
//! Convection is first-order upwind (the study: second order); the
//! pressure system is solved by ICCG ([`crate::pressure_solve`]).

use crate::pressure_solve::FivePoint;

/// The staggered grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GasGrid {
    pub nx: usize,
    pub nz: usize,
    pub dx: f64,
    pub dz: f64,
    pub depth: f64,
}

impl GasGrid {
    pub fn cell(&self, i: usize, k: usize) -> usize {
        k * self.nx + i
    }
    pub fn u_face(&self, i: usize, k: usize) -> usize {
        k * (self.nx + 1) + i
    }
    pub fn w_face(&self, i: usize, k: usize) -> usize {
        k * self.nx + i
    }
    pub fn cells(&self) -> usize {
        self.nx * self.nz
    }
    pub fn u_faces(&self) -> usize {
        (self.nx + 1) * self.nz
    }
    pub fn w_faces(&self) -> usize {
        self.nx * (self.nz + 1)
    }
    pub fn cell_volume(&self) -> f64 {
        self.dx * self.dz * self.depth
    }
    pub fn width(&self) -> f64 {
        self.nx as f64 * self.dx
    }
    pub fn height(&self) -> f64 {
        self.nz as f64 * self.dz
    }
}

/// A failure of the gas solve, naming the step, the cell and the quantity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GasError {
    #[error(
        "flow step {step}: the gas Courant number |u|δt/dx + |w|δt/dz = {courant:.3} > 1 in cell (i = {i}, k = {k}) (u = {u:.3} m/s, w = {w:.3} m/s): the time step is too large for the flow; lower `bed.flow_step_s`"
    )]
    Courant {
        step: u64,
        i: usize,
        k: usize,
        u: f64,
        w: f64,
        courant: f64,
    },
    #[error(
        "flow step {step}: the pressure solve diverged ({iterations} ICCG iterations, relative residual {residual:.3e}; worst cell i = {i}, k = {k}, porosity {porosity:.3})"
    )]
    PressureDiverged {
        step: u64,
        iterations: usize,
        residual: f64,
        i: usize,
        k: usize,
        porosity: f64,
    },
    #[error(
        "flow step {step}: the gas {quantity} is not finite in cell (i = {i}, k = {k}); the gas solve blew up (lower `bed.flow_step_s`)"
    )]
    NonFinite {
        step: u64,
        quantity: &'static str,
        i: usize,
        k: usize,
    },
}

/// Gas state and the per-step work arrays.
#[derive(Debug, Clone)]
pub struct Gas {
    pub grid: GasGrid,
    pub density_kg_m3: f64,
    pub viscosity_pa_s: f64,
    pub gravity_m_s2: f64,
    pub inflow_m_s: f64,
    /// Porosity at the cell centres: the current (new) and the previous step's.
    pub eps: Vec<f64>,
    pub eps_old: Vec<f64>,
    /// Porosity on the u and w faces in the momentum equations (−ε ∇p,
    /// inertia, weight): by default the mean of the two cells; the
    /// coupling sets it from the particles with the faces' own weights, so
    /// that the pressure force the gas feels and the −V ∇p the particles
    /// feel add up to −∫∇p exactly.
    pub eps_um: Vec<f64>,
    pub eps_wm: Vec<f64>,
    /// Pressure at the cell centres relative to the outlet, Pa.
    pub p: Vec<f64>,
    pub u: Vec<f64>,
    pub w: Vec<f64>,
    /// Implicit drag coefficients B (kg/(m³ s)) and explicit parts C
    /// (N/m³) on the u and w faces; set by the coupling before each step.
    pub bu: Vec<f64>,
    pub cu: Vec<f64>,
    pub bw: Vec<f64>,
    pub cw: Vec<f64>,
    matrix: FivePoint,
    rhs: Vec<f64>,
    dp: Vec<f64>,
    au: Vec<f64>,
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
        let (nc, nu, nw) = (grid.cells(), grid.u_faces(), grid.w_faces());
        let mut g = Gas {
            grid,
            density_kg_m3,
            viscosity_pa_s,
            gravity_m_s2,
            inflow_m_s,
            eps_old: eps.clone(),
            eps,
            eps_um: vec![1.0; nu],
            eps_wm: vec![1.0; nw],
            p: vec![0.0; nc],
            u: vec![0.0; nu],
            w: vec![0.0; nw],
            bu: vec![0.0; nu],
            cu: vec![0.0; nu],
            bw: vec![0.0; nw],
            cw: vec![0.0; nw],
            matrix: FivePoint::new(grid.nx, grid.nz),
            rhs: vec![0.0; nc],
            dp: vec![0.0; nc],
            au: vec![0.0; nu],
            aw: vec![0.0; nw],
            last_iterations: 0,
            total_iterations: 0,
            max_iterations: 2000,
        };
        g.average_face_porosity();
        // plug flow ε w = U_in everywhere, hydrostatic gas pressure
        for k in 0..=grid.nz {
            for i in 0..grid.nx {
                let c = grid.cell(i, k.min(grid.nz - 1));
                g.w[grid.w_face(i, k)] = inflow_m_s / g.eps[c];
            }
        }
        for k in 0..grid.nz {
            for i in 0..grid.nx {
                g.p[grid.cell(i, k)] =
                    density_kg_m3 * gravity_m_s2 * (grid.height() - (k as f64 + 0.5) * grid.dz);
            }
        }
        g
    }

    /// Porosity on the u face (i, k) and the w face (i, k).
    fn eps_u(&self, i: usize, k: usize) -> f64 {
        let g = &self.grid;
        let l = self.eps[g.cell(i.saturating_sub(1), k)];
        let r = self.eps[g.cell(i.min(g.nx - 1), k)];
        0.5 * (l + r)
    }
    fn eps_w(&self, i: usize, k: usize) -> f64 {
        let g = &self.grid;
        let s = self.eps[g.cell(i, k.saturating_sub(1))];
        let n = self.eps[g.cell(i, k.min(g.nz - 1))];
        0.5 * (s + n)
    }

    /// Largest gas Courant number and where.
    pub fn courant(&self, dt: f64) -> (f64, usize, usize, f64, f64) {
        let g = &self.grid;
        let mut worst = (0.0, 0, 0, 0.0, 0.0);
        for k in 0..g.nz {
            for i in 0..g.nx {
                let u = 0.5 * (self.u[g.u_face(i, k)] + self.u[g.u_face(i + 1, k)]);
                let w = 0.5 * (self.w[g.w_face(i, k)] + self.w[g.w_face(i, k + 1)]);
                let c = u.abs() * dt / g.dx + w.abs() * dt / g.dz;
                if c > worst.0 || c.is_nan() {
                    worst = (c, i, k, u, w);
                }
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
            for i in 0..=g.nx {
                self.eps_um[g.u_face(i, k)] = self.eps_u(i, k);
            }
        }
        for k in 0..=g.nz {
            for i in 0..g.nx {
                self.eps_wm[g.w_face(i, k)] = self.eps_w(i, k);
            }
        }
    }

    /// The bed's pressure drop: the pressure of the lowest cell row,
    /// averaged over the width, relative to the outlet, Pa. The gas
    /// momentum equations start at the faces above that row (the inflow
    /// face's velocity is imposed), and the coupling hands the support of
    /// the particles below the row's centre to those faces, so this is the
    /// pressure that balances the whole bed.
    pub fn bottom_pressure(&self) -> f64 {
        let g = &self.grid;
        (0..g.nx).map(|i| self.p[g.cell(i, 0)]).sum::<f64>() / g.nx as f64
    }

    /// Net gas momentum flux out of the column per unit area,
    /// ρ (ε w² at the outlet − ε w² at the inflow), averaged over the
    /// width, Pa: the part of the pressure drop that accelerates the gas.
    pub fn momentum_flux_pa(&self) -> f64 {
        let g = &self.grid;
        let rho = self.density_kg_m3;
        (0..g.nx)
            .map(|i| {
                let (wt, wb) = (self.w[g.w_face(i, g.nz)], self.w[g.w_face(i, 0)]);
                rho * (self.eps_w(i, g.nz) * wt * wt - self.inflow_m_s * wb)
            })
            .sum::<f64>()
            / g.nx as f64
    }

    /// Advances the gas by `dt`; `step` names the step in errors.
    pub fn step(&mut self, dt: f64, step: u64) -> Result<(), GasError> {
        let (courant, i, k, u, w) = self.courant(dt);
        if courant > 1.0 || courant.is_nan() {
            return Err(GasError::Courant {
                step,
                i,
                k,
                u,
                w,
                courant,
            });
        }
        let g = self.grid;
        let (nx, nz) = (g.nx, g.nz);
        let rho = self.density_kg_m3;
        let mu = self.viscosity_pa_s;
        let (idx2, idz2) = (1.0 / (g.dx * g.dx), 1.0 / (g.dz * g.dz));
        let upwind = |vel: f64, minus: f64, centre: f64, plus: f64, h: f64| {
            if vel > 0.0 {
                vel * (centre - minus) / h
            } else {
                vel * (plus - centre) / h
            }
        };

        // predictor: u faces (interior), into `ustar`
        let mut ustar = vec![0.0; g.u_faces()];
        for k in 0..nz {
            for i in 1..nx {
                let f = g.u_face(i, k);
                let uc = self.u[f];
                let (ue, uw) = (self.u[g.u_face(i + 1, k)], self.u[g.u_face(i - 1, k)]);
                let us = if k > 0 {
                    self.u[g.u_face(i, k - 1)]
                } else {
                    -uc
                };
                let un = if k + 1 < nz {
                    self.u[g.u_face(i, k + 1)]
                } else {
                    uc
                };
                let wbar = 0.25
                    * (self.w[g.w_face(i - 1, k)]
                        + self.w[g.w_face(i, k)]
                        + self.w[g.w_face(i - 1, k + 1)]
                        + self.w[g.w_face(i, k + 1)]);
                let conv = upwind(uc, uw, uc, ue, g.dx) + upwind(wbar, us, uc, un, g.dz);
                let lap = (ue - 2.0 * uc + uw) * idx2 + (un - 2.0 * uc + us) * idz2;
                let ef = self.eps_um[f];
                let dpdx = (self.p[g.cell(i, k)] - self.p[g.cell(i - 1, k)]) / g.dx;
                let explicit = -rho * ef * conv + mu * ef * lap - ef * dpdx + self.cu[f];
                let denom = rho * ef + dt * self.bu[f];
                ustar[f] = (rho * ef * uc + dt * explicit) / denom;
                self.au[f] = dt * ef / denom;
            }
        }
        // predictor: w faces (interior and outlet)
        let mut wstar = vec![0.0; g.w_faces()];
        for i in 0..nx {
            let f0 = g.w_face(i, 0);
            wstar[f0] = self.inflow_m_s / self.eps[g.cell(i, 0)];
        }
        for k in 1..=nz {
            for i in 0..nx {
                let f = g.w_face(i, k);
                let wc = self.w[f];
                let we = if i + 1 < nx {
                    self.w[g.w_face(i + 1, k)]
                } else {
                    -wc
                };
                let ww = if i > 0 {
                    self.w[g.w_face(i - 1, k)]
                } else {
                    -wc
                };
                let ws = self.w[g.w_face(i, k - 1)];
                let wn = if k < nz {
                    self.w[g.w_face(i, k + 1)]
                } else {
                    wc
                };
                let kk = k.min(nz - 1);
                let ubar = 0.25
                    * (self.u[g.u_face(i, k - 1)]
                        + self.u[g.u_face(i + 1, k - 1)]
                        + self.u[g.u_face(i, kk)]
                        + self.u[g.u_face(i + 1, kk)]);
                let conv = upwind(ubar, ww, wc, we, g.dx) + upwind(wc, ws, wc, wn, g.dz);
                let lap = (we - 2.0 * wc + ww) * idx2 + (wn - 2.0 * wc + ws) * idz2;
                let ef = self.eps_wm[f];
                let p_below = self.p[g.cell(i, k - 1)];
                let p_above = if k < nz {
                    self.p[g.cell(i, k)]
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

        // pressure correction: A p' = −(∇·(ε_f u*) + ∂ε/∂t)
        let mut matrix = std::mem::replace(&mut self.matrix, FivePoint::new(0, 0));
        let m = &mut matrix;
        m.diag.iter_mut().for_each(|d| *d = 0.0);
        for k in 0..nz {
            for i in 0..nx {
                let c = g.cell(i, k);
                let cw = if i > 0 {
                    self.eps_u(i, k) * self.au[g.u_face(i, k)] * idx2
                } else {
                    0.0
                };
                let cs = if k > 0 {
                    self.eps_w(i, k) * self.aw[g.w_face(i, k)] * idz2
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
                    m.diag[c - nx] += cs;
                }
                if k + 1 == nz {
                    m.diag[c] += 2.0 * self.eps_w(i, nz) * self.aw[g.w_face(i, nz)] * idz2;
                }
                let flux_x = self.eps_u(i + 1, k) * ustar[g.u_face(i + 1, k)]
                    - self.eps_u(i, k) * ustar[g.u_face(i, k)];
                let flux_z = self.eps_w(i, k + 1) * wstar[g.w_face(i, k + 1)]
                    - self.eps_w(i, k) * wstar[g.w_face(i, k)];
                let div = flux_x / g.dx + flux_z / g.dz;
                self.rhs[c] = -(div + (self.eps[c] - self.eps_old[c]) / dt);
            }
        }
        self.dp.iter_mut().for_each(|x| *x = 0.0);
        let scale = self.inflow_m_s.max(1e-3) / g.dz;
        let solved = m.solve(
            &self.rhs,
            &mut self.dp,
            1e-7,
            1e-7 * scale,
            self.max_iterations,
        );
        self.matrix = matrix;
        match solved {
            Ok(its) => {
                self.last_iterations = its;
                self.total_iterations += its as u64;
            }
            Err(f) => {
                return Err(GasError::PressureDiverged {
                    step,
                    iterations: f.iterations,
                    residual: f.relative_residual,
                    i: f.worst_cell % nx,
                    k: f.worst_cell / nx,
                    porosity: self.eps[f.worst_cell],
                });
            }
        }

        // correct
        for k in 0..nz {
            for i in 1..nx {
                let f = g.u_face(i, k);
                ustar[f] -= self.au[f] * (self.dp[g.cell(i, k)] - self.dp[g.cell(i - 1, k)]) / g.dx;
            }
        }
        for k in 1..=nz {
            for i in 0..nx {
                let f = g.w_face(i, k);
                let below = self.dp[g.cell(i, k - 1)];
                let above = if k < nz {
                    self.dp[g.cell(i, k)]
                } else {
                    -below
                };
                wstar[f] -= self.aw[f] * (above - below) / g.dz;
            }
        }
        for (p, d) in self.p.iter_mut().zip(&self.dp) {
            *p += d;
        }
        self.u = ustar;
        self.w = wstar;
        self.check_finite(step)
    }

    fn check_finite(&self, step: u64) -> Result<(), GasError> {
        let g = &self.grid;
        if let Some(c) = self.p.iter().position(|x| !x.is_finite()) {
            return Err(GasError::NonFinite {
                step,
                quantity: "pressure",
                i: c % g.nx,
                k: c / g.nx,
            });
        }
        if let Some(f) = self.u.iter().position(|x| !x.is_finite()) {
            return Err(GasError::NonFinite {
                step,
                quantity: "horizontal velocity",
                i: f % (g.nx + 1),
                k: f / (g.nx + 1),
            });
        }
        if let Some(f) = self.w.iter().position(|x| !x.is_finite()) {
            return Err(GasError::NonFinite {
                step,
                quantity: "vertical velocity",
                i: f % g.nx,
                k: f / g.nx,
            });
        }
        Ok(())
    }

    /// Largest |∇·(ε u) + ∂ε/∂t| over the cells, 1/s (a test quantity).
    pub fn continuity_residual(&self, dt: f64) -> f64 {
        let g = &self.grid;
        let mut worst: f64 = 0.0;
        for k in 0..g.nz {
            for i in 0..g.nx {
                let c = g.cell(i, k);
                let fx = self.eps_u(i + 1, k) * self.u[g.u_face(i + 1, k)]
                    - self.eps_u(i, k) * self.u[g.u_face(i, k)];
                let fz = self.eps_w(i, k + 1) * self.w[g.w_face(i, k + 1)]
                    - self.eps_w(i, k) * self.w[g.w_face(i, k)];
                let r = fx / g.dx + fz / g.dz + (self.eps[c] - self.eps_old[c]) / dt;
                worst = worst.max(r.abs());
            }
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GasGrid {
        GasGrid {
            nx: 6,
            nz: 20,
            dx: 5e-3,
            dz: 5e-3,
            depth: 0.01,
        }
    }

    /// Empty column: plug flow at U_in, pressure hydrostatic (ρ g per m).
    /// The viscosity is tiny here: air's wall shear over this narrow column
    /// adds ~0.05 Pa (4 %) in 20 ms.
    #[test]
    fn an_empty_column_keeps_plug_flow_and_a_hydrostatic_pressure() {
        let g = grid();
        let mut gas = Gas::new(g, 1.21, 1e-9, 9.81, 1.0, vec![1.0; g.cells()]);
        for s in 0..200 {
            gas.step(1e-4, s).unwrap();
        }
        // the ICCG stops at 1e-7 of the inflow rate per cell volume
        assert!(gas.continuity_residual(1e-4) < 1e-6 / g.dz);
        for i in 0..g.nx {
            let w = gas.w[g.w_face(i, g.nz / 2)];
            // no slip at the side walls bends the profile a little over 20 ms
            assert!((w - 1.0).abs() < 0.05, "w = {w}");
        }
        // the lowest cell centre is dz/2 above the bottom
        let expected = 1.21 * 9.81 * (g.height() - 0.5 * g.dz);
        let dp = gas.bottom_pressure();
        assert!(
            (dp - expected).abs() < 1e-3 * expected,
            "{dp} vs {expected}"
        );
    }

    /// A fixed uniform porous column with a uniform drag B (particles at
    /// rest): in steady state −ε dp/dz = B w with ε w = U, so the pressure
    /// drop up to the lowest cell centre is B U (H − dz/2)/ε².
    #[test]
    fn a_fixed_porous_column_gives_its_darcy_pressure_drop() {
        let g = grid();
        let eps_bed = 0.45;
        let mut gas = Gas::new(g, 1.21, 1.82e-5, 0.0, 0.5, vec![eps_bed; g.cells()]);
        let b = 3.0e3;
        gas.bu.iter_mut().for_each(|x| *x = b);
        gas.bw.iter_mut().for_each(|x| *x = b);
        for s in 0..3000 {
            gas.step(1e-4, s).unwrap();
        }
        let expected = b * 0.5 * (g.height() - 0.5 * g.dz) / (eps_bed * eps_bed);
        let dp = gas.bottom_pressure();
        assert!(
            (dp - expected).abs() < 0.01 * expected,
            "{dp} vs {expected}"
        );
        // the ICCG stops at 1e-7 of the inflow rate per cell volume
        assert!(gas.continuity_residual(1e-4) < 1e-6 / g.dz);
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
        eps[g.cell(2, 1)] = 0.55; // a porosity change the solve must absorb
        gas.set_porosity(&eps);
        gas.max_iterations = 2;
        let e = gas.step(1e-4, 41).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, GasError::PressureDiverged { step: 41, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("worst cell i = ") && msg.contains("porosity"),
            "{msg}"
        );
    }

    /// The gas is modelled at constant density. The ideal-gas density over
    /// a bed with a 1.5 kPa pressure drop is 1.5 % higher at the bottom; the
    /// drag changes by less than that (ρ enters only through Re).
    #[test]
    fn the_ideal_gas_density_change_over_a_bed_moves_the_drag_below_one_and_a_half_percent() {
        use crate::drag::{GasProps, drag_per_slip};
        use schemas::scene::DragChoice;
        let p_atm = 101_325.0;
        let rho_top = p_atm * 28.8e-3 / (8.314 * 298.0);
        let rho_bottom = rho_top * (1.0 + 1500.0 / p_atm);
        for (eps, slip, d) in [(0.42, 3.0, 1e-3), (0.6, 2.0, 2.5e-3), (0.9, 6.0, 1e-3)] {
            for choice in [DragChoice::ErgunWenYu, DragChoice::Beetstra] {
                let f = |rho: f64| {
                    let g = GasProps {
                        viscosity_pa_s: 1.82e-5,
                        density_kg_m3: rho,
                    };
                    drag_per_slip(choice, &g, eps, slip, d, d)
                };
                let change = f(rho_bottom) / f(rho_top) - 1.0;
                assert!(change.abs() < 0.015, "{choice:?} ε = {eps}: {change:e}");
            }
        }
        assert!((rho_top - 1.18).abs() < 0.01, "{rho_top}");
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
