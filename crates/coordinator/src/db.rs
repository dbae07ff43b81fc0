//! Opening the database: one writer connection (the single write path, see [`crate::writer`])
//! and a pool of read-only connections for queries. WAL lets readers run beside the writer, and
//! the busy timeout makes a reader wait instead of failing with "database is locked" while a
//! checkpoint runs (the failure mode of optuna #820).

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{ConnectOptions, SqliteConnection, SqlitePool};

use crate::error::StartError;

/// Migrations of the top-level `migrations/` folder, embedded at compile time.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");

/// How hard a commit is pushed to disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Durability {
    /// WAL + synchronous=NORMAL: a committed transaction survives a crash of the process (the
    /// WAL is in the OS page cache) but not necessarily a power loss. The default.
    Normal,
    /// synchronous=FULL: every commit is fsynced; survives power loss, slower.
    Full,
}

fn options(path: &Path, durability: Durability) -> Result<SqliteConnectOptions, StartError> {
    let url = format!("sqlite://{}", path.display());
    let opts = SqliteConnectOptions::from_str(&url)
        .map_err(|e| StartError::Open { path: path.display().to_string(), source: e })?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .busy_timeout(Duration::from_secs(10))
        .synchronous(match durability {
            Durability::Normal => SqliteSynchronous::Normal,
            Durability::Full => SqliteSynchronous::Full,
        })
        .foreign_keys(true)
        .pragma("temp_store", "memory")
        .disable_statement_logging();
    Ok(opts)
}

/// Open (creating if needed) and migrate the database; returns the writer connection and the
/// read pool.
pub async fn open(path: &Path, durability: Durability) -> Result<(SqliteConnection, SqlitePool), StartError> {
    let opts = options(path, durability)?;
    let mut writer = opts
        .clone()
        .connect()
        .await
        .map_err(|e| StartError::Open { path: path.display().to_string(), source: e })?;
    MIGRATOR.run(&mut writer).await?;
    let read = SqlitePoolOptions::new()
        .max_connections(4)
        .min_connections(1)
        .connect_with(opts.read_only(true))
        .await
        .map_err(|e| StartError::Open { path: path.display().to_string(), source: e })?;
    Ok((writer, read))
}

/// Milliseconds since the Unix epoch: lease expiries are wall-clock times so they survive a
/// restart of the coordinator.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}
