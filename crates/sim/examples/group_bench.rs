//! How the cost of a physics step per robot changes when K robots share one rapier world
//! ([`RobotGroup`]) instead of each having its own, on one thread, under a random policy
//! (correlated random joint targets around the default pose; a robot that tips over or sinks
//! is put back standing).
//!
//! `cargo run --release -p skate-sim --example group_bench -- [--steps 300] [--spacing 0]`

use std::time::Instant;

use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_sim::world::{NUM_JOINTS, Quat, SubstepStats, Vec3};
use skate_sim::*;

#[derive(Parser)]
struct Args {
    /// Policy steps to time per group size.
    #[arg(long, default_value_t = 300)]
    steps: usize,
    /// Distance (m) between the robots' starting points along y; 0 puts them all at the origin.
    #[arg(long, default_value_t = 0.0)]
    spacing: f32,
    /// Group sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32,64")]
    sizes: Vec<usize>,
}

fn main() -> Result<(), SimError> {
    let args = Args::parse();
    let desc = RobotDescription::go1();
    let cfg = SimConfig::default();
    let feet = Feet::Wheels(WheelAngles::x_config(0.7)?);
    let total_robots = 64;
    for &k in &args.sizes {
        let groups = total_robots / k.max(1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut gs = Vec::new();
        for _ in 0..groups {
            let mut g = RobotGroup::new(&cfg)?;
            for _ in 0..k {
                g.add(&desc, feet)?;
            }
            gs.push(g);
        }
        let place = |g: &mut RobotGroup, i: usize, rng: &mut ChaCha8Rng, spacing: f32| {
            let (w, robots) = g.parts_mut();
            let r = &mut robots[i];
            let q = *r.default_q();
            let rot = Quat::from_rotation_z(rng.random_range(-3.1..3.1));
            let h = r.standing_height(rot, &q) + 0.002;
            r.reset(
                w,
                Vec3::new(0.0, spacing * i as f32, h),
                rot,
                &q,
                Vec3::ZERO,
                Vec3::ZERO,
            );
        };
        for g in &mut gs {
            for i in 0..k {
                place(g, i, &mut rng, args.spacing);
            }
        }
        let mut acts = vec![[0.0f32; NUM_JOINTS]; total_robots];
        let mut stats = vec![SubstepStats::default(); k];
        let mut targets = vec![[0.0f32; NUM_JOINTS]; k];
        let mut resets = 0usize;
        let mut run = |gs: &mut Vec<RobotGroup>, rng: &mut ChaCha8Rng, steps: usize| {
            for _ in 0..steps {
                for (gi, g) in gs.iter_mut().enumerate() {
                    for (i, t) in targets.iter_mut().enumerate() {
                        let a = &mut acts[gi * k + i];
                        let q0 = g.robot(i).default_q();
                        for j in 0..NUM_JOINTS {
                            a[j] = 0.9 * a[j] + 0.3 * rng.random_range(-1.0..1.0f32);
                            t[j] = q0[j] + 0.25 * a[j];
                        }
                    }
                    g.step(&targets, &mut stats);
                    for i in 0..k {
                        let b = g.robot(i).base(g.physics());
                        let up = b.rotation * Vec3::Z;
                        if up.z < 0.5 || b.position.z < 0.15 {
                            place(g, i, rng, args.spacing);
                            resets += 1;
                        }
                    }
                }
            }
        };
        run(&mut gs, &mut rng, 20);
        let t = Instant::now();
        run(&mut gs, &mut rng, args.steps);
        let secs = t.elapsed().as_secs_f64();
        let per = secs * 1e6 / (args.steps * total_robots * cfg.physics.decimation) as f64;
        println!(
            "K = {k:3} robots per world ({groups} worlds): {per:6.1} us per robot physics step, \
             {:.0} robot policy steps/s on one thread, {resets} resets",
            (args.steps * total_robots) as f64 / secs
        );
    }
    Ok(())
}
