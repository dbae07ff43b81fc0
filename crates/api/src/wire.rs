//! Wire types of the HTTP API, shared by the coordinator, the worker and the client so both
//! sides of every call are checked by the same compiler. Request bodies reject unknown fields:
//! a misspelt field is an error the sender sees, not a silently ignored value.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use crate::config::{ConfirmRequest, MAX_CONFIRM, ObjectiveKind};
use crate::config::{ObjectiveSpec, StudyConfig};

/// Lifecycle of a study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StudyState {
    Active,
    Paused,
    Completed,
    Cancelled,
}

impl StudyState {
    pub fn as_str(self) -> &'static str {
        match self {
            StudyState::Active => "active",
            StudyState::Paused => "paused",
            StudyState::Completed => "completed",
            StudyState::Cancelled => "cancelled",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "active" => StudyState::Active,
            "paused" => StudyState::Paused,
            "completed" => StudyState::Completed,
            "cancelled" => StudyState::Cancelled,
            _ => return None,
        })
    }
    /// Completed and cancelled studies never change again.
    pub fn is_terminal(self) -> bool {
        matches!(self, StudyState::Completed | StudyState::Cancelled)
    }
}

/// Lifecycle of a trial: `queued -> running (leased) -> succeeded | failed | infeasible |
/// cancelled`; an expired, released or retryable-failed lease sends it back to `queued`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "snake_case")]
pub enum TrialState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Infeasible,
    Cancelled,
}

impl TrialState {
    pub const ALL: [TrialState; 6] = [
        TrialState::Queued,
        TrialState::Running,
        TrialState::Succeeded,
        TrialState::Failed,
        TrialState::Infeasible,
        TrialState::Cancelled,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            TrialState::Queued => "queued",
            TrialState::Running => "running",
            TrialState::Succeeded => "succeeded",
            TrialState::Failed => "failed",
            TrialState::Infeasible => "infeasible",
            TrialState::Cancelled => "cancelled",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.as_str() == s)
    }
    pub fn is_terminal(self) -> bool {
        !matches!(self, TrialState::Queued | TrialState::Running)
    }
}

/// Where a trial's design came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialSource {
    Optimizer,
    Enqueued,
}

impl TrialSource {
    pub fn as_str(self) -> &'static str {
        match self {
            TrialSource::Optimizer => "optimizer",
            TrialSource::Enqueued => "enqueued",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "optimizer" => Some(TrialSource::Optimizer),
            "enqueued" => Some(TrialSource::Enqueued),
            _ => None,
        }
    }
}

// ---------------------------------------------------------------- admin / client

/// `POST /v1/studies/{id}/trials`: enqueue hand-chosen designs (run before the optimizer's).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnqueueRequest {
    pub designs: Vec<Vec<f64>>,
    /// Free text kept in the event log (e.g. "human-engineered baseline").
    #[serde(default)]
    pub note: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnqueueResponse {
    pub trial_ids: Vec<i64>,
}

/// A started confirmation phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confirmation {
    pub top_k: u32,
    pub seeds: u32,
    /// The confirmed designs, best posterior mean first.
    pub designs: Vec<Vec<f64>>,
    /// The enqueued trials, `seeds` per design in the order of `designs`.
    pub trial_ids: Vec<i64>,
    pub started_ms: i64,
}

/// A design trained more than once (the same design with other seeds: confirmation runs or
/// enqueued replicates), summarised over its runs. The spread across seeds is the noise of J
/// that matters for ranking designs; J's SEM only measures the spread inside one training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignSummary {
    pub design: Vec<f64>,
    /// Succeeded trials of this design, by trial number.
    pub trial_numbers: Vec<i64>,
    /// Mean J over the runs and its 95 % confidence interval (Student's t over the runs).
    pub mean_j: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    /// Sample standard deviation of J across the runs.
    pub seed_std: f64,
    /// The GP's posterior mean of J at the design, when the study has a model.
    pub predicted_j: Option<f64>,
    /// Mean tracking figures over the runs that reported them.
    pub tracking: Option<Tracking>,
}

/// Counts of a study's trials by state.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct TrialCounts {
    pub queued: u64,
    pub running: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub infeasible: u64,
    pub cancelled: u64,
}

impl TrialCounts {
    pub fn add(&mut self, state: TrialState, n: u64) {
        match state {
            TrialState::Queued => self.queued += n,
            TrialState::Running => self.running += n,
            TrialState::Succeeded => self.succeeded += n,
            TrialState::Failed => self.failed += n,
            TrialState::Infeasible => self.infeasible += n,
            TrialState::Cancelled => self.cancelled += n,
        }
    }
    pub fn total(&self) -> u64 {
        self.queued + self.running + self.succeeded + self.failed + self.infeasible + self.cancelled
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudySummary {
    pub id: i64,
    pub name: String,
    pub state: StudyState,
    pub objective: ObjectiveKind,
    pub dim: usize,
    pub trial_budget: u64,
    pub max_parallel: u64,
    pub counts: TrialCounts,
    pub best_j: Option<f64>,
    pub created_ms: i64,
    pub updated_ms: i64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyDetail {
    #[serde(flatten)]
    pub summary: StudySummary,
    pub config: StudyConfig,
    pub best_observed: Option<LeaderboardEntry>,
}

/// A trial as the queries show it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialView {
    pub id: i64,
    pub study_id: i64,
    /// Index of the trial in the optimizer's state (0-based, dense per study).
    pub number: i64,
    pub source: TrialSource,
    pub state: TrialState,
    pub design: Vec<f64>,
    pub proposal: Option<Value>,
    pub attempts: i64,
    pub failures: i64,
    pub worker: Option<String>,
    pub progress: Option<Value>,
    pub j: Option<f64>,
    pub j_sem: Option<f64>,
    pub result: Option<Value>,
    pub checkpoint_sha256: Option<String>,
    pub metrics_sha256: Option<String>,
    /// Every file of the trial that can be downloaded, by kind (`checkpoint`, `metrics` and
    /// the extra kinds of the result's `artifacts` map, e.g. `replay`, `dircot`), sorted by kind.
    #[serde(default)]
    pub artifacts: Vec<TrialArtifact>,
    pub error: Option<String>,
    pub created_ms: i64,
    pub started_ms: Option<i64>,
    pub finished_ms: Option<i64>,
    /// Which iterations each attempt computed: from the trial's resume point while it runs,
    /// from its result once it succeeded (`[]`: no checkpoint was uploaded).
    #[serde(default)]
    pub attempt_iterations: Vec<AttemptSpan>,
}

/// One downloadable file of a trial: `GET {url}` serves it with the content type of its kind.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct TrialArtifact {
    pub kind: String,
    pub sha256: String,
    pub url: String,
}

impl TrialArtifact {
    pub fn new(trial_id: i64, kind: &str, sha256: &str) -> Self {
        Self {
            kind: kind.to_string(),
            sha256: sha256.to_string(),
            url: format!("/v1/trials/{trial_id}/artifacts/{kind}"),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialList {
    pub trials: Vec<TrialView>,
    pub total: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LeaderboardEntry {
    pub rank: usize,
    pub trial_id: i64,
    pub number: i64,
    pub design: Vec<f64>,
    pub j: f64,
    pub j_sem: Option<f64>,
    /// GP posterior mean / std of the latent J at this design (None when no model).
    pub predicted_j: Option<f64>,
    pub predicted_std: Option<f64>,
    pub checkpoint_url: Option<String>,
    pub metrics_url: Option<String>,
    /// Download links of every artifact of the trial by kind (checkpoint and metrics included).
    #[serde(default)]
    pub artifact_urls: BTreeMap<String, String>,
    /// How the J was measured, as the worker reported it (`full 2000 it (12.29 M steps)`,
    /// `fine-tune 150 it (0.92 M steps) from 1a2b3c4d`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fidelity: Option<String>,
    /// How well the trial's policy tracks commands (the worker's check after training).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Tracking>,
}

/// A trained policy's tracking of commands from its training distribution: mean errors and
/// the fall rate over deterministic episodes (as `skate-train eval` reports them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    pub episodes: u64,
    /// m/s
    pub lin_vel_error: f64,
    /// rad/s
    pub yaw_rate_error: f64,
    /// fraction of episodes
    pub fall_rate: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PredictedBestView {
    pub design: Vec<f64>,
    pub mean: f64,
    pub std: f64,
}

/// The leaderboard, ranked two ways: by raw observed J (lower is better) and by the GP's
/// predicted J at the observed designs (the robust ranking for a noisy objective).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Leaderboard {
    pub study_id: i64,
    pub by_observed: Vec<LeaderboardEntry>,
    pub by_predicted: Vec<LeaderboardEntry>,
    pub predicted_best: Option<PredictedBestView>,
    /// Why there is no model-based ranking, when there is none.
    pub model_note: Option<String>,
    /// Designs with two or more succeeded runs, lowest mean J first.
    #[serde(default)]
    pub replicated: Vec<DesignSummary>,
    /// The confirmation phase, once started.
    #[serde(default)]
    pub confirmation: Option<Confirmation>,
}

/// The GP posterior over the design space, for plots. 1D/2D: a full grid; higher dimensions:
/// one axis-aligned slice per coordinate through the predicted best design.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PosteriorView {
    pub study_id: i64,
    pub bounds: Vec<(f64, f64)>,
    pub n_observations: usize,
    pub slices: Vec<PosteriorSlice>,
    pub observations: Vec<(Vec<f64>, f64)>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PosteriorSlice {
    /// Coordinates varied in this slice (one or two).
    pub axes: Vec<usize>,
    pub points: Vec<Vec<f64>>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EventView {
    pub id: i64,
    pub study_id: Option<i64>,
    pub trial_id: Option<i64>,
    pub kind: String,
    pub message: String,
    pub at_ms: i64,
}

// ---------------------------------------------------------------- worker protocol

/// `POST /v1/leases`: ask for work.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaseRequest {
    /// Worker name, for the logs and the trial record.
    pub worker: String,
    /// Objective kinds this worker can evaluate (e.g. a worker built without the trainer only
    /// takes analytic trials).
    pub kinds: Vec<ObjectiveKind>,
}

/// Answer to a lease request: either a trial or the reason why not and when to ask again
/// (a generation gate never silently returns nothing).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LeaseResponse {
    Lease(Lease),
    NoWork { reason: String, retry_after_ms: u64 },
}

/// A leased trial. `lease_id` is the fencing token: every later call about the trial carries
/// it, and only the current lease may finish the trial.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Lease {
    pub lease_id: i64,
    pub trial_id: i64,
    pub study_id: i64,
    pub number: i64,
    /// Which attempt this is (1 = first lease of the trial).
    pub attempt: i64,
    pub design: Vec<f64>,
    /// The paper's parameterization the design is in (RL studies).
    pub design_space: Option<skate_sim::DesignSpace>,
    pub objective: ObjectiveSpec,
    /// Seed for this trial's training, derived from the study seed and the trial number.
    pub seed: u64,
    pub lease_ms: u64,
    pub heartbeat_ms: u64,
    /// The newest checkpoint an earlier attempt of this trial uploaded: the training resumes
    /// from it instead of starting over (studies with `objective.upload_checkpoint_every`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume: Option<ResumePoint>,
}

/// A resumable training checkpoint of a trial, stored as three artifacts: the learner
/// (skate-ppo safetensors), every environment's state and the J window (JSON), and the
/// per-iteration metrics up to it (JSON lines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointUpload {
    /// The training iteration the checkpoint was taken after.
    pub iteration: u64,
    /// The iteration this attempt started from (0, or the resume point it was leased with).
    pub from_iteration: u64,
    pub learner_sha256: String,
    pub env_sha256: String,
    pub metrics_sha256: String,
}

/// Which iterations of a trial's training an attempt computed (`to_iteration`: its last
/// uploaded checkpoint, or the end for the attempt that finished).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttemptSpan {
    pub attempt: i64,
    pub from_iteration: u64,
    pub to_iteration: u64,
}

/// The trial's newest checkpoint and the attempts that made it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResumePoint {
    pub checkpoint: CheckpointUpload,
    pub attempts: Vec<AttemptSpan>,
}

/// `POST /v1/leases/{lease_id}/heartbeat`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeartbeatRequest {
    pub trial_id: i64,
    /// Progress and live metrics (small JSON object, e.g. iteration, total, mean reward).
    #[serde(default)]
    pub progress: Option<Value>,
    /// A checkpoint uploaded since the last heartbeat (its artifacts first): recorded as the
    /// trial's resume point if the lease is still this worker's; the previous one is released.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint: Option<CheckpointUpload>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LeaseStatus {
    /// Keep going.
    Ok,
    /// The lease expired or was taken over: stop, do not post a result.
    LeaseLost,
    /// The study was cancelled: stop.
    Cancelled,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HeartbeatResponse {
    pub status: LeaseStatus,
    pub lease_expires_in_ms: u64,
    pub message: String,
}

/// `POST /v1/leases/{lease_id}/result`: the objective of a finished training.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ResultRequest {
    pub trial_id: i64,
    /// The objective J (minimized; e.g. cost of transport).
    pub j: f64,
    /// Standard error of J (its uncertainty); enters the GP as known noise `j_sem^2`.
    #[serde(default)]
    pub j_sem: Option<f64>,
    /// Summary metrics (iterations, env steps, wall time, ...): a small JSON object.
    #[serde(default)]
    pub metrics: Option<Value>,
    /// Content addresses of uploaded artifacts (`PUT /v1/artifacts/{sha256}` first).
    #[serde(default)]
    pub checkpoint_sha256: Option<String>,
    #[serde(default)]
    pub metrics_sha256: Option<String>,
    /// Further uploaded files of the trial by kind, e.g. `{"replay": sha, "dircot": sha}`
    /// (kind names `[a-z0-9_-]{1,32}`, at most [`MAX_TRIAL_ARTIFACTS`], every address uploaded
    /// first; `checkpoint`, `metrics` and `policy` are taken by the fields above). Optional:
    /// old clients that do not send it are unaffected.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub artifacts: BTreeMap<String, String>,
}

/// Most extra artifacts one result may carry.
pub const MAX_TRIAL_ARTIFACTS: usize = 16;

/// Kinds served from the trial's own columns (`policy` is another name of `checkpoint`).
pub const RESERVED_ARTIFACT_KINDS: [&str; 3] = ["checkpoint", "metrics", "policy"];

/// An artifact kind name: 1 to 32 of `a-z`, `0-9`, `_`, `-`.
pub fn valid_artifact_kind(kind: &str) -> bool {
    (1..=32).contains(&kind.len())
        && kind
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// The content type a trial artifact of a kind is served with.
pub fn artifact_content_type(kind: &str) -> &'static str {
    match kind {
        "replay" => "text/html; charset=utf-8",
        "dircot" => "image/svg+xml",
        "metrics" => "application/x-ndjson",
        _ => "application/octet-stream",
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ResultResponse {
    /// True when this post was a repeat of an already recorded result (nothing changed).
    pub duplicate: bool,
    pub trial_state: TrialState,
}

/// `POST /v1/leases/{lease_id}/failure`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureRequest {
    pub trial_id: i64,
    pub reason: String,
    /// A crash that says nothing about the design (retried up to the study's `retries`).
    #[serde(default)]
    pub retryable: bool,
    /// The design itself is bad (the robot cannot skate): recorded as infeasible, never retried.
    #[serde(default)]
    pub infeasible: bool,
}

/// `POST /v1/leases/{lease_id}/release`: hand the trial back (shutdown), no attempt consumed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReleaseRequest {
    pub trial_id: i64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrialStateResponse {
    pub trial_state: TrialState,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ArtifactInfo {
    pub sha256: String,
    pub size: u64,
}

/// The stable error body: `{"error": {"code": "...", "message": "..."}}`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorDetail {
    pub code: String,
    pub message: String,
}
