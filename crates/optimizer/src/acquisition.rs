//! Acquisition functions (written for *minimizing* J) and the paper's phased schedule.
//!
//! Both functions work on the standardized latent posterior of a [`Posterior`]. Larger is better.
//! * UCB (the confidence bound for minimization): `a(x) = -(mu(x) - c sigma(x))`, with
//!   `c = sqrt(beta)` the coefficient on the standard deviation.
//! * LogEI: `ln E[max(best - f(x), 0)] = ln sigma + ln h(z)`, `z = (best - mu)/sigma`,
//!   `h(z) = phi(z) + z Phi(z)`, evaluated with [`crate::special::log_h`] so that it keeps a
//!   useful gradient far from the incumbent, where plain EI is numerically zero.

use serde::{Deserialize, Serialize};

use crate::gp::Posterior;
use crate::special::{dlog_h, log_h};

/// Variance floor (standardized units) below which sigma is treated as this value: keeps
/// `z` finite at training points and at Kriging-believer fantasies.
const VAR_FLOOR: f64 = 1e-20;

/// An acquisition function bound to its parameters, in standardized units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Acquisition {
    /// `-(mu - coef * sigma)`.
    Ucb { coef: f64 },
    /// Log expected improvement below `best` (the incumbent, standardized).
    LogEi { best: f64 },
}

impl Acquisition {
    /// Value from a posterior mean and variance.
    pub fn value(&self, mean: f64, var: f64) -> f64 {
        let sigma = var.max(VAR_FLOOR).sqrt();
        match *self {
            Acquisition::Ucb { coef } => -mean + coef * sigma,
            Acquisition::LogEi { best } => sigma.ln() + log_h((best - mean) / sigma),
        }
    }

    /// Value and gradient with respect to the unit-cube point.
    pub fn value_grad(&self, post: &Posterior, u: &[f64], grad: &mut [f64]) -> f64 {
        let d = u.len();
        let mut dm = vec![0.0; d];
        let mut dv = vec![0.0; d];
        let (mean, var) = post.predict_with_grad(u, &mut dm, &mut dv);
        let floored = var <= VAR_FLOOR;
        let sigma = var.max(VAR_FLOOR).sqrt();
        let dsigma = |j: usize| if floored { 0.0 } else { dv[j] / (2.0 * sigma) };
        match *self {
            Acquisition::Ucb { coef } => {
                for j in 0..d {
                    grad[j] = -dm[j] + coef * dsigma(j);
                }
                -mean + coef * sigma
            }
            Acquisition::LogEi { best } => {
                let z = (best - mean) / sigma;
                let r = dlog_h(z);
                for j in 0..d {
                    grad[j] = -r / sigma * dm[j] + (1.0 - r * z) / sigma * dsigma(j);
                }
                sigma.ln() + log_h(z)
            }
        }
    }
}

/// An acquisition averaged over an ensemble of posteriors: the GP under each of several
/// hyperparameter samples (see [`crate::gp::Gp::sample_posteriors`]), each with its own bound
/// acquisition (its own incumbent). Expected improvement is averaged as a probability-weighted
/// quantity should be, in log space (`ln mean_m exp(logEI_m)`, a log-sum-exp); UCB values are
/// averaged. With one member it is exactly that member's acquisition, value and gradient.
///
/// Why: with 10-20 points in 6D the MAP lengthscales are poorly determined, and EI under one
/// guess of them is over-confident about where the optimum is; averaging over the hyperparameter
/// posterior (Snoek et al. 2012, "integrated acquisition") keeps the alternatives in view.
#[derive(Debug, Clone)]
pub struct Ensemble<'a> {
    members: Vec<(&'a Posterior, Acquisition)>,
}

impl<'a> Ensemble<'a> {
    /// One posterior: the MAP model's acquisition as it is.
    pub fn single(post: &'a Posterior, acq: Acquisition) -> Self {
        Self {
            members: vec![(post, acq)],
        }
    }

    /// `members` must be non-empty and share the acquisition kind (all LogEI or all UCB).
    pub fn new(members: Vec<(&'a Posterior, Acquisition)>) -> Self {
        debug_assert!(!members.is_empty());
        Self { members }
    }

    pub fn dim(&self) -> usize {
        self.members[0].0.dim()
    }

    fn is_log_ei(&self) -> bool {
        matches!(self.members[0].1, Acquisition::LogEi { .. })
    }

    /// Combine two or more members' values (and, with `grads`, weight their gradients into
    /// `grad`).
    fn combine(&self, vals: &[f64], grads: Option<(&[Vec<f64>], &mut [f64])>) -> f64 {
        let m = vals.len();
        let weights: Vec<f64>;
        let value;
        if self.is_log_ei() {
            let top = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !top.is_finite() {
                if let Some((_, out)) = grads {
                    out.iter_mut().for_each(|x| *x = 0.0);
                }
                return top;
            }
            let e: Vec<f64> = vals.iter().map(|v| (v - top).exp()).collect();
            let sum: f64 = e.iter().sum();
            value = top + (sum / m as f64).ln();
            weights = e.iter().map(|x| x / sum).collect();
        } else {
            value = vals.iter().sum::<f64>() / m as f64;
            weights = vec![1.0 / m as f64; m];
        }
        if let Some((g, out)) = grads {
            out.iter_mut().for_each(|x| *x = 0.0);
            for (w, gm) in weights.iter().zip(g) {
                for (o, v) in out.iter_mut().zip(gm) {
                    *o += w * v;
                }
            }
        }
        value
    }

    /// Values at many points (one batched prediction per member).
    pub fn value_batch(&self, us: &[Vec<f64>]) -> Vec<f64> {
        let values = |(p, a): &(&Posterior, Acquisition)| -> Vec<f64> {
            p.predict_batch(us)
                .into_iter()
                .map(|(m, v)| a.value(m, v))
                .collect()
        };
        // One member (the MAP model, the default): its values as they are.
        if let [one] = self.members.as_slice() {
            return values(one);
        }
        let per: Vec<Vec<f64>> = self.members.iter().map(values).collect();
        (0..us.len())
            .map(|i| {
                let vals: Vec<f64> = per.iter().map(|v| v[i]).collect();
                self.combine(&vals, None)
            })
            .collect()
    }

    /// Value and gradient with respect to the unit-cube point.
    pub fn value_grad(&self, u: &[f64], grad: &mut [f64]) -> f64 {
        if let [(p, a)] = self.members.as_slice() {
            return a.value_grad(p, u, grad);
        }
        let d = u.len();
        let mut vals = Vec::with_capacity(self.members.len());
        let mut grads = Vec::with_capacity(self.members.len());
        for (p, a) in &self.members {
            let mut g = vec![0.0; d];
            vals.push(a.value_grad(p, u, &mut g));
            grads.push(g);
        }
        self.combine(&vals, Some((&grads, grad)))
    }
}

/// Which acquisition a given trial uses; serializable so proposals can report it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum AcquisitionChoice {
    Ucb { coef: f64 },
    LogEi,
}

/// The phased schedule of the paper (Sec. IV-B): UCB with a high coefficient to cover the
/// space, an annealed coefficient to focus, then EI to refine.
///
/// `t` counts model-based trials (trials issued after the initial design, pending ones
/// included, so the schedule is well defined with asynchronous workers):
/// * `t < explore_trials`: UCB with `c0`;
/// * `explore_trials <= t < explore_trials + anneal_trials`: UCB with Vizier's decay
///   `c(s) = c0 exp(-b s^(1/r))`, `s = t - explore_trials + 1`, `b` chosen so that
///   `c(anneal_trials) = c_final`;
/// * afterwards: LogEI.
///
/// Defaults (c0 = 4, c_final = 1, r = 1.2 as in Vizier; 3 exploring and 7 annealing trials) fit
/// the paper's budgets of a few dozen RL trainings; with zero-length phases the schedule is
/// plain LogEI, the setting compared against BoTorch in the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcquisitionSchedule {
    pub explore_trials: usize,
    pub anneal_trials: usize,
    pub c0: f64,
    pub c_final: f64,
    pub r: f64,
    /// EI's exploration margin xi (Lizotte 2008; GPyOpt and scikit-optimize default to 0.01):
    /// improvement is counted below `best - xi`, in standardized units of the model's
    /// (warped) outputs. 0 is BoTorch's analytic LogEI.
    #[serde(default)]
    pub ei_xi: f64,
}

impl Default for AcquisitionSchedule {
    fn default() -> Self {
        Self {
            explore_trials: 3,
            anneal_trials: 7,
            c0: 4.0,
            c_final: 1.0,
            r: 1.2,
            ei_xi: 0.0,
        }
    }
}

impl AcquisitionSchedule {
    /// LogEI from the first model-based trial on.
    pub fn log_ei_only() -> Self {
        Self {
            explore_trials: 0,
            anneal_trials: 0,
            ..Self::default()
        }
    }

    /// The acquisition for model-based trial number `t` (0-based).
    pub fn at(&self, t: usize) -> AcquisitionChoice {
        if t < self.explore_trials {
            AcquisitionChoice::Ucb { coef: self.c0 }
        } else if t < self.explore_trials + self.anneal_trials {
            let s = (t - self.explore_trials + 1) as f64;
            let total = self.anneal_trials as f64;
            let ratio = (self.c0 / self.c_final).max(1.0);
            let b = ratio.ln() / total.powf(1.0 / self.r);
            AcquisitionChoice::Ucb {
                coef: self.c0 * (-b * s.powf(1.0 / self.r)).exp(),
            }
        } else {
            AcquisitionChoice::LogEi
        }
    }

    pub(crate) fn validate(&self) -> Result<(), String> {
        if !(self.c0.is_finite()
            && self.c0 >= 0.0
            && self.c_final.is_finite()
            && self.c_final >= 0.0)
        {
            return Err("UCB coefficients must be finite and >= 0".into());
        }
        if !(self.r.is_finite() && self.r > 0.0) {
            return Err("decay exponent r must be > 0".into());
        }
        if !(self.ei_xi.is_finite() && self.ei_xi >= 0.0) {
            return Err("EI margin ei_xi must be finite and >= 0".into());
        }
        if self.anneal_trials > 0 && self.c_final <= 0.0 {
            return Err("c_final must be > 0 when annealing".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::{GpHyper, Kernel};

    #[test]
    fn schedule_phases_and_decay() {
        let s = AcquisitionSchedule::default();
        assert_eq!(s.at(0), AcquisitionChoice::Ucb { coef: 4.0 });
        assert_eq!(s.at(2), AcquisitionChoice::Ucb { coef: 4.0 });
        let mut last = 4.0;
        for t in 3..10 {
            let AcquisitionChoice::Ucb { coef } = s.at(t) else {
                panic!()
            };
            assert!(coef < last && coef >= 1.0 - 1e-12);
            last = coef;
        }
        assert!((last - 1.0).abs() < 1e-12, "annealing ends at c_final");
        assert_eq!(s.at(10), AcquisitionChoice::LogEi);
        assert_eq!(
            AcquisitionSchedule::log_ei_only().at(0),
            AcquisitionChoice::LogEi
        );
    }

    fn posterior(ls: [f64; 2], mean: f64) -> Posterior {
        Posterior::new(
            Kernel::Matern52,
            GpHyper {
                lengthscales: ls.to_vec(),
                outputscale: 1.0,
                noise: 1e-4,
                mean,
            },
            vec![vec![0.1, 0.2], vec![0.5, 0.9], vec![0.8, 0.3]],
            vec![0.5, -1.0, 0.7],
            &[0.0; 3],
        )
        .unwrap()
    }

    #[test]
    fn ensemble_of_one_is_the_member_and_mixtures_average_ei() {
        let (a, b) = (posterior([0.3, 0.4], 0.0), posterior([0.8, 0.1], 0.2));
        let u = [0.42, 0.55];
        for acq in [
            Acquisition::Ucb { coef: 2.0 },
            Acquisition::LogEi { best: -1.0 },
        ] {
            let mut g1 = [0.0; 2];
            let mut g2 = [0.0; 2];
            let v1 = acq.value_grad(&a, &u, &mut g1);
            let v2 = Ensemble::single(&a, acq).value_grad(&u, &mut g2);
            assert_eq!(v1, v2);
            assert_eq!(g1, g2);
            assert_eq!(Ensemble::single(&a, acq).value_batch(&[u.to_vec()])[0], {
                let (m, v) = a.predict(&u);
                acq.value(m, v)
            });
        }
        // two members: EI is the mean of the members' EI, and the gradient is its gradient
        let acq = Acquisition::LogEi { best: -1.0 };
        let ens = Ensemble::new(vec![(&a, acq), (&b, acq)]);
        let ei = |p: &Posterior, u: &[f64]| {
            let (m, v) = p.predict(u);
            acq.value(m, v).exp()
        };
        let mut g = [0.0; 2];
        let v = ens.value_grad(&u, &mut g);
        let want = (0.5 * (ei(&a, &u) + ei(&b, &u))).ln();
        assert!((v - want).abs() < 1e-12, "{v} vs {want}");
        assert!((ens.value_batch(&[u.to_vec()])[0] - want).abs() < 1e-12);
        for j in 0..2 {
            let h = 1e-6;
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let fd = ((0.5 * (ei(&a, &up) + ei(&b, &up))).ln()
                - (0.5 * (ei(&a, &um) + ei(&b, &um))).ln())
                / (2.0 * h);
            assert!(
                (g[j] - fd).abs() < 1e-5 * fd.abs().max(1.0),
                "{j}: {} vs {fd}",
                g[j]
            );
        }
        // UCB: the plain mean of the members' values
        let ucb = Acquisition::Ucb { coef: 2.0 };
        let both = Ensemble::new(vec![(&a, ucb), (&b, ucb)]).value_batch(&[u.to_vec()])[0];
        let one = |p: &Posterior| {
            let (m, v) = p.predict(&u);
            ucb.value(m, v)
        };
        assert!((both - 0.5 * (one(&a) + one(&b))).abs() < 1e-12);
    }

    #[test]
    fn acquisition_gradients_match_finite_differences() {
        let x = vec![vec![0.1, 0.2], vec![0.5, 0.9], vec![0.8, 0.3]];
        let p = Posterior::new(
            Kernel::Matern52,
            GpHyper {
                lengthscales: vec![0.3, 0.4],
                outputscale: 1.0,
                noise: 1e-4,
                mean: 0.0,
            },
            x,
            vec![0.5, -1.0, 0.7],
            &[0.0; 3],
        )
        .unwrap();
        // best far below the data: LogEI deep in its tail, still a finite, correct gradient
        for acq in [
            Acquisition::Ucb { coef: 2.0 },
            Acquisition::LogEi { best: -1.0 },
            Acquisition::LogEi { best: -30.0 },
        ] {
            let u = [0.42, 0.55];
            let mut g = [0.0; 2];
            let v = acq.value_grad(&p, &u, &mut g);
            assert!(v.is_finite());
            for j in 0..2 {
                let h = 1e-6;
                let (mut up, mut um) = (u, u);
                up[j] += h;
                um[j] -= h;
                let (m1, v1) = p.predict(&up);
                let (m2, v2) = p.predict(&um);
                let fd = (acq.value(m1, v1) - acq.value(m2, v2)) / (2.0 * h);
                assert!(
                    (g[j] - fd).abs() < 1e-4 * fd.abs().max(1.0),
                    "{acq:?} {j}: {} vs {fd}",
                    g[j]
                );
            }
        }
    }
}
