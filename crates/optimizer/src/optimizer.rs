//! The study: a plain-data state machine that turns observations and running trials into the
//! next designs.
//!
//! Life of a trial: [`Study::ask`] hands out a design and records it as `Pending`; the coordinator
//! trains, then reports with [`Study::tell`]. Proposals come from, in order:
//! 1. retries of crashed trials (same design, same trial id);
//! 2. the initial design: scrambled Sobol points `0 .. n_initial` (default `max(5, d + 2)`);
//! 3. the GP + acquisition (phased schedule), with every pending trial and every earlier member
//!    of the same batch entered as a Kriging-believer fantasy;
//! 4. if the model cannot be used (no completed observation yet, or the fit failed), the next
//!    Sobol point, with the reason in [`ProposalKind::Fallback`]. `ask` always hands out
//!    something.
//!
//! **Failed and infeasible trials** (documented rule):
//! * `Outcome::Infeasible` (the design itself is bad: the robot cannot skate, the policy never
//!   stands up) is modelled as an observation at the *worst* completed J plus
//!   `penalty_margin` times the range of completed J. The region looks bad to the model without
//!   an extreme value that would wreck the standardization.
//! * `Outcome::Failed` (the training crashed: an infrastructure problem that says nothing about
//!   the design) is retried `max_retries` times; while awaiting a retry the design counts as
//!   pending, so nobody else gets it. After the last retry fails it is treated like infeasible.
//! * Until at least one trial completed, infeasible and failed trials are recorded but cannot
//!   enter the model (there is no "worst value" yet).
//!
//! Nothing vanishes: every trial stays in [`Study::trials`] with its status and failure log.
//!
//! **Determinism**: the random streams of a proposal are seeded by `(config.seed, number of
//! asks so far)`, the warm-start hyperparameters are part of the state, and no step depends on
//! threads or clocks. The same serialized state therefore gives the same proposal.

use serde::{Deserialize, Serialize};

use crate::acquisition::{Acquisition, AcquisitionChoice, AcquisitionSchedule, Ensemble};
use crate::error::{BoError, Result};
use crate::gp::{Gp, GpConfig, GpHyper, Posterior};
use crate::optimize::{AcqOptConfig, maximize};
use crate::sobol::Sobol;
use crate::space::{from_unit, to_unit, validate_bounds};

/// Identifier of a trial within a study (its index in [`Study::trials`]).
pub type TrialId = u64;

/// Rules for trials that did not produce a usable J.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailurePolicy {
    /// How many times a crashed training is handed out again before it counts as infeasible.
    pub max_retries: u32,
    /// Infeasible designs are modelled at `worst + penalty_margin * (worst - best)`.
    pub penalty_margin: f64,
}

impl Default for FailurePolicy {
    fn default() -> Self {
        Self {
            max_retries: 1,
            penalty_margin: 0.0,
        }
    }
}

/// Everything that defines a study. All fields are public plain data; `StudyConfig::new` fills
/// the documented defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    /// The search box, one `(lower, upper)` per design coordinate (e.g. wheel yaw angles).
    pub bounds: Vec<(f64, f64)>,
    pub seed: u64,
    /// Size of the initial Sobol design; `None` = `max(5, d + 2)`. BoTorch/Ax use `max(5, 2d)`;
    /// the two agree up to 3 dimensions, and with the output warp the smaller start is better
    /// at 20 and at 40 evaluations in 6D (Hartmann-6 over 100 seeds: 0.94 / 0.016 against
    /// 1.14 / 0.025; see the crate README).
    pub n_initial: Option<usize>,
    pub gp: GpConfig,
    pub schedule: AcquisitionSchedule,
    pub acq_opt: AcqOptConfig,
    pub failure: FailurePolicy,
    /// Minimum Euclidean distance in the unit cube between a new proposal and any pending design
    /// (including earlier members of the same batch). The Kriging believer already makes such
    /// points unattractive; this is the hard guarantee on top.
    pub min_distance: f64,
    /// Check the fitted GP by leave-one-out before following it: when it predicts the held-out
    /// observations no better than a constant does (their log predictive density), the
    /// proposal is the next point of the Sobol sequence instead of the acquisition optimum.
    /// A model whose lengthscales have collapsed below the spacing of the data (a narrow basin
    /// inside rings, as in Drop-wave) otherwise refines wherever it stands; space filling is
    /// what such a model can offer. Missing in a stored config = `false`, the behaviour the
    /// study was created with.
    #[serde(default)]
    pub model_check: bool,
}

/// Distance in the unit cube under which a proposal counts as a repeat of a tried design.
const REPEAT_RADIUS: f64 = 1e-6;

impl StudyConfig {
    pub fn new(bounds: Vec<(f64, f64)>, seed: u64) -> Self {
        Self {
            bounds,
            seed,
            n_initial: None,
            gp: GpConfig::default(),
            schedule: AcquisitionSchedule::default(),
            acq_opt: AcqOptConfig::default(),
            failure: FailurePolicy::default(),
            min_distance: 0.05,
            model_check: true,
        }
    }

    pub fn dim(&self) -> usize {
        self.bounds.len()
    }

    pub fn n_initial(&self) -> usize {
        self.n_initial.unwrap_or((self.dim() + 2).max(5))
    }
}

/// Status of a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrialStatus {
    /// Handed out, no result yet.
    Pending,
    Completed {
        value: f64,
        noise_var: Option<f64>,
    },
    Infeasible {
        reason: String,
    },
    /// Training crashed. `retry = true`: will be handed out again by the next `ask`.
    Failed {
        reason: String,
        retry: bool,
    },
}

/// What the coordinator reports for a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The objective J (to minimize) and optionally its noise variance (e.g. the squared
    /// standard error from the trainer's confidence interval).
    Completed {
        value: f64,
        noise_var: Option<f64>,
    },
    Infeasible {
        reason: String,
    },
    Failed {
        reason: String,
    },
}

/// One trial of the study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub id: TrialId,
    pub design: Vec<f64>,
    pub status: TrialStatus,
    /// How many times the design was handed out.
    pub attempts: u32,
    /// Reasons of every failed attempt, oldest first.
    pub failure_log: Vec<String>,
}

/// Why a design was proposed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ProposalKind {
    InitialDesign {
        index: u64,
    },
    /// Chosen by the model; mean and std of the latent J at the design, before fantasies.
    Model {
        acquisition: AcquisitionChoice,
        predicted_mean: f64,
        predicted_std: f64,
    },
    /// Quasi-random because the model could not be used; `reason` says why.
    Fallback {
        reason: String,
    },
    Retry {
        attempt: u32,
    },
}

/// A design handed out by [`Study::ask`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    pub trial_id: TrialId,
    pub design: Vec<f64>,
    pub kind: ProposalKind,
}

/// A design [`Study::suggest`] would propose (not yet registered).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Suggestion {
    pub design: Vec<f64>,
    pub kind: ProposalKind,
}

/// The best completed trial by raw J.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestObserved {
    pub trial_id: TrialId,
    pub design: Vec<f64>,
    pub value: f64,
}

/// The minimizer of the GP posterior mean over the box: for a noisy objective a better estimate
/// of the best design than the luckiest observation (this is how Ax ranks).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictedBest {
    pub design: Vec<f64>,
    /// Posterior mean of J there.
    pub mean: f64,
    /// Posterior standard deviation of the latent J there (observation noise excluded).
    pub std: f64,
}

/// One evaluated design ranked by the model: Ax's "best point by model". Every completed trial
/// of the same design (replicates: the same design trained with other seeds) counts towards it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recommendation {
    pub design: Vec<f64>,
    /// Posterior mean of J at the design.
    pub mean: f64,
    /// Posterior standard deviation of the latent J there (observation noise excluded).
    pub std: f64,
    /// Completed trials of this design, oldest first.
    pub trials: Vec<TrialId>,
    /// Mean of their observed J.
    pub observed_mean: f64,
}

/// The optimizer state. Plain data: serialize it (serde) after every `ask`/`tell` and rebuild it
/// with `serde_json::from_str` after a restart; nothing else is needed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Study {
    config: StudyConfig,
    trials: Vec<Trial>,
    /// Number of `ask` calls so far: part of the seed of the next proposal.
    asks: u64,
    /// Hyperparameters of the last fit, the warm start of the next one.
    warm_hyper: Option<GpHyper>,
}

/// Largest objective magnitude (and noise standard deviation) a study accepts. Far beyond any
/// cost of transport; small enough that squares and sums of such values stay finite and that
/// the GP's standardization keeps ordinary values apart.
pub const MAX_ABS_OBJECTIVE: f64 = 1e12;

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Observations the model sees, in the caller's units.
struct ModelData {
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    noise: Option<Vec<f64>>,
    n_completed: usize,
}

impl Study {
    /// A new, empty study. Validates the box and the configuration.
    pub fn new(config: StudyConfig) -> Result<Self> {
        validate_bounds(&config.bounds)?;
        config.schedule.validate().map_err(BoError::InvalidConfig)?;
        if !(config.min_distance.is_finite() && config.min_distance >= 0.0) {
            return Err(BoError::InvalidConfig(
                "min_distance must be finite and >= 0".into(),
            ));
        }
        if !(config.failure.penalty_margin.is_finite() && config.failure.penalty_margin >= 0.0) {
            return Err(BoError::InvalidConfig(
                "penalty_margin must be finite and >= 0".into(),
            ));
        }
        let g = &config.gp;
        for (name, (lo, hi)) in [
            ("lengthscale", g.lengthscale_bounds),
            ("outputscale", g.outputscale_bounds),
            ("noise", g.noise_bounds),
        ] {
            if !(lo > 0.0 && hi > lo && hi.is_finite()) {
                return Err(BoError::InvalidConfig(format!(
                    "{name} bounds ({lo}, {hi}) must satisfy 0 < lower < upper < inf"
                )));
            }
        }
        Ok(Self {
            config,
            trials: Vec::new(),
            asks: 0,
            warm_hyper: None,
        })
    }

    /// A study rebuilt from stored parts, exactly the state that serializing it would have
    /// kept: for a store that keeps the trials as rows of its own (the coordinator's database)
    /// instead of the serialized study. `trials[k].id` must be `k`; `asks` counts the `ask`
    /// calls made so far (part of the seed of the next proposal). The config is trusted as
    /// stored: it was validated when the study was made.
    pub fn from_parts(
        config: StudyConfig,
        trials: Vec<Trial>,
        asks: u64,
        warm_hyper: Option<GpHyper>,
    ) -> Result<Self> {
        if let Some((k, t)) = trials.iter().enumerate().find(|(k, t)| t.id != *k as u64) {
            return Err(BoError::InvalidConfig(format!(
                "trial ids must be dense: position {k} holds trial {}",
                t.id
            )));
        }
        Ok(Self {
            config,
            trials,
            asks,
            warm_hyper,
        })
    }

    /// The number of `ask` calls so far.
    pub fn asks(&self) -> u64 {
        self.asks
    }
    pub fn config(&self) -> &StudyConfig {
        &self.config
    }
    pub fn trials(&self) -> &[Trial] {
        &self.trials
    }
    pub fn trial(&self, id: TrialId) -> Option<&Trial> {
        self.trials.get(id as usize)
    }
    /// Hyperparameters of the most recent fit made by `ask` (unit-cube / standardized units).
    pub fn last_hyper(&self) -> Option<&GpHyper> {
        self.warm_hyper.as_ref()
    }

    /// Designs currently running or waiting for a retry.
    pub fn pending_designs(&self) -> Vec<Vec<f64>> {
        self.trials
            .iter()
            .filter(|t| {
                matches!(
                    t.status,
                    TrialStatus::Pending | TrialStatus::Failed { retry: true, .. }
                )
            })
            .map(|t| t.design.clone())
            .collect()
    }

    /// Propose `q` designs and register them as pending trials (retries of crashed trials first).
    pub fn ask(&mut self, q: usize) -> Result<Vec<Proposal>> {
        let mut out = Vec::with_capacity(q);
        for t in self.trials.iter_mut() {
            if out.len() == q {
                break;
            }
            if matches!(t.status, TrialStatus::Failed { retry: true, .. }) {
                t.status = TrialStatus::Pending;
                t.attempts += 1;
                out.push(Proposal {
                    trial_id: t.id,
                    design: t.design.clone(),
                    kind: ProposalKind::Retry {
                        attempt: t.attempts,
                    },
                });
            }
        }
        if out.len() < q {
            let (sugg, hyper) = self.suggest_inner(q - out.len(), self.proposal_seed())?;
            for s in sugg {
                let id = self.trials.len() as TrialId;
                self.trials.push(Trial {
                    id,
                    design: s.design.clone(),
                    status: TrialStatus::Pending,
                    attempts: 1,
                    failure_log: Vec::new(),
                });
                out.push(Proposal {
                    trial_id: id,
                    design: s.design,
                    kind: s.kind,
                });
            }
            if hyper.is_some() {
                self.warm_hyper = hyper;
            }
        }
        self.asks += 1;
        Ok(out)
    }

    /// What `ask(q)` would propose as new designs, without changing the state (retries are not
    /// included). A pure function of the state.
    pub fn suggest(&self, q: usize) -> Result<Vec<Suggestion>> {
        Ok(self.suggest_inner(q, self.proposal_seed())?.0)
    }

    fn proposal_seed(&self) -> u64 {
        splitmix(self.config.seed ^ splitmix(self.asks.wrapping_add(1)))
    }

    /// Report the outcome of a pending trial. A late result for a crashed trial that awaits its
    /// retry is accepted too.
    pub fn tell(&mut self, id: TrialId, outcome: Outcome) -> Result<()> {
        validate_outcome(&outcome)?;
        let max_retries = self.config.failure.max_retries;
        let t = self
            .trials
            .get_mut(id as usize)
            .ok_or(BoError::UnknownTrial(id))?;
        let open = matches!(t.status, TrialStatus::Pending)
            || (matches!(t.status, TrialStatus::Failed { retry: true, .. })
                && matches!(outcome, Outcome::Completed { .. }));
        if !open {
            return Err(BoError::TrialNotPending {
                id,
                state: format!("{:?}", t.status),
            });
        }
        t.status = match outcome {
            Outcome::Completed { value, noise_var } => TrialStatus::Completed { value, noise_var },
            Outcome::Infeasible { reason } => TrialStatus::Infeasible { reason },
            Outcome::Failed { reason } => {
                t.failure_log.push(reason.clone());
                let retry = (t.failure_log.len() as u32) <= max_retries;
                TrialStatus::Failed { reason, retry }
            }
        };
        Ok(())
    }

    /// Record a design evaluated outside the study (warm start from earlier runs, a hand-picked
    /// baseline). Returns its trial id.
    pub fn add_observation(&mut self, design: &[f64], outcome: Outcome) -> Result<TrialId> {
        to_unit(&self.config.bounds, design)?;
        validate_outcome(&outcome)?;
        let id = self.trials.len() as TrialId;
        self.trials.push(Trial {
            id,
            design: design.to_vec(),
            status: TrialStatus::Pending,
            attempts: 1,
            failure_log: Vec::new(),
        });
        self.tell(id, outcome)?;
        Ok(id)
    }

    /// Register a design the coordinator started on its own (an enqueued design); it is treated
    /// as pending by later proposals.
    pub fn add_pending(&mut self, design: &[f64]) -> Result<TrialId> {
        to_unit(&self.config.bounds, design)?;
        let id = self.trials.len() as TrialId;
        self.trials.push(Trial {
            id,
            design: design.to_vec(),
            status: TrialStatus::Pending,
            attempts: 1,
            failure_log: Vec::new(),
        });
        Ok(id)
    }

    /// The completed trial with the lowest J.
    pub fn best_observed(&self) -> Option<BestObserved> {
        self.trials
            .iter()
            .filter_map(|t| match t.status {
                TrialStatus::Completed { value, .. } => Some((t, value)),
                _ => None,
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(t, value)| BestObserved {
                trial_id: t.id,
                design: t.design.clone(),
                value,
            })
    }

    /// The GP's predicted minimum of J over the box with its uncertainty; `None` before any
    /// trial completed.
    pub fn predicted_best(&self) -> Result<Option<PredictedBest>> {
        let Some(gp) = self.fit_model(self.proposal_seed())? else {
            return Ok(None);
        };
        let post = gp.posterior();
        let means = post.mean_at_train();
        let mut order: Vec<usize> = (0..means.len()).collect();
        order.sort_by(|&a, &b| means[a].total_cmp(&means[b]));
        let starts: Vec<Vec<f64>> = order
            .iter()
            .take(5)
            .map(|&i| post.train_x()[i].clone())
            .collect();
        let cfg = AcqOptConfig {
            raw_samples: 256,
            num_restarts: 5,
            max_iters: 100,
            ..AcqOptConfig::default()
        };
        let res = maximize(
            &Ensemble::single(post, Acquisition::Ucb { coef: 0.0 }),
            &cfg,
            &starts,
            self.proposal_seed() ^ 0xB357,
        );
        let Some(best) = res.refined.first() else {
            return Ok(None);
        };
        let design = from_unit(&self.config.bounds, &best.u);
        let (mean, var) = gp.predict(&design)?;
        Ok(Some(PredictedBest {
            design,
            mean,
            std: var.sqrt(),
        }))
    }

    /// The evaluated designs ranked by the GP's posterior mean there, lowest first, at most
    /// `k` of them: the study's answer for a noisy objective, where the luckiest observation
    /// is a poor guess of the best design (the posterior mean pools a design's replicates and
    /// its neighbours, and discounts one good draw by the learned noise). Empty before any
    /// trial completed.
    pub fn recommend(&self, k: usize) -> Result<Vec<Recommendation>> {
        let Some(gp) = self.fit_model(self.proposal_seed())? else {
            return Ok(Vec::new());
        };
        let mut groups: Vec<(Vec<f64>, Vec<TrialId>, Vec<f64>)> = Vec::new();
        for t in &self.trials {
            if let TrialStatus::Completed { value, .. } = t.status {
                match groups.iter_mut().find(|g| g.0 == t.design) {
                    Some(g) => {
                        g.1.push(t.id);
                        g.2.push(value);
                    }
                    None => groups.push((t.design.clone(), vec![t.id], vec![value])),
                }
            }
        }
        let mut out = Vec::with_capacity(groups.len());
        for (design, trials, values) in groups {
            let (mean, var) = gp.predict(&design)?;
            out.push(Recommendation {
                observed_mean: values.iter().sum::<f64>() / values.len() as f64,
                design,
                mean,
                std: var.max(0.0).sqrt(),
                trials,
            });
        }
        out.sort_by(|a, b| {
            a.mean
                .total_cmp(&b.mean)
                .then(a.trials[0].cmp(&b.trials[0]))
        });
        out.truncate(k);
        Ok(out)
    }

    /// The GP fitted to the current observations (warm-started from the last fit), or `None`
    /// when no trial has completed.
    pub fn fit_model(&self, seed: u64) -> Result<Option<Gp>> {
        let data = self.model_data();
        if data.n_completed == 0 {
            return Ok(None);
        }
        let gp = Gp::fit(
            &self.config.bounds,
            &data.x,
            &data.y,
            data.noise.as_deref(),
            &self.config.gp,
            self.warm_hyper.as_ref(),
            seed,
        )?;
        Ok(Some(gp))
    }

    fn model_data(&self) -> ModelData {
        let completed: Vec<(&Trial, f64, Option<f64>)> = self
            .trials
            .iter()
            .filter_map(|t| match t.status {
                TrialStatus::Completed { value, noise_var } => Some((t, value, noise_var)),
                _ => None,
            })
            .collect();
        let mut data = ModelData {
            x: Vec::new(),
            y: Vec::new(),
            noise: None,
            n_completed: completed.len(),
        };
        if completed.is_empty() {
            return data;
        }
        let worst = completed
            .iter()
            .map(|c| c.1)
            .fold(f64::NEG_INFINITY, f64::max);
        let best = completed.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
        let penalty = worst + self.config.failure.penalty_margin * (worst - best);
        let any_noise = completed.iter().any(|c| c.2.is_some());
        let mut noise = Vec::new();
        for t in &self.trials {
            let (y, nv) = match t.status {
                TrialStatus::Completed { value, noise_var } => (value, noise_var.unwrap_or(0.0)),
                TrialStatus::Infeasible { .. } | TrialStatus::Failed { retry: false, .. } => {
                    (penalty, 0.0)
                }
                _ => continue,
            };
            data.x.push(t.design.clone());
            data.y.push(y);
            noise.push(nv);
        }
        if any_noise {
            data.noise = Some(noise);
        }
        data
    }

    fn suggest_inner(&self, q: usize, seed: u64) -> Result<(Vec<Suggestion>, Option<GpHyper>)> {
        let bounds = &self.config.bounds;
        let d = bounds.len();
        let n_init = self.config.n_initial() as u64;
        let sobol = Sobol::new(d, self.config.seed)?;
        let n_created = self.trials.len() as u64;
        let mut out: Vec<Suggestion> = Vec::with_capacity(q);
        let data = self.model_data();

        // Initial design, and quasi-random fallback while no trial has completed.
        while (out.len() as u64) < q as u64 {
            let idx = n_created + out.len() as u64;
            if idx < n_init {
                out.push(Suggestion {
                    design: from_unit(bounds, &sobol.point(idx)),
                    kind: ProposalKind::InitialDesign { index: idx },
                });
            } else if data.n_completed == 0 {
                out.push(Suggestion {
                    design: from_unit(bounds, &sobol.point(idx)),
                    kind: ProposalKind::Fallback {
                        reason: "no completed trial yet: continuing the Sobol design".into(),
                    },
                });
            } else {
                break;
            }
        }
        if out.len() == q {
            return Ok((out, None));
        }

        let mut gp = match Gp::fit(
            bounds,
            &data.x,
            &data.y,
            data.noise.as_deref(),
            &self.config.gp,
            self.warm_hyper.as_ref(),
            seed,
        ) {
            Ok(gp) => gp,
            Err(e) => {
                while out.len() < q {
                    let idx = n_created + out.len() as u64;
                    out.push(Suggestion {
                        design: from_unit(bounds, &sobol.point(idx)),
                        kind: ProposalKind::Fallback {
                            reason: format!("GP fit failed ({e}): Sobol point instead"),
                        },
                    });
                }
                return Ok((out, None));
            }
        };
        let hyper = gp.hyper().clone();
        let failed_check = self
            .config
            .model_check
            .then(|| loo_log_density(gp.posterior()))
            .flatten()
            .filter(|(model, constant)| model <= constant);
        if let Some((model, constant)) = failed_check {
            while out.len() < q {
                let idx = n_created + out.len() as u64;
                out.push(Suggestion {
                    design: from_unit(bounds, &sobol.point(idx)),
                    kind: ProposalKind::Fallback {
                        reason: format!(
                            "the GP predicts held-out observations no better than a constant (leave-one-out log density {model:.2} against {constant:.2}): Sobol point instead"
                        ),
                    },
                });
            }
            return Ok((out, Some(hyper)));
        }
        // Fantasies are (almost) noise-free: the variance at a pending design collapses, so
        // neither UCB nor EI sees value in proposing it again, however noisy the objective.
        let fantasy_noise = 1e-6 * hyper.outputscale.max(1e-6);
        let mut taken: Vec<Vec<f64>> = Vec::new();
        for p in self.pending_designs() {
            taken.push(to_unit(bounds, &p)?);
        }
        for s in &out {
            taken.push(to_unit(bounds, &s.design)?);
        }
        // Hyperparameter samples for the integrated acquisition (none unless configured).
        let mut samples = gp.sample_posteriors(&self.config.gp, splitmix(seed ^ 0x51CE));
        let believe = |p: &mut Posterior, u: &[f64]| {
            let (m, _) = p.predict(u);
            p.condition_on(u, m, fantasy_noise);
        };
        for u in &taken {
            believe(gp.posterior_mut(), u);
            for p in &mut samples {
                believe(p, u);
            }
        }
        // Every design already tried, for the exact-repeat guard below: an acquisition optimum
        // that lands on a tried design (typically the same corner of the box twice) is passed
        // over for the next candidate. The radius is far below any refinement BO needs.
        let mut tried: Vec<Vec<f64>> = Vec::with_capacity(self.trials.len());
        for t in &self.trials {
            tried.push(to_unit(bounds, &t.design)?);
        }

        while out.len() < q {
            let idx = n_created + out.len() as u64;
            let t = (idx.saturating_sub(n_init)) as usize;
            let choice = self.config.schedule.at(t);
            let post = gp.posterior();
            // The incumbent: the lowest posterior mean at a training point (fantasies included).
            let incumbent = |p: &Posterior| {
                p.mean_at_train()
                    .iter()
                    .enumerate()
                    .min_by(|a, b| a.1.total_cmp(b.1))
                    .map(|(i, m)| (i, *m))
                    .unwrap_or((0, 0.0))
            };
            let bound = |best: f64| match choice {
                AcquisitionChoice::Ucb { coef } => Acquisition::Ucb { coef },
                AcquisitionChoice::LogEi => Acquisition::LogEi {
                    best: best - self.config.schedule.ei_xi,
                },
            };
            let (inc, best) = incumbent(post);
            let acq = if samples.is_empty() {
                Ensemble::single(post, bound(best))
            } else {
                Ensemble::new(samples.iter().map(|p| (p, bound(incumbent(p).1))).collect())
            };
            let starts = vec![post.train_x()[inc].clone()];
            let res = maximize(
                &acq,
                &self.config.acq_opt,
                &starts,
                splitmix(seed ^ (out.len() as u64 + 1)),
            );
            let min_d = self.config.min_distance;
            let far = |u: &[f64]| {
                taken.iter().all(|p| dist(p, u) >= min_d)
                    && tried.iter().all(|p| dist(p, u) >= REPEAT_RADIUS)
            };
            let pick = res
                .refined
                .iter()
                .find(|c| far(&c.u) && c.value.is_finite())
                .or_else(|| res.raw.iter().find(|c| far(&c.u) && c.value.is_finite()))
                .map(|c| (c.u.clone(), None))
                .unwrap_or_else(|| {
                    // Everything near a pending design: take the raw sample farthest from them.
                    let u = res
                        .raw
                        .iter()
                        .map(|c| c.u.clone())
                        .max_by(|a, b| {
                            let da = taken.iter().map(|p| dist(p, a)).fold(f64::INFINITY, f64::min);
                            let db = taken.iter().map(|p| dist(p, b)).fold(f64::INFINITY, f64::min);
                            da.total_cmp(&db)
                        })
                        .unwrap_or_else(|| sobol.point(idx));
                    (u, Some("every acquisition optimum is within min_distance of a pending design: farthest raw sample instead".to_string()))
                });
            let (u, note) = pick;
            let (m, v) = gp.posterior().predict(&u);
            let kind = match note {
                Some(reason) => ProposalKind::Fallback { reason },
                None => {
                    let (mean, var) = gp.to_caller_units(m, v);
                    ProposalKind::Model {
                        acquisition: choice,
                        predicted_mean: mean,
                        predicted_std: var.max(0.0).sqrt(),
                    }
                }
            };
            gp.posterior_mut().condition_on(&u, m, fantasy_noise);
            for p in &mut samples {
                believe(p, &u);
            }
            taken.push(u.clone());
            out.push(Suggestion {
                design: from_unit(bounds, &u),
                kind,
            });
        }
        Ok((out, Some(hyper)))
    }
}

/// Fewest observations for which the leave-one-out check says anything.
const MODEL_CHECK_MIN_POINTS: usize = 4;

/// Leave-one-out log predictive density of the observations, summed, under the GP
/// ([`Posterior::loo`]) and under a constant model (each point predicted by the mean and
/// variance of the others, the variance widened by `1 + 1/(n-1)` for the estimated mean), in
/// the model's standardized units; `None` below [`MODEL_CHECK_MIN_POINTS`] or for data without
/// spread. O(n^2) from the fitted factor, so it costs nothing beside the fit.
fn loo_log_density(post: &Posterior) -> Option<(f64, f64)> {
    let y = post.train_y();
    let n = y.len();
    if n < MODEL_CHECK_MIN_POINTS {
        return None;
    }
    let ln_normal = |v: f64, m: f64, var: f64| {
        -0.5 * ((2.0 * std::f64::consts::PI * var).ln() + (v - m).powi(2) / var)
    };
    let model: f64 = post
        .loo()
        .iter()
        .zip(y)
        .map(|((m, var), yi)| ln_normal(*yi, *m, *var))
        .sum();
    let sum: f64 = y.iter().sum();
    let sum2: f64 = y.iter().map(|v| v * v).sum();
    let k = (n - 1) as f64;
    let mut constant = 0.0;
    for yi in y {
        let m = (sum - yi) / k;
        let var = ((sum2 - yi * yi) - k * m * m) / (k - 1.0);
        if var.is_nan() || var <= 0.0 {
            return None;
        }
        constant += ln_normal(*yi, m, var * (1.0 + 1.0 / k));
    }
    (model.is_finite() && constant.is_finite()).then_some((model, constant))
}

/// Check an objective value and its noise variance: finite, |value| and the noise standard
/// deviation at most [`MAX_ABS_OBJECTIVE`], variance >= 0. Public so that callers (the
/// coordinator, workers) refuse exactly what a study would.
pub fn check_objective(value: f64, noise_var: Option<f64>) -> Result<()> {
    if !value.is_finite() {
        return Err(BoError::NonFiniteObjective {
            what: "trial outcome".into(),
            value,
        });
    }
    if value.abs() > MAX_ABS_OBJECTIVE {
        return Err(BoError::ObjectiveOutOfRange {
            what: "objective value".into(),
            value,
            limit: MAX_ABS_OBJECTIVE,
        });
    }
    if let Some(nv) = noise_var {
        if !(nv.is_finite() && nv >= 0.0) {
            return Err(BoError::InvalidNoise { value: nv });
        }
        if nv.sqrt() > MAX_ABS_OBJECTIVE {
            return Err(BoError::ObjectiveOutOfRange {
                what: "noise standard deviation".into(),
                value: nv.sqrt(),
                limit: MAX_ABS_OBJECTIVE,
            });
        }
    }
    Ok(())
}

/// Check a result as workers report it: the objective value and its standard error (a standard
/// deviation, not a variance), within the same range as [`check_objective`]. The one check the
/// coordinator applies to posted results and workers apply before posting.
pub fn check_reported(value: f64, std_error: Option<f64>) -> Result<()> {
    check_objective(value, None)?;
    if let Some(s) = std_error
        && !(s.is_finite() && (0.0..=MAX_ABS_OBJECTIVE).contains(&s))
    {
        return Err(BoError::InvalidStandardError {
            value: s,
            limit: MAX_ABS_OBJECTIVE,
        });
    }
    Ok(())
}

fn validate_outcome(o: &Outcome) -> Result<()> {
    if let Outcome::Completed { value, noise_var } = o {
        check_objective(*value, *noise_var)?;
    }
    Ok(())
}
