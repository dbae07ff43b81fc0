//! Special functions for the Gaussian acquisition functions, written for the tails.
//!
//! Plain `ln(EI)` underflows to `-inf` as soon as the improvement is a few standard deviations
//! away, which makes the acquisition surface flat and the optimizer blind (Ament et al. 2023,
//! "Unexpected improvements to expected improvement"). The functions here stay finite and
//! accurate down to z ~ -1e8 by working with `erfcx(x) = exp(x^2) erfc(x)`.
//!
//! Also [`student_t975`], the half-width factor of the 95 % intervals the coordinator and the
//! analyses report over a few training seeds.

use std::f64::consts::{PI, SQRT_2};

/// ln(2 pi) / 2.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Complementary error function (musl/libm implementation, < 1 ulp).
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}

/// Scaled complementary error function `exp(x^2) erfc(x)`, accurate for all finite `x`.
///
/// For `x < 8` the product is formed directly (erfc has full relative precision there and
/// `exp(x^2)` does not overflow); above, the Laplace continued fraction converges in a few dozen
/// terms and avoids the underflow of `erfc`.
pub fn erfcx(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x < 0.0 {
        if x < -26.0 {
            return f64::INFINITY;
        }
        return 2.0 * (x * x).exp() - erfcx(-x);
    }
    if x < 8.0 {
        return erfc(x) * (x * x).exp();
    }
    // erfcx(x) = 1/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + ...)))), evaluated backwards.
    let mut t = x;
    for k in (1..=40).rev() {
        t = x + (k as f64 * 0.5) / t;
    }
    1.0 / (PI.sqrt() * t)
}

/// Standard normal density.
pub fn norm_pdf(z: f64) -> f64 {
    (-0.5 * z * z - HALF_LN_2PI).exp()
}

/// Standard normal cdf.
pub fn norm_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / SQRT_2)
}

/// `ln Phi(z)`, finite for all finite `z` (uses erfcx below -1).
pub fn log_norm_cdf(z: f64) -> f64 {
    if z < -1.0 {
        (0.5 * erfcx(-z / SQRT_2)).ln() - 0.5 * z * z
    } else if z > 5.0 {
        (-0.5 * erfc(z / SQRT_2)).ln_1p()
    } else {
        norm_cdf(z).ln()
    }
}

/// `ln(1 - exp(a))` for `a < 0`, the two-branch form of Maechler (2012).
pub fn log1mexp(a: f64) -> f64 {
    if a > -std::f64::consts::LN_2 {
        (-a.exp_m1()).ln()
    } else {
        (-a.exp()).ln_1p()
    }
}

/// `ln h(z)` with `h(z) = phi(z) + z Phi(z)`, so that `EI = sigma h(z)`.
///
/// Direct formula for `z > -1`; for `z <= -1` the cancellation in `phi + z Phi` is removed by
/// writing `h(z) = phi(z) (1 - |z| sqrt(pi/2) erfcx(|z|/sqrt 2))`; below `-1e8` the asymptotic
/// `ln phi(z) - 2 ln|z|` is exact to double precision.
pub fn log_h(z: f64) -> f64 {
    if z > -1.0 {
        (norm_pdf(z) + z * norm_cdf(z)).ln()
    } else if z > -1e8 {
        let a = (-z * erfcx(-z / SQRT_2)).ln() + 0.5 * (PI / 2.0).ln();
        -0.5 * z * z - HALF_LN_2PI + log1mexp(a)
    } else {
        -0.5 * z * z - HALF_LN_2PI - 2.0 * (-z).ln()
    }
}

/// `d ln h / dz = Phi(z) / h(z)`, computed in log space so it stays finite in the far tail.
pub fn dlog_h(z: f64) -> f64 {
    (log_norm_cdf(z) - log_h(z)).exp()
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom (df >= 1; infinite at 0):
/// the half-width factor of a 95 % interval over `df + 1` runs (tabulated to df = 30, then
/// the 60 / 120 / normal values).
pub fn student_t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T[df - 1],
        31..=60 => 2.000,
        61..=120 => 1.980,
        _ => 1.960,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_and_erfcx_known_values() {
        assert!((erfc(1.0) - 0.157_299_207_050_285_13).abs() < 1e-16);
        assert!((erfc(2.0) - 0.004_677_734_981_047_266).abs() < 1e-17);
        // The continued fraction (x >= 8) against the direct product, valid up to x ~ 26.
        for &x in &[8.0_f64, 8.5, 12.0, 20.0, 25.0] {
            let direct = erfc(x) * (x * x).exp();
            let mut t = x;
            for k in (1..=40).rev() {
                t = x + (k as f64 * 0.5) / t;
            }
            let cf = 1.0 / (PI.sqrt() * t);
            assert!((cf / direct - 1.0).abs() < 1e-13, "x={x}: {cf} vs {direct}");
        }
        // far tail: asymptotic series
        let x = 1e3_f64;
        let series = (1.0 - 0.5 / (x * x) + 0.75 / x.powi(4)) / (x * PI.sqrt());
        assert!((erfcx(x) / series - 1.0).abs() < 1e-14);
        assert!((erfcx(7.999_999) / erfcx(8.000_001) - 1.0).abs() < 1e-6);
        assert!((erfcx(-1.0) - 5.008_980_080_762_283).abs() < 1e-12);
    }

    #[test]
    fn log_h_matches_direct_formula_and_is_finite_in_the_tail() {
        for &z in &[-0.999, -1.0, -1.001, -2.0, -5.0, -8.0] {
            let direct = (norm_pdf(z) + z * norm_cdf(z)).ln();
            assert!(
                (log_h(z) - direct).abs() < 1e-8 * direct.abs().max(1.0),
                "z={z}"
            );
        }
        for &z in &[-40.0, -1e3, -1e6, -1e9] {
            let v = log_h(z);
            assert!(v.is_finite());
            // asymptotically ln phi(z) - 2 ln|z|
            let asym = -0.5 * z * z - HALF_LN_2PI - 2.0 * (-z).ln();
            assert!((v - asym).abs() < 1e-2 * asym.abs().max(1.0));
        }
        // derivative by central differences
        for &z in &[-30.0, -3.0, -0.5, 0.0, 2.0] {
            let h = 1e-5;
            let fd = (log_h(z + h) - log_h(z - h)) / (2.0 * h);
            assert!(
                (dlog_h(z) - fd).abs() < 1e-5 * fd.abs().max(1.0),
                "z={z}: {} vs {fd}",
                dlog_h(z)
            );
        }
    }
}
