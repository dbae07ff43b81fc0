//! PPO throughput for the default network ([512,256,128] actor and critic), 256 envs x 24
//! steps, obs 48 / act 12 (the skating task's sizes), on a trivial env so only the learner is
//! timed. Usage: `cargo run --release -p skate-ppo --bin ppo-bench [iterations]`.
//!
//! Prints, per thread count: the update (5 epochs x 4 minibatches of 1536) in rollout samples/s
//! (6144 / update time) and in gradient samples/s (x epochs), and the policy-inference cost of
//! collection (actor + critic forward for 256 envs per step, noise, bookkeeping).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_ppo::{Ppo, PpoConfig, StepOut, VecEnv};

const OBS: usize = 48;
const ACT: usize = 12;
const ENVS: usize = 256;

/// Random observations and rewards; negligible cost.
struct NoiseEnv {
    obs: Vec<f32>,
    rng: ChaCha8Rng,
    t: u32,
}

impl VecEnv for NoiseEnv {
    fn num_envs(&self) -> usize {
        ENVS
    }
    fn obs_dim(&self) -> usize {
        OBS
    }
    fn act_dim(&self) -> usize {
        ACT
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, actions: &[f32], out: &mut StepOut) {
        self.t += 1;
        for (i, o) in self.obs.iter_mut().enumerate() {
            *o = 0.9 * *o + 0.1 * actions[i % (ENVS * ACT)] + self.rng.random_range(-0.1..0.1);
        }
        for e in 0..ENVS {
            out.rewards[e] = -self.obs[e * OBS].abs();
            out.dones[e] = (self.t as usize + e) % 1000 == 0;
            out.timeouts[e] = out.dones[e];
        }
    }
}

fn main() {
    let iters: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let cfg0 = PpoConfig::default();
    let batch = ENVS * cfg0.num_steps_per_env;
    println!(
        "PPO default network actor/critic {:?}, {ENVS} envs x {} steps = {batch} samples, {} epochs x {} minibatches, obs {OBS} act {ACT}",
        cfg0.actor_hidden_dims,
        cfg0.num_steps_per_env,
        cfg0.num_learning_epochs,
        cfg0.num_mini_batches
    );
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let cfg = PpoConfig { threads, ..PpoConfig::default() };
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let obs = (0..ENVS * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
            let mut env = NoiseEnv { obs, rng, t: 0 };
            let mut ppo = Ppo::new(cfg, OBS, ACT, ENVS, 0).expect("valid config");
            // Warm-up iteration (allocations, page faults).
            ppo.collect(&mut env, |_, _| {}).expect("collect");
            ppo.update().expect("update");
            let (mut tc, mut tu) = (0.0, 0.0);
            for _ in 0..iters {
                tc += ppo.collect(&mut env, |_, _| {}).expect("collect").seconds;
                tu += ppo.update().expect("update").seconds;
            }
            let (tc, tu) = (tc / iters as f64, tu / iters as f64);
            println!(
                "threads {threads}: update {:.3}s = {:>7.0} rollout samples/s ({:>7.0} gradient samples/s); collection inference {:.3}s = {:>7.0} env steps/s; learner-only iteration {:>7.0} env steps/s",
                tu,
                batch as f64 / tu,
                (batch * ppo.config().num_learning_epochs) as f64 / tu,
                tc,
                batch as f64 / tc,
                batch as f64 / (tc + tu)
            );
        });
    }
}
