//! The single write path.
//!
//! One task owns the only writable connection and the live optimizer state of every study;
//! HTTP handlers send it [`Cmd`]s and wait for the answer. Commands that arrive together are
//! run in one transaction (group commit) and answered only after `COMMIT`, so an answer a
//! worker sees is always durable, SQLite never sees two writers (no "database is locked",
//! optuna #820), and the in-memory optimizer state changes in the same order as the rows.
//!
//! Handlers check everything before their first write; a database error aborts the whole batch
//! (rolled back, every caller told to retry) and the in-memory state is rebuilt from the
//! database, so memory and disk cannot diverge.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use skate_bo::{Outcome, Proposal, Study};
use sqlx::SqliteConnection;
use tokio::sync::{mpsc, oneshot};

use crate::api::*;
use crate::bo;
use crate::config::{StudyConfig, ValidStudy};
use crate::db::now_ms;
use crate::error::{ApiError, StartError};
use crate::metrics::Metrics;

mod bulk;
mod confirm;
mod leases;
mod proposals;
mod results;
mod studies;

pub type Reply<T> = oneshot::Sender<Result<T, ApiError>>;

/// What a study action does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StudyAction {
    Pause,
    Resume,
    Cancel,
}

/// A request to the writer.
pub enum Cmd {
    CreateStudy {
        study: Box<ValidStudy>,
        reply: Reply<i64>,
    },
    StudyAction {
        study_id: i64,
        action: StudyAction,
        reply: Reply<StudyState>,
    },
    Enqueue {
        study_id: i64,
        req: EnqueueRequest,
        reply: Reply<EnqueueResponse>,
    },
    Confirm {
        study_id: i64,
        req: ConfirmRequest,
        reply: Reply<Confirmation>,
    },
    Lease {
        req: LeaseRequest,
        reply: Reply<LeaseResponse>,
    },
    Heartbeat {
        lease_id: i64,
        req: HeartbeatRequest,
        reply: Reply<HeartbeatResponse>,
    },
    Result {
        lease_id: i64,
        req: ResultRequest,
        reply: Reply<ResultResponse>,
    },
    Failure {
        lease_id: i64,
        req: FailureRequest,
        reply: Reply<TrialStateResponse>,
    },
    Release {
        lease_id: i64,
        req: ReleaseRequest,
        reply: Reply<TrialStateResponse>,
    },
    Artifact {
        sha256: String,
        size: u64,
        reply: Reply<()>,
    },
    /// Periodic: expire leases, start background proposals.
    Tick,
    /// A background proposal finished.
    ProposalDone {
        study_id: i64,
        base_len: usize,
        result: Result<(Box<Study>, Proposal), String>,
        secs: f64,
    },
}

/// Failure inside a handler: either an answer for the caller, or a database error that aborts
/// the batch.
enum HErr {
    Api(ApiError),
    Db(sqlx::Error),
}

impl From<ApiError> for HErr {
    fn from(e: ApiError) -> Self {
        HErr::Api(e)
    }
}
impl From<sqlx::Error> for HErr {
    fn from(e: sqlx::Error) -> Self {
        HErr::Db(e)
    }
}
impl From<skate_api::ConfigError> for HErr {
    fn from(e: skate_api::ConfigError) -> Self {
        HErr::Api(e.into())
    }
}

type HResult<T> = Result<T, HErr>;

/// A background proposal in flight: the tells that happened since its snapshot are replayed on
/// the returned state, and an enqueue meanwhile (which takes the trial number the proposal
/// would get) discards it.
struct InFlight {
    tells: Vec<(u64, Outcome)>,
    conflict: bool,
}

/// Live state of one study.
struct StudyRt {
    state: StudyState,
    config: StudyConfig,
    bounds: Vec<(f64, f64)>,
    bo: Study,
    counts: TrialCounts,
    in_flight: Option<InFlight>,
    /// Duration of the last proposal, the basis of the retry hint.
    last_proposal_secs: f64,
    /// Why the optimizer stopped proposing, if it did.
    stalled: Option<String>,
    /// The confirmation phase, once started.
    confirmation: Option<Confirmation>,
}

impl StudyRt {
    fn n_trials(&self) -> u64 {
        self.bo.trials().len() as u64
    }
    fn n_observed(&self) -> u64 {
        self.counts.succeeded + self.counts.failed + self.counts.infeasible
    }
    fn kind(&self) -> ObjectiveKind {
        self.config.objective.kind()
    }
    fn tell(&mut self, number: i64, outcome: Outcome) {
        if let Some(f) = &mut self.in_flight {
            f.tells.push((number as u64, outcome.clone()));
        }
        if let Err(e) = self.bo.tell(number as u64, outcome) {
            // The row was written: the optimizer mirror disagrees with the database, which is a
            // bug. Logged loudly; the next restart rebuilds the mirror from the rows.
            tracing::error!(number, error = %e, "optimizer rejected a tell that the database accepted");
        }
    }
}

pub struct Writer {
    conn: SqliteConnection,
    rx: mpsc::Receiver<Cmd>,
    tx: mpsc::Sender<Cmd>,
    studies: BTreeMap<i64, StudyRt>,
    next_lease_id: i64,
    metrics: Arc<Metrics>,
    /// Set when a statement failed: the batch is rolled back.
    poisoned: bool,
    /// Where the artifact files are (`<db>.artifacts/`), for releasing superseded checkpoints.
    artifact_root: Option<std::path::PathBuf>,
    /// Artifacts whose rows this batch deleted: their files go once it commits.
    released: Vec<String>,
}

/// Handle to the writer task.
#[derive(Clone)]
pub struct WriterHandle {
    tx: mpsc::Sender<Cmd>,
}

impl WriterHandle {
    /// Send a command built around a reply channel and wait for the answer.
    pub async fn call<T>(&self, make: impl FnOnce(Reply<T>) -> Cmd) -> Result<T, ApiError> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(make(reply))
            .await
            .map_err(|_| ApiError::unavailable("the writer has stopped"))?;
        match tokio::time::timeout(Duration::from_secs(60), rx).await {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(ApiError::unavailable(
                "the writer dropped the request; retry",
            )),
            Err(_) => Err(ApiError::unavailable(
                "the writer did not answer within 60 s; retry",
            )),
        }
    }
}

/// Record that the coordinator is alive at `now` (one row; see migration 0005).
async fn stamp_clock(conn: &mut SqliteConnection, now: i64) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO coordinator_clock (id, alive_ms) VALUES (1, ?1)
         ON CONFLICT (id) DO UPDATE SET alive_ms = excluded.alive_ms",
    )
    .bind(now)
    .execute(conn)
    .await?;
    Ok(())
}

/// At start: extend every running lease by the time the coordinator was down, measured from
/// the last stamp of [`stamp_clock`] to `now`, and stamp the clock, in one transaction.
///
/// Why: a worker cannot heartbeat a coordinator that is down, so its lease must not run out
/// during the outage (optuna #4234 is the failure mode of not doing so), but a fresh full lease
/// at every start would let a coordinator that restarts more often than `lease_seconds` keep a
/// dead worker's lease alive forever. Giving back exactly the downtime keeps the invariant: a
/// lease expires within one lease length of its last heartbeat, counted in coordinator up-time.
/// A database written before the clock existed has no stamp: its leases get one lease length
/// of grace, once.
async fn extend_leases_by_downtime(
    conn: &mut SqliteConnection,
    now: i64,
) -> Result<(), sqlx::Error> {
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let r = async {
        let alive: Option<(i64,)> =
            sqlx::query_as("SELECT alive_ms FROM coordinator_clock WHERE id = 1")
                .fetch_optional(&mut *conn)
                .await?;
        match alive {
            Some((alive_ms,)) => {
                let down = (now - alive_ms).max(0);
                let n = sqlx::query(
                    "UPDATE trials SET lease_expires_ms = lease_expires_ms + ?1
                     WHERE state = 'running' AND lease_expires_ms IS NOT NULL",
                )
                .bind(down)
                .execute(&mut *conn)
                .await?
                .rows_affected();
                tracing::info!(downtime_ms = down, leases = n, "running leases extended by the downtime");
            }
            None => {
                sqlx::query(
                    "UPDATE trials SET lease_expires_ms = MAX(COALESCE(lease_expires_ms, 0), ?1 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id)) WHERE state = 'running'",
                )
                .bind(now)
                .execute(&mut *conn)
                .await?;
            }
        }
        stamp_clock(&mut *conn, now).await
    }
    .await;
    match r {
        Ok(()) => {
            sqlx::query("COMMIT").execute(&mut *conn).await?;
            Ok(())
        }
        Err(e) => {
            let _ = sqlx::query("ROLLBACK").execute(&mut *conn).await;
            Err(e)
        }
    }
}

/// Largest number of commands in one transaction.
const MAX_BATCH: usize = 512;

fn json_string(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".into())
}

impl Writer {
    /// Load the state, give running leases back the time the coordinator was down (see
    /// [`extend_leases_by_downtime`]) and start the task.
    pub async fn start(
        mut conn: SqliteConnection,
        metrics: Arc<Metrics>,
        artifact_root: Option<std::path::PathBuf>,
    ) -> Result<WriterHandle, StartError> {
        extend_leases_by_downtime(&mut conn, now_ms()).await?;
        let (tx, rx) = mpsc::channel(8192);
        let mut w = Writer {
            conn,
            rx,
            tx: tx.clone(),
            studies: BTreeMap::new(),
            next_lease_id: 1,
            metrics,
            poisoned: false,
            artifact_root,
            released: Vec::new(),
        };
        w.reload().await?;
        let tick_tx = tx.clone();
        tokio::spawn(async move {
            let mut iv = tokio::time::interval(Duration::from_millis(200));
            iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                iv.tick().await;
                // A full queue already wakes the writer; never pile up ticks.
                if let Err(mpsc::error::TrySendError::Closed(_)) = tick_tx.try_send(Cmd::Tick) {
                    break;
                }
            }
        });
        tokio::spawn(w.run());
        Ok(WriterHandle { tx })
    }

    /// Rebuild all in-memory state from the database.
    async fn reload(&mut self) -> Result<(), StartError> {
        self.studies.clear();
        let (max_lease,): (Option<i64>,) = sqlx::query_as("SELECT MAX(id) FROM leases")
            .fetch_one(&mut self.conn)
            .await?;
        self.next_lease_id = max_lease.unwrap_or(0) + 1;
        let rows: Vec<(i64, String, String, Option<String>)> = sqlx::query_as(
            "SELECT id, state, config_json, confirmation_json FROM studies ORDER BY id",
        )
        .fetch_all(&mut self.conn)
        .await?;
        for (id, state, config_json, confirmation_json) in rows {
            let confirmation: Option<Confirmation> =
                match confirmation_json {
                    Some(c) => Some(serde_json::from_str(&c).map_err(|e| {
                        StartError::Corrupt(format!("study {id} confirmation: {e}"))
                    })?),
                    None => None,
                };
            let state = StudyState::parse(&state)
                .ok_or_else(|| StartError::Corrupt(format!("study {id} has state {state}")))?;
            let config: StudyConfig = serde_json::from_str(&config_json)
                .map_err(|e| StartError::Corrupt(format!("study {id} config: {e}")))?;
            let bounds = config
                .clone()
                .validate()
                .map_err(|e| StartError::Corrupt(format!("study {id} config: {}", e.message)))?
                .bounds;
            let bo = bo::load(&mut self.conn, id).await?;
            let mut counts = TrialCounts::default();
            let cs: Vec<(String, i64)> = sqlx::query_as(
                "SELECT state, COUNT(*) FROM trials WHERE study_id = ? GROUP BY state",
            )
            .bind(id)
            .fetch_all(&mut self.conn)
            .await?;
            for (s, n) in cs {
                let st = TrialState::parse(&s)
                    .ok_or_else(|| StartError::Corrupt(format!("trial state {s}")))?;
                counts.add(st, n as u64);
            }
            self.studies.insert(
                id,
                StudyRt {
                    state,
                    config,
                    bounds,
                    bo,
                    counts,
                    in_flight: None,
                    last_proposal_secs: 0.01,
                    stalled: None,
                    confirmation,
                },
            );
        }
        tracing::info!(
            studies = self.studies.len(),
            next_lease_id = self.next_lease_id,
            "writer state loaded"
        );
        Ok(())
    }

    async fn run(mut self) {
        while let Some(first) = self.rx.recv().await {
            let mut batch = vec![first];
            while batch.len() < MAX_BATCH {
                match self.rx.try_recv() {
                    Ok(c) => batch.push(c),
                    Err(_) => break,
                }
            }
            self.run_batch(batch).await;
        }
        tracing::info!("writer stopped");
    }

    async fn run_batch(&mut self, batch: Vec<Cmd>) {
        let n = batch.len();
        let t_start = Instant::now();
        let mut deferred: Vec<Box<dyn FnOnce(bool) + Send>> = Vec::with_capacity(n);
        if let Err(e) = sqlx::query("BEGIN IMMEDIATE").execute(&mut self.conn).await {
            tracing::error!(error = %e, "cannot begin a transaction");
            for cmd in batch {
                fail_cmd(cmd);
            }
            return;
        }
        self.poisoned = false;
        let batch = self.bulk_results(batch, &mut deferred).await;
        let batch = if self.poisoned {
            batch
        } else {
            self.bulk_leases(batch, &mut deferred).await
        };
        for cmd in batch {
            if self.poisoned {
                fail_cmd(cmd);
                continue;
            }
            deferred.push(self.handle(cmd).await);
        }
        if !self.poisoned {
            self.maintain().await;
        }
        let t_handled = Instant::now();
        let committed = if self.poisoned {
            let _ = sqlx::query("ROLLBACK").execute(&mut self.conn).await;
            false
        } else {
            match sqlx::query("COMMIT").execute(&mut self.conn).await {
                Ok(_) => true,
                Err(e) => {
                    tracing::error!(error = %e, "commit failed");
                    let _ = sqlx::query("ROLLBACK").execute(&mut self.conn).await;
                    false
                }
            }
        };
        if !committed {
            // Memory may hold changes the database does not: rebuild it from the rows.
            if let Err(e) = self.reload().await {
                tracing::error!(error = %e, "reload after a failed batch failed");
            }
        }
        let released = std::mem::take(&mut self.released);
        if committed {
            self.delete_released(released);
        }
        let t_commit = Instant::now();
        if (t_commit - t_start).as_millis() >= 5 {
            // RUST_LOG=skate_coordinator::writer=debug shows where the writer's time goes.
            tracing::debug!(commands = n, handle = ?(t_handled - t_start), commit = ?(t_commit - t_handled), "slow write batch");
        }
        self.metrics.write_batches.fetch_add(1, Ordering::Relaxed);
        self.metrics
            .write_commands
            .fetch_add(n as u64, Ordering::Relaxed);
        for d in deferred {
            d(committed);
        }
    }

    /// Run one command; returns the closure that answers it once the batch is committed.
    async fn handle(&mut self, cmd: Cmd) -> Box<dyn FnOnce(bool) + Send> {
        match cmd {
            Cmd::CreateStudy { study, reply } => {
                let r = self.create_study(*study).await;
                self.defer(reply, r)
            }
            Cmd::StudyAction {
                study_id,
                action,
                reply,
            } => {
                let r = self.study_action(study_id, action).await;
                self.defer(reply, r)
            }
            Cmd::Enqueue {
                study_id,
                req,
                reply,
            } => {
                let r = self.enqueue(study_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Confirm {
                study_id,
                req,
                reply,
            } => {
                let r = self.confirm(study_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Lease { req, reply } => {
                let r = self.lease(req).await;
                self.defer(reply, r)
            }
            Cmd::Heartbeat {
                lease_id,
                req,
                reply,
            } => {
                let r = self.heartbeat(lease_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Result {
                lease_id,
                req,
                reply,
            } => {
                let r = self.result(lease_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Failure {
                lease_id,
                req,
                reply,
            } => {
                let r = self.failure(lease_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Release {
                lease_id,
                req,
                reply,
            } => {
                let r = self.release(lease_id, req).await;
                self.defer(reply, r)
            }
            Cmd::Artifact {
                sha256,
                size,
                reply,
            } => {
                let r = self.artifact(sha256, size).await;
                self.defer(reply, r)
            }
            Cmd::Tick => {
                if let Err(HErr::Db(e)) = self.reap().await {
                    self.poison(e);
                } else if let Err(e) = stamp_clock(&mut self.conn, now_ms()).await {
                    self.poison(e);
                }
                Box::new(|_| {})
            }
            Cmd::ProposalDone {
                study_id,
                base_len,
                result,
                secs,
            } => {
                if let Err(HErr::Db(e)) = self.proposal_done(study_id, base_len, result, secs).await
                {
                    self.poison(e);
                }
                Box::new(|_| {})
            }
        }
    }

    fn poison(&mut self, e: sqlx::Error) {
        tracing::error!(error = %e, "database error: rolling the batch back");
        self.poisoned = true;
    }

    fn defer<T: Send + 'static>(
        &mut self,
        reply: Reply<T>,
        r: HResult<T>,
    ) -> Box<dyn FnOnce(bool) + Send> {
        let r = match r {
            Ok(v) => Ok(v),
            Err(HErr::Api(e)) => Err(e),
            Err(HErr::Db(e)) => {
                self.poison(e);
                Err(ApiError::unavailable(
                    "database error; nothing was changed, retry",
                ))
            }
        };
        Box::new(move |committed| {
            // A refusal (4xx) changed nothing, so it stays true when the batch was rolled back;
            // a success in a rolled-back batch did not happen.
            let r = match r {
                Ok(_) if !committed => Err(ApiError::unavailable(
                    "the transaction was rolled back; nothing was changed, retry",
                )),
                Err(e) if !committed && !e.status.is_client_error() => Err(ApiError::unavailable(
                    "the transaction was rolled back; nothing was changed, retry",
                )),
                other => other,
            };
            let _ = reply.send(r);
        })
    }

    async fn event(
        &mut self,
        study_id: Option<i64>,
        trial_id: Option<i64>,
        kind: &str,
        message: &str,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "INSERT INTO events (study_id, trial_id, kind, message, at_ms) VALUES (?, ?, ?, ?, ?)",
        )
        .bind(study_id)
        .bind(trial_id)
        .bind(kind)
        .bind(message)
        .bind(now_ms())
        .execute(&mut self.conn)
        .await?;
        Ok(())
    }

    fn study(&self, id: i64) -> Result<&StudyRt, ApiError> {
        self.studies
            .get(&id)
            .ok_or_else(|| ApiError::not_found(format!("no study with id {id}")))
    }
}

/// Answer a command that could not run because its batch failed.
fn fail_cmd(cmd: Cmd) {
    fn e<T>() -> Result<T, ApiError> {
        Err(ApiError::unavailable(
            "database error; nothing was changed, retry",
        ))
    }
    match cmd {
        Cmd::CreateStudy { reply, .. } => drop(reply.send(e())),
        Cmd::StudyAction { reply, .. } => drop(reply.send(e())),
        Cmd::Enqueue { reply, .. } => drop(reply.send(e())),
        Cmd::Confirm { reply, .. } => drop(reply.send(e())),
        Cmd::Lease { reply, .. } => drop(reply.send(e())),
        Cmd::Heartbeat { reply, .. } => drop(reply.send(e())),
        Cmd::Result { reply, .. } => drop(reply.send(e())),
        Cmd::Failure { reply, .. } => drop(reply.send(e())),
        Cmd::Release { reply, .. } => drop(reply.send(e())),
        Cmd::Artifact { reply, .. } => drop(reply.send(e())),
        Cmd::Tick | Cmd::ProposalDone { .. } => {}
    }
}
