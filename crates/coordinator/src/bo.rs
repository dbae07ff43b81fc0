//! The optimizer state of a study, rebuilt from the database.
//!
//! A `skate_bo::Study` is plain data: its config, its trial list, the number of `ask` calls and
//! the warm-start hyperparameters. The coordinator keeps one live `Study` per study in the
//! writer and stores it *normalized*: trial `number` n of the study is optimizer trial n, its
//! status follows from the trial's state (`queued`/`running`/`cancelled` = pending,
//! `succeeded` = completed with the stored J and noise variance, `infeasible`, `failed` with
//! the stored reason), `asks` is the number of optimizer-sourced trials (each proposal is one
//! `ask(1)`; the optimizer's own retries are disabled), and the hyperparameters are a column.
//! Rebuilding therefore reproduces the live state exactly (tested), without rewriting a
//! growing JSON blob on every result (ray #30861: resume must not lose optimizer state).

use skate_bo::{GpHyper, Study, Trial, TrialStatus};
use sqlx::SqliteConnection;

use crate::api::{TrialSource, TrialState};
use crate::error::StartError;

/// One trial row as the optimizer sees it.
#[derive(Debug, sqlx::FromRow)]
pub struct BoRow {
    pub number: i64,
    pub source: String,
    pub design_json: String,
    pub state: String,
    pub j: Option<f64>,
    pub noise_var: Option<f64>,
    pub error: Option<String>,
}

/// The optimizer status a trial row stands for.
pub fn status_of(
    state: TrialState,
    j: Option<f64>,
    noise_var: Option<f64>,
    error: Option<String>,
) -> Result<(TrialStatus, Vec<String>), String> {
    Ok(match state {
        TrialState::Queued | TrialState::Running | TrialState::Cancelled => {
            (TrialStatus::Pending, vec![])
        }
        TrialState::Succeeded => (
            TrialStatus::Completed {
                value: j.ok_or("succeeded trial without J")?,
                noise_var,
            },
            vec![],
        ),
        TrialState::Infeasible => (
            TrialStatus::Infeasible {
                reason: error.unwrap_or_default(),
            },
            vec![],
        ),
        TrialState::Failed => {
            let reason = error.unwrap_or_default();
            (
                TrialStatus::Failed {
                    reason: reason.clone(),
                    retry: false,
                },
                vec![reason],
            )
        }
    })
}

/// Build the `Study` from its parts.
pub fn assemble(
    config: skate_bo::StudyConfig,
    rows: Vec<BoRow>,
    warm_hyper: Option<GpHyper>,
) -> Result<Study, String> {
    let mut trials = Vec::with_capacity(rows.len());
    let mut asks = 0u64;
    for (i, r) in rows.into_iter().enumerate() {
        if r.number != i as i64 {
            return Err(format!(
                "trial numbers are not dense: expected {i}, found {}",
                r.number
            ));
        }
        let state = TrialState::parse(&r.state)
            .ok_or_else(|| format!("unknown trial state {}", r.state))?;
        if TrialSource::parse(&r.source) == Some(TrialSource::Optimizer) {
            asks += 1;
        }
        let design: Vec<f64> = serde_json::from_str(&r.design_json)
            .map_err(|e| format!("design of trial {i}: {e}"))?;
        let (status, failure_log) = status_of(state, r.j, r.noise_var, r.error)?;
        trials.push(Trial {
            id: i as u64,
            design,
            status,
            attempts: 1,
            failure_log,
        });
    }
    Study::from_parts(config, trials, asks, warm_hyper).map_err(|e| e.to_string())
}

/// Load a study's optimizer state through any connection (the writer at start, a read
/// connection for the GP queries).
pub async fn load(conn: &mut SqliteConnection, study_id: i64) -> Result<Study, StartError> {
    let (bo_json, hyper_json): (String, Option<String>) =
        sqlx::query_as("SELECT bo_config_json, warm_hyper_json FROM studies WHERE id = ?")
            .bind(study_id)
            .fetch_one(&mut *conn)
            .await?;
    let config: skate_bo::StudyConfig = serde_json::from_str(&bo_json)
        .map_err(|e| StartError::Corrupt(format!("study {study_id} optimizer config: {e}")))?;
    let hyper: Option<GpHyper> =
        match hyper_json {
            Some(h) => Some(serde_json::from_str(&h).map_err(|e| {
                StartError::Corrupt(format!("study {study_id} hyperparameters: {e}"))
            })?),
            None => None,
        };
    let rows: Vec<BoRow> = sqlx::query_as("SELECT number, source, design_json, state, j, noise_var, error FROM trials WHERE study_id = ? ORDER BY number")
        .bind(study_id)
        .fetch_all(&mut *conn)
        .await?;
    assemble(config, rows, hyper).map_err(|e| StartError::Corrupt(format!("study {study_id}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use skate_bo::{Outcome, StudyConfig};

    /// The normalized form reproduces a live study exactly, including after GP proposals.
    #[test]
    fn assemble_reproduces_live_state() {
        let mut cfg = StudyConfig::new(vec![(0.0, 1.0)], 3);
        cfg.failure.max_retries = 0;
        let mut live = Study::new(cfg.clone()).unwrap();
        let mut rows = Vec::new();
        let enq = live.add_pending(&[0.5]).unwrap();
        rows.push((enq, "enqueued", vec![0.5]));
        for _ in 0..8 {
            let p = live.ask(1).unwrap().remove(0);
            rows.push((p.trial_id, "optimizer", p.design.clone()));
        }
        let mut states = vec![("queued", None, None, None); rows.len()];
        for (i, (id, _, d)) in rows.iter().enumerate() {
            match i % 4 {
                0 => {
                    let j = skate_bo::testfns::forrester(d);
                    live.tell(
                        *id,
                        Outcome::Completed {
                            value: j,
                            noise_var: Some(0.01),
                        },
                    )
                    .unwrap();
                    states[i] = ("succeeded", Some(j), Some(0.01), None);
                }
                1 => {
                    live.tell(
                        *id,
                        Outcome::Failed {
                            reason: "boom".into(),
                        },
                    )
                    .unwrap();
                    states[i] = ("failed", None, None, Some("boom".to_string()));
                }
                2 => {
                    live.tell(
                        *id,
                        Outcome::Infeasible {
                            reason: "fell".into(),
                        },
                    )
                    .unwrap();
                    states[i] = ("infeasible", None, None, Some("fell".to_string()));
                }
                _ => {}
            }
        }
        // A model-based proposal so the warm-start hyperparameters exist.
        let p = live.ask(1).unwrap().remove(0);
        rows.push((p.trial_id, "optimizer", p.design.clone()));
        states.push(("running", None, None, None));
        let db_rows: Vec<BoRow> = rows
            .iter()
            .zip(&states)
            .map(|((id, src, d), (st, j, nv, err))| BoRow {
                number: *id as i64,
                source: src.to_string(),
                design_json: serde_json::to_string(d).unwrap(),
                state: st.to_string(),
                j: *j,
                noise_var: *nv,
                error: err.clone(),
            })
            .collect();
        let rebuilt = assemble(cfg, db_rows, live.last_hyper().cloned()).unwrap();
        assert_eq!(rebuilt, live);
        assert_eq!(rebuilt.asks(), 9);
        // And it proposes the same next design.
        let (mut a, mut b) = (rebuilt, live);
        assert_eq!(a.ask(1).unwrap(), b.ask(1).unwrap());
    }
}
