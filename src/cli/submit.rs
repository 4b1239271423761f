//! `crease submit`: the CI client. Uploads a cloud, follows the job's SSE stream with a
//! progress bar, and downloads the result. Exit code 0 only when the job succeeded.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

use eventsource_stream::Eventsource;
use futures::StreamExt;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;
use thiserror::Error;

use crate::io::{format_of, BinLayout, Format};

/// Why a submission did not succeed.
#[derive(Debug, Error)]
pub enum SubmitError {
    /// The local input or arguments are unusable.
    #[error("{0}")]
    Input(String),
    /// The server refused the request.
    #[error("server refused ({status}, {code}): {message}")]
    Rejected {
        /// HTTP status.
        status: u16,
        /// Stable error code.
        code: String,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// The job ran and did not succeed.
    #[error("job {id} {state}: {message}")]
    JobFailed {
        /// Job id.
        id: String,
        /// The state it ended in.
        state: String,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// The server could not be reached or broke off.
    #[error("{0}")]
    Connection(String),
    /// The server stayed busy (429/503) or unreachable for the whole `--wait`.
    #[error("gave up after waiting {waited}: {last}; raise --wait or retry later")]
    GaveUp {
        /// How long it waited, e.g. `10m`.
        waited: String,
        /// The last answer, e.g. `429 queue-full`.
        last: String,
    },
}

impl SubmitError {
    /// 2 for bad input or a refused request, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            SubmitError::Input(_) => 2,
            SubmitError::Rejected { status, .. }
                if (400..500).contains(status) && *status != 429 =>
            {
                2
            }
            _ => 1,
        }
    }
}

/// Arguments of `crease submit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud (.ply, .bin, .xyz, .las, .laz, .e57).
    input: PathBuf,
    /// Service base URL.
    #[arg(long, env = "CREASE_SERVER")]
    server: String,
    /// Stage names separated by commas (e.g. normals,project) or a JSON job spec file.
    #[arg(long)]
    pipeline: String,
    /// Where to write the result (.ply, .bin, .xyz, .las, .laz).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Bearer token.
    #[arg(long, env = "CREASE_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Record layout of a .bin input.
    #[arg(long, value_enum, default_value_t = BinLayout::Xyz)]
    layout: BinLayout,
    /// Idempotency key; a retry with the same key reuses the job (default: a new random key,
    /// sent on every retry of this upload).
    #[arg(long)]
    idempotency_key: Option<String>,
    /// How long to wait out a busy server (429, 503) or a lost connection before giving up.
    #[arg(long, default_value = "10m", value_parser = humantime::parse_duration)]
    wait: Duration,
}

/// Runs `crease submit`.
pub fn run_command(a: Args, quiet: bool) -> Result<(), crate::cli::CliError> {
    let opts = SubmitOptions {
        input: a.input,
        server: a.server,
        pipeline: a.pipeline,
        output: a.output,
        token: a.token,
        layout: a.layout,
        idempotency_key: a.idempotency_key,
        wait: a.wait,
        quiet,
    };
    run(opts)?;
    Ok(())
}

/// What to submit and where.
#[derive(Debug, Clone)]
pub struct SubmitOptions {
    /// Input cloud.
    pub input: PathBuf,
    /// Server base URL, e.g. http://127.0.0.1:8080.
    pub server: String,
    /// Stage names separated by commas, or a path to a JSON job spec.
    pub pipeline: String,
    /// Where to write the result (format by extension), if anywhere.
    pub output: Option<PathBuf>,
    /// Bearer token.
    pub token: Option<String>,
    /// Record layout of a `.bin` input.
    pub layout: BinLayout,
    /// Idempotency key (retries with the same key reuse the job); a random one when absent.
    pub idempotency_key: Option<String>,
    /// How long to wait out 429/503 answers and lost connections before giving up.
    pub wait: Duration,
    /// No progress bar.
    pub quiet: bool,
}

fn conn(e: impl std::fmt::Display) -> SubmitError {
    SubmitError::Connection(format!("cannot reach the server: {e}"))
}

async fn refused(res: reqwest::Response) -> SubmitError {
    let status = res.status().as_u16();
    let body: Value = res.json().await.unwrap_or(Value::Null);
    SubmitError::Rejected {
        status,
        code: body["code"].as_str().unwrap_or("unknown").to_string(),
        message: body["detail"].as_str().unwrap_or("no details").to_string(),
    }
}

/// Longest pause between two upload attempts.
const MAX_BACKOFF: Duration = Duration::from_secs(60);

/// Sends the upload until it is accepted (202), waiting out 429 and 503 answers (at least
/// their `Retry-After`) and connection errors with jittered exponential backoff, for at most
/// `wait`. Other answers end it at once.
async fn upload(
    request: impl Fn() -> Result<reqwest::RequestBuilder, SubmitError>,
    wait: Duration,
) -> Result<reqwest::Response, SubmitError> {
    use rand::{Rng, SeedableRng};
    let start = std::time::Instant::now();
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
        ^ u64::from(std::process::id());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut backoff = Duration::from_secs(1);
    loop {
        let (why, retry_after) = match request()?.send().await {
            Ok(res) if res.status().as_u16() == 202 => return Ok(res),
            Ok(res) if matches!(res.status().as_u16(), 429 | 503) => {
                let after = res
                    .headers()
                    .get(reqwest::header::RETRY_AFTER)
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.trim().parse::<u64>().ok())
                    .map(Duration::from_secs);
                let status = res.status().as_u16();
                let body: Value = res.json().await.unwrap_or(Value::Null);
                let code = body["code"].as_str().unwrap_or("busy").to_string();
                (format!("server busy ({status} {code})"), after)
            }
            Ok(res) => return Err(refused(res).await),
            Err(e) => (format!("connection error: {e}"), None),
        };
        let left = wait.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Err(SubmitError::GaveUp {
                waited: humantime::format_duration(wait).to_string(),
                last: why,
            });
        }
        let pause = retry_after
            .unwrap_or_default()
            .max(backoff)
            .mul_f64(rng.random_range(1.0..1.25))
            .min(left);
        eprintln!(
            "crease submit: {why}; retrying in {:.1} s ({} left of --wait)",
            pause.as_secs_f64(),
            humantime::format_duration(Duration::from_secs(left.as_secs()))
        );
        tokio::time::sleep(pause).await;
        backoff = (backoff * 2).min(MAX_BACKOFF);
    }
}

/// Runs a submission to the end; returns the job id when it succeeded.
pub fn run(opts: SubmitOptions) -> Result<String, SubmitError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| SubmitError::Connection(e.to_string()))?;
    rt.block_on(submit(opts))
}

async fn submit(opts: SubmitOptions) -> Result<String, SubmitError> {
    let base = opts.server.trim_end_matches('/').to_string();
    let client = reqwest::Client::builder()
        .connect_timeout(Duration::from_secs(10))
        .build()
        .map_err(conn)?;
    let auth = |r: reqwest::RequestBuilder| match &opts.token {
        Some(t) => r.bearer_auth(t),
        None => r,
    };
    let data = tokio::fs::read(&opts.input)
        .await
        .map_err(|e| SubmitError::Input(format!("cannot read {}: {e}", opts.input.display())))?;
    let (ctype, mut query): (&str, Vec<(&str, String)>) = match format_of(&opts.input) {
        Some(Format::Ply) => ("application/ply", vec![]),
        Some(Format::Bin) => (
            "application/octet-stream",
            vec![
                ("format", "bin".into()),
                ("layout", format!("{:?}", opts.layout).to_lowercase()),
            ],
        ),
        Some(Format::Xyz) => ("text/plain", vec![("format", "xyz".into())]),
        Some(Format::Las) => ("application/vnd.las", vec![("format", "las".into())]),
        Some(Format::Laz) => ("application/vnd.laszip", vec![("format", "laz".into())]),
        Some(Format::E57) => ("application/e57", vec![("format", "e57".into())]),
        _ => {
            return Err(SubmitError::Input(format!(
                "{}: unsupported extension; use .ply, .bin, .xyz, .las, .laz or .e57",
                opts.input.display()
            )))
        }
    };
    let spec_path = Path::new(&opts.pipeline);
    let spec =
        if opts.pipeline.ends_with(".json") {
            Some(tokio::fs::read(spec_path).await.map_err(|e| {
                SubmitError::Input(format!("cannot read {}: {e}", spec_path.display()))
            })?)
        } else {
            query.push(("pipeline", opts.pipeline.clone()));
            None
        };
    // Every retry of this upload carries the same key, so the server makes one job at most.
    let key = opts
        .idempotency_key
        .clone()
        .unwrap_or_else(|| uuid::Uuid::new_v4().to_string());
    let data = bytes::Bytes::from(data);
    let request = || -> Result<reqwest::RequestBuilder, SubmitError> {
        let req = auth(client.post(format!("{base}/v1/jobs")))
            .header("Idempotency-Key", &key)
            .query(&query);
        Ok(match &spec {
            Some(spec) => {
                let part = reqwest::multipart::Part::bytes(data.to_vec())
                    .mime_str(ctype)
                    .map_err(conn)?;
                let spec = reqwest::multipart::Part::bytes(spec.clone())
                    .mime_str("application/json")
                    .map_err(conn)?;
                let form = reqwest::multipart::Form::new()
                    .part("cloud", part)
                    .part("spec", spec);
                req.multipart(form)
            }
            None => req.header("content-type", ctype).body(data.clone()),
        })
    };
    let res = upload(request, opts.wait).await?;
    let job: Value = res.json().await.map_err(conn)?;
    let id = job["id"].as_str().unwrap_or_default().to_string();
    eprintln!("job {id} accepted ({} points)", job["input"]["points"]);

    let bar = (!opts.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::new(1000);
        if let Ok(s) = ProgressStyle::with_template("{msg:>24} [{bar:40}] {percent}%") {
            b.set_style(s.progress_chars("=> "));
        }
        b
    });
    let mut last_id: Option<String> = None;
    let mut done: Option<Value> = None;
    for attempt in 0..30 {
        let mut r = auth(client.get(format!("{base}/v1/jobs/{id}/events")));
        if let Some(l) = &last_id {
            r = r.header("Last-Event-ID", l);
        }
        let res = match r.send().await {
            Ok(res) if res.status().is_success() => res,
            Ok(res) => return Err(refused(res).await),
            Err(e) if attempt < 29 => {
                tracing::debug!(error = %e, "event stream lost; reconnecting");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
            Err(e) => return Err(conn(e)),
        };
        let mut events = res.bytes_stream().eventsource();
        while let Some(ev) = events.next().await {
            let Ok(ev) = ev else { break };
            if !ev.id.is_empty() {
                last_id = Some(ev.id.clone());
            }
            let data: Value = serde_json::from_str(&ev.data).unwrap_or(Value::Null);
            match ev.event.as_str() {
                "progress" => {
                    if let Some(b) = &bar {
                        b.set_message(data["stage"].as_str().unwrap_or("").to_string());
                        b.set_position((data["progress"].as_f64().unwrap_or(0.0) * 1000.0) as u64);
                    }
                }
                "done" => {
                    done = Some(data);
                    break;
                }
                _ => {}
            }
        }
        if done.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let done = done.ok_or_else(|| {
        SubmitError::Connection(format!(
            "the event stream of job {id} ended without a result"
        ))
    })?;
    let state = done["state"].as_str().unwrap_or("unknown").to_string();
    if state != "succeeded" {
        let message = done["error"]["message"]
            .as_str()
            .unwrap_or("no details")
            .to_string();
        return Err(SubmitError::JobFailed { id, state, message });
    }
    if let Some(out) = &opts.output {
        let fmt = match format_of(out) {
            Some(Format::Ply) => "ply",
            Some(Format::Bin) => "bin",
            Some(Format::Xyz) => "xyz",
            Some(Format::Las) => "las",
            Some(Format::Laz) => "laz",
            _ => {
                return Err(SubmitError::Input(format!(
                    "{}: unsupported extension; use .ply, .bin, .xyz, .las or .laz",
                    out.display()
                )))
            }
        };
        let res = auth(
            client
                .get(format!("{base}/v1/jobs/{id}/result"))
                .query(&[("format", fmt)]),
        )
        .send()
        .await
        .map_err(conn)?;
        if !res.status().is_success() {
            return Err(refused(res).await);
        }
        let bytes = res.bytes().await.map_err(conn)?;
        crate::io::write_atomic(out, &bytes).map_err(|e| SubmitError::Input(e.to_string()))?;
        eprintln!("job {id} succeeded; result written to {}", out.display());
    } else {
        eprintln!("job {id} succeeded");
    }
    Ok(id)
}
