//! Per-axis controllability (the paper's Sec. IV argument, measured on learned policies): how
//! much of a command along one axis, v_x, v_y or the yaw rate, a policy turns into motion along
//! that axis.
//!
//! The paper argues from open-loop strokes that the P configuration (psi = 0: every wheel rolls
//! along the body x-axis) leaves v_x uncontrollable. Here the question goes to the trained
//! policy instead: per axis and command level `c` (a fraction of the policy's training range on
//! that axis, the other two components zero), `episodes` environments start from the training
//! distribution's random resets (heading, joint noise, initial velocity; the same initial states
//! at every level), hold the command for `seconds` and are measured after `settle_s`: the mean
//! of the tracked velocity component over the measured steps (the frame J and the tracking
//! errors use: body v_x, v_y and yaw rate under Base Frame Command, world-frame v_x, v_y under
//! World Frame Command). An environment that fails is counted as a fall and left out of the
//! means.
//!
//! Per axis the **gain** is the least-squares slope through the origin of the achieved on the
//! commanded value over every measured environment of every level: 1 is perfect tracking, 0 an
//! axis the policy cannot move along. Its standard error comes from the residuals and measures
//! the spread over initial states only, not over training seeds.

use serde::Serialize;
use skate_sim::world::Vec3;
use skate_sim::{CommandFrame, VecSkateEnv};
use skate_trainer::Policy;

use crate::dircot::frame_name;
use crate::error::AnalysisError;
use crate::output::{cell, num, ser_nan_null};
use crate::plot::{Panel, Series, color, stacked};
use crate::policy::LabeledPolicy;
use crate::stats;

/// A command axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Axis {
    #[serde(rename = "v_x")]
    Vx,
    #[serde(rename = "v_y")]
    Vy,
    #[serde(rename = "yaw_rate")]
    Yaw,
}

impl Axis {
    pub const ALL: [Axis; 3] = [Axis::Vx, Axis::Vy, Axis::Yaw];

    /// Index in a command `[v_x, v_y, omega_z]`.
    pub fn index(self) -> usize {
        match self {
            Axis::Vx => 0,
            Axis::Vy => 1,
            Axis::Yaw => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Axis::Vx => "v_x",
            Axis::Vy => "v_y",
            Axis::Yaw => "yaw_rate",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Axis::Yaw => "rad/s",
            _ => "m/s",
        }
    }

    /// The policy's training range on this axis: a planar speed up to `lin_vel_max` in any
    /// direction covers +-lin_vel_max on v_x and on v_y.
    fn max_command(self, policy: &Policy) -> f64 {
        let c = &policy.config.env.commands;
        match self {
            Axis::Yaw => c.yaw_rate_max as f64,
            _ => c.lin_vel_max as f64,
        }
    }
}

#[derive(Clone, Debug)]
pub struct AxesConfig {
    /// Environments (initial states) per axis and level.
    pub episodes: usize,
    /// Seconds each command is held.
    pub seconds: f32,
    /// Seconds after the start that are not measured (the policy accelerates).
    pub settle_s: f32,
    /// Command levels as fractions of the policy's training range on the axis, each in
    /// [-1, 1] and non-zero.
    pub levels: Vec<f64>,
    pub seed: u64,
}

impl Default for AxesConfig {
    fn default() -> Self {
        AxesConfig {
            episodes: 32,
            seconds: 6.0,
            settle_s: 2.0,
            levels: vec![-1.0, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0],
            seed: 0,
        }
    }
}

impl AxesConfig {
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let bad = |m: &str| Err(AnalysisError::Invalid(m.into()));
        if self.episodes == 0 {
            return bad("episodes must be at least 1");
        }
        if !(self.seconds.is_finite() && self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return bad("seconds and settle must be finite, settle >= 0");
        }
        if self.seconds <= self.settle_s {
            return bad("seconds must be longer than settle: nothing would be measured");
        }
        if self.levels.is_empty()
            || self
                .levels
                .iter()
                .any(|l| !(l.is_finite() && *l != 0.0 && l.abs() <= 1.0))
        {
            return bad("levels must be non-zero fractions in [-1, 1]");
        }
        Ok(())
    }
}

/// One axis and command level of one policy.
#[derive(Clone, Debug, Serialize)]
pub struct LevelResult {
    pub policy: String,
    pub frame: &'static str,
    pub axis: Axis,
    /// The command on the axis (m/s or rad/s), and as a fraction of the training range.
    pub command: f64,
    pub fraction: f64,
    /// Mean over the measured environments of their mean velocity on the axis (NaN/null if
    /// every environment fell).
    #[serde(serialize_with = "ser_nan_null")]
    pub achieved: f64,
    /// Its standard error over the environments.
    #[serde(serialize_with = "ser_nan_null")]
    pub achieved_se: f64,
    /// Mean |velocity on the axis - command| over the measured steps.
    #[serde(serialize_with = "ser_nan_null")]
    pub abs_error: f64,
    /// Mean |v| on the other planar axis over the measured steps (for yaw: the planar speed):
    /// the motion the command did not ask for.
    #[serde(serialize_with = "ser_nan_null")]
    pub off_axis: f64,
    pub measured: usize,
    pub falls: usize,
}

/// One axis of one policy over all levels.
#[derive(Clone, Debug, Serialize)]
pub struct AxisSummary {
    pub policy: String,
    pub frame: &'static str,
    pub axis: Axis,
    /// The training range on the axis (+-).
    pub max_command: f64,
    /// Least-squares slope through the origin of achieved on commanded (NaN/null when nothing
    /// was measured).
    #[serde(serialize_with = "ser_nan_null")]
    pub gain: f64,
    #[serde(serialize_with = "ser_nan_null")]
    pub gain_se: f64,
    /// Mean of the levels' `abs_error`.
    #[serde(serialize_with = "ser_nan_null")]
    pub abs_error: f64,
    pub falls: usize,
    pub measured: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct AxesReport {
    pub levels: Vec<LevelResult>,
    pub axes: Vec<AxisSummary>,
    pub episodes: usize,
    pub seconds: f64,
    pub settle_s: f64,
    pub seed: u64,
}

/// Per environment of one level: the measured mean on the axis, its mean absolute error and
/// the off-axis mean; `None` after a fall.
type EnvMeans = Vec<Option<(f64, f64, f64)>>;

/// The velocity the tracking is scored on, `[v_x, v_y, omega_z]`, as in the environment's J.
fn tracked(env: &skate_sim::SkateEnv, frame: CommandFrame) -> [f64; 3] {
    let b = env.world().base();
    let inv = b.rotation.inverse();
    let v_body: Vec3 = inv * b.linvel;
    let w_body: Vec3 = inv * b.angvel;
    let (x, y) = match frame {
        CommandFrame::Base => (v_body.x, v_body.y),
        CommandFrame::World => (b.linvel.x, b.linvel.y),
    };
    [x as f64, y as f64, w_body.z as f64]
}

/// Runs one axis at one command for every environment: per environment its measured means.
pub fn run_level(
    policy: &Policy,
    axis: Axis,
    command: f64,
    cfg: &AxesConfig,
) -> Result<EnvMeans, AnalysisError> {
    cfg.validate()?;
    let pc = &policy.config;
    let mut env_cfg = pc.env.clone();
    let dt = env_cfg.sim.policy_dt();
    let steps = (cfg.seconds / dt).round().max(1.0) as usize;
    let settle = (cfg.settle_s / dt).round() as usize;
    env_cfg.terminations.episode_steps = steps + 2;
    env_cfg.commands.resample_steps = usize::MAX / 2;
    env_cfg.reset.random_initial_step = false;
    let mut env = VecSkateEnv::new(
        &pc.robot()?,
        &env_cfg,
        pc.design.feet()?,
        cfg.episodes,
        cfg.seed,
    )
    .map_err(|e| AnalysisError::Invalid(format!("the policy's environment: {e}")))?;
    let mut cmd = [0.0f32; 3];
    cmd[axis.index()] = command as f32;
    let frame = env_cfg.command_frame;
    let k = axis.index();
    // per environment: sums of the axis velocity, |error|, off-axis motion; fallen
    let mut sums = vec![(0.0f64, 0.0f64, 0.0f64, false); env.num_envs()];
    for step in 0..steps {
        for e in env.envs_mut() {
            e.set_command(cmd);
        }
        env.refresh_obs();
        let a = policy.act(env.observations())?;
        let infos = env
            .step(&a)
            .map_err(|e| AnalysisError::Invalid(format!("stepping the environments: {e}")))?;
        let failed: Vec<bool> = infos.iter().map(|i| i.failed).collect();
        for ((s, e), f) in sums.iter_mut().zip(env.envs()).zip(failed) {
            if s.3 {
                continue;
            }
            if f {
                s.3 = true;
                continue;
            }
            if step >= settle {
                let v = tracked(e, frame);
                s.0 += v[k];
                s.1 += (v[k] - command).abs();
                s.2 += match axis {
                    Axis::Vx => v[1].abs(),
                    Axis::Vy => v[0].abs(),
                    Axis::Yaw => v[0].hypot(v[1]),
                };
            }
        }
    }
    let n = (steps - settle.min(steps)).max(1) as f64;
    Ok(sums
        .into_iter()
        .map(|(a, e, o, fell)| (!fell).then_some((a / n, e / n, o / n)))
        .collect())
}

/// Mean and standard error in the report's convention: NaN for no values, SE 0 for one.
fn mean_se_or_nan(xs: &[f64]) -> (f64, f64) {
    stats::mean_se(xs).unwrap_or(match stats::mean(xs) {
        Some(m) => (m, 0.0),
        None => (f64::NAN, f64::NAN),
    })
}

/// The least-squares slope through the origin of `y` on `x` and its standard error.
pub fn gain(points: &[(f64, f64)]) -> (f64, f64) {
    let sxx: f64 = points.iter().map(|(x, _)| x * x).sum();
    if points.is_empty() || sxx == 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let g = points.iter().map(|(x, y)| x * y).sum::<f64>() / sxx;
    if points.len() < 2 {
        return (g, f64::NAN);
    }
    let rss: f64 = points.iter().map(|(x, y)| (y - g * x).powi(2)).sum();
    (g, (rss / (points.len() - 1) as f64 / sxx).sqrt())
}

/// Every axis and level of every policy.
pub fn run(policies: &[LabeledPolicy], cfg: &AxesConfig) -> Result<AxesReport, AnalysisError> {
    cfg.validate()?;
    let mut levels = Vec::new();
    let mut axes = Vec::new();
    for lp in policies {
        let frame = frame_name(lp.policy.config.env.command_frame);
        for axis in Axis::ALL {
            let max = axis.max_command(&lp.policy);
            if max.is_nan() || max <= 0.0 {
                tracing::warn!(policy = %lp.label, axis = axis.name(), "the policy was trained with no command on this axis: skipped");
                continue;
            }
            let mut points = Vec::new();
            let mut errors = Vec::new();
            let mut falls = 0;
            for &fraction in &cfg.levels {
                let command = fraction * max;
                let per_env = run_level(&lp.policy, axis, command, cfg)?;
                let ok: Vec<(f64, f64, f64)> = per_env.iter().flatten().copied().collect();
                let f = per_env.len() - ok.len();
                let achieved: Vec<f64> = ok.iter().map(|m| m.0).collect();
                let (a, se) = mean_se_or_nan(&achieved);
                let mean_or_nan = |f: fn(&(f64, f64, f64)) -> f64| {
                    stats::mean(&ok.iter().map(f).collect::<Vec<_>>()).unwrap_or(f64::NAN)
                };
                let abs_error = mean_or_nan(|m| m.1);
                let off_axis = mean_or_nan(|m| m.2);
                points.extend(achieved.iter().map(|y| (command, *y)));
                if abs_error.is_finite() {
                    errors.push(abs_error);
                }
                falls += f;
                levels.push(LevelResult {
                    policy: lp.label.clone(),
                    frame,
                    axis,
                    command,
                    fraction,
                    achieved: a,
                    achieved_se: se,
                    abs_error,
                    off_axis,
                    measured: ok.len(),
                    falls: f,
                });
            }
            let (g, g_se) = gain(&points);
            axes.push(AxisSummary {
                policy: lp.label.clone(),
                frame,
                axis,
                max_command: max,
                gain: g,
                gain_se: g_se,
                abs_error: stats::mean(&errors).unwrap_or(f64::NAN),
                falls,
                measured: points.len(),
            });
        }
    }
    Ok(AxesReport {
        levels,
        axes,
        episodes: cfg.episodes,
        seconds: cfg.seconds as f64,
        settle_s: cfg.settle_s as f64,
        seed: cfg.seed,
    })
}

pub fn levels_csv(r: &AxesReport) -> String {
    let mut s = String::from(
        "policy,frame,axis,command,fraction,achieved,achieved_se,abs_error,off_axis,measured,falls\n",
    );
    for l in &r.levels {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            cell(&l.policy),
            l.frame,
            l.axis.name(),
            num(l.command),
            num(l.fraction),
            num(l.achieved),
            num(l.achieved_se),
            num(l.abs_error),
            num(l.off_axis),
            l.measured,
            l.falls
        );
    }
    s
}

pub fn axes_csv(r: &AxesReport) -> String {
    let mut s =
        String::from("policy,frame,axis,max_command,gain,gain_se,abs_error,measured,falls\n");
    for a in &r.axes {
        s += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            cell(&a.policy),
            a.frame,
            a.axis.name(),
            num(a.max_command),
            num(a.gain),
            num(a.gain_se),
            num(a.abs_error),
            a.measured,
            a.falls
        );
    }
    s
}

/// One panel per axis: achieved against commanded, one line per policy, the identity dashed.
pub fn svg(r: &AxesReport) -> String {
    let mut labels: Vec<&str> = Vec::new();
    for l in &r.levels {
        if !labels.contains(&l.policy.as_str()) {
            labels.push(&l.policy);
        }
    }
    let panels: Vec<Panel> = Axis::ALL
        .iter()
        .map(|&axis| {
            let unit = axis.unit();
            let mut p = Panel::new(
                &format!(
                    "{} commanded alone: achieved (mean over {} initial states, after {} s)",
                    axis.name(),
                    r.episodes,
                    r.settle_s
                ),
                &format!("commanded {} ({unit})", axis.name()),
                &format!("achieved ({unit})"),
            );
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            for (i, label) in labels.iter().enumerate() {
                let pts: Vec<(f64, f64)> = r
                    .levels
                    .iter()
                    .filter(|l| l.axis == axis && l.policy == *label)
                    .map(|l| (l.command, l.achieved))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                for (x, _) in &pts {
                    lo = lo.min(*x);
                    hi = hi.max(*x);
                }
                let g = r
                    .axes
                    .iter()
                    .find(|a| a.axis == axis && a.policy == *label)
                    .map_or(f64::NAN, |a| a.gain);
                p.series.push(Series {
                    label: format!("{label} (gain {g:.2})"),
                    color: color(i).into(),
                    points: pts,
                    dashed: false,
                });
            }
            if lo.is_finite() {
                p.series.push(Series {
                    label: "commanded".into(),
                    color: "#888888".into(),
                    points: vec![(lo, lo), (hi, hi)],
                    dashed: true,
                });
            }
            p
        })
        .collect();
    stacked(&panels, 760.0, 300.0)
}
