//! The training config: which design, which task, which learner, how long, which seed. One TOML
//! file; every section optional except the design.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use skate_ppo::PpoConfig;
use skate_sim::{DesignSpace, EnvConfig, Feet, RobotDescription, WheelAngles};

use crate::error::TrainError;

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
                if let Some(a) = angles
                    .0
                    .iter()
                    .find(|a| a.abs() as f64 > skate_sim::design::MAX_YAW + 1e-9)
                {
                    return Err(TrainError::Config(format!(
                        "wheel angle {a} rad leaves [-pi/2, pi/2]"
                    )));
                }
                Ok(Feet::Wheels(angles))
            }
        }
    }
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

/// Everything one training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub design: DesignSpec,
    #[serde(default)]
    pub env: EnvConfig,
    #[serde(default = "default_ppo")]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub budget: Budget,
    #[serde(default)]
    pub objective: ObjectiveConfig,
    #[serde(default)]
    pub curriculum: Curriculum,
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
}

fn default_checkpoint_every() -> usize {
    100
}

/// The learner defaults of this project: rsl_rl's PPO with the flat-terrain network
/// ([128, 128, 128], legged_gym's flat setups), a lower initial action noise and a fixed
/// learning rate (see the crate README for the measurements behind both).
pub fn default_ppo() -> PpoConfig {
    PpoConfig {
        actor_hidden_dims: vec![128, 128, 128],
        critic_hidden_dims: vec![128, 128, 128],
        init_noise_std: 0.2,
        schedule: skate_ppo::Schedule::Fixed,
        learning_rate: 3e-4,
        threads: 2,
        ..PpoConfig::default()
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
            seed: 0,
            threads: 0,
            checkpoint_every: default_checkpoint_every(),
            robot: None,
        }
    }

    /// Parses and validates a TOML config (unknown fields, NaN and out-of-range values are
    /// errors that name the field).
    pub fn from_toml_str(text: &str) -> Result<Self, TrainError> {
        let cfg: TrainConfig =
            toml::from_str(text).map_err(|e| TrainError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| TrainError::Io(format!("reading {}: {e}", path.display())))?;
        Self::from_toml_str(&text).map_err(|e| match e {
            TrainError::Config(m) => TrainError::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    pub fn to_toml_string(&self) -> Result<String, TrainError> {
        toml::to_string(self)
            .map_err(|e| TrainError::Config(format!("cannot write config as TOML: {e}")))
    }

    pub fn validate(&self) -> Result<(), TrainError> {
        self.design.feet()?;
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
        if self.objective.window_steps == 0 || self.objective.blocks == 0 {
            return Err(TrainError::Config(
                "objective.window_steps and objective.blocks must be at least 1".into(),
            ));
        }
        Ok(())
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
}
