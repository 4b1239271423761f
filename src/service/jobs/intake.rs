//! Accepting an upload: decode the staged file with the shared codec, validate it against the
//! limits, store it as canonical binary PLY, and record the queued job. The 202 is sent only
//! after all of this, so an accepted job is durable.

use std::path::PathBuf;

use thiserror::Error;

use super::blob::{BlobKey, BlobKind};
use super::store::{Insert, JobRecord, JobSpec, JobState, StoreError};
use super::{lifecycle, now_ms, App};
use crate::core::cloud::NonFinitePolicy;
use crate::io::{self, BinLayout, Format};

/// Picks a cloud format from a file's first bytes.
pub type Sniff = Box<dyn FnOnce(&[u8]) -> Format + Send>;

/// An upload staged on local disk, with what the client said about it.
pub struct Upload {
    /// The staged file (the caller removes it).
    pub staged: PathBuf,
    /// Picks the format from the file's first bytes (and whatever the caller knows).
    pub sniff: Sniff,
    /// Record layout of `.bin` uploads.
    pub layout: BinLayout,
    /// The validated pipeline.
    pub spec: JobSpec,
    /// The client's Idempotency-Key.
    pub idempotency_key: Option<String>,
}

/// Why an upload was not accepted.
#[derive(Debug, Error)]
pub enum IntakeError {
    /// The file is not a usable cloud.
    #[error("{0}")]
    InvalidCloud(String),
    /// The cloud has more points than the service accepts.
    #[error("{0}")]
    TooLarge(String),
    /// The queue holds this many jobs, at or over its capacity.
    #[error("the queue is full ({0} jobs)")]
    QueueFull(u64),
    /// Local staging or the blob store failed.
    #[error("{0}")]
    Internal(String),
    /// The job store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Decodes, validates and stores the upload, then records the job if the queue has room (see
/// [`lifecycle::submit`]); returns the stored job.
pub async fn accept(app: &App, up: Upload) -> Result<JobRecord, IntakeError> {
    let id = uuid::Uuid::new_v4();
    let input = app.blobs.staging().join(format!("input-{id}.ply"));
    let (max_points, layout, src, dst) = (
        app.config.max_points,
        up.layout,
        up.staged.clone(),
        input.clone(),
    );
    let sniff = up.sniff;
    let points = tokio::task::spawn_blocking(move || -> Result<usize, IntakeError> {
        let staging = |e: std::io::Error| IntakeError::Internal(format!("staging: {e}"));
        let data = std::fs::read(&src).map_err(staging)?;
        let fmt = sniff(&data[..data.len().min(8)]);
        let mut cloud = io::decode_cloud(fmt, &data, layout)
            .map_err(|e| IntakeError::InvalidCloud(format!("{fmt:?} upload: {e}")))?;
        cloud
            .validate(NonFinitePolicy::Error)
            .map_err(|e| IntakeError::InvalidCloud(e.to_string()))?;
        if cloud.is_empty() {
            return Err(IntakeError::InvalidCloud("the cloud has no points".into()));
        }
        if cloud.len() > max_points {
            return Err(IntakeError::TooLarge(format!(
                "the cloud has {} points, over the limit of {max_points} (--max-points)",
                cloud.len()
            )));
        }
        std::fs::write(&dst, io::ply::to_bytes(&cloud, false)).map_err(staging)?;
        Ok(cloud.len())
    })
    .await
    .map_err(|e| IntakeError::Internal(e.to_string()));
    let stored = async {
        let points = points??;
        app.blobs
            .put_file(&BlobKey::new(BlobKind::Input, id), &input)
            .await
            .map_err(|e| IntakeError::Internal(e.to_string()))?;
        let job = JobRecord {
            id: id.to_string(),
            state: JobState::Queued,
            spec: up.spec,
            stage: None,
            progress: 0.0,
            input_points: points as u64,
            result_points: None,
            ran_with: None,
            error: None,
            idempotency_key: up.idempotency_key,
            created_ms: now_ms(),
            started_ms: None,
            finished_ms: None,
            attempts: 0,
        };
        match lifecycle::submit(app, &job).await? {
            Insert::New(j) | Insert::Existing(j) => Ok(j),
            Insert::QueueFull(n) => Err(IntakeError::QueueFull(n)),
        }
    }
    .await;
    let _ = tokio::fs::remove_file(&input).await;
    stored
}
