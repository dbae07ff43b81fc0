//! Element-wise kernels: bias add, ELU, ELU', column sums.
//!
//! Why a custom `exp`: a [batch, 128] ELU layer costs as many `exp` calls as the layer has
//! outputs, and libm's scalar `expf` is slow enough to rival the GEMM itself. The polynomial
//! below is branch-free, so the compiler vectorises it; its relative error is ~2e-7 on
//! (-87, 0], i.e. at f32 rounding level. Each kernel is compiled twice, once plain and once
//! with AVX2 enabled, and picked at run time; the arithmetic is identical in both (no FMA
//! contraction), so results do not depend on the CPU path taken.

#[inline(always)]
fn exp_nonpos(x: f32) -> f32 {
    // exp(x) for x <= 0, clamped at -87 (result ~1.6e-38, still normal).
    let x = x.max(-87.0);
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Round to nearest via the 1.5*2^23 trick (branch-free, vectorisable).
    const MAGIC: f32 = 12_582_912.0;
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = x - n * LN2_HI - n * LN2_LO;
    // Taylor/minimax-ish polynomial for e^r, |r| <= ln2/2.
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (0.166_666_67
                    + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    // 2^n from t's bits: t lies in [2^23, 2^24), where one ulp is 1, so its mantissa holds
    // n + 2^22 exactly. Not `n as i32`: Rust's saturating float-to-int cast does not vectorise
    // (it was a scalar convert with NaN checks per element, 7.5 % of a training profile);
    // the result is the same integer.
    let bits = (t.to_bits().wrapping_sub(MAGIC.to_bits()) as i32 + 127) << 23;
    let bits = bits as u32;
    p * f32::from_bits(bits)
}

/// ELU (alpha = 1).
#[inline(always)]
pub(crate) fn elu(z: f32) -> f32 {
    let e = exp_nonpos(z.min(0.0)) - 1.0;
    if z > 0.0 { z } else { e }
}

macro_rules! dispatch {
    ($name:ident, $generic:ident, ($($arg:ident : $ty:ty),*)) => {
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx2") {
                    #[target_feature(enable = "avx2")]
                    unsafe fn avx2($($arg: $ty),*) { $generic($($arg),*) }
                    // SAFETY: AVX2 support was just checked.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $generic($($arg),*)
        }
    };
}

#[inline(always)]
fn bias_elu_generic(rows: &mut [f32], b: &[f32]) {
    for row in rows.chunks_exact_mut(b.len()) {
        for (y, &bb) in row.iter_mut().zip(b) {
            *y = elu(*y + bb);
        }
    }
}

#[inline(always)]
fn bias_generic(rows: &mut [f32], b: &[f32]) {
    for row in rows.chunks_exact_mut(b.len()) {
        for (y, &bb) in row.iter_mut().zip(b) {
            *y += bb;
        }
    }
}

/// `d *= elu'(z)` given the ELU output `a = elu(z)`: 1 where a > 0, else a + 1 (= e^z).
#[inline(always)]
fn elu_backward_generic(d: &mut [f32], a: &[f32]) {
    for (d, &a) in d.iter_mut().zip(a) {
        let g = if a > 0.0 { 1.0 } else { a + 1.0 };
        *d *= g;
    }
}

#[inline(always)]
fn col_sum_generic(m: &[f32], cols: usize, out: &mut [f32]) {
    out.iter_mut().for_each(|x| *x = 0.0);
    for row in m.chunks_exact(cols) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

dispatch!(bias_elu, bias_elu_generic, (rows: &mut [f32], b: &[f32]));
dispatch!(bias, bias_generic, (rows: &mut [f32], b: &[f32]));
dispatch!(elu_backward, elu_backward_generic, (d: &mut [f32], a: &[f32]));
dispatch!(col_sum_seq, col_sum_generic, (m: &[f32], cols: usize, out: &mut [f32]));

/// Column sums of a row-major `[rows, cols]` matrix into `out[cols]`. With `chunk = Some(r)`
/// the rows are summed in parallel in fixed blocks of `r` rows whose partial sums are then
/// added in block order, so the result is the same on every run.
pub(crate) fn col_sum(m: &[f32], cols: usize, out: &mut [f32], chunk: Option<usize>) {
    use rayon::prelude::*;
    match chunk {
        Some(r) if m.len() > r * cols => {
            let partials: Vec<Vec<f32>> = m
                .par_chunks(r * cols)
                .map(|blk| {
                    let mut p = vec![0.0; cols];
                    col_sum_seq(blk, cols, &mut p);
                    p
                })
                .collect();
            out.iter_mut().for_each(|x| *x = 0.0);
            for p in &partials {
                for (o, v) in out.iter_mut().zip(p) {
                    *o += v;
                }
            }
        }
        _ => col_sum_seq(m, cols, out),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x <= 0.0 {
            let got = exp_nonpos(x) as f64;
            let want = (x as f64).exp();
            worst = worst.max(((got - want) / want).abs());
            x += 0.001_7;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        assert_eq!(exp_nonpos(0.0), 1.0);
    }

    /// The exponent comes from t's bits instead of `n as i32`; every input the
    /// old cast saw gives the same 2^n, so trainings reproduce bit for bit.
    #[test]
    fn exponent_from_bits_equals_the_cast() {
        const MAGIC: f32 = 12_582_912.0;
        let mut x = -90.0f32;
        let mut checked = 0;
        while x <= 0.0 {
            let t = x.max(-87.0) * std::f32::consts::LOG2_E + MAGIC;
            let n = t - MAGIC;
            let from_bits = t.to_bits().wrapping_sub(MAGIC.to_bits()) as i32;
            assert_eq!(from_bits, n as i32, "x = {x}");
            checked += 1;
            x += 0.000_37;
        }
        assert!(checked > 200_000);
    }

    #[test]
    fn elu_values() {
        assert_eq!(elu(2.0), 2.0);
        assert!((elu(-1.0) - ((-1.0f32).exp() - 1.0)).abs() < 1e-7);
        assert!((elu(-1000.0) + 1.0).abs() < 1e-7);
    }
}
