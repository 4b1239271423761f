//! Load check of a running `crease serve`: keeps the workers busy with large jobs while 50
//! clients poll job status and 100 clients follow SSE streams, for a bounded time.
//! Usage: cargo run --release --example loadcheck -- URL [SECONDS]
//! (`make loadcheck` starts a server with 2 workers and runs this against it.)

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crease::core::sampling::sample_uniform;
use crease::core::shapes;
use crease::io::ply;
use futures::StreamExt;

#[tokio::main]
async fn main() {
    let url = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "http://127.0.0.1:8080".into());
    let secs: u64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(secs + 60))
        .build()
        .unwrap();
    let cloud = sample_uniform(&shapes::icosphere(1.0, 4), 300_000, 1);
    let body = ply::to_bytes(
        &crease::core::cloud::PointCloud::from_positions(cloud.positions),
        false,
    );
    let mut ids = Vec::new();
    for _ in 0..6 {
        let r = client
            .post(format!(
                "{url}/v1/jobs?pipeline=normals,project,project,project,project"
            ))
            .header("content-type", "application/ply")
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202, "submit failed");
        let v: serde_json::Value = r.json().await.unwrap();
        ids.push(v["id"].as_str().unwrap().to_string());
    }
    let deadline = Instant::now() + Duration::from_secs(secs);
    let errors = Arc::new(AtomicU64::new(0));
    let mut pollers = Vec::new();
    for c in 0..50 {
        let (client, url, id, errors) = (
            client.clone(),
            url.clone(),
            ids[c % ids.len()].clone(),
            errors.clone(),
        );
        pollers.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            while Instant::now() < deadline {
                let t = Instant::now();
                match client.get(format!("{url}/v1/jobs/{id}")).send().await {
                    Ok(r) if r.status() == 200 => {
                        let _ = r.bytes().await;
                        lat.push(t.elapsed().as_secs_f64());
                    }
                    _ => {
                        errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            lat
        }));
    }
    let events = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for c in 0..100 {
        let (client, url, id, errors, events) = (
            client.clone(),
            url.clone(),
            ids[c % ids.len()].clone(),
            errors.clone(),
            events.clone(),
        );
        subscribers.push(tokio::spawn(async move {
            match client
                .get(format!("{url}/v1/jobs/{id}/events"))
                .send()
                .await
            {
                Ok(r) if r.status() == 200 => {
                    let mut s = r.bytes_stream();
                    while Instant::now() < deadline {
                        match tokio::time::timeout(Duration::from_millis(500), s.next()).await {
                            Ok(Some(Ok(b))) => {
                                events.fetch_add(
                                    b.iter().filter(|&&c| c == b'\n').count() as u64 / 4,
                                    Ordering::Relaxed,
                                );
                            }
                            Ok(Some(Err(_))) => {
                                errors.fetch_add(1, Ordering::Relaxed);
                                break;
                            }
                            Ok(None) => break,
                            Err(_) => {}
                        }
                    }
                }
                _ => {
                    errors.fetch_add(1, Ordering::Relaxed);
                }
            }
        }));
    }
    tokio::time::sleep(Duration::from_secs(secs / 2)).await;
    let m = client
        .get(format!("{url}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let busy = m
        .lines()
        .find(|l| l.starts_with("crease_workers_busy "))
        .unwrap_or("crease_workers_busy ?")
        .to_string();
    let mut lat: Vec<f64> = Vec::new();
    for p in pollers {
        lat.extend(p.await.unwrap());
    }
    for s in subscribers {
        s.await.unwrap();
    }
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        lat.get(((lat.len() as f64 * p) as usize).min(lat.len().saturating_sub(1)))
            .copied()
            .unwrap_or(f64::NAN)
            * 1e3
    };
    println!(
        "{secs}s: {} status requests from 50 clients, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; 100 SSE subscribers, ~{} events; errors {}; mid-run {busy}",
        lat.len(),
        q(0.5),
        q(0.99),
        q(1.0),
        events.load(Ordering::Relaxed),
        errors.load(Ordering::Relaxed)
    );
    for id in ids {
        let _ = client.delete(format!("{url}/v1/jobs/{id}")).send().await;
    }
}
