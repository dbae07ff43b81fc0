//! Evaluating a leased design: an RL training (skate-trainer) or an analytic test function.
//! Both run on a blocking thread, publish progress for the heartbeats, and stop early when the
//! abort flag is raised (lease gone, study cancelled, shutdown).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use skate_api::config::ObjectiveSpec;
use skate_api::wire::Lease;

/// What a finished evaluation hands back.
#[derive(Debug)]
pub struct Evaluation {
    pub j: f64,
    pub j_sem: Option<f64>,
    /// Summary metrics posted with the result.
    pub metrics: Value,
    /// Files to upload: the policy checkpoint and the per-iteration metrics (JSON lines).
    pub checkpoint: PathBuf,
    pub metrics_file: PathBuf,
    /// Further files by artifact kind (an RL trial's `replay` page and `dircot` plot), posted
    /// in the result's `artifacts` map so the dashboard links them.
    pub extra: Vec<(String, PathBuf)>,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Stopped on request; nothing to report.
    #[error("aborted")]
    Aborted,
    /// The design cannot be evaluated (bad config, invalid design): do not retry.
    #[error("{0}")]
    Permanent(String),
    /// A crash that another attempt may not hit (I/O, numerical blow-up).
    #[error("{0}")]
    Retryable(String),
    /// The design was evaluated, but its policy misses the study's tracking requirement
    /// (`objective.require`): its J does not score a skating policy.
    #[error("{0}")]
    Infeasible(String),
}

/// Shared between the evaluation thread and the heartbeat task.
#[derive(Default)]
pub struct Progress {
    pub abort: AtomicBool,
    pub latest: Mutex<Option<Value>>,
    /// The iteration the training resumed from (0: from the start).
    resumed_from: AtomicU64,
    /// Set once the training has ended: no more checkpoints to upload.
    finished: AtomicBool,
    /// Why a resume point was not used (reported with the result).
    resume_failure: Mutex<Option<String>>,
}

impl Progress {
    pub fn resumed_from(&self) -> u64 {
        self.resumed_from.load(Ordering::Relaxed)
    }
    pub fn is_finished(&self) -> bool {
        self.finished.load(Ordering::Relaxed)
    }
    pub fn note_resume_failure(&self, why: String) {
        if let Ok(mut f) = self.resume_failure.lock() {
            *f = Some(why);
        }
    }
    fn resume_failure(&self) -> Option<String> {
        self.resume_failure.lock().ok().and_then(|f| f.clone())
    }
    fn publish(&self, v: Value) {
        if let Ok(mut l) = self.latest.lock() {
            *l = Some(v);
        }
    }
    pub fn take(&self) -> Option<Value> {
        self.latest.lock().ok().and_then(|mut l| l.take())
    }
    fn aborted(&self) -> bool {
        self.abort.load(Ordering::Relaxed)
    }
}

/// `warm_start`: the study's design-conditioned policy as a local file (fine-tune studies);
/// `resume`: the iteration of an earlier attempt's checkpoint already laid out in `run_dir`.
pub fn evaluate(
    lease: &Lease,
    run_dir: &Path,
    threads: usize,
    warm_start: Option<&Path>,
    resume: Option<u64>,
    progress: &Progress,
) -> Result<Evaluation, EvalError> {
    std::fs::create_dir_all(run_dir)
        .map_err(|e| EvalError::Retryable(format!("cannot create {}: {e}", run_dir.display())))?;
    match &lease.objective {
        ObjectiveSpec::Analytic {
            function,
            delay_ms,
            noise_sd,
        } => analytic(lease, *function, *delay_ms, *noise_sd, run_dir, progress),
        ObjectiveSpec::Rl {
            trainer,
            warm_start: spec,
            ..
        } => {
            let init = match (spec, warm_start) {
                (None, _) => None,
                (Some(w), Some(path)) => Some((path.to_path_buf(), w.iteration)),
                (Some(_), None) => {
                    return Err(EvalError::Retryable(
                        "the study fine-tunes a warm-start policy that this worker has not fetched"
                            .into(),
                    ));
                }
            };
            let r = rl(lease, trainer, init, run_dir, threads, resume, progress);
            progress.finished.store(true, Ordering::Relaxed);
            r
        }
    }
}

/// A test function after a delay, with seeded Gaussian noise; writes a small "checkpoint" and a
/// metrics file so the artifact path is exercised exactly as with a real training.
fn analytic(
    lease: &Lease,
    f: skate_api::config::AnalyticFunction,
    delay_ms: u64,
    noise_sd: f64,
    run_dir: &Path,
    progress: &Progress,
) -> Result<Evaluation, EvalError> {
    let tf = f.test_function();
    if lease.design.len() != tf.bounds.len() {
        return Err(EvalError::Permanent(format!(
            "{} takes {} coordinates, the design has {}",
            tf.name,
            tf.bounds.len(),
            lease.design.len()
        )));
    }
    let t0 = Instant::now();
    let steps = (delay_ms / 20).clamp(1, 1000);
    let mut lines = String::new();
    for step in 1..=steps {
        if progress.aborted() {
            return Err(EvalError::Aborted);
        }
        std::thread::sleep(Duration::from_millis(delay_ms / steps));
        let p = json!({"iteration": step, "total": steps, "elapsed_s": t0.elapsed().as_secs_f64()});
        lines.push_str(&p.to_string());
        lines.push('\n');
        progress.publish(p);
    }
    let clean = (tf.f)(&lease.design);
    let mut rng = ChaCha8Rng::seed_from_u64(lease.seed);
    let noise = if noise_sd > 0.0 {
        let (u1, u2): (f64, f64) = (
            rand::Rng::random::<f64>(&mut rng).max(1e-300),
            rand::Rng::random(&mut rng),
        );
        noise_sd * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    } else {
        0.0
    };
    let j = clean + noise;
    let checkpoint = run_dir.join("policy.json");
    let metrics_file = skate_trainer::run_dir::metrics_path(run_dir);
    let ck = json!({"objective": "analytic", "function": tf.name, "design": lease.design, "j": j, "seed": lease.seed, "trial_id": lease.trial_id});
    std::fs::write(&checkpoint, ck.to_string())
        .map_err(|e| EvalError::Retryable(format!("write checkpoint: {e}")))?;
    std::fs::write(&metrics_file, lines)
        .map_err(|e| EvalError::Retryable(format!("write metrics: {e}")))?;
    Ok(Evaluation {
        j,
        j_sem: (noise_sd > 0.0).then_some(noise_sd),
        metrics: json!({"function": tf.name, "clean_j": clean, "iterations": steps, "wall_seconds": t0.elapsed().as_secs_f64()}),
        checkpoint,
        metrics_file,
        extra: Vec::new(),
    })
}

/// A PPO training with skate-trainer; J and its standard error from the trainer's objective.
fn rl(
    lease: &Lease,
    trainer: &Value,
    init: Option<(PathBuf, usize)>,
    run_dir: &Path,
    threads: usize,
    resume: Option<u64>,
    progress: &Progress,
) -> Result<Evaluation, EvalError> {
    let space = lease
        .design_space
        .ok_or_else(|| EvalError::Permanent("an rl lease without design_space".into()))?;
    let cfg = skate_api::config::rl_train_config(
        trainer,
        space,
        &lease.design,
        lease.seed,
        threads,
        init,
    )
    .map_err(|e| EvalError::Permanent(format!("trainer config: {e}")))?;
    let total = cfg.budget.iterations;
    let mut on_iter = |m: &skate_trainer::IterationMetrics| {
        progress.publish(json!({
            "iteration": m.iteration + 1,
            "total": total,
            "env_steps": m.env_steps,
            "mean_reward": m.mean_reward,
            "j": m.j,
            "j_sem": m.j_sem,
            "fall_rate": m.fall_rate,
            "steps_per_second": m.steps_per_second,
        }));
        if progress.aborted() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    };
    let resumed = resume.and_then(|it| match resumable(&cfg, run_dir, it) {
        Ok(()) => Some(it),
        Err(why) => {
            tracing::warn!(trial = lease.trial_id, iteration = it, reason = %why, "the trial's checkpoint cannot be resumed; training from the start");
            progress.note_resume_failure(why);
            None
        }
    });
    let outcome = match resumed {
        Some(it) => {
            progress.resumed_from.store(it, Ordering::Relaxed);
            match skate_trainer::resume(run_dir, None, &mut on_iter) {
                Err(
                    e @ (skate_trainer::TrainError::Resume(_)
                    | skate_trainer::TrainError::Io(_)
                    | skate_trainer::TrainError::Checkpoint(_)),
                ) => {
                    let why = format!("resuming from iteration {it}: {e}");
                    tracing::warn!(trial = lease.trial_id, reason = %why, "training from the start");
                    progress.note_resume_failure(why);
                    progress.resumed_from.store(0, Ordering::Relaxed);
                    let _ = std::fs::remove_dir_all(run_dir);
                    skate_trainer::train(&cfg, run_dir, &mut on_iter).map(|s| (s, None))
                }
                other => other.map(|s| (s, Some(it))),
            }
        }
        None => {
            if resume.is_some() {
                let _ = std::fs::remove_dir_all(run_dir);
            }
            skate_trainer::train(&cfg, run_dir, &mut on_iter).map(|s| (s, None))
        }
    };
    let (s, resumed) = match outcome {
        Ok(s) => s,
        Err(skate_trainer::TrainError::Aborted(_)) => return Err(EvalError::Aborted),
        Err(
            e @ (skate_trainer::TrainError::Config(_) | skate_trainer::TrainError::PpoConfig(_)),
        ) => return Err(EvalError::Permanent(e.to_string())),
        Err(e) => return Err(EvalError::Retryable(e.to_string())),
    };
    if !s.j.is_finite() {
        return Err(EvalError::Retryable(format!(
            "training produced a non-finite J ({})",
            s.j
        )));
    }
    let last = serde_json::to_value(&s.last).unwrap_or(Value::Null);
    let (extra, tracking) = if progress.aborted() {
        (Vec::new(), Value::Null)
    } else {
        (
            analyses(&s.checkpoint, run_dir, &lease_label(lease)),
            tracking(&s.checkpoint, lease.seed),
        )
    };
    if let Some(req) = lease.objective.requirement() {
        if let Some(why) = req.missed(&tracking) {
            return Err(EvalError::Infeasible(format!(
                "{why}: J = {:.4} +- {:.4} does not score a policy that tracks its commands",
                s.j, s.j_sem
            )));
        }
    }
    let fidelity =
        skate_api::config::fidelity_label(lease.objective.warm_start(), s.iterations, s.env_steps);
    // which iterations each attempt computed: the earlier ones only when this one went on
    // from their checkpoint
    let mut spans: Vec<skate_api::wire::AttemptSpan> = match (resumed, &lease.resume) {
        (Some(_), Some(r)) => r
            .attempts
            .iter()
            .filter(|a| a.attempt != lease.attempt)
            .cloned()
            .collect(),
        _ => Vec::new(),
    };
    spans.push(skate_api::wire::AttemptSpan {
        attempt: lease.attempt,
        from_iteration: resumed.unwrap_or(0),
        to_iteration: s.iterations as u64,
    });
    Ok(Evaluation {
        j: s.j,
        j_sem: s.j_sem.is_finite().then_some(s.j_sem.max(0.0)),
        metrics: json!({"iterations": s.iterations, "env_steps": s.env_steps, "wall_seconds": s.wall_seconds, "seed": lease.seed, "fidelity": fidelity, "tracking": tracking, "host": s.host.to_string(), "attempt_iterations": spans, "resume_failure": progress.resume_failure(), "last": last}),
        checkpoint: s.checkpoint,
        metrics_file: s.metrics,
        extra,
    })
}

/// Episodes of the tracking check after every RL trial.
const TRACKING_EPISODES: usize = 64;

/// How well the trained policy tracks commands on its design: the mean linear and yaw-rate
/// errors and the fall rate over [`TRACKING_EPISODES`] deterministic episodes of 1000 steps
/// with commands from the training distribution (what `skate-train eval` reports). A J is
/// only meaningful for a policy that skates: the leaderboard shows these beside it. Best
/// effort, like the analyses: `null` when it cannot run.
fn tracking(policy_file: &Path, seed: u64) -> Value {
    let t0 = Instant::now();
    let r = skate_trainer::Policy::load(policy_file).and_then(|p| {
        skate_trainer::evaluate_random(&p, TRACKING_EPISODES, 1000, seed ^ 0x7EA_C4ED)
    });
    match r {
        Ok(r) => {
            tracing::info!(
                lin_err = r.lin_vel_error,
                yaw_err = r.yaw_rate_error,
                fall_rate = r.fall_rate,
                seconds = t0.elapsed().as_secs_f64(),
                "tracking check"
            );
            json!({
                "episodes": TRACKING_EPISODES,
                "lin_vel_error": r.lin_vel_error,
                "yaw_rate_error": r.yaw_rate_error,
                "fall_rate": r.fall_rate,
            })
        }
        Err(e) => {
            tracing::warn!(error = %e, "tracking check failed");
            Value::Null
        }
    }
}

/// Whether the checkpoint of `iteration` laid out in `run_dir` continues this trial's training:
/// it must load, and have been written by the same training config (the thread count aside).
/// Writes the run's config.toml for the trainer's resume.
fn resumable(
    cfg: &skate_trainer::TrainConfig,
    run_dir: &Path,
    iteration: u64,
) -> Result<(), String> {
    let path = skate_trainer::run_dir::checkpoint_path(run_dir, iteration);
    let saved = skate_trainer::Policy::load(&path)
        .map_err(|e| format!("the checkpoint does not load: {e}"))?;
    let mut theirs = saved.config.clone();
    theirs.threads = cfg.threads;
    theirs.ppo.threads = cfg.ppo.threads;
    // the warm-start file sits in each worker's own folder: the same policy, another path
    if let (Some(t), Some(c)) = (&mut theirs.init, &cfg.init) {
        t.policy = c.policy.clone();
    }
    if theirs != *cfg {
        return Err("the checkpoint was written by another training config".into());
    }
    if saved.ppo.iteration() != iteration {
        return Err(format!(
            "the checkpoint holds iteration {}, not {iteration}",
            saved.ppo.iteration()
        ));
    }
    let text = cfg.to_toml_string().map_err(|e| e.to_string())?;
    std::fs::write(run_dir.join("config.toml"), text)
        .map_err(|e| format!("writing config.toml: {e}"))
}

fn lease_label(lease: &Lease) -> String {
    let d: Vec<String> = lease.design.iter().map(|v| format!("{v:.3}")).collect();
    format!("trial {} [{}]", lease.trial_id, d.join(", "))
}

/// The trained policy's replay page and directional-CoT plot (skate-analysis, about two seconds
/// on one core), written into the run folder. Best effort: a failure here is logged and the
/// trial's result is posted without them, since J is what the study needs.
fn analyses(policy_file: &Path, run_dir: &Path, label: &str) -> Vec<(String, PathBuf)> {
    let t0 = Instant::now();
    let policy = match skate_trainer::Policy::load(policy_file) {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(error = %e, "cannot load the trained policy for the analyses");
            return Vec::new();
        }
    };
    let artifacts = match skate_analysis::trial_artifacts(&policy, label) {
        Ok(a) => a,
        Err(e) => {
            tracing::warn!(error = %e, "trial analyses failed; posting the result without them");
            return Vec::new();
        }
    };
    let mut out = Vec::new();
    for (kind, mime, bytes) in artifacts {
        let ext = if mime.starts_with("text/html") {
            "html"
        } else {
            "svg"
        };
        let path = run_dir.join(format!("{kind}.{ext}"));
        match std::fs::write(&path, bytes) {
            Ok(()) => out.push((kind, path)),
            Err(e) => tracing::warn!(path = %path.display(), error = %e, "cannot write analysis"),
        }
    }
    tracing::info!(
        seconds = t0.elapsed().as_secs_f64(),
        files = out.len(),
        "trial analyses written"
    );
    out
}
