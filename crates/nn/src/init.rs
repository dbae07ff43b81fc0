//! Weight initialisation from a caller-provided (seeded) RNG.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// How to initialise a new network.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Init {
    /// PyTorch's `nn.Linear` default (what rsl_rl's ActorCritic uses): W and b uniform in
    /// +-1/sqrt(fan_in).
    TorchDefault,
    /// Orthogonal weights scaled by a gain (hidden layers vs the output layer), zero biases
    /// (the SB3/CleanRL choice; a small output gain starts the policy near zero mean).
    Orthogonal { hidden_gain: f32, output_gain: f32 },
}

impl Init {
    pub(crate) fn fill<R: Rng + ?Sized>(
        &self,
        w: &mut [f32],
        b: &mut [f32],
        fan_in: usize,
        fan_out: usize,
        is_output: bool,
        rng: &mut R,
    ) {
        match *self {
            Init::TorchDefault => {
                let bound = 1.0 / (fan_in as f32).sqrt();
                w.iter_mut()
                    .for_each(|x| *x = rng.random_range(-bound..bound));
                b.iter_mut()
                    .for_each(|x| *x = rng.random_range(-bound..bound));
            }
            Init::Orthogonal {
                hidden_gain,
                output_gain,
            } => {
                let gain = if is_output { output_gain } else { hidden_gain };
                orthogonal(w, fan_in, fan_out, gain, rng);
                b.iter_mut().for_each(|x| *x = 0.0);
            }
        }
    }
}

/// Fill row-major `w[rows, cols]` with a (semi-)orthogonal matrix times `gain`: Gaussian
/// entries, then modified Gram-Schmidt (in f64) over the shorter dimension's vectors.
fn orthogonal<R: Rng + ?Sized>(w: &mut [f32], rows: usize, cols: usize, gain: f32, rng: &mut R) {
    // Work on `k` orthonormal vectors of length `n`, k <= n.
    let (k, n) = if rows <= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut q: Vec<Vec<f64>> = (0..k)
        .map(|_| (0..n).map(|_| StandardNormal.sample(rng)).collect())
        .collect();
    for i in 0..k {
        for j in 0..i {
            let d: f64 = q[i].iter().zip(&q[j]).map(|(a, b)| a * b).sum();
            let (qj, qi) = {
                let (lo, hi) = q.split_at_mut(i);
                (&lo[j], &mut hi[0])
            };
            qi.iter_mut().zip(qj).for_each(|(a, b)| *a -= d * b);
        }
        let norm = q[i].iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-12);
        q[i].iter_mut().for_each(|a| *a /= norm);
    }
    for r in 0..rows {
        for c in 0..cols {
            let v = if rows <= cols { q[r][c] } else { q[c][r] };
            w[r * cols + c] = (v * gain as f64) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_is_orthogonal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (rows, cols) in [(6, 4), (4, 6), (5, 5)] {
            let mut w = vec![0.0; rows * cols];
            orthogonal(&mut w, rows, cols, 2.0, &mut rng);
            // The shorter side's vectors are orthogonal with norm `gain`.
            let (k, get): (usize, Box<dyn Fn(usize, usize) -> f32>) = if rows <= cols {
                (rows, Box::new(|i, t| w[i * cols + t]))
            } else {
                (cols, Box::new(|i, t| w[t * cols + i]))
            };
            let n = rows.max(cols);
            for i in 0..k {
                for j in 0..k {
                    let d: f32 = (0..n).map(|t| get(i, t) * get(j, t)).sum();
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((d - want).abs() < 1e-4, "{rows}x{cols} ({i},{j}) {d}");
                }
            }
        }
    }
}
