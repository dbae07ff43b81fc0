//! Analyses of trained skating policies (the paper's Sec. V):
//!
//! - [`dircot`]: steady-state cost of transport when tracking a body-frame velocity in every
//!   direction (Fig. 6), as a polar plot and CSV;
//! - [`axes`]: per-axis controllability: how much of a command on v_x, v_y or the yaw rate
//!   the policy turns into motion on that axis (the P configuration's uncontrollable v_x);
//! - [`dirgroups`]: the directional CoT pooled over training seeds, with intervals, and two
//!   groups compared direction by direction;
//! - [`stop`]: the stopping test from 2 m/s (the hockey stop of World Frame Command);
//! - [`heading`]: the angle between the body x-axis and the velocity under world-frame
//!   commands (the self-aligning behaviour);
//! - [`replay`]: a self-contained offline HTML page to watch a scripted rollout;
//! - [`curves`] and [`checkpoints`]: a run over training, from its metrics (the stochastic
//!   policy) and from its checkpoints evaluated deterministically.
//!
//! Everything runs [`skate_trainer::eval::run_script`] (or, for World Frame policies asked to
//! hold a body-frame direction, the same rollout with the command re-rotated every step, see
//! [`rollout`]) and is deterministic for a given seed. [`trial_artifacts`] bundles a replay and
//! a directional-CoT figure for the worker after each training.

pub mod artifacts;
pub mod axes;
pub mod checkpoints;
pub mod curves;
pub mod dircot;
pub mod dirgroups;
pub mod error;
pub mod fidelity;
pub mod heading;
pub mod output;
pub mod plot;
pub mod policy;
pub mod replay;
pub mod rollout;
pub mod stats;
pub mod stop;

pub use artifacts::{Artifact, trial_artifacts};
pub use error::AnalysisError;
pub use policy::{LabeledPolicy, load_labeled, load_policy, load_script, split_label};
