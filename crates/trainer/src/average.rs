//! Weight averaging of a run's late checkpoints (checkpoint averaging, as in stochastic weight
//! averaging, Izmailov et al. 2018): the actor of the shipped policy becomes the mean of the
//! actors of several saved iterates.
//!
//! Why: late in training the deterministic policy's fall rate moves a lot between checkpoints
//! 100 iterations apart (0.8-17.9 % of held-out episodes, docs/results.md) while its tracking moves
//! little, i.e. the last iterate carries the noise of its last few updates. An average over
//! iterates that share one basin keeps what they agree on and cancels part of that noise.
//!
//! Only the actor is averaged. The newest checkpoint supplies everything else: the observation
//! normaliser (late in training its statistics barely move, and the actor is only ever run
//! through one normaliser), the log-std, the critic, the optimizer state and the config. The
//! result is a policy file for `eval`, not a training state to resume from.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{TrainError, io};
use crate::eval::Policy;

/// Metadata key listing the iterations an averaged policy was made from.
pub const AVERAGED_KEY: &str = "skate.averaged_iterations";

/// What [`average_checkpoints`] made.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AverageReport {
    /// The iterations whose actors were averaged, oldest first.
    pub iterations: Vec<u64>,
    pub out: PathBuf,
}

/// Averages the actors of the checkpoints `paths` (all of one design, command frame and
/// architecture; at least one) into a policy written to `out`; the last path supplies the rest
/// of the policy (see the module docs). Any mismatch is an error and writes nothing.
pub fn average_checkpoints(
    paths: &[(u64, PathBuf)],
    out: &Path,
) -> Result<AverageReport, TrainError> {
    let (_, newest_path) = paths
        .last()
        .ok_or_else(|| TrainError::Config("average: no checkpoint to average".into()))?;
    let averaged = average_policy(paths)?;
    let newest_bytes = std::fs::read(newest_path).map_err(|e| io(newest_path.display(), e))?;
    let iterations: Vec<u64> = paths.iter().map(|(i, _)| *i).collect();
    let mut meta: HashMap<String, String> = skate_ppo::checkpoint::read_metadata(&newest_bytes)?;
    meta.insert(
        AVERAGED_KEY.to_string(),
        serde_json::to_string(&iterations).map_err(|e| TrainError::Io(e.to_string()))?,
    );
    // written beside and renamed over, so a stop mid-write never leaves a truncated policy
    let tmp = out.with_extension("safetensors.tmp");
    averaged.ppo.save_with_metadata(&tmp, &meta)?;
    std::fs::rename(&tmp, out).map_err(|e| io(out.display(), e))?;
    Ok(AverageReport {
        iterations,
        out: out.to_path_buf(),
    })
}

/// The policy [`average_checkpoints`] writes, in memory: the mean actor of `paths` (at least
/// one, all of one design, command frame and network) with the rest of the newest (the last
/// path). For tools that evaluate "what `[averaging]` would have shipped had the run stopped
/// here" at many points of a run without writing a file for each.
pub fn average_policy(paths: &[(u64, PathBuf)]) -> Result<Policy, TrainError> {
    let ((_, newest_path), older) = paths
        .split_last()
        .ok_or_else(|| TrainError::Config("average: no checkpoint to average".into()))?;
    let mut newest = Policy::load(newest_path)
        .map_err(|e| TrainError::Config(format!("{}: {e}", newest_path.display())))?;
    let mut sum: Vec<f64> = newest
        .ppo
        .actor()
        .params()
        .iter()
        .map(|&x| x as f64)
        .collect();
    for (_, path) in older {
        let p = Policy::load(path)
            .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        let same = p.ppo.actor().sizes() == newest.ppo.actor().sizes()
            && p.ppo.obs_dim() == newest.ppo.obs_dim()
            && p.config.design == newest.config.design
            && p.config.env.command_frame == newest.config.env.command_frame;
        if !same {
            return Err(TrainError::Config(format!(
                "average: {} is not of the same design, command frame and network as {}",
                path.display(),
                newest_path.display()
            )));
        }
        for (s, &x) in sum.iter_mut().zip(p.ppo.actor().params()) {
            *s += x as f64;
        }
    }
    let n = paths.len() as f64;
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    newest.ppo.set_actor_params(&mean)?;
    Ok(newest)
}
