//! Prometheus metrics; names are constants so dashboards and tests agree.

use prometheus::{
    Histogram, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, Opts, Registry,
};

/// Jobs accepted.
pub const JOBS_SUBMITTED: &str = "crease_jobs_submitted_total";
/// Jobs ended, by final state.
pub const JOBS_FINISHED: &str = "crease_jobs_finished_total";
/// Wall time of a job, by pipeline (stage names joined by ',').
pub const JOB_DURATION: &str = "crease_job_duration_seconds";
/// Wall time of a stage, by stage.
pub const STAGE_DURATION: &str = "crease_stage_duration_seconds";
/// Jobs waiting in the queue.
pub const QUEUE_DEPTH: &str = "crease_queue_depth";
/// Workers running a job.
pub const WORKERS_BUSY: &str = "crease_workers_busy";
/// Input points of finished jobs.
pub const POINTS_PROCESSED: &str = "crease_points_processed_total";
/// HTTP requests, by route and status.
pub const HTTP_REQUESTS: &str = "crease_http_requests_total";
/// HTTP request latency, by route.
pub const HTTP_DURATION: &str = "crease_http_request_duration_seconds";
/// Jobs the queue holds at most (--queue-capacity), for saturation ratios.
pub const QUEUE_CAPACITY: &str = "crease_queue_capacity";
/// Worker threads configured (--workers).
pub const WORKERS: &str = "crease_workers";
/// Tiles of upsample jobs read and upsampled tile by tile (`--upsample-tile`).
pub const TILES_PROCESSED: &str = "crease_upsample_tiles_total";

/// Every metric name `/metrics` exposes (histograms add `_bucket`, `_sum` and `_count`).
pub const ALL: [&str; 12] = [
    JOBS_SUBMITTED,
    JOBS_FINISHED,
    JOB_DURATION,
    STAGE_DURATION,
    QUEUE_DEPTH,
    WORKERS_BUSY,
    POINTS_PROCESSED,
    HTTP_REQUESTS,
    HTTP_DURATION,
    QUEUE_CAPACITY,
    WORKERS,
    TILES_PROCESSED,
];

/// The service's metric handles and their registry.
#[derive(Clone)]
pub struct Metrics {
    /// Registry rendered at /metrics.
    pub registry: Registry,
    /// See [`JOBS_SUBMITTED`].
    pub jobs_submitted: IntCounter,
    /// See [`JOBS_FINISHED`].
    pub jobs_finished: IntCounterVec,
    /// See [`JOB_DURATION`].
    pub job_duration: HistogramVec,
    /// See [`STAGE_DURATION`].
    pub stage_duration: HistogramVec,
    /// See [`QUEUE_DEPTH`].
    pub queue_depth: IntGauge,
    /// See [`WORKERS_BUSY`].
    pub workers_busy: IntGauge,
    /// See [`POINTS_PROCESSED`].
    pub points_processed: IntCounter,
    /// See [`HTTP_REQUESTS`].
    pub http_requests: IntCounterVec,
    /// See [`HTTP_DURATION`].
    pub http_duration: HistogramVec,
    /// See [`QUEUE_CAPACITY`].
    pub queue_capacity: IntGauge,
    /// See [`WORKERS`].
    pub workers: IntGauge,
    /// See [`TILES_PROCESSED`].
    pub tiles_processed: IntCounter,
}

impl Metrics {
    /// Creates and registers every metric; `queue_capacity` and `workers` are the limits.
    pub fn new(queue_capacity: usize, workers: usize) -> Result<Self, prometheus::Error> {
        let registry = Registry::new();
        let secs = vec![
            0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0,
        ];
        let m = Self {
            jobs_submitted: IntCounter::new(JOBS_SUBMITTED, "Jobs accepted")?,
            jobs_finished: IntCounterVec::new(
                Opts::new(JOBS_FINISHED, "Jobs ended, by state"),
                &["state"],
            )?,
            job_duration: HistogramVec::new(
                HistogramOpts::new(JOB_DURATION, "Job wall time").buckets(secs.clone()),
                &["pipeline"],
            )?,
            stage_duration: HistogramVec::new(
                HistogramOpts::new(STAGE_DURATION, "Stage wall time").buckets(secs),
                &["stage"],
            )?,
            queue_depth: IntGauge::new(QUEUE_DEPTH, "Jobs waiting")?,
            workers_busy: IntGauge::new(WORKERS_BUSY, "Workers running a job")?,
            points_processed: IntCounter::new(POINTS_PROCESSED, "Input points of finished jobs")?,
            http_requests: IntCounterVec::new(
                Opts::new(HTTP_REQUESTS, "HTTP requests"),
                &["route", "status"],
            )?,
            http_duration: HistogramVec::new(
                HistogramOpts::new(HTTP_DURATION, "HTTP latency").buckets(vec![
                    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 5.0,
                ]),
                &["route"],
            )?,
            queue_capacity: IntGauge::new(QUEUE_CAPACITY, "Queue capacity")?,
            workers: IntGauge::new(WORKERS, "Workers configured")?,
            tiles_processed: IntCounter::new(
                TILES_PROCESSED,
                "Tiles of upsample jobs upsampled one at a time",
            )?,
            registry,
        };
        m.registry.register(Box::new(m.jobs_submitted.clone()))?;
        m.registry.register(Box::new(m.jobs_finished.clone()))?;
        m.registry.register(Box::new(m.job_duration.clone()))?;
        m.registry.register(Box::new(m.stage_duration.clone()))?;
        m.registry.register(Box::new(m.queue_depth.clone()))?;
        m.registry.register(Box::new(m.workers_busy.clone()))?;
        m.registry.register(Box::new(m.points_processed.clone()))?;
        m.registry.register(Box::new(m.http_requests.clone()))?;
        m.registry.register(Box::new(m.http_duration.clone()))?;
        m.registry.register(Box::new(m.queue_capacity.clone()))?;
        m.registry.register(Box::new(m.workers.clone()))?;
        m.registry.register(Box::new(m.tiles_processed.clone()))?;
        m.queue_capacity.set(queue_capacity as i64);
        m.workers.set(workers as i64);
        Ok(m)
    }

    /// The text exposition of every metric.
    pub fn render(&self) -> String {
        let enc = prometheus::TextEncoder::new();
        enc.encode_to_string(&self.registry.gather())
            .unwrap_or_default()
    }
}

/// A histogram observed on drop, for timing a scope.
pub fn time(h: &Histogram) -> prometheus::HistogramTimer {
    h.start_timer()
}
