//! The design objective J of paper eq. 6: the cost of transport (eq. 7) averaged over the last
//! N_step policy steps of all N_env training environments, with its standard error.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

/// J with its uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Objective {
    /// Mean CoT over the window (eq. 6).
    pub j: f64,
    /// Standard error of `j` by batch means over consecutive blocks of the window: per-step
    /// samples of one episode are strongly correlated, blocks of ~100 steps much less so.
    pub sem: f64,
    /// Policy steps in the window (each the mean over all environments).
    pub steps: usize,
    /// Environments averaged at each step.
    pub envs: usize,
}

impl Objective {
    /// A 95 % confidence interval, j +- 1.96 sem.
    pub fn ci95(&self) -> (f64, f64) {
        (self.j - 1.96 * self.sem, self.j + 1.96 * self.sem)
    }
}

/// A sliding window of per-step, all-environment mean CoT.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ObjectiveWindow {
    window: usize,
    blocks: usize,
    envs: usize,
    steps: VecDeque<f64>,
}

impl ObjectiveWindow {
    pub fn new(window_steps: usize, blocks: usize, envs: usize) -> Self {
        ObjectiveWindow {
            window: window_steps.max(1),
            blocks: blocks.max(1),
            envs,
            steps: VecDeque::with_capacity(window_steps.max(1)),
        }
    }

    /// Adds one policy step: the CoT of every environment at that step.
    pub fn push_step(&mut self, cots: impl IntoIterator<Item = f32>) {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for c in cots {
            sum += c as f64;
            n += 1;
        }
        if n == 0 {
            return;
        }
        if self.steps.len() == self.window {
            self.steps.pop_front();
        }
        self.steps.push_back(sum / n as f64);
    }

    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// J and its standard error; `None` before the first step.
    pub fn objective(&self) -> Option<Objective> {
        let n = self.steps.len();
        if n == 0 {
            return None;
        }
        let j = self.steps.iter().sum::<f64>() / n as f64;
        let blocks = self.blocks.min(n);
        let sem = if blocks >= 2 {
            let size = n / blocks;
            let means: Vec<f64> = (0..blocks)
                .map(|b| {
                    let s = self.steps.iter().skip(b * size).take(size);
                    s.sum::<f64>() / size as f64
                })
                .collect();
            let m = means.iter().sum::<f64>() / blocks as f64;
            let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (blocks - 1) as f64;
            (var / blocks as f64).sqrt()
        } else {
            0.0
        };
        Some(Objective {
            j,
            sem,
            steps: n,
            envs: self.envs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_keeps_the_last_steps_and_averages_envs() {
        let mut w = ObjectiveWindow::new(3, 3, 2);
        for k in 0..5 {
            w.push_step([k as f32, k as f32 + 2.0]);
        }
        // steps 2, 3, 4 -> env means 3, 4, 5
        let o = w.objective().unwrap();
        assert_eq!(o.steps, 3);
        assert!((o.j - 4.0).abs() < 1e-12);
        // blocks of one step: means 3, 4, 5, sd 1 -> sem 1/sqrt(3)
        assert!((o.sem - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(ObjectiveWindow::new(10, 2, 1).objective().is_none());
    }
}
