//! A training survives its worker: a worker SIGKILLed in the middle of an RL trial has uploaded
//! checkpoints, the next lease resumes from the newest, and the trial's J and policy are those
//! of one uninterrupted run, bit for bit; a corrupt stored checkpoint leads to a clean restart
//! with the reason recorded; the superseded checkpoints are released.

#[path = "../../coordinator/tests/common/mod.rs"]
mod common;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::*;
use skate_coordinator::StudyConfig;
use skate_coordinator::api::*;
use skate_coordinator::config::{ObjectiveSpec, rl_train_config};

const ITERATIONS: u64 = 60;
const EVERY: u64 = 5;

fn study() -> StudyConfig {
    let text = format!(
        r#"
name = "resume"
trial_budget = 1
max_parallel = 1
retries = 3
lease_seconds = 1.5
heartbeat_seconds = 0.2
[design]
space = "1d"
lower = [0.0]
upper = [1.0]
[objective]
kind = "rl"
upload_checkpoint_every = {EVERY}
[objective.trainer]
checkpoint_every = {EVERY}
[objective.trainer.budget]
iterations = {ITERATIONS}
num_envs = 16
[objective.trainer.ppo]
num_steps_per_env = 24
num_mini_batches = 2
num_learning_epochs = 2
actor_hidden_dims = [32, 32]
critic_hidden_dims = [32, 32]
threads = 1
[objective.trainer.objective]
window_steps = 48
blocks = 4
[optimizer]
seed = 3
n_initial = 1
"#
    );
    StudyConfig::parse(&text).unwrap()
}

fn spawn_worker(url: &str, dir: &std::path::Path, name: &str) -> Child {
    let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
    Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--url",
            url,
            "--name",
            name,
            "--kinds",
            "rl",
            "--threads",
            "1",
        ])
        .args(["--backoff-base-ms", "50", "--backoff-cap-ms", "500"])
        .arg("--work-dir")
        .arg(dir.join(format!("{name}-runs")))
        .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap()
}

/// The trial trained in one go, here, as a worker would: its J and its policy's weights.
fn uninterrupted(
    cfg: &StudyConfig,
    design: &[f64],
    seed: u64,
    dir: &std::path::Path,
) -> (f64, Vec<f32>) {
    let ObjectiveSpec::Rl { trainer, .. } = &cfg.objective else {
        unreachable!()
    };
    let t = rl_train_config(trainer, skate_sim::DesignSpace::OneD, design, seed, 1, None).unwrap();
    let s = skate_trainer::train(&t, &dir.join("reference"), &mut |_| {
        std::ops::ControlFlow::Continue(())
    })
    .unwrap();
    let p = skate_trainer::Policy::load(&s.checkpoint).unwrap();
    (s.j, p.ppo.actor().params().to_vec())
}

/// Runs the study's one trial with a worker that is SIGKILLed once a checkpoint past 60 % is
/// recorded; `between` runs after the kill, before the second worker starts. Returns the
/// finished trial and the iteration the first attempt's resume point had reached.
async fn kill_and_finish(
    dir: &std::path::Path,
    between: impl FnOnce(&Coord, &TrialView),
) -> (Coord, TrialView, u64) {
    let coord = Coord::start(dir, &[]);
    let a = admin(&coord.url());
    let study = a.create_study(&study()).await.unwrap().summary.id;
    let mut w1 = spawn_worker(&coord.url(), dir, "w1");
    let (running, reached) = wait_for(
        "a checkpoint past 60 % of the training",
        Duration::from_secs(120),
        || async {
            let t = a.trials(study).await.ok()?.trials.into_iter().next()?;
            let reached = t.attempt_iterations.first()?.to_iteration;
            (reached >= ITERATIONS * 6 / 10).then_some((t, reached))
        },
    )
    .await;
    w1.kill().unwrap();
    let _ = w1.wait();
    assert_eq!(running.state, TrialState::Running);
    // what the killed worker computed past its last recorded checkpoint is lost: at most about
    // one upload interval (its progress is a heartbeat behind)
    let at_kill = running
        .progress
        .as_ref()
        .and_then(|p| p["iteration"].as_u64())
        .unwrap_or(0);
    assert!(
        at_kill <= reached + 2 * EVERY,
        "the resume point trails the training by more than an interval: {at_kill} vs {reached}"
    );
    assert!(reached < ITERATIONS, "killed before the end");
    between(&coord, &running);
    let mut w2 = spawn_worker(&coord.url(), dir, "w2");
    let done = wait_for("the trial to finish", Duration::from_secs(120), || async {
        a.trials(study)
            .await
            .ok()?
            .trials
            .into_iter()
            .find(|t| t.state == TrialState::Succeeded)
    })
    .await;
    w2.kill().unwrap();
    let _ = w2.wait();
    (coord, done, reached)
}

fn seed_of(t: &TrialView) -> u64 {
    t.result.as_ref().unwrap()["seed"].as_u64().unwrap()
}

async fn policy_params(coord: &Coord, t: &TrialView) -> Vec<f32> {
    let bytes = admin(&coord.url())
        .trial_artifact(t.id, "checkpoint")
        .await
        .unwrap();
    skate_trainer::Policy::from_bytes(&bytes)
        .unwrap()
        .ppo
        .actor()
        .params()
        .to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_workers_training_is_resumed_by_the_next_lease() {
    let dir = tempfile::tempdir().unwrap();
    let (coord, t, reached) = kill_and_finish(dir.path(), |_, _| {}).await;
    let m = t.result.clone().unwrap();
    assert_eq!(m["iterations"], ITERATIONS);
    assert!(m["resume_failure"].is_null(), "{m}");
    // two attempts, the second from the first one's newest checkpoint, covering the run once
    let spans = &t.attempt_iterations;
    assert_eq!(spans.len(), 2, "{spans:?}");
    assert_eq!((spans[0].attempt, spans[0].from_iteration), (1, 0));
    assert_eq!(spans[1].attempt, 2);
    assert_eq!(spans[1].from_iteration, spans[0].to_iteration);
    assert_eq!(spans[1].to_iteration, ITERATIONS);
    assert!(spans[0].to_iteration >= reached && spans[0].to_iteration % EVERY == 0);
    // the env steps of the trial are those of one run: nothing was counted twice
    let per_iteration = 16 * 24;
    assert_eq!(m["env_steps"], ITERATIONS * per_iteration);
    // one continuous run, bit for bit (same thread count, same machine)
    let (j, actor) = uninterrupted(&study(), &t.design, seed_of(&t), dir.path());
    assert_eq!(
        t.j.unwrap().to_bits(),
        j.to_bits(),
        "J {} vs {j}",
        t.j.unwrap()
    );
    assert_eq!(policy_params(&coord, &t).await, actor);
    let metrics = String::from_utf8(
        admin(&coord.url())
            .trial_artifact(t.id, "metrics")
            .await
            .unwrap(),
    )
    .unwrap();
    let iterations: Vec<u64> = metrics
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["iteration"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(
        iterations,
        (1..=ITERATIONS).collect::<Vec<_>>(),
        "one line per iteration, once"
    );
    // the trial's resume point and its checkpoints are released once it succeeded
    let pool = db(&coord.db).await;
    wait_for(
        "the resume point to be released",
        Duration::from_secs(10),
        || async {
            (count(
                &pool,
                "SELECT COUNT(*) FROM trials WHERE resume_json IS NOT NULL",
            )
            .await
                == 0)
                .then_some(())
        },
    )
    .await;
    let rows = count(&pool, "SELECT COUNT(*) FROM artifacts").await;
    let files = walk(&dir.path().join("coordinator.db.artifacts"));
    assert_eq!(
        files, rows as usize,
        "every stored file is a referenced artifact"
    );
    let kept = count(
        &pool,
        "SELECT COUNT(*) FROM artifacts a WHERE a.sha256 IN (SELECT checkpoint_sha FROM trials UNION SELECT metrics_sha FROM trials UNION SELECT sha256 FROM trial_artifacts)",
    )
    .await;
    // what is left beyond the trial's own files is at most the one upload the killed worker
    // made and never got to name in a heartbeat
    assert!(
        rows - kept <= 3,
        "superseded checkpoints are released: {rows} stored, {kept} referenced"
    );
}

fn walk(d: &std::path::Path) -> usize {
    std::fs::read_dir(d)
        .map(|it| {
            it.flatten()
                .map(|e| {
                    let p = e.path();
                    if p.is_dir() { walk(&p) } else { 1 }
                })
                .sum()
        })
        .unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_corrupt_checkpoint_is_reported_and_the_training_starts_over() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("coordinator.db.artifacts");
    let (_coord, t, _) = kill_and_finish(dir.path(), |_, running| {
        let sha = {
            // the resume point's learner file, damaged in the store
            let spans = &running.attempt_iterations;
            assert!(!spans.is_empty());
            let pool_dir = root.clone();
            let mut newest = None;
            for e in walkdir(&pool_dir) {
                let meta = std::fs::metadata(&e).unwrap();
                if newest
                    .as_ref()
                    .is_none_or(|(t, _)| meta.modified().unwrap() > *t)
                {
                    newest = Some((meta.modified().unwrap(), e));
                }
            }
            newest.unwrap().1
        };
        let mut bytes = std::fs::read(&sha).unwrap();
        let n = bytes.len();
        bytes.truncate(n / 2);
        std::fs::write(&sha, bytes).unwrap();
    })
    .await;
    let m = t.result.clone().unwrap();
    let why = m["resume_failure"]
        .as_str()
        .expect("the reason is recorded");
    assert!(!why.is_empty(), "{m}");
    // a clean restart: this attempt computed everything, and J is the one run's
    assert_eq!(t.attempt_iterations.len(), 1, "{:?}", t.attempt_iterations);
    assert_eq!(t.attempt_iterations[0].from_iteration, 0);
    assert_eq!(t.attempt_iterations[0].to_iteration, ITERATIONS);
    let (j, _) = uninterrupted(&study(), &t.design, seed_of(&t), dir.path());
    assert_eq!(t.j.unwrap().to_bits(), j.to_bits());
    let log = std::fs::read_to_string(dir.path().join("w2.log")).unwrap();
    assert!(
        log.contains("training from the start"),
        "the worker logs why"
    );
}

fn walkdir(d: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    if let Ok(it) = std::fs::read_dir(d) {
        for e in it.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walkdir(&p));
            } else if !p.to_string_lossy().ends_with(".tmp") {
                out.push(p);
            }
        }
    }
    out
}
