//! The worker: leases trials from a coordinator, trains them (or evaluates an analytic
//! objective), heartbeats, uploads the policy and metrics, posts J. The `worker` binary runs
//! one [`Worker`]; `skate-local` (its own crate) runs a coordinator and several workers in one
//! process. The worker speaks to the coordinator only over HTTP, through skate-api.

mod backoff;
mod objective;
pub mod run;

pub use run::{Worker, WorkerConfig, WorkerError};
