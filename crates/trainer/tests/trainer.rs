//! Trainer behaviour: resume continues the same run, bad input is a clear error.

use std::ops::ControlFlow;

use skate_trainer::{DesignSpec, Policy, TrainConfig, TrainError};

fn tiny(iterations: usize) -> TrainConfig {
    let mut cfg = TrainConfig::new(DesignSpec::Wheels {
        space: skate_sim::DesignSpace::OneD,
        params: vec![0.35],
    });
    cfg.budget.iterations = iterations;
    cfg.budget.num_envs = 8;
    cfg.ppo.num_steps_per_env = 8;
    cfg.ppo.num_mini_batches = 2;
    cfg.ppo.num_learning_epochs = 2;
    cfg.ppo.actor_hidden_dims = vec![32, 32];
    cfg.ppo.critic_hidden_dims = vec![32, 32];
    cfg.ppo.threads = 1;
    cfg.threads = 2;
    cfg.checkpoint_every = 2;
    cfg.objective.window_steps = 20;
    cfg.seed = 3;
    cfg
}

/// Metrics without the wall-clock fields.
fn comparable(run: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            for k in [
                "wall_seconds",
                "steps_per_second",
                "collect_seconds",
                "update_seconds",
            ] {
                v.as_object_mut().unwrap().remove(k);
            }
            v
        })
        .collect()
}

/// `tiny` with every piece of state that must survive a resume switched on: correlated
/// exploration noise, the gait clock and its rewards, the swing reward, a command
/// curriculum that promotes at once, and mirror-symmetry augmentation (whose mirrored
/// observations also move the normaliser).
fn tiny_stateful(iterations: usize) -> TrainConfig {
    let mut cfg = tiny(iterations);
    cfg.ppo.noise_correlation = 0.9;
    cfg.ppo.symmetry_augmentation = true;
    cfg.ppo.schedule = skate_ppo::Schedule::Adaptive;
    cfg.env.gait_clock_period = Some(0.8);
    cfg.env.rewards.gait = 1.0;
    cfg.env.rewards.feet_air_time = 1.0;
    cfg.command_curriculum.start = 0.3;
    cfg.command_curriculum.max_error_ratio = 10.0;
    // the bonus fades to nothing across the stop at iteration 2
    cfg.entropy_curriculum = skate_trainer::Fade {
        start: 1,
        iterations: 2,
        end: 0.0,
    };
    // random pushes from iteration 1 on, across the stop (their draws are in each env's stream)
    cfg.push = skate_trainer::Pushes {
        start: 1,
        interval_steps: 3,
        max_vel: 0.5,
    };
    cfg
}

/// `[push]` reaches the training environments from its start iteration, and not before: a run
/// whose pushes start after its last iteration is the run without pushes bit for bit, one
/// that pushes from the start is not.
#[test]
fn pushes_reach_training_from_their_start_only() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, push: skate_trainer::Pushes| {
        let mut cfg = tiny(2);
        cfg.push = push;
        let out = dir.path().join(name);
        skate_trainer::train(&cfg, &out, &mut |_| ControlFlow::Continue(())).unwrap();
        comparable(&out)
    };
    let shove = |start| skate_trainer::Pushes {
        start,
        interval_steps: 2,
        max_vel: 0.8,
    };
    let quiet = run("quiet", skate_trainer::Pushes::default());
    assert_eq!(run("later", shove(5)), quiet);
    assert_ne!(run("pushed", shove(0)), quiet);
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    resume_matches(tiny);
    resume_matches(tiny_stateful);
}

fn resume_matches(config: fn(usize) -> TrainConfig) {
    let dir = tempfile::tempdir().unwrap();
    let straight = dir.path().join("straight");
    let a =
        skate_trainer::train(&config(4), &straight, &mut |_| ControlFlow::Continue(())).unwrap();
    let stopped = dir.path().join("stopped");
    skate_trainer::train(&config(2), &stopped, &mut |_| ControlFlow::Continue(())).unwrap();
    let b = skate_trainer::resume(&stopped, Some(4), &mut |_| ControlFlow::Continue(())).unwrap();
    assert_eq!(comparable(&straight), comparable(&stopped));
    assert_eq!(a.j.to_bits(), b.j.to_bits(), "J {} vs {}", a.j, b.j);
    assert_eq!(a.env_steps, b.env_steps);
    // the same weights: the same deterministic actions
    let pa = Policy::load(&a.checkpoint).unwrap();
    let pb = Policy::load(&b.checkpoint).unwrap();
    let obs = vec![0.1f32; pa.config.env.obs_dim() * 3];
    assert_eq!(pa.act(&obs).unwrap(), pb.act(&obs).unwrap());
    // the entropy bonus in force at the end: the config's, times its curriculum's factor
    let c = config(4);
    let want = c.ppo.entropy_coef * c.entropy_curriculum.factor(3);
    for s in [&a, &b] {
        let ppo = skate_ppo::Ppo::load(&s.checkpoint).unwrap();
        assert_eq!(ppo.config().entropy_coef, want);
    }
    if config(4).command_curriculum.start < 1.0 {
        // the curriculum really moved (and the resumed run followed it)
        let last = comparable(&straight).pop().unwrap();
        assert!(last["command_level"].as_f64().unwrap() > 0.3, "{last}");
    }
}

/// The error breakdown of a random-command evaluation partitions its steps: in each group the
/// bins' shares add up to one and their weighted errors to the overall means; with a command
/// every 2 s, no step is more than 2 s from a change, and the first second holds half the steps.
#[test]
fn evaluation_breakdown_partitions_the_steps() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(1);
    cfg.env.commands.resample_steps = 100;
    let s = skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let p = Policy::load(&s.checkpoint).unwrap();
    let r = skate_trainer::evaluate_random(&p, 4, 300, 5).unwrap();
    assert_eq!(r.falls, 0, "an untrained policy that stands for 6 s: {r:?}");
    // four environments on their own commands: a spread, and a smaller one than the errors
    assert!(
        r.lin_vel_error_se > 0.0 && r.lin_vel_error_se < r.lin_vel_error,
        "{r:?}"
    );
    assert!(
        r.yaw_rate_error_se > 0.0 && r.yaw_rate_error_se < r.yaw_rate_error,
        "{r:?}"
    );
    for group in ["since command change (s)", "commanded speed (m/s)"] {
        let bins: Vec<_> = r.breakdown.iter().filter(|b| b.group == group).collect();
        assert_eq!(bins.len(), 3, "{group}: {bins:?}");
        let share: f64 = bins.iter().map(|b| b.fraction).sum();
        let lin: f64 = bins.iter().map(|b| b.fraction * b.lin_vel_error).sum();
        let yaw: f64 = bins.iter().map(|b| b.fraction * b.yaw_rate_error).sum();
        assert!((share - 1.0).abs() < 1e-12, "{group}: shares {share}");
        assert!(
            (lin - r.lin_vel_error).abs() < 1e-9,
            "{group}: {lin} vs {r:?}"
        );
        assert!(
            (yaw - r.yaw_rate_error).abs() < 1e-9,
            "{group}: {yaw} vs {r:?}"
        );
    }
    let since: Vec<_> = r
        .breakdown
        .iter()
        .filter(|b| b.group.starts_with("since"))
        .map(|b| (b.label.as_str(), b.fraction))
        .collect();
    assert_eq!(since, [("0-1", 0.5), ("1-2", 0.5), (">= 2", 0.0)]);

    // With the fall height over the trunk every step is a fall: the bins count them all, in
    // the first second after a (reset's) command, and the causes name the condition.
    let mut low = Policy::load(&s.checkpoint).unwrap();
    low.config.env.terminations.min_height = 10.0;
    let r = skate_trainer::evaluate_random(&low, 4, 30, 5).unwrap();
    assert_eq!(r.falls, 4 * 30, "{r:?}");
    assert_eq!(r.falls_by_cause.get("height"), Some(&r.falls), "{r:?}");
    for group in ["since command change (s)", "commanded speed (m/s)"] {
        let falls: usize = r
            .breakdown
            .iter()
            .filter(|b| b.group == group)
            .map(|b| b.falls)
            .sum();
        assert_eq!(falls, r.falls, "{group}: {r:?}");
    }
    assert_eq!(r.breakdown[0].falls, r.falls, "{:?}", r.breakdown[0]);
}

#[test]
fn selection_ships_the_best_scoring_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(6);
    cfg.selection = skate_trainer::Selection {
        checkpoints: 3,
        episodes: 3,
        steps: 40,
        ..Default::default()
    };
    let s = skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let sel = s.selection.expect("selection is on");
    let its: Vec<u64> = sel.candidates.iter().map(|c| c.iteration).collect();
    assert_eq!(
        its,
        [6, 4, 2],
        "the final policy and the two checkpoints before it"
    );
    // each score is that checkpoint's own held-out evaluation
    for c in &sel.candidates {
        let p = Policy::load(&c.path).unwrap();
        let r = skate_trainer::evaluate_random(&p, 3, 40, cfg.selection.seed).unwrap();
        assert_eq!(r.lin_vel_error, c.lin_vel_error, "{c:?}");
        assert_eq!(
            c.score,
            cfg.selection
                .score(r.lin_vel_error, r.yaw_rate_error, r.fall_rate)
        );
    }
    let best = sel
        .candidates
        .iter()
        .map(|c| c.score)
        .fold(f64::INFINITY, f64::min);
    let chosen = sel
        .candidates
        .iter()
        .find(|c| c.iteration == sel.chosen)
        .unwrap();
    assert_eq!(chosen.score, best);
    let shipped = std::fs::read(dir.path().join("policy.safetensors")).unwrap();
    assert_eq!(shipped, std::fs::read(&chosen.path).unwrap());

    // A final checkpoint that falls every step (its config puts the fall height over the
    // trunk) is passed over for an older one, whose bytes then ship.
    let last = dir.path().join("checkpoints/iter_000006.safetensors");
    let mut bad = Policy::load(&last).unwrap();
    bad.config.env.terminations.min_height = 10.0;
    let meta = std::collections::HashMap::from([(
        skate_trainer::CONFIG_KEY.to_string(),
        serde_json::to_string(&bad.config).unwrap(),
    )]);
    bad.ppo.save_with_metadata(&last, &meta).unwrap();
    let sel = skate_trainer::select_checkpoint(&cfg, dir.path(), 6).unwrap();
    // (every step falls; the episodes still running at the end count in the denominator)
    assert!(sel.candidates[0].fall_rate > 0.9, "{:?}", sel.candidates[0]);
    assert_ne!(sel.chosen, 6, "{sel:?}");
    let chosen = sel
        .candidates
        .iter()
        .find(|c| c.iteration == sel.chosen)
        .unwrap();
    let shipped = std::fs::read(dir.path().join("policy.safetensors")).unwrap();
    assert_eq!(shipped, std::fs::read(&chosen.path).unwrap());

    // a deleted checkpoint is passed over, not an error
    std::fs::remove_file(dir.path().join("checkpoints/iter_000004.safetensors")).unwrap();
    let sel = skate_trainer::select_checkpoint(&cfg, dir.path(), 6).unwrap();
    let its: Vec<u64> = sel.candidates.iter().map(|c| c.iteration).collect();
    assert_eq!(its, [6, 2]);
    assert_eq!(sel.chosen, 2);

    // selection off by default: the final policy ships and the summary says nothing
    let off = tempfile::tempdir().unwrap();
    let s = skate_trainer::train(&tiny(2), off.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    assert!(s.selection.is_none());
}

#[test]
fn averaging_takes_the_mean_actor_and_the_newest_rest() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(6);
    cfg.checkpoint_every = 1;
    skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let found = skate_trainer::checkpoints_between(dir.path(), 4, u64::MAX).unwrap();
    let its: Vec<u64> = found.iter().map(|(i, _)| *i).collect();
    assert_eq!(
        its,
        [4, 5, 6],
        "oldest first, the final checkpoint included"
    );
    let out = dir.path().join("avg.safetensors");
    let r = skate_trainer::average_checkpoints(&found, &out).unwrap();
    assert_eq!(r.iterations, [4, 5, 6]);

    let parts: Vec<Policy> = found
        .iter()
        .map(|(_, p)| Policy::load(p).unwrap())
        .collect();
    let avg = Policy::load(&out).unwrap();
    let n = avg.ppo.actor().params().len();
    for k in 0..n {
        let mean = parts
            .iter()
            .map(|p| p.ppo.actor().params()[k] as f64)
            .sum::<f64>()
            / 3.0;
        assert!(
            (avg.ppo.actor().params()[k] as f64 - mean).abs() < 1e-6,
            "{k}"
        );
    }
    // the iterates differ, so the average is none of them
    assert_ne!(avg.ppo.actor().params(), parts[2].ppo.actor().params());
    // everything but the actor is the newest checkpoint's
    let newest = &parts[2];
    assert_eq!(avg.ppo.critic().params(), newest.ppo.critic().params());
    assert_eq!(avg.ppo.log_std(), newest.ppo.log_std());
    assert_eq!(
        avg.ppo.obs_normalizer().mean(),
        newest.ppo.obs_normalizer().mean()
    );
    assert_eq!(
        avg.ppo.obs_normalizer().count(),
        newest.ppo.obs_normalizer().count()
    );
    assert_eq!(avg.ppo.iteration(), 6);
    assert_eq!(avg.config, newest.config);
    let meta = skate_ppo::checkpoint::read_metadata(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(meta[skate_trainer::average::AVERAGED_KEY], "[4,5,6]");
    // one checkpoint averages to itself
    let one = dir.path().join("one.safetensors");
    skate_trainer::average_checkpoints(&found[2..], &one).unwrap();
    assert_eq!(
        Policy::load(&one).unwrap().ppo.actor().params(),
        newest.ppo.actor().params()
    );
    // the averaged policy evaluates like any other
    let rep = skate_trainer::evaluate_random(&avg, 2, 20, 5).unwrap();
    assert!(rep.lin_vel_error.is_finite());

    // nothing to average, a different design, a corrupt file: clear errors, nothing written
    let none = dir.path().join("none.safetensors");
    assert!(skate_trainer::average_checkpoints(&[], &none).is_err());
    assert!(
        skate_trainer::checkpoints_between(dir.path(), 7, 9)
            .unwrap()
            .is_empty()
    );
    let other = tempfile::tempdir().unwrap();
    let mut ocfg = tiny(1);
    ocfg.design = DesignSpec::Wheels {
        space: skate_sim::DesignSpace::OneD,
        params: vec![0.2],
    };
    let o = skate_trainer::train(&ocfg, other.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let mixed = vec![(1, o.checkpoint.clone()), found[2].clone()];
    let e = skate_trainer::average_checkpoints(&mixed, &none).unwrap_err();
    assert!(e.to_string().contains("same design"), "{e}");
    let corrupt = dir.path().join("corrupt.safetensors");
    let bytes = std::fs::read(&found[0].1).unwrap();
    std::fs::write(&corrupt, &bytes[..bytes.len() / 2]).unwrap();
    let e = skate_trainer::average_checkpoints(&[(4, corrupt.clone()), found[2].clone()], &none)
        .unwrap_err();
    assert!(e.to_string().contains("corrupt.safetensors"), "{e}");
    assert!(!none.exists());
}

#[test]
fn averaging_config_ships_the_mean_of_the_last_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(6);
    cfg.checkpoint_every = 2;
    cfg.averaging.iterations = 4;
    let s = skate_trainer::train(&cfg, dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let r = s.averaging.as_ref().expect("averaging is on");
    assert_eq!(r.iterations, [2, 4, 6], "final - 4 ..= final");
    assert_eq!(r.out, s.checkpoint);
    let shipped = Policy::load(&s.checkpoint).unwrap();
    let parts: Vec<Policy> = [2u64, 4, 6]
        .iter()
        .map(|i| {
            Policy::load(
                dir.path()
                    .join(format!("checkpoints/iter_{i:06}.safetensors")),
            )
            .unwrap()
        })
        .collect();
    for (k, &v) in shipped.ppo.actor().params().iter().enumerate() {
        let mean = parts
            .iter()
            .map(|p| p.ppo.actor().params()[k] as f64)
            .sum::<f64>()
            / 3.0;
        assert!((v as f64 - mean).abs() < 1e-6, "{k}");
    }
    // the final checkpoint stays the last iterate, so the run still resumes from it
    assert_ne!(shipped.ppo.actor().params(), parts[2].ppo.actor().params());
    let meta =
        skate_ppo::checkpoint::read_metadata(&std::fs::read(&s.checkpoint).unwrap()).unwrap();
    assert_eq!(meta[skate_trainer::average::AVERAGED_KEY], "[2,4,6]");
    let text = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    assert!(text.contains("\"averaging\""), "{text}");
}

#[test]
fn training_aborts_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let mut seen = 0;
    let r = skate_trainer::train(&tiny(5), dir.path(), &mut |m| {
        seen = m.iteration;
        if m.iteration == 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert!(matches!(r, Err(TrainError::Aborted(2))), "{r:?}");
    assert_eq!(seen, 2);
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = skate_trainer::train(&tiny(1), dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let bytes = std::fs::read(&s.checkpoint).unwrap();
    // truncated
    let e = Policy::from_bytes(&bytes[..bytes.len() / 2]).err().unwrap();
    assert!(matches!(e, TrainError::Checkpoint(_)), "{e}");
    // corrupt: flip a byte in the tensor data
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n - 10] ^= 0xff;
    assert!(Policy::from_bytes(&bad).is_err());
    assert!(Policy::load(dir.path().join("missing.safetensors")).is_err());
    // configs
    let e = TrainConfig::from_toml_str("[design]\nkind = \"wheels\"\nspace = \"1d\"\nparams = [0.3]\n[budget]\niterations = 3\nturbo = true\n").unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    let e = TrainConfig::from_toml_str(
        "[design]\nkind = \"wheels\"\nspace = \"1d\"\nparams = [0.3]\n[ppo]\nlearning_rate = nan\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("learning_rate"), "{e}");
    let e =
        TrainConfig::from_toml_str("[design]\nkind = \"wheels\"\nspace = \"1d\"\nparams = [2.0]\n")
            .unwrap_err();
    assert!(e.to_string().contains("pi/2"), "{e}");
    let e =
        TrainConfig::from_toml_str("[design]\nkind = \"wheels\"\nspace = \"2d\"\nparams = [0.3]\n")
            .unwrap_err();
    assert!(e.to_string().contains("2 parameters"), "{e}");
    // mirror augmentation on a design that is not its own mirror image
    let e = TrainConfig::from_toml_str(
        "[design]\nkind = \"wheels\"\nspace = \"4d\"\nparams = [0.1, 0.3, 0.2, -0.2]\n[ppo]\nsymmetry_augmentation = true\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("symmetric"), "{e}");
    assert!(e.to_string().contains("wheel angles"), "{e}");
    // the same design mirrored is fine
    TrainConfig::from_toml_str(
        "[design]\nkind = \"wheels\"\nspace = \"4d\"\nparams = [-0.3, 0.3, 0.2, -0.2]\n[ppo]\nsymmetry_augmentation = true\n",
    )
    .unwrap();
}

/// `ActionChoice::Sampled` acts as the training rollouts do: the same seed gives the same
/// evaluation, another seed another one, and both differ from the mean's; the commands (drawn
/// from the environment's seed) stay the same, so the commanded speed does not move.
#[test]
fn sampled_actions_are_seeded_noise_around_the_mean() {
    use skate_trainer::{ActionChoice, evaluate_random_with};
    let dir = tempfile::tempdir().unwrap();
    let s = skate_trainer::train(&tiny(1), dir.path(), &mut |_| ControlFlow::Continue(())).unwrap();
    let p = Policy::load(&s.checkpoint).unwrap();
    let mean = evaluate_random_with(&p, 3, 60, 5, ActionChoice::Mean).unwrap();
    let a = evaluate_random_with(&p, 3, 60, 5, ActionChoice::Sampled { seed: 9 }).unwrap();
    let again = evaluate_random_with(&p, 3, 60, 5, ActionChoice::Sampled { seed: 9 }).unwrap();
    let b = evaluate_random_with(&p, 3, 60, 5, ActionChoice::Sampled { seed: 10 }).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
    assert_ne!(a.cot, b.cot, "{a:?} {b:?}");
    assert_ne!(a.cot, mean.cot, "{a:?} {mean:?}");
    let plain = skate_trainer::evaluate_random(&p, 3, 60, 5).unwrap();
    assert_eq!(
        serde_json::to_string(&plain).unwrap(),
        serde_json::to_string(&mean).unwrap()
    );
}

/// `tiny` on many designs: psi drawn per environment from [0, 1.2], seen in the observation.
fn tiny_conditioned(iterations: usize) -> TrainConfig {
    let mut cfg = tiny(iterations);
    cfg.env.design_obs = true;
    cfg.design_range = Some(skate_trainer::DesignRange {
        lower: vec![0.0],
        upper: vec![1.2],
    });
    cfg.ppo.symmetry_augmentation = true;
    cfg
}

#[test]
fn a_design_range_gives_every_env_its_own_design_in_its_own_stratum() {
    let cfg = tiny_conditioned(1);
    let feet = cfg.env_feet().unwrap().expect("one design per env");
    assert_eq!(feet.len(), cfg.budget.num_envs);
    let mut strata: Vec<usize> = feet
        .iter()
        .map(|f| match f {
            skate_sim::Feet::Wheels(w) => {
                let a = w.angles();
                let psi = a[1] as f64;
                assert_eq!(a, skate_sim::WheelAngles::x_config(a[1]).unwrap().angles());
                assert!((0.0..=1.2).contains(&psi), "{psi}");
                (psi / 1.2 * feet.len() as f64) as usize
            }
            skate_sim::Feet::Plain => panic!("wheels expected"),
        })
        .collect();
    strata.sort();
    assert_eq!(
        strata,
        (0..feet.len()).collect::<Vec<_>>(),
        "one design per stratum"
    );
    // seeded: the same seed draws the same designs, another seed others
    assert_eq!(cfg.env_feet().unwrap(), Some(feet.clone()));
    let mut other = cfg.clone();
    other.seed += 1;
    assert_ne!(other.env_feet().unwrap(), Some(feet));
    // a design-conditioned training runs and resumes like any other
    resume_matches(tiny_conditioned);
}

#[test]
fn a_design_range_is_checked() {
    let cases: [(fn(&mut TrainConfig), &str); 4] = [
        (|c| c.env.design_obs = false, "design_obs"),
        (
            |c| c.design_range.as_mut().unwrap().upper = vec![1.2, 0.3],
            "1 values",
        ),
        (
            |c| c.design_range.as_mut().unwrap().lower = vec![f64::NAN],
            "finite",
        ),
        (
            |c| c.design_range.as_mut().unwrap().upper = vec![2.0],
            "pi/2",
        ),
    ];
    for (change, needle) in cases {
        let mut cfg = tiny_conditioned(1);
        change(&mut cfg);
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
    let mut plain = tiny_conditioned(1);
    plain.design = DesignSpec::Plain;
    assert!(
        plain
            .validate()
            .unwrap_err()
            .to_string()
            .contains("wheeled")
    );
}

#[test]
fn a_warm_start_fine_tunes_the_trained_policy_as_a_fresh_run() {
    let dir = tempfile::tempdir().unwrap();
    let pre = tiny_conditioned(3);
    let pre_run = dir.path().join("pre");
    let s = skate_trainer::train(&pre, &pre_run, &mut |_| ControlFlow::Continue(())).unwrap();
    let trained = Policy::load(&s.checkpoint).unwrap();

    // a fine-tune on one design, schedules continued from iteration 3
    let mut ft = tiny(1);
    ft.env.design_obs = true;
    ft.ppo.symmetry_augmentation = true;
    ft.init = Some(skate_trainer::WarmStart {
        policy: s.checkpoint.clone(),
        iteration: 3,
    });
    let mut fresh = ft.clone();
    fresh.init = None;
    // with a negligible fixed learning rate the update leaves the weights where they started
    // (Adam moves each weight by about the rate per step)
    for c in [&mut ft, &mut fresh] {
        c.ppo.schedule = skate_ppo::Schedule::Fixed;
        c.ppo.learning_rate = 1e-9;
        c.ppo.lr_min = 1e-9;
    }
    let ft_run = dir.path().join("ft");
    let fs = skate_trainer::train(&ft, &ft_run, &mut |_| ControlFlow::Continue(())).unwrap();
    let tuned = Policy::load(&fs.checkpoint).unwrap();
    let gap = |a: &[f32], b: &[f32]| {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let (ta, tr) = (tuned.ppo.actor().params(), trained.ppo.actor().params());
    assert!(
        gap(ta, tr) < 1e-6,
        "starts from the trained actor: {}",
        gap(ta, tr)
    );
    assert!(gap(tuned.ppo.critic().params(), trained.ppo.critic().params()) < 1e-6);
    assert!(gap(tuned.ppo.log_std(), trained.ppo.log_std()) < 1e-6);
    // ... but is a run of its own: its iterations, env steps and J window start at zero
    assert_eq!(fs.iterations, 1);
    assert_eq!(tuned.ppo.iteration(), 1);
    assert_eq!(fs.env_steps as usize, ft.steps_per_iteration());
    let fresh_run = dir.path().join("fresh");
    let rs = skate_trainer::train(&fresh, &fresh_run, &mut |_| ControlFlow::Continue(())).unwrap();
    let untrained = Policy::load(&rs.checkpoint).unwrap();
    assert!(
        gap(untrained.ppo.actor().params(), tr) > 1e-2,
        "a fresh run does not"
    );

    // a policy whose observation layout differs is refused with the reason
    let mut wrong = ft.clone();
    wrong.env.design_obs = false;
    let e = skate_trainer::train(&wrong, &dir.path().join("w"), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("init.policy") && e.contains("observations"),
        "{e}"
    );
    // so is a missing or truncated file
    let bytes = std::fs::read(&s.checkpoint).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    for p in [dir.path().join("missing.safetensors"), cut] {
        let mut c = ft.clone();
        c.init.as_mut().unwrap().policy = p;
        let e = skate_trainer::train(
            &c,
            &dir.path().join("x"),
            &mut |_| ControlFlow::Continue(()),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("init.policy"), "{e}");
    }
}
