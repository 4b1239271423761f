//! Per-job event streams for SSE: a replay log plus a broadcast channel. Event ids are
//! `attempt << 32 | sequence`, so they keep increasing across restarts.

use std::collections::HashMap;
use std::sync::Mutex;

use serde_json::Value;
use tokio::sync::broadcast;

/// One server-sent event.
#[derive(Debug, Clone)]
pub struct Event {
    /// Monotonic id within the job.
    pub id: u64,
    /// `progress`, `state` or `done`.
    pub kind: &'static str,
    /// JSON payload.
    pub data: Value,
}

struct Channel {
    log: Vec<Event>,
    tx: broadcast::Sender<Event>,
    next: u64,
}

/// Most events kept per job for replay; older progress events are dropped first.
const MAX_LOG: usize = 256;

/// All jobs' channels.
#[derive(Default)]
pub struct Hub {
    jobs: Mutex<HashMap<String, Channel>>,
}

impl Hub {
    fn with<R>(&self, job: &str, attempt: u32, f: impl FnOnce(&mut Channel) -> R) -> R {
        let mut jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        let ch = jobs.entry(job.to_string()).or_insert_with(|| Channel {
            log: Vec::new(),
            tx: broadcast::channel(1024).0,
            next: (attempt as u64) << 32,
        });
        f(ch)
    }

    /// Appends an event for `job` (run `attempt`) and sends it to subscribers.
    pub fn publish(&self, job: &str, attempt: u32, kind: &'static str, data: Value) {
        self.with(job, attempt, |ch| {
            ch.next = ch.next.max((attempt as u64) << 32) + 1;
            let ev = Event {
                id: ch.next,
                kind,
                data,
            };
            if ch.log.len() >= MAX_LOG {
                if let Some(i) = ch.log.iter().position(|e| e.kind == "progress") {
                    ch.log.remove(i);
                } else {
                    ch.log.remove(0);
                }
            }
            ch.log.push(ev.clone());
            let _ = ch.tx.send(ev);
        });
    }

    /// Events after `after`, and a receiver for later ones.
    pub fn subscribe(
        &self,
        job: &str,
        attempt: u32,
        after: Option<u64>,
    ) -> (Vec<Event>, broadcast::Receiver<Event>) {
        self.with(job, attempt, |ch| {
            let past = ch
                .log
                .iter()
                .filter(|e| after.is_none_or(|a| e.id > a))
                .cloned()
                .collect();
            (past, ch.tx.subscribe())
        })
    }

    /// The next id that `publish` would assign.
    pub fn next_id(&self, job: &str, attempt: u32) -> u64 {
        self.with(job, attempt, |ch| ch.next.max((attempt as u64) << 32) + 1)
    }

    /// Drops the channel of a deleted job.
    pub fn forget(&self, job: &str) {
        self.jobs
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .remove(job);
    }
}
