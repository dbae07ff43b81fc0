//! Simulator benchmark: policy steps per second for a vectorized environment on all cores, and
//! microseconds per physics step for one robot.
//!
//! `cargo run --release -p skate-sim --bin sim-bench -- [--envs 256] [--steps 200] [--json]`

use std::time::Instant;

use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_sim::*;

#[derive(Parser)]
#[command(about = "Benchmark the skating simulator")]
struct Args {
    /// Environments stepped in parallel.
    #[arg(long, default_value_t = 256)]
    envs: usize,
    /// Policy steps per environment to time.
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Wheel yaw of the X configuration (rad).
    #[arg(long, default_value_t = 0.3)]
    psi: f32,
    /// rapier solver iterations (overrides the config default).
    #[arg(long)]
    solver_iterations: Option<usize>,
    /// rapier PGS iterations (overrides the config default).
    #[arg(long)]
    pgs_iterations: Option<usize>,
    /// Turn the hard joint-limit constraints off.
    #[arg(long)]
    no_joint_limits: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn main() -> Result<(), SimError> {
    let args = Args::parse();
    let desc = RobotDescription::go1();
    let mut cfg = EnvConfig::default();
    if let Some(n) = args.solver_iterations {
        cfg.sim.physics.solver_iterations = n;
    }
    if let Some(n) = args.pgs_iterations {
        cfg.sim.physics.pgs_iterations = n;
    }
    if args.no_joint_limits {
        cfg.sim.physics.joint_limits = false;
    }
    let feet = Feet::Wheels(WheelAngles::x_config(args.psi)?);
    let decimation = cfg.sim.physics.decimation;

    // One robot, one thread: physics steps under a random policy.
    let mut one = SkateEnv::new(&desc, &cfg, feet, 0, 0)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut action = [0.0f32; ACT_DIM];
    let n1 = 1000;
    let t = Instant::now();
    for _ in 0..n1 {
        for a in action.iter_mut() {
            *a = rng.random_range(-0.5..0.5);
        }
        one.step(&action);
    }
    let us_per_physics_step = t.elapsed().as_secs_f64() * 1e6 / (n1 * decimation) as f64;

    // Many robots on all cores.
    let mut v = VecSkateEnv::new(&desc, &cfg, feet, args.envs, 0)?;
    let actions: Vec<f32> = (0..args.envs * ACT_DIM)
        .map(|_| rng.random_range(-0.5..0.5))
        .collect();
    for _ in 0..10 {
        v.step(&actions)?;
    }
    let t = Instant::now();
    for _ in 0..args.steps {
        v.step(&actions)?;
    }
    let secs = t.elapsed().as_secs_f64();
    let policy_steps_per_s = (args.envs * args.steps) as f64 / secs;
    let threads = rayon::current_num_threads();
    if args.json {
        println!(
            "{{\"envs\":{},\"threads\":{},\"decimation\":{},\"solver_iterations\":{},\"pgs_iterations\":{},\"policy_steps_per_s\":{:.1},\"us_per_physics_step_one_robot\":{:.2}}}",
            args.envs,
            threads,
            decimation,
            cfg.sim.physics.solver_iterations,
            cfg.sim.physics.pgs_iterations,
            policy_steps_per_s,
            us_per_physics_step
        );
    } else {
        println!(
            "one robot, one thread: {us_per_physics_step:.1} us per physics step ({:.0} policy steps/s)",
            1e6 / (us_per_physics_step * decimation as f64)
        );
        println!(
            "{} envs on {threads} threads: {policy_steps_per_s:.0} policy steps/s (decimation {decimation}, solver {} x pgs {})",
            args.envs, cfg.sim.physics.solver_iterations, cfg.sim.physics.pgs_iterations
        );
    }
    Ok(())
}
