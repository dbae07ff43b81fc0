//! The inner loop of the co-design (paper Sec. IV-A): train a velocity-tracking skating policy
//! for one design with PPO on the simulator, and measure the design objective J, the
//! Monte-Carlo cost of transport over the last window of training rollouts (eq. 6-7).
//!
//! `config` (what to train) -> `train` (PPO on `skate_sim::VecSkateEnv`, metrics, checkpoints)
//! -> `objective` (J with its standard error) -> `eval` (deterministic rollouts of a policy);
//! `run_dir` is the layout of the folder a training writes.

pub mod average;
pub mod config;
pub mod error;
pub mod eval;
pub mod host;
pub mod objective;
pub mod run_dir;
pub mod train;

pub use average::{AverageReport, average_checkpoints, average_policy};
pub use config::{
    Averaging, Budget, CommandCurriculum, Curriculum, DesignRange, DesignSpec, Fade,
    ObjectiveConfig, Pushes, Selection, TrainConfig, TrainRecipe, WarmStart,
};
pub use error::TrainError;
pub use eval::{
    ActionChoice, CommandScript, ErrorBin, EvalReport, Policy, Segment, TraceStep, evaluate_random,
    evaluate_random_with, run_script,
};
pub use host::{CpuLoad, CpuTimes, Host};
pub use objective::{Objective, ObjectiveWindow};
pub use run_dir::{CONFIG_KEY, checkpoints_between, newest_checkpoint};
pub use train::{
    Candidate, IterationMetrics, SelectionReport, TrainSummary, resume, select_checkpoint, train,
};
