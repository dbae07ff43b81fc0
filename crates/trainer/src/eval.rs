//! Deterministic evaluation of a trained policy: the Gaussian mean as the action, commands
//! either drawn from the training distribution or given by a script. The evaluation tools
//! (directional CoT, stopping test, heading statistics, replays) build on [`run_script`].

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use skate_ppo::Ppo;
use skate_sim::env::ResetConfig;
use skate_sim::world::Vec3;
use skate_sim::{CommandFrame, SkateEnv, VecSkateEnv};

use crate::config::TrainConfig;
use crate::error::{TrainError, io};
use crate::run_dir::CONFIG_KEY;

/// A trained policy with the config it was trained with.
pub struct Policy {
    pub ppo: Ppo,
    pub config: TrainConfig,
}

impl Policy {
    /// Makes the evaluations run this policy on the design `params` (in the space of the
    /// config's wheeled design) instead of its config's: a design-conditioned policy sees the
    /// design in its observation and can drive any design of its range.
    pub fn set_design(&mut self, params: &[f64]) -> Result<(), TrainError> {
        let crate::config::DesignSpec::Wheels { space, .. } = &self.config.design else {
            return Err(TrainError::Config(
                "the policy was trained on plain feet: it has no design to change".into(),
            ));
        };
        let design = crate::config::DesignSpec::Wheels {
            space: *space,
            params: params.to_vec(),
        };
        design.feet()?;
        self.config.design = design;
        Ok(())
    }

    /// Loads a policy written by [`crate::train()`]; a corrupt, truncated or foreign file is a
    /// clear error.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| io(path.display(), e))?;
        Self::from_bytes(&bytes)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, TrainError> {
        let ppo = Ppo::from_bytes(bytes)?;
        let meta = skate_ppo::checkpoint::read_metadata(bytes)?;
        let json = meta.get(CONFIG_KEY).ok_or(TrainError::NoTrainConfig)?;
        let config: TrainConfig = serde_json::from_str(json)
            .map_err(|e| TrainError::Config(format!("the checkpoint's training config: {e}")))?;
        config.validate()?;
        Ok(Policy { ppo, config })
    }

    /// Deterministic actions for `rows` observations.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<f32>, TrainError> {
        Ok(self.ppo.act_deterministic(obs)?)
    }
}

/// Summary of an evaluation.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct EvalReport {
    pub episodes: usize,
    pub steps: u64,
    /// Mean linear-velocity tracking error (m/s) in the tracked frame.
    pub lin_vel_error: f64,
    /// Mean yaw-rate tracking error (rad/s).
    pub yaw_rate_error: f64,
    /// Standard errors of the two means (random-command evaluations; 0 for a script): the
    /// spread of the per-environment means over sqrt(environments). Every environment runs
    /// the same number of steps, so the mean of those means is the mean above. Commands,
    /// not the policy, make most of it: with 64 environments it is about 0.01 m/s.
    #[serde(default)]
    pub lin_vel_error_se: f64,
    #[serde(default)]
    pub yaw_rate_error_se: f64,
    /// Mean per-step cost of transport.
    pub cot: f64,
    /// Episodes that ended in a failure, and their fraction of all episodes.
    pub falls: usize,
    pub fall_rate: f64,
    /// The falls by the termination condition that ended them (`skate_sim::Failure` names:
    /// tilt, height, trunk_contact, thigh_contact, ...).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub falls_by_cause: BTreeMap<String, usize>,
    /// Fraction of wheel-ground distance covered by rolling (the rest slid).
    pub roll_fraction: f64,
    /// Mean planar speed (m/s).
    pub speed: f64,
    /// Where the tracking errors come from (random-command evaluations only): the same means
    /// over the steps of each bin, by time since the command changed and by commanded speed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub breakdown: Vec<ErrorBin>,
}

/// The tracking errors over one slice of an evaluation's steps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorBin {
    /// What the steps are split by: "since command change (s)" or "commanded speed (m/s)".
    pub group: String,
    /// The bin, e.g. "0-1" (half-open, the last one open-ended).
    pub label: String,
    /// Share of the evaluation's steps in this bin.
    pub fraction: f64,
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    /// Falls in the steps of this bin.
    #[serde(default)]
    pub falls: usize,
}

/// Bin edges of [`EvalReport::breakdown`]: seconds since the command changed, and commanded
/// planar speed. One second is about what the skating policies need to reach a new command.
const SINCE_CHANGE_EDGES: [f32; 3] = [0.0, 1.0, 2.0];
/// [`ErrorBin::group`] of the split by time since the command changed; its last bin is the
/// settled part of the error (from the last edge, 2 s, on).
pub const SINCE_CHANGE_GROUP: &str = "since command change (s)";
const SPEED_EDGES: [f32; 3] = [0.0, 0.5, 1.0];

/// Accumulates [`ErrorBin`]s: per bin, steps and error sums.
struct Bins {
    group: &'static str,
    edges: &'static [f32],
    /// Per bin: steps, linear and yaw error sums, falls.
    sums: Vec<(u64, f64, f64, usize)>,
}

impl Bins {
    fn new(group: &'static str, edges: &'static [f32]) -> Self {
        Bins {
            group,
            edges,
            sums: vec![(0, 0.0, 0.0, 0); edges.len()],
        }
    }

    fn add(&mut self, x: f32, i: &skate_sim::StepInfo) {
        let k = self.edges.iter().rposition(|e| x >= *e).unwrap_or(0);
        let b = &mut self.sums[k];
        b.0 += 1;
        b.1 += i.lin_err as f64;
        b.2 += i.yaw_err as f64;
        b.3 += i.failed as usize;
    }

    fn finish(&self, total: u64, out: &mut Vec<ErrorBin>) {
        for (k, (n, lin, yaw, falls)) in self.sums.iter().enumerate() {
            let label = match self.edges.get(k + 1) {
                Some(hi) => format!("{}-{}", self.edges[k], hi),
                None => format!(">= {}", self.edges[k]),
            };
            let m = (*n).max(1) as f64;
            out.push(ErrorBin {
                group: self.group.to_string(),
                label,
                fraction: *n as f64 / total.max(1) as f64,
                lin_vel_error: lin / m,
                yaw_rate_error: yaw / m,
                falls: *falls,
            });
        }
    }
}

#[derive(Default)]
struct Acc {
    steps: u64,
    lin: f64,
    yaw: f64,
    cot: f64,
    roll: f64,
    slip: f64,
    speed: f64,
    falls: usize,
    causes: BTreeMap<String, usize>,
}

impl Acc {
    fn add(&mut self, i: &skate_sim::StepInfo) {
        self.steps += 1;
        self.lin += i.lin_err as f64;
        self.yaw += i.yaw_err as f64;
        self.cot += i.cot as f64;
        self.roll += i.roll_distance as f64;
        self.slip += i.slip_distance as f64;
        self.speed += i.speed as f64;
        self.falls += i.failed as usize;
        if let Some(f) = i.failure {
            *self.causes.entry(f.name().to_string()).or_default() += 1;
        }
    }

    fn report(&self, episodes: usize) -> EvalReport {
        let n = self.steps.max(1) as f64;
        // Every fall starts a new episode.
        let episodes = episodes + self.falls;
        EvalReport {
            episodes,
            steps: self.steps,
            lin_vel_error: self.lin / n,
            yaw_rate_error: self.yaw / n,
            lin_vel_error_se: 0.0,
            yaw_rate_error_se: 0.0,
            cot: self.cot / n,
            falls: self.falls,
            fall_rate: self.falls as f64 / episodes.max(1) as f64,
            falls_by_cause: self.causes.clone(),
            roll_fraction: if self.roll + self.slip > 0.0 {
                self.roll / (self.roll + self.slip)
            } else {
                0.0
            },
            speed: self.speed / n,
            breakdown: Vec::new(),
        }
    }
}

/// How an evaluation picks the action from the policy's Gaussian.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ActionChoice {
    /// The mean: the policy a robot would run, and what every reported figure uses.
    #[default]
    Mean,
    /// A draw with the policy's learned standard deviation (and its `ppo.noise_correlation`),
    /// as the training rollouts act, from a stream seeded by `seed`. A diagnostic: it tells how
    /// much of a gap between the training rollouts and the deterministic evaluation is the
    /// exploration noise (seen with World Frame policies that fall deterministically while
    /// their rollouts do not, docs/results.md).
    Sampled { seed: u64 },
}

/// Runs `episodes` environments for `steps` policy steps each with commands drawn from the
/// training distribution (resampled as in training), acting deterministically.
pub fn evaluate_random(
    policy: &Policy,
    episodes: usize,
    steps: usize,
    seed: u64,
) -> Result<EvalReport, TrainError> {
    evaluate_random_with(policy, episodes, steps, seed, ActionChoice::Mean)
}

/// [`evaluate_random`] with the actions picked by `choice`.
pub fn evaluate_random_with(
    policy: &Policy,
    episodes: usize,
    steps: usize,
    seed: u64,
    choice: ActionChoice,
) -> Result<EvalReport, TrainError> {
    let cfg = &policy.config;
    let mut env_cfg = cfg.env.clone();
    // An evaluation episode lasts exactly `steps` unless it fails.
    env_cfg.terminations.episode_steps = steps.max(1) + 1;
    env_cfg.reset.random_initial_step = false;
    let mut env = VecSkateEnv::new(
        &cfg.robot()?,
        &env_cfg,
        cfg.design.feet()?,
        episodes.max(1),
        seed,
    )?;
    let mut acc = Acc::default();
    let resample = env_cfg.commands.resample_steps.max(1);
    let dt = env_cfg.sim.policy_dt();
    let mut since = Bins::new(SINCE_CHANGE_GROUP, &SINCE_CHANGE_EDGES);
    let mut speed = Bins::new("commanded speed (m/s)", &SPEED_EDGES);
    let mut phase = vec![0usize; env.num_envs()];
    // per environment: error sums over its `steps` steps (a fall resets it and it goes on)
    let mut per_env = vec![(0.0f64, 0.0f64); env.num_envs()];
    let mut noise = match choice {
        ActionChoice::Mean => None,
        ActionChoice::Sampled { seed } => Some(ActionNoise::new(policy, seed)),
    };
    for _ in 0..steps {
        for (p, e) in phase.iter_mut().zip(env.envs()) {
            *p = e.step_in_episode() % resample;
        }
        let mut a = policy.act(env.observations())?;
        if let Some(n) = noise.as_mut() {
            n.add(&mut a);
        }
        let infos = env.step(&a)?;
        for ((i, p), s) in infos.iter().zip(&phase).zip(per_env.iter_mut()) {
            acc.add(i);
            since.add(*p as f32 * dt, i);
            speed.add(i.cmd_speed, i);
            s.0 += i.lin_err as f64;
            s.1 += i.yaw_err as f64;
        }
    }
    let mut report = acc.report(episodes.max(1));
    let per_step = |v: f64| v / steps.max(1) as f64;
    report.lin_vel_error_se = standard_error(per_env.iter().map(|s| per_step(s.0)));
    report.yaw_rate_error_se = standard_error(per_env.iter().map(|s| per_step(s.1)));
    since.finish(acc.steps, &mut report.breakdown);
    speed.finish(acc.steps, &mut report.breakdown);
    Ok(report)
}

/// Gaussian exploration noise of the kind [`skate_ppo::Ppo::collect`] draws: std from the policy,
/// an AR(1) process with the config's `noise_correlation` (independent draws at 0), started in
/// its stationary distribution.
struct ActionNoise {
    rng: rand_chacha::ChaCha8Rng,
    std: Vec<f32>,
    rho: f32,
    state: Vec<f32>,
}

impl ActionNoise {
    fn new(policy: &Policy, seed: u64) -> Self {
        use rand::SeedableRng;
        ActionNoise {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            std: policy.ppo.action_std(),
            rho: policy.config.ppo.noise_correlation,
            state: Vec::new(),
        }
    }

    fn add(&mut self, actions: &mut [f32]) {
        use rand::Rng;
        use rand_distr::StandardNormal;
        if self.state.len() != actions.len() {
            let rng = &mut self.rng;
            self.state = (0..actions.len())
                .map(|_| rng.sample::<f32, _>(StandardNormal))
                .collect();
        } else {
            let fresh = (1.0 - self.rho * self.rho).sqrt();
            for e in self.state.iter_mut() {
                let xi: f32 = self.rng.sample(StandardNormal);
                *e = self.rho * *e + fresh * xi;
            }
        }
        let ad = self.std.len();
        for (k, (a, e)) in actions.iter_mut().zip(&self.state).enumerate() {
            *a += self.std[k % ad] * e;
        }
    }
}

/// Standard error of the mean of `xs` (sample standard deviation over sqrt(n)); 0 below two.
fn standard_error(xs: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = xs.clone().count();
    if n < 2 {
        return 0.0;
    }
    let mean = xs.clone().sum::<f64>() / n as f64;
    let var = xs.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (var / n as f64).sqrt()
}

/// A command script: constant-command segments played one after another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandScript {
    /// Initial heading (rad).
    #[serde(default)]
    pub initial_yaw: f32,
    /// Initial base velocity in the body frame (m/s).
    #[serde(default)]
    pub initial_velocity: [f32; 3],
    pub segments: Vec<Segment>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Seconds.
    pub duration: f32,
    /// [v_x, v_y, omega_z] in the policy's command frame.
    pub command: [f32; 3],
}

impl CommandScript {
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| io(path.display(), e))?;
        let s: CommandScript = toml::from_str(&text)
            .map_err(|e| TrainError::Config(format!("{}: {e}", path.display())))?;
        s.validate()?;
        Ok(s)
    }

    pub fn validate(&self) -> Result<(), TrainError> {
        if self.segments.is_empty() {
            return Err(TrainError::Config(
                "a command script needs at least one segment".into(),
            ));
        }
        for (k, s) in self.segments.iter().enumerate() {
            if !(s.duration.is_finite() && s.duration > 0.0)
                || s.command.iter().any(|c| !c.is_finite())
            {
                return Err(TrainError::Config(format!(
                    "segment {k}: duration must be positive and the command finite"
                )));
            }
        }
        if !self.initial_yaw.is_finite() || self.initial_velocity.iter().any(|v| !v.is_finite()) {
            return Err(TrainError::Config(
                "the initial state must be finite".into(),
            ));
        }
        Ok(())
    }
}

/// One policy step of a scripted rollout.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TraceStep {
    pub t: f32,
    pub segment: usize,
    pub command: [f32; 3],
    pub position: [f32; 3],
    /// Trunk orientation quaternion [x, y, z, w].
    pub rotation: [f32; 4],
    pub yaw: f32,
    pub v_world: [f32; 3],
    pub v_body: [f32; 3],
    pub w_body: [f32; 3],
    pub cot: f32,
    pub lin_err: f32,
    pub yaw_err: f32,
    pub failed: bool,
    /// Horizontal distance the contact points slid over the ground in this step (a wheel
    /// rolling without slipping slides 0; a skid, such as a hockey stop's, slides), and the
    /// distance the wheels rolled, summed over the feet in contact (m).
    #[serde(default)]
    pub slip_distance: f32,
    #[serde(default)]
    pub roll_distance: f32,
    /// Foot (wheel centre) positions FR, FL, RR, RL.
    pub feet: [[f32; 3]; 4],
    /// Thigh-joint (hip) positions FR, FL, RR, RL.
    pub hips: [[f32; 3]; 4],
    /// Knee positions FR, FL, RR, RL.
    pub knees: [[f32; 3]; 4],
    /// Wheel rolling direction (world, horizontal), if wheels.
    pub wheel_dirs: Option<[[f32; 3]; 4]>,
}

/// Plays a script with one environment, deterministically, and records every step.
pub fn run_script(
    policy: &Policy,
    script: &CommandScript,
    seed: u64,
) -> Result<(EvalReport, Vec<TraceStep>), TrainError> {
    run_script_with(policy, script, seed, |cmd, _| cmd)
}

/// [`run_script`] with the command of every step given by `cmd_of(segment command, heading)`,
/// the heading (body yaw, rad) being the one before that step; e.g. a World Frame Command
/// policy made to hold a body-frame direction (the directional-CoT analysis) rotates the
/// segment's command by the heading. The identity is [`run_script`].
pub fn run_script_with(
    policy: &Policy,
    script: &CommandScript,
    seed: u64,
    mut cmd_of: impl FnMut([f32; 3], f32) -> [f32; 3],
) -> Result<(EvalReport, Vec<TraceStep>), TrainError> {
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
    let mut env = SkateEnv::new(&cfg.robot()?, &env_cfg, cfg.design.feet()?, seed, 0)?;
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
    let mut acc = Acc::default();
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
        acc.add(&info);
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
            slip_distance: info.slip_distance,
            roll_distance: info.roll_distance,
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
            // A scripted evaluation stops at the first fall: what follows would be a new episode.
            break;
        }
    }
    Ok((acc.report(1), trace))
}

/// The frame the policy's commands are given in.
pub fn command_frame(policy: &Policy) -> CommandFrame {
    policy.config.env.command_frame
}

#[cfg(test)]
mod tests {
    use super::standard_error;

    #[test]
    fn standard_error_is_the_sample_std_over_sqrt_n() {
        // sample variance of 1..4 is 5/3; over sqrt(4)
        let se = standard_error([1.0, 2.0, 3.0, 4.0].into_iter());
        assert!((se - (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-15, "{se}");
        assert_eq!(standard_error([2.5].into_iter()), 0.0);
        assert_eq!(standard_error(std::iter::empty()), 0.0);
        assert_eq!(standard_error([3.0, 3.0, 3.0].into_iter()), 0.0);
    }
}
