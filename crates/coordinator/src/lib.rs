#![doc = include_str!("../README.md")]

pub mod api;
pub mod artifacts;
pub mod auth;
pub mod bo;
pub mod cli;
pub mod client;
pub mod config;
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

pub use client::{Client, ClientError};
pub use config::StudyConfig;
pub use error::ApiError;
