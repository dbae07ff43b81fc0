//! Study commands: create a study, pause / resume / cancel it, enqueue designs.

use skate_bo::Study;

use super::{HResult, StudyAction, StudyRt, Writer, json_string};
use crate::api::*;
use crate::config::{self, ValidStudy};
use crate::db::now_ms;
use crate::error::ApiError;

impl Writer {
    pub(super) async fn create_study(&mut self, v: ValidStudy) -> HResult<i64> {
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
                confirmation: None,
            },
        );
        Ok(id)
    }

    pub(super) async fn set_study_state(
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

    pub(super) async fn study_action(
        &mut self,
        id: i64,
        action: StudyAction,
    ) -> HResult<StudyState> {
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

    pub(super) async fn enqueue(
        &mut self,
        id: i64,
        req: EnqueueRequest,
    ) -> HResult<EnqueueResponse> {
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
}
