//! The learner: rollout collection, GAE and the clipped-surrogate update (the crate docs
//! describe the algorithm).

use crate::config::{AdvantageNormalization, PpoConfig, Schedule};
use crate::env::{StepOut, VecEnv};
use crate::error::PpoError;
use crate::loss::{Grads, LossWorkspace, Minibatch, gaussian_log_prob, loss_and_grads};
use crate::normalizer::ObsNormalizer;
use crate::symmetry::Mirror;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use skate_nn::{Adam, AdamConfig, Mlp, Parallel, Workspace};
use std::time::Instant;

/// Summary of one [`Ppo::collect`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CollectStats {
    /// Env steps taken (num_envs * num_steps_per_env).
    pub steps: usize,
    /// Mean env reward per step (before the timeout bootstrap).
    pub mean_reward: f64,
    /// Episodes that ended during this rollout.
    pub episodes: usize,
    /// Of those, ended by failure (done and not timeout).
    pub failures: usize,
    /// Mean undiscounted return / length of the episodes that ended (NaN if none did).
    pub mean_episode_return: f64,
    pub mean_episode_length: f64,
    /// Wall-clock seconds of the rollout, env stepping included.
    pub seconds: f64,
}

/// Summary of one [`Ppo::update`]: means over all minibatch steps unless stated.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateStats {
    pub value_loss: f64,
    pub surrogate_loss: f64,
    pub entropy: f64,
    /// Mean KL(rollout policy || current policy) measured before each step.
    pub kl: f64,
    pub clip_fraction: f64,
    /// Mean global gradient norm before clipping.
    pub grad_norm: f64,
    /// Learning rate after the update.
    pub lr: f32,
    /// Mean learning rate of the update's minibatch steps. Under the adaptive schedule it is
    /// the informative one: the KL it reacts to is measured against the rollout policy and
    /// grows over an update, so the rate climbs in the first minibatches and ends each update
    /// low (often at `lr_min`) even when the update as a whole moved the policy by the
    /// desired KL.
    pub mean_lr: f32,
    /// Mean action std after the update.
    pub action_std: f32,
    pub minibatch_steps: usize,
    /// Samples per minibatch (mirrored samples included).
    pub minibatch_size: usize,
    pub seconds: f64,
}

/// Rollout storage, index `t * num_envs + env`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Rollout {
    obs: Vec<f32>,
    /// The mirror image of each observation, normalised with the same statistics (empty
    /// without symmetry augmentation).
    obs_mirror: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
    values: Vec<f32>,
    logp: Vec<f32>,
    mu: Vec<f32>,
    old_std: Vec<f32>,
    returns: Vec<f32>,
    advantages: Vec<f32>,
    last_values: Vec<f32>,
    pub(crate) ready: bool,
}

/// The PPO learner: networks, optimiser, normaliser, RNG and rollout buffer.
pub struct Ppo {
    pub(crate) cfg: PpoConfig,
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) num_envs: usize,
    pub(crate) seed: u64,
    pub(crate) actor: Mlp,
    pub(crate) critic: Mlp,
    pub(crate) log_std: Vec<f32>,
    pub(crate) adam_actor: Adam,
    pub(crate) adam_critic: Adam,
    pub(crate) adam_log_std: Adam,
    pub(crate) lr: f32,
    pub(crate) obs_norm: ObsNormalizer,
    pub(crate) rng: ChaCha8Rng,
    pub(crate) iteration: u64,
    /// Running undiscounted return and length of each env's current episode.
    pub(crate) ep_return: Vec<f64>,
    pub(crate) ep_length: Vec<u64>,
    /// Each env's exploration-noise state (`[num_envs * act_dim]`, unit variance) when
    /// `noise_correlation > 0`; empty otherwise.
    pub(crate) noise: Vec<f32>,
    pub(crate) buf: Rollout,
    /// The env's mirror while `symmetry_augmentation` is on (taken from the env at every
    /// collect; a function of the env, not learner state).
    pub(crate) mirror: Option<Mirror>,
    // Scratch, not part of the state.
    pub(crate) ws_actor: Workspace,
    pub(crate) ws_critic: Workspace,
    pub(crate) loss_ws: LossWorkspace,
    pub(crate) grads: Grads,
    pub(crate) mb: Minibatch,
    pub(crate) step_out: StepOut,
    pub(crate) norm_obs: Vec<f32>,
    pub(crate) mirror_raw: Vec<f32>,
    pub(crate) norm_obs_mirror: Vec<f32>,
}

impl Ppo {
    /// A fresh learner. Network weights come from a ChaCha stream derived from `seed` (stream
    /// 1); action noise and shuffles from another (stream 0).
    pub fn new(
        cfg: PpoConfig,
        obs_dim: usize,
        act_dim: usize,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self, PpoError> {
        cfg.validate()?;
        if obs_dim == 0 || act_dim == 0 || num_envs == 0 {
            return Err(PpoError::Setup(format!(
                "obs_dim {obs_dim}, act_dim {act_dim}, num_envs {num_envs} must all be >= 1"
            )));
        }
        let batch = num_envs * cfg.num_steps_per_env;
        if batch < cfg.num_mini_batches {
            return Err(PpoError::Setup(format!(
                "rollout of {batch} samples cannot fill {} minibatches",
                cfg.num_mini_batches
            )));
        }
        let mut init_rng = ChaCha8Rng::seed_from_u64(seed);
        init_rng.set_stream(1);
        let sizes = |hidden: &[usize], out: usize| {
            let mut s = vec![obs_dim];
            s.extend_from_slice(hidden);
            s.push(out);
            s
        };
        let nn_err = |e: skate_nn::NnError| PpoError::Setup(e.to_string());
        let actor = Mlp::new(
            &sizes(&cfg.actor_hidden_dims, act_dim),
            cfg.init,
            &mut init_rng,
        )
        .map_err(nn_err)?;
        let critic = Mlp::new(&sizes(&cfg.critic_hidden_dims, 1), cfg.init, &mut init_rng)
            .map_err(nn_err)?;
        let adam_cfg = AdamConfig {
            beta1: cfg.adam_beta1,
            beta2: cfg.adam_beta2,
            eps: cfg.adam_eps,
        };
        let grads = Grads::new(&actor, &critic, act_dim);
        Ok(Ppo {
            obs_dim,
            act_dim,
            num_envs,
            seed,
            adam_actor: Adam::new(actor.num_params(), adam_cfg),
            adam_critic: Adam::new(critic.num_params(), adam_cfg),
            adam_log_std: Adam::new(act_dim, adam_cfg),
            actor,
            critic,
            log_std: vec![cfg.init_noise_std.ln(); act_dim],
            lr: cfg.learning_rate,
            obs_norm: ObsNormalizer::new(
                obs_dim,
                cfg.obs_norm_eps,
                cfg.obs_norm_clip,
                cfg.obs_normalization,
            ),
            rng: ChaCha8Rng::seed_from_u64(seed),
            iteration: 0,
            ep_return: vec![0.0; num_envs],
            ep_length: vec![0; num_envs],
            noise: Vec::new(),
            buf: Rollout::default(),
            mirror: None,
            ws_actor: Workspace::new(),
            ws_critic: Workspace::new(),
            loss_ws: LossWorkspace::default(),
            grads,
            mb: Minibatch::default(),
            step_out: StepOut::new(num_envs),
            norm_obs: Vec::new(),
            mirror_raw: Vec::new(),
            norm_obs_mirror: Vec::new(),
            cfg,
        })
    }

    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }
    /// Sets the entropy bonus for the next updates, for a caller's schedule (the trainer's
    /// `[entropy_curriculum]`). A checkpoint stores the value in force; a caller with a
    /// schedule sets it again before every update, so a resumed run is the same run.
    pub fn set_entropy_coef(&mut self, coef: f32) -> Result<(), PpoError> {
        self.reconfigure(|c| c.entropy_coef = coef)
    }
    /// Sets the KL target of the adaptive learning rate for the next updates, for a caller's
    /// schedule (the trainer's `[kl_curriculum]`): a smaller target makes the learner take
    /// smaller policy steps. Stored and restored like [`Ppo::set_entropy_coef`]'s value.
    pub fn set_desired_kl(&mut self, kl: f32) -> Result<(), PpoError> {
        self.reconfigure(|c| c.desired_kl = kl)
    }
    /// Sets the floor of the adaptive learning rate (at most `lr_max`), for the same schedule:
    /// late in training the rate keeps falling back to the floor while the KL is still above
    /// its target (measured with the Base Frame recipe over iterations 1001-1500: 80-86 % of iterations
    /// end on lr_min = 1e-5, mean KL 0.015 against 0.01), so a smaller target alone would not
    /// make the steps much smaller.
    pub fn set_lr_min(&mut self, lr_min: f32) -> Result<(), PpoError> {
        self.reconfigure(|c| c.lr_min = lr_min)
    }
    /// Applies `change` to the config if the result passes [`PpoConfig::validate`]; a refused
    /// change leaves the learner as it was.
    fn reconfigure(&mut self, change: impl FnOnce(&mut PpoConfig)) -> Result<(), PpoError> {
        let mut cfg = self.cfg.clone();
        change(&mut cfg);
        cfg.validate()?;
        self.cfg = cfg;
        Ok(())
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Completed iterations (updates).
    pub fn iteration(&self) -> u64 {
        self.iteration
    }
    pub fn learning_rate(&self) -> f32 {
        self.lr
    }
    pub fn action_std(&self) -> Vec<f32> {
        self.log_std.iter().map(|l| l.exp()).collect()
    }
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }
    pub fn critic(&self) -> &Mlp {
        &self.critic
    }
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }
    /// Replaces the actor's weights and biases (flat, in [`Mlp::params`] order), e.g. with the
    /// average of several iterates' actors. Nothing else changes (critic, log-std, optimizer,
    /// normaliser); a vector of the wrong length or with a non-finite entry is refused and
    /// changes nothing.
    pub fn set_actor_params(&mut self, p: &[f32]) -> Result<(), PpoError> {
        if let Some(i) = p.iter().position(|x| !x.is_finite()) {
            return Err(PpoError::Setup(format!(
                "actor parameter {i} is not finite ({})",
                p[i]
            )));
        }
        self.actor
            .set_params(p)
            .map_err(|e| PpoError::Setup(format!("actor parameters: {e}")))
    }
    pub fn obs_normalizer(&self) -> &ObsNormalizer {
        &self.obs_norm
    }

    /// [`Ppo::warm_start_from`] for a learner whose observation has `extra` more inputs than
    /// `trained`'s, inserted at position `at` (a policy trained on one design, started on many
    /// with the design in its observation): the first layers of the actor and the critic get
    /// zero weights from the new inputs (and zero Adam moments), and the normalizer mean 0 and
    /// variance 1 for them, so the widened networks compute exactly what `trained` did until
    /// training teaches them to use the new inputs.
    pub fn warm_start_widened(
        &mut self,
        trained: &Ppo,
        at: usize,
        extra: usize,
    ) -> Result<(), PpoError> {
        if trained.obs_dim + extra != self.obs_dim || at > trained.obs_dim {
            return Err(PpoError::Setup(format!(
                "cannot widen a policy of {} observations by {extra} at {at} to {}",
                trained.obs_dim, self.obs_dim
            )));
        }
        let wide = trained.clone_widened(at, extra)?;
        self.warm_start_from(&wide)
    }

    /// `self` with `extra` zero-weight inputs inserted at `at` (see [`Ppo::warm_start_widened`]).
    fn clone_widened(&self, at: usize, extra: usize) -> Result<Ppo, PpoError> {
        fn widen(v: &[f32], sizes: &[usize], at: usize, extra: usize) -> Vec<f32> {
            // layer 0's weight is [in, out] row-major, first in the flat vector: insert
            // `extra` rows of zeros before row `at`; the rest follows unchanged
            let out = sizes[1];
            let mut w = Vec::with_capacity(v.len() + extra * out);
            w.extend_from_slice(&v[..at * out]);
            w.extend(std::iter::repeat_n(0.0, extra * out));
            w.extend_from_slice(&v[at * out..]);
            w
        }
        let widen_net = |mlp: &Mlp, adam: &Adam| -> Result<(Mlp, Adam), PpoError> {
            let mut sizes = mlp.sizes().to_vec();
            let old = sizes.clone();
            sizes[0] += extra;
            let mut wide = Mlp::zeros(&sizes).map_err(|e| PpoError::Setup(e.to_string()))?;
            wide.set_params(&widen(mlp.params(), &old, at, extra))
                .map_err(|e| PpoError::Setup(e.to_string()))?;
            let mut a = adam.clone();
            a.m = widen(&adam.m, &old, at, extra);
            a.v = widen(&adam.v, &old, at, extra);
            Ok((wide, a))
        };
        let (actor, adam_actor) = widen_net(&self.actor, &self.adam_actor)?;
        let (critic, adam_critic) = widen_net(&self.critic, &self.adam_critic)?;
        let mut mean = self.obs_norm.mean.clone();
        let mut var = self.obs_norm.var.clone();
        mean.splice(at..at, std::iter::repeat_n(0.0, extra));
        var.splice(at..at, std::iter::repeat_n(1.0, extra));
        let mut obs_norm = ObsNormalizer::new(
            self.obs_dim + extra,
            self.cfg.obs_norm_eps,
            self.cfg.obs_norm_clip,
            self.cfg.obs_normalization,
        );
        obs_norm.set_state(mean, var, self.obs_norm.count);
        let mut wide = Ppo::new(
            self.cfg.clone(),
            self.obs_dim + extra,
            self.act_dim,
            self.num_envs,
            self.seed,
        )?;
        wide.actor = actor;
        wide.critic = critic;
        wide.adam_actor = adam_actor;
        wide.adam_critic = adam_critic;
        wide.adam_log_std = self.adam_log_std.clone();
        wide.log_std = self.log_std.clone();
        wide.lr = self.lr;
        wide.obs_norm = obs_norm;
        Ok(wide)
    }

    /// Starts this learner from `trained`'s weights: actor, critic, action noise, the Adam
    /// moments, the observation normalizer and (with the adaptive schedule) the learning rate
    /// are copied; the seed, the
    /// random streams, the iteration count and the per-env episode state stay this learner's,
    /// so a fine-tune is a fresh run that happens to start from trained weights. The two must
    /// have the same observation and action sizes and the same network shapes; otherwise
    /// nothing changes.
    pub fn warm_start_from(&mut self, trained: &Ppo) -> Result<(), PpoError> {
        if trained.obs_dim != self.obs_dim || trained.act_dim != self.act_dim {
            return Err(PpoError::Setup(format!(
                "the trained policy takes {} observations and gives {} actions, this learner {} and {}",
                trained.obs_dim, trained.act_dim, self.obs_dim, self.act_dim
            )));
        }
        for (net, a, b) in [
            ("actor", &trained.actor, &self.actor),
            ("critic", &trained.critic, &self.critic),
        ] {
            if a.sizes() != b.sizes() {
                return Err(PpoError::Setup(format!(
                    "the trained {net} has layers {:?}, this learner's {:?}",
                    a.sizes(),
                    b.sizes()
                )));
            }
        }
        self.actor = trained.actor.clone();
        self.critic = trained.critic.clone();
        self.log_std = trained.log_std.clone();
        self.adam_actor = trained.adam_actor.clone();
        self.adam_critic = trained.adam_critic.clone();
        self.adam_log_std = trained.adam_log_std.clone();
        // the adaptive rate goes on from where the trained run left it; a fixed one is this
        // learner's own
        if self.cfg.schedule == Schedule::Adaptive {
            self.lr = trained.lr.clamp(self.cfg.lr_min, self.cfg.lr_max);
        }
        self.obs_norm = trained.obs_norm.clone();
        Ok(())
    }

    fn par(&self) -> Parallel {
        Parallel::new(self.cfg.threads, self.cfg.parallel_min_rows)
    }

    /// Deterministic actions (the Gaussian mean) for raw observations `[rows, obs_dim]`, any
    /// number of rows; uses the current normaliser statistics without updating them.
    pub fn act_deterministic(&self, raw_obs: &[f32]) -> Result<Vec<f32>, PpoError> {
        let (x, rows) = self.normalized_rows(raw_obs)?;
        Ok(self
            .actor
            .forward(&x, rows, &mut Workspace::new(), self.par())
            .to_vec())
    }

    /// Critic values for raw observations `[rows, obs_dim]` (normaliser not updated).
    pub fn values(&self, raw_obs: &[f32]) -> Result<Vec<f32>, PpoError> {
        let (x, rows) = self.normalized_rows(raw_obs)?;
        Ok(self
            .critic
            .forward(&x, rows, &mut Workspace::new(), self.par())
            .to_vec())
    }

    /// Checks that `raw_obs` holds whole rows and normalises them with the current statistics.
    fn normalized_rows(&self, raw_obs: &[f32]) -> Result<(Vec<f32>, usize), PpoError> {
        if !raw_obs.len().is_multiple_of(self.obs_dim) {
            return Err(PpoError::EnvShape(format!(
                "{} observation values is not a multiple of obs_dim {}",
                raw_obs.len(),
                self.obs_dim
            )));
        }
        let mut x = vec![0.0; raw_obs.len()];
        self.obs_norm.normalize(raw_obs, &mut x);
        Ok((x, raw_obs.len() / self.obs_dim))
    }

    fn check_env<E: VecEnv>(&self, env: &E) -> Result<(), PpoError> {
        if env.num_envs() != self.num_envs
            || env.obs_dim() != self.obs_dim
            || env.act_dim() != self.act_dim
        {
            return Err(PpoError::EnvShape(format!(
                "env has num_envs {} obs_dim {} act_dim {}, learner expects {} {} {}",
                env.num_envs(),
                env.obs_dim(),
                env.act_dim(),
                self.num_envs,
                self.obs_dim,
                self.act_dim
            )));
        }
        Ok(())
    }

    /// Takes the env's mirror if symmetry augmentation is on, checking its sizes.
    fn take_mirror<E: VecEnv>(&mut self, env: &E) -> Result<(), PpoError> {
        self.mirror = None;
        if !self.cfg.symmetry_augmentation {
            return Ok(());
        }
        let m = env.mirror().ok_or_else(|| {
            PpoError::Setup(
                "symmetry_augmentation is on but the environment has no mirror symmetry".into(),
            )
        })?;
        if m.obs.len() != self.obs_dim || m.act.len() != self.act_dim {
            return Err(PpoError::EnvShape(format!(
                "mirror maps {} observation and {} action values, expected {} and {}",
                m.obs.len(),
                m.act.len(),
                self.obs_dim,
                self.act_dim
            )));
        }
        self.mirror = Some(m);
        Ok(())
    }

    /// Read the env's observations, check them, and normalise into `self.norm_obs`
    /// (updating the statistics first when `update_stats`). With a mirror and
    /// `update_stats`, the mirrored observations also count in the statistics (so that the
    /// two halves of the augmented data are normalised alike) and are normalised into
    /// `self.norm_obs_mirror`.
    fn read_obs<E: VecEnv>(&mut self, env: &E, update_stats: bool) -> Result<(), PpoError> {
        let raw = env.observations();
        if raw.len() != self.num_envs * self.obs_dim {
            return Err(PpoError::EnvShape(format!(
                "observations() has {} values, expected {}",
                raw.len(),
                self.num_envs * self.obs_dim
            )));
        }
        if let Some(i) = raw.iter().position(|v| !v.is_finite()) {
            return Err(PpoError::NonFiniteObservation {
                iteration: self.iteration,
                env: i / self.obs_dim,
                feature: i % self.obs_dim,
            });
        }
        let mirror = self.mirror.as_ref().filter(|_| update_stats);
        if let Some(m) = mirror {
            self.mirror_raw.resize(raw.len(), 0.0);
            m.obs.apply(raw, &mut self.mirror_raw);
        }
        if update_stats {
            self.obs_norm.update(raw);
            if mirror.is_some() {
                self.obs_norm.update(&self.mirror_raw);
            }
        }
        self.norm_obs.resize(raw.len(), 0.0);
        self.obs_norm.normalize(raw, &mut self.norm_obs);
        if mirror.is_some() {
            self.norm_obs_mirror.resize(raw.len(), 0.0);
            self.obs_norm
                .normalize(&self.mirror_raw, &mut self.norm_obs_mirror);
        }
        Ok(())
    }

    /// Run `num_steps_per_env` policy steps on `env`, store the rollout and compute GAE.
    /// `on_step(env, out)` is called after every env step (read env-specific metrics there).
    pub fn collect<E: VecEnv>(
        &mut self,
        env: &mut E,
        mut on_step: impl FnMut(&E, &StepOut),
    ) -> Result<CollectStats, PpoError> {
        self.check_env(env)?;
        self.take_mirror(env)?;
        let t0 = Instant::now();
        let (n, od, ad, steps) = (
            self.num_envs,
            self.obs_dim,
            self.act_dim,
            self.cfg.num_steps_per_env,
        );
        let total = n * steps;
        let b = &mut self.buf;
        b.ready = false;
        b.obs.resize(total * od, 0.0);
        b.obs_mirror
            .resize(if self.mirror.is_some() { total * od } else { 0 }, 0.0);
        b.actions.resize(total * ad, 0.0);
        b.mu.resize(total * ad, 0.0);
        b.rewards.resize(total, 0.0);
        b.dones.resize(total, false);
        b.values.resize(total, 0.0);
        b.logp.resize(total, 0.0);
        b.old_std = self.log_std.iter().map(|l| l.exp()).collect();
        let par = self.par();
        let mut stats = CollectStats {
            steps: total,
            ..Default::default()
        };
        let (mut reward_sum, mut ep_ret_sum, mut ep_len_sum) = (0.0f64, 0.0f64, 0.0f64);
        for t in 0..steps {
            self.read_obs(env, true)?;
            let rows = t * n..(t + 1) * n;
            self.buf.obs[rows.start * od..rows.end * od].copy_from_slice(&self.norm_obs);
            if self.mirror.is_some() {
                self.buf.obs_mirror[rows.start * od..rows.end * od]
                    .copy_from_slice(&self.norm_obs_mirror);
            }
            // Per-step inference over a few hundred rows is too small to split one network
            // across threads (see `Parallel`, which would run it sequentially), so actor and
            // critic run side by side instead, each on one thread: the same arithmetic, so the
            // same bits, as running them in turn.
            let (actor, critic) = (&self.actor, &self.critic);
            let (ws_a, ws_c) = (&mut self.ws_actor, &mut self.ws_critic);
            let obs = &self.norm_obs;
            let (mu, v) = if par.threads > 1 && n < par.min_rows {
                rayon::join(
                    || actor.forward(obs, n, ws_a, Parallel::SEQUENTIAL),
                    || critic.forward(obs, n, ws_c, Parallel::SEQUENTIAL),
                )
            } else {
                (
                    actor.forward(obs, n, ws_a, par),
                    critic.forward(obs, n, ws_c, par),
                )
            };
            let b = &mut self.buf;
            b.mu[rows.start * ad..rows.end * ad].copy_from_slice(mu);
            b.values[rows.clone()].copy_from_slice(v);
            let acts = &mut b.actions[rows.start * ad..rows.end * ad];
            let rho = self.cfg.noise_correlation;
            if rho > 0.0 && self.noise.len() != n * ad {
                // Start the process in its stationary distribution.
                self.noise = (0..n * ad)
                    .map(|_| self.rng.sample::<f32, _>(StandardNormal))
                    .collect();
            }
            let fresh = (1.0 - rho * rho).sqrt();
            for (k, a) in acts.iter_mut().enumerate() {
                let xi: f32 = self.rng.sample(StandardNormal);
                let eps = if rho > 0.0 {
                    let e = &mut self.noise[k];
                    *e = rho * *e + fresh * xi;
                    *e
                } else {
                    xi
                };
                *a = mu[k] + b.old_std[k % ad] * eps;
            }
            gaussian_log_prob(acts, mu, &self.log_std, &mut b.logp[rows.clone()]);

            self.step_out.reset(n);
            env.step(
                &b.actions[rows.start * ad..rows.end * ad],
                &mut self.step_out,
            );
            let out = &self.step_out;
            if out.rewards.len() != n || out.dones.len() != n || out.timeouts.len() != n {
                return Err(PpoError::EnvShape(format!(
                    "step() filled rewards/dones/timeouts with {}/{}/{} values, expected {n}",
                    out.rewards.len(),
                    out.dones.len(),
                    out.timeouts.len()
                )));
            }
            for e in 0..n {
                let r = out.rewards[e];
                if !r.is_finite() {
                    return Err(PpoError::NonFiniteReward {
                        iteration: self.iteration,
                        env: e,
                    });
                }
                reward_sum += r as f64;
                self.ep_return[e] += r as f64;
                self.ep_length[e] += 1;
                let i = t * n + e;
                // Timeout bootstrap (rsl_rl): the value of the state we acted from stands in
                // for the value of the cut-off future. Failures get nothing.
                let boot = if out.timeouts[e] && out.dones[e] {
                    self.cfg.gamma * b.values[i]
                } else {
                    0.0
                };
                b.rewards[i] = r + boot;
                b.dones[i] = out.dones[e];
                if out.dones[e] {
                    stats.episodes += 1;
                    if !out.timeouts[e] {
                        stats.failures += 1;
                    }
                    ep_ret_sum += self.ep_return[e];
                    ep_len_sum += self.ep_length[e] as f64;
                    self.ep_return[e] = 0.0;
                    self.ep_length[e] = 0;
                }
            }
            on_step(env, out);
        }
        // Bootstrap values of the state after the last step (statistics not updated: this
        // observation is the first of the next rollout and is counted then).
        self.read_obs(env, false)?;
        let last = self
            .critic
            .forward(&self.norm_obs, n, &mut self.ws_critic, par)
            .to_vec();
        self.buf.last_values = last;
        self.compute_returns();
        stats.mean_reward = reward_sum / total as f64;
        stats.mean_episode_return = if stats.episodes > 0 {
            ep_ret_sum / stats.episodes as f64
        } else {
            f64::NAN
        };
        stats.mean_episode_length = if stats.episodes > 0 {
            ep_len_sum / stats.episodes as f64
        } else {
            f64::NAN
        };
        stats.seconds = t0.elapsed().as_secs_f64();
        Ok(stats)
    }

    /// GAE(gamma, lambda) backwards over the rollout; `done` cuts the recursion.
    fn compute_returns(&mut self) {
        let (n, steps) = (self.num_envs, self.cfg.num_steps_per_env);
        let (g, lam) = (self.cfg.gamma, self.cfg.lam);
        let b = &mut self.buf;
        b.returns.resize(n * steps, 0.0);
        b.advantages.resize(n * steps, 0.0);
        for e in 0..n {
            let mut adv = 0.0f32;
            for t in (0..steps).rev() {
                let i = t * n + e;
                let next_v = if t + 1 == steps {
                    b.last_values[e]
                } else {
                    b.values[i + n]
                };
                let not_done = if b.dones[i] { 0.0 } else { 1.0 };
                let delta = b.rewards[i] + not_done * g * next_v - b.values[i];
                adv = delta + not_done * g * lam * adv;
                b.returns[i] = adv + b.values[i];
                b.advantages[i] = adv;
            }
        }
        if self.cfg.advantage_normalization == AdvantageNormalization::Batch
            && b.advantages.len() > 1
        {
            let m = b.advantages.len() as f64;
            let mean = b.advantages.iter().map(|&a| a as f64).sum::<f64>() / m;
            let var = b
                .advantages
                .iter()
                .map(|&a| (a as f64 - mean).powi(2))
                .sum::<f64>()
                / (m - 1.0);
            let inv = 1.0 / (var.sqrt() + 1e-8);
            b.advantages
                .iter_mut()
                .for_each(|a| *a = ((*a as f64 - mean) * inv) as f32);
        }
        b.ready = true;
    }

    /// `num_learning_epochs` passes over the rollout in `num_mini_batches` shuffled minibatches
    /// (reshuffled every epoch), one Adam step each. Consumes the rollout.
    pub fn update(&mut self) -> Result<UpdateStats, PpoError> {
        if !self.buf.ready {
            return Err(PpoError::NoRollout);
        }
        let t0 = Instant::now();
        let total = self.num_envs * self.cfg.num_steps_per_env;
        let mb_size = total / self.cfg.num_mini_batches;
        let (od, ad) = (self.obs_dim, self.act_dim);
        let par = self.par();
        let mut perm: Vec<usize> = (0..total).collect();
        let mut st = UpdateStats {
            minibatch_size: mb_size * if self.mirror.is_some() { 2 } else { 1 },
            ..Default::default()
        };
        for _epoch in 0..self.cfg.num_learning_epochs {
            // Fisher-Yates with our own stream (stable across rand versions' shuffle impls).
            for i in (1..total).rev() {
                let j = self.rng.random_range(0..=i);
                perm.swap(i, j);
            }
            for k in 0..self.cfg.num_mini_batches {
                let idx = &perm[k * mb_size..(k + 1) * mb_size];
                gather(&self.buf, idx, od, ad, self.mirror.as_ref(), &mut self.mb);
                let parts = loss_and_grads(
                    &self.cfg,
                    &self.actor,
                    &self.critic,
                    &self.log_std,
                    &self.mb,
                    &mut self.loss_ws,
                    Some(&mut self.grads),
                    par,
                );
                if !parts.total.is_finite() {
                    return Err(PpoError::NonFinite {
                        iteration: self.iteration,
                        what: "loss",
                    });
                }
                // Adaptive LR from the KL of the current (pre-step) policy, as rsl_rl.
                if self.cfg.schedule == Schedule::Adaptive {
                    let kl = parts.kl as f32;
                    if kl > self.cfg.desired_kl * 2.0 {
                        self.lr = (self.lr / self.cfg.lr_factor).max(self.cfg.lr_min);
                    } else if kl < self.cfg.desired_kl / 2.0 && kl > 0.0 {
                        self.lr = (self.lr * self.cfg.lr_factor).min(self.cfg.lr_max);
                    }
                }
                let g = &mut self.grads;
                let norm = skate_nn::clip_global_norm(
                    &mut [&mut g.actor, &mut g.critic, &mut g.log_std],
                    self.cfg.max_grad_norm,
                );
                if !norm.is_finite() {
                    return Err(PpoError::NonFinite {
                        iteration: self.iteration,
                        what: "gradient",
                    });
                }
                self.adam_actor
                    .step(self.actor.params_mut(), &g.actor, self.lr);
                self.adam_critic
                    .step(self.critic.params_mut(), &g.critic, self.lr);
                self.adam_log_std
                    .step(&mut self.log_std, &g.log_std, self.lr);
                st.value_loss += parts.value;
                st.surrogate_loss += parts.surrogate;
                st.entropy += parts.entropy;
                st.kl += parts.kl;
                st.clip_fraction += parts.clip_fraction;
                st.grad_norm += norm;
                st.mean_lr += self.lr;
                st.minibatch_steps += 1;
            }
        }
        let k = st.minibatch_steps as f64;
        st.value_loss /= k;
        st.surrogate_loss /= k;
        st.entropy /= k;
        st.kl /= k;
        st.clip_fraction /= k;
        st.grad_norm /= k;
        st.lr = self.lr;
        st.mean_lr /= k as f32;
        st.action_std = self.log_std.iter().map(|l| l.exp()).sum::<f32>() / ad as f32;
        self.buf.ready = false;
        self.iteration += 1;
        st.seconds = t0.elapsed().as_secs_f64();
        Ok(st)
    }

    /// Convenience loop: `iterations` x (collect + update), calling `on_iter` after each.
    pub fn train<E: VecEnv>(
        &mut self,
        env: &mut E,
        iterations: usize,
        mut on_iter: impl FnMut(u64, &CollectStats, &UpdateStats),
    ) -> Result<(), PpoError> {
        for _ in 0..iterations {
            let c = self.collect(env, |_, _| {})?;
            let u = self.update()?;
            on_iter(self.iteration, &c, &u);
        }
        Ok(())
    }
}

/// Copy the rollout rows `idx` into the contiguous minibatch `mb`; with a mirror, their
/// mirror images follow as rows `m..2m` (same log-probability, value, return and advantage;
/// see [`symmetry`] for why), and only the first `m` rows count in the KL.
fn gather(
    b: &Rollout,
    idx: &[usize],
    od: usize,
    ad: usize,
    mirror: Option<&Mirror>,
    mb: &mut Minibatch,
) {
    let m = idx.len();
    let rows = if mirror.is_some() { 2 * m } else { m };
    mb.n = rows;
    mb.kl_rows = m;
    mb.obs.resize(rows * od, 0.0);
    mb.actions.resize(rows * ad, 0.0);
    mb.old_mu.resize(rows * ad, 0.0);
    mb.old_logp.resize(rows, 0.0);
    mb.old_values.resize(rows, 0.0);
    mb.returns.resize(rows, 0.0);
    mb.advantages.resize(rows, 0.0);
    mb.old_std.clone_from(&b.old_std);
    for (r, &i) in idx.iter().enumerate() {
        mb.obs[r * od..(r + 1) * od].copy_from_slice(&b.obs[i * od..(i + 1) * od]);
        mb.actions[r * ad..(r + 1) * ad].copy_from_slice(&b.actions[i * ad..(i + 1) * ad]);
        mb.old_mu[r * ad..(r + 1) * ad].copy_from_slice(&b.mu[i * ad..(i + 1) * ad]);
        mb.old_logp[r] = b.logp[i];
        mb.old_values[r] = b.values[i];
        mb.returns[r] = b.returns[i];
        mb.advantages[r] = b.advantages[i];
    }
    if let Some(mir) = mirror {
        for (r, &i) in idx.iter().enumerate() {
            let k = m + r;
            mb.obs[k * od..(k + 1) * od].copy_from_slice(&b.obs_mirror[i * od..(i + 1) * od]);
            mb.old_logp[k] = b.logp[i];
            mb.old_values[k] = b.values[i];
            mb.returns[k] = b.returns[i];
            mb.advantages[k] = b.advantages[i];
        }
        let (orig_a, mirr_a) = mb.actions.split_at_mut(m * ad);
        mir.act.apply(orig_a, mirr_a);
        let (orig_mu, mirr_mu) = mb.old_mu.split_at_mut(m * ad);
        mir.act.apply(orig_mu, mirr_mu);
    }
}
