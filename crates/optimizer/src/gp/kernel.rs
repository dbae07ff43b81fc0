//! Kernel families and the GP's configuration: hyperparameters, priors, fit settings and
//! their defaults.

use serde::{Deserialize, Serialize};

use crate::warp::OutputWarp;

const SQRT5: f64 = 2.236_067_977_499_79;

/// Stationary kernel family (both ARD: one lengthscale per input).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Kernel {
    /// Matern-5/2: twice differentiable sample paths, the classic BO choice (Snoek et al. 2012)
    /// and Optuna's; more forgiving than RBF when the objective has kinks.
    #[default]
    Matern52,
    /// Squared exponential, BoTorch's current default.
    Rbf,
}

impl Kernel {
    /// `(k(r), g(r))` for `r^2 = sum_j (dx_j / l_j)^2`, where `g` is the factor shared by both
    /// derivatives: `dk/d ln l_j = g (dx_j/l_j)^2` and `dk/dx_j = -g dx_j / l_j^2`.
    /// Written without any `1/r` so it is smooth at coincident points.
    #[inline]
    pub fn eval(self, r2: f64) -> (f64, f64) {
        match self {
            Kernel::Rbf => {
                let k = (-0.5 * r2).exp();
                (k, k)
            }
            Kernel::Matern52 => {
                let s5r = SQRT5 * r2.sqrt();
                let e = (-s5r).exp();
                (
                    (1.0 + s5r + (5.0 / 3.0) * r2) * e,
                    (5.0 / 3.0) * (1.0 + s5r) * e,
                )
            }
        }
    }
}

/// Coordinates in which L-BFGS moves the positive hyperparameters during the MAP fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum FitSpace {
    /// Log-parameters, cautious first step (at most 0.1 in any log-parameter): the default.
    #[default]
    Log,
    /// The values themselves with box bounds, objective divided by the number of points and a
    /// unit-length first step: what BoTorch's `fit_gpytorch_mll` does (GPyTorch `GreaterThan`
    /// constraints with `transform=None`, `ExactMarginalLogLikelihood` divided by n, SciPy
    /// L-BFGS-B). Same MAP objective, different path, so possibly a different local optimum;
    /// kept to reproduce BoTorch. Measured: it does not change the regret medians.
    Value,
}

/// GP hyperparameters in unit-cube inputs and standardized outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GpHyper {
    pub lengthscales: Vec<f64>,
    /// Signal variance (kernel amplitude squared).
    pub outputscale: f64,
    /// Learned homoscedastic noise variance, added to any known per-observation noise.
    pub noise: f64,
    /// Constant prior mean.
    pub mean: f64,
}

/// `ln p ~ Normal(mu, sigma^2)`, i.e. a log-normal prior on a positive parameter `p`. With
/// `GpConfig::prior_on_value` (the default, GPyTorch's convention) the MAP uses the density of
/// `p` itself, i.e. the density of `ln p` plus the Jacobian `-ln p` (mode `exp(mu - sigma^2)`);
/// otherwise the density of `ln p`, the variable L-BFGS moves (mode `exp(mu)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogNormalPrior {
    pub mu: f64,
    pub sigma: f64,
}

impl LogNormalPrior {
    pub(super) fn log_density(&self, u: f64) -> (f64, f64) {
        let z = (u - self.mu) / self.sigma;
        (-0.5 * z * z, -z / self.sigma)
    }
}

/// How the GP is fitted. Defaults follow BoTorch 0.12+ (dimension-scaled log-normal lengthscale
/// prior, LogNormal(-4, 1) noise prior) with an output scale added, since the known-noise case
/// needs signal and noise variance to be separable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GpConfig {
    pub kernel: Kernel,
    /// `None`: `LogNormal(sqrt 2 + ln(d)/2, sqrt 3)` (Hvarfner et al. 2024), which scales the
    /// expected lengthscale with the dimension so that high-d problems do not start overfitted.
    pub lengthscale_prior: Option<LogNormalPrior>,
    pub outputscale_prior: LogNormalPrior,
    pub noise_prior: LogNormalPrior,
    /// Standard deviation of the Normal(0, s^2) prior on the constant mean (standardized units).
    pub mean_prior_sigma: f64,
    /// Lengthscale box in unit-cube inputs. The ceiling is 2, not "practically infinite": with
    /// a lengthscale of 2 the Matern-5/2 correlation across the whole box is still 0.83, not
    /// ~1, so the acquisition keeps some value in moving along that coordinate. Without the cap,
    /// points near a face where the objective is flat in one coordinate fit lengthscales of
    /// 2.7-6.3 there, the model calls the coordinate irrelevant and the study never leaves the
    /// face (Hartmann-3: seeds 1, 2, 3 and 6 of 0-9 end on the x1 = 0 face without the cap, none
    /// of 100 seeds with it; see the crate README). `GpConfig::botorch()` keeps 50, i.e. no cap,
    /// as BoTorch.
    pub lengthscale_bounds: (f64, f64),
    pub outputscale_bounds: (f64, f64),
    /// Lower bound 1e-6 rather than BoTorch's 1e-4: deterministic test problems profit, and a
    /// noisy RL objective pushes the learned noise far above either bound anyway.
    pub noise_bounds: (f64, f64),
    /// Random restarts from prior samples (besides the warm start and the prior mode). They are
    /// only spent while the fit set is small (`restart_max_points`); above, the warm start from
    /// the previous fit is both cheaper and better. If every start fails, this many further
    /// prior samples are tried before giving up.
    pub restarts: usize,
    pub restart_max_points: usize,
    /// Hyperparameters are fitted on at most this many observations (a seeded random subset);
    /// the posterior always uses all of them. MAP estimates of a handful of hyperparameters
    /// barely move beyond a few hundred points, while the fit cost is cubic in the set size:
    /// this is what keeps a 1000-observation proposal well under a second.
    pub max_fit_points: usize,
    pub max_iters: usize,
    /// `true`: each log-normal prior is a density on the parameter itself (as in GPyTorch /
    /// BoTorch), so in the log-parameter L-BFGS moves it carries the Jacobian `-ln p`; its mode
    /// is `exp(mu - sigma^2)` (lengthscale 0.35 in 3D, 0.50 in 6D for the default prior) rather
    /// than `exp(mu)` (7.1 / 10.1). `false`: density on `ln p` (mode `exp(mu)`), which pulls
    /// lengthscales of a sparsely sampled problem towards "irrelevant".
    #[serde(default)]
    pub prior_on_value: bool,
    /// `false`: the output scale is fixed at 1 (standardized data), BoTorch 0.18's
    /// `SingleTaskGP` default; `true`: learned with `outputscale_prior`.
    #[serde(default = "default_true")]
    pub learn_outputscale: bool,
    /// Use the previous fit of the study as a start while the fit set is small (it is always
    /// used above `restart_max_points`, where it is the only start). Default `false`: with few
    /// points a fresh fit from the prior mode and prior samples (as BoTorch refits from its
    /// initial values) keeps one early over-pruned fit from propagating; Hartmann-6 @40 over
    /// 30 seeds: 0.054 without vs 0.094 with.
    #[serde(default = "default_true")]
    pub warm_start_small: bool,
    #[serde(default)]
    pub fit_space: FitSpace,
    /// Hyperparameter samples the acquisition is averaged over (0: the MAP fit alone). With
    /// `n > 0` the proposal draws `n` samples of the hyperparameter posterior (log marginal
    /// likelihood + the priors above) by slice sampling, started at the MAP fit, and maximizes
    /// the acquisition averaged over the `n` GPs (see [`crate::acquisition::Ensemble`]). The
    /// MAP fit still reports predictions and the predicted best.
    #[serde(default)]
    pub hyper_samples: usize,
    /// Slice-sampling sweeps discarded before the first sample, and sweeps between samples.
    #[serde(default = "default_mcmc_burn_in")]
    pub mcmc_burn_in: usize,
    #[serde(default = "default_mcmc_thin")]
    pub mcmc_thin: usize,
    /// Above this many observations the hyperparameter posterior is narrow enough that the
    /// MAP fit alone is used (and the sampler's cost, cubic in n per evaluation, is saved).
    #[serde(default = "default_mcmc_max_points")]
    pub mcmc_max_points: usize,
    /// The transform between the standardized observations and what the GP models (see
    /// [`crate::warp`]). Default: Yeo-Johnson (BoTorch 0.18 has none).
    #[serde(default)]
    pub output_warp: OutputWarp,
}

fn default_true() -> bool {
    true
}

fn default_mcmc_burn_in() -> usize {
    20
}

fn default_mcmc_thin() -> usize {
    2
}

fn default_mcmc_max_points() -> usize {
    64
}

impl Default for GpConfig {
    fn default() -> Self {
        Self {
            kernel: Kernel::Matern52,
            lengthscale_prior: None,
            outputscale_prior: LogNormalPrior {
                mu: 0.0,
                sigma: 1.0,
            },
            noise_prior: LogNormalPrior {
                mu: -4.0,
                sigma: 1.0,
            },
            mean_prior_sigma: 1.0,
            lengthscale_bounds: (0.025, 2.0),
            outputscale_bounds: (1e-3, 1e2),
            noise_bounds: (1e-6, 10.0),
            restarts: 3,
            restart_max_points: 64,
            max_fit_points: 128,
            max_iters: 200,
            prior_on_value: true,
            learn_outputscale: true,
            warm_start_small: false,
            fit_space: FitSpace::Log,
            hyper_samples: 0,
            mcmc_burn_in: default_mcmc_burn_in(),
            mcmc_thin: default_mcmc_thin(),
            mcmc_max_points: default_mcmc_max_points(),
            output_warp: OutputWarp::default(),
        }
    }
}

impl GpConfig {
    pub(super) fn ls_prior(&self, d: usize) -> LogNormalPrior {
        self.lengthscale_prior.unwrap_or(LogNormalPrior {
            mu: std::f64::consts::SQRT_2 + 0.5 * (d as f64).ln(),
            sigma: 3f64.sqrt(),
        })
    }

    /// The mode of a prior in the log-parameter, under the configured density convention.
    pub(super) fn log_mode(&self, p: LogNormalPrior) -> f64 {
        if self.prior_on_value {
            p.mu - p.sigma * p.sigma
        } else {
            p.mu
        }
    }

    /// BoTorch 0.18 `SingleTaskGP` defaults: RBF, no output scale, priors as densities on the
    /// parameter values, no output warp (`Standardize` only).
    pub fn botorch() -> Self {
        Self {
            kernel: Kernel::Rbf,
            prior_on_value: true,
            learn_outputscale: false,
            output_warp: OutputWarp::None,
            lengthscale_bounds: (0.025, 50.0),
            ..Self::default()
        }
    }
}
