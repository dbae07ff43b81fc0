//! Errors from collecting and updating.

use crate::config::ConfigError;

/// Errors from training.
#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("invalid setup: {0}")]
    Setup(String),
    #[error("environment mismatch: {0}")]
    EnvShape(String),
    #[error(
        "non-finite observation from the environment (env {env}, feature {feature}) at iteration {iteration}"
    )]
    NonFiniteObservation {
        iteration: u64,
        env: usize,
        feature: usize,
    },
    #[error("non-finite reward from the environment (env {env}) at iteration {iteration}")]
    NonFiniteReward { iteration: u64, env: usize },
    #[error(
        "non-finite {what} in the update of iteration {iteration}; parameters may be partially updated"
    )]
    NonFinite { iteration: u64, what: &'static str },
    #[error("update() called without a collected rollout")]
    NoRollout,
}
