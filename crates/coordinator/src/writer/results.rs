//! Finishing a trial: results, failures, their checks (fields, uploaded artifacts, a result's
//! extra artifacts), and the command that records an uploaded artifact.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;

use skate_bo::Outcome;

use super::{HResult, Writer, json_string};
use crate::api::*;
use crate::config;
use crate::db::now_ms;
use crate::error::ApiError;

impl Writer {
    /// A 422 unless `sha` is an address and its artifact was uploaded (`what` names it).
    pub(super) async fn check_uploaded(&mut self, what: &str, sha: &str) -> HResult<()> {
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

    pub(super) async fn result(
        &mut self,
        lease_id: i64,
        req: ResultRequest,
    ) -> HResult<ResultResponse> {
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
    pub(super) fn accepted(&mut self, study_id: i64, number: i64, j: f64, noise_var: Option<f64>) {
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

    pub(super) async fn failure(
        &mut self,
        lease_id: i64,
        req: FailureRequest,
    ) -> HResult<TrialStateResponse> {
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

    pub(super) async fn artifact(&mut self, sha: String, size: u64) -> HResult<()> {
        sqlx::query("INSERT OR IGNORE INTO artifacts (sha256, size, created_ms) VALUES (?, ?, ?)")
            .bind(&sha)
            .bind(size as i64)
            .bind(now_ms())
            .execute(&mut self.conn)
            .await?;
        Ok(())
    }
}

/// The checks of a result that need no database: a failing one is answered with a 4xx.
pub(super) fn check_result_fields(req: &ResultRequest) -> Result<(), ApiError> {
    skate_bo::optimizer::check_reported(req.j, req.j_sem).map_err(|e| match e {
        skate_bo::BoError::InvalidStandardError { .. } => {
            ApiError::validation(format!("j_sem: {e}"))
        }
        e => ApiError::validation(format!("j: {e}")),
    })?;
    if let Some(m) = &req.metrics {
        config::check_json_size("metrics", m)?;
    }
    Ok(())
}
