//! `crease serve`: the HTTP job service.

use std::path::PathBuf;

use clap::Args;

use super::CliError;
use crate::service::Config;

/// Settings of `crease serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Listen address (port 0 picks a free port; the chosen one is printed).
    #[arg(long, default_value = "127.0.0.1:8080", env = "CREASE_ADDR")]
    pub addr: std::net::SocketAddr,
    /// Folder for the job database, inputs and results.
    #[arg(long, default_value = "crease-data", env = "CREASE_DATA_DIR")]
    pub data_dir: PathBuf,
    /// Where jobs are recorded: sqlite://PATH (default: jobs.sqlite in the data dir; one
    /// replica) or postgres://USER:PASSWORD@HOST:PORT/DB (many replicas).
    #[arg(long, env = "CREASE_STORE")]
    pub store: Option<String>,
    /// This replica's name in job leases (default: $HOSTNAME, the process id and a random
    /// suffix); must differ between replicas.
    #[arg(long, env = "CREASE_REPLICA_ID")]
    pub replica_id: Option<String>,
    /// Seconds a running job's lease lasts without a heartbeat; a replica that dies loses its
    /// jobs to the others after this long.
    #[arg(long, default_value_t = 30, env = "CREASE_LEASE_SECS")]
    pub lease_secs: u64,
    /// Where inputs and results live: file://DIR (default: the data dir) or
    /// s3://BUCKET/PREFIX (endpoint, region and keys from the AWS_* variables).
    #[arg(long, env = "CREASE_BLOBS")]
    pub blobs: Option<String>,
    /// Concurrent jobs (default: cores; 0 accepts jobs without running them).
    #[arg(long, env = "CREASE_WORKERS")]
    pub workers: Option<usize>,
    /// Queued jobs beyond which uploads get 429.
    #[arg(long, default_value_t = 64, env = "CREASE_QUEUE_CAPACITY")]
    pub queue_capacity: usize,
    /// Largest upload, bytes.
    #[arg(long, default_value_t = 1 << 30, env = "CREASE_MAX_UPLOAD_BYTES")]
    pub max_upload_bytes: u64,
    /// Largest cloud, points.
    #[arg(long, default_value_t = 20_000_000, env = "CREASE_MAX_POINTS")]
    pub max_points: usize,
    /// Wall-time limit per job, seconds.
    #[arg(long, default_value_t = 3600, env = "CREASE_JOB_TIMEOUT")]
    pub job_timeout: u64,
    /// Points per tile of a one-stage upsample job: an input with normals and more points is
    /// read and upsampled tile by tile, in flat memory (same result); 0 reads it whole.
    #[arg(long, default_value_t = crate::pipeline::tiled::TILE_POINTS, env = "CREASE_UPSAMPLE_TILE")]
    pub upsample_tile: u64,
    /// How long ended jobs and results are kept, seconds.
    #[arg(long, default_value_t = 86_400, env = "CREASE_RESULT_TTL")]
    pub result_ttl: u64,
    /// Limit on non-streaming requests (uploads included), seconds.
    #[arg(long, default_value_t = 600, env = "CREASE_REQUEST_TIMEOUT")]
    pub request_timeout: u64,
    /// Bytes of an unread upload read and discarded after an early answer (413, 429, 401,
    /// 400), so that clients that send the whole body first still read the answer.
    #[arg(long, default_value_t = 64 << 20, env = "CREASE_DRAIN_MAX_BYTES")]
    pub drain_max_bytes: u64,
    /// Longest time spent draining an unread upload, seconds.
    #[arg(long, default_value_t = 10, env = "CREASE_DRAIN_TIMEOUT")]
    pub drain_timeout: u64,
    /// File with one bearer token per line; enables auth.
    #[arg(long, env = "CREASE_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Also require a token for /healthz and /readyz.
    #[arg(long)]
    pub auth_health: bool,
    /// Also require a token for /metrics.
    #[arg(long)]
    pub auth_metrics: bool,
}

/// `$HOSTNAME-PID-XXXX`: a pod's name is its hostname; the suffix tells restarts apart.
fn default_replica() -> String {
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "crease".into());
    let tag = uuid::Uuid::new_v4().simple().to_string();
    format!("{host}-{}-{}", std::process::id(), &tag[..4])
}

fn serve_config(a: ServeArgs) -> Result<Config, CliError> {
    let mut tokens: Vec<String> = std::env::var("CREASE_TOKENS")
        .unwrap_or_default()
        .split(',')
        .map(|t| t.trim().to_string())
        .filter(|t| !t.is_empty())
        .collect();
    if let Some(f) = &a.token_file {
        let text = std::fs::read_to_string(f)
            .map_err(|e| CliError::Usage(format!("token file {}: {e}", f.display())))?;
        let before = tokens.len();
        tokens.extend(
            text.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with('#'))
                .map(String::from),
        );
        if tokens.len() == before {
            return Err(CliError::Usage(format!(
                "token file {} holds no tokens",
                f.display()
            )));
        }
    }
    let secs = std::time::Duration::from_secs;
    Ok(Config {
        addr: a.addr,
        data_dir: a.data_dir,
        store: a.store,
        replica: a.replica_id.unwrap_or_else(default_replica),
        lease: secs(a.lease_secs.max(1)),
        blobs: a.blobs,
        workers: a
            .workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        queue_capacity: a.queue_capacity,
        max_upload_bytes: a.max_upload_bytes,
        max_points: a.max_points,
        job_timeout: secs(a.job_timeout.max(1)),
        upsample_tile: a.upsample_tile,
        result_ttl: secs(a.result_ttl),
        request_timeout: secs(a.request_timeout.max(1)),
        drain_max_bytes: a.drain_max_bytes,
        drain_timeout: secs(a.drain_timeout),
        tokens,
        auth_health: a.auth_health,
        auth_metrics: a.auth_metrics,
    })
}

/// Starts the service and serves until SIGINT or SIGTERM.
pub fn run(a: ServeArgs) -> Result<(), CliError> {
    let config = serve_config(a)?;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Service(e.to_string()))?;
    rt.block_on(crate::service::serve(config))
        .map_err(|e| CliError::Service(e.to_string()))
}
