//! A small, fast, hand-written multilayer perceptron for PPO on CPU.
//!
//! Why hand-written: on this machine kind a train step (forward + backward + Adam, minibatch
//! 8192) of a hand-written MLP over `gemm` measured ~115k samples/s for a [128,128] actor/critic
//! pair against PyTorch CPU 84k, burn 48k and candle 30k (`nn-bench`, docs/benchmarks.md). The networks PPO needs are
//! tiny dense stacks, so everything a framework buys (autograd, device abstraction) costs more
//! than it gives; what matters is that the three big matrix products per layer go to a good
//! GEMM and that the element-wise passes (bias, ELU, ELU') are one vectorised sweep each.
//!
//! Conventions
//! - Batches are row-major `[batch, features]` `f32` slices.
//! - Layer `l` computes `y = x · W_l + b_l` with `W_l` stored row-major as `[in, out]` (the
//!   transpose of PyTorch's `[out, in]`), so the forward product needs no transposed operand.
//! - All parameters live in one flat `Vec<f32>` (per layer: `W` then `b`); gradients and Adam
//!   moments use the same layout, which keeps the optimiser, clipping and checkpointing trivial.
//! - Hidden layers use ELU (alpha = 1), the output layer is linear.
//! - Results are deterministic for a fixed [`Parallel`] setting: gemm splits work over output
//!   blocks only (never over the reduction dimension) and our own parallel loops use fixed
//!   chunks, so there are no order-dependent floating-point reductions.

mod act;
mod adam;
mod init;

pub use adam::{Adam, AdamConfig};
pub use init::Init;

use rand::Rng;
use rayon::prelude::*;

/// Errors for shape mismatches on data that comes from outside (checkpoints, callers).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum NnError {
    #[error("layer sizes must have at least an input and an output and no zero entries, got {0:?}")]
    BadSizes(Vec<usize>),
    #[error("parameter vector has {got} values, the architecture {sizes:?} needs {expected}")]
    ParamLen {
        sizes: Vec<usize>,
        expected: usize,
        got: usize,
    },
}

/// How much parallelism the heavy kernels may use.
///
/// `threads == 1` runs everything on the calling thread. With `threads > 1`, GEMMs and
/// element-wise passes over batches of at least `min_rows` rows run on the current rayon pool;
/// smaller batches (e.g. per-step inference over a few hundred envs) stay sequential because
/// the fork/join cost would exceed the work.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Parallel {
    pub threads: usize,
    pub min_rows: usize,
}

impl Parallel {
    /// Everything on the calling thread.
    pub const SEQUENTIAL: Parallel = Parallel {
        threads: 1,
        min_rows: usize::MAX,
    };

    pub fn new(threads: usize, min_rows: usize) -> Self {
        Parallel {
            threads: threads.max(1),
            min_rows,
        }
    }

    fn enabled(&self, rows: usize) -> bool {
        self.threads > 1 && rows >= self.min_rows
    }

    fn gemm(&self, rows: usize) -> gemm::Parallelism {
        if self.enabled(rows) {
            gemm::Parallelism::Rayon(self.threads)
        } else {
            gemm::Parallelism::None
        }
    }
}

impl Default for Parallel {
    fn default() -> Self {
        Parallel::SEQUENTIAL
    }
}

/// `dst[m,n] = lhs[m,k] · rhs[k,n]` (or `dst += ...` when `accumulate`), each operand given
/// by its row and column strides so transposed views cost nothing.
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    lhs: &[f32],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[f32],
    rhs_rs: usize,
    rhs_cs: usize,
    accumulate: bool,
    par: gemm::Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    // The bounds below are what gemm will touch; checking them keeps the unsafe call sound.
    assert!(dst.len() >= (m - 1) * dst_rs + n, "matmul: dst too small");
    if k > 0 {
        assert!(
            lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs,
            "matmul: lhs too small"
        );
        assert!(
            rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs,
            "matmul: rhs too small"
        );
    }
    // SAFETY: the asserts above bound every index gemm reads or writes; the slices do not alias
    // because `dst` is borrowed mutably.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        )
    }
}

/// Rows per chunk for our own parallel element-wise loops: fixed, so results never depend on
/// how rayon schedules.
const ROW_CHUNK: usize = 256;

/// A multilayer perceptron: ELU hidden layers, linear output, flat parameter vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    /// Offsets of `W_l` in `params`; `b_l` follows at `w_off[l] + in*out`.
    w_off: Vec<usize>,
    params: Vec<f32>,
}

/// Activations cached by [`Mlp::forward`] plus scratch space for [`Mlp::backward`].
///
/// Reuse one workspace per network and batch size: buffers grow on demand and are never freed,
/// so the training loop does not allocate.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    batch: usize,
    /// `acts[0]` is the input, `acts[l]` the output of layer `l` (post-ELU for hidden layers).
    acts: Vec<Vec<f32>>,
    delta_a: Vec<f32>,
    delta_b: Vec<f32>,
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// The network output of the last forward pass, `[batch, out]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map(|v| v.as_slice()).unwrap_or(&[])
    }

    pub fn batch(&self) -> usize {
        self.batch
    }
}

impl Mlp {
    /// A network with layer widths `sizes = [input, hidden..., output]`, initialised with `init`
    /// from `rng` (so a seed fixes the weights).
    pub fn new<R: Rng + ?Sized>(sizes: &[usize], init: Init, rng: &mut R) -> Result<Self, NnError> {
        let mut mlp = Self::zeros(sizes)?;
        let n_layers = mlp.num_layers();
        for l in 0..n_layers {
            let (fan_in, fan_out) = (sizes[l], sizes[l + 1]);
            let is_output = l + 1 == n_layers;
            let (w, b) = mlp.layer_mut(l);
            init.fill(w, b, fan_in, fan_out, is_output, rng);
        }
        Ok(mlp)
    }

    /// A network with all parameters zero (to be filled by [`Mlp::set_params`]).
    pub fn zeros(sizes: &[usize]) -> Result<Self, NnError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(NnError::BadSizes(sizes.to_vec()));
        }
        let mut w_off = Vec::with_capacity(sizes.len() - 1);
        let mut off = 0;
        for w in sizes.windows(2) {
            w_off.push(off);
            off += w[0] * w[1] + w[1];
        }
        Ok(Mlp {
            sizes: sizes.to_vec(),
            w_off,
            params: vec![0.0; off],
        })
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }
    pub fn output_dim(&self) -> usize {
        *self.sizes.last().expect("sizes has >= 2 entries")
    }
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }
    pub fn params(&self) -> &[f32] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replace all parameters; the length must match the architecture.
    pub fn set_params(&mut self, p: &[f32]) -> Result<(), NnError> {
        if p.len() != self.params.len() {
            return Err(NnError::ParamLen {
                sizes: self.sizes.clone(),
                expected: self.params.len(),
                got: p.len(),
            });
        }
        self.params.copy_from_slice(p);
        Ok(())
    }

    /// Range of layer `l`'s weight `[in, out]` and bias `[out]` in the flat parameter vector.
    pub fn layer_ranges(&self, l: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let (i, o) = (self.sizes[l], self.sizes[l + 1]);
        let w0 = self.w_off[l];
        (w0..w0 + i * o, w0 + i * o..w0 + i * o + o)
    }

    /// Layer `l`'s weight `[in, out]` (row-major) and bias `[out]`.
    pub fn layer(&self, l: usize) -> (&[f32], &[f32]) {
        let (w, b) = self.layer_ranges(l);
        (&self.params[w], &self.params[b])
    }

    pub fn layer_mut(&mut self, l: usize) -> (&mut [f32], &mut [f32]) {
        let (w, b) = self.layer_ranges(l);
        let (head, tail) = self.params.split_at_mut(b.start);
        (&mut head[w], &mut tail[..b.len()])
    }

    /// Forward pass over `batch` rows of `x` (`[batch, input]`), caching every activation in
    /// `ws` for a later [`Mlp::backward`]. Returns the output `[batch, output]`.
    ///
    /// Panics if `x.len() != batch * input_dim` (a programming error, not external input).
    pub fn forward<'w>(
        &self,
        x: &[f32],
        batch: usize,
        ws: &'w mut Workspace,
        par: Parallel,
    ) -> &'w [f32] {
        assert_eq!(x.len(), batch * self.input_dim(), "forward: input shape");
        let n_layers = self.num_layers();
        ws.batch = batch;
        ws.acts.resize_with(n_layers + 1, Vec::new);
        ws.acts[0].clear();
        ws.acts[0].extend_from_slice(x);
        let gp = par.gemm(batch);
        for l in 0..n_layers {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let (w, b) = self.layer(l);
            let (prev, rest) = ws.acts.split_at_mut(l + 1);
            let input = &prev[l];
            let out = &mut rest[0];
            out.resize(batch * o, 0.0);
            matmul(batch, o, i, out, o, input, i, 1, w, o, 1, false, gp);
            let hidden = l + 1 < n_layers;
            let kernel = |rows: &mut [f32]| {
                if hidden {
                    act::bias_elu(rows, b)
                } else {
                    act::bias(rows, b)
                }
            };
            if par.enabled(batch) {
                out.par_chunks_mut(ROW_CHUNK * o).for_each(kernel);
            } else {
                kernel(out);
            }
        }
        &ws.acts[n_layers]
    }

    /// Backward pass for the batch cached in `ws`.
    ///
    /// `d_out` is dLoss/dOutput `[batch, output]`. Writes dLoss/dParams into `grads` (same layout
    /// as [`Mlp::params`], overwritten, not accumulated) and, when given, dLoss/dInput
    /// `[batch, input]` into `d_input`.
    pub fn backward(
        &self,
        ws: &mut Workspace,
        d_out: &[f32],
        grads: &mut [f32],
        mut d_input: Option<&mut [f32]>,
        par: Parallel,
    ) {
        let batch = ws.batch;
        let n_layers = self.num_layers();
        assert_eq!(ws.acts.len(), n_layers + 1, "backward before forward");
        assert_eq!(
            d_out.len(),
            batch * self.output_dim(),
            "backward: d_out shape"
        );
        assert_eq!(grads.len(), self.params.len(), "backward: grads length");
        if let Some(d) = d_input.as_deref() {
            assert_eq!(d.len(), batch * self.input_dim(), "backward: d_input shape");
        }
        let gp = par.gemm(batch);
        // delta_a holds dLoss/d(pre-activation) of the current layer.
        let Workspace {
            acts,
            delta_a,
            delta_b,
            ..
        } = ws;
        delta_a.clear();
        delta_a.extend_from_slice(d_out);
        for l in (0..n_layers).rev() {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let input = &acts[l];
            let (wr, br) = self.layer_ranges(l);
            let (gw_all, gb_all) = grads.split_at_mut(br.start);
            let gw = &mut gw_all[wr.clone()];
            let gb = &mut gb_all[..br.len()];
            // dW = input^T · delta  ([i, batch] · [batch, o]); the reduction runs over the batch.
            matmul(i, o, batch, gw, o, input, 1, i, delta_a, o, 1, false, gp);
            act::col_sum(delta_a, o, gb, par.enabled(batch).then_some(ROW_CHUNK));
            if l == 0 && d_input.is_none() {
                break;
            }
            // dInput = delta · W^T ([batch, o] · [o, i]).
            let w = &self.params[wr];
            let dst: &mut [f32] = if l == 0 {
                d_input.as_deref_mut().expect("checked above")
            } else {
                delta_b.resize(batch * i, 0.0);
                delta_b
            };
            matmul(batch, i, o, dst, i, delta_a, o, 1, w, 1, o, false, gp);
            if l > 0 {
                // Through the ELU of layer l-1, using its cached output.
                let a = &acts[l];
                if par.enabled(batch) {
                    dst.par_chunks_mut(ROW_CHUNK * i)
                        .zip(a.par_chunks(ROW_CHUNK * i))
                        .for_each(|(d, a)| act::elu_backward(d, a));
                } else {
                    act::elu_backward(dst, a);
                }
                std::mem::swap(delta_a, delta_b);
            }
        }
    }

    /// Forward without keeping the workspace around (convenience for tests and evaluation).
    pub fn predict(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let mut ws = Workspace::new();
        self.forward(x, batch, &mut ws, Parallel::SEQUENTIAL)
            .to_vec()
    }
}

/// Global L2 norm over several gradient slices (accumulated in f64, in a fixed order).
pub fn global_norm(grads: &[&[f32]]) -> f64 {
    grads
        .iter()
        .map(|g| g.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>())
        .sum::<f64>()
        .sqrt()
}

/// Scale all gradients so their global L2 norm is at most `max_norm`, exactly as PyTorch's
/// `clip_grad_norm_` (coefficient `max_norm / (norm + 1e-6)`, applied only when < 1).
/// Returns the norm before clipping.
pub fn clip_global_norm(grads: &mut [&mut [f32]], max_norm: f32) -> f64 {
    let norm = global_norm(&grads.iter().map(|g| &**g).collect::<Vec<_>>());
    let coef = max_norm as f64 / (norm + 1e-6);
    if coef < 1.0 {
        let c = coef as f32;
        for g in grads.iter_mut() {
            g.iter_mut().for_each(|x| *x *= c);
        }
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bad_sizes_are_errors() {
        assert!(Mlp::zeros(&[3]).is_err());
        assert!(Mlp::zeros(&[3, 0, 2]).is_err());
        let mut m = Mlp::zeros(&[3, 4, 2]).unwrap();
        assert_eq!(m.num_params(), 3 * 4 + 4 + 4 * 2 + 2);
        assert!(m.set_params(&[0.0; 5]).is_err());
    }

    #[test]
    fn forward_matches_naive() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let m = Mlp::new(
            &[5, 7, 3],
            Init::Orthogonal {
                hidden_gain: 1.4,
                output_gain: 1.0,
            },
            &mut rng,
        )
        .unwrap();
        let x: Vec<f32> = (0..4 * 5)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0)
            .collect();
        let y = m.predict(&x, 4);
        for r in 0..4 {
            let mut h = [0.0f64; 7];
            let (w, b) = m.layer(0);
            for j in 0..7 {
                let mut s = b[j] as f64;
                for k in 0..5 {
                    s += x[r * 5 + k] as f64 * w[k * 7 + j] as f64;
                }
                h[j] = if s > 0.0 { s } else { s.exp() - 1.0 };
            }
            let (w, b) = m.layer(1);
            for j in 0..3 {
                let mut s = b[j] as f64;
                for k in 0..7 {
                    s += h[k] * w[k * 3 + j] as f64;
                }
                assert!(
                    (s - y[r * 3 + j] as f64).abs() < 1e-5,
                    "{s} vs {}",
                    y[r * 3 + j]
                );
            }
        }
    }

    #[test]
    fn clip_matches_torch_rule() {
        let mut a = vec![3.0f32, 0.0];
        let mut b = vec![4.0f32];
        let n = clip_global_norm(&mut [&mut a, &mut b], 1.0);
        assert!((n - 5.0).abs() < 1e-12);
        let c = (1.0 / (5.0 + 1e-6)) as f32;
        assert_eq!(a, vec![3.0 * c, 0.0]);
        assert_eq!(b, vec![4.0 * c]);
        let mut d = vec![0.1f32];
        clip_global_norm(&mut [&mut d], 1.0);
        assert_eq!(d, vec![0.1]);
    }
}
