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
}
