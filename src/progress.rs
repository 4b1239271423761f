//! Progress reporting for long steps: an indicatif bar on a terminal, or a callback sink.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

/// Receives `(step, fraction done in [0,1])`.
pub type Sink = Arc<dyn Fn(&str, f32) + Send + Sync>;

/// Where progress goes, plus a cancellation flag checked at chunk boundaries.
#[derive(Clone, Default)]
pub struct Progress {
    bar: bool,
    sink: Option<Sink>,
    cancel: Arc<AtomicBool>,
}

const CHUNK: usize = 4096;

impl Progress {
    /// No output.
    pub fn hidden() -> Self {
        Self::default()
    }

    /// A bar on stderr when stderr is a terminal, else nothing.
    pub fn terminal() -> Self {
        Self {
            bar: std::io::stderr().is_terminal(),
            ..Self::default()
        }
    }

    /// Reports to `sink`.
    pub fn with_sink(sink: Sink) -> Self {
        Self {
            sink: Some(sink),
            ..Self::default()
        }
    }

    /// Requests cancellation of work using this handle.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// True once cancellation was requested.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Reports `fraction` of `step` done to the sink (bars are driven by `map_indexed`).
    pub fn report(&self, step: &str, fraction: f32) {
        if let Some(s) = &self.sink {
            s(step, fraction);
        }
    }

    /// Maps `f` over `0..n` in parallel, in index order, reporting progress per chunk.
    /// After cancellation the remaining chunks are skipped and filled with `T::default()`.
    pub fn map_indexed<T, F>(&self, n: usize, step: &str, f: F) -> Vec<T>
    where
        T: Send + Default,
        F: Fn(usize) -> T + Sync + Send,
    {
        let bar = self.bar.then(|| {
            let b = ProgressBar::new(n as u64).with_message(step.to_string());
            if let Ok(s) = ProgressStyle::with_template("{msg:>24} [{bar:40}] {pos}/{len} {eta}") {
                b.set_style(s.progress_chars("=> "));
            }
            b
        });
        let done = AtomicUsize::new(0);
        let out: Vec<Vec<T>> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let range = c * CHUNK..((c + 1) * CHUNK).min(n);
                let len = range.len();
                if self.is_cancelled() {
                    return range.map(|_| T::default()).collect();
                }
                let v: Vec<T> = range.map(&f).collect();
                let d = done.fetch_add(len, Ordering::Relaxed) + len;
                if let Some(b) = &bar {
                    b.inc(len as u64);
                }
                if let Some(s) = &self.sink {
                    s(step, d as f32 / n.max(1) as f32);
                }
                v
            })
            .collect();
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        out.into_iter().flatten().collect()
    }
}
