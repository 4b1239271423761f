//! The terminal progress bar: a [`Progress`] sink drawn by indicatif when stderr is a terminal.

use std::io::IsTerminal;
use std::sync::{Arc, Mutex};

use indicatif::{ProgressBar, ProgressStyle};

use crate::core::progress::Progress;

/// Steps of a bar, so a fraction in [0,1] maps to a whole position.
const TICKS: u64 = 1000;

/// A bar on stderr when stderr is a terminal, else no output; one bar per step name.
pub fn terminal() -> Progress {
    if !std::io::stderr().is_terminal() {
        return Progress::hidden();
    }
    let current: Mutex<Option<(String, ProgressBar)>> = Mutex::new(None);
    Progress::with_sink(Arc::new(move |step: &str, fraction: f32| {
        let Ok(mut cur) = current.lock() else {
            return;
        };
        if cur.as_ref().is_none_or(|(s, _)| s != step) {
            if let Some((_, b)) = cur.take() {
                b.finish_and_clear();
            }
            let b = ProgressBar::new(TICKS).with_message(step.to_string());
            if let Ok(s) = ProgressStyle::with_template("{msg:>24} [{bar:40}] {percent}% {eta}") {
                b.set_style(s.progress_chars("=> "));
            }
            *cur = Some((step.to_string(), b));
        }
        if let Some((_, b)) = cur.as_ref() {
            // Chunks finish out of order; the bar only moves forward.
            let pos = (fraction.clamp(0.0, 1.0) * TICKS as f32) as u64;
            if pos > b.position() {
                b.set_position(pos);
            }
            if pos >= TICKS {
                b.finish_and_clear();
            }
        }
    }))
}
