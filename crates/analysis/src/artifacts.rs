//! The figures a worker attaches to every trained trial.

use crate::error::AnalysisError;
use crate::{dircot, replay, rollout};
use skate_trainer::Policy;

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
