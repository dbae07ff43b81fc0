//! PPO learns the toy velocity-tracking task within a few seconds.

mod common;
use common::{PointEnv, eval_tracking_error};
use skate_ppo::{Ppo, PpoConfig};

#[test]
fn ppo_learns_to_track_velocity() {
    let cfg = PpoConfig {
        actor_hidden_dims: vec![64, 64],
        critic_hidden_dims: vec![64, 64],
        ..PpoConfig::default()
    };
    let n = 64;
    let mut env = PointEnv::new(n, 100, 7);
    let mut ppo = Ppo::new(cfg, 4, 2, n, 42).unwrap();
    let err_before = eval_tracking_error(&ppo, 60, 99);
    let t0 = std::time::Instant::now();
    let mut rewards = Vec::new();
    let mut train_err = Vec::new();
    for _ in 0..120 {
        let mut err_sum = 0.0f64;
        let c = ppo
            .collect(&mut env, |env, _out| {
                err_sum += env.last_err.iter().map(|&e| e as f64).sum::<f64>();
            })
            .unwrap();
        train_err.push(err_sum / c.steps as f64);
        let u = ppo.update().unwrap();
        assert!(u.value_loss.is_finite() && u.kl.is_finite());
        rewards.push(c.mean_reward);
    }
    let err_after = eval_tracking_error(&ppo, 60, 99);
    let first: f64 = rewards[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = rewards[rewards.len() - 5..].iter().sum::<f64>() / 5.0;
    let terr_first: f64 = train_err[..5].iter().sum::<f64>() / 5.0;
    let terr_last: f64 = train_err[train_err.len() - 5..].iter().sum::<f64>() / 5.0;
    eprintln!(
        "reward {first:.3} -> {last:.3}; train err {terr_first:.3} -> {terr_last:.3}; eval err {err_before:.3} -> {err_after:.3}; std {:?}; {:.1}s",
        ppo.action_std(),
        t0.elapsed().as_secs_f64()
    );
    assert!(
        last > first + 0.25,
        "mean reward did not rise enough: {first} -> {last}"
    );
    assert!(
        err_after < 0.5 * err_before,
        "deterministic tracking error did not halve: {err_before} -> {err_after}"
    );
    assert!(
        terr_last < 0.7 * terr_first,
        "training tracking error did not fall: {terr_first} -> {terr_last}"
    );
}
