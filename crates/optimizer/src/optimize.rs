//! Acquisition maximization over the unit cube: Sobol raw samples, the best of them (plus any
//! caller-supplied starts such as the incumbent) refined by projected L-BFGS.
//!
//! Multi-start from a space-filling set is what BoTorch's `optimize_acqf` does; acquisition
//! surfaces are multimodal, and a gradient method from the best raw samples finds the top mode
//! at a fraction of the cost of a dense grid.

use serde::{Deserialize, Serialize};

use crate::acquisition::Acquisition;
use crate::gp::Posterior;
use crate::lbfgs::{LbfgsOptions, minimize_box};
use crate::sobol::Sobol;

/// Budget of the acquisition optimizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcqOptConfig {
    /// Sobol points at which the acquisition is evaluated (one batched GEMM).
    pub raw_samples: usize,
    /// How many of the best raw samples are refined by L-BFGS.
    pub num_restarts: usize,
    pub max_iters: usize,
}

impl Default for AcqOptConfig {
    fn default() -> Self {
        Self {
            raw_samples: 1024,
            num_restarts: 10,
            max_iters: 100,
        }
    }
}

/// A point of the unit cube with its acquisition value.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub u: Vec<f64>,
    pub value: f64,
}

/// Result of one maximization: refined candidates (best first) and the raw samples (best
/// first), the latter a fallback pool for callers that must reject some candidates.
#[derive(Debug, Clone)]
pub struct Maximized {
    pub refined: Vec<Candidate>,
    pub raw: Vec<Candidate>,
}

fn sort_desc(v: &mut [Candidate]) {
    // total_cmp puts NaN above +inf; map NaN to -inf first so it sorts last
    for c in v.iter_mut() {
        if c.value.is_nan() {
            c.value = f64::NEG_INFINITY;
        }
    }
    v.sort_by(|a, b| b.value.total_cmp(&a.value));
}

/// Maximize `acq` over `[0,1]^d`. Deterministic in `seed`.
pub fn maximize(
    post: &Posterior,
    acq: &Acquisition,
    cfg: &AcqOptConfig,
    extra_starts: &[Vec<f64>],
    seed: u64,
) -> Maximized {
    let d = post.dim();
    let raw_pts = match Sobol::new(d, seed) {
        Ok(s) => s.points(0, cfg.raw_samples.max(1)),
        Err(_) => Vec::new(),
    };
    let preds = post.predict_batch(&raw_pts);
    let mut raw: Vec<Candidate> = raw_pts
        .into_iter()
        .zip(preds)
        .map(|(u, (m, v))| Candidate {
            value: acq.value(m, v),
            u,
        })
        .collect();
    sort_desc(&mut raw);
    let mut starts: Vec<Vec<f64>> = raw
        .iter()
        .take(cfg.num_restarts)
        .map(|c| c.u.clone())
        .collect();
    starts.extend(extra_starts.iter().cloned());
    let lo = vec![0.0; d];
    let hi = vec![1.0; d];
    let opts = LbfgsOptions {
        max_iters: cfg.max_iters,
        pgtol: 1e-7,
        ftol: 1e-11,
        memory: 10,
    };
    let mut refined: Vec<Candidate> = starts
        .iter()
        .map(|s| {
            let r = minimize_box(
                |u, g| {
                    let v = acq.value_grad(post, u, g);
                    g.iter_mut().for_each(|x| *x = -*x);
                    -v
                },
                s,
                &lo,
                &hi,
                &opts,
            );
            Candidate {
                u: r.x,
                value: -r.f,
            }
        })
        .filter(|c| c.u.iter().all(|v| v.is_finite()))
        .collect();
    sort_desc(&mut refined);
    Maximized { refined, raw }
}
