//! The HTTP job service (`crease serve`): upload, durable queue, CPU workers, SSE progress,
//! metrics and OpenAPI. Handlers and workers see storage only through [`store::JobStore`] and
//! [`blob::BlobStore`], so PostgreSQL and S3 implementations can replace the embedded ones.

pub mod http;
pub mod jobs;

pub use http::api::{openapi, write_openapi};
pub use jobs::{now_ms, App, Config};

use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use thiserror::Error;
use tokio::sync::Notify;

use jobs::{blob, events, metrics, object_blobs, store, worker};

/// Errors that stop the service from starting.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The data dir cannot be used.
    #[error("data dir {path}: {source}; pass a writable --data-dir")]
    DataDir {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The job store failed to open.
    #[error("job store: {0}")]
    Store(#[from] store::StoreError),
    /// The listen address is unavailable.
    #[error("cannot listen on {addr}: {source}; pick another --addr")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The blob store cannot be used (bad URL, missing bucket, wrong credentials).
    #[error("blob store: {0}")]
    Blobs(#[from] blob::BlobError),
    /// Metrics registration failed.
    #[error("metrics: {0}")]
    Metrics(#[from] prometheus::Error),
    /// The server stopped with an error.
    #[error("server: {0}")]
    Server(std::io::Error),
}

/// Resolves on SIGINT or SIGTERM; running jobs then go back to the queue.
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

/// The blob store `--blobs` names, checked with a write and a delete before serving.
async fn open_blobs(config: &Config) -> Result<Arc<dyn blob::BlobStore>, ServeError> {
    let local = |dir: &std::path::Path| {
        blob::LocalBlobs::open(dir).map_err(|source| ServeError::DataDir {
            path: dir.to_path_buf(),
            source,
        })
    };
    let blobs: Arc<dyn blob::BlobStore> = match config.blobs.as_deref() {
        None => Arc::new(local(&config.data_dir)?),
        Some(u) if u.starts_with("file://") => Arc::new(object_blobs::ObjectBlobs::open_local(
            std::path::Path::new(&u["file://".len()..]),
            config.data_dir.join("staging"),
        )?),
        Some(u) => Arc::new(object_blobs::ObjectBlobs::open(
            u,
            config.data_dir.join("staging"),
        )?),
    };
    blobs.ping().await?;
    Ok(blobs)
}

/// Opens the stores, re-queues jobs a crash left running, starts the workers and serves.
pub async fn serve(config: Config) -> Result<(), ServeError> {
    std::fs::create_dir_all(&config.data_dir).map_err(|source| ServeError::DataDir {
        path: config.data_dir.clone(),
        source,
    })?;
    let store = store::open(config.store.as_deref(), &config.data_dir, &config.replica).await?;
    let blobs = open_blobs(&config).await?;
    let notes = store.listen().await?;
    let app = Arc::new(App {
        store,
        blobs,
        hub: events::Hub::default(),
        metrics: metrics::Metrics::new(config.queue_capacity, config.workers)?,
        wake: Notify::new(),
        running: Mutex::new(HashMap::new()),
        shutdown: tokio_util::sync::CancellationToken::new(),
        config: config.clone(),
    });
    jobs::lifecycle::requeue_at_start(&app).await?;
    if let Some(notes) = notes {
        tokio::spawn(worker::listener(app.clone(), notes));
    }
    for n in 0..config.workers {
        tokio::spawn(worker::run(app.clone(), n));
    }
    tokio::spawn(worker::heartbeat(app.clone()));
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
    tracing::info!(%local, workers = config.workers, replica = %config.replica, "serving");
    let router = http::api::router(app.clone());
    let stopping = app.shutdown.clone();
    let served = axum::serve(listener, router.into_make_service())
        .with_graceful_shutdown(async move {
            shutdown_signal().await;
            stopping.cancel();
        })
        .await
        .map_err(ServeError::Server);
    jobs::lifecycle::stop(&app).await;
    served
}
