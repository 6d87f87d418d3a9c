//! The training loops: collect, update, log, checkpoint (rsl_rl's runners); `on_policy` for the
//! teacher, `distill` for the student.

pub mod distill;
pub mod on_policy;

pub use distill::Distiller;
pub use on_policy::Runner;

use crate::rl::distributed::Ranks;
use crate::rl::tensorboard::EventWriter;
use anyhow::{Context, Result};
use burn::tensor::{Device, Tensor};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// A copy the environment's next step cannot overwrite (its tensors view its own buffers), made by
/// an op on the networks' device. Moving to another device copies already, but the op's fresh
/// buffer is kept on purpose: without it the default teacher run rounds differently from the first
/// iterations on (to_device's host buffer versus flex's own) and, the recipe being chaotic, went
/// from 0.85 to a collapse (0.43 at iteration 80, 0.15 at 114). See the issue 7 note.
pub fn keep<const D: usize>(t: Tensor<D>, device: &Device) -> Tensor<D> {
    t.to_device(device).mul_scalar(1.0)
}

/// Where a training loop reports: one summary per iteration with its progress, and notes.
pub trait Report {
    /// `summary`: the iteration's figures; `elapsed_s`, `eta_s`: training time so far and to `until`
    /// (None: not known yet).
    fn iteration(&mut self, iteration: usize, until: usize, summary: &str, elapsed_s: f64, eta_s: Option<f64>);
    /// Anything else ("saved ...").
    fn note(&mut self, line: &str);
}

/// Seconds as h:m:s ("00:25:12", "1d 09:03:44").
pub fn hms(seconds: f64) -> indicatif::FormattedDuration {
    indicatif::FormattedDuration(std::time::Duration::from_secs_f64(seconds.max(0.0)))
}

/// The iteration's line as plain text, progress included: "12/300 | <summary> | elapsed 00:01:03 ETA 00:25:12".
pub fn plain_line(iteration: usize, until: usize, summary: &str, elapsed_s: f64, eta_s: Option<f64>) -> String {
    format!("{iteration}/{until} | {summary} | elapsed {} ETA {}", hms(elapsed_s), eta(eta_s))
}

/// An ETA as h:m:s, or when it is not known yet.
pub fn eta(eta_s: Option<f64>) -> String {
    eta_s.map_or("after the next iteration".into(), |s| hms(s).to_string())
}

/// A closure gets every line as plain text.
impl<F: FnMut(&str)> Report for F {
    fn iteration(&mut self, iteration: usize, until: usize, summary: &str, elapsed_s: f64, eta_s: Option<f64>) {
        self(&plain_line(iteration, until, summary, elapsed_s, eta_s));
    }
    fn note(&mut self, line: &str) {
        self(line);
    }
}

/// The training's TensorBoard file in `dir` (created): rank 0's; the other ranks' write nothing.
pub fn event_writer(dir: &Path, ranks: &Ranks) -> Result<EventWriter> {
    if !ranks.is_root() {
        return Ok(EventWriter::none());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    EventWriter::create(dir)
}

/// Every rank stops at the same iteration: `stop` (Ctrl-C) set on all where any rank's is.
pub fn agree_stop(stop: &AtomicBool, ranks: &Ranks) {
    if ranks.any(stop.load(Ordering::SeqCst)) {
        stop.store(true, Ordering::SeqCst);
    }
}

/// The end of a training iteration: a checkpoint every `interval` iterations, at `until` and after
/// Ctrl-C (`stop`); true when the loop must stop.
pub fn save_or_stop(
    iteration: usize,
    until: usize,
    interval: usize,
    stop: &AtomicBool,
    save: impl FnOnce() -> Result<PathBuf>,
    log: &mut impl Report,
) -> Result<bool> {
    let stopping = stop.load(Ordering::SeqCst);
    if iteration.is_multiple_of(interval) || iteration == until || stopping {
        let p = save()?;
        log.note(&format!("saved {}", p.display()));
    }
    if stopping {
        log.note("interrupted: checkpoint saved, stopping");
    }
    Ok(stopping)
}
