//! The confirmation phase: the study's best evaluated designs by the GP's posterior mean,
//! enqueued again with other seeds, once per study.

use super::{HResult, Writer, json_string};
use crate::api::*;
use crate::config;
use crate::db::now_ms;
use crate::error::ApiError;

impl Writer {
    pub(super) async fn confirm(&mut self, id: i64, req: ConfirmRequest) -> HResult<Confirmation> {
        config::check_confirm("confirm", &req)?;
        let s = self.study(id)?;
        if s.state.is_terminal() {
            return Err(ApiError::conflict(
                "study_finished",
                format!(
                    "study {id} is {}: it has no confirmation phase to start",
                    s.state.as_str()
                ),
            )
            .into());
        }
        if let Some(c) = &s.confirmation {
            return Err(ApiError::conflict(
                "already_confirmed",
                format!(
                    "study {id} started its confirmation phase at {} ms ({} designs x {} seeds)",
                    c.started_ms,
                    c.designs.len(),
                    c.seeds
                ),
            )
            .into());
        }
        // A fit on the study's observations: milliseconds at the sizes a confirmation is for.
        let recs = s.bo.recommend(req.top_k as usize).map_err(|e| {
            ApiError::conflict("no_model", format!("study {id}: the GP fit failed: {e}"))
        })?;
        if recs.is_empty() {
            return Err(ApiError::conflict(
                "no_model",
                format!("study {id} has no completed trial to confirm"),
            )
            .into());
        }
        let designs: Vec<Vec<f64>> = recs.into_iter().map(|r| r.design).collect();
        let runs: Vec<Vec<f64>> = designs
            .iter()
            .flat_map(|d| std::iter::repeat_n(d.clone(), req.seeds as usize))
            .collect();
        let enq = self
            .enqueue(
                id,
                EnqueueRequest {
                    designs: runs,
                    note: Some(format!(
                        "(confirmation: top {} designs x {} seeds)",
                        designs.len(),
                        req.seeds
                    )),
                },
            )
            .await?;
        let c = Confirmation {
            top_k: req.top_k,
            seeds: req.seeds,
            designs,
            trial_ids: enq.trial_ids,
            started_ms: now_ms(),
        };
        sqlx::query("UPDATE studies SET confirmation_json = ?, updated_ms = ? WHERE id = ?")
            .bind(json_string(&c))
            .bind(c.started_ms)
            .bind(id)
            .execute(&mut self.conn)
            .await?;
        self.event(
            Some(id),
            c.trial_ids.first().copied(),
            "confirmation_started",
            &format!(
                "confirmation phase: {} design(s) x {} seed(s): {:?}",
                c.designs.len(),
                c.seeds,
                c.designs
            ),
        )
        .await?;
        if let Some(s) = self.studies.get_mut(&id) {
            s.confirmation = Some(c.clone());
        }
        Ok(c)
    }
}
