//! A job as the service knows it: its state, what it runs, how it failed, and its record.

use std::str::FromStr;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::pipeline::{RanWith, Stage};

/// Lifecycle of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    /// Accepted and waiting for a worker.
    Queued,
    /// A worker is running it.
    Running,
    /// Finished; the result can be downloaded.
    Succeeded,
    /// Finished with an error.
    Failed,
    /// Cancelled by a client.
    Cancelled,
}

impl JobState {
    /// The lowercase name stored and served.
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    /// True for succeeded, failed and cancelled.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            JobState::Succeeded | JobState::Failed | JobState::Cancelled
        )
    }
}

impl FromStr for JobState {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "succeeded" => JobState::Succeeded,
            "failed" => JobState::Failed,
            "cancelled" => JobState::Cancelled,
            _ => {
                return Err(format!(
                    "unknown state '{s}'; use queued, running, succeeded, failed or cancelled"
                ))
            }
        })
    }
}

/// What a job runs: an ordered list of stages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Stages in order; prerequisites are inserted automatically.
    pub pipeline: Vec<Stage>,
}

/// A job's error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobFailure {
    /// Stable kebab-case code.
    pub code: String,
    /// What went wrong.
    pub message: String,
}

/// A stored job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// Job id (UUID v4).
    pub id: String,
    /// Current state.
    pub state: JobState,
    /// Pipeline to run.
    pub spec: JobSpec,
    /// Stage running now (or last run).
    pub stage: Option<String>,
    /// Fraction of the current stage done, 0..1.
    pub progress: f32,
    /// Input point count.
    pub input_points: u64,
    /// Result point count once succeeded.
    pub result_points: Option<u64>,
    /// The stages (with every parameter, inserted prerequisites included) and models the
    /// job ran with, once succeeded.
    pub ran_with: Option<RanWith>,
    /// Error once failed or cancelled.
    pub error: Option<JobFailure>,
    /// Client's Idempotency-Key, if any.
    pub idempotency_key: Option<String>,
    /// Unix milliseconds.
    pub created_ms: i64,
    /// Unix milliseconds when a worker last started it.
    pub started_ms: Option<i64>,
    /// Unix milliseconds when it ended.
    pub finished_ms: Option<i64>,
    /// Times a worker started it (a lapsed lease or a restart re-queues running jobs).
    pub attempts: u32,
}
