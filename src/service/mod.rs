//! The HTTP job service (`crease serve`): upload, durable queue, CPU workers, SSE progress,
//! metrics and OpenAPI. Handlers and workers see storage only through [`store::JobStore`] and
//! [`blob::BlobStore`], so PostgreSQL and S3 implementations can replace the embedded ones.

pub mod api;
pub mod auth;
pub mod blob;
pub mod error;
pub mod events;
pub mod metrics;
pub mod store;
pub mod worker;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use thiserror::Error;
use tokio::sync::Notify;

use crate::progress::Progress;

/// Errors that stop the service from starting.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The data dir cannot be used.
    #[error("data dir {path}: {source}; pass a writable --data-dir")]
    DataDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The job store failed to open.
    #[error("job store: {0}")]
    Store(#[from] store::StoreError),
    /// The listen address is unavailable.
    #[error("cannot listen on {addr}: {source}; pick another --addr")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    /// The token file cannot be read or is empty.
    #[error("token file {path}: {message}")]
    Tokens { path: PathBuf, message: String },
    /// Metrics registration failed.
    #[error("metrics: {0}")]
    Metrics(#[from] prometheus::Error),
    /// The server stopped with an error.
    #[error("server: {0}")]
    Server(std::io::Error),
}

/// Service settings (see `crease serve --help`).
#[derive(Debug, Clone)]
pub struct Config {
    /// Listen address.
    pub addr: SocketAddr,
    /// Folder for the job database, inputs and results.
    pub data_dir: PathBuf,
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
    /// How long ended jobs and their results are kept.
    pub result_ttl: Duration,
    /// Limit on non-streaming requests.
    pub request_timeout: Duration,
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
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// Resolves on SIGINT or SIGTERM; running jobs are re-queued at the next start.
async fn shutdown_signal() {
    let int = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = int => {},
        _ = term => {},
    }
    tracing::info!("shutting down");
}

/// Opens the stores, re-queues jobs a crash left running, starts the workers and serves.
pub async fn serve(config: Config) -> Result<(), ServeError> {
    std::fs::create_dir_all(&config.data_dir).map_err(|source| ServeError::DataDir {
        path: config.data_dir.clone(),
        source,
    })?;
    let store = Arc::new(store::SqliteStore::open(&config.data_dir).await?);
    let blobs = Arc::new(blob::LocalBlobs::open(&config.data_dir).map_err(|source| {
        ServeError::DataDir {
            path: config.data_dir.clone(),
            source,
        }
    })?);
    let requeued = store::JobStore::requeue_running(store.as_ref()).await?;
    if requeued > 0 {
        tracing::warn!(
            requeued,
            "re-queued jobs that were running when the service stopped"
        );
    }
    let app = Arc::new(App {
        store,
        blobs,
        hub: events::Hub::default(),
        metrics: metrics::Metrics::new()?,
        wake: Notify::new(),
        running: Mutex::new(HashMap::new()),
        config: config.clone(),
    });
    worker::refresh_queue_depth(&app).await;
    for n in 0..config.workers {
        tokio::spawn(worker::run(app.clone(), n));
    }
    tokio::spawn(worker::reaper(app.clone()));
    let listener = tokio::net::TcpListener::bind(config.addr)
        .await
        .map_err(|source| ServeError::Bind {
            addr: config.addr,
            source,
        })?;
    let local = listener.local_addr().map_err(ServeError::Server)?;
    // Tests and scripts read this line to find the port when --addr ends in :0.
    println!("crease listening on http://{local}");
    tracing::info!(%local, workers = config.workers, "serving");
    let router = api::router(app);
    axum::serve(listener, router.into_make_service())
        .with_graceful_shutdown(shutdown_signal())
        .await
        .map_err(ServeError::Server)
}
