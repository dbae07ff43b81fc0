//! The environment interface PPO drives: a batch of environments stepped together.

use crate::symmetry::Mirror;

/// A batch of `num_envs` environments with auto-reset.
pub trait VecEnv {
    fn num_envs(&self) -> usize;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Current observations, row-major `[num_envs * obs_dim]` (after auto-resets).
    fn observations(&self) -> &[f32];
    /// Apply actions `[num_envs * act_dim]`, advance every env one policy step, auto-reset the
    /// envs whose episode ended. Fills `out.rewards`, `out.dones` (episode ended for any
    /// reason), `out.timeouts` (ended by time limit, not failure), each of length `num_envs`.
    ///
    /// The vectors arrive already sized `num_envs` and reset to `0.0` / `false`. Actions are
    /// the raw Gaussian samples (not clipped, as in rsl_rl): clip or scale them in the env.
    fn step(&mut self, actions: &[f32], out: &mut StepOut);
    /// The env's mirror symmetry, if it has one (used by `symmetry_augmentation`). An env
    /// should return it only when mirrored samples are samples of the same task: the robot,
    /// its design and the rewards are left-right symmetric.
    fn mirror(&self) -> Option<Mirror> {
        None
    }
}

/// Per-env results of one [`VecEnv::step`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOut {
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    pub timeouts: Vec<bool>,
}

impl StepOut {
    pub fn new(num_envs: usize) -> Self {
        let mut s = StepOut::default();
        s.reset(num_envs);
        s
    }

    /// Size every vector to `num_envs` and clear it.
    pub fn reset(&mut self, num_envs: usize) {
        self.rewards.clear();
        self.rewards.resize(num_envs, 0.0);
        self.dones.clear();
        self.dones.resize(num_envs, false);
        self.timeouts.clear();
        self.timeouts.resize(num_envs, false);
    }
}
