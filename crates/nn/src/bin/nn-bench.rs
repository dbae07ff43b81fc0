//! Train-step throughput of an actor/critic MLP pair (forward + backward + Adam per network),
//! minibatch 8192, the figure docs/benchmarks.md compares with PyTorch, burn and candle. Usage: `cargo run --release -p skate-nn --bin
//! nn-bench [seconds_per_case]`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_nn::{Adam, AdamConfig, Init, Mlp, Parallel, Workspace, clip_global_norm};
use std::time::Instant;

const OBS: usize = 48;
const ACT: usize = 12;
const BATCH: usize = 8192;

struct Net {
    mlp: Mlp,
    ws: Workspace,
    grads: Vec<f32>,
    adam: Adam,
    d_out: Vec<f32>,
}

impl Net {
    fn new(sizes: &[usize], rng: &mut ChaCha8Rng) -> Self {
        let mlp = Mlp::new(sizes, Init::TorchDefault, rng).expect("valid sizes");
        let n = mlp.num_params();
        let out = *sizes.last().unwrap();
        Net {
            mlp,
            ws: Workspace::new(),
            grads: vec![0.0; n],
            adam: Adam::new(n, AdamConfig::default()),
            d_out: vec![0.0; BATCH * out],
        }
    }

    fn train_step(&mut self, x: &[f32], par: Parallel) {
        let y = self.mlp.forward(x, BATCH, &mut self.ws, par);
        // MSE-to-zero gradient: cheap and keeps the values bounded.
        for (d, &y) in self.d_out.iter_mut().zip(y) {
            *d = 2.0 * y / BATCH as f32;
        }
        self.mlp
            .backward(&mut self.ws, &self.d_out, &mut self.grads, None, par);
        clip_global_norm(&mut [&mut self.grads], 1.0);
        self.adam.step(self.mlp.params_mut(), &self.grads, 1e-4);
    }
}

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x: Vec<f32> = (0..BATCH * OBS)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    println!(
        "train step = forward + backward + Adam for actor [{OBS}->h->{ACT}] and critic [{OBS}->h->1], minibatch {BATCH}"
    );
    for hidden in [vec![128, 128], vec![512, 256, 128]] {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            let par = Parallel::new(threads, 1024);
            let mut sizes_a = vec![OBS];
            sizes_a.extend(&hidden);
            let mut sizes_c = sizes_a.clone();
            sizes_a.push(ACT);
            sizes_c.push(1);
            let mut actor = Net::new(&sizes_a, &mut rng);
            let mut critic = Net::new(&sizes_c, &mut rng);
            pool.install(|| {
                actor.train_step(&x, par);
                critic.train_step(&x, par);
                let t0 = Instant::now();
                let mut steps = 0usize;
                while t0.elapsed().as_secs_f64() < secs {
                    actor.train_step(&x, par);
                    critic.train_step(&x, par);
                    steps += 1;
                }
                let dt = t0.elapsed().as_secs_f64();
                println!(
                    "hidden {:?} threads {threads}: {:>8.0} samples/s ({steps} steps in {dt:.2}s)",
                    hidden,
                    (steps * BATCH) as f64 / dt
                );
            });
        }
    }
}
