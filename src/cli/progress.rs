//! Progress for a person. Training: on a terminal, an indicatif bar (iterations, elapsed, the loop's
//! own ETA) kept under the per-iteration lines; off a terminal (a log file, CI), one plain line per
//! iteration with its progress. Other long work (evaluation, soak, benchmarks): a bar of steps.

use crate::rl::runners::{Report, eta, plain_line};
use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps named `prefix` on stderr, hidden where stderr is no terminal.
pub fn steps(len: usize, prefix: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64).with_prefix(prefix.to_string());
    bar.set_style(
        ProgressStyle::with_template("{prefix:>6} [{bar:30}] {pos}/{len} steps, {elapsed} elapsed, ETA {eta}")
            .expect("a valid template")
            .progress_chars("#>."),
    );
    bar
}

pub struct Progress(ProgressBar);

impl Progress {
    /// A bar from `start` to `until` iterations on stderr (hidden where stderr is no terminal).
    pub fn new(start: usize, until: usize) -> Self {
        let bar = ProgressBar::new(until as u64).with_position(start as u64);
        bar.set_style(
            ProgressStyle::with_template("[{bar:30}] {pos}/{len} iterations, {elapsed_precise} elapsed, ETA {msg}")
                .expect("a valid template")
                .progress_chars("#>."),
        );
        bar.set_message("after the first iteration");
        Self(bar)
    }
}

impl Report for Progress {
    fn iteration(&mut self, iteration: usize, until: usize, summary: &str, elapsed_s: f64, eta_s: Option<f64>) {
        if self.0.is_hidden() {
            println!("{}", plain_line(iteration, until, summary, elapsed_s, eta_s));
            return;
        }
        self.0.suspend(|| println!("{iteration}/{until} | {summary}"));
        // The loop's ETA, not the bar's mean rate: stage 2's update grows with its buffer.
        self.0.set_message(eta(eta_s));
        self.0.set_position(iteration as u64);
    }

    fn note(&mut self, line: &str) {
        self.0.suspend(|| println!("{line}"));
    }
}
