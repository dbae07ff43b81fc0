//! Unit tests of the GP: hand-computed posteriors, gradients against finite differences,
//! hyperparameter recovery and sampling, degenerate data and the output warp.

use nalgebra::{Cholesky, DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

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

/// The closed-form leave-one-out prediction equals refitting the posterior without the point
/// (same hyperparameters) and predicting it there, its noise added to the variance.
#[test]
fn leave_one_out_equals_conditioning_on_the_others() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x: Vec<Vec<f64>> = (0..9).map(|_| vec![rng.random(), rng.random()]).collect();
    let y: Vec<f64> = x.iter().map(|p| (4.0 * p[0]).sin() + p[1] * p[1]).collect();
    let known: Vec<f64> = (0..9)
        .map(|i| if i % 3 == 0 { 0.02 } else { 0.0 })
        .collect();
    let h = hyper(vec![0.4, 0.7], 1.3, 0.01, 0.1);
    let p = Posterior::new(Kernel::Matern52, h.clone(), x.clone(), y.clone(), &known).unwrap();
    let loo = p.loo();
    assert_eq!(loo.len(), 9);
    for i in 0..9 {
        let keep: Vec<usize> = (0..9).filter(|&j| j != i).collect();
        let q = Posterior::new(
            Kernel::Matern52,
            h.clone(),
            keep.iter().map(|&j| x[j].clone()).collect(),
            keep.iter().map(|&j| y[j]).collect(),
            &keep.iter().map(|&j| known[j]).collect::<Vec<_>>(),
        )
        .unwrap();
        let (m, v) = q.predict(&x[i]);
        let v = v + h.noise + known[i];
        assert!((loo[i].0 - m).abs() < 1e-8, "{i}: mean {} vs {m}", loo[i].0);
        assert!((loo[i].1 - v).abs() < 1e-8, "{i}: var {} vs {v}", loo[i].1);
    }
}
