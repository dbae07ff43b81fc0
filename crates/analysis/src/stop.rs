//! The stopping test (paper Sec. V-C): skate forward at `speed` (the robot starts with that
//! velocity and is commanded it for `steady_s`), then command zero for `window_s`; the stop is
//! the first policy step after the zero command whose planar speed |v_xy| is below
//! `threshold`. Time and distance are counted from the zero command. A robot that is never
//! below the threshold within the window, or that falls first, has no stop time (reported as
//! such, never as a number).
//!
//! The forward command is [speed, 0, 0] in the policy's own frame; the robot starts at heading
//! 0, so for a World Frame policy that is also its initial forward direction.

use serde::Serialize;
use skate_sim::CommandFrame;
use skate_trainer::eval::command_frame;
use skate_trainer::{CommandScript, Policy, Segment, TraceStep};

use crate::dircot::frame_name;
use crate::error::AnalysisError;
use crate::output::{cell, num, ser_nan_null};
use crate::plot::{Panel, Series, VLine, color, fmt_tick, stacked};
use crate::policy::LabeledPolicy;
use crate::rollout::{WorldMode, planar_speed, trace, wrap_pi};
use crate::stats::{group_names, group_of, mean, mean_se, student_t975, t_interval};

#[derive(Clone, Debug)]
pub struct StopConfig {
    /// Initial and commanded forward speed (m/s).
    pub speed: f32,
    /// Seconds of the forward command before the zero command.
    pub steady_s: f32,
    /// Seconds of the zero command (the window the stop must happen in).
    pub window_s: f32,
    /// Stopped: planar speed below this (m/s).
    pub threshold: f64,
    pub seed: u64,
}

impl Default for StopConfig {
    fn default() -> Self {
        StopConfig {
            speed: 2.0,
            steady_s: 3.0,
            window_s: 6.0,
            threshold: 0.1,
            seed: 0,
        }
    }
}

impl StopConfig {
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let ok = self.speed.is_finite()
            && self.speed >= 0.0
            && self.steady_s.is_finite()
            && self.steady_s > 0.0
            && self.window_s.is_finite()
            && self.window_s > 0.0
            && self.threshold.is_finite()
            && self.threshold > 0.0;
        if ok {
            Ok(())
        } else {
            Err(AnalysisError::Invalid(
                "speed must be >= 0 and steady, window and threshold positive".into(),
            ))
        }
    }

    /// Segment 0: forward at `speed`; segment 1: zero.
    pub fn script(&self) -> CommandScript {
        CommandScript {
            initial_yaw: 0.0,
            initial_velocity: [self.speed, 0.0, 0.0],
            segments: vec![
                Segment {
                    duration: self.steady_s,
                    command: [self.speed, 0.0, 0.0],
                },
                Segment {
                    duration: self.window_s,
                    command: [0.0; 3],
                },
            ],
        }
    }
}

/// The numbers of one policy's stopping test.
#[derive(Clone, Debug, Serialize)]
pub struct StopResult {
    pub policy: String,
    pub frame: &'static str,
    /// Trace time of the zero command (s from the start).
    pub command_time_s: f64,
    /// Planar speed when the zero command came (m/s; NaN/null after a fall before it). Well
    /// below the commanded speed means the policy never reached the steady state.
    #[serde(serialize_with = "ser_nan_null")]
    pub speed_at_command: f64,
    /// Whether the planar speed got below the threshold within the window without a fall.
    pub stopped: bool,
    /// Seconds from the zero command to the stop; None when not stopped.
    pub stop_time_s: Option<f64>,
    /// Seconds from the zero command after which the speed stays below the threshold to the
    /// end of the window (a robot that dips below and speeds up again has a later one, or
    /// None if it is still above at the end).
    pub stays_below_from_s: Option<f64>,
    /// Straight-line distance from the position at the zero command to the stop (m).
    pub stop_distance_m: Option<f64>,
    /// Distance travelled along the path in that time (m).
    pub path_length_m: Option<f64>,
    /// Heading change from the zero command to the stop (deg; +-90 is a full hockey stop).
    pub yaw_change_at_stop_deg: Option<f64>,
    /// Largest |heading change| within the window (deg).
    pub max_abs_yaw_change_deg: f64,
    /// Distance the contact points slid over the ground (skidding) from the zero command to
    /// the stop, summed over the feet (m), and the share of the feet's ground distance in
    /// that time that was skidding rather than rolling.
    pub slip_to_stop_m: Option<f64>,
    pub slip_share_to_stop: Option<f64>,
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    pub threshold: f64,
    pub window_s: f64,
    /// "stopped", "never stopped within the window" or "fell before stopping".
    pub outcome: String,
}

/// One policy's time series: (time from the zero command, planar speed, heading change deg).
pub struct StopSeries {
    pub policy: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// Analyses a stopping-test trace (segment 1 is the zero command).
pub fn analyze(
    trace: &[TraceStep],
    label: &str,
    frame: CommandFrame,
    cfg: &StopConfig,
) -> (StopResult, StopSeries) {
    // The step whose end is the zero command instant: the last of segment 0.
    // (A fall before it leaves the scripted time and no state at the command.)
    let last0 = trace.iter().rposition(|s| s.segment == 0 && !s.failed);
    let reached = trace.iter().any(|s| s.segment == 1);
    let (t_cmd, p_cmd, yaw_cmd, v_cmd) = match last0 {
        Some(k) if reached => {
            let s = &trace[k];
            (s.t as f64, s.position, s.yaw as f64, planar_speed(s))
        }
        _ => (cfg.steady_s as f64, [0.0; 3], 0.0, f64::NAN),
    };
    let fall = trace.iter().find(|s| s.failed);
    // heading unwrapped relative to the command instant
    let mut points = Vec::with_capacity(trace.len());
    let mut unwrapped = 0.0f64;
    let mut prev: Option<f64> = None;
    let mut yaw_rel = Vec::with_capacity(trace.len());
    for s in trace {
        let y = s.yaw as f64;
        if let Some(p) = prev {
            unwrapped += wrap_pi(y - p);
        } else {
            unwrapped = y;
        }
        prev = Some(y);
        yaw_rel.push(unwrapped);
    }
    let yaw0 = last0.map(|k| yaw_rel[k]).unwrap_or(yaw_cmd);
    for (s, y) in trace.iter().zip(&yaw_rel) {
        if s.failed {
            break; // the fall step's kinematics are the reset robot's
        }
        points.push((s.t as f64 - t_cmd, planar_speed(s), (y - yaw0).to_degrees()));
    }
    let window: Vec<(usize, &TraceStep)> = trace
        .iter()
        .enumerate()
        .filter(|(_, s)| s.segment == 1 && !s.failed)
        .collect();
    let stop = window
        .iter()
        .find(|(_, s)| planar_speed(s) < cfg.threshold)
        .copied();
    // from when on the speed stays below the threshold to the end of the window
    let settled = match window
        .iter()
        .rposition(|(_, s)| planar_speed(s) >= cfg.threshold)
    {
        None => window.first().copied(),
        Some(i) => window.get(i + 1).copied(),
    }
    .filter(|_| fall.is_none() && !window.is_empty());
    let max_abs_yaw = window
        .iter()
        .map(|(k, _)| ((yaw_rel[*k] - yaw0).to_degrees()).abs())
        .fold(0.0, f64::max);
    let mut r = StopResult {
        policy: label.into(),
        frame: frame_name(frame),
        command_time_s: t_cmd,
        speed_at_command: v_cmd,
        stopped: stop.is_some(),
        stop_time_s: None,
        stays_below_from_s: settled.map(|(_, s)| s.t as f64 - t_cmd),
        stop_distance_m: None,
        path_length_m: None,
        yaw_change_at_stop_deg: None,
        max_abs_yaw_change_deg: max_abs_yaw,
        slip_to_stop_m: None,
        slip_share_to_stop: None,
        fell: fall.is_some(),
        fell_at_s: fall.map(|s| s.t as f64),
        threshold: cfg.threshold,
        window_s: cfg.window_s as f64,
        outcome: String::new(),
    };
    if let Some((k, s)) = stop {
        r.stop_time_s = Some(s.t as f64 - t_cmd);
        let d =
            |a: [f32; 3], b: [f32; 3]| (a[0] as f64 - b[0] as f64).hypot(a[1] as f64 - b[1] as f64);
        r.stop_distance_m = Some(d(s.position, p_cmd));
        let mut path = 0.0;
        let mut last = p_cmd;
        let (mut slip, mut roll) = (0.0f64, 0.0f64);
        for st in &trace[last0.map_or(0, |i| i + 1)..=k] {
            path += d(st.position, last);
            last = st.position;
            slip += st.slip_distance as f64;
            roll += st.roll_distance as f64;
        }
        r.path_length_m = Some(path);
        r.slip_to_stop_m = Some(slip);
        r.slip_share_to_stop = (slip + roll > 0.0).then(|| slip / (slip + roll));
        r.yaw_change_at_stop_deg = Some((yaw_rel[k] - yaw0).to_degrees());
        r.outcome = "stopped".into();
    } else if r.fell {
        r.outcome = "fell before stopping".into();
    } else {
        r.outcome = "never stopped within the window".into();
    }
    (
        r,
        StopSeries {
            policy: label.into(),
            points,
        },
    )
}

/// Runs the test for every policy (in parallel).
pub fn run(
    policies: &[LabeledPolicy],
    cfg: &StopConfig,
) -> Result<Vec<(StopResult, StopSeries)>, AnalysisError> {
    cfg.validate()?;
    use rayon::prelude::*;
    let script = cfg.script();
    policies
        .par_iter()
        .map(|p| {
            let tr = trace(&p.policy, &script, cfg.seed, WorldMode::AsScripted)?;
            let out = analyze(&tr, &p.label, command_frame(&p.policy), cfg);
            tracing::info!(policy = %p.label, outcome = %out.0.outcome, "stopping test");
            Ok(out)
        })
        .collect()
}

pub fn run_one(
    policy: &Policy,
    label: &str,
    cfg: &StopConfig,
) -> Result<(StopResult, StopSeries), AnalysisError> {
    cfg.validate()?;
    let tr = trace(policy, &cfg.script(), cfg.seed, WorldMode::AsScripted)?;
    Ok(analyze(&tr, label, command_frame(policy), cfg))
}

/// One row per policy.
pub fn csv(results: &[StopResult]) -> String {
    let opt = |x: Option<f64>| x.map(num).unwrap_or_default();
    let mut s = String::from(
        "policy,frame,outcome,stopped,stop_time_s,stays_below_from_s,stop_distance_m,path_length_m,yaw_change_at_stop_deg,max_abs_yaw_change_deg,slip_to_stop_m,slip_share_to_stop,speed_at_command,fell,fell_at_s,threshold,window_s\n",
    );
    for r in results {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            cell(&r.policy),
            r.frame,
            cell(&r.outcome),
            r.stopped,
            opt(r.stop_time_s),
            opt(r.stays_below_from_s),
            opt(r.stop_distance_m),
            opt(r.path_length_m),
            opt(r.yaw_change_at_stop_deg),
            num(r.max_abs_yaw_change_deg),
            opt(r.slip_to_stop_m),
            opt(r.slip_share_to_stop),
            num(r.speed_at_command),
            r.fell,
            opt(r.fell_at_s),
            num(r.threshold),
            num(r.window_s)
        );
    }
    s
}

/// The stopping tests of one group of policies (several training seeds of one recipe):
/// policies labelled `GROUP/NAME` belong to `GROUP`, any other label is its own group.
#[derive(Clone, Debug, Serialize)]
pub struct StopGroup {
    pub group: String,
    pub policies: usize,
    pub stopped: usize,
    /// Over the policies that stopped: mean and 95 % interval (Student's t over the policies;
    /// None below two) of the stop time, and the means of the distance, the |heading change|
    /// at the stop and the skid distance.
    pub stop_time_s: Option<f64>,
    pub stop_time_ci: Option<(f64, f64)>,
    pub stop_distance_m: Option<f64>,
    pub abs_yaw_change_deg: Option<f64>,
    pub slip_to_stop_m: Option<f64>,
}

/// The groups in the order their first policy appears.
pub fn groups(results: &[StopResult]) -> Vec<StopGroup> {
    group_names(results.iter().map(|r| r.policy.as_str()))
        .into_iter()
        .map(|g| {
            let members: Vec<&StopResult> = results
                .iter()
                .filter(|r| group_of(&r.policy) == g)
                .collect();
            let stopped: Vec<&&StopResult> = members.iter().filter(|r| r.stopped).collect();
            let of = |f: fn(&StopResult) -> Option<f64>| -> Vec<f64> {
                stopped.iter().filter_map(|r| f(r)).collect()
            };
            let times = of(|r| r.stop_time_s);
            let ci = mean_se(&times).map(|(m, se)| t_interval(m, se, times.len()));
            StopGroup {
                group: g.to_string(),
                policies: members.len(),
                stopped: stopped.len(),
                stop_time_s: mean(&times),
                stop_time_ci: ci,
                stop_distance_m: mean(&of(|r| r.stop_distance_m)),
                abs_yaw_change_deg: mean(&of(|r| r.yaw_change_at_stop_deg.map(f64::abs))),
                slip_to_stop_m: mean(&of(|r| r.slip_to_stop_m)),
            }
        })
        .collect()
}

/// The ratio of two groups' mean stop times, with an approximate 95 % interval.
#[derive(Clone, Debug, Serialize)]
pub struct StopRatio {
    pub numerator: String,
    pub denominator: String,
    pub ratio: f64,
    pub ci: (f64, f64),
}

/// [`StopRatio`] of the groups `num_group` / `den_group` over their policies that stopped:
/// the interval by first-order propagation of the two standard errors, with Student's t of
/// the smaller group's degrees of freedom. None unless both groups have at least two policies
/// that stopped.
pub fn ratio(results: &[StopResult], num_group: &str, den_group: &str) -> Option<StopRatio> {
    let times = |g: &str| -> Vec<f64> {
        results
            .iter()
            .filter(|r| group_of(&r.policy) == g)
            .filter_map(|r| r.stop_time_s)
            .collect()
    };
    let (a, b) = (times(num_group), times(den_group));
    let ((ma, sa), (mb, sb)) = (mean_se(&a)?, mean_se(&b)?);
    if mb <= 0.0 || ma <= 0.0 {
        return None;
    }
    let r = ma / mb;
    let se = r * ((sa / ma).powi(2) + (sb / mb).powi(2)).sqrt();
    let h = student_t975(a.len().min(b.len()) - 1) * se;
    Some(StopRatio {
        numerator: num_group.into(),
        denominator: den_group.into(),
        ratio: r,
        ci: (r - h, r + h),
    })
}

/// The time series of every policy: policy, t (s from the zero command), speed, yaw change.
pub fn series_csv(series: &[StopSeries]) -> String {
    let mut s = String::from("policy,t_s,speed,yaw_change_deg\n");
    for sr in series {
        for (t, v, y) in &sr.points {
            s += &format!("{},{},{},{}\n", cell(&sr.policy), num(*t), num(*v), num(*y));
        }
    }
    s
}

/// Speed and heading over time, one curve per policy, the zero command at t = 0 and each stop
/// instant marked.
pub fn svg(results: &[(StopResult, StopSeries)], cfg: &StopConfig) -> String {
    let mut sp = Panel::new(
        &format!(
            "Stopping from {} m/s: planar speed",
            fmt_tick(cfg.speed as f64)
        ),
        "time from the zero command (s)",
        "planar speed |v_xy| (m/s)",
    );
    let mut yp = Panel::new(
        "Body heading",
        "time from the zero command (s)",
        "heading change (deg)",
    );
    sp.hlines.push((
        cfg.threshold,
        format!("stop threshold {} m/s", fmt_tick(cfg.threshold)),
    ));
    sp.vlines.push(VLine {
        x: 0.0,
        label: "zero command".into(),
        color: "#333".into(),
    });
    yp.vlines.push(VLine {
        x: 0.0,
        label: String::new(),
        color: "#333".into(),
    });
    for (k, (r, s)) in results.iter().enumerate() {
        let c = color(k).to_string();
        let suffix = match (r.stop_time_s, r.fell) {
            (Some(t), _) => format!("stop {t:.2} s"),
            (None, true) => "fell".into(),
            (None, false) => "never stopped".into(),
        };
        let slow = if r.speed_at_command < 0.8 * cfg.speed as f64 {
            format!(", {:.2} m/s at the command", r.speed_at_command)
        } else {
            String::new()
        };
        sp.series.push(Series {
            label: format!("{} ({} frame): {suffix}{slow}", r.policy, r.frame),
            color: c.clone(),
            points: s.points.iter().map(|p| (p.0, p.1)).collect(),
            dashed: false,
        });
        yp.series.push(Series {
            label: format!("{} ({} frame)", r.policy, r.frame),
            color: c.clone(),
            points: s.points.iter().map(|p| (p.0, p.2)).collect(),
            dashed: false,
        });
        if let Some(t) = r.stop_time_s {
            let v = s
                .points
                .iter()
                .find(|p| (p.0 - t).abs() < 1e-6)
                .map_or(cfg.threshold, |p| p.1);
            sp.markers.push((t, v, c.clone()));
            let y = s
                .points
                .iter()
                .find(|p| (p.0 - t).abs() < 1e-6)
                .map_or(0.0, |p| p.2);
            yp.markers.push((t, y, c.clone()));
            sp.vlines.push(VLine {
                x: t,
                label: format!("{} stops", r.policy),
                color: c.clone(),
            });
        }
    }
    stacked(&[sp, yp], 860.0, 330.0)
}
