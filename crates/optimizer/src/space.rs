//! The search box and the unit cube the model works in: every design a study accepts, and every
//! coordinate the GP sees, goes through the checks and maps here.

use crate::error::{BoError, Result};
use crate::sobol::MAX_DIM;

/// Largest magnitude of a search-box bound.
pub const MAX_ABS_BOUND: f64 = 1e9;

/// Smallest width of a search-box coordinate, relative to its largest bound magnitude (at least
/// 1): narrower boxes have too few representable designs for the unit-cube map to be exact.
pub const MIN_REL_WIDTH: f64 = 1e-9;

/// Check a search box: 1..=MAX_DIM coordinates, each a finite interval lower < upper within
/// +-[`MAX_ABS_BOUND`] and at least [`MIN_REL_WIDTH`] wide relative to its magnitude.
pub fn validate_bounds(bounds: &[(f64, f64)]) -> Result<()> {
    if bounds.is_empty() || bounds.len() > MAX_DIM {
        return Err(BoError::InvalidConfig(format!(
            "need 1..={MAX_DIM} design coordinates, got {}",
            bounds.len()
        )));
    }
    for (i, &(lo, hi)) in bounds.iter().enumerate() {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(BoError::InvalidConfig(format!(
                "bound {i} = ({lo}, {hi}) is not a finite interval with lower < upper"
            )));
        }
        if lo.abs() > MAX_ABS_BOUND || hi.abs() > MAX_ABS_BOUND {
            return Err(BoError::InvalidConfig(format!(
                "bound {i} = ({lo:e}, {hi:e}) exceeds the largest allowed magnitude {MAX_ABS_BOUND:e}"
            )));
        }
        let scale = lo.abs().max(hi.abs()).max(1.0);
        if hi - lo < MIN_REL_WIDTH * scale {
            return Err(BoError::InvalidConfig(format!(
                "bound {i} = ({lo:e}, {hi:e}) is narrower than {MIN_REL_WIDTH:e} of its magnitude"
            )));
        }
    }
    Ok(())
}

/// Map a design to the unit cube, rejecting wrong length, non-finite or out-of-box coordinates
/// (a relative tolerance of 1e-9 of the width absorbs round-off of designs that went through
/// text).
pub fn to_unit(bounds: &[(f64, f64)], x: &[f64]) -> Result<Vec<f64>> {
    if x.len() != bounds.len() {
        return Err(BoError::DimensionMismatch {
            expected: bounds.len(),
            got: x.len(),
        });
    }
    x.iter()
        .zip(bounds)
        .enumerate()
        .map(|(i, (&v, &(lo, hi)))| {
            let tol = 1e-9 * (hi - lo);
            if !v.is_finite() || v < lo - tol || v > hi + tol {
                return Err(BoError::DesignOutOfBounds {
                    index: i,
                    value: v,
                    lower: lo,
                    upper: hi,
                });
            }
            Ok(((v - lo) / (hi - lo)).clamp(0.0, 1.0))
        })
        .collect()
}

/// Map a unit-cube point back into the box.
pub fn from_unit(bounds: &[(f64, f64)], u: &[f64]) -> Vec<f64> {
    u.iter()
        .zip(bounds)
        .map(|(&v, &(lo, hi))| (lo + v.clamp(0.0, 1.0) * (hi - lo)).clamp(lo, hi))
        .collect()
}
