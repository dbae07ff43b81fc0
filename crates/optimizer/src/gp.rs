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

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::{BoError, Result};
use crate::lbfgs::{LbfgsOptions, minimize_box};
use crate::warp::{OutputWarp, YeoJohnson};

const SQRT5: f64 = 2.236_067_977_499_79;
const LN_2PI: f64 = 1.837_877_066_409_345_5;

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
    fn log_density(&self, u: f64) -> (f64, f64) {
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
    /// [`crate::warp`]). Default: Yeo-Johnson (session 6; BoTorch 0.18 has none).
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
    fn ls_prior(&self, d: usize) -> LogNormalPrior {
        self.lengthscale_prior.unwrap_or(LogNormalPrior {
            mu: std::f64::consts::SQRT_2 + 0.5 * (d as f64).ln(),
            sigma: 3f64.sqrt(),
        })
    }

    /// The mode of a prior in the log-parameter, under the configured density convention.
    fn log_mode(&self, p: LogNormalPrior) -> f64 {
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

/// Cholesky factor of a symmetric matrix, adding jitter `c * mean(diag)` with
/// `c = 0, 1e-10, ..., 1e-4` until it succeeds. Duplicate designs with tiny noise make the kernel
/// matrix numerically singular; a small relative jitter fixes that without visibly changing the
/// model. Returns the factor and the jitter that was added.
pub fn robust_cholesky(k: &DMatrix<f64>) -> Result<(Cholesky<f64, Dyn>, f64)> {
    let n = k.nrows();
    let mean_diag = (k.diagonal().sum() / n.max(1) as f64).abs().max(1e-300);
    let mut last = 0.0;
    for c in [0.0, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4] {
        let jitter = c * mean_diag;
        let mut m = k.clone();
        for i in 0..n {
            m[(i, i)] += jitter;
        }
        if let Some(ch) = Cholesky::new(m) {
            let l = ch.l_dirty();
            if (0..n).all(|i| l[(i, i)].is_finite() && l[(i, i)] > 0.0) {
                return Ok((ch, jitter));
            }
        }
        last = jitter;
    }
    Err(BoError::NotPositiveDefinite { n, jitter: last })
}

/// Inverse of a lower-triangular matrix by column-oriented forward substitution: every inner
/// loop is an AXPY over a contiguous column, several times faster than nalgebra's generic
/// `solve_lower_triangular` with an identity right-hand side (which dominated the 1000-point
/// proposal time).
pub fn lower_triangular_inverse(l: &DMatrix<f64>) -> DMatrix<f64> {
    let n = l.nrows();
    let ls = l.as_slice();
    let mut x = DMatrix::<f64>::zeros(n, n);
    let xs = x.as_mut_slice();
    for j in 0..n {
        let col = &mut xs[j * n..(j + 1) * n];
        col[j] = 1.0;
        for k in j..n {
            let xk = col[k] / ls[k * n + k];
            col[k] = xk;
            if xk != 0.0 {
                let lcol = &ls[k * n + k + 1..(k + 1) * n];
                for (c, lv) in col[k + 1..].iter_mut().zip(lcol) {
                    *c -= xk * lv;
                }
            }
        }
    }
    x
}

/// Exact GP posterior for fixed hyperparameters, in unit-cube inputs and standardized outputs.
///
/// Stores `L^{-1}` (the inverse Cholesky factor) rather than `L`: predictions become
/// matrix-vector / matrix-matrix products (the batch case runs as one GEMM), and conditioning on
/// one more point — the Kriging believer for pending trials — is an O(n^2) update of `L^{-1}`.
#[derive(Debug, Clone)]
pub struct Posterior {
    kernel: Kernel,
    hyper: GpHyper,
    inv_ls2: Vec<f64>,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    /// Total diagonal noise of each point (learned + known + jitter).
    diag_noise: Vec<f64>,
    /// Lower-triangular `L^{-1}`.
    linv: DMatrix<f64>,
    /// Its transpose, so that row `i` of `L^{-1}` is a contiguous column.
    lt: DMatrix<f64>,
    alpha: DVector<f64>,
}

impl Posterior {
    /// Condition a GP with hyperparameters `hyper` on `(x, y)`; `known_noise[i]` is added to the
    /// learned noise on the diagonal (pass zeros for none).
    pub fn new(
        kernel: Kernel,
        hyper: GpHyper,
        x: Vec<Vec<f64>>,
        y: Vec<f64>,
        known_noise: &[f64],
    ) -> Result<Self> {
        let n = x.len();
        if n == 0 {
            return Err(BoError::NoObservations);
        }
        let d = hyper.lengthscales.len();
        for xi in &x {
            if xi.len() != d {
                return Err(BoError::DimensionMismatch {
                    expected: d,
                    got: xi.len(),
                });
            }
        }
        if y.len() != n || known_noise.len() != n {
            return Err(BoError::DimensionMismatch {
                expected: n,
                got: y.len().min(known_noise.len()),
            });
        }
        let inv_ls2: Vec<f64> = hyper.lengthscales.iter().map(|l| 1.0 / (l * l)).collect();
        let mut k = DMatrix::<f64>::zeros(n, n);
        for a in 0..n {
            for b in 0..a {
                let v = hyper.outputscale * kernel.eval(sqdist(&x[a], &x[b], &inv_ls2)).0;
                k[(a, b)] = v;
                k[(b, a)] = v;
            }
            k[(a, a)] = hyper.outputscale + hyper.noise + known_noise[a];
        }
        let (ch, jitter) = robust_cholesky(&k)?;
        let linv = lower_triangular_inverse(&ch.unpack());
        if linv.iter().any(|v| !v.is_finite()) {
            return Err(BoError::NotPositiveDefinite { n, jitter });
        }
        let lt = linv.transpose();
        let diag_noise = known_noise
            .iter()
            .map(|kn| hyper.noise + kn + jitter)
            .collect();
        let mut p = Self {
            kernel,
            hyper,
            inv_ls2,
            x,
            y,
            diag_noise,
            linv,
            lt,
            alpha: DVector::zeros(n),
        };
        p.update_alpha();
        Ok(p)
    }

    fn update_alpha(&mut self) {
        let r = DVector::from_iterator(self.y.len(), self.y.iter().map(|v| v - self.hyper.mean));
        let v = &self.linv * r;
        self.alpha = self.linv.transpose() * v;
    }

    pub fn hyper(&self) -> &GpHyper {
        &self.hyper
    }
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    pub fn n(&self) -> usize {
        self.x.len()
    }
    pub fn dim(&self) -> usize {
        self.inv_ls2.len()
    }
    pub fn train_x(&self) -> &[Vec<f64>] {
        &self.x
    }

    /// Training targets (standardized), fantasies included.
    pub fn train_y(&self) -> &[f64] {
        &self.y
    }

    /// Posterior mean of the latent function at the training points, in O(n):
    /// `m + K_f alpha = y - D alpha` with `D` the diagonal noise.
    pub fn mean_at_train(&self) -> Vec<f64> {
        (0..self.n())
            .map(|i| self.y[i] - self.diag_noise[i] * self.alpha[i])
            .collect()
    }

    /// `L^{-1} k` using the lower triangle only.
    fn linv_mul(&self, k: &[f64]) -> Vec<f64> {
        let n = self.n();
        let mut v = vec![0.0; n];
        for (i, vi) in v.iter_mut().enumerate() {
            let col = &self.lt.as_slice()[i * n..i * n + i + 1];
            *vi = col.iter().zip(&k[..=i]).map(|(a, b)| a * b).sum();
        }
        v
    }

    /// `L^{-T} v` using the lower triangle only.
    fn linv_t_mul(&self, v: &[f64]) -> Vec<f64> {
        let n = self.n();
        let mut w = vec![0.0; n];
        for (i, vi) in v.iter().enumerate() {
            let col = &self.lt.as_slice()[i * n..i * n + i + 1];
            for (wj, c) in w[..=i].iter_mut().zip(col) {
                *wj += c * vi;
            }
        }
        w
    }

    /// Latent mean and variance (standardized) at a unit-cube point.
    pub fn predict(&self, u: &[f64]) -> (f64, f64) {
        let k: Vec<f64> = self
            .x
            .iter()
            .map(|xi| self.hyper.outputscale * self.kernel.eval(sqdist(u, xi, &self.inv_ls2)).0)
            .collect();
        let mean = self.hyper.mean
            + k.iter()
                .zip(self.alpha.iter())
                .map(|(a, b)| a * b)
                .sum::<f64>();
        let v = self.linv_mul(&k);
        let var = (self.hyper.outputscale - v.iter().map(|a| a * a).sum::<f64>()).max(0.0);
        (mean, var)
    }

    /// Mean and variance with their gradients with respect to the unit-cube point.
    pub fn predict_with_grad(&self, u: &[f64], dmean: &mut [f64], dvar: &mut [f64]) -> (f64, f64) {
        let n = self.n();
        let d = self.dim();
        let mut k = vec![0.0; n];
        let mut gk = vec![0.0; n];
        for i in 0..n {
            let (kv, g) = self.kernel.eval(sqdist(u, &self.x[i], &self.inv_ls2));
            k[i] = self.hyper.outputscale * kv;
            gk[i] = self.hyper.outputscale * g;
        }
        let mean = self.hyper.mean
            + k.iter()
                .zip(self.alpha.iter())
                .map(|(a, b)| a * b)
                .sum::<f64>();
        let v = self.linv_mul(&k);
        let var_raw = self.hyper.outputscale - v.iter().map(|a| a * a).sum::<f64>();
        let w = self.linv_t_mul(&v);
        dmean.iter_mut().for_each(|x| *x = 0.0);
        dvar.iter_mut().for_each(|x| *x = 0.0);
        for i in 0..n {
            let ai = self.alpha[i] * gk[i];
            let wi = w[i] * gk[i];
            for j in 0..d {
                // dk_i/du_j = -g_i (u_j - x_ij) / l_j^2
                let dk = -(u[j] - self.x[i][j]) * self.inv_ls2[j];
                dmean[j] += ai * dk;
                dvar[j] -= 2.0 * wi * dk;
            }
        }
        if var_raw <= 0.0 {
            dvar.iter_mut().for_each(|x| *x = 0.0);
        }
        (mean, var_raw.max(0.0))
    }

    /// Means and variances at many points; the `L^{-1} K_*` product runs as one GEMM.
    pub fn predict_batch(&self, us: &[Vec<f64>]) -> Vec<(f64, f64)> {
        let n = self.n();
        let mut out = Vec::with_capacity(us.len());
        for chunk in us.chunks(256) {
            let ks = DMatrix::from_fn(n, chunk.len(), |i, j| {
                self.hyper.outputscale
                    * self
                        .kernel
                        .eval(sqdist(&chunk[j], &self.x[i], &self.inv_ls2))
                        .0
            });
            let v = &self.linv * &ks;
            for j in 0..chunk.len() {
                let mean = self.hyper.mean + ks.column(j).dot(&self.alpha);
                let var = (self.hyper.outputscale - v.column(j).norm_squared()).max(0.0);
                out.push((mean, var));
            }
        }
        out
    }

    /// Add one observation `(u, y)` with noise variance `noise` without refitting, by extending
    /// `L^{-1}` by one row in O(n^2). With `y` = the current posterior mean this is the Kriging
    /// believer: the mean is unchanged, the variance around `u` collapses.
    pub fn condition_on(&mut self, u: &[f64], y: f64, noise: f64) {
        let n = self.n();
        let k: Vec<f64> = self
            .x
            .iter()
            .map(|xi| self.hyper.outputscale * self.kernel.eval(sqdist(u, xi, &self.inv_ls2)).0)
            .collect();
        let l = self.linv_mul(&k);
        let kss = self.hyper.outputscale + noise;
        // Schur complement; never below a small fraction of the added noise so that a point on top
        // of an existing one stays a well-conditioned (if strongly correlated) observation.
        let d2 = (kss - l.iter().map(|a| a * a).sum::<f64>())
            .max(1e-10 * self.hyper.outputscale)
            .max(0.5 * noise);
        let dd = d2.sqrt();
        let w = self.linv_t_mul(&l);
        let mut linv = DMatrix::<f64>::zeros(n + 1, n + 1);
        linv.view_mut((0, 0), (n, n)).copy_from(&self.linv);
        for j in 0..n {
            linv[(n, j)] = -w[j] / dd;
        }
        linv[(n, n)] = 1.0 / dd;
        self.lt = linv.transpose();
        self.linv = linv;
        self.x.push(u.to_vec());
        self.y.push(y);
        self.diag_noise.push(noise);
        self.update_alpha();
    }
}

#[inline]
fn sqdist(a: &[f64], b: &[f64], inv_ls2: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .zip(inv_ls2)
        .map(|((x, y), w)| (x - y) * (x - y) * w)
        .sum()
}

/// A fitting problem in unit-cube / standardized units, with the pairwise squared differences
/// precomputed once for all L-BFGS evaluations.
pub struct MllProblem {
    kernel: Kernel,
    n: usize,
    d: usize,
    y: Vec<f64>,
    known_noise: Vec<f64>,
    /// For each pair `a > b` (row-major lower triangle), `d` squared coordinate differences.
    diffs2: Vec<f64>,
    ls_prior: LogNormalPrior,
    os_prior: LogNormalPrior,
    noise_prior: LogNormalPrior,
    mean_prior_sigma: f64,
    prior_on_value: bool,
    learn_outputscale: bool,
}

impl MllProblem {
    pub fn new(
        kernel: Kernel,
        x: &[Vec<f64>],
        y: &[f64],
        known_noise: &[f64],
        config: &GpConfig,
    ) -> Self {
        let n = x.len();
        let d = x.first().map_or(0, |v| v.len());
        let mut diffs2 = Vec::with_capacity(n * n.saturating_sub(1) / 2 * d);
        for a in 0..n {
            for b in 0..a {
                for (xa, xb) in x[a].iter().zip(&x[b]) {
                    let t = xa - xb;
                    diffs2.push(t * t);
                }
            }
        }
        Self {
            kernel,
            n,
            d,
            y: y.to_vec(),
            known_noise: known_noise.to_vec(),
            diffs2,
            ls_prior: config.ls_prior(d),
            os_prior: config.outputscale_prior,
            noise_prior: config.noise_prior,
            mean_prior_sigma: config.mean_prior_sigma,
            prior_on_value: config.prior_on_value,
            learn_outputscale: config.learn_outputscale,
        }
    }

    /// Number of parameters: `d` log-lengthscales, log-outputscale, log-noise, mean.
    pub fn n_params(&self) -> usize {
        self.d + 3
    }

    /// The kernel matrix at `theta` (noise on the diagonal), the kernel's radial derivative
    /// times the output scale for each pair `a > b` (row-major lower triangle), and the inverse
    /// squared lengthscales.
    fn kernel_matrix(&self, theta: &[f64]) -> (DMatrix<f64>, Vec<f64>, Vec<f64>) {
        let (n, d) = (self.n, self.d);
        let inv_ls2: Vec<f64> = theta[..d].iter().map(|u| (-2.0 * u).exp()).collect();
        let os = theta[d].exp();
        let noise = theta[d + 1].exp();
        let mut k = DMatrix::<f64>::zeros(n, n);
        let mut gmat = vec![0.0; n * n.saturating_sub(1) / 2];
        let mut p = 0;
        for a in 0..n {
            for b in 0..a {
                let dd = &self.diffs2[p * d..(p + 1) * d];
                let r2: f64 = dd.iter().zip(&inv_ls2).map(|(x, w)| x * w).sum();
                let (kv, g) = self.kernel.eval(r2);
                k[(a, b)] = os * kv;
                k[(b, a)] = os * kv;
                gmat[p] = os * g;
                p += 1;
            }
            k[(a, a)] = os + noise + self.known_noise[a];
        }
        (k, gmat, inv_ls2)
    }

    /// Log marginal likelihood plus log prior at `theta = [ln l_1..ln l_d, ln s2, ln noise, m]`,
    /// and its gradient. Returns `-inf` if the kernel matrix cannot be factored.
    ///
    /// `dL/dtheta = 1/2 tr((alpha alpha^T - K^{-1}) dK/dtheta)`, `dL/dm = 1^T alpha`.
    pub fn log_posterior(&self, theta: &[f64], grad: &mut [f64]) -> f64 {
        let (n, d) = (self.n, self.d);
        let (k, gmat, inv_ls2) = self.kernel_matrix(theta);
        let os = theta[d].exp();
        let noise = theta[d + 1].exp();
        let mean = theta[d + 2];
        let Ok((ch, _)) = robust_cholesky(&k) else {
            return f64::NEG_INFINITY;
        };
        let r = DVector::from_iterator(n, self.y.iter().map(|v| v - mean));
        let l = ch.unpack();
        let logdet: f64 = (0..n).map(|i| l[(i, i)].ln()).sum::<f64>() * 2.0;
        let linv = lower_triangular_inverse(&l);
        let linv_t = linv.transpose();
        let alpha = &linv_t * (&linv * &r);
        let kinv = &linv_t * &linv;
        let lml = -0.5 * r.dot(&alpha) - 0.5 * logdet - 0.5 * n as f64 * LN_2PI;

        grad.iter_mut().for_each(|g| *g = 0.0);
        let mut p = 0;
        let mut os_acc = 0.0;
        for a in 0..n {
            for b in 0..a {
                let w = alpha[a] * alpha[b] - kinv[(a, b)];
                let dd = &self.diffs2[p * d..(p + 1) * d];
                let wg = w * gmat[p];
                for j in 0..d {
                    grad[j] += wg * dd[j] * inv_ls2[j];
                }
                os_acc += 2.0 * w * k[(a, b)];
                p += 1;
            }
        }
        let trace_w: f64 = (0..n).map(|a| alpha[a] * alpha[a] - kinv[(a, a)]).sum();
        grad[d] = 0.5 * (os_acc + os * trace_w);
        grad[d + 1] = 0.5 * noise * trace_w;
        grad[d + 2] = alpha.sum();

        lml + self.log_prior(theta, Some(grad))
    }

    /// The log prior of `theta`; with `grad`, its gradient is added there (and the output
    /// scale's entry zeroed when it is not learned).
    fn log_prior(&self, theta: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let d = self.d;
        let mut grad = grad;
        let mut add = |j: usize, v: f64| {
            if let Some(g) = grad.as_deref_mut() {
                g[j] += v;
            }
        };
        // density on the value: ln p(e^u) = ln q(u) - u
        let jac = if self.prior_on_value { 1.0 } else { 0.0 };
        let mut lp_sum = 0.0;
        for (j, &t) in theta[..d].iter().enumerate() {
            let (lp, dlp) = self.ls_prior.log_density(t);
            lp_sum += lp - jac * t;
            add(j, dlp - jac);
        }
        if self.learn_outputscale {
            let (lp, dlp) = self.os_prior.log_density(theta[d]);
            lp_sum += lp - jac * theta[d];
            add(d, dlp - jac);
        }
        let (lp, dlp) = self.noise_prior.log_density(theta[d + 1]);
        lp_sum += lp - jac * theta[d + 1];
        add(d + 1, dlp - jac);
        let z = theta[d + 2] / self.mean_prior_sigma;
        lp_sum += -0.5 * z * z;
        add(d + 2, -z / self.mean_prior_sigma);
        if !self.learn_outputscale
            && let Some(g) = grad
        {
            g[d] = 0.0;
        }
        lp_sum
    }

    /// [`Self::log_posterior`] without the gradient (one Cholesky solve instead of an
    /// inverse): what the slice sampler of [`Gp::sample_posteriors`] evaluates.
    pub fn log_posterior_value(&self, theta: &[f64]) -> f64 {
        let n = self.n;
        let (k, _, _) = self.kernel_matrix(theta);
        let mean = theta[self.d + 2];
        let Ok((ch, _)) = robust_cholesky(&k) else {
            return f64::NEG_INFINITY;
        };
        let r = DVector::from_iterator(n, self.y.iter().map(|v| v - mean));
        let logdet: f64 = ch.l_dirty().diagonal().iter().map(|v| v.ln()).sum::<f64>() * 2.0;
        let alpha = ch.solve(&r);
        let lml = -0.5 * r.dot(&alpha) - 0.5 * logdet - 0.5 * n as f64 * LN_2PI;
        let v = lml + self.log_prior(theta, None);
        if v.is_finite() { v } else { f64::NEG_INFINITY }
    }

    fn bounds(&self, c: &GpConfig) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![c.lengthscale_bounds.0.ln(); self.d];
        let mut hi = vec![c.lengthscale_bounds.1.ln(); self.d];
        if c.learn_outputscale {
            lo.push(c.outputscale_bounds.0.ln());
            hi.push(c.outputscale_bounds.1.ln());
        } else {
            lo.push(0.0);
            hi.push(0.0);
        }
        lo.push(c.noise_bounds.0.ln());
        hi.push(c.noise_bounds.1.ln());
        lo.push(-10.0);
        hi.push(10.0);
        (lo, hi)
    }
}

pub fn hyper_to_theta(h: &GpHyper) -> Vec<f64> {
    let mut t: Vec<f64> = h.lengthscales.iter().map(|l| l.ln()).collect();
    t.push(h.outputscale.ln());
    t.push(h.noise.ln());
    t.push(h.mean);
    t
}

pub fn theta_to_hyper(t: &[f64]) -> GpHyper {
    let d = t.len() - 3;
    GpHyper {
        lengthscales: t[..d].iter().map(|u| u.exp()).collect(),
        outputscale: t[d].exp(),
        noise: t[d + 1].exp(),
        mean: t[d + 2],
    }
}

/// One MAP run in value coordinates (see [`FitSpace::Value`]): the positive parameters
/// (lengthscales, output scale, noise; all but the last entry of `theta`) are optimized as
/// `p = exp(theta)` within `[exp(lo), exp(hi)]`, the objective is `-log posterior / n` with
/// SciPy's default tolerances (gtol 1e-5, ftol 2.2e-9). Returns `(-log posterior, theta)`.
fn fit_in_value_space(
    prob: &MllProblem,
    theta0: &[f64],
    lo: &[f64],
    hi: &[f64],
    max_iters: usize,
) -> (f64, Vec<f64>) {
    let m = theta0.len();
    let pos = |i: usize| i + 1 < m;
    let to_p = |t: &[f64]| -> Vec<f64> {
        (0..m)
            .map(|i| if pos(i) { t[i].exp() } else { t[i] })
            .collect()
    };
    let nf = prob.n.max(1) as f64;
    let opts = LbfgsOptions {
        max_iters: max_iters.max(1000),
        pgtol: 1e-5,
        ftol: 2.2e-9,
        memory: 10,
        unit_first_step: true,
    };
    let mut theta = vec![0.0; m];
    let res = minimize_box(
        |p, g| {
            for i in 0..m {
                theta[i] = if pos(i) { p[i].ln() } else { p[i] };
            }
            let v = prob.log_posterior(&theta, g);
            for i in 0..m {
                g[i] = if pos(i) { -g[i] / p[i] } else { -g[i] } / nf;
            }
            -v / nf
        },
        &to_p(theta0),
        &to_p(lo),
        &to_p(hi),
        &opts,
    );
    let t = (0..m)
        .map(|i| if pos(i) { res.x[i].ln() } else { res.x[i] })
        .collect();
    (res.f * nf, t)
}

/// MAP hyperparameters for standardized data in the unit cube.
///
/// Starts: the warm start (previous fit of the study) if any; the prior mode (skipped when a
/// warm start exists and the fit set exceeds `restart_max_points`); and `config.restarts` prior
/// samples while the fit set is small. If every start fails (kernel
/// matrix never factorizable, non-finite objective) another `restarts` prior samples are tried;
/// only then an error is returned.
pub fn fit_hyper(
    x: &[Vec<f64>],
    y: &[f64],
    known_noise: &[f64],
    config: &GpConfig,
    warm: Option<&GpHyper>,
    rng: &mut ChaCha8Rng,
) -> Result<GpHyper> {
    let n = x.len();
    if n == 0 {
        return Err(BoError::NoObservations);
    }
    let d = x[0].len();
    // Fit on a random subset when there are many observations (see `max_fit_points`).
    let (xs, ys, ns): (Vec<Vec<f64>>, Vec<f64>, Vec<f64>) = if n > config.max_fit_points.max(2) {
        let mut idx: Vec<usize> = (0..n).collect();
        for i in 0..config.max_fit_points {
            let j = rng.random_range(i..n);
            idx.swap(i, j);
        }
        let mut sel = idx[..config.max_fit_points].to_vec();
        sel.sort_unstable();
        (
            sel.iter().map(|&i| x[i].clone()).collect(),
            sel.iter().map(|&i| y[i]).collect(),
            sel.iter().map(|&i| known_noise[i]).collect(),
        )
    } else {
        (x.to_vec(), y.to_vec(), known_noise.to_vec())
    };
    let prob = MllProblem::new(config.kernel, &xs, &ys, &ns, config);
    let (lo, hi) = prob.bounds(config);
    let ls_prior = config.ls_prior(d);
    let clamp = |t: Vec<f64>| -> Vec<f64> {
        t.iter()
            .enumerate()
            .map(|(i, v)| v.clamp(lo[i], hi[i]))
            .collect()
    };
    let mode = {
        let mut t = vec![config.log_mode(ls_prior); d];
        t.push(config.log_mode(config.outputscale_prior));
        t.push(config.log_mode(config.noise_prior));
        t.push(0.0);
        clamp(t)
    };
    let sample = |rng: &mut ChaCha8Rng| -> Vec<f64> {
        let std = Normal::new(0.0, 1.0).expect("unit normal");
        let mut t: Vec<f64> = (0..d)
            .map(|_| ls_prior.mu + ls_prior.sigma * std.sample(rng))
            .collect();
        t.push(config.outputscale_prior.mu + config.outputscale_prior.sigma * std.sample(rng));
        t.push(config.noise_prior.mu + config.noise_prior.sigma * std.sample(rng));
        t.push(0.0);
        clamp(t)
    };
    let mut starts = Vec::new();
    let warm = if config.warm_start_small || xs.len() > config.restart_max_points {
        warm
    } else {
        None
    };
    if let Some(w) = warm
        && w.lengthscales.len() == d
        && hyper_to_theta(w).iter().all(|v| v.is_finite())
    {
        starts.push(clamp(hyper_to_theta(w)));
    }
    // With many points the warm start alone suffices (and halves the fit cost).
    if starts.is_empty() || xs.len() <= config.restart_max_points {
        starts.push(mode);
    }
    if xs.len() <= config.restart_max_points {
        for _ in 0..config.restarts {
            starts.push(sample(rng));
        }
    }
    let opts = LbfgsOptions {
        max_iters: config.max_iters,
        pgtol: 1e-5,
        ftol: 1e-9,
        memory: 10,
        unit_first_step: false,
    };
    let mut best: Option<(f64, Vec<f64>)> = None;
    let run = |t0: &[f64], best: &mut Option<(f64, Vec<f64>)>| {
        let log_fit = |t0: &[f64]| {
            let res = minimize_box(
                |t, g| {
                    let v = prob.log_posterior(t, g);
                    g.iter_mut().for_each(|x| *x = -*x);
                    -v
                },
                t0,
                &lo,
                &hi,
                &opts,
            );
            (res.f, res.x)
        };
        let (f, t) = match config.fit_space {
            FitSpace::Log => log_fit(t0),
            // The value-space path picks the basin as BoTorch's would; with a noise variance
            // near 1e-5 the value coordinates are so ill-conditioned that the Armijo search
            // can stall short of the optimum (the relative-decrease test fires), so a log-space
            // run from where it stopped finishes the job.
            FitSpace::Value => {
                let (_, tv) = fit_in_value_space(&prob, t0, &lo, &hi, config.max_iters);
                log_fit(&tv)
            }
        };
        if f.is_finite() && best.as_ref().is_none_or(|(bf, _)| f < *bf) {
            *best = Some((f, t));
        }
    };
    for s in &starts {
        run(s, &mut best);
    }
    if best.is_none() {
        for _ in 0..config.restarts.max(3) {
            let s = sample(rng);
            run(&s, &mut best);
        }
    }
    match best {
        Some((_, t)) => Ok(theta_to_hyper(&t)),
        None => Err(BoError::NotPositiveDefinite {
            n: xs.len(),
            jitter: f64::NAN,
        }),
    }
}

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
        crate::optimizer::validate_bounds(bounds)?;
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
            xu.push(crate::optimizer::to_unit(bounds, xi)?);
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

    /// Latent posterior mean and variance of `J` at a design in the caller's units (see
    /// [`Gp::to_caller_units`]).
    pub fn predict(&self, x: &[f64]) -> Result<(f64, f64)> {
        let u = crate::optimizer::to_unit(&self.bounds, x)?;
        let (m, v) = self.posterior.predict(&u);
        Ok(self.to_caller_units(m, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hyper(ls: Vec<f64>, os: f64, noise: f64, mean: f64) -> GpHyper {
        GpHyper {
            lengthscales: ls,
            outputscale: os,
            noise,
            mean,
        }
    }

    /// Two training points, closed-form 2x2 inverse: mean and variance by hand.
    #[test]
    fn posterior_matches_hand_computation() {
        for kernel in [Kernel::Rbf, Kernel::Matern52] {
            let (ls, os, nz, m) = (0.3, 1.7, 0.01, 0.2);
            let x = vec![vec![0.1], vec![0.5]];
            let y = vec![1.0, -0.5];
            let kf = |a: f64, b: f64| {
                let r = (a - b).abs() / ls;
                match kernel {
                    Kernel::Rbf => os * (-0.5 * r * r).exp(),
                    Kernel::Matern52 => {
                        os * (1.0 + 5f64.sqrt() * r + 5.0 * r * r / 3.0) * (-5f64.sqrt() * r).exp()
                    }
                }
            };
            let (k11, k12, k22) = (kf(0.1, 0.1) + nz, kf(0.1, 0.5), kf(0.5, 0.5) + nz);
            let det = k11 * k22 - k12 * k12;
            let (i11, i12, i22) = (k22 / det, -k12 / det, k11 / det);
            let (r1, r2) = (y[0] - m, y[1] - m);
            let xs = 0.3;
            let (ks1, ks2) = (kf(xs, 0.1), kf(xs, 0.5));
            let mean = m + ks1 * (i11 * r1 + i12 * r2) + ks2 * (i12 * r1 + i22 * r2);
            let var = os - (ks1 * (i11 * ks1 + i12 * ks2) + ks2 * (i12 * ks1 + i22 * ks2));
            let p = Posterior::new(
                kernel,
                hyper(vec![ls], os, nz, m),
                x.clone(),
                y.clone(),
                &[0.0, 0.0],
            )
            .unwrap();
            let (pm, pv) = p.predict(&[xs]);
            assert!((pm - mean).abs() < 1e-9, "{kernel:?} mean {pm} vs {mean}");
            assert!((pv - var).abs() < 1e-9, "{kernel:?} var {pv} vs {var}");
            let b = p.predict_batch(&[vec![xs]]);
            assert!((b[0].0 - mean).abs() < 1e-9 && (b[0].1 - var).abs() < 1e-9);
            // known noise on the second point enters the diagonal only
            let p2 = Posterior::new(
                kernel,
                hyper(vec![ls], os, nz, m),
                x.clone(),
                y.clone(),
                &[0.0, 0.04],
            )
            .unwrap();
            let k22b = k22 + 0.04;
            let det = k11 * k22b - k12 * k12;
            let (i11, i12, i22) = (k22b / det, -k12 / det, k11 / det);
            let mean = m + ks1 * (i11 * r1 + i12 * r2) + ks2 * (i12 * r1 + i22 * r2);
            assert!((p2.predict(&[xs]).0 - mean).abs() < 1e-9);
            // rank-one extension equals conditioning from scratch
            let mut p3 = Posterior::new(
                kernel,
                hyper(vec![ls], os, nz, m),
                vec![x[0].clone()],
                vec![y[0]],
                &[0.0],
            )
            .unwrap();
            p3.condition_on(&x[1], y[1], nz);
            let (a, b) = (p3.predict(&[xs]), p.predict(&[xs]));
            assert!((a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12);
        }
    }

    #[test]
    fn prediction_gradients_match_finite_differences() {
        let x: Vec<Vec<f64>> = vec![
            vec![0.1, 0.2],
            vec![0.5, 0.9],
            vec![0.8, 0.3],
            vec![0.4, 0.4],
        ];
        let y = vec![0.3, -1.0, 0.8, 0.1];
        for kernel in [Kernel::Rbf, Kernel::Matern52] {
            let p = Posterior::new(
                kernel,
                hyper(vec![0.3, 0.5], 1.2, 0.05, 0.1),
                x.clone(),
                y.clone(),
                &[0.0; 4],
            )
            .unwrap();
            let u = [0.33, 0.61];
            let (mut dm, mut dv) = ([0.0; 2], [0.0; 2]);
            p.predict_with_grad(&u, &mut dm, &mut dv);
            for j in 0..2 {
                let h = 1e-6;
                let mut up = u;
                let mut um = u;
                up[j] += h;
                um[j] -= h;
                let (mp, vp) = p.predict(&up);
                let (mm, vm) = p.predict(&um);
                assert!((dm[j] - (mp - mm) / (2.0 * h)).abs() < 1e-6);
                assert!((dv[j] - (vp - vm) / (2.0 * h)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn marginal_likelihood_gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<Vec<f64>> = (0..12)
            .map(|_| {
                vec![
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                    rng.random::<f64>(),
                ]
            })
            .collect();
        let y: Vec<f64> = x.iter().map(|v| (3.0 * v[0]).sin() + v[1] * v[2]).collect();
        let known: Vec<f64> = (0..12)
            .map(|i| if i % 3 == 0 { 0.02 } else { 0.0 })
            .collect();
        for kernel in [Kernel::Rbf, Kernel::Matern52] {
            let prob = MllProblem::new(kernel, &x, &y, &known, &GpConfig::default());
            let theta = vec![-1.0, -0.3, 0.4, 0.2, -3.0, 0.15];
            let mut g = vec![0.0; 6];
            let v = prob.log_posterior(&theta, &mut g);
            // the sampler's value-only path is the same function
            let vv = prob.log_posterior_value(&theta);
            assert!((v - vv).abs() < 1e-9 * v.abs().max(1.0), "{v} vs {vv}");
            let mut scratch = vec![0.0; 6];
            for i in 0..6 {
                let h = 1e-5;
                let mut tp = theta.clone();
                let mut tm = theta.clone();
                tp[i] += h;
                tm[i] -= h;
                let fd = (prob.log_posterior(&tp, &mut scratch)
                    - prob.log_posterior(&tm, &mut scratch))
                    / (2.0 * h);
                assert!(
                    (g[i] - fd).abs() < 1e-6 * fd.abs().max(1.0),
                    "{kernel:?} param {i}: {} vs {fd}",
                    g[i]
                );
            }
        }
    }

    /// Draw from a GP with known lengthscale and noise, then fit: the MAP estimates must land
    /// near the truth.
    #[test]
    fn hyperparameter_recovery_from_a_gp_draw() {
        let (ls_true, os_true, noise_true): (f64, f64, f64) = (0.2, 1.0, 0.01);
        let sob = crate::sobol::Sobol::new(1, 11).unwrap();
        let x: Vec<Vec<f64>> = sob.points(0, 120);
        let n = x.len();
        let mut k = DMatrix::<f64>::zeros(n, n);
        for a in 0..n {
            for b in 0..n {
                let r2 = (x[a][0] - x[b][0]).powi(2) / (ls_true * ls_true);
                k[(a, b)] = os_true * Kernel::Matern52.eval(r2).0;
            }
            k[(a, a)] += 1e-9;
        }
        let l = Cholesky::new(k).unwrap().unpack();
        let mut ests = Vec::new();
        for seed in 0..3u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
            let std = Normal::new(0.0, 1.0).unwrap();
            let z = DVector::from_iterator(n, (0..n).map(|_| std.sample(&mut rng)));
            let f = &l * z;
            let y: Vec<f64> = (0..n)
                .map(|i| f[i] + noise_true.sqrt() * std.sample(&mut rng))
                .collect();
            // fit on raw values (no standardization) with a permissive config
            let cfg = GpConfig {
                max_fit_points: 200,
                ..GpConfig::default()
            };
            let h = fit_hyper(&x, &y, &vec![0.0; n], &cfg, None, &mut rng).unwrap();
            ests.push(h);
        }
        let med = |mut v: Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let ls = med(ests.iter().map(|h| h.lengthscales[0]).collect());
        let nz = med(ests.iter().map(|h| h.noise).collect());
        assert!(
            (ls / ls_true - 1.0).abs() < 0.35,
            "lengthscale {ls} vs {ls_true}"
        );
        assert!(
            (nz / noise_true).ln().abs() < 0.7,
            "noise {nz} vs {noise_true}"
        );
    }

    /// The value-space path (BoTorch's) and the log-space path optimize the same MAP objective:
    /// from the prior mode on a smooth 2D problem they must reach (nearly) the same optimum.
    /// (Without the log-space finish the value-space run stopped at 40.36 vs 41.26 here, with a
    /// mean gradient of -2.5.)
    #[test]
    fn value_space_fit_reaches_the_same_map() {
        let sob = crate::sobol::Sobol::new(2, 5).unwrap();
        let x: Vec<Vec<f64>> = sob.points(0, 25);
        let y: Vec<f64> = x.iter().map(|v| (4.0 * v[0]).sin() + 0.3 * v[1]).collect();
        let (m, sd) = standardization(&y);
        let ys: Vec<f64> = y.iter().map(|v| (v - m) / sd).collect();
        let zeros = vec![0.0; x.len()];
        let mut lp = Vec::new();
        for fit_space in [FitSpace::Log, FitSpace::Value] {
            let cfg = GpConfig {
                restarts: 0,
                fit_space,
                ..GpConfig::botorch()
            };
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let h = fit_hyper(&x, &ys, &zeros, &cfg, None, &mut rng).unwrap();
            let prob = MllProblem::new(cfg.kernel, &x, &ys, &zeros, &cfg);
            let mut g = vec![0.0; prob.n_params()];
            lp.push(prob.log_posterior(&hyper_to_theta(&h), &mut g));
            assert!(h.lengthscales.iter().all(|l| l.is_finite() && *l > 0.0));
        }
        assert!(
            (lp[0] - lp[1]).abs() < 1e-3 * lp[0].abs().max(1.0),
            "log posterior log-space {} vs value-space {}",
            lp[0],
            lp[1]
        );
    }

    #[test]
    fn hyperparameter_samples_spread_around_the_map_and_are_seeded() {
        let bounds = [(0.0, 1.0), (0.0, 1.0)];
        let sob = crate::sobol::Sobol::new(2, 3).unwrap();
        let x: Vec<Vec<f64>> = sob.points(0, 10);
        let y: Vec<f64> = x.iter().map(|v| (5.0 * v[0]).sin() + 0.2 * v[1]).collect();
        let cfg = GpConfig {
            hyper_samples: 12,
            ..GpConfig::default()
        };
        let gp = Gp::fit(&bounds, &x, &y, None, &cfg, None, 1).unwrap();
        let a = gp.sample_posteriors(&cfg, 5);
        assert_eq!(a.len(), 12);
        // ten points leave the lengthscales uncertain: the samples differ from each other
        let ls0: Vec<f64> = a.iter().map(|p| p.hyper().lengthscales[0]).collect();
        let (lo, hi) = ls0
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
        assert!(hi / lo > 1.2, "lengthscale samples {ls0:?}");
        for p in &a {
            assert_eq!(p.n(), 10);
            let (m, v) = p.predict(&[0.3, 0.7]);
            assert!(m.is_finite() && v.is_finite() && v >= 0.0);
        }
        // seeded: the same seed gives the same draws, another seed other draws
        let again = gp.sample_posteriors(&cfg, 5);
        assert!(a.iter().zip(&again).all(|(p, q)| p.hyper() == q.hyper()));
        let other = gp.sample_posteriors(&cfg, 6);
        assert!(a.iter().zip(&other).any(|(p, q)| p.hyper() != q.hyper()));
        // off, or above mcmc_max_points: none
        let off = GpConfig::default();
        assert!(gp.sample_posteriors(&off, 5).is_empty());
        let few = GpConfig {
            mcmc_max_points: 9,
            ..cfg.clone()
        };
        assert!(gp.sample_posteriors(&few, 5).is_empty());
    }

    #[test]
    fn degenerate_data_fits_without_nan() {
        let bounds = [(0.0, 1.0), (-2.0, 2.0)];
        let cfg = GpConfig::default();
        // one observation
        let gp = Gp::fit(&bounds, &[vec![0.5, 0.0]], &[3.0], None, &cfg, None, 1).unwrap();
        let (m, v) = gp.predict(&[0.2, 1.0]).unwrap();
        assert!(m.is_finite() && v.is_finite() && v >= 0.0);
        // duplicates and constant values
        let x = vec![vec![0.5, 0.0]; 6];
        let gp = Gp::fit(&bounds, &x, &[2.0; 6], None, &cfg, None, 1).unwrap();
        let (m, v) = gp.predict(&[0.5, 0.0]).unwrap();
        assert!((m - 2.0).abs() < 1e-6 && v.is_finite());
        // NaN rejected, out of bounds rejected
        assert!(matches!(
            Gp::fit(&bounds, &[vec![0.5, 0.0]], &[f64::NAN], None, &cfg, None, 1),
            Err(BoError::NonFiniteObjective { .. })
        ));
        assert!(matches!(
            Gp::fit(&bounds, &[vec![1.5, 0.0]], &[1.0], None, &cfg, None, 1),
            Err(BoError::DesignOutOfBounds { .. })
        ));
        assert!(matches!(
            Gp::fit(&bounds, &[vec![0.5]], &[1.0], None, &cfg, None, 1),
            Err(BoError::DimensionMismatch { .. })
        ));
    }

    /// With the output warp the GP still answers in the caller's units: at the observations it
    /// predicts them to within the learned noise, a skewed sample gets a power below 1, and
    /// known noise variances come out finite and positive through the warp.
    #[test]
    fn warped_fit_answers_in_the_callers_units() {
        let bounds = [(0.0, 2.0)];
        let x: Vec<Vec<f64>> = (0..12).map(|i| vec![2.0 * i as f64 / 11.0]).collect();
        // A long upper tail, like a cost of transport with a few stumbling designs.
        let y: Vec<f64> = x
            .iter()
            .map(|v| 10.0 + (3.0 * (v[0] - 1.3)).powi(4))
            .collect();
        let cfg = GpConfig::default();
        assert_eq!(cfg.output_warp, OutputWarp::YeoJohnson);
        let gp = Gp::fit(&bounds, &x, &y, None, &cfg, None, 3).unwrap();
        let w = gp.warp().expect("warped");
        assert!(w.lambda < 1.0, "{w:?}");
        for (xi, yi) in x.iter().zip(&y) {
            let (m, v) = gp.predict(xi).unwrap();
            // (the learned noise keeps it from exact interpolation; warped units would be O(1))
            assert!((m - yi).abs() < 0.05 * yi.abs(), "{xi:?}: {m} vs {yi}");
            assert!(v.is_finite() && v >= 0.0);
        }
        // Far outside the data the prediction stays finite.
        let (m, v) = gp.predict(&[2.0]).unwrap();
        assert!(m.is_finite() && v.is_finite());
        // Known noise goes through the warp's slope.
        let nv = vec![0.05; y.len()];
        let gp = Gp::fit(&bounds, &x, &y, Some(&nv), &cfg, None, 3).unwrap();
        assert!(gp.known_noise.iter().all(|n| n.is_finite() && *n > 0.0));
        let plain = GpConfig {
            output_warp: OutputWarp::None,
            ..GpConfig::default()
        };
        let gp0 = Gp::fit(&bounds, &x, &y, None, &plain, None, 3).unwrap();
        assert!(gp0.warp().is_none());
    }
}
