//! The PPO minibatch loss and its exact gradient, as rsl_rl's `PPO.update` computes it:
//!
//! ```text
//! loss = surrogate + value_loss_coef * value_loss - entropy_coef * entropy
//! surrogate  = mean_i max(-A_i r_i, -A_i clip(r_i, 1-c, 1+c)),  r_i = exp(logp_i - logp_old_i)
//! value_loss = mean_i max((V_i - R_i)^2, (V_old_i + clip(V_i - V_old_i, -c, c) - R_i)^2)
//! entropy    = sum_j (0.5 + 0.5 ln 2pi + log_std_j)     (state-independent Gaussian)
//! ```
//!
//! Written out by hand (no autograd): the gradient w.r.t. the action mean and the value goes
//! back through the two MLPs, the one w.r.t. log-std is summed here. A pure function of the
//! parameters and the minibatch, so the tests can check it against finite differences.

use crate::config::{AdvantageNormalization, PpoConfig};
use skate_nn::{Mlp, Parallel, Workspace};

const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// One minibatch, gathered into contiguous rows.
#[derive(Clone, Debug, Default)]
pub struct Minibatch {
    pub n: usize,
    /// The first `kl_rows` rows are the collected samples the KL is measured on (the rest are
    /// their mirror images under symmetry augmentation). 0 means all `n`.
    pub kl_rows: usize,
    /// `[n, obs_dim]`, already normalised.
    pub obs: Vec<f32>,
    /// `[n, act_dim]` sampled actions.
    pub actions: Vec<f32>,
    /// `[n]` log-probability under the rollout policy.
    pub old_logp: Vec<f32>,
    /// `[n, act_dim]` rollout policy mean.
    pub old_mu: Vec<f32>,
    /// `[act_dim]` rollout policy std (state-independent).
    pub old_std: Vec<f32>,
    /// `[n]` value estimates at collection time.
    pub old_values: Vec<f32>,
    /// `[n]` GAE returns.
    pub returns: Vec<f32>,
    /// `[n]` GAE advantages (normalised here if the config says per minibatch).
    pub advantages: Vec<f32>,
}

/// Loss terms of one minibatch (before the gradient step).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossParts {
    pub total: f64,
    pub surrogate: f64,
    pub value: f64,
    pub entropy: f64,
    /// Mean KL(old || new) over the first `kl_rows` rows of the minibatch, rsl_rl's formula
    /// (with its +1e-5 in the log).
    pub kl: f64,
    /// Fraction of samples whose ratio was outside [1-c, 1+c].
    pub clip_fraction: f64,
}

/// Gradients of the loss, one vector per parameter group.
#[derive(Clone, Debug, Default)]
pub struct Grads {
    pub actor: Vec<f32>,
    pub critic: Vec<f32>,
    pub log_std: Vec<f32>,
}

impl Grads {
    pub fn new(actor: &Mlp, critic: &Mlp, act_dim: usize) -> Self {
        Grads {
            actor: vec![0.0; actor.num_params()],
            critic: vec![0.0; critic.num_params()],
            log_std: vec![0.0; act_dim],
        }
    }
}

/// Reusable buffers for [`loss_and_grads`].
#[derive(Clone, Debug, Default)]
pub struct LossWorkspace {
    pub actor: Workspace,
    pub critic: Workspace,
    d_mu: Vec<f32>,
    d_v: Vec<f32>,
    adv: Vec<f32>,
}

/// Loss of minibatch `mb` and (if `grads` is given) its gradient w.r.t. actor, critic and
/// log-std. Grads are overwritten.
#[allow(clippy::too_many_arguments)]
pub fn loss_and_grads(
    cfg: &PpoConfig,
    actor: &Mlp,
    critic: &Mlp,
    log_std: &[f32],
    mb: &Minibatch,
    ws: &mut LossWorkspace,
    grads: Option<&mut Grads>,
    par: Parallel,
) -> LossParts {
    let n = mb.n;
    let kl_rows = if mb.kl_rows == 0 {
        n
    } else {
        mb.kl_rows.min(n)
    };
    let a_dim = log_std.len();
    // Actor and critic are independent until the gradient clip, so with several threads they
    // run side by side (see `side_by_side`).
    let (wa, wc) = (&mut ws.actor, &mut ws.critic);
    let (mu, v) = side_by_side(
        par,
        move |p| actor.forward(&mb.obs, n, wa, p),
        move |p| critic.forward(&mb.obs, n, wc, p),
    );

    // Advantages for this minibatch.
    ws.adv.clear();
    ws.adv.extend_from_slice(&mb.advantages);
    if cfg.advantage_normalization == AdvantageNormalization::PerMinibatch && n > 1 {
        let mean = ws.adv.iter().map(|&a| a as f64).sum::<f64>() / n as f64;
        let var = ws
            .adv
            .iter()
            .map(|&a| (a as f64 - mean).powi(2))
            .sum::<f64>()
            / (n - 1) as f64;
        let inv = 1.0 / (var.sqrt() + 1e-8);
        ws.adv
            .iter_mut()
            .for_each(|a| *a = ((*a as f64 - mean) * inv) as f32);
    }

    let std: Vec<f32> = log_std.iter().map(|l| l.exp()).collect();
    let inv_std64: Vec<f64> = log_std.iter().map(|&l| (-l as f64).exp()).collect();
    let inv_var: Vec<f32> = std.iter().map(|s| 1.0 / (s * s)).collect();
    let sum_log_std: f64 = log_std.iter().map(|&l| l as f64).sum();
    let c = cfg.clip_param;
    let inv_n = 1.0 / n as f32;

    ws.d_mu.resize(n * a_dim, 0.0);
    ws.d_v.resize(n, 0.0);
    let mut d_log_std = vec![0.0f64; a_dim];
    let (mut surr_sum, mut value_sum, mut kl_sum, mut clipped) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let kl_const: f64 = (0..a_dim)
        .map(|j| ((std[j] / mb.old_std[j]) as f64 + 1e-5).ln() - 0.5)
        .sum();

    for i in 0..n {
        let row = i * a_dim..(i + 1) * a_dim;
        let (mu_i, a_i, old_mu_i) = (
            &mu[row.clone()],
            &mb.actions[row.clone()],
            &mb.old_mu[row.clone()],
        );
        // log N(a; mu, std), summed over action dims.
        let mut quad = 0.0f64;
        let mut kl_i = kl_const;
        for j in 0..a_dim {
            let z = (a_i[j] - mu_i[j]) as f64 * inv_std64[j];
            quad += z * z;
            let dm = (old_mu_i[j] - mu_i[j]) as f64;
            kl_i += ((mb.old_std[j] as f64).powi(2) + dm * dm) * 0.5 * inv_var[j] as f64;
        }
        if i < kl_rows {
            kl_sum += kl_i;
        }
        let logp = -0.5 * quad - sum_log_std - a_dim as f64 * HALF_LN_2PI;
        let ratio = (logp - mb.old_logp[i] as f64).exp();
        let adv = ws.adv[i] as f64;
        let unclipped = -adv * ratio;
        let ratio_c = ratio.clamp(1.0 - c as f64, 1.0 + c as f64);
        let clipped_term = -adv * ratio_c;
        if ratio != ratio_c {
            clipped += 1;
        }
        surr_sum += unclipped.max(clipped_term);
        // d(surrogate_i)/d(logp_i): the unclipped branch is active when it is the max (inside
        // the clip range both branches coincide and have this gradient too).
        let d_logp = if unclipped >= clipped_term {
            (unclipped as f32) * inv_n
        } else {
            0.0
        };
        for j in 0..a_dim {
            let diff = a_i[j] - mu_i[j];
            // dlogp/dmu = (a - mu)/std^2, dlogp/dlog_std = ((a - mu)/std)^2 - 1
            ws.d_mu[i * a_dim + j] = d_logp * diff * inv_var[j];
            d_log_std[j] += (d_logp * (diff * diff * inv_var[j] - 1.0)) as f64;
        }

        // Value loss.
        let (vi, vo, ret) = (v[i] as f64, mb.old_values[i] as f64, mb.returns[i] as f64);
        let dv = if cfg.use_clipped_value_loss {
            let delta = vi - vo;
            let vc = vo + delta.clamp(-c as f64, c as f64);
            let (l1, l2) = ((vi - ret).powi(2), (vc - ret).powi(2));
            value_sum += l1.max(l2);
            if l1 >= l2 {
                2.0 * (vi - ret)
            } else if delta.abs() < c as f64 {
                2.0 * (vc - ret)
            } else {
                0.0
            }
        } else {
            value_sum += (vi - ret).powi(2);
            2.0 * (vi - ret)
        };
        ws.d_v[i] = (dv * cfg.value_loss_coef as f64) as f32 * inv_n;
    }

    let entropy = a_dim as f64 * (0.5 + HALF_LN_2PI) + sum_log_std;
    let surrogate = surr_sum / n as f64;
    let value = value_sum / n as f64;
    let parts = LossParts {
        total: surrogate + cfg.value_loss_coef as f64 * value - cfg.entropy_coef as f64 * entropy,
        surrogate,
        value,
        entropy,
        kl: kl_sum / kl_rows as f64,
        clip_fraction: clipped as f64 / n as f64,
    };

    if let Some(g) = grads {
        for j in 0..a_dim {
            g.log_std[j] = (d_log_std[j] - cfg.entropy_coef as f64) as f32;
        }
        let (wa, wc) = (&mut ws.actor, &mut ws.critic);
        let (d_mu, d_v) = (&ws.d_mu, &ws.d_v);
        let (ga, gc) = (&mut g.actor, &mut g.critic);
        side_by_side(
            par,
            move |p| actor.backward(wa, d_mu, ga, None, p),
            move |p| critic.backward(wc, d_v, gc, None, p),
        );
    }
    parts
}

/// Runs two network passes: with one thread in turn, each with `par`; with more, side by side
/// (`rayon::join`), each on half of the threads (one each with two). A minibatch of a few
/// thousand rows through a 128-wide layer is too small for one GEMM to keep two threads busy
/// (`skate-train bench`'s update rate went from 1.3x to about 1.8x of one thread).
fn side_by_side<RA: Send, RB: Send>(
    par: Parallel,
    a: impl FnOnce(Parallel) -> RA + Send,
    b: impl FnOnce(Parallel) -> RB + Send,
) -> (RA, RB) {
    if par.threads <= 1 {
        return (a(par), b(par));
    }
    let half = if par.threads >= 4 {
        Parallel::new(par.threads / 2, par.min_rows)
    } else {
        Parallel::SEQUENTIAL
    };
    rayon::join(move || a(half), move || b(half))
}

/// Sum over action dims of log N(a; mu, exp(log_std)) for each row.
pub fn gaussian_log_prob(actions: &[f32], mu: &[f32], log_std: &[f32], out: &mut [f32]) {
    let a_dim = log_std.len();
    let inv_std: Vec<f64> = log_std.iter().map(|&l| (-l as f64).exp()).collect();
    let norm: f64 = log_std.iter().map(|&l| l as f64).sum::<f64>() + a_dim as f64 * HALF_LN_2PI;
    for (i, o) in out.iter_mut().enumerate() {
        let mut quad = 0.0f64;
        for j in 0..a_dim {
            let z = (actions[i * a_dim + j] - mu[i * a_dim + j]) as f64 * inv_std[j];
            quad += z * z;
        }
        *o = (-0.5 * quad - norm) as f32;
    }
}
