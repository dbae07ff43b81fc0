//! Training curves: what a run's `metrics.jsonl` says over env steps, one line per run, in
//! stacked panels (linear tracking error against the commanded speed, yaw-rate error, fall
//! rate, the command curriculum's level, CoT). Reading a JSON-lines file by eye is how most
//! training problems are found late; these plots are how they are found early.

use std::path::Path;

use skate_trainer::IterationMetrics;

use crate::error::{AnalysisError, io};
use crate::plot::{Panel, Series, color, stacked};

/// One run's metrics, labelled.
pub struct RunCurves {
    pub label: String,
    pub rows: Vec<IterationMetrics>,
}

/// Reads `metrics.jsonl` of a run folder (or the file itself). A line that does not parse is an
/// error naming the line: a truncated last line (a run still writing) is skipped.
pub fn load(label: &str, path: &Path) -> Result<RunCurves, AnalysisError> {
    let file = if path.is_dir() {
        skate_trainer::run_dir::metrics_path(path)
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file).map_err(|e| io(&file, e))?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let mut rows = Vec::with_capacity(lines.len());
    for (i, l) in lines.iter().enumerate() {
        match serde_json::from_str::<IterationMetrics>(l) {
            Ok(m) => rows.push(m),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(AnalysisError::Invalid(format!(
                    "{} line {}: {e}",
                    file.display(),
                    i + 1
                )));
            }
        }
    }
    if rows.is_empty() {
        return Err(AnalysisError::Invalid(format!(
            "{} holds no iterations",
            file.display()
        )));
    }
    Ok(RunCurves {
        label: label.to_string(),
        rows,
    })
}

/// Moving average over `w` iterations (the metrics of one iteration are noisy).
fn smooth(v: &[(f64, f64)], w: usize) -> Vec<(f64, f64)> {
    let w = w.max(1);
    (0..v.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            let ys: Vec<f64> = v[lo..=i]
                .iter()
                .map(|p| p.1)
                .filter(|y| y.is_finite())
                .collect();
            let y = if ys.is_empty() {
                f64::NAN
            } else {
                ys.iter().sum::<f64>() / ys.len() as f64
            };
            (v[i].0, y)
        })
        .collect()
}

/// The stacked panels as SVG; `window` iterations of moving average.
pub fn svg(runs: &[RunCurves], window: usize) -> String {
    let x = |m: &IterationMetrics| m.env_steps as f64 / 1e6;
    let xl = "env steps (millions)";
    let mut lin = Panel::new(
        "Linear-velocity tracking error (solid) and commanded speed (dashed)",
        xl,
        "m/s",
    );
    let mut yaw = Panel::new("Yaw-rate tracking error", xl, "rad/s");
    let mut fall = Panel::new("Episodes ending in a fall", xl, "fraction");
    let mut level = Panel::new("Command curriculum level", xl, "fraction of the ranges");
    let mut cot = Panel::new("Cost of transport (eq. 7, training rollouts)", xl, "CoT");
    fall.y_range = Some((0.0, 1.0));
    level.y_range = Some((0.0, 1.05));
    for (k, r) in runs.iter().enumerate() {
        let c = color(k).to_string();
        let pts = |f: &dyn Fn(&IterationMetrics) -> f64| -> Vec<(f64, f64)> {
            smooth(
                &r.rows.iter().map(|m| (x(m), f(m))).collect::<Vec<_>>(),
                window,
            )
        };
        let series = |label: String, points, dashed| Series {
            label,
            color: c.clone(),
            points,
            dashed,
        };
        let last = r.rows.last().expect("load keeps at least one row");
        lin.series.push(series(
            format!(
                "{}: error {:.2} of {:.2} m/s at the end",
                r.label, last.lin_vel_error, last.command_speed
            ),
            pts(&|m| m.lin_vel_error),
            false,
        ));
        lin.series
            .push(series(String::new(), pts(&|m| m.command_speed), true));
        yaw.series
            .push(series(r.label.clone(), pts(&|m| m.yaw_rate_error), false));
        // Iterations without an ended episode have no fall rate; they count as no falls.
        fall.series
            .push(series(r.label.clone(), pts(&|m| m.fall_rate), false));
        level
            .series
            .push(series(r.label.clone(), pts(&|m| m.command_level), false));
        cot.series
            .push(series(r.label.clone(), pts(&|m| m.cot), false));
    }
    stacked(&[lin, yaw, fall, level, cot], 900.0, 300.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_metrics_and_skips_only_a_truncated_last_line() {
        let dir = tempfile::tempdir().unwrap();
        let m = IterationMetrics {
            iteration: 1,
            env_steps: 100,
            lin_vel_error: 0.5,
            command_speed: 0.7,
            ..Default::default()
        };
        let line = serde_json::to_string(&m).unwrap();
        let p = dir.path().join("metrics.jsonl");
        std::fs::write(&p, format!("{line}\n{line}\n{{\"iterat")).unwrap();
        let r = load("a", dir.path()).unwrap();
        assert_eq!(r.rows.len(), 2);
        let s = svg(&[r], 5);
        assert!(
            s.starts_with("<svg") && s.contains("error 0.50 of 0.70"),
            "{s}"
        );
        // a broken line in the middle is an error, not a silent skip
        std::fs::write(&p, format!("{line}\nnot json\n{line}\n")).unwrap();
        let e = load("a", dir.path()).err().unwrap();
        assert!(e.to_string().contains("line 2"), "{e}");
        // an empty file says so
        std::fs::write(&p, "").unwrap();
        assert!(load("a", dir.path()).is_err());
    }

    #[test]
    fn smoothing_is_a_trailing_mean() {
        let v = vec![(0.0, 1.0), (1.0, 3.0), (2.0, f64::NAN), (3.0, 5.0)];
        let s = smooth(&v, 2);
        assert_eq!(s[0].1, 1.0);
        assert_eq!(s[1].1, 2.0);
        assert_eq!(s[2].1, 3.0);
        assert_eq!(s[3].1, 5.0);
    }
}
