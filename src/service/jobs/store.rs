//! The job store: a trait the handlers and workers use, and its SQLite implementation (a file
//! in the data dir; WAL with synchronous=FULL, so a committed job survives a crash). A
//! PostgreSQL implementation would claim with `FOR UPDATE SKIP LOCKED`.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow,
    SqliteSynchronous,
};
use sqlx::Row;
use thiserror::Error;
use utoipa::ToSchema;

use crate::pipeline::{RanWith, Stage};

/// Errors from the job store.
#[derive(Debug, Error)]
pub enum StoreError {
    /// The database failed.
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// A stored row could not be decoded.
    #[error("corrupt job row: {0}")]
    Corrupt(String),
}

/// Lifecycle of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    /// Accepted and waiting for a worker.
    Queued,
    /// A worker is running it.
    Running,
    /// Finished; the result can be downloaded.
    Succeeded,
    /// Finished with an error.
    Failed,
    /// Cancelled by a client.
    Cancelled,
}

impl JobState {
    /// The lowercase name stored and served.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    /// True for succeeded, failed and cancelled.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobState::Succeeded | JobState::Failed | JobState::Cancelled
        )
    }
}

impl FromStr for JobState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "succeeded" => JobState::Succeeded,
            "failed" => JobState::Failed,
            "cancelled" => JobState::Cancelled,
            _ => {
                return Err(format!(
                    "unknown state '{s}'; use queued, running, succeeded, failed or cancelled"
                ))
            }
        })
    }
}

/// What a job runs: an ordered list of stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Stages in order; prerequisites are inserted automatically.
    pub pipeline: Vec<Stage>,
}

/// A job's error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobFailure {
    /// Stable kebab-case code.
    pub code: String,
    /// What went wrong.
    pub message: String,
}

/// A stored job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// Job id (UUID v4).
    pub id: String,
    /// Current state.
    pub state: JobState,
    /// Pipeline to run.
    pub spec: JobSpec,
    /// Stage running now (or last run).
    pub stage: Option<String>,
    /// Fraction of the current stage done, 0..1.
    pub progress: f32,
    /// Input point count.
    pub input_points: u64,
    /// Result point count once succeeded.
    pub result_points: Option<u64>,
    /// The stages (with every parameter, inserted prerequisites included) and models the
    /// job ran with, once succeeded.
    pub ran_with: Option<RanWith>,
    /// Error once failed or cancelled.
    pub error: Option<JobFailure>,
    /// Client's Idempotency-Key, if any.
    pub idempotency_key: Option<String>,
    /// Unix milliseconds.
    pub created_ms: i64,
    /// Unix milliseconds when a worker last started it.
    pub started_ms: Option<i64>,
    /// Unix milliseconds when it ended.
    pub finished_ms: Option<i64>,
    /// Times a worker started it (restarts re-queue running jobs).
    pub attempts: u32,
}

/// What [`JobStore::insert`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Insert {
    /// The job is stored.
    New(JobRecord),
    /// A job with the same idempotency key exists; this is it.
    Existing(JobRecord),
    /// The queue already holds this many jobs, at or over the capacity.
    QueueFull(u64),
}

/// Persistence of jobs, shared by the API and the workers.
#[async_trait]
pub trait JobStore: Send + Sync {
    /// Inserts the queued `job` in one step with the capacity check, so the queue never holds
    /// more than `capacity` jobs; or returns the existing job with the same idempotency key.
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
    /// Moves the oldest queued job to running and returns it.
    async fn claim_next(&self, now_ms: i64) -> Result<Option<JobRecord>, StoreError>;
    /// Records progress of a running job.
    async fn set_progress(&self, id: &str, stage: &str, progress: f32) -> Result<(), StoreError>;
    /// Ends a queued or running job; false if it had already ended.
    async fn finish(
        &self,
        id: &str,
        state: JobState,
        error: Option<&JobFailure>,
        result_points: Option<u64>,
        ran_with: Option<&RanWith>,
        now_ms: i64,
    ) -> Result<bool, StoreError>;
    /// Deletes a job record.
    async fn delete(&self, id: &str) -> Result<(), StoreError>;
    /// Re-queues jobs left running by a crash; returns how many.
    async fn requeue_running(&self) -> Result<u64, StoreError>;
    /// Ids of ended jobs that finished before `before_ms`.
    async fn expired(&self, before_ms: i64) -> Result<Vec<String>, StoreError>;
    /// Checks that the store accepts writes.
    async fn ping(&self) -> Result<(), StoreError>;
}

/// The embedded SQLite job store.
pub struct SqliteStore {
    pool: SqlitePool,
}

const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    state TEXT NOT NULL,
    spec TEXT NOT NULL,
    stage TEXT,
    progress REAL NOT NULL DEFAULT 0,
    input_points INTEGER NOT NULL,
    result_points INTEGER,
    error_code TEXT,
    error_message TEXT,
    idempotency_key TEXT UNIQUE,
    created_ms INTEGER NOT NULL,
    started_ms INTEGER,
    finished_ms INTEGER,
    attempts INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state, seq);
CREATE TABLE IF NOT EXISTS health (k INTEGER PRIMARY KEY, at INTEGER NOT NULL);";

/// Schema changes after [`SCHEMA`], in order; `PRAGMA user_version` counts those applied, so a
/// data dir written by an older binary is brought up to date at start-up.
const MIGRATIONS: &[&str] = &["ALTER TABLE jobs ADD COLUMN ran_with TEXT"];

/// The job columns, as a literal so every query stays a literal string.
macro_rules! cols {
    () => {
        "id, state, spec, stage, progress, input_points, result_points, ran_with, error_code, error_message, idempotency_key, created_ms, started_ms, finished_ms, attempts"
    };
}

impl SqliteStore {
    /// Opens (creating if needed) `jobs.sqlite` in `dir`.
    pub async fn open(dir: &Path) -> Result<Self, StoreError> {
        let opts = SqliteConnectOptions::new()
            .filename(dir.join("jobs.sqlite"))
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts)
            .await?;
        for stmt in SCHEMA.split(';').map(str::trim).filter(|s| !s.is_empty()) {
            sqlx::query(stmt).execute(&pool).await?;
        }
        let version: i64 = sqlx::query_scalar("PRAGMA user_version")
            .fetch_one(&pool)
            .await?;
        for (i, m) in MIGRATIONS.iter().enumerate().skip(version.max(0) as usize) {
            let mut tx = pool.begin().await?;
            sqlx::query(*m).execute(&mut *tx).await?;
            // PRAGMA takes no bind parameters; the value is our own counter.
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "PRAGMA user_version = {}",
                i + 1
            )))
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
        }
        Ok(Self { pool })
    }
}

fn decode(row: &SqliteRow) -> Result<JobRecord, StoreError> {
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

#[async_trait]
impl JobStore for SqliteStore {
    async fn insert(&self, job: &JobRecord, capacity: usize) -> Result<Insert, StoreError> {
        if let Some(key) = &job.idempotency_key {
            if let Some(existing) = self.by_idempotency_key(key).await? {
                return Ok(Insert::Existing(existing));
            }
        }
        let spec =
            serde_json::to_string(&job.spec).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        // One statement: SQLite runs writes one at a time, so the count cannot change between
        // the check and the insert.
        let r = sqlx::query(
            "INSERT INTO jobs (id, state, spec, input_points, idempotency_key, created_ms)
             SELECT ?, ?, ?, ?, ?, ? WHERE (SELECT COUNT(*) FROM jobs WHERE state = 'queued') < ?",
        )
        .bind(&job.id)
        .bind(job.state.as_str())
        .bind(spec)
        .bind(job.input_points as i64)
        .bind(&job.idempotency_key)
        .bind(job.created_ms)
        .bind(i64::try_from(capacity).unwrap_or(i64::MAX))
        .execute(&self.pool)
        .await;
        match r {
            Ok(r) if r.rows_affected() == 1 => Ok(Insert::New(job.clone())),
            Ok(_) => Ok(Insert::QueueFull(self.count(JobState::Queued).await?)),
            // A concurrent retry with the same key won the race.
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => {
                let key = job.idempotency_key.as_deref().unwrap_or_default();
                match self.by_idempotency_key(key).await? {
                    Some(existing) => Ok(Insert::Existing(existing)),
                    None => Err(StoreError::Corrupt(e.to_string())),
                }
            }
            Err(e) => Err(e.into()),
        }
    }

    async fn by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError> {
        sqlx::query(concat!(
            "SELECT ",
            cols!(),
            " FROM jobs WHERE idempotency_key = ?"
        ))
        .bind(key)
        .fetch_optional(&self.pool)
        .await?
        .as_ref()
        .map(decode)
        .transpose()
    }

    async fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        sqlx::query(concat!("SELECT ", cols!(), " FROM jobs WHERE id = ?"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .as_ref()
            .map(decode)
            .transpose()
    }

    async fn list(
        &self,
        state: Option<JobState>,
        limit: u32,
        offset: u32,
    ) -> Result<Vec<JobRecord>, StoreError> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            cols!(),
            " FROM jobs WHERE (?1 IS NULL OR state = ?1) ORDER BY seq DESC LIMIT ?2 OFFSET ?3"
        ))
        .bind(state.map(JobState::as_str))
        .bind(limit as i64)
        .bind(offset as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(decode).collect()
    }

    async fn count(&self, state: JobState) -> Result<u64, StoreError> {
        let row = sqlx::query("SELECT COUNT(*) AS n FROM jobs WHERE state = ?")
            .bind(state.as_str())
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get::<i64, _>("n")? as u64)
    }

    async fn claim_next(&self, now_ms: i64) -> Result<Option<JobRecord>, StoreError> {
        // One statement, so two workers never claim the same job.
        let q = concat!(
            "UPDATE jobs SET state = 'running', started_ms = ?, attempts = attempts + 1, progress = 0 ",
            "WHERE seq = (SELECT seq FROM jobs WHERE state = 'queued' ORDER BY seq LIMIT 1) AND state = 'queued' ",
            "RETURNING ",
            cols!()
        );
        sqlx::query(q)
            .bind(now_ms)
            .fetch_optional(&self.pool)
            .await?
            .as_ref()
            .map(decode)
            .transpose()
    }

    async fn set_progress(&self, id: &str, stage: &str, progress: f32) -> Result<(), StoreError> {
        sqlx::query("UPDATE jobs SET stage = ?, progress = ? WHERE id = ? AND state = 'running'")
            .bind(stage)
            .bind(progress as f64)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    async fn finish(
        &self,
        id: &str,
        state: JobState,
        error: Option<&JobFailure>,
        result_points: Option<u64>,
        ran_with: Option<&RanWith>,
        now_ms: i64,
    ) -> Result<bool, StoreError> {
        let ran_with = ran_with
            .map(serde_json::to_string)
            .transpose()
            .map_err(|e| StoreError::Corrupt(e.to_string()))?;
        let r = sqlx::query(
            "UPDATE jobs SET state = ?, error_code = ?, error_message = ?, result_points = ?, ran_with = ?, finished_ms = ?,
             progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END
             WHERE id = ? AND state IN ('queued', 'running')",
        )
        .bind(state.as_str())
        .bind(error.map(|e| e.code.clone()))
        .bind(error.map(|e| e.message.clone()))
        .bind(result_points.map(|v| v as i64))
        .bind(ran_with)
        .bind(now_ms)
        .bind(state.as_str())
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() > 0)
    }

    async fn delete(&self, id: &str) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM jobs WHERE id = ?")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    async fn requeue_running(&self) -> Result<u64, StoreError> {
        let r =
            sqlx::query("UPDATE jobs SET state = 'queued', progress = 0 WHERE state = 'running'")
                .execute(&self.pool)
                .await?;
        Ok(r.rows_affected())
    }

    async fn expired(&self, before_ms: i64) -> Result<Vec<String>, StoreError> {
        let rows = sqlx::query("SELECT id FROM jobs WHERE state IN ('succeeded', 'failed', 'cancelled') AND finished_ms < ?")
            .bind(before_ms)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| r.try_get::<String, _>("id").map_err(StoreError::from))
            .collect()
    }

    async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("INSERT INTO health (k, at) VALUES (1, strftime('%s','now')) ON CONFLICT(k) DO UPDATE SET at = excluded.at")
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(id: &str, key: Option<&str>) -> JobRecord {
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

    #[tokio::test]
    async fn claims_in_order_once_and_requeues_after_a_crash() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(dir.path()).await.unwrap();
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
        assert_eq!(s.claim_next(5).await.unwrap().unwrap().id, "a");
        assert_eq!(s.claim_next(5).await.unwrap().unwrap().id, "b");
        assert!(s.claim_next(5).await.unwrap().is_none());
        drop(s);
        let s = SqliteStore::open(dir.path()).await.unwrap();
        assert_eq!(s.requeue_running().await.unwrap(), 2);
        let a = s.claim_next(6).await.unwrap().unwrap();
        assert_eq!((a.id.as_str(), a.attempts), ("a", 2));
        assert!(s
            .finish("a", JobState::Succeeded, None, Some(10), None, 7)
            .await
            .unwrap());
        assert!(
            !s.finish("a", JobState::Failed, None, None, None, 8)
                .await
                .unwrap(),
            "ended jobs stay ended"
        );
        assert_eq!(s.expired(8).await.unwrap(), vec!["a".to_string()]);
        assert_eq!(s.count(JobState::Queued).await.unwrap(), 1);
    }

    #[tokio::test]
    async fn a_data_dir_of_the_first_schema_migrates_and_keeps_its_jobs() {
        let dir = tempfile::tempdir().unwrap();
        {
            // What a binary before the `ran_with` column wrote.
            let opts = SqliteConnectOptions::new()
                .filename(dir.path().join("jobs.sqlite"))
                .create_if_missing(true);
            let pool = SqlitePoolOptions::new().connect_with(opts).await.unwrap();
            for stmt in SCHEMA.split(';').map(str::trim).filter(|s| !s.is_empty()) {
                sqlx::query(stmt).execute(&pool).await.unwrap();
            }
            sqlx::query("INSERT INTO jobs (id, state, spec, input_points, created_ms) VALUES ('old', 'queued', '{\"pipeline\":[{\"stage\":\"normals\"}]}', 5, 1)")
                .execute(&pool)
                .await
                .unwrap();
            pool.close().await;
        }
        let s = SqliteStore::open(dir.path()).await.unwrap();
        let old = s.get("old").await.unwrap().expect("the old job survives");
        assert_eq!((old.input_points, old.ran_with), (5, None));
        let ran = RanWith {
            stages: vec![Stage::Normals { k: 30 }],
            models: vec![],
        };
        assert!(s
            .finish("old", JobState::Succeeded, None, Some(5), Some(&ran), 2)
            .await
            .unwrap());
        drop(s);
        // Opening again applies nothing twice.
        let s = SqliteStore::open(dir.path()).await.unwrap();
        assert_eq!(s.get("old").await.unwrap().unwrap().ran_with, Some(ran));
    }
}
