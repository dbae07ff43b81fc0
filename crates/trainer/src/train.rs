//! The training loop: PPO on the vectorized skating environment, per-iteration metrics as JSON
//! lines, checkpoints, and J over the last window of training rollouts. What it writes where is
//! [`crate::run_dir`].

use std::collections::HashMap;
use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use skate_ppo::{Mirror, Ppo, SignedPermutation, StepOut, VecEnv};
use skate_sim::rewards::{NUM_TERMS, TERM_NAMES};
use skate_sim::{ACT_DIM, VecSkateEnv};
use tracing::info;

use crate::config::TrainConfig;
use crate::error::{TrainError, io};
use crate::objective::{Objective, ObjectiveWindow};
use crate::run_dir::{
    CONFIG_KEY, checkpoint_path, checkpoints_dir, config_path, env_snapshot_path, metrics_path,
    newest_checkpoint, policy_path, summary_path,
};

/// The per-iteration callback: `Break` aborts the run. `Send` because training runs inside its
/// own thread pool.
pub type OnIteration<'a> = dyn FnMut(&IterationMetrics) -> ControlFlow<()> + Send + 'a;

/// The simulator as the learner sees it.
pub struct SkateVecEnv {
    pub inner: VecSkateEnv,
    /// The robot's mirror symmetry, given to the learner when `ppo.symmetry_augmentation` is
    /// on (the config's validation has checked that the task is symmetric).
    pub mirror: Option<Mirror>,
}

impl SkateVecEnv {
    /// Wraps `inner`, with the mirror maps of [`skate_sim::mirror`] if `symmetry`.
    pub fn new(inner: VecSkateEnv, symmetry: bool) -> Result<Self, TrainError> {
        let mirror = if symmetry {
            let setup = |e: skate_ppo::PpoError| TrainError::Config(e.to_string());
            let (oi, os) = skate_sim::mirror::observation_map(inner.envs()[0].config());
            let (ai, asg) = skate_sim::mirror::action_map();
            Some(Mirror {
                obs: SignedPermutation::new(oi, os).map_err(setup)?,
                act: SignedPermutation::new(ai, asg).map_err(setup)?,
            })
        } else {
            None
        };
        Ok(SkateVecEnv { inner, mirror })
    }
}

impl VecEnv for SkateVecEnv {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn act_dim(&self) -> usize {
        ACT_DIM
    }
    fn observations(&self) -> &[f32] {
        self.inner.observations()
    }
    fn step(&mut self, actions: &[f32], out: &mut StepOut) {
        // The learner always passes num_envs * ACT_DIM actions: a mismatch is a bug here.
        let infos = self
            .inner
            .step(actions)
            .expect("the learner passes one action row per env");
        for (i, info) in infos.iter().enumerate() {
            out.rewards[i] = info.reward;
            out.dones[i] = info.done;
            out.timeouts[i] = info.timeout;
        }
    }
    fn mirror(&self) -> Option<Mirror> {
        self.mirror.clone()
    }
}

/// What one iteration did: one line of `metrics.jsonl`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct IterationMetrics {
    pub iteration: usize,
    pub env_steps: u64,
    pub wall_seconds: f64,
    /// Env steps per second of this iteration, collection and update together.
    pub steps_per_second: f64,
    pub mean_reward: f64,
    /// Mean weighted reward per step of each Table II term.
    pub reward_terms: HashMap<String, f64>,
    /// Mean length of the episodes that ended in this iteration (steps).
    #[serde(deserialize_with = "null_as_nan")]
    pub episode_length: f64,
    pub episodes: usize,
    /// Fraction of ended episodes that ended in a failure.
    pub fall_rate: f64,
    /// Mean linear-velocity tracking error (m/s), in the tracked frame.
    pub lin_vel_error: f64,
    /// Mean yaw-rate tracking error (rad/s).
    pub yaw_rate_error: f64,
    /// Mean commanded planar speed |v_xy^cmd| (m/s): a robot standing still has a linear
    /// tracking error of about this much.
    #[serde(default)]
    pub command_speed: f64,
    /// Mean per-step cost of transport of this iteration.
    pub cot: f64,
    /// J over the current window.
    #[serde(deserialize_with = "null_as_nan")]
    pub j: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub j_sem: f64,
    /// Fraction of wheel-ground distance covered by rolling (rest: sliding).
    pub roll_fraction: f64,
    /// Fraction of steps with a non-foot ground contact.
    pub collision_rate: f64,
    pub value_loss: f64,
    pub surrogate_loss: f64,
    pub entropy: f64,
    pub kl: f64,
    pub learning_rate: f64,
    /// Mean learning rate over the update's minibatch steps (see `skate_ppo::UpdateStats`).
    #[serde(default)]
    pub mean_learning_rate: f64,
    /// Level of the command curriculum during this iteration (1: the full command ranges;
    /// metrics from before the curriculum existed read as 1).
    #[serde(default = "full_level_f64")]
    pub command_level: f64,
    pub action_std: f64,
    pub collect_seconds: f64,
    pub update_seconds: f64,
}

/// JSON has no NaN: serde_json writes it as `null`; read `null` back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The result of a training run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The design objective (eq. 6) over the last window of training rollouts.
    pub j: f64,
    /// Its standard error.
    pub j_sem: f64,
    pub objective: Objective,
    pub iterations: usize,
    pub env_steps: u64,
    pub wall_seconds: f64,
    /// The final policy.
    pub checkpoint: PathBuf,
    /// Per-iteration metrics (JSON lines).
    pub metrics: PathBuf,
    /// Metrics of the last iteration.
    pub last: IterationMetrics,
    /// Which checkpoint ships as the policy, when `[selection]` is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<SelectionReport>,
    /// Which checkpoints were averaged into the policy, when `[averaging]` is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub averaging: Option<crate::average::AverageReport>,
    /// The CPU `wall_seconds` was measured on (absent in older summaries).
    #[serde(default)]
    pub host: crate::host::Host,
    /// How much of the machine's CPU time was stolen by the hypervisor or left idle while
    /// this process trained (from `/proc/stat`; absent elsewhere and in older summaries). A
    /// wall clock with a large steal share measured the host's neighbours as much as the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_load: Option<crate::host::CpuLoad>,
}

/// What checkpoint selection measured and chose (see [`crate::config::Selection`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SelectionReport {
    pub seed: u64,
    pub episodes: usize,
    pub steps: usize,
    /// Newest first; the final policy is the first.
    pub candidates: Vec<Candidate>,
    /// The iteration whose checkpoint was copied to `policy.safetensors`.
    pub chosen: u64,
    /// Wall time of the evaluations (s), not included in the summary's `wall_seconds`.
    pub seconds: f64,
}

/// One checkpoint as checkpoint selection scored it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Candidate {
    pub iteration: u64,
    pub path: PathBuf,
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    pub fall_rate: f64,
    pub score: f64,
}

/// Scores the final checkpoint (`final_iteration`) and the saved ones before it and copies the
/// best to `run_dir/policy.safetensors` (see [`crate::config::Selection`]). Ties go to the
/// newer checkpoint. A checkpoint that is missing (deleted by hand) is passed over.
pub fn select_checkpoint(
    cfg: &TrainConfig,
    run_dir: &Path,
    final_iteration: u64,
) -> Result<SelectionReport, TrainError> {
    let sel = &cfg.selection;
    let start = Instant::now();
    let every = cfg.checkpoint_every.max(1) as u64;
    let mut iterations = vec![final_iteration];
    let mut k = (final_iteration.saturating_sub(1) / every) * every;
    while iterations.len() < sel.checkpoints && k > 0 {
        iterations.push(k);
        k -= every;
    }
    let mut candidates: Vec<Candidate> = Vec::new();
    for it in iterations {
        let path = checkpoint_path(run_dir, it);
        if !path.exists() {
            tracing::warn!("selection: {} is missing, passed over", path.display());
            continue;
        }
        let policy = crate::eval::Policy::load(&path)?;
        let r = crate::eval::evaluate_random(&policy, sel.episodes, sel.steps, sel.seed)?;
        let score = sel.score(r.lin_vel_error, r.yaw_rate_error, r.fall_rate);
        info!(
            "selection: iteration {it} | lin err {:.3} | yaw err {:.3} | falls {:.1}% | score {:.3} | {:.0} s",
            r.lin_vel_error,
            r.yaw_rate_error,
            100.0 * r.fall_rate,
            score,
            start.elapsed().as_secs_f64()
        );
        candidates.push(Candidate {
            iteration: it,
            path,
            lin_vel_error: r.lin_vel_error,
            yaw_rate_error: r.yaw_rate_error,
            fall_rate: r.fall_rate,
            score,
        });
    }
    // newest first, so a strict improvement is needed to pick an older one
    let best = candidates
        .iter()
        .fold(None::<&Candidate>, |b, c| match b {
            Some(b) if b.score <= c.score => Some(b),
            _ => Some(c),
        })
        .ok_or_else(|| TrainError::Config("selection: no checkpoint to choose from".into()))?;
    let chosen = best.iteration;
    // copied beside and renamed over, so a stop mid-copy never leaves a truncated policy
    let policy = policy_path(run_dir);
    let tmp = run_dir.join("policy.safetensors.tmp");
    std::fs::copy(&best.path, &tmp).map_err(|e| io(tmp.display(), e))?;
    std::fs::rename(&tmp, &policy).map_err(|e| io(policy.display(), e))?;
    info!(
        "selection: ships iteration {chosen} as {}",
        policy.display()
    );
    Ok(SelectionReport {
        seed: sel.seed,
        episodes: sel.episodes,
        steps: sel.steps,
        candidates,
        chosen,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Per-iteration accumulators filled from the environment infos at every step.
#[derive(Default)]
struct Accum {
    steps: u64,
    reward: f64,
    terms: [f64; NUM_TERMS],
    lin_err: f64,
    yaw_err: f64,
    cmd_speed: f64,
    /// Linear tracking error summed over steps whose command moves (the curriculum's ratio).
    moving_lin_err: f64,
    cot: f64,
    roll: f64,
    slip: f64,
    collisions: u64,
    episodes: usize,
    failures: usize,
    episode_len: f64,
}

/// Trains the design of `cfg`, writing the run folder `run_dir`. `on_iter` sees every
/// iteration's metrics; returning `Break` aborts the run (the worker does so when its lease
/// is gone).
pub fn train(
    cfg: &TrainConfig,
    run_dir: &Path,
    on_iter: &mut OnIteration,
) -> Result<TrainSummary, TrainError> {
    cfg.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| TrainError::Config(format!("cannot start {} threads: {e}", cfg.threads)))?;
    pool.install(|| Trainer::start(cfg, run_dir)?.run(on_iter))
}

/// Resumes the run in `run_dir` from its newest checkpoint and trains to the end of its budget
/// (or to `iterations` if given). The continued run is the uninterrupted run, bit for bit.
pub fn resume(
    run_dir: &Path,
    iterations: Option<usize>,
    on_iter: &mut OnIteration,
) -> Result<TrainSummary, TrainError> {
    let mut cfg = TrainConfig::from_file(config_path(run_dir))?;
    if let Some(n) = iterations {
        cfg.budget.iterations = n;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| TrainError::Config(format!("cannot start {} threads: {e}", cfg.threads)))?;
    pool.install(|| Trainer::resume(&cfg, run_dir)?.run(on_iter))
}

/// The run's environments: all on `design`, or one design each from `[design_range]`.
fn build_envs(cfg: &TrainConfig) -> Result<VecSkateEnv, TrainError> {
    let desc = cfg.robot()?;
    Ok(match cfg.env_feet()? {
        Some(feet) => VecSkateEnv::with_designs(&desc, &cfg.env, &feet, cfg.seed)?,
        None => VecSkateEnv::new(
            &desc,
            &cfg.env,
            cfg.design.feet()?,
            cfg.budget.num_envs,
            cfg.seed,
        )?,
    })
}

/// Everything that evolves during a run, resumable from a checkpoint.
struct Trainer {
    cfg: TrainConfig,
    run_dir: PathBuf,
    env: SkateVecEnv,
    ppo: Ppo,
    window: ObjectiveWindow,
    env_steps: u64,
    wall_before: f64,
    command_level: f32,
}

/// The environment and objective state saved beside a learner checkpoint.
#[derive(Serialize, Deserialize)]
struct EnvCheckpoint {
    iteration: u64,
    env_steps: u64,
    wall_seconds: f64,
    window: ObjectiveWindow,
    envs: Vec<skate_sim::env::EnvSnapshot>,
    /// The command curriculum's level (absent in checkpoints from before it existed).
    #[serde(default = "full_level")]
    command_level: f32,
}

fn full_level() -> f32 {
    1.0
}

fn full_level_f64() -> f64 {
    1.0
}

impl Trainer {
    fn start(cfg: &TrainConfig, run_dir: &Path) -> Result<Self, TrainError> {
        std::fs::create_dir_all(checkpoints_dir(run_dir)).map_err(|e| io(run_dir.display(), e))?;
        std::fs::write(config_path(run_dir), cfg.to_toml_string()?)
            .map_err(|e| io("writing config.toml", e))?;
        // A fresh run starts a fresh metrics file.
        std::fs::write(metrics_path(run_dir), b"").map_err(|e| io("writing metrics.jsonl", e))?;
        let inner = build_envs(cfg)?;
        let mut ppo = Ppo::new(
            cfg.ppo.clone(),
            cfg.env.obs_dim(),
            ACT_DIM,
            cfg.budget.num_envs,
            cfg.seed,
        )?;
        if let Some(init) = &cfg.init {
            let bad = |e: String| {
                TrainError::Config(format!("init.policy {}: {e}", init.policy.display()))
            };
            let trained =
                crate::eval::Policy::load(&init.policy).map_err(|e| bad(e.to_string()))?;
            let design_inputs = cfg.env.obs_dim() - cfg.env.design_obs_offset();
            if cfg.env.design_obs
                && !trained.config.env.design_obs
                && trained.ppo.obs_dim() + design_inputs == cfg.env.obs_dim()
            {
                // a single-design policy started on many designs: it gets the design inputs
                // with zero weights, and computes what it did until it learns to use them
                info!(
                    "init.policy does not see the design: its networks get {design_inputs} wheel-angle inputs with zero weights"
                );
                ppo.warm_start_widened(&trained.ppo, cfg.env.design_obs_offset(), design_inputs)
                    .map_err(|e| bad(e.to_string()))?;
            } else {
                ppo.warm_start_from(&trained.ppo)
                    .map_err(|e| bad(e.to_string()))?;
            }
            info!(
                "warm start from {} (schedules continue at iteration {})",
                init.policy.display(),
                init.iteration
            );
        }
        Ok(Trainer {
            cfg: cfg.clone(),
            run_dir: run_dir.to_path_buf(),
            env: SkateVecEnv::new(inner, cfg.ppo.symmetry_augmentation)?,
            ppo,
            window: ObjectiveWindow::new(
                cfg.objective.window_steps,
                cfg.objective.blocks,
                cfg.budget.num_envs,
            ),
            env_steps: 0,
            wall_before: 0.0,
            command_level: cfg.command_curriculum.start,
        })
    }

    fn resume(cfg: &TrainConfig, run_dir: &Path) -> Result<Self, TrainError> {
        let (iter, path) = newest_checkpoint(run_dir)?;
        let ppo = Ppo::load(&path)?;
        let env_path = env_snapshot_path(&path);
        let text = std::fs::read_to_string(&env_path).map_err(|e| io(env_path.display(), e))?;
        let snap: EnvCheckpoint = serde_json::from_str(&text)
            .map_err(|e| TrainError::Resume(format!("{}: {e}", env_path.display())))?;
        if snap.iteration != iter || ppo.iteration() != iter {
            return Err(TrainError::Resume(format!(
                "checkpoint {} is inconsistent with its environment state",
                path.display()
            )));
        }
        if snap.envs.len() != cfg.budget.num_envs {
            return Err(TrainError::Resume(format!(
                "the checkpoint has {} environments, the config {}",
                snap.envs.len(),
                cfg.budget.num_envs
            )));
        }
        let mut inner = build_envs(cfg)?;
        for (e, s) in inner.envs_mut().iter_mut().zip(snap.envs) {
            e.restore(s)?;
        }
        inner.refresh_obs();
        // Keep the metrics of the iterations before the checkpoint, drop any after it.
        let metrics_path = metrics_path(run_dir);
        if let Ok(text) = std::fs::read_to_string(&metrics_path) {
            let kept: String = text
                .lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v.get("iteration").and_then(|i| i.as_u64()))
                        .is_some_and(|i| i <= iter)
                })
                .map(|l| format!("{l}\n"))
                .collect();
            std::fs::write(&metrics_path, kept).map_err(|e| io(metrics_path.display(), e))?;
        }
        info!(iteration = iter, "resumed from {}", path.display());
        Ok(Trainer {
            cfg: cfg.clone(),
            run_dir: run_dir.to_path_buf(),
            env: SkateVecEnv::new(inner, cfg.ppo.symmetry_augmentation)?,
            ppo,
            window: snap.window,
            env_steps: snap.env_steps,
            wall_before: snap.wall_seconds,
            command_level: snap.command_level,
        })
    }

    fn metadata(&self) -> Result<HashMap<String, String>, TrainError> {
        let json =
            serde_json::to_string(&self.cfg).map_err(|e| TrainError::Config(e.to_string()))?;
        Ok(HashMap::from([(CONFIG_KEY.to_string(), json)]))
    }

    fn checkpoint(&self, wall: f64) -> Result<(), TrainError> {
        let iter = self.ppo.iteration();
        let path = checkpoint_path(&self.run_dir, iter);
        let snap = EnvCheckpoint {
            iteration: iter,
            env_steps: self.env_steps,
            wall_seconds: wall,
            window: self.window.clone(),
            command_level: self.command_level,
            envs: self
                .env
                .inner
                .envs()
                .iter()
                .map(|e| e.snapshot())
                .collect::<Result<_, _>>()?,
        };
        let env_path = env_snapshot_path(&path);
        let text = serde_json::to_string(&snap)
            .map_err(|e| TrainError::Io(format!("serializing the environment state: {e}")))?;
        let tmp = env_path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(|e| io(tmp.display(), e))?;
        std::fs::rename(&tmp, &env_path).map_err(|e| io(env_path.display(), e))?;
        self.ppo.save_with_metadata(&path, &self.metadata()?)?;
        Ok(())
    }

    fn run(mut self, on_iter: &mut OnIteration) -> Result<TrainSummary, TrainError> {
        let total = self.cfg.budget.iterations;
        let start = Instant::now();
        let first = self.ppo.iteration() as usize;
        let metrics_path = metrics_path(&self.run_dir);
        let mut metrics_file = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&metrics_path)
            .map_err(|e| io(metrics_path.display(), e))?;
        let mut last = IterationMetrics::default();
        let mut last_log = Instant::now();
        let host = crate::host::Host::current();
        let cpu_start = crate::host::CpuTimes::now();
        info!(design = ?self.cfg.design, envs = self.cfg.budget.num_envs, iterations = total, host = %host, "training");
        // a warm start continues the schedules of the run it starts from
        let offset = self.cfg.init.as_ref().map_or(0, |i| i.iteration);
        for it in first..total {
            let t0 = Instant::now();
            let at = it + offset;
            self.env
                .inner
                .set_penalty_factor(self.cfg.curriculum.factor(at));
            self.env
                .inner
                .set_gait_factor(self.cfg.gait_curriculum.factor(at));
            self.env
                .inner
                .set_tracking_sigma_factor(self.cfg.tracking_curriculum.factor(at));
            self.env.inner.set_push(self.cfg.push.at(at))?;
            self.ppo.set_entropy_coef(
                self.cfg.ppo.entropy_coef * self.cfg.entropy_curriculum.factor(at),
            )?;
            let kl_factor = self.cfg.kl_curriculum.factor(at);
            self.ppo
                .set_desired_kl(self.cfg.ppo.desired_kl * kl_factor)?;
            self.ppo.set_lr_min(self.cfg.ppo.lr_min * kl_factor)?;
            let level = self.command_level;
            self.env.inner.set_command_level(level);
            let mut acc = Accum::default();
            let window = &mut self.window;
            let collect = self.ppo.collect(&mut self.env, |env, _out| {
                let infos = env.inner.infos();
                window.push_step(infos.iter().map(|i| i.cot));
                for i in infos {
                    acc.steps += 1;
                    acc.reward += i.reward as f64;
                    for (t, v) in acc.terms.iter_mut().zip(i.terms) {
                        *t += v as f64;
                    }
                    acc.lin_err += i.lin_err as f64;
                    acc.yaw_err += i.yaw_err as f64;
                    acc.cmd_speed += i.cmd_speed as f64;
                    if i.cmd_speed > 0.0 {
                        acc.moving_lin_err += i.lin_err as f64;
                    }
                    acc.cot += i.cot as f64;
                    acc.roll += i.roll_distance as f64;
                    acc.slip += i.slip_distance as f64;
                    acc.collisions += i.collision as u64;
                    if i.done {
                        acc.episodes += 1;
                        acc.failures += i.failed as usize;
                        acc.episode_len += i.episode_length as f64;
                    }
                }
            })?;
            let t1 = Instant::now();
            let upd = self.ppo.update()?;
            let t2 = Instant::now();
            self.env_steps += collect.steps as u64;
            let n = acc.steps.max(1) as f64;
            let obj = self.window.objective();
            let wall = self.wall_before + start.elapsed().as_secs_f64();
            last = IterationMetrics {
                iteration: it + 1,
                env_steps: self.env_steps,
                wall_seconds: wall,
                steps_per_second: collect.steps as f64 / (t2 - t0).as_secs_f64().max(1e-9),
                mean_reward: acc.reward / n,
                reward_terms: TERM_NAMES
                    .iter()
                    .zip(acc.terms)
                    .map(|(k, v)| (k.to_string(), v / n))
                    .collect(),
                episode_length: if acc.episodes > 0 {
                    acc.episode_len / acc.episodes as f64
                } else {
                    f64::NAN
                },
                episodes: acc.episodes,
                fall_rate: if acc.episodes > 0 {
                    acc.failures as f64 / acc.episodes as f64
                } else {
                    0.0
                },
                lin_vel_error: acc.lin_err / n,
                yaw_rate_error: acc.yaw_err / n,
                command_speed: acc.cmd_speed / n,
                cot: acc.cot / n,
                j: obj.map_or(f64::NAN, |o| o.j),
                j_sem: obj.map_or(f64::NAN, |o| o.sem),
                roll_fraction: if acc.roll + acc.slip > 0.0 {
                    acc.roll / (acc.roll + acc.slip)
                } else {
                    0.0
                },
                collision_rate: acc.collisions as f64 / n,
                value_loss: upd.value_loss,
                surrogate_loss: upd.surrogate_loss,
                entropy: upd.entropy,
                kl: upd.kl,
                learning_rate: upd.lr as f64,
                mean_learning_rate: upd.mean_lr as f64,
                command_level: level as f64,
                action_std: upd.action_std as f64,
                collect_seconds: (t1 - t0).as_secs_f64(),
                update_seconds: (t2 - t1).as_secs_f64(),
            };
            // Promote the command curriculum on this iteration's tracking of the moving
            // commands; a standing robot has a ratio of 1, one that covers the commanded speed 0.
            if acc.cmd_speed > 0.0 {
                self.command_level = self
                    .cfg
                    .command_curriculum
                    .next(level, acc.moving_lin_err / acc.cmd_speed);
            }
            let line = serde_json::to_string(&last).map_err(|e| TrainError::Io(e.to_string()))?;
            writeln!(metrics_file, "{line}").map_err(|e| io(metrics_path.display(), e))?;
            if last_log.elapsed().as_secs_f64() >= 10.0 || it + 1 == total || it == first {
                last_log = Instant::now();
                let done = it + 1 - first;
                let rate = done as f64 / start.elapsed().as_secs_f64().max(1e-9);
                let eta = (total - it - 1) as f64 / rate.max(1e-9);
                info!(
                    "iter {}/{} | {:.0} steps/s | reward {:.3} | ep len {:.0} | falls {:.0}% | lin err {:.2} of {:.2} | yaw err {:.2} | cmd level {:.2} | CoT {:.2} | J {:.2} | ETA {:.0} s",
                    it + 1,
                    total,
                    last.steps_per_second,
                    last.mean_reward,
                    last.episode_length,
                    100.0 * last.fall_rate,
                    last.lin_vel_error,
                    last.command_speed,
                    last.yaw_rate_error,
                    last.command_level,
                    last.cot,
                    last.j,
                    eta
                );
            }
            if on_iter(&last).is_break() {
                return Err(TrainError::Aborted(it + 1));
            }
            let k = self.cfg.checkpoint_every;
            if k > 0 && (it + 1) % k == 0 && it + 1 < total {
                self.checkpoint(wall)?;
            }
        }
        let wall = self.wall_before + start.elapsed().as_secs_f64();
        self.checkpoint(wall)?;
        let policy = policy_path(&self.run_dir);
        self.ppo.save_with_metadata(&policy, &self.metadata()?)?;
        let obj = self
            .window
            .objective()
            .ok_or_else(|| TrainError::Config("no rollout step was taken".into()))?;
        let selection = if self.cfg.selection.enabled() {
            Some(select_checkpoint(
                &self.cfg,
                &self.run_dir,
                self.ppo.iteration(),
            )?)
        } else {
            None
        };
        let averaging = if self.cfg.averaging.enabled() {
            let to = self.ppo.iteration();
            let from = to.saturating_sub(self.cfg.averaging.iterations);
            let found = crate::run_dir::checkpoints_between(&self.run_dir, from, to)?;
            let r = crate::average::average_checkpoints(&found, &policy)?;
            info!(
                "averaging: ships the mean actor of {} checkpoints (iterations {from}..={to}) as {}",
                r.iterations.len(),
                policy.display()
            );
            Some(r)
        } else {
            None
        };
        let cpu_load = cpu_start.and_then(|t| t.load_until_now());
        if let Some(load) = cpu_load {
            info!("host load over the run: {load}");
        }
        let summary = TrainSummary {
            host,
            cpu_load,
            selection,
            averaging,
            j: obj.j,
            j_sem: obj.sem,
            objective: obj,
            iterations: self.ppo.iteration() as usize,
            env_steps: self.env_steps,
            wall_seconds: wall,
            checkpoint: policy,
            metrics: metrics_path,
            last,
        };
        let text =
            serde_json::to_string_pretty(&summary).map_err(|e| TrainError::Io(e.to_string()))?;
        std::fs::write(summary_path(&self.run_dir), text)
            .map_err(|e| io("writing summary.json", e))?;
        info!(j = summary.j, sem = summary.j_sem, "done in {:.0} s", wall);
        Ok(summary)
    }
}
