//! The hand-written PPO loss gradient (surrogate + value + entropy, through both MLPs and the
//! log-std) against central finite differences, with some ratios and values in their clipped
//! regions so every branch is exercised.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use skate_nn::{Init, Mlp, Parallel};
use skate_ppo::PpoConfig;
use skate_ppo::loss::{Grads, LossWorkspace, Minibatch, gaussian_log_prob, loss_and_grads};

#[test]
fn ppo_loss_gradient_matches_finite_differences() {
    let (od, ad, n) = (5, 3, 40);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let actor = Mlp::new(&[od, 8, 6, ad], Init::TorchDefault, &mut rng).unwrap();
    let critic = Mlp::new(&[od, 7, 1], Init::TorchDefault, &mut rng).unwrap();
    let log_std = vec![-0.3f32, 0.1, 0.4];
    let cfg = PpoConfig {
        entropy_coef: 0.05,
        value_loss_coef: 0.7,
        clip_param: 0.2,
        ..PpoConfig::default()
    };

    // A rollout policy that differs from the current one, so ratios spread past the clip.
    let obs: Vec<f32> = (0..n * od)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    let mu = actor.predict(&obs, n);
    let v = critic.predict(&obs, n);
    let old_std: Vec<f32> = log_std.iter().map(|l: &f32| (l + 0.15).exp()).collect();
    let old_mu: Vec<f32> = mu.iter().map(|m| m + rng.random_range(-0.4..0.4)).collect();
    let actions: Vec<f32> = (0..n * ad)
        .map(|k| old_mu[k] + old_std[k % ad] * rng.sample::<f32, _>(StandardNormal))
        .collect();
    let old_log_std: Vec<f32> = old_std.iter().map(|s| s.ln()).collect();
    let mut old_logp = vec![0.0; n];
    gaussian_log_prob(&actions, &old_mu, &old_log_std, &mut old_logp);
    let mb = Minibatch {
        n,
        kl_rows: 0,
        obs,
        actions,
        old_logp,
        old_mu,
        old_std,
        old_values: v.iter().map(|x| x + rng.random_range(-0.5..0.5)).collect(),
        returns: v.iter().map(|x| x + rng.random_range(-1.0..1.0)).collect(),
        advantages: (0..n).map(|_| rng.random_range(-2.0..2.0)).collect(),
    };

    let mut ws = LossWorkspace::default();
    let mut g = Grads::new(&actor, &critic, ad);
    let parts = loss_and_grads(
        &cfg,
        &actor,
        &critic,
        &log_std,
        &mb,
        &mut ws,
        Some(&mut g),
        Parallel::SEQUENTIAL,
    );
    assert!(
        parts.clip_fraction > 0.1 && parts.clip_fraction < 0.9,
        "clip fraction {}",
        parts.clip_fraction
    );
    let total = |a: &Mlp, c: &Mlp, ls: &[f32]| {
        let mut ws = LossWorkspace::default();
        loss_and_grads(&cfg, a, c, ls, &mb, &mut ws, None, Parallel::SEQUENTIAL).total
    };
    assert!((total(&actor, &critic, &log_std) - parts.total).abs() < 1e-12);

    let eps = 1e-3f32;
    let scale = g
        .actor
        .iter()
        .chain(&g.critic)
        .chain(&g.log_std)
        .fold(0.0f32, |m, x| m.max(x.abs())) as f64;
    let tol = |an: f64| 2e-3 * scale + 2e-2 * an.abs();
    let mut bad = Vec::new();
    let mut checked = 0;

    for p in (0..actor.num_params()).step_by(3) {
        let mut a = actor.clone();
        a.params_mut()[p] += eps;
        let lp = total(&a, &critic, &log_std);
        a.params_mut()[p] -= 2.0 * eps;
        let lm = total(&a, &critic, &log_std);
        let fd = (lp - lm) / (2.0 * eps as f64);
        checked += 1;
        if (fd - g.actor[p] as f64).abs() > tol(g.actor[p] as f64) {
            bad.push(("actor", p, fd, g.actor[p]));
        }
    }
    for p in 0..critic.num_params() {
        let mut c = critic.clone();
        c.params_mut()[p] += eps;
        let lp = total(&actor, &c, &log_std);
        c.params_mut()[p] -= 2.0 * eps;
        let lm = total(&actor, &c, &log_std);
        let fd = (lp - lm) / (2.0 * eps as f64);
        checked += 1;
        if (fd - g.critic[p] as f64).abs() > tol(g.critic[p] as f64) {
            bad.push(("critic", p, fd, g.critic[p]));
        }
    }
    for j in 0..ad {
        let mut ls = log_std.clone();
        ls[j] += eps;
        let lp = total(&actor, &critic, &ls);
        ls[j] -= 2.0 * eps;
        let lm = total(&actor, &critic, &ls);
        let fd = (lp - lm) / (2.0 * eps as f64);
        checked += 1;
        if (fd - g.log_std[j] as f64).abs() > tol(g.log_std[j] as f64) {
            bad.push(("log_std", j, fd, g.log_std[j]));
        }
    }
    // A parameter whose finite difference straddles a clip boundary may disagree; allow at
    // most one such kink hit out of all checked.
    assert!(
        bad.len() <= 1,
        "{} of {checked} gradients disagree (group, index, fd, analytic): {bad:?}",
        bad.len()
    );
    assert!(scale > 1e-3, "gradient unexpectedly tiny");
}
