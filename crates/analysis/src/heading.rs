//! Heading statistics under World Frame Command (paper Sec. V-D, the self-aligning
//! behaviour): over a set of world-frame velocity commands, the distribution of the angle
//! between the body x-axis and the direction of travel, `wrap(atan2(v_y, v_x) - yaw)` in
//! (-180, 180] deg (0: moving forward, +-180: moving backward, +90: moving to the body's left).
//!
//! A step counts when its planar speed exceeds `min_speed` and it lies at least `settle_s`
//! after its segment began (the turn after each new command is a transient, not the
//! preferred heading). The commands are a script, or `segments` random ones: direction
//! uniform on the circle, speed uniform in `speed_range`, zero yaw rate, seeded.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use skate_sim::CommandFrame;
use skate_trainer::eval::command_frame;
use skate_trainer::{CommandScript, Policy, Segment, TraceStep};

use crate::dircot::frame_name;
use crate::error::AnalysisError;
use crate::output::{cell, num, ser_nan_null};
use crate::plot::{Svg, color, fmt_tick, nice_ticks};
use crate::policy::LabeledPolicy;
use crate::rollout::{WorldMode, planar_speed, trace, wrap_pi};

#[derive(Clone, Debug)]
pub struct HeadingConfig {
    /// Steps slower than this (m/s) have no meaningful direction of travel and are skipped.
    pub min_speed: f64,
    /// Histogram bin width (deg), dividing 360.
    pub bin_deg: f64,
    /// Seconds skipped at the start of every segment.
    pub settle_s: f64,
    /// Random commands: how many segments, how long each, which speeds.
    pub segments: usize,
    pub segment_s: f32,
    pub speed_range: [f32; 2],
    pub seed: u64,
    /// A given script instead of random commands.
    pub script: Option<CommandScript>,
}

impl Default for HeadingConfig {
    fn default() -> Self {
        HeadingConfig {
            min_speed: 0.3,
            bin_deg: 10.0,
            settle_s: 1.0,
            segments: 10,
            segment_s: 4.0,
            speed_range: [0.5, 1.5],
            seed: 0,
            script: None,
        }
    }
}

impl HeadingConfig {
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |m: &str| Err(AnalysisError::Invalid(m.into()));
        if !(self.min_speed.is_finite() && self.min_speed >= 0.0) {
            return bad("min-speed must be finite and non-negative");
        }
        let nb = 360.0 / self.bin_deg;
        if !(self.bin_deg.is_finite() && self.bin_deg >= 1.0 && (nb - nb.round()).abs() < 1e-9) {
            return bad("bin-deg must be at least 1 and divide 360");
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return bad("settle must be finite and non-negative");
        }
        if self.script.is_none() {
            let [lo, hi] = self.speed_range;
            if self.segments == 0
                || !(self.segment_s.is_finite() && self.segment_s > 0.0)
                || !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi)
            {
                return bad(
                    "random commands need segments >= 1, a positive duration and 0 <= speed-min <= speed-max",
                );
            }
        }
        Ok(())
    }

    /// The script played: the given one, or the seeded random commands.
    pub fn command_script(&self) -> CommandScript {
        if let Some(s) = &self.script {
            return s.clone();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let [lo, hi] = self.speed_range;
        let segments = (0..self.segments)
            .map(|_| {
                let dir = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
                let v = if hi > lo {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                };
                Segment {
                    duration: self.segment_s,
                    command: [v * dir.cos(), v * dir.sin(), 0.0],
                }
            })
            .collect();
        CommandScript {
            initial_yaw: 0.0,
            initial_velocity: [0.0; 3],
            segments,
        }
    }

    pub fn bins(&self) -> usize {
        (360.0 / self.bin_deg).round() as usize
    }
}

/// The angle of travel from the body x-axis (deg, (-180, 180]).
pub fn travel_angle_deg(s: &TraceStep) -> f64 {
    wrap_pi((s.v_world[1] as f64).atan2(s.v_world[0] as f64) - s.yaw as f64).to_degrees()
}

/// The angles of the qualifying steps of a trace.
pub fn qualifying_angles(
    trace: &[TraceStep],
    script: &CommandScript,
    cfg: &HeadingConfig,
) -> Vec<f64> {
    let mut starts = Vec::with_capacity(script.segments.len());
    let mut t0 = 0.0f64;
    for s in &script.segments {
        starts.push(t0);
        t0 += s.duration as f64;
    }
    trace
        .iter()
        .filter(|s| !s.failed)
        .filter(|s| planar_speed(s) > cfg.min_speed)
        .filter(|s| {
            // the step began at t - dt; it counts if that is settle_s into its segment
            let start = starts.get(s.segment).copied().unwrap_or(0.0);
            s.t as f64 - start > cfg.settle_s + 1e-6
        })
        .map(travel_angle_deg)
        .collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct HeadingResult {
    pub policy: String,
    pub frame: &'static str,
    /// Steps in the trace (without a final fall step) and the qualifying ones.
    pub steps: usize,
    pub qualifying: usize,
    /// Mean |angle| (deg).
    #[serde(serialize_with = "ser_nan_null")]
    pub mean_abs_deg: f64,
    /// Circular mean of the angle (deg).
    #[serde(serialize_with = "ser_nan_null")]
    pub circular_mean_deg: f64,
    /// Fraction with |angle| <= 15 deg (moving forward).
    #[serde(serialize_with = "ser_nan_null")]
    pub frac_within_15: f64,
    /// Fraction with |angle| >= 165 deg (moving backward).
    #[serde(serialize_with = "ser_nan_null")]
    pub frac_backward_15: f64,
    /// Fraction with 75 <= |angle| <= 105 deg (moving sideways).
    #[serde(serialize_with = "ser_nan_null")]
    pub frac_sideways_15: f64,
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    pub bin_deg: f64,
    /// Counts per bin, bin k = [-180 + k bin_deg, -180 + (k+1) bin_deg) (180 in the last).
    pub counts: Vec<usize>,
}

/// The histogram and statistics of some angles.
pub fn summarize(
    angles: &[f64],
    steps: usize,
    fall: Option<f64>,
    label: &str,
    frame: CommandFrame,
    cfg: &HeadingConfig,
) -> HeadingResult {
    let nb = cfg.bins();
    let mut counts = vec![0usize; nb];
    for a in angles {
        let k = (((a + 180.0) / cfg.bin_deg).floor() as isize).clamp(0, nb as isize - 1) as usize;
        counts[k] += 1;
    }
    let n = angles.len();
    let frac = |f: &dyn Fn(f64) -> bool| {
        if n == 0 {
            f64::NAN
        } else {
            angles.iter().filter(|a| f(a.abs())).count() as f64 / n as f64
        }
    };
    let (sx, sy) = angles.iter().fold((0.0, 0.0), |(x, y), a| {
        (x + a.to_radians().cos(), y + a.to_radians().sin())
    });
    HeadingResult {
        policy: label.into(),
        frame: frame_name(frame),
        steps,
        qualifying: n,
        mean_abs_deg: if n == 0 {
            f64::NAN
        } else {
            angles.iter().map(|a| a.abs()).sum::<f64>() / n as f64
        },
        circular_mean_deg: if n == 0 || sx.hypot(sy) < 1e-12 {
            f64::NAN
        } else {
            sy.atan2(sx).to_degrees()
        },
        frac_within_15: frac(&|a| a <= 15.0),
        frac_backward_15: frac(&|a| a >= 165.0),
        frac_sideways_15: frac(&|a| (75.0..=105.0).contains(&a)),
        fell: fall.is_some(),
        fell_at_s: fall,
        bin_deg: cfg.bin_deg,
        counts,
    }
}

pub fn run_one(
    policy: &Policy,
    label: &str,
    cfg: &HeadingConfig,
) -> Result<HeadingResult, AnalysisError> {
    cfg.validate()?;
    let script = cfg.command_script();
    let frame = command_frame(policy);
    if frame == CommandFrame::Base {
        tracing::warn!(
            policy = label,
            "a Base Frame policy: its commands are body-frame, the statistics mean something else"
        );
    }
    let tr = trace(policy, &script, cfg.seed, WorldMode::AsScripted)?;
    let angles = qualifying_angles(&tr, &script, cfg);
    let fall = tr.iter().find(|s| s.failed).map(|s| s.t as f64);
    let steps = tr.iter().filter(|s| !s.failed).count();
    Ok(summarize(&angles, steps, fall, label, frame, cfg))
}

pub fn run(
    policies: &[LabeledPolicy],
    cfg: &HeadingConfig,
) -> Result<Vec<HeadingResult>, AnalysisError> {
    use rayon::prelude::*;
    policies
        .par_iter()
        .map(|p| {
            let r = run_one(&p.policy, &p.label, cfg)?;
            tracing::info!(policy = %p.label, qualifying = r.qualifying, mean_abs_deg = r.mean_abs_deg, "heading statistics");
            Ok(r)
        })
        .collect()
}

/// Bins: policy, bin_lo_deg, bin_hi_deg, count, fraction (of the policy's qualifying steps).
pub fn bins_csv(results: &[HeadingResult]) -> String {
    let mut s = String::from("policy,bin_lo_deg,bin_hi_deg,count,fraction\n");
    for r in results {
        for (k, c) in r.counts.iter().enumerate() {
            let lo = -180.0 + k as f64 * r.bin_deg;
            let f = if r.qualifying == 0 {
                f64::NAN
            } else {
                *c as f64 / r.qualifying as f64
            };
            s += &format!(
                "{},{},{},{},{}\n",
                cell(&r.policy),
                num(lo),
                num(lo + r.bin_deg),
                c,
                num(f)
            );
        }
    }
    s
}

pub fn summary_csv(results: &[HeadingResult]) -> String {
    let mut s = String::from(
        "policy,frame,steps,qualifying,mean_abs_deg,circular_mean_deg,frac_within_15,frac_backward_15,frac_sideways_15,fell,fell_at_s\n",
    );
    for r in results {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            cell(&r.policy),
            r.frame,
            r.steps,
            r.qualifying,
            num(r.mean_abs_deg),
            num(r.circular_mean_deg),
            num(r.frac_within_15),
            num(r.frac_backward_15),
            num(r.frac_sideways_15),
            r.fell,
            r.fell_at_s.map(num).unwrap_or_default()
        );
    }
    s
}

/// The histogram: fraction of qualifying steps per bin, bars side by side per policy.
pub fn svg(results: &[HeadingResult], cfg: &HeadingConfig) -> String {
    let (w, h) = (860.0, 440.0);
    let (px, py, pw, ph) = (75.0, 45.0, 560.0, 330.0);
    let mut svg = Svg::new(w, h);
    svg.text(
        px + pw / 2.0,
        26.0,
        16.0,
        "middle",
        "Direction of travel relative to the body x-axis",
    );
    let nb = cfg.bins();
    let fr = |r: &HeadingResult, k: usize| {
        if r.qualifying == 0 {
            0.0
        } else {
            r.counts[k] as f64 / r.qualifying as f64
        }
    };
    let ymax_data = results
        .iter()
        .flat_map(|r| (0..nb).map(move |k| fr(r, k)))
        .fold(0.0f64, f64::max);
    let ticks = nice_ticks(
        0.0,
        if ymax_data > 0.0 {
            ymax_data * 1.05
        } else {
            1.0
        },
        5,
    );
    let ymax = {
        let last = *ticks.last().unwrap_or(&1.0);
        let step = if ticks.len() > 1 {
            ticks[1] - ticks[0]
        } else {
            1.0
        };
        if last < ymax_data * 1.02 {
            last + step
        } else {
            last
        }
    };
    let sx = |deg: f64| px + (deg + 180.0) / 360.0 * pw;
    let sy = |f: f64| py + ph - f / ymax * ph;
    for t in nice_ticks(0.0, ymax, 5) {
        svg.line(px, sy(t), px + pw, sy(t), "#e4e4e4", 1.0);
        svg.line(px - 5.0, sy(t), px, sy(t), "black", 1.0);
        svg.text(px - 8.0, sy(t) + 4.0, 12.0, "end", &fmt_tick(t));
    }
    for d in (-180..=180).step_by(45) {
        let x = sx(d as f64);
        svg.line(x, py + ph, x, py + ph + 5.0, "black", 1.0);
        svg.text(x, py + ph + 19.0, 12.0, "middle", &format!("{d}"));
    }
    for (d, name) in [
        (-180.0, "backward"),
        (-90.0, "right"),
        (0.0, "forward"),
        (90.0, "left"),
        (180.0, "backward"),
    ] {
        svg.text(sx(d), py + ph + 34.0, 11.0, "middle", name);
    }
    svg.raw(&format!(
        "<rect x=\"{:.2}\" y=\"{py}\" width=\"{:.2}\" height=\"{ph}\" fill=\"#2ca02c\" fill-opacity=\"0.08\"/>",
        sx(-15.0),
        sx(15.0) - sx(-15.0)
    ));
    let np = results.len().max(1) as f64;
    let bw = pw / nb as f64;
    for (pi, r) in results.iter().enumerate() {
        for k in 0..nb {
            let f = fr(r, k);
            if f <= 0.0 {
                continue;
            }
            let x = px + k as f64 * bw + 1.0 + pi as f64 * (bw - 2.0) / np;
            svg.rect(
                x,
                sy(f),
                (bw - 2.0) / np,
                py + ph - sy(f),
                color(pi),
                "none",
            );
        }
    }
    svg.rect(px, py, pw, ph, "none", "black");
    svg.text(
        px + pw / 2.0,
        h - 10.0,
        13.0,
        "middle",
        "angle of the velocity from the body x-axis (deg)",
    );
    svg.vtext(
        20.0,
        py + ph / 2.0,
        13.0,
        &format!("fraction of steps (|v| > {} m/s)", fmt_tick(cfg.min_speed)),
    );
    // legend and statistics
    let lx = px + pw + 20.0;
    let mut y = py + 10.0;
    for (pi, r) in results.iter().enumerate() {
        svg.rect(lx, y, 14.0, 14.0, color(pi), "none");
        svg.text(
            lx + 20.0,
            y + 12.0,
            13.0,
            "start",
            &format!("{} ({} frame)", r.policy, r.frame),
        );
        y += 20.0;
        let lines = [
            format!("steps counted: {}", r.qualifying),
            format!(
                "mean |angle|: {} deg",
                if r.mean_abs_deg.is_finite() {
                    format!("{:.1}", r.mean_abs_deg)
                } else {
                    "n/a".into()
                }
            ),
            format!("|angle| <= 15 deg: {}", pct(r.frac_within_15)),
            format!("|angle| >= 165 deg: {}", pct(r.frac_backward_15)),
            if r.fell {
                format!("FELL at {:.2} s", r.fell_at_s.unwrap_or(f64::NAN))
            } else {
                "no fall".into()
            },
        ];
        for l in lines {
            svg.text(lx + 20.0, y + 10.0, 11.0, "start", &l);
            y += 15.0;
        }
        y += 10.0;
    }
    svg.text(lx, y + 12.0, 11.0, "start", "shaded: |angle| <= 15 deg");
    if results.iter().all(|r| r.qualifying == 0) {
        svg.text(
            px + pw / 2.0,
            py + ph / 2.0,
            15.0,
            "middle",
            &format!("no step faster than {} m/s", fmt_tick(cfg.min_speed)),
        );
    }
    svg.finish()
}

fn pct(f: f64) -> String {
    if f.is_finite() {
        format!("{:.1} %", 100.0 * f)
    } else {
        "n/a".into()
    }
}
