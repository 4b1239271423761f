//! Job throughput of running `crease serve` replicas: submits JOBS jobs of POINTS points with
//! PIPELINE round-robin over the URLs, waits until every one has ended, and prints one JSON
//! line (jobs/min, points/s, latency percentiles, states).
//! Usage: cargo run --release --example throughput -- URL[,URL...] JOBS POINTS PIPELINE
//! (`eval/throughput.sh` starts the replicas and the backends and runs this.)

use std::time::{Duration, Instant};

use crease::core::sampling::sample_uniform;
use crease::core::shapes;
use crease::io::ply;
use serde_json::{json, Value};

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 5 {
        eprintln!("usage: throughput URL[,URL...] JOBS POINTS PIPELINE");
        std::process::exit(2);
    }
    let urls: Vec<&str> = args[1].split(',').collect();
    let jobs: usize = args[2].parse().expect("JOBS is a count");
    let points: usize = args[3].parse().expect("POINTS is a count");
    let pipeline = &args[4];
    let client = reqwest::Client::builder()
        .timeout(Duration::from_secs(600))
        .build()
        .unwrap();
    let cloud = sample_uniform(&shapes::icosphere(1.0, 4), points, 1);
    let body = ply::to_bytes(
        &crease::core::cloud::PointCloud::from_positions(cloud.positions),
        false,
    );
    let t0 = Instant::now();
    let mut ids = Vec::new();
    for i in 0..jobs {
        let url = urls[i % urls.len()];
        let r = client
            .post(format!("{url}/v1/jobs?pipeline={pipeline}"))
            .header("content-type", "application/ply")
            .body(body.clone())
            .send()
            .await
            .expect("upload");
        assert_eq!(
            r.status(),
            202,
            "upload {i}: {}",
            r.text().await.unwrap_or_default()
        );
        let v: Value = r.json().await.unwrap();
        ids.push((url, v["id"].as_str().unwrap().to_string(), Instant::now()));
    }
    let submitted = t0.elapsed().as_secs_f64();
    let mut latency = Vec::new();
    let mut states = std::collections::BTreeMap::<String, usize>::new();
    let mut pending = ids;
    while !pending.is_empty() {
        let mut still = Vec::new();
        for (url, id, at) in pending {
            let v: Value = client
                .get(format!("{url}/v1/jobs/{id}"))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            let s = v["state"].as_str().unwrap_or("?").to_string();
            if s == "queued" || s == "running" {
                still.push((url, id, at));
            } else {
                latency.push(at.elapsed().as_secs_f64());
                *states.entry(s).or_default() += 1;
            }
        }
        pending = still;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let total = t0.elapsed().as_secs_f64();
    latency.sort_by(f64::total_cmp);
    let pct = |p: f64| latency[((latency.len() - 1) as f64 * p).round() as usize];
    println!(
        "{}",
        json!({
            "replicas": urls.len(), "jobs": jobs, "points": points, "pipeline": pipeline,
            "seconds": (total * 100.0).round() / 100.0,
            "upload_seconds": (submitted * 100.0).round() / 100.0,
            "jobs_per_min": (jobs as f64 / total * 60.0 * 10.0).round() / 10.0,
            "points_per_s": (jobs as f64 * points as f64 / total).round(),
            "latency_p50_s": (pct(0.5) * 100.0).round() / 100.0,
            "latency_p95_s": (pct(0.95) * 100.0).round() / 100.0,
            "states": states,
        })
    );
}
