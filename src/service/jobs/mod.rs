//! The job side of the service: the store and blob traits with their implementations, the
//! event hub, metrics, and the workers. Knows nothing of HTTP.

pub mod blob;
pub mod events;
pub mod intake;
pub mod job;
pub mod lifecycle;
pub mod metrics;
pub mod object_blobs;
pub mod store;
pub mod worker;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::Notify;

use crate::core::progress::Progress;

/// Service settings (see `crease serve --help`).
#[derive(Debug, Clone)]
pub struct Config {
    /// Listen address.
    pub addr: SocketAddr,
    /// Folder for the job database, inputs and results.
    pub data_dir: PathBuf,
    /// `--store`: `sqlite://PATH` or `postgres://…`; `None` keeps `jobs.sqlite` in the data dir.
    pub store: Option<String>,
    /// This process's name in leases and notes (unique per replica).
    pub replica: String,
    /// How long a running job's lease lasts without a heartbeat.
    pub lease: Duration,
    /// `--blobs`: `file://DIR` or `s3://BUCKET/PREFIX`; `None` keeps blobs in the data dir.
    pub blobs: Option<String>,
    /// Concurrent jobs (0 = accept only, for API-only replicas).
    pub workers: usize,
    /// Queued jobs beyond which uploads get 429.
    pub queue_capacity: usize,
    /// Largest accepted upload, bytes.
    pub max_upload_bytes: u64,
    /// Largest accepted cloud, points.
    pub max_points: usize,
    /// Wall-time limit of one job.
    pub job_timeout: Duration,
    /// Points per tile of a one-stage upsample job (its input is read and upsampled tile by
    /// tile, in flat memory, when it holds more and carries normals); 0 reads it whole.
    pub upsample_tile: u64,
    /// How long ended jobs and their results are kept.
    pub result_ttl: Duration,
    /// Limit on non-streaming requests.
    pub request_timeout: Duration,
    /// Most unread request-body bytes read and discarded so an early answer stays readable.
    pub drain_max_bytes: u64,
    /// Longest time spent draining an unread request body.
    pub drain_timeout: Duration,
    /// Accepted bearer tokens; empty = no auth.
    pub tokens: Vec<String>,
    /// Whether /healthz and /readyz need a token.
    pub auth_health: bool,
    /// Whether /metrics needs a token.
    pub auth_metrics: bool,
}

/// Shared state of the API and the workers.
pub struct App {
    /// Settings.
    pub config: Config,
    /// Job records.
    pub store: Arc<dyn store::JobStore>,
    /// Inputs and results.
    pub blobs: Arc<dyn blob::BlobStore>,
    /// SSE channels.
    pub hub: events::Hub,
    /// Metric handles.
    pub metrics: metrics::Metrics,
    /// Wakes idle workers when a job is queued.
    pub wake: Notify,
    /// Cancellation handles of running jobs.
    pub running: Mutex<HashMap<String, Progress>>,
    /// Cancelled when the service begins to stop: workers stop claiming, event streams end
    /// (clients resume on another replica with Last-Event-ID).
    pub shutdown: tokio_util::sync::CancellationToken,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}
