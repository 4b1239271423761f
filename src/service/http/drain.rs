//! Early answers that every client can read. A client that streams its whole body before it
//! reads the answer (Python's urllib, most HTTP libraries without `Expect: 100-continue`) sees
//! a broken pipe when the server answers (413, 429, 401, 400) and closes before it has read the
//! body. This layer reads and discards what the handler left unread, up to a cap in bytes and
//! seconds, before the answer goes out. A client that sent `Expect: 100-continue` and whose body
//! was never asked for is not drained: it gets the answer without uploading.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use axum::body::{Body, BodyDataStream};
use axum::extract::{Request, State};
use axum::http::header::EXPECT;
use axum::middleware::Next;
use axum::response::Response;
use futures::StreamExt;
use tokio::sync::Mutex;

use crate::service::jobs::App;

/// The request body, shared between the handler's view of it and the drain afterwards.
struct Shared {
    stream: Mutex<Option<BodyDataStream>>,
    polled: AtomicBool,
}

/// Runs the handler; then, if the body is unfinished, reads the rest (up to
/// `--drain-max-bytes` and `--drain-timeout`) before answering.
pub async fn drain_unread(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    let (parts, body) = req.into_parts();
    let expects_continue = parts
        .headers
        .get(EXPECT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("100-continue"));
    let shared = Arc::new(Shared {
        stream: Mutex::new(Some(body.into_data_stream())),
        polled: AtomicBool::new(false),
    });
    let view = futures::stream::unfold(shared.clone(), |s| async move {
        s.polled.store(true, Ordering::Relaxed);
        let mut guard = s.stream.lock().await;
        let item = guard.as_mut()?.next().await;
        if item.is_none() {
            *guard = None;
        }
        drop(guard);
        item.map(|i| (i, s))
    });
    let res = next
        .run(Request::from_parts(parts, Body::from_stream(view)))
        .await;
    if expects_continue && !shared.polled.load(Ordering::Relaxed) {
        return res;
    }
    let cap = app.config.drain_max_bytes;
    let rest = async {
        let mut guard = shared.stream.lock().await;
        let Some(stream) = guard.as_mut() else {
            return;
        };
        let mut n = 0u64;
        while let Some(Ok(chunk)) = stream.next().await {
            n += chunk.len() as u64;
            if n > cap {
                break;
            }
        }
    };
    let _ = tokio::time::timeout(app.config.drain_timeout, rest).await;
    res
}
