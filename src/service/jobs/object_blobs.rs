//! The blob store through `object_store`: an S3-compatible bucket (`--blobs s3://BUCKET/PREFIX`;
//! endpoint, region and credentials from the usual `AWS_*` variables) or a local folder
//! (`--blobs file://DIR`, the data dir's layout, with fsync). Uploads above 8 MiB go up as
//! multipart uploads; an object is complete (readable) only once its upload finished, so a job
//! row never points at half a blob.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use async_trait::async_trait;
use object_store::aws::AmazonS3Builder;
use object_store::local::LocalFileSystem;
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload, WriteMultipart};
use tokio::io::AsyncReadExt;

use super::blob::{BlobError, BlobKey, BlobStore, ByteStream};

/// Parts of a multipart upload.
const PART: usize = 8 << 20;

/// Blobs in an object store (a bucket under a key prefix, or a local folder); uploads stage in a
/// local folder.
pub struct ObjectBlobs {
    bucket: Arc<dyn ObjectStore>,
    prefix: String,
    url: String,
    staging: PathBuf,
}

fn remote(url: &str, e: object_store::Error) -> BlobError {
    // The first line only: object_store errors carry whole HTTP bodies.
    let msg = e.to_string();
    let line = msg.lines().next().unwrap_or("");
    // S3 appends its XML error document; the status before it says enough.
    let line = line.split(": <?xml").next().unwrap_or(line);
    BlobError::Remote {
        url: url.to_string(),
        message: line.to_string(),
    }
}

impl ObjectBlobs {
    /// Connects to `s3://BUCKET/PREFIX` with the `AWS_*` environment; `staging` is a local
    /// folder for uploads in flight.
    pub fn open(url: &str, staging: PathBuf) -> Result<Self, BlobError> {
        let parsed = url::Url::parse(url).map_err(|e| BlobError::Config(format!("{url}: {e}")))?;
        if parsed.scheme() != "s3" || parsed.host_str().unwrap_or("").is_empty() {
            return Err(BlobError::Config(format!(
                "{url}: expected s3://BUCKET/PREFIX (or file://DIR for local files)"
            )));
        }
        let store = AmazonS3Builder::from_env()
            .with_url(url)
            .build()
            .map_err(|e| BlobError::Config(format!("{url}: {}", first_line(&e))))?;
        std::fs::create_dir_all(&staging).map_err(|source| BlobError::Io {
            key: staging.display().to_string(),
            source,
        })?;
        Ok(Self {
            bucket: Arc::new(store),
            prefix: parsed.path().trim_matches('/').to_string(),
            url: url.to_string(),
            staging,
        })
    }

    /// Keeps blobs in `DIR/blobs/` (the layout of the data dir) for `file://DIR`, through
    /// object_store's local filesystem with fsync on, so a stored blob survives a power cut.
    pub fn open_local(dir: &Path, staging: PathBuf) -> Result<Self, BlobError> {
        let url = format!("file://{}", dir.display());
        let root = dir.join("blobs");
        for d in [root.clone(), staging.clone()] {
            std::fs::create_dir_all(&d).map_err(|source| BlobError::Io {
                key: d.display().to_string(),
                source,
            })?;
        }
        let store = LocalFileSystem::new_with_prefix(&root)
            .map_err(|e| BlobError::Config(format!("{url}: {}", first_line(&e))))?
            .with_fsync(true);
        Ok(Self {
            bucket: Arc::new(store),
            prefix: String::new(),
            url,
            staging,
        })
    }

    fn path(&self, key: &BlobKey) -> ObjectPath {
        let rel = key.relative();
        if self.prefix.is_empty() {
            ObjectPath::from(rel)
        } else {
            ObjectPath::from(format!("{}/{rel}", self.prefix))
        }
    }
}

fn first_line(e: &dyn std::fmt::Display) -> String {
    e.to_string().lines().next().unwrap_or("").to_string()
}

#[async_trait]
impl BlobStore for ObjectBlobs {
    async fn put_file(&self, key: &BlobKey, src: &Path) -> Result<(), BlobError> {
        let io = |source| BlobError::Io {
            key: key.relative(),
            source,
        };
        let path = self.path(key);
        let len = tokio::fs::metadata(src).await.map_err(io)?.len();
        if len as usize <= PART {
            let bytes = tokio::fs::read(src).await.map_err(io)?;
            self.bucket
                .put(&path, PutPayload::from(bytes))
                .await
                .map_err(|e| remote(&self.url, e))?;
        } else {
            let upload = self
                .bucket
                .put_multipart(&path)
                .await
                .map_err(|e| remote(&self.url, e))?;
            let mut w = WriteMultipart::new_with_chunk_size(upload, PART);
            let mut f = tokio::fs::File::open(src).await.map_err(io)?;
            let mut buf = vec![0u8; 1 << 20];
            loop {
                let n = f.read(&mut buf).await.map_err(io)?;
                if n == 0 {
                    break;
                }
                // Bounded memory: at most a few parts in flight.
                w.wait_for_capacity(2)
                    .await
                    .map_err(|e| remote(&self.url, e))?;
                w.write(&buf[..n]);
            }
            w.finish().await.map_err(|e| remote(&self.url, e))?;
        }
        // The staged copy is no longer needed once the object is complete.
        let _ = tokio::fs::remove_file(src).await;
        Ok(())
    }

    async fn get(&self, key: &BlobKey) -> Result<Vec<u8>, BlobError> {
        let r = self
            .bucket
            .get(&self.path(key))
            .await
            .map_err(|e| remote(&self.url, e))?;
        let b = r.bytes().await.map_err(|e| remote(&self.url, e))?;
        Ok(b.to_vec())
    }

    async fn stream(&self, key: &BlobKey) -> Result<ByteStream, BlobError> {
        use futures::StreamExt;
        let r = self
            .bucket
            .get(&self.path(key))
            .await
            .map_err(|e| remote(&self.url, e))?;
        Ok(r.into_stream()
            .map(|c| c.map_err(std::io::Error::other))
            .boxed())
    }

    async fn delete(&self, key: &BlobKey) -> Result<(), BlobError> {
        match self.bucket.delete(&self.path(key)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(remote(&self.url, e)),
        }
    }

    fn staging(&self) -> &Path {
        &self.staging
    }

    async fn ping(&self) -> Result<(), BlobError> {
        let p = if self.prefix.is_empty() {
            ObjectPath::from(".ping")
        } else {
            ObjectPath::from(format!("{}/.ping", self.prefix))
        };
        let hint = |e| match remote(&self.url, e) {
            BlobError::Remote { url, message } => BlobError::Remote {
                url,
                message: format!(
                    "{message}; check that the bucket exists and AWS_ENDPOINT, AWS_REGION \
                     and the credentials"
                ),
            },
            other => other,
        };
        self.bucket
            .put(&p, PutPayload::from_static(b"ok"))
            .await
            .map_err(hint)?;
        self.bucket
            .delete(&p)
            .await
            .map_err(|e| remote(&self.url, e))
    }
}
