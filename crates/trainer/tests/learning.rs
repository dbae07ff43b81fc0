//! PPO really learns on the skating simulator (small budget, fixed seed).
//!
//! The task is the turning part of velocity tracking on the human-engineered design: yaw-rate
//! commands in [-1, 1] rad/s with zero linear velocity. From scratch, 120 iterations of 64
//! environments (184k env steps, about a minute on 2 cores) clearly improve it; full skating at
//! 1.5 m/s needs far more (see the trainer README).

use std::ops::ControlFlow;

use skate_trainer::{DesignSpec, IterationMetrics, Policy, TrainConfig, evaluate_random};

fn config(iterations: usize) -> TrainConfig {
    let mut cfg = TrainConfig::new(DesignSpec::Wheels {
        space: skate_sim::DesignSpace::OneD,
        params: vec![0.35],
    });
    cfg.seed = 1;
    cfg.env.commands.lin_vel_max = 0.0;
    cfg.env.commands.yaw_rate_max = 1.0;
    cfg.env.commands.standing_prob = 0.0;
    cfg.env.rewards.termination = -2.0;
    cfg.ppo.init_noise_std = 0.2;
    cfg.ppo.schedule = skate_ppo::Schedule::Fixed;
    cfg.ppo.learning_rate = 3e-4;
    cfg.budget.iterations = iterations;
    cfg.budget.num_envs = 64;
    cfg
}

fn tracking(m: &IterationMetrics) -> f64 {
    m.reward_terms["lin_vel_xy"] + m.reward_terms["ang_vel_z"]
}

#[test]
fn ppo_improves_tracking_against_the_untrained_policy() {
    let dir = tempfile::tempdir().unwrap();
    let mut curve: Vec<IterationMetrics> = Vec::new();
    let summary = skate_trainer::train(&config(120), &dir.path().join("run"), &mut |m| {
        curve.push(m.clone());
        ControlFlow::Continue(())
    })
    .unwrap();
    let mean = |s: &[IterationMetrics], f: &dyn Fn(&IterationMetrics) -> f64| {
        s.iter().map(f).sum::<f64>() / s.len() as f64
    };
    let (first, last) = (&curve[..10], &curve[curve.len() - 10..]);
    let (r0, r1) = (mean(first, &tracking), mean(last, &tracking));
    let (y0, y1) = (
        mean(first, &|m| m.yaw_rate_error),
        mean(last, &|m| m.yaw_rate_error),
    );
    let (l0, l1) = (
        mean(first, &|m| m.lin_vel_error),
        mean(last, &|m| m.lin_vel_error),
    );
    println!(
        "tracking reward {r0:.4} -> {r1:.4}, yaw error {y0:.3} -> {y1:.3}, lin error {l0:.3} -> {l1:.3}"
    );
    assert!(r1 > 1.1 * r0, "tracking reward did not rise: {r0} -> {r1}");
    assert!(y1 < 0.92 * y0, "yaw-rate error did not fall: {y0} -> {y1}");
    assert!(l1 < 0.75 * l0, "linear error did not fall: {l0} -> {l1}");

    // The deterministic policy against the untrained one on the same commands.
    let untrained = skate_trainer::train(&config(1), &dir.path().join("untrained"), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let before =
        evaluate_random(&Policy::load(&untrained.checkpoint).unwrap(), 16, 300, 7).unwrap();
    let after = evaluate_random(&Policy::load(&summary.checkpoint).unwrap(), 16, 300, 7).unwrap();
    println!(
        "deterministic: lin {:.3} -> {:.3}, yaw {:.3} -> {:.3}",
        before.lin_vel_error, after.lin_vel_error, before.yaw_rate_error, after.yaw_rate_error
    );
    assert!(
        after.lin_vel_error + after.yaw_rate_error
            < 0.95 * (before.lin_vel_error + before.yaw_rate_error)
    );
    assert_eq!(after.falls, 0);
}
