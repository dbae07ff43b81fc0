//! Errors of the simulator crate: every bad configuration is one of these, never a panic.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum SimError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot parse {what}: {message}")]
    Parse { what: String, message: String },
    #[error("invalid robot description: {field} {why}")]
    InvalidRobot { field: String, why: String },
    #[error("unknown leg {0:?}: legs are FR, FL, RR, RL")]
    UnknownLeg(String),
    #[error("invalid design: {0}")]
    InvalidDesign(String),
    #[error("invalid simulator configuration: {field} {why}")]
    InvalidConfig { field: String, why: String },
    #[error("invalid snapshot: {0}")]
    Snapshot(String),
    #[error("action buffer has {got} values, expected {expected}")]
    ActionShape { got: usize, expected: usize },
}

impl SimError {
    pub(crate) fn config(field: impl Into<String>, why: impl Into<String>) -> Self {
        SimError::InvalidConfig {
            field: field.into(),
            why: why.into(),
        }
    }
}
