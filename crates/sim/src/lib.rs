//! The skating simulator: a Go1-class quadruped on passive wheels in rapier3d.
//!
//! Data flows one way: a [`robot::RobotDescription`] (data file) and a [`design::Feet`] (the
//! wheel yaw angles, or plain feet) and a [`config::SimConfig`] build a [`world::RobotWorld`];
//! the [`env`] module wraps it with commands, observations, rewards and terminations, and
//! [`vec_env::VecSkateEnv`] steps many of them in parallel.

pub mod config;
pub mod design;
pub mod env;
pub mod error;
pub mod mirror;
pub mod mjcf;
pub mod rewards;
pub mod robot;
pub mod vec_env;
pub mod world;

pub use config::SimConfig;
pub use design::{Bounds, DesignDomain, DesignSpace, Feet, WheelAngles};
pub use env::{ACT_DIM, EnvConfig, Failure, OBS_DIM, PushConfig, SkateEnv, StepInfo};
pub use error::SimError;
pub use rewards::CommandFrame;
pub use robot::RobotDescription;
pub use vec_env::VecSkateEnv;
pub use world::{Robot, RobotGroup, RobotWorld};
