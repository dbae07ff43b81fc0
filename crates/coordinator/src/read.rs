//! Read-only queries, served from the read pool so a dashboard never waits for (or blocks) the
//! writer. GP-based answers (predicted ranking, posterior) rebuild the optimizer state from the
//! rows, fit once and are cached until the study's set of finished trials changes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use serde_json::Value;
use skate_bo::{Gp, PredictedBest, Study, TrialStatus};
use sqlx::SqlitePool;

use crate::api::*;
use crate::bo;
use crate::config::StudyConfig;
use crate::error::ApiError;

#[derive(sqlx::FromRow)]
struct StudyRow {
    id: i64,
    name: String,
    state: String,
    objective_kind: String,
    config_json: String,
    trial_budget: i64,
    max_parallel: i64,
    created_ms: i64,
    updated_ms: i64,
}

#[derive(sqlx::FromRow)]
struct TrialRow {
    id: i64,
    study_id: i64,
    number: i64,
    source: String,
    state: String,
    design_json: String,
    proposal_json: Option<String>,
    attempts: i64,
    failures: i64,
    worker: Option<String>,
    progress_json: Option<String>,
    j: Option<f64>,
    j_sem: Option<f64>,
    result_json: Option<String>,
    checkpoint_sha: Option<String>,
    metrics_sha: Option<String>,
    error: Option<String>,
    created_ms: i64,
    started_ms: Option<i64>,
    finished_ms: Option<i64>,
    resume_json: Option<String>,
}

const TRIAL_COLS: &str = "id, study_id, number, source, state, design_json, proposal_json, attempts, failures, worker, progress_json, j, j_sem, result_json, checkpoint_sha, metrics_sha, error, created_ms, started_ms, finished_ms, resume_json";

fn parse_json(s: Option<String>) -> Option<Value> {
    s.and_then(|s| serde_json::from_str(&s).ok())
}

fn corrupt(what: &str) -> ApiError {
    ApiError::internal(format!("stored {what} does not parse"))
}

/// Every artifact of a trial by kind: its checkpoint and metrics columns and its
/// `trial_artifacts` rows, sorted by kind.
fn artifact_list(
    trial_id: i64,
    checkpoint: Option<&str>,
    metrics: Option<&str>,
    extra: Vec<(String, String)>,
) -> Vec<TrialArtifact> {
    let mut out: Vec<TrialArtifact> = [("checkpoint", checkpoint), ("metrics", metrics)]
        .into_iter()
        .filter_map(|(k, sha)| sha.map(|sha| TrialArtifact::new(trial_id, k, sha)))
        .chain(
            extra
                .iter()
                .map(|(k, sha)| TrialArtifact::new(trial_id, k, sha)),
        )
        .collect();
    out.sort_by(|a, b| a.kind.cmp(&b.kind));
    out
}

impl TrialRow {
    fn view(self, extra: Vec<(String, String)>) -> Result<TrialView, ApiError> {
        let artifacts = artifact_list(
            self.id,
            self.checkpoint_sha.as_deref(),
            self.metrics_sha.as_deref(),
            extra,
        );
        let result = parse_json(self.result_json);
        // a finished trial's spans are in its result; a running one's are its resume point's
        let attempt_iterations = result
            .as_ref()
            .and_then(|r| serde_json::from_value(r.get("attempt_iterations")?.clone()).ok())
            .or_else(|| {
                self.resume_json
                    .as_deref()
                    .and_then(|r| serde_json::from_str::<crate::api::ResumePoint>(r).ok())
                    .map(|r| r.attempts)
            })
            .unwrap_or_default();
        Ok(TrialView {
            id: self.id,
            study_id: self.study_id,
            number: self.number,
            source: TrialSource::parse(&self.source).ok_or_else(|| corrupt("trial source"))?,
            state: TrialState::parse(&self.state).ok_or_else(|| corrupt("trial state"))?,
            design: serde_json::from_str(&self.design_json).map_err(|_| corrupt("design"))?,
            proposal: parse_json(self.proposal_json),
            attempts: self.attempts,
            failures: self.failures,
            worker: self.worker,
            progress: parse_json(self.progress_json),
            j: self.j,
            j_sem: self.j_sem,
            result,
            checkpoint_sha256: self.checkpoint_sha,
            metrics_sha256: self.metrics_sha,
            artifacts,
            error: self.error,
            created_ms: self.created_ms,
            started_ms: self.started_ms,
            finished_ms: self.finished_ms,
            attempt_iterations,
        })
    }
}

/// A fitted model of a study at a given set of finished trials.
struct Model {
    study: Study,
    gp: Option<Gp>,
    best: Option<PredictedBest>,
    note: Option<String>,
}

#[derive(Clone)]
pub struct Reader {
    pool: SqlitePool,
    cache: Arc<Mutex<HashMap<i64, (u64, Arc<Model>)>>>,
    max_model_points: usize,
}

impl Reader {
    pub fn new(pool: SqlitePool) -> Self {
        Self {
            pool,
            cache: Arc::default(),
            max_model_points: 3000,
        }
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    pub async fn health(&self) -> Result<(), ApiError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    async fn counts(&self, study: Option<i64>) -> Result<HashMap<i64, TrialCounts>, ApiError> {
        let rows: Vec<(i64, String, i64)> = sqlx::query_as("SELECT study_id, state, COUNT(*) FROM trials WHERE (?1 IS NULL OR study_id = ?1) GROUP BY study_id, state")
            .bind(study)
            .fetch_all(&self.pool)
            .await?;
        let mut out: HashMap<i64, TrialCounts> = HashMap::new();
        for (sid, st, n) in rows {
            if let Some(st) = TrialState::parse(&st) {
                out.entry(sid).or_default().add(st, n as u64);
            }
        }
        Ok(out)
    }

    fn summary(
        row: &StudyRow,
        counts: TrialCounts,
        best: Option<f64>,
    ) -> Result<StudySummary, ApiError> {
        let cfg: StudyConfig =
            serde_json::from_str(&row.config_json).map_err(|_| corrupt("study config"))?;
        let dim = cfg.clone().validate().map(|v| v.bounds.len()).unwrap_or(0);
        Ok(StudySummary {
            id: row.id,
            name: row.name.clone(),
            state: StudyState::parse(&row.state).ok_or_else(|| corrupt("study state"))?,
            objective: if row.objective_kind == "rl" {
                ObjectiveKind::Rl
            } else {
                ObjectiveKind::Analytic
            },
            dim,
            trial_budget: row.trial_budget as u64,
            max_parallel: row.max_parallel as u64,
            counts,
            best_j: best,
            created_ms: row.created_ms,
            updated_ms: row.updated_ms,
        })
    }

    pub async fn list_studies(&self) -> Result<Vec<StudySummary>, ApiError> {
        let rows: Vec<StudyRow> = sqlx::query_as("SELECT id, name, state, objective_kind, config_json, trial_budget, max_parallel, created_ms, updated_ms FROM studies ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        let mut counts = self.counts(None).await?;
        let best: HashMap<i64, f64> = sqlx::query_as::<_, (i64, f64)>(
            "SELECT study_id, MIN(j) FROM observations GROUP BY study_id",
        )
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .collect();
        rows.iter()
            .map(|r| {
                Self::summary(
                    r,
                    counts.remove(&r.id).unwrap_or_default(),
                    best.get(&r.id).copied(),
                )
            })
            .collect()
    }

    async fn study_row(&self, id: i64) -> Result<StudyRow, ApiError> {
        sqlx::query_as("SELECT id, name, state, objective_kind, config_json, trial_budget, max_parallel, created_ms, updated_ms FROM studies WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| ApiError::not_found(format!("no study with id {id}")))
    }

    pub async fn study(&self, id: i64) -> Result<StudyDetail, ApiError> {
        let row = self.study_row(id).await?;
        let counts = self.counts(Some(id)).await?.remove(&id).unwrap_or_default();
        let best_observed = self.observed_ranking(id, 1).await?.into_iter().next();
        let summary = Self::summary(&row, counts, best_observed.as_ref().map(|b| b.j))?;
        let config = serde_json::from_str(&row.config_json).map_err(|_| corrupt("study config"))?;
        Ok(StudyDetail {
            summary,
            config,
            best_observed,
        })
    }

    pub async fn trials(
        &self,
        study: i64,
        state: Option<TrialState>,
        limit: u32,
        offset: u32,
    ) -> Result<TrialList, ApiError> {
        self.study_row(study).await?;
        let st = state.map(|s| s.as_str());
        let rows: Vec<TrialRow> = sqlx::query_as(&format!("SELECT {TRIAL_COLS} FROM trials WHERE study_id = ?1 AND (?2 IS NULL OR state = ?2) ORDER BY number LIMIT ?3 OFFSET ?4"))
            .bind(study)
            .bind(st)
            .bind(limit as i64)
            .bind(offset as i64)
            .fetch_all(&self.pool)
            .await?;
        let (total,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM trials WHERE study_id = ?1 AND (?2 IS NULL OR state = ?2)",
        )
        .bind(study)
        .bind(st)
        .fetch_one(&self.pool)
        .await?;
        let mut extra = self.study_trial_artifacts(study).await?;
        Ok(TrialList {
            trials: rows
                .into_iter()
                .map(|r| {
                    let e = extra.remove(&r.id).unwrap_or_default();
                    r.view(e)
                })
                .collect::<Result<_, _>>()?,
            total: total as u64,
        })
    }

    /// The extra artifacts (kind, sha256) of every trial of a study, by trial id (one query,
    /// no IN-list of ids).
    async fn study_trial_artifacts(
        &self,
        study: i64,
    ) -> Result<HashMap<i64, Vec<(String, String)>>, ApiError> {
        let rows: Vec<(i64, String, String)> = sqlx::query_as(
            "SELECT a.trial_id, a.kind, a.sha256 FROM trial_artifacts a JOIN trials t ON t.id = a.trial_id WHERE t.study_id = ? ORDER BY a.trial_id, a.kind",
        )
        .bind(study)
        .fetch_all(&self.pool)
        .await?;
        let mut out: HashMap<i64, Vec<(String, String)>> = HashMap::new();
        for (tid, kind, sha) in rows {
            out.entry(tid).or_default().push((kind, sha));
        }
        Ok(out)
    }

    async fn trial_extra_artifacts(
        &self,
        trial_id: i64,
    ) -> Result<Vec<(String, String)>, ApiError> {
        Ok(sqlx::query_as(
            "SELECT kind, sha256 FROM trial_artifacts WHERE trial_id = ? ORDER BY kind",
        )
        .bind(trial_id)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn trial(&self, id: i64) -> Result<TrialView, ApiError> {
        let row: TrialRow =
            sqlx::query_as(&format!("SELECT {TRIAL_COLS} FROM trials WHERE id = ?"))
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
                .ok_or_else(|| ApiError::not_found(format!("no trial with id {id}")))?;
        let extra = self.trial_extra_artifacts(id).await?;
        row.view(extra)
    }

    pub async fn events(
        &self,
        study: Option<i64>,
        after: i64,
        limit: u32,
    ) -> Result<Vec<EventView>, ApiError> {
        if let Some(s) = study {
            self.study_row(s).await?;
        }
        let rows: Vec<(i64, Option<i64>, Option<i64>, String, String, i64)> =
            sqlx::query_as("SELECT id, study_id, trial_id, kind, message, at_ms FROM events WHERE (?1 IS NULL OR study_id = ?1) AND id > ?2 ORDER BY id LIMIT ?3")
                .bind(study)
                .bind(after)
                .bind(limit as i64)
                .fetch_all(&self.pool)
                .await?;
        Ok(rows
            .into_iter()
            .map(|(id, study_id, trial_id, kind, message, at_ms)| EventView {
                id,
                study_id,
                trial_id,
                kind,
                message,
                at_ms,
            })
            .collect())
    }

    /// Trials and study state counts for the metrics endpoint.
    pub async fn metric_counts(&self) -> Result<(Vec<(String, String, i64)>, i64), ApiError> {
        let rows: Vec<(String, String, i64)> =
            sqlx::query_as("SELECT s.state, t.state, COUNT(*) FROM trials t JOIN studies s ON s.id = t.study_id GROUP BY s.state, t.state").fetch_all(&self.pool).await?;
        let running = rows.iter().filter(|r| r.1 == "running").map(|r| r.2).sum();
        Ok((rows, running))
    }

    /// Sha of a trial's artifact of a kind: `checkpoint` (also called `policy`) and `metrics`
    /// from the trial's columns, any other kind from the result's `artifacts` map.
    pub async fn trial_artifact(&self, trial_id: i64, kind: &str) -> Result<String, ApiError> {
        if !valid_artifact_kind(kind) {
            return Err(ApiError::bad_request(
                "invalid_path",
                format!(
                    "artifact kind {:?} is not 1 to 32 of a-z, 0-9, '_', '-'",
                    kind.chars().take(40).collect::<String>()
                ),
            ));
        }
        let row: Option<(Option<String>, Option<String>)> =
            sqlx::query_as("SELECT checkpoint_sha, metrics_sha FROM trials WHERE id = ?")
                .bind(trial_id)
                .fetch_optional(&self.pool)
                .await?;
        let Some((checkpoint, metrics)) = row else {
            return Err(ApiError::not_found(format!("no trial with id {trial_id}")));
        };
        let found = match kind {
            "checkpoint" | "policy" => checkpoint,
            "metrics" => metrics,
            _ => sqlx::query_as::<_, (String,)>(
                "SELECT sha256 FROM trial_artifacts WHERE trial_id = ? AND kind = ?",
            )
            .bind(trial_id)
            .bind(kind)
            .fetch_optional(&self.pool)
            .await?
            .map(|(s,)| s),
        };
        match found {
            Some(sha) => Ok(sha),
            None => {
                let kinds = self
                    .trial(trial_id)
                    .await?
                    .artifacts
                    .into_iter()
                    .map(|a| a.kind)
                    .collect::<Vec<_>>();
                Err(ApiError::not_found(format!(
                    "trial {trial_id} has no {kind} artifact (it has: {})",
                    if kinds.is_empty() {
                        "none".to_string()
                    } else {
                        kinds.join(", ")
                    }
                )))
            }
        }
    }

    pub async fn artifact_known(&self, sha: &str) -> Result<bool, ApiError> {
        let r: Option<(i64,)> = sqlx::query_as("SELECT size FROM artifacts WHERE sha256 = ?")
            .bind(sha)
            .fetch_optional(&self.pool)
            .await?;
        Ok(r.is_some())
    }

    async fn observed_ranking(
        &self,
        study: i64,
        limit: u32,
    ) -> Result<Vec<LeaderboardEntry>, ApiError> {
        let mut extra = self.study_trial_artifacts(study).await?;
        #[allow(clippy::type_complexity)]
        let rows: Vec<(i64, i64, String, f64, Option<f64>, Option<String>, Option<String>, Option<String>)> = sqlx::query_as(
            "SELECT id, number, design_json, j, j_sem, checkpoint_sha, metrics_sha, result_json FROM trials WHERE study_id = ? AND state = 'succeeded' ORDER BY j ASC, number ASC LIMIT ?",
        )
        .bind(study)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .enumerate()
            .map(|(i, (id, number, d, j, sem, ck, me, result))| {
                let result: Option<serde_json::Value> =
                    result.and_then(|r| serde_json::from_str(&r).ok());
                let fidelity = result
                    .as_ref()
                    .and_then(|r| r.get("fidelity"))
                    .and_then(|f| f.as_str())
                    .map(str::to_string);
                let tracking = result
                    .as_ref()
                    .and_then(|r| serde_json::from_value(r.get("tracking")?.clone()).ok());
                let artifact_urls = artifact_list(
                    id,
                    ck.as_deref(),
                    me.as_deref(),
                    extra.remove(&id).unwrap_or_default(),
                )
                .into_iter()
                .map(|a| (a.kind, a.url))
                .collect();
                Ok(LeaderboardEntry {
                    rank: i + 1,
                    trial_id: id,
                    number,
                    design: serde_json::from_str(&d).map_err(|_| corrupt("design"))?,
                    j,
                    j_sem: sem,
                    predicted_j: None,
                    predicted_std: None,
                    checkpoint_url: ck.map(|_| format!("/v1/trials/{id}/artifacts/checkpoint")),
                    metrics_url: me.map(|_| format!("/v1/trials/{id}/artifacts/metrics")),
                    artifact_urls,
                    fidelity,
                    tracking,
                })
            })
            .collect()
    }

    /// The fitted model of a study (cached per set of finished trials).
    async fn model(&self, study_id: i64) -> Result<Arc<Model>, ApiError> {
        let (key,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM trials WHERE study_id = ? AND state IN ('succeeded', 'failed', 'infeasible')")
            .bind(study_id)
            .fetch_one(&self.pool)
            .await?;
        let key = key as u64;
        if let Ok(c) = self.cache.lock() {
            if let Some((k, m)) = c.get(&study_id) {
                if *k == key {
                    return Ok(m.clone());
                }
            }
        }
        let mut conn = self.pool.acquire().await?;
        let study = bo::load(&mut conn, study_id)
            .await
            .map_err(|e| ApiError::internal(e.to_string()))?;
        drop(conn);
        let max_points = self.max_model_points;
        let model = tokio::task::spawn_blocking(move || {
            let n = study
                .trials()
                .iter()
                .filter(|t| !matches!(t.status, TrialStatus::Pending))
                .count();
            if n > max_points {
                return Model {
                    study,
                    gp: None,
                    best: None,
                    note: Some(format!(
                        "{n} observations: more than the {max_points} a GP query is allowed"
                    )),
                };
            }
            match study.fit_model(0x5EED) {
                Ok(Some(gp)) => {
                    let best = study.predicted_best().ok().flatten();
                    Model {
                        study,
                        gp: Some(gp),
                        best,
                        note: None,
                    }
                }
                Ok(None) => Model {
                    study,
                    gp: None,
                    best: None,
                    note: Some("no completed trial yet".into()),
                },
                Err(e) => Model {
                    study,
                    gp: None,
                    best: None,
                    note: Some(format!("GP fit failed: {e}")),
                },
            }
        })
        .await
        .map_err(|e| ApiError::internal(format!("model task: {e}")))?;
        let model = Arc::new(model);
        if let Ok(mut c) = self.cache.lock() {
            c.insert(study_id, (key, model.clone()));
        }
        Ok(model)
    }

    pub async fn leaderboard(&self, study_id: i64, limit: u32) -> Result<Leaderboard, ApiError> {
        self.study_row(study_id).await?;
        let mut by_observed = self.observed_ranking(study_id, u32::MAX).await?;
        let model = self.model(study_id).await?;
        let mut by_predicted = Vec::new();
        if let Some(gp) = &model.gp {
            for e in by_observed.iter_mut() {
                if let Ok((m, v)) = gp.predict(&e.design) {
                    e.predicted_j = Some(m);
                    e.predicted_std = Some(v.max(0.0).sqrt());
                }
            }
            by_predicted = by_observed.clone();
            by_predicted.sort_by(|a, b| {
                a.predicted_j
                    .unwrap_or(f64::INFINITY)
                    .total_cmp(&b.predicted_j.unwrap_or(f64::INFINITY))
            });
            for (i, e) in by_predicted.iter_mut().enumerate() {
                e.rank = i + 1;
            }
            by_predicted.truncate(limit as usize);
        }
        let replicated = replicated_designs(&by_observed);
        let (confirmation_json,): (Option<String>,) =
            sqlx::query_as("SELECT confirmation_json FROM studies WHERE id = ?")
                .bind(study_id)
                .fetch_one(&self.pool)
                .await?;
        let confirmation = match confirmation_json {
            Some(c) => Some(serde_json::from_str(&c).map_err(|_| corrupt("confirmation"))?),
            None => None,
        };
        by_observed.truncate(limit as usize);
        let predicted_best = model.best.as_ref().map(|b| PredictedBestView {
            design: b.design.clone(),
            mean: b.mean,
            std: b.std,
        });
        Ok(Leaderboard {
            study_id,
            by_observed,
            by_predicted,
            predicted_best,
            model_note: model.note.clone(),
            replicated,
            confirmation,
        })
    }

    pub async fn posterior(&self, study_id: i64, points: usize) -> Result<PosteriorView, ApiError> {
        self.study_row(study_id).await?;
        let model = self.model(study_id).await?;
        let Some(gp) = &model.gp else {
            return Err(ApiError::conflict(
                "no_model",
                format!(
                    "study {study_id} has no GP model: {}",
                    model.note.clone().unwrap_or_default()
                ),
            ));
        };
        let bounds = model.study.config().bounds.clone();
        let d = bounds.len();
        let lin = |i: usize, n: usize, (lo, hi): (f64, f64)| {
            lo + (hi - lo) * i as f64 / (n.max(2) - 1) as f64
        };
        let center: Vec<f64> = model
            .best
            .as_ref()
            .map(|b| b.design.clone())
            .unwrap_or_else(|| bounds.iter().map(|(l, h)| 0.5 * (l + h)).collect());
        let mut slices = Vec::new();
        let mut eval = |axes: Vec<usize>, pts: Vec<Vec<f64>>| {
            let (mut mean, mut std) =
                (Vec::with_capacity(pts.len()), Vec::with_capacity(pts.len()));
            for p in &pts {
                let (m, v) = gp.predict(p).unwrap_or((f64::NAN, f64::NAN));
                mean.push(m);
                std.push(v.max(0.0).sqrt());
            }
            slices.push(PosteriorSlice {
                axes,
                points: pts,
                mean,
                std,
            });
        };
        if d == 2 {
            let n = points.clamp(2, 100);
            let pts = (0..n * n)
                .map(|k| vec![lin(k / n, n, bounds[0]), lin(k % n, n, bounds[1])])
                .collect();
            eval(vec![0, 1], pts);
        } else {
            let n = points.clamp(2, 1000);
            for a in 0..d {
                let pts = (0..n)
                    .map(|i| {
                        let mut p = center.clone();
                        p[a] = lin(i, n, bounds[a]);
                        p
                    })
                    .collect();
                eval(vec![a], pts);
            }
        }
        let observations = model
            .study
            .trials()
            .iter()
            .filter_map(|t| match t.status {
                TrialStatus::Completed { value, .. } => Some((t.design.clone(), value)),
                _ => None,
            })
            .collect::<Vec<_>>();
        Ok(PosteriorView {
            study_id,
            bounds,
            n_observations: observations.len(),
            slices,
            observations,
        })
    }
}

/// The designs among `entries` (succeeded trials) with two or more runs, lowest mean J first.
fn replicated_designs(entries: &[LeaderboardEntry]) -> Vec<DesignSummary> {
    let mut groups: Vec<Vec<&LeaderboardEntry>> = Vec::new();
    for e in entries {
        match groups.iter_mut().find(|g| g[0].design == e.design) {
            Some(g) => g.push(e),
            None => groups.push(vec![e]),
        }
    }
    let mut out: Vec<DesignSummary> = groups
        .into_iter()
        .filter(|g| g.len() >= 2)
        .map(|mut g| {
            g.sort_by_key(|e| e.number);
            let n = g.len() as f64;
            let mean = g.iter().map(|e| e.j).sum::<f64>() / n;
            let var = g.iter().map(|e| (e.j - mean).powi(2)).sum::<f64>() / (n - 1.0);
            let half = skate_bo::special::student_t975(g.len() - 1) * (var / n).sqrt();
            let tracked: Vec<&Tracking> = g.iter().filter_map(|e| e.tracking.as_ref()).collect();
            let tracking = (!tracked.is_empty()).then(|| {
                let m = tracked.len() as f64;
                Tracking {
                    episodes: tracked.iter().map(|t| t.episodes).sum(),
                    lin_vel_error: tracked.iter().map(|t| t.lin_vel_error).sum::<f64>() / m,
                    yaw_rate_error: tracked.iter().map(|t| t.yaw_rate_error).sum::<f64>() / m,
                    fall_rate: tracked.iter().map(|t| t.fall_rate).sum::<f64>() / m,
                }
            });
            DesignSummary {
                design: g[0].design.clone(),
                trial_numbers: g.iter().map(|e| e.number).collect(),
                mean_j: mean,
                ci_low: mean - half,
                ci_high: mean + half,
                seed_std: var.sqrt(),
                predicted_j: g[0].predicted_j,
                tracking,
            }
        })
        .collect();
    out.sort_by(|a, b| a.mean_j.total_cmp(&b.mean_j));
    out
}
