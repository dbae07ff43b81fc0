//! Adam exactly as `torch.optim.Adam` (no weight decay, no amsgrad), on a flat parameter vector.

/// Adam hyperparameters; defaults are PyTorch's.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam state for one flat parameter vector. The state is plain data (`m`, `v`, `step`) so it
/// can be checkpointed and restored exactly.
///
/// Several `Adam`s stepped together with the same learning rate behave exactly like one
/// PyTorch Adam over all their parameters (Adam is element-wise).
#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    pub cfg: AdamConfig,
    /// First moment estimate.
    pub m: Vec<f32>,
    /// Second moment estimate.
    pub v: Vec<f32>,
    /// Number of steps taken (PyTorch's `state["step"]`).
    pub step: u64,
}

impl Adam {
    pub fn new(n: usize, cfg: AdamConfig) -> Self {
        Adam {
            cfg,
            m: vec![0.0; n],
            v: vec![0.0; n],
            step: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// One update: `p -= lr * m_hat / (sqrt(v_hat) + eps)` with PyTorch's bias corrections
    /// (`step_size = lr / (1 - b1^t)`, denominator `sqrt(v) / sqrt(1 - b2^t) + eps`).
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f32) {
        assert_eq!(params.len(), self.m.len(), "adam: params length");
        assert_eq!(grads.len(), self.m.len(), "adam: grads length");
        self.step += 1;
        let AdamConfig {
            beta1: b1,
            beta2: b2,
            eps,
        } = self.cfg;
        let t = self.step as i32;
        let bc1 = 1.0 - (b1 as f64).powi(t);
        let bc2 = 1.0 - (b2 as f64).powi(t);
        let step_size = (lr as f64 / bc1) as f32;
        let bc2_sqrt = bc2.sqrt() as f32;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            let denom = v.sqrt() / bc2_sqrt + eps;
            *p -= step_size * *m / denom;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_steps_match_hand_computation() {
        let mut adam = Adam::new(2, AdamConfig::default());
        let mut p = vec![1.0f32, -2.0];
        let lr = 0.1f32;
        // Step 1: m = 0.1 g, v = 0.001 g^2, m_hat = g, v_hat = g^2 -> p -= lr * g/(|g| + eps).
        adam.step(&mut p, &[0.5, -4.0], lr);
        let p1 = [
            1.0 - 0.1 * 0.5 / (0.5 + 1e-8),
            -2.0 + 0.1 * 4.0 / (4.0 + 1e-8),
        ];
        assert!(
            (p[0] as f64 - p1[0]).abs() < 1e-6 && (p[1] as f64 - p1[1]).abs() < 1e-6,
            "{p:?}"
        );
        // Step 2 with g = (1, 1), computed in f64 by hand.
        adam.step(&mut p, &[1.0, 1.0], lr);
        let expect = |p1: f64, g1: f64, g2: f64| {
            let m = 0.9 * (0.1 * g1) + 0.1 * g2;
            let v = 0.999 * (0.001 * g1 * g1) + 0.001 * g2 * g2;
            let m_hat = m / (1.0 - 0.81);
            let v_hat = v / (1.0 - 0.999f64.powi(2));
            p1 - 0.1 * m_hat / (v_hat.sqrt() + 1e-8)
        };
        let e0 = expect(p1[0], 0.5, 1.0);
        let e1 = expect(p1[1], -4.0, 1.0);
        assert!((p[0] as f64 - e0).abs() < 1e-6, "{} vs {e0}", p[0]);
        assert!((p[1] as f64 - e1).abs() < 1e-6, "{} vs {e1}", p[1]);
        assert_eq!(adam.step, 2);
    }
}
