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

use serde_json::Value;
use skate_bo::{Outcome, Proposal, Study};
use sqlx::SqliteConnection;
use tokio::sync::{mpsc, oneshot};

use crate::api::*;
use crate::bo;
use crate::config::{self, StudyConfig, ValidStudy};
use crate::db::now_ms;
use crate::error::{ApiError, StartError};
use crate::metrics::Metrics;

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

/// Largest number of commands in one transaction.
const MAX_BATCH: usize = 512;

fn json_string(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "null".into())
}

impl Writer {
    /// Load the state, extend running leases by a grace period (a coordinator that was down
    /// must not make every live worker lose its lease, optuna #4234) and start the task.
    pub async fn start(
        mut conn: SqliteConnection,
        metrics: Arc<Metrics>,
        artifact_root: Option<std::path::PathBuf>,
    ) -> Result<WriterHandle, StartError> {
        let now = now_ms();
        sqlx::query(
            "UPDATE trials SET lease_expires_ms = MAX(COALESCE(lease_expires_ms, 0), ?1 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id)) WHERE state = 'running'",
        )
        .bind(now)
        .execute(&mut conn)
        .await?;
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
        let rows: Vec<(i64, String, String)> =
            sqlx::query_as("SELECT id, state, config_json FROM studies ORDER BY id")
                .fetch_all(&mut self.conn)
                .await?;
        for (id, state, config_json) in rows {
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

    // ------------------------------------------------------------ studies

    async fn create_study(&mut self, v: ValidStudy) -> HResult<i64> {
        let now = now_ms();
        let bo_study = Study::new(v.bo.clone())
            .map_err(|e| ApiError::validation(format!("optimizer: {e}")))?;
        let c = &v.config;
        let (id,): (i64,) = sqlx::query_as(
            "INSERT INTO studies (name, state, objective_kind, config_json, bo_config_json, warm_hyper_json, trial_budget, max_parallel, retries, lease_ms, created_ms, updated_ms)
             VALUES (?, 'active', ?, ?, ?, NULL, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&c.name)
        .bind(c.objective.kind().as_str())
        .bind(json_string(c))
        .bind(json_string(&v.bo))
        .bind(c.trial_budget as i64)
        .bind(c.max_parallel as i64)
        .bind(c.retries as i64)
        .bind(c.lease_ms() as i64)
        .bind(now)
        .bind(now)
        .fetch_one(&mut self.conn)
        .await?;
        self.event(
            Some(id),
            None,
            "study_created",
            &format!(
                "study '{}' created ({} objective, budget {})",
                c.name,
                c.objective.kind().as_str(),
                c.trial_budget
            ),
        )
        .await?;
        self.studies.insert(
            id,
            StudyRt {
                state: StudyState::Active,
                config: v.config,
                bounds: v.bounds,
                bo: bo_study,
                counts: TrialCounts::default(),
                in_flight: None,
                last_proposal_secs: 0.01,
                stalled: None,
            },
        );
        Ok(id)
    }

    async fn set_study_state(
        &mut self,
        id: i64,
        state: StudyState,
        why: &str,
    ) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE studies SET state = ?, updated_ms = ? WHERE id = ?")
            .bind(state.as_str())
            .bind(now_ms())
            .bind(id)
            .execute(&mut self.conn)
            .await?;
        self.event(Some(id), None, &format!("study_{}", state.as_str()), why)
            .await?;
        if let Some(s) = self.studies.get_mut(&id) {
            s.state = state;
        }
        Ok(())
    }

    async fn study_action(&mut self, id: i64, action: StudyAction) -> HResult<StudyState> {
        let s = self.study(id)?;
        let cur = s.state;
        let next = match (action, cur) {
            (_, StudyState::Cancelled) | (_, StudyState::Completed) => {
                return Err(ApiError::conflict(
                    "study_finished",
                    format!("study {id} is {} and cannot change any more", cur.as_str()),
                )
                .into());
            }
            (StudyAction::Pause, _) => StudyState::Paused,
            (StudyAction::Resume, _) => StudyState::Active,
            (StudyAction::Cancel, _) => StudyState::Cancelled,
        };
        if next == cur {
            return Ok(cur);
        }
        if next == StudyState::Cancelled {
            let now = now_ms();
            let rows: Vec<(i64, Option<i64>)> = sqlx::query_as(
                "UPDATE trials SET state = 'cancelled', finished_ms = ?, lease_expires_ms = NULL WHERE study_id = ? AND state IN ('queued', 'running') RETURNING id, lease_id",
            )
            .bind(now)
            .bind(id)
            .fetch_all(&mut self.conn)
            .await?;
            sqlx::query("UPDATE leases SET ended_ms = ?, outcome = 'cancelled' WHERE ended_ms IS NULL AND trial_id IN (SELECT id FROM trials WHERE study_id = ? AND state = 'cancelled')")
                .bind(now)
                .bind(id)
                .execute(&mut self.conn)
                .await?;
            let s = self.studies.get_mut(&id).expect("checked above");
            s.counts.cancelled += rows.len() as u64;
            s.counts.queued = 0;
            s.counts.running = 0;
        }
        self.set_study_state(
            id,
            next,
            &format!("study {id}: {} -> {}", cur.as_str(), next.as_str()),
        )
        .await?;
        Ok(next)
    }

    async fn enqueue(&mut self, id: i64, req: EnqueueRequest) -> HResult<EnqueueResponse> {
        let s = self.study(id)?;
        if s.state.is_terminal() {
            return Err(ApiError::conflict(
                "study_finished",
                format!(
                    "study {id} is {}: nothing can be enqueued",
                    s.state.as_str()
                ),
            )
            .into());
        }
        if req.designs.is_empty() || req.designs.len() > 10_000 {
            return Err(ApiError::validation(format!(
                "designs must hold 1..=10000 designs, got {}",
                req.designs.len()
            ))
            .into());
        }
        if let Some(n) = &req.note {
            config::check_text("note", n, config::MAX_NAME_LEN)?;
        }
        for d in &req.designs {
            config::check_design(&s.bounds, d)?;
        }
        let start = s.n_trials() as i64;
        let now = now_ms();
        let mut ids = Vec::with_capacity(req.designs.len());
        for (i, d) in req.designs.iter().enumerate() {
            let (tid,): (i64,) = sqlx::query_as(
                "INSERT INTO trials (study_id, number, source, priority, design_json, state, created_ms) VALUES (?, ?, 'enqueued', 1, ?, 'queued', ?) RETURNING id",
            )
            .bind(id)
            .bind(start + i as i64)
            .bind(json_string(d))
            .bind(now)
            .fetch_one(&mut self.conn)
            .await?;
            ids.push(tid);
        }
        let note = req.note.clone().unwrap_or_default();
        self.event(
            Some(id),
            ids.first().copied(),
            "enqueued",
            &format!("{} design(s) enqueued {note}", ids.len()),
        )
        .await?;
        let s = self.studies.get_mut(&id).expect("checked above");
        for (i, d) in req.designs.iter().enumerate() {
            match s.bo.add_pending(d) {
                Ok(n) if n as i64 == start + i as i64 => {}
                other => {
                    tracing::error!(?other, "optimizer numbering disagrees with the trial rows")
                }
            }
        }
        s.counts.queued += ids.len() as u64;
        if let Some(f) = &mut s.in_flight {
            f.conflict = true;
        }
        Ok(EnqueueResponse { trial_ids: ids })
    }

    // ------------------------------------------------------------ leases

    /// The atomic claim: one statement picks the best queued trial a worker may take (enqueued
    /// designs first, then by study and trial number), checks the study's parallelism limit and
    /// marks it running under a new lease id.
    async fn claim(
        &mut self,
        worker: &str,
        kinds_json: &str,
    ) -> Result<Option<(i64, i64, i64, String, i64, i64)>, sqlx::Error> {
        let now = now_ms();
        let lease_id = self.next_lease_id;
        // The claim and its lease row in one call (one hop to SQLite's thread): the INSERT finds
        // the claimed trial by the fresh lease id (index trials_lease) and inserts nothing when
        // the claim found no trial. Numbered parameters bind across both statements.
        let rows: Vec<(i64, i64, i64, String, i64, i64)> = sqlx::query_as(
            "UPDATE trials SET state = 'running', attempts = attempts + 1, lease_id = ?1, worker = ?2,
                 lease_expires_ms = ?3 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id),
                 started_ms = COALESCE(started_ms, ?3), progress_json = NULL
             WHERE id = (
                 SELECT t.id FROM trials t JOIN studies s ON s.id = t.study_id
                 WHERE t.state = 'queued' AND s.state = 'active'
                   AND s.objective_kind IN (SELECT value FROM json_each(?4))
                   AND (SELECT COUNT(*) FROM trials r WHERE r.study_id = t.study_id AND r.state = 'running') < s.max_parallel
                 ORDER BY t.priority DESC, t.study_id, t.number
                 LIMIT 1)
             RETURNING id, study_id, number, design_json, attempts, lease_expires_ms;
             INSERT INTO leases (id, trial_id, attempt, worker, started_ms)
                 SELECT ?1, id, attempts, ?2, ?3 FROM trials WHERE lease_id = ?1 AND state = 'running'",
        )
        .bind(lease_id)
        .bind(worker)
        .bind(now)
        .bind(kinds_json)
        .fetch_all(&mut self.conn)
        .await?;
        let row = rows.into_iter().next();
        if row.is_some() {
            self.next_lease_id += 1;
        }
        Ok(row)
    }

    async fn lease(&mut self, req: LeaseRequest) -> HResult<LeaseResponse> {
        config::check_name("worker", &req.worker)?;
        if req.kinds.is_empty() {
            return Err(ApiError::validation(
                "kinds must name at least one objective kind (rl, analytic)",
            )
            .into());
        }
        let kinds_json = json_string(&req.kinds);
        let mut proposed_inline = false;
        loop {
            if let Some((trial_id, study_id, number, design_json, attempt, _exp)) =
                self.claim(&req.worker, &kinds_json).await?
            {
                let lease_id = self.next_lease_id - 1;
                return self
                    .granted(lease_id, trial_id, study_id, number, &design_json, attempt)
                    .await;
            }
            if proposed_inline {
                break;
            }
            // Studies that propose on demand (prefetch = 0): compute one proposal now, inside
            // this request, then claim again.
            let candidate = self
                .studies
                .iter()
                .find(|(_, s)| {
                    s.state == StudyState::Active
                        && req.kinds.contains(&s.kind())
                        && s.config.optimizer.prefetch == 0
                        && self.can_propose(s)
                })
                .map(|(id, _)| *id);
            let Some(study_id) = candidate else { break };
            proposed_inline = true;
            self.propose_inline(study_id).await?;
        }
        self.metrics.no_work.fetch_add(1, Ordering::Relaxed);
        let (reason, retry_after_ms) = self.no_work_reason(&req.kinds);
        Ok(LeaseResponse::NoWork {
            reason,
            retry_after_ms,
        })
    }

    /// The in-memory side and the answer of a claimed trial, after its rows are written.
    async fn granted(
        &mut self,
        lease_id: i64,
        trial_id: i64,
        study_id: i64,
        number: i64,
        design_json: &str,
        attempt: i64,
    ) -> HResult<LeaseResponse> {
        let uploads = self
            .studies
            .get(&study_id)
            .is_some_and(|s| s.config.objective.upload_checkpoint_every().is_some());
        // only studies that upload checkpoints can have a resume point: one lookup for those
        let resume = if uploads && attempt > 1 {
            let (r,): (Option<String>,) =
                sqlx::query_as("SELECT resume_json FROM trials WHERE id = ?")
                    .bind(trial_id)
                    .fetch_one(&mut self.conn)
                    .await?;
            r.and_then(|r| serde_json::from_str::<ResumePoint>(&r).ok())
        } else {
            None
        };
        let s = self.studies.get_mut(&study_id).ok_or_else(|| {
            ApiError::internal(format!("claimed a trial of unknown study {study_id}"))
        })?;
        s.counts.queued = s.counts.queued.saturating_sub(1);
        s.counts.running += 1;
        self.metrics.leases_granted.fetch_add(1, Ordering::Relaxed);
        let design: Vec<f64> = serde_json::from_str(design_json)
            .map_err(|e| ApiError::internal(format!("stored design: {e}")))?;
        Ok(LeaseResponse::Lease(Lease {
            lease_id,
            trial_id,
            study_id,
            number,
            attempt,
            design,
            design_space: s.config.design.space,
            objective: s.config.objective.clone(),
            seed: config::trial_seed(s.config.optimizer.seed, number),
            lease_ms: s.config.lease_ms(),
            heartbeat_ms: s.config.heartbeat_ms(),
            resume,
        }))
    }

    /// The lease requests of one batch that ask for the same objective kinds, served together:
    /// two calls to SQLite for all of them instead of one each (see [`Self::bulk_results`] for
    /// why calls are what costs). The first call picks up to one queued trial per request in
    /// the claim order of [`Self::claim`] (priority, study, number), keeping each study under
    /// its `max_parallel`; the second claims them and writes their leases, with consecutive
    /// lease ids in request order. Requests left without a trial (queue empty, a study at
    /// `max_parallel`, other kinds) take the one-by-one path, which may claim elsewhere,
    /// propose inline, or answer "no work" with its reason.
    async fn bulk_leases(
        &mut self,
        batch: Vec<Cmd>,
        deferred: &mut Vec<Box<dyn FnOnce(bool) + Send>>,
    ) -> Vec<Cmd> {
        // Each request's kinds, once; the first plain request's kinds pick the group.
        let keys: Vec<Option<String>> = batch
            .iter()
            .map(|c| match c {
                Cmd::Lease { req, .. } if is_plain_lease(req) => Some(json_string(&req.kinds)),
                _ => None,
            })
            .collect();
        let Some(kinds_json) = keys.iter().flatten().next().cloned() else {
            return batch;
        };
        let same: Vec<bool> = keys
            .iter()
            .map(|k| k.as_deref() == Some(kinds_json.as_str()))
            .collect();
        if same.iter().filter(|&&m| m).count() < 2 {
            return batch;
        }
        let mut rest = Vec::with_capacity(batch.len());
        let mut bulk = Vec::new();
        for (cmd, same) in batch.into_iter().zip(same) {
            match cmd {
                Cmd::Lease { req, reply } if same => bulk.push((req, reply)),
                other => rest.push(other),
            }
        }
        let first_lease = self.next_lease_id;
        match self.write_bulk_leases(&bulk, &kinds_json).await {
            Ok(rows) => {
                let mut rows = rows.into_iter().peekable();
                for (k, (req, reply)) in bulk.into_iter().enumerate() {
                    let lease_id = first_lease + k as i64;
                    match rows.next_if(|r| r.5 == lease_id) {
                        Some((trial_id, study_id, number, design_json, attempt, _)) => {
                            let r = self
                                .granted(
                                    lease_id,
                                    trial_id,
                                    study_id,
                                    number,
                                    &design_json,
                                    attempt,
                                )
                                .await;
                            deferred.push(self.defer(reply, r));
                        }
                        None => rest.push(Cmd::Lease { req, reply }),
                    }
                }
            }
            Err(e) => {
                self.poison(e);
                for (_, reply) in bulk {
                    let err = ApiError::unavailable("database error; nothing was changed, retry");
                    deferred.push(self.defer(reply, Err(err.into())));
                }
            }
        }
        rest
    }

    /// The rows of [`Self::bulk_leases`]: (trial id, study id, number, design, attempt, lease
    /// id) of each claim, in lease-id order.
    #[allow(clippy::type_complexity)]
    async fn write_bulk_leases(
        &mut self,
        bulk: &[(LeaseRequest, Reply<LeaseResponse>)],
        kinds_json: &str,
    ) -> Result<Vec<(i64, i64, i64, String, i64, i64)>, sqlx::Error> {
        let picked: Vec<(i64,)> = sqlx::query_as(
            "WITH c AS (
                 SELECT t.id, t.study_id, t.priority, t.number, s.max_parallel
                 FROM trials t JOIN studies s ON s.id = t.study_id
                 WHERE t.state = 'queued' AND s.state = 'active'
                   AND s.objective_kind IN (SELECT value FROM json_each(?1))
                 ORDER BY t.priority DESC, t.study_id, t.number
                 LIMIT ?2),
             r AS (
                 SELECT c.id, c.priority, c.study_id, c.number,
                        ROW_NUMBER() OVER (PARTITION BY c.study_id ORDER BY c.priority DESC, c.number) AS nth
                 FROM c),
             f AS (
                 SELECT c.study_id, MAX(c.max_parallel) - (SELECT COUNT(*) FROM trials x WHERE x.study_id = c.study_id AND x.state = 'running') AS free
                 FROM c GROUP BY c.study_id)
             SELECT r.id FROM r JOIN f ON f.study_id = r.study_id WHERE r.nth <= f.free
             ORDER BY r.priority DESC, r.study_id, r.number",
        )
        .bind(kinds_json)
        .bind(bulk.len() as i64)
        .fetch_all(&mut self.conn)
        .await?;
        if picked.is_empty() {
            return Ok(Vec::new());
        }
        let now = now_ms();
        let first = self.next_lease_id;
        let last = first + picked.len() as i64 - 1;
        // ?1 the time, ?2 / ?3 the first and last lease id, then three parameters per claim.
        let values = numbered_rows(picked.len(), 4, 3, "");
        let sql = format!(
            "WITH a (tid, lid, worker) AS (VALUES {})
             UPDATE trials SET state = 'running', attempts = attempts + 1, lease_id = a.lid, worker = a.worker,
                 lease_expires_ms = ?1 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id),
                 started_ms = COALESCE(started_ms, ?1), progress_json = NULL
             FROM a WHERE trials.id = a.tid AND trials.state = 'queued'
             RETURNING id, study_id, number, design_json, attempts, lease_id;
             INSERT INTO leases (id, trial_id, attempt, worker, started_ms)
                 SELECT lease_id, id, attempts, worker, ?1 FROM trials
                 WHERE lease_id BETWEEN ?2 AND ?3 AND state = 'running'",
            values
        );
        // Not kept in sqlx's statement cache (one text per batch size).
        let mut q = sqlx::query_as::<_, (i64, i64, i64, String, i64, i64)>(&sql)
            .persistent(false)
            .bind(now)
            .bind(first)
            .bind(last);
        for (k, (tid,)) in picked.iter().enumerate() {
            q = q.bind(*tid).bind(first + k as i64).bind(&bulk[k].0.worker);
        }
        let mut rows = q.fetch_all(&mut self.conn).await?;
        // The ids are taken even if a claim missed (it cannot: one writer, same transaction),
        // so they stay unique; a rolled-back batch reloads the counter from the table.
        self.next_lease_id = last + 1;
        rows.sort_by_key(|r| r.5);
        Ok(rows)
    }

    /// Whether the optimizer should add a trial to this study now.
    fn can_propose(&self, s: &StudyRt) -> bool {
        s.state == StudyState::Active
            && s.in_flight.is_none()
            && s.stalled.is_none()
            && s.n_trials() < s.config.trial_budget
            && s.counts.queued < s.config.optimizer.prefetch.max(1) as u64
            && s.counts.running < s.config.max_parallel
            && s.n_observed() <= s.config.optimizer.max_model_points as u64
    }

    /// Why a worker gets nothing, and when to ask again (Ax #695: never return zero trials
    /// without saying why).
    fn no_work_reason(&self, kinds: &[ObjectiveKind]) -> (String, u64) {
        let mut reasons = Vec::new();
        let mut retry = 5_000u64;
        for (id, s) in &self.studies {
            if !kinds.contains(&s.kind()) || s.state.is_terminal() {
                continue;
            }
            let (why, ms) = if s.state == StudyState::Paused {
                ("paused".to_string(), 2_000)
            } else if s.counts.running >= s.config.max_parallel {
                (
                    format!("runs max_parallel = {} trials", s.config.max_parallel),
                    1_000,
                )
            } else if s.in_flight.is_some() {
                (
                    "the optimizer is computing the next proposal".to_string(),
                    ((s.last_proposal_secs * 1000.0) as u64).clamp(20, 2_000),
                )
            } else if let Some(st) = &s.stalled {
                (format!("stopped proposing: {st}"), 5_000)
            } else if s.n_trials() >= s.config.trial_budget {
                (
                    format!(
                        "handed out its whole budget of {} trials; waiting for {} running",
                        s.config.trial_budget, s.counts.running
                    ),
                    2_000,
                )
            } else {
                ("will propose on the next tick".to_string(), 200)
            };
            retry = retry.min(ms);
            reasons.push(format!("study {id}: {why}"));
        }
        if reasons.is_empty() {
            let k: Vec<&str> = kinds.iter().map(|k| k.as_str()).collect();
            return (
                format!("no active or paused study for objective kinds {k:?}"),
                5_000,
            );
        }
        (reasons.join("; "), retry)
    }

    async fn heartbeat(
        &mut self,
        lease_id: i64,
        req: HeartbeatRequest,
    ) -> HResult<HeartbeatResponse> {
        if let Some(p) = &req.progress {
            config::check_json_size("progress", p)?;
        }
        let now = now_ms();
        let row: Option<(i64,)> = sqlx::query_as(
            "UPDATE trials SET lease_expires_ms = ?1 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id), progress_json = COALESCE(?2, progress_json)
             WHERE id = ?3 AND lease_id = ?4 AND state = 'running' AND lease_expires_ms >= ?1 RETURNING lease_expires_ms",
        )
        .bind(now)
        .bind(req.progress.as_ref().map(json_string))
        .bind(req.trial_id)
        .bind(lease_id)
        .fetch_optional(&mut self.conn)
        .await?;
        if let Some((exp,)) = row {
            let message = match &req.checkpoint {
                Some(c) => {
                    self.record_checkpoint(req.trial_id, c).await?;
                    format!(
                        "lease extended; checkpoint of iteration {} recorded",
                        c.iteration
                    )
                }
                None => "lease extended".into(),
            };
            return Ok(HeartbeatResponse {
                status: LeaseStatus::Ok,
                lease_expires_in_ms: (exp - now).max(0) as u64,
                message,
            });
        }
        let (state, cur_lease, _study) = self.trial_fence_info(req.trial_id).await?;
        let (status, message) = if state == TrialState::Cancelled {
            (
                LeaseStatus::Cancelled,
                format!("trial {} was cancelled with its study: stop", req.trial_id),
            )
        } else if cur_lease == Some(lease_id) && state == TrialState::Running {
            (
                LeaseStatus::LeaseLost,
                format!(
                    "lease {lease_id} expired before this heartbeat: stop, the trial goes back to the queue"
                ),
            )
        } else if cur_lease == Some(lease_id) {
            (
                LeaseStatus::LeaseLost,
                format!("trial {} is already {}", req.trial_id, state.as_str()),
            )
        } else {
            (
                LeaseStatus::LeaseLost,
                format!(
                    "lease {lease_id} is no longer the lease of trial {}: stop",
                    req.trial_id
                ),
            )
        };
        Ok(HeartbeatResponse {
            status,
            lease_expires_in_ms: 0,
            message,
        })
    }

    /// Makes `c` the trial's resume point (its lease was just checked), with this attempt's
    /// span of iterations, and releases the artifacts of the point it replaces.
    async fn record_checkpoint(&mut self, trial_id: i64, c: &CheckpointUpload) -> HResult<()> {
        if c.from_iteration > c.iteration {
            return Err(ApiError::validation(format!(
                "checkpoint.from_iteration {} is after its iteration {}",
                c.from_iteration, c.iteration
            ))
            .into());
        }
        for sha in [&c.learner_sha256, &c.env_sha256, &c.metrics_sha256] {
            self.check_uploaded("checkpoint artifact", sha).await?;
        }
        let (attempt, old): (i64, Option<String>) =
            sqlx::query_as("SELECT attempts, resume_json FROM trials WHERE id = ?")
                .bind(trial_id)
                .fetch_one(&mut self.conn)
                .await?;
        let old: Option<ResumePoint> = old.and_then(|o| serde_json::from_str(&o).ok());
        let mut attempts: Vec<AttemptSpan> =
            old.as_ref().map(|o| o.attempts.clone()).unwrap_or_default();
        attempts.retain(|a| a.attempt != attempt);
        attempts.push(AttemptSpan {
            attempt,
            from_iteration: c.from_iteration,
            to_iteration: c.iteration,
        });
        let point = ResumePoint {
            checkpoint: c.clone(),
            attempts,
        };
        sqlx::query("UPDATE trials SET resume_json = ? WHERE id = ?")
            .bind(json_string(&point))
            .bind(trial_id)
            .execute(&mut self.conn)
            .await?;
        if let Some(o) = old {
            let keep = [&c.learner_sha256, &c.env_sha256, &c.metrics_sha256];
            for sha in [
                o.checkpoint.learner_sha256,
                o.checkpoint.env_sha256,
                o.checkpoint.metrics_sha256,
            ] {
                if !keep.contains(&&sha) {
                    self.release_artifact(&sha).await?;
                }
            }
        }
        Ok(())
    }

    /// A 422 unless `sha` is an address and its artifact was uploaded (`what` names it).
    async fn check_uploaded(&mut self, what: &str, sha: &str) -> HResult<()> {
        if !crate::artifacts::valid_sha(sha) {
            return Err(ApiError::validation(format!(
                "{what} address {sha:?} is not 64 lowercase hex digits"
            ))
            .into());
        }
        let found: Option<(i64,)> = sqlx::query_as("SELECT size FROM artifacts WHERE sha256 = ?")
            .bind(sha)
            .fetch_optional(&mut self.conn)
            .await?;
        if found.is_none() {
            return Err(ApiError::validation(format!(
                "{what} {sha} was not uploaded (PUT /v1/artifacts/{sha} first)"
            ))
            .into());
        }
        Ok(())
    }

    /// Deletes an artifact's row if nothing refers to it any more (a trial's checkpoint,
    /// metrics, extra files or resume point, a study's warm start); its file goes after the
    /// commit.
    async fn release_artifact(&mut self, sha: &str) -> HResult<()> {
        let gone: Option<(String,)> = sqlx::query_as(
            "DELETE FROM artifacts WHERE sha256 = ?1
               AND NOT EXISTS (SELECT 1 FROM trials WHERE checkpoint_sha = ?1 OR metrics_sha = ?1 OR instr(COALESCE(resume_json, ''), ?1) > 0)
               AND NOT EXISTS (SELECT 1 FROM trial_artifacts WHERE sha256 = ?1)
               AND NOT EXISTS (SELECT 1 FROM studies WHERE instr(config_json, ?1) > 0)
             RETURNING sha256",
        )
        .bind(sha)
        .fetch_optional(&mut self.conn)
        .await?;
        if let Some((sha,)) = gone {
            self.released.push(sha);
        }
        Ok(())
    }

    /// The files of the artifacts a committed batch released.
    fn delete_released(&self, shas: Vec<String>) {
        let Some(root) = &self.artifact_root else {
            return;
        };
        for sha in shas {
            let p = root.join(&sha[..2]).join(&sha);
            match std::fs::remove_file(&p) {
                Ok(()) => tracing::debug!(artifact = %sha, "released"),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    tracing::warn!(artifact = %sha, error = %e, "cannot delete a released artifact")
                }
            }
        }
    }

    /// Clears the resume points of trials that ended (succeeded, failed, cancelled) and
    /// releases their checkpoints: a finished trial never resumes.
    async fn release_finished_resume_points(&mut self) -> HResult<()> {
        let rows: Vec<(String,)> = sqlx::query_as(
            "UPDATE trials SET resume_json = NULL WHERE resume_json IS NOT NULL AND state NOT IN ('queued', 'running') RETURNING resume_json",
        )
        .fetch_all(&mut self.conn)
        .await?;
        for (r,) in rows {
            if let Ok(p) = serde_json::from_str::<ResumePoint>(&r) {
                for sha in [
                    p.checkpoint.learner_sha256,
                    p.checkpoint.env_sha256,
                    p.checkpoint.metrics_sha256,
                ] {
                    self.release_artifact(&sha).await?;
                }
            }
        }
        Ok(())
    }

    async fn trial_fence_info(&mut self, trial_id: i64) -> HResult<(TrialState, Option<i64>, i64)> {
        let row: Option<(String, Option<i64>, i64)> =
            sqlx::query_as("SELECT state, lease_id, study_id FROM trials WHERE id = ?")
                .bind(trial_id)
                .fetch_optional(&mut self.conn)
                .await?;
        let (state, lease, study) =
            row.ok_or_else(|| ApiError::not_found(format!("no trial with id {trial_id}")))?;
        let state = TrialState::parse(&state)
            .ok_or_else(|| ApiError::internal(format!("stored trial state {state}")))?;
        Ok((state, lease, study))
    }

    /// The fence every finishing call passes: the trial must be running under exactly this
    /// lease, and the lease must not have expired (even if the reaper has not run yet).
    async fn fence(&mut self, lease_id: i64, trial_id: i64) -> HResult<(i64, i64)> {
        let row: Option<(String, Option<i64>, i64, i64, Option<i64>)> = sqlx::query_as(
            "SELECT state, lease_id, study_id, number, lease_expires_ms FROM trials WHERE id = ?",
        )
        .bind(trial_id)
        .fetch_optional(&mut self.conn)
        .await?;
        let (state, cur, study_id, number, exp) =
            row.ok_or_else(|| ApiError::not_found(format!("no trial with id {trial_id}")))?;
        if state == "running" && cur == Some(lease_id) {
            if exp.unwrap_or(0) < now_ms() {
                self.metrics.results_fenced.fetch_add(1, Ordering::Relaxed);
                return Err(ApiError::conflict(
                    "lease_expired",
                    format!(
                        "lease {lease_id} on trial {trial_id} has expired: nothing was recorded"
                    ),
                )
                .into());
            }
            return Ok((study_id, number));
        }
        self.metrics.results_fenced.fetch_add(1, Ordering::Relaxed);
        if state == "cancelled" {
            return Err(ApiError::conflict(
                "trial_cancelled",
                format!("trial {trial_id} was cancelled: nothing was recorded"),
            )
            .into());
        }
        Err(ApiError::conflict(
            "lease_lost",
            format!("lease {lease_id} is not the live lease of trial {trial_id} (trial is {state}): it expired, was released or was taken over; nothing was recorded"),
        )
        .into())
    }

    async fn result(&mut self, lease_id: i64, req: ResultRequest) -> HResult<ResultResponse> {
        check_result_fields(&req)?;
        for sha in [&req.checkpoint_sha256, &req.metrics_sha256]
            .into_iter()
            .flatten()
        {
            self.check_uploaded("artifact", sha).await?;
        }
        let extra = self.check_trial_artifacts(&req.artifacts).await?;
        // The fenced write, in one statement: the trial must be running under exactly this
        // lease and the lease must not have expired (even if the reaper has not run yet).
        let now = now_ms();
        let noise_var = req.j_sem.map(|s| s * s);
        let hit: Option<(i64, i64)> = sqlx::query_as(
            "UPDATE trials SET state = 'succeeded', j = ?1, j_sem = ?2, noise_var = ?3, result_json = ?4, checkpoint_sha = ?5, metrics_sha = ?6, finished_ms = ?7, lease_expires_ms = NULL
             WHERE id = ?8 AND state = 'running' AND lease_id = ?9 AND lease_expires_ms >= ?7 RETURNING study_id, number",
        )
        .bind(req.j)
        .bind(req.j_sem)
        .bind(noise_var)
        .bind(req.metrics.as_ref().map(json_string))
        .bind(&req.checkpoint_sha256)
        .bind(&req.metrics_sha256)
        .bind(now)
        .bind(req.trial_id)
        .bind(lease_id)
        .fetch_optional(&mut self.conn)
        .await?;
        let Some((study_id, number)) = hit else {
            // Nothing was written. Idempotency: the same result posted again on the lease that
            // finished the trial is answered as before; anything else is refused by the fence.
            let prev: Option<(String, Option<i64>, Option<f64>, Option<f64>)> =
                sqlx::query_as("SELECT state, lease_id, j, j_sem FROM trials WHERE id = ?")
                    .bind(req.trial_id)
                    .fetch_optional(&mut self.conn)
                    .await?;
            if let Some((state, Some(l), j, sem)) = &prev {
                if state == "succeeded" && *l == lease_id {
                    if j.map(f64::to_bits) == Some(req.j.to_bits())
                        && sem.map(f64::to_bits) == req.j_sem.map(f64::to_bits)
                    {
                        self.metrics
                            .results_duplicate
                            .fetch_add(1, Ordering::Relaxed);
                        return Ok(ResultResponse {
                            duplicate: true,
                            trial_state: TrialState::Succeeded,
                        });
                    }
                    self.metrics.results_fenced.fetch_add(1, Ordering::Relaxed);
                    return Err(ApiError::conflict(
                        "result_conflict",
                        format!(
                            "trial {} already has a different result from lease {lease_id}",
                            req.trial_id
                        ),
                    )
                    .into());
                }
            }
            self.fence(lease_id, req.trial_id).await?;
            // The fence passed although the conditional update missed: the lease expired
            // between the two clocks; refuse like an expired lease.
            self.metrics.results_fenced.fetch_add(1, Ordering::Relaxed);
            return Err(ApiError::conflict(
                "lease_expired",
                format!(
                    "lease {lease_id} on trial {} has expired: nothing was recorded",
                    req.trial_id
                ),
            )
            .into());
        };
        // Both follow-up writes in one call (one hop to SQLite's thread instead of two; numbered
        // parameters bind across the two statements), in the same transaction as the update.
        sqlx::query(
            "INSERT INTO observations (trial_id, study_id, lease_id, j, j_sem, created_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6);
             UPDATE leases SET ended_ms = ?6, outcome = 'succeeded' WHERE id = ?3",
        )
        .bind(req.trial_id)
        .bind(study_id)
        .bind(lease_id)
        .bind(req.j)
        .bind(req.j_sem)
        .bind(now)
        .execute(&mut self.conn)
        .await?;
        // The extra artifacts, when there are any (one statement for all of them), in the same
        // transaction. Its own call: sqlx binds the unnamed gaps of a later statement of a
        // multi-statement query positionally, so a third statement's `?7` came out NULL.
        if !req.artifacts.is_empty() {
            sqlx::query(
                "INSERT INTO trial_artifacts (trial_id, kind, sha256) SELECT ?1, key, value FROM json_each(?2)",
            )
            .bind(req.trial_id)
            .bind(extra)
            .execute(&mut self.conn)
            .await?;
        }
        self.accepted(study_id, number, req.j, noise_var);
        Ok(ResultResponse {
            duplicate: false,
            trial_state: TrialState::Succeeded,
        })
    }

    /// The in-memory side of an accepted result, after its rows are written.
    fn accepted(&mut self, study_id: i64, number: i64, j: f64, noise_var: Option<f64>) {
        self.metrics
            .results_accepted
            .fetch_add(1, Ordering::Relaxed);
        if let Some(s) = self.studies.get_mut(&study_id) {
            s.counts.running = s.counts.running.saturating_sub(1);
            s.counts.succeeded += 1;
            s.tell(
                number,
                Outcome::Completed {
                    value: j,
                    noise_var,
                },
            );
        }
    }

    /// The results of one batch that carry no artifact addresses (nothing to look up), written
    /// together: two calls to SQLite for all of them instead of two each. Each call is a hop
    /// between the writer task and sqlx's SQLite thread, and under load those hops, not the
    /// statements, were the writer's time (perf: futex and flume wake-ups; sqlite3VdbeExec 3 %).
    ///
    /// The same fenced update as [`Self::result`], one row per result. Results whose update
    /// missed (expired or foreign lease, a duplicate post, a second result for the same trial in
    /// this batch) are handed back and take the one-by-one path, which finds out why and
    /// answers as it always does. The batch's commands were all in flight at once, so writing
    /// these before the rest is one valid order of them: a heartbeat or release racing its own
    /// result sees the result first.
    async fn bulk_results(
        &mut self,
        batch: Vec<Cmd>,
        deferred: &mut Vec<Box<dyn FnOnce(bool) + Send>>,
    ) -> Vec<Cmd> {
        // Each command is checked once (the checks serialize the metrics to measure them).
        let plain: Vec<bool> = batch
            .iter()
            .map(|c| matches!(c, Cmd::Result { req, .. } if is_plain_result(req)))
            .collect();
        if plain.iter().filter(|&&p| p).count() < 2 {
            return batch;
        }
        let mut rest = Vec::with_capacity(batch.len());
        let mut bulk = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for (cmd, plain) in batch.into_iter().zip(plain) {
            match cmd {
                Cmd::Result {
                    lease_id,
                    req,
                    reply,
                } if plain && seen.insert(req.trial_id) => bulk.push((lease_id, req, reply)),
                other => rest.push(other),
            }
        }
        match self.write_bulk_results(&bulk).await {
            Ok(hits) => {
                for (lease_id, req, reply) in bulk {
                    if let Some(&(study_id, number)) = hits.get(&req.trial_id) {
                        self.accepted(study_id, number, req.j, req.j_sem.map(|s| s * s));
                        let ok = ResultResponse {
                            duplicate: false,
                            trial_state: TrialState::Succeeded,
                        };
                        deferred.push(self.defer(reply, Ok(ok)));
                    } else {
                        rest.push(Cmd::Result {
                            lease_id,
                            req,
                            reply,
                        });
                    }
                }
            }
            Err(e) => {
                self.poison(e);
                for (_, _, reply) in bulk {
                    let err = ApiError::unavailable("database error; nothing was changed, retry");
                    deferred.push(self.defer(reply, Err(err.into())));
                }
            }
        }
        rest
    }

    /// The rows of [`Self::bulk_results`]; returns trial id -> (study id, number) of the hits.
    async fn write_bulk_results(
        &mut self,
        bulk: &[(i64, ResultRequest, Reply<ResultResponse>)],
    ) -> Result<BTreeMap<i64, (i64, i64)>, sqlx::Error> {
        let now = now_ms();
        // ?1 is the time; each result binds six numbered parameters after it.
        let values = numbered_rows(bulk.len(), 2, 6, "");
        let sql = format!(
            "WITH r (tid, lid, j, sem, nv, res) AS (VALUES {})
             UPDATE trials SET state = 'succeeded', j = r.j, j_sem = r.sem, noise_var = r.nv, result_json = r.res,
                 checkpoint_sha = NULL, metrics_sha = NULL, finished_ms = ?1, lease_expires_ms = NULL
             FROM r WHERE trials.id = r.tid AND trials.state = 'running' AND trials.lease_id = r.lid AND trials.lease_expires_ms >= ?1
             RETURNING id, study_id, number",
            values
        );
        // Not kept in sqlx's statement cache: one text per batch size would push the hot
        // statements out of it.
        let mut q = sqlx::query_as::<_, (i64, i64, i64)>(&sql)
            .persistent(false)
            .bind(now);
        for (lease_id, req, _) in bulk {
            q = q
                .bind(req.trial_id)
                .bind(*lease_id)
                .bind(req.j)
                .bind(req.j_sem)
                .bind(req.j_sem.map(|s| s * s))
                .bind(req.metrics.as_ref().map(json_string));
        }
        let rows = q.fetch_all(&mut self.conn).await?;
        let hits: BTreeMap<i64, (i64, i64)> = rows
            .into_iter()
            .map(|(id, study_id, number)| (id, (study_id, number)))
            .collect();
        if hits.is_empty() {
            return Ok(hits);
        }
        // The observations and the ended leases of the hits, in one call: ?1 is the time, ?2
        // the lease ids as a JSON array, then five parameters per observation.
        let won: Vec<&(i64, ResultRequest, Reply<ResultResponse>)> = bulk
            .iter()
            .filter(|(_, req, _)| hits.contains_key(&req.trial_id))
            .collect();
        let values = numbered_rows(won.len(), 3, 5, ", ?1");
        let sql = format!(
            "INSERT INTO observations (trial_id, study_id, lease_id, j, j_sem, created_ms) VALUES {};
             UPDATE leases SET ended_ms = ?1, outcome = 'succeeded' WHERE id IN (SELECT value FROM json_each(?2))",
            values
        );
        let lease_ids: Vec<i64> = won.iter().map(|(l, _, _)| *l).collect();
        let mut q = sqlx::query(&sql)
            .persistent(false)
            .bind(now)
            .bind(json_string(&lease_ids));
        for (lease_id, req, _) in &won {
            q = q
                .bind(req.trial_id)
                .bind(hits[&req.trial_id].0)
                .bind(*lease_id)
                .bind(req.j)
                .bind(req.j_sem);
        }
        q.execute(&mut self.conn).await?;
        Ok(hits)
    }

    /// Validate a result's extra artifacts (kind names, count, addresses uploaded); returns
    /// them as the JSON object the result's insert expands. Nothing is written here.
    async fn check_trial_artifacts(
        &mut self,
        artifacts: &BTreeMap<String, String>,
    ) -> HResult<String> {
        if artifacts.len() > MAX_TRIAL_ARTIFACTS {
            return Err(ApiError::validation(format!(
                "artifacts has {} entries, more than {MAX_TRIAL_ARTIFACTS}",
                artifacts.len()
            ))
            .into());
        }
        for (kind, sha) in artifacts {
            if !valid_artifact_kind(kind) {
                return Err(ApiError::validation(format!(
                    "artifact kind {:?} is not 1 to 32 of a-z, 0-9, '_', '-'",
                    kind.chars().take(40).collect::<String>()
                ))
                .into());
            }
            if RESERVED_ARTIFACT_KINDS.contains(&kind.as_str()) {
                return Err(ApiError::validation(format!(
                    "artifact kind {kind:?} is reserved: send it as checkpoint_sha256 / metrics_sha256"
                ))
                .into());
            }
            if !crate::artifacts::valid_sha(sha) {
                return Err(ApiError::validation(format!(
                    "artifact address of {kind:?} ({:?}) is not 64 lowercase hex digits",
                    sha.chars().take(70).collect::<String>()
                ))
                .into());
            }
        }
        let json = json_string(artifacts);
        if artifacts.is_empty() {
            return Ok(json);
        }
        // One query for all of them: the first kind whose address was never uploaded.
        let missing: Option<(String, String)> = sqlx::query_as(
            "SELECT j.key, j.value FROM json_each(?1) j WHERE NOT EXISTS (SELECT 1 FROM artifacts a WHERE a.sha256 = j.value) ORDER BY j.key LIMIT 1",
        )
        .bind(&json)
        .fetch_optional(&mut self.conn)
        .await?;
        if let Some((kind, sha)) = missing {
            return Err(ApiError::validation(format!(
                "artifact {sha} ({kind}) was not uploaded (PUT /v1/artifacts/{sha} first)"
            ))
            .into());
        }
        Ok(json)
    }

    async fn failure(&mut self, lease_id: i64, req: FailureRequest) -> HResult<TrialStateResponse> {
        config::check_text("reason", &req.reason, config::MAX_REASON_LEN)?;
        if req.infeasible && req.retryable {
            return Err(ApiError::validation(
                "a failure is either infeasible or retryable, not both",
            )
            .into());
        }
        let (study_id, number) = self.fence(lease_id, req.trial_id).await?;
        let retries = self.study(study_id)?.config.retries as i64;
        let (failures,): (i64,) = sqlx::query_as("SELECT failures FROM trials WHERE id = ?")
            .bind(req.trial_id)
            .fetch_one(&mut self.conn)
            .await?;
        let now = now_ms();
        let (state, outcome) = if req.infeasible {
            (
                TrialState::Infeasible,
                Some(Outcome::Infeasible {
                    reason: req.reason.clone(),
                }),
            )
        } else if req.retryable && failures < retries {
            (TrialState::Queued, None)
        } else {
            (
                TrialState::Failed,
                Some(Outcome::Failed {
                    reason: req.reason.clone(),
                }),
            )
        };
        let finished = if state == TrialState::Queued {
            None
        } else {
            Some(now)
        };
        let error = if state == TrialState::Queued {
            None
        } else {
            Some(req.reason.clone())
        };
        sqlx::query(
            "UPDATE trials SET state = ?, failures = failures + ?, error = COALESCE(?, error), finished_ms = ?, lease_expires_ms = NULL WHERE id = ?",
        )
        .bind(state.as_str())
        .bind(if req.infeasible { 0 } else { 1 })
        .bind(&error)
        .bind(finished)
        .bind(req.trial_id)
        .execute(&mut self.conn)
        .await?;
        let lease_outcome = if req.infeasible {
            "infeasible"
        } else {
            "failed"
        };
        sqlx::query("UPDATE leases SET ended_ms = ?, outcome = ? WHERE id = ?")
            .bind(now)
            .bind(lease_outcome)
            .bind(lease_id)
            .execute(&mut self.conn)
            .await?;
        let kind = match state {
            TrialState::Queued => "trial_requeued",
            TrialState::Infeasible => "trial_infeasible",
            _ => "trial_failed",
        };
        self.event(
            Some(study_id),
            Some(req.trial_id),
            kind,
            &format!("lease {lease_id}: {}", req.reason),
        )
        .await?;
        if let Some(s) = self.studies.get_mut(&study_id) {
            s.counts.running = s.counts.running.saturating_sub(1);
            s.counts.add(state, 1);
            if let Some(o) = outcome {
                s.tell(number, o);
            }
        }
        Ok(TrialStateResponse { trial_state: state })
    }

    async fn release(&mut self, lease_id: i64, req: ReleaseRequest) -> HResult<TrialStateResponse> {
        let (study_id, _) = self.fence(lease_id, req.trial_id).await?;
        let now = now_ms();
        sqlx::query("UPDATE trials SET state = 'queued', lease_expires_ms = NULL, progress_json = NULL WHERE id = ?").bind(req.trial_id).execute(&mut self.conn).await?;
        sqlx::query("UPDATE leases SET ended_ms = ?, outcome = 'released' WHERE id = ?")
            .bind(now)
            .bind(lease_id)
            .execute(&mut self.conn)
            .await?;
        self.event(
            Some(study_id),
            Some(req.trial_id),
            "lease_released",
            &format!("lease {lease_id} handed back by its worker"),
        )
        .await?;
        self.metrics.leases_released.fetch_add(1, Ordering::Relaxed);
        if let Some(s) = self.studies.get_mut(&study_id) {
            s.counts.running = s.counts.running.saturating_sub(1);
            s.counts.queued += 1;
        }
        Ok(TrialStateResponse {
            trial_state: TrialState::Queued,
        })
    }

    async fn artifact(&mut self, sha: String, size: u64) -> HResult<()> {
        sqlx::query("INSERT OR IGNORE INTO artifacts (sha256, size, created_ms) VALUES (?, ?, ?)")
            .bind(&sha)
            .bind(size as i64)
            .bind(now_ms())
            .execute(&mut self.conn)
            .await?;
        Ok(())
    }

    // ------------------------------------------------------------ periodic work

    /// Expired leases go back to the queue, or to `failed` after the study's retries.
    async fn reap(&mut self) -> HResult<()> {
        self.release_finished_resume_points().await?;
        let now = now_ms();
        let rows: Vec<(i64, i64, i64, String, Option<i64>, Option<String>)> = sqlx::query_as(
            "UPDATE trials SET failures = failures + 1,
                 state = CASE WHEN failures + 1 > (SELECT s.retries FROM studies s WHERE s.id = trials.study_id) THEN 'failed' ELSE 'queued' END,
                 error = CASE WHEN failures + 1 > (SELECT s.retries FROM studies s WHERE s.id = trials.study_id)
                              THEN 'lease expired ' || (failures + 1) || ' time(s); last worker ' || COALESCE(worker, '?') ELSE error END,
                 finished_ms = CASE WHEN failures + 1 > (SELECT s.retries FROM studies s WHERE s.id = trials.study_id) THEN ?1 ELSE finished_ms END,
                 lease_expires_ms = NULL, progress_json = NULL
             WHERE state = 'running' AND lease_expires_ms < ?1
             RETURNING id, study_id, number, state, lease_id, error",
        )
        .bind(now)
        .fetch_all(&mut self.conn)
        .await?;
        for (trial_id, study_id, number, state, lease_id, error) in rows {
            self.metrics.lease_expiries.fetch_add(1, Ordering::Relaxed);
            sqlx::query("UPDATE leases SET ended_ms = ?, outcome = 'expired' WHERE id = ?")
                .bind(now)
                .bind(lease_id)
                .execute(&mut self.conn)
                .await?;
            let failed = state == "failed";
            let msg = format!(
                "lease {} expired without a heartbeat; trial {}",
                lease_id.unwrap_or(0),
                if failed { "failed" } else { "requeued" }
            );
            self.event(Some(study_id), Some(trial_id), "lease_expired", &msg)
                .await?;
            tracing::warn!(trial_id, ?lease_id, failed, "lease expired");
            if let Some(s) = self.studies.get_mut(&study_id) {
                s.counts.running = s.counts.running.saturating_sub(1);
                if failed {
                    s.counts.failed += 1;
                    s.tell(
                        number,
                        Outcome::Failed {
                            reason: error.unwrap_or_default(),
                        },
                    );
                } else {
                    s.counts.queued += 1;
                }
            }
        }
        Ok(())
    }

    /// After every batch: complete finished studies, start background proposals.
    async fn maintain(&mut self) {
        let ids: Vec<i64> = self.studies.keys().copied().collect();
        for id in ids {
            let Some(s) = self.studies.get(&id) else {
                continue;
            };
            if s.state == StudyState::Active
                && s.n_trials() >= s.config.trial_budget
                && s.counts.queued == 0
                && s.counts.running == 0
                && s.in_flight.is_none()
            {
                let msg = format!(
                    "all {} trials finished ({} succeeded, {} failed, {} infeasible)",
                    s.n_trials(),
                    s.counts.succeeded,
                    s.counts.failed,
                    s.counts.infeasible
                );
                if let Err(e) = self.set_study_state(id, StudyState::Completed, &msg).await {
                    self.poison(e);
                    return;
                }
                continue;
            }
            let s = self.studies.get_mut(&id).expect("listed");
            if s.state == StudyState::Active
                && s.stalled.is_none()
                && s.n_observed() > s.config.optimizer.max_model_points as u64
            {
                s.stalled = Some(format!(
                    "more than max_model_points = {} observations",
                    s.config.optimizer.max_model_points
                ));
            }
            if s.config.optimizer.prefetch == 0
                || !self.can_propose(self.studies.get(&id).expect("listed"))
            {
                continue;
            }
            let s = self.studies.get_mut(&id).expect("listed");
            let snapshot = s.bo.clone();
            let base_len = snapshot.trials().len();
            s.in_flight = Some(InFlight {
                tells: Vec::new(),
                conflict: false,
            });
            let tx = self.tx.clone();
            tokio::spawn(async move {
                let t0 = Instant::now();
                let joined = tokio::task::spawn_blocking(move || {
                    let mut st = snapshot;
                    st.ask(1)
                        .map_err(|e| e.to_string())
                        .and_then(|mut v| v.pop().ok_or_else(|| "ask returned nothing".to_string()))
                        .map(|p| (Box::new(st), p))
                })
                .await;
                let result = joined.unwrap_or_else(|e| Err(format!("proposal task panicked: {e}")));
                let _ = tx
                    .send(Cmd::ProposalDone {
                        study_id: id,
                        base_len,
                        result,
                        secs: t0.elapsed().as_secs_f64(),
                    })
                    .await;
            });
        }
    }

    async fn insert_proposal(
        &mut self,
        study_id: i64,
        number: i64,
        p: &Proposal,
        hyper: Option<&skate_bo::GpHyper>,
    ) -> Result<i64, sqlx::Error> {
        let (tid,): (i64,) = sqlx::query_as(
            "INSERT INTO trials (study_id, number, source, priority, design_json, proposal_json, state, created_ms) VALUES (?, ?, 'optimizer', 0, ?, ?, 'queued', ?) RETURNING id",
        )
        .bind(study_id)
        .bind(number)
        .bind(json_string(&p.design))
        .bind(json_string(&p.kind))
        .bind(now_ms())
        .fetch_one(&mut self.conn)
        .await?;
        sqlx::query("UPDATE studies SET warm_hyper_json = ?, updated_ms = ? WHERE id = ?")
            .bind(hyper.map(json_string))
            .bind(now_ms())
            .bind(study_id)
            .execute(&mut self.conn)
            .await?;
        let kind = serde_json::to_value(&p.kind).unwrap_or(Value::Null);
        self.event(
            Some(study_id),
            Some(tid),
            "proposal",
            &format!("trial #{number} design {:?} ({kind})", p.design),
        )
        .await?;
        Ok(tid)
    }

    async fn proposal_done(
        &mut self,
        study_id: i64,
        base_len: usize,
        result: Result<(Box<Study>, Proposal), String>,
        secs: f64,
    ) -> HResult<()> {
        let Some(s) = self.studies.get_mut(&study_id) else {
            return Ok(());
        };
        let Some(flight) = s.in_flight.take() else {
            return Ok(());
        };
        s.last_proposal_secs = secs;
        let (mut new, p) = match result {
            Ok(v) => v,
            Err(e) => {
                tracing::error!(study_id, error = %e, "proposal failed");
                s.stalled = Some(format!("the optimizer failed: {e}"));
                let msg = format!("proposal failed: {e}");
                self.event(Some(study_id), None, "proposal_failed", &msg)
                    .await?;
                return Ok(());
            }
        };
        if flight.conflict || s.state != StudyState::Active || s.bo.trials().len() != base_len {
            self.metrics
                .proposals_discarded
                .fetch_add(1, Ordering::Relaxed);
            return Ok(());
        }
        for (id, o) in flight.tells {
            if let Err(e) = new.tell(id, o) {
                tracing::error!(study_id, error = %e, "replaying a tell on the proposal state failed; proposal discarded");
                self.metrics
                    .proposals_discarded
                    .fetch_add(1, Ordering::Relaxed);
                return Ok(());
            }
        }
        let hyper = new.last_hyper().cloned();
        self.insert_proposal(study_id, base_len as i64, &p, hyper.as_ref())
            .await?;
        self.metrics.observe_proposal(secs);
        let s = self.studies.get_mut(&study_id).expect("present");
        s.bo = *new;
        s.counts.queued += 1;
        Ok(())
    }

    /// Compute a proposal inside the current request (studies with prefetch = 0).
    async fn propose_inline(&mut self, study_id: i64) -> HResult<()> {
        let s = self.studies.get_mut(&study_id).expect("caller checked");
        let t0 = Instant::now();
        let mut next = s.bo.clone();
        let r = tokio::task::block_in_place(|| next.ask(1));
        let secs = t0.elapsed().as_secs_f64();
        s.last_proposal_secs = secs;
        let p = match r.map(|mut v| v.pop()) {
            Ok(Some(p)) => p,
            other => {
                let e = format!("{other:?}");
                s.stalled = Some(format!("the optimizer failed: {e}"));
                self.event(Some(study_id), None, "proposal_failed", &e)
                    .await?;
                return Ok(());
            }
        };
        let number = s.bo.trials().len() as i64;
        let hyper = next.last_hyper().cloned();
        self.insert_proposal(study_id, number, &p, hyper.as_ref())
            .await?;
        self.metrics.observe_proposal(secs);
        let s = self.studies.get_mut(&study_id).expect("present");
        s.bo = next;
        s.counts.queued += 1;
        Ok(())
    }
}

/// Answer a command that could not run because its batch failed.
/// The checks of a result that need no database: a failing one is answered with a 4xx.
fn check_result_fields(req: &ResultRequest) -> Result<(), ApiError> {
    if !req.j.is_finite() {
        return Err(ApiError::validation(format!(
            "j must be finite, got {}",
            req.j
        )));
    }
    if let Some(s) = req.j_sem {
        if !(s.is_finite() && s >= 0.0) {
            return Err(ApiError::validation(format!(
                "j_sem must be finite and >= 0, got {s}"
            )));
        }
    }
    if let Some(m) = &req.metrics {
        config::check_json_size("metrics", m)?;
    }
    Ok(())
}

/// `rows` rows of a `VALUES` list with numbered parameters, `width` per row from `?first` on,
/// each followed by `tail`: `numbered_rows(2, 3, 2, "")` is `"(?3, ?4), (?5, ?6)"`. Numbered,
/// not `?`, so the statements that follow can reuse `?1`.
fn numbered_rows(rows: usize, first: usize, width: usize, tail: &str) -> String {
    (0..rows)
        .map(|r| {
            let params: Vec<String> = (0..width)
                .map(|c| format!("?{}", first + r * width + c))
                .collect();
            format!("({}{tail})", params.join(", "))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// A lease request the one-by-one path would not refuse outright: [`Writer::bulk_leases`] can
/// serve it.
fn is_plain_lease(req: &LeaseRequest) -> bool {
    !req.kinds.is_empty() && config::check_name("worker", &req.worker).is_ok()
}

/// A valid result that names no artifacts: [`Writer::bulk_results`] can write it.
fn is_plain_result(req: &ResultRequest) -> bool {
    req.checkpoint_sha256.is_none()
        && req.metrics_sha256.is_none()
        && req.artifacts.is_empty()
        && check_result_fields(req).is_ok()
}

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
        Cmd::Lease { reply, .. } => drop(reply.send(e())),
        Cmd::Heartbeat { reply, .. } => drop(reply.send(e())),
        Cmd::Result { reply, .. } => drop(reply.send(e())),
        Cmd::Failure { reply, .. } => drop(reply.send(e())),
        Cmd::Release { reply, .. } => drop(reply.send(e())),
        Cmd::Artifact { reply, .. } => drop(reply.send(e())),
        Cmd::Tick | Cmd::ProposalDone { .. } => {}
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn numbered_rows_number_their_parameters_in_order() {
        assert_eq!(super::numbered_rows(2, 3, 2, ""), "(?3, ?4), (?5, ?6)");
        assert_eq!(super::numbered_rows(1, 3, 2, ", ?1"), "(?3, ?4, ?1)");
    }
}
