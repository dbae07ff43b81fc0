//! Gaussian-process surrogate: constant mean, ARD Matern-5/2 or RBF kernel with an output scale,
//! learned homoscedastic noise plus optional known per-observation noise.
//!
//! Conventions (the same as BoTorch's `SingleTaskGP` with its input/output transforms):
//! * inputs are min-max scaled to the unit cube `[0,1]^d` by [`Gp`]; the [`Posterior`] and all
//!   hyperparameters live in unit-cube coordinates, so priors and bounds mean the same thing in
//!   every study;
//! * outputs are standardized (zero mean, unit variance) by [`Gp`], then (by default) warped by
//!   a fitted Yeo-Johnson transform ([`crate::warp`]); known noise variances go through the same
//!   maps (the warp's by the delta method);
//! * the GP models `J` itself (the objective to *minimize*), not `-J` as in the paper; every
//!   acquisition function in this crate is written for minimization.
//!
//! Hyperparameters are fitted by MAP: log marginal likelihood plus log priors on the
//! log-parameters, analytic gradient, projected L-BFGS in log space, multi-start.

mod fit;
mod kernel;
mod linalg;
mod posterior;
#[cfg(test)]
mod tests;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{BoError, Result};
use crate::warp::{OutputWarp, YeoJohnson, standardization};

pub use fit::{MllProblem, fit_hyper, hyper_to_theta, theta_to_hyper};
pub use kernel::{FitSpace, GpConfig, GpHyper, Kernel, LogNormalPrior};
pub use linalg::{lower_triangular_inverse, robust_cholesky};
pub use posterior::Posterior;

/// The user-facing GP: scales inputs from the box to the unit cube, standardizes outputs, fits
/// hyperparameters and answers in the caller's units.
#[derive(Debug, Clone)]
pub struct Gp {
    bounds: Vec<(f64, f64)>,
    y_mean: f64,
    y_std: f64,
    /// The output warp between standardized observations and the posterior's targets.
    warp: Option<YeoJohnson>,
    posterior: Posterior,
    /// Known per-observation noise (standardized units), for the hyperparameter samples.
    known_noise: Vec<f64>,
}

/// Observations in the GP's coordinates, with the maps that lead back to the caller's.
struct Prepared {
    /// Designs in the unit cube.
    xu: Vec<Vec<f64>>,
    /// Targets: standardized, then warped.
    ys: Vec<f64>,
    /// Known noise variances in the targets' units.
    ns: Vec<f64>,
    y_mean: f64,
    y_std: f64,
    warp: Option<YeoJohnson>,
}

impl Prepared {
    fn condition(self, bounds: &[(f64, f64)], kernel: Kernel, hyper: GpHyper) -> Result<Gp> {
        let posterior = Posterior::new(kernel, hyper, self.xu, self.ys, &self.ns)?;
        Ok(Gp {
            bounds: bounds.to_vec(),
            y_mean: self.y_mean,
            y_std: self.y_std,
            warp: self.warp,
            posterior,
            known_noise: self.ns,
        })
    }
}

impl Gp {
    /// Scale, standardize, fit (MAP) and condition. `noise_var[i]` is the known variance of
    /// `y[i]` in the caller's units (e.g. the squared standard error the trainer reports).
    pub fn fit(
        bounds: &[(f64, f64)],
        x: &[Vec<f64>],
        y: &[f64],
        noise_var: Option<&[f64]>,
        config: &GpConfig,
        warm: Option<&GpHyper>,
        seed: u64,
    ) -> Result<Self> {
        let p = Self::prepare(bounds, x, y, noise_var, config.output_warp)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let hyper = fit_hyper(&p.xu, &p.ys, &p.ns, config, warm, &mut rng)?;
        p.condition(bounds, config.kernel, hyper)
    }

    /// Condition with given hyperparameters (unit-cube / standardized units), no fitting and
    /// no output warp.
    pub fn with_hyper(
        bounds: &[(f64, f64)],
        x: &[Vec<f64>],
        y: &[f64],
        noise_var: Option<&[f64]>,
        kernel: Kernel,
        hyper: GpHyper,
    ) -> Result<Self> {
        let p = Self::prepare(bounds, x, y, noise_var, OutputWarp::None)?;
        if hyper.lengthscales.len() != bounds.len() {
            return Err(BoError::DimensionMismatch {
                expected: bounds.len(),
                got: hyper.lengthscales.len(),
            });
        }
        p.condition(bounds, kernel, hyper)
    }

    fn prepare(
        bounds: &[(f64, f64)],
        x: &[Vec<f64>],
        y: &[f64],
        noise_var: Option<&[f64]>,
        output_warp: OutputWarp,
    ) -> Result<Prepared> {
        crate::space::validate_bounds(bounds)?;
        if x.is_empty() {
            return Err(BoError::NoObservations);
        }
        if y.len() != x.len() {
            return Err(BoError::DimensionMismatch {
                expected: x.len(),
                got: y.len(),
            });
        }
        let mut xu = Vec::with_capacity(x.len());
        for xi in x {
            xu.push(crate::space::to_unit(bounds, xi)?);
        }
        for &v in y {
            if !v.is_finite() {
                return Err(BoError::NonFiniteObjective {
                    what: "observation".into(),
                    value: v,
                });
            }
        }
        let (y_mean, y_std) = standardization(y);
        let zs: Vec<f64> = y.iter().map(|v| (v - y_mean) / y_std).collect();
        let warp = match output_warp {
            OutputWarp::None => None,
            OutputWarp::YeoJohnson => YeoJohnson::fit(&zs),
        };
        let ns = match noise_var {
            None => vec![0.0; x.len()],
            Some(nv) => {
                if nv.len() != x.len() {
                    return Err(BoError::DimensionMismatch {
                        expected: x.len(),
                        got: nv.len(),
                    });
                }
                let mut out = Vec::with_capacity(nv.len());
                for (&v, z) in nv.iter().zip(&zs) {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(BoError::InvalidNoise { value: v });
                    }
                    // Through the warp by the delta method: var(w) = (dw/dz)^2 var(z).
                    let slope = warp.as_ref().map_or(1.0, |w| w.derivative(*z));
                    out.push(v / (y_std * y_std) * slope * slope);
                }
                out
            }
        };
        let ys = match &warp {
            Some(w) => zs.iter().map(|z| w.forward(*z)).collect(),
            None => zs,
        };
        Ok(Prepared {
            xu,
            ys,
            ns,
            y_mean,
            y_std,
            warp,
        })
    }

    pub fn hyper(&self) -> &GpHyper {
        self.posterior.hyper()
    }

    /// Posteriors on the observations under `config.hyper_samples` draws from the
    /// hyperparameter posterior (slice sampling from the current, MAP, hyperparameters; seeded).
    /// Empty when sampling is off, above `config.mcmc_max_points` observations, or when no
    /// sample could be conditioned. Call it before any fantasy is added to this GP: the samples
    /// see its observations as they are then.
    pub fn sample_posteriors(&self, config: &GpConfig, seed: u64) -> Vec<Posterior> {
        let post = &self.posterior;
        let n = post.n();
        if config.hyper_samples == 0 || n > config.mcmc_max_points || n != self.known_noise.len() {
            return Vec::new();
        }
        let (x, y) = (post.train_x(), post.train_y());
        let prob = MllProblem::new(config.kernel, x, y, &self.known_noise, config);
        let (lo, hi) = prob.bounds(config);
        let start: Vec<f64> = hyper_to_theta(post.hyper())
            .iter()
            .enumerate()
            .map(|(i, v)| v.clamp(lo[i], hi[i]))
            .collect();
        // Widths: about a prior standard deviation in the log-parameters, half a standard
        // deviation of the data for the mean.
        let d = post.dim();
        let mut widths = vec![1.5; d + 3];
        widths[d + 2] = 0.5;
        let cfg = crate::slice::SliceConfig {
            widths,
            max_steps: 8,
            burn_in: config.mcmc_burn_in,
            thin: config.mcmc_thin,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let thetas = crate::slice::sample(
            |t| prob.log_posterior_value(t),
            &start,
            &lo,
            &hi,
            config.hyper_samples,
            &cfg,
            &mut rng,
        );
        thetas
            .iter()
            .filter_map(|t| {
                Posterior::new(
                    config.kernel,
                    theta_to_hyper(t),
                    x.to_vec(),
                    y.to_vec(),
                    &self.known_noise,
                )
                .ok()
            })
            .collect()
    }
    pub fn posterior(&self) -> &Posterior {
        &self.posterior
    }
    pub fn posterior_mut(&mut self) -> &mut Posterior {
        &mut self.posterior
    }
    pub fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }
    /// The fitted output warp, if any.
    pub fn warp(&self) -> Option<&YeoJohnson> {
        self.warp.as_ref()
    }

    /// A posterior mean and variance `(m, v)` of the GP's targets, in the caller's units of `J`.
    /// Without a warp this is exact; with one, the mean maps to the predictive median
    /// `warp^-1(m)` and the variance to its delta-method spread `(dz/dw)^2 v`, so a reported
    /// `mean +- std` is the local width of the warped Gaussian, not a symmetric interval.
    pub fn to_caller_units(&self, m: f64, v: f64) -> (f64, f64) {
        let (z, slope) = match &self.warp {
            None => (m, 1.0),
            Some(w) => {
                let z = w.inverse(m);
                (z, 1.0 / w.derivative(z))
            }
        };
        let s = self.y_std * slope;
        (self.y_mean + self.y_std * z, s * s * v)
    }

    /// The learned noise variance (the spread the known per-point noise does not explain, e.g.
    /// seed-to-seed variation of J) in the caller's units at a design: with an output warp the
    /// noise is homoscedastic in warped units, so its size in J units depends on where it is
    /// read (delta method at the posterior mean there).
    pub fn learned_noise_at(&self, x: &[f64]) -> Result<f64> {
        let u = crate::space::to_unit(&self.bounds, x)?;
        let (m, _) = self.posterior.predict(&u);
        Ok(self.to_caller_units(m, self.posterior.hyper().noise).1)
    }

    /// Latent posterior mean and variance of `J` at a design in the caller's units (see
    /// [`Gp::to_caller_units`]).
    pub fn predict(&self, x: &[f64]) -> Result<(f64, f64)> {
        let u = crate::space::to_unit(&self.bounds, x)?;
        let (m, v) = self.posterior.predict(&u);
        Ok(self.to_caller_units(m, v))
    }
}
