//! Errors of the analyses: every bad input is one of these, never a panic.

use std::path::Path;

use skate_trainer::TrainError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum AnalysisError {
    #[error("policy file {path} does not exist")]
    MissingPolicy { path: String },
    #[error("policy file {path} is empty")]
    EmptyPolicy { path: String },
    #[error(
        "policy file {path} is not a readable skate-trainer policy (truncated or corrupt?): {cause}"
    )]
    BadPolicy { path: String, cause: TrainError },
    #[error("command script {path}: {cause}")]
    BadScript { path: String, cause: TrainError },
    #[error("invalid argument: {0}")]
    Invalid(String),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("{what}: {message}")]
    Io { what: String, message: String },
    #[error("rendering the PNG: {0}")]
    Render(String),
}

pub(crate) fn io(what: impl AsRef<Path>, e: impl std::fmt::Display) -> AnalysisError {
    AnalysisError::Io {
        what: what.as_ref().display().to_string(),
        message: e.to_string(),
    }
}
