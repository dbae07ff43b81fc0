//! The dockerised cluster: the image builds here without pulling anything, `deploy/compose.yaml`
//! brings up a coordinator and 2 workers on a private network, and the ready-made study
//! completes although one worker container is killed mid-trial (its training resumes on the
//! other worker from the checkpoint it uploaded) and the coordinator container
//! is killed and started again during the study; every trial is accounted for; `down` keeps the
//! database and a new `up` shows the finished study.

use std::time::{Duration, Instant};

use skate_coordinator::Client;
use skate_coordinator::api::{StudyState, StudySummary, TrialState};
use skate_system_tests::{Compose, prerequisite, run_ok, runs, skip_requested};

const WORKER_TOKEN: &str = "ci-worker-token-6f1c2a";
const ADMIN_TOKEN: &str = "ci-admin-token-93be07";
const STUDY: &str = "compose-1d";

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

async fn study(client: &Client) -> Option<StudySummary> {
    client
        .list_studies()
        .await
        .ok()?
        .into_iter()
        .find(|s| s.name == STUDY)
}

/// Polls `f` every second until it yields Some, or panics after `limit` with the cluster logs.
async fn wait_for<T, F, Fut>(c: &Compose, what: &str, limit: Duration, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let t0 = Instant::now();
    loop {
        if let Some(v) = f().await {
            eprintln!("[{:>5.0} s] {what}", t0.elapsed().as_secs_f64());
            return v;
        }
        if t0.elapsed() > limit {
            panic!("timed out after {limit:?} waiting for {what}\n{}", c.logs());
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn compose_cluster_survives_killed_worker_and_restarted_coordinator() {
    if skip_requested("compose cluster test") {
        return;
    }
    let have_compose =
        runs("docker-compose", &["version"]) || runs("docker", &["compose", "version"]);
    if !prerequisite(
        "compose cluster test",
        runs("docker", &["info"]),
        "a running Docker engine",
        "install Docker Engine and start the daemon",
    ) || !prerequisite(
        "compose cluster test",
        have_compose,
        "docker compose",
        "install Debian's docker-compose (`apt-get install -y docker-compose`) or the compose plugin",
    ) || !prerequisite(
        "compose cluster test",
        std::env::var_os("SKATE_BUILDER_IMAGE").is_some()
            || runs("docker", &["image", "inspect", "skate-builder:bookworm"]),
        "the build stage's base image skate-builder:bookworm",
        "make it with `deploy/builder/make-image.sh skate-builder:bookworm` (no registry here)",
    ) {
        return;
    }
    let project = format!("skateci{}", std::process::id());
    let c = Compose::new(
        &project,
        free_port(),
        "study-compose.toml",
        WORKER_TOKEN,
        ADMIN_TOKEN,
    );

    // 1. The image: a multi-stage build whose runtime stage is `scratch`.
    let t0 = Instant::now();
    eprintln!(
        "building {} (build stage base: {}) ...",
        c.image,
        c.builder_image.as_deref().unwrap_or("rust:1.95-bookworm")
    );
    c.run(&["build", "coordinator"]);
    eprintln!("image built in {:.0} s", t0.elapsed().as_secs_f64());
    let inspect = |fmt: &str| {
        let out = run_ok(
            std::process::Command::new("docker")
                .args(["image", "inspect", "--format", fmt, &c.image]),
        );
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    };
    assert_eq!(
        inspect("{{.Config.User}}"),
        "10001:10001",
        "runs as non-root"
    );
    assert!(
        inspect("{{json .Config.Healthcheck}}").contains("health"),
        "image has a health check"
    );
    assert!(inspect("{{json .Config.Volumes}}").contains("/data"));
    let size_mb: f64 = inspect("{{.Size}}").parse::<f64>().expect("image size") / 1e6;
    eprintln!("image size {size_mb:.1} MB");
    assert!(size_mb < 150.0, "runtime image is small: {size_mb:.1} MB");

    // 2. The cluster: coordinator, the study's init job, 2 workers.
    c.run(&["up", "-d", "--scale", "worker=2"]);
    let url = format!("http://127.0.0.1:{}", c.port);
    let client = Client::new(&url, Some(ADMIN_TOKEN.to_string())).expect("client");
    let s = wait_for(&c, "study created", Duration::from_secs(120), || {
        study(&client)
    })
    .await;
    let workers = c.containers("worker", false);
    assert_eq!(workers.len(), 2, "two worker containers");

    // A trial that has been running for a few seconds (of its 12-16 s), and the container that runs it (the
    // worker's name is its hostname, the container's short id, and its pid).
    let (victim_trial, victim) = wait_for(
        &c,
        "a trial running on a worker container",
        Duration::from_secs(300),
        || async {
            let list = client.trials(s.id).await.ok()?;
            let failed: Vec<_> = list
                .trials
                .iter()
                .filter(|t| t.state == TrialState::Failed)
                .map(|t| (t.id, t.error.clone()))
                .collect();
            assert!(failed.is_empty(), "trials failed: {failed:?}\n{}", c.logs());
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .ok()?
                .as_millis() as i64;
            list.trials.iter().find_map(|t| {
                let started = t.started_ms?;
                let name = t.worker.as_deref()?;
                // running for a while, with a checkpoint on the coordinator to resume from
                if t.state != TrialState::Running
                    || now - started < 3000
                    || t.attempt_iterations.is_empty()
                {
                    return None;
                }
                let host = name.rsplit_once('-').map_or(name, |(h, _)| h);
                workers
                    .iter()
                    .find(|id| id.starts_with(host))
                    .map(|id| (t.id, id.clone()))
            })
        },
    )
    .await;
    eprintln!("killing worker container {victim} mid-trial {victim_trial}");
    run_ok(std::process::Command::new("docker").args(["kill", &victim]));
    tokio::time::sleep(Duration::from_secs(2)).await;
    eprintln!("killing and restarting the coordinator container");
    c.run(&["kill", "coordinator"]);
    tokio::time::sleep(Duration::from_secs(2)).await;
    c.run(&["start", "coordinator"]);

    let done = wait_for(&c, "study completed", Duration::from_secs(900), || async {
        let s = study(&client).await?;
        (s.state == StudyState::Completed).then_some(s)
    })
    .await;

    // Every trial accounted for: the budget ran, all succeeded, none left queued or running,
    // and the killed worker's trial was run again to success by the other worker.
    let trials = client.trials(done.id).await.expect("trials").trials;
    assert_eq!(trials.len() as u64, done.trial_budget, "{trials:#?}");
    for t in &trials {
        assert_eq!(t.state, TrialState::Succeeded, "trial {} {:?}", t.id, t);
        assert!(t.j.is_some_and(f64::is_finite), "trial {} has a J", t.id);
        assert!(t.checkpoint_sha256.is_some(), "trial {} has a policy", t.id);
    }
    let killed = trials
        .iter()
        .find(|t| t.id == victim_trial)
        .expect("killed trial listed");
    assert!(
        killed.attempts >= 2,
        "the killed worker's trial was leased again: {killed:?}"
    );
    assert!(
        !killed
            .worker
            .as_deref()
            .unwrap_or("")
            .starts_with(&victim[..12]),
        "finished by another worker: {killed:?}"
    );
    // ... which resumed the training from the killed worker's checkpoint
    let spans = &killed.attempt_iterations;
    assert!(
        spans.len() >= 2 && spans.last().is_some_and(|s| s.from_iteration > 0),
        "the killed trial resumed instead of starting over: {spans:?}"
    );
    assert_eq!(spans.last().map(|s| s.to_iteration), Some(120), "{spans:?}");
    let lb = client.leaderboard(done.id, 10).await.expect("leaderboard");
    eprintln!("{}", serde_json::to_string_pretty(&lb).unwrap_or_default());

    // 3. `down` keeps the volume; a new `up` shows the finished study with the same results.
    c.run(&["down", "-t", "10"]);
    c.run(&["up", "-d", "coordinator"]);
    let again = wait_for(&c, "study after down/up", Duration::from_secs(120), || {
        study(&client)
    })
    .await;
    assert_eq!(again.state, StudyState::Completed);
    assert_eq!(again.counts.succeeded, done.trial_budget);
    assert_eq!(again.best_j, done.best_j);
}
