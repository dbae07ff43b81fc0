//! The deterministic policy over training: every checkpoint of a run (or every k-th) evaluated
//! as `skate-train eval` does, on the training command distribution, and plotted against env
//! steps with the tracking targets.
//!
//! Why: the training curves of [`crate::curves`] are of the stochastic policy, whose tracking
//! error sits far above the deterministic policy's (0.43 against 0.29 m/s for the shipped Base
//! Frame run) and whose falls are mostly exploration noise. Whether more budget would help, or
//! when a run stopped improving, is a question about the deterministic policy, and only
//! evaluating its checkpoints answers it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use skate_trainer::eval::{EvalReport, SINCE_CHANGE_GROUP, evaluate_random};

use crate::error::{AnalysisError, io};
use crate::output::{cell, num};
use crate::plot::{Panel, Series, color, stacked};
use crate::policy::load_policy;

/// The tracking targets, drawn as reference lines.
pub const LIN_TARGET: f64 = 0.2;
pub const YAW_TARGET: f64 = 0.3;
pub const FALL_TARGET: f64 = 0.02;

/// How each checkpoint is evaluated (`skate-train eval`'s random-command mode).
#[derive(Clone, Debug, Serialize)]
pub struct EvalSettings {
    /// Episodes (parallel environments) per seed.
    pub episodes: usize,
    pub steps: usize,
    /// One evaluation per seed, pooled: `[777, 778]` with 256 episodes is the 512-episode test
    /// set of docs/results.md.
    pub seeds: Vec<u64>,
    /// 0: each checkpoint as saved. W > 0: at each checkpoint k, the mean actor of the saved
    /// checkpoints k - W ..= k, i.e. what `[averaging] iterations = W` would have shipped had
    /// the run stopped at k.
    pub average: u64,
}

/// One evaluated checkpoint.
#[derive(Clone, Debug, Serialize)]
pub struct CheckpointRow {
    pub label: String,
    pub iteration: u64,
    /// Env steps the learner had seen at the checkpoint: iteration x envs x steps per env.
    pub env_steps: u64,
    /// Training wall clock (s) at the checkpoint, from the run's metrics.jsonl; `None` when the
    /// run folder has no line for that iteration.
    pub wall_seconds: Option<f64>,
    /// The iterations whose actors were averaged (just `iteration` without averaging).
    pub averaged: Vec<u64>,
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

impl CheckpointRow {
    /// Whether the row meets all three of the tracking targets: linear error <= 0.2 m/s, yaw-rate
    /// error <= 0.3 rad/s, falls in under 2 % of episodes.
    pub fn meets_targets(&self) -> bool {
        self.lin_vel_error <= LIN_TARGET
            && self.yaw_rate_error <= YAW_TARGET
            && self.fall_rate < FALL_TARGET
    }
}

/// The checkpoints of a run folder (`DIR/checkpoints/iter_NNNNNN.safetensors`), by iteration.
/// A folder without any is an error naming it.
pub fn list(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>, AnalysisError> {
    let dir = skate_trainer::run_dir::checkpoints_dir(run_dir);
    let entries = std::fs::read_dir(&dir).map_err(|e| io(&dir, e))?;
    let mut out: Vec<(u64, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            Some((
                skate_trainer::run_dir::checkpoint_iteration(&name)?,
                e.path(),
            ))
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

/// The checkpoints of `all` that `[averaging] iterations = average` averages at `iteration`
/// (those in `iteration - average ..= iteration`, oldest first; with `average = 0` only the one
/// at `iteration`), as the trainer picks them at the end of a run.
pub fn window(all: &[(u64, PathBuf)], iteration: u64, average: u64) -> Vec<(u64, PathBuf)> {
    let from = iteration.saturating_sub(average);
    all.iter()
        .filter(|(it, _)| from <= *it && *it <= iteration)
        .cloned()
        .collect()
}

/// Training wall clock by iteration, from a run folder's metrics.jsonl (`wall_seconds` of each
/// line). A run without the file gives an empty map; a line that does not parse (the last one
/// of a run killed mid-write) is skipped.
pub fn wall_clock(run_dir: &Path) -> Result<HashMap<u64, f64>, AnalysisError> {
    #[derive(Deserialize)]
    struct Line {
        iteration: u64,
        wall_seconds: f64,
    }
    let path = skate_trainer::run_dir::metrics_path(run_dir);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(HashMap::new()),
        Err(e) => return Err(io(&path, e)),
    };
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<Line>(l).ok())
        .map(|l| (l.iteration, l.wall_seconds))
        .collect())
}

/// Evaluates the policy of one checkpoint, or the mean actor of `window` (oldest first; its
/// last entry is the checkpoint at `iteration`) on every seed of `s`, pooled. The iteration is
/// the newest checkpoint's own (checked against its file name), so a renamed file cannot put a
/// point at the wrong place.
pub fn evaluate(
    label: &str,
    iteration: u64,
    window: &[(u64, PathBuf)],
    s: &EvalSettings,
) -> Result<CheckpointRow, AnalysisError> {
    let Some((named, path)) = window.last() else {
        return Err(AnalysisError::Invalid(format!(
            "{label}: no checkpoint at iteration {iteration}"
        )));
    };
    if *named != iteration {
        return Err(AnalysisError::Invalid(format!(
            "{label}: the newest checkpoint of the window is {named}, not {iteration}"
        )));
    }
    if s.seeds.is_empty() {
        return Err(AnalysisError::Invalid("no evaluation seed".into()));
    }
    let policy = if window.len() == 1 {
        load_policy(path)?
    } else {
        skate_trainer::average_policy(window)?
    };
    let own = policy.ppo.iteration();
    if own != iteration {
        return Err(AnalysisError::Invalid(format!(
            "{} holds iteration {own}, its name says {iteration}",
            path.display()
        )));
    }
    let c = &policy.config;
    let env_steps = own * c.budget.num_envs as u64 * c.ppo.num_steps_per_env as u64;
    let mut pool = Pool::default();
    for &seed in &s.seeds {
        pool.add(&evaluate_random(&policy, s.episodes, s.steps, seed)?);
    }
    Ok(pool.row(label, own, env_steps, window))
}

/// Several evaluations of one policy as one: every evaluation runs the same number of
/// environments for the same number of steps, so the step means are weighted by steps, the
/// falls and episodes add up, and the standard errors combine as those of a mean of
/// independent means.
#[derive(Default)]
struct Pool {
    steps: f64,
    lin: f64,
    yaw: f64,
    cot: f64,
    speed: f64,
    settled: f64,
    settled_steps: f64,
    se_sq: f64,
    falls: usize,
    episodes: usize,
    n: usize,
}

impl Pool {
    fn add(&mut self, r: &EvalReport) {
        let w = r.steps as f64;
        self.steps += w;
        self.lin += w * r.lin_vel_error;
        self.yaw += w * r.yaw_rate_error;
        self.cot += w * r.cot;
        self.speed += w * r.speed;
        if let Some(b) = r
            .breakdown
            .iter()
            .rfind(|b| b.group == SINCE_CHANGE_GROUP)
            .filter(|b| b.fraction > 0.0)
        {
            self.settled += w * b.fraction * b.lin_vel_error;
            self.settled_steps += w * b.fraction;
        }
        self.se_sq += r.lin_vel_error_se * r.lin_vel_error_se;
        self.falls += r.falls;
        self.episodes += r.episodes;
        self.n += 1;
    }

    fn row(
        &self,
        label: &str,
        iteration: u64,
        env_steps: u64,
        window: &[(u64, PathBuf)],
    ) -> CheckpointRow {
        let mean = |x: f64| x / self.steps.max(1.0);
        CheckpointRow {
            label: label.to_string(),
            iteration,
            env_steps,
            wall_seconds: None,
            averaged: window.iter().map(|(it, _)| *it).collect(),
            lin_vel_error: mean(self.lin),
            yaw_rate_error: mean(self.yaw),
            fall_rate: self.falls as f64 / self.episodes.max(1) as f64,
            falls: self.falls,
            episodes: self.episodes,
            cot: mean(self.cot),
            speed: mean(self.speed),
            lin_vel_error_settled: if self.settled_steps > 0.0 {
                self.settled / self.settled_steps
            } else {
                f64::NAN
            },
            lin_vel_error_se: self.se_sq.sqrt() / self.n.max(1) as f64,
        }
    }
}

/// Where along a run its evaluated checkpoints met the three tracking targets.
#[derive(Clone, Debug, Serialize)]
pub struct Reached {
    pub label: String,
    /// The first evaluated checkpoint that meets them.
    pub first: Option<Mark>,
    /// The first evaluated checkpoint from which every later one meets them as well: the
    /// figure to quote as "reached after", since one row can meet them by the noise of its
    /// evaluation.
    pub held: Option<Mark>,
}

/// A point of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Mark {
    pub iteration: u64,
    pub env_steps: u64,
    pub wall_seconds: Option<f64>,
}

/// [`Reached`] for every label of `rows`, in the order the labels first appear (each label's
/// rows in iteration order, as the command evaluates them).
pub fn reached(rows: &[CheckpointRow]) -> Vec<Reached> {
    let mut labels: Vec<&str> = Vec::new();
    for r in rows {
        if !labels.contains(&r.label.as_str()) {
            labels.push(&r.label);
        }
    }
    let mark = |r: &CheckpointRow| Mark {
        iteration: r.iteration,
        env_steps: r.env_steps,
        wall_seconds: r.wall_seconds,
    };
    labels
        .into_iter()
        .map(|label| {
            let mine: Vec<&CheckpointRow> = rows.iter().filter(|r| r.label == label).collect();
            let first = mine.iter().find(|r| r.meets_targets()).map(|r| mark(r));
            let misses_after = mine.iter().rposition(|r| !r.meets_targets());
            let held = match misses_after {
                None => mine.first().map(|r| mark(r)),
                Some(i) => mine.get(i + 1).map(|r| mark(r)),
            };
            Reached {
                label: label.to_string(),
                first,
                held,
            }
        })
        .collect()
}

/// One line per label for the log: where the targets were first met and held.
pub fn describe(r: &Reached) -> String {
    let at = |m: &Mark| {
        let wall = m
            .wall_seconds
            .map(|w| format!(", {w:.0} s"))
            .unwrap_or_default();
        format!(
            "iteration {} ({:.2} M env steps{wall})",
            m.iteration,
            m.env_steps as f64 / 1e6
        )
    };
    match (&r.first, &r.held) {
        (None, _) => format!(
            "{}: no evaluated checkpoint meets the tracking targets",
            r.label
        ),
        (Some(f), Some(h)) => format!(
            "{}: the tracking targets first met at {}, held from {} on",
            r.label,
            at(f),
            at(h)
        ),
        (Some(f), None) => format!(
            "{}: the tracking targets first met at {}, not held to the end",
            r.label,
            at(f)
        ),
    }
}

pub fn csv(rows: &[CheckpointRow]) -> String {
    let mut s = String::from(
        "label,iteration,env_steps,wall_seconds,averaged_from,lin_vel_error,lin_vel_error_settled,yaw_rate_error,falls,episodes,fall_rate,cot,speed,lin_vel_error_se\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            cell(&r.label),
            r.iteration,
            r.env_steps,
            r.wall_seconds.map(num).unwrap_or_default(),
            r.averaged.first().copied().unwrap_or(r.iteration),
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
    // with averaging each point is the policy `[averaging]` would have shipped at that point
    let what = if rows.iter().any(|r| r.averaged.len() > 1) {
        "Averaged deterministic policy"
    } else {
        "Deterministic policy"
    };
    let mut lin = Panel::new(
        &format!("{what}: linear-velocity error (solid), from 2 s after a command change (dashed)"),
        xl,
        "m/s",
    );
    let mut yaw = Panel::new(&format!("{what}: yaw-rate error"), xl, "rad/s");
    let mut fall = Panel::new(
        &format!("{what}: episodes ending in a fall"),
        xl,
        "fraction",
    );
    let reached = reached(rows);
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
        let held = reached
            .iter()
            .find(|r| r.label == *label)
            .and_then(|r| r.held.as_ref())
            .map(|m| {
                format!(
                    "; all targets met from {:.1} M steps",
                    m.env_steps as f64 / 1e6
                )
            })
            .unwrap_or_default();
        lin.series.push(series(
            format!(
                "{label}: {:.3} m/s at the end, best {:.3} at {:.1} M steps{held}",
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

    fn row(label: &str, iteration: u64, lin: f64, yaw: f64, falls: usize) -> CheckpointRow {
        CheckpointRow {
            label: label.into(),
            iteration,
            env_steps: iteration * 10,
            wall_seconds: Some(iteration as f64 / 2.0),
            averaged: vec![iteration],
            lin_vel_error: lin,
            yaw_rate_error: yaw,
            fall_rate: falls as f64 / 100.0,
            falls,
            episodes: 100,
            cot: 1.0,
            speed: 1.0,
            lin_vel_error_settled: f64::NAN,
            lin_vel_error_se: 0.0,
        }
    }

    #[test]
    fn targets_are_first_met_and_held_per_label() {
        let rows = vec![
            // a: met at 2 by luck, missed at 3 (falls), met from 4 to the end
            row("a", 1, 0.30, 0.20, 0),
            row("a", 2, 0.19, 0.20, 1),
            row("a", 3, 0.19, 0.20, 2),
            row("a", 4, 0.20, 0.30, 1),
            row("a", 5, 0.18, 0.25, 0),
            // b: never; c: met at 1 and lost at the end
            row("b", 1, 0.25, 0.10, 0),
            row("b", 2, 0.19, 0.31, 0),
            row("c", 1, 0.10, 0.10, 0),
            row("c", 2, 0.10, 0.10, 5),
        ];
        assert!(!rows[2].meets_targets(), "2 % falls is not under 2 %");
        assert!(rows[3].meets_targets(), "the targets themselves meet them");
        let r = reached(&rows);
        assert_eq!(
            r.iter().map(|r| r.label.as_str()).collect::<Vec<_>>(),
            vec!["a", "b", "c"]
        );
        let a = &r[0];
        assert_eq!(a.first.as_ref().map(|m| m.iteration), Some(2));
        let held = a.held.as_ref().unwrap();
        assert_eq!((held.iteration, held.env_steps), (4, 40));
        assert_eq!(held.wall_seconds, Some(2.0));
        assert!(
            describe(a).contains("held from iteration 4"),
            "{}",
            describe(a)
        );
        assert!(r[1].first.is_none() && r[1].held.is_none());
        assert!(describe(&r[1]).contains("no evaluated checkpoint"));
        assert_eq!(r[2].first.as_ref().map(|m| m.iteration), Some(1));
        assert!(r[2].held.is_none());
        assert!(describe(&r[2]).contains("not held"));
        assert!(svg(&rows).contains("all targets met from 0.0 M steps"));
    }
}
