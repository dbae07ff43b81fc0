#![doc = include_str!("../README.md")]

pub mod artifacts;
pub mod auth;
pub mod bo;
pub mod cli;
pub mod conn;
pub mod dashboard;
pub mod db;
pub mod error;
pub mod http;
pub mod metrics;
pub mod openapi;
pub mod read;
pub mod server;
pub mod writer;

// The API as clients see it lives in skate-api; the coordinator serves it under the same paths.
pub use error::ApiError;
pub use skate_api::{Client, ClientError, StudyConfig, client, config, wire as api};
