//! A toy VecEnv: 2D point masses that must track a commanded velocity.
//!
//! obs = [vel_x, vel_y, cmd_x, cmd_y], action = force (clipped to +-3), dynamics
//! v += dt * (force - 0.5 v); reward exp(-|v - cmd|^2 / 0.25). Episodes time out after
//! `horizon` steps; |v| > 2.5 is a failure (reward 0, reset). Fully deterministic from its seed
//! and `Clone`, so tests can snapshot it for resume checks.
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_ppo::{Mirror, SignedPermutation, StepOut, VecEnv};

#[derive(Clone)]
pub struct PointEnv {
    n: usize,
    pub vel: Vec<[f32; 2]>,
    pub cmd: Vec<[f32; 2]>,
    t: Vec<u32>,
    horizon: u32,
    obs: Vec<f32>,
    rng: ChaCha8Rng,
    /// |v - cmd| of the last step per env (read by the on_step callback).
    pub last_err: Vec<f32>,
    /// Range of the commanded y velocity (default [-1, 1)).
    pub cmd_y: (f32, f32),
    /// Report the y-mirror symmetry to the learner ([`VecEnv::mirror`]).
    pub with_mirror: bool,
}

/// The point env's reflection y -> -y: obs [vx, vy, cx, cy], action [fx, fy].
pub fn y_mirror() -> Mirror {
    Mirror {
        obs: SignedPermutation::new(vec![0, 1, 2, 3], vec![1.0, -1.0, 1.0, -1.0]).unwrap(),
        act: SignedPermutation::new(vec![0, 1], vec![1.0, -1.0]).unwrap(),
    }
}

pub const DT: f32 = 0.1;

impl PointEnv {
    pub fn new(n: usize, horizon: u32, seed: u64) -> Self {
        Self::with_cmd_y(n, horizon, seed, (-1.0, 1.0))
    }

    /// As [`Self::new`], with commanded y velocities drawn from `cmd_y`.
    pub fn with_cmd_y(n: usize, horizon: u32, seed: u64, cmd_y: (f32, f32)) -> Self {
        let mut e = PointEnv {
            cmd_y,
            with_mirror: false,
            n,
            vel: vec![[0.0; 2]; n],
            cmd: vec![[0.0; 2]; n],
            t: vec![0; n],
            horizon,
            obs: vec![0.0; n * 4],
            rng: ChaCha8Rng::seed_from_u64(seed),
            last_err: vec![0.0; n],
        };
        for i in 0..n {
            e.reset(i);
            // Stagger episode phases so timeouts do not all land on the same step.
            e.t[i] = e.rng.random_range(0..horizon);
        }
        e.write_obs();
        e
    }

    fn reset(&mut self, i: usize) {
        self.vel[i] = [0.0, 0.0];
        self.cmd[i] = [
            self.rng.random_range(-1.0..1.0),
            self.rng.random_range(self.cmd_y.0..self.cmd_y.1),
        ];
        self.t[i] = 0;
    }

    fn write_obs(&mut self) {
        for i in 0..self.n {
            self.obs[i * 4..i * 4 + 4].copy_from_slice(&[
                self.vel[i][0],
                self.vel[i][1],
                self.cmd[i][0],
                self.cmd[i][1],
            ]);
        }
    }

    pub fn observations_vec(&self) -> Vec<f32> {
        self.obs.clone()
    }

    pub fn error(&self, i: usize) -> f32 {
        let dx = self.vel[i][0] - self.cmd[i][0];
        let dy = self.vel[i][1] - self.cmd[i][1];
        (dx * dx + dy * dy).sqrt()
    }
}

impl VecEnv for PointEnv {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn obs_dim(&self) -> usize {
        4
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, actions: &[f32], out: &mut StepOut) {
        for i in 0..self.n {
            for k in 0..2 {
                let f = actions[i * 2 + k].clamp(-3.0, 3.0);
                self.vel[i][k] += DT * (f - 0.5 * self.vel[i][k]);
            }
            self.t[i] += 1;
            let err = self.error(i);
            self.last_err[i] = err;
            let speed = (self.vel[i][0].powi(2) + self.vel[i][1].powi(2)).sqrt();
            if speed > 2.5 {
                out.rewards[i] = 0.0;
                out.dones[i] = true;
                out.timeouts[i] = false;
                self.reset(i);
            } else {
                out.rewards[i] = (-err * err / 0.25).exp();
                if self.t[i] >= self.horizon {
                    out.dones[i] = true;
                    out.timeouts[i] = true;
                    self.reset(i);
                }
            }
        }
        self.write_obs();
    }
    fn mirror(&self) -> Option<Mirror> {
        self.with_mirror.then(y_mirror)
    }
}

/// Mean tracking error of the deterministic policy over `steps` steps of a fresh env.
pub fn eval_tracking_error(ppo: &skate_ppo::Ppo, steps: usize, seed: u64) -> f64 {
    eval_tracking_error_y(ppo, steps, seed, (-1.0, 1.0))
}

/// [`eval_tracking_error`] with commanded y velocities drawn from `cmd_y`.
pub fn eval_tracking_error_y(
    ppo: &skate_ppo::Ppo,
    steps: usize,
    seed: u64,
    cmd_y: (f32, f32),
) -> f64 {
    let mut env = PointEnv::with_cmd_y(64, 1_000_000, seed, cmd_y);
    let mut out = StepOut::new(64);
    let mut sum = 0.0f64;
    let mut count = 0usize;
    for s in 0..steps {
        let a = ppo
            .act_deterministic(env.observations())
            .expect("obs shape");
        out.reset(64);
        env.step(&a, &mut out);
        // Skip the transient from rest.
        if s >= steps / 2 {
            sum += env.last_err.iter().map(|&e| e as f64).sum::<f64>();
            count += 64;
        }
    }
    sum / count as f64
}

/// A small learner for [`PointEnv`] tests: narrow networks, 8 steps per env and iteration,
/// every other setting rsl_rl's default.
pub fn small_cfg() -> skate_ppo::PpoConfig {
    skate_ppo::PpoConfig {
        actor_hidden_dims: vec![32, 16],
        critic_hidden_dims: vec![24],
        num_steps_per_env: 8,
        ..skate_ppo::PpoConfig::default()
    }
}
