//! The `[bed]` and `[contact]` tables of a fluidized-bed scene
//! (`scene.model = "pseudo3d-bed"` or `"bed3d"`) [docs/model.md §2, §4].

use serde::{Deserialize, Serialize};

/// Inter-phase momentum transfer closure [docs/model.md §2.1].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DragChoice {
    /// Ergun below ε = 0.8, Wen & Yu above, each particle with its own diameter [T3.3–T3.4].
    ErgunWenYu,
    /// Beetstra, van der Hoef & Kuipers (2007) with the polydisperse correction [T3.5–T3.6].
    Beetstra,
}

/// A rectangular bed, particles in 3D between front and back walls
/// `depth_m` apart; the gas resolved in 2D (x width, z height: the
/// pseudo-3D bed) or in 3D (`cells_y` across the depth: the 3D bed).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BedSpec {
    pub width_m: f64,
    pub height_m: f64,
    pub depth_m: f64,
    /// Gas cells across the width.
    pub cells_x: u32,
    /// Gas cells across the depth: 1 for the pseudo-3D bed (the default),
    /// 2 or more for the 3D bed.
    #[serde(default = "one")]
    pub cells_y: u32,
    /// Gas cells up the height.
    pub cells_z: u32,
    /// Superficial gas velocity fed uniformly at the bottom, m/s.
    pub inflow_m_s: f64,
    /// Flow time step δt_flow, s (the study: 1e-4).
    #[serde(default = "flow_step")]
    pub flow_step_s: f64,
    #[serde(default = "ergun")]
    pub drag: DragChoice,
    #[serde(default = "air_viscosity")]
    pub gas_viscosity_pa_s: f64,
    #[serde(default = "air_density")]
    pub gas_density_kg_m3: f64,
    /// Gravity along −z, m/s² (0 for a scene without gravity).
    #[serde(default = "gravity")]
    pub gravity_m_s2: f64,
    /// Probability that a collision merges the pair (when there is room) [docs/model.md §2.5].
    #[serde(default)]
    pub aggregation_probability: f64,
    /// Particles are placed at random below this height, m (0: the height
    /// at which they fill 33 % of the volume, at most 90 % of the bed).
    #[serde(default)]
    pub fill_height_m: f64,
    /// Interval of the decimated particle snapshots on the bus, s (0: none).
    #[serde(default)]
    pub snapshot_every_s: f64,
    /// Collisions per particle in one flow step above which the run stops
    /// as an inelastic collapse.
    #[serde(default = "collapse")]
    pub max_collisions_per_particle_step: f64,
}

fn one() -> u32 {
    1
}
fn flow_step() -> f64 {
    1.0e-4
}
fn ergun() -> DragChoice {
    DragChoice::ErgunWenYu
}
fn air_viscosity() -> f64 {
    1.82e-5
}
fn air_density() -> f64 {
    1.21
}
fn gravity() -> f64 {
    9.81
}
fn study_beta0() -> f64 {
    0.1
}
fn collapse() -> f64 {
    1000.0
}

/// Which contact model moves the spheres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContactModel {
    /// Instantaneous binary collisions in time order [docs/model.md §2.3].
    #[default]
    HardSphere,
    /// Linear spring–dashpot with Coulomb friction, integrated in particle
    /// substeps of at most t_c/20; a collision is a contact onset.
    SoftSphere,
}

/// How a sphere meets a wall (`contact.wall`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WallContact {
    /// The particle–particle e, μ_f and β0 (and the collapse remedies).
    #[default]
    Particle,
    /// Specular and elastic: e = 1, no friction.
    Elastic,
}

/// The contact model: the hard-sphere three-parameter model [docs/model.md
/// §2.3], or a linear spring–dashpot (the parameter table's spring constant).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    #[serde(default)]
    pub model: ContactModel,
    /// Normal restitution e ∈ [0, 1].
    pub restitution: f64,
    /// Coulomb friction μ_f ≥ 0.
    pub friction: f64,
    /// Tangential restitution β0 ∈ [−1, 1] (hard spheres; default the
    /// study's 0.1; soft spheres have no β0).
    #[serde(default = "study_beta0")]
    pub tangential_restitution: f64,
    /// Below this normal impact speed a collision is elastic (e = 1), the
    /// remedy for inelastic collapse; m/s (0: off).
    #[serde(default)]
    pub elastic_below_m_s: f64,
    /// TC model (Luding & McNamara): a collision of a particle that
    /// collided less than this long ago is elastic, the other remedy for
    /// inelastic collapse; s (0: off).
    #[serde(default)]
    pub tc_s: f64,
    /// Freeze remedy: a particle that collides more than this many times
    /// in one flow step stops and is immovable for the rest of the step
    /// (jammed, enduring contacts); 0: off. Must be below
    /// `bed.max_collisions_per_particle_step` to act.
    #[serde(default)]
    pub freeze_after_collisions: u32,
    /// Particle–wall collisions: `particle` (the particle–particle
    /// parameters, as the study's §3.4.1 says) or `elastic` (specular
    /// reflection: normal velocity reversed, tangential velocity and spin
    /// kept, as its §3.1 describes the boundary). Hard spheres only.
    #[serde(default)]
    pub wall: WallContact,
    /// Soft spheres: the normal spring constant k, N/m (the study's
    /// parameter table: 5e5). The tangential spring is 2/7 k.
    #[serde(default)]
    pub spring_constant_n_per_m: f64,
    /// Soft spheres: the largest particle substep, s; at most t_c/20 of the
    /// lightest pair (0: t_c/25, the flow step divided evenly).
    #[serde(default)]
    pub particle_step_s: f64,
}

/// Damping ratio ζ of a linear spring–dashpot with restitution e:
/// e = exp(−π ζ / sqrt(1 − ζ²)).
pub fn damping_ratio(restitution: f64) -> f64 {
    if restitution <= 0.0 {
        return 1.0;
    }
    let l = restitution.ln();
    -l / (std::f64::consts::PI.powi(2) + l * l).sqrt()
}

/// Contact time of a linear spring k on a reduced mass m_ab, undamped:
/// t_c = π sqrt(m_ab / k), s (damping only lengthens it).
pub fn contact_time_s(spring_n_per_m: f64, reduced_mass_kg: f64) -> f64 {
    std::f64::consts::PI * (reduced_mass_kg / spring_n_per_m).sqrt()
}

impl BedSpec {
    /// Checks the table; the message names the key. `gas_3d` says whether
    /// the scene is the 3D bed.
    pub fn validate(
        &self,
        smallest_diameter_m: f64,
        largest_class: usize,
        gas_3d: bool,
    ) -> Result<(), String> {
        let positive = |key: &str, v: f64| crate::scene::positive(&format!("bed.{key}"), v);
        positive("width_m", self.width_m)?;
        positive("height_m", self.height_m)?;
        positive("depth_m", self.depth_m)?;
        positive("flow_step_s", self.flow_step_s)?;
        positive("gas_viscosity_pa_s", self.gas_viscosity_pa_s)?;
        positive("gas_density_kg_m3", self.gas_density_kg_m3)?;
        positive(
            "max_collisions_per_particle_step",
            self.max_collisions_per_particle_step,
        )?;
        for (key, v) in [
            ("inflow_m_s", self.inflow_m_s),
            ("gravity_m_s2", self.gravity_m_s2),
            ("fill_height_m", self.fill_height_m),
            ("snapshot_every_s", self.snapshot_every_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("`bed.{key}` = {v}: must be a finite number ≥ 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.aggregation_probability) {
            return Err(format!(
                "`bed.aggregation_probability` = {}: must be in [0, 1]",
                self.aggregation_probability
            ));
        }
        for (key, n) in [("cells_x", self.cells_x), ("cells_z", self.cells_z)] {
            if !(2..=4096).contains(&n) {
                return Err(format!("`bed.{key}` = {n}: must be in 2..=4096"));
            }
        }
        if gas_3d && !(2..=4096).contains(&self.cells_y) {
            return Err(format!(
                "`bed.cells_y` = {}: the 3D bed (`scene.model = \"bed3d\"`) resolves the gas across the depth; must be in 2..=4096",
                self.cells_y
            ));
        }
        if !gas_3d && self.cells_y != 1 {
            return Err(format!(
                "`bed.cells_y` = {}: the pseudo-3D bed has one gas cell across the depth; remove the key, or set `scene.model = \"bed3d\"` for gas in 3D",
                self.cells_y
            ));
        }
        let largest_d = smallest_diameter_m * (largest_class.max(1) as f64).cbrt();
        if self.depth_m < largest_d * 1.01 {
            return Err(format!(
                "`bed.depth_m` = {}: narrower than the largest particle ({largest_d:.3e} m); widen the bed or use fewer classes",
                self.depth_m
            ));
        }
        if self.fill_height_m > self.height_m {
            return Err(format!(
                "`bed.fill_height_m` = {}: above the bed height {}",
                self.fill_height_m, self.height_m
            ));
        }
        Ok(())
    }

    /// Height below which particles of total volume `solids_m3` are placed
    /// at t = 0, m.
    pub fn fill_height(&self, solids_m3: f64) -> f64 {
        if self.fill_height_m > 0.0 {
            self.fill_height_m
        } else {
            (solids_m3 / (0.33 * self.width_m * self.depth_m)).min(0.9 * self.height_m)
        }
    }
}

impl ContactSpec {
    /// The study's text: e = 0.97, μ_f = 0.3, β0 = 0.1.
    pub const STUDY_TEXT: ContactSpec = ContactSpec {
        restitution: 0.97,
        friction: 0.3,
        tangential_restitution: 0.1,
        elastic_below_m_s: 0.0,
        tc_s: 0.0,
        freeze_after_collisions: 0,
        model: ContactModel::HardSphere,
        spring_constant_n_per_m: 0.0,
        particle_step_s: 0.0,
        wall: WallContact::Particle,
    };

    /// Soft spheres: the contact time of the lightest pair (two particles
    /// of mass `lightest_kg`), s.
    pub fn shortest_contact_s(&self, lightest_kg: f64) -> f64 {
        contact_time_s(self.spring_constant_n_per_m, 0.5 * lightest_kg)
    }

    /// The substep soft spheres take within a flow step `flow_step_s`: the
    /// flow step divided into equal parts no longer than
    /// `particle_step_s` (or t_c/25 when that is 0).
    pub fn soft_substep_s(&self, flow_step_s: f64, lightest_kg: f64) -> f64 {
        let limit = if self.particle_step_s > 0.0 {
            self.particle_step_s
        } else {
            self.shortest_contact_s(lightest_kg) / 25.0
        };
        flow_step_s / (flow_step_s / limit).ceil()
    }

    /// Checks the table; `lightest_kg` is the mass of the lightest
    /// particle (the soft-sphere step must resolve its contacts).
    pub fn validate(&self, lightest_kg: f64) -> Result<(), String> {
        match self.model {
            ContactModel::HardSphere => {
                for (key, v) in [
                    ("spring_constant_n_per_m", self.spring_constant_n_per_m),
                    ("particle_step_s", self.particle_step_s),
                ] {
                    if v != 0.0 {
                        return Err(format!(
                            "`contact.{key}` = {v}: only read by soft spheres; set `contact.model = \"soft-sphere\"` or remove it"
                        ));
                    }
                }
            }
            ContactModel::SoftSphere => {
                if self.wall != WallContact::Particle {
                    return Err("`contact.wall` = \"elastic\": only hard spheres have it; soft spheres meet walls with the particle springs (remove the key)".into());
                }
                let k = self.spring_constant_n_per_m;
                if !(k.is_finite() && k > 0.0) {
                    return Err(format!(
                        "`contact.spring_constant_n_per_m` = {k}: soft spheres need a finite spring constant > 0 (the study's table: 5e5)"
                    ));
                }
                let dt = self.particle_step_s;
                if !(dt.is_finite() && dt >= 0.0) {
                    return Err(format!(
                        "`contact.particle_step_s` = {dt}: must be a finite number ≥ 0 (0: t_c/25)"
                    ));
                }
                let tc = self.shortest_contact_s(lightest_kg);
                if dt > tc / 20.0 {
                    return Err(format!(
                        "`contact.particle_step_s` = {dt:e}: longer than t_c/20 = {:.3e} s (t_c = π sqrt(m_ab/k) = {tc:.3e} s for two of the lightest particles); lower it, or set 0 for t_c/25",
                        tc / 20.0
                    ));
                }
                for (key, v) in [
                    ("elastic_below_m_s", self.elastic_below_m_s),
                    ("tc_s", self.tc_s),
                ] {
                    if v != 0.0 {
                        return Err(format!(
                            "`contact.{key}` = {v}: a hard-sphere remedy for inelastic collapse, not read by soft spheres; remove it"
                        ));
                    }
                }
                if self.freeze_after_collisions != 0 {
                    return Err(format!(
                        "`contact.freeze_after_collisions` = {}: a hard-sphere remedy, not read by soft spheres; remove it",
                        self.freeze_after_collisions
                    ));
                }
            }
        }
        if !(0.0..=1.0).contains(&self.restitution) {
            return Err(format!(
                "`contact.restitution` = {}: must be in [0, 1]",
                self.restitution
            ));
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(format!(
                "`contact.friction` = {}: must be a finite number ≥ 0",
                self.friction
            ));
        }
        if !(-1.0..=1.0).contains(&self.tangential_restitution) {
            return Err(format!(
                "`contact.tangential_restitution` = {}: must be in [-1, 1]",
                self.tangential_restitution
            ));
        }
        if !(self.elastic_below_m_s.is_finite() && self.elastic_below_m_s >= 0.0) {
            return Err(format!(
                "`contact.elastic_below_m_s` = {}: must be a finite number ≥ 0",
                self.elastic_below_m_s
            ));
        }
        if !(self.tc_s.is_finite() && self.tc_s >= 0.0) {
            return Err(format!(
                "`contact.tc_s` = {}: must be a finite number ≥ 0",
                self.tc_s
            ));
        }
        Ok(())
    }
}
