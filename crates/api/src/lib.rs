//! The coordinator's API as its clients see it, without the server: what the worker, the CLI,
//! the local runner and the tests share with the coordinator.
//!
//! - [`wire`]: the request and response bodies of every endpoint;
//! - [`config`]: study configs, their validation (the server runs the same checks, so a client
//!   can refuse a bad study before sending it) and the per-trial training config of RL studies;
//! - [`client`]: a typed HTTP client;
//! - [`sha`]: the content addresses of artifacts;
//! - [`shutdown_signal`]: what the service's long-running processes stop on.
//!
//! A worker depends on this crate, not on the coordinator, so it builds without the server's
//! HTTP framework and database driver.

pub mod client;
pub mod config;
pub mod error;
pub mod sha;
pub mod wire;

pub use client::{Client, ClientError};
pub use config::StudyConfig;
pub use error::ConfigError;

/// Resolves on Ctrl-C or SIGTERM: the coordinator, the worker and the local runner finish what
/// they are doing (a worker hands its lease back) instead of dying mid-write.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    tracing::info!("shutdown signal received");
}
