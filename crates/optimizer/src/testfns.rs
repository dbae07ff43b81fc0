//! Standard BO test functions (minimization), with BoTorch's constants.

/// A test problem: box, objective and known optimum value.
#[derive(Debug, Clone, Copy)]
pub struct TestFunction {
    pub name: &'static str,
    pub bounds: &'static [(f64, f64)],
    pub optimum: f64,
    pub f: fn(&[f64]) -> f64,
}

/// Forrester et al. (2008), 1D on [0, 1].
pub fn forrester(x: &[f64]) -> f64 {
    let t = 6.0 * x[0] - 2.0;
    t * t * (12.0 * x[0] - 4.0).sin()
}

/// Branin-Hoo on [-5, 10] x [0, 15].
pub fn branin(x: &[f64]) -> f64 {
    use std::f64::consts::PI;
    let (a, b, c, r, s, t) = (
        1.0,
        5.1 / (4.0 * PI * PI),
        5.0 / PI,
        6.0,
        10.0,
        1.0 / (8.0 * PI),
    );
    a * (x[1] - b * x[0] * x[0] + c * x[0] - r).powi(2) + s * (1.0 - t) * x[0].cos() + s
}

const H_ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];

/// Hartmann-3 on [0, 1]^3.
pub fn hartmann3(x: &[f64]) -> f64 {
    const A: [[f64; 3]; 4] = [
        [3.0, 10.0, 30.0],
        [0.1, 10.0, 35.0],
        [3.0, 10.0, 30.0],
        [0.1, 10.0, 35.0],
    ];
    const P: [[f64; 3]; 4] = [
        [3689.0, 1170.0, 2673.0],
        [4699.0, 4387.0, 7470.0],
        [1091.0, 8732.0, 5547.0],
        [381.0, 5743.0, 8828.0],
    ];
    -(0..4)
        .map(|i| {
            H_ALPHA[i]
                * (-(0..3)
                    .map(|j| A[i][j] * (x[j] - 1e-4 * P[i][j]).powi(2))
                    .sum::<f64>())
                .exp()
        })
        .sum::<f64>()
}

/// Hartmann-6 on [0, 1]^6.
pub fn hartmann6(x: &[f64]) -> f64 {
    const A: [[f64; 6]; 4] = [
        [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
        [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
        [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
        [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
    ];
    const P: [[f64; 6]; 4] = [
        [1312.0, 1696.0, 5569.0, 124.0, 8283.0, 5886.0],
        [2329.0, 4135.0, 8307.0, 3736.0, 1004.0, 9991.0],
        [2348.0, 1451.0, 3522.0, 2883.0, 3047.0, 6650.0],
        [4047.0, 8828.0, 8732.0, 5743.0, 1091.0, 381.0],
    ];
    -(0..4)
        .map(|i| {
            H_ALPHA[i]
                * (-(0..6)
                    .map(|j| A[i][j] * (x[j] - 1e-4 * P[i][j]).powi(2))
                    .sum::<f64>())
                .exp()
        })
        .sum::<f64>()
}

pub const FORRESTER: TestFunction = TestFunction {
    name: "Forrester",
    bounds: &[(0.0, 1.0)],
    optimum: -6.020_740_055_767_083,
    f: forrester,
};
pub const BRANIN: TestFunction = TestFunction {
    name: "Branin",
    bounds: &[(-5.0, 10.0), (0.0, 15.0)],
    optimum: 0.397_887_357_729_738,
    f: branin,
};
pub const HARTMANN3: TestFunction = TestFunction {
    name: "Hartmann-3",
    bounds: &[(0.0, 1.0); 3],
    optimum: -3.862_779_86,
    f: hartmann3,
};
pub const HARTMANN6: TestFunction = TestFunction {
    name: "Hartmann-6",
    bounds: &[(0.0, 1.0); 6],
    optimum: -3.322_368_011_415_51,
    f: hartmann6,
};

use std::f64::consts::PI;

/// Ackley (a = 20, b = 0.2, c = 2 pi), minimum 0 at the origin: a flat plateau around a
/// narrow funnel, with many shallow local minima.
pub fn ackley(x: &[f64]) -> f64 {
    let d = x.len() as f64;
    let sq = x.iter().map(|v| v * v).sum::<f64>() / d;
    let cs = x.iter().map(|v| (2.0 * PI * v).cos()).sum::<f64>() / d;
    -20.0 * (-0.2 * sq.sqrt()).exp() - cs.exp() + 20.0 + std::f64::consts::E
}

/// Levy, minimum 0 at (1, ..., 1): multimodal along every axis.
pub fn levy(x: &[f64]) -> f64 {
    let w: Vec<f64> = x.iter().map(|v| 1.0 + (v - 1.0) / 4.0).collect();
    let d = w.len();
    let mut f = (PI * w[0]).sin().powi(2);
    for wi in &w[..d - 1] {
        f += (wi - 1.0).powi(2) * (1.0 + 10.0 * (PI * wi + 1.0).sin().powi(2));
    }
    f + (w[d - 1] - 1.0).powi(2) * (1.0 + (2.0 * PI * w[d - 1]).sin().powi(2))
}

/// Rosenbrock, minimum 0 at (1, ..., 1): a long curved valley.
pub fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|p| 100.0 * (p[1] - p[0] * p[0]).powi(2) + (p[0] - 1.0).powi(2))
        .sum()
}

/// Styblinski-Tang, minimum -39.16617 d at (-2.903534, ...): 2^d local minima.
pub fn styblinski_tang(x: &[f64]) -> f64 {
    0.5 * x
        .iter()
        .map(|v| v.powi(4) - 16.0 * v * v + 5.0 * v)
        .sum::<f64>()
}

/// Six-hump camel on [-3, 3] x [-2, 2], two global minima of -1.0316.
pub fn six_hump_camel(x: &[f64]) -> f64 {
    let (a, b) = (x[0], x[1]);
    (4.0 - 2.1 * a * a + a.powi(4) / 3.0) * a * a + a * b + (-4.0 + 4.0 * b * b) * b * b
}

/// Michalewicz (m = 10) on [0, pi]^d: steep narrow ridges and valleys.
pub fn michalewicz(x: &[f64]) -> f64 {
    -x.iter()
        .enumerate()
        .map(|(i, v)| v.sin() * ((i as f64 + 1.0) * v * v / PI).sin().powi(20))
        .sum::<f64>()
}

/// Shekel (m = 10) on [0, 10]^4: ten narrow wells of different depths.
pub fn shekel(x: &[f64]) -> f64 {
    const BETA: [f64; 10] = [1.0, 2.0, 2.0, 4.0, 4.0, 6.0, 3.0, 7.0, 5.0, 5.0];
    const C: [[f64; 10]; 4] = [
        [4.0, 1.0, 8.0, 6.0, 3.0, 2.0, 5.0, 8.0, 6.0, 7.0],
        [4.0, 1.0, 8.0, 6.0, 7.0, 9.0, 3.0, 1.0, 2.0, 3.6],
        [4.0, 1.0, 8.0, 6.0, 3.0, 2.0, 5.0, 8.0, 6.0, 7.0],
        [4.0, 1.0, 8.0, 6.0, 7.0, 9.0, 3.0, 1.0, 2.0, 3.6],
    ];
    -(0..10)
        .map(|i| {
            let r: f64 = (0..4).map(|j| (x[j] - C[j][i]).powi(2)).sum();
            1.0 / (r + 0.1 * BETA[i])
        })
        .sum::<f64>()
}

/// Rastrigin, minimum 0 at the origin: a bowl under a regular grid of local minima.
pub fn rastrigin(x: &[f64]) -> f64 {
    10.0 * x.len() as f64
        + x.iter()
            .map(|v| v * v - 10.0 * (2.0 * PI * v).cos())
            .sum::<f64>()
}

/// Eggholder on [-512, 512]^2, minimum -959.6407 at (512, 404.2319), on the box's edge.
pub fn eggholder(x: &[f64]) -> f64 {
    let (a, b) = (x[0], x[1]);
    -(b + 47.0) * (b + a / 2.0 + 47.0).abs().sqrt().sin() - a * (a - (b + 47.0)).abs().sqrt().sin()
}

/// Drop-wave on [-5.12, 5.12]^2, minimum -1 at the origin: a narrow global basin inside rings.
pub fn drop_wave(x: &[f64]) -> f64 {
    let r2 = x[0] * x[0] + x[1] * x[1];
    -(1.0 + (12.0 * r2.sqrt()).cos()) / (0.5 * r2 + 2.0)
}

/// Gramacy and Lee (2012) on [0.5, 2.5]: 1-D with many local minima, the global one near the
/// left edge.
pub fn gramacy_lee(x: &[f64]) -> f64 {
    (10.0 * PI * x[0]).sin() / (2.0 * x[0]) + (x[0] - 1.0).powi(4)
}

pub const ACKLEY4: TestFunction = TestFunction {
    name: "Ackley-4",
    bounds: &[(-32.768, 32.768); 4],
    optimum: 0.0,
    f: ackley,
};
pub const LEVY4: TestFunction = TestFunction {
    name: "Levy-4",
    bounds: &[(-10.0, 10.0); 4],
    optimum: 0.0,
    f: levy,
};
pub const ROSENBROCK4: TestFunction = TestFunction {
    name: "Rosenbrock-4",
    bounds: &[(-5.0, 10.0); 4],
    optimum: 0.0,
    f: rosenbrock,
};
pub const STYBLINSKI_TANG4: TestFunction = TestFunction {
    name: "StyblinskiTang-4",
    bounds: &[(-5.0, 5.0); 4],
    optimum: -39.166_165_703_771_41 * 4.0,
    f: styblinski_tang,
};
pub const SIX_HUMP_CAMEL: TestFunction = TestFunction {
    name: "SixHumpCamel",
    bounds: &[(-3.0, 3.0), (-2.0, 2.0)],
    optimum: -1.031_628_453_489_877_4,
    f: six_hump_camel,
};
pub const MICHALEWICZ2: TestFunction = TestFunction {
    name: "Michalewicz-2",
    bounds: &[(0.0, PI); 2],
    optimum: -1.801_303_410_098_554,
    f: michalewicz,
};
pub const SHEKEL: TestFunction = TestFunction {
    name: "Shekel",
    bounds: &[(0.0, 10.0); 4],
    optimum: -10.536_443_153_483_525,
    f: shekel,
};
pub const RASTRIGIN2: TestFunction = TestFunction {
    name: "Rastrigin-2",
    bounds: &[(-5.12, 5.12); 2],
    optimum: 0.0,
    f: rastrigin,
};
pub const EGGHOLDER: TestFunction = TestFunction {
    name: "EggHolder",
    bounds: &[(-512.0, 512.0); 2],
    optimum: -959.640_662_720_850_7,
    f: eggholder,
};
pub const DROP_WAVE: TestFunction = TestFunction {
    name: "DropWave",
    bounds: &[(-5.12, 5.12); 2],
    optimum: -1.0,
    f: drop_wave,
};
pub const GRAMACY_LEE: TestFunction = TestFunction {
    name: "GramacyLee",
    bounds: &[(0.5, 2.5)],
    optimum: -0.869_011_134_989_500_6,
    f: gramacy_lee,
};

/// The bench suite: the four reference functions and eleven more from the standard sets
/// (Surjanovic and Bingham's Virtual Library of Simulation Experiments, BoTorch's
/// `test_functions.synthetic`), 1 to 6 dimensions, smooth and multimodal.
pub const SUITE: [TestFunction; 15] = [
    FORRESTER,
    GRAMACY_LEE,
    BRANIN,
    SIX_HUMP_CAMEL,
    MICHALEWICZ2,
    RASTRIGIN2,
    EGGHOLDER,
    DROP_WAVE,
    HARTMANN3,
    ACKLEY4,
    LEVY4,
    ROSENBROCK4,
    STYBLINSKI_TANG4,
    SHEKEL,
    HARTMANN6,
];

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn optima_values() {
        assert!((forrester(&[0.757_248_757_841_856]) - FORRESTER.optimum).abs() < 1e-9);
        assert!((branin(&[std::f64::consts::PI, 2.275]) - BRANIN.optimum).abs() < 1e-9);
        assert!((hartmann3(&[0.114614, 0.555649, 0.852547]) - HARTMANN3.optimum).abs() < 1e-5);
        assert!(
            (hartmann6(&[0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573])
                - HARTMANN6.optimum)
                .abs()
                < 1e-5
        );
    }

    #[test]
    fn suite_optima_are_attained_and_not_beaten_on_a_grid() {
        let at: [(&TestFunction, &[f64]); 11] = [
            (&ACKLEY4, &[0.0; 4]),
            (&LEVY4, &[1.0; 4]),
            (&ROSENBROCK4, &[1.0; 4]),
            (&STYBLINSKI_TANG4, &[-2.903_534_027_771_178; 4]),
            (
                &SIX_HUMP_CAMEL,
                &[0.089_842_008_935_272_6, -0.712_656_403_020_719_8],
            ),
            (
                &MICHALEWICZ2,
                &[2.202_905_513_296_628, 1.570_796_322_872_079],
            ),
            (
                &SHEKEL,
                &[
                    4.000_746_868_270_612,
                    3.999_509_480_085_785,
                    4.000_746_868_270_612,
                    3.999_509_480_085_785,
                ],
            ),
            (&RASTRIGIN2, &[0.0; 2]),
            (&EGGHOLDER, &[512.0, 404.231_805_123_817_4]),
            (&DROP_WAVE, &[0.0; 2]),
            (&GRAMACY_LEE, &[0.548_563_444_114_526]),
        ];
        for (tf, x) in at {
            let y = (tf.f)(x);
            assert!(
                (y - tf.optimum).abs() < 1e-6 * (1.0 + tf.optimum.abs()),
                "{}: f = {y}, optimum {}",
                tf.name,
                tf.optimum
            );
        }
        // No point of a coarse grid over the box is below the stated optimum.
        for tf in SUITE {
            let d = tf.bounds.len();
            let n = match d {
                1 => 2001,
                2 => 201,
                3 | 4 => 15,
                _ => 5,
            };
            let total = (n as u64).pow(d as u32);
            for k in 0..total {
                let mut r = k;
                let x: Vec<f64> = tf
                    .bounds
                    .iter()
                    .map(|&(lo, hi)| {
                        let i = r % n as u64;
                        r /= n as u64;
                        lo + (hi - lo) * i as f64 / (n - 1) as f64
                    })
                    .collect();
                let y = (tf.f)(&x);
                assert!(
                    y >= tf.optimum - 1e-9 * (1.0 + tf.optimum.abs()),
                    "{}: f({x:?}) = {y} < optimum {}",
                    tf.name,
                    tf.optimum
                );
            }
        }
    }
}
