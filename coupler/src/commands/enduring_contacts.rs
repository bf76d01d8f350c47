//! Enduring contacts: a bed region so dense that hard spheres touch again
//! and again within a flow step (the TC model and freezing keep it from an
//! inelastic collapse). Its collision count is that chatter, not binary
//! collisions, and an η fitted to it is not a shear collision rate. A
//! fluidized bed counts ~0.1 collisions per particle per flow step (800 a
//! second at δt = 1e-4 s); above [`ENDURING_CONTACTS`] the table, the live
//! run and the report say so and name the fix.

use schemas::messages::StatsWindow;

/// Collisions per particle per flow step above which a bed's contacts are
/// enduring, not binary.
pub const ENDURING_CONTACTS: f64 = 1.0;

/// Pair collisions per particle per flow step `dt_s` over `windows` (each
/// window's particles counted at its start).
pub fn per_particle_step(windows: &[StatsWindow], dt_s: f64) -> Option<f64> {
    let (mut collisions, mut particle_steps) = (0u64, 0.0f64);
    for w in windows {
        collisions += w.pairs.iter().map(|p| p.collisions).sum::<u64>();
        let particles: u64 = w.counts_t0.iter().map(|c| c.count).sum();
        particle_steps += particles as f64 * (w.t1_s - w.t0_s) / dt_s;
    }
    (particle_steps > 0.0).then(|| collisions as f64 / particle_steps)
}

/// What to tell the user of a bed at `rate` collisions per particle per
/// flow step, if it is above [`ENDURING_CONTACTS`] (the one place the
/// threshold is applied).
pub fn warning_if(rate: f64) -> Option<String> {
    (rate > ENDURING_CONTACTS).then(|| format!(
        "{rate:.2} collisions per particle per flow step, the mark of enduring contacts (a packed or slugging region) rather than binary collisions: η counts that chatter, not a shear collision rate. Hard spheres fail there: run the scene with soft spheres (`contact.model = \"soft-sphere\"`)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::messages::{ClassCount, PairCount};

    fn window(t0: f64, t1: f64, particles: u64, collisions: u64) -> StatsWindow {
        let counts = vec![ClassCount {
            class: 1,
            count: particles,
        }];
        StatsWindow {
            window: 0,
            t0_s: t0,
            t1_s: t1,
            counts_t0: counts.clone(),
            merges: Vec::new(),
            pairs: vec![PairCount {
                i: 1,
                j: 1,
                collisions,
                aggregations: 0,
                refusals: 0,
            }],
            counts_t1: counts,
            bed_volume_m3: 1e-3,
            mean_bed_height_m: 0.1,
            pressure_drop_pa: 0.0,
            events: 0,
            wall_s: 0.0,
            cpu_s: 0.0,
        }
    }

    #[test]
    fn the_rate_is_collisions_over_particle_steps() {
        // 1 s at 1e-4 s: 1e4 steps of 1000 particles, 2e7 collisions → 2
        let w = [
            window(3.0, 4.0, 1000, 5_000_000),
            window(4.0, 5.0, 1000, 15_000_000),
        ];
        let rate = per_particle_step(&w, 1e-4).unwrap();
        assert!((rate - 1.0).abs() < 1e-12, "{rate}");
        assert!(per_particle_step(&w[..1], 1e-4).unwrap() < ENDURING_CONTACTS);
        assert!(per_particle_step(&w[1..], 1e-4).unwrap() > ENDURING_CONTACTS);
        assert!(per_particle_step(&[], 1e-4).is_none());
        let text = warning_if(1.53).expect("above the threshold");
        assert!(text.starts_with("1.53 collisions per particle per flow step"));
        assert_eq!(warning_if(ENDURING_CONTACTS), None);
        assert_eq!(warning_if(0.16), None);
    }
}
