//! A replay a person can watch: one self-contained HTML page (inline CSS, JS and data, no
//! network) with a top view and a side view of the trunk, the legs (hip -> knee -> foot) and
//! the wheels over time, play/pause/scrub/speed controls, the commanded and actual velocity as
//! arrows and as a small time plot.
//!
//! The data sits in `<script type="application/json" id="replay-data">`: one frame per trace
//! step (numbers rounded to 4 decimals), without a final fall step (whose kinematics are those
//! of the reset robot; `fell_at` then gives its time).

use serde_json::{Value, json};
use skate_sim::CommandFrame;
use skate_trainer::eval::command_frame;
use skate_trainer::{CommandScript, Policy, Segment, TraceStep};

use crate::dircot::frame_name;
use crate::error::AnalysisError;
use crate::plot::esc;

const CSS: &str = include_str!("../assets/replay.css");
const JS: &str = include_str!("../assets/replay.js");

/// The default replay script (11 s): stand, forward, sideways, a curve, backward, stop.
/// Commands are in the policy's frame (for a World Frame policy, world axes from heading 0).
pub fn default_script() -> CommandScript {
    let seg = |duration: f32, command: [f32; 3]| Segment { duration, command };
    CommandScript {
        initial_yaw: 0.0,
        initial_velocity: [0.0; 3],
        segments: vec![
            seg(1.0, [0.0, 0.0, 0.0]),
            seg(3.0, [1.0, 0.0, 0.0]),
            seg(2.0, [0.0, 0.6, 0.0]),
            seg(2.0, [0.8, 0.0, 0.6]),
            seg(1.5, [-0.6, 0.0, 0.0]),
            seg(1.5, [0.0, 0.0, 0.0]),
        ],
    }
}

fn r4(x: f32) -> Value {
    let v = (x as f64 * 1e4).round() / 1e4;
    if v.is_finite() {
        json!(if v == 0.0 { 0.0 } else { v })
    } else {
        Value::Null
    }
}

fn arr(v: &[f32]) -> Value {
    Value::Array(v.iter().map(|x| r4(*x)).collect())
}

fn legs(v: &[[f32; 3]; 4]) -> Value {
    Value::Array(v.iter().flatten().map(|x| r4(*x)).collect())
}

/// The replay's data as JSON.
pub fn data(
    policy: &Policy,
    label: &str,
    script: &CommandScript,
    trace: &[TraceStep],
) -> Result<Value, AnalysisError> {
    let frame = command_frame(policy);
    let robot = policy.config.robot()?;
    let frames: Vec<&TraceStep> = trace.iter().filter(|s| !s.failed).collect();
    let fell_at = trace.iter().find(|s| s.failed).map(|s| s.t);
    let col = |f: &dyn Fn(&TraceStep) -> Value| Value::Array(frames.iter().map(|s| f(s)).collect());
    let has_wheels = frames.first().is_some_and(|s| s.wheel_dirs.is_some());
    Ok(json!({
        "label": label,
        "frame": frame_name(frame),
        "design": format!("{:?}", policy.config.design),
        "dt": policy.config.env.sim.policy_dt(),
        "trunk": robot.trunk.half_extents,
        "wheel_radius": policy.config.env.sim.wheel.radius,
        "foot_radius": policy.config.env.sim.foot.radius,
        "has_wheels": has_wheels,
        "fell_at": fell_at,
        "segments": script.segments.iter().map(|s| json!({"duration": s.duration, "command": s.command})).collect::<Vec<_>>(),
        "frames": frames.len(),
        "t": col(&|s| r4(s.t)),
        "seg": col(&|s| json!(s.segment)),
        "pos": col(&|s| arr(&s.position)),
        "quat": col(&|s| arr(&s.rotation)),
        "cmd": col(&|s| arr(&s.command)),
        "v": col(&|s| arr(&s.v_world)),
        "cot": col(&|s| r4(s.cot)),
        "hips": col(&|s| legs(&s.hips)),
        "knees": col(&|s| legs(&s.knees)),
        "feet": col(&|s| legs(&s.feet)),
        "wheels": if has_wheels { col(&|s| s.wheel_dirs.as_ref().map_or(Value::Null, legs)) } else { Value::Null },
    }))
}

/// The replay page.
pub fn html(
    policy: &Policy,
    label: &str,
    script: &CommandScript,
    trace: &[TraceStep],
) -> Result<String, AnalysisError> {
    let d = data(policy, label, script, trace)?;
    let json = serde_json::to_string(&d)
        .map_err(|e| AnalysisError::Invalid(format!("replay data: {e}")))?
        .replace("</", "<\\/");
    let frame = match command_frame(policy) {
        CommandFrame::Base => "Base Frame Command",
        CommandFrame::World => "World Frame Command",
    };
    Ok(format!(
        r#"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>Replay: {title}</title>
<style>
{CSS}
</style>
</head>
<body>
<header><h1>Replay: {title}</h1><p>{frame} · {design}</p></header>
<div id="controls">
  <button id="play" type="button">Play</button>
  <input id="scrub" type="range" min="0" max="0" step="1" value="0" aria-label="time">
  <span id="time">0.00 s</span>
  <label>speed <select id="rate">
    <option value="0.25">0.25x</option><option value="0.5">0.5x</option>
    <option value="1" selected>1x</option><option value="2">2x</option><option value="4">4x</option>
  </select></label>
  <label><input id="follow" type="checkbox" checked> follow robot</label>
</div>
<div id="views">
  <figure><canvas id="top" width="560" height="460"></canvas><figcaption>Top view (world x right, y up; grid 0.5 m)</figcaption></figure>
  <figure><canvas id="side" width="560" height="300"></canvas><figcaption>Side view from the robot's right (heading to the right, z up)</figcaption>
  <canvas id="plot" width="560" height="150"></canvas><figcaption id="plotcap">Velocity in the command frame</figcaption></figure>
</div>
<div id="info"></div>
<p class="legend"><span class="c-cmd">&#8594; commanded velocity</span> <span class="c-act">&#8594; actual velocity</span> legs: <span class="c-fr">FR</span> <span class="c-fl">FL</span> <span class="c-rr">RR</span> <span class="c-rl">RL</span>; wheels drawn along their rolling direction</p>
<script type="application/json" id="replay-data">{json}</script>
<script>
{JS}
</script>
</body>
</html>
"#,
        title = esc(label),
        design = esc(&format!("{:?}", policy.config.design)),
    ))
}
