//! MAP fitting of the hyperparameters: the log marginal likelihood plus priors with its
//! gradient, the parameter maps, and the multi-start L-BFGS fit.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::kernel::{FitSpace, GpConfig, GpHyper, Kernel, LogNormalPrior};
use super::linalg::{lower_triangular_inverse, robust_cholesky};
use crate::error::{BoError, Result};
use crate::lbfgs::{LbfgsOptions, minimize_box};

const LN_2PI: f64 = 1.837_877_066_409_345_5;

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
    /// inverse): what the slice sampler of
    /// [`Gp::sample_posteriors`](super::Gp::sample_posteriors) evaluates.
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

    pub(super) fn bounds(&self, c: &GpConfig) -> (Vec<f64>, Vec<f64>) {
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
