//! The deterministic policy over training: every checkpoint of a run (or every k-th) evaluated
//! as `skate-train eval` does, on the training command distribution, and plotted against env
//! steps with issue 3's targets.
//!
//! Why: the training curves of [`crate::curves`] are of the stochastic policy, whose tracking
//! error sits far above the deterministic policy's (0.43 against 0.29 m/s for the shipped Base
//! Frame run) and whose falls are mostly exploration noise. Whether more budget would help, or
//! when a run stopped improving, is a question about the deterministic policy, and only
//! evaluating its checkpoints answers it.

use std::path::{Path, PathBuf};

use serde::Serialize;
use skate_trainer::eval::{SINCE_CHANGE_GROUP, evaluate_random};

use crate::error::{AnalysisError, io};
use crate::load_policy;
use crate::output::{cell, num};
use crate::plot::{Panel, Series, color, stacked};

/// Issue 3's targets, drawn as reference lines.
pub const LIN_TARGET: f64 = 0.2;
pub const YAW_TARGET: f64 = 0.3;
pub const FALL_TARGET: f64 = 0.02;

/// How each checkpoint is evaluated (`skate-train eval`'s random-command mode).
#[derive(Clone, Debug, Serialize)]
pub struct EvalSettings {
    pub episodes: usize,
    pub steps: usize,
    pub seed: u64,
}

/// One evaluated checkpoint.
#[derive(Clone, Debug, Serialize)]
pub struct CheckpointRow {
    pub label: String,
    pub iteration: u64,
    /// Env steps the learner had seen at the checkpoint: iteration x envs x steps per env.
    pub env_steps: u64,
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    pub fall_rate: f64,
    pub falls: usize,
    pub episodes: usize,
    pub cot: f64,
    pub speed: f64,
    /// Linear error from 2 s after a command change on (the steady part of the error); NaN
    /// (null in JSON) when the episodes were too short to get there.
    #[serde(serialize_with = "crate::output::ser_nan_null")]
    pub lin_vel_error_settled: f64,
    /// Standard error of `lin_vel_error` over the evaluation's environments.
    pub lin_vel_error_se: f64,
}

/// The checkpoints of a run folder (`DIR/checkpoints/iter_NNNNNN.safetensors`), by iteration.
/// A folder without any is an error naming it.
pub fn list(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>, AnalysisError> {
    let dir = run_dir.join("checkpoints");
    let entries = std::fs::read_dir(&dir).map_err(|e| io(&dir, e))?;
    let mut out: Vec<(u64, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            name.strip_prefix("iter_")
                .and_then(|s| s.strip_suffix(".safetensors"))
                .and_then(|s| s.parse::<u64>().ok())
                .map(|n| (n, e.path()))
        })
        .collect();
    if out.is_empty() {
        return Err(AnalysisError::Invalid(format!(
            "{} holds no iter_NNNNNN.safetensors checkpoint",
            dir.display()
        )));
    }
    out.sort();
    Ok(out)
}

/// Every `every`-th checkpoint of the list, always with the last one (the end of the run).
pub fn select(all: &[(u64, PathBuf)], every: usize) -> Vec<(u64, PathBuf)> {
    let every = every.max(1);
    let mut out: Vec<(u64, PathBuf)> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % every == 0)
        .map(|(_, c)| c.clone())
        .collect();
    if let Some(last) = all.last()
        && out.last().map(|c| c.0) != Some(last.0)
    {
        out.push(last.clone());
    }
    out
}

/// Evaluates one checkpoint. The iteration is the checkpoint's own (checked against its file
/// name), so a renamed file cannot put a point at the wrong place.
pub fn evaluate(
    label: &str,
    iteration: u64,
    path: &Path,
    s: &EvalSettings,
) -> Result<CheckpointRow, AnalysisError> {
    let policy = load_policy(path)?;
    let own = policy.ppo.iteration();
    if own != iteration {
        return Err(AnalysisError::Invalid(format!(
            "{} holds iteration {own}, its name says {iteration}",
            path.display()
        )));
    }
    let c = &policy.config;
    let env_steps = own * c.budget.num_envs as u64 * c.ppo.num_steps_per_env as u64;
    let r = evaluate_random(&policy, s.episodes, s.steps, s.seed)?;
    let settled = r
        .breakdown
        .iter()
        .rfind(|b| b.group == SINCE_CHANGE_GROUP)
        .filter(|b| b.fraction > 0.0)
        .map(|b| b.lin_vel_error)
        .unwrap_or(f64::NAN);
    Ok(CheckpointRow {
        label: label.to_string(),
        iteration: own,
        env_steps,
        lin_vel_error: r.lin_vel_error,
        yaw_rate_error: r.yaw_rate_error,
        fall_rate: r.fall_rate,
        falls: r.falls,
        episodes: r.episodes,
        cot: r.cot,
        speed: r.speed,
        lin_vel_error_settled: settled,
        lin_vel_error_se: r.lin_vel_error_se,
    })
}

pub fn csv(rows: &[CheckpointRow]) -> String {
    let mut s = String::from(
        "label,iteration,env_steps,lin_vel_error,lin_vel_error_settled,yaw_rate_error,falls,episodes,fall_rate,cot,speed,lin_vel_error_se\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            cell(&r.label),
            r.iteration,
            r.env_steps,
            num(r.lin_vel_error),
            num(r.lin_vel_error_settled),
            num(r.yaw_rate_error),
            r.falls,
            r.episodes,
            num(r.fall_rate),
            num(r.cot),
            num(r.speed),
            num(r.lin_vel_error_se),
        ));
    }
    s
}

/// Stacked panels: linear error (solid: all steps; dashed: from 2 s after a change), yaw-rate
/// error and fall rate against env steps, one colour per run, with the targets.
pub fn svg(rows: &[CheckpointRow]) -> String {
    let xl = "env steps (millions)";
    let mut lin = Panel::new(
        "Deterministic policy: linear-velocity error (solid), from 2 s after a command change (dashed)",
        xl,
        "m/s",
    );
    let mut yaw = Panel::new("Deterministic policy: yaw-rate error", xl, "rad/s");
    let mut fall = Panel::new(
        "Deterministic policy: episodes ending in a fall",
        xl,
        "fraction",
    );
    lin.hlines.push((LIN_TARGET, "target 0.2 m/s".into()));
    yaw.hlines.push((YAW_TARGET, "target 0.3 rad/s".into()));
    fall.hlines.push((FALL_TARGET, "target 2 %".into()));
    let mut labels: Vec<&str> = Vec::new();
    for r in rows {
        if !labels.contains(&r.label.as_str()) {
            labels.push(&r.label);
        }
    }
    for (k, label) in labels.iter().enumerate() {
        let c = color(k).to_string();
        let mine: Vec<&CheckpointRow> = rows.iter().filter(|r| r.label == *label).collect();
        let pts = |f: &dyn Fn(&CheckpointRow) -> f64| -> Vec<(f64, f64)> {
            mine.iter()
                .map(|r| (r.env_steps as f64 / 1e6, f(r)))
                .collect()
        };
        let series = |label: String, points, dashed| Series {
            label,
            color: c.clone(),
            points,
            dashed,
        };
        let best = mine
            .iter()
            .min_by(|a, b| a.lin_vel_error.total_cmp(&b.lin_vel_error))
            .expect("a label has at least one row");
        let last = mine.last().expect("a label has at least one row");
        lin.series.push(series(
            format!(
                "{label}: {:.3} m/s at the end, best {:.3} at {:.1} M steps",
                last.lin_vel_error,
                best.lin_vel_error,
                best.env_steps as f64 / 1e6
            ),
            pts(&|r| r.lin_vel_error),
            false,
        ));
        lin.series.push(series(
            String::new(),
            pts(&|r| r.lin_vel_error_settled),
            true,
        ));
        yaw.series
            .push(series(label.to_string(), pts(&|r| r.yaw_rate_error), false));
        fall.series
            .push(series(label.to_string(), pts(&|r| r.fall_rate), false));
    }
    // Falls of the deterministic policy are rare: a fixed 0-25 % scale keeps a few percent
    // readable, widened when a checkpoint falls more often.
    let most = rows.iter().map(|r| r.fall_rate).fold(0.0, f64::max);
    fall.y_range = Some((0.0, (1.05 * most).max(0.25)));
    stacked(&[lin, yaw, fall], 900.0, 300.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_checkpoints_by_iteration_and_selects_every_kth_with_the_last() {
        let dir = tempfile::tempdir().unwrap();
        assert!(list(dir.path()).is_err(), "no checkpoints folder");
        let ck = dir.path().join("checkpoints");
        std::fs::create_dir(&ck).unwrap();
        let e = list(dir.path()).err().unwrap();
        assert!(e.to_string().contains("no iter_"), "{e}");
        for n in [300, 100, 1000, 200, 400] {
            std::fs::write(ck.join(format!("iter_{n:06}.safetensors")), b"x").unwrap();
            std::fs::write(ck.join(format!("iter_{n:06}.env.json")), b"{}").unwrap();
        }
        std::fs::write(ck.join("notes.txt"), b"").unwrap();
        let all = list(dir.path()).unwrap();
        let iters: Vec<u64> = all.iter().map(|c| c.0).collect();
        assert_eq!(iters, vec![100, 200, 300, 400, 1000]);
        let pick: Vec<u64> = select(&all, 2).iter().map(|c| c.0).collect();
        assert_eq!(pick, vec![200, 400, 1000]);
        let pick: Vec<u64> = select(&all, 5).iter().map(|c| c.0).collect();
        assert_eq!(pick, vec![1000]);
        assert_eq!(select(&all, 0).len(), 5);
    }
}
