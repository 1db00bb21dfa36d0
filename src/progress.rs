//! Progress on the terminal: one bar per flight, in sim seconds, with the real-time factor.
//! Bars draw only on a terminal (indicatif hides them otherwise), so CI logs stay clean.

use std::sync::Arc;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::closed_loop::ProgressFn;

/// A bar for one flight of `duration` sim seconds, and the callback the loop drives it with.
pub fn flight_bar(bars: &MultiProgress, name: &str, duration: f64) -> (ProgressBar, ProgressFn) {
    let bar = bars.add(ProgressBar::new(duration.ceil().max(1.0) as u64));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>16} [{bar:30}] {pos:>3}/{len} s sim  {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(name.to_string());
    let started = Instant::now();
    let b = bar.clone();
    let callback: ProgressFn = Arc::new(move |t: f64| {
        b.set_position(t as u64);
        let wall = started.elapsed().as_secs_f64();
        if wall > 0.0 {
            b.set_message(format!("{:.1}× real time", t / wall));
        }
    });
    (bar, callback)
}

/// A bar over a whole batch of `runs` flights (a sweep's grid), above the flights' own bars.
pub fn batch_bar(bars: &MultiProgress, label: &str, runs: usize) -> ProgressBar {
    let bar = bars.add(ProgressBar::new(runs as u64));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>16} [{bar:30}] {pos}/{len} runs  {elapsed} elapsed, ~{eta} left",
        )
        .expect("a valid template")
        .progress_chars("#> "),
    );
    bar.set_prefix(label.to_string());
    bar
}

/// A flag that Ctrl-C (or SIGTERM) sets, so runs stop at their next step and still write what
/// they measured. A second Ctrl-C exits at once.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = Arc::clone(&flag);
        let installed = ctrlc::set_handler(move || {
            if f.swap(true, Ordering::SeqCst) {
                eprintln!("\ninterrupted twice: exiting without writing outputs");
                std::process::exit(130);
            }
            eprintln!("\ninterrupted: stopping at the next step and writing what was measured (Ctrl-C again to quit now)");
        });
        if let Err(e) = installed {
            eprintln!("warning: Ctrl-C will not stop runs cleanly: {e}");
        }
        flag
    })
    .clone()
}
