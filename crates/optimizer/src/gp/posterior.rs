//! The exact GP posterior for fixed hyperparameters: prediction, gradients, batches and
//! rank-one conditioning.

use nalgebra::{DMatrix, DVector};

use super::kernel::{GpHyper, Kernel};
use super::linalg::{lower_triangular_inverse, robust_cholesky};
use crate::error::{BoError, Result};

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

    /// Leave-one-out predictive mean and variance of every training target, in closed form
    /// (Rasmussen & Williams, *Gaussian Processes for Machine Learning*, eq. 5.12): with
    /// `K^{-1} = L^{-T} L^{-1}`, point i held out is predicted at `y_i - alpha_i / [K^{-1}]_ii`
    /// with variance `1 / [K^{-1}]_ii` (its noise included). O(n^2) from the stored factor;
    /// the hyperparameters are those fitted on all points, as usual for this check.
    pub fn loo(&self) -> Vec<(f64, f64)> {
        let n = self.n();
        let ls = self.linv.as_slice();
        (0..n)
            .map(|i| {
                // column i of the lower-triangular L^{-1}: rows i..n
                let kinv_ii: f64 = ls[i * n + i..(i + 1) * n].iter().map(|v| v * v).sum();
                let var = 1.0 / kinv_ii;
                (self.y[i] - self.alpha[i] * var, var)
            })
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
