//! Does a cheap design evaluation rank designs as full training does? Full-budget runs (the
//! ground truth, several seeds of a design allowed) and cheap runs (e.g. fine-tunes of a
//! design-conditioned policy) of the same designs are paired by design; the comparison gives
//! the Spearman rank correlation of the two J over the designs, where each puts its argmin, the
//! bias and spread of cheap minus full J, the seed-to-seed spread of the full J, and how well
//! each run's policy tracks commands (a design scored by a policy that cannot skate is scored
//! wrongly).
//!
//! A cheap run's J can also be read at earlier iterations (`at`): the J of its metrics line at
//! that iteration is the J a shorter run of the same kind would have reported (the window is the
//! last `window_steps` steps before it, and nothing before it depends on the budget), and the
//! checkpoint saved there is that shorter run's policy.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use skate_trainer::{DesignSpec, Policy, TrainSummary, evaluate_random};

use crate::error::AnalysisError;
use crate::error::io;

/// One run folder read back: its design, seed, J and the tracking of its policy.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub dir: PathBuf,
    pub design: Vec<f64>,
    pub seed: u64,
    /// The iteration J was read at (the run's last unless `at` asked for an earlier one).
    pub iteration: usize,
    pub env_steps: u64,
    pub j: f64,
    pub j_sem: f64,
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    pub fall_rate: f64,
}

/// Evaluation settings of the policies' tracking check.
#[derive(Clone, Copy, Debug)]
pub struct TrackingCheck {
    pub episodes: usize,
    pub steps: usize,
    pub seed: u64,
}

fn summary(dir: &Path) -> Result<TrainSummary, AnalysisError> {
    let p = skate_trainer::run_dir::summary_path(dir);
    let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
    serde_json::from_str(&text).map_err(|e| {
        AnalysisError::Invalid(format!("{}: not a training summary: {e}", p.display()))
    })
}

/// The metrics line of `iteration` in a run's metrics.jsonl.
fn metrics_at(
    dir: &Path,
    iteration: usize,
) -> Result<skate_trainer::IterationMetrics, AnalysisError> {
    let p = skate_trainer::run_dir::metrics_path(dir);
    let text = std::fs::read_to_string(&p).map_err(|e| io(&p, e))?;
    text.lines()
        .filter_map(|l| serde_json::from_str::<skate_trainer::IterationMetrics>(l).ok())
        .find(|m| m.iteration == iteration)
        .ok_or_else(|| {
            AnalysisError::Invalid(format!("{} has no iteration {iteration}", p.display()))
        })
}

/// Reads a finished run folder: J at its end (or at `at`, from its metrics and the checkpoint
/// saved there) and the tracking of that policy.
pub fn load_run(
    dir: &Path,
    at: Option<usize>,
    check: TrackingCheck,
) -> Result<RunResult, AnalysisError> {
    let s = summary(dir)?;
    let (iteration, env_steps, j, j_sem, policy_path) = match at {
        None => (
            s.iterations,
            s.env_steps,
            s.j,
            s.j_sem,
            s.checkpoint.clone(),
        ),
        Some(k) if k == s.iterations => (
            s.iterations,
            s.env_steps,
            s.j,
            s.j_sem,
            s.checkpoint.clone(),
        ),
        Some(k) => {
            let m = metrics_at(dir, k)?;
            let p = skate_trainer::run_dir::checkpoint_path(dir, k as u64);
            (k, m.env_steps, m.j, m.j_sem, p)
        }
    };
    // the policy file: relative paths in the summary are relative to where it was trained
    let policy_path = if policy_path.exists() {
        policy_path
    } else {
        dir.join(policy_path.file_name().unwrap_or_default())
    };
    let policy = Policy::load(&policy_path).map_err(|cause| AnalysisError::BadPolicy {
        path: policy_path.display().to_string(),
        cause,
    })?;
    let design = match &policy.config.design {
        DesignSpec::Wheels { params, .. } => params.clone(),
        DesignSpec::Plain => Vec::new(),
    };
    let r = evaluate_random(&policy, check.episodes, check.steps, check.seed).map_err(|e| {
        AnalysisError::Invalid(format!("evaluating {}: {e}", policy_path.display()))
    })?;
    Ok(RunResult {
        dir: dir.to_path_buf(),
        design,
        seed: policy.config.seed,
        iteration,
        env_steps,
        j,
        j_sem,
        lin_vel_error: r.lin_vel_error,
        yaw_rate_error: r.yaw_rate_error,
        fall_rate: r.fall_rate,
    })
}

/// One design of the comparison.
#[derive(Clone, Debug, Serialize)]
pub struct DesignRow {
    pub design: Vec<f64>,
    /// Mean J of the full runs of this design, and each run's J (one per seed).
    pub full_j: f64,
    pub full_js: Vec<f64>,
    pub full_lin_vel_error: f64,
    pub full_fall_rate: f64,
    pub cheap_j: f64,
    pub cheap_j_sem: f64,
    pub cheap_lin_vel_error: f64,
    pub cheap_yaw_rate_error: f64,
    pub cheap_fall_rate: f64,
    pub cheap_env_steps: u64,
}

/// How the cheap J agrees with the full J over the designs both measured.
#[derive(Clone, Debug, Serialize)]
pub struct Agreement {
    pub rows: Vec<DesignRow>,
    /// Spearman's rank correlation of cheap and full J (average ranks for ties); NaN with fewer
    /// than 3 designs.
    pub spearman: f64,
    pub argmin_full: Vec<f64>,
    pub argmin_cheap: Vec<f64>,
    /// Largest coordinate distance between the two argmins.
    pub argmin_distance: f64,
    /// Mean and standard deviation over designs of cheap J - full J.
    pub bias: f64,
    pub spread: f64,
    /// The seed-to-seed standard deviation of full J, pooled over designs with 2+ seeds
    /// (`None` without replicates).
    pub full_seed_sd: Option<f64>,
    /// Mean env steps of a cheap run and of a full run.
    pub cheap_env_steps: f64,
    pub full_env_steps: f64,
}

/// Designs are the same when every coordinate agrees to 1e-6 rad.
fn key(d: &[f64]) -> Vec<i64> {
    d.iter().map(|x| (x * 1e6).round() as i64).collect()
}

/// Average ranks (1-based) of `v`, ties sharing the mean of their ranks.
pub fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut k = i;
        while k + 1 < idx.len() && v[idx[k + 1]] == v[idx[i]] {
            k += 1;
        }
        let avg = (i + k) as f64 / 2.0 + 1.0;
        for &j in &idx[i..=k] {
            r[j] = avg;
        }
        i = k + 1;
    }
    r
}

/// Spearman's rho: the Pearson correlation of the ranks.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n as f64
}

/// Pairs full and cheap runs by design and measures their agreement; a cheap design without a
/// full run (or the reverse) is left out, and `spearman` needs at least three designs.
pub fn compare(full: &[RunResult], cheap: &[RunResult]) -> Result<Agreement, AnalysisError> {
    let mut by_design: BTreeMap<Vec<i64>, Vec<&RunResult>> = BTreeMap::new();
    for r in full {
        by_design.entry(key(&r.design)).or_default().push(r);
    }
    let mut rows = Vec::new();
    for c in cheap {
        let Some(fs) = by_design.get(&key(&c.design)) else {
            continue;
        };
        rows.push(DesignRow {
            design: c.design.clone(),
            full_j: mean(fs.iter().map(|f| f.j)),
            full_js: fs.iter().map(|f| f.j).collect(),
            full_lin_vel_error: mean(fs.iter().map(|f| f.lin_vel_error)),
            full_fall_rate: mean(fs.iter().map(|f| f.fall_rate)),
            cheap_j: c.j,
            cheap_j_sem: c.j_sem,
            cheap_lin_vel_error: c.lin_vel_error,
            cheap_yaw_rate_error: c.yaw_rate_error,
            cheap_fall_rate: c.fall_rate,
            cheap_env_steps: c.env_steps,
        });
    }
    rows.sort_by(|a, b| {
        a.design
            .partial_cmp(&b.design)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    if rows.is_empty() {
        return Err(AnalysisError::Invalid(
            "no design was measured both ways (full and cheap runs of the same design)".into(),
        ));
    }
    let fj: Vec<f64> = rows.iter().map(|r| r.full_j).collect();
    let cj: Vec<f64> = rows.iter().map(|r| r.cheap_j).collect();
    let argmin = |v: &[f64]| {
        let i = (0..v.len())
            .min_by(|&a, &b| v[a].total_cmp(&v[b]))
            .unwrap_or(0);
        rows[i].design.clone()
    };
    let (af, ac) = (argmin(&fj), argmin(&cj));
    let argmin_distance = af
        .iter()
        .zip(&ac)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let diff: Vec<f64> = rows.iter().map(|r| r.cheap_j - r.full_j).collect();
    let bias = mean(diff.iter().copied());
    let spread = if diff.len() > 1 {
        (diff.iter().map(|d| (d - bias).powi(2)).sum::<f64>() / (diff.len() - 1) as f64).sqrt()
    } else {
        f64::NAN
    };
    // pooled within-design variance of the replicated designs
    let (ss, dof) =
        by_design
            .values()
            .filter(|fs| fs.len() >= 2)
            .fold((0.0, 0usize), |(ss, dof), fs| {
                let m = mean(fs.iter().map(|f| f.j));
                (
                    ss + fs.iter().map(|f| (f.j - m).powi(2)).sum::<f64>(),
                    dof + fs.len() - 1,
                )
            });
    Ok(Agreement {
        // a rank correlation of fewer than 3 designs says nothing
        spearman: if rows.len() >= 3 {
            spearman(&fj, &cj)
        } else {
            f64::NAN
        },
        argmin_full: af,
        argmin_cheap: ac,
        argmin_distance,
        bias,
        spread,
        full_seed_sd: (dof > 0).then(|| (ss / dof as f64).sqrt()),
        cheap_env_steps: mean(cheap.iter().map(|c| c.env_steps as f64)),
        full_env_steps: mean(full.iter().map(|f| f.env_steps as f64)),
        rows,
    })
}

/// The comparison as a figure: J over the first design coordinate, full (each seed and the
/// mean) and cheap, and the cheap policies' linear tracking error beside the full ones'.
pub fn figure(a: &Agreement, cheap_label: &str) -> String {
    use crate::plot::{Panel, Series, stacked};
    let x = |r: &DesignRow| r.design.first().copied().unwrap_or(0.0);
    let mut top = Panel::new(
        &format!(
            "J by design: full training vs {cheap_label} (Spearman {:.2})",
            a.spearman
        ),
        "psi (rad)",
        "J (mean CoT)",
    );
    top.series.push(Series {
        label: "full training (mean of seeds)".into(),
        color: crate::plot::color(0).into(),
        points: a.rows.iter().map(|r| (x(r), r.full_j)).collect(),
        dashed: false,
    });
    top.series.push(Series {
        label: cheap_label.into(),
        color: crate::plot::color(1).into(),
        points: a.rows.iter().map(|r| (x(r), r.cheap_j)).collect(),
        dashed: true,
    });
    for r in &a.rows {
        for j in &r.full_js {
            top.markers.push((x(r), *j, crate::plot::color(0).into()));
        }
    }
    let mut bottom = Panel::new(
        "tracking of the policies (deterministic, training command distribution)",
        "psi (rad)",
        "linear tracking error (m/s)",
    );
    bottom.series.push(Series {
        label: "full training".into(),
        color: crate::plot::color(0).into(),
        points: a
            .rows
            .iter()
            .map(|r| (x(r), r.full_lin_vel_error))
            .collect(),
        dashed: false,
    });
    bottom.series.push(Series {
        label: cheap_label.into(),
        color: crate::plot::color(1).into(),
        points: a
            .rows
            .iter()
            .map(|r| (x(r), r.cheap_lin_vel_error))
            .collect(),
        dashed: true,
    });
    bottom.hlines.push((0.3, "0.3 m/s".into()));
    stacked(&[top, bottom], 760.0, 330.0)
}

/// The rows as CSV.
pub fn csv(a: &Agreement) -> String {
    use crate::output::num;
    let mut s = String::from(
        "design,full_j,full_seeds,full_lin_err,full_falls,cheap_j,cheap_j_sem,cheap_lin_err,cheap_yaw_err,cheap_falls,cheap_env_steps\n",
    );
    for r in &a.rows {
        let d: Vec<String> = r.design.iter().map(|v| format!("{v}")).collect();
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            d.join(" "),
            num(r.full_j),
            r.full_js.len(),
            num(r.full_lin_vel_error),
            num(r.full_fall_rate),
            num(r.cheap_j),
            num(r.cheap_j_sem),
            num(r.cheap_lin_vel_error),
            num(r.cheap_yaw_rate_error),
            num(r.cheap_fall_rate),
            r.cheap_env_steps
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(design: f64, j: f64) -> RunResult {
        RunResult {
            dir: PathBuf::new(),
            design: vec![design],
            seed: 0,
            iteration: 1,
            env_steps: 100,
            j,
            j_sem: 0.1,
            lin_vel_error: 0.2,
            yaw_rate_error: 0.1,
            fall_rate: 0.0,
        }
    }

    #[test]
    fn spearman_of_ranks() {
        assert_eq!(ranks(&[3.0, 1.0, 2.0, 1.0]), vec![4.0, 1.5, 3.0, 1.5]);
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn replicates_are_averaged_and_their_spread_pooled() {
        let full = [
            run(0.0, 10.0),
            run(0.0, 12.0),
            run(0.5, 8.0),
            run(1.0, 9.0),
            run(1.0, 11.0),
        ];
        // the cheap J is biased by +1 and swaps nothing
        let cheap = [run(0.0, 12.0), run(0.5, 9.0), run(1.0, 11.0), run(2.0, 1.0)];
        let a = compare(&full, &cheap).unwrap();
        assert_eq!(a.rows.len(), 3, "a design without a full run is left out");
        assert_eq!(a.rows[0].full_js, vec![10.0, 12.0]);
        assert!((a.spearman - 1.0).abs() < 1e-12);
        assert_eq!(
            (a.argmin_full.clone(), a.argmin_cheap.clone()),
            (vec![0.5], vec![0.5])
        );
        assert!((a.bias - 1.0).abs() < 1e-12 && a.spread.abs() < 1e-12);
        // two designs of two seeds, each 1 from its mean: pooled sd sqrt(4 / 2)
        assert!((a.full_seed_sd.unwrap() - 2f64.sqrt()).abs() < 1e-12);
        assert!(
            compare(&full, &cheap[..2]).unwrap().spearman.is_nan(),
            "fewer than 3 designs"
        );
        assert!(
            compare(&full, &cheap[3..]).is_err(),
            "no design measured both ways"
        );
    }
}
