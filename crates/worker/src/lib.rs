//! The worker: leases trials from a coordinator, trains them (or evaluates an analytic
//! objective), heartbeats, uploads the policy and metrics, posts J. The `worker` binary runs
//! one [`Worker`]; `skate-local` runs a coordinator and several workers in one process.

mod backoff;
pub mod local;
mod objective;
pub mod run;

pub use run::{Worker, WorkerConfig, WorkerError};
