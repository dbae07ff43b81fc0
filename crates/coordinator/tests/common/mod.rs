//! Helpers of the integration tests: real processes, real SQLite files in temp dirs, real HTTP
//! on 127.0.0.1. Shared by this crate's tests and skate-worker's (included by path).
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use skate_coordinator::{Client, StudyConfig};

pub const WORKER_TOKEN: &str = "test-worker-token-0123";
pub const ADMIN_TOKEN: &str = "test-admin-token-4567";

/// The coordinator binary: this package's, or the one built beside the worker.
pub fn coordinator_bin() -> PathBuf {
    if let Some(p) = option_env!("CARGO_BIN_EXE_coordinator") {
        return PathBuf::from(p);
    }
    sibling_bin("coordinator")
}

/// A binary in the same target folder as this test's package binaries.
pub fn sibling_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let p = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .join(name);
    assert!(
        p.exists(),
        "{} not built: run `cargo test --release -p skate-coordinator -p skate-worker` (both packages) or build it first",
        p.display()
    );
    p
}

/// A free loopback port (bound and released; the coordinator binds it with SO_REUSEADDR).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

/// A coordinator process on a fixed port and database file.
pub struct Coord {
    child: Option<Child>,
    pub port: u16,
    pub db: PathBuf,
    pub dir: PathBuf,
    starts: u32,
    extra: Vec<String>,
}

impl Coord {
    pub fn start(dir: &Path, extra: &[&str]) -> Coord {
        let mut c = Coord {
            child: None,
            port: free_port(),
            db: dir.join("coordinator.db"),
            dir: dir.to_path_buf(),
            starts: 0,
            extra: extra.iter().map(|s| s.to_string()).collect(),
        };
        c.spawn();
        c
    }

    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    fn spawn(&mut self) {
        self.starts += 1;
        let log = std::fs::File::create(self.dir.join(format!("coordinator-{}.log", self.starts)))
            .expect("log file");
        let mut child = Command::new(coordinator_bin())
            .arg("serve")
            .arg("--db")
            .arg(&self.db)
            .arg("--bind")
            .arg(format!("127.0.0.1:{}", self.port))
            .args(&self.extra)
            .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
            .env("SKATE_ADMIN_TOKEN", ADMIN_TOKEN)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("spawn coordinator");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if line.starts_with("listening on") {
                    let _ = tx.send(());
                }
            }
        });
        if rx.recv_timeout(Duration::from_secs(30)).is_err() {
            let _ = child.kill();
            panic!("coordinator did not start; see {}", self.dir.display());
        }
        self.child = Some(child);
    }

    /// SIGKILL, no shutdown of any kind.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    pub fn restart(&mut self) {
        self.kill();
        self.spawn();
    }
}

impl Drop for Coord {
    fn drop(&mut self) {
        self.kill();
    }
}

pub fn admin(url: &str) -> Client {
    Client::new(url, Some(ADMIN_TOKEN.into())).expect("client")
}

pub fn worker_client(url: &str) -> Client {
    Client::new(url, Some(WORKER_TOKEN.into())).expect("client")
}

/// An analytic Forrester study.
pub fn analytic_study(
    name: &str,
    budget: u64,
    max_parallel: u64,
    delay_ms: u64,
    lease_s: f64,
    heartbeat_s: f64,
    extra_toml: &str,
) -> StudyConfig {
    let text = format!(
        "name = \"{name}\"\ntrial_budget = {budget}\nmax_parallel = {max_parallel}\nlease_seconds = {lease_s}\nheartbeat_seconds = {heartbeat_s}\n{extra_toml}\n[objective]\nkind = \"analytic\"\nfunction = \"forrester\"\ndelay_ms = {delay_ms}\n"
    );
    StudyConfig::parse(&text).expect("test config parses")
}

/// Poll `f` until it returns Some, or panic after `timeout`.
pub async fn wait_for<T, F, Fut>(what: &str, timeout: Duration, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let t0 = Instant::now();
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Open the database file read-only (checks that bypass the API).
pub async fn db(path: &Path) -> sqlx::SqlitePool {
    use std::str::FromStr;
    let opts =
        sqlx::sqlite::SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))
            .expect("url")
            .read_only(true);
    sqlx::sqlite::SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(opts)
        .await
        .expect("open db")
}

pub async fn count(pool: &sqlx::SqlitePool, sql: &str) -> i64 {
    let (n,): (i64,) = sqlx::query_as(sql).fetch_one(pool).await.expect(sql);
    n
}

/// Every row of every table as text: the database "unchanged" check.
pub async fn dump(path: &Path) -> String {
    let pool = db(path).await;
    let mut out = String::new();
    for t in [
        "studies",
        "trials",
        "leases",
        "observations",
        "events",
        "artifacts",
        "trial_artifacts",
    ] {
        let cols: Vec<(String,)> =
            sqlx::query_as(&format!("SELECT name FROM pragma_table_info('{t}')"))
                .fetch_all(&pool)
                .await
                .expect("columns");
        let list = cols
            .iter()
            .map(|c| c.0.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        let rows: Vec<(String,)> = sqlx::query_as(&format!(
            "SELECT json_array({list}) FROM {t} ORDER BY rowid"
        ))
        .fetch_all(&pool)
        .await
        .expect("rows");
        out.push_str(&format!("{t}: {rows:?}\n"));
    }
    pool.close().await;
    out
}

/// A result with J only: no SEM, metrics or artifacts.
pub fn plain_result(trial_id: i64, j: f64) -> skate_coordinator::api::ResultRequest {
    skate_coordinator::api::ResultRequest {
        trial_id,
        j,
        j_sem: None,
        metrics: None,
        checkpoint_sha256: None,
        metrics_sha256: None,
        artifacts: Default::default(),
    }
}
