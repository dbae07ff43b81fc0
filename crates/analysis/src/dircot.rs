//! Directional cost of transport (paper Fig. 6): the steady-state CoT of eq. 7 while tracking
//! a body-frame linear velocity of `speed` in each direction alpha (0 deg forward, 90 deg left,
//! 180 deg backward, 270 deg right; the paper's polar angle), zero yaw rate.
//!
//! Protocol per direction: start at rest in the default pose at heading 0, command
//! `speed * [cos alpha, sin alpha, 0]` for `spin_up_s` (not measured: the policy accelerates
//! and settles), then the same command for `measure_s`; the CoT is the mean of the per-step
//! CoT over the measured segment. A fall anywhere in the rollout makes the row's numbers NaN
//! with `fell = true` (the polar plot shows a gap and a cross).
//!
//! World Frame Command policies: with [`WorldMode::HoldBody`] (the default) the command is
//! re-rotated every step by the current heading, so the policy observes the constant
//! body-frame command (eq. 3) and the measurement means the same as for a Base Frame policy;
//! with [`WorldMode::AsScripted`] the world-frame command is held and the body may turn
//! (`heading_deg` then says where the body ended up pointing relative to the velocity).

use serde::Serialize;
use skate_sim::CommandFrame;
use skate_trainer::eval::command_frame;
use skate_trainer::{CommandScript, Policy, Segment, TraceStep};

use crate::error::AnalysisError;
use crate::output::{cell, num, ser_nan_null};
use crate::plot::{Svg, color, fmt_tick, nice_ticks};
use crate::policy::LabeledPolicy;
use crate::rollout::{WorldMode, planar_speed, trace, wrap_pi};

#[derive(Clone, Debug)]
pub struct DirCotConfig {
    /// Commanded planar speed (m/s).
    pub speed: f32,
    /// Angle between directions (deg); directions are 0, step, 2 step, ... < 360.
    pub step_deg: f64,
    /// Seconds of the command before measuring.
    pub spin_up_s: f32,
    /// Seconds measured.
    pub measure_s: f32,
    pub seed: u64,
    /// Run the rollouts on the rayon pool (the worker's cheap artifacts do not).
    pub parallel: bool,
    pub world_mode: WorldMode,
}

impl Default for DirCotConfig {
    fn default() -> Self {
        DirCotConfig {
            speed: 1.5,
            step_deg: 15.0,
            spin_up_s: 2.0,
            measure_s: 4.0,
            seed: 0,
            parallel: true,
            world_mode: WorldMode::HoldBody,
        }
    }
}

impl DirCotConfig {
    /// The cheap setting of [`crate::trial_artifacts`]: every 30 deg, 1.5 s + 2.5 s, one thread.
    pub fn quick() -> Self {
        DirCotConfig {
            step_deg: 30.0,
            spin_up_s: 1.5,
            measure_s: 2.5,
            parallel: false,
            ..Default::default()
        }
    }

    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |m: &str| Err(AnalysisError::Invalid(m.into()));
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            return bad("speed must be finite and non-negative");
        }
        if !(self.step_deg.is_finite() && self.step_deg >= 1.0 && self.step_deg <= 360.0) {
            return bad("step-deg must be in [1, 360]");
        }
        if !(self.spin_up_s.is_finite() && self.spin_up_s > 0.0) {
            return bad("spin-up must be positive");
        }
        if !(self.measure_s.is_finite() && self.measure_s > 0.0) {
            return bad("the measured window must be positive");
        }
        Ok(())
    }

    /// The directions (deg): 0, step, ... below 360.
    pub fn directions(&self) -> Vec<f64> {
        let n = (360.0 / self.step_deg - 1e-9).ceil().max(1.0) as usize;
        (0..n).map(|k| k as f64 * self.step_deg).collect()
    }

    /// The command script of one direction (segment 0: spin-up, segment 1: measured).
    pub fn script(&self, direction_deg: f64) -> CommandScript {
        let a = direction_deg.to_radians();
        let cmd = [
            self.speed * a.cos() as f32,
            self.speed * a.sin() as f32,
            0.0,
        ];
        CommandScript {
            initial_yaw: 0.0,
            initial_velocity: [0.0; 3],
            segments: vec![
                Segment {
                    duration: self.spin_up_s,
                    command: cmd,
                },
                Segment {
                    duration: self.measure_s,
                    command: cmd,
                },
            ],
        }
    }
}

/// One direction of one policy.
#[derive(Clone, Debug, Serialize)]
pub struct DirCotRow {
    pub direction_deg: f64,
    pub policy: String,
    /// Mean per-step CoT over the measured window; NaN (null in JSON) if the robot fell.
    #[serde(serialize_with = "ser_nan_null")]
    pub cot: f64,
    /// Mean planar speed |v_xy| achieved (m/s).
    #[serde(serialize_with = "ser_nan_null")]
    pub speed: f64,
    /// Mean velocity along the commanded direction (m/s).
    #[serde(serialize_with = "ser_nan_null")]
    pub v_along: f64,
    /// Mean linear-velocity tracking error (m/s) in the policy's tracked frame.
    #[serde(serialize_with = "ser_nan_null")]
    pub lin_err: f64,
    /// Mean angle of the velocity from the body x-axis (deg, circular mean) minus the
    /// commanded direction: 0 when the body holds the commanded body-frame direction.
    #[serde(serialize_with = "ser_nan_null")]
    pub heading_offset_deg: f64,
    pub fell: bool,
    /// Time of the fall (s from the start), if any.
    pub fell_at_s: Option<f64>,
    pub measured_steps: usize,
    pub frame: &'static str,
}

pub fn frame_name(f: CommandFrame) -> &'static str {
    match f {
        CommandFrame::Base => "base",
        CommandFrame::World => "world",
    }
}

/// The row of one direction from its trace (segment 1 is the measured window).
pub fn summarize(
    trace: &[TraceStep],
    direction_deg: f64,
    label: &str,
    frame: CommandFrame,
) -> DirCotRow {
    let fall = trace.iter().find(|s| s.failed);
    let measured: Vec<&TraceStep> = trace.iter().filter(|s| s.segment == 1).collect();
    let n = measured.len();
    let mut row = DirCotRow {
        direction_deg,
        policy: label.to_string(),
        cot: f64::NAN,
        speed: f64::NAN,
        v_along: f64::NAN,
        lin_err: f64::NAN,
        heading_offset_deg: f64::NAN,
        fell: fall.is_some(),
        fell_at_s: fall.map(|s| s.t as f64),
        measured_steps: n,
        frame: frame_name(frame),
    };
    if row.fell || n == 0 {
        return row;
    }
    let mean =
        |f: &dyn Fn(&TraceStep) -> f64| measured.iter().map(|s| f(s)).sum::<f64>() / n as f64;
    row.cot = mean(&|s| s.cot as f64);
    row.speed = mean(&|s| planar_speed(s));
    row.lin_err = mean(&|s| s.lin_err as f64);
    row.v_along = mean(&|s| {
        // the command as given: body frame for Base, world frame for World policies
        let (v, c) = match frame {
            CommandFrame::Base => (s.v_body, s.command),
            CommandFrame::World => (s.v_world, s.command),
        };
        let cn = (c[0] as f64).hypot(c[1] as f64);
        if cn > 1e-9 {
            (v[0] as f64 * c[0] as f64 + v[1] as f64 * c[1] as f64) / cn
        } else {
            0.0
        }
    });
    let (mut sx, mut sy) = (0.0, 0.0);
    for s in &measured {
        let a = wrap_pi((s.v_world[1] as f64).atan2(s.v_world[0] as f64) - s.yaw as f64);
        sx += a.cos();
        sy += a.sin();
    }
    if sx.hypot(sy) > 1e-9 {
        row.heading_offset_deg = wrap_pi(sy.atan2(sx) - direction_deg.to_radians()).to_degrees();
    }
    row
}

/// Every direction for one policy.
pub fn run_one(
    policy: &Policy,
    label: &str,
    cfg: &DirCotConfig,
) -> Result<Vec<DirCotRow>, AnalysisError> {
    let lp = [(label, policy)];
    run_refs(&lp, cfg)
}

/// Every direction for every policy, rows ordered by policy then direction.
pub fn run(
    policies: &[LabeledPolicy],
    cfg: &DirCotConfig,
) -> Result<Vec<DirCotRow>, AnalysisError> {
    let refs: Vec<(&str, &Policy)> = policies
        .iter()
        .map(|p| (p.label.as_str(), &p.policy))
        .collect();
    run_refs(&refs, cfg)
}

fn run_refs(
    policies: &[(&str, &Policy)],
    cfg: &DirCotConfig,
) -> Result<Vec<DirCotRow>, AnalysisError> {
    cfg.validate()?;
    let dirs = cfg.directions();
    let jobs: Vec<(usize, f64)> = (0..policies.len())
        .flat_map(|p| dirs.iter().map(move |d| (p, *d)))
        .collect();
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let one = |&(p, d): &(usize, f64)| -> Result<DirCotRow, AnalysisError> {
        let (label, policy) = policies[p];
        let tr = trace(policy, &cfg.script(d), cfg.seed, cfg.world_mode)?;
        let row = summarize(&tr, d, label, command_frame(policy));
        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        tracing::debug!(
            policy = label,
            direction = d,
            cot = row.cot,
            fell = row.fell,
            "dircot"
        );
        if k.is_multiple_of(dirs.len().max(1)) || k == total {
            tracing::info!("directional CoT: {k}/{total} rollouts");
        }
        Ok(row)
    };
    if cfg.parallel {
        use rayon::prelude::*;
        jobs.par_iter().map(one).collect()
    } else {
        jobs.iter().map(one).collect()
    }
}

/// The CSV: direction_deg, policy, cot, speed, v_along, lin_err, heading_offset_deg, fell,
/// fell_at_s, measured_steps, frame.
pub fn csv(rows: &[DirCotRow]) -> String {
    let mut s = String::from(
        "direction_deg,policy,cot,speed,v_along,lin_err,heading_offset_deg,fell,fell_at_s,measured_steps,frame\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            num(r.direction_deg),
            cell(&r.policy),
            num(r.cot),
            num(r.speed),
            num(r.v_along),
            num(r.lin_err),
            num(r.heading_offset_deg),
            r.fell,
            r.fell_at_s.map(num).unwrap_or_default(),
            r.measured_steps,
            r.frame
        );
    }
    s
}

/// The polar plot: forward up, left to the left (a top view of the robot), radius = CoT.
pub fn polar_svg(rows: &[DirCotRow], cfg: &DirCotConfig) -> String {
    let mut labels: Vec<&str> = Vec::new();
    for r in rows {
        if !labels.contains(&r.policy.as_str()) {
            labels.push(&r.policy);
        }
    }
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0) as f64;
    let legend_w = (longest * 7.6 + 56.0).max(205.0);
    let (w, h) = ((600.0 + legend_w + 15.0).max(820.0), 640.0);
    let (cx, cy, rad) = (320.0, 340.0, 240.0);
    let mut svg = Svg::new(w, h);
    svg.text(
        w / 2.0,
        26.0,
        17.0,
        "middle",
        &format!(
            "Directional cost of transport at {} m/s (body-frame command)",
            fmt_tick(cfg.speed as f64)
        ),
    );
    let max = rows
        .iter()
        .map(|r| r.cot)
        .filter(|c| c.is_finite())
        .fold(0.0f64, f64::max);
    let ticks = nice_ticks(0.0, if max > 0.0 { max } else { 1.0 }, 4);
    let step = if ticks.len() >= 2 {
        ticks[1] - ticks[0]
    } else {
        max.max(1.0)
    };
    let rmax = {
        let last = *ticks.last().unwrap_or(&1.0);
        if last + 1e-12 < max {
            last + step
        } else {
            last.max(step)
        }
    };
    let pos = |deg: f64, r: f64| {
        let a = deg.to_radians();
        let rr = r / rmax * rad;
        (cx - rr * a.sin(), cy - rr * a.cos())
    };
    // rings
    let mut k = 1;
    loop {
        let v = k as f64 * step;
        if v > rmax + 1e-9 {
            break;
        }
        let rr = v / rmax * rad;
        svg.raw(&format!(
            "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"{rr:.2}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1\"/>",
            if (v - rmax).abs() < 1e-9 { "#555" } else { "#d0d0d0" }
        ));
        let (x, y) = pos(22.5, v);
        svg.text(x + 3.0, y - 3.0, 11.0, "start", &fmt_tick(v));
        k += 1;
    }
    // spokes
    for d in (0..360).step_by(30) {
        let d = d as f64;
        let (x, y) = pos(d, rmax);
        svg.line(cx, cy, x, y, "#d0d0d0", 1.0);
        let (lx, ly) = pos(d, rmax * 1.1);
        let name = match d as i64 {
            0 => "0° forward".to_string(),
            90 => "90° left".to_string(),
            180 => "180° backward".to_string(),
            270 => "270° right".to_string(),
            _ => format!("{d}°"),
        };
        svg.text(lx, ly + 4.0, 12.0, "middle", &name);
    }
    let mut any_fall = false;
    for (pi, label) in labels.iter().enumerate() {
        let c = color(pi);
        let mine: Vec<&DirCotRow> = rows.iter().filter(|r| r.policy == *label).collect();
        let n = mine.len();
        // segments between consecutive finite points, wrapping around
        let full_circle = cfg.directions().len() == n;
        let mut run: Vec<(f64, f64)> = Vec::new();
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        for r in &mine {
            if r.cot.is_finite() {
                run.push(pos(r.direction_deg, r.cot));
            } else {
                if !run.is_empty() {
                    runs.push(std::mem::take(&mut run));
                }
                any_fall = true;
                let (x, y) = pos(r.direction_deg, rmax);
                svg.cross(x, y, 6.0, c);
            }
        }
        if !run.is_empty() {
            runs.push(run);
        }
        let all_finite = mine.iter().all(|r| r.cot.is_finite());
        if all_finite && full_circle && n >= 3 {
            svg.polyline(&runs[0], c, 2.2, true);
        } else {
            // join the last run to the first when both touch the wrap-around
            if full_circle
                && runs.len() >= 2
                && mine.first().is_some_and(|r| r.cot.is_finite())
                && mine.last().is_some_and(|r| r.cot.is_finite())
            {
                let first = runs.remove(0);
                runs.last_mut().unwrap().extend(first);
            }
            for r in &runs {
                svg.polyline(r, c, 2.2, false);
            }
        }
        for r in &mine {
            if r.cot.is_finite() {
                let (x, y) = pos(r.direction_deg, r.cot);
                svg.circle(x, y, 3.2, c, c);
            }
        }
    }
    // legend
    let (lx, ly) = (600.0, 90.0);
    let row_h = 38.0;
    let lh = labels.len() as f64 * row_h + if any_fall { 30.0 } else { 8.0 } + 6.0;
    svg.rect(lx, ly, legend_w, lh, "white", "#999");
    for (pi, label) in labels.iter().enumerate() {
        let y = ly + 20.0 + pi as f64 * row_h;
        svg.line(lx + 10.0, y - 4.0, lx + 36.0, y - 4.0, color(pi), 2.5);
        svg.circle(lx + 23.0, y - 4.0, 3.2, color(pi), color(pi));
        svg.text(lx + 44.0, y, 13.0, "start", label);
        // what the policy achieved: a CoT at a speed far below the command means little
        let mine: Vec<&DirCotRow> = rows.iter().filter(|r| r.policy == *label).collect();
        let ok: Vec<f64> = mine
            .iter()
            .map(|r| r.speed)
            .filter(|v| v.is_finite())
            .collect();
        let falls = mine.iter().filter(|r| r.fell).count();
        let sub = format!(
            "mean |v| {} m/s, {} fall{}",
            if ok.is_empty() {
                "n/a".to_string()
            } else {
                format!("{:.2}", ok.iter().sum::<f64>() / ok.len() as f64)
            },
            falls,
            if falls == 1 { "" } else { "s" }
        );
        svg.raw(&format!(
            "<text x=\"{:.2}\" y=\"{:.2}\" font-size=\"11\" fill=\"#555\">{}</text>",
            lx + 44.0,
            y + 15.0,
            crate::plot::esc(&sub)
        ));
    }
    if any_fall {
        let y = ly + 20.0 + labels.len() as f64 * row_h + 4.0;
        svg.cross(lx + 23.0, y - 4.0, 5.0, "#444");
        svg.text(lx + 44.0, y, 12.0, "start", "fell (no CoT)");
    }
    svg.text(lx, ly + lh + 22.0, 12.0, "start", "radius: CoT (eq. 7)");
    svg.text(
        lx,
        ly + lh + 40.0,
        12.0,
        "start",
        &format!(
            "mean over {} s after {} s spin-up",
            fmt_tick(cfg.measure_s as f64),
            fmt_tick(cfg.spin_up_s as f64)
        ),
    );
    svg.text(
        lx,
        ly + lh + 58.0,
        12.0,
        "start",
        "angle: command direction",
    );
    svg.finish()
}
