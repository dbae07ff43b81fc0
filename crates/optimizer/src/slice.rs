//! Coordinate-wise slice sampling (Neal 2003, "Slice sampling", stepping out and shrinkage) of
//! a log density on a box: what draws GP hyperparameters from their posterior for the
//! integrated acquisition. It needs no gradient and no tuning beyond a rough width per
//! coordinate, and it never leaves the box.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How the chain runs. Sweeps update every free coordinate once, in order.
#[derive(Debug, Clone)]
pub struct SliceConfig {
    /// Initial bracket width per coordinate (in the coordinate's own units).
    pub widths: Vec<f64>,
    /// Stepping-out steps per side before the bracket is taken as it is.
    pub max_steps: usize,
    /// Sweeps discarded before the first kept sample.
    pub burn_in: usize,
    /// Sweeps between kept samples.
    pub thin: usize,
}

/// One slice-sampling update of coordinate `j` (bracket width `cfg.widths[j]`); `fx` is
/// `logp(x)` and is updated with `x`.
fn update(
    logp: &impl Fn(&[f64]) -> f64,
    x: &mut [f64],
    fx: &mut f64,
    j: usize,
    (lo, hi): (f64, f64),
    cfg: &SliceConfig,
    rng: &mut ChaCha8Rng,
) {
    let (width, max_steps) = (cfg.widths[j], cfg.max_steps);
    let x0 = x[j];
    // The slice: {x : logp(x) > level}; -Exp(1) below the current log density.
    let level = *fx + (1.0 - rng.random::<f64>()).ln();
    let at = |v: f64, x: &mut [f64]| {
        x[j] = v;
        logp(x)
    };
    let mut left = (x0 - width * rng.random::<f64>()).max(lo);
    let mut right = (left + width).min(hi);
    for _ in 0..max_steps {
        if left <= lo || at(left, x) <= level {
            break;
        }
        left = (left - width).max(lo);
    }
    for _ in 0..max_steps {
        if right >= hi || at(right, x) <= level {
            break;
        }
        right = (right + width).min(hi);
    }
    // Shrink the bracket towards x0 until a draw lands in the slice. x0 is in it, so this
    // ends; the cap only guards against a log density that is not what it claims to be.
    for _ in 0..200 {
        let v = left + (right - left) * rng.random::<f64>();
        let fv = at(v, x);
        if fv > level {
            *fx = fv;
            return;
        }
        if v < x0 {
            left = v;
        } else {
            right = v;
        }
    }
    x[j] = x0;
}

/// `n` samples of `logp` on the box `[lo, hi]`, starting from `x0` (which must have a finite
/// log density). Coordinates with `lo == hi` stay fixed.
pub fn sample(
    logp: impl Fn(&[f64]) -> f64,
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    n: usize,
    cfg: &SliceConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<f64>> {
    let mut x = x0.to_vec();
    let mut fx = logp(&x);
    if !fx.is_finite() {
        return Vec::new();
    }
    let free: Vec<usize> = (0..x.len()).filter(|&j| hi[j] > lo[j]).collect();
    let mut out = Vec::with_capacity(n);
    let sweeps = cfg.burn_in + n * cfg.thin.max(1);
    for s in 0..sweeps {
        for &j in &free {
            update(&logp, &mut x, &mut fx, j, (lo[j], hi[j]), cfg, rng);
        }
        if s + 1 > cfg.burn_in && (s + 1 - cfg.burn_in).is_multiple_of(cfg.thin.max(1)) {
            out.push(x.clone());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn samples_a_correlated_gaussian_and_a_truncated_one() {
        // N(mean, Sigma) with correlation 0.6, and a second coordinate truncated to [0, inf)
        let (m0, m1, s0, s1, rho) = (1.0, -0.5, 0.5, 2.0, 0.6);
        let logp = |x: &[f64]| {
            let (a, b) = ((x[0] - m0) / s0, (x[1] - m1) / s1);
            -(a * a - 2.0 * rho * a * b + b * b) / (2.0 * (1.0 - rho * rho))
        };
        let cfg = SliceConfig {
            widths: vec![1.0, 1.0],
            max_steps: 20,
            burn_in: 50,
            thin: 1,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let big = 1e6;
        let xs = sample(
            logp,
            &[0.0, 0.0],
            &[-big, -big],
            &[big, big],
            20_000,
            &cfg,
            &mut rng,
        );
        assert_eq!(xs.len(), 20_000);
        let n = xs.len() as f64;
        let mean = |j: usize| xs.iter().map(|x| x[j]).sum::<f64>() / n;
        let (a, b) = (mean(0), mean(1));
        let cov = xs.iter().map(|x| (x[0] - a) * (x[1] - b)).sum::<f64>() / n;
        let var = |j: usize, m: f64| xs.iter().map(|x| (x[j] - m).powi(2)).sum::<f64>() / n;
        assert!((a - m0).abs() < 0.05 && (b - m1).abs() < 0.15, "{a} {b}");
        assert!((var(0, a).sqrt() - s0).abs() < 0.05, "{}", var(0, a).sqrt());
        assert!((var(1, b).sqrt() - s1).abs() < 0.15, "{}", var(1, b).sqrt());
        assert!((cov / (s0 * s1) - rho).abs() < 0.05, "{}", cov / (s0 * s1));

        // truncated at 0: a standard normal's half has mean sqrt(2/pi); the fixed
        // coordinate (lo == hi) never moves
        let half = |x: &[f64]| -0.5 * x[0] * x[0];
        let xs = sample(
            half,
            &[1.0, 3.0],
            &[0.0, 3.0],
            &[big, 3.0],
            20_000,
            &cfg,
            &mut rng,
        );
        assert!(xs.iter().all(|x| x[0] >= 0.0 && x[1] == 3.0));
        let m = xs.iter().map(|x| x[0]).sum::<f64>() / xs.len() as f64;
        assert!(
            (m - (2.0 / std::f64::consts::PI).sqrt()).abs() < 0.03,
            "{m}"
        );
        // deterministic in the seed
        let again = |seed| {
            sample(
                half,
                &[1.0, 3.0],
                &[0.0, 3.0],
                &[big, 3.0],
                50,
                &cfg,
                &mut ChaCha8Rng::seed_from_u64(seed),
            )
        };
        assert_eq!(again(3), again(3));
        // a start outside the support gives no samples rather than a chain stuck at -inf
        let nowhere = |_: &[f64]| f64::NEG_INFINITY;
        assert!(sample(nowhere, &[0.0], &[-1.0], &[1.0], 5, &cfg, &mut rng).is_empty());
    }
}
