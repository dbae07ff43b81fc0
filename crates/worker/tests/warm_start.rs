//! A fine-tune study: the study-level artifact (a design-conditioned policy) is uploaded once,
//! refused until it is stored, fetched by both workers, named by every trial's fidelity, and
//! still served after a coordinator restart.

#[path = "../../coordinator/tests/common/mod.rs"]
mod common;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::*;
use skate_coordinator::StudyConfig;
use skate_coordinator::api::*;

/// The tiny RL study of `configs/study-rl-tiny.toml` with the design in the observation.
const TINY_TRAINER: &str = r#"
checkpoint_every = 0
[env]
design_obs = true
[budget]
iterations = 2
num_envs = 4
[ppo]
num_steps_per_env = 8
num_mini_batches = 1
num_learning_epochs = 1
actor_hidden_dims = [16, 16]
critic_hidden_dims = [16, 16]
[objective]
window_steps = 8
blocks = 2
"#;

/// Trains a tiny design-conditioned policy over psi in [-0.6, 0.6] into `dir`.
fn pretrain(dir: &std::path::Path) -> std::path::PathBuf {
    let text = format!(
        "seed = 5\nthreads = 1\n{TINY_TRAINER}\n[design]\nkind = \"wheels\"\nspace = \"1d\"\nparams = [0.0]\n[design_range]\nlower = [-0.6]\nupper = [0.6]\n"
    );
    let cfg = skate_trainer::TrainConfig::from_toml_str(&text).expect("pretrain config");
    let run = dir.join("pretrain");
    let s = skate_trainer::train(&cfg, &run, &mut |_| std::ops::ControlFlow::Continue(()))
        .expect("pretraining");
    s.checkpoint
}

fn study_text(policy: &str) -> String {
    let trainer: String = TINY_TRAINER
        .lines()
        .map(|l| match l.strip_prefix('[') {
            Some(rest) => format!("[objective.trainer.{rest}"),
            None => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    format!(
        "name = \"fine-tune\"\ntrial_budget = 4\nmax_parallel = 2\nlease_seconds = 60\nheartbeat_seconds = 1\n[design]\nspace = \"1d\"\nlower = [-0.6]\nupper = [0.6]\n[objective]\nkind = \"rl\"\n[objective.warm_start]\npolicy = \"{policy}\"\niteration = 2\n[objective.trainer]{trainer}\n[optimizer]\nseed = 3\nn_initial = 2\n"
    )
}

fn spawn_worker(url: &str, dir: &std::path::Path, i: usize) -> Child {
    let log = std::fs::File::create(dir.join(format!("ft-w{i}.log"))).unwrap();
    Command::new(env!("CARGO_BIN_EXE_worker"))
        .args([
            "--url",
            url,
            "--name",
            &format!("ft-w{i}"),
            "--threads",
            "1",
        ])
        .arg("--work-dir")
        .arg(dir.join(format!("runs-{i}")))
        .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fine_tune_study_shares_one_stored_policy() {
    let dir = tempfile::tempdir().unwrap();
    let policy = pretrain(dir.path());
    let bytes = std::fs::read(&policy).unwrap();
    let sha = skate_coordinator::artifacts::sha256_hex(&bytes);
    std::fs::write(
        dir.path().join("study.toml"),
        study_text("pretrain/policy.safetensors"),
    )
    .unwrap();
    let cfg = StudyConfig::from_file(&dir.path().join("study.toml")).expect("study file");
    assert_eq!(
        cfg.objective.warm_start().and_then(|w| w.artifact.clone()),
        Some(sha.clone()),
        "reading the study file records the policy's address"
    );
    assert_eq!(cfg.upload_before_create(), Some(policy.as_path()));
    // the stored study names the artifact, never the local path
    let posted = serde_json::to_value(&cfg).unwrap();
    assert!(
        posted["objective"]["warm_start"].get("policy").is_none(),
        "{posted}"
    );

    let mut coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    // not uploaded yet: refused, and nothing is created
    let e = a.create_study(&cfg).await.unwrap_err();
    assert_eq!(e.status(), Some(422), "{e}");
    assert!(e.to_string().contains("upload the policy first"), "{e}");
    assert!(a.list_studies().await.unwrap().is_empty());
    // a file that is not a policy is refused when the study file is read
    std::fs::write(dir.path().join("junk.safetensors"), b"not a policy").unwrap();
    std::fs::write(dir.path().join("bad.toml"), study_text("junk.safetensors")).unwrap();
    let e = StudyConfig::from_file(&dir.path().join("bad.toml")).unwrap_err();
    assert!(e.contains("not a trained policy"), "{e}");

    assert_eq!(a.upload(bytes.clone()).await.unwrap(), sha);
    let study = a.create_study(&cfg).await.unwrap().summary.id;
    let mut workers: Vec<Child> = (0..2)
        .map(|i| spawn_worker(&coord.url(), dir.path(), i))
        .collect();
    wait_for(
        "the fine-tune study to complete",
        Duration::from_secs(300),
        || async {
            a.study(study)
                .await
                .ok()
                .filter(|s| s.summary.state == StudyState::Completed)
        },
    )
    .await;
    for w in workers.iter_mut() {
        w.kill().unwrap();
        let _ = w.wait();
    }
    let trials = a.trials(study).await.unwrap().trials;
    assert_eq!(trials.len(), 4);
    for t in &trials {
        assert_eq!(t.state, TrialState::Succeeded, "{t:?}");
        let m = t.result.as_ref().expect("metrics");
        let fidelity = m["fidelity"].as_str().expect("fidelity");
        assert!(
            fidelity.starts_with("fine-tune 2 it") && fidelity.ends_with(&sha[..8]),
            "{fidelity}"
        );
        assert!(m["tracking"]["lin_vel_error"].as_f64().is_some(), "{m}");
    }
    // each worker fetched the policy once and checked it against its address
    for i in 0..2 {
        let cached = dir
            .path()
            .join(format!("runs-{i}/warm-start/{sha}.safetensors"));
        assert_eq!(std::fs::read(&cached).unwrap(), bytes, "worker {i}");
    }
    let lb = a.leaderboard(study, 10).await.unwrap();
    assert!(
        lb.by_observed.iter().all(|e| e
            .fidelity
            .as_deref()
            .is_some_and(|f| f.starts_with("fine-tune"))),
        "the leaderboard names each J's fidelity"
    );

    coord.restart();
    let a = admin(&coord.url());
    let after = a
        .get_bytes(&format!("/v1/artifacts/{sha}"))
        .await
        .expect("the artifact survives a restart");
    assert_eq!(after, bytes);
    let s = a.study(study).await.unwrap();
    assert_eq!(
        s.config
            .objective
            .warm_start()
            .and_then(|w| w.artifact.clone()),
        Some(sha)
    );
}
