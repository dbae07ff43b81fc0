//! Dense linear algebra for the GP: a jittered Cholesky factor and a fast lower-triangular
//! inverse.

use nalgebra::{Cholesky, DMatrix, Dyn};

use crate::error::{BoError, Result};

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
