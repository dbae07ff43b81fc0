//! Typed errors. Every failure on external input is one of these, never a panic or a NaN.

use thiserror::Error;

/// Everything that can go wrong when a caller hands the optimizer data or asks it for designs.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BoError {
    /// An objective value (or its noise variance) was NaN or infinite. Such a value would poison
    /// the GP (every posterior quantity becomes NaN), so it is rejected at the door; report a
    /// crashed training as [`crate::Outcome::Failed`] instead.
    #[error("objective value {value} of {what} is not finite")]
    NonFiniteObjective { what: String, value: f64 },
    /// A finite objective value (or noise standard deviation) beyond
    /// [`crate::optimizer::MAX_ABS_OBJECTIVE`]. Standardizing such a value with ordinary ones
    /// loses every ordinary value to round-off (and squares of it overflow), so it is refused
    /// like a non-finite one; a training that diverged should be reported as failed.
    #[error("{what} {value:e} is out of range: |value| must be <= {limit:e}")]
    ObjectiveOutOfRange {
        what: String,
        value: f64,
        limit: f64,
    },
    /// A reported standard error of an objective value was negative, not finite, or beyond
    /// [`crate::optimizer::MAX_ABS_OBJECTIVE`].
    #[error("standard error {value:e} must be finite, >= 0 and <= {limit:e}")]
    InvalidStandardError { value: f64, limit: f64 },
    /// A noise variance was negative (or not finite).
    #[error("noise variance {value} is invalid (must be finite and >= 0)")]
    InvalidNoise { value: f64 },
    /// A design lies outside the study's box (or has a non-finite coordinate).
    #[error("design coordinate {index} = {value} is outside [{lower}, {upper}]")]
    DesignOutOfBounds {
        index: usize,
        value: f64,
        lower: f64,
        upper: f64,
    },
    /// A design, bound list or matrix has the wrong number of coordinates.
    #[error("dimension mismatch: expected {expected}, got {got}")]
    DimensionMismatch { expected: usize, got: usize },
    /// The search space or a configuration value is unusable.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The kernel matrix stayed indefinite even after adding the largest allowed jitter.
    #[error("kernel matrix of size {n} is not positive definite even with jitter {jitter:e}")]
    NotPositiveDefinite { n: usize, jitter: f64 },
    /// A GP was asked for a posterior without any data.
    #[error("the GP has no observations")]
    NoObservations,
    /// `tell` named a trial the study does not know.
    #[error("unknown trial id {0}")]
    UnknownTrial(u64),
    /// `tell` on a trial that is not running (already completed, or never handed out).
    #[error("trial {id} is not pending (state: {state})")]
    TrialNotPending { id: u64, state: String },
}

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, BoError>;
