//! Errors of training and evaluation.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum TrainError {
    #[error("invalid training config: {0}")]
    Config(String),
    #[error(transparent)]
    Sim(#[from] skate_sim::SimError),
    #[error(transparent)]
    Ppo(#[from] skate_ppo::PpoError),
    #[error(transparent)]
    PpoConfig(#[from] skate_ppo::ConfigError),
    #[error(transparent)]
    Checkpoint(#[from] skate_ppo::CheckpointError),
    #[error("{0}")]
    Io(String),
    #[error("the checkpoint carries no training config (not written by skate-trainer?)")]
    NoTrainConfig,
    #[error("training aborted at iteration {0}")]
    Aborted(usize),
    #[error("cannot resume: {0}")]
    Resume(String),
}

pub(crate) fn io(what: impl std::fmt::Display, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io(format!("{what}: {e}"))
}
