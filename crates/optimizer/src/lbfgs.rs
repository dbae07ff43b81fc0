//! Projected L-BFGS for box-constrained smooth minimization.
//!
//! One routine serves both the GP hyperparameter fit (box on the log-parameters) and the
//! acquisition optimizer (the unit cube). It is the "projected quasi-Newton" simplification of
//! L-BFGS-B: variables at a bound with the gradient pushing outward are frozen for the step, the
//! two-loop recursion works on the rest, and an Armijo backtracking search runs along the
//! projected path. That keeps it short and robust; the Cauchy-point machinery of full L-BFGS-B
//! buys little at the dimensions used here (<= 10 variables).

/// Stopping rules and memory size.
#[derive(Debug, Clone, Copy)]
pub struct LbfgsOptions {
    pub memory: usize,
    pub max_iters: usize,
    /// Stop when the projected gradient's largest component is below this.
    pub pgtol: f64,
    /// Stop when the relative decrease of f in one iteration is below this.
    pub ftol: f64,
    /// First step (no curvature yet): `false` moves at most 0.1 in the largest coordinate (a
    /// cautious step for log-parameters and the unit cube); `true` takes a step of unit
    /// Euclidean length along the steepest descent, as SciPy's L-BFGS-B does (used to mirror
    /// BoTorch's hyperparameter fit, see `gp::FitSpace::Value`).
    pub unit_first_step: bool,
}

impl Default for LbfgsOptions {
    fn default() -> Self {
        Self {
            memory: 10,
            max_iters: 100,
            pgtol: 1e-6,
            ftol: 1e-10,
            unit_first_step: false,
        }
    }
}

/// Outcome of one minimization.
#[derive(Debug, Clone)]
pub struct LbfgsResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub iters: usize,
    pub evals: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimize `f` over the box `[lo, hi]` from `x0`. `f(x, grad)` returns the value and writes the
/// gradient. A non-finite value is treated as "step too long" and backtracked from; if `f(x0)` is
/// not finite the result carries `f = inf` and the caller decides.
pub fn minimize_box<F>(
    mut f: F,
    x0: &[f64],
    lo: &[f64],
    hi: &[f64],
    opts: &LbfgsOptions,
) -> LbfgsResult
where
    F: FnMut(&[f64], &mut [f64]) -> f64,
{
    let n = x0.len();
    let project = |x: &mut [f64]| {
        for i in 0..n {
            x[i] = x[i].clamp(lo[i], hi[i]);
        }
    };
    let mut x = x0.to_vec();
    project(&mut x);
    let mut g = vec![0.0; n];
    let mut fx = f(&x, &mut g);
    let mut evals = 1;
    if !fx.is_finite() || g.iter().any(|v| !v.is_finite()) {
        return LbfgsResult {
            x,
            f: f64::INFINITY,
            iters: 0,
            evals,
        };
    }
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let mut xn = vec![0.0; n];
    let mut gn = vec![0.0; n];
    let mut iters = 0;
    while iters < opts.max_iters {
        iters += 1;
        // Free variables: not at a bound with the gradient pointing out of the box.
        let free: Vec<bool> = (0..n)
            .map(|i| !((x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0)))
            .collect();
        let pg = (0..n)
            .map(|i| if free[i] { g[i].abs() } else { 0.0 })
            .fold(0.0, f64::max);
        if pg < opts.pgtol {
            break;
        }
        let q0: Vec<f64> = (0..n).map(|i| if free[i] { g[i] } else { 0.0 }).collect();
        let mut d = two_loop(&q0, &s_hist, &y_hist, &free);
        for i in 0..n {
            d[i] = if free[i] { -d[i] } else { 0.0 };
        }
        if dot(&d, &g) >= 0.0 {
            s_hist.clear();
            y_hist.clear();
            d = q0.iter().map(|v| -v).collect();
        }
        // First step without curvature information: move at most ~0.1 in the largest coordinate.
        let mut t = if s_hist.is_empty() {
            if opts.unit_first_step {
                1.0 / dot(&d, &d).sqrt().max(1e-300)
            } else {
                let dmax = d.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
                (0.1 / dmax.max(1e-300)).min(1.0)
            }
        } else {
            1.0
        };
        let mut accepted = false;
        let mut fnew = f64::INFINITY;
        for _ in 0..40 {
            for i in 0..n {
                xn[i] = x[i] + t * d[i];
            }
            project(&mut xn);
            fnew = f(&xn, &mut gn);
            evals += 1;
            let decrease: f64 = (0..n).map(|i| g[i] * (xn[i] - x[i])).sum();
            if fnew.is_finite() && gn.iter().all(|v| v.is_finite()) && fnew <= fx + 1e-4 * decrease
            {
                accepted = true;
                break;
            }
            t *= 0.5;
        }
        if !accepted {
            if s_hist.is_empty() {
                break;
            }
            s_hist.clear();
            y_hist.clear();
            continue;
        }
        let s: Vec<f64> = (0..n).map(|i| xn[i] - x[i]).collect();
        let y: Vec<f64> = (0..n).map(|i| gn[i] - g[i]).collect();
        let sy = dot(&s, &y);
        if sy > 1e-12 * dot(&y, &y).sqrt() * dot(&s, &s).sqrt() && sy > 0.0 {
            if s_hist.len() == opts.memory {
                s_hist.remove(0);
                y_hist.remove(0);
            }
            s_hist.push(s.clone());
            y_hist.push(y);
        }
        let rel = (fx - fnew) / fx.abs().max(fnew.abs()).max(1.0);
        let moved = s.iter().any(|v| *v != 0.0);
        x.copy_from_slice(&xn);
        g.copy_from_slice(&gn);
        fx = fnew;
        if rel < opts.ftol || !moved {
            break;
        }
    }
    LbfgsResult {
        x,
        f: fx,
        iters,
        evals,
    }
}

/// The L-BFGS two-loop recursion restricted to the free variables.
fn two_loop(q0: &[f64], s_hist: &[Vec<f64>], y_hist: &[Vec<f64>], free: &[bool]) -> Vec<f64> {
    let n = q0.len();
    let mask =
        |v: &[f64]| -> Vec<f64> { (0..n).map(|i| if free[i] { v[i] } else { 0.0 }).collect() };
    let s_m: Vec<Vec<f64>> = s_hist.iter().map(|s| mask(s)).collect();
    let y_m: Vec<Vec<f64>> = y_hist.iter().map(|y| mask(y)).collect();
    let mut q = q0.to_vec();
    let k = s_m.len();
    let mut alpha = vec![0.0; k];
    let mut rho = vec![0.0; k];
    for i in (0..k).rev() {
        let sy = dot(&s_m[i], &y_m[i]);
        rho[i] = if sy > 0.0 { 1.0 / sy } else { 0.0 };
        alpha[i] = rho[i] * dot(&s_m[i], &q);
        for j in 0..n {
            q[j] -= alpha[i] * y_m[i][j];
        }
    }
    if k > 0 {
        let sy = dot(&s_m[k - 1], &y_m[k - 1]);
        let yy = dot(&y_m[k - 1], &y_m[k - 1]);
        if sy > 0.0 && yy > 0.0 {
            let gamma = sy / yy;
            q.iter_mut().for_each(|v| *v *= gamma);
        }
    }
    for i in 0..k {
        let beta = rho[i] * dot(&y_m[i], &q);
        for j in 0..n {
            q[j] += s_m[i][j] * (alpha[i] - beta);
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rosenbrock_unconstrained_and_bounded() {
        let rosen = |x: &[f64], g: &mut [f64]| {
            let (a, b) = (x[0], x[1]);
            g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
            g[1] = 200.0 * (b - a * a);
            (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
        };
        let opts = LbfgsOptions {
            max_iters: 500,
            pgtol: 1e-9,
            ftol: 0.0,
            ..Default::default()
        };
        let r = minimize_box(rosen, &[-1.2, 1.0], &[-5.0, -5.0], &[5.0, 5.0], &opts);
        assert!(
            (r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 1.0).abs() < 1e-5,
            "{:?}",
            r
        );
        // optimum outside the box: the bounded minimizer of (x-2)^2 + (y+1)^2 on [0,1]^2 is (1,0)
        let quad = |x: &[f64], g: &mut [f64]| {
            g[0] = 2.0 * (x[0] - 2.0);
            g[1] = 2.0 * (x[1] + 1.0);
            (x[0] - 2.0).powi(2) + (x[1] + 1.0).powi(2)
        };
        let r = minimize_box(quad, &[0.3, 0.6], &[0.0, 0.0], &[1.0, 1.0], &opts);
        assert_eq!(r.x, vec![1.0, 0.0]);
    }
}
