//! Progress reporting for long steps: a callback sink (a front end may draw it as a bar) and a
//! cancellation flag checked at chunk boundaries.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use rayon::prelude::*;

/// Receives `(step, fraction done in [0,1])`.
pub type Sink = Arc<dyn Fn(&str, f32) + Send + Sync>;

/// Where progress goes, plus a cancellation flag checked at chunk boundaries.
#[derive(Clone, Default)]
pub struct Progress {
    sink: Option<Sink>,
    cancel: Arc<AtomicBool>,
}

const CHUNK: usize = 4096;

impl Progress {
    /// No output.
    pub fn hidden() -> Self {
        Self::default()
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

    /// Reports `fraction` of `step` done to the sink.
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
                if let Some(s) = &self.sink {
                    s(step, d as f32 / n.max(1) as f32);
                }
                v
            })
            .collect();
        out.into_iter().flatten().collect()
    }
}
