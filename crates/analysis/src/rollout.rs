//! Scripted rollouts: [`run_script`] as it is, or, for a World Frame Command policy that must
//! hold a body-frame direction (directional CoT), the same rollout with the command rotated
//! into the world by the current heading before every step.

use skate_sim::CommandFrame;
use skate_trainer::eval::{command_frame, run_script, run_script_with};
use skate_trainer::{CommandScript, Policy, TraceStep};

use crate::error::AnalysisError;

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

/// [`run_script`] with the command of each step given by `cmd_of(segment command, heading)`
/// ([`run_script_with`]); with the identity it is [`run_script`] bit for bit (tested).
pub fn rotated(
    policy: &Policy,
    script: &CommandScript,
    seed: u64,
    cmd_of: impl FnMut([f32; 3], f32) -> [f32; 3],
) -> Result<Vec<TraceStep>, AnalysisError> {
    Ok(run_script_with(policy, script, seed, cmd_of)?.1)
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
