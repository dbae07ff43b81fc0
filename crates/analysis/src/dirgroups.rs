//! Directional CoT over several training seeds (paper Fig. 6 with a confidence band): the rows
//! of [`crate::dircot`] pooled by policy group (labels `GROUP/NAME`, see [`crate::stats`]),
//! and two groups compared direction by direction.
//!
//! Per group and direction: the mean CoT over the seeds that did not fall there, with a 95 %
//! Student's t interval. Per direction of a comparison A - B: Welch's 95 % interval of the
//! difference of the means; "A cheaper" only when the whole interval is below zero, "B
//! cheaper" when above, "not resolved" when it contains zero, "fell" when either group has
//! fewer than two measured seeds there. The seeds are the only source of spread: each rollout
//! is deterministic.

use serde::Serialize;

use crate::dircot::{DirCotConfig, DirCotRow};
use crate::output::{cell, num, ser_nan_null};
use crate::plot::{Panel, Series, color, stacked};
use crate::stats::{group_names, group_of, mean_se, t_interval, welch_interval};

/// One direction of one group.
#[derive(Clone, Debug, Serialize)]
pub struct DirGroupRow {
    pub group: String,
    pub direction_deg: f64,
    /// Policies in the group, and those measured here (the others fell in this direction).
    pub policies: usize,
    pub measured: usize,
    /// Mean CoT over the measured policies and its 95 % interval (NaN/null below two).
    #[serde(serialize_with = "ser_nan_null")]
    pub cot: f64,
    #[serde(serialize_with = "ser_nan_null")]
    pub ci_low: f64,
    #[serde(serialize_with = "ser_nan_null")]
    pub ci_high: f64,
}

/// One direction of a comparison of two groups.
#[derive(Clone, Debug, Serialize)]
pub struct DirDiffRow {
    pub direction_deg: f64,
    /// Mean CoT of A minus that of B, and Welch's 95 % interval (NaN/null when unresolved
    /// for lack of seeds).
    #[serde(serialize_with = "ser_nan_null")]
    pub diff: f64,
    #[serde(serialize_with = "ser_nan_null")]
    pub ci_low: f64,
    #[serde(serialize_with = "ser_nan_null")]
    pub ci_high: f64,
    /// "A cheaper", "B cheaper", "not resolved" or "too few seeds" (A and B by name).
    pub verdict: String,
}

/// A comparison of two groups over all directions.
#[derive(Clone, Debug, Serialize)]
pub struct DirComparison {
    pub a: String,
    pub b: String,
    pub directions: usize,
    /// Directions where A is cheaper with the interval excluding equality, where B is, and
    /// the rest.
    pub a_cheaper: usize,
    pub b_cheaper: usize,
    pub unresolved: usize,
    /// The directions (deg) where A is cheaper.
    pub a_cheaper_at: Vec<f64>,
    pub rows: Vec<DirDiffRow>,
}

/// The directions present in `rows`, in order.
fn directions(rows: &[DirCotRow]) -> Vec<f64> {
    let mut d: Vec<f64> = Vec::new();
    for r in rows {
        if !d.contains(&r.direction_deg) {
            d.push(r.direction_deg);
        }
    }
    d.sort_by(f64::total_cmp);
    d
}

/// The CoT of every measured policy of `group` in direction `deg`.
fn cots(rows: &[DirCotRow], group: &str, deg: f64) -> Vec<f64> {
    rows.iter()
        .filter(|r| group_of(&r.policy) == group && r.direction_deg == deg)
        .filter(|r| !r.fell && r.cot.is_finite())
        .map(|r| r.cot)
        .collect()
}

/// Every group and direction, groups in the order their first policy appears.
pub fn groups(rows: &[DirCotRow]) -> Vec<DirGroupRow> {
    let dirs = directions(rows);
    let mut out = Vec::new();
    for g in group_names(rows.iter().map(|r| r.policy.as_str())) {
        let mut members: Vec<&str> = Vec::new();
        for r in rows.iter().filter(|r| group_of(&r.policy) == g) {
            if !members.contains(&r.policy.as_str()) {
                members.push(&r.policy);
            }
        }
        for &deg in &dirs {
            let c = cots(rows, g, deg);
            let (cot, lo, hi) = match mean_se(&c) {
                Some((m, se)) => {
                    let (lo, hi) = t_interval(m, se, c.len());
                    (m, lo, hi)
                }
                None => (f64::NAN, f64::NAN, f64::NAN),
            };
            out.push(DirGroupRow {
                group: g.to_string(),
                direction_deg: deg,
                policies: members.len(),
                measured: c.len(),
                cot,
                ci_low: lo,
                ci_high: hi,
            });
        }
    }
    out
}

/// Group `a` against group `b`, direction by direction.
pub fn compare(rows: &[DirCotRow], a: &str, b: &str) -> DirComparison {
    let mut out = DirComparison {
        a: a.into(),
        b: b.into(),
        directions: 0,
        a_cheaper: 0,
        b_cheaper: 0,
        unresolved: 0,
        a_cheaper_at: Vec::new(),
        rows: Vec::new(),
    };
    for deg in directions(rows) {
        let (ca, cb) = (cots(rows, a, deg), cots(rows, b, deg));
        let row = match welch_interval(&ca, &cb) {
            Some((d, lo, hi)) => {
                let verdict = if hi < 0.0 {
                    out.a_cheaper += 1;
                    out.a_cheaper_at.push(deg);
                    format!("{a} cheaper")
                } else if lo > 0.0 {
                    out.b_cheaper += 1;
                    format!("{b} cheaper")
                } else {
                    out.unresolved += 1;
                    "not resolved".into()
                };
                DirDiffRow {
                    direction_deg: deg,
                    diff: d,
                    ci_low: lo,
                    ci_high: hi,
                    verdict,
                }
            }
            None => {
                out.unresolved += 1;
                DirDiffRow {
                    direction_deg: deg,
                    diff: f64::NAN,
                    ci_low: f64::NAN,
                    ci_high: f64::NAN,
                    verdict: "too few seeds".into(),
                }
            }
        };
        out.directions += 1;
        out.rows.push(row);
    }
    out
}

pub fn groups_csv(g: &[DirGroupRow]) -> String {
    let mut s = String::from("group,direction_deg,policies,measured,cot,ci_low,ci_high\n");
    for r in g {
        s += &format!(
            "{},{},{},{},{},{},{}\n",
            cell(&r.group),
            num(r.direction_deg),
            r.policies,
            r.measured,
            num(r.cot),
            num(r.ci_low),
            num(r.ci_high)
        );
    }
    s
}

pub fn compare_csv(c: &DirComparison) -> String {
    let mut s = String::from("direction_deg,a,b,diff,ci_low,ci_high,verdict\n");
    for r in &c.rows {
        s += &format!(
            "{},{},{},{},{},{},{}\n",
            num(r.direction_deg),
            cell(&c.a),
            cell(&c.b),
            num(r.diff),
            num(r.ci_low),
            num(r.ci_high),
            cell(&r.verdict)
        );
    }
    s
}

/// CoT against direction, one line per group with its interval dashed.
pub fn svg(g: &[DirGroupRow], cfg: &DirCotConfig) -> String {
    let mut p = Panel::new(
        &format!(
            "Directional CoT at {} m/s: mean over seeds, 95 % interval dashed",
            cfg.speed
        ),
        "commanded direction (deg; 0 forward, 90 left, 180 backward)",
        "CoT",
    );
    for (k, name) in group_names(g.iter().map(|r| r.group.as_str()))
        .into_iter()
        .enumerate()
    {
        let rows: Vec<&DirGroupRow> = g.iter().filter(|r| r.group == name).collect();
        let n = rows.first().map_or(0, |r| r.policies);
        let c = color(k).to_string();
        let line = |f: fn(&DirGroupRow) -> f64| -> Vec<(f64, f64)> {
            rows.iter().map(|r| (r.direction_deg, f(r))).collect()
        };
        p.series.push(Series {
            label: format!("{name} ({n} seeds)"),
            color: c.clone(),
            points: line(|r| r.cot),
            dashed: false,
        });
        for f in [|r: &DirGroupRow| r.ci_low, |r: &DirGroupRow| r.ci_high] {
            p.series.push(Series {
                label: String::new(),
                color: c.clone(),
                points: line(f),
                dashed: true,
            });
        }
    }
    stacked(&[p], 860.0, 420.0)
}
