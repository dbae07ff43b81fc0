//! Every reward term of the paper's Table II, the yaw-rate weight k(e0, e1) of eq. 5c and the
//! cost of transport of eq. 7, as pure functions of a [`RewardState`] so that each can be
//! checked by hand.

use serde::{Deserialize, Serialize};

use crate::world::NUM_JOINTS;

/// Which frame the linear-velocity command is given in (paper eq. 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandFrame {
    /// Base Frame Command: v_xy^cmd in the body frame, tracked in the body frame.
    Base,
    /// World Frame Command: v_xy^cmd in the world frame, observed rotated into the body frame,
    /// tracked in the world frame; yaw-rate tracking down-weighted by k(e0, e1).
    World,
}

/// Names of the reward terms, in the order of [`RewardTerms`]' array.
pub const TERM_NAMES: [&str; NUM_TERMS] = [
    "lin_vel_xy",
    "ang_vel_z",
    "base_height",
    "orientation",
    "lin_vel_z",
    "ang_vel_xy",
    "action_rate",
    "joint_acc",
    "virtual_leg",
    "collision",
    "joint_limit",
    "feet_air_time",
    "gait",
    "lin_vel_xy_fine",
    "ang_vel_z_fine",
    "alive",
    "termination",
];
pub const NUM_TERMS: usize = 17;

/// Scales of the reward terms. As in legged_gym, each is multiplied by the policy step, so the
/// return is independent of the control rate. Penalties are negative.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardScales {
    pub lin_vel_xy: f32,
    pub ang_vel_z: f32,
    pub base_height: f32,
    pub orientation: f32,
    pub lin_vel_z: f32,
    pub ang_vel_xy: f32,
    pub action_rate: f32,
    pub joint_acc: f32,
    pub virtual_leg: f32,
    pub collision: f32,
    pub joint_limit: f32,
    /// legged_gym's swing reward (not in Table II; off by default): at each touchdown of a
    /// foot, its time in the air minus `RewardParams::air_time_target`, while the command
    /// moves. Why: propulsion on passive wheels has a threshold (a small sideways stroke rolls
    /// back as far as it rolled forward; measured with `examples/strokes.rs`), so a policy
    /// near standing finds no gradient towards skating; lifting the returning legs (the trot
    /// of paper Fig. 5) is what crosses it, and this term makes lifting pay from the start.
    pub feet_air_time: f32,
    /// Trot schedule reward (not in Table II; off by default; needs `gait_clock_period`): the
    /// fraction of feet whose ground contact matches a trot on the gait clock (FR and RL swing
    /// in the first half of the period, FL and RR in the second) while the command moves, and
    /// of feet on the ground while it does not. A gait prior in the reward, not in the action:
    /// the policy still outputs joint targets and may trade the schedule for tracking.
    pub gait: f32,
    /// A second, narrower linear-velocity tracking kernel r_exp(e, fine_tracking_sigma) (not in
    /// Table II; off by default). The wide kernel of `tracking_sigma` keeps a slope at 1 m/s of
    /// error, which a policy that does not yet move needs, but is nearly flat near zero error
    /// (exp(-0.3^2 / 1.0) = 0.91); this one pays for the last tenths of a metre per second.
    pub lin_vel_xy_fine: f32,
    /// The same narrow kernel on the yaw-rate error, r_exp(e_yaw, fine_tracking_sigma) (not in
    /// Table II; off by default), scaled by k(e0, e1) under World Frame Command as the wide yaw
    /// term is. Why: the narrow linear kernel alone outweighs the wide yaw kernel near zero
    /// error, and a policy trained with it turns under straight commands; with
    /// both narrow kernels at Table II's 2 : 1 ratio the balance between the two stays.
    pub ang_vel_z_fine: f32,
    /// Survival bonus per second alive (not in Table II; a remedy for the known trap).
    pub alive: f32,
    /// Paid once on a failure termination (not on a timeout).
    pub termination: f32,
}

impl Default for RewardScales {
    fn default() -> Self {
        RewardScales {
            lin_vel_xy: 1.5,
            ang_vel_z: 0.75,
            base_height: -30.0,
            orientation: -5.0,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            action_rate: -0.01,
            joint_acc: -2.5e-7,
            virtual_leg: -2.0,
            collision: -1.0,
            joint_limit: -10.0,
            feet_air_time: 0.0,
            gait: 0.0,
            lin_vel_xy_fine: 0.0,
            ang_vel_z_fine: 0.0,
            alive: 0.0,
            termination: 0.0,
        }
    }
}

impl RewardScales {
    pub fn as_array(&self) -> [f32; NUM_TERMS] {
        [
            self.lin_vel_xy,
            self.ang_vel_z,
            self.base_height,
            self.orientation,
            self.lin_vel_z,
            self.ang_vel_xy,
            self.action_rate,
            self.joint_acc,
            self.virtual_leg,
            self.collision,
            self.joint_limit,
            self.feet_air_time,
            self.gait,
            self.lin_vel_xy_fine,
            self.ang_vel_z_fine,
            self.alive,
            self.termination,
        ]
    }
}

/// Parameters inside the reward terms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardParams {
    /// sigma of r_exp(e) = exp(-e^2 / sigma).
    pub tracking_sigma: f32,
    /// sigma of the narrow kernels of [`RewardScales::lin_vel_xy_fine`] and
    /// [`RewardScales::ang_vel_z_fine`] (legged_gym's 0.25).
    pub fine_tracking_sigma: f32,
    /// World Frame Command: full yaw-rate weight below this linear error (m/s).
    pub e0: f32,
    /// World Frame Command: zero yaw-rate weight above this linear error (m/s).
    pub e1: f32,
    /// Base height target z^d (m); `None` uses the robot's default standing height.
    pub base_height_target: Option<f32>,
    /// Contact force above which a non-foot body counts as a collision (N), f0 of Table II.
    pub collision_force: f32,
    /// Soft joint limits as a fraction of each joint's range, centred on the range.
    pub soft_joint_limit: f32,
    /// Swings shorter than this (s) make `feet_air_time` negative (legged_gym: 0.5).
    pub air_time_target: f32,
}

impl Default for RewardParams {
    fn default() -> Self {
        RewardParams {
            tracking_sigma: 0.25,
            fine_tracking_sigma: 0.25,
            e0: 0.2,
            e1: 0.6,
            base_height_target: None,
            collision_force: 0.1,
            soft_joint_limit: 0.9,
            air_time_target: 0.5,
        }
    }
}

/// Everything the reward terms read, after one policy step.
#[derive(Clone, Debug, Default)]
pub struct RewardState {
    pub frame: Option<CommandFrame>,
    /// Base linear velocity in the body frame.
    pub v_body: [f32; 3],
    /// Base linear velocity in the world frame.
    pub v_world: [f32; 3],
    /// Base angular velocity in the body frame.
    pub w_body: [f32; 3],
    /// Commanded v_xy (in the command's frame) and yaw rate.
    pub cmd: [f32; 3],
    /// Trunk height above the ground.
    pub height: f32,
    /// Gravity direction in the body frame (projected gravity).
    pub gravity_body: [f32; 3],
    pub action: [f32; NUM_JOINTS],
    pub last_action: [f32; NUM_JOINTS],
    pub q: [f32; NUM_JOINTS],
    pub qd: [f32; NUM_JOINTS],
    pub last_qd: [f32; NUM_JOINTS],
    /// Virtual legs (thigh joint to foot centre) in the body frame, per leg.
    pub virtual_legs: [[f32; 3]; 4],
    /// Ground contact forces on non-foot bodies (trunk, thighs, calves).
    pub collision_forces: Vec<f32>,
    /// Joint limits [lower, upper].
    pub limits: [[f32; 2]; NUM_JOINTS],
    /// Per foot: its air time (s) if it touched down in this step, else 0.
    pub touchdown_air_time: [f32; 4],
    /// Per foot: on the ground in this step.
    pub foot_contact: [bool; 4],
    /// Gait clock phase in [0, 1), if the environment runs a clock.
    pub gait_phase: Option<f32>,
    /// The step ended in a failure (not a timeout).
    pub failed: bool,
}

/// Unscaled values of every term (the paper's expressions) and the weighted total.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RewardTerms {
    pub raw: [f32; NUM_TERMS],
    /// scale * dt * raw, per term.
    pub weighted: [f32; NUM_TERMS],
    pub total: f32,
    /// Linear-velocity tracking error in the tracked frame (m/s).
    pub lin_err: f32,
    /// Yaw-rate tracking error (rad/s).
    pub yaw_err: f32,
    /// The yaw weight k (1 under Base Frame Command).
    pub k: f32,
}

/// r_exp(e) = exp(-e^2 / sigma).
pub fn r_exp(e: f32, sigma: f32) -> f32 {
    (-(e * e) / sigma).exp()
}

/// The prioritized yaw-rate weight of eq. 5c.
pub fn yaw_weight(lin_err: f32, e0: f32, e1: f32) -> f32 {
    if lin_err <= e0 {
        1.0
    } else if lin_err <= e1 {
        (e1 - lin_err) / (e1 - e0)
    } else {
        0.0
    }
}

/// Evaluates every term; `height_target` is z^d, `dt` the policy step. `penalty_factor`
/// multiplies every penalty (negative scale) except the termination penalty: the trainer's
/// penalty curriculum ramps it from a small value to 1.
pub fn compute(
    s: &RewardState,
    scales: &RewardScales,
    p: &RewardParams,
    height_target: f32,
    dt: f32,
    penalty_factor: f32,
) -> RewardTerms {
    let frame = s.frame.unwrap_or(CommandFrame::Base);
    let (vx, vy) = match frame {
        CommandFrame::Base => (s.v_body[0], s.v_body[1]),
        CommandFrame::World => (s.v_world[0], s.v_world[1]),
    };
    let lin_err = ((vx - s.cmd[0]).powi(2) + (vy - s.cmd[1]).powi(2)).sqrt();
    let yaw_err = s.w_body[2] - s.cmd[2];
    let k = match frame {
        CommandFrame::Base => 1.0,
        CommandFrame::World => yaw_weight(lin_err, p.e0, p.e1),
    };
    let mut action_rate = 0.0;
    let mut joint_acc = 0.0;
    let mut joint_limit = 0.0;
    for j in 0..NUM_JOINTS {
        action_rate += (s.action[j] - s.last_action[j]).powi(2);
        joint_acc += ((s.qd[j] - s.last_qd[j]) / dt).powi(2);
        let [lo, hi] = s.limits[j];
        let mid = 0.5 * (lo + hi);
        let half = 0.5 * (hi - lo) * p.soft_joint_limit;
        let exceed = (s.q[j] - (mid + half)).max(0.0) + ((mid - half) - s.q[j]).max(0.0);
        joint_limit += exceed * exceed;
    }
    let virtual_leg: f32 = s
        .virtual_legs
        .iter()
        .map(|l| l[0] * l[0] + l[1] * l[1])
        .sum();
    // Swing reward only while the command asks to move (legged_gym: |v_xy^cmd| > 0.1).
    let moving = (s.cmd[0] * s.cmd[0] + s.cmd[1] * s.cmd[1]).sqrt() > 0.1;
    let air_time: f32 = if moving {
        s.touchdown_air_time
            .iter()
            .filter(|t| **t > 0.0)
            .map(|t| t - p.air_time_target)
            .sum()
    } else {
        0.0
    };
    let gait = match s.gait_phase {
        Some(phase) => {
            let matched = (0..4)
                .filter(|&i| {
                    let swing = moving && ((i == 0 || i == 3) == (phase < 0.5));
                    s.foot_contact[i] != swing
                })
                .count();
            matched as f32 / 4.0
        }
        None => 0.0,
    };
    let collision = s
        .collision_forces
        .iter()
        .filter(|f| **f > p.collision_force)
        .count() as f32;
    let raw = [
        r_exp(lin_err, p.tracking_sigma),
        k * r_exp(yaw_err, p.tracking_sigma),
        (s.height - height_target).powi(2),
        s.gravity_body[0].powi(2) + s.gravity_body[1].powi(2),
        s.v_body[2].powi(2),
        s.w_body[0].powi(2) + s.w_body[1].powi(2),
        action_rate,
        joint_acc,
        virtual_leg,
        collision,
        joint_limit,
        air_time,
        gait,
        r_exp(lin_err, p.fine_tracking_sigma),
        k * r_exp(yaw_err, p.fine_tracking_sigma),
        1.0,
        if s.failed { 1.0 } else { 0.0 },
    ];
    let sc = scales.as_array();
    let mut weighted = [0.0; NUM_TERMS];
    let mut total = 0.0;
    for i in 0..NUM_TERMS {
        weighted[i] = if i == NUM_TERMS - 1 {
            // The termination penalty is a one-off amount, not a rate.
            sc[i] * raw[i]
        } else if sc[i] < 0.0 {
            penalty_factor * sc[i] * dt * raw[i]
        } else {
            sc[i] * dt * raw[i]
        };
        total += weighted[i];
    }
    RewardTerms {
        raw,
        weighted,
        total,
        lin_err,
        yaw_err: yaw_err.abs(),
        k,
    }
}

/// Cost of transport, paper eq. 7: |tau|^2 / (m g |xi|).
///
/// `xi` is the planar twist [v_x, v_y, omega_z]: body-frame velocities under Base Frame
/// Command, world-frame velocities (with the body yaw rate) under World Frame Command. A robot
/// standing still would divide by zero, so |xi| is floored at `min_speed` (default 0.1): the
/// CoT of standing still is then the holding effort per 0.1 m/s, large but finite, and never
/// inf or NaN (the torques are clipped to their limits, so |tau|^2 is bounded).
pub fn cost_of_transport(
    torque_sq: f32,
    mass: f32,
    gravity: f32,
    xi: [f32; 3],
    min_speed: f32,
) -> f32 {
    let speed = (xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2]).sqrt();
    // NaN-safe floor: f32::max returns the other operand when one is NaN.
    let speed = speed.max(min_speed);
    torque_sq / (mass * gravity * speed)
}
