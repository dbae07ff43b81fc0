#![doc = include_str!("../README.md")]

pub mod acquisition;
pub mod error;
pub mod gp;
pub mod lbfgs;
pub mod optimize;
pub mod optimizer;
pub mod slice;
pub mod sobol;
pub mod space;
pub mod special;
pub mod testfns;
pub mod warp;

pub use acquisition::{Acquisition, AcquisitionChoice, AcquisitionSchedule, Ensemble};
pub use error::{BoError, Result};
pub use gp::{FitSpace, Gp, GpConfig, GpHyper, Kernel, LogNormalPrior, Posterior};
pub use optimize::{AcqOptConfig, StartSelection};
pub use optimizer::{
    BestObserved, FailurePolicy, Outcome, PredictedBest, Proposal, ProposalKind, Recommendation,
    Study, StudyConfig, Suggestion, Trial, TrialId, TrialStatus,
};
pub use warp::{OutputWarp, YeoJohnson};

#[cfg(test)]
mod study_tests;
