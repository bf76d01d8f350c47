//! Gas–particle drag: the inter-phase momentum transfer coefficient β
//! [docs/model.md §2.1, T3.3–T3.6].
//!
//! The drag force on a particle α of volume V_α is V_α β/(1−ε) (u − v_α)
//! [T3.1]. Both closures are written here as the force per unit slip
//! velocity, `V_α β/(1−ε)`, in kg/s, so that the (1−ε) of Wen & Yu cancels
//! and a lone particle (ε → 1) keeps a finite drag.

use schemas::scene::DragChoice;

/// Gas properties the closures need.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct GasProps {
    pub viscosity_pa_s: f64,
    pub density_kg_m3: f64,
}

/// The particle Reynolds number Re = ε ρ_g |u − v| d / μ.
pub fn reynolds(g: &GasProps, eps: f64, slip_m_s: f64, d_m: f64) -> f64 {
    eps * g.density_kg_m3 * slip_m_s * d_m / g.viscosity_pa_s
}

/// Ergun (ε < 0.8) or Wen & Yu (ε ≥ 0.8) [T3.3, T3.4], β in kg/(m³ s).
///
/// Ergun's inertial term is 1.75 (1−ε) ρ_g |u − v|/d (Ergun 1952 in the
/// form of Gidaspow 1994 and Kuipers et al. 1992), i.e. 1.75 (1−ε) Re/ε
/// with the study's Re = ε ρ_g |u − v| d/μ. The study writes 1.75 (1−ε) Re:
/// with its ε in Re that term is ε times Ergun's, and the packed bed's
/// pressure drop ΔP/L = β u/ε loses Ergun's ε³ in its inertial part
/// (at ε = 0.43, U = 0.66 m/s: 27 % below Ergun's equation, and the
/// minimum fluidization velocity 27 % above it). The code keeps Ergun's
/// equation; `tests/umf.rs` checks it on a bed.
pub fn beta_ergun_wen_yu(g: &GasProps, eps: f64, slip_m_s: f64, d_m: f64) -> f64 {
    let mu = g.viscosity_pa_s;
    let re = reynolds(g, eps, slip_m_s, d_m);
    if eps < 0.8 {
        mu / (d_m * d_m) * (150.0 * (1.0 - eps) * (1.0 - eps) / eps + 1.75 * (1.0 - eps) * re / eps)
    } else {
        mu / (d_m * d_m) * 0.75 * drag_coefficient(re) * re * (1.0 - eps) * eps.powf(-2.65)
    }
}

/// Single-sphere drag coefficient of Schiller & Naumann, C_d Re (finite at Re = 0).
fn drag_coefficient(re: f64) -> f64 {
    if re < 1000.0 {
        if re <= 0.0 {
            return 0.0; // multiplied by Re = 0
        }
        24.0 / re * (1.0 + 0.15 * re.powf(0.687))
    } else {
        0.44
    }
}

/// Beetstra's monodisperse drag F(ε, Re), normalised by Stokes drag [T3.6].
pub fn beetstra_f(eps: f64, re: f64) -> f64 {
    let phi = 1.0 - eps;
    let low = 10.0 * phi / (eps * eps) + eps * eps * (1.0 + 1.5 * phi.sqrt());
    if re <= 0.0 {
        return low;
    }
    low + 0.413 * re / (24.0 * eps * eps) * (1.0 / eps + 3.0 * eps * phi + 8.4 * re.powf(-0.343))
        / (1.0 + 10f64.powf(3.0 * phi) * re.powf(-0.5 - 2.0 * phi))
}

/// Beetstra's polydisperse factor F_i/F for y_i = d_i/⟨d⟩ [T3.5]. Note that
/// it is 1 + 0.064 ε (not 1) for a monodisperse bed, as the study prints it.
pub fn beetstra_poly_factor(eps: f64, y: f64) -> f64 {
    eps * y + (1.0 - eps) * y * y + 0.064 * eps * y * y * y
}

/// Force per unit slip velocity on one particle, V β/(1−ε) in kg/s.
///
/// `mean_d_m` is the local mixture diameter ⟨d⟩ (1/⟨d⟩ = Σ ξ_i/d_i, mass
/// fractions), used by Beetstra only. With β = 18 μ ε (1−ε) F/d², Beetstra's
/// force on a particle is 3π μ d_i ε F_i [T3.5–T3.6]; at low Re and ε < 0.8
/// this is Carman–Kozeny's 180 (1−ε)²/ε against Ergun's 150.
pub fn drag_per_slip(
    choice: DragChoice,
    g: &GasProps,
    eps: f64,
    slip_m_s: f64,
    d_m: f64,
    mean_d_m: f64,
) -> f64 {
    let volume = std::f64::consts::PI / 6.0 * d_m * d_m * d_m;
    match choice {
        DragChoice::ErgunWenYu => {
            let mu = g.viscosity_pa_s;
            let re = reynolds(g, eps, slip_m_s, d_m);
            let per_solid = if eps < 0.8 {
                mu / (d_m * d_m) * (150.0 * (1.0 - eps) / eps + 1.75 * re / eps)
            } else {
                mu / (d_m * d_m) * 0.75 * drag_coefficient(re) * re * eps.powf(-2.65)
            };
            volume * per_solid
        }
        DragChoice::Beetstra => {
            let re = reynolds(g, eps, slip_m_s, mean_d_m);
            let f = beetstra_f(eps, re) * beetstra_poly_factor(eps, d_m / mean_d_m);
            3.0 * std::f64::consts::PI * g.viscosity_pa_s * d_m * eps * f
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const AIR: GasProps = GasProps {
        viscosity_pa_s: 1.82e-5,
        density_kg_m3: 1.21,
    };

    #[test]
    fn the_per_slip_form_is_v_beta_over_one_minus_eps() {
        let (d, slip) = (1.0e-3, 0.7);
        let v = std::f64::consts::PI / 6.0 * d * d * d;
        for eps in [0.4, 0.6, 0.85, 0.95] {
            let beta = beta_ergun_wen_yu(&AIR, eps, slip, d);
            let f = drag_per_slip(DragChoice::ErgunWenYu, &AIR, eps, slip, d, d);
            assert!((f - v * beta / (1.0 - eps)).abs() < 1e-12 * f, "ε = {eps}");
        }
    }

    /// A lone sphere at low Re feels Stokes drag 3πμd(u − v) (Wen–Yu at ε → 1
    /// with C_d → 24/Re; Beetstra's F → 1 + 0.064).
    #[test]
    fn a_lone_sphere_at_low_reynolds_feels_stokes_drag() {
        let d = 1.0e-4;
        let stokes = 3.0 * std::f64::consts::PI * AIR.viscosity_pa_s * d;
        let f = drag_per_slip(DragChoice::ErgunWenYu, &AIR, 1.0, 1e-6, d, d);
        assert!((f / stokes - 1.0).abs() < 1e-3, "{}", f / stokes);
        let b = drag_per_slip(DragChoice::Beetstra, &AIR, 1.0, 1e-6, d, d);
        assert!((b / stokes - 1.064).abs() < 1e-3, "{}", b / stokes);
    }

    /// Beetstra's F(ε, Re) [T3.6] at its limits and against the single
    /// sphere: F → 1 (Stokes) as φ = 1 − ε → 0 and Re → 0; at Re → 0 the
    /// viscous part 10φ/ε² + ε²(1 + 1.5√φ) alone; F/Re → 0.413/(24ε²)
    /// (1/ε + 3εφ) as Re → ∞; at φ = 0 within 7 % of Schiller–Naumann's
    /// 1 + 0.15 Re^0.687 for Re ≤ 10 and within 16 % up to Re = 100 (the
    /// correlations' own difference there, computed from both); and it
    /// rises with Re and with φ.
    #[test]
    fn beetstra_has_its_limits_and_follows_the_single_sphere() {
        assert!((beetstra_f(1.0, 1e-12) - 1.0).abs() < 1e-9);
        for phi in [0.05f64, 0.2, 0.4, 0.6] {
            let eps = 1.0 - phi;
            let viscous = 10.0 * phi / (eps * eps) + eps * eps * (1.0 + 1.5 * phi.sqrt());
            assert!(
                (beetstra_f(eps, 1e-12) / viscous - 1.0).abs() < 1e-6,
                "φ = {phi}"
            );
            let re = 1e9;
            let inertial = 0.413 / (24.0 * eps * eps) * (1.0 / eps + 3.0 * eps * phi);
            assert!(
                (beetstra_f(eps, re) / re / inertial - 1.0).abs() < 1e-2,
                "φ = {phi}: F/Re {} vs {inertial}",
                beetstra_f(eps, re) / re
            );
            let mut last = 0.0;
            for re in [0.1, 1.0, 10.0, 100.0, 1000.0] {
                let f = beetstra_f(eps, re);
                assert!(
                    f > last && f > beetstra_f(eps + 0.05, re),
                    "φ = {phi}, Re = {re}"
                );
                last = f;
            }
        }
        for (re, within) in [
            (0.1, 0.07),
            (1.0, 0.07),
            (10.0, 0.07),
            (50.0, 0.16),
            (100.0, 0.16),
        ] {
            let sn = 1.0 + 0.15 * f64::powf(re, 0.687);
            let r = beetstra_f(1.0, re) / sn;
            assert!((r - 1.0).abs() < within, "Re = {re}: {r}");
        }
    }

    /// In a packed bed at low Re Beetstra (Carman–Kozeny, 180) and Ergun
    /// (150) differ by their constants: 180/150 = 1.2, to within the
    /// ε²(1 + 1.5√(1−ε)) and 0.064 ε terms (≈ 8 % at ε = 0.4).
    #[test]
    fn beetstra_and_ergun_agree_on_a_packed_bed_at_low_reynolds() {
        let (d, eps) = (1.0e-3, 0.4);
        let e = drag_per_slip(DragChoice::ErgunWenYu, &AIR, eps, 1e-7, d, d);
        let b = drag_per_slip(DragChoice::Beetstra, &AIR, eps, 1e-7, d, d);
        let ratio = b / e;
        assert!((1.2..1.35).contains(&ratio), "{ratio}");
    }

    /// A uniform packed bed: the gas's balance ε ΔP/L = β u with u = U/ε
    /// gives Ergun's equation, both terms over ε³.
    #[test]
    fn ergun_beta_gives_ergun_s_packed_bed_pressure_drop() {
        let d = 1.0e-3;
        for (eps, big_u) in [(0.4, 0.3), (0.43, 0.66), (0.6, 1.5)] {
            let u = big_u / eps;
            let beta = beta_ergun_wen_yu(&AIR, eps, u, d);
            let dp_per_l = beta * u / eps;
            let ergun = 150.0 * AIR.viscosity_pa_s * big_u * (1.0 - eps).powi(2)
                / (eps.powi(3) * d * d)
                + 1.75 * AIR.density_kg_m3 * big_u * big_u * (1.0 - eps) / (eps.powi(3) * d);
            assert!(
                (dp_per_l / ergun - 1.0).abs() < 1e-12,
                "ε = {eps}: {dp_per_l} vs {ergun}"
            );
        }
    }

    /// A lone sphere (ε = 1) under Wen & Yu feels Schiller & Naumann's
    /// drag, 3π μ d (1 + 0.15 Re^0.687) per unit slip below Re = 1000 and
    /// ½ ρ_g 0.44 (π d²/4) |u − v| above; in dilute flow (ε ≥ 0.8) the
    /// same at the slip ε |u − v| (in Re and the dynamic pressure), times
    /// ε^(−2.65).
    #[test]
    fn wen_yu_in_dilute_flow_is_the_lone_sphere_s_drag_hindered() {
        let d = 1e-3;
        let lone = |re: f64, slip: f64| {
            if re < 1000.0 {
                3.0 * std::f64::consts::PI * AIR.viscosity_pa_s * d * (1.0 + 0.15 * re.powf(0.687))
            } else {
                0.5 * AIR.density_kg_m3 * 0.44 * std::f64::consts::PI / 4.0 * d * d * slip
            }
        };
        for slip in [0.01, 2.0, 30.0] {
            for eps in [0.8, 0.9, 0.99, 1.0] {
                let re = reynolds(&AIR, eps, slip, d);
                let f = drag_per_slip(DragChoice::ErgunWenYu, &AIR, eps, slip, d, d);
                // Re, and the Newton range's dynamic pressure, at ε |u − v|
                let expected = lone(re, eps * slip) * eps.powf(-2.65);
                assert!(
                    (f / expected - 1.0).abs() < 1e-12,
                    "ε = {eps}, slip {slip} m/s (Re {re:.3}): {f} against {expected}"
                );
            }
        }
        // the three slips cover the Stokes end, the middle and the Newton range
        assert!(reynolds(&AIR, 1.0, 0.01, d) < 1.0 && reynolds(&AIR, 1.0, 30.0, d) > 1000.0);
    }
}
