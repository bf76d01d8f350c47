//! The well-mixed scene: an exact sample of the Marcus–Lushnikov process
//! [docs/model.md §1, the well-mixed scene] with the shear kernel, or
//! with the power kernel η V0 (a^⅓ + b^⅓)^p of a power p from 0 to 3.
//!
//! N particles of volumes k·V0 in a box of volume V. Each unordered pair of
//! particles collides at rate η V0 (a^⅓ + b^⅓)³ / V (a, b their classes)
//! [T2.11, T4.4] (the power p in the 3's place: since a^⅓ + b^⅓ ≥ 2, the
//! rate only falls as p does, and the majorant below still bounds it); a collision merges the pair with probability p once
//! aggregation has started [docs/model.md §2.5] (a well-mixed box always has room,
//! so there are no refusals).
//!
//! Sampling is exact by thinning (Gillespie with a majorant): since
//! (a^⅓ + b^⅓)³ ≤ 4 (a + b), the sum kernel 4ηV0(a + b)/V bounds every pair
//! rate, and its total over all pairs is 4ηV0 (N − 1) M / V with M = Σ k the
//! total volume in units of V0. A candidate pair is drawn by picking one
//! particle in proportion to its volume and the other uniformly among the
//! rest (that gives each pair probability ∝ a + b), and accepted with
//! probability (a^⅓ + b^⅓)³ / (4 (a + b)) ≥ 1/4. Each candidate costs
//! O(log M) through two Fenwick trees.

pub mod fenwick;

use std::collections::HashMap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use schemas::messages::{ClassCount, Merge, PairCount, StatsWindow};

use crate::well_mixed::fenwick::Fenwick;

/// Events between two asks of a run's stop check (~1 ms of sampling).
pub const CHECK_EVERY: u64 = 1 << 14;

/// Parameters of a well-mixed run.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
pub struct WellMixedParams {
    pub v0_m3: f64,
    pub volume_m3: f64,
    pub eta_per_s: f64,
    pub success_probability: f64,
    /// Initial counts, class 1 first.
    pub initial_counts: Vec<u64>,
    pub seed: u64,
    /// The collision kernel's power b: pairs collide at η V0 (a^⅓ + b^⅓)^b
    /// / V; 3 is the shear kernel (and what a checkpoint of format 6,
    /// written before the field, ran).
    #[serde(deserialize_with = "power_since_7")]
    pub collision_power: f64,
}

fn power_since_7<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    schemas::checkpoint::added_in(7, d, || schemas::messages::SHEAR_POWER)
}

/// The state of the process.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct WellMixed {
    params: WellMixedParams,
    rng: Pcg64,
    t_s: f64,
    /// Time of the next candidate event, drawn but not yet reached.
    next_event_s: f64,
    counts: Vec<u64>,
    by_count: Fenwick,
    by_volume: Fenwick,
    particles: u64,
    /// Σ k N_k: total volume in units of V0 (kept by aggregation).
    volume_units: u64,
    cbrt: Vec<f64>,
}

impl WellMixed {
    pub fn new(params: WellMixedParams) -> Self {
        let volume_units: u64 = params
            .initial_counts
            .iter()
            .enumerate()
            .map(|(i, &n)| (i as u64 + 1) * n)
            .sum();
        let max_class = volume_units as usize;
        let mut counts = vec![0; max_class + 1];
        let mut by_count = Fenwick::new(max_class);
        let mut by_volume = Fenwick::new(max_class);
        for (i, &n) in params.initial_counts.iter().enumerate() {
            let k = i + 1;
            counts[k] = n;
            by_count.add(k, n as i64);
            by_volume.add(k, (k as u64 * n) as i64);
        }
        let cbrt = (0..=max_class).map(|k| (k as f64).cbrt()).collect();
        let particles = params.initial_counts.iter().sum();
        let mut s = WellMixed {
            rng: Pcg64::seed_from_u64(params.seed),
            params,
            t_s: 0.0,
            next_event_s: 0.0,
            counts,
            by_count,
            by_volume,
            particles,
            volume_units,
            cbrt,
        };
        s.next_event_s = s.draw_next_event(0.0);
        s
    }

    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Class numbers now, classes with count > 0.
    pub fn class_counts(&self) -> Vec<ClassCount> {
        crate::class_counts(&self.counts)
    }

    /// Volume of the well-mixed box, m³.
    pub fn volume_m3(&self) -> f64 {
        self.params.volume_m3
    }

    pub fn particles(&self) -> u64 {
        self.particles
    }

    /// Majorant rate 4ηV0 (N − 1) M / V, 1/s.
    fn majorant_rate(&self) -> f64 {
        let p = &self.params;
        4.0 * p.eta_per_s
            * p.v0_m3
            * (self.particles.saturating_sub(1) as f64)
            * self.volume_units as f64
            / p.volume_m3
    }

    fn draw_next_event(&mut self, from_s: f64) -> f64 {
        let rate = self.majorant_rate();
        if rate <= 0.0 {
            return f64::INFINITY;
        }
        let u: f64 = self.rng.random();
        from_s - (1.0 - u).ln() / rate
    }

    fn set_count(&mut self, k: usize, delta: i64) {
        self.counts[k] = self.counts[k].wrapping_add_signed(delta);
        self.by_count.add(k, delta);
        self.by_volume.add(k, delta * k as i64);
    }

    /// Runs the process over [t0, t1) (t0 must be the current time) and
    /// returns the window's statistics. Collisions merge only if `aggregate`.
    pub fn run_window(&mut self, window: u32, t1_s: f64, aggregate: bool) -> StatsWindow {
        match self.run_window_checked(window, t1_s, aggregate, &mut |_| None) {
            Ok(w) => w,
            Err((_, never)) => unreachable!("{never}"),
        }
    }

    /// [`WellMixed::run_window`], asking `check` every [`CHECK_EVERY`]
    /// events; a stop returns (the sim time, the reason) and loses the
    /// window's statistics so far.
    pub fn run_window_checked(
        &mut self,
        window: u32,
        t1_s: f64,
        aggregate: bool,
        check: &mut dyn FnMut(f64) -> Option<String>,
    ) -> Result<StatsWindow, (f64, String)> {
        let started = Instant::now();
        let cpu0 = schemas::cpu_time::own_s();
        let t0_s = self.t_s;
        let counts_t0 = self.class_counts();
        let mut pairs: HashMap<(u32, u32), PairCount> = HashMap::new();
        let mut merges = Vec::new();
        let mut events = 0u64;
        while self.next_event_s < t1_s {
            let t = self.next_event_s;
            events += 1;
            if events.is_multiple_of(CHECK_EVERY)
                && let Some(reason) = check(t)
            {
                return Err((t, reason));
            }
            let a = self
                .by_volume
                .find(self.rng.random_range(0..self.volume_units));
            // the partner: uniform among the other N − 1 particles
            self.by_count.add(a, -1);
            let b = self
                .by_count
                .find(self.rng.random_range(0..self.particles - 1));
            self.by_count.add(a, 1);
            let s = self.cbrt[a] + self.cbrt[b];
            let power = self.params.collision_power;
            let shape = if power == schemas::messages::SHEAR_POWER {
                s * s * s
            } else {
                s.powf(power)
            };
            let accept = shape / (4.0 * (a + b) as f64);
            if self.rng.random::<f64>() < accept {
                let (i, j) = if a <= b {
                    (a as u32, b as u32)
                } else {
                    (b as u32, a as u32)
                };
                let pc = pairs.entry((i, j)).or_insert(PairCount {
                    i,
                    j,
                    collisions: 0,
                    aggregations: 0,
                    refusals: 0,
                });
                pc.collisions += 1;
                if aggregate && self.rng.random::<f64>() < self.params.success_probability {
                    pc.aggregations += 1;
                    self.set_count(a, -1);
                    self.set_count(b, -1);
                    self.set_count(a + b, 1);
                    self.particles -= 1;
                    merges.push(Merge { t_s: t, i, j });
                }
            }
            // The majorant depends on N only; after a merge it is lower
            // (memoryless, so drawing afresh from t is exact).
            self.next_event_s = self.draw_next_event(t);
        }
        self.t_s = t1_s;
        let mut pairs: Vec<PairCount> = pairs.into_values().collect();
        pairs.sort_by_key(|p| (p.i, p.j));
        let side = self.params.volume_m3.cbrt();
        Ok(StatsWindow {
            window,
            t0_s,
            t1_s,
            counts_t0,
            merges,
            pairs,
            counts_t1: self.class_counts(),
            bed_volume_m3: self.params.volume_m3,
            mean_bed_height_m: side,
            pressure_drop_pa: 0.0,
            events,
            wall_s: started.elapsed().as_secs_f64(),
            cpu_s: schemas::cpu_time::own_s() - cpu0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use schemas::exposure::Exposures;

    fn params(seed: u64, p: f64) -> WellMixedParams {
        WellMixedParams {
            v0_m3: 5.0e-10,
            volume_m3: 5.0e-5,
            eta_per_s: 300.0,
            success_probability: p,
            initial_counts: vec![300, 200, 100],
            seed,
            collision_power: 3.0,
        }
    }

    fn predicted(w: &StatsWindow, eta: f64, v0: f64) -> f64 {
        predicted_power(w, eta, v0, 3.0)
    }

    fn predicted_power(w: &StatsWindow, eta: f64, v0: f64, power: f64) -> f64 {
        let x = Exposures::from_window(w);
        x.nonzero()
            .map(|(i, j, e)| {
                let s = (i as f64).cbrt() + (j as f64).cbrt();
                eta * v0 * s.powf(power) * e / w.bed_volume_m3
            })
            .sum()
    }

    /// With the power 2 in the shear kernel's 3's place the counts follow
    /// η V0 (i^⅓ + j^⅓)² times the exposure: the total within 4 standard
    /// deviations, and far (> 20σ) from what the shear kernel would give;
    /// a power of 3 is the shear run bit for bit.
    #[test]
    fn collision_counts_match_a_power_kernel() {
        let mut p = params(11, 0.02);
        p.collision_power = 2.0;
        let w = WellMixed::new(p.clone()).run_window(0, 4.0, true);
        let observed = w.pairs.iter().map(|p| p.collisions).sum::<u64>() as f64;
        let mean = predicted_power(&w, 300.0, 5.0e-10, 2.0);
        // 4σ is then under 6 % of the mean, and the shear kernel's count
        // (i^⅓ + j^⅓ ≥ 2 times each pair's) over 100 % away
        assert!(mean > 5e3, "{mean}");
        let z = (observed - mean) / mean.sqrt();
        assert!(z.abs() < 4.0, "observed {observed}, expected {mean:.0}");
        let shear = predicted(&w, 300.0, 5.0e-10);
        assert!(
            (observed - shear).abs() > 20.0 * shear.sqrt(),
            "{observed} vs {shear:.0}"
        );
        p.collision_power = 3.0;
        let a = WellMixed::new(p).run_window(0, 2.0, true);
        let b = WellMixed::new(params(11, 0.02)).run_window(0, 2.0, true);
        assert_eq!((a.pairs, a.merges), (b.pairs, b.merges));
    }

    #[test]
    fn a_run_is_a_pure_function_of_its_seed() {
        let mut a = WellMixed::new(params(7, 0.01));
        let mut b = WellMixed::new(params(7, 0.01));
        let mut c = WellMixed::new(params(8, 0.01));
        let (wa, wb, wc) = (
            a.run_window(0, 1.0, true),
            b.run_window(0, 1.0, true),
            c.run_window(0, 1.0, true),
        );
        assert_eq!(wa.pairs, wb.pairs);
        assert_eq!(wa.merges, wb.merges);
        assert_ne!(wa.pairs, wc.pairs);
    }

    #[test]
    fn aggregation_keeps_volume_and_counts_each_merge() {
        let mut s = WellMixed::new(params(3, 0.05));
        let v_before = s.volume_units;
        let n_before = s.particles();
        let w = s.run_window(0, 1.0, true);
        let v_after: u64 = w.counts_t1.iter().map(|c| c.class as u64 * c.count).sum();
        assert_eq!(v_after, v_before);
        let merged: u64 = w.pairs.iter().map(|p| p.aggregations).sum();
        assert!(merged > 10, "{merged}");
        assert_eq!(merged as usize, w.merges.len());
        assert_eq!(s.particles(), n_before - merged);
    }

    /// Collision counts per pair agree with the kernel times the exposure:
    /// over all pairs, the total count is Poisson with mean Σ K E / V, so it
    /// lies within 4 standard deviations (failure probability ~6e-5).
    #[test]
    fn collision_counts_match_the_kernel() {
        let mut s = WellMixed::new(params(11, 0.02));
        let w = s.run_window(0, 2.0, true);
        let observed: u64 = w.pairs.iter().map(|p| p.collisions).sum();
        let mean = predicted(&w, 300.0, 5.0e-10);
        assert!(mean > 1e4, "{mean}");
        let z = (observed as f64 - mean) / mean.sqrt();
        assert!(
            z.abs() < 4.0,
            "observed {observed}, expected {mean:.0}, z = {z:.2}"
        );
        // and pair by pair for the three original same-class pairs
        let x = Exposures::from_window(&w);
        for k in 1..=3u32 {
            let n = w
                .pairs
                .iter()
                .find(|p| p.i == k && p.j == k)
                .map_or(0, |p| p.collisions);
            let m = 300.0 * 5.0e-10 * 8.0 * k as f64 * x.get(k, k) / w.bed_volume_m3;
            let z = (n as f64 - m) / m.sqrt();
            assert!(z.abs() < 4.0, "class {k}: {n} vs {m:.0}");
        }
    }
}
