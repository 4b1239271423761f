//! The blob store for job inputs and results: a trait, and the local-filesystem implementation
//! under the data dir; `object_blobs` has the S3 one behind the same trait.
//! Keys are built only from server-generated job ids, never from request text.

use std::path::{Path, PathBuf};

use async_trait::async_trait;
use thiserror::Error;

/// Errors from the blob store.
#[derive(Debug, Error)]
pub enum BlobError {
    /// A file operation failed.
    #[error("blob {key}: {source}")]
    Io {
        /// The blob key.
        key: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The object store answered with an error (missing bucket, wrong credentials, ...).
    #[error("object store {url}: {message}")]
    Remote {
        /// The store's URL.
        url: String,
        /// What it said.
        message: String,
    },
    /// The `--blobs` URL is not usable.
    #[error("--blobs {0}")]
    Config(String),
}

/// A blob's bytes as a stream of chunks.
pub type ByteStream = futures::stream::BoxStream<'static, Result<bytes::Bytes, std::io::Error>>;

/// What a blob holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlobKind {
    /// The uploaded cloud, as canonical binary PLY.
    Input,
    /// The pipeline's output: a cloud, or an edge graph, as binary PLY.
    Result,
    /// An edge-graph result as OBJ polylines.
    GraphObj,
}

/// A blob's key: its kind and the job's UUID.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BlobKey {
    kind: BlobKind,
    job: uuid::Uuid,
}

impl BlobKey {
    /// The key of `kind` for job `job`.
    pub fn new(kind: BlobKind, job: uuid::Uuid) -> Self {
        Self { kind, job }
    }

    /// The blob's path under the store's root, e.g. `results/<uuid>.ply`.
    pub fn relative(&self) -> String {
        self.rel()
    }

    fn rel(&self) -> String {
        let (dir, ext) = match self.kind {
            BlobKind::Input => ("inputs", "ply"),
            BlobKind::Result => ("results", "ply"),
            BlobKind::GraphObj => ("results", "obj"),
        };
        format!("{dir}/{}.{ext}", self.job.as_hyphenated())
    }
}

/// Storage of job files.
#[async_trait]
pub trait BlobStore: Send + Sync {
    /// Moves the local file `src` into the store under `key`, durably.
    async fn put_file(&self, key: &BlobKey, src: &Path) -> Result<(), BlobError>;
    /// Reads the blob `key`.
    async fn get(&self, key: &BlobKey) -> Result<Vec<u8>, BlobError>;
    /// Streams the blob `key` in chunks, for downloads that need not hold it whole.
    async fn stream(&self, key: &BlobKey) -> Result<ByteStream, BlobError>;
    /// Removes the blob `key` if present.
    async fn delete(&self, key: &BlobKey) -> Result<(), BlobError>;
    /// A local folder for staging uploads and results before `put_file`.
    fn staging(&self) -> &Path;
    /// Checks that the store accepts writes.
    async fn ping(&self) -> Result<(), BlobError>;
}

/// Blobs as files under `DIR/blobs`.
pub struct LocalBlobs {
    root: PathBuf,
    staging: PathBuf,
}

impl LocalBlobs {
    /// Creates the folders under `dir`.
    pub fn open(dir: &Path) -> std::io::Result<Self> {
        let root = dir.join("blobs");
        let staging = dir.join("staging");
        for d in [root.join("inputs"), root.join("results"), staging.clone()] {
            std::fs::create_dir_all(d)?;
        }
        Ok(Self { root, staging })
    }
}

async fn sync_dir(dir: &Path) -> std::io::Result<()> {
    tokio::fs::File::open(dir).await?.sync_all().await
}

#[async_trait]
impl BlobStore for LocalBlobs {
    async fn put_file(&self, key: &BlobKey, src: &Path) -> Result<(), BlobError> {
        let err = |source| BlobError::Io {
            key: key.rel(),
            source,
        };
        let dst = self.root.join(key.rel());
        tokio::fs::File::open(src)
            .await
            .map_err(err)?
            .sync_all()
            .await
            .map_err(err)?;
        tokio::fs::rename(src, &dst).await.map_err(err)?;
        if let Some(parent) = dst.parent() {
            sync_dir(parent).await.map_err(err)?;
        }
        Ok(())
    }

    async fn get(&self, key: &BlobKey) -> Result<Vec<u8>, BlobError> {
        tokio::fs::read(self.root.join(key.rel()))
            .await
            .map_err(|source| BlobError::Io {
                key: key.rel(),
                source,
            })
    }

    async fn stream(&self, key: &BlobKey) -> Result<ByteStream, BlobError> {
        let f = tokio::fs::File::open(self.root.join(key.rel()))
            .await
            .map_err(|source| BlobError::Io {
                key: key.rel(),
                source,
            })?;
        Ok(Box::pin(tokio_util::io::ReaderStream::with_capacity(
            f,
            1 << 16,
        )))
    }

    async fn delete(&self, key: &BlobKey) -> Result<(), BlobError> {
        match tokio::fs::remove_file(self.root.join(key.rel())).await {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(BlobError::Io {
                key: key.rel(),
                source: e,
            }),
            _ => Ok(()),
        }
    }

    fn staging(&self) -> &Path {
        &self.staging
    }

    async fn ping(&self) -> Result<(), BlobError> {
        let p = self.staging.join(".ping");
        let err = |source| BlobError::Io {
            key: ".ping".into(),
            source,
        };
        tokio::fs::write(&p, b"ok").await.map_err(err)?;
        tokio::fs::remove_file(&p).await.map_err(err)
    }
}
