//! Killed workers, a crash-looping coordinator and the SIGTERM hand-back: real `coordinator` and `worker`
//! processes on a real SQLite file, HTTP on loopback, the analytic objective.
//!
//! The coordinator binary is taken from the same target folder: run
//! `cargo test --release -p skate-coordinator -p skate-worker` so both are built.

#[path = "../../coordinator/tests/common/mod.rs"]
mod common;

use std::collections::HashSet;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::*;
use rand::{Rng, SeedableRng};
use skate_coordinator::Client;
use skate_coordinator::api::*;

fn spawn_worker(url: &str, dir: &Path, name: &str) -> Child {
    let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
    Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--url",
            url,
            "--name",
            name,
            "--kinds",
            "analytic",
            "--backoff-base-ms",
            "50",
            "--backoff-cap-ms",
            "500",
        ])
        .arg("--work-dir")
        .arg(dir.join(format!("{name}-runs")))
        .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn worker")
}

async fn study_state(a: &Client, id: i64) -> Option<StudyDetail> {
    a.study(id).await.ok()
}

/// Wait until the study has completed (panics after `secs`).
async fn wait_completed(a: &Client, study: i64, secs: u64) {
    wait_for(
        "the study to complete",
        Duration::from_secs(secs),
        || async {
            study_state(a, study)
                .await
                .filter(|s| s.summary.state == StudyState::Completed)
        },
    )
    .await;
}

/// Wait until the worker `name` runs a trial of the study and has reported progress on it.
async fn wait_running(a: &Client, study: i64, name: &str) -> TrialView {
    wait_for(
        &format!("the {name} worker to run a trial"),
        Duration::from_secs(20),
        || async {
            a.trials(study).await.ok()?.trials.into_iter().find(|t| {
                t.state == TrialState::Running
                    && t.worker.as_deref() == Some(name)
                    && t.progress.is_some()
            })
        },
    )
    .await
}

/// Checks shared by the tests: the study completed with every trial succeeded exactly once,
/// numbered densely, one observation each, one successful lease each, distinct designs.
async fn assert_clean_completion(coord: &Coord, a: &Client, study: i64, budget: i64) {
    let s = study_state(a, study).await.unwrap();
    assert_eq!(s.summary.state, StudyState::Completed);
    let trials = a.trials(study).await.unwrap().trials;
    assert_eq!(trials.len() as i64, budget, "no lost or extra trial");
    for (i, t) in trials.iter().enumerate() {
        assert_eq!(t.number, i as i64);
        assert_eq!(t.state, TrialState::Succeeded, "trial {t:?}");
        assert!(t.j.is_some() && t.checkpoint_sha256.is_some() && t.metrics_sha256.is_some());
    }
    let designs: HashSet<String> = trials.iter().map(|t| format!("{:?}", t.design)).collect();
    assert_eq!(designs.len(), trials.len(), "proposals are distinct");
    let pool = db(&coord.db).await;
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM observations").await,
        budget,
        "observations = succeeded trials"
    );
    assert_eq!(
        count(
            &pool,
            "SELECT COUNT(*) FROM leases WHERE outcome = 'succeeded'"
        )
        .await,
        budget,
        "one successful lease per trial"
    );
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM leases WHERE ended_ms IS NULL").await,
        0,
        "no orphaned lease"
    );
    // The leaderboard is sorted and its checkpoints download.
    let lb = a.leaderboard(study, 100).await.unwrap();
    assert!(lb.by_observed.windows(2).all(|w| w[0].j <= w[1].j));
    let first = &lb.by_observed[0];
    let ck = a
        .trial_artifact(first.trial_id, "checkpoint")
        .await
        .unwrap();
    assert_eq!(
        &skate_coordinator::artifacts::sha256_hex(&ck),
        trials
            .iter()
            .find(|t| t.id == first.trial_id)
            .unwrap()
            .checkpoint_sha256
            .as_ref()
            .unwrap()
    );
}

fn term(child: &Child) {
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
}

/// A worker SIGKILLed mid-trial loses its lease at expiry, another worker finishes the
/// trial, the study completes, observations = succeeded trials.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_worker_lease_expires_and_another_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let budget = 5;
    let study = a
        .create_study(&analytic_study(
            "kill-worker",
            budget,
            2,
            1500,
            1.5,
            0.25,
            "retries = 2",
        ))
        .await
        .unwrap()
        .summary
        .id;
    let mut doomed = spawn_worker(&coord.url(), dir.path(), "doomed");
    let victim = wait_running(&a, study, "doomed").await;
    doomed.kill().unwrap(); // SIGKILL mid-trial
    doomed.wait().unwrap();
    let mut rescuer = spawn_worker(&coord.url(), dir.path(), "rescuer");
    wait_completed(&a, study, 60).await;
    let t = a.trial(victim.id).await.unwrap();
    assert_eq!(t.state, TrialState::Succeeded);
    assert_eq!(t.worker.as_deref(), Some("rescuer"));
    assert!(t.attempts >= 2 && t.failures >= 1, "{t:?}");
    let events = a.events(study).await.unwrap();
    assert!(
        events
            .iter()
            .any(|e| e.kind == "lease_expired" && e.trial_id == Some(victim.id))
    );
    assert_clean_completion(&coord, &a, study, budget as i64).await;
    rescuer.kill().unwrap();
    let _ = rescuer.wait();
}

/// Ctrl-C / SIGTERM hands the lease back: the trial is queued again at once (no expiry wait)
/// and the worker exits cleanly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_releases_the_lease() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let study = a
        .create_study(&analytic_study("term", 2, 1, 5000, 60.0, 0.5, ""))
        .await
        .unwrap()
        .summary
        .id;
    let mut w = spawn_worker(&coord.url(), dir.path(), "polite");
    let t = wait_for("a running trial", Duration::from_secs(20), || async {
        a.trials(study)
            .await
            .ok()?
            .trials
            .into_iter()
            .find(|t| t.state == TrialState::Running)
    })
    .await;
    term(&w);
    let status = tokio::task::spawn_blocking(move || w.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success(), "worker exit status {status:?}");
    let back = a.trial(t.id).await.unwrap();
    assert_eq!(
        back.state,
        TrialState::Queued,
        "released, not waiting for a 60 s expiry"
    );
    let pool = db(&coord.db).await;
    assert_eq!(
        count(
            &pool,
            &format!(
                "SELECT COUNT(*) FROM leases WHERE trial_id = {} AND outcome = 'released'",
                t.id
            )
        )
        .await,
        1
    );
    assert_eq!(back.failures, 0, "a release consumes no retry");
}

/// The coordinator SIGKILLed at random moments (6 times) and restarted on the same
/// file; the study (with GP proposals) completes with no lost, duplicated or orphaned trial,
/// and the same worker processes carry on throughout.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn coordinator_killed_repeatedly_study_completes() {
    let dir = tempfile::tempdir().unwrap();
    let mut coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let budget = 14;
    let study = a
        .create_study(&analytic_study(
            "crashy",
            budget,
            3,
            500,
            4.0,
            0.3,
            "retries = 3\n[optimizer]\nseed = 11\nn_initial = 4",
        ))
        .await
        .unwrap()
        .summary
        .id;
    a.enqueue(study, vec![vec![0.75]], Some("baseline".into()))
        .await
        .unwrap();
    let mut workers: Vec<Child> = (0..3)
        .map(|i| spawn_worker(&coord.url(), dir.path(), &format!("w{i}")))
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    for _ in 0..6 {
        tokio::time::sleep(Duration::from_millis(rng.random_range(300..1200))).await;
        coord.kill();
        tokio::time::sleep(Duration::from_millis(rng.random_range(50..600))).await;
        coord.restart();
        for w in workers.iter_mut() {
            assert!(
                w.try_wait().unwrap().is_none(),
                "a worker exited during the coordinator crashes"
            );
        }
    }
    wait_completed(&a, study, 120).await;
    for w in workers.iter_mut() {
        assert!(
            w.try_wait().unwrap().is_none(),
            "workers carry on without being restarted"
        );
    }
    assert_clean_completion(&coord, &a, study, budget as i64).await;
    let trials = a.trials(study).await.unwrap().trials;
    assert!(
        trials.iter().any(|t| t
            .proposal
            .as_ref()
            .is_some_and(|p| p.get("Model").is_some())),
        "the GP proposed after the restarts"
    );
    for w in workers.iter_mut() {
        w.kill().unwrap();
        let _ = w.wait();
    }
}

/// Wall-clock milliseconds, the clock the coordinator stamps its rows with.
fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock after 1970")
        .as_millis() as i64
}

/// A coordinator that crash-loops faster than its leases last still expires a dead worker's
/// lease within one lease length (plus the real downtime) of the worker's last heartbeat, and
/// never a live worker's: a restart gives leases back the time it was down, not a fresh lease.
/// Lease 3 s, heartbeat 0.5 s, the coordinator SIGKILLed and restarted every 1.5 s, 10 times.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn crash_looping_coordinator_expires_a_dead_workers_lease() {
    let dir = tempfile::tempdir().unwrap();
    let mut coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let budget = 6;
    let lease_ms = 3000;
    let study = a
        .create_study(&analytic_study(
            "crash-loop",
            budget,
            2,
            4000,
            lease_ms as f64 / 1000.0,
            0.5,
            "retries = 2",
        ))
        .await
        .unwrap()
        .summary
        .id;
    let mut doomed = spawn_worker(&coord.url(), dir.path(), "doomed");
    let victim = wait_running(&a, study, "doomed").await;
    let mut live = spawn_worker(&coord.url(), dir.path(), "live");
    wait_running(&a, study, "live").await;
    doomed.kill().unwrap(); // SIGKILL mid-trial: its lease is never renewed again
    doomed.wait().unwrap();
    for _ in 0..10 {
        tokio::time::sleep(Duration::from_millis(1500)).await;
        coord.restart(); // SIGKILL, then a new process on the same file
        assert!(
            live.try_wait().unwrap().is_none(),
            "the live worker exited during the crash loop"
        );
    }
    let loop_end_ms = now_ms();
    wait_completed(&a, study, 120).await;

    let pool = db(&coord.db).await;
    let expired: Vec<(String, i64)> =
        sqlx::query_as("SELECT worker, ended_ms FROM leases WHERE outcome = 'expired'")
            .fetch_all(&pool)
            .await
            .unwrap();
    let dead = expired
        .iter()
        .find(|(w, _)| w == "doomed")
        .unwrap_or_else(|| {
            panic!("the dead worker's lease did not expire during the crash loop: expired leases {expired:?}")
        });
    assert!(
        dead.1 < loop_end_ms - lease_ms,
        "the dead worker's lease expired at {} ms, within one lease length of the loop's end ({loop_end_ms} ms): restarts kept it alive",
        dead.1
    );
    assert!(
        expired.iter().all(|(w, _)| w != "live"),
        "a live worker lost its lease to the restarts: {expired:?}"
    );
    let t = a.trial(victim.id).await.unwrap();
    assert_eq!(t.state, TrialState::Succeeded);
    assert_eq!(t.worker.as_deref(), Some("live"), "{t:?}");
    assert_clean_completion(&coord, &a, study, budget as i64).await;
    live.kill().unwrap();
    let _ = live.wait();
}
