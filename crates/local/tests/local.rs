//! The one-command local study (`skate-local`): a real RL study with a tiny training budget
//! runs to completion, prints the leaderboard, writes the report; running it again resumes the
//! finished study instead of starting a new one.

use std::process::Command;

#[test]
fn local_study_completes_reports_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/study-rl-tiny.toml"
    );
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_skate-local"))
            .args(["--config", config, "--workers", "2", "--dir"])
            .arg(dir.path())
            .output()
            .expect("skate-local runs")
    };
    let out = run();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "skate-local failed:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains("by observed J"),
        "no leaderboard printed:\n{stdout}"
    );
    assert!(stderr.contains("created study"), "{stderr}");
    let report = dir.path().join("report");
    for f in [
        "report.md",
        "convergence.svg",
        "posterior.svg",
        "leaderboard.json",
        "trials.json",
    ] {
        assert!(report.join(f).is_file(), "missing report file {f}");
    }
    let lb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("leaderboard.json")).unwrap())
            .unwrap();
    let js: Vec<f64> = lb["by_observed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["j"].as_f64().unwrap())
        .collect();
    assert_eq!(
        js.len(),
        4,
        "every trial of the budget is on the leaderboard"
    );
    assert!(
        js.windows(2).all(|w| w[0] <= w[1]),
        "leaderboard sorted: {js:?}"
    );
    assert!(js.iter().all(|j| j.is_finite() && *j > 0.0));
    assert!(
        std::fs::read_to_string(report.join("convergence.svg"))
            .unwrap()
            .contains("<polyline")
    );

    // Again: the same database, the same (finished) study.
    let again = run();
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert!(stderr.contains("resuming study"), "{stderr}");
    let lb2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("leaderboard.json")).unwrap())
            .unwrap();
    assert_eq!(
        lb2["by_observed"].as_array().unwrap().len(),
        4,
        "no new trials on a rerun of a finished study"
    );

    // The report of the same study from a coordinator serving its database elsewhere (what
    // studies/bank.sh writes): the same leaderboard, convergence and posterior.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let opts = skate_coordinator::server::ServeOptions {
        db: dir.path().join("coordinator.db"),
        bind: format!("127.0.0.1:{port}"),
        auth: skate_coordinator::auth::Auth {
            worker_token: Some("worker-token-0123456789".into()),
            admin_token: Some("admin-token-0123456789ab".into()),
            public_reads: true,
            disabled: false,
        },
        max_body: 1 << 20,
        max_artifact: 256 << 20,
        durability: skate_coordinator::db::Durability::Normal,
    };
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    let server = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(skate_coordinator::server::serve(opts, async move {
            let _ = stop_rx.wait_for(|s| *s).await;
        }))
        .map_err(|e| e.to_string())
    });
    let rt = tokio::runtime::Runtime::new().unwrap();
    let url = format!("http://127.0.0.1:{port}");
    let elsewhere = dir.path().join("report-elsewhere");
    let written = rt.block_on(async {
        for _ in 0..200 {
            if let Ok(d) = skate_local::report_from(&url, None, 1, &elsewhere).await {
                return d;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        panic!("no report from {url}")
    });
    assert_eq!(written, elsewhere);
    for f in [
        "report.md",
        "convergence.svg",
        "posterior.svg",
        "leaderboard.json",
    ] {
        assert_eq!(
            std::fs::read_to_string(report.join(f)).unwrap(),
            std::fs::read_to_string(elsewhere.join(f)).unwrap(),
            "{f} differs"
        );
    }
    // an unknown study is an error, and writes nothing
    let none = dir.path().join("report-none");
    assert!(
        rt.block_on(skate_local::report_from(&url, None, 99, &none))
            .is_err()
    );
    assert!(!none.exists());
    let _ = stop_tx.send(true);
    server.join().unwrap().unwrap();
}
