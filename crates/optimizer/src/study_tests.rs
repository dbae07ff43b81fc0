//! Study-level tests: asynchronous batches, degenerate input, determinism, persistence,
//! failure handling and a small regret comparison.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::testfns::{BRANIN, FORRESTER, HARTMANN3, TestFunction};
use crate::*;

fn unit(bounds: &[(f64, f64)], x: &[f64]) -> Vec<f64> {
    space::to_unit(bounds, x).unwrap()
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// `n` rounds of ask(1) -> f -> tell; the proposals in order.
fn run_sequential(study: &mut Study, f: fn(&[f64]) -> f64, n: usize) -> Vec<Proposal> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let p = study.ask(1).unwrap().remove(0);
        let y = f(&p.design);
        study
            .tell(
                p.trial_id,
                Outcome::Completed {
                    value: y,
                    noise_var: None,
                },
            )
            .unwrap();
        out.push(p);
    }
    out
}

#[test]
fn eight_pending_trials_get_eight_distinct_designs() {
    for (noisy, hyper_samples) in [(false, 0), (true, 0), (false, 8)] {
        let bounds = BRANIN.bounds.to_vec();
        let mut config = StudyConfig::new(bounds.clone(), 5);
        config.gp.hyper_samples = hyper_samples;
        let mut study = Study::new(config).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..10 {
            let p = study.ask(1).unwrap().remove(0);
            let noise = if noisy {
                20.0 * (rng.random::<f64>() - 0.5)
            } else {
                0.0
            };
            study
                .tell(
                    p.trial_id,
                    Outcome::Completed {
                        value: (BRANIN.f)(&p.design) + noise,
                        noise_var: None,
                    },
                )
                .unwrap();
        }
        // 8 workers start at once, then 8 more while the first 8 are still running
        let first = study.ask(8).unwrap();
        let second = study.ask(8).unwrap();
        let all: Vec<Vec<f64>> = first
            .iter()
            .chain(&second)
            .map(|p| unit(&bounds, &p.design))
            .collect();
        assert_eq!(all.len(), 16);
        let mut min_d = f64::INFINITY;
        for i in 0..all.len() {
            assert!(all[i].iter().all(|v| v.is_finite()));
            for j in 0..i {
                min_d = min_d.min(dist(&all[i], &all[j]));
            }
        }
        assert!(
            min_d >= 0.05 - 1e-12,
            "noisy={noisy}, hyper_samples={hyper_samples}: closest pair of 16 running designs at {min_d}"
        );
        for p in first.iter().chain(&second) {
            assert!(matches!(p.kind, ProposalKind::Model { .. }), "{:?}", p.kind);
        }
    }
}

#[test]
fn one_dimensional_batch_stays_spread() {
    let mut study = Study::new(StudyConfig::new(FORRESTER.bounds.to_vec(), 2)).unwrap();
    run_sequential(&mut study, FORRESTER.f, 6);
    let batch = study.ask(8).unwrap();
    let xs: Vec<f64> = batch.iter().map(|p| p.design[0]).collect();
    for i in 0..8 {
        for j in 0..i {
            assert!((xs[i] - xs[j]).abs() >= 0.05 - 1e-12, "{xs:?}");
        }
    }
}

#[test]
fn degenerate_inputs_give_errors_or_finite_proposals() {
    let bounds = vec![(-1.0, 1.0), (0.0, 2.0)];
    let mut study = Study::new(StudyConfig::new(bounds.clone(), 9)).unwrap();
    // bad values are rejected with typed errors, the state is unchanged
    let p = study.ask(1).unwrap().remove(0);
    assert!(matches!(
        study.tell(
            p.trial_id,
            Outcome::Completed {
                value: f64::NAN,
                noise_var: None
            }
        ),
        Err(BoError::NonFiniteObjective { .. })
    ));
    assert!(matches!(
        study.tell(
            p.trial_id,
            Outcome::Completed {
                value: f64::INFINITY,
                noise_var: None
            }
        ),
        Err(BoError::NonFiniteObjective { .. })
    ));
    assert!(matches!(
        study.tell(
            p.trial_id,
            Outcome::Completed {
                value: 1.0,
                noise_var: Some(-1.0)
            }
        ),
        Err(BoError::InvalidNoise { .. })
    ));
    assert!(matches!(
        study.add_observation(
            &[2.0, 1.0],
            Outcome::Completed {
                value: 1.0,
                noise_var: None
            }
        ),
        Err(BoError::DesignOutOfBounds { .. })
    ));
    assert!(matches!(
        study.add_observation(
            &[0.0, f64::NAN],
            Outcome::Completed {
                value: 1.0,
                noise_var: None
            }
        ),
        Err(BoError::DesignOutOfBounds { .. })
    ));
    assert!(matches!(
        study.add_observation(
            &[0.0],
            Outcome::Completed {
                value: 1.0,
                noise_var: None
            }
        ),
        Err(BoError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        study.tell(
            999,
            Outcome::Completed {
                value: 1.0,
                noise_var: None
            }
        ),
        Err(BoError::UnknownTrial(999))
    ));
    assert!(matches!(
        Study::new(StudyConfig::new(vec![(1.0, 0.0)], 0)),
        Err(BoError::InvalidConfig(_))
    ));
    assert!(matches!(
        Study::new(StudyConfig::new(vec![], 0)),
        Err(BoError::InvalidConfig(_))
    ));
    assert_eq!(study.trials().len(), 1);
    study
        .tell(
            p.trial_id,
            Outcome::Completed {
                value: 1.0,
                noise_var: None,
            },
        )
        .unwrap();
    assert!(matches!(
        study.tell(
            p.trial_id,
            Outcome::Completed {
                value: 1.0,
                noise_var: None
            }
        ),
        Err(BoError::TrialNotPending { .. })
    ));

    let check = |s: &mut Study| {
        for p in s.ask(3).unwrap() {
            assert!(p.design.iter().all(|v| v.is_finite()), "{p:?}");
            unit(&bounds, &p.design);
        }
    };
    // a single observation (skip the initial design to force the model)
    let mut cfg = StudyConfig::new(bounds.clone(), 3);
    cfg.n_initial = Some(1);
    let mut single = Study::new(cfg.clone()).unwrap();
    single
        .add_observation(
            &[0.2, 0.3],
            Outcome::Completed {
                value: 4.0,
                noise_var: None,
            },
        )
        .unwrap();
    check(&mut single);
    assert!(single.predicted_best().unwrap().is_some());
    // duplicates with a constant objective
    let mut dup = Study::new(cfg.clone()).unwrap();
    for _ in 0..7 {
        dup.add_observation(
            &[0.5, 1.0],
            Outcome::Completed {
                value: 2.5,
                noise_var: None,
            },
        )
        .unwrap();
    }
    check(&mut dup);
    let pb = dup.predicted_best().unwrap().unwrap();
    assert!((pb.mean - 2.5).abs() < 1e-3 && pb.std.is_finite());
    // constant values at distinct designs, with known noise
    let mut flat = Study::new(cfg.clone()).unwrap();
    for i in 0..6 {
        let x = [-1.0 + 0.3 * i as f64, 0.3 * i as f64];
        flat.add_observation(
            &x,
            Outcome::Completed {
                value: -3.0,
                noise_var: Some(0.1),
            },
        )
        .unwrap();
    }
    check(&mut flat);
    // designs exactly on the bounds
    let mut corner = Study::new(cfg).unwrap();
    corner
        .add_observation(
            &[-1.0, 0.0],
            Outcome::Completed {
                value: 1.0,
                noise_var: None,
            },
        )
        .unwrap();
    corner
        .add_observation(
            &[1.0, 2.0],
            Outcome::Completed {
                value: 0.0,
                noise_var: None,
            },
        )
        .unwrap();
    check(&mut corner);
}

#[test]
fn same_state_and_seed_give_the_same_proposal_also_after_serde() {
    let mut study = Study::new(StudyConfig::new(BRANIN.bounds.to_vec(), 77)).unwrap();
    run_sequential(&mut study, BRANIN.f, 9);
    let pending = study.ask(2).unwrap();
    assert_eq!(pending.len(), 2);
    let json = serde_json::to_string(&study).unwrap();
    let restored: Study = serde_json::from_str(&json).unwrap();
    assert_eq!(restored, study);
    let a = study.suggest(3).unwrap();
    let b = study.suggest(3).unwrap();
    let c = restored.suggest(3).unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c);
    let mut s1 = study.clone();
    let mut s2 = restored;
    assert_eq!(s1.ask(2).unwrap(), s2.ask(2).unwrap());
    assert_eq!(s1, s2);
    // a different seed gives a different initial design
    let other = Study::new(StudyConfig::new(BRANIN.bounds.to_vec(), 78)).unwrap();
    let fresh = Study::new(StudyConfig::new(BRANIN.bounds.to_vec(), 77)).unwrap();
    assert_ne!(other.suggest(1).unwrap(), fresh.suggest(1).unwrap());
}

#[test]
fn ei_margin_is_validated_defaults_to_zero_in_old_states_and_moves_the_proposal() {
    // a negative or non-finite margin is a config error
    for xi in [-0.1, f64::NAN, f64::INFINITY] {
        let mut cfg = StudyConfig::new(BRANIN.bounds.to_vec(), 5);
        cfg.schedule = AcquisitionSchedule::log_ei_only();
        cfg.schedule.ei_xi = xi;
        let e = Study::new(cfg).expect_err("bad margin accepted");
        assert!(e.to_string().contains("ei_xi"), "{e}");
    }
    let mut cfg = StudyConfig::new(BRANIN.bounds.to_vec(), 5);
    cfg.schedule = AcquisitionSchedule::log_ei_only();
    let mut plain = Study::new(cfg.clone()).unwrap();
    run_sequential(&mut plain, BRANIN.f, 12);
    // a state persisted before the margin existed reads back with a margin of 0
    let mut json: serde_json::Value = serde_json::to_value(&plain).unwrap();
    let schedule = json["config"]["schedule"].as_object_mut().unwrap();
    assert_eq!(schedule.remove("ei_xi"), Some(serde_json::json!(0.0)));
    let old: Study = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(old, plain);
    // the same observations with a margin: the proposal asks for more than the incumbent's
    // neighbourhood, so it lands elsewhere
    json["config"]["schedule"]["ei_xi"] = serde_json::json!(0.5);
    let wide: Study = serde_json::from_value(json).unwrap();
    assert_eq!(wide.config().schedule.ei_xi, 0.5);
    let a = plain.suggest(1).unwrap();
    let b = wide.suggest(1).unwrap();
    assert!(
        a[0].design
            .iter()
            .chain(&b[0].design)
            .all(|v| v.is_finite())
    );
    assert!(
        dist(&a[0].design, &b[0].design) > 1e-3,
        "{:?} vs {:?}",
        a[0].design,
        b[0].design
    );
}

#[test]
fn failed_trials_are_retried_then_penalized_and_infeasible_ones_modelled_at_the_worst() {
    let mut cfg = StudyConfig::new(FORRESTER.bounds.to_vec(), 4);
    cfg.failure.max_retries = 1;
    let mut study = Study::new(cfg).unwrap();
    let ps = study.ask(3).unwrap();
    study
        .tell(
            ps[0].trial_id,
            Outcome::Completed {
                value: 1.0,
                noise_var: None,
            },
        )
        .unwrap();
    study
        .tell(
            ps[1].trial_id,
            Outcome::Completed {
                value: 5.0,
                noise_var: None,
            },
        )
        .unwrap();
    study
        .tell(
            ps[2].trial_id,
            Outcome::Failed {
                reason: "trainer OOM".into(),
            },
        )
        .unwrap();
    assert!(matches!(
        study.trial(ps[2].trial_id).unwrap().status,
        TrialStatus::Failed { retry: true, .. }
    ));
    assert_eq!(
        study.pending_designs().len(),
        1,
        "awaiting retry counts as pending"
    );
    let retry = study.ask(1).unwrap().remove(0);
    assert_eq!(retry.trial_id, ps[2].trial_id);
    assert_eq!(retry.kind, ProposalKind::Retry { attempt: 2 });
    study
        .tell(
            retry.trial_id,
            Outcome::Failed {
                reason: "trainer OOM again".into(),
            },
        )
        .unwrap();
    let t = study.trial(ps[2].trial_id).unwrap();
    assert!(matches!(t.status, TrialStatus::Failed { retry: false, .. }));
    assert_eq!(t.failure_log.len(), 2);
    let next = study.ask(1).unwrap().remove(0);
    assert!(!matches!(next.kind, ProposalKind::Retry { .. }));
    study
        .tell(
            next.trial_id,
            Outcome::Infeasible {
                reason: "falls over".into(),
            },
        )
        .unwrap();
    // the model sees both at the worst completed value (5.0): its mean there is close to 5
    let gp = study.fit_model(1).unwrap().unwrap();
    for id in [ps[2].trial_id, next.trial_id] {
        let (m, _) = gp.predict(&study.trial(id).unwrap().design).unwrap();
        assert!(m > 3.0, "penalized design predicted at {m}");
    }
    assert_eq!(study.trials().len(), 4, "nothing vanishes");
    assert_eq!(study.best_observed().unwrap().value, 1.0);
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn bo_regret(tf: &TestFunction, seed: u64, budget: usize) -> f64 {
    let mut cfg = StudyConfig::new(tf.bounds.to_vec(), seed);
    cfg.schedule = AcquisitionSchedule::log_ei_only();
    let mut study = Study::new(cfg).unwrap();
    run_sequential(&mut study, tf.f, budget);
    study.best_observed().unwrap().value - tf.optimum
}

fn random_regret(tf: &TestFunction, seed: u64, budget: usize) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..budget)
        .map(|_| {
            let x: Vec<f64> = tf
                .bounds
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..hi))
                .collect();
            (tf.f)(&x)
        })
        .fold(f64::INFINITY, f64::min)
        - tf.optimum
}

/// The small-seed version of the regret benchmark (`bo-bench regret` is the full one).
#[test]
fn bo_beats_random_search_on_forrester_and_branin() {
    for tf in [FORRESTER, BRANIN] {
        let budget = 20;
        let bo: Vec<f64> = (0..5).map(|s| bo_regret(&tf, s, budget)).collect();
        let rs: Vec<f64> = (0..5).map(|s| random_regret(&tf, s, budget)).collect();
        eprintln!("{}: BO {bo:?} vs random {rs:?}", tf.name);
        assert!(bo.iter().all(|r| r.is_finite() && *r >= -1e-9));
        assert!(
            median(bo.clone()) < 0.1 * median(rs.clone()),
            "{}: BO {bo:?} vs random {rs:?}",
            tf.name
        );
    }
}

/// The lengthscale cap (`GpConfig::lengthscale_bounds.1 = 2`) keeps a coordinate the fit finds
/// unimportant in play. On seeds 1 and 6 of the benchmark, Hartmann-3 with LogEI and the old
/// ceiling of 50 fitted x1 lengthscales of 2.7 and 6.3 near the optimum, called x1 irrelevant
/// and ended on the x1 = 0 face, 7.9e-3 above the optimum (`bo-bench regret --functions
/// hartmann3 --methods logei --lengthscale-max 50 --verbose`); with the cap both reach
/// x1 ~ 0.115 within 40 evaluations.
#[test]
fn capped_lengthscales_lead_hartmann3_off_the_x1_face() {
    for seed in [1, 6] {
        let mut cfg = StudyConfig::new(HARTMANN3.bounds.to_vec(), seed);
        cfg.schedule = AcquisitionSchedule::log_ei_only();
        assert_eq!(cfg.gp.lengthscale_bounds.1, 2.0, "the default cap");
        let mut study = Study::new(cfg).unwrap();
        run_sequential(&mut study, HARTMANN3.f, 40);
        let best = study.best_observed().unwrap();
        let regret = best.value - HARTMANN3.optimum;
        assert!(
            regret < 1e-3 && best.design[0] > 0.05,
            "seed {seed}: regret {regret:e} at {:?}",
            best.design
        );
    }
}

#[test]
fn predicted_best_is_near_the_true_minimum() {
    let mut cfg = StudyConfig::new(FORRESTER.bounds.to_vec(), 8);
    cfg.schedule = AcquisitionSchedule::log_ei_only();
    let mut study = Study::new(cfg).unwrap();
    run_sequential(&mut study, FORRESTER.f, 14);
    let pb = study.predicted_best().unwrap().unwrap();
    assert!((pb.design[0] - 0.757_249).abs() < 0.01, "{pb:?}");
    assert!(
        (pb.mean - FORRESTER.optimum).abs() < 0.05 && pb.std < 0.1,
        "{pb:?}"
    );
    let bo = study.best_observed().unwrap();
    assert!(bo.value >= FORRESTER.optimum - 1e-12);
}

#[test]
fn phased_schedule_is_reported_in_the_proposals() {
    let mut study = Study::new(StudyConfig::new(FORRESTER.bounds.to_vec(), 1)).unwrap();
    let mut kinds = Vec::new();
    for _ in 0..17 {
        let p = study.ask(1).unwrap().remove(0);
        kinds.push(p.kind.clone());
        study
            .tell(
                p.trial_id,
                Outcome::Completed {
                    value: (FORRESTER.f)(&p.design),
                    noise_var: None,
                },
            )
            .unwrap();
    }
    assert!(
        kinds[..5]
            .iter()
            .all(|k| matches!(k, ProposalKind::InitialDesign { .. }))
    );
    assert!(
        matches!(kinds[5], ProposalKind::Model { acquisition: AcquisitionChoice::Ucb { coef }, .. } if coef == 4.0)
    );
    assert!(matches!(
        kinds[16],
        ProposalKind::Model {
            acquisition: AcquisitionChoice::LogEi,
            ..
        }
    ));
}

#[test]
fn extreme_objectives_are_refused_and_change_nothing() {
    let bounds = FORRESTER.bounds.to_vec();
    let mut study = Study::new(StudyConfig::new(bounds, 3)).unwrap();
    let p = study.ask(1).unwrap().remove(0);
    let before = serde_json::to_string(&study).unwrap();
    for (value, noise_var) in [
        (1e308, None),
        (-1e308, None),
        (1.5e12, None),
        (1.0, Some(1e300)),
        (1.0, Some(f64::INFINITY)),
    ] {
        let r = study.tell(p.trial_id, Outcome::Completed { value, noise_var });
        assert!(
            matches!(
                r,
                Err(BoError::ObjectiveOutOfRange { .. }) | Err(BoError::InvalidNoise { .. })
            ),
            "{value:e} / {noise_var:?}: {r:?}"
        );
        assert_eq!(
            serde_json::to_string(&study).unwrap(),
            before,
            "state unchanged"
        );
    }
    // the limit itself is accepted
    study
        .tell(
            p.trial_id,
            Outcome::Completed {
                value: -optimizer::MAX_ABS_OBJECTIVE,
                noise_var: None,
            },
        )
        .unwrap();
    // boxes beyond +-1e9 or narrower than 1e-9 of their magnitude are refused
    for b in [
        (-1e308, 1e308),
        (0.0, 2e9),
        (1.0, 1.0 + 1e-12),
        (1e6, 1e6 + 1e-4),
    ] {
        assert!(
            matches!(
                Study::new(StudyConfig::new(vec![b], 0)),
                Err(BoError::InvalidConfig(_))
            ),
            "{b:?}"
        );
    }
    Study::new(StudyConfig::new(vec![(-1e9, 1e9)], 0)).unwrap();
    Study::new(StudyConfig::new(vec![(0.0, 1e-6)], 0)).unwrap();
}

#[test]
fn one_huge_outlier_does_not_stop_model_proposals() {
    let bounds = FORRESTER.bounds.to_vec();
    let mut config = StudyConfig::new(bounds, 4);
    config.n_initial = Some(4);
    let mut study = Study::new(config).unwrap();
    run_sequential(&mut study, FORRESTER.f, 5);
    // one 1e6x outlier among ordinary Forrester values (|f| <= ~16 on [0, 1])
    let p = study.ask(1).unwrap().remove(0);
    study
        .tell(
            p.trial_id,
            Outcome::Completed {
                value: 1e7,
                noise_var: None,
            },
        )
        .unwrap();
    for _ in 0..6 {
        let p = study.ask(1).unwrap().remove(0);
        assert!(
            matches!(p.kind, ProposalKind::Model { predicted_mean, predicted_std, .. }
                if predicted_mean.is_finite() && predicted_std.is_finite()),
            "after the outlier every proposal is still the model's: {:?}",
            p.kind
        );
        let y = (FORRESTER.f)(&p.design);
        study
            .tell(
                p.trial_id,
                Outcome::Completed {
                    value: y,
                    noise_var: None,
                },
            )
            .unwrap();
    }
    let best = study.predicted_best().unwrap().expect("a model");
    assert!(best.mean.is_finite() && best.std.is_finite(), "{best:?}");
    assert!(
        best.mean < 1e3,
        "the outlier does not drag the predicted best: {best:?}"
    );
}

/// A 1-D study observed at eight points of a smooth bowl with J's typical SEM, plus `extra`
/// replicates at x = 0.5 (the same design trained with other seeds).
fn bowl_study(extra: &[f64]) -> Study {
    let mut study = Study::new(StudyConfig::new(vec![(0.0, 1.0)], 3)).unwrap();
    let bowl = |x: f64| 10.0 + 8.0 * (x - 0.3) * (x - 0.3);
    for i in 0..8 {
        let x = i as f64 / 7.0;
        study
            .add_observation(
                &[x],
                Outcome::Completed {
                    value: bowl(x),
                    noise_var: Some(0.01),
                },
            )
            .unwrap();
    }
    for &dy in extra {
        study
            .add_observation(
                &[0.5],
                Outcome::Completed {
                    value: bowl(0.5) + dy,
                    noise_var: Some(0.01),
                },
            )
            .unwrap();
    }
    study
}

#[test]
fn replicates_that_agree_lower_the_posterior_variance_at_their_design() {
    let var_at = |s: &Study| s.fit_model(1).unwrap().unwrap().predict(&[0.5]).unwrap().1;
    let alone = var_at(&bowl_study(&[]));
    let replicated = var_at(&bowl_study(&[0.01, -0.01, 0.0]));
    assert!(
        replicated < 0.8 * alone,
        "variance at the design: {alone:.3e} alone, {replicated:.3e} with three agreeing replicates"
    );
}

#[test]
fn replicates_that_disagree_raise_the_learned_noise() {
    let noise_of = |s: &Study| s.fit_model(1).unwrap().unwrap().hyper().noise;
    let agree = noise_of(&bowl_study(&[0.01, -0.01, 0.0]));
    // seed-to-seed spread of J far above its SEM (0.1): five seeds of one design gave 9.5-10.7
    let disagree = noise_of(&bowl_study(&[0.6, -0.5, 0.4, -0.6]));
    assert!(
        disagree > 10.0 * agree,
        "learned noise (standardized): {agree:.3e} with agreeing replicates, {disagree:.3e} with disagreeing ones"
    );
}

#[test]
fn the_recommendation_of_a_study_with_one_lucky_outlier_is_not_the_outlier() {
    // Seven designs, one draw each, near a minimum at x = 0.3; x = 0.85 has three seeds, one of
    // which was lucky by far more than J's SEM.
    let mut study = Study::new(StudyConfig::new(vec![(0.0, 1.0)], 5)).unwrap();
    let bowl = |x: f64| 10.0 + 8.0 * (x - 0.3) * (x - 0.3);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for i in 0..7 {
        let x = i as f64 / 6.0;
        let y = bowl(x) + 0.2 * (rng.random::<f64>() - 0.5);
        study
            .add_observation(
                &[x],
                Outcome::Completed {
                    value: y,
                    noise_var: Some(0.01),
                },
            )
            .unwrap();
    }
    for dy in [-3.5, 0.3, -0.2] {
        study
            .add_observation(
                &[0.85],
                Outcome::Completed {
                    value: bowl(0.85) + dy,
                    noise_var: Some(0.01),
                },
            )
            .unwrap();
    }
    let lucky = study.best_observed().unwrap();
    assert_eq!(
        lucky.design,
        vec![0.85],
        "the outlier is the best observation"
    );
    let rec = study.recommend(3).unwrap();
    assert_eq!(rec.len(), 3);
    assert!(
        (rec[0].design[0] - 0.3).abs() < 0.2,
        "recommended {:?} (posterior mean {:.2}), expected a design near the minimum at 0.3",
        rec[0].design,
        rec[0].mean
    );
    let outlier = study.recommend(usize::MAX).unwrap();
    let o = outlier.iter().find(|r| r.design == vec![0.85]).unwrap();
    assert_eq!(o.trials.len(), 3, "its replicates are pooled");
    assert!(rec.windows(2).all(|w| w[0].mean <= w[1].mean));
}

/// Drop-wave's closed loop: the regret after 40 evaluations and how many proposals were the
/// model check's Sobol fallback.
fn dropwave_run(seed: u64, model_check: bool) -> (f64, usize) {
    let tf = &crate::testfns::DROP_WAVE;
    let mut cfg = StudyConfig::new(tf.bounds.to_vec(), seed);
    cfg.model_check = model_check;
    let mut study = Study::new(cfg).unwrap();
    let fallbacks = run_sequential(&mut study, tf.f, 40)
        .iter()
        .filter(|p| {
            matches!(&p.kind, ProposalKind::Fallback { reason } if reason.contains("leave-one-out"))
        })
        .count();
    let best = study.best_observed().unwrap().value;
    (best - tf.optimum, fallbacks)
}

#[test]
fn a_model_that_predicts_no_better_than_a_constant_hands_out_sobol_points() {
    // Drop-wave: a narrow basin inside rings finer than 40 points resolve; the fitted
    // lengthscales collapse and the model, followed, refines one ring
    let seeds = 0..30;
    let with: Vec<(f64, usize)> = seeds.clone().map(|s| dropwave_run(s, true)).collect();
    let without: Vec<(f64, usize)> = seeds.clone().map(|s| dropwave_run(s, false)).collect();
    assert!(with.iter().any(|r| r.1 > 0), "{with:?}");
    assert!(without.iter().all(|r| r.1 == 0));
    let sobol: Vec<f64> = seeds
        .map(|s| {
            let tf = &crate::testfns::DROP_WAVE;
            let q = crate::sobol::Sobol::new(2, s).unwrap();
            (0..40)
                .map(|i| (tf.f)(&space::from_unit(tf.bounds, &q.point(i))))
                .fold(f64::INFINITY, f64::min)
                - tf.optimum
        })
        .collect();
    let (w, wo, so) = (
        median(with.iter().map(|r| r.0).collect()),
        median(without.iter().map(|r| r.0).collect()),
        median(sobol),
    );
    eprintln!(
        "Drop-wave median regret @40 over 30 seeds: check {w:.3}, none {wo:.3}, Sobol {so:.3}"
    );
    assert!(w < 0.8 * wo, "the check did not help: {w} against {wo}");
    assert!(
        w <= 1.25 * so,
        "below space filling: {w} against Sobol {so}"
    );

    // a smooth bowl passes the check: every proposal after the initial design is the model's
    let mut cfg = StudyConfig::new(BRANIN.bounds.to_vec(), 2);
    cfg.model_check = true;
    let mut study = Study::new(cfg).unwrap();
    let n_init = study.config().n_initial();
    for (k, p) in run_sequential(&mut study, BRANIN.f, 20).iter().enumerate() {
        if k >= n_init {
            assert!(
                matches!(p.kind, ProposalKind::Model { .. }),
                "{k}: {:?}",
                p.kind
            );
        }
    }
    // a state persisted before the check existed reads back without it
    let mut json = serde_json::to_value(&study).unwrap();
    let cfg = json["config"].as_object_mut().unwrap();
    assert_eq!(cfg.remove("model_check"), Some(serde_json::json!(true)));
    let old: Study = serde_json::from_value(json).unwrap();
    assert!(!old.config().model_check);
}
