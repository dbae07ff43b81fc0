//! The served OpenAPI document describes the server exactly: schemathesis (PyPI) generates
//! requests from the document of a live `coordinator serve` and checks every answer (no 5xx;
//! status codes, content types and bodies as declared; schema-valid requests accepted, with
//! the state-dependent refusals listed in `tests/schemathesis.toml`). Bounded: 20 examples per
//! operation, 240 s, a fixed seed.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use skate_system_tests::{prerequisite, repo_root, runs, skip_requested};

const WORKER_TOKEN: &str = "openapi-worker-token-5b1d";
const ADMIN_TOKEN: &str = "openapi-admin-token-c83e";

/// `target/<profile>/coordinator`, built beside this test by `cargo test --workspace`.
fn coordinator_bin() -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let p = exe
        .parent()
        .and_then(std::path::Path::parent)
        .expect("target dir")
        .join("coordinator");
    assert!(
        p.exists(),
        "{} not built: run `cargo test --workspace --release`",
        p.display()
    );
    p
}

#[test]
fn served_openapi_document_matches_the_server() {
    if skip_requested("OpenAPI conformance test") {
        return;
    }
    if !prerequisite(
        "OpenAPI conformance test",
        runs("schemathesis", &["--version"]),
        "schemathesis",
        "install it with `pip install schemathesis==4.32.5`",
    ) {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port();
    let mut coord = Command::new(coordinator_bin())
        .args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--db"])
        .arg(dir.path().join("coordinator.db"))
        .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
        .env("SKATE_ADMIN_TOKEN", ADMIN_TOKEN)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn coordinator");
    let stdout = coord.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.starts_with("listening on") {
                let _ = tx.send(());
            }
        }
    });
    if rx.recv_timeout(Duration::from_secs(30)).is_err() {
        let _ = coord.kill();
        panic!("the coordinator did not start");
    }
    let out = Command::new("schemathesis")
        .arg("--config-file")
        .arg(repo_root().join("tests/schemathesis.toml"))
        .args([
            "run",
            &format!("http://127.0.0.1:{port}/openapi.json"),
            "-H",
            &format!("Authorization: Bearer {ADMIN_TOKEN}"),
            "--max-time",
            "240",
            "--no-color",
        ])
        .current_dir(dir.path())
        .output()
        .expect("run schemathesis");
    let _ = coord.kill();
    let _ = coord.wait();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "schemathesis found disagreements between the OpenAPI document and the server:\n{text}"
    );
    // Every operation but the schema's own route (schemathesis leaves /openapi.json out).
    let n = skate_coordinator::http::ROUTES.len() - 1;
    assert!(
        text.contains(&format!("Selected: {n}/{n}")) && text.contains(&format!("Tested: {n}")),
        "schemathesis did not test all {n} operations:\n{text}"
    );
}
