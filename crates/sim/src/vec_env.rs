//! Many independent skating environments stepped in parallel with rayon.
//!
//! Each environment owns its rapier world and its random stream (stream = its index), so the
//! trajectory of environment i depends only on the seed, i and the actions it receives: the
//! same seed gives the same run bit for bit, whatever the number of threads.

use rayon::prelude::*;

use crate::design::Feet;
use crate::env::{ACT_DIM, EnvConfig, PushConfig, SkateEnv, StepInfo};
use crate::error::SimError;
use crate::robot::RobotDescription;

pub struct VecSkateEnv {
    envs: Vec<SkateEnv>,
    obs_dim: usize,
    obs: Vec<f32>,
    infos: Vec<StepInfo>,
}

impl VecSkateEnv {
    /// `num_envs` environments of one design.
    pub fn new(
        desc: &RobotDescription,
        cfg: &EnvConfig,
        feet: Feet,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self, SimError> {
        Self::with_designs(desc, cfg, &vec![feet; num_envs], seed)
    }

    /// One environment per entry of `feet`, each with its own design (training one policy on
    /// many designs; the observation should then show the design, `EnvConfig::design_obs`).
    pub fn with_designs(
        desc: &RobotDescription,
        cfg: &EnvConfig,
        feet: &[Feet],
        seed: u64,
    ) -> Result<Self, SimError> {
        let num_envs = feet.len();
        if num_envs == 0 {
            return Err(SimError::config("num_envs", "must be at least 1"));
        }
        cfg.validate()?;
        let envs = feet
            .par_iter()
            .enumerate()
            .map(|(i, &feet)| {
                let mut e = SkateEnv::new(desc, cfg, feet, seed, i as u64)?;
                if cfg.reset.random_initial_step {
                    e.randomize_episode_step();
                }
                Ok(e)
            })
            .collect::<Result<Vec<_>, SimError>>()?;
        let mut v = VecSkateEnv {
            obs: vec![0.0; num_envs * cfg.obs_dim()],
            obs_dim: cfg.obs_dim(),
            infos: vec![StepInfo::default(); num_envs],
            envs,
        };
        v.refresh_obs();
        Ok(v)
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Observation size per environment.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Observations, row-major `[num_envs * obs_dim]`.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// What each environment did in the last step.
    pub fn infos(&self) -> &[StepInfo] {
        &self.infos
    }

    pub fn envs(&self) -> &[SkateEnv] {
        &self.envs
    }

    pub fn envs_mut(&mut self) -> &mut [SkateEnv] {
        &mut self.envs
    }

    /// Scales every penalty in every environment (the trainer's penalty curriculum).
    pub fn set_penalty_factor(&mut self, f: f32) {
        for e in &mut self.envs {
            e.set_penalty_factor(f);
        }
    }

    /// Scales the trot schedule reward in every environment (the trainer's gait curriculum).
    pub fn set_gait_factor(&mut self, f: f32) {
        for e in &mut self.envs {
            e.set_gait_factor(f);
        }
    }

    /// Switches random pushes on or off in every environment (see [`SkateEnv::set_push`]).
    pub fn set_push(&mut self, push: Option<PushConfig>) -> Result<(), SimError> {
        for e in &mut self.envs {
            e.set_push(push)?;
        }
        Ok(())
    }

    /// Scales the tracking kernels' width in every environment (the trainer's tracking
    /// curriculum).
    pub fn set_tracking_sigma_factor(&mut self, f: f32) {
        for e in &mut self.envs {
            e.set_tracking_sigma_factor(f);
        }
    }

    /// Scales the command ranges of newly sampled commands (the trainer's command curriculum).
    pub fn set_command_level(&mut self, level: f32) {
        for e in &mut self.envs {
            e.set_command_level(level);
        }
    }

    /// Recomputes the observation buffer (after changing environments by hand).
    pub fn refresh_obs(&mut self) {
        self.envs
            .par_iter()
            .zip(self.obs.par_chunks_mut(self.obs_dim))
            .for_each(|(e, o)| e.observe(o));
    }

    /// Steps every environment with its row of `actions` (`[num_envs * ACT_DIM]`), resetting
    /// those whose episode ended.
    pub fn step(&mut self, actions: &[f32]) -> Result<&[StepInfo], SimError> {
        let expected = self.envs.len() * ACT_DIM;
        if actions.len() != expected {
            return Err(SimError::ActionShape {
                got: actions.len(),
                expected,
            });
        }
        self.envs
            .par_iter_mut()
            .zip(actions.par_chunks(ACT_DIM))
            .zip(self.obs.par_chunks_mut(self.obs_dim))
            .zip(self.infos.par_iter_mut())
            .for_each(|(((e, a), o), info)| {
                *info = e.step(a);
                e.observe(o);
            });
        Ok(&self.infos)
    }
}
