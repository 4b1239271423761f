//! The embedded job store: one SQLite file, WAL with synchronous=FULL, so a committed job
//! survives a crash. One replica owns the file.

use std::path::Path;
use std::time::Duration;

use async_trait::async_trait;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::Row;

use super::{
    cols, decode, to_json, Ender, Held, Insert, JobFailure, JobRecord, JobState, JobStore,
    StoreError,
};
use crate::pipeline::RanWith;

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
const MIGRATIONS: &[&str] = &[
    "ALTER TABLE jobs ADD COLUMN ran_with TEXT",
    "ALTER TABLE jobs ADD COLUMN lease_owner TEXT",
    "ALTER TABLE jobs ADD COLUMN lease_until INTEGER",
    "ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0",
];

impl SqliteStore {
    /// Opens (creating if needed) the database file `file`.
    pub async fn open(file: &Path) -> Result<Self, StoreError> {
        let opts = SqliteConnectOptions::new()
            .filename(file)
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

#[async_trait]
impl JobStore for SqliteStore {
    async fn insert(&self, job: &JobRecord, capacity: usize) -> Result<Insert, StoreError> {
        if let Some(key) = &job.idempotency_key {
            if let Some(existing) = self.by_idempotency_key(key).await? {
                return Ok(Insert::Existing(existing));
            }
        }
        // One statement: SQLite runs writes one at a time, so the count cannot change between
        // the check and the insert.
        let r = sqlx::query(
            "INSERT INTO jobs (id, state, spec, input_points, idempotency_key, created_ms)
             SELECT ?, ?, ?, ?, ?, ? WHERE (SELECT COUNT(*) FROM jobs WHERE state = 'queued' AND attempts = 0) < ?",
        )
        .bind(&job.id)
        .bind(job.state.as_str())
        .bind(to_json(&job.spec)?)
        .bind(job.input_points as i64)
        .bind(&job.idempotency_key)
        .bind(job.created_ms)
        .bind(i64::try_from(capacity).unwrap_or(i64::MAX))
        .execute(&self.pool)
        .await;
        match r {
            Ok(r) if r.rows_affected() == 1 => Ok(Insert::New(job.clone())),
            Ok(_) => {
                let n: i64 = sqlx::query_scalar(
                    "SELECT COUNT(*) FROM jobs WHERE state = 'queued' AND attempts = 0",
                )
                .fetch_one(&self.pool)
                .await?;
                Ok(Insert::QueueFull(n as u64))
            }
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

    async fn claim_next(
        &self,
        now_ms: i64,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Option<JobRecord>, StoreError> {
        // One statement, so two workers never claim the same job.
        let q = concat!(
            "UPDATE jobs SET state = 'running', started_ms = ?1, attempts = attempts + 1, progress = 0, ",
            "lease_owner = ?2, lease_until = ?1 + ?3 ",
            "WHERE seq = (SELECT seq FROM jobs WHERE state = 'queued' ORDER BY seq LIMIT 1) AND state = 'queued' ",
            "RETURNING ",
            cols!()
        );
        sqlx::query(q)
            .bind(now_ms)
            .bind(owner)
            .bind(lease_ms)
            .fetch_optional(&self.pool)
            .await?
            .as_ref()
            .map(decode)
            .transpose()
    }

    async fn heartbeat(
        &self,
        owner: &str,
        now_ms: i64,
        lease_ms: i64,
    ) -> Result<Vec<Held>, StoreError> {
        let rows = sqlx::query(
            "UPDATE jobs SET lease_until = ? WHERE state = 'running' AND lease_owner = ?
             RETURNING id, cancel_requested",
        )
        .bind(now_ms + lease_ms)
        .bind(owner)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(Held {
                    id: r.try_get("id")?,
                    cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
                })
            })
            .collect()
    }

    async fn request_cancel(&self, id: &str) -> Result<bool, StoreError> {
        let r =
            sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND state = 'running'")
                .bind(id)
                .execute(&self.pool)
                .await?;
        Ok(r.rows_affected() > 0)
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
        by: Ender<'_>,
        state: JobState,
        error: Option<&JobFailure>,
        result_points: Option<u64>,
        ran_with: Option<&RanWith>,
        now_ms: i64,
    ) -> Result<bool, StoreError> {
        let ran_with = ran_with.map(to_json).transpose()?;
        let (owner, attempt) = match by {
            Ender::Worker { owner, attempt } => (Some(owner), attempt as i64),
            Ender::Queued => (None, 0),
        };
        let r = sqlx::query(
            "UPDATE jobs SET state = ?1, error_code = ?2, error_message = ?3, result_points = ?4, ran_with = ?5, finished_ms = ?6,
             progress = CASE WHEN ?1 = 'succeeded' THEN 1 ELSE progress END, lease_owner = NULL, lease_until = NULL
             WHERE id = ?7 AND ((?8 IS NULL AND state = 'queued')
                 OR (state = 'running' AND lease_owner = ?8 AND attempts = ?9))",
        )
        .bind(state.as_str())
        .bind(error.map(|e| e.code.clone()))
        .bind(error.map(|e| e.message.clone()))
        .bind(result_points.map(|v| v as i64))
        .bind(ran_with)
        .bind(now_ms)
        .bind(id)
        .bind(owner)
        .bind(attempt)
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

    async fn requeue_at_start(&self, _now_ms: i64) -> Result<u64, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET state = 'queued', progress = 0, lease_owner = NULL, lease_until = NULL
             WHERE state = 'running'",
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    async fn requeue_expired(&self, now_ms: i64) -> Result<u64, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET state = 'queued', progress = 0, lease_owner = NULL, lease_until = NULL
             WHERE state = 'running' AND lease_until < ?",
        )
        .bind(now_ms)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    async fn release(&self, owner: &str) -> Result<u64, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET state = 'queued', progress = 0, lease_owner = NULL, lease_until = NULL
             WHERE state = 'running' AND lease_owner = ?",
        )
        .bind(owner)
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
    use super::super::contract;
    use super::*;
    use crate::pipeline::Stage;

    #[tokio::test]
    async fn the_store_contract_holds() {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open(&dir.path().join("a.sqlite"))
            .await
            .unwrap();
        contract::claims_in_order_once(&s).await;
        let s = SqliteStore::open(&dir.path().join("b.sqlite"))
            .await
            .unwrap();
        contract::lapsed_leases_requeue_and_fence_the_old_worker(&s).await;
    }

    #[tokio::test]
    async fn a_restart_requeues_what_was_running() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("jobs.sqlite");
        let s = SqliteStore::open(&file).await.unwrap();
        s.insert(&contract::job("a", None), 10).await.unwrap();
        s.claim_next(5, "r", 1000).await.unwrap().unwrap();
        drop(s);
        let s = SqliteStore::open(&file).await.unwrap();
        assert_eq!(s.requeue_at_start(6).await.unwrap(), 1);
        let a = s.claim_next(6, "r", 1000).await.unwrap().unwrap();
        assert_eq!((a.id.as_str(), a.attempts), ("a", 2));
    }

    #[tokio::test]
    async fn a_data_dir_of_the_first_schema_migrates_and_keeps_its_jobs() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("jobs.sqlite");
        {
            // What a binary before the `ran_with` column wrote.
            let opts = SqliteConnectOptions::new()
                .filename(&file)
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
        let s = SqliteStore::open(&file).await.unwrap();
        let old = s.get("old").await.unwrap().expect("the old job survives");
        assert_eq!((old.input_points, old.ran_with), (5, None));
        let ran = RanWith {
            stages: vec![Stage::Normals { k: 30 }],
            models: vec![],
            unmoved: 0,
            reprojected: 0,
        };
        assert!(s
            .finish(
                "old",
                Ender::Queued,
                JobState::Succeeded,
                None,
                Some(5),
                Some(&ran),
                2
            )
            .await
            .unwrap());
        drop(s);
        // Opening again applies nothing twice.
        let s = SqliteStore::open(&file).await.unwrap();
        assert_eq!(s.get("old").await.unwrap().unwrap().ran_with, Some(ran));
    }
}
