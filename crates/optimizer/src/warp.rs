//! Output transforms, applied before the GP sees the observations: their standardization and,
//! optionally, a Yeo-Johnson power transform of the standardized values, fitted by maximum
//! likelihood (as HEBO does; Cowen-Rivers et al. 2022).
//!
//! Why: a GP assumes Gaussian-looking outputs, and the objectives BO meets rarely are. Test
//! functions and cost-of-transport alike have a long tail of bad values (a Branin corner at 300
//! next to an optimum at 0.4; a design that stumbles at CoT 30 next to skaters at 10). After
//! plain standardization that tail sets the output scale, the good region is squeezed into a
//! sliver near the minimum, and the model cannot tell its designs apart. A monotone warp keeps
//! every ranking (so the argmin and the incumbent are the same points) while spreading the
//! values out evenly.
//!
//! The power `lambda` is restricted to `[0, 2]`: on that range the transform maps the real line
//! onto the real line, so every GP prediction, however far it extrapolates, has an inverse.

use serde::{Deserialize, Serialize};

/// Which transform the standardized observations go through before the GP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OutputWarp {
    /// The GP models the standardized observations (BoTorch's `Standardize`).
    None,
    /// Yeo-Johnson with the maximum-likelihood power, then standardized again.
    #[default]
    YeoJohnson,
}

/// Mean and standard deviation of `y`, with `std = 1` for one value or a constant objective (the
/// GP then sees all-zero data and stays at its prior, rather than dividing by zero).
pub fn standardization(y: &[f64]) -> (f64, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    if y.len() < 2 {
        return (mean, 1.0);
    }
    let var = y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let std = var.sqrt();
    // NaN fails `is_finite`; a std at round-off level of the mean counts as constant.
    if !std.is_finite() || std <= 1e-12 * mean.abs().max(1e-300) {
        (mean, 1.0)
    } else {
        (mean, std)
    }
}

/// Grid of the power's maximum-likelihood search: `LAMBDA_MAX * k / LAMBDA_STEPS`.
const LAMBDA_MAX: f64 = 2.0;
const LAMBDA_STEPS: usize = 200;

/// A fitted Yeo-Johnson warp `w = (psi_lambda(z) - mean) / std`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct YeoJohnson {
    pub lambda: f64,
    pub mean: f64,
    pub std: f64,
}

/// `psi_lambda(z)`, the Yeo-Johnson transform.
fn psi(l: f64, z: f64) -> f64 {
    if z >= 0.0 {
        if l.abs() < 1e-12 {
            z.ln_1p()
        } else {
            ((z + 1.0).powf(l) - 1.0) / l
        }
    } else if (2.0 - l).abs() < 1e-12 {
        -(-z).ln_1p()
    } else {
        -((1.0 - z).powf(2.0 - l) - 1.0) / (2.0 - l)
    }
}

/// `d psi_lambda / dz`, positive everywhere.
fn dpsi(l: f64, z: f64) -> f64 {
    if z >= 0.0 {
        (z + 1.0).powf(l - 1.0)
    } else {
        (1.0 - z).powf(1.0 - l)
    }
}

/// The inverse of `psi_lambda`, total for `lambda` in `[0, 2]`.
fn psi_inv(l: f64, t: f64) -> f64 {
    if t >= 0.0 {
        if l.abs() < 1e-12 {
            t.exp_m1()
        } else {
            (l * t + 1.0).powf(1.0 / l) - 1.0
        }
    } else if (2.0 - l).abs() < 1e-12 {
        -(-t).exp_m1()
    } else {
        1.0 - (1.0 - (2.0 - l) * t).powf(1.0 / (2.0 - l))
    }
}

impl YeoJohnson {
    /// The maximum-likelihood warp of `z` (a grid over `lambda` in `[0, 2]`), or `None` when
    /// there are fewer than 3 values or they are constant (nothing to shape).
    pub fn fit(z: &[f64]) -> Option<Self> {
        if z.len() < 3 || z.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let n = z.len() as f64;
        // log L(lambda) = -n/2 ln var(psi) + (lambda - 1) sum sign(z) ln(1 + |z|)
        let jac: f64 = z.iter().map(|v| v.signum() * v.abs().ln_1p()).sum();
        let mut t = vec![0.0; z.len()];
        let mut best: Option<(f64, f64)> = None;
        for k in 0..=LAMBDA_STEPS {
            let l = LAMBDA_MAX * k as f64 / LAMBDA_STEPS as f64;
            for (ti, zi) in t.iter_mut().zip(z) {
                *ti = psi(l, *zi);
            }
            let m = t.iter().sum::<f64>() / n;
            let var = t.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
            if !(var > 1e-300 && var.is_finite()) {
                continue;
            }
            let ll = -0.5 * n * var.ln() + (l - 1.0) * jac;
            if best.is_none_or(|(b, _)| ll > b) {
                best = Some((ll, l));
            }
        }
        let (_, lambda) = best?;
        let t: Vec<f64> = z.iter().map(|v| psi(lambda, *v)).collect();
        let (mean, std) = standardization(&t);
        (std > 0.0 && std.is_finite()).then_some(Self { lambda, mean, std })
    }

    /// `z -> w`.
    pub fn forward(&self, z: f64) -> f64 {
        (psi(self.lambda, z) - self.mean) / self.std
    }

    /// `dw / dz` at `z` (positive).
    pub fn derivative(&self, z: f64) -> f64 {
        dpsi(self.lambda, z) / self.std
    }

    /// `w -> z`.
    pub fn inverse(&self, w: f64) -> f64 {
        psi_inv(self.lambda, self.mean + self.std * w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_and_derivative_match_the_transform() {
        for &lambda in &[0.0, 0.3, 1.0, 1.7, 2.0] {
            let w = YeoJohnson {
                lambda,
                mean: 0.2,
                std: 1.3,
            };
            for &z in &[-5.0, -1.0, -1e-3, 0.0, 1e-3, 0.7, 4.0, 30.0] {
                let back = w.inverse(w.forward(z));
                assert!(
                    (back - z).abs() < 1e-9 * (1.0 + z.abs()),
                    "{lambda} {z} {back}"
                );
                let h = 1e-6;
                let fd = (w.forward(z + h) - w.forward(z - h)) / (2.0 * h);
                assert!(
                    (fd - w.derivative(z)).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{lambda} {z}: {fd} vs {}",
                    w.derivative(z)
                );
            }
            // Total on the real line: any GP prediction maps back to a finite value.
            for &t in &[-50.0, -3.0, 3.0, 50.0] {
                assert!(w.inverse(t).is_finite(), "{lambda} {t}");
            }
        }
        // lambda = 1 is the identity.
        assert_eq!(psi(1.0, -2.5), -2.5);
        assert_eq!(psi(1.0, 3.0), 3.0);
    }

    #[test]
    fn a_long_upper_tail_is_compressed_and_a_gaussian_sample_kept() {
        // Standardized exponential-like values: a long upper tail wants lambda < 1.
        let raw: Vec<f64> = (1..=40).map(|i| -(1.0 - i as f64 / 41.0).ln()).collect();
        let (m, s) = standardization(&raw);
        let z: Vec<f64> = raw.iter().map(|v| (v - m) / s).collect();
        let w = YeoJohnson::fit(&z).expect("fit");
        assert!(w.lambda < 0.8, "{w:?}");
        let t: Vec<f64> = z.iter().map(|v| w.forward(*v)).collect();
        let skew = |v: &[f64]| {
            let n = v.len() as f64;
            let m = v.iter().sum::<f64>() / n;
            let s2 = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
            v.iter().map(|x| (x - m).powi(3)).sum::<f64>() / n / s2.powf(1.5)
        };
        assert!(
            skew(&t).abs() < 0.5 * skew(&z),
            "{} -> {}",
            skew(&z),
            skew(&t)
        );
        // Symmetric values: lambda stays near 1.
        let sym: Vec<f64> = (0..41).map(|i| -2.0 + 0.1 * i as f64).collect();
        let w = YeoJohnson::fit(&sym).expect("fit");
        assert!((w.lambda - 1.0).abs() < 0.15, "{w:?}");
        // Nothing to shape.
        assert!(YeoJohnson::fit(&[0.0, 0.0, 0.0]).is_none());
        assert!(YeoJohnson::fit(&[1.0, -1.0]).is_none());
    }
}
