//! Gradient checks of `Mlp::backward` against central finite differences.
//!
//! The loss is `L = sum_ij c_ij * y_ij` with fixed random `c`, accumulated in f64 so the
//! finite-difference quotient is not drowned by f32 rounding of the sum; eps = 1e-3 keeps the
//! truncation error ~1e-6 while ELU's kink at 0 (C1, not C2) is rarely straddled.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_nn::{Init, Mlp, Parallel, Workspace};

fn loss(m: &Mlp, x: &[f32], batch: usize, c: &[f32]) -> f64 {
    let y = m.predict(x, batch);
    y.iter().zip(c).map(|(&y, &c)| y as f64 * c as f64).sum()
}

fn setup(sizes: &[usize], batch: usize, seed: u64) -> (Mlp, Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = Mlp::new(sizes, Init::TorchDefault, &mut rng).unwrap();
    let x: Vec<f32> = (0..batch * sizes[0])
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let c: Vec<f32> = (0..batch * sizes[sizes.len() - 1])
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    (m, x, c)
}

fn close(fd: f64, an: f64) -> bool {
    (fd - an).abs() <= 1e-3 + 1e-2 * an.abs()
}

#[test]
fn param_and_input_gradients_match_finite_differences() {
    let sizes = [4, 6, 5, 3];
    let batch = 7;
    let (mut m, x, c) = setup(&sizes, batch, 11);
    let mut ws = Workspace::new();
    m.forward(&x, batch, &mut ws, Parallel::SEQUENTIAL);
    let mut g = vec![0.0; m.num_params()];
    let mut gx = vec![0.0; x.len()];
    m.backward(&mut ws, &c, &mut g, Some(&mut gx), Parallel::SEQUENTIAL);

    let eps = 1e-3f32;
    let mut bad = Vec::new();
    for p in 0..m.num_params() {
        let orig = m.params()[p];
        m.params_mut()[p] = orig + eps;
        let lp = loss(&m, &x, batch, &c);
        m.params_mut()[p] = orig - eps;
        let lm = loss(&m, &x, batch, &c);
        m.params_mut()[p] = orig;
        let fd = (lp - lm) / (2.0 * eps as f64);
        if !close(fd, g[p] as f64) {
            bad.push((p, fd, g[p]));
        }
    }
    assert!(
        bad.is_empty(),
        "param gradient mismatches (index, fd, analytic): {bad:?}"
    );

    let mut xp = x.clone();
    for i in 0..x.len() {
        xp[i] = x[i] + eps;
        let lp = loss(&m, &xp, batch, &c);
        xp[i] = x[i] - eps;
        let lm = loss(&m, &xp, batch, &c);
        xp[i] = x[i];
        let fd = (lp - lm) / (2.0 * eps as f64);
        assert!(
            close(fd, gx[i] as f64),
            "input grad {i}: fd {fd} vs {}",
            gx[i]
        );
    }
}

#[test]
fn parallel_path_matches_sequential_and_is_deterministic() {
    let sizes = [9, 32, 16, 2];
    let batch = 1000; // > 256-row chunks, so the parallel column-sum path runs
    let (m, x, c) = setup(&sizes, batch, 5);
    let run = |par: Parallel| {
        let mut ws = Workspace::new();
        let y = m.forward(&x, batch, &mut ws, par).to_vec();
        let mut g = vec![0.0; m.num_params()];
        m.backward(&mut ws, &c, &mut g, None, par);
        (y, g)
    };
    let (ys, gs) = run(Parallel::SEQUENTIAL);
    let par = Parallel::new(2, 1);
    let (yp, gp) = run(par);
    let (yp2, gp2) = run(par);
    assert_eq!(yp, yp2);
    assert_eq!(gp, gp2, "parallel backward must be bitwise deterministic");
    for (a, b) in ys.iter().zip(&yp) {
        assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()));
    }
    for (a, b) in gs.iter().zip(&gp) {
        assert!((a - b).abs() <= 1e-3 * (1.0 + a.abs()), "{a} vs {b}");
    }
}
