//! Optional bearer-token auth, compared in constant time.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::http::header::AUTHORIZATION;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq;

use super::error::ApiError;
use crate::service::jobs::App;

/// True when `presented` equals one of `tokens`; every token is compared.
pub fn token_ok(tokens: &[String], presented: &[u8]) -> bool {
    tokens.iter().fold(false, |ok, t| {
        ok | bool::from(t.as_bytes().ct_eq(presented))
    })
}

/// Rejects requests without a valid token, except the routes configured as public.
pub async fn require_token(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let cfg = &app.config;
    if cfg.tokens.is_empty() {
        return next.run(req).await;
    }
    let path = req.uri().path();
    let public = match path {
        "/healthz" | "/readyz" => !cfg.auth_health,
        "/metrics" => !cfg.auth_metrics,
        "/openapi.json" => true,
        _ => false,
    };
    let presented = req
        .headers()
        .get(AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(|t| t.trim().as_bytes().to_vec());
    if public || presented.is_some_and(|t| token_ok(&cfg.tokens, &t)) {
        next.run(req).await
    } else {
        ApiError::Unauthorized.into_response()
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn tokens_match_exactly() {
        let t = vec!["alpha".to_string(), "beta".to_string()];
        assert!(super::token_ok(&t, b"beta"));
        assert!(!super::token_ok(&t, b"bet"));
        assert!(!super::token_ok(&t, b"betaa"));
        assert!(!super::token_ok(&[], b""));
    }
}
