//! Scale-out end to end: three replicas of the real binary on one PostgreSQL and one S3
//! bucket (both real servers started here), a replica killed with SIGKILL while it runs a job,
//! then a rolling restart of all three. Nothing accepted is lost and nothing ends twice.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::pg::PgServer;
use common::s3::S3Server;
use crease::core::sampling::sample_uniform;
use crease::core::shapes;
use futures::StreamExt;
use serde_json::Value;

struct Replica {
    name: String,
    args: Vec<String>,
    env: Vec<(&'static str, String)>,
    child: Option<Child>,
    url: String,
}

impl Replica {
    fn start(name: &str, dir: &Path, store: &str, env: Vec<(&'static str, String)>) -> Replica {
        Replica::with_workers(name, dir, store, env, 1)
    }

    fn with_workers(
        name: &str,
        dir: &Path,
        store: &str,
        env: Vec<(&'static str, String)>,
        workers: usize,
    ) -> Replica {
        let args = vec![
            "serve".into(),
            "--addr".into(),
            "127.0.0.1:0".into(),
            "--data-dir".into(),
            dir.join(name).display().to_string(),
            "--store".into(),
            store.into(),
            "--blobs".into(),
            "s3://farm/jobs".into(),
            "--workers".into(),
            workers.to_string(),
            "--replica-id".into(),
            name.into(),
            "--lease-secs".into(),
            "3".into(),
        ];
        let mut r = Replica {
            name: name.into(),
            args,
            env,
            child: None,
            url: String::new(),
        };
        r.spawn();
        r
    }

    fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(format!("{}.log", self.args[4]))
            .unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_crease"));
        cmd.args(&self.args)
            .env_remove("CREASE_TOKENS")
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(log);
        for (k, v) in &self.env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start crease serve");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        self.url = line.trim().rsplit(' ').next().unwrap().to_string();
        assert!(
            self.url.starts_with("http://127.0.0.1:"),
            "{}: unexpected first line {line:?}; see {}.log",
            self.name,
            self.args[4]
        );
        self.child = Some(child);
    }

    fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().unwrap();
            c.wait().unwrap();
        }
    }

    /// SIGTERM, wait for the exit, start again (a rolling update's step).
    fn restart(&mut self) {
        if let Some(mut c) = self.child.take() {
            let ok = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status()
                .unwrap()
                .success();
            assert!(ok);
            let t = Instant::now();
            while c.try_wait().unwrap().is_none() {
                assert!(
                    t.elapsed() < Duration::from_secs(30),
                    "{} did not stop within 30 s of SIGTERM",
                    self.name
                );
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        self.spawn();
    }
}

impl Drop for Replica {
    fn drop(&mut self) {
        self.kill9();
    }
}

fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

async fn ready(url: &str) {
    let t = Instant::now();
    loop {
        if let Ok(r) = client().get(format!("{url}/readyz")).send().await {
            if r.status() == 200 {
                return;
            }
        }
        assert!(t.elapsed() < Duration::from_secs(30), "{url} not ready");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Follows `job`'s events across replicas: on a cut stream it reconnects to the next replica
/// with Last-Event-ID. Returns the (id, kind, data) seen, ending with `done`.
async fn follow(
    urls: Arc<Mutex<Vec<String>>>,
    job: String,
    log: Arc<Mutex<Vec<(u64, String, Value)>>>,
) {
    let mut last: Option<u64> = None;
    for attempt in 0.. {
        assert!(attempt < 50, "too many reconnects");
        let url = {
            let u = urls.lock().unwrap();
            u[attempt % u.len()].clone()
        };
        let mut req = client()
            .get(format!("{url}/v1/jobs/{job}/events"))
            .timeout(Duration::from_secs(300));
        if let Some(l) = last {
            req = req.header("Last-Event-ID", l.to_string());
        }
        let Ok(resp) = req.send().await else {
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        };
        let mut body = resp.bytes_stream();
        let mut buf = String::new();
        while let Some(Ok(chunk)) = body.next().await {
            buf.push_str(&String::from_utf8_lossy(&chunk));
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                let (mut id, mut kind, mut data) = (None, String::new(), Value::Null);
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("id:") {
                        id = v.trim().parse().ok();
                    } else if let Some(v) = line.strip_prefix("event:") {
                        kind = v.trim().into();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        data = serde_json::from_str(v.trim()).unwrap_or(Value::Null);
                    }
                }
                if kind.is_empty() {
                    continue;
                }
                if id.is_some() {
                    last = id;
                }
                let done = kind == "done";
                log.lock().unwrap().push((id.unwrap_or(0), kind, data));
                if done {
                    return;
                }
            }
        }
    }
}

fn sphere(n: usize) -> Vec<u8> {
    let c = sample_uniform(&shapes::icosphere(1.0, 4), n, 7);
    crease::io::ply::to_bytes(
        &crease::core::cloud::PointCloud::from_positions(c.positions),
        false,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_api_only_replica_streams_and_cancels_a_job_another_replica_runs() {
    let pg = PgServer::shared();
    let store = pg.database("api_only");
    let s3 = S3Server::start();
    s3.create_bucket("farm").await;
    let tmp = tempfile::tempdir().unwrap();
    let api = Replica::with_workers("api", tmp.path(), &store, s3.env(), 0);
    let worker = Replica::with_workers("worker", tmp.path(), &store, s3.env(), 1);
    ready(&api.url).await;
    ready(&worker.url).await;
    // Six smoothings of 100,000 points run for seconds, so the cancel (seen at the worker's
    // next heartbeat) lands mid-run: one of 30,000 points takes 0.4 s since stop 44, and it
    // ended before the cancel did.
    let r = client()
        .post(format!(
            "{}/v1/jobs?pipeline=smooth,smooth,smooth,smooth,smooth,smooth",
            api.url
        ))
        .header("content-type", "application/ply")
        .body(sphere(100_000))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    // The api replica has no workers, so every progress event it streams came from the other.
    let seen = Arc::new(Mutex::new(Vec::new()));
    let urls = Arc::new(Mutex::new(vec![api.url.clone()]));
    let follower = tokio::spawn(follow(urls, id.clone(), seen.clone()));
    let t = Instant::now();
    while !seen.lock().unwrap().iter().any(|(_, k, _)| k == "progress") {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no progress via the api replica"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let r = client()
        .delete(format!("{}/v1/jobs/{id}", api.url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "cancel requested");
    // The worker replica sees the request at its next heartbeat (every lease/3 = 1 s).
    tokio::time::timeout(Duration::from_secs(30), follower)
        .await
        .expect("the stream ends with done")
        .unwrap();
    let (_, kind, data) = seen.lock().unwrap().last().cloned().unwrap();
    assert_eq!(
        (kind.as_str(), &data["state"]),
        ("done", &Value::from("cancelled"))
    );
    let j: Value = client()
        .get(format!("{}/v1/jobs/{id}", worker.url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(j["state"], "cancelled", "{j}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn three_replicas_survive_a_kill_9_and_a_rolling_restart_and_end_each_job_once() {
    let pg = PgServer::shared();
    let store = pg.database("scale_out");
    let s3 = S3Server::start();
    s3.create_bucket("farm").await;
    let tmp = tempfile::tempdir().unwrap();
    let dir: PathBuf = tmp.path().into();
    let mut replicas: Vec<Replica> = (0..3)
        .map(|i| Replica::start(&format!("r{i}"), &dir, &store, s3.env()))
        .collect();
    for r in &replicas {
        ready(&r.url).await;
    }
    let urls = Arc::new(Mutex::new(
        replicas.iter().map(|r| r.url.clone()).collect::<Vec<_>>(),
    ));

    // 30 jobs, round-robin over the replicas, each long enough (a few seconds) that its replica
    // can be killed between the first progress event and the end: at 6,000 points a job took
    // about a second and could end first.
    let body = sphere(24_000);
    let mut ids = Vec::new();
    for i in 0..30 {
        let r = client()
            .post(format!("{}/v1/jobs?pipeline=smooth", replicas[i % 3].url))
            .header("content-type", "application/ply")
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 202, "job {i}");
        let v: Value = r.json().await.unwrap();
        ids.push(v["id"].as_str().unwrap().to_string());
    }

    // A job running on r1 or r2, followed from r0 until its first progress event, then its
    // replica dies.
    let t = Instant::now();
    let (victim, owner) = loop {
        let rows = pg
            .psql(
                "scale_out",
                "SELECT id || ' ' || lease_owner FROM jobs WHERE state = 'running' AND lease_owner <> 'r0' ORDER BY started_ms LIMIT 1",
            )
            .unwrap();
        if let Some((id, o)) = rows.split_once(' ') {
            break (id.to_string(), o.to_string());
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no job ran on r1 or r2"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let r0_only = Arc::new(Mutex::new(vec![replicas[0].url.clone()]));
    let follower = tokio::spawn(follow(r0_only.clone(), victim.clone(), seen.clone()));
    let t = Instant::now();
    while !seen.lock().unwrap().iter().any(|(_, k, _)| k == "progress") {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "r0 saw no progress of a job {owner} runs: {:?}",
            seen.lock().unwrap()
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let k: usize = owner[1..].parse().unwrap();
    replicas[k].kill9();
    let killed_at = Instant::now();
    // The follower may now reconnect anywhere.
    *r0_only.lock().unwrap() = urls.lock().unwrap().clone();

    // The job comes back after the lease lapses (3 s) and another replica runs it.
    replicas[k].spawn();
    ready(&replicas[k].url).await;
    urls.lock().unwrap()[k] = replicas[k].url.clone();
    // A rolling restart of all three, while jobs run.
    for (i, r) in replicas.iter_mut().enumerate() {
        r.restart();
        ready(&r.url).await;
        urls.lock().unwrap()[i] = r.url.clone();
        *r0_only.lock().unwrap() = urls.lock().unwrap().clone();
    }

    // Every job ends, and succeeds.
    let t = Instant::now();
    let mut jobs: BTreeMap<String, Value> = BTreeMap::new();
    while jobs.len() < ids.len() {
        for (i, id) in ids.iter().enumerate() {
            if jobs.contains_key(id) {
                continue;
            }
            let url = urls.lock().unwrap()[i % 3].clone();
            let j: Value = client()
                .get(format!("{url}/v1/jobs/{id}"))
                .send()
                .await
                .unwrap()
                .json()
                .await
                .unwrap();
            if j["state"] != "queued" && j["state"] != "running" {
                jobs.insert(id.clone(), j);
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(240),
            "{} of 30 jobs ended in 240 s",
            jobs.len()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for (id, j) in &jobs {
        assert_eq!(j["state"], "succeeded", "{id}: {j}");
    }
    let v = &jobs[&victim];
    assert!(
        v["attempts"].as_u64().unwrap() >= 2,
        "the killed replica's job ran again: {v}"
    );
    assert!(killed_at.elapsed() > Duration::from_secs(3));

    // Exactly one end per job (one `done` event stored), one result object per job. A job's
    // state is recorded before its `done` event, so the last event may land just after the
    // poll above saw the last state.
    let count_done = || {
        pg.psql(
            "scale_out",
            "SELECT count(*) || ' ' || count(DISTINCT job_id) FROM job_events WHERE kind = 'done'",
        )
        .unwrap()
    };
    let waited = Instant::now();
    let mut done = count_done();
    while done.split(' ').next().and_then(|n| n.parse::<u32>().ok()) < Some(30)
        && waited.elapsed() < Duration::from_secs(10)
    {
        tokio::time::sleep(Duration::from_millis(100)).await;
        done = count_done();
    }
    assert_eq!(done, "30 30", "done events, jobs with one");
    let listing = s3.keys("farm").await;
    let results: Vec<&str> = listing
        .split("<Key>")
        .skip(1)
        .filter_map(|k| k.split("</Key>").next())
        .filter(|k| k.starts_with("jobs/results/"))
        .collect();
    let distinct: BTreeSet<&str> = results.iter().copied().collect();
    assert_eq!((results.len(), distinct.len()), (30, 30), "{results:?}");
    for id in &ids {
        assert!(distinct.contains(format!("jobs/results/{id}.ply").as_str()));
    }

    // The follower on r0 saw the other replica's progress, then the end; ids only grow.
    tokio::time::timeout(Duration::from_secs(60), follower)
        .await
        .expect("the follower got `done`")
        .unwrap();
    let seen = seen.lock().unwrap();
    assert_eq!(seen.last().unwrap().1, "done");
    assert_eq!(seen.last().unwrap().2["state"], "succeeded", "{seen:?}");
    let ev_ids: Vec<u64> = seen.iter().map(|e| e.0).filter(|&i| i > 0).collect();
    assert!(
        ev_ids.windows(2).all(|w| w[0] < w[1]),
        "event ids increase: {ev_ids:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn regression_a_lost_done_notification_still_ends_the_stream() {
    let pg = PgServer::shared();
    let store = pg.database("lost_done");
    let s3 = S3Server::start();
    s3.create_bucket("farm").await;
    let tmp = tempfile::tempdir().unwrap();
    let api = Replica::with_workers("api", tmp.path(), &store, s3.env(), 0);
    ready(&api.url).await;
    let r = client()
        .post(format!("{}/v1/jobs?pipeline=normals", api.url))
        .header("content-type", "application/ply")
        .body(sphere(1_000))
        .send()
        .await
        .unwrap();
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let urls = Arc::new(Mutex::new(vec![api.url.clone()]));
    let follower = tokio::spawn(follow(urls, id.clone(), seen.clone()));
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The job ends with no NOTIFY at all, as when a listener was reconnecting.
    pg.psql(
        "lost_done",
        &format!("UPDATE jobs SET state = 'failed', error_code = 'x', error_message = 'y', finished_ms = 1 WHERE id = '{id}'"),
    )
    .unwrap();
    tokio::time::timeout(Duration::from_secs(20), follower)
        .await
        .expect("the stream ends from the job row")
        .unwrap();
    let (_, kind, data) = seen.lock().unwrap().last().cloned().unwrap();
    assert_eq!(
        (kind.as_str(), &data["state"]),
        ("done", &Value::from("failed"))
    );
}
