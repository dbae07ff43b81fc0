//! The layout of a training run folder, in one place: every reader and writer of a run
//! (training, resume, checkpoint selection and averaging, policy loading, the worker's upload)
//! names its files through this module.
//!
//! - `config.toml`: the resolved config of the run;
//! - `metrics.jsonl`: one [`crate::IterationMetrics`] per line;
//! - `checkpoints/iter_NNNNNN.safetensors` (+ `.env.json`): resumable checkpoints;
//! - `policy.safetensors`: the final policy (a skate-ppo checkpoint whose metadata carries the
//!   training config under [`CONFIG_KEY`], so evaluation needs nothing else);
//! - `summary.json`: the [`crate::TrainSummary`], J included.

use std::path::{Path, PathBuf};

use crate::error::{TrainError, io};

/// Metadata key of the training config inside a policy checkpoint.
pub const CONFIG_KEY: &str = "skate.train_config";

/// The resolved config of the run.
pub fn config_path(run_dir: &Path) -> PathBuf {
    run_dir.join("config.toml")
}

/// One JSON line per iteration.
pub fn metrics_path(run_dir: &Path) -> PathBuf {
    run_dir.join("metrics.jsonl")
}

/// The final policy.
pub fn policy_path(run_dir: &Path) -> PathBuf {
    run_dir.join("policy.safetensors")
}

/// The training summary, J included.
pub fn summary_path(run_dir: &Path) -> PathBuf {
    run_dir.join("summary.json")
}

/// The folder of the resumable checkpoints.
pub fn checkpoints_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoints")
}

/// Where a run folder keeps the checkpoint of `iteration`.
pub fn checkpoint_path(run_dir: &Path, iteration: u64) -> PathBuf {
    checkpoints_dir(run_dir).join(format!("iter_{iteration:06}.safetensors"))
}

/// The environment snapshot saved beside a checkpoint (`.env.json`), which a resume restores
/// so that it continues the same rollouts.
pub fn env_snapshot_path(checkpoint: &Path) -> PathBuf {
    checkpoint.with_extension("env.json")
}

/// The iteration of a checkpoint file name written by [`checkpoint_path`], if it is one.
pub fn checkpoint_iteration(file_name: &str) -> Option<u64> {
    file_name
        .strip_prefix("iter_")?
        .strip_suffix(".safetensors")?
        .parse::<u64>()
        .ok()
}

/// The saved checkpoints of a run folder with `from <= iteration <= to`, oldest first.
pub fn checkpoints_between(
    run_dir: &Path,
    from: u64,
    to: u64,
) -> Result<Vec<(u64, PathBuf)>, TrainError> {
    let mut found: Vec<(u64, PathBuf)> = checkpoints(run_dir)?
        .into_iter()
        .filter(|(n, _)| from <= *n && *n <= to)
        .collect();
    found.sort();
    Ok(found)
}

/// The newest checkpoint of a run folder: its iteration and path.
pub fn newest_checkpoint(run_dir: &Path) -> Result<(u64, PathBuf), TrainError> {
    checkpoints(run_dir)?
        .into_iter()
        .max_by_key(|(n, _)| *n)
        .ok_or_else(|| {
            let dir = checkpoints_dir(run_dir);
            TrainError::Resume(format!("no checkpoint in {}", dir.display()))
        })
}

/// Every checkpoint file of the run folder, in directory order.
fn checkpoints(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>, TrainError> {
    let dir = checkpoints_dir(run_dir);
    let entries = std::fs::read_dir(&dir).map_err(|e| io(dir.display(), e))?;
    Ok(entries
        .flatten()
        .filter_map(|e| {
            Some((
                checkpoint_iteration(&e.file_name().to_string_lossy())?,
                e.path(),
            ))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoint_names_round_trip() {
        let p = checkpoint_path(Path::new("run"), 1200);
        assert_eq!(p, Path::new("run/checkpoints/iter_001200.safetensors"));
        let name = p.file_name().unwrap().to_string_lossy();
        assert_eq!(checkpoint_iteration(&name), Some(1200));
        assert_eq!(checkpoint_iteration("iter_001200.env.json"), None);
        assert_eq!(checkpoint_iteration("policy.safetensors"), None);
        assert_eq!(
            env_snapshot_path(&p),
            Path::new("run/checkpoints/iter_001200.env.json")
        );
    }

    #[test]
    fn newest_and_between_read_only_checkpoints() {
        let dir = std::env::temp_dir().join(format!("skate-run-dir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(checkpoints_dir(&dir)).unwrap();
        for it in [100, 300, 200] {
            std::fs::write(checkpoint_path(&dir, it), b"").unwrap();
            std::fs::write(env_snapshot_path(&checkpoint_path(&dir, it)), b"").unwrap();
        }
        std::fs::write(checkpoints_dir(&dir).join("notes.txt"), b"").unwrap();
        assert_eq!(newest_checkpoint(&dir).unwrap().0, 300);
        let between: Vec<u64> = checkpoints_between(&dir, 150, 300)
            .unwrap()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(between, [200, 300]);
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(newest_checkpoint(&dir), Err(TrainError::Io(_))));
    }
}
