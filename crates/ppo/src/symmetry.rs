//! Mirror-symmetry data augmentation, as rsl_rl's `symmetry_cfg.use_data_augmentation`.
//!
//! A robot that is its own mirror image (a quadruped reflected left-right) has an MDP with a
//! symmetry: if `(s, a)` leads to reward `r`, the mirrored `(M s, M a)` leads to the same `r`
//! from the mirrored next state. So every collected sample is also a sample of the mirrored
//! situation, with the same advantage and return. The update trains on both: twice the data
//! per rollout, and a policy that does mirrored things in mirrored situations (a gait that is
//! the same on both sides) without being told to.
//!
//! Why the stored log-probability is reused for the mirrored sample: the mirrored action
//! `M a` was drawn from the mirror of the rollout policy, whose density at `M a` is the
//! rollout policy's density at `a` (a signed permutation has |det| = 1). So
//! `pi_new(M a | M s) / pi_old(a | s)` is the exact importance ratio of the mirrored sample.
//! The KL that drives the adaptive learning rate is measured on the collected half only, as
//! in rsl_rl: it says how far the update moved the policy on its own data.

use crate::error::PpoError;

/// A signed permutation `out[i] = sign[i] * x[index[i]]` of one vector space.
#[derive(Clone, Debug, PartialEq)]
pub struct SignedPermutation {
    index: Vec<usize>,
    sign: Vec<f32>,
}

impl SignedPermutation {
    /// Checks that `index` is a permutation, each sign is +1 or -1, and the map is its own
    /// inverse (a reflection applied twice is the identity).
    pub fn new(index: Vec<usize>, sign: Vec<f32>) -> Result<Self, PpoError> {
        let n = index.len();
        if sign.len() != n {
            return Err(PpoError::Setup(format!(
                "mirror: {n} indices but {} signs",
                sign.len()
            )));
        }
        let mut seen = vec![false; n];
        for (i, &j) in index.iter().enumerate() {
            if j >= n || seen[j] {
                return Err(PpoError::Setup(format!(
                    "mirror: index {j} at {i} is out of range or repeated (not a permutation of 0..{n})"
                )));
            }
            seen[j] = true;
        }
        if let Some(i) = sign.iter().position(|&s| s != 1.0 && s != -1.0) {
            return Err(PpoError::Setup(format!(
                "mirror: sign {} at {i} is not +1 or -1",
                sign[i]
            )));
        }
        for i in 0..n {
            let j = index[i];
            if index[j] != i || sign[j] != sign[i] {
                return Err(PpoError::Setup(format!(
                    "mirror: entry {i} -> {j} is not undone by entry {j} (a mirror must be its own inverse)"
                )));
            }
        }
        Ok(SignedPermutation { index, sign })
    }

    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Mirrors every row of `x` (`[rows, len]`) into `out` (same shape).
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        let n = self.index.len();
        debug_assert_eq!(x.len(), out.len());
        for (xr, or) in x.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
            for ((o, &j), &s) in or.iter_mut().zip(&self.index).zip(&self.sign) {
                *o = s * xr[j];
            }
        }
    }
}

/// The mirror of an environment: one signed permutation of the observation, one of the action.
#[derive(Clone, Debug, PartialEq)]
pub struct Mirror {
    pub obs: SignedPermutation,
    pub act: SignedPermutation,
}
