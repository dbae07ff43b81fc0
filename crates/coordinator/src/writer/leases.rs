//! The lease state machine: the atomic claim and the lease answer (or why there is no work),
//! heartbeats, releases, the fence every finishing call passes, and checkpoints as resume points
//! with the release of the artifacts they supersede.

use std::sync::atomic::Ordering;

use super::{HResult, Writer, json_string};
use crate::api::*;
use crate::config;
use crate::db::now_ms;
use crate::error::ApiError;

impl Writer {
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

    pub(super) async fn lease(&mut self, req: LeaseRequest) -> HResult<LeaseResponse> {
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
    pub(super) async fn granted(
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

    pub(super) async fn heartbeat(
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
    pub(super) fn delete_released(&self, shas: Vec<String>) {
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
    pub(super) async fn release_finished_resume_points(&mut self) -> HResult<()> {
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
    pub(super) async fn fence(&mut self, lease_id: i64, trial_id: i64) -> HResult<(i64, i64)> {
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

    pub(super) async fn release(
        &mut self,
        lease_id: i64,
        req: ReleaseRequest,
    ) -> HResult<TrialStateResponse> {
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
}
