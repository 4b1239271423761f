//! Per-job event streams for SSE: a replay log plus a broadcast channel. Event ids are
//! `attempt << 32 | sequence`, so they keep increasing across restarts.

use std::collections::HashMap;
use std::sync::Mutex;

use serde_json::{json, Value};
use tokio::sync::broadcast;

use super::job::{JobFailure, JobState};

/// What happened to a job, as its SSE subscribers see it.
#[derive(Debug, Clone, PartialEq)]
pub enum JobEvent {
    /// The job is now in `state`; a late subscriber's snapshot also has stage and progress.
    State {
        /// The new state.
        state: JobState,
        /// Stage running (snapshots only).
        stage: Option<String>,
        /// Fraction of it done (snapshots only).
        progress: Option<f32>,
    },
    /// A stage advanced.
    Progress {
        /// Pipeline stage name.
        stage: String,
        /// Fraction done, 0..1.
        progress: f32,
    },
    /// The run ended; the last event of its stream.
    Done {
        /// Final state.
        state: JobState,
        /// Why it failed or was cancelled.
        error: Option<JobFailure>,
    },
}

impl JobEvent {
    /// A plain state change.
    pub fn state(state: JobState) -> Self {
        JobEvent::State {
            state,
            stage: None,
            progress: None,
        }
    }

    /// The SSE event name: `state`, `progress` or `done`.
    pub fn kind(&self) -> &'static str {
        match self {
            JobEvent::State { .. } => "state",
            JobEvent::Progress { .. } => "progress",
            JobEvent::Done { .. } => "done",
        }
    }

    /// The JSON payload.
    pub fn data(&self) -> Value {
        match self {
            JobEvent::State {
                state,
                stage: None,
                progress: None,
            } => json!({"state": state.as_str()}),
            JobEvent::State {
                state,
                stage,
                progress,
            } => json!({"state": state.as_str(), "stage": stage, "progress": progress}),
            JobEvent::Progress { stage, progress } => {
                json!({"stage": stage, "progress": progress})
            }
            JobEvent::Done { state, error } => json!({"state": state.as_str(), "error": error}),
        }
    }
}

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

impl Channel {
    fn push(&mut self, ev: Event) {
        if self.log.len() >= MAX_LOG {
            if let Some(i) = self.log.iter().position(|e| e.kind == "progress") {
                self.log.remove(i);
            } else {
                self.log.remove(0);
            }
        }
        self.log.push(ev.clone());
        let _ = self.tx.send(ev);
    }
}

/// The static event name for a stored one (`state`, `progress`, `done`).
pub fn kind_named(name: &str) -> Option<&'static str> {
    ["state", "progress", "done"]
        .into_iter()
        .find(|k| *k == name)
}

/// Events a slow subscriber may fall behind by before it skips progress events.
const LIVE_BUFFER: usize = 256;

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
            tx: broadcast::channel(LIVE_BUFFER).0,
            next: (attempt as u64) << 32,
        });
        f(ch)
    }

    /// Appends an event for `job` (run `attempt`), sends it to subscribers and returns it
    /// with the id it was given.
    pub fn publish(&self, job: &str, attempt: u32, event: &JobEvent) -> Event {
        let ev = self.with(job, attempt, |ch| {
            ch.next = ch.next.max((attempt as u64) << 32) + 1;
            let ev = Event {
                id: ch.next,
                kind: event.kind(),
                data: event.data(),
            };
            ch.push(ev.clone());
            ev
        });
        if matches!(event, JobEvent::Done { .. }) {
            // The run is over. Live receivers still get what was sent; a later subscriber is
            // answered from the job record (the SSE handler synthesises `state` and `done`), so
            // the log and the channel's buffer, which is allocated whole, are released now
            // rather than when the reaper removes the job.
            self.forget(job);
        }
        ev
    }

    /// Passes on an event another replica published, keeping its id, to this replica's
    /// subscribers of `job`; without subscribers there is nothing to do (replay then reads the
    /// store).
    pub fn inject(&self, job: &str, event: Event) {
        let done = event.kind == "done";
        let mut jobs = self.jobs.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(ch) = jobs.get_mut(job) {
            if event.id > ch.next {
                ch.next = event.id;
                ch.push(event);
            }
            if done {
                jobs.remove(job);
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_events_keep_the_documented_payloads() {
        assert_eq!(
            JobEvent::state(JobState::Running).data(),
            json!({"state": "running"})
        );
        let snap = JobEvent::State {
            state: JobState::Running,
            stage: Some("smooth".into()),
            progress: Some(0.5),
        };
        assert_eq!(
            snap.data(),
            json!({"state": "running", "stage": "smooth", "progress": 0.5})
        );
        let p = JobEvent::Progress {
            stage: "normals".into(),
            progress: 0.25,
        };
        assert_eq!(
            (p.kind(), p.data()),
            ("progress", json!({"stage": "normals", "progress": 0.25}))
        );
        let d = JobEvent::Done {
            state: JobState::Succeeded,
            error: None,
        };
        assert_eq!(
            (d.kind(), d.data()),
            ("done", json!({"state": "succeeded", "error": null}))
        );
    }

    #[test]
    fn an_ended_run_releases_its_channel_after_live_receivers_got_everything() {
        let hub = Hub::default();
        let (_, mut live) = hub.subscribe("j", 0, None);
        hub.publish("j", 0, &JobEvent::state(JobState::Running));
        for f in [0.5, 1.0] {
            let ev = JobEvent::Progress {
                stage: "s".into(),
                progress: f,
            };
            hub.publish("j", 0, &ev);
        }
        let done = JobEvent::Done {
            state: JobState::Succeeded,
            error: None,
        };
        hub.publish("j", 0, &done);
        let kinds: Vec<_> = std::iter::from_fn(|| live.try_recv().ok())
            .map(|e| e.kind)
            .collect();
        assert_eq!(
            kinds,
            ["state", "progress", "progress", "done"],
            "live subscriber"
        );
        assert!(
            hub.jobs.lock().unwrap().is_empty(),
            "the ended run's channel is gone"
        );
    }

    #[test]
    fn replay_returns_what_came_after_the_last_event_id() {
        let hub = Hub::default();
        for f in [0.1, 0.2, 0.3] {
            let ev = JobEvent::Progress {
                stage: "s".into(),
                progress: f,
            };
            hub.publish("j", 1, &ev);
        }
        let (all, _) = hub.subscribe("j", 1, None);
        let (after, _) = hub.subscribe("j", 1, Some(all[0].id));
        assert_eq!(all.len(), 3);
        assert_eq!(after.len(), 2);
        assert!(all[0].id > 1 << 32, "ids carry the attempt");
    }
}
