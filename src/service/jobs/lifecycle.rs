//! The job lifecycle: submit, claim, progress, finish, cancel, remove. The only code that
//! writes job records, job metrics and job events, so every path through a job's life
//! (a worker's end, a client's cancel, the reaper) records the same things.

use std::time::Duration;

use tokio::sync::broadcast;

use super::blob::{BlobKey, BlobKind};
use super::events::{Event, JobEvent};
use super::store::{Ender, Insert, JobFailure, JobRecord, JobState, Note, StoreError};
use super::{now_ms, App};
use crate::pipeline::RanWith;

/// How a job ended.
pub struct End {
    /// Final state.
    pub state: JobState,
    /// Why it failed or was cancelled.
    pub error: Option<JobFailure>,
    /// Result point count and what ran, once succeeded.
    pub result: Option<(u64, RanWith)>,
    /// Wall time of the run, when a worker ran it.
    pub ran_for: Option<Duration>,
}

/// What a cancel request did.
pub enum Cancel {
    /// The job was queued and is now cancelled.
    Ended,
    /// The job is running; it stops at its next chunk.
    Requested,
    /// The job had already ended.
    AlreadyEnded,
}

/// Sets the queue-depth gauge from the store.
pub async fn refresh_queue_depth(app: &App) {
    if let Ok(n) = app.store.count(JobState::Queued).await {
        app.metrics.queue_depth.set(n as i64);
    }
}

/// Re-queues the jobs a crash or stop left running (at start-up, before the workers start).
pub async fn requeue_at_start(app: &App) -> Result<(), StoreError> {
    let n = app.store.requeue_at_start(now_ms()).await?;
    if n > 0 {
        tracing::warn!(
            requeued = n,
            "re-queued jobs that were running when their replica stopped"
        );
    }
    refresh_queue_depth(app).await;
    Ok(())
}

fn lease_ms(app: &App) -> i64 {
    app.config.lease.as_millis() as i64
}

/// Renews this replica's leases, stops local runs whose lease was lost or whose cancel was
/// requested (on any replica), and re-queues jobs whose replica stopped renewing.
pub async fn keep_leases(app: &App) {
    match app
        .store
        .heartbeat(&app.config.replica, now_ms(), lease_ms(app))
        .await
    {
        Ok(held) => {
            let running = app.running.lock().unwrap_or_else(|p| p.into_inner());
            for (id, p) in running.iter() {
                match held.iter().find(|h| &h.id == id) {
                    Some(h) if !h.cancel_requested => {}
                    Some(_) => p.cancel(),
                    None => {
                        tracing::warn!(id = %id, "lost the job's lease; another replica runs it now");
                        p.cancel();
                    }
                }
            }
        }
        Err(e) => tracing::warn!(error = %e, "cannot renew leases"),
    }
    match app.store.requeue_expired(now_ms()).await {
        Ok(0) => {}
        Ok(n) => {
            tracing::warn!(
                requeued = n,
                "re-queued jobs whose replica stopped renewing their lease"
            );
            refresh_queue_depth(app).await;
            app.wake.notify_waiters();
        }
        Err(e) => tracing::warn!(error = %e, "cannot re-queue lapsed jobs"),
    }
}

/// Whether a client asked to cancel `id`, a job this replica holds (renews its leases too).
pub async fn cancel_requested(app: &App, id: &str) -> bool {
    match app
        .store
        .heartbeat(&app.config.replica, now_ms(), lease_ms(app))
        .await
    {
        Ok(held) => held.iter().any(|h| h.id == id && h.cancel_requested),
        Err(e) => {
            tracing::warn!(error = %e, "cannot check for a cancel request");
            false
        }
    }
}

/// At shutdown: stops local runs and hands their jobs back to the queue at once, so another
/// replica (or the next start) runs them without waiting for the lease to lapse.
pub async fn stop(app: &App) {
    app.shutdown.cancel();
    // Released first: the cancelled runs then find their lease gone and record no end.
    match app.store.release(&app.config.replica).await {
        Ok(0) => {}
        Ok(n) => tracing::info!(requeued = n, "handed running jobs back to the queue"),
        Err(e) => {
            tracing::warn!(error = %e, "cannot hand running jobs back; their leases will lapse")
        }
    }
    for p in app
        .running
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .values()
    {
        p.cancel();
    }
}

/// Acts on a note from another replica: wakes workers, or passes an event on to local
/// subscribers.
pub fn on_note(app: &App, note: Note) {
    match note {
        Note::Queued => app.wake.notify_waiters(),
        Note::Event { job, event } => app.hub.inject(&job, event),
    }
}

/// Events of `job` after `after` (from the store where it keeps them, else this replica's
/// hub), and a receiver for later ones. Subscribes first, so nothing falls between the two.
pub async fn follow(
    app: &App,
    job: &JobRecord,
    after: Option<u64>,
) -> (Vec<Event>, broadcast::Receiver<Event>) {
    let (local, rx) = app.hub.subscribe(&job.id, job.attempts, after);
    match app.store.events_after(&job.id, after).await {
        Ok(Some(stored)) if stored.len() >= local.len() => (stored, rx),
        Ok(_) => (local, rx),
        Err(e) => {
            tracing::warn!(error = %e, "cannot read stored events; replaying this replica's");
            (local, rx)
        }
    }
}

/// Publishes `ev` to this replica's subscribers and, through the store, to the others'.
async fn announce(app: &App, job: &str, attempt: u32, ev: &JobEvent) {
    let event = app.hub.publish(job, attempt, ev);
    if let Err(e) = app.store.append_event(job, &event).await {
        tracing::warn!(error = %e, "cannot send the job's event to other replicas");
    }
}

/// Records a new queued job whose input blob is stored, if the queue has room (checked in
/// the same step as the insert). An earlier job with the same idempotency key, or a full
/// queue, leaves the new input blob deleted.
pub async fn submit(app: &App, job: &JobRecord) -> Result<Insert, StoreError> {
    let r = app.store.insert(job, app.config.queue_capacity).await?;
    match &r {
        Insert::New(_) => {
            app.metrics.jobs_submitted.inc();
            tracing::info!(id = %job.id, points = job.input_points, "job accepted");
            refresh_queue_depth(app).await;
            app.wake.notify_waiters();
        }
        Insert::Existing(_) | Insert::QueueFull(_) => {
            if let Ok(uuid) = uuid::Uuid::parse_str(&job.id) {
                let _ = app.blobs.delete(&BlobKey::new(BlobKind::Input, uuid)).await;
            }
        }
    }
    Ok(r)
}

/// Claims the oldest queued job for a worker, under this replica's lease, and announces it
/// running.
pub async fn claim(app: &App) -> Result<Option<JobRecord>, StoreError> {
    let job = app
        .store
        .claim_next(now_ms(), &app.config.replica, lease_ms(app))
        .await?;
    if let Some(j) = &job {
        refresh_queue_depth(app).await;
        app.metrics.workers_busy.inc();
        announce(app, &j.id, j.attempts, &JobEvent::state(JobState::Running)).await;
    }
    Ok(job)
}

/// A worker is done with the job it claimed.
pub fn release(app: &App) {
    app.metrics.workers_busy.dec();
}

/// Publishes progress of a running job to this replica's subscribers.
pub fn progress(app: &App, job: &str, attempt: u32, stage: &str, fraction: f32) -> Event {
    let ev = JobEvent::Progress {
        stage: stage.to_string(),
        progress: fraction,
    };
    app.hub.publish(job, attempt, &ev)
}

/// Writes the latest progress to the store and sends its event to the other replicas
/// (callers throttle this).
pub async fn record_progress(app: &App, job: &str, stage: &str, fraction: f32, event: &Event) {
    if let Err(e) = app.store.set_progress(job, stage, fraction).await {
        tracing::warn!(error = %e, "cannot record progress");
    }
    if let Err(e) = app.store.append_event(job, event).await {
        tracing::warn!(error = %e, "cannot send progress to other replicas");
    }
}

/// Records the wall time of one stage.
pub fn stage_done(app: &App, stage: &str, secs: f64) {
    app.metrics
        .stage_duration
        .with_label_values(&[stage])
        .observe(secs);
}

/// Ends a job: the record, the metrics and the final `state` and `done` events. A worker
/// (`by_worker`) ends the job it claimed under this replica's lease; otherwise the job must
/// still be queued. Returns false, and records nothing, if the job had already ended or the
/// lease was lost.
pub async fn finish(app: &App, job: &JobRecord, end: End, by_worker: bool) -> bool {
    let (points, ran) = match &end.result {
        Some((n, ran)) => (Some(*n), Some(ran)),
        None => (None, None),
    };
    let by = if by_worker {
        Ender::Worker {
            owner: &app.config.replica,
            attempt: job.attempts,
        }
    } else {
        Ender::Queued
    };
    let stored = app
        .store
        .finish(
            &job.id,
            by,
            end.state,
            end.error.as_ref(),
            points,
            ran,
            now_ms(),
        )
        .await;
    match stored {
        Ok(false) => return false,
        Ok(true) => {}
        // The events still go out, so followers are not left waiting.
        Err(e) => tracing::error!(error = %e, "cannot record the job's end"),
    }
    if let Some(d) = end.ran_for {
        let names: Vec<&str> = job.spec.pipeline.iter().map(|s| s.name()).collect();
        app.metrics
            .job_duration
            .with_label_values(&[&names.join(",")])
            .observe(d.as_secs_f64());
    }
    app.metrics
        .jobs_finished
        .with_label_values(&[end.state.as_str()])
        .inc();
    if end.state == JobState::Succeeded {
        app.metrics.points_processed.inc_by(job.input_points);
    }
    refresh_queue_depth(app).await;
    announce(app, &job.id, job.attempts, &JobEvent::state(end.state)).await;
    let done = JobEvent::Done {
        state: end.state,
        error: end.error,
    };
    announce(app, &job.id, job.attempts, &done).await;
    true
}

/// Cancels a queued job at once, or asks a running one to stop at its next chunk.
pub async fn cancel(app: &App, job: &JobRecord) -> Cancel {
    match job.state {
        JobState::Queued => {
            let end = End {
                state: JobState::Cancelled,
                error: Some(JobFailure {
                    code: "cancelled".into(),
                    message: "cancelled by a client".into(),
                }),
                result: None,
                ran_for: None,
            };
            if finish(app, job, end, false).await {
                Cancel::Ended
            } else {
                Cancel::AlreadyEnded
            }
        }
        JobState::Running => {
            // The replica running it sees the request at its next heartbeat.
            if let Err(e) = app.store.request_cancel(&job.id).await {
                tracing::warn!(error = %e, "cannot record the cancel request");
            }
            if let Some(p) = app
                .running
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get(&job.id)
            {
                p.cancel();
            }
            Cancel::Requested
        }
        _ => Cancel::AlreadyEnded,
    }
}

/// Deletes an ended job's record, files and event channel.
pub async fn remove(app: &App, id: &str) {
    if let Ok(uuid) = uuid::Uuid::parse_str(id) {
        for kind in [BlobKind::Input, BlobKind::Result, BlobKind::GraphObj] {
            if let Err(e) = app.blobs.delete(&BlobKey::new(kind, uuid)).await {
                tracing::warn!(error = %e, "cannot delete a blob");
            }
        }
    }
    if let Err(e) = app.store.delete(id).await {
        tracing::warn!(error = %e, "cannot delete a job");
    }
    app.hub.forget(id);
}
