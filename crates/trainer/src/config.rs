//! The training config: which design, which task, which learner, how long, which seed. One TOML
//! file; every section optional except the design.

use std::path::{Path, PathBuf};

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use skate_ppo::PpoConfig;
use skate_sim::{DesignSpace, EnvConfig, Feet, RobotDescription, WheelAngles};

use crate::error::TrainError;

/// The random stream of `[design_range]`'s draws (the envs use streams 0..num_envs of their
/// own seed; this is a separate generator seeded by the run's seed).
const DESIGN_STREAM: u64 = 0xD351_6E00;

/// The design to train: wheels at angles given by a parameterization, or plain feet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DesignSpec {
    /// Passive wheels; `params` in the given space (1d: [psi], 2d: [psi_front, psi_rear],
    /// 4d: [FR, FL, RR, RL]), radians.
    Wheels {
        space: DesignSpace,
        params: Vec<f64>,
    },
    /// The walking baseline: plain feet.
    Plain,
}

impl DesignSpec {
    /// The feet this design puts on the robot; checks the parameters.
    pub fn feet(&self) -> Result<Feet, TrainError> {
        match self {
            DesignSpec::Plain => Ok(Feet::Plain),
            DesignSpec::Wheels { space, params } => {
                let angles: WheelAngles = space.expand(params)?;
                Ok(Feet::Wheels(angles))
            }
        }
    }
}

/// Training one policy on many designs (`[design_range]`, off by default): environment `i`
/// gets its own design, drawn from the box `[lower, upper]` of `design.space` by a Latin
/// hypercube seeded from the run's seed (each coordinate's range cut into `num_envs` equal
/// strata, one design per stratum), so that a batch covers the design space evenly. The
/// policy sees its design (`env.design_obs` must be on) and becomes a design-conditioned
/// policy: the warm start of a short fine-tune on any one design (`[init]`). `design` stays
/// the design an evaluation of the policy uses unless told another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignRange {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

/// A warm start (`[init]`, off by default): the learner (actor, critic, action noise, Adam
/// state, learning rate and observation normalizer) starts from the policy file `policy`
/// instead of fresh weights, and every schedule (the penalty, gait, tracking, entropy and KL
/// curricula, the pushes) reads its iteration as `iteration` + the run's own, so a fine-tune
/// of a policy trained for 2000 iterations continues where that recipe ended. The run's own
/// iterations, env steps, checkpoints and J window start from zero: J is that of the
/// fine-tune's own rollouts on its design. The network shapes and the observation layout must
/// match the file's, with one exception: a policy trained without `env.design_obs` can start a
/// run with it (a design-conditioned training started from a policy that already skates one
/// design), and its networks then get the four wheel-angle inputs with zero weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmStart {
    pub policy: PathBuf,
    #[serde(default)]
    pub iteration: usize,
}

/// How much training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Budget {
    /// PPO iterations (each: num_envs x ppo.num_steps_per_env env steps, then an update).
    pub iterations: usize,
    /// Parallel environments.
    pub num_envs: usize,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            iterations: 1500,
            num_envs: 256,
        }
    }
}

/// The design objective J (paper eq. 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectiveConfig {
    /// N_step: J averages the per-step CoT over the last `window_steps` policy steps of every
    /// environment (the paper: 1000 steps, 20 s).
    pub window_steps: usize,
    /// The window is split into this many consecutive blocks to estimate J's standard error
    /// (batch means: steps within an episode are correlated, blocks of ~100 steps are nearly
    /// independent).
    pub blocks: usize,
}

impl Default for ObjectiveConfig {
    fn default() -> Self {
        ObjectiveConfig {
            window_steps: 1000,
            blocks: 10,
        }
    }
}

/// Penalty curriculum: every penalty of Table II is multiplied by a factor that ramps linearly
/// from `start` to 1 over the first `iterations` iterations. At the start of training the
/// random policy's penalties outweigh its tracking reward, and an agent that sees mostly
/// penalties first learns to end its episodes (the known trap of this task).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Curriculum {
    pub start: f32,
    pub iterations: usize,
}

impl Default for Curriculum {
    fn default() -> Self {
        Curriculum {
            start: 0.1,
            iterations: 300,
        }
    }
}

impl Curriculum {
    pub fn factor(&self, iteration: usize) -> f32 {
        if self.iterations == 0 {
            return 1.0;
        }
        let t = (iteration as f32 / self.iterations as f32).min(1.0);
        self.start + (1.0 - self.start) * t
    }
}

/// A factor held at 1 for `start` iterations and then moved linearly to `end` over
/// `iterations` (and held there); `end = 1` (the default) turns it off. Four curricula use it:
///
/// - **Gait** (`[gait_curriculum]`, scales `env.rewards.gait`): the trot schedule reward is a
///   prior that gets the policy out of the dead zone of small strokes, but it also pins the
///   stroke to a trot that lifts each diagonal pair. The fastest open-loop strokes on skates
///   keep all four wheels on the ground (`cargo run -p skate-sim --example strokes`,
///   `STROKES_SECONDS=12`: an abduction sawtooth reaches 1.42 m/s, the best trot 0.94), so the
///   shipped configs fade it out once the policy moves.
/// - **Tracking kernel** (`[tracking_curriculum]`, scales `env.reward_params.tracking_sigma`):
///   a wide kernel pays, and has a slope, at 1 m/s of error, which a policy that cannot yet
///   reach a fast command needs; near zero error it is flat (exp(-0.15^2 / 1) = 0.98), so a
///   settled policy gains little from tracking closer. Narrowing it late sharpens the settled
///   tracking once the stroke is learned.
/// - **Entropy bonus** (`[entropy_curriculum]`, scales `ppo.entropy_coef`): with the narrow
///   kernel the bonus outweighs what a precise stroke is worth, and the action noise grows
///   for as long as training goes on (measured: std 0.25 -> 0.29 over iterations 850-2000,
///   with falls rising in training and in evaluation); fading it lets the noise settle.
/// - **KL target** (`[kl_curriculum]`, scales `ppo.desired_kl` and the learning-rate floor
///   `ppo.lr_min` together): the adaptive learning rate keeps every update's policy step near
///   `desired_kl`, so a policy late in training keeps moving by as much as it did early; its
///   checkpoints 100 iterations apart differ by as much as two seeds do. A
///   smaller target late takes smaller steps, as the learning-rate anneal of CleanRL's PPO
///   does. The floor moves with it because that is where the rate ends most iterations late
///   in training (80-86 % over iterations 1001-1500, mean KL 0.015 against the target 0.01), so a
///   smaller target alone would change little.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Fade {
    pub start: usize,
    pub iterations: usize,
    pub end: f32,
}

impl Default for Fade {
    fn default() -> Self {
        Fade {
            start: 0,
            iterations: 0,
            end: 1.0,
        }
    }
}

impl Fade {
    pub fn factor(&self, iteration: usize) -> f32 {
        if iteration < self.start {
            return 1.0;
        }
        let t = if self.iterations == 0 {
            1.0
        } else {
            ((iteration - self.start) as f32 / self.iterations as f32).min(1.0)
        };
        1.0 + (self.end - 1.0) * t
    }
}

/// Command curriculum (legged_gym's idea, with a scale-free promotion rule): the command
/// ranges (`env.commands.lin_vel_max` and `yaw_rate_max`) start at `start` of their configured
/// values and grow by `step` after every iteration in which the policy covered enough of the
/// commanded speed: mean linear tracking error / mean commanded speed < `max_error_ratio`
/// (a robot that stands still scores 1). A standing robot gets almost no tracking reward for a
/// 1.5 m/s command (exp(-1.5^2 / 0.25) = 1e-4, and as little gradient), so commands it can
/// almost reach come first. `start = 1` turns it off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandCurriculum {
    pub start: f32,
    pub step: f32,
    pub max_error_ratio: f32,
}

impl Default for CommandCurriculum {
    fn default() -> Self {
        CommandCurriculum {
            start: 1.0,
            step: 0.05,
            max_error_ratio: 0.6,
        }
    }
}

impl CommandCurriculum {
    /// The level after an iteration at `level` with the given tracking error ratio.
    pub fn next(&self, level: f32, error_ratio: f64) -> f32 {
        if error_ratio < self.max_error_ratio as f64 {
            (level + self.step).min(1.0)
        } else {
            level
        }
    }
}

/// Checkpoint selection (off by default): after the last iteration the trainer evaluates the
/// final policy and the `checkpoints - 1` saved checkpoints before it (every
/// `checkpoint_every` iterations) deterministically on `episodes` episodes of `steps` policy
/// steps, with commands drawn from the training distribution by `seed`, and ships the one with
/// the lowest score = lin error + `yaw_weight` x yaw error + `fall_weight` x fall rate as
/// `policy.safetensors`. Why: late in training a policy still moves between checkpoints 100
/// iterations apart by as much as two seeds differ (measured: 0.19-0.22 m/s, falls 0.4-14 %
/// of episodes, a property of the checkpoint that two evaluation seeds agree on), so the last
/// checkpoint is a draw from that spread. The seed must differ from the seeds a user then
/// evaluates with (`skate-train eval` uses 12345 unless told; the results here use 777 and 778),
/// or the reported figures are the ones that picked the policy. J (eq. 6) is measured on the
/// training rollouts and does not change.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Selection {
    /// Candidates, the final policy included; 0 or 1 turns selection off.
    pub checkpoints: usize,
    pub episodes: usize,
    pub steps: usize,
    pub seed: u64,
    /// m/s of linear error that one rad/s of yaw error counts as (Table II's 2 : 1 ratio of
    /// the tracking terms).
    pub yaw_weight: f64,
    /// m/s of linear error that falling in every episode counts as: at 5, falls in 2 % of
    /// episodes cost 0.1 m/s.
    pub fall_weight: f64,
}

impl Default for Selection {
    fn default() -> Self {
        Selection {
            checkpoints: 0,
            episodes: 128,
            steps: 1000,
            seed: 1_000_003,
            yaw_weight: 0.5,
            fall_weight: 5.0,
        }
    }
}

impl Selection {
    pub fn enabled(&self) -> bool {
        self.checkpoints > 1
    }

    /// The selection score of an evaluation (lower is better).
    pub fn score(&self, lin_err: f64, yaw_err: f64, fall_rate: f64) -> f64 {
        lin_err + self.yaw_weight * yaw_err + self.fall_weight * fall_rate
    }
}

/// Weight averaging at the end of training (`[averaging]`, off by default): after the last
/// iteration the trainer averages the actors of the saved checkpoints of the last `iterations`
/// iterations (those with `final - iterations <= iteration <= final`, the final one included)
/// and ships the result as `policy.safetensors` (see [`crate::average`]). Why: late in training
/// the deterministic policy's fall rate moves between checkpoints 100 iterations apart by as
/// much as 0.6-17.6 % of held-out episodes while its tracking barely moves; an
/// average of the late iterates keeps what they agree on. It needs a checkpoint at least every
/// `iterations` (`checkpoint_every`), and cannot be combined with `[selection]`: both decide
/// what ships. J (eq. 6) is measured on the training rollouts and does not change.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Averaging {
    /// Iterations back from the final one whose checkpoints are averaged; 0 turns it off.
    pub iterations: u64,
}

impl Averaging {
    pub fn enabled(&self) -> bool {
        self.iterations > 0
    }
}

/// Random pushes of the robot during training (`[push]`, off by default): legged_gym's
/// `push_robots`, from iteration `start` on. Each policy step shoves the robot with probability
/// `1 / interval_steps` by a horizontal velocity change uniform in `[-max_vel, max_vel]^2`
/// (see [`skate_sim::PushConfig`]). Why: the Base Frame policies fall by tilting in the first
/// second after a command changes under way (measured: 137 of 149 falls), states their own
/// strokes reach too rarely to learn recovery from; a push puts the robot there on purpose.
/// Evaluations never push.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Pushes {
    pub start: usize,
    pub interval_steps: usize,
    pub max_vel: f32,
}

impl Default for Pushes {
    fn default() -> Self {
        let p = skate_sim::PushConfig::default();
        Pushes {
            start: 0,
            interval_steps: p.interval_steps,
            max_vel: p.max_vel,
        }
    }
}

impl Pushes {
    /// The pushes once started.
    pub fn config(&self) -> skate_sim::PushConfig {
        skate_sim::PushConfig {
            interval_steps: self.interval_steps,
            max_vel: self.max_vel,
        }
    }

    /// The pushes in force at `iteration` (`None`: no pushes).
    pub fn at(&self, iteration: usize) -> Option<skate_sim::PushConfig> {
        let p = self.config();
        (iteration >= self.start && p.is_on()).then_some(p)
    }
}

/// Everything one training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub design: DesignSpec,
    #[serde(default)]
    pub env: EnvConfig,
    /// A `[ppo]` table overrides single fields of [`default_ppo`] (not of rsl_rl's
    /// `PpoConfig::default()`): setting one field keeps this project's network and schedule.
    #[serde(default = "default_ppo", deserialize_with = "ppo_over_defaults")]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub budget: Budget,
    #[serde(default)]
    pub objective: ObjectiveConfig,
    #[serde(default)]
    pub curriculum: Curriculum,
    #[serde(default)]
    pub command_curriculum: CommandCurriculum,
    /// Scales the trot schedule reward (see [`Fade`]).
    #[serde(default)]
    pub gait_curriculum: Fade,
    /// Scales the tracking kernels' width, `env.reward_params.tracking_sigma` (see [`Fade`]).
    #[serde(default)]
    pub tracking_curriculum: Fade,
    /// Entropy bonus schedule: the factor on `ppo.entropy_coef` (see [`Fade`]).
    #[serde(default)]
    pub entropy_curriculum: Fade,
    /// KL target schedule: the factor on `ppo.desired_kl` and `ppo.lr_min` (see [`Fade`]).
    #[serde(default)]
    pub kl_curriculum: Fade,
    /// Which checkpoint ships as the policy (see [`Selection`]).
    #[serde(default)]
    pub selection: Selection,
    /// Whether the shipped policy is the average of the last checkpoints (see [`Averaging`]).
    #[serde(default)]
    pub averaging: Averaging,
    /// Random pushes during training (see [`Pushes`]).
    #[serde(default)]
    pub push: Pushes,
    /// Seeds the environments and the learner.
    #[serde(default)]
    pub seed: u64,
    /// Worker threads for the simulator and the networks (0: all cores).
    #[serde(default)]
    pub threads: usize,
    /// Save a resumable checkpoint every this many iterations (0: only at the end).
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Robot description file; the shipped Go1 when absent.
    #[serde(default)]
    pub robot: Option<PathBuf>,
    /// One design per environment, drawn from a box (see [`DesignRange`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_range: Option<DesignRange>,
    /// Start from a trained policy (see [`WarmStart`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<WarmStart>,
}

/// A training config without what differs between the trials of a study: the design, the
/// seed, the thread count and the warm start. A study's `objective.trainer` table parses into
/// this (a per-trial key in it is an unknown field), and each trial makes its [`TrainConfig`]
/// with [`TrainRecipe::into_config`], typed all the way: the design never crosses a JSON map.
/// The fields and their serde attributes are [`TrainConfig`]'s; `into_config` destructures one
/// and builds the other without `..`, so a field added to one and not the other does not
/// compile.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainRecipe {
    #[serde(default)]
    pub env: EnvConfig,
    #[serde(default = "default_ppo", deserialize_with = "ppo_over_defaults")]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub budget: Budget,
    #[serde(default)]
    pub objective: ObjectiveConfig,
    #[serde(default)]
    pub curriculum: Curriculum,
    #[serde(default)]
    pub command_curriculum: CommandCurriculum,
    #[serde(default)]
    pub gait_curriculum: Fade,
    #[serde(default)]
    pub tracking_curriculum: Fade,
    #[serde(default)]
    pub entropy_curriculum: Fade,
    #[serde(default)]
    pub kl_curriculum: Fade,
    #[serde(default)]
    pub selection: Selection,
    #[serde(default)]
    pub averaging: Averaging,
    #[serde(default)]
    pub push: Pushes,
    #[serde(default = "default_checkpoint_every")]
    pub checkpoint_every: usize,
    #[serde(default)]
    pub robot: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_range: Option<DesignRange>,
}

impl TrainRecipe {
    /// The keys of a training config that a recipe leaves to each trial.
    pub const PER_TRIAL_KEYS: [&'static str; 4] = ["design", "seed", "threads", "init"];

    /// The training config of one trial. Not validated: [`TrainConfig::validate`] is the
    /// caller's next step.
    pub fn into_config(
        self,
        design: DesignSpec,
        seed: u64,
        threads: usize,
        init: Option<WarmStart>,
    ) -> TrainConfig {
        let TrainRecipe {
            env,
            ppo,
            budget,
            objective,
            curriculum,
            command_curriculum,
            gait_curriculum,
            tracking_curriculum,
            entropy_curriculum,
            kl_curriculum,
            selection,
            averaging,
            push,
            checkpoint_every,
            robot,
            design_range,
        } = self;
        TrainConfig {
            design,
            env,
            ppo,
            budget,
            objective,
            curriculum,
            command_curriculum,
            gait_curriculum,
            tracking_curriculum,
            entropy_curriculum,
            kl_curriculum,
            selection,
            averaging,
            push,
            seed,
            threads,
            checkpoint_every,
            robot,
            design_range,
            init,
        }
    }
}

fn default_checkpoint_every() -> usize {
    100
}

/// Deserializes a partial `[ppo]` table over [`default_ppo`]. Unknown fields stay errors
/// (`PpoConfig` denies them).
fn ppo_over_defaults<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PpoConfig, D::Error> {
    use serde::de::Error;
    // toml::Value rather than serde_json's: it keeps a NaN as a number, so that validation
    // can name the field instead of failing on a null.
    let given = toml::Value::deserialize(d)?;
    let toml::Value::Table(given) = given else {
        return Err(D::Error::custom("ppo must be a table"));
    };
    let mut base = toml::Value::try_from(default_ppo()).map_err(D::Error::custom)?;
    if let toml::Value::Table(m) = &mut base {
        m.extend(given);
    }
    PpoConfig::deserialize(base).map_err(D::Error::custom)
}

/// The learner defaults of this project: rsl_rl's PPO (adaptive learning rate included) with
/// the flat-terrain network ([128, 128, 128], legged_gym's flat setups), a lower initial action
/// noise and a lower starting learning rate (see the crate README for the measurements).
pub fn default_ppo() -> PpoConfig {
    PpoConfig {
        actor_hidden_dims: vec![128, 128, 128],
        critic_hidden_dims: vec![128, 128, 128],
        init_noise_std: 0.3,
        schedule: skate_ppo::Schedule::Adaptive,
        learning_rate: 3e-4,
        threads: 2,
        ..PpoConfig::default()
    }
}

/// The key of a training config that names the config it overlays ([`TrainConfig::from_file`]).
pub const RECIPE_KEY: &str = "recipe";

/// `over` onto `base`: tables merge key by key, anything else replaces.
fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_toml(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl TrainConfig {
    /// A config for `design` with every default.
    pub fn new(design: DesignSpec) -> Self {
        TrainConfig {
            design,
            env: EnvConfig::default(),
            ppo: default_ppo(),
            budget: Budget::default(),
            objective: ObjectiveConfig::default(),
            curriculum: Curriculum::default(),
            command_curriculum: CommandCurriculum::default(),
            gait_curriculum: Fade::default(),
            tracking_curriculum: Fade::default(),
            entropy_curriculum: Fade::default(),
            kl_curriculum: Fade::default(),
            selection: Selection::default(),
            averaging: Averaging::default(),
            push: Pushes::default(),
            seed: 0,
            threads: 0,
            checkpoint_every: default_checkpoint_every(),
            robot: None,
            design_range: None,
            init: None,
        }
    }

    /// Parses and validates a TOML config (unknown fields, NaN and out-of-range values are
    /// errors that name the field). A `recipe` key needs [`TrainConfig::from_file`], which
    /// knows where its path starts from.
    pub fn from_toml_str(text: &str) -> Result<Self, TrainError> {
        let cfg: TrainConfig =
            toml::from_str(text).map_err(|e| TrainError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a config file. A file with `recipe = "PATH"` (relative to the file) is an overlay:
    /// the recipe's tables come first and the file's own keys override them key by key (tables
    /// merge, anything else replaces), so an experiment states only what it changes, e.g.
    /// `recipe = "../human-1d-world.toml"` and `seed = 5`. Recipes do not chain.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let path = path.as_ref();
        let read = |p: &Path| {
            std::fs::read_to_string(p)
                .map_err(|e| TrainError::Io(format!("reading {}: {e}", p.display())))
        };
        let text = read(path)?;
        let in_file = |e: TrainError| match e {
            TrainError::Config(m) => TrainError::Config(format!("{}: {m}", path.display())),
            other => other,
        };
        let mut own: toml::Table = toml::from_str(&text)
            .map_err(|e| TrainError::Config(e.to_string()))
            .map_err(in_file)?;
        let Some(recipe) = own.remove(RECIPE_KEY) else {
            return Self::from_toml_str(&text).map_err(in_file);
        };
        let toml::Value::String(rel) = recipe else {
            return Err(in_file(TrainError::Config(format!(
                "{RECIPE_KEY} must be the path of a skate-train config, got {recipe}"
            ))));
        };
        let recipe_path = path.parent().unwrap_or(Path::new(".")).join(&rel);
        let mut base: toml::Table = toml::from_str(&read(&recipe_path)?).map_err(|e| {
            in_file(TrainError::Config(format!(
                "{RECIPE_KEY} {}: {e}",
                recipe_path.display()
            )))
        })?;
        if base.contains_key(RECIPE_KEY) {
            return Err(in_file(TrainError::Config(format!(
                "{RECIPE_KEY} {} names a recipe itself; recipes do not chain",
                recipe_path.display()
            ))));
        }
        merge_toml(&mut base, own);
        let cfg: TrainConfig = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| TrainError::Config(e.to_string()))
            .map_err(in_file)?;
        cfg.validate().map_err(in_file)?;
        Ok(cfg)
    }

    pub fn to_toml_string(&self) -> Result<String, TrainError> {
        toml::to_string(self)
            .map_err(|e| TrainError::Config(format!("cannot write config as TOML: {e}")))
    }

    pub fn validate(&self) -> Result<(), TrainError> {
        let feet = self.design.feet()?;
        let env_feet = self.env_feet()?;
        self.env.validate()?;
        self.ppo.validate()?;
        if self.budget.iterations == 0 {
            return Err(TrainError::Config(
                "budget.iterations must be at least 1".into(),
            ));
        }
        if self.budget.num_envs == 0 {
            return Err(TrainError::Config(
                "budget.num_envs must be at least 1".into(),
            ));
        }
        if !(self.curriculum.start.is_finite() && (0.0..=1.0).contains(&self.curriculum.start)) {
            return Err(TrainError::Config(
                "curriculum.start must be in [0, 1]".into(),
            ));
        }
        let cc = &self.command_curriculum;
        if !(cc.start.is_finite() && cc.start > 0.0 && cc.start <= 1.0) {
            return Err(TrainError::Config(
                "command_curriculum.start must be in (0, 1]".into(),
            ));
        }
        if !(cc.step.is_finite() && cc.step > 0.0 && cc.step <= 1.0) {
            return Err(TrainError::Config(
                "command_curriculum.step must be in (0, 1]".into(),
            ));
        }
        if !(cc.max_error_ratio.is_finite() && cc.max_error_ratio > 0.0) {
            return Err(TrainError::Config(
                "command_curriculum.max_error_ratio must be finite and positive".into(),
            ));
        }
        let g = self.gait_curriculum.end;
        if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
            return Err(TrainError::Config(
                "gait_curriculum.end must be in [0, 1]".into(),
            ));
        }
        let t = self.tracking_curriculum.end;
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            return Err(TrainError::Config(
                "tracking_curriculum.end must be in (0, 1]".into(),
            ));
        }
        let h = self.entropy_curriculum.end;
        if !(h.is_finite() && (0.0..=1.0).contains(&h)) {
            return Err(TrainError::Config(
                "entropy_curriculum.end must be in [0, 1]".into(),
            ));
        }
        let k = self.kl_curriculum.end;
        if !(k.is_finite() && k > 0.0 && k <= 1.0) {
            return Err(TrainError::Config(
                "kl_curriculum.end must be in (0, 1]".into(),
            ));
        }
        self.push.config().validate()?;
        let sel = &self.selection;
        if sel.enabled() {
            if sel.episodes == 0 || sel.steps == 0 {
                return Err(TrainError::Config(
                    "selection.episodes and selection.steps must be at least 1".into(),
                ));
            }
            if self.checkpoint_every == 0 {
                return Err(TrainError::Config(
                    "selection.checkpoints > 1 needs checkpoint_every > 0 (the candidates are the saved checkpoints)".into(),
                ));
            }
        }
        if self.averaging.enabled() {
            if sel.enabled() {
                return Err(TrainError::Config(
                    "averaging and selection cannot both be on: each decides which policy ships"
                        .into(),
                ));
            }
            if self.checkpoint_every == 0
                || self.checkpoint_every as u64 > self.averaging.iterations
            {
                return Err(TrainError::Config(format!(
                    "averaging.iterations = {} needs a checkpoint at least that often (checkpoint_every = {}, 0 = only at the end)",
                    self.averaging.iterations, self.checkpoint_every
                )));
            }
        }
        for (name, w) in [
            ("selection.yaw_weight", sel.yaw_weight),
            ("selection.fall_weight", sel.fall_weight),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(TrainError::Config(format!(
                    "{name} must be finite and non-negative, got {w}"
                )));
            }
        }
        if self.objective.window_steps == 0 || self.objective.blocks == 0 {
            return Err(TrainError::Config(
                "objective.window_steps and objective.blocks must be at least 1".into(),
            ));
        }
        if let Some(init) = &self.init {
            if init.policy.as_os_str().is_empty() {
                return Err(TrainError::Config("init.policy must name a file".into()));
            }
        }
        if self.ppo.symmetry_augmentation {
            let robot = self.robot()?;
            let mut designs = vec![feet];
            designs.extend(env_feet.iter().flatten());
            for f in designs {
                skate_sim::mirror::check_symmetric(&robot, &f, &self.env).map_err(|why| {
                    TrainError::Config(format!(
                        "ppo.symmetry_augmentation needs a left-right symmetric task, but {why}"
                    ))
                })?;
            }
        }
        Ok(())
    }

    /// The design of every environment: `None` when they all train `design`, else one per
    /// environment drawn from `[design_range]` (see [`DesignRange`]). Checks the range.
    pub fn env_feet(&self) -> Result<Option<Vec<Feet>>, TrainError> {
        let Some(range) = &self.design_range else {
            return Ok(None);
        };
        let DesignSpec::Wheels { space, .. } = &self.design else {
            return Err(TrainError::Config(
                "design_range needs a wheeled design (design.kind = \"wheels\")".into(),
            ));
        };
        if !self.env.design_obs {
            return Err(TrainError::Config(
                "design_range needs env.design_obs = true: a policy trained on many designs must see which one it drives".into(),
            ));
        }
        let dim = space.dim();
        if range.lower.len() != dim || range.upper.len() != dim {
            return Err(TrainError::Config(format!(
                "design_range.lower and .upper need {dim} values for the {} space",
                space.label()
            )));
        }
        for (l, u) in range.lower.iter().zip(&range.upper) {
            if !(l.is_finite() && u.is_finite() && l <= u) {
                return Err(TrainError::Config(format!(
                    "design_range needs finite lower <= upper, got [{l}, {u}]"
                )));
            }
        }
        let n = self.budget.num_envs;
        // Latin hypercube: per coordinate, a shuffled stratum per env and a point inside it.
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(DESIGN_STREAM);
        let mut points = vec![vec![0.0; dim]; n];
        for d in 0..dim {
            let mut strata: Vec<usize> = (0..n).collect();
            strata.shuffle(&mut rng);
            for (p, s) in points.iter_mut().zip(strata) {
                let u: f64 = rng.random();
                let t = (s as f64 + u) / n as f64;
                p[d] = range.lower[d] + t * (range.upper[d] - range.lower[d]);
            }
        }
        points
            .iter()
            .map(|p| {
                DesignSpec::Wheels {
                    space: *space,
                    params: p.clone(),
                }
                .feet()
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    /// The robot description this config names.
    pub fn robot(&self) -> Result<RobotDescription, TrainError> {
        Ok(match &self.robot {
            Some(p) => RobotDescription::from_file(p)?,
            None => RobotDescription::go1(),
        })
    }

    /// Env steps per iteration.
    pub fn steps_per_iteration(&self) -> usize {
        self.budget.num_envs * self.ppo.num_steps_per_env
    }

    /// The config `skate-train bench` times: the same environment, network and PPO settings for
    /// `iterations` iterations, with nothing written or chosen at the end (no checkpoints, no
    /// `[averaging]`, no `[selection]`), so a shipped config that averages its last
    /// checkpoints still benchmarks. Errors if the result does not validate.
    pub fn for_benchmark(&self, iterations: usize) -> Result<TrainConfig, TrainError> {
        let mut cfg = self.clone();
        cfg.budget.iterations = iterations;
        cfg.checkpoint_every = 0;
        cfg.averaging = Averaging::default();
        cfg.selection.checkpoints = 0;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests;
