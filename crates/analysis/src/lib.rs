//! Analyses of trained skating policies (the paper's Sec. V):
//!
//! - [`dircot`]: steady-state cost of transport when tracking a body-frame velocity in every
//!   direction (Fig. 6), as a polar plot and CSV;
//! - [`stop`]: the stopping test from 2 m/s (the hockey stop of World Frame Command);
//! - [`heading`]: the angle between the body x-axis and the velocity under world-frame
//!   commands (the self-aligning behaviour);
//! - [`replay`]: a self-contained offline HTML page to watch a scripted rollout;
//! - [`curves`] and [`checkpoints`]: a run over training, from its metrics (the stochastic
//!   policy) and from its checkpoints evaluated deterministically.
//!
//! Everything runs [`skate_trainer::eval::run_script`] (or, for World Frame policies asked to
//! hold a body-frame direction, the same rollout with the command re-rotated every step, see
//! [`rollout`]) and is deterministic for a given seed. [`trial_artifacts`] bundles a replay and
//! a directional-CoT figure for the worker after each training.

pub mod checkpoints;
pub mod curves;
pub mod dircot;
pub mod error;
pub mod fidelity;
pub mod heading;
pub mod output;
pub mod plot;
pub mod replay;
pub mod rollout;
pub mod stop;

use std::path::Path;

pub use error::AnalysisError;
use skate_trainer::{CommandScript, Policy};

/// A policy with the label its curves carry (e.g. "walking", "human-engineered").
pub struct LabeledPolicy {
    pub label: String,
    pub policy: Policy,
}

/// Loads a `policy.safetensors`; a missing, empty, truncated or foreign file is a clear error
/// naming the file.
pub fn load_policy(path: impl AsRef<Path>) -> Result<Policy, AnalysisError> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(AnalysisError::MissingPolicy { path: shown });
        }
        Err(e) => return Err(error::io(path, e)),
    };
    if meta.len() == 0 {
        return Err(AnalysisError::EmptyPolicy { path: shown });
    }
    Policy::load(path).map_err(|cause| AnalysisError::BadPolicy { path: shown, cause })
}

/// Parses `label=path` (or a bare path, labelled by its parent folder's name) and loads it.
/// Splits a `LABEL=PATH` argument. A label may hold '=' ("psi=0.35=runs/a/policy.safetensors"),
/// so the split is the one whose rest exists (else the first '='); `None` when `spec` is a
/// path by itself or has no label.
pub fn split_label(spec: &str) -> Option<(&str, &str)> {
    if Path::new(spec).exists() {
        return None;
    }
    [spec.split_once('='), spec.rsplit_once('=')]
        .into_iter()
        .flatten()
        .filter(|(l, _)| !l.is_empty())
        .find(|(_, p)| Path::new(p).exists())
        .or(spec.split_once('=').filter(|(l, _)| !l.is_empty()))
}

pub fn load_labeled(spec: &str) -> Result<LabeledPolicy, AnalysisError> {
    let (label, path) = match split_label(spec) {
        Some((l, p)) => (l.to_string(), p.to_string()),
        _ => {
            let p = Path::new(spec);
            let label = p
                .parent()
                .and_then(|d| d.file_name())
                .or_else(|| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| spec.to_string());
            (label, spec.to_string())
        }
    };
    Ok(LabeledPolicy {
        label,
        policy: load_policy(&path)?,
    })
}

/// Loads a command script (TOML, as `skate-train eval --script`), naming the file on error.
pub fn load_script(path: impl AsRef<Path>) -> Result<CommandScript, AnalysisError> {
    let path = path.as_ref();
    CommandScript::from_file(path).map_err(|cause| AnalysisError::BadScript {
        path: path.display().to_string(),
        cause,
    })
}

/// One artifact of a trial: (kind, MIME type, bytes).
pub type Artifact = (String, String, Vec<u8>);

/// Per-trial artifacts for the worker, cheap (about a second on one core, no thread pool):
/// `("replay", "text/html; charset=utf-8", ..)`, the replay of [`replay::default_script`], and
/// `("dircot", "image/svg+xml", ..)`, the directional CoT of [`dircot::DirCotConfig::quick`]
/// (every 30 deg at 1.5 m/s, 1.5 s spin-up + 2.5 s measured).
pub fn trial_artifacts(policy: &Policy, label: &str) -> Result<Vec<Artifact>, AnalysisError> {
    let script = replay::default_script();
    let trace = rollout::trace(policy, &script, 0, rollout::WorldMode::AsScripted)?;
    let html = replay::html(policy, label, &script, &trace)?;
    let cfg = dircot::DirCotConfig::quick();
    let rows = dircot::run_one(policy, label, &cfg)?;
    let svg = dircot::polar_svg(&rows, &cfg);
    Ok(vec![
        (
            "replay".into(),
            "text/html; charset=utf-8".into(),
            html.into_bytes(),
        ),
        ("dircot".into(), "image/svg+xml".into(), svg.into_bytes()),
    ])
}
