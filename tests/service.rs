//! End-to-end tests of `crease serve`: the real binary on a loopback port with a temp data dir.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crease::core::sampling::sample_uniform;
use crease::core::shapes;
use crease::io::ply;
use serde_json::Value;

struct Server {
    child: Child,
    url: String,
}

/// The job store the service tests run on: `CREASE_TEST_STORE=postgres` runs them all on
/// PostgreSQL (a database per data dir, so a restarted server finds its jobs); `make test`
/// runs both.
fn store_args(dir: &Path) -> Vec<String> {
    match std::env::var("CREASE_TEST_STORE").as_deref() {
        Ok("postgres") => {
            let name = format!(
                "t_{}",
                dir.to_string_lossy()
                    .chars()
                    .filter(char::is_ascii_alphanumeric)
                    .collect::<String>()
                    .to_lowercase()
            );
            let name = &name[name.len().saturating_sub(60)..];
            vec![
                "--store".into(),
                common::pg::PgServer::shared().database(name),
            ]
        }
        Ok("sqlite") | Err(_) => Vec::new(),
        Ok(other) => panic!("CREASE_TEST_STORE={other}: use sqlite or postgres"),
    }
}

impl Server {
    fn start(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_crease"));
        cmd.args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(dir)
            .args(if args.contains(&"--store") {
                Vec::new()
            } else {
                store_args(dir)
            })
            .args(args);
        cmd.env_remove("CREASE_TOKENS")
            .stdout(Stdio::piped())
            .stderr(Stdio::null());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start crease serve");
        let out = child.stdout.take().unwrap();
        let mut line = String::new();
        BufReader::new(out).read_line(&mut line).unwrap();
        let url = line.trim().rsplit(' ').next().unwrap().to_string();
        assert!(
            url.starts_with("http://127.0.0.1:"),
            "unexpected first line: {line}"
        );
        Server { child, url }
    }

    fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

mod common;

fn cloud(n: usize) -> Vec<u8> {
    let c = sample_uniform(&shapes::icosphere(1.0, 4), n, 7);
    ply::to_bytes(
        &crease::core::cloud::PointCloud::from_positions(c.positions),
        false,
    )
}

fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap()
}

async fn post(s: &Server, query: &str, body: Vec<u8>) -> reqwest::Response {
    client()
        .post(format!("{}/v1/jobs?{query}", s.url))
        .header("content-type", "application/ply")
        .body(body)
        .send()
        .await
        .unwrap()
}

/// The text of `/metrics`.
async fn metrics_text(s: &Server) -> String {
    client()
        .get(format!("{}/metrics", s.url))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

async fn job(s: &Server, id: &str) -> Value {
    client()
        .get(format!("{}/v1/jobs/{id}", s.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn wait_state(s: &Server, id: &str, want: &[&str], secs: u64) -> Value {
    let t = Instant::now();
    loop {
        let j = job(s, id).await;
        if want.contains(&j["state"].as_str().unwrap_or("")) {
            return j;
        }
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "job {id} stuck: {j}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn submit_ok(s: &Server, query: &str, body: Vec<u8>) -> String {
    submit_as(s, query, "application/ply", body).await
}

/// Uploads `body` with content type `ctype`, expects a 202 and returns the job id.
async fn submit_as(s: &Server, query: &str, ctype: &str, body: Vec<u8>) -> String {
    let r = client()
        .post(format!("{}/v1/jobs?{query}", s.url))
        .header("content-type", ctype)
        .body(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "{:?}", r.text().await);
    let v: Value = r.json().await.unwrap();
    v["id"].as_str().unwrap().to_string()
}

/// Reads an SSE stream to its end and returns (event, data) pairs.
async fn events(s: &Server, id: &str, last: Option<&str>) -> Vec<(String, String, Value)> {
    let mut r = client().get(format!("{}/v1/jobs/{id}/events", s.url));
    if let Some(l) = last {
        r = r.header("Last-Event-ID", l);
    }
    let text = r.send().await.unwrap().text().await.unwrap();
    let mut out = Vec::new();
    for block in text.split("\n\n") {
        let (mut id, mut ev, mut data) = (String::new(), String::new(), String::new());
        for line in block.lines() {
            if let Some(v) = line.strip_prefix("id:") {
                id = v.trim().into();
            } else if let Some(v) = line.strip_prefix("event:") {
                ev = v.trim().into();
            } else if let Some(v) = line.strip_prefix("data:") {
                data = v.trim().into();
            }
        }
        if !ev.is_empty() {
            out.push((ev, id, serde_json::from_str(&data).unwrap_or(Value::Null)));
        }
    }
    out
}

fn tmp() -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().to_path_buf();
    (d, p)
}

#[tokio::test]
async fn submit_follow_events_and_download_result() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "2"], &[]);
    let r = post(&s, "pipeline=normals,project", cloud(20_000)).await;
    assert_eq!(r.status(), 202);
    let loc = r.headers()["location"].to_str().unwrap().to_string();
    let v: Value = r.json().await.unwrap();
    let id = v["id"].as_str().unwrap().to_string();
    assert_eq!(loc, format!("/v1/jobs/{id}"));
    assert_eq!(v["links"]["events"], format!("/v1/jobs/{id}/events"));
    let evs = events(&s, &id, None).await;
    let (kind, _, done) = evs.last().unwrap();
    assert_eq!(kind, "done", "{evs:?}");
    assert_eq!(done["state"], "succeeded");
    assert!(evs
        .iter()
        .any(|(k, _, d)| k == "progress" && d["stage"] == "normals"));
    // A late subscriber still gets done; Last-Event-ID replays only what came after.
    let late = events(&s, &id, None).await;
    assert_eq!(late.last().unwrap().0, "done");
    let mid = &evs[evs.len() - 3].1;
    let replay = events(&s, &id, Some(mid)).await;
    assert_eq!(replay.len(), 2, "{replay:?}");

    let body = client()
        .get(format!("{}/v1/jobs/{id}/result", s.url))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let out = ply::parse(&body).unwrap().cloud;
    assert_eq!(out.len(), 20_000);
    assert!(out.normals.is_some());
    let xyz = client()
        .get(format!("{}/v1/jobs/{id}/result?format=xyz", s.url))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert_eq!(xyz.lines().count(), 20_000);
    let j = job(&s, &id).await;
    assert_eq!(
        (j["progress"].as_f64(), j["result"]["points"].as_u64()),
        (Some(1.0), Some(20_000))
    );

    let m = metrics_text(&s).await;
    for name in [
        "crease_jobs_submitted_total 1",
        "crease_jobs_finished_total{state=\"succeeded\"} 1",
        "crease_points_processed_total 20000",
        "crease_job_duration_seconds_bucket",
        "crease_stage_duration_seconds_bucket{stage=\"project\"",
        "crease_queue_depth 0",
        "crease_workers_busy 0",
        "crease_http_requests_total{route=\"/v1/jobs/{id}\",status=\"200\"}",
        "crease_http_request_duration_seconds_bucket",
    ] {
        assert!(m.contains(name), "metrics lack {name}:\n{m}");
    }
    assert_eq!(
        client()
            .get(format!("{}/readyz", s.url))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let spec = client()
        .get(format!("{}/openapi.json", s.url))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json"))
            .unwrap();
    assert_eq!(
        spec.trim(),
        committed.trim(),
        "openapi/openapi.json is stale: run `crease openapi -o openapi/openapi.json`"
    );
}

#[tokio::test]
async fn crease_submit_exits_zero_only_on_success() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    let input = dir.join("in.ply");
    std::fs::write(&input, cloud(5_000)).unwrap();
    let spec = dir.join("spec.json");
    let run = |pipeline: &str, out: &str| {
        Command::new(env!("CARGO_BIN_EXE_crease"))
            .args(["submit"])
            .arg(&input)
            .args(["--server", &s.url, "--pipeline", pipeline, "-o"])
            .arg(dir.join(out))
            .output()
            .unwrap()
    };
    let o = run("normals", "out.xyz");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(dir.join("out.xyz"))
            .unwrap()
            .lines()
            .count(),
        5_000
    );
    // A parameter out of range is refused at upload (400), before it takes a queue slot.
    std::fs::write(&spec, r#"{"pipeline":[{"stage":"normals","k":1}]}"#).unwrap();
    let o = run(spec.to_str().unwrap(), "bad.ply");
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("k = 1"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run("nonsense", "x.ply");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nonsense"));
}

#[tokio::test]
async fn bad_requests_get_problem_json() {
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &[
            "--workers",
            "0",
            "--max-upload-bytes",
            "200000",
            "--max-points",
            "1000",
        ],
        &[],
    );
    let r = post(
        &s,
        "pipeline=normals",
        b"ply\nformat ascii 1.0\nelement vertex 9\nend_header\n".to_vec(),
    )
    .await;
    assert_eq!(r.status(), 400);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["code"], "invalid-cloud");
    let r = post(&s, "pipeline=normals,bogus", cloud(100)).await;
    assert_eq!(r.status(), 400);
    assert!(r.text().await.unwrap().contains("bogus"));
    assert_eq!(post(&s, "", cloud(100)).await.status(), 400);
    let r = post(&s, "pipeline=normals", cloud(20_000)).await;
    assert_eq!(r.status(), 413);
    assert!(r.text().await.unwrap().contains("200000"));
    let r = post(&s, "pipeline=normals", cloud(2_000)).await;
    assert_eq!(r.status(), 413);
    assert!(r.text().await.unwrap().contains("1000"));
    for path in [
        "/v1/jobs/00000000-0000-4000-8000-000000000000",
        "/v1/jobs/not-a-uuid",
        "/v1/jobs/../../etc/passwd/result",
    ] {
        let r = client()
            .get(format!("{}{path}", s.url))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 404, "{path}");
    }
    let id = submit_ok(&s, "pipeline=normals", cloud(100)).await;
    let r = client()
        .get(format!("{}/v1/jobs/{id}/result", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 409);
    let multipart_spec = reqwest::multipart::Form::new()
        .part("cloud", reqwest::multipart::Part::bytes(cloud(100)))
        .part(
            "spec",
            reqwest::multipart::Part::text(r#"{"pipeline":[{"stage":"project","radius":4}]}"#),
        );
    let r = client()
        .post(format!("{}/v1/jobs", s.url))
        .multipart(multipart_spec)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["spec"]["pipeline"][0]["radius"], 4.0);
}

#[tokio::test]
async fn full_queue_gets_429_and_queued_jobs_cancel() {
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "0", "--queue-capacity", "2"],
        &[],
    );
    let a = submit_ok(&s, "pipeline=normals", cloud(100)).await;
    let keyed = || {
        client()
            .post(format!("{}/v1/jobs?pipeline=normals", s.url))
            .header("Idempotency-Key", "ci-42")
            .body(cloud(100))
    };
    let b: Value = keyed().send().await.unwrap().json().await.unwrap();
    let b2: Value = keyed().send().await.unwrap().json().await.unwrap();
    assert_eq!(b["id"], b2["id"], "Idempotency-Key");
    let r = post(&s, "pipeline=normals", cloud(100)).await;
    assert_eq!(r.status(), 429);
    assert!(r.headers().contains_key("retry-after"));
    let r = client()
        .delete(format!("{}/v1/jobs/{a}", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let evs = events(&s, &a, None).await;
    assert_eq!(evs.last().unwrap().0, "done");
    assert_eq!(evs.last().unwrap().2["state"], "cancelled");
    let list: Value = client()
        .get(format!("{}/v1/jobs?state=queued", s.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
    assert_eq!(
        post(&s, "pipeline=normals", cloud(100)).await.status(),
        202,
        "a slot freed up"
    );
    let r = client()
        .delete(format!("{}/v1/jobs/{a}", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204, "deleting an ended job");
    assert_eq!(
        client()
            .get(format!("{}/v1/jobs/{a}", s.url))
            .send()
            .await
            .unwrap()
            .status(),
        404
    );
}

#[tokio::test]
async fn running_jobs_cancel_at_a_chunk_boundary() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    let id = submit_ok(
        &s,
        "pipeline=normals,project,project,project,project,project,project",
        cloud(300_000),
    )
    .await;
    wait_state(&s, &id, &["running"], 60).await;
    let r = client()
        .delete(format!("{}/v1/jobs/{id}", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let j = wait_state(&s, &id, &["cancelled", "succeeded", "failed"], 60).await;
    assert_eq!(j["state"], "cancelled", "{j}");
}

#[tokio::test]
async fn kill_9_loses_no_accepted_job_and_no_result() {
    let (_d, dir) = tmp();
    let data = dir.join("data");
    let s = Server::start(&data, &["--workers", "0"], &[]);
    let queued: Vec<String> =
        futures::future::join_all((0..2).map(|_| submit_ok(&s, "pipeline=normals", cloud(2_000))))
            .await;
    s.kill9();

    let s = Server::start(&data, &["--workers", "1"], &[]);
    for id in &queued {
        wait_state(&s, id, &["succeeded"], 60).await;
    }
    let big = submit_ok(
        &s,
        "pipeline=normals,project,project,project",
        cloud(300_000),
    )
    .await;
    wait_state(&s, &big, &["running"], 60).await;
    s.kill9();

    let s = Server::start(&data, &["--workers", "2"], &[]);
    let j = wait_state(&s, &big, &["succeeded"], 120).await;
    assert_eq!(j["attempts"], 2, "re-queued after the crash: {j}");
    s.kill9();

    let s = Server::start(&data, &["--workers", "0"], &[]);
    for id in queued.iter().chain([&big]) {
        let r = client()
            .get(format!("{}/v1/jobs/{id}/result", s.url))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        assert!(ply::parse(&r.bytes().await.unwrap()).is_ok());
        let evs = events(&s, id, None).await;
        assert_eq!(evs.last().unwrap().0, "done");
    }
}

#[tokio::test]
async fn bearer_tokens_guard_the_api_when_configured() {
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("a"),
        &["--workers", "0"],
        &[("CREASE_TOKENS", "s3cret,other")],
    );
    let get = |path: &str, tok: Option<&str>| {
        let mut r = client().get(format!("{}{path}", s.url));
        if let Some(t) = tok {
            r = r.bearer_auth(t);
        }
        r.send()
    };
    assert_eq!(get("/v1/jobs", None).await.unwrap().status(), 401);
    assert_eq!(get("/v1/jobs", Some("wrong")).await.unwrap().status(), 401);
    assert_eq!(get("/v1/jobs", Some("s3cret")).await.unwrap().status(), 200);
    assert_eq!(get("/v1/jobs", Some("other")).await.unwrap().status(), 200);
    assert_eq!(get("/healthz", None).await.unwrap().status(), 200);
    assert_eq!(get("/metrics", None).await.unwrap().status(), 200);
    drop(s);

    let tokens = dir.join("tokens");
    std::fs::write(&tokens, "# ci\nfile-token\n").unwrap();
    let s = Server::start(
        &dir.join("b"),
        &[
            "--workers",
            "0",
            "--token-file",
            tokens.to_str().unwrap(),
            "--auth-health",
            "--auth-metrics",
        ],
        &[],
    );
    for path in ["/healthz", "/readyz", "/metrics", "/v1/models"] {
        let r = client()
            .get(format!("{}{path}", s.url))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 401, "{path}");
        let r = client()
            .get(format!("{}{path}", s.url))
            .bearer_auth("file-token")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    drop(s);

    let s = Server::start(&dir.join("c"), &["--workers", "0"], &[]);
    assert_eq!(
        client()
            .get(format!("{}/v1/jobs", s.url))
            .send()
            .await
            .unwrap()
            .status(),
        200,
        "auth off"
    );
}

#[tokio::test]
async fn jobs_time_out_and_ended_jobs_expire() {
    let (_d, dir) = tmp();
    let data = dir.join("data");
    let s = Server::start(&data, &["--workers", "1", "--job-timeout", "1"], &[]);
    let slow = submit_ok(
        &s,
        "pipeline=normals,project,project,project,project,project,project,project,project",
        cloud(400_000),
    )
    .await;
    let j = wait_state(&s, &slow, &["failed", "succeeded"], 60).await;
    assert_eq!(j["error"]["code"], "job-timeout", "{j}");
    let quick = submit_ok(&s, "pipeline=normals", cloud(1_000)).await;
    wait_state(&s, &quick, &["succeeded"], 60).await;
    s.kill9();
    let blobs = || {
        std::fs::read_dir(data.join("blobs/inputs"))
            .unwrap()
            .count()
    };
    assert_eq!(blobs(), 2);
    let s = Server::start(&data, &["--workers", "0", "--result-ttl", "0"], &[]);
    let t = Instant::now();
    while client()
        .get(format!("{}/v1/jobs/{quick}", s.url))
        .send()
        .await
        .unwrap()
        .status()
        != 404
    {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "TTL cleanup did not run"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(
        client()
            .get(format!("{}/v1/jobs/{slow}", s.url))
            .send()
            .await
            .unwrap()
            .status(),
        404
    );
    assert_eq!(blobs(), 0, "files removed with the records");
}

#[tokio::test]
async fn request_timeouts_do_not_cut_event_streams() {
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "1", "--request-timeout", "1"],
        &[],
    );
    let id = submit_ok(
        &s,
        "pipeline=normals,project,project,project,project",
        cloud(300_000),
    )
    .await;
    let t = Instant::now();
    let evs = events(&s, &id, None).await;
    assert_eq!(
        evs.last().unwrap().0,
        "done",
        "stream cut after {:?}: {evs:?}",
        t.elapsed()
    );
    assert_eq!(evs.last().unwrap().2["state"], "succeeded");
}

#[tokio::test]
async fn new_stages_run_through_the_same_api() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    let models: Value = client()
        .get(format!("{}/v1/models", s.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(models[0]["name"], "sharpness-hm-stn", "{models}");
    assert_eq!(
        client()
            .get(format!("{}/readyz", s.url))
            .send()
            .await
            .unwrap()
            .status(),
        200,
        "models load"
    );
    let id = submit_ok(&s, "pipeline=sharpness", cloud(3_000)).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 120).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    // The job records what it ran: the inserted normals, every parameter, the model's checksum.
    let ran = &j["result"]["ran_with"];
    assert_eq!(
        ran["stages"][0],
        serde_json::json!({"stage": "normals", "k": 30}),
        "{j}"
    );
    assert_eq!(ran["stages"][1]["stage"], "sharpness", "{j}");
    assert_eq!(ran["stages"][1]["radius"], 8.0, "{j}");
    // The default model, refined from the faces.
    assert_eq!(ran["models"][0]["name"], "sharpness-hm-cadgen-cut", "{j}");
    assert_eq!(ran["stages"][1]["refine"], true, "{j}");
    let listed = models
        .as_array()
        .and_then(|m| m.iter().find(|m| m["name"] == "sharpness-hm-cadgen-cut"))
        .expect("the default model is listed");
    assert_eq!(ran["models"][0]["sha256"], listed["sha256"], "{j}");
    let body = client()
        .get(format!("{}/v1/jobs/{id}/result", s.url))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let out = ply::parse(&body).unwrap().cloud;
    let sharp = out.attribute_f32("sharpness").expect("sharpness column");
    assert_eq!(sharp.len(), 3_000);
    assert!(sharp.iter().all(|v| (0.0..=1.0).contains(v)));
}

#[tokio::test]
async fn an_upsample_job_larger_than_a_tile_runs_in_tiles_with_the_cli_s_result() {
    let (_d, dir) = tmp();
    let c = sample_uniform(&shapes::icosphere(1.0, 4), 1_500, 7);
    assert!(c.normals.is_some());
    let bytes = ply::to_bytes(&c, false);
    let input = dir.join("in.ply");
    std::fs::write(&input, &bytes).unwrap();
    let want = dir.join("want.ply");
    let path = |p: &Path| p.to_str().unwrap().to_string();
    cli(&[
        "upsample",
        &path(&input),
        "-o",
        &path(&want),
        "--tile",
        "0",
        "-q",
    ]);
    let data = dir.join("data");
    let s = Server::start(&data, &["--workers", "1", "--upsample-tile", "300"], &[]);
    let id = submit_ok(&s, "pipeline=upsample", bytes).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 300).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(j["result"]["points"], 17 * 1_500, "{j}");
    let ran = &j["result"]["ran_with"];
    assert_eq!(ran["stages"][0]["stage"], "upsample", "{j}");
    assert_eq!(ran["models"][0]["name"], "upsample-unet", "{j}");
    let got = result_bytes(&s, &id, "ply").await;
    assert!(
        got == std::fs::read(&want).unwrap(),
        "the tiled job's result differs from `crease upsample --tile 0`"
    );
    let m = metrics_text(&s).await;
    let tiles: u64 = m
        .lines()
        .find_map(|l| l.strip_prefix("crease_upsample_tiles_total "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        tiles >= 5,
        "1,500 points in tiles of 300 ran as {tiles} tiles:\n{m}"
    );
    // Neither the staged input nor a tile file is left behind.
    let mut left = Vec::new();
    let mut todo = vec![data.clone()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if e.path().is_dir() {
                if name.contains(".tiles") {
                    left.push(name.clone());
                }
                todo.push(e.path());
            } else if name.starts_with("input-") {
                left.push(name);
            }
        }
    }
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Runs `crease ARGS` and panics with its stderr when it fails.
fn cli(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_crease"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

async fn result_bytes(s: &Server, id: &str, format: &str) -> Vec<u8> {
    let r = client()
        .get(format!("{}/v1/jobs/{id}/result?format={format}", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{id} {format}");
    r.bytes().await.unwrap().to_vec()
}

#[tokio::test]
async fn each_stage_gives_the_same_bytes_through_the_cli_and_the_api() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    let input = dir.join("in.ply");
    let p = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let inp = p("in.ply");
    cli(&[
        "synth",
        "cubes",
        "-o",
        &p("in.ply"),
        "--points",
        "4000",
        "--noise",
        "1",
        "--seed",
        "4",
    ]);
    let body = std::fs::read(&input).unwrap();
    // Each stage with parameters away from their defaults: (CLI args, the API's JSON stage).
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["normals", "--k", "20"],
            r#"{"stage":"normals","k":20}"#,
        ),
        (
            vec!["project", "--radius", "4"],
            r#"{"stage":"project","radius":4}"#,
        ),
        (
            vec![
                "sharpness",
                "--radius",
                "6",
                "--model",
                "sharpness-hm-stn-cad",
            ],
            r#"{"stage":"sharpness","radius":6,"model":"sharpness-hm-stn-cad"}"#,
        ),
        (
            vec![
                "smooth",
                "--radius",
                "6",
                "--iterations",
                "1",
                "--s-min",
                "0.4",
                "--grid",
                "10",
                "--fit",
                "plane",
            ],
            r#"{"stage":"smooth","radius":6,"iterations":1,"s_min":0.4,"grid":10,"fit":"plane"}"#,
        ),
        (
            vec![
                "segment",
                "--method",
                "flood",
                "--radius",
                "3",
                "--min-patch",
                "10",
            ],
            r#"{"stage":"segment","method":"flood","radius":3,"min_patch":10}"#,
        ),
        (
            vec!["upsample", "--factor", "3", "--mode", "even"],
            r#"{"stage":"upsample","factor":3,"mode":"even"}"#,
        ),
        (
            vec!["upsample", "--factor", "2", "--sharpness"],
            r#"{"stage":"upsample","factor":2,"sharpness":true}"#,
        ),
        (vec!["edges"], r#"{"stage":"edges"}"#),
        (
            vec![
                "edges",
                "--method",
                "trace",
                "--step",
                "2.5",
                "--threshold",
                "0.4",
            ],
            r#"{"stage":"edges","method":"trace","step":2.5,"threshold":0.4}"#,
        ),
    ];
    for (i, (args, stage)) in cases.iter().enumerate() {
        let graph = args[0] == "edges";
        let out = p(&format!("cli{i}.{}", if graph { "obj" } else { "ply" }));
        let mut a = vec![args[0], inp.as_str(), "-o", &out];
        a.extend_from_slice(&args[1..]);
        cli(&a);
        let form = reqwest::multipart::Form::new()
            .part("cloud", reqwest::multipart::Part::bytes(body.clone()))
            .part(
                "spec",
                reqwest::multipart::Part::text(format!(r#"{{"pipeline":[{stage}]}}"#)),
            );
        let r = client()
            .post(format!("{}/v1/jobs", s.url))
            .multipart(form)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202, "{stage}: {:?}", r.text().await);
        let id = r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_string();
        let j = wait_state(&s, &id, &["succeeded", "failed"], 300).await;
        assert_eq!(j["state"], "succeeded", "{stage}: {j}");
        let cli_out = std::fs::read(&out).unwrap();
        if graph {
            assert_eq!(cli_out, result_bytes(&s, &id, "obj").await, "{stage} (obj)");
            let ply_out = p("cli-graph.ply");
            let mut a = vec![args[0], inp.as_str(), "-o", &ply_out];
            a.extend_from_slice(&args[1..]);
            cli(&a);
            let ply = std::fs::read(p("cli-graph.ply")).unwrap();
            assert_eq!(ply, result_bytes(&s, &id, "ply").await, "{stage} (ply)");
            let r = client()
                .get(format!("{}/v1/jobs/{id}/result?format=xyz", s.url))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 400, "a graph has no xyz form");
        } else {
            assert!(
                cli_out == result_bytes(&s, &id, "ply").await,
                "{stage}: CLI and API outputs differ"
            );
            // A streamed upsample counts what it wrote.
            if let Some(f) = serde_json::from_str::<Value>(stage).unwrap()["factor"].as_u64() {
                let input = j["input"]["points"].as_u64().unwrap();
                assert_eq!(j["result"]["points"].as_u64(), Some(f * input), "{stage}");
            }
        }
    }
}

#[tokio::test]
async fn readyz_names_the_models_that_do_not_load() {
    let (_d, dir) = tmp();
    let models = dir.join("models");
    std::fs::create_dir_all(&models).unwrap();
    std::fs::write(
        models.join("manifest.json"),
        r#"{"models":[{"name":"ghost","version":"1","file":"ghost.onnx","sha256":"00","representation":{}}]}"#,
    )
    .unwrap();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "0"],
        &[("CREASE_MODELS", models.to_str().unwrap())],
    );
    let r = client()
        .get(format!("{}/readyz", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["code"], "not-ready");
    assert!(p["detail"].as_str().unwrap().contains("model ghost"), "{p}");
}

#[tokio::test]
async fn regression_concurrent_uploads_never_overfill_the_queue() {
    // Before the capacity check moved into the insert, 8 clients against capacity 4 got 12
    // jobs accepted.
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "0", "--queue-capacity", "4"],
        &[],
    );
    let body = cloud(20_000);
    let posts = (0..12).map(|_| post(&s, "pipeline=normals", body.clone()));
    let codes: Vec<u16> = futures::future::join_all(posts)
        .await
        .into_iter()
        .map(|r| r.status().as_u16())
        .collect();
    assert!(codes.iter().all(|&c| c == 202 || c == 429), "{codes:?}");
    assert_eq!(codes.iter().filter(|&&c| c == 202).count(), 4, "{codes:?}");
    let list: Value = client()
        .get(format!("{}/v1/jobs?state=queued", s.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 4, "{list}");
}

#[tokio::test]
async fn crease_submit_waits_out_a_full_queue_and_makes_one_job() {
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "0", "--queue-capacity", "1"],
        &[],
    );
    let input = dir.join("in.ply");
    std::fs::write(&input, cloud(2_000)).unwrap();
    let first = submit_ok(&s, "pipeline=normals", cloud(500)).await;
    let submit = |wait: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_crease"));
        c.arg("submit")
            .arg(&input)
            .args(["--server", &s.url, "--pipeline", "normals", "--wait", wait])
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    };
    // The queue stays full: it waits out --wait, says so, and exits 1 naming queue-full.
    let t = Instant::now();
    let o = submit("2s").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("retrying in") && err.contains("queue-full"),
        "{err}"
    );
    assert!(err.contains("gave up after waiting 2s"), "{err}");
    assert!(t.elapsed() >= Duration::from_secs(2), "{:?}", t.elapsed());
    // A slot opens while it waits: the upload goes through, once.
    let mut child = submit("60s").spawn().unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let r = client()
        .delete(format!("{}/v1/jobs/{first}", s.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let t = Instant::now();
    let queued = loop {
        let list: Value = client()
            .get(format!("{}/v1/jobs?state=queued", s.url))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let jobs = list["jobs"].as_array().unwrap().clone();
        if !jobs.is_empty() || t.elapsed() > Duration::from_secs(30) {
            break jobs;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(queued.len(), 1, "{queued:?}");
    assert_eq!(queued[0]["input"]["points"], 2_000);
}

/// POSTs `body` over a raw socket, writing all of it before reading anything (as Python's
/// urllib does); returns the status line and headers, or the I/O error.
fn post_then_read(url: &str, path: &str, extra: &str, body: &[u8]) -> Result<String, String> {
    use std::io::{Read, Write};
    let addr = url.trim_start_matches("http://");
    let mut sock = std::net::TcpStream::connect(addr).map_err(|e| e.to_string())?;
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\ncontent-type: application/ply\r\ncontent-length: {}\r\n{extra}\r\n",
        body.len()
    );
    sock.write_all(head.as_bytes()).map_err(|e| e.to_string())?;
    sock.write_all(body)
        .map_err(|e| format!("writing the body: {e}"))?;
    let mut buf = vec![0u8; 4096];
    let n = sock
        .read(&mut buf)
        .map_err(|e| format!("reading the answer: {e}"))?;
    Ok(String::from_utf8_lossy(&buf[..n]).to_string())
}

#[tokio::test]
async fn early_answers_are_readable_by_clients_that_send_the_whole_body_first() {
    let (_d, dir) = tmp();
    let tokens = dir.join("tokens");
    std::fs::write(&tokens, "sesame\n").unwrap();
    let args = [
        "--workers",
        "0",
        "--queue-capacity",
        "1",
        "--max-upload-bytes",
        "3000000",
    ];
    let s = Server::start(&dir.join("data"), &args, &[]);
    let big = cloud(200_000); // 2.4 MB, under the upload limit
    submit_ok(&s, "pipeline=normals", cloud(100)).await;
    let url = s.url.clone();
    let (b, u) = (big.clone(), url.clone());
    let full = tokio::task::spawn_blocking(move || {
        post_then_read(&u, "/v1/jobs?pipeline=normals", "", &b)
    })
    .await
    .unwrap()
    .unwrap();
    assert!(full.starts_with("HTTP/1.1 429"), "{full}");
    assert!(
        full.to_ascii_lowercase().contains("retry-after: 5"),
        "{full}"
    );
    // Just over the upload limit: a readable 413.
    let over = vec![b'x'; 3_000_100];
    let u = url.clone();
    let too_big = tokio::task::spawn_blocking(move || {
        post_then_read(&u, "/v1/jobs?pipeline=normals", "", &over)
    })
    .await
    .unwrap()
    .unwrap();
    assert!(
        too_big.starts_with("HTTP/1.1 413") || too_big.starts_with("HTTP/1.1 429"),
        "{too_big}"
    );
    // A bad query (400 from the extractor, before the handler runs).
    let (b, u) = (big.clone(), url.clone());
    let bad =
        tokio::task::spawn_blocking(move || post_then_read(&u, "/v1/jobs?format=nonsense", "", &b))
            .await
            .unwrap()
            .unwrap();
    assert!(bad.starts_with("HTTP/1.1 400"), "{bad}");
    // Python's standard library, as a scanning farm's script would call it.
    let py = format!(
        "import urllib.request, urllib.error\nreq = urllib.request.Request('{url}/v1/jobs?pipeline=normals', data=open('{}', 'rb').read(), headers={{'content-type': 'application/ply'}})\ntry:\n    urllib.request.urlopen(req)\n    print('accepted')\nexcept urllib.error.HTTPError as e:\n    print(e.code, e.headers.get('Retry-After'))\n",
        {
            let p = dir.join("big.ply");
            std::fs::write(&p, &big).unwrap();
            p.to_str().unwrap().to_string()
        }
    );
    let o = Command::new("python3").args(["-c", &py]).output().unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        "429 5",
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // reqwest streams the body without Expect: it reads the 429 too.
    let r = post(&s, "pipeline=normals", big.clone()).await;
    assert_eq!(r.status(), 429);
    // curl, with its default `Expect: 100-continue` (nothing uploaded) and without it.
    let file = dir.join("big.ply");
    for (expect, uploaded_all) in [(None, false), (Some("Expect:"), true)] {
        let mut c = Command::new("curl");
        c.args([
            "-s",
            "-o",
            "/dev/null",
            "-w",
            "%{http_code} %{size_upload}",
            "-X",
            "POST",
        ])
        .arg(format!("{url}/v1/jobs?pipeline=normals"))
        .args(["-H", "content-type: application/ply", "--data-binary"])
        .arg(format!("@{}", file.display()));
        if let Some(h) = expect {
            c.args(["-H", h]);
        }
        let Ok(o) = c.output() else {
            eprintln!(
                "curl is not installed; its two cases were checked by hand (docs/results.md)"
            );
            break;
        };
        let out = String::from_utf8_lossy(&o.stdout).to_string();
        let uploaded: u64 = out
            .split(' ')
            .nth(1)
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        assert!(out.starts_with("429 "), "{expect:?}: {out}");
        assert_eq!(
            uploaded == big.len() as u64,
            uploaded_all,
            "{expect:?}: {out}"
        );
    }
    drop(s);
    // 401 before the body is read, with auth on.
    let s = Server::start(
        &dir.join("data2"),
        &["--workers", "0", "--token-file", tokens.to_str().unwrap()],
        &[],
    );
    let u = s.url.clone();
    let unauth = tokio::task::spawn_blocking(move || {
        post_then_read(&u, "/v1/jobs?pipeline=normals", "", &big)
    })
    .await
    .unwrap()
    .unwrap();
    assert!(unauth.starts_with("HTTP/1.1 401"), "{unauth}");
}

/// Peak resident memory of process `pid`, in MiB (VmHWM).
fn peak_rss_mib(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

#[tokio::test]
async fn overload_every_upload_gets_202_or_429_and_the_queue_drains() {
    // 20 clients send 50 uploads (10x the queue) of 50k points while 2 workers run them.
    let (_d, dir) = tmp();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "2", "--queue-capacity", "5"],
        &[],
    );
    let body = cloud(50_000);
    let clients = (0..20).map(|c| {
        let (url, body) = (s.url.clone(), body.clone());
        tokio::spawn(async move {
            let mut out = Vec::new();
            for _ in 0..(if c < 10 { 3 } else { 2 }) {
                let r = client()
                    .post(format!("{url}/v1/jobs?pipeline=normals"))
                    .header("content-type", "application/ply")
                    .body(body.clone())
                    .send()
                    .await;
                out.push(match r {
                    Ok(r) if r.status() == 202 => {
                        let v: Value = r.json().await.unwrap();
                        Ok(Some(v["id"].as_str().unwrap().to_string()))
                    }
                    Ok(r) if r.status() == 429 => Ok(None),
                    Ok(r) => Err(format!("status {}", r.status())),
                    Err(e) => Err(format!("{e}")),
                });
            }
            out
        })
    });
    let results: Vec<_> = futures::future::join_all(clients)
        .await
        .into_iter()
        .flat_map(|r| r.unwrap())
        .collect();
    assert_eq!(results.len(), 50);
    let errors: Vec<_> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(
        errors.is_empty(),
        "requests that were neither 202 nor 429: {errors:?}"
    );
    let accepted: Vec<String> = results.into_iter().filter_map(|r| r.unwrap()).collect();
    assert!(accepted.len() >= 5, "{} accepted", accepted.len());
    for id in &accepted {
        let j = wait_state(&s, id, &["succeeded", "failed", "cancelled"], 300).await;
        assert_eq!(j["state"], "succeeded", "{j}");
    }
    let list: Value = client()
        .get(format!("{}/v1/jobs?state=queued", s.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(list["jobs"].as_array().unwrap().is_empty(), "{list}");
    let rss = peak_rss_mib(s.child.id());
    eprintln!(
        "overload: {} of 50 accepted, server peak RSS {rss:.0} MiB",
        accepted.len()
    );
    // The bound of docs/results.md (service overload).
    assert!(rss < 400.0, "peak RSS {rss:.0} MiB");
}

#[tokio::test]
async fn las_uploads_come_back_as_laz_on_their_grid_and_as_a_preview() {
    use crease::core::cloud::{Georef, Quantum};
    use crease::io::las;
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    // A sphere scan placed at UTM coordinates on a 1 mm grid.
    let c = sample_uniform(&shapes::icosphere(10.0, 4), 4_000, 3);
    let q = Quantum {
        scale: glam::DVec3::splat(0.001),
        offset: glam::DVec3::new(430_000.0, 4_500_000.0, 0.0),
    };
    let origin = glam::DVec3::new(430_100.0, 4_500_100.0, 50.0);
    let mut scan = crease::core::cloud::PointCloud::from_positions(c.positions);
    scan.georef = Some(Georef {
        origin,
        quantum: Some(q),
    });
    let world: Vec<glam::DVec3> = (0..scan.len()).map(|i| scan.world(i)).collect();
    let body = las::to_bytes(&scan, false).unwrap();
    let id = submit_as(&s, "pipeline=normals", "application/vnd.las", body).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 60).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let laz = result_bytes(&s, &id, "laz").await;
    let out = las::parse(&laz).unwrap();
    assert_eq!(out.len(), world.len());
    for (i, w) in world.iter().enumerate() {
        assert_eq!(out.world(i), *w, "point {i} left its grid");
    }
    assert!(out.normals.is_some(), "normals travel as extra bytes");
    // The canonical PLY keeps world coordinates as doubles.
    let ply_bytes = result_bytes(&s, &id, "ply").await;
    assert!(String::from_utf8_lossy(&ply_bytes[..300]).contains("property double x"));
    let png = client()
        .get(format!(
            "{}/v1/jobs/{id}/preview.png?view=top&width=400&height=300",
            s.url
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(png.status(), 200);
    assert_eq!(png.headers()["content-type"], "image/png");
    let bytes = png.bytes().await.unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&bytes[16..24], &[0, 0, 1, 144, 0, 0, 1, 44], "400x300");
    // A colouring the result cannot show is a 400 that says what is missing.
    let bad = client()
        .get(format!(
            "{}/v1/jobs/{id}/preview.png?color=sharpness",
            s.url
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(bad.status(), 400);
    let p: Value = bad.json().await.unwrap();
    assert_eq!(p["code"], "missing-attribute", "{p}");
    // E57 is found by its signature whatever the content type says.
    let e57_id = submit_as(
        &s,
        "pipeline=normals",
        "application/octet-stream",
        common::two_scan_e57(),
    )
    .await;
    assert_eq!(job(&s, &e57_id).await["input"]["points"], 100);
}

/// Every `crease_…` metric name in `text`, histogram suffixes removed.
fn metric_names(text: &str) -> std::collections::BTreeSet<String> {
    let mut out = std::collections::BTreeSet::new();
    let mut rest = text;
    while let Some(at) = rest.find("crease_") {
        let tail = &rest[at..];
        let end = tail
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(tail.len());
        let name = &tail[..end];
        let base = ["_bucket", "_sum", "_count"]
            .iter()
            .find_map(|s| name.strip_suffix(s))
            .unwrap_or(name);
        out.insert(base.to_string());
        rest = &tail[end..];
    }
    out
}

#[tokio::test]
async fn every_metric_the_dashboard_and_rules_query_is_exposed() {
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("data"), &["--workers", "1"], &[]);
    // One finished job, so that every labelled family has a sample.
    let id = submit_ok(&s, "pipeline=normals", cloud(500)).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 60).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let text = metrics_text(&s).await;
    let exposed: std::collections::BTreeSet<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("# TYPE "))
        .filter_map(|l| l.split_whitespace().next())
        .map(String::from)
        .collect();
    for name in crease::service::jobs::metrics::ALL {
        assert!(exposed.contains(name), "{name} is not on /metrics");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("k8s/monitoring");
    for file in ["rules.yaml", "grafana-dashboard.json"] {
        let queried = metric_names(&std::fs::read_to_string(root.join(file)).unwrap());
        assert!(queried.len() >= 6, "{file} queries {queried:?}");
        let missing: Vec<_> = queried.difference(&exposed).collect();
        assert!(
            missing.is_empty(),
            "{file} queries metrics /metrics lacks: {missing:?}"
        );
    }
    // The dashboard covers what an operator watches.
    let dash = std::fs::read_to_string(root.join("grafana-dashboard.json")).unwrap();
    for needle in [
        "crease_queue_depth",
        "crease_workers_busy",
        "crease_jobs_finished_total",
        "histogram_quantile",
        "crease_points_processed_total",
        "status=~\\\"4..|5..\\\"",
    ] {
        assert!(dash.contains(needle), "dashboard lacks {needle}");
    }
}

use common::s3::S3Server;

#[tokio::test]
async fn blobs_live_in_an_s3_bucket_with_multipart_uploads_and_a_missing_bucket_fails_at_start() {
    let s3 = S3Server::start();
    let r = client()
        .put(format!("{}/crease-test", s3.url))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "create bucket: {}", r.status());
    let (_d, dir) = tmp();
    let env = s3.env();
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (*k, v.as_str())).collect();
    let s = Server::start(
        &dir.join("data"),
        &["--workers", "1", "--blobs", "s3://crease-test/farm"],
        &env,
    );
    let id = submit_ok(&s, "pipeline=normals", cloud(3_000)).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 60).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let out = ply::parse(&result_bytes(&s, &id, "ply").await)
        .unwrap()
        .cloud;
    assert_eq!(out.len(), 3_000);
    assert!(out.normals.is_some());
    let keys = s3.keys("crease-test").await;
    assert!(keys.contains(&format!("farm/inputs/{id}.ply")), "{keys}");
    assert!(keys.contains(&format!("farm/results/{id}.ply")), "{keys}");
    assert!(
        !dir.join("data/blobs").exists(),
        "nothing is kept on the local disk"
    );
    // An input over one 8 MiB part goes up as a multipart upload, whole before the 202.
    let big = cloud(800_000);
    assert!(big.len() > 9 << 20);
    let big_id = submit_ok(&s, "pipeline=normals", big).await;
    let keys = s3.keys("crease-test").await;
    assert!(
        keys.contains(&format!("farm/inputs/{big_id}.ply")),
        "{keys}"
    );
    let _ = client()
        .delete(format!("{}/v1/jobs/{big_id}", s.url))
        .send()
        .await;
    // Losing the bucket turns /readyz 503; it recovers on its own once the bucket is back.
    let ready = || async {
        client()
            .get(format!("{}/readyz", s.url))
            .send()
            .await
            .unwrap()
            .status()
    };
    assert_eq!(ready().await, 200);
    let r = client()
        .post(format!("{}/moto-api/reset", s3.url))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success());
    assert_eq!(ready().await, 503, "bucket gone");
    client()
        .put(format!("{}/crease-test", s3.url))
        .send()
        .await
        .unwrap();
    assert_eq!(ready().await, 200, "bucket back");
    // A bucket that does not exist: one line naming it, before serving.
    let o = Command::new(env!("CARGO_BIN_EXE_crease"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(dir.join("other"))
        .args(["--blobs", "s3://no-such-bucket/x"])
        .envs(env.iter().copied())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("no-such-bucket"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// `crease serve` with `args` that must fail before serving: its stderr.
fn serve_fails(dir: &Path, args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_crease"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(dir)
        .args(args)
        .output()
        .unwrap();
    assert!(!o.status.success(), "{args:?} started");
    let err = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    err
}

#[tokio::test]
async fn a_lost_database_turns_readyz_503_and_bad_store_urls_fail_at_start() {
    let pg = common::pg::PgServer::shared();
    let url = pg.database("readyz");
    let (_d, dir) = tmp();
    let s = Server::start(&dir.join("a"), &["--workers", "1", "--store", &url], &[]);
    let ready = || async {
        client()
            .get(format!("{}/readyz", s.url))
            .send()
            .await
            .unwrap()
            .status()
    };
    assert_eq!(ready().await, 200);
    // The database refuses connections and drops the open ones.
    pg.psql("postgres", "ALTER DATABASE readyz ALLOW_CONNECTIONS false")
        .unwrap();
    pg.psql(
        "postgres",
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = 'readyz'",
    )
    .unwrap();
    assert_eq!(ready().await, 503, "database gone");
    pg.psql("postgres", "ALTER DATABASE readyz ALLOW_CONNECTIONS true")
        .unwrap();
    let t = Instant::now();
    while ready().await != 200 {
        assert!(t.elapsed() < Duration::from_secs(20), "no recovery");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Jobs run again once the database is back.
    let id = submit_ok(&s, "pipeline=normals", cloud(2_000)).await;
    assert_eq!(
        wait_state(&s, &id, &["succeeded", "failed"], 60).await["state"],
        "succeeded"
    );
    drop(s);

    let nobody = common::pg::PgServer::unreachable_url();
    let err = serve_fails(&dir.join("b"), &["--store", &nobody]);
    assert!(
        err.contains("cannot connect to postgres://crease@127.0.0.1"),
        "{err}"
    );
    let wrong_user = url.replace("crease@", "nosuchuser:pw@");
    let err = serve_fails(&dir.join("c"), &["--store", &wrong_user]);
    assert!(
        err.contains("nosuchuser:***@") && !err.contains(":pw@"),
        "{err}"
    );
    let err = serve_fails(&dir.join("d"), &["--store", "mysql://x/y"]);
    assert!(err.contains("use sqlite://PATH or postgres://"), "{err}");
}

#[tokio::test]
async fn file_blobs_go_through_object_store_in_the_data_dir_layout_and_survive_a_restart() {
    let (_d, dir) = tmp();
    let blobs = dir.join("shared");
    let url = format!("file://{}", blobs.display());
    let args = ["--workers", "1", "--blobs", url.as_str()];
    let s = Server::start(&dir.join("data"), &args, &[]);
    let id = submit_ok(&s, "pipeline=normals", cloud(3_000)).await;
    let j = wait_state(&s, &id, &["succeeded", "failed"], 60).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    for kind in ["inputs", "results"] {
        let f = blobs.join(format!("blobs/{kind}/{id}.ply"));
        assert!(f.is_file(), "{} is missing", f.display());
    }
    assert!(!dir.join("data/blobs").exists(), "blobs live under file://");
    let before = result_bytes(&s, &id, "ply").await;
    s.kill9();
    let s = Server::start(&dir.join("data"), &args, &[]);
    assert_eq!(
        result_bytes(&s, &id, "ply").await,
        before,
        "the result survives"
    );
    // A big input goes up in parts and comes back whole as the job's input.
    let big_id = submit_ok(&s, "pipeline=normals", cloud(800_000)).await;
    let big = blobs.join(format!("blobs/inputs/{big_id}.ply"));
    assert!(big.metadata().unwrap().len() > 9 << 20);
    assert_eq!(
        ply::parse(&std::fs::read(&big).unwrap())
            .unwrap()
            .cloud
            .len(),
        800_000
    );
    let _ = client()
        .delete(format!("{}/v1/jobs/{big_id}", s.url))
        .send()
        .await;
}
