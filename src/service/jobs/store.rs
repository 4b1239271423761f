//! The job store: a trait the lifecycle uses, with two implementations. SQLite (a file in the
//! data dir; WAL with synchronous=FULL, so a committed job survives a crash) serves one replica;
//! PostgreSQL serves many, claiming with `FOR UPDATE SKIP LOCKED` and fanning events out with
//! `LISTEN/NOTIFY`. Running jobs hold a lease that their replica renews; a job whose lease
//! lapses (its replica died) goes back to the queue.

pub mod postgres;
pub mod sqlite;

pub use postgres::PgStore;
pub use sqlite::SqliteStore;

pub use super::job::{JobFailure, JobRecord, JobSpec, JobState};

use std::path::Path;
use std::sync::Arc;

use async_trait::async_trait;
use futures::stream::BoxStream;
use serde::Serialize;
use sqlx::Row;
use thiserror::Error;

use super::events::Event;
use crate::pipeline::RanWith;

/// Errors from the job store.
#[derive(Debug, Error)]
pub enum StoreError {
    /// The database failed.
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// A stored row could not be decoded.
    #[error("corrupt job row: {0}")]
    Corrupt(String),
    /// The store cannot be opened (bad URL, unreachable server, failed migration).
    #[error("{0}")]
    Open(String),
}

/// What [`JobStore::insert`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Insert {
    /// The job is stored.
    New(JobRecord),
    /// A job with the same idempotency key exists; this is it.
    Existing(JobRecord),
    /// The queue already holds this many new jobs, at or over the capacity.
    QueueFull(u64),
}

/// Who ends a job: the worker holding its lease, or a client cancelling it while queued.
#[derive(Debug, Clone, Copy)]
pub enum Ender<'a> {
    /// The replica `owner` running attempt `attempt`; refused once its lease was lost.
    Worker {
        /// Replica id.
        owner: &'a str,
        /// The attempt it runs.
        attempt: u32,
    },
    /// Nobody runs it; refused unless the job is still queued.
    Queued,
}

/// A running job whose lease a heartbeat renewed.
#[derive(Debug, Clone, PartialEq)]
pub struct Held {
    /// Job id.
    pub id: String,
    /// A client asked to cancel it (possibly through another replica).
    pub cancel_requested: bool,
}

/// A message from the store's fan-out (PostgreSQL `LISTEN/NOTIFY`).
#[derive(Debug, Clone)]
pub enum Note {
    /// A job was queued or re-queued somewhere; idle workers should look.
    Queued,
    /// Another replica published this event of `job`.
    Event {
        /// Job id.
        job: String,
        /// The event, with the id its publisher gave it.
        event: Event,
    },
}

/// Persistence of jobs, shared by the API and the workers of every replica.
#[async_trait]
pub trait JobStore: Send + Sync {
    /// Inserts the queued `job` in one step with the capacity check, so the queue never holds
    /// more than `capacity` new jobs (re-queued ones do not count); or returns the existing job
    /// with the same idempotency key.
    async fn insert(&self, job: &JobRecord, capacity: usize) -> Result<Insert, StoreError>;
    /// The job submitted with idempotency key `key`.
    async fn by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError>;
    /// The job with `id`.
    async fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;
    /// Jobs newest first, optionally of one state.
    async fn list(
        &self,
        state: Option<JobState>,
        limit: u32,
        offset: u32,
    ) -> Result<Vec<JobRecord>, StoreError>;
    /// Number of jobs in `state`.
    async fn count(&self, state: JobState) -> Result<u64, StoreError>;
    /// Moves the oldest queued job to running under a lease of `lease_ms` held by `owner`.
    async fn claim_next(
        &self,
        now_ms: i64,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Option<JobRecord>, StoreError>;
    /// Renews the leases `owner` holds; returns the jobs it still holds.
    async fn heartbeat(
        &self,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
    ) -> Result<Vec<Held>, StoreError>;
    /// Records a client's request to cancel a running job; false if it is not running.
    async fn request_cancel(&self, id: &str) -> Result<bool, StoreError>;
    /// Records progress of a running job.
    async fn set_progress(&self, id: &str, stage: &str, progress: f32) -> Result<(), StoreError>;
    /// Ends a job `by` its worker or a client; false if it had already ended or `by` no
    /// longer holds it.
    #[allow(clippy::too_many_arguments)]
    async fn finish(
        &self,
        id: &str,
        by: Ender<'_>,
        state: JobState,
        error: Option<&JobFailure>,
        result_points: Option<u64>,
        ran_with: Option<&RanWith>,
        now_ms: i64,
    ) -> Result<bool, StoreError>;
    /// Deletes a job record (and its stored events).
    async fn delete(&self, id: &str) -> Result<(), StoreError>;
    /// At start-up: re-queues the running jobs nobody runs any more (SQLite: all of them, the
    /// data dir has one replica; PostgreSQL: those whose lease lapsed); returns how many.
    async fn requeue_at_start(&self, now_ms: i64) -> Result<u64, StoreError>;
    /// Re-queues running jobs whose lease lapsed before `now_ms`; returns how many.
    async fn requeue_expired(&self, now_ms: i64) -> Result<u64, StoreError>;
    /// Re-queues the running jobs `owner` holds (it is stopping); returns how many.
    async fn release(&self, owner: &str) -> Result<u64, StoreError>;
    /// Ids of ended jobs that finished before `before_ms`.
    async fn expired(&self, before_ms: i64) -> Result<Vec<String>, StoreError>;
    /// Checks that the store accepts writes.
    async fn ping(&self) -> Result<(), StoreError>;
    /// Keeps `event` of `job` for replay and sends it to the other replicas; a no-op where
    /// one replica holds every subscriber (SQLite).
    async fn append_event(&self, _job: &str, _event: &Event) -> Result<(), StoreError> {
        Ok(())
    }
    /// Stored events of `job` after `after`, oldest first; `None` where events are not
    /// stored (the replica's own hub is then the replay log).
    async fn events_after(
        &self,
        _job: &str,
        _after: Option<u64>,
    ) -> Result<Option<Vec<Event>>, StoreError> {
        Ok(None)
    }
    /// Notes from the other replicas, for as long as the service runs; `None` where there are
    /// no other replicas.
    async fn listen(&self) -> Result<Option<BoxStream<'static, Note>>, StoreError> {
        Ok(None)
    }
}

/// Opens the store `url` names (`sqlite://PATH`, `postgres://…`; `None` = `jobs.sqlite` in
/// `data_dir`); `replica` names this process in leases and notes.
pub async fn open(
    url: Option<&str>,
    data_dir: &Path,
    replica: &str,
) -> Result<Arc<dyn JobStore>, StoreError> {
    match url {
        None => Ok(Arc::new(
            SqliteStore::open(&data_dir.join("jobs.sqlite")).await?,
        )),
        Some(u) if u.starts_with("sqlite://") => {
            let path = Path::new(&u["sqlite://".len()..]);
            let file = if path.is_dir() || path.extension().is_none() {
                path.join("jobs.sqlite")
            } else {
                path.to_path_buf()
            };
            if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| {
                    StoreError::Open(format!(
                        "cannot create {}: {e}; pass a writable --store sqlite://PATH",
                        dir.display()
                    ))
                })?;
            }
            Ok(Arc::new(SqliteStore::open(&file).await?))
        }
        Some(u) if u.starts_with("postgres://") || u.starts_with("postgresql://") => {
            Ok(Arc::new(PgStore::open(u, replica).await?))
        }
        Some(u) => Err(StoreError::Open(format!(
            "--store {u}: unknown scheme; use sqlite://PATH or postgres://USER@HOST/DB"
        ))),
    }
}

/// The job columns, as a literal so every query stays a literal string.
macro_rules! cols {
    () => {
        "id, state, spec, stage, progress, input_points, result_points, ran_with, error_code, error_message, idempotency_key, created_ms, started_ms, finished_ms, attempts"
    };
}
pub(crate) use cols;

/// Decodes a row of [`cols!`] from either database (both store these columns with the same
/// Rust types: text, 64-bit integers and a double).
pub(crate) fn decode<'r, R>(row: &'r R) -> Result<JobRecord, StoreError>
where
    R: Row,
    &'static str: sqlx::ColumnIndex<R>,
    String: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
    i64: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
    f64: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
{
    let corrupt = |e: String| StoreError::Corrupt(e);
    let state: String = row.try_get("state")?;
    let spec: String = row.try_get("spec")?;
    let code: Option<String> = row.try_get("error_code")?;
    let message: Option<String> = row.try_get("error_message")?;
    let ran_with: Option<String> = row.try_get("ran_with")?;
    Ok(JobRecord {
        id: row.try_get("id")?,
        state: state.parse().map_err(corrupt)?,
        spec: serde_json::from_str(&spec).map_err(|e| corrupt(e.to_string()))?,
        stage: row.try_get("stage")?,
        progress: row.try_get::<f64, _>("progress")? as f32,
        input_points: row.try_get::<i64, _>("input_points")? as u64,
        result_points: row
            .try_get::<Option<i64>, _>("result_points")?
            .map(|v| v as u64),
        ran_with: ran_with
            .map(|t| serde_json::from_str(&t).map_err(|e| corrupt(e.to_string())))
            .transpose()?,
        error: code.map(|code| JobFailure {
            code,
            message: message.unwrap_or_default(),
        }),
        idempotency_key: row.try_get("idempotency_key")?,
        created_ms: row.try_get("created_ms")?,
        started_ms: row.try_get("started_ms")?,
        finished_ms: row.try_get("finished_ms")?,
        attempts: row.try_get::<i64, _>("attempts")? as u32,
    })
}

/// JSON text of a job's spec and (once succeeded) what it ran with.
pub(crate) fn to_json<T: Serialize>(v: &T) -> Result<String, StoreError> {
    serde_json::to_string(v).map_err(|e| StoreError::Corrupt(e.to_string()))
}

#[cfg(test)]
pub(crate) mod contract {
    //! The behaviour every store must have, run against each implementation.
    use super::*;
    use crate::pipeline::Stage;

    /// A queued job with id `id`.
    pub fn job(id: &str, key: Option<&str>) -> JobRecord {
        JobRecord {
            id: id.into(),
            state: JobState::Queued,
            spec: JobSpec {
                pipeline: vec![Stage::Normals { k: 30 }],
            },
            stage: None,
            progress: 0.0,
            input_points: 10,
            result_points: None,
            ran_with: None,
            error: None,
            idempotency_key: key.map(String::from),
            created_ms: 1,
            started_ms: None,
            finished_ms: None,
            attempts: 0,
        }
    }

    /// Claims in order and once, honours keys and capacity, and keeps ended jobs ended.
    pub async fn claims_in_order_once(s: &dyn JobStore) {
        s.insert(&job("a", Some("k1")), 10).await.unwrap();
        s.insert(&job("b", None), 10).await.unwrap();
        assert!(
            matches!(s.insert(&job("c", Some("k1")), 10).await.unwrap(), Insert::Existing(j) if j.id == "a"),
            "idempotency key"
        );
        assert_eq!(
            s.insert(&job("d", None), 2).await.unwrap(),
            Insert::QueueFull(2),
            "capacity"
        );
        let a = s.claim_next(5, "r1", 1000).await.unwrap().unwrap();
        assert_eq!((a.id.as_str(), a.attempts), ("a", 1));
        assert_eq!(s.claim_next(5, "r2", 1000).await.unwrap().unwrap().id, "b");
        assert!(s.claim_next(5, "r1", 1000).await.unwrap().is_none());
        // A client cannot end a running job directly; only its worker can.
        assert!(!s
            .finish("a", Ender::Queued, JobState::Cancelled, None, None, None, 6)
            .await
            .unwrap());
        let by_a = Ender::Worker {
            owner: "r1",
            attempt: 1,
        };
        assert!(s
            .finish("a", by_a, JobState::Succeeded, None, Some(10), None, 7)
            .await
            .unwrap());
        assert!(
            !s.finish("a", by_a, JobState::Failed, None, None, None, 8)
                .await
                .unwrap(),
            "ended jobs stay ended"
        );
        assert_eq!(s.expired(8).await.unwrap(), vec!["a".to_string()]);
        assert_eq!(s.count(JobState::Running).await.unwrap(), 1);
    }

    /// A lapsed lease re-queues the job; its old worker can no longer end it; re-queued jobs
    /// do not count against the capacity.
    pub async fn lapsed_leases_requeue_and_fence_the_old_worker(s: &dyn JobStore) {
        s.insert(&job("x", None), 1).await.unwrap();
        let x = s.claim_next(100, "dead", 50).await.unwrap().unwrap();
        s.insert(&job("y", None), 1).await.unwrap();
        assert_eq!(s.heartbeat("dead", 120, 50).await.unwrap().len(), 1);
        assert_eq!(
            s.requeue_expired(160).await.unwrap(),
            0,
            "lease renewed to 170"
        );
        assert_eq!(s.requeue_expired(171).await.unwrap(), 1);
        assert!(
            s.heartbeat("dead", 172, 50).await.unwrap().is_empty(),
            "the lease is gone"
        );
        let stale = Ender::Worker {
            owner: "dead",
            attempt: x.attempts,
        };
        assert!(!s
            .finish("x", stale, JobState::Succeeded, None, Some(1), None, 173)
            .await
            .unwrap());
        // y (new) fills the capacity of 1; x is re-queued and does not count.
        assert_eq!(s.count(JobState::Queued).await.unwrap(), 2);
        assert!(matches!(
            s.insert(&job("z", None), 1).await.unwrap(),
            Insert::QueueFull(1)
        ));
        let again = s.claim_next(180, "alive", 50).await.unwrap().unwrap();
        assert_eq!((again.id.as_str(), again.attempts), ("x", 2));
        assert!(s.request_cancel("x").await.unwrap());
        assert_eq!(
            s.heartbeat("alive", 181, 50).await.unwrap(),
            vec![Held {
                id: "x".into(),
                cancel_requested: true
            }]
        );
        assert_eq!(s.release("alive").await.unwrap(), 1);
        assert_eq!(s.count(JobState::Running).await.unwrap(), 0);
        // A cancel asked for before the job went back to the queue still holds for its next run.
        s.claim_next(190, "next", 50).await.unwrap().unwrap();
        assert_eq!(
            s.heartbeat("next", 191, 50).await.unwrap(),
            vec![Held {
                id: "x".into(),
                cancel_requested: true
            }]
        );
    }
}
