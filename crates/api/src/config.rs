//! Study configuration (TOML or JSON): what is searched, how a design is evaluated, the
//! optimizer's settings and the service limits of the study.
//!
//! Everything is validated when the study is created, so a bad config is a 4xx at creation and
//! never a crashed worker later. Unknown fields are errors.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use skate_bo::{AcquisitionSchedule, Kernel};
use skate_sim::{Bounds, DesignDomain, DesignSpace};

use crate::error::ConfigError;

mod recipe;

pub use recipe::{RECIPE_KEY, WarmStart, rl_train_config};
use recipe::{resolve_recipe, resolve_warm_start};

/// Longest study name, worker name, note.
pub const MAX_NAME_LEN: usize = 128;
/// Longest failure reason.
pub const MAX_REASON_LEN: usize = 4096;
/// Largest serialized JSON blob accepted in a field (progress, metrics, trainer config).
pub const MAX_JSON_FIELD: usize = 64 * 1024;

/// The analytic test functions (minimization), for smoke tests and benchmarks of the service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AnalyticFunction {
    Forrester,
    Branin,
    Hartmann3,
    Hartmann6,
}

impl AnalyticFunction {
    pub fn test_function(self) -> skate_bo::testfns::TestFunction {
        use skate_bo::testfns::*;
        match self {
            AnalyticFunction::Forrester => FORRESTER,
            AnalyticFunction::Branin => BRANIN,
            AnalyticFunction::Hartmann3 => HARTMANN3,
            AnalyticFunction::Hartmann6 => HARTMANN6,
        }
    }
}

/// Which objective kinds a worker can evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectiveKind {
    Rl,
    Analytic,
}

impl ObjectiveKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectiveKind::Rl => "rl",
            ObjectiveKind::Analytic => "analytic",
        }
    }
}

/// How a design is evaluated. The RL objective is the default (`kind` may be omitted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", try_from = "ObjectiveRaw")]
pub enum ObjectiveSpec {
    /// A PPO training of the design; `trainer` is the trainer's config (env, command
    /// convention, PPO, budget, objective window) without the design, which the worker fills in.
    /// With `warm_start`, every trial fine-tunes the study's design-conditioned policy on its
    /// design for the trainer's budget instead of training from scratch.
    Rl {
        trainer: Value,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        warm_start: Option<WarmStart>,
        /// Every this many iterations the worker uploads the training's newest checkpoint, and
        /// a trial leased again after a lost lease resumes from it instead of starting over.
        /// A multiple of the trainer's `checkpoint_every`; absent or 0: off.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        upload_checkpoint_every: Option<usize>,
        /// What a trained policy must achieve for its J to count (a constraint of the
        /// co-design); a design whose policy misses it is reported infeasible, with its J and
        /// tracking in the reason.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        require: Option<Requirement>,
    },
    /// A standard test function evaluated at the design after `delay_ms`, plus Gaussian noise
    /// of standard deviation `noise_sd` (reported as J's standard error).
    Analytic {
        function: AnalyticFunction,
        delay_ms: u64,
        noise_sd: f64,
    },
}

/// A tracking requirement on every trial's policy, checked by the worker on 64 deterministic
/// episodes with commands from the training distribution. Why: J (the mean CoT of the training
/// rollouts) is lowest for policies that barely move, e.g. on the P configuration (psi = 0),
/// whose wheels cannot push the body forward; a co-design asks for the cheapest design among
/// those that skate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Requirement {
    /// Largest mean linear-velocity tracking error (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_lin_vel_error: Option<f64>,
    /// Largest fraction of episodes that end in a fall.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_fall_rate: Option<f64>,
}

impl Requirement {
    fn validate(&self) -> Result<(), String> {
        for (k, v) in [
            ("max_lin_vel_error", self.max_lin_vel_error),
            ("max_fall_rate", self.max_fall_rate),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!(
                        "objective.require.{k} must be finite and positive, got {v}"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Why a tracking check (the worker's `tracking` JSON) misses this requirement, if it does;
    /// a check that could not run misses it.
    pub fn missed(&self, tracking: &Value) -> Option<String> {
        let get = |k: &str| tracking.get(k).and_then(Value::as_f64);
        let (Some(lin), Some(falls)) = (get("lin_vel_error"), get("fall_rate")) else {
            return Some("the tracking check did not run".into());
        };
        let mut why = Vec::new();
        if let Some(m) = self.max_lin_vel_error.filter(|m| lin > *m) {
            why.push(format!("linear tracking error {lin:.3} m/s > {m}"));
        }
        if let Some(m) = self.max_fall_rate.filter(|m| falls > *m) {
            why.push(format!(
                "falls in {:.1} % of episodes > {:.1} %",
                100.0 * falls,
                100.0 * m
            ));
        }
        (!why.is_empty())
            .then(|| format!("the policy misses objective.require ({})", why.join(", ")))
    }
}

/// How a study's trials are evaluated, as its leaderboard names it.
pub fn fidelity_label(warm_start: Option<&WarmStart>, iterations: usize, env_steps: u64) -> String {
    let steps = env_steps as f64 / 1e6;
    match warm_start.and_then(|w| w.artifact.as_deref()) {
        Some(sha) => format!(
            "fine-tune {iterations} it ({steps:.2} M steps) from {}",
            &sha[..sha.len().min(8)]
        ),
        None => format!("full {iterations} it ({steps:.2} M steps)"),
    }
}

impl ObjectiveSpec {
    /// The study-level policy every trial starts from, if any.
    pub fn warm_start(&self) -> Option<&WarmStart> {
        match self {
            ObjectiveSpec::Rl { warm_start, .. } => warm_start.as_ref(),
            ObjectiveSpec::Analytic { .. } => None,
        }
    }

    /// The tracking requirement of RL trials, if any.
    pub fn requirement(&self) -> Option<&Requirement> {
        match self {
            ObjectiveSpec::Rl { require, .. } => require.as_ref(),
            ObjectiveSpec::Analytic { .. } => None,
        }
    }

    /// How often (iterations) RL trials upload their checkpoint, if they do.
    pub fn upload_checkpoint_every(&self) -> Option<usize> {
        match self {
            ObjectiveSpec::Rl {
                upload_checkpoint_every: Some(n),
                ..
            } if *n > 0 => Some(*n),
            _ => None,
        }
    }

    pub fn kind(&self) -> ObjectiveKind {
        match self {
            ObjectiveSpec::Rl { .. } => ObjectiveKind::Rl,
            ObjectiveSpec::Analytic { .. } => ObjectiveKind::Analytic,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectiveRaw {
    #[serde(default)]
    kind: Option<ObjectiveKind>,
    #[serde(default)]
    trainer: Option<Value>,
    #[serde(default)]
    warm_start: Option<WarmStart>,
    #[serde(default)]
    upload_checkpoint_every: Option<usize>,
    #[serde(default)]
    require: Option<Requirement>,
    #[serde(default)]
    function: Option<AnalyticFunction>,
    #[serde(default)]
    delay_ms: Option<u64>,
    #[serde(default)]
    noise_sd: Option<f64>,
}

impl TryFrom<ObjectiveRaw> for ObjectiveSpec {
    type Error = String;
    fn try_from(r: ObjectiveRaw) -> Result<Self, String> {
        match r.kind.unwrap_or(ObjectiveKind::Rl) {
            ObjectiveKind::Rl => {
                if r.function.is_some() || r.delay_ms.is_some() || r.noise_sd.is_some() {
                    return Err(
                        "objective.function/delay_ms/noise_sd belong to kind = \"analytic\"".into(),
                    );
                }
                Ok(ObjectiveSpec::Rl {
                    trainer: r.trainer.unwrap_or(Value::Object(Default::default())),
                    warm_start: r.warm_start,
                    upload_checkpoint_every: r.upload_checkpoint_every,
                    require: r.require,
                })
            }
            ObjectiveKind::Analytic => {
                if r.trainer.is_some()
                    || r.warm_start.is_some()
                    || r.upload_checkpoint_every.is_some()
                    || r.require.is_some()
                {
                    return Err(
                        "objective.trainer, warm_start, upload_checkpoint_every and require belong to kind = \"rl\"".into(),
                    );
                }
                let function = r.function.ok_or("an analytic objective needs `function` (forrester, branin, hartmann3, hartmann6)")?;
                Ok(ObjectiveSpec::Analytic {
                    function,
                    delay_ms: r.delay_ms.unwrap_or(0),
                    noise_sd: r.noise_sd.unwrap_or(0.0),
                })
            }
        }
    }
}

/// The search box. RL studies name one of the paper's spaces (1d/2d/4d) and its bounds (rad);
/// analytic studies default to the test function's own box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct DesignSpec {
    #[serde(default)]
    pub space: Option<DesignSpace>,
    #[serde(default)]
    pub lower: Option<Vec<f64>>,
    #[serde(default)]
    pub upper: Option<Vec<f64>>,
}

/// Optimizer settings (skate-bo). Unset values take skate-bo's documented defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerSpec {
    #[serde(default)]
    pub seed: u64,
    /// Size of the initial Sobol design (default max(5, d + 2)).
    #[serde(default)]
    pub n_initial: Option<usize>,
    #[serde(default)]
    pub kernel: Option<Kernel>,
    /// Phased UCB -> annealed UCB -> LogEI schedule (all five fields when given).
    #[serde(default)]
    pub schedule: Option<AcquisitionSchedule>,
    /// Minimum distance (unit cube) between a proposal and a running design.
    #[serde(default)]
    pub min_distance: Option<f64>,
    /// Check the fitted GP by leave-one-out and propose the next Sobol point while it predicts
    /// held-out observations no better than a constant (skate-bo's `model_check`; default on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_check: Option<bool>,
    /// Proposals computed ahead of demand in the background (0 = compute when a worker asks,
    /// inside the lease request).
    #[serde(default = "default_prefetch")]
    pub prefetch: usize,
    /// Above this many observations the study stops proposing (the GP is cubic in it); queued
    /// and enqueued designs still run.
    #[serde(default = "default_max_model_points")]
    pub max_model_points: usize,
}

fn default_prefetch() -> usize {
    1
}
fn default_max_model_points() -> usize {
    3000
}

impl Default for OptimizerSpec {
    fn default() -> Self {
        Self {
            seed: 0,
            n_initial: None,
            kernel: None,
            schedule: None,
            min_distance: None,
            model_check: None,
            prefetch: default_prefetch(),
            max_model_points: default_max_model_points(),
        }
    }
}

/// `POST /v1/studies/{id}/confirm`: the confirmation phase. The study's `top_k` best evaluated
/// designs by the GP's posterior mean there are enqueued `seeds` times each (each trial has
/// its own seed), so the answer rests on several trainings per design instead of one lucky
/// one. A study runs it at most once: by this request, or by its config's `[confirmation]`
/// table when its trial budget is spent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfirmRequest {
    pub top_k: u32,
    pub seeds: u32,
}

/// Largest `top_k` and `seeds` of a confirmation phase.
pub const MAX_CONFIRM: u32 = 20;

/// A study as submitted by a user.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    pub name: String,
    pub objective: ObjectiveSpec,
    #[serde(default)]
    pub design: DesignSpec,
    /// Total number of trials (enqueued ones included) the study runs before it completes.
    pub trial_budget: u64,
    /// Trials running at once.
    #[serde(default = "default_max_parallel")]
    pub max_parallel: u64,
    /// Re-runs of a trial after a crash or an expired lease, before it counts as failed.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// A lease not extended by a heartbeat for this long expires.
    #[serde(default = "default_lease_seconds")]
    pub lease_seconds: f64,
    /// How often workers heartbeat (default a quarter of the lease).
    #[serde(default)]
    pub heartbeat_seconds: Option<f64>,
    #[serde(default)]
    pub optimizer: OptimizerSpec,
    /// Retrain the best designs with more seeds once the trial budget is spent (the trials
    /// come on top of the budget). Absent: the study completes with its budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirmation: Option<ConfirmRequest>,
}

fn default_max_parallel() -> u64 {
    4
}
fn default_retries() -> u32 {
    2
}
fn default_lease_seconds() -> f64 {
    120.0
}

/// A validated study config plus what follows from it.
#[derive(Debug, Clone)]
pub struct ValidStudy {
    pub config: StudyConfig,
    pub bounds: Vec<(f64, f64)>,
    pub bo: skate_bo::StudyConfig,
}

impl StudyConfig {
    /// Parse TOML (or JSON when the text starts with `{`). A study that names a
    /// `objective.trainer.recipe` needs [`StudyConfig::from_file`] (or
    /// [`StudyConfig::parse_in`]), which know where the recipe's path starts from.
    pub fn parse(text: &str) -> Result<Self, String> {
        if text.trim_start().starts_with('{') {
            serde_json::from_str(text).map_err(|e| format!("invalid study config (JSON): {e}"))
        } else {
            toml::from_str(text).map_err(|e| format!("invalid study config (TOML): {e}"))
        }
    }

    /// Read a study file (TOML or JSON), resolving `objective.trainer.recipe`.
    pub fn from_file(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(std::path::Path::new("."));
        Self::parse_in(&text, dir).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// [`StudyConfig::parse`], with `objective.trainer.recipe = "PATH"` resolved against `dir`.
    ///
    /// Why: the paper's studies should train every design with the recipe a single-design
    /// config was measured with (`configs/train/*.toml`), and a copy of its tables drifts as
    /// soon as the recipe changes (the paper studies once kept an early trainer for many
    /// recipe revisions). The recipe's tables come first, without `design`, `seed` and `threads` (set per
    /// trial); the study's own `objective.trainer` keys then override them table by table, so
    /// `[objective.trainer.budget] iterations = 500` shortens the budget and keeps `num_envs`.
    /// The study is stored with the merged table: the coordinator and the workers never read
    /// the recipe file.
    pub fn parse_in(text: &str, dir: &std::path::Path) -> Result<Self, String> {
        let mut cfg = Self::parse(text)?;
        if let ObjectiveSpec::Rl {
            trainer,
            warm_start,
            ..
        } = &mut cfg.objective
        {
            let recipe_init = resolve_recipe(trainer, dir)?;
            match (warm_start, recipe_init) {
                (Some(w), _) => resolve_warm_start(w, dir)?,
                (None, true) => {
                    return Err(format!(
                        "objective.trainer.{RECIPE_KEY} fine-tunes a trained policy (its [init]): name that policy as objective.warm_start (policy = \"FILE\", iteration = N), which every worker then fetches from the coordinator"
                    ));
                }
                (None, false) => {}
            }
        }
        Ok(cfg)
    }

    /// The local file a client must upload before it creates this study (the warm start's
    /// policy, when the study file named one).
    pub fn upload_before_create(&self) -> Option<&std::path::Path> {
        self.objective.warm_start()?.policy.as_deref()
    }

    pub fn lease_ms(&self) -> u64 {
        (self.lease_seconds * 1000.0).round() as u64
    }
    pub fn heartbeat_ms(&self) -> u64 {
        let hb = self.heartbeat_seconds.unwrap_or(self.lease_seconds / 4.0);
        ((hb * 1000.0).round() as u64).max(50)
    }

    /// Check every value and derive the search box and the optimizer config.
    pub fn validate(self) -> Result<ValidStudy, ConfigError> {
        let bad = |m: String| ConfigError::new(m);
        check_name("name", &self.name)?;
        if self.trial_budget == 0 || self.trial_budget > 1_000_000 {
            return Err(bad(format!(
                "trial_budget must be in 1..=1000000, got {}",
                self.trial_budget
            )));
        }
        if self.max_parallel == 0 || self.max_parallel > 100_000 {
            return Err(bad(format!(
                "max_parallel must be in 1..=100000, got {}",
                self.max_parallel
            )));
        }
        if self.retries > 100 {
            return Err(bad(format!("retries must be <= 100, got {}", self.retries)));
        }
        if let Some(c) = &self.confirmation {
            check_confirm("confirmation", c)?;
        }
        if !(self.lease_seconds.is_finite() && (0.2..=86_400.0).contains(&self.lease_seconds)) {
            return Err(bad(format!(
                "lease_seconds must be in [0.2, 86400], got {}",
                self.lease_seconds
            )));
        }
        if let Some(hb) = self.heartbeat_seconds {
            if !(hb.is_finite() && hb >= 0.05 && hb < self.lease_seconds) {
                return Err(bad(format!(
                    "heartbeat_seconds must be >= 0.05 and below lease_seconds, got {hb}"
                )));
            }
        }
        let bounds = match &self.objective {
            ObjectiveSpec::Rl {
                trainer,
                warm_start,
                upload_checkpoint_every,
                require,
            } => {
                if let Some(r) = require {
                    r.validate().map_err(bad)?;
                }
                if let Some(w) = warm_start {
                    match w.artifact.as_deref() {
                        Some(sha) if crate::sha::valid_sha(sha) => {}
                        Some(sha) => {
                            return Err(bad(format!(
                                "objective.warm_start.artifact {sha:?} is not a SHA-256 address (64 lowercase hex digits)"
                            )));
                        }
                        None => {
                            return Err(bad(
                                "objective.warm_start needs the artifact address of its policy (`coordinator create` fills it in from `policy = \"FILE\"` and uploads the file)".into(),
                            ));
                        }
                    }
                }
                if !trainer.is_object() {
                    return Err(bad("objective.trainer must be a table/object".into()));
                }
                check_json_size("objective.trainer", trainer)?;
                let space = self.design.space.ok_or_else(|| {
                    bad("an rl study needs design.space (\"1d\", \"2d\" or \"4d\")".into())
                })?;
                let (Some(lower), Some(upper)) =
                    (self.design.lower.clone(), self.design.upper.clone())
                else {
                    return Err(bad(
                        "an rl study needs design.lower and design.upper (rad)".into()
                    ));
                };
                let domain = DesignDomain::new(space, Bounds { lower, upper })
                    .map_err(|e| bad(format!("design: {e}")))?;
                let bounds = domain
                    .bounds
                    .lower
                    .iter()
                    .copied()
                    .zip(domain.bounds.upper.iter().copied())
                    .collect::<Vec<_>>();
                let centre: Vec<f64> = bounds.iter().map(|(l, h)| 0.5 * (l + h)).collect();
                let init = warm_start.as_ref().map(|w| {
                    (
                        std::path::PathBuf::from("warm-start.safetensors"),
                        w.iteration,
                    )
                });
                let train = rl_train_config(trainer, space, &centre, 0, 0, init)
                    .map_err(|e| bad(format!("objective.trainer: {e}")))?;
                if let Some(n) = upload_checkpoint_every.filter(|n| *n > 0) {
                    let k = train.checkpoint_every;
                    if k == 0 || n % k != 0 {
                        return Err(bad(format!(
                            "objective.upload_checkpoint_every = {n} must be a multiple of the trainer's checkpoint_every ({k}; 0 = only at the end): the worker uploads the trainer's checkpoints"
                        )));
                    }
                }
                // Every 1D and 2D design is its own mirror image; most 4D designs are not, and
                // their trainings would fail one by one.
                if train.ppo.symmetry_augmentation && space == skate_sim::DesignSpace::FourD {
                    return Err(bad(
                        "objective.trainer.ppo.symmetry_augmentation needs designs that are their own mirror image (FR = -FL, RR = -RL): true of the 1d and 2d spaces, not of 4d".into(),
                    ));
                }
                bounds
            }
            ObjectiveSpec::Analytic {
                function,
                delay_ms,
                noise_sd,
            } => {
                if *delay_ms > 3_600_000 {
                    return Err(bad(format!(
                        "objective.delay_ms must be <= 3600000, got {delay_ms}"
                    )));
                }
                let limit = skate_bo::optimizer::MAX_ABS_OBJECTIVE;
                if !(noise_sd.is_finite() && (0.0..=limit).contains(noise_sd)) {
                    return Err(bad(format!(
                        "objective.noise_sd must be finite, >= 0 and <= {limit:e}, got {noise_sd:e}"
                    )));
                }
                let tf = function.test_function();
                if let Some(space) = self.design.space {
                    if space.dim() != tf.bounds.len() {
                        return Err(bad(format!(
                            "design.space {} has {} coordinates but {} takes {}",
                            space.label(),
                            space.dim(),
                            tf.name,
                            tf.bounds.len()
                        )));
                    }
                }
                let lower = self
                    .design
                    .lower
                    .clone()
                    .unwrap_or_else(|| tf.bounds.iter().map(|b| b.0).collect());
                let upper = self
                    .design
                    .upper
                    .clone()
                    .unwrap_or_else(|| tf.bounds.iter().map(|b| b.1).collect());
                if lower.len() != tf.bounds.len() || upper.len() != tf.bounds.len() {
                    return Err(bad(format!(
                        "{} takes {} coordinates: design.lower/upper must have that many",
                        tf.name,
                        tf.bounds.len()
                    )));
                }
                lower.into_iter().zip(upper).collect()
            }
        };
        skate_bo::space::validate_bounds(&bounds)
            .map_err(|e| bad(format!("design bounds: {e}")))?;
        let o = &self.optimizer;
        let mut bo = skate_bo::StudyConfig::new(bounds.clone(), o.seed);
        bo.n_initial = o.n_initial;
        if let Some(k) = o.kernel {
            bo.gp.kernel = k;
        }
        if let Some(s) = &o.schedule {
            bo.schedule = s.clone();
        }
        if let Some(d) = o.min_distance {
            bo.min_distance = d;
        }
        if let Some(c) = o.model_check {
            bo.model_check = c;
        }
        // The coordinator owns retries (leases, attempts); the optimizer must never hand a
        // failed trial out again by itself, so its own retry budget is zero and a failed trial
        // enters the model as infeasible (skate-bo's documented rule).
        bo.failure.max_retries = 0;
        if o.prefetch > 64 {
            return Err(bad(format!(
                "optimizer.prefetch must be <= 64, got {}",
                o.prefetch
            )));
        }
        if o.max_model_points == 0 || o.max_model_points > 20_000 {
            return Err(bad(format!(
                "optimizer.max_model_points must be in 1..=20000, got {}",
                o.max_model_points
            )));
        }
        // skate-bo validates the rest (schedule, min_distance, GP bounds).
        skate_bo::Study::new(bo.clone()).map_err(|e| bad(format!("optimizer: {e}")))?;
        Ok(ValidStudy {
            config: self,
            bounds,
            bo,
        })
    }
}

/// A non-empty, bounded, printable name.
pub fn check_name(field: &str, s: &str) -> Result<(), ConfigError> {
    if s.trim().is_empty() {
        return Err(ConfigError::new(format!("{field} must not be empty")));
    }
    if s.chars().count() > MAX_NAME_LEN {
        return Err(ConfigError::new(format!(
            "{field} is longer than {MAX_NAME_LEN} characters"
        )));
    }
    if s.chars().any(|c| c.is_control()) {
        return Err(ConfigError::new(format!(
            "{field} contains control characters"
        )));
    }
    Ok(())
}

/// A bounded free text (a note, a failure reason) without control characters: it is shown in
/// terminals, logs and the dashboard, where a NUL, a line break or an escape sequence would
/// forge or garble lines.
/// A confirmation phase of 1..=MAX_CONFIRM designs x 1..=MAX_CONFIRM seeds.
pub fn check_confirm(field: &str, c: &ConfirmRequest) -> Result<(), ConfigError> {
    let max = MAX_CONFIRM;
    for (name, v) in [("top_k", c.top_k), ("seeds", c.seeds)] {
        if v == 0 || v > max {
            return Err(ConfigError::new(format!(
                "{field}.{name} must be in 1..={max}, got {v}"
            )));
        }
    }
    Ok(())
}

pub fn check_text(field: &str, s: &str, max: usize) -> Result<(), ConfigError> {
    if s.chars().count() > max {
        return Err(ConfigError::new(format!(
            "{field} is longer than {max} characters"
        )));
    }
    if let Some(c) = s.chars().find(|c| c.is_control()) {
        return Err(ConfigError::new(format!(
            "{field} contains the control character U+{:04X}; send one line of printable text",
            c as u32
        )));
    }
    Ok(())
}

pub fn check_json_size(field: &str, v: &Value) -> Result<(), ConfigError> {
    let n = serde_json::to_string(v)
        .map(|s| s.len())
        .unwrap_or(usize::MAX);
    if n > MAX_JSON_FIELD {
        return Err(ConfigError::new(format!(
            "{field} is {n} bytes of JSON, more than {MAX_JSON_FIELD}"
        )));
    }
    Ok(())
}

/// Check a design against the study box, with a clear message (wrong length, non-finite, out of
/// bounds). The same tolerance as the optimizer's.
pub fn check_design(bounds: &[(f64, f64)], x: &[f64]) -> Result<(), ConfigError> {
    skate_bo::space::to_unit(bounds, x)
        .map(|_| ())
        .map_err(|e| ConfigError::new(format!("design {x:?}: {e}")))
}

/// The per-trial training seed: a hash of the study seed and the trial number.
pub fn trial_seed(study_seed: u64, number: i64) -> u64 {
    let mut z = study_seed ^ (number as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_defaults_to_function_box() {
        let c = StudyConfig::parse(
            r#"
name = "f"
trial_budget = 10
[objective]
kind = "analytic"
function = "branin"
delay_ms = 5
"#,
        )
        .unwrap();
        let v = c.validate().unwrap();
        assert_eq!(v.bounds, vec![(-5.0, 10.0), (0.0, 15.0)]);
        assert_eq!(v.bo.failure.max_retries, 0);
    }

    #[test]
    fn rl_needs_space_and_bounds_within_half_pi() {
        let base = "name = \"r\"\ntrial_budget = 4\n[objective]\nkind = \"rl\"\n";
        let e = StudyConfig::parse(base).unwrap().validate().unwrap_err();
        assert!(e.message.contains("design.space"), "{}", e.message);
        let c = StudyConfig::parse(&format!(
            "{base}[design]\nspace = \"1d\"\nlower = [-2.0]\nupper = [0.5]\n"
        ))
        .unwrap();
        assert!(c.validate().unwrap_err().message.contains("pi/2"));
        let c = StudyConfig::parse(&format!(
            "{base}[design]\nspace = \"1d\"\nlower = [-0.5]\nupper = [0.5]\n"
        ))
        .unwrap();
        assert_eq!(c.validate().unwrap().bounds, vec![(-0.5, 0.5)]);
    }

    #[test]
    fn mirror_augmentation_only_where_every_design_is_symmetric() {
        let study = |space: &str, dim: usize| {
            let bounds = vec!["-0.5"; dim].join(", ");
            let upper = vec!["0.5"; dim].join(", ");
            StudyConfig::parse(&format!(
                "name = \"m\"\ntrial_budget = 4\n[objective]\nkind = \"rl\"\n[objective.trainer.ppo]\nsymmetry_augmentation = true\n[design]\nspace = \"{space}\"\nlower = [{bounds}]\nupper = [{upper}]\n"
            ))
            .unwrap()
            .validate()
        };
        assert!(study("1d", 1).is_ok());
        assert!(study("2d", 2).is_ok());
        // The box's centre (all zeros) is symmetric, but most 4D designs are not.
        let e = study("4d", 4).unwrap_err();
        assert!(e.message.contains("mirror image"), "{}", e.message);
    }

    #[test]
    fn unknown_fields_and_mixed_kinds_are_errors() {
        assert!(StudyConfig::parse("name=\"a\"\ntrial_budget=1\nbogus=1\n[objective]\nkind=\"analytic\"\nfunction=\"forrester\"").is_err());
        assert!(StudyConfig::parse("name=\"a\"\ntrial_budget=1\n[objective]\nkind=\"analytic\"\nfunction=\"forrester\"\ntrainer={}").is_err());
        assert!(
            StudyConfig::parse("name=\"a\"\ntrial_budget=1\n[objective]\nkind=\"analytic\"")
                .is_err()
        );
    }

    #[test]
    fn json_round_trip() {
        let c = StudyConfig::parse(r#"{"name":"a","trial_budget":3,"objective":{"kind":"analytic","function":"forrester"}}"#).unwrap();
        let s = serde_json::to_string(&c).unwrap();
        assert_eq!(StudyConfig::parse(&s).unwrap(), c);
    }

    const RECIPE: &str = r#"
seed = 9
threads = 1
[design]
kind = "plain"
[budget]
iterations = 40
num_envs = 16
[env]
command_frame = "world"
gait_clock_period = 0.4
[ppo]
symmetry_augmentation = true
learning_rate = 0.0005
"#;

    fn study_with(trainer: &str) -> String {
        format!(
            "name = \"r\"\ntrial_budget = 4\n[design]\nspace = \"1d\"\nlower = [0.0]\nupper = [1.0]\n[objective]\nkind = \"rl\"\n[objective.trainer]\n{trainer}"
        )
    }

    fn trainer_of(c: &StudyConfig) -> &Value {
        match &c.objective {
            ObjectiveSpec::Rl { trainer, .. } => trainer,
            other => panic!("not rl: {other:?}"),
        }
    }

    #[test]
    fn a_tracking_requirement_is_checked_and_applied() {
        let r = Requirement {
            max_lin_vel_error: Some(0.3),
            max_fall_rate: Some(0.05),
        };
        let t =
            |lin: f64, falls: f64| serde_json::json!({"lin_vel_error": lin, "fall_rate": falls});
        assert_eq!(r.missed(&t(0.25, 0.01)), None);
        let why = r.missed(&t(0.71, 0.086)).unwrap();
        assert!(
            why.contains("0.710 m/s > 0.3") && why.contains("8.6 %"),
            "{why}"
        );
        assert!(r.missed(&Value::Null).unwrap().contains("did not run"));
        for bad in ["max_lin_vel_error = -0.3", "max_fall_rate = nan"] {
            let text = format!(
                "name = \"r\"\ntrial_budget = 4\n[design]\nspace = \"1d\"\nlower = [0.0]\nupper = [1.0]\n[objective]\nkind = \"rl\"\n[objective.require]\n{bad}\n[objective.trainer]\n"
            );
            let e = StudyConfig::parse(&text).unwrap().validate().unwrap_err();
            assert!(
                format!("{e:?}").contains("objective.require"),
                "{bad}: {e:?}"
            );
        }
    }

    #[test]
    fn a_fine_tune_recipe_needs_the_study_to_name_its_policy() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("train")).unwrap();
        std::fs::write(
            dir.path().join("train/ft.toml"),
            format!("{RECIPE}[init]\npolicy = \"p.safetensors\"\niteration = 2000\n"),
        )
        .unwrap();
        std::fs::write(
            dir.path().join("s.toml"),
            study_with("recipe = \"train/ft.toml\"\n"),
        )
        .unwrap();
        let e = StudyConfig::from_file(&dir.path().join("s.toml")).unwrap_err();
        assert!(e.contains("objective.warm_start"), "{e}");
        // a warm start whose artifact is not an address, or that has none, is refused
        for (w, needle) in [
            ("artifact = \"abc\"\niteration = 1", "SHA-256"),
            ("iteration = 1", "artifact address"),
        ] {
            let text = format!(
                "name = \"r\"\ntrial_budget = 4\n[design]\nspace = \"1d\"\nlower = [0.0]\nupper = [1.0]\n[objective]\nkind = \"rl\"\n[objective.warm_start]\n{w}\n[objective.trainer]\n"
            );
            let e = StudyConfig::parse(&text).unwrap().validate().unwrap_err();
            assert!(format!("{e:?}").contains(needle), "{needle}: {e:?}");
        }
    }

    #[test]
    fn a_recipe_gives_its_tables_under_the_studys_overrides() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("train")).unwrap();
        std::fs::write(dir.path().join("train/r.toml"), RECIPE).unwrap();
        let study = study_with(
            "recipe = \"train/r.toml\"\ncheckpoint_every = 0\n[objective.trainer.budget]\niterations = 7\n[objective.trainer.ppo]\nthreads = 2\n",
        );
        std::fs::write(dir.path().join("s.toml"), &study).unwrap();
        let c = StudyConfig::from_file(&dir.path().join("s.toml")).unwrap();
        let t = trainer_of(&c);
        // the recipe's design, seed and threads are per-trial and dropped; `recipe` is gone
        for k in ["design", "seed", "threads", RECIPE_KEY] {
            assert!(t.get(k).is_none(), "{k} in {t}");
        }
        // overrides replace one key of a table and keep its siblings
        assert_eq!(t["budget"]["iterations"], 7);
        assert_eq!(t["budget"]["num_envs"], 16);
        assert_eq!(t["ppo"]["threads"], 2);
        assert_eq!(t["ppo"]["learning_rate"], 0.0005);
        assert_eq!(t["ppo"]["symmetry_augmentation"], true);
        assert_eq!(t["env"]["command_frame"], "world");
        assert_eq!(t["checkpoint_every"], 0);
        let v = c.clone().validate().unwrap();
        let cfg = rl_train_config(
            trainer_of(&v.config),
            skate_sim::DesignSpace::OneD,
            &[0.3],
            5,
            1,
            None,
        )
        .unwrap();
        assert_eq!(cfg.budget.iterations, 7);
        assert_eq!(cfg.seed, 5);
        assert_eq!(cfg.ppo.learning_rate, 0.0005);
        // the stored study is self-contained: its JSON parses back without the recipe file
        std::fs::remove_file(dir.path().join("train/r.toml")).unwrap();
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(StudyConfig::parse(&json).unwrap(), c);
        // with the recipe file gone, reading the study again is a clear error
        let e = StudyConfig::parse_in(&study, dir.path()).unwrap_err();
        assert!(e.contains("cannot read") && e.contains("r.toml"), "{e}");
    }

    #[test]
    fn a_bad_recipe_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let e = StudyConfig::parse_in(&study_with("recipe = 3\n"), dir.path()).unwrap_err();
        assert!(e.contains("must be the path"), "{e}");
        std::fs::write(dir.path().join("bad.toml"), "[budget\niterations = 3").unwrap();
        let e =
            StudyConfig::parse_in(&study_with("recipe = \"bad.toml\"\n"), dir.path()).unwrap_err();
        assert!(e.contains("is not a TOML config"), "{e}");
        std::fs::write(dir.path().join("chain.toml"), "recipe = \"bad.toml\"\n").unwrap();
        let e = StudyConfig::parse_in(&study_with("recipe = \"chain.toml\"\n"), dir.path())
            .unwrap_err();
        assert!(e.contains("do not chain"), "{e}");
        // a recipe with a typo is caught at creation, naming the field
        std::fs::write(dir.path().join("typo.toml"), "[budget]\niterationz = 3\n").unwrap();
        let c = StudyConfig::parse_in(&study_with("recipe = \"typo.toml\"\n"), dir.path()).unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.message.contains("iterationz"), "{}", e.message);
        // an unresolved recipe (a JSON study posted straight to the service) is refused
        let c = StudyConfig::parse(&study_with("recipe = \"r.toml\"\n")).unwrap();
        let e = c.validate().unwrap_err();
        assert!(
            e.message.contains("resolved when the study file is read"),
            "{}",
            e.message
        );
    }
}
