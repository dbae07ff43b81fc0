//! A 1D RL study (skate-trainer PPO, tiny budget) completes with 2 workers:
//! every trial has J, metrics and a downloadable checkpoint, the leaderboard is sorted, the
//! optimizer's proposals are distinct.

#[path = "../../coordinator/tests/common/mod.rs"]
mod common;

use std::collections::HashSet;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::*;
use skate_coordinator::StudyConfig;
use skate_coordinator::api::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rl_study_with_two_workers_completes() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/study-rl-tiny.toml"
    ))
    .unwrap();
    let mut cfg = StudyConfig::parse(&text).unwrap();
    cfg.trial_budget = 6;
    let study = a.create_study(&cfg).await.unwrap().summary.id;
    let mut workers: Vec<Child> = (0..2)
        .map(|i| {
            let log = std::fs::File::create(dir.path().join(format!("rl-w{i}.log"))).unwrap();
            Command::new(env!("CARGO_BIN_EXE_worker"))
                .args([
                    "--url",
                    &coord.url(),
                    "--name",
                    &format!("rl-w{i}"),
                    "--kinds",
                    "rl",
                    "--threads",
                    "1",
                ])
                .arg("--work-dir")
                .arg(dir.path().join(format!("runs-{i}")))
                .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap()
        })
        .collect();
    wait_for(
        "the RL study to complete",
        Duration::from_secs(300),
        || async {
            a.study(study)
                .await
                .ok()
                .filter(|s| s.summary.state == StudyState::Completed)
        },
    )
    .await;
    let trials = a.trials(study).await.unwrap().trials;
    assert_eq!(trials.len(), 6);
    let mut by_worker = HashSet::new();
    for t in &trials {
        assert_eq!(t.state, TrialState::Succeeded, "{t:?}");
        let j = t.j.unwrap();
        assert!(j.is_finite() && t.j_sem.is_some_and(|s| s.is_finite() && s >= 0.0));
        let m = t.result.as_ref().expect("summary metrics");
        assert_eq!(m["iterations"], 2);
        assert!(m["env_steps"].as_u64().unwrap() > 0);
        let ck = a.trial_artifact(t.id, "checkpoint").await.unwrap();
        assert_eq!(
            Some(skate_coordinator::artifacts::sha256_hex(&ck)),
            t.checkpoint_sha256
        );
        assert!(ck.len() > 100, "a real policy checkpoint");
        let lines = String::from_utf8(a.trial_artifact(t.id, "metrics").await.unwrap()).unwrap();
        assert_eq!(lines.lines().count(), 2, "one JSON line per PPO iteration");
        // The worker's analyses of the trained policy: an offline replay page and the
        // directional-CoT polar plot, linked from the trial.
        let kinds: Vec<&str> = t.artifacts.iter().map(|a| a.kind.as_str()).collect();
        assert!(
            kinds.contains(&"replay") && kinds.contains(&"dircot"),
            "{kinds:?}"
        );
        let replay = String::from_utf8(a.trial_artifact(t.id, "replay").await.unwrap()).unwrap();
        assert!(replay.starts_with("<!DOCTYPE html") || replay.starts_with("<!doctype html"));
        assert!(
            replay.contains(&format!("trial {}", t.id)),
            "labelled with the trial"
        );
        let svg = String::from_utf8(a.trial_artifact(t.id, "dircot").await.unwrap()).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"));
        by_worker.insert(t.worker.clone());
    }
    assert_eq!(by_worker.len(), 2, "both workers trained");
    let designs: HashSet<String> = trials.iter().map(|t| format!("{:?}", t.design)).collect();
    assert_eq!(designs.len(), trials.len(), "proposals are distinct");
    let lb = a.leaderboard(study, 10).await.unwrap();
    assert_eq!(lb.by_observed.len(), 6);
    assert!(
        lb.by_observed.windows(2).all(|w| w[0].j <= w[1].j),
        "sorted by observed J"
    );
    assert!(
        lb.by_predicted
            .windows(2)
            .all(|w| w[0].predicted_j <= w[1].predicted_j),
        "sorted by predicted J"
    );
    assert!(lb.by_observed.iter().all(|e| e.checkpoint_url.is_some()));
    let post = a.posterior(study, 20).await.unwrap();
    assert_eq!(post.slices[0].points.len(), 20);
    for w in workers.iter_mut() {
        w.kill().unwrap();
        let _ = w.wait();
    }
}
