//! `micro-dpm theory`: the shear box and the granular gas against exact
//! collision rates, at sizes beyond the tests'.

use std::time::Instant;

use anyhow::{Result, bail};
use clap::Subcommand;
use micro_dpm::theory::theory_checks::{
    KINETIC_MODEL_TOLERANCE, PairCheck, SHEAR_MODEL_TOLERANCE, granular_gas, shear_box_telling,
};

#[derive(Subcommand)]
pub enum Check {
    /// Tracers on a linear shear u_x = Γ z against (4/3) Γ (R_i + R_j)³ n_i n_j.
    Shear {
        /// Tracers of each of classes 1 and 2 in the 2 cm box.
        #[arg(long, default_value_t = 2500)]
        per_class: usize,
        /// Shear rate Γ, 1/s.
        #[arg(long, default_value_t = 50.0)]
        shear_rate: f64,
        /// Count collisions up to this simulated time, s (`--time` is an
        /// older name).
        #[arg(long, alias = "time", default_value_t = 1.0)]
        end: f64,
        /// Seed of the starting positions and velocities.
        #[arg(long, default_value_t = 5)]
        seed: u64,
        /// One JSON object per pair instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Elastic hard spheres in a periodic box against kinetic theory with
    /// the Enskog contact value.
    Kinetic {
        /// Solids fractions, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "0.05,0.15,0.3")]
        phi: Vec<f64>,
        /// Lattice sites a side at the start (particles = side³).
        #[arg(long, default_value_t = 12)]
        side: usize,
        /// Collisions to count at each fraction.
        #[arg(long, default_value_t = 300_000)]
        collisions: u64,
        /// Seed of the starting velocities.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// One JSON object per pair instead of the table.
        #[arg(long)]
        json: bool,
    },
}

/// Prints the checks; returns those that fail their tolerance.
fn print(label: &str, checks: &[PairCheck], model: f64, wall_s: f64, json: bool) -> Vec<String> {
    let mut failed = Vec::new();
    for c in checks {
        let pass = c.passes(model);
        if !pass {
            failed.push(format!(
                "{label} ({},{}): {:+.2} %, beyond its tolerance ±{:.2} %",
                c.i,
                c.j,
                100.0 * c.relative_error(),
                100.0 * c.tolerance(model)
            ));
        }
        if json {
            println!(
                "{{\"case\": \"{label}\", \"i\": {}, \"j\": {}, \"collisions\": {}, \"measured_per_s\": {:.6e}, \"theory_per_s\": {:.6e}, \"relative_error\": {:.5}, \"poisson_sigma\": {:.5}, \"tolerance\": {:.5}, \"pass\": {pass}, \"wall_s\": {wall_s:.2}}}",
                c.i,
                c.j,
                c.collisions,
                c.measured_per_s,
                c.theory_per_s,
                c.relative_error(),
                c.poisson_sigma(),
                c.tolerance(model)
            );
        } else {
            println!(
                "{label:<14} ({},{})  {:>10} collisions  {:>12.1}/s  theory {:>12.1}/s  {:+6.2} % (±{:.2} % Poisson; tolerance ±{:.2} %: {})",
                c.i,
                c.j,
                c.collisions,
                c.measured_per_s,
                c.theory_per_s,
                100.0 * c.relative_error(),
                100.0 * c.poisson_sigma(),
                100.0 * c.tolerance(model),
                if pass { "pass" } else { "FAIL" }
            );
        }
    }
    if !json {
        println!("{label:<14} {wall_s:.1} s wall");
    }
    failed
}

/// The verdict line; an error (non-zero exit) when a pair failed.
fn verdict(pairs: usize, failed: &[String], model: f64, json: bool) -> Result<()> {
    if failed.is_empty() {
        if !json {
            println!(
                "theory: all {pairs} class pairs within their tolerance ({:.0} % for the theory itself plus 3 Poisson σ): pass",
                100.0 * model
            );
        }
        Ok(())
    } else {
        bail!(
            "{} of {pairs} class pairs off the theory: {}",
            failed.len(),
            failed.join("; ")
        )
    }
}

pub fn theory(check: Check) -> Result<()> {
    match check {
        Check::Shear {
            per_class,
            shear_rate,
            end: time,
            seed,
            json,
        } => {
            if per_class < 2
                || !(shear_rate > 0.0 && shear_rate.is_finite())
                || !(time > 0.0 && time.is_finite())
            {
                bail!("--per-class must be ≥ 2, --shear-rate and --end finite and > 0");
            }
            if !json {
                eprintln!(
                    "shear: {per_class} tracers of each class at Γ = {shear_rate} 1/s, counting to t = {time} s ..."
                );
            }
            let started = Instant::now();
            // a long count (--per-class 10000: minutes) shows how far it is
            let bar = indicatif::ProgressBar::with_draw_target(
                Some((time * 1000.0).round() as u64),
                if json {
                    indicatif::ProgressDrawTarget::hidden()
                } else {
                    indicatif::ProgressDrawTarget::stderr_with_hz(4)
                },
            );
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{bar:20} sim {pos}/{len} ms, {elapsed_precise} elapsed, ~{eta_precise} left",
            ) {
                bar.set_style(style);
            }
            let checks = shear_box_telling(per_class, shear_rate, time, seed, &mut |t| {
                bar.set_position((t * 1000.0) as u64)
            });
            bar.finish_and_clear();
            let model = SHEAR_MODEL_TOLERANCE;
            let failed = print(
                "shear",
                &checks,
                model,
                started.elapsed().as_secs_f64(),
                json,
            );
            verdict(checks.len(), &failed, model, json)?;
        }
        Check::Kinetic {
            phi,
            side,
            collisions,
            seed,
            json,
        } => {
            let model = KINETIC_MODEL_TOLERANCE;
            let (mut pairs, mut failed) = (0, Vec::new());
            for f in phi {
                if !json {
                    eprintln!(
                        "kinetic φ={f}: {} spheres, ~20 collisions each to equilibrate, then {collisions} counted ...",
                        side.pow(3)
                    );
                }
                let started = Instant::now();
                let (checks, run) = granular_gas(f, side, seed, collisions)
                    .map_err(|e| anyhow::anyhow!("--phi/--side: {e}"))?;
                let label = format!("kinetic φ={f}");
                pairs += checks.len();
                failed.extend(print(
                    &label,
                    &checks,
                    model,
                    started.elapsed().as_secs_f64(),
                    json,
                ));
                if !json {
                    println!(
                        "{label:<14} {} particles, {:.3} s simulated, energy drift {:.1e}, smallest gap {:.1e} d",
                        run.particles, run.simulated_s, run.energy_drift, run.smallest_gap_over_d
                    );
                }
            }
            verdict(pairs, &failed, model, json)?;
        }
    }
    Ok(())
}
