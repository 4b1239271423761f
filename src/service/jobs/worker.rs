//! The CPU worker pool: each worker claims the oldest queued job, runs its pipeline on a
//! blocking thread (rayon inside), streams progress to SSE and the store, and records the end.
//! A reaper removes ended jobs after the result TTL.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tracing::Instrument;

use super::blob::{BlobKey, BlobKind};
use super::store::{JobFailure, JobRecord, JobState};
use super::{lifecycle, now_ms, App};
use crate::core::progress::Progress;
use crate::io::stream::Sink;
use crate::io::{IoError, WriteOptions};
use crate::pipeline::{self, PipelineError};

/// Worker loop `n`: claim, run, repeat; sleeps until woken or for one second when idle.
pub async fn run(app: Arc<App>, n: usize) {
    while !app.shutdown.is_cancelled() {
        match lifecycle::claim(&app).await {
            Ok(Some(job)) => {
                let span = tracing::info_span!("job", id = %job.id, worker = n);
                execute(&app, job).instrument(span).await;
                lifecycle::release(&app);
            }
            Ok(None) => {
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = app.wake.notified() => {}
                    _ = app.shutdown.cancelled() => {}
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot claim a job");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

enum Outcome {
    Done(Box<pipeline::Run>),
    /// The last stage wrote the result cloud of `points` to the staging file `file` as it ran.
    Streamed {
        ran: pipeline::RanWith,
        points: usize,
        file: std::path::PathBuf,
    },
    Failed(JobFailure),
    Cancelled,
}

/// Why a streamed last stage stopped.
enum StreamFail {
    Stage(PipelineError),
    Write(IoError),
    /// The staged input (or a tile's scratch file) could not be read.
    Read(IoError),
}

impl From<IoError> for StreamFail {
    fn from(e: IoError) -> Self {
        StreamFail::Read(e)
    }
}

impl From<PipelineError> for StreamFail {
    fn from(e: PipelineError) -> Self {
        StreamFail::Stage(e)
    }
}

fn failure(code: &str, message: impl Into<String>) -> JobFailure {
    JobFailure {
        code: code.into(),
        message: message.into(),
    }
}

async fn execute(app: &Arc<App>, job: JobRecord) {
    let started = Instant::now();
    let Ok(uuid) = uuid::Uuid::parse_str(&job.id) else {
        tracing::error!("stored job id is not a UUID");
        return;
    };
    tracing::info!(
        attempt = job.attempts,
        points = job.input_points,
        "job started"
    );
    // Progress is reported under the pipeline stage's name, not the step inside it.
    let current = Arc::new(std::sync::Mutex::new(String::new()));
    let (tx, rx) = mpsc::unbounded_channel::<(String, f32)>();
    let forwarder = tokio::spawn(forward_progress(
        app.clone(),
        job.id.clone(),
        job.attempts,
        rx,
    ));
    let progress = Progress::with_sink({
        let current = current.clone();
        Arc::new(move |_step: &str, f: f32| {
            let stage = current.lock().map(|s| s.clone()).unwrap_or_default();
            let _ = tx.send((stage, f));
        })
    });
    app.running
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .insert(job.id.clone(), progress.clone());
    // A cancel that came between the claim and the line above found no run to stop and was
    // only recorded in the store; without this check the job would run to the end.
    if lifecycle::cancel_requested(app, &job.id).await {
        progress.cancel();
    }
    let input = match tiled_stage(app, &job) {
        Some(stage) => stage_input(app, uuid)
            .await
            .map(|path| Input::File(path, stage.clone())),
        None => app
            .blobs
            .get(&BlobKey::new(BlobKind::Input, uuid))
            .await
            .map(Input::Bytes)
            .map_err(|e| e.to_string()),
    };
    let outcome = match input {
        Err(e) => Outcome::Failed(failure("input-missing", e.to_string())),
        Ok(input) => {
            let (app2, stages, p2) = (app.clone(), job.spec.pipeline.clone(), progress.clone());
            let task = tokio::task::spawn_blocking(move || {
                let out = match &input {
                    Input::Bytes(bytes) => match crate::io::ply::parse(bytes) {
                        Ok(p) => run_stages(&app2, uuid, p.cloud, &stages, &p2, &current),
                        Err(e) => Outcome::Failed(failure("input-corrupt", e)),
                    },
                    Input::File(path, stage) => run_tiled(&app2, uuid, path, stage, &p2, &current),
                };
                if let Input::File(path, _) = &input {
                    let _ = std::fs::remove_file(path);
                }
                out
            });
            match tokio::time::timeout(app.config.job_timeout, task).await {
                Ok(Ok(o)) => o,
                Ok(Err(e)) => Outcome::Failed(failure("stage-panicked", e.to_string())),
                Err(_) => {
                    progress.cancel();
                    Outcome::Failed(failure(
                        "job-timeout",
                        format!(
                            "the job ran longer than {}s; split the cloud or raise --job-timeout",
                            app.config.job_timeout.as_secs()
                        ),
                    ))
                }
            }
        }
    };
    app.running
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .remove(&job.id);
    // Flush progress before the final events, so `done` is the last event of the stream.
    // A timed-out stage may still hold a sender, so the wait is bounded.
    drop(progress);
    let _ = tokio::time::timeout(Duration::from_secs(2), forwarder).await;
    let (state, error, result) = match outcome {
        Outcome::Done(run) => match store_result(app, uuid, &run).await {
            Ok(n) => (JobState::Succeeded, None, Some((n as u64, run.ran))),
            Err(e) => (
                JobState::Failed,
                Some(failure("result-unwritable", e)),
                None,
            ),
        },
        Outcome::Streamed { ran, points, file } => {
            let key = BlobKey::new(BlobKind::Result, uuid);
            match app.blobs.put_file(&key, &file).await {
                Ok(()) => (JobState::Succeeded, None, Some((points as u64, ran))),
                Err(e) => (
                    JobState::Failed,
                    Some(failure("result-unwritable", e.to_string())),
                    None,
                ),
            }
        }
        Outcome::Failed(f) => (JobState::Failed, Some(f), None),
        Outcome::Cancelled => (
            JobState::Cancelled,
            Some(failure("cancelled", "cancelled by a client")),
            None,
        ),
    };
    let end = lifecycle::End {
        state,
        error,
        result,
        ran_for: Some(started.elapsed()),
    };
    if !lifecycle::finish(app, &job, end, true).await {
        tracing::warn!("the job's end was not recorded: it had ended, or its lease was lost");
    }
    tracing::info!(
        state = state.as_str(),
        secs = started.elapsed().as_secs_f64(),
        "job ended"
    );
}

/// A job's input: the stored bytes, or (for a tiled upsample) a staging copy of the file and
/// the job's one stage.
enum Input {
    Bytes(Vec<u8>),
    File(std::path::PathBuf, pipeline::Stage),
}

/// The job's one stage when it is an upsample that runs in tiles: it streams, tiles are on
/// (`--upsample-tile`) and the input holds more points than a tile.
fn tiled_stage<'a>(app: &App, job: &'a JobRecord) -> Option<&'a pipeline::Stage> {
    let tile = app.config.upsample_tile;
    match job.spec.pipeline.as_slice() {
        [stage] if pipeline::streams(stage) && tile > 0 && job.input_points > tile => Some(stage),
        _ => None,
    }
}

/// Copies the job's input blob to a staging file chunk by chunk, so that it is never held
/// in memory; returns the file.
async fn stage_input(app: &App, uuid: uuid::Uuid) -> Result<std::path::PathBuf, String> {
    use futures::StreamExt;
    use tokio::io::AsyncWriteExt;
    let path = app.blobs.staging().join(format!("input-{uuid}.ply"));
    let mut body = app
        .blobs
        .stream(&BlobKey::new(BlobKind::Input, uuid))
        .await
        .map_err(|e| e.to_string())?;
    let copy = async {
        let mut f = tokio::fs::File::create(&path).await?;
        while let Some(bytes) = body.next().await {
            f.write_all(&bytes?).await?;
        }
        f.flush().await
    };
    match copy.await {
        Ok(()) => Ok(path),
        Err(e) => {
            let _ = tokio::fs::remove_file(&path).await;
            Err(e.to_string())
        }
    }
}

/// Runs the job's one stage, an upsample, on the staged input file `path`, tile by tile when
/// the file streams and carries normals (flat memory, same result), else on the cloud read
/// whole.
fn run_tiled(
    app: &App,
    uuid: uuid::Uuid,
    path: &std::path::Path,
    stage: &pipeline::Stage,
    progress: &Progress,
    current: &std::sync::Mutex<String>,
) -> Outcome {
    let corrupt = |e: IoError| Outcome::Failed(failure("input-corrupt", e.to_string()));
    let opts = crate::io::ReadOptions::default();
    let open = || crate::io::stream::Source::open_chunked(path, &opts);
    let mut src = match open() {
        Ok(s) => s,
        Err(e) => return corrupt(e),
    };
    let tile = app.config.upsample_tile;
    let tiled = match pipeline::tiled::worth_tiling(&mut src, tile) {
        Ok(t) => t,
        Err(e) => return corrupt(e),
    };
    if !tiled {
        let cloud = match src.into_whole() {
            Some(c) => c,
            None => match crate::io::read_cloud(path, &opts) {
                Ok(c) => c,
                Err(e) => return corrupt(e),
            },
        };
        return run_stages(
            app,
            uuid,
            cloud,
            std::slice::from_ref(stage),
            progress,
            current,
        );
    }
    drop(src);
    let t = begin(current, stage);
    let scratch =
        match pipeline::tiled::Scratch::beside(&app.blobs.staging().join(uuid.to_string())) {
            Ok(s) => s,
            Err(e) => return Outcome::Failed(failure("result-unwritable", e.to_string())),
        };
    stream_result(app, uuid, stage, t, |emit| {
        let (t, ran) = pipeline::upsample_tiled(open, stage, tile, scratch.path(), progress, emit)?;
        app.metrics.tiles_processed.inc_by(t.tiles as u64);
        if t.short > 0 {
            tracing::info!(
                points = t.short,
                "isolated points had neighbours beyond their tile's halo"
            );
        }
        Ok(ran)
    })
}

/// Marks `stage` as the job's current one; returns when it began.
fn begin(current: &std::sync::Mutex<String>, stage: &pipeline::Stage) -> Instant {
    if let Ok(mut c) = current.lock() {
        *c = stage.name().to_string();
    }
    Instant::now()
}

/// A stage's failure as the job's outcome.
fn stage_failed(e: PipelineError) -> Outcome {
    match e {
        PipelineError::Cancelled => Outcome::Cancelled,
        e => Outcome::Failed(failure(e.code(), e.to_string())),
    }
}

/// Writes the streamed last `stage`'s output (begun at `began`) to a staging file as
/// `produce` hands it chunks, and records the stage's time; the outcome carries the file.
fn stream_result(
    app: &App,
    uuid: uuid::Uuid,
    stage: &pipeline::Stage,
    began: Instant,
    produce: impl FnOnce(
        &mut dyn FnMut(&crate::core::cloud::PointCloud) -> Result<(), StreamFail>,
    ) -> Result<pipeline::RanWith, StreamFail>,
) -> Outcome {
    let file = app.blobs.staging().join(format!("result-{uuid}.ply"));
    let unwritable = |e: IoError| Outcome::Failed(failure("result-unwritable", e.to_string()));
    let mut sink = match Sink::create(&file, &WriteOptions::default()) {
        Ok(s) => s,
        Err(e) => return unwritable(e),
    };
    let mut points = 0;
    let streamed = produce(&mut |chunk| {
        points += chunk.len();
        sink.write(chunk).map_err(StreamFail::Write)
    });
    let ran = match streamed {
        Ok(ran) => ran,
        Err(StreamFail::Stage(e)) => return stage_failed(e),
        Err(StreamFail::Write(e)) => return unwritable(e),
        Err(StreamFail::Read(e)) => {
            return Outcome::Failed(failure("input-corrupt", e.to_string()))
        }
    };
    if let Err(e) = sink.finish() {
        return unwritable(e);
    }
    lifecycle::stage_done(app, stage.name(), began.elapsed().as_secs_f64());
    Outcome::Streamed { ran, points, file }
}

fn run_stages(
    app: &App,
    uuid: uuid::Uuid,
    cloud: crate::core::cloud::PointCloud,
    stages: &[pipeline::Stage],
    progress: &Progress,
    current: &std::sync::Mutex<String>,
) -> Outcome {
    if let Err(e) = pipeline::Stage::validate_all(stages) {
        return Outcome::Failed(failure(e.code(), e.to_string()));
    }
    // A last stage that streams writes the result as it runs, so it is never held whole.
    let (head, last) = match stages.split_last() {
        Some((last, head)) if pipeline::streams(last) => (head, Some(last)),
        _ => (stages, None),
    };
    let mut run = pipeline::Run::new(cloud);
    for stage in head {
        let t = begin(current, stage);
        if let Err(e) = run.stage(stage, progress) {
            return stage_failed(e);
        }
        lifecycle::stage_done(app, stage.name(), t.elapsed().as_secs_f64());
    }
    if let Some(stage) = last {
        let t = begin(current, stage);
        return stream_result(app, uuid, stage, t, |emit| {
            run.stream(stage, progress, emit)
        });
    }
    if progress.is_cancelled() {
        return Outcome::Cancelled;
    }
    Outcome::Done(Box::new(run))
}

/// Stores the result (the cloud, or the edge graph as PLY and OBJ); returns its point count.
async fn store_result(app: &App, uuid: uuid::Uuid, run: &pipeline::Run) -> Result<usize, String> {
    let mut blobs = Vec::new();
    let n = match &run.graph {
        Some(g) => {
            blobs.push((BlobKind::GraphObj, g.to_obj().into_bytes()));
            blobs.push((BlobKind::Result, g.to_ply(false)));
            g.points.len()
        }
        None => {
            blobs.push((
                BlobKind::Result,
                crate::io::ply::to_bytes(&run.cloud, false),
            ));
            run.cloud.len()
        }
    };
    // The PLY result goes last: its presence is what a download waits for.
    for (kind, bytes) in blobs {
        let ext = if kind == BlobKind::GraphObj {
            "obj"
        } else {
            "ply"
        };
        let tmp = app.blobs.staging().join(format!("result-{uuid}.{ext}"));
        tokio::fs::write(&tmp, bytes)
            .await
            .map_err(|e| e.to_string())?;
        app.blobs
            .put_file(&BlobKey::new(kind, uuid), &tmp)
            .await
            .map_err(|e| e.to_string())?;
    }
    Ok(n)
}

/// Publishes every progress update and writes the latest to the store at most 4 times a second.
async fn forward_progress(
    app: Arc<App>,
    id: String,
    attempt: u32,
    mut rx: mpsc::UnboundedReceiver<(String, f32)>,
) {
    let mut last_write = Instant::now() - Duration::from_secs(1);
    while let Some((stage, f)) = rx.recv().await {
        let ev = lifecycle::progress(&app, &id, attempt, &stage, f);
        if last_write.elapsed() >= Duration::from_millis(250) || f >= 1.0 {
            last_write = Instant::now();
            lifecycle::record_progress(&app, &id, &stage, f, &ev).await;
        }
    }
}

/// Renews this replica's leases three times per lease period, and re-queues lapsed ones.
pub async fn heartbeat(app: Arc<App>) {
    let every = (app.config.lease / 3).max(Duration::from_millis(100));
    loop {
        tokio::time::sleep(every).await;
        lifecycle::keep_leases(&app).await;
    }
}

/// Passes notes from the other replicas (queued jobs, job events) on, for as long as the
/// store sends them.
pub async fn listener(
    app: Arc<App>,
    mut notes: futures::stream::BoxStream<'static, super::store::Note>,
) {
    use futures::StreamExt;
    while let Some(note) = notes.next().await {
        lifecycle::on_note(&app, note);
    }
}

/// Deletes ended jobs, and their files, once older than the result TTL; runs every 30 s.
pub async fn reaper(app: Arc<App>) {
    loop {
        let before = now_ms() - app.config.result_ttl.as_millis() as i64;
        match app.store.expired(before).await {
            Ok(ids) => {
                for id in ids {
                    lifecycle::remove(&app, &id).await;
                }
            }
            Err(e) => tracing::warn!(error = %e, "cannot list expired jobs"),
        }
        tokio::time::sleep(Duration::from_secs(30)).await;
    }
}
