//! Trainer configs of RL studies: a study's `objective.trainer` recipe and warm start resolved
//! when the study file is read, and the per-trial `skate-train` config built from the merged
//! table ([`rl_train_config`]).

use serde::{Deserialize, Serialize};
use serde_json::Value;
use skate_sim::DesignSpace;

/// The key of `objective.trainer` that names a `skate-train` config (a path relative to the
/// study file) whose tables every design of the study trains with.
pub const RECIPE_KEY: &str = "recipe";

/// Keys of a `skate-train` config that a study sets per trial, dropped from a recipe.
const PER_TRIAL_KEYS: [&str; 3] = ["design", "seed", "threads"];

/// The study-level artifact of a fine-tune study: a design-conditioned policy (trained once per
/// design space with the trainer's `[design_range]`, e.g. `configs/train/conditioned-1d-base.toml`)
/// kept in the coordinator's artifact store. Every worker fetches it by its address, checks the
/// hash and starts each trial from it (the trainer's `[init]`); J is then the mean CoT over the
/// last window of that trial's own fine-tune on its design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmStart {
    /// SHA-256 address of the policy in the artifact store. `coordinator create` and
    /// `skate-local` fill it in from `policy`, and upload the file first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub artifact: Option<String>,
    /// A local policy file (relative to the study file), read when the study file is read and
    /// uploaded by the client; never stored (the stored study names the artifact only).
    #[serde(default, skip_serializing)]
    pub policy: Option<std::path::PathBuf>,
    /// The iteration of the pretraining's schedules that the fine-tunes continue from (its
    /// `budget.iterations`).
    #[serde(default)]
    pub iteration: usize,
}

/// Reads the warm start's local policy file (relative to `dir`): checks that it is a policy
/// and records its address, so that the client can upload it and the study names it.
pub(super) fn resolve_warm_start(w: &mut WarmStart, dir: &std::path::Path) -> Result<(), String> {
    let Some(rel) = &w.policy else {
        return Ok(());
    };
    let path = dir.join(rel);
    let bytes = std::fs::read(&path).map_err(|e| {
        format!(
            "objective.warm_start.policy: cannot read {}: {e}",
            path.display()
        )
    })?;
    skate_trainer::Policy::from_bytes(&bytes).map_err(|e| {
        format!(
            "objective.warm_start.policy: {} is not a trained policy: {e}",
            path.display()
        )
    })?;
    let sha = crate::sha::sha256_hex(&bytes);
    if let Some(given) = &w.artifact {
        if *given != sha {
            return Err(format!(
                "objective.warm_start: {} hashes to {sha}, not to the given artifact {given}",
                path.display()
            ));
        }
    }
    w.artifact = Some(sha);
    w.policy = Some(path);
    Ok(())
}

/// Replaces an RL study's `objective.trainer` table by its recipe's tables merged with the
/// study's own; a table without `recipe` stays as it is. Returns whether the recipe had an
/// `[init]` (dropped: a fine-tune study names its policy as `objective.warm_start`).
pub(super) fn resolve_recipe(trainer: &mut Value, dir: &std::path::Path) -> Result<bool, String> {
    let Value::Object(trainer) = trainer else {
        // not a table: validation says so
        return Ok(false);
    };
    let Some(recipe) = trainer.remove(RECIPE_KEY) else {
        return Ok(false);
    };
    let Value::String(rel) = &recipe else {
        return Err(format!(
            "objective.trainer.{RECIPE_KEY} must be the path of a skate-train config, got {recipe}"
        ));
    };
    let path = dir.join(&rel);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "objective.trainer.{RECIPE_KEY}: cannot read {}: {e}",
            path.display()
        )
    })?;
    let base: Value = toml::from_str(&text).map_err(|e| {
        format!(
            "objective.trainer.{RECIPE_KEY}: {} is not a TOML config: {e}",
            path.display()
        )
    })?;
    let Value::Object(mut base) = base else {
        return Err(format!(
            "objective.trainer.{RECIPE_KEY}: {} is not a table",
            path.display()
        ));
    };
    if base.contains_key(RECIPE_KEY) {
        return Err(format!(
            "objective.trainer.{RECIPE_KEY}: {} names a recipe itself; recipes do not chain",
            path.display()
        ));
    }
    for k in PER_TRIAL_KEYS {
        base.remove(k);
    }
    let had_init = base.remove("init").is_some();
    merge_tables(&mut base, std::mem::take(trainer));
    *trainer = base;
    Ok(had_init)
}

/// `over` onto `base`: tables merge key by key, anything else replaces.
fn merge_tables(base: &mut serde_json::Map<String, Value>, over: serde_json::Map<String, Value>) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(Value::Object(b)), Value::Object(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The trainer's config for one design of an RL study: the study's `objective.trainer` table
/// parsed as a [`skate_trainer::TrainRecipe`] (unknown fields, NaN and out-of-range values are
/// errors naming the field), with the design, the seed and the thread count filled in, and
/// validated by skate-trainer. `init`: the warm start's local policy file and the schedule
/// iteration it continues from.
pub fn rl_train_config(
    trainer: &Value,
    space: DesignSpace,
    design: &[f64],
    seed: u64,
    threads: usize,
    init: Option<(std::path::PathBuf, usize)>,
) -> Result<skate_trainer::TrainConfig, String> {
    let Value::Object(map) = trainer else {
        return Err("must be a table".into());
    };
    if map.contains_key(RECIPE_KEY) {
        return Err(format!(
            "`{RECIPE_KEY}` is resolved when the study file is read (coordinator create, skate-local); send the merged trainer table"
        ));
    }
    for k in PER_TRIAL_KEYS {
        if map.contains_key(k) {
            return Err(format!(
                "`{k}` is set by the coordinator for each trial; remove it from objective.trainer"
            ));
        }
    }
    if map.contains_key("init") {
        return Err(
            "`init` is set by the worker from objective.warm_start; remove it from objective.trainer"
                .into(),
        );
    }
    let recipe: skate_trainer::TrainRecipe =
        serde_json::from_value(trainer.clone()).map_err(|e| e.to_string())?;
    let design = skate_trainer::DesignSpec::Wheels {
        space,
        params: design.to_vec(),
    };
    let init = init.map(|(policy, iteration)| skate_trainer::WarmStart { policy, iteration });
    let cfg = recipe.into_config(design, seed, threads, init);
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(cfg)
}
