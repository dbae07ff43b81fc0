//! Periodic work and proposal scheduling: reaping expired leases, completing finished studies,
//! background proposals and their return, and inline proposals (prefetch = 0).

use std::sync::atomic::Ordering;
use std::time::Instant;

use serde_json::Value;
use skate_bo::{Outcome, Proposal, Study};

use super::{Cmd, HErr, HResult, InFlight, StudyRt, Writer, json_string};
use crate::api::*;
use crate::db::now_ms;

impl Writer {
    /// Whether the optimizer should add a trial to this study now.
    pub(super) fn can_propose(&self, s: &StudyRt) -> bool {
        s.state == StudyState::Active
            && s.in_flight.is_none()
            && s.stalled.is_none()
            && s.n_trials() < s.config.trial_budget
            && s.counts.queued < s.config.optimizer.prefetch.max(1) as u64
            && s.counts.running < s.config.max_parallel
            && s.n_observed() <= s.config.optimizer.max_model_points as u64
    }

    /// Expired leases go back to the queue, or to `failed` after the study's retries.
    pub(super) async fn reap(&mut self) -> HResult<()> {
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
    pub(super) async fn maintain(&mut self) {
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
                let confirm = s.config.confirmation.filter(|_| s.confirmation.is_none());
                if let Some(req) = confirm {
                    match self.confirm(id, req).await {
                        Ok(c) => {
                            tracing::info!(study = id, designs = ?c.designs, seeds = c.seeds, "confirmation phase started");
                            continue;
                        }
                        Err(HErr::Db(e)) => {
                            self.poison(e);
                            return;
                        }
                        Err(HErr::Api(e)) => {
                            tracing::warn!(study = id, error = %e.message, "no confirmation phase: the study completes without one");
                        }
                    }
                }
                let s = self.studies.get(&id).expect("listed");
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

    pub(super) async fn proposal_done(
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
    pub(super) async fn propose_inline(&mut self, study_id: i64) -> HResult<()> {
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
