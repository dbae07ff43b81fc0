//! Scrambled Sobol low-discrepancy sequence (Joe & Kuo 2008 direction numbers,
//! `new-joe-kuo-6.21201`, first 21 dimensions).
//!
//! Used for the initial design and for the raw samples of the acquisition optimizer: a Sobol
//! design covers a box far more evenly than i.i.d. uniform draws at the small sizes BO uses.
//! Randomization is a linear matrix scramble plus a digital shift (Matousek 1998), both drawn from
//! the seed; both keep the (t, m, s)-net property, so the first `2^m` points of every coordinate
//! still fall one into each of `2^m` equal bins. Points are computed by index (Gray code), so
//! "point number k of the study's design" is a pure function of `(seed, k)`; the optimizer state
//! never needs to carry a generator.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{BoError, Result};

/// Joe-Kuo rows `(s, a, m_1..m_s)` for dimensions 2..=21 (dimension 1 is van der Corput).
const JOE_KUO: [(u32, u32, &[u32]); 20] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
];

/// Largest supported dimension.
pub const MAX_DIM: usize = JOE_KUO.len() + 1;
const BITS: usize = 32;

/// A scrambled Sobol sequence in `[0, 1)^dim`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sobol {
    dim: usize,
    seed: u64,
    /// Scrambled direction numbers, `BITS` per dimension.
    v: Vec<[u32; BITS]>,
    shift: Vec<u32>,
}

impl Sobol {
    /// The sequence for `dim` dimensions, scrambled by `seed`.
    pub fn new(dim: usize, seed: u64) -> Result<Self> {
        if dim == 0 || dim > MAX_DIM {
            return Err(BoError::InvalidConfig(format!(
                "Sobol dimension {dim} not in 1..={MAX_DIM}"
            )));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_50B0_1000_0000);
        let mut v = Vec::with_capacity(dim);
        let mut shift = Vec::with_capacity(dim);
        for j in 0..dim {
            let raw = direction_numbers(j);
            // Lower-triangular random binary matrix with unit diagonal: output bit r (counted
            // from the most significant) depends on input bits 0..=r.
            let mut rows = [0u32; BITS];
            for (r, row) in rows.iter_mut().enumerate() {
                let mut bits = 1u32 << (BITS - 1 - r);
                for c in 0..r {
                    if rng.random::<bool>() {
                        bits |= 1u32 << (BITS - 1 - c);
                    }
                }
                *row = bits;
            }
            let mut vs = [0u32; BITS];
            for k in 0..BITS {
                vs[k] = lms(raw[k], &rows);
            }
            v.push(vs);
            shift.push(rng.random::<u32>());
        }
        Ok(Self {
            dim,
            seed,
            v,
            shift,
        })
    }

    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Point number `index` of the sequence (random access).
    pub fn point(&self, index: u64) -> Vec<f64> {
        let gray = index ^ (index >> 1);
        (0..self.dim)
            .map(|j| {
                let mut x = self.shift[j];
                let mut g = gray;
                let mut k = 0;
                while g != 0 && k < BITS {
                    if g & 1 == 1 {
                        x ^= self.v[j][k];
                    }
                    g >>= 1;
                    k += 1;
                }
                // Centre the point in its 2^-32 cell so that no coordinate is exactly 0.
                (x as f64 + 0.5) / 4_294_967_296.0
            })
            .collect()
    }

    /// Points `start .. start + n`.
    pub fn points(&self, start: u64, n: usize) -> Vec<Vec<f64>> {
        (0..n as u64).map(|i| self.point(start + i)).collect()
    }
}

fn lms(v: u32, rows: &[u32; BITS]) -> u32 {
    let mut out = 0u32;
    for (r, row) in rows.iter().enumerate() {
        if (row & v).count_ones() & 1 == 1 {
            out |= 1u32 << (BITS - 1 - r);
        }
    }
    out
}

/// Unscrambled direction numbers `v_k = m_k 2^(32-k)` of dimension `j` (0-based).
fn direction_numbers(j: usize) -> [u32; BITS] {
    let mut m = [0u64; BITS];
    if j == 0 {
        m = [1; BITS];
    } else {
        let (s, a, init) = JOE_KUO[j - 1];
        let s = s as usize;
        m[..s].copy_from_slice(&init.iter().map(|&x| x as u64).collect::<Vec<_>>());
        for k in s..BITS {
            // m_k = 2 a_1 m_{k-1} xor 4 a_2 m_{k-2} xor ... xor 2^s m_{k-s} xor m_{k-s}
            let mut val = m[k - s] ^ (m[k - s] << s);
            for i in 1..s {
                let ai = (a >> (s - 1 - i)) & 1;
                if ai == 1 {
                    val ^= m[k - i] << i;
                }
            }
            m[k] = val;
        }
    }
    let mut v = [0u32; BITS];
    for k in 0..BITS {
        v[k] = (m[k] << (BITS - 1 - k)) as u32;
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unscrambled_matches_published_points() {
        // Unscrambled Gray-code Sobol (as in scipy.stats.qmc.Sobol(scramble=False)):
        // dim 1: 0, .5, .75, .25, .375, .875, .625, .125; dim 2: 0, .5, .25, .75, .375, .875, .125, .625
        let cases = [
            (0, [0.0, 0.5, 0.75, 0.25, 0.375, 0.875, 0.625, 0.125]),
            (1, [0.0, 0.5, 0.25, 0.75, 0.375, 0.875, 0.125, 0.625]),
        ];
        for (dim, expect) in cases {
            let v = direction_numbers(dim);
            for (i, e) in expect.iter().enumerate() {
                let g = (i ^ (i >> 1)) as u32;
                let mut x = 0u32;
                for (k, vk) in v.iter().enumerate().take(BITS) {
                    if (g >> k) & 1 == 1 {
                        x ^= vk;
                    }
                }
                assert_eq!(x as f64 / 4_294_967_296.0, *e);
            }
        }
    }

    #[test]
    fn scrambled_points_are_stratified_nets() {
        for seed in [0u64, 7, 12345] {
            let s = Sobol::new(8, seed).unwrap();
            let m = 6;
            let n = 1usize << m;
            let pts = s.points(0, n);
            // every coordinate: one point per bin of width 2^-m
            for j in 0..8 {
                let mut seen = vec![false; n];
                for p in &pts {
                    let b = (p[j] * n as f64) as usize;
                    assert!(!seen[b], "dim {j} bin {b} hit twice");
                    seen[b] = true;
                }
            }
            // dims 0,1 form a (0, m, 2)-net: every 2^k x 2^(m-k) box holds exactly one point
            for k in 0..=m {
                let (bx, by) = (1usize << k, 1usize << (m - k));
                let mut seen = vec![false; n];
                for p in &pts {
                    let b = (p[0] * bx as f64) as usize * by + (p[1] * by as f64) as usize;
                    assert!(!seen[b]);
                    seen[b] = true;
                }
            }
        }
    }

    #[test]
    fn seed_changes_points_and_is_reproducible() {
        let a = Sobol::new(3, 1).unwrap();
        let b = Sobol::new(3, 1).unwrap();
        let c = Sobol::new(3, 2).unwrap();
        assert_eq!(a.points(0, 10), b.points(0, 10));
        assert_ne!(a.points(0, 10), c.points(0, 10));
        assert!(Sobol::new(0, 1).is_err());
        assert!(Sobol::new(MAX_DIM + 1, 1).is_err());
    }
}
