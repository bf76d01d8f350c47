//! Kinetic theory of a hard-sphere mixture in equilibrium: what the
//! granular-gas scene is checked against.
//!
//! The collision rate per unit volume between species i and j is
//! Z_ij = χ_ij π σ_ij² sqrt(8kT/(π m_ij)) n_i n_j (half that for i = j),
//! σ_ij = (d_i + d_j)/2, m_ij the reduced mass, kT the (granular)
//! temperature, and χ_ij the Enskog contact value of the pair correlation.
//! For a mixture χ_ij is the Boublík–Grundke–Henderson–Lee–Levesque form of
//! Carnahan–Starling, with ξ_k = (π/6) Σ_l n_l d_l^k and
//! d_ij = d_i d_j / (d_i + d_j):
//!
//! ```text
//! χ_ij = 1/(1 − ξ3) + 3 d_ij ξ2/(1 − ξ3)² + 2 d_ij² ξ2²/(1 − ξ3)³
//! ```
//!
//! which for one species is Carnahan–Starling's (1 − φ/2)/(1 − φ)³.

/// One species: diameter (m), number density (1/m³), mass (kg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Species {
    pub diameter_m: f64,
    pub number_density: f64,
    pub mass_kg: f64,
}

/// Enskog contact value χ_ij of the mixture.
pub fn contact_value(mix: &[Species], i: usize, j: usize) -> f64 {
    let xi = |k: i32| {
        std::f64::consts::PI / 6.0
            * mix
                .iter()
                .map(|s| s.number_density * s.diameter_m.powi(k))
                .sum::<f64>()
    };
    let (x2, x3) = (xi(2), xi(3));
    let (di, dj) = (mix[i].diameter_m, mix[j].diameter_m);
    let dij = di * dj / (di + dj);
    1.0 / (1.0 - x3)
        + 3.0 * dij * x2 / (1.0 - x3).powi(2)
        + 2.0 * dij * dij * x2 * x2 / (1.0 - x3).powi(3)
}

/// Collisions per second between species i and j in a volume `volume_m3`
/// with `pairs` distinct pairs (N_i N_j, or N_i (N_i − 1)/2 for i = j).
pub fn collision_rate(
    mix: &[Species],
    i: usize,
    j: usize,
    kt_j: f64,
    pairs: f64,
    volume_m3: f64,
) -> f64 {
    let sigma = 0.5 * (mix[i].diameter_m + mix[j].diameter_m);
    let m_ij = 1.0 / (1.0 / mix[i].mass_kg + 1.0 / mix[j].mass_kg);
    let speed = (8.0 * kt_j / (std::f64::consts::PI * m_ij)).sqrt();
    contact_value(mix, i, j) * std::f64::consts::PI * sigma * sigma * speed * pairs / volume_m3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_species_gives_carnahan_starling() {
        let d = 1e-3;
        for phi in [0.05, 0.2, 0.4] {
            let n = phi / (std::f64::consts::PI / 6.0 * d * d * d);
            let mix = [Species {
                diameter_m: d,
                number_density: n,
                mass_kg: 1.0,
            }];
            let cs = (1.0 - phi / 2.0) / (1.0 - phi).powi(3);
            assert!((contact_value(&mix, 0, 0) - cs).abs() < 1e-12 * cs);
        }
    }
}
