//! Every PPO hyperparameter in one struct, defaults = the rsl_rl reference
//! (`shared/reference/go1.md`), validated before use.

use serde::{Deserialize, Serialize};
use skate_nn::Init;
use std::path::Path;

/// How the learning rate evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Keep `learning_rate`.
    Fixed,
    /// rsl_rl's rule, applied before every minibatch step from the KL between the rollout
    /// policy and the current one: KL > 2·desired_kl -> lr /= factor (floor lr_min);
    /// 0 < KL < desired_kl/2 -> lr *= factor (cap lr_max).
    Adaptive,
}

/// Where advantages are standardised (`(A - mean) / (std + 1e-8)`, unbiased std).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdvantageNormalization {
    /// Not at all.
    None,
    /// Once over the whole rollout after GAE (rsl_rl's default).
    Batch,
    /// Per minibatch (rsl_rl's `normalize_advantage_per_mini_batch = true`).
    PerMinibatch,
}

/// All PPO hyperparameters. Unknown fields are rejected; missing fields take the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Policy steps per env per iteration (rollout length).
    pub num_steps_per_env: usize,
    pub num_learning_epochs: usize,
    /// Minibatches per epoch; the rollout (num_envs · num_steps_per_env) must hold at least one
    /// sample per minibatch. Samples beyond a multiple of this count are dropped each epoch
    /// (a different random subset each epoch), as in rsl_rl.
    pub num_mini_batches: usize,
    /// PPO ratio clip, also used for the clipped value loss (as rsl_rl).
    pub clip_param: f32,
    pub use_clipped_value_loss: bool,
    pub value_loss_coef: f32,
    pub entropy_coef: f32,
    /// Initial (and, with `Schedule::Fixed`, constant) Adam learning rate.
    pub learning_rate: f32,
    pub schedule: Schedule,
    pub desired_kl: f32,
    pub lr_min: f32,
    pub lr_max: f32,
    pub lr_factor: f32,
    pub gamma: f32,
    /// GAE lambda.
    pub lam: f32,
    /// Global L2 gradient-norm clip over actor, critic and log-std together.
    pub max_grad_norm: f32,
    /// Initial action standard deviation (log-std is the learned parameter).
    pub init_noise_std: f32,
    /// Time correlation of the exploration noise: each env's noise is an AR(1) process
    /// `eps_t = rho eps_{t-1} + sqrt(1 - rho^2) xi_t` with unit marginal variance, so the
    /// policy's log-probabilities are unchanged. 0 is rsl_rl's white noise. Why: joint PD loops
    /// and limb inertia low-pass the actions, so white noise at 50 Hz mostly averages out
    /// before it moves the robot; correlated noise (Hollenstein et al. 2024, "Colored noise in
    /// PPO") explores motions that last long enough to matter.
    pub noise_correlation: f32,
    /// Mirror-symmetry data augmentation (rsl_rl's `symmetry_cfg.use_data_augmentation`; off
    /// there and here by default): every minibatch also trains on the mirror image of each
    /// sample, so it holds twice the rows ([`crate::symmetry`]). Needs an env that provides
    /// its mirror ([`crate::VecEnv::mirror`]).
    pub symmetry_augmentation: bool,
    pub actor_hidden_dims: Vec<usize>,
    pub critic_hidden_dims: Vec<usize>,
    /// Weight init; rsl_rl uses PyTorch's default `nn.Linear` init.
    pub init: Init,
    pub advantage_normalization: AdvantageNormalization,
    /// Running mean/variance observation normalisation (rsl_rl `EmpiricalNormalization`).
    pub obs_normalization: bool,
    /// Normalised observations are clipped to +-this.
    pub obs_norm_clip: f32,
    /// Added to the std in the normaliser's denominator (rsl_rl: 1e-2).
    pub obs_norm_eps: f32,
    pub adam_beta1: f32,
    pub adam_beta2: f32,
    pub adam_eps: f32,
    /// Threads for the network kernels (1 = sequential). Results are deterministic for a
    /// given value, but different values round differently.
    pub threads: usize,
    /// Minimum rows for a network pass to use `threads` (smaller passes stay sequential).
    pub parallel_min_rows: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            num_steps_per_env: 24,
            num_learning_epochs: 5,
            num_mini_batches: 4,
            clip_param: 0.2,
            use_clipped_value_loss: true,
            value_loss_coef: 1.0,
            entropy_coef: 0.01,
            learning_rate: 1e-3,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            lr_min: 1e-5,
            lr_max: 1e-2,
            lr_factor: 1.5,
            gamma: 0.99,
            lam: 0.95,
            max_grad_norm: 1.0,
            init_noise_std: 1.0,
            noise_correlation: 0.0,
            symmetry_augmentation: false,
            actor_hidden_dims: vec![512, 256, 128],
            critic_hidden_dims: vec![512, 256, 128],
            init: Init::TorchDefault,
            advantage_normalization: AdvantageNormalization::PerMinibatch,
            obs_normalization: true,
            obs_norm_clip: 10.0,
            obs_norm_eps: 1e-2,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            threads: 1,
            parallel_min_rows: 1024,
        }
    }
}

/// A config that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading config {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("parsing config TOML: {0}")]
    Toml(#[from] toml::de::Error),
    #[error("config field `{field}` = {value}: {reason}")]
    Invalid {
        field: &'static str,
        value: String,
        reason: &'static str,
    },
}

fn check(
    ok: bool,
    field: &'static str,
    value: impl std::fmt::Display,
    reason: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            field,
            value: value.to_string(),
            reason,
        })
    }
}

impl PpoConfig {
    /// Parse TOML (unknown fields and out-of-range values are errors).
    pub fn from_toml_str(s: &str) -> Result<Self, ConfigError> {
        let cfg: PpoConfig = toml::from_str(s)?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let s = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&s)
    }

    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("PpoConfig always serialises")
    }

    /// Reject NaN/infinite and out-of-range values with the offending field named.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |f: &'static str, v: f32| {
            check(v.is_finite() && v > 0.0, f, v, "must be finite and > 0")
        };
        let nonneg = |f: &'static str, v: f32| {
            check(v.is_finite() && v >= 0.0, f, v, "must be finite and >= 0")
        };
        let unit = |f: &'static str, v: f32| {
            check(
                v.is_finite() && (0.0..=1.0).contains(&v),
                f,
                v,
                "must be in [0, 1]",
            )
        };
        check(
            self.num_steps_per_env >= 1,
            "num_steps_per_env",
            self.num_steps_per_env,
            "must be >= 1",
        )?;
        check(
            self.num_learning_epochs >= 1,
            "num_learning_epochs",
            self.num_learning_epochs,
            "must be >= 1",
        )?;
        check(
            self.num_mini_batches >= 1,
            "num_mini_batches",
            self.num_mini_batches,
            "must be >= 1",
        )?;
        check(
            self.clip_param.is_finite() && self.clip_param > 0.0 && self.clip_param < 1.0,
            "clip_param",
            self.clip_param,
            "must be in (0, 1)",
        )?;
        nonneg("value_loss_coef", self.value_loss_coef)?;
        nonneg("entropy_coef", self.entropy_coef)?;
        pos("learning_rate", self.learning_rate)?;
        pos("desired_kl", self.desired_kl)?;
        pos("lr_min", self.lr_min)?;
        pos("lr_max", self.lr_max)?;
        check(
            self.lr_min <= self.lr_max,
            "lr_min",
            self.lr_min,
            "must be <= lr_max",
        )?;
        check(
            self.lr_factor.is_finite() && self.lr_factor >= 1.0,
            "lr_factor",
            self.lr_factor,
            "must be finite and >= 1",
        )?;
        unit("gamma", self.gamma)?;
        unit("lam", self.lam)?;
        pos("max_grad_norm", self.max_grad_norm)?;
        pos("init_noise_std", self.init_noise_std)?;
        check(
            self.noise_correlation.is_finite() && (0.0..1.0).contains(&self.noise_correlation),
            "noise_correlation",
            self.noise_correlation,
            "must be in [0, 1)",
        )?;
        check(
            !self.actor_hidden_dims.contains(&0),
            "actor_hidden_dims",
            format!("{:?}", self.actor_hidden_dims),
            "widths must be >= 1",
        )?;
        check(
            !self.critic_hidden_dims.contains(&0),
            "critic_hidden_dims",
            format!("{:?}", self.critic_hidden_dims),
            "widths must be >= 1",
        )?;
        if let Init::Orthogonal {
            hidden_gain,
            output_gain,
        } = self.init
        {
            pos("init.hidden_gain", hidden_gain)?;
            pos("init.output_gain", output_gain)?;
        }
        pos("obs_norm_clip", self.obs_norm_clip)?;
        pos("obs_norm_eps", self.obs_norm_eps)?;
        check(
            self.adam_beta1.is_finite() && (0.0..1.0).contains(&self.adam_beta1),
            "adam_beta1",
            self.adam_beta1,
            "must be in [0, 1)",
        )?;
        check(
            self.adam_beta2.is_finite() && (0.0..1.0).contains(&self.adam_beta2),
            "adam_beta2",
            self.adam_beta2,
            "must be in [0, 1)",
        )?;
        pos("adam_eps", self.adam_eps)?;
        check(self.threads >= 1, "threads", self.threads, "must be >= 1")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let c = PpoConfig::default();
        c.validate().unwrap();
        let s = c.to_toml_string();
        assert_eq!(PpoConfig::from_toml_str(&s).unwrap(), c);
        assert_eq!(PpoConfig::from_toml_str("").unwrap(), c);
    }

    #[test]
    fn partial_toml_overrides() {
        let c = PpoConfig::from_toml_str("num_mini_batches = 2\nactor_hidden_dims = [64, 64]\nschedule = \"fixed\"\n[init]\nkind = \"orthogonal\"\nhidden_gain = 1.41\noutput_gain = 0.01\n").unwrap();
        assert_eq!(c.num_mini_batches, 2);
        assert_eq!(c.actor_hidden_dims, vec![64, 64]);
        assert_eq!(c.schedule, Schedule::Fixed);
        assert_eq!(
            c.init,
            Init::Orthogonal {
                hidden_gain: 1.41,
                output_gain: 0.01
            }
        );
    }

    #[test]
    fn unknown_field_is_an_error() {
        let e = PpoConfig::from_toml_str("clip_parm = 0.2\n").unwrap_err();
        assert!(matches!(e, ConfigError::Toml(_)), "{e}");
        assert!(e.to_string().contains("clip_parm"), "{e}");
    }

    #[test]
    fn nan_and_out_of_range_are_errors() {
        for (src, field) in [
            ("clip_param = nan", "clip_param"),
            ("gamma = 1.5", "gamma"),
            ("learning_rate = -1.0", "learning_rate"),
            ("entropy_coef = inf", "entropy_coef"),
            ("num_mini_batches = 0", "num_mini_batches"),
            ("actor_hidden_dims = [64, 0]", "actor_hidden_dims"),
            ("lr_min = 0.1\nlr_max = 0.01", "lr_min"),
        ] {
            match PpoConfig::from_toml_str(src) {
                Err(ConfigError::Invalid { field: f, .. }) => assert_eq!(f, field, "{src}"),
                other => panic!("{src}: expected Invalid({field}), got {other:?}"),
            }
        }
    }
}
