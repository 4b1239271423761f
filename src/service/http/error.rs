//! API errors as `application/problem+json` with stable kebab-case codes.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use thiserror::Error;
use utoipa::ToSchema;

use crate::service::jobs::intake::IntakeError;
use crate::service::jobs::store::StoreError;

/// An RFC 9457 problem document.
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    /// Stable kebab-case error code.
    pub code: String,
    /// Short summary of the status.
    pub title: String,
    /// HTTP status code.
    pub status: u16,
    /// What went wrong and how to fix it.
    pub detail: String,
}

/// Errors returned by handlers.
#[derive(Debug, Error)]
pub enum ApiError {
    /// The request is malformed (bad cloud, spec, parameter).
    #[error("{message}")]
    BadRequest {
        /// Stable error code.
        code: &'static str,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// No job with that id.
    #[error("no job with id '{0}'; list jobs with GET /v1/jobs")]
    NotFound(String),
    /// The job is not in a state that allows this.
    #[error("{0}")]
    Conflict(String),
    /// The upload or its point count exceeds a limit.
    #[error("{0}")]
    TooLarge(String),
    /// The queue is full.
    #[error("the queue is full ({0} jobs); retry later")]
    QueueFull(usize),
    /// Missing or wrong bearer token.
    #[error("missing or invalid bearer token; send 'Authorization: Bearer <token>'")]
    Unauthorized,
    /// The store failed.
    #[error("storage error: {0}")]
    Store(#[from] StoreError),
    /// Something else failed on the server.
    #[error("{0}")]
    Internal(String),
}

impl ApiError {
    /// A 400 with `code`.
    pub fn bad(code: &'static str, message: impl Into<String>) -> Self {
        ApiError::BadRequest {
            code,
            message: message.into(),
        }
    }

    fn parts(&self) -> (StatusCode, &'static str) {
        match self {
            ApiError::BadRequest { code, .. } => (StatusCode::BAD_REQUEST, code),
            ApiError::NotFound(_) => (StatusCode::NOT_FOUND, "job-not-found"),
            ApiError::Conflict(_) => (StatusCode::CONFLICT, "job-not-ready"),
            ApiError::TooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "too-large"),
            ApiError::QueueFull(_) => (StatusCode::TOO_MANY_REQUESTS, "queue-full"),
            ApiError::Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized"),
            ApiError::Store(_) => (StatusCode::INTERNAL_SERVER_ERROR, "store-error"),
            ApiError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal-error"),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.parts();
        if status.is_server_error() {
            tracing::error!(code, error = %self, "request failed");
        }
        let body = Problem {
            code: code.to_string(),
            title: status.canonical_reason().unwrap_or("error").to_string(),
            status: status.as_u16(),
            detail: self.to_string(),
        };
        let mut res = (status, serde_json::to_string(&body).unwrap_or_default()).into_response();
        res.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        match self {
            ApiError::QueueFull(_) => {
                res.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from_static("5"));
            }
            ApiError::Unauthorized => {
                res.headers_mut()
                    .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        res
    }
}

impl From<IntakeError> for ApiError {
    fn from(e: IntakeError) -> Self {
        match e {
            IntakeError::InvalidCloud(m) => ApiError::bad("invalid-cloud", m),
            IntakeError::TooLarge(m) => ApiError::TooLarge(m),
            IntakeError::QueueFull(n) => ApiError::QueueFull(n as usize),
            IntakeError::Internal(m) => ApiError::Internal(m),
            IntakeError::Store(e) => ApiError::Store(e),
        }
    }
}
