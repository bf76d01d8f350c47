//! A terminal progress bar for long bed runs: simulated time, particle
//! collisions per second of wall time, time left (indicatif).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::bed::{Progress, ProgressHook};

/// The bar's line: it fits 80 columns (see the test).
const TEMPLATE: &str = "{bar:10} {msg} {elapsed_precise} elapsed, ~{eta_precise} left";

/// What the line says of the run.
fn message(t_s: f64, collisions_per_s: f64) -> String {
    format!("t = {t_s:.3} s, {collisions_per_s:.1e} collisions/s,")
}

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
        ProgressStyle::with_template(TEMPLATE).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let handle = bar.clone();
    let started = Instant::now();
    let mut last: Option<(Instant, Progress)> = None;
    let hook: ProgressHook = Box::new(move |p: &Progress| {
        let now = Instant::now();
        let collisions_per_s = match last {
            Some((t, q)) if now.duration_since(t).as_secs_f64() > 0.0 => {
                (p.collisions - q.collisions) as f64 / now.duration_since(t).as_secs_f64()
            }
            _ => p.collisions as f64 / started.elapsed().as_secs_f64().max(1e-9),
        };
        last = Some((now, *p));
        handle.set_position((p.t_s * 1e4).round() as u64);
        handle.set_message(message(p.t_s, collisions_per_s));
    });
    (bar, hook)
}

#[cfg(test)]
mod tests {
    /// The line at its widest (a 30 s run past 10 hours) fits 80 columns.
    #[test]
    fn the_progress_line_fits_80_columns() {
        let line = super::TEMPLATE
            .replace("{bar:10}", &"#".repeat(10))
            .replace("{msg}", &super::message(29.999, 1.23e7))
            .replace("{elapsed_precise}", "10:59:59")
            .replace("{eta_precise}", "99:59:59");
        assert!(
            line.chars().count() <= 80,
            "{} columns: {line}",
            line.chars().count()
        );
    }
}
