//! Running observation normalisation (rsl_rl's `EmpiricalNormalization`, plus a clip).
//!
//! Statistics are kept in f64 and merged batch by batch with Chan's parallel formula, so the
//! result does not drift over millions of samples; the normalisation itself runs in f32 from
//! cached `mean` / `1/(std+eps)`.

/// Per-feature running mean and (population) variance.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsNormalizer {
    pub(crate) mean: Vec<f64>,
    pub(crate) var: Vec<f64>,
    pub(crate) count: f64,
    eps: f32,
    clip: f32,
    enabled: bool,
    mean_f32: Vec<f32>,
    inv_std_f32: Vec<f32>,
}

impl ObsNormalizer {
    /// `enabled = false` makes [`ObsNormalizer::normalize`] a plain copy.
    pub fn new(dim: usize, eps: f32, clip: f32, enabled: bool) -> Self {
        let mut n = ObsNormalizer {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0.0,
            eps,
            clip,
            enabled,
            mean_f32: vec![0.0; dim],
            inv_std_f32: vec![1.0; dim],
        };
        n.refresh();
        n
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    pub fn var(&self) -> &[f64] {
        &self.var
    }
    pub fn count(&self) -> f64 {
        self.count
    }

    pub(crate) fn set_state(&mut self, mean: Vec<f64>, var: Vec<f64>, count: f64) {
        self.mean = mean;
        self.var = var;
        self.count = count;
        self.refresh();
    }

    fn refresh(&mut self) {
        for i in 0..self.mean.len() {
            self.mean_f32[i] = self.mean[i] as f32;
            self.inv_std_f32[i] = (1.0 / (self.var[i].max(0.0).sqrt() + self.eps as f64)) as f32;
        }
    }

    /// Merge a batch `x[rows, dim]` into the statistics (no-op when disabled).
    pub fn update(&mut self, x: &[f32]) {
        let d = self.dim();
        if !self.enabled || d == 0 || x.is_empty() {
            return;
        }
        let rows = x.len() / d;
        let mut bm = vec![0.0f64; d];
        for r in x.chunks_exact(d) {
            bm.iter_mut().zip(r).for_each(|(m, &v)| *m += v as f64);
        }
        bm.iter_mut().for_each(|m| *m /= rows as f64);
        let mut bv = vec![0.0f64; d];
        for r in x.chunks_exact(d) {
            bv.iter_mut()
                .zip(r)
                .zip(&bm)
                .for_each(|((s, &v), m)| *s += (v as f64 - m) * (v as f64 - m));
        }
        bv.iter_mut().for_each(|s| *s /= rows as f64);
        let new_count = self.count + rows as f64;
        let rate = rows as f64 / new_count;
        for i in 0..d {
            let delta = bm[i] - self.mean[i];
            self.mean[i] += rate * delta;
            self.var[i] += rate * (bv[i] - self.var[i] + delta * (bm[i] - self.mean[i]));
        }
        self.count = new_count;
        self.refresh();
    }

    /// `out = clip((x - mean) / (std + eps), -clip, clip)` row by row.
    pub fn normalize(&self, x: &[f32], out: &mut [f32]) {
        assert_eq!(x.len(), out.len());
        if !self.enabled {
            out.copy_from_slice(x);
            return;
        }
        let d = self.dim();
        let c = self.clip;
        for (o, r) in out.chunks_exact_mut(d).zip(x.chunks_exact(d)) {
            for i in 0..d {
                o[i] = ((r[i] - self.mean_f32[i]) * self.inv_std_f32[i]).clamp(-c, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_stats_equal_whole_data_stats() {
        let data: Vec<f32> = (0..300)
            .map(|i| ((i * 7919) % 101) as f32 * 0.1 - 3.0)
            .collect();
        let mut n = ObsNormalizer::new(3, 1e-2, 10.0, true);
        for chunk in data.chunks(3 * 20) {
            n.update(chunk);
        }
        for f in 0..3 {
            let xs: Vec<f64> = data.iter().skip(f).step_by(3).map(|&v| v as f64).collect();
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
            assert!((n.mean[f] - m).abs() < 1e-9 && (n.var[f] - v).abs() < 1e-9);
        }
        let mut out = vec![0.0; 3];
        n.normalize(&[1e6, -1e6, n.mean[2] as f32], &mut out);
        assert_eq!(&out[..2], &[10.0, -10.0]);
        assert!(out[2].abs() < 1e-5);
    }
}
