//! The scale-out job store: PostgreSQL shared by many replicas. Workers claim with
//! `FOR UPDATE SKIP LOCKED` under a lease their replica renews; the capacity check and the
//! insert run under one advisory lock; events are stored for replay and sent to the other
//! replicas with `NOTIFY` in the same transaction. Migrations (`migrations/postgres/`) run at
//! start-up under sqlx's migration lock, so replicas starting together apply them once.

use std::time::Duration;

use async_trait::async_trait;
use futures::stream::{BoxStream, StreamExt};
use serde_json::{json, Value};
use sqlx::postgres::{PgListener, PgPool, PgPoolOptions};
use sqlx::Row;

use super::{
    cols, decode, to_json, Ender, Held, Insert, JobFailure, JobRecord, JobState, JobStore, Note,
    StoreError,
};
use crate::pipeline::RanWith;
use crate::service::jobs::events::{self, Event};

/// The NOTIFY channel every replica listens on.
const CHANNEL: &str = "crease";
/// Advisory lock key that serialises capacity checks across replicas.
const CAPACITY_LOCK: i64 = 0x6372_6561_7365;
/// NOTIFY payloads are limited to 8000 bytes; a larger event is sent without its data and
/// read back from `job_events` by the listeners.
const MAX_PAYLOAD: usize = 7900;

/// The PostgreSQL job store.
pub struct PgStore {
    pool: PgPool,
    replica: String,
}

/// `url` with its password replaced, for messages.
fn redacted(url: &str) -> String {
    match url::Url::parse(url) {
        Ok(mut u) if u.password().is_some() => {
            let _ = u.set_password(Some("***"));
            u.to_string()
        }
        Ok(u) => u.to_string(),
        Err(_) => "the --store URL".into(),
    }
}

impl PgStore {
    /// Connects to `url`, runs the migrations, and names this process `replica`.
    pub async fn open(url: &str, replica: &str) -> Result<Self, StoreError> {
        let pool = PgPoolOptions::new()
            .max_connections(16)
            .acquire_timeout(Duration::from_secs(5))
            .connect(url)
            .await
            .map_err(|e| {
                StoreError::Open(format!(
                    "cannot connect to {}: {e}; check the host, port, database and credentials in --store",
                    redacted(url)
                ))
            })?;
        sqlx::migrate!("./migrations/postgres")
            .run(&pool)
            .await
            .map_err(|e| StoreError::Open(format!("migrating {}: {e}", redacted(url))))?;
        Ok(Self {
            pool,
            replica: replica.to_string(),
        })
    }

    async fn notify(&self, tx: &mut sqlx::PgConnection, payload: &Value) -> Result<(), StoreError> {
        sqlx::query("SELECT pg_notify($1, $2)")
            .bind(CHANNEL)
            .bind(payload.to_string())
            .execute(tx)
            .await?;
        Ok(())
    }

    /// Tells every replica's idle workers to look at the queue.
    async fn notify_queued(&self) -> Result<(), StoreError> {
        let mut c = self.pool.acquire().await?;
        self.notify(&mut c, &json!({"o": self.replica, "t": "q"}))
            .await
    }

    async fn fetch_event(&self, job: &str, id: u64) -> Option<Event> {
        let row =
            sqlx::query("SELECT kind, data FROM job_events WHERE job_id = $1 AND event_id = $2")
                .bind(job)
                .bind(id as i64)
                .fetch_optional(&self.pool)
                .await
                .ok()??;
        event_of(id, row.try_get("kind").ok()?, row.try_get("data").ok()?)
    }
}

fn event_of(id: u64, kind: String, data: String) -> Option<Event> {
    Some(Event {
        id,
        kind: events::kind_named(&kind)?,
        data: serde_json::from_str(&data).ok()?,
    })
}

/// Turns one NOTIFY payload from another replica into a note.
async fn note_of(store: &PgStore, payload: &str) -> Option<Note> {
    let v: Value = serde_json::from_str(payload).ok()?;
    if v["o"].as_str() == Some(store.replica.as_str()) {
        return None;
    }
    match v["t"].as_str()? {
        "q" => Some(Note::Queued),
        "e" => {
            let job = v["j"].as_str()?.to_string();
            let id = v["i"].as_u64()?;
            let event = match v.get("d") {
                Some(d) => Event {
                    id,
                    kind: events::kind_named(v["k"].as_str()?)?,
                    data: d.clone(),
                },
                None => store.fetch_event(&job, id).await?,
            };
            Some(Note::Event { job, event })
        }
        _ => None,
    }
}

#[async_trait]
impl JobStore for PgStore {
    async fn insert(&self, job: &JobRecord, capacity: usize) -> Result<Insert, StoreError> {
        if let Some(key) = &job.idempotency_key {
            if let Some(existing) = self.by_idempotency_key(key).await? {
                return Ok(Insert::Existing(existing));
            }
        }
        let mut tx = self.pool.begin().await?;
        // Serialises the count and the insert across replicas, so the capacity is global.
        sqlx::query("SELECT pg_advisory_xact_lock($1)")
            .bind(CAPACITY_LOCK)
            .execute(&mut *tx)
            .await?;
        let queued: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE state = 'queued' AND attempts = 0")
                .fetch_one(&mut *tx)
                .await?;
        if queued as u64 >= capacity as u64 {
            return Ok(Insert::QueueFull(queued as u64));
        }
        let r = sqlx::query(
            "INSERT INTO jobs (id, state, spec, input_points, idempotency_key, created_ms)
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(&job.id)
        .bind(job.state.as_str())
        .bind(to_json(&job.spec)?)
        .bind(job.input_points as i64)
        .bind(&job.idempotency_key)
        .bind(job.created_ms)
        .execute(&mut *tx)
        .await;
        match r {
            Ok(_) => {
                self.notify(&mut tx, &json!({"o": self.replica, "t": "q"}))
                    .await?;
                tx.commit().await?;
                Ok(Insert::New(job.clone()))
            }
            // A concurrent retry with the same key (on any replica) won the race.
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => {
                drop(tx);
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
            " FROM jobs WHERE idempotency_key = $1"
        ))
        .bind(key)
        .fetch_optional(&self.pool)
        .await?
        .as_ref()
        .map(decode)
        .transpose()
    }

    async fn get(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        sqlx::query(concat!("SELECT ", cols!(), " FROM jobs WHERE id = $1"))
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
            " FROM jobs WHERE ($1::text IS NULL OR state = $1) ORDER BY seq DESC LIMIT $2 OFFSET $3"
        ))
        .bind(state.map(JobState::as_str))
        .bind(limit as i64)
        .bind(offset as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(decode).collect()
    }

    async fn count(&self, state: JobState) -> Result<u64, StoreError> {
        let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE state = $1")
            .bind(state.as_str())
            .fetch_one(&self.pool)
            .await?;
        Ok(n as u64)
    }

    async fn claim_next(
        &self,
        now_ms: i64,
        owner: &str,
        lease_ms: i64,
    ) -> Result<Option<JobRecord>, StoreError> {
        // SKIP LOCKED: workers on every replica claim different jobs without waiting.
        let q = concat!(
            "UPDATE jobs SET state = 'running', started_ms = $1, attempts = attempts + 1, progress = 0, ",
            "lease_owner = $2, lease_until = $1 + $3 ",
            "WHERE seq = (SELECT seq FROM jobs WHERE state = 'queued' ORDER BY seq LIMIT 1 FOR UPDATE SKIP LOCKED) ",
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
            "UPDATE jobs SET lease_until = $1 WHERE state = 'running' AND lease_owner = $2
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
                    cancel_requested: r.try_get("cancel_requested")?,
                })
            })
            .collect()
    }

    async fn request_cancel(&self, id: &str) -> Result<bool, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET cancel_requested = TRUE WHERE id = $1 AND state = 'running'",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() > 0)
    }

    async fn set_progress(&self, id: &str, stage: &str, progress: f32) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE jobs SET stage = $1, progress = $2 WHERE id = $3 AND state = 'running'",
        )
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
            "UPDATE jobs SET state = $1, error_code = $2, error_message = $3, result_points = $4, ran_with = $5, finished_ms = $6,
             progress = CASE WHEN $1 = 'succeeded' THEN 1 ELSE progress END, lease_owner = NULL, lease_until = NULL
             WHERE id = $7 AND (($8::text IS NULL AND state = 'queued')
                 OR (state = 'running' AND lease_owner = $8 AND attempts = $9))",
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
        sqlx::query("DELETE FROM jobs WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    async fn requeue_at_start(&self, now_ms: i64) -> Result<u64, StoreError> {
        // Other replicas may be running jobs right now: only lapsed leases are orphans.
        self.requeue_expired(now_ms).await
    }

    async fn requeue_expired(&self, now_ms: i64) -> Result<u64, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET state = 'queued', progress = 0, lease_owner = NULL, lease_until = NULL
             WHERE state = 'running' AND lease_until < $1",
        )
        .bind(now_ms)
        .execute(&self.pool)
        .await?;
        if r.rows_affected() > 0 {
            self.notify_queued().await?;
        }
        Ok(r.rows_affected())
    }

    async fn release(&self, owner: &str) -> Result<u64, StoreError> {
        let r = sqlx::query(
            "UPDATE jobs SET state = 'queued', progress = 0, lease_owner = NULL, lease_until = NULL
             WHERE state = 'running' AND lease_owner = $1",
        )
        .bind(owner)
        .execute(&self.pool)
        .await?;
        if r.rows_affected() > 0 {
            self.notify_queued().await?;
        }
        Ok(r.rows_affected())
    }

    async fn expired(&self, before_ms: i64) -> Result<Vec<String>, StoreError> {
        let ids = sqlx::query_scalar(
            "SELECT id FROM jobs WHERE state IN ('succeeded', 'failed', 'cancelled') AND finished_ms < $1",
        )
        .bind(before_ms)
        .fetch_all(&self.pool)
        .await?;
        Ok(ids)
    }

    async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO health (k, at) VALUES (1, extract(epoch from now())::bigint)
             ON CONFLICT (k) DO UPDATE SET at = excluded.at",
        )
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    async fn append_event(&self, job: &str, event: &Event) -> Result<(), StoreError> {
        let data = event.data.to_string();
        let mut note = json!({"o": self.replica, "t": "e", "j": job, "i": event.id, "k": event.kind, "d": event.data});
        if note.to_string().len() > MAX_PAYLOAD {
            note = json!({"o": self.replica, "t": "e", "j": job, "i": event.id});
        }
        let mut tx = self.pool.begin().await?;
        // A job deleted meanwhile has no events to keep; the insert then stores nothing.
        sqlx::query(
            "INSERT INTO job_events (job_id, event_id, kind, data)
             SELECT $1, $2, $3, $4 WHERE EXISTS (SELECT 1 FROM jobs WHERE id = $1)
             ON CONFLICT DO NOTHING",
        )
        .bind(job)
        .bind(event.id as i64)
        .bind(event.kind)
        .bind(data)
        .execute(&mut *tx)
        .await?;
        self.notify(&mut tx, &note).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn events_after(
        &self,
        job: &str,
        after: Option<u64>,
    ) -> Result<Option<Vec<Event>>, StoreError> {
        let rows = sqlx::query(
            "SELECT event_id, kind, data FROM job_events WHERE job_id = $1 AND event_id > $2
             ORDER BY event_id DESC LIMIT 256",
        )
        .bind(job)
        .bind(after.map_or(-1, |a| a.min(i64::MAX as u64) as i64))
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in rows.iter().rev() {
            let id: i64 = r.try_get("event_id")?;
            let ev = event_of(id as u64, r.try_get("kind")?, r.try_get("data")?)
                .ok_or_else(|| StoreError::Corrupt(format!("event {id} of job {job}")))?;
            out.push(ev);
        }
        Ok(Some(out))
    }

    async fn listen(&self) -> Result<Option<BoxStream<'static, Note>>, StoreError> {
        let mut listener = PgListener::connect_with(&self.pool).await?;
        listener.listen(CHANNEL).await?;
        let me = PgStore {
            pool: self.pool.clone(),
            replica: self.replica.clone(),
        };
        let me = std::sync::Arc::new(me);
        let stream = listener.into_stream().filter_map(move |n| {
            let me = me.clone();
            async move {
                match n {
                    Ok(n) => note_of(&me, n.payload()).await,
                    Err(e) => {
                        // The listener reconnects on the next poll; notes sent meanwhile are
                        // lost, and followers fall back on the stored events and the job row.
                        tracing::warn!(error = %e, "lost the NOTIFY connection; reconnecting");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                        None
                    }
                }
            }
        });
        Ok(Some(stream.boxed()))
    }
}

#[cfg(test)]
#[path = "../../../../tests/common/pg.rs"]
mod test_pg;

#[cfg(test)]
mod tests {
    use super::super::contract::{self, job};
    use super::test_pg::PgServer;
    use super::*;
    use crate::service::jobs::events::JobEvent;
    use std::sync::Arc;

    #[tokio::test]
    async fn the_store_contract_holds() {
        let pg = PgServer::shared();
        let s = PgStore::open(&pg.database("contract_a"), "r")
            .await
            .unwrap();
        contract::claims_in_order_once(&s).await;
        let s = PgStore::open(&pg.database("contract_b"), "r")
            .await
            .unwrap();
        contract::lapsed_leases_requeue_and_fence_the_old_worker(&s).await;
    }

    #[tokio::test]
    async fn replicas_never_claim_one_job_twice_and_share_one_capacity() {
        let url = PgServer::shared().database("two_replicas");
        // Started together: the migrations run once under sqlx's lock.
        let (a, b) = tokio::join!(PgStore::open(&url, "a"), PgStore::open(&url, "b"));
        let (a, b) = (Arc::new(a.unwrap()), Arc::new(b.unwrap()));
        let inserts = (0..24).map(|i| {
            let s = if i % 2 == 0 { a.clone() } else { b.clone() };
            tokio::spawn(async move { s.insert(&job(&format!("j{i}"), None), 10).await.unwrap() })
        });
        let mut new = 0;
        for t in inserts {
            if matches!(t.await.unwrap(), Insert::New(_)) {
                new += 1;
            }
        }
        assert_eq!(new, 10, "the capacity holds across replicas");
        let claims = (0..4).map(|w| {
            let s = if w % 2 == 0 { a.clone() } else { b.clone() };
            tokio::spawn(async move {
                let mut got = Vec::new();
                while let Some(j) = s.claim_next(1, &format!("w{w}"), 60_000).await.unwrap() {
                    got.push(j.id);
                }
                got
            })
        });
        let mut ids = Vec::new();
        for t in claims {
            ids.extend(t.await.unwrap());
        }
        let n = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!((n, ids.len()), (10, 10), "each job claimed exactly once");
        // One idempotency key sent to both replicas at once makes one job.
        let (ja, jb) = (job("k-a", Some("same")), job("k-b", Some("same")));
        let (x, y) = tokio::join!(a.insert(&ja, 100), b.insert(&jb, 100));
        let mut kinds = [x.unwrap(), y.unwrap()].map(|r| match r {
            Insert::New(j) => ("new", j.id),
            Insert::Existing(j) => ("existing", j.id),
            Insert::QueueFull(_) => ("full", String::new()),
        });
        kinds.sort();
        assert_eq!(kinds[0].0, "existing");
        assert_eq!(kinds[1].0, "new");
        assert_eq!(kinds[0].1, kinds[1].1, "both answers name the same job");
    }

    #[tokio::test]
    async fn events_reach_the_other_replica_and_replay_from_the_store() {
        let url = PgServer::shared().database("events");
        let a = PgStore::open(&url, "a").await.unwrap();
        let b = PgStore::open(&url, "b").await.unwrap();
        let mut notes = a.listen().await.unwrap().expect("postgres fans out");
        b.insert(&job("e", None), 10).await.unwrap();
        let hub = crate::service::jobs::events::Hub::default();
        let running = hub.publish("e", 1, &JobEvent::state(JobState::Running));
        let big = JobEvent::Done {
            state: JobState::Failed,
            error: Some(JobFailure {
                code: "x".into(),
                message: "m".repeat(10_000),
            }),
        };
        let done = hub.publish("e", 1, &big);
        b.append_event("e", &running).await.unwrap();
        b.append_event("e", &done).await.unwrap();
        let mut got = Vec::new();
        while got.len() < 3 {
            let n = tokio::time::timeout(Duration::from_secs(10), notes.next())
                .await
                .expect("a note within 10 s")
                .expect("the stream goes on");
            got.push(n);
        }
        assert!(matches!(got[0], Note::Queued));
        let ids: Vec<u64> = got[1..]
            .iter()
            .map(|n| match n {
                Note::Event { job, event } if job == "e" => event.id,
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        assert_eq!(ids, [running.id, done.id]);
        match &got[2] {
            Note::Event { event, .. } => assert_eq!(
                event.data, done.data,
                "an event over the NOTIFY limit is read back from the store"
            ),
            _ => unreachable!(),
        }
        let replay = a
            .events_after("e", Some(running.id))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(replay.len(), 1);
        assert_eq!((replay[0].id, replay[0].kind), (done.id, "done"));
        // Notes a replica sent itself are not echoed back.
        a.append_event("e", &running).await.unwrap();
        assert!(
            tokio::time::timeout(Duration::from_millis(500), notes.next())
                .await
                .is_err()
        );
        a.delete("e").await.unwrap();
        assert!(a.events_after("e", None).await.unwrap().unwrap().is_empty());
    }

    #[tokio::test]
    async fn an_unreachable_server_fails_at_open_with_one_line_naming_it() {
        let url = PgServer::unreachable_url().replace("crease@", "crease:secret@");
        let e = match PgStore::open(&url, "r").await {
            Err(e) => e.to_string(),
            Ok(_) => panic!("opened a store where nothing listens"),
        };
        assert!(
            e.contains("cannot connect to postgres://crease:***@127.0.0.1"),
            "{e}"
        );
        assert!(!e.contains("secret") && !e.contains('\n'), "{e}");
    }
}
