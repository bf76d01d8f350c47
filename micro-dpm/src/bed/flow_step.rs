//! The fluidized beds [docs/model.md §2, §4]: spheres in 3D between front and
//! back walls, gas in 2D (the pseudo-3D bed) or 3D (the 3D bed), one flow
//! step at a time [T3.30–T3.31]:
//!
//! 1. forces from the gas of the step's start: gravity, drag V β/(1−ε)
//!    (u − v) and −V ∇p [T3.1]; an explicit kick of every velocity;
//! 2. the step's collisions in time order ([`crate::bed::hard_sphere_step`]),
//!    merging with probability p where there is room [T6.1];
//! 3. the porosity of the moved particles, then the gas step
//!    ([`crate::bed::gas`]) with the drag implicit in the gas velocity.
//!
//! Statistics windows count collisions and merges per class pair, the mean
//! particle height over the window's steps (bed volume [T4]) and the mean
//! pressure drop.

use std::collections::HashMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use schemas::foxglove::ParticlePoint;
use schemas::messages::{ClassCount, Merge, PairCount, StatsWindow};
use schemas::scene::{ContactModel, DragChoice, Scene};

use crate::collision::{Contact, Vec3};

use crate::bed::coupling::{self, EPS_FLOOR};
use crate::bed::drag::{GasProps, drag_per_slip};
use crate::bed::gas::{Gas, GasError, GasGrid};
use crate::bed::hard_sphere_step::{Body, Collapse, CollisionRecord, HardSpheres, Outcome};
use crate::bed::kinetic_state;
use crate::bed::phase_times::PhaseTimes;
use crate::bed::placement::{PlacementError, place};
use crate::bed::soft_sphere_step::{SoftBlowUp, SoftContact, SoftSpheres};

/// Why a bed run stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BedError {
    #[error("the scene has no [bed] table")]
    NotABed,
    #[error(transparent)]
    Placement(#[from] PlacementError),
    #[error(transparent)]
    Gas(#[from] GasError),
    #[error("flow step {step}: {collapse}")]
    Collapse { step: u64, collapse: Collapse },
    #[error("flow step {step}: {blow_up}")]
    SoftBlowUp { step: u64, blow_up: SoftBlowUp },
    #[error(
        "flow step {step}: particle {particle} (class {class}) moves {travel:.3e} m in one step at {speed:.3} m/s, more than the smallest diameter ({limit:.3e} m): the time step is too large for the particles; lower `bed.flow_step_s`"
    )]
    ParticleCourant {
        step: u64,
        particle: usize,
        class: u32,
        speed: f64,
        travel: f64,
        limit: f64,
    },
    #[error(
        "flow step {step}: the velocity of particle {particle} is not finite (the coupling blew up; lower `bed.flow_step_s`)"
    )]
    NonFinite { step: u64, particle: usize },
    /// The caller's check asked the run to stop (Ctrl-C, a peer lost).
    #[error("stopped at t = {t_s} s: {reason}")]
    Stopped { t_s: f64, reason: String },
}

/// Asked between steps whether to stop (with the reason), given the sim
/// time: how a caller interrupts a long window. It should be cheap, or
/// throttle itself.
pub type StopCheck<'a> = &'a mut dyn FnMut(f64) -> Option<String>;

/// A check that never stops.
pub fn never(_: f64) -> Option<String> {
    None
}

/// Parameters of a bed, from a scene.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
pub struct BedParams {
    pub size: Vec3,
    /// Gas cells (x, y, z); one across the depth for the pseudo-3D bed.
    pub cells: [usize; 3],
    pub inflow_m_s: f64,
    pub dt_s: f64,
    pub drag: DragChoice,
    pub gas: GasProps,
    pub gravity_m_s2: f64,
    pub density_kg_m3: f64,
    pub v0_m3: f64,
    pub initial_counts: Vec<u64>,
    pub contact: Contact,
    pub elastic_below_m_s: f64,
    pub tc_s: f64,
    pub freeze_after_collisions: u32,
    /// `contact.wall = "elastic"`: walls reflect specularly.
    pub elastic_walls: bool,
    pub max_collisions_per_particle_step: u32,
    /// Soft spheres instead of hard ones: the spring–dashpot and the
    /// longest particle substep, s.
    pub soft: Option<(SoftContact, f64)>,
    pub success_probability: f64,
    pub fill_height_m: f64,
    /// Interval of the particle snapshots, s (0: none).
    pub snapshot_every_s: f64,
    pub seed: u64,
}

impl BedParams {
    pub fn from_scene(scene: &Scene) -> Option<Self> {
        if !scene.scene.model.is_bed() {
            return None;
        }
        let b = scene.bed.as_ref()?;
        let c = scene.contact_spec();
        let v0 = scene.v0_m3();
        let solids = scene.solids_volume_m3();
        Some(BedParams {
            size: Vec3::new(b.width_m, b.depth_m, b.height_m),
            cells: [b.cells_x, b.cells_y, b.cells_z].map(|n| n as usize),
            inflow_m_s: b.inflow_m_s,
            dt_s: b.flow_step_s,
            drag: b.drag,
            gas: GasProps {
                viscosity_pa_s: b.gas_viscosity_pa_s,
                density_kg_m3: b.gas_density_kg_m3,
            },
            gravity_m_s2: b.gravity_m_s2,
            density_kg_m3: scene.particles.density_kg_m3,
            v0_m3: v0,
            initial_counts: scene.particles.initial_counts.clone(),
            contact: Contact {
                restitution: c.restitution,
                friction: c.friction,
                tangential_restitution: c.tangential_restitution,
            },
            elastic_below_m_s: c.elastic_below_m_s,
            tc_s: c.tc_s,
            freeze_after_collisions: c.freeze_after_collisions,
            elastic_walls: c.wall == schemas::bed_spec::WallContact::Elastic,
            max_collisions_per_particle_step: b.max_collisions_per_particle_step.ceil() as u32,
            soft: (c.model == ContactModel::SoftSphere).then(|| {
                let smallest = scene
                    .particles
                    .initial_counts
                    .iter()
                    .position(|&n| n > 0)
                    .unwrap_or(0)
                    + 1;
                let lightest = scene.particles.density_kg_m3 * v0 * smallest as f64;
                (
                    SoftContact::from_spec(&c),
                    c.soft_substep_s(b.flow_step_s, lightest),
                )
            }),
            success_probability: b.aggregation_probability,
            fill_height_m: b.fill_height(solids),
            snapshot_every_s: b.snapshot_every_s,
            seed: scene.scene.seed,
        })
    }
}

/// Running sums over a window's flow steps.
#[derive(serde::Serialize, serde::Deserialize, Debug, Default)]
struct WindowSums {
    steps: u64,
    mean_height: f64,
    pressure_drop: f64,
    /// The bed's kinetic state, every [`kinetic_state::SAMPLE_EVERY_STEPS`].
    kinetic: kinetic_state::KineticSums,
}

/// The bed at one instant, for Foxglove: particles and gas fields.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Sim time, ns.
    pub t_ns: u64,
    pub particles: Vec<ParticlePoint>,
    /// Per gas cell (row-major from the bottom row): porosity, gas speed
    /// at the cell centre (m/s), pressure (Pa).
    pub porosity: Vec<f32>,
    pub gas_speed_m_s: Vec<f32>,
    pub pressure_pa: Vec<f32>,
}

/// Where a run is, for progress bars.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub t_s: f64,
    pub steps: u64,
    pub particles: usize,
    pub collisions: u64,
}

/// Called every [`PROGRESS_EVERY`] flow steps.
pub type ProgressHook = Box<dyn FnMut(&Progress)>;

pub const PROGRESS_EVERY: u64 = 50;

/// The bed and its gas.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Bed {
    /// Told where the run is every [`PROGRESS_EVERY`] steps (the library
    /// draws nothing itself).
    #[serde(skip)]
    pub on_progress: Option<ProgressHook>,
    pub params: BedParams,
    /// The particles; with hard spheres also their collision machinery.
    pub spheres: HardSpheres,
    /// The springs, when the contact model is soft spheres.
    pub soft: Option<SoftSpheres>,
    /// Soft spheres: the velocity change of the step's body forces, per
    /// particle, m/s.
    kick_dv: Vec<Vec3>,
    pub gas: Gas,
    rng: Pcg64,
    step: u64,
    log: Vec<CollisionRecord>,
    /// Class numbers now (index = class).
    counts: Vec<u64>,
    sums: WindowSums,
    /// Running sums over all steps of the particles' vertical drag, −V ∂p/∂z
    /// and gravity forces times δt, N s: the particle momentum budget.
    pub impulse_drag_z: f64,
    pub impulse_pressure_z: f64,
    pub impulse_gravity_z: f64,
    /// Snapshots taken since the caller last drained them.
    pub snapshots: Vec<Snapshot>,
    snapshot_every_steps: u64,
    /// Wall time of the kick, soft-sphere substeps, porosity and gas
    /// phases (the hard spheres keep their own in `spheres.times`).
    #[serde(skip)]
    times: PhaseTimes,
}

impl Bed {
    pub fn new(params: BedParams) -> Result<Self, BedError> {
        let mut rng = Pcg64::seed_from_u64(params.seed);
        let mut classes = Vec::new();
        for (k, &n) in params.initial_counts.iter().enumerate() {
            classes.extend(std::iter::repeat_n(k as u32 + 1, n as usize));
        }
        let radius_of =
            |class: u32| (3.0 * class as f64 * params.v0_m3 / (4.0 * std::f64::consts::PI)).cbrt();
        let radii: Vec<f64> = classes.iter().map(|&c| radius_of(c)).collect();
        let centres = place(
            &radii,
            params.size,
            params.fill_height_m,
            1e-3 * radii[0],
            &mut rng,
        )?;
        let bodies: Vec<Body> = (0..classes.len())
            .map(|i| Body {
                x: centres[i],
                v: Vec3::new(
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                    rng.random_range(-0.05..0.05),
                ),
                radius: radii[i],
                mass: params.density_kg_m3 * classes[i] as f64 * params.v0_m3,
                class: classes[i],
            })
            .collect();
        let mut spheres = HardSpheres::new(
            params.size,
            params.contact,
            params.elastic_below_m_s,
            params.max_collisions_per_particle_step,
            &bodies,
        );
        spheres.tc_s = params.tc_s;
        spheres.freeze_after = params.freeze_after_collisions;
        spheres.elastic_walls = params.elastic_walls;
        let soft = params
            .soft
            .map(|(contact, substep)| SoftSpheres::new(contact, substep, &spheres));
        let [nx, ny, nz] = params.cells;
        let grid = GasGrid {
            nx,
            ny,
            nz,
            dx: params.size.x / nx as f64,
            dy: params.size.y / ny as f64,
            dz: params.size.z / nz as f64,
        };
        let [eps, eps_u, eps_v, eps_w] = Self::porosities(&grid, &spheres, params.density_kg_m3);
        let mut gas = Gas::new(
            grid,
            params.gas.density_kg_m3,
            params.gas.viscosity_pa_s,
            params.gravity_m_s2,
            params.inflow_m_s,
            eps,
        );
        (gas.eps_um, gas.eps_vm, gas.eps_wm) = (eps_u, eps_v, eps_w);
        let mut counts = vec![0u64; params.initial_counts.len() + 1];
        for &c in &classes {
            counts[c as usize] += 1;
        }
        Ok(Bed {
            on_progress: None,
            params,
            kick_dv: vec![Vec3::zeros(); bodies.len()],
            spheres,
            soft,
            gas,
            rng,
            step: 0,
            log: Vec::new(),
            counts,
            sums: WindowSums::default(),
            impulse_drag_z: 0.0,
            impulse_pressure_z: 0.0,
            impulse_gravity_z: 0.0,
            snapshots: Vec::new(),
            snapshot_every_steps: 0,
            times: PhaseTimes::default(),
        }
        .with_snapshots())
    }

    /// Porosities (cell centres, u, v and w faces) of the live spheres.
    fn porosities(grid: &GasGrid, s: &HardSpheres, rho_p: f64) -> [Vec<f64>; 4] {
        let particles: Vec<[f64; 4]> = (0..s.len())
            .filter(|&i| s.alive[i])
            .map(|i| [s.kin[i].x.x, s.kin[i].x.y, s.kin[i].x.z, s.mass[i] / rho_p])
            .collect();
        coupling::porosities(grid, &particles)
    }

    fn with_snapshots(mut self) -> Self {
        let every = self.params.snapshot_every_s;
        if every > 0.0 {
            self.snapshot_every_steps = ((every / self.params.dt_s).round() as u64).max(1);
            self.snapshots.push(self.snapshot());
        }
        self
    }

    /// The bed now. The gas fields are on the (x, z) cells; a 3D bed's are
    /// averaged over the depth (the front view of the snapshot images).
    pub fn snapshot(&self) -> Snapshot {
        let g = &self.gas.grid;
        let gas = &self.gas;
        let front = g.nx * g.nz;
        let (mut porosity, mut pressure, mut velocity) =
            (vec![0.0; front], vec![0.0; front], vec![[0.0; 3]; front]);
        for c in 0..g.cells() {
            let (i, j, k) = g.ijk(c);
            let f = k * g.nx + i;
            porosity[f] += gas.eps[c];
            pressure[f] += gas.p[c];
            let vel = gas.centre_velocity(i, j, k);
            for a in 0..3 {
                velocity[f][a] += vel[a];
            }
        }
        // (one cell deep, the average is the cell: × 1.0 and hypot(·, 0) are exact)
        let per = 1.0 / g.ny as f64;
        Snapshot {
            t_ns: schemas::sim_time_ns(self.time_s()),
            particles: self.points(),
            porosity: porosity.iter().map(|&e| (e * per) as f32).collect(),
            gas_speed_m_s: velocity
                .iter()
                .map(|v| {
                    let [u, y, w] = v.map(|c| c * per);
                    u.hypot(w).hypot(y) as f32
                })
                .collect(),
            pressure_pa: pressure.iter().map(|&p| (p * per) as f32).collect(),
        }
    }

    /// The live particles now: position, class, diameter.
    pub fn points(&self) -> Vec<ParticlePoint> {
        let s = &self.spheres;
        (0..s.len())
            .filter(|&i| s.alive[i])
            .map(|i| ParticlePoint {
                x: s.kin[i].x.x as f32,
                y: s.kin[i].x.y as f32,
                z: s.kin[i].x.z as f32,
                class: s.class[i] as f32,
                diameter: (2.0 * s.kin[i].radius) as f32,
            })
            .collect()
    }

    /// For each particle of [`Self::points`], whether a merge made it: a
    /// merge keeps one index of the pair and adds the other's class to it,
    /// and classes only grow, so a particle was made by one exactly when
    /// its class is no longer the class its index was placed with (the
    /// start's classes in order, class 1 first).
    pub fn merged_flags(&self) -> Vec<bool> {
        let s = &self.spheres;
        let ends: Vec<u64> = self
            .params
            .initial_counts
            .iter()
            .scan(0u64, |sum, &n| {
                *sum += n;
                Some(*sum)
            })
            .collect();
        let placed = |i: usize| ends.partition_point(|&e| e <= i as u64) as u32 + 1;
        (0..s.len())
            .filter(|&i| s.alive[i])
            .map(|i| s.class[i] != placed(i))
            .collect()
    }

    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.params.dt_s
    }

    pub fn steps(&self) -> u64 {
        self.step
    }

    pub fn class_counts(&self) -> Vec<ClassCount> {
        crate::class_counts(&self.counts)
    }

    /// The last flow step's collisions, in time order.
    pub fn step_collisions(&self) -> &[CollisionRecord] {
        &self.log
    }

    pub fn particles(&self) -> usize {
        self.spheres.alive_count()
    }

    /// Forces of the step's start and the velocity kick; fills the gas's
    /// implicit drag coefficients.
    pub fn kick(&mut self) -> Result<(), BedError> {
        if self.gas.grid.is_3d() {
            self.kick_n::<8>()
        } else {
            self.kick_n::<4>()
        }
    }

    /// [`Self::kick`] with the grid's stencil size `N`.
    fn kick_n<const N: usize>(&mut self) -> Result<(), BedError> {
        let dt = self.params.dt_s;
        let g = self.gas.grid;
        let [gx, gy, gz] = coupling::pressure_gradients(&g, &self.gas.p);
        // Beetstra's local mixture diameter ⟨d⟩ = Σm / Σ(m/d) per cell
        let s = &self.spheres;
        let mean_d = if self.params.drag == DragChoice::Beetstra {
            coupling::mixture_diameters::<N>(
                &g,
                (0..s.len()).filter(|&i| s.alive[i]).map(|i| {
                    let x = s.kin[i].x;
                    ([x.x, x.y, x.z], s.mass[i], 2.0 * s.kin[i].radius)
                }),
            )
        } else {
            Vec::new()
        };
        let vc = g.cell_volume();
        let r_min = s.smallest_live_radius();
        let rho_p = self.params.density_kg_m3;
        // per chunk of particles, in parallel: the gas at each particle,
        // its kick, and the drag's reaction spread onto the faces
        #[derive(Default)]
        struct Chunk {
            v_new: Vec<(usize, Vec3)>,
            impulse: [f64; 3],
            error: Option<BedError>,
        }
        let (gas, params, step) = (&self.gas, &self.params, self.step);
        let (nu, nv, nw) = (g.u_faces(), g.v_faces(), g.w_faces());
        let ([bu, cu, bv, cv, bw, cw], chunks) = coupling::spread_chunked(
            s.len(),
            [nu, nu, nv, nv, nw, nw],
            Chunk::default,
            |i, [bu, cu, bv, cv, bw, cw], chunk: &mut Chunk| {
                if !s.alive[i] || chunk.error.is_some() {
                    return;
                }
                let [x, y, z] = [s.kin[i].x.x, s.kin[i].x.y, s.kin[i].x.z];
                let coupling::Stencils {
                    centre: sc,
                    u: su,
                    v: sv,
                    w: sw,
                } = g.stencils::<N>(x, y, z);
                let ug = Vec3::new(
                    su.sample(&gas.u),
                    sv.map_or(0.0, |sv| sv.sample(&gas.v)),
                    sw.sample(&gas.w),
                );
                let eps = sc.sample(&gas.eps).clamp(EPS_FLOOR, 1.0);
                let d = 2.0 * s.kin[i].radius;
                let md = if mean_d.is_empty() {
                    d
                } else {
                    let v = sc.sample(&mean_d);
                    if v > 0.0 { v } else { d }
                };
                let slip = ug - s.kin[i].v;
                let kappa = drag_per_slip(params.drag, &params.gas, eps, slip.norm(), d, md);
                let volume = s.mass[i] / rho_p;
                let grad = Vec3::new(
                    su.sample(&gx),
                    sv.map_or(0.0, |sv| sv.sample(&gy)),
                    sw.sample(&gz),
                );
                let gravity = -params.gravity_m_s2 * s.mass[i];
                let force = slip * kappa - grad * volume + Vec3::new(0.0, 0.0, gravity);
                let v_new = s.kin[i].v + force * (dt / s.mass[i]);
                if !v_new.iter().all(|c| c.is_finite()) {
                    chunk.error = Some(BedError::NonFinite { step, particle: i });
                    return;
                }
                let travel = v_new.norm() * dt;
                if travel > 2.0 * r_min {
                    chunk.error = Some(BedError::ParticleCourant {
                        step,
                        particle: i,
                        class: s.class[i],
                        speed: v_new.norm(),
                        travel,
                        limit: 2.0 * r_min,
                    });
                    return;
                }
                chunk.impulse[0] += kappa * slip.z * dt;
                chunk.impulse[1] -= grad.z * volume * dt;
                chunk.impulse[2] += gravity * dt;
                chunk.v_new.push((i, v_new));
                // the gas feels −κ (u − v): implicit in u, explicit in v
                su.deposit(bu, kappa / vc);
                su.deposit(cu, kappa * v_new.x / vc);
                if let Some(sv) = sv {
                    sv.deposit(bv, kappa / vc);
                    sv.deposit(cv, kappa * v_new.y / vc);
                }
                sw.deposit(bw, kappa / vc);
                sw.deposit(cw, kappa * v_new.z / vc);
            },
        );
        for chunk in chunks {
            if let Some(e) = chunk.error {
                return Err(e);
            }
            self.impulse_drag_z += chunk.impulse[0];
            self.impulse_pressure_z += chunk.impulse[1];
            self.impulse_gravity_z += chunk.impulse[2];
            for (i, v_new) in chunk.v_new {
                if self.soft.is_some() {
                    // soft spheres take the kick spread over the step's substeps
                    self.kick_dv[i] = v_new - self.spheres.kin[i].v;
                } else {
                    self.spheres.kin[i].v = v_new;
                }
            }
        }
        (self.gas.bu, self.gas.cu, self.gas.bv, self.gas.cv) = (bu, cu, bv, cv);
        (self.gas.bw, self.gas.cw) = (bw, cw);
        // the inflow face's w is imposed: the drag reaction spread onto it,
        // known there, is added explicitly to the face above, so the gas
        // pays for all of it
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (f0, f1) = (g.w_face(i, j, 0), g.w_face(i, j, 1));
                let reaction = self.gas.cw[f0] - self.gas.bw[f0] * self.gas.w[f0];
                self.gas.cw[f1] += reaction;
                self.gas.bw[f0] = 0.0;
                self.gas.cw[f0] = 0.0;
            }
        }
        Ok(())
    }

    /// One flow step; collisions merge (with the scene's probability) only
    /// if `aggregate`. The step's collisions are left in `self.log`.
    pub fn flow_step(&mut self, aggregate: bool) -> Result<(), BedError> {
        let mut clock = Instant::now();
        self.kick()?;
        PhaseTimes::lap(&mut self.times.kick_s, &mut clock);
        self.log.clear();
        let p = if aggregate {
            self.params.success_probability
        } else {
            0.0
        };
        let rng = &mut self.rng;
        let step = self.step;
        let try_merge = |_, _| p > 0.0 && rng.random::<f64>() < p;
        match self.soft.as_mut() {
            Some(soft) => soft
                .step(
                    &mut self.spheres,
                    self.params.dt_s,
                    &self.kick_dv,
                    try_merge,
                    &mut self.log,
                )
                .map_err(|blow_up| BedError::SoftBlowUp { step, blow_up })?,
            None => self
                .spheres
                .step(self.params.dt_s, try_merge, &mut self.log)
                .map_err(|collapse| BedError::Collapse { step, collapse })?,
        }
        if self.soft.is_some() {
            PhaseTimes::lap(&mut self.times.events_s, &mut clock);
        } else {
            clock = Instant::now();
        }
        let [eps, eps_u, eps_v, eps_w] =
            Self::porosities(&self.gas.grid, &self.spheres, self.params.density_kg_m3);
        self.gas.set_porosity(&eps);
        (self.gas.eps_um, self.gas.eps_vm, self.gas.eps_wm) = (eps_u, eps_v, eps_w);
        PhaseTimes::lap(&mut self.times.porosity_s, &mut clock);
        self.gas.step(self.params.dt_s, self.step)?;
        PhaseTimes::lap(&mut self.times.gas_s, &mut clock);
        self.step += 1;
        // window sums
        let s = &self.spheres;
        let (mut zsum, mut n) = (0.0, 0usize);
        for i in (0..s.len()).filter(|&i| s.alive[i]) {
            zsum += s.kin[i].x.z;
            n += 1;
        }
        self.sums.steps += 1;
        self.sums.mean_height += zsum / n.max(1) as f64;
        self.sums.pressure_drop += self.gas.bottom_pressure();
        if self.step.is_multiple_of(kinetic_state::SAMPLE_EVERY_STEPS) {
            let sample =
                kinetic_state::sample(&self.gas.grid, &self.spheres, self.params.density_kg_m3);
            self.sums.kinetic.add(&sample);
        }
        if self.snapshot_every_steps > 0 && self.step.is_multiple_of(self.snapshot_every_steps) {
            let snapshot = self.snapshot();
            self.snapshots.push(snapshot);
        }
        if self.step.is_multiple_of(PROGRESS_EVERY)
            && let Some(hook) = self.on_progress.as_mut()
        {
            hook(&Progress {
                t_s: self.step as f64 * self.params.dt_s,
                steps: self.step,
                particles: n,
                collisions: self.spheres.collisions,
            });
        }
        Ok(())
    }

    /// Wall time per phase of the steps so far.
    pub fn phase_times(&self) -> PhaseTimes {
        let h = self.spheres.times;
        PhaseTimes {
            list_build_s: h.list_build_s,
            prediction_s: h.prediction_s,
            events_s: self.times.events_s + h.events_s,
            ..self.times
        }
    }

    /// Runs up to `t_s` without statistics.
    pub fn advance_to(&mut self, t_s: f64, aggregate: bool) -> Result<(), BedError> {
        self.advance_to_checked(t_s, aggregate, &mut never)
    }

    /// [`Bed::advance_to`], asking `check` after every flow step.
    pub fn advance_to_checked(
        &mut self,
        t_s: f64,
        aggregate: bool,
        check: StopCheck,
    ) -> Result<(), BedError> {
        let end = (t_s / self.params.dt_s).round() as u64;
        while self.step < end {
            self.flow_step(aggregate)?;
            self.apply_merges();
            self.ask(check)?;
        }
        Ok(())
    }

    fn ask(&self, check: StopCheck) -> Result<(), BedError> {
        let t_s = self.time_s();
        match check(t_s) {
            Some(reason) => Err(BedError::Stopped { t_s, reason }),
            None => Ok(()),
        }
    }

    fn apply_merges(&mut self) -> Vec<(f64, u32, u32)> {
        let t0 = self.time_s() - self.params.dt_s;
        let mut merges = Vec::new();
        for r in &self.log {
            if r.outcome == Outcome::Merged {
                let (a, b) = (r.class_a as usize, r.class_b as usize);
                self.counts[a] -= 1;
                self.counts[b] -= 1;
                if self.counts.len() <= a + b {
                    self.counts.resize(a + b + 1, 0);
                }
                self.counts[a + b] += 1;
                merges.push((
                    t0 + r.t_s,
                    r.class_a.min(r.class_b),
                    r.class_a.max(r.class_b),
                ));
            }
        }
        merges
    }

    /// Runs the window [now, t1) and returns its statistics.
    pub fn run_window(
        &mut self,
        window: u32,
        t1_s: f64,
        aggregate: bool,
    ) -> Result<StatsWindow, BedError> {
        self.run_window_checked(window, t1_s, aggregate, &mut never)
    }

    /// [`Bed::run_window`], asking `check` after every flow step; a stop
    /// loses the window's statistics so far.
    pub fn run_window_checked(
        &mut self,
        window: u32,
        t1_s: f64,
        aggregate: bool,
        check: StopCheck,
    ) -> Result<StatsWindow, BedError> {
        let started = Instant::now();
        let cpu0 = schemas::cpu_time::own_s();
        let t0_s = self.time_s();
        let counts_t0 = self.class_counts();
        let events0 = self.spheres.events;
        self.sums = WindowSums::default();
        let mut pairs: HashMap<(u32, u32), PairCount> = HashMap::new();
        let mut merges = Vec::new();
        let end = (t1_s / self.params.dt_s).round() as u64;
        while self.step < end {
            self.flow_step(aggregate)?;
            for r in &self.log {
                let (i, j) = (r.class_a.min(r.class_b), r.class_a.max(r.class_b));
                let pc = pairs.entry((i, j)).or_insert(PairCount {
                    i,
                    j,
                    collisions: 0,
                    aggregations: 0,
                    refusals: 0,
                });
                pc.collisions += 1;
                match r.outcome {
                    Outcome::Merged => pc.aggregations += 1,
                    Outcome::Refused => pc.refusals += 1,
                    Outcome::Rebound => {}
                }
            }
            for (t_s, i, j) in self.apply_merges() {
                merges.push(Merge { t_s, i, j });
            }
            self.ask(check)?;
        }
        let mut pairs: Vec<PairCount> = pairs.into_values().collect();
        pairs.sort_by_key(|p| (p.i, p.j));
        let steps = self.sums.steps.max(1) as f64;
        let mean_height = self.sums.mean_height / steps;
        Ok(StatsWindow {
            window,
            t0_s,
            t1_s: self.time_s(),
            counts_t0,
            merges,
            pairs,
            counts_t1: self.class_counts(),
            bed_volume_m3: self.params.size.x * self.params.size.y * mean_height,
            mean_bed_height_m: mean_height,
            pressure_drop_pa: self.sums.pressure_drop / steps,
            events: self.spheres.events - events0,
            wall_s: started.elapsed().as_secs_f64(),
            cpu_s: schemas::cpu_time::own_s() - cpu0,
        })
    }

    /// The bed's kinetic state averaged over the samples of the window run
    /// last (none before a window has taken one).
    pub fn window_kinetics(&self) -> Option<kinetic_state::KineticSample> {
        self.sums.kinetic.mean()
    }

    /// Weight of the particles and the gas over the cross-section, Pa:
    /// what the pressure drop of a fluidized bed must equal.
    pub fn weight_per_area_pa(&self) -> f64 {
        let s = &self.spheres;
        let solids_mass: f64 = (0..s.len())
            .filter(|&i| s.alive[i])
            .map(|i| s.mass[i])
            .sum();
        let solids_volume = solids_mass / self.params.density_kg_m3;
        let size = self.params.size;
        let gas_mass = self.params.gas.density_kg_m3 * (size.x * size.y * size.z - solids_volume);
        (solids_mass + gas_mass) * self.params.gravity_m_s2 / (size.x * size.y)
    }
}
