//! Scripted rollouts: [`run_script`] as it is, or, for a World Frame Command policy that must
//! hold a body-frame direction (directional CoT), the same rollout with the command rotated
//! into the world by the current heading before every step.

use skate_sim::env::ResetConfig;
use skate_sim::world::Vec3;
use skate_sim::{CommandFrame, SkateEnv};
use skate_trainer::eval::{command_frame, run_script};
use skate_trainer::{CommandScript, Policy, TraceStep};

use crate::AnalysisError;

/// How script commands reach a World Frame Command policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorldMode {
    /// Pass the script's commands unchanged (world frame for a World policy).
    AsScripted,
    /// Treat the script's [v_x, v_y] as body-frame and give the policy
    /// `R_z(yaw_t) [v_x, v_y]` at every step t, with yaw_t the heading before that step. The
    /// policy observes the command rotated into its body frame (eq. 3), so it sees exactly
    /// the body-frame command, one step late in the rotation. Base Frame policies ignore this.
    HoldBody,
}

/// Planar speed |v_xy| in the world (m/s).
pub fn planar_speed(s: &TraceStep) -> f64 {
    (s.v_world[0] as f64).hypot(s.v_world[1] as f64)
}

/// The trace of `script`: [`run_script`] unless `mode` is [`WorldMode::HoldBody`] and the
/// policy takes World Frame Commands. Like [`run_script`], the trace ends at the first fall and
/// that last step's kinematics are already those of the reset robot (its CoT and errors are
/// the fall step's).
pub fn trace(
    policy: &Policy,
    script: &CommandScript,
    seed: u64,
    mode: WorldMode,
) -> Result<Vec<TraceStep>, AnalysisError> {
    if mode == WorldMode::HoldBody && command_frame(policy) == CommandFrame::World {
        rotated(policy, script, seed, |cmd, yaw| {
            let (s, c) = yaw.sin_cos();
            [c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1], cmd[2]]
        })
    } else {
        Ok(run_script(policy, script, seed)?.1)
    }
}

/// [`run_script`]'s loop with the command of each step given by `cmd_of(segment command,
/// heading)`. With the identity it reproduces [`run_script`] bit for bit (tested).
pub fn rotated(
    policy: &Policy,
    script: &CommandScript,
    seed: u64,
    mut cmd_of: impl FnMut([f32; 3], f32) -> [f32; 3],
) -> Result<Vec<TraceStep>, AnalysisError> {
    script.validate()?;
    let cfg = &policy.config;
    let mut env_cfg = cfg.env.clone();
    env_cfg.reset = ResetConfig {
        joint_noise: 0.0,
        lin_vel: 0.0,
        random_yaw: false,
        random_initial_step: false,
    };
    let total: f32 = script.segments.iter().map(|s| s.duration).sum();
    let dt = env_cfg.sim.policy_dt();
    let steps = (total / dt).round() as usize;
    env_cfg.terminations.episode_steps = steps + 2;
    env_cfg.commands.resample_steps = usize::MAX / 2;
    let mut env = SkateEnv::new(&cfg.robot()?, &env_cfg, cfg.design.feet()?, seed, 0)
        .map_err(skate_trainer::TrainError::from)?;
    let yaw_of = |env: &SkateEnv| {
        let fwd = env.world().base().rotation * Vec3::X;
        fwd.y.atan2(fwd.x)
    };
    env.reset_to(
        script.initial_yaw,
        script.initial_velocity,
        cmd_of(script.segments[0].command, script.initial_yaw),
    );
    let mut obs = vec![0.0; env_cfg.obs_dim()];
    let mut trace = Vec::with_capacity(steps);
    let mut seg_end = script.segments[0].duration;
    let mut seg = 0;
    for k in 0..steps {
        let t = k as f32 * dt;
        while t >= seg_end - 1e-6 && seg + 1 < script.segments.len() {
            seg += 1;
            seg_end += script.segments[seg].duration;
        }
        let cmd = cmd_of(script.segments[seg].command, yaw_of(&env));
        env.set_command(cmd);
        env.observe(&mut obs);
        let a = policy.act(&obs)?;
        let info = env.step(&a);
        let w = env.world();
        let b = w.base();
        let inv = b.rotation.inverse();
        let v_body = inv * b.linvel;
        let w_body = inv * b.angvel;
        let fwd = b.rotation * Vec3::X;
        let arr = |v: Vec3| [v.x, v.y, v.z];
        let poses = w.link_poses();
        let per_leg = if w.has_wheels() { 4 } else { 3 };
        let knees = std::array::from_fn(|i| arr(poses[1 + per_leg * i + 2].translation));
        trace.push(TraceStep {
            t: t + dt,
            segment: seg,
            command: cmd,
            position: arr(b.position),
            rotation: [b.rotation.x, b.rotation.y, b.rotation.z, b.rotation.w],
            yaw: fwd.y.atan2(fwd.x),
            v_world: arr(b.linvel),
            v_body: arr(v_body),
            w_body: arr(w_body),
            cot: info.cot,
            lin_err: info.lin_err,
            yaw_err: info.yaw_err,
            failed: info.failed,
            feet: w.foot_positions().map(arr),
            hips: w.hip_positions().map(arr),
            knees,
            wheel_dirs: if w.has_wheels() {
                Some(std::array::from_fn(|i| {
                    w.wheel_rolling_dir(i).map_or([0.0; 3], arr)
                }))
            } else {
                None
            },
        });
        if info.failed {
            break;
        }
    }
    Ok(trace)
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI;
    if x <= -std::f64::consts::PI {
        x += t;
    }
    x
}
