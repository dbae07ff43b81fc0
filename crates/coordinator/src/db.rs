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
        .map_err(|e| StartError::Open {
            path: path.display().to_string(),
            source: e,
        })?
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
pub async fn open(
    path: &Path,
    durability: Durability,
) -> Result<(SqliteConnection, SqlitePool), StartError> {
    let opts = options(path, durability)?;
    // The writer never checkpoints: an automatic checkpoint runs inside the COMMIT that crosses
    // 1000 WAL pages and fsyncs the database file there, stalling every queued request for
    // 5-20 ms (the p99 of svc-bench). A separate connection checkpoints in the background
    // instead (see [`spawn_checkpointer`]); commits stay exactly as durable as before (a
    // committed transaction is in the WAL, with synchronous=FULL fsynced at COMMIT).
    let mut writer = opts
        .clone()
        .pragma("wal_autocheckpoint", "0")
        .connect()
        .await
        .map_err(|e| StartError::Open {
            path: path.display().to_string(),
            source: e,
        })?;
    MIGRATOR.run(&mut writer).await?;
    let read = SqlitePoolOptions::new()
        .max_connections(4)
        .min_connections(1)
        .connect_with(opts.clone().read_only(true))
        .await
        .map_err(|e| StartError::Open {
            path: path.display().to_string(),
            source: e,
        })?;
    spawn_checkpointer(opts.clone(), path)?;
    Ok((writer, read))
}

/// WAL size (pages) above which the background checkpointer also tries to reset the WAL file.
const WAL_RESTART_PAGES: i64 = 16_384;

/// Checkpoint the WAL from its own connection every 200 ms, beside the writer (a PASSIVE
/// checkpoint never blocks the writer or readers; it copies what it can). When the WAL has
/// grown large it asks for a RESTART checkpoint, which waits (busy timeout) for readers to
/// move on so the WAL is reused from its start instead of growing without bound.
fn spawn_checkpointer(opts: SqliteConnectOptions, path: &Path) -> Result<(), StartError> {
    let path = path.display().to_string();
    tokio::spawn(async move {
        let mut conn = match opts
            .busy_timeout(Duration::from_millis(200))
            .connect()
            .await
        {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(db = %path, error = %e, "cannot open the checkpoint connection; the WAL will not be checkpointed");
                return;
            }
        };
        let mut iv = tokio::time::interval(Duration::from_millis(200));
        iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            iv.tick().await;
            let r: Result<(i64, i64, i64), sqlx::Error> =
                sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
                    .fetch_one(&mut conn)
                    .await;
            match r {
                Ok((_, log, _)) if log > WAL_RESTART_PAGES => {
                    if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(RESTART)")
                        .execute(&mut conn)
                        .await
                    {
                        tracing::debug!(error = %e, "restart checkpoint did not complete");
                    }
                }
                Ok(_) => {}
                Err(e) => tracing::warn!(error = %e, "background checkpoint failed"),
            }
        }
    });
    Ok(())
}

/// Milliseconds since the Unix epoch: lease expiries are wall-clock times so they survive a
/// restart of the coordinator.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}
