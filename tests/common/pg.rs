//! A real PostgreSQL server for tests: Debian's `postgresql` binaries, a fresh cluster in a
//! temp dir on a free loopback port, run as the `postgres` user when the tests run as root
//! (PostgreSQL refuses root). One server per test process; a watchdog shell stops it and
//! removes its files when the test process exits, however it exits. The library's unit tests
//! include this file too, so there is one harness.
#![allow(dead_code)]

use std::net::TcpListener;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// A running test cluster.
pub struct PgServer {
    /// The watchdog shell; it outlives this handle on purpose (see the module docs).
    _watchdog: std::process::Child,
    bin: PathBuf,
    port: u16,
    dir: PathBuf,
}

fn pg_bin() -> PathBuf {
    if let Ok(b) = std::env::var("CREASE_PG_BIN") {
        return PathBuf::from(b);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|d| d.flatten().map(|e| e.path().join("bin")).collect())
        .unwrap_or_default();
    found.retain(|b| b.join("initdb").exists());
    found.sort();
    found.pop().unwrap_or_else(|| {
        panic!(
            "PostgreSQL is not installed: apt-get install postgresql (Debian), or set \
             CREASE_PG_BIN to the folder holding initdb and postgres; `.ci/run` installs it"
        )
    })
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// `sh -c script`, as the `postgres` user when we are root.
fn sh(script: &str) -> Command {
    let mut c = if is_root() {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--", "sh", "-c", script]);
        c
    } else {
        let mut c = Command::new("sh");
        c.args(["-c", script]);
        c
    };
    c.stdin(Stdio::null());
    c
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

impl PgServer {
    /// The test process's server, started on first use.
    pub fn shared() -> &'static PgServer {
        static SERVER: OnceLock<PgServer> = OnceLock::new();
        SERVER.get_or_init(PgServer::start)
    }

    fn start() -> PgServer {
        let bin = pg_bin();
        let dir = tempfile::Builder::new()
            .prefix("crease-pg-")
            .tempdir()
            .expect("temp dir")
            .keep();
        if is_root() {
            let ok = Command::new("chown")
                .args(["-R", "postgres:postgres"])
                .arg(&dir)
                .status()
                .is_ok_and(|s| s.success());
            assert!(ok, "chown {} to postgres", dir.display());
        }
        let d = dir.display().to_string();
        let b = bin.display().to_string();
        let init = sh(&format!(
            "'{b}/initdb' -D '{d}/data' -U crease -A trust -E UTF8 --no-sync > '{d}/initdb.log' 2>&1"
        ))
        .status()
        .expect("run initdb");
        assert!(init.success(), "initdb failed; see {d}/initdb.log");
        let port = free_port();
        let me = std::process::id();
        // The watchdog: PostgreSQL lives while this test process does.
        let script = format!(
            "'{b}/postgres' -D '{d}/data' -p {port} -k '{d}' -c listen_addresses=127.0.0.1 \
             -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=300 \
             > '{d}/server.log' 2>&1 & pg=$!; \
             while [ -d /proc/{me} ] && kill -0 $pg 2>/dev/null; do sleep 0.5; done; \
             kill -INT $pg 2>/dev/null; wait $pg; rm -rf '{d}'"
        );
        let watchdog = sh(&script)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start postgres");
        let server = PgServer {
            _watchdog: watchdog,
            bin,
            port,
            dir,
        };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(30) {
            if server.psql("postgres", "SELECT 1").is_ok() {
                return server;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("postgres did not start on port {port}; see {d}/server.log");
    }

    /// Runs `sql` in database `db` with psql; the error is psql's stderr.
    pub fn psql(&self, db: &str, sql: &str) -> Result<String, String> {
        let out = Command::new(self.bin.join("psql"))
            .args(["-h", "127.0.0.1", "-U", "crease", "-X", "-A", "-t", "-q"])
            .args(["-p", &self.port.to_string(), "-d", db, "-c", sql])
            .stdin(Stdio::null())
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
        } else {
            Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
        }
    }

    /// The URL of database `name`, created if it does not exist.
    pub fn database(&self, name: &str) -> String {
        let exists = self
            .psql(
                "postgres",
                &format!("SELECT 1 FROM pg_database WHERE datname = '{name}'"),
            )
            .expect("list databases");
        if exists != "1" {
            self.psql("postgres", &format!("CREATE DATABASE \"{name}\""))
                .expect("create database");
        }
        format!("postgres://crease@127.0.0.1:{}/{name}", self.port)
    }

    /// A URL naming a database on a port where nothing listens.
    pub fn unreachable_url() -> String {
        format!("postgres://crease@127.0.0.1:{}/nothing", free_port())
    }

    /// The server's port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The cluster's folder (data, logs).
    pub fn dir(&self) -> &std::path::Path {
        &self.dir
    }
}
