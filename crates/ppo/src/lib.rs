//! PPO as rsl_rl does it (the trainer of legged_gym / IsaacLab), readable in one sitting.
//!
//! - Policy: Gaussian with state-independent learned log-std; separate ELU MLP actor (mean) and
//!   critic (value), both fed the normalised observation.
//! - Rollout: `num_steps_per_env` steps of every env; on a timeout the reward gets
//!   `+ gamma * V(s_t)` (rsl_rl's bootstrap approximation), on a failure nothing, and GAE treats
//!   every `done` as terminal, so falls are not bootstrapped.
//! - Update: `num_learning_epochs` x `num_mini_batches` Adam steps on the clipped surrogate +
//!   clipped value loss - entropy bonus ([`loss`]), global grad-norm clip, the learning rate
//!   adapted from the KL before every step (rsl_rl's rule).
//! - Symmetry (optional, `symmetry_augmentation`): each minibatch also trains on the mirror
//!   image of its samples ([`symmetry`]).
//! - Determinism: one seeded ChaCha stream drives action noise and minibatch shuffles; the
//!   network kernels are deterministic for a fixed thread count. Same seed, same env, same
//!   `threads` => the same run bit for bit, also across a checkpoint/resume ([`checkpoint`]).
//!
//! The caller owns the loop:
//! ```ignore
//! let mut ppo = Ppo::new(cfg, env.obs_dim(), env.act_dim(), env.num_envs(), seed)?;
//! for _ in 0..iterations {
//!     let c = ppo.collect(&mut env, |env, out| { /* env-specific metrics */ })?;
//!     let u = ppo.update()?;
//! }
//! ppo.save("run/final.safetensors")?;
//! ```

pub mod checkpoint;
pub mod config;
pub mod env;
pub mod error;
pub mod learner;
pub mod loss;
pub mod normalizer;
pub mod symmetry;

pub use checkpoint::CheckpointError;
pub use config::{AdvantageNormalization, ConfigError, PpoConfig, Schedule};
pub use env::{StepOut, VecEnv};
pub use error::PpoError;
pub use learner::{CollectStats, Ppo, UpdateStats};
pub use normalizer::ObsNormalizer;
pub use symmetry::{Mirror, SignedPermutation};
