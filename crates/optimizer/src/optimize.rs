//! Acquisition maximization over the unit cube: Sobol raw samples, the best of them (plus any
//! caller-supplied starts such as the incumbent) refined by projected L-BFGS.
//!
//! Multi-start from a space-filling set is what BoTorch's `optimize_acqf` does; acquisition
//! surfaces are multimodal, and a gradient method from the best raw samples finds the top mode
//! at a fraction of the cost of a dense grid.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::acquisition::Ensemble;
use crate::lbfgs::{LbfgsOptions, minimize_box};
use crate::sobol::Sobol;

/// How the L-BFGS starts are picked from the raw samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub enum StartSelection {
    /// The `num_restarts` raw samples with the highest acquisition values (the default).
    /// Checked on Hartmann-6: on every one of 280 proposals the refined optimum equals that of
    /// 65536 raw samples / 200 restarts to within 1e-5 in log-EI, so the cheaper rule loses
    /// nothing there.
    #[default]
    Best,
    /// BoTorch's `initialize_q_batch`: draw starts without replacement with probability
    /// proportional to `exp(eta z)`, `z` the standardized acquisition value, always keeping the
    /// best raw sample. More diverse starts; kept to reproduce BoTorch's optimizer.
    Boltzmann { eta: f64 },
}

/// Budget of the acquisition optimizer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcqOptConfig {
    /// Sobol points at which the acquisition is evaluated (one batched GEMM).
    pub raw_samples: usize,
    /// How many raw samples are refined by L-BFGS.
    pub num_restarts: usize,
    pub max_iters: usize,
    #[serde(default)]
    pub start_selection: StartSelection,
    /// Also refine from the caller's extra starts (the study passes the incumbent). BoTorch
    /// does not; `false` reproduces that.
    #[serde(default = "default_true")]
    pub extra_starts: bool,
}

fn default_true() -> bool {
    true
}

impl Default for AcqOptConfig {
    fn default() -> Self {
        Self {
            raw_samples: 1024,
            num_restarts: 10,
            max_iters: 100,
            start_selection: StartSelection::Best,
            extra_starts: true,
        }
    }
}

/// Indices into `raw` (sorted best first, non-finite values last) of `k` starts drawn by
/// Boltzmann weights `exp(eta (z - z_max))` without replacement; index 0 (the best) always
/// comes first. Falls back to the best `k` when the values are all equal or not finite.
fn boltzmann_starts(raw: &[Candidate], k: usize, eta: f64, seed: u64) -> Vec<usize> {
    let fin = raw.iter().take_while(|c| c.value.is_finite()).count();
    if fin <= k {
        return (0..k.min(raw.len())).collect();
    }
    let n = fin as f64;
    let mean = raw[..fin].iter().map(|c| c.value).sum::<f64>() / n;
    let sd = (raw[..fin]
        .iter()
        .map(|c| (c.value - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0))
        .sqrt();
    if !(sd > 0.0 && sd.is_finite() && eta.is_finite()) {
        return (0..k).collect();
    }
    let top = raw[0].value;
    // Relative to the best value, so the largest weight is 1 and nothing overflows.
    let mut w: Vec<f64> = raw[..fin]
        .iter()
        .map(|c| (eta * (c.value - top) / sd).exp())
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xB017_2A00);
    let mut out = vec![0];
    w[0] = 0.0;
    while out.len() < k {
        let total: f64 = w.iter().sum();
        if total.is_nan() || total <= 0.0 {
            break;
        }
        let mut r = rng.random::<f64>() * total;
        let mut pick = None;
        for (i, wi) in w.iter().enumerate() {
            if *wi > 0.0 {
                pick = Some(i);
                r -= wi;
                if r <= 0.0 {
                    break;
                }
            }
        }
        let Some(i) = pick else { break };
        out.push(i);
        w[i] = 0.0;
    }
    out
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

/// Maximize the acquisition `acq` (one posterior's, or averaged over hyperparameter samples)
/// over `[0,1]^d`. Deterministic in `seed`.
pub fn maximize(
    acq: &Ensemble<'_>,
    cfg: &AcqOptConfig,
    extra_starts: &[Vec<f64>],
    seed: u64,
) -> Maximized {
    let d = acq.dim();
    let raw_pts = match Sobol::new(d, seed) {
        Ok(s) => s.points(0, cfg.raw_samples.max(1)),
        Err(_) => Vec::new(),
    };
    let values = acq.value_batch(&raw_pts);
    let mut raw: Vec<Candidate> = raw_pts
        .into_iter()
        .zip(values)
        .map(|(u, value)| Candidate { value, u })
        .collect();
    sort_desc(&mut raw);
    let mut starts: Vec<Vec<f64>> = match cfg.start_selection {
        StartSelection::Best => raw
            .iter()
            .take(cfg.num_restarts)
            .map(|c| c.u.clone())
            .collect(),
        StartSelection::Boltzmann { eta } => boltzmann_starts(&raw, cfg.num_restarts, eta, seed)
            .into_iter()
            .map(|i| raw[i].u.clone())
            .collect(),
    };
    if cfg.extra_starts {
        starts.extend(extra_starts.iter().cloned());
    }
    let lo = vec![0.0; d];
    let hi = vec![1.0; d];
    let opts = LbfgsOptions {
        max_iters: cfg.max_iters,
        pgtol: 1e-7,
        ftol: 1e-11,
        memory: 10,
        unit_first_step: false,
    };
    let mut refined: Vec<Candidate> = starts
        .iter()
        .map(|s| {
            let r = minimize_box(
                |u, g| {
                    let v = acq.value_grad(u, g);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn cands(vals: &[f64]) -> Vec<Candidate> {
        vals.iter()
            .enumerate()
            .map(|(i, &v)| Candidate {
                u: vec![i as f64],
                value: v,
            })
            .collect()
    }

    #[test]
    fn boltzmann_starts_keep_the_best_and_are_distinct() {
        let mut raw = cands(&(0..200).map(|i| -(i as f64)).collect::<Vec<_>>());
        raw[199].value = f64::NEG_INFINITY; // sorted last, never drawn
        let idx = boltzmann_starts(&raw, 10, 1.0, 3);
        assert_eq!(idx.len(), 10);
        assert_eq!(idx[0], 0);
        let mut s = idx.clone();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 10);
        assert!(idx.iter().all(|&i| i < 199));
        // a large eta (sharp weighting) keeps to the top ranks
        let hot = boltzmann_starts(&raw, 10, 200.0, 3);
        assert!(hot.iter().all(|&i| i < 20), "{hot:?}");
        // constant values: the first k
        let flat = cands(&[1.0; 50]);
        assert_eq!(boltzmann_starts(&flat, 5, 1.0, 1), vec![0, 1, 2, 3, 4]);
    }
}
