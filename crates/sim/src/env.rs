//! One skating environment: a [`RobotWorld`] with velocity commands, the observation of the
//! paper's Table I, the rewards of Table II, terminations, random resets and the per-step cost
//! of transport. [`crate::vec_env::VecSkateEnv`] runs many of them in parallel.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{SimConfig, nonneg, pos};
use crate::design::Feet;
use crate::error::SimError;
use crate::rewards::{
    self, CommandFrame, NUM_TERMS, RewardParams, RewardScales, RewardState, RewardTerms,
};
use crate::robot::RobotDescription;
use crate::world::{BodyKind, NUM_JOINTS, Quat, RobotWorld, Vec3};

/// Observation size: v_B (3), omega_B (3), command (3), projected gravity (3), q - q0 (12),
/// qdot (12), last action (12).
pub const OBS_DIM: usize = 48;
/// Action size: one joint target offset per joint.
pub const ACT_DIM: usize = NUM_JOINTS;

/// How commands are drawn from the task distribution T.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandConfig {
    /// Largest commanded planar speed |v_xy| (m/s). The magnitude is uniform in
    /// [0, lin_vel_max] and the direction uniform on the circle.
    pub lin_vel_max: f32,
    /// Largest commanded yaw rate |omega_z| (rad/s), uniform in [-max, max].
    pub yaw_rate_max: f32,
    /// Policy steps between command resamples (the paper: 200).
    pub resample_steps: usize,
    /// Planar commands slower than this are set to zero (legged_gym: 0.2 m/s).
    pub zero_below: f32,
    /// Probability that a sample is the standing command (all zeros).
    pub standing_prob: f32,
    /// Range of the commanded direction of travel (rad from the frame's x-axis), uniform. The
    /// full circle by default; a narrow range (e.g. [0, 0], forward only) gives an easier task
    /// for curricula and smoke tests.
    pub direction_range: [f32; 2],
}

impl CommandConfig {
    /// One command `[v_x, v_y, omega_z]` of the task distribution, with the ranges scaled by
    /// `level` (the command curriculum; 1 = the configured ranges). The environments draw
    /// theirs with it, and so does [`CommandConfig::tracking_floor`].
    pub fn sample(&self, level: f32, rng: &mut impl Rng) -> [f32; 3] {
        if rng.random::<f32>() < self.standing_prob {
            return [0.0; 3];
        }
        let speed = rng.random_range(0.0..=(level * self.lin_vel_max).max(0.0));
        let [lo, hi] = self.direction_range;
        let dir = if lo < hi {
            rng.random_range(lo..hi)
        } else {
            lo
        };
        let yaw_max = level * self.yaw_rate_max;
        let yaw = if yaw_max > 0.0 {
            rng.random_range(-yaw_max..=yaw_max)
        } else {
            0.0
        };
        let (vx, vy) = if speed < self.zero_below {
            (0.0, 0.0)
        } else {
            (speed * dir.cos(), speed * dir.sin())
        };
        [vx, vy, yaw]
    }

    /// The mean linear tracking error that an ideal robot with a top speed of `max_speed` m/s
    /// whose planar velocity can change by at most `accel` m/s^2 (in any direction, starting
    /// each episode at rest) would score on this command distribution, over `episodes`
    /// episodes of `episode_steps` policy steps of `dt` s: the floor that finite acceleration
    /// and speed set under the evaluation's linear error. Commands are resampled every
    /// `resample_steps`, as in training and evaluation; after a resample the ideal robot heads
    /// straight for the new command (cut to `max_speed`) at full acceleration.
    pub fn tracking_floor(
        &self,
        accel: f32,
        max_speed: f32,
        dt: f32,
        episode_steps: usize,
        episodes: usize,
        seed: u64,
    ) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut sum, mut n) = (0.0f64, 0usize);
        let dv = (accel * dt).max(0.0);
        let vmax = max_speed.max(0.0);
        for _ in 0..episodes {
            let mut v = [0.0f32; 2];
            let mut cmd = [0.0f32; 3];
            let mut target = [0.0f32; 2];
            for step in 0..episode_steps {
                if step % self.resample_steps.max(1) == 0 {
                    cmd = self.sample(1.0, &mut rng);
                    let speed = (cmd[0] * cmd[0] + cmd[1] * cmd[1]).sqrt();
                    let cut = if speed > vmax { vmax / speed } else { 1.0 };
                    target = [cmd[0] * cut, cmd[1] * cut];
                }
                let e = [target[0] - v[0], target[1] - v[1]];
                let norm = (e[0] * e[0] + e[1] * e[1]).sqrt();
                if norm <= dv {
                    v = target;
                } else {
                    v[0] += e[0] / norm * dv;
                    v[1] += e[1] / norm * dv;
                }
                sum += ((cmd[0] - v[0]).powi(2) + (cmd[1] - v[1]).powi(2)).sqrt() as f64;
                n += 1;
            }
        }
        if n == 0 { 0.0 } else { sum / n as f64 }
    }
}

impl Default for CommandConfig {
    fn default() -> Self {
        CommandConfig {
            lin_vel_max: 1.5,
            yaw_rate_max: 1.0,
            resample_steps: 200,
            zero_below: 0.2,
            standing_prob: 0.05,
            direction_range: [-std::f32::consts::PI, std::f32::consts::PI],
        }
    }
}

/// When an episode ends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// Episode length in policy steps (1000 = 20 s); reaching it is a timeout, not a failure.
    pub episode_steps: usize,
    /// Fall: the trunk tilts more than this from upright (rad).
    pub max_tilt: f32,
    /// Fall: the trunk gets lower than this (m).
    pub min_height: f32,
    /// A trunk or thigh ground contact above this force (N) is a failure.
    pub contact_force: f32,
    /// Also fail on calf ground contact (otherwise calves are only penalized by `collision`).
    pub calf_contact: bool,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        TerminationConfig {
            episode_steps: 1000,
            max_tilt: 1.0,
            min_height: 0.15,
            contact_force: 1.0,
            calf_contact: false,
        }
    }
}

/// Randomization of the initial state at every reset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResetConfig {
    /// Joint angles are default + uniform(-joint_noise, joint_noise) (rad).
    pub joint_noise: f32,
    /// Initial planar base velocity uniform in [-lin_vel, lin_vel]^2 (m/s, body frame).
    pub lin_vel: f32,
    /// Initial heading uniform on the circle (matters under World Frame Command).
    pub random_yaw: bool,
    /// The first episode of each environment of a [`crate::VecSkateEnv`] starts at a random
    /// step of its episode (legged_gym's `init_at_random_ep_len`), so that the environments do
    /// not all resample their commands and time out in the same step.
    #[serde(default)]
    pub random_initial_step: bool,
}

impl Default for ResetConfig {
    fn default() -> Self {
        ResetConfig {
            joint_noise: 0.05,
            lin_vel: 0.5,
            random_yaw: true,
            random_initial_step: true,
        }
    }
}

/// Random shoves of the whole robot during training: legged_gym's `push_robots`, a disturbance
/// that teaches the policy to recover from states its own actions rarely reach. Not part of an
/// environment's config: the trainer switches it on with [`SkateEnv::set_push`], so
/// evaluations never push.
///
/// legged_gym sets the base velocity to a random value every 15 s; here a push *adds* a
/// velocity change, uniform in `[-max_vel, max_vel]^2` in the horizontal plane, so that a robot
/// skating at speed is shoved rather than stopped, and it comes at random times (with
/// probability `1 / interval_steps` in each policy step) so that the policy cannot time it from
/// the gait clock or the command changes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PushConfig {
    /// Mean policy steps between pushes (0 = no pushes).
    pub interval_steps: usize,
    /// Largest velocity change per horizontal axis (m/s).
    pub max_vel: f32,
}

impl Default for PushConfig {
    /// legged_gym's figures (15 s at 50 Hz, 1 m/s), switched off.
    fn default() -> Self {
        PushConfig {
            interval_steps: 0,
            max_vel: 1.0,
        }
    }
}

impl PushConfig {
    /// Whether this config pushes at all.
    pub fn is_on(&self) -> bool {
        self.interval_steps > 0 && self.max_vel > 0.0
    }

    pub fn validate(&self) -> Result<(), SimError> {
        nonneg("push.max_vel", self.max_vel)
    }
}

/// Observation scales (legged_gym's), applied before the policy sees the values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObsScales {
    pub lin_vel: f32,
    pub ang_vel: f32,
    pub dof_pos: f32,
    pub dof_vel: f32,
}

impl Default for ObsScales {
    fn default() -> Self {
        ObsScales {
            lin_vel: 2.0,
            ang_vel: 0.25,
            dof_pos: 1.0,
            dof_vel: 0.05,
        }
    }
}

/// Everything one environment needs besides the robot description and the feet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    pub sim: SimConfig,
    pub command_frame: CommandFrame,
    pub commands: CommandConfig,
    pub rewards: RewardScales,
    pub reward_params: RewardParams,
    pub terminations: TerminationConfig,
    pub reset: ResetConfig,
    pub obs_scales: ObsScales,
    /// Floor of |xi| in the cost of transport (see [`rewards::cost_of_transport`]).
    pub cot_min_speed: f32,
    /// Appends a gait clock [sin, cos](2 pi t / period) to the observation (not in the
    /// paper's Table I; off by default). A periodic stroke is then a function of the phase,
    /// which white-noise exploration finds far sooner than a self-timed rhythm.
    pub gait_clock_period: Option<f32>,
    /// Appends the four wheel yaw angles [FR, FL, RR, RL] (rad; zeros for plain feet) to the
    /// observation, after the gait clock (not in the paper; off by default). A policy that sees
    /// its design can be trained on many designs at once and fine-tuned on one (the trainer's
    /// `[design_range]` and `[init]`).
    pub design_obs: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            sim: SimConfig::default(),
            command_frame: CommandFrame::Base,
            commands: CommandConfig::default(),
            rewards: RewardScales::default(),
            reward_params: RewardParams::default(),
            terminations: TerminationConfig::default(),
            reset: ResetConfig::default(),
            obs_scales: ObsScales::default(),
            cot_min_speed: 0.1,
            gait_clock_period: None,
            design_obs: false,
        }
    }
}

impl EnvConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        self.sim.validate()?;
        let c = &self.commands;
        nonneg("commands.lin_vel_max", c.lin_vel_max)?;
        nonneg("commands.yaw_rate_max", c.yaw_rate_max)?;
        nonneg("commands.zero_below", c.zero_below)?;
        if c.resample_steps == 0 {
            return Err(SimError::config(
                "commands.resample_steps",
                "must be at least 1",
            ));
        }
        if !(c.direction_range[0].is_finite() && c.direction_range[1].is_finite())
            || c.direction_range[0] > c.direction_range[1]
        {
            return Err(SimError::config(
                "commands.direction_range",
                "must be finite with lower <= upper",
            ));
        }
        if !(0.0..=1.0).contains(&c.standing_prob) {
            return Err(SimError::config(
                "commands.standing_prob",
                "must be in [0, 1]",
            ));
        }
        for (name, v) in crate::rewards::TERM_NAMES
            .iter()
            .zip(self.rewards.as_array())
        {
            if !v.is_finite() {
                return Err(SimError::config(
                    format!("rewards.{name}"),
                    "must be finite",
                ));
            }
        }
        let p = &self.reward_params;
        pos("reward_params.tracking_sigma", p.tracking_sigma)?;
        pos("reward_params.fine_tracking_sigma", p.fine_tracking_sigma)?;
        nonneg("reward_params.e0", p.e0)?;
        if !(p.e1.is_finite() && p.e1 > p.e0) {
            return Err(SimError::config(
                "reward_params.e1",
                "must be finite and greater than e0",
            ));
        }
        if let Some(h) = p.base_height_target {
            pos("reward_params.base_height_target", h)?;
        }
        nonneg("reward_params.collision_force", p.collision_force)?;
        pos("reward_params.soft_joint_limit", p.soft_joint_limit)?;
        nonneg("reward_params.air_time_target", p.air_time_target)?;
        let t = &self.terminations;
        if t.episode_steps == 0 {
            return Err(SimError::config(
                "terminations.episode_steps",
                "must be at least 1",
            ));
        }
        pos("terminations.max_tilt", t.max_tilt)?;
        nonneg("terminations.min_height", t.min_height)?;
        nonneg("terminations.contact_force", t.contact_force)?;
        nonneg("reset.joint_noise", self.reset.joint_noise)?;
        nonneg("reset.lin_vel", self.reset.lin_vel)?;
        let o = &self.obs_scales;
        for (n, v) in [
            ("lin_vel", o.lin_vel),
            ("ang_vel", o.ang_vel),
            ("dof_pos", o.dof_pos),
            ("dof_vel", o.dof_vel),
        ] {
            pos(&format!("obs_scales.{n}"), v)?;
        }
        pos("cot_min_speed", self.cot_min_speed)?;
        if let Some(p) = self.gait_clock_period {
            pos("gait_clock_period", p)?;
        }
        Ok(())
    }

    /// Observation size: Table I's [`OBS_DIM`], plus 2 with the gait clock, plus 4 with the
    /// design.
    pub fn obs_dim(&self) -> usize {
        self.design_obs_offset() + if self.design_obs { 4 } else { 0 }
    }

    /// Where the design's four wheel angles start in the observation (with `design_obs`).
    pub fn design_obs_offset(&self) -> usize {
        OBS_DIM
            + if self.gait_clock_period.is_some() {
                2
            } else {
                0
            }
    }

    /// Parses a TOML text (unknown fields and non-finite numbers are errors).
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let cfg: EnvConfig = toml::from_str(text).map_err(|e| SimError::Parse {
            what: "environment config".into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Why an episode failed: the first of [`TerminationConfig`]'s conditions that held, in the
/// order they are checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// The physics produced a non-finite trunk position or velocity.
    NonFinite,
    /// The trunk tilted more than `max_tilt` from upright.
    Tilt,
    /// The trunk got lower than `min_height`.
    Height,
    /// The trunk touched the ground harder than `contact_force`.
    TrunkContact,
    /// A thigh touched the ground harder than `contact_force`.
    ThighContact,
    /// A calf touched the ground (only with `calf_contact`).
    CalfContact,
}

impl Failure {
    pub fn name(self) -> &'static str {
        match self {
            Failure::NonFinite => "non_finite",
            Failure::Tilt => "tilt",
            Failure::Height => "height",
            Failure::TrunkContact => "trunk_contact",
            Failure::ThighContact => "thigh_contact",
            Failure::CalfContact => "calf_contact",
        }
    }
}

/// What happened in one environment during one policy step.
#[derive(Clone, Debug, Default)]
pub struct StepInfo {
    pub reward: f32,
    /// Weighted reward terms (scale * dt * raw), in the order of [`rewards::TERM_NAMES`].
    pub terms: [f32; NUM_TERMS],
    /// Cost of transport of this step (eq. 7).
    pub cot: f32,
    /// Mean |tau|^2 over the physics substeps.
    pub torque_sq: f32,
    /// |xi| of eq. 7, before the floor.
    pub speed: f32,
    pub lin_err: f32,
    pub yaw_err: f32,
    /// |v_xy| of the command this step was scored against.
    pub cmd_speed: f32,
    pub roll_distance: f32,
    pub slip_distance: f32,
    /// The episode ended this step, for any reason.
    pub done: bool,
    /// The episode ended by the time limit.
    pub timeout: bool,
    /// The episode ended by a failure (fall or forbidden contact).
    pub failed: bool,
    /// Which failure, when `failed`.
    pub failure: Option<Failure>,
    /// Any non-foot body touched the ground above f0.
    pub collision: bool,
    /// Episode return and length, set when `done`.
    pub episode_return: f32,
    pub episode_length: usize,
    /// The robot was pushed at the end of this step (see [`SkateEnv::set_push`]).
    pub pushed: bool,
}

/// The complete state of one environment, for checkpoints.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EnvSnapshot {
    /// [`RobotWorld::snapshot`] bytes.
    pub physics: Vec<u8>,
    pub rng: ChaCha8Rng,
    pub cmd: [f32; 3],
    pub action: [f32; NUM_JOINTS],
    pub last_action: [f32; NUM_JOINTS],
    pub q: [f32; NUM_JOINTS],
    pub qd: [f32; NUM_JOINTS],
    pub step_in_episode: usize,
    pub episode_return: f32,
    /// Per foot: time in the air (s) and ground contact in the last step (for
    /// `feet_air_time`; absent in snapshots from before it existed).
    #[serde(default)]
    pub air_time: [f32; 4],
    #[serde(default)]
    pub last_contact: [bool; 4],
}

/// One robot with its task.
pub struct SkateEnv {
    world: RobotWorld,
    feet: Feet,
    cfg: EnvConfig,
    rng: ChaCha8Rng,
    /// Command: v_xy in the command frame, yaw rate.
    cmd: [f32; 3],
    action: [f32; NUM_JOINTS],
    last_action: [f32; NUM_JOINTS],
    q: [f32; NUM_JOINTS],
    qd: [f32; NUM_JOINTS],
    step_in_episode: usize,
    episode_return: f32,
    height_target: f32,
    limits: [[f32; 2]; NUM_JOINTS],
    penalty_factor: f32,
    gait_factor: f32,
    tracking_sigma_factor: f32,
    command_level: f32,
    air_time: [f32; 4],
    last_contact: [bool; 4],
    push: Option<PushConfig>,
}

impl SkateEnv {
    /// Builds an environment; `seed` and `stream` select its random stream (the vectorized
    /// environment uses its index as the stream, so each env's randomness is its own and does
    /// not depend on thread scheduling).
    pub fn new(
        desc: &RobotDescription,
        cfg: &EnvConfig,
        feet: Feet,
        seed: u64,
        stream: u64,
    ) -> Result<Self, SimError> {
        cfg.validate()?;
        let world = RobotWorld::new(desc, &cfg.sim, feet)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let height_target = cfg
            .reward_params
            .base_height_target
            .unwrap_or(world.nominal_height());
        let limits = world.joint_limits();
        let mut env = SkateEnv {
            world,
            feet,
            cfg: cfg.clone(),
            rng,
            cmd: [0.0; 3],
            action: [0.0; NUM_JOINTS],
            last_action: [0.0; NUM_JOINTS],
            q: [0.0; NUM_JOINTS],
            qd: [0.0; NUM_JOINTS],
            step_in_episode: 0,
            episode_return: 0.0,
            height_target,
            limits,
            penalty_factor: 1.0,
            gait_factor: 1.0,
            tracking_sigma_factor: 1.0,
            command_level: 1.0,
            air_time: [0.0; 4],
            last_contact: [true; 4],
            push: None,
        };
        env.reset();
        Ok(env)
    }

    /// The complete state, for checkpoints.
    pub fn snapshot(&self) -> Result<EnvSnapshot, SimError> {
        Ok(EnvSnapshot {
            physics: self.world.snapshot()?,
            rng: self.rng.clone(),
            cmd: self.cmd,
            action: self.action,
            last_action: self.last_action,
            q: self.q,
            qd: self.qd,
            step_in_episode: self.step_in_episode,
            episode_return: self.episode_return,
            air_time: self.air_time,
            last_contact: self.last_contact,
        })
    }

    /// Restores a [`Self::snapshot`] of an environment built from the same description,
    /// config and design.
    pub fn restore(&mut self, s: EnvSnapshot) -> Result<(), SimError> {
        self.world.restore(&s.physics)?;
        self.rng = s.rng;
        self.cmd = s.cmd;
        self.action = s.action;
        self.last_action = s.last_action;
        self.q = s.q;
        self.qd = s.qd;
        self.step_in_episode = s.step_in_episode;
        self.episode_return = s.episode_return;
        self.air_time = s.air_time;
        self.last_contact = s.last_contact;
        Ok(())
    }

    /// Scales every penalty of Table II (see [`rewards::compute`]); 1 is the configured reward.
    pub fn set_penalty_factor(&mut self, f: f32) {
        self.penalty_factor = f;
    }

    /// Scales the trot schedule reward (`rewards.gait`); 1 is the configured reward. The
    /// trainer's gait curriculum fades the gait prior out once the policy moves, so that the
    /// tracking reward alone decides the stroke.
    pub fn set_gait_factor(&mut self, f: f32) {
        self.gait_factor = f;
    }

    /// Scales the width of the wide tracking kernels (`reward_params.tracking_sigma`); 1 is the
    /// configured width. The trainer's tracking curriculum narrows it late in training.
    pub fn set_tracking_sigma_factor(&mut self, f: f32) {
        self.tracking_sigma_factor = f;
    }

    /// Switches random pushes on (`Some`, see [`PushConfig`]) or off (`None`, the default). The
    /// pushes draw from the environment's own random stream, so a seeded run stays
    /// reproducible.
    pub fn set_push(&mut self, push: Option<PushConfig>) -> Result<(), SimError> {
        if let Some(p) = &push {
            p.validate()?;
        }
        self.push = push.filter(PushConfig::is_on);
        Ok(())
    }

    /// Scales the command ranges (`lin_vel_max`, `yaw_rate_max`) of the commands sampled from
    /// now on: the trainer's command curriculum grows it from a small value to 1. Commands
    /// already running are kept.
    pub fn set_command_level(&mut self, level: f32) {
        self.command_level = level.clamp(0.0, 1.0);
    }

    /// What this robot stands on.
    pub fn feet(&self) -> Feet {
        self.feet
    }

    pub fn world(&self) -> &RobotWorld {
        &self.world
    }

    pub fn world_mut(&mut self) -> &mut RobotWorld {
        &mut self.world
    }

    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Current command: v_xy (in the command frame) and yaw rate.
    pub fn command(&self) -> [f32; 3] {
        self.cmd
    }

    /// Overrides the command (evaluation scripts); it holds until the next resample.
    pub fn set_command(&mut self, cmd: [f32; 3]) {
        self.cmd = cmd;
    }

    pub fn step_in_episode(&self) -> usize {
        self.step_in_episode
    }

    /// Moves the current episode to a random step in [0, episode_steps) from the env's own
    /// stream (see [`ResetConfig::random_initial_step`]).
    pub fn randomize_episode_step(&mut self) {
        let n = self.cfg.terminations.episode_steps;
        if n > 1 {
            self.step_in_episode = self.rng.random_range(0..n);
        }
    }

    /// Random reset: heading, joint angles, base velocity and a fresh command.
    pub fn reset(&mut self) {
        let r = &self.cfg.reset;
        let yaw = if r.random_yaw {
            self.rng
                .random_range(-std::f32::consts::PI..std::f32::consts::PI)
        } else {
            0.0
        };
        let mut q = *self.world.default_q();
        if r.joint_noise > 0.0 {
            for v in q.iter_mut() {
                *v += self.rng.random_range(-r.joint_noise..=r.joint_noise);
            }
        }
        for (v, [lo, hi]) in q.iter_mut().zip(self.limits) {
            *v = v.clamp(lo, hi);
        }
        let rot = Quat::from_rotation_z(yaw);
        let v_body = if r.lin_vel > 0.0 {
            Vec3::new(
                self.rng.random_range(-r.lin_vel..=r.lin_vel),
                self.rng.random_range(-r.lin_vel..=r.lin_vel),
                0.0,
            )
        } else {
            Vec3::ZERO
        };
        let h = self.world.standing_height(rot, &q) + 0.002;
        self.world
            .reset(Vec3::new(0.0, 0.0, h), rot, &q, rot * v_body, Vec3::ZERO);
        self.start_episode(q);
    }

    /// Deterministic reset to the default pose at rest with heading `yaw`, for evaluations.
    pub fn reset_to(&mut self, yaw: f32, v_body: [f32; 3], cmd: [f32; 3]) {
        let q = *self.world.default_q();
        let rot = Quat::from_rotation_z(yaw);
        let h = self.world.standing_height(rot, &q) + 0.002;
        let v = rot * Vec3::new(v_body[0], v_body[1], v_body[2]);
        self.world
            .reset(Vec3::new(0.0, 0.0, h), rot, &q, v, Vec3::ZERO);
        self.start_episode(q);
        self.cmd = cmd;
    }

    fn start_episode(&mut self, q: [f32; NUM_JOINTS]) {
        self.q = q;
        self.qd = [0.0; NUM_JOINTS];
        self.action = [0.0; NUM_JOINTS];
        self.last_action = [0.0; NUM_JOINTS];
        self.step_in_episode = 0;
        self.episode_return = 0.0;
        self.air_time = [0.0; 4];
        self.last_contact = [true; 4];
        self.resample_command();
    }

    fn resample_command(&mut self) {
        self.cmd = self.cfg.commands.sample(self.command_level, &mut self.rng);
    }

    /// Writes the observation (Table I, scaled, then the gait clock and the design if
    /// configured) into `out`
    /// (length [`EnvConfig::obs_dim`]).
    pub fn observe(&self, out: &mut [f32]) {
        let b = self.world.base();
        let inv = b.rotation.inverse();
        let v = inv * b.linvel;
        let w = inv * b.angvel;
        let g = inv * Vec3::new(0.0, 0.0, -1.0);
        let s = &self.cfg.obs_scales;
        // eq. 3: the command as the policy sees it, always in the body frame.
        let cmd_b = match self.cfg.command_frame {
            CommandFrame::Base => [self.cmd[0], self.cmd[1]],
            CommandFrame::World => {
                let c = inv * Vec3::new(self.cmd[0], self.cmd[1], 0.0);
                [c.x, c.y]
            }
        };
        out[0] = v.x * s.lin_vel;
        out[1] = v.y * s.lin_vel;
        out[2] = v.z * s.lin_vel;
        out[3] = w.x * s.ang_vel;
        out[4] = w.y * s.ang_vel;
        out[5] = w.z * s.ang_vel;
        out[6] = cmd_b[0] * s.lin_vel;
        out[7] = cmd_b[1] * s.lin_vel;
        out[8] = self.cmd[2] * s.ang_vel;
        out[9] = g.x;
        out[10] = g.y;
        out[11] = g.z;
        let q0 = self.world.default_q();
        for j in 0..NUM_JOINTS {
            out[12 + j] = (self.q[j] - q0[j]) * s.dof_pos;
            out[24 + j] = self.qd[j] * s.dof_vel;
            out[36 + j] = self.action[j];
        }
        if let Some(phase) = self.gait_phase() {
            let angle = std::f32::consts::TAU * phase;
            out[OBS_DIM] = angle.sin();
            out[OBS_DIM + 1] = angle.cos();
        }
        if self.cfg.design_obs {
            let a = match self.feet {
                Feet::Wheels(w) => w.angles(),
                Feet::Plain => [0.0; 4],
            };
            let k = self.cfg.design_obs_offset();
            out[k..k + 4].copy_from_slice(&a);
        }
    }

    /// Phase in [0, 1) of the gait clock, if configured.
    pub fn gait_phase(&self) -> Option<f32> {
        self.cfg
            .gait_clock_period
            .map(|period| (self.step_in_episode as f32 * self.cfg.sim.policy_dt() / period).fract())
    }

    /// Advances one policy step with `action` (length [`ACT_DIM`]), resetting the episode if it
    /// ends. Returns what happened; after a reset, [`Self::observe`] shows the new episode.
    pub fn step(&mut self, action: &[f32]) -> StepInfo {
        let clip = self.cfg.sim.control.clip_actions;
        let scale = self.cfg.sim.control.action_scale;
        self.last_action = self.action;
        let q0 = *self.world.default_q();
        let mut target = [0.0; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            // A NaN action would poison the physics: treat it as zero.
            let a = if action[j].is_finite() {
                action[j].clamp(-clip, clip)
            } else {
                0.0
            };
            self.action[j] = a;
            target[j] = q0[j] + scale * a;
        }
        let stats = self.world.step(&target);
        let last_qd = self.qd;
        self.world.joint_state(&mut self.q, &mut self.qd);
        self.step_in_episode += 1;

        let b = self.world.base();
        let inv = b.rotation.inverse();
        let v_body = inv * b.linvel;
        let w_body = inv * b.angvel;
        let g_body = inv * Vec3::new(0.0, 0.0, -1.0);

        // Contacts of non-foot bodies.
        let mut collision_forces = Vec::with_capacity(9);
        let trunk_f = self.world.contact_force(BodyKind::Trunk);
        collision_forces.push(trunk_f);
        let mut thigh_f = 0.0f32;
        let mut calf_f = 0.0f32;
        for i in 0..4 {
            let t = self.world.contact_force(BodyKind::Thigh(i));
            let c = self.world.contact_force(BodyKind::Calf(i));
            thigh_f = thigh_f.max(t);
            calf_f = calf_f.max(c);
            collision_forces.push(t);
            collision_forces.push(c);
        }
        let t = &self.cfg.terminations;
        let tilt = (-g_body.z).clamp(-1.0, 1.0).acos();
        let bad_state = !(b.position.is_finite() && b.linvel.is_finite());
        let failure = if bad_state {
            Some(Failure::NonFinite)
        } else if tilt > t.max_tilt {
            Some(Failure::Tilt)
        } else if b.position.z < t.min_height {
            Some(Failure::Height)
        } else if trunk_f > t.contact_force {
            Some(Failure::TrunkContact)
        } else if thigh_f > t.contact_force {
            Some(Failure::ThighContact)
        } else if t.calf_contact && calf_f > t.contact_force {
            Some(Failure::CalfContact)
        } else {
            None
        };
        let failed = failure.is_some();
        let timeout = !failed && self.step_in_episode >= t.episode_steps;

        // Feet in the air and touchdowns (legged_gym's filter: a contact in this step or the
        // last one counts, because contact detection flickers at touchdown).
        let dt = self.cfg.sim.policy_dt();
        let mut touchdown_air_time = [0.0f32; 4];
        let mut foot_contact = [false; 4];
        for i in 0..4 {
            let contact = self.world.contact_force(BodyKind::Foot(i)) > 1.0;
            foot_contact[i] = contact;
            let filtered = contact || self.last_contact[i];
            self.last_contact[i] = contact;
            self.air_time[i] += dt;
            if filtered {
                if self.air_time[i] > dt {
                    touchdown_air_time[i] = self.air_time[i];
                }
                self.air_time[i] = 0.0;
            }
        }
        let hips = self.world.hip_positions();
        let feet = self.world.foot_positions();
        let virtual_legs = std::array::from_fn(|i| {
            let d = inv * (feet[i] - hips[i]);
            [d.x, d.y, d.z]
        });
        let state = RewardState {
            frame: Some(self.cfg.command_frame),
            v_body: v_body.into(),
            v_world: b.linvel.into(),
            w_body: w_body.into(),
            cmd: self.cmd,
            height: b.position.z,
            gravity_body: g_body.into(),
            action: self.action,
            last_action: self.last_action,
            q: self.q,
            qd: self.qd,
            last_qd,
            virtual_legs,
            collision_forces,
            limits: self.limits,
            touchdown_air_time,
            foot_contact,
            gait_phase: self.gait_phase(),
            failed,
        };
        let mut scales = self.cfg.rewards.clone();
        scales.gait *= self.gait_factor;
        let narrowed;
        let reward_params = if self.tracking_sigma_factor == 1.0 {
            &self.cfg.reward_params
        } else {
            narrowed = rewards::RewardParams {
                tracking_sigma: self.cfg.reward_params.tracking_sigma * self.tracking_sigma_factor,
                ..self.cfg.reward_params.clone()
            };
            &narrowed
        };
        let RewardTerms {
            weighted,
            total,
            lin_err,
            yaw_err,
            ..
        } = rewards::compute(
            &state,
            &scales,
            reward_params,
            self.height_target,
            dt,
            self.penalty_factor,
        );
        let xi = match self.cfg.command_frame {
            CommandFrame::Base => [v_body.x, v_body.y, w_body.z],
            CommandFrame::World => [b.linvel.x, b.linvel.y, w_body.z],
        };
        let speed = (xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2]).sqrt();
        let cot = rewards::cost_of_transport(
            stats.torque_sq,
            self.world.mass(),
            self.world.gravity(),
            xi,
            self.cfg.cot_min_speed,
        );
        let reward = if total.is_finite() { total } else { 0.0 };
        self.episode_return += reward;
        let mut info = StepInfo {
            reward,
            terms: weighted,
            cot,
            torque_sq: stats.torque_sq,
            speed,
            lin_err,
            yaw_err,
            cmd_speed: (self.cmd[0] * self.cmd[0] + self.cmd[1] * self.cmd[1]).sqrt(),
            roll_distance: stats.roll_distance,
            slip_distance: stats.slip_distance,
            done: failed || timeout,
            timeout,
            failed,
            failure,
            collision: state
                .collision_forces
                .iter()
                .any(|f| *f > self.cfg.reward_params.collision_force),
            episode_return: 0.0,
            episode_length: 0,
            pushed: false,
        };
        if info.done {
            info.episode_return = self.episode_return;
            info.episode_length = self.step_in_episode;
            self.reset();
        } else {
            if self.step_in_episode % self.cfg.commands.resample_steps == 0 {
                self.resample_command();
            }
            if let Some(p) = self.push {
                if self.rng.random::<f32>() * p.interval_steps as f32 <= 1.0 {
                    let m = p.max_vel;
                    let dv = Vec3::new(
                        self.rng.random_range(-m..=m),
                        self.rng.random_range(-m..=m),
                        0.0,
                    );
                    self.world.push(dv);
                    info.pushed = true;
                }
            }
        }
        info
    }
}
