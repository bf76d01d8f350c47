//! A terminal progress bar for long bed runs: simulated time, particle
//! steps and collisions per second of wall time, ETA (indicatif).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::bed::{Progress, ProgressHook};

/// A bar to `end_s` of simulated time on stderr (hidden when `hidden`),
/// and the hook that moves it.
pub fn bar(end_s: f64, hidden: bool) -> (ProgressBar, ProgressHook) {
    let bar = ProgressBar::with_draw_target(
        Some((end_s * 1e4).round() as u64),
        if hidden {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        },
    );
    bar.set_style(
        ProgressStyle::with_template("{bar:30} t = {msg}  elapsed {elapsed}  eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let handle = bar.clone();
    let started = Instant::now();
    let mut last: Option<(Instant, Progress)> = None;
    let hook: ProgressHook = Box::new(move |p: &Progress| {
        let now = Instant::now();
        let rates = match last {
            Some((t, q)) if now.duration_since(t).as_secs_f64() > 0.0 => {
                let dt = now.duration_since(t).as_secs_f64();
                (
                    (p.steps - q.steps) as f64 * p.particles as f64 / dt,
                    (p.collisions - q.collisions) as f64 / dt,
                )
            }
            _ => {
                let dt = started.elapsed().as_secs_f64().max(1e-9);
                (
                    p.steps as f64 * p.particles as f64 / dt,
                    p.collisions as f64 / dt,
                )
            }
        };
        last = Some((now, *p));
        handle.set_position((p.t_s * 1e4).round() as u64);
        handle.set_message(format!(
            "{:.3} s  {:.2e} particle-steps/s  {:.2e} collisions/s",
            p.t_s, rates.0, rates.1
        ));
    });
    (bar, hook)
}
