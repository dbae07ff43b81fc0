//! Loading the inputs of an analysis: policies (with the label their curves carry) and
//! command scripts, each failure naming its file.

use crate::error::{AnalysisError, io};
use skate_trainer::{CommandScript, Policy};
use std::path::Path;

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
        Err(e) => return Err(io(path, e)),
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
