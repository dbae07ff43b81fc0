//! The per-trial artifacts of a result (`artifacts: {kind: sha256}`) and the dashboard,
//! against a real `coordinator serve` process. The dashboard test drives Debian's `chromium` in
//! headless mode on the page served by the coordinator and checks the rendered DOM (studies,
//! convergence, posterior, training curves, artifact links), then saves a screenshot to
//! `target/ci-artifacts/dashboard.png`.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use skate_coordinator::Client;
use skate_coordinator::api::*;

const ITERATIONS: usize = 30;

async fn lease_one(w: &Client) -> Lease {
    let req = LeaseRequest {
        worker: "dash-worker".into(),
        kinds: vec![ObjectiveKind::Analytic],
    };
    wait_for("a lease", Duration::from_secs(30), || async {
        match w.lease(&req).await {
            Ok(LeaseResponse::Lease(l)) => Some(l),
            _ => None,
        }
    })
    .await
}

/// A metrics.jsonl with the trainer's field names (crates/trainer IterationMetrics), shaped
/// like a training that converges to `j`.
fn metrics_jsonl(j: f64) -> String {
    let mut s = String::new();
    for i in 0..ITERATIONS {
        let t = i as f64;
        let line = serde_json::json!({
            "iteration": i,
            "env_steps": (i as u64 + 1) * 4096,
            "mean_reward": 18.0 * (1.0 - (-t / 7.0).exp()) - 2.0,
            "cot": j * (1.0 + 1.5 * (-t / 5.0).exp()) + 0.05 * (t * 1.7).sin().abs(),
            "j": j * (1.0 + 1.2 * (-t / 6.0).exp()),
            "j_sem": 0.02,
            "fall_rate": 0.6 * (-t / 4.0).exp(),
        });
        s.push_str(&line.to_string());
        s.push('\n');
    }
    s
}

fn replay_html(trial: i64) -> String {
    format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>replay {trial}</title></head><body><h1>Replay of trial {trial}</h1><canvas id=\"c\"></canvas><script>document.body.dataset.replay = \"ok\";</script></body></html>"
    )
}

fn dircot_svg(j: f64) -> String {
    let pts: Vec<String> = (0..36)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 36.0;
            let r = 60.0 + 30.0 * (j.abs().min(3.0) / 3.0) * (2.0 * a).cos();
            format!("{:.1},{:.1}", 100.0 + r * a.cos(), 100.0 + r * a.sin())
        })
        .collect();
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"0 0 200 200\"><circle cx=\"100\" cy=\"100\" r=\"90\" fill=\"none\" stroke=\"#ccc\"/><polygon points=\"{}\" fill=\"rgba(47,111,222,0.3)\" stroke=\"#2f6fde\"/></svg>",
        pts.join(" ")
    )
}

fn objective(f: &str, x: &[f64]) -> f64 {
    match f {
        "forrester" => skate_bo::testfns::forrester(x),
        _ => skate_bo::testfns::branin(x),
    }
}

/// What the studies of a populated coordinator look like.
struct Populated {
    forrester: i64,
    branin: i64,
    /// (study id, trial id) of the trials with and without the extra artifacts.
    with_extra: Vec<(i64, i64)>,
    without_extra: Vec<(i64, i64)>,
    /// Uploaded contents by trial id and kind.
    files: BTreeMap<(i64, String), Vec<u8>>,
}

/// Lease and finish `n` trials (every one with a checkpoint and metrics; every other one also
/// with a replay and a directional CoT), the way a worker does.
async fn run_trials(w: &Client, f: &str, n: usize, p: &mut Populated) {
    for k in 0..n {
        let l = lease_one(w).await;
        let j = objective(f, &l.design);
        let metrics = metrics_jsonl(j).into_bytes();
        let checkpoint = format!("policy of trial {} at {:?}", l.trial_id, l.design).into_bytes();
        let mut extra = BTreeMap::new();
        let mut files = vec![
            ("checkpoint", checkpoint.clone()),
            ("metrics", metrics.clone()),
        ];
        if k % 2 == 0 {
            let replay = replay_html(l.trial_id).into_bytes();
            let dircot = dircot_svg(j).into_bytes();
            extra.insert(
                "replay".to_string(),
                w.upload(replay.clone()).await.unwrap(),
            );
            extra.insert(
                "dircot".to_string(),
                w.upload(dircot.clone()).await.unwrap(),
            );
            files.push(("replay", replay));
            files.push(("dircot", dircot));
            p.with_extra.push((l.study_id, l.trial_id));
        } else {
            p.without_extra.push((l.study_id, l.trial_id));
        }
        let req = ResultRequest {
            trial_id: l.trial_id,
            j,
            j_sem: Some(0.01),
            metrics: Some(serde_json::json!({"iterations": ITERATIONS})),
            checkpoint_sha256: Some(w.upload(checkpoint).await.unwrap()),
            metrics_sha256: Some(w.upload(metrics).await.unwrap()),
            artifacts: extra,
        };
        let r = w.result(l.lease_id, &req).await.unwrap();
        assert!(!r.duplicate);
        for (kind, data) in files {
            p.files.insert((l.trial_id, kind.to_string()), data);
        }
    }
}

/// A finished 1D Forrester study (6 trials) and a running 2D Branin study (7 of 12 done, one
/// running with progress).
async fn populate(url: &str) -> Populated {
    let (a, w) = (admin(url), worker_client(url));
    let mut p = Populated {
        forrester: 0,
        branin: 0,
        with_extra: vec![],
        without_extra: vec![],
        files: BTreeMap::new(),
    };
    let cfg = StudyConfigText::new("dash-forrester-1d", "forrester", 6, 3).parse();
    p.forrester = a.create_study(&cfg).await.unwrap().summary.id;
    run_trials(&w, "forrester", 6, &mut p).await;
    let cfg = StudyConfigText::new("dash-branin-2d", "branin", 12, 4).parse();
    p.branin = a.create_study(&cfg).await.unwrap().summary.id;
    run_trials(&w, "branin", 7, &mut p).await;
    let running = lease_one(&w).await;
    let hb = w
        .heartbeat(
            running.lease_id,
            &HeartbeatRequest {
                trial_id: running.trial_id,
                progress: Some(
                    serde_json::json!({"iteration": 12, "total": 30, "mean_reward": 4.5}),
                ),
                checkpoint: None,
            },
        )
        .await
        .unwrap();
    assert_eq!(hb.status, LeaseStatus::Ok);
    p
}

struct StudyConfigText(String);

impl StudyConfigText {
    fn new(name: &str, function: &str, budget: u64, n_initial: u64) -> Self {
        Self(format!(
            "name = \"{name}\"\ntrial_budget = {budget}\nmax_parallel = 2\nlease_seconds = 120\nheartbeat_seconds = 30\n[objective]\nkind = \"analytic\"\nfunction = \"{function}\"\n[optimizer]\nseed = 7\nn_initial = {n_initial}\n"
        ))
    }
    fn parse(&self) -> skate_coordinator::StudyConfig {
        skate_coordinator::StudyConfig::parse(&self.0).expect("test config parses")
    }
}

async fn get(url: &str, token: Option<&str>) -> reqwest::Response {
    let mut rb = reqwest::Client::new().get(url);
    if let Some(t) = token {
        rb = rb.bearer_auth(t);
    }
    rb.send().await.expect("request sent")
}

fn header<'a>(r: &'a reqwest::Response, name: &str) -> &'a str {
    r.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
}

/// The result's `artifacts` map is stored and served by kind with its content type; the trial
/// view and the leaderboard list the kinds; the dashboard files are served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trial_artifacts_are_stored_and_served_by_kind() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let p = populate(&url).await;
    let a = admin(&url);

    for &(_, id) in &p.with_extra {
        let t = a.trial(id).await.unwrap();
        let kinds: Vec<&str> = t.artifacts.iter().map(|x| x.kind.as_str()).collect();
        assert_eq!(
            kinds,
            ["checkpoint", "dircot", "metrics", "replay"],
            "{t:?}"
        );
        for (kind, content_type) in [
            ("replay", "text/html; charset=utf-8"),
            ("dircot", "image/svg+xml"),
            ("metrics", "application/x-ndjson"),
            ("checkpoint", "application/octet-stream"),
            ("policy", "application/octet-stream"),
        ] {
            let r = get(
                &format!("{url}/v1/trials/{id}/artifacts/{kind}"),
                Some(WORKER_TOKEN),
            )
            .await;
            assert_eq!(r.status().as_u16(), 200, "{kind}");
            assert_eq!(header(&r, "content-type"), content_type, "{kind}");
            assert_eq!(header(&r, "x-content-type-options"), "nosniff");
            assert!(header(&r, "content-security-policy").contains("sandbox"));
            let stored = if kind == "policy" { "checkpoint" } else { kind };
            let body = r.bytes().await.unwrap().to_vec();
            assert_eq!(&body, &p.files[&(id, stored.to_string())], "{kind}");
        }
    }
    for &(_, id) in &p.without_extra {
        let t = a.trial(id).await.unwrap();
        let kinds: Vec<&str> = t.artifacts.iter().map(|x| x.kind.as_str()).collect();
        assert_eq!(kinds, ["checkpoint", "metrics"]);
        let r = get(
            &format!("{url}/v1/trials/{id}/artifacts/replay"),
            Some(ADMIN_TOKEN),
        )
        .await;
        assert_eq!(r.status().as_u16(), 404);
        let e: ErrorBody = r.json().await.unwrap();
        assert!(
            e.error.message.contains("checkpoint, metrics"),
            "{}",
            e.error.message
        );
    }
    // Reads need a token on this coordinator (no --public-reads).
    let id = p.with_extra[0].1;
    let r = get(&format!("{url}/v1/trials/{id}/artifacts/replay"), None).await;
    assert_eq!(r.status().as_u16(), 401);
    // The trial list and the leaderboard carry the links too.
    let list = a.trials(p.forrester).await.unwrap();
    assert_eq!(
        list.trials
            .iter()
            .filter(|t| t.artifacts.len() == 4)
            .count(),
        3
    );
    let lb = a.leaderboard(p.forrester, 10).await.unwrap();
    assert_eq!(lb.by_observed.len(), 6);
    for e in &lb.by_observed {
        assert_eq!(
            e.artifact_urls.get("replay").is_some(),
            p.with_extra.contains(&(p.forrester, e.trial_id))
        );
        assert_eq!(
            e.artifact_urls.get("checkpoint").map(String::as_str),
            Some(format!("/v1/trials/{}/artifacts/checkpoint", e.trial_id).as_str())
        );
    }
    let pool = db(&coord.db).await;
    // 3 + 4 trials with the extra pair (every other trial of 6 and of 7)
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM trial_artifacts").await,
        2 * 7
    );
    // The dashboard's files need no token and load nothing from elsewhere.
    for (path, ct) in [
        ("/", "text/html; charset=utf-8"),
        ("/dashboard", "text/html; charset=utf-8"),
        ("/dashboard/app.js", "text/javascript; charset=utf-8"),
        ("/dashboard/style.css", "text/css; charset=utf-8"),
    ] {
        let r = get(&format!("{url}{path}"), None).await;
        assert_eq!(r.status().as_u16(), 200, "{path}");
        assert_eq!(header(&r, "content-type"), ct, "{path}");
    }
    let doc: serde_json::Value = a.get("/openapi.json").await.unwrap();
    assert!(doc["components"]["schemas"]["ResultRequest"]["properties"]["artifacts"].is_object());
}

// ------------------------------------------------------------------ the browser

/// Debian's Chromium (`apt-get install -y chromium`), or SKATE_CHROMIUM. None when the browser
/// tests are skipped (SKATE_SKIP_BROWSER_TESTS=1) or the browser is missing (a failure when
/// `CI` is set).
fn chromium() -> Option<PathBuf> {
    if ["SKATE_SKIP_BROWSER_TESTS", "SKATE_SKIP_SYSTEM_TESTS"]
        .iter()
        .any(|k| std::env::var(k).is_ok_and(|v| v == "1"))
    {
        eprintln!("SKIPPED: the headless-browser dashboard test (SKATE_SKIP_BROWSER_TESTS=1)");
        return None;
    }
    if let Ok(p) = std::env::var("SKATE_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for name in ["chromium", "chromium-browser"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    // Missing: skipped with a line on the terminal (past libtest's capture), or a failure
    // when CI is set (.ci/run sets it), so CI never passes by skipping.
    let msg = "the headless-browser dashboard test: Chromium is missing; install Debian's \
               `chromium` package (`sudo apt-get install -y chromium`) or point SKATE_CHROMIUM \
               at a Chromium binary";
    if std::env::var_os("CI").is_some() {
        panic!("{msg} (CI is set, so a missing prerequisite fails the test)");
    }
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {msg} (without CI set this system test is skipped)"
    );
    None
}

/// Run headless Chromium on `url` with `args`; its stdout. Fails after 90 s (with the tail of
/// its log).
fn run_chromium(bin: &Path, profile: &Path, url: &str, args: &[String]) -> String {
    std::fs::create_dir_all(profile).expect("profile dir");
    let log_path = profile.with_extension("log");
    let log = std::fs::File::create(&log_path).expect("chromium log");
    let out_path = profile.with_extension("out");
    let out = std::fs::File::create(&out_path).expect("chromium stdout");
    let mut child = Command::new(bin)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--disable-extensions",
            "--hide-scrollbars",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(log)
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", bin.display()));
    let tail = || {
        let t = std::fs::read_to_string(&log_path).unwrap_or_default();
        let lines: Vec<&str> = t.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    };
    let t0 = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(s)) => break s,
            Ok(None) if t0.elapsed() > Duration::from_secs(90) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "chromium did not finish within 90 s on {url}; its log:\n{}",
                    tail()
                );
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(50)),
            Err(e) => panic!("waiting for chromium: {e}"),
        }
    };
    assert!(status.success(), "chromium failed ({status}):\n{}", tail());
    println!(
        "chromium: {:.1} s for {url} {}",
        t0.elapsed().as_secs_f64(),
        args.join(" ")
    );
    std::fs::read_to_string(&out_path).expect("chromium stdout")
}

/// The markup from `marker` to the end of the `n`th `</svg>` after it.
fn svg_section<'a>(dom: &'a str, marker: &str, n: usize) -> &'a str {
    let start = dom
        .find(marker)
        .unwrap_or_else(|| panic!("{marker} not in the rendered page:\n{dom}"));
    let mut end = start;
    for _ in 0..n {
        end += dom[end..].find("</svg>").expect("closing </svg>") + 6;
    }
    &dom[start..end]
}

fn occurrences(s: &str, needle: &str) -> usize {
    s.matches(needle).count()
}

/// The folder CI keeps: `<target>/ci-artifacts`.
fn ci_artifacts() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    // <target>/<profile>/deps/<test>
    let target = exe
        .parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .expect("target dir");
    let dir = target.join("ci-artifacts");
    std::fs::create_dir_all(&dir).expect("create ci-artifacts");
    dir
}

/// The dashboard page served by the coordinator, rendered by headless Chromium: the studies the
/// test created, the convergence plot with one point per completed trial, the 1D posterior band
/// and mean, the 2D heat maps, the training curves of the uploaded metrics file, the artifact
/// links, a running trial's progress; without a token it asks for one. Screenshots go to
/// target/ci-artifacts/.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_renders_in_headless_chromium() {
    let Some(bin) = chromium() else {
        return;
    };
    let t0 = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let p = populate(&url).await;
    let (f1, f2) = (p.forrester, p.branin);
    let profile = dir.path().join("chromium-profile");
    let dump = |target: String, profile: PathBuf| {
        let bin = bin.clone();
        tokio::task::spawn_blocking(move || {
            run_chromium(&bin, &profile, &target, &["--dump-dom".to_string()])
        })
    };

    // 1D study, token from ?token= (the page stores it and sends it as a bearer header).
    let dom = dump(
        format!("{url}/?token={WORKER_TOKEN}#study={f1}"),
        profile.clone(),
    )
    .await
    .unwrap();
    assert!(
        dom.contains(r#"data-ready="1""#),
        "page never rendered:\n{dom}"
    );
    assert!(dom.contains(&format!(r#"data-study="{f1}""#)), "{dom}");
    assert!(dom.contains(r#"data-auth="ok""#), "{dom}");
    assert!(
        !dom.contains(WORKER_TOKEN),
        "the token must not be in the page"
    );
    for name in ["dash-forrester-1d", "dash-branin-2d"] {
        assert!(
            dom.contains(&format!(r#"data-study-name="{name}""#)),
            "study {name} missing from the list:\n{dom}"
        );
    }
    assert!(dom.contains(r#"<h2 data-role="study-name">dash-forrester-1d</h2>"#));
    let conv = svg_section(&dom, r#"data-plot="convergence""#, 1);
    assert_eq!(occurrences(conv, r#"data-role="obs""#), 6, "{conv}");
    assert!(conv.contains(r#"data-role="best-so-far""#));
    let post = svg_section(&dom, r#"data-plot="posterior""#, 1);
    assert!(post.contains(r#"data-dim="1""#), "{post}");
    assert_eq!(occurrences(post, r#"data-role="obs""#), 6, "{post}");
    let band = post
        .split(r#"<path class="band""#)
        .nth(1)
        .expect("posterior band path");
    assert!(
        band.starts_with(r#" d="M"#) && band.split('"').nth(1).is_some_and(|d| d.len() > 100),
        "band path: {}",
        &band[..band.len().min(200)]
    );
    assert!(post.contains(r#"data-role="mean""#) && post.contains(r#"data-role="predicted-best""#));
    for series in ["mean_reward", "j", "cot", "fall_rate"] {
        assert!(
            dom.contains(&format!(
                r#"data-role="curve" data-series="{series}" data-count="{ITERATIONS}""#
            )),
            "no {series} curve with {ITERATIONS} points:\n{dom}"
        );
    }
    for &(_, id) in p.with_extra.iter().filter(|x| x.0 == f1) {
        for kind in ["replay", "dircot", "checkpoint", "metrics"] {
            assert!(
                dom.contains(&format!(
                    r#"href="/v1/trials/{id}/artifacts/{kind}" data-artifact="{kind}""#
                )),
                "no {kind} link of trial {id}"
            );
        }
    }
    for &(_, id) in p.without_extra.iter().filter(|x| x.0 == f1) {
        assert!(!dom.contains(&format!(r#"href="/v1/trials/{id}/artifacts/replay""#)));
        assert!(dom.contains(&format!(r#"href="/v1/trials/{id}/artifacts/checkpoint""#)));
    }

    // 2D study: heat maps of mean and sd, observation markers, the running trial. The token
    // comes from the profile's localStorage now (no ?token=).
    let dom = dump(format!("{url}/dashboard#study={f2}"), profile.clone())
        .await
        .unwrap();
    assert!(dom.contains(&format!(r#"data-study="{f2}""#)), "{dom}");
    assert!(
        dom.contains(r#"data-auth="ok""#),
        "stored token not used:\n{dom}"
    );
    let post = svg_section(&dom, r#"data-plot="posterior" data-dim="2""#, 2);
    assert!(
        post.contains(r#"data-role="heatmap-mean" data-count="1600""#),
        "{post}"
    );
    assert!(post.contains(r#"data-role="heatmap-std" data-count="1600""#));
    assert_eq!(occurrences(post, r#"data-role="obs""#), 2 * 7, "{post}");
    let conv = svg_section(&dom, r#"data-plot="convergence""#, 1);
    assert_eq!(occurrences(conv, r#"data-role="obs""#), 7);
    assert!(dom.contains(r#"data-state="running""#) && dom.contains("12/30"));
    assert!(dom.contains("7 / 12"));

    // A trial's replay opens in a sandboxed iframe, its directional CoT as an image (fetched
    // with the stored token), from `&open=` in the link.
    let (_, t) = p
        .with_extra
        .iter()
        .find(|x| x.0 == f1)
        .copied()
        .expect("a 1D trial with extras");
    let dom = dump(
        format!("{url}/#study={f1}&trial={t}&open=replay"),
        profile.clone(),
    )
    .await
    .unwrap();
    assert!(
        dom.contains(r#"<div id="viewer" class="viewer">"#),
        "viewer not open:\n{dom}"
    );
    let frame = dom
        .split(r#"<iframe sandbox="allow-scripts" srcdoc=""#)
        .nth(1)
        .unwrap_or_else(|| panic!("no sandboxed replay iframe:\n{dom}"));
    assert!(frame.contains(&format!("Replay of trial {t}")), "{frame}");
    let dom = dump(
        format!("{url}/#study={f1}&trial={t}&open=dircot"),
        profile.clone(),
    )
    .await
    .unwrap();
    assert!(
        dom.contains(r#"<img src="blob:"#) && dom.contains("directional CoT · trial"),
        "dircot not shown:\n{dom}"
    );

    // No token: the page says that reads need one.
    let dom = dump(
        format!("{url}/#study={f1}"),
        dir.path().join("chromium-fresh"),
    )
    .await
    .unwrap();
    assert!(dom.contains(r#"data-auth="needed""#), "{dom}");
    assert!(
        dom.contains(r#"<div id="auth-banner" class="banner">"#),
        "{dom}"
    );

    // Screenshots for people (CI keeps target/ci-artifacts).
    let out = ci_artifacts();
    for (file, target) in [
        ("dashboard.png", format!("{url}/#study={f1}")),
        ("dashboard-2d.png", format!("{url}/#study={f2}")),
    ] {
        let png = out.join(file);
        let _ = std::fs::remove_file(&png);
        let (bin, profile) = (bin.clone(), profile.clone());
        let shot = png.clone();
        tokio::task::spawn_blocking(move || {
            run_chromium(
                &bin,
                &profile,
                &target,
                &[
                    format!("--screenshot={}", shot.display()),
                    "--window-size=1400,1000".to_string(),
                ],
            )
        })
        .await
        .unwrap();
        let meta = std::fs::metadata(&png)
            .unwrap_or_else(|e| panic!("no screenshot at {}: {e}", png.display()));
        assert!(
            meta.len() > 20_000,
            "screenshot {} is nearly empty",
            png.display()
        );
        println!("dashboard screenshot: {}", png.display());
    }
    println!(
        "dashboard browser test took {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// A study that ran its confirmation phase shows its replicated design on the dashboard: the
/// design, its runs and the mean J with its interval, and the phase's note.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_shows_designs_trained_with_several_seeds() {
    let Some(bin) = chromium() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let (a, w) = (admin(&url), worker_client(&url));
    let mut text = StudyConfigText::new("dash-confirmed", "forrester", 4, 3);
    text.0.push_str("[confirmation]\ntop_k = 1\nseeds = 2\n");
    let id = a.create_study(&text.parse()).await.unwrap().summary.id;
    for k in 0..6 {
        let l = lease_one(&w).await;
        let j = objective("forrester", &l.design) + 0.1 * (k as f64).sin();
        w.result(l.lease_id, &plain_result(l.trial_id, j))
            .await
            .unwrap();
    }
    let lb = a.leaderboard(id, 10).await.unwrap();
    let rep = lb.replicated.first().expect("a design with three runs");
    assert_eq!(rep.trial_numbers.len(), 3);
    let profile = dir.path().join("chromium-profile");
    let target = format!("{url}/?token={WORKER_TOKEN}#study={id}");
    let dom = tokio::task::spawn_blocking(move || {
        run_chromium(&bin, &profile, &target, &["--dump-dom".to_string()])
    })
    .await
    .unwrap();
    assert!(
        dom.contains(r#"data-ready="1""#),
        "page never rendered:\n{dom}"
    );
    assert!(
        dom.contains(r#"<div id="replicated-box">"#),
        "the replicated designs are hidden:\n{dom}"
    );
    let table = &dom[dom.find(r#"<table id="replicated""#).expect("table")..];
    let table = &table[..table.find("</table>").expect("end of table")];
    assert_eq!(
        occurrences(table, "<tr>"),
        2,
        "header and one design:\n{table}"
    );
    assert!(
        table.contains(r#"<td class="num">3</td>"#),
        "three runs:\n{table}"
    );
    assert!(
        dom.contains("Confirmation phase: the GP's top 1 design(s), 2 more seed(s) each"),
        "{dom}"
    );
}
