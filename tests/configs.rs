//! Every shipped config parses and validates: the studies (`configs/study-*.toml`,
//! `configs/paper/study-*.toml`) as the coordinator would accept them, and the single-design
//! trainings (`configs/train/*.toml`, `configs/train/experiments/*.toml`) as `skate-train` would.

use std::path::PathBuf;

use skate_coordinator::config::{ObjectiveSpec, StudyConfig, rl_train_config};
use skate_system_tests::repo_root;
use skate_trainer::TrainConfig;

fn files(dir: &str, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(repo_root().join(dir))
        .expect("config dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "toml")
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with(prefix))
        })
        .collect();
    v.sort();
    v
}

#[test]
fn study_configs_validate() {
    let mut all = files("configs", "study-");
    all.extend(files("configs/paper", "study-"));
    for needed in [
        "configs/study-quick.toml",
        "configs/study-compose.toml",
        "configs/paper/study-1d-base.toml",
        "configs/paper/study-2d-world.toml",
    ] {
        assert!(
            all.contains(&repo_root().join(needed)),
            "{needed} exists: {all:?}"
        );
    }
    for p in &all {
        let cfg = StudyConfig::from_file(p).unwrap_or_else(|e| panic!("{e}"));
        cfg.validate()
            .unwrap_or_else(|e| panic!("{}: {e:?}", p.display()));
    }
}

#[test]
fn training_configs_validate() {
    let mut all = files("configs/train", "");
    all.extend(files("configs/train/experiments", ""));
    assert!(all.len() >= 4, "{all:?}");
    for p in &all {
        let cfg = TrainConfig::from_file(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        // `skate-train bench --config P` runs this form (the shipped Base Frame config's
        // `[averaging]` once made it fail).
        let bench = cfg
            .for_benchmark(20)
            .unwrap_or_else(|e| panic!("bench form of {}: {e}", p.display()));
        assert_eq!(bench.budget.iterations, 20);
        assert!(!bench.averaging.enabled() && !bench.selection.enabled());
        assert_eq!(bench.checkpoint_every, 0);
    }
}

/// The paper's studies train every design with the shipped single-design recipe, so the
/// figures measured on the human-engineered design (docs/results.md) are what a trial runs: a
/// trial's config is the recipe's, with only the design, the seed, the thread counts and the
/// checkpoint interval changed.
#[test]
fn paper_studies_train_with_the_shipped_recipes() {
    for (study, recipe) in [
        (
            "configs/paper/study-1d-base.toml",
            "configs/train/human-1d-base.toml",
        ),
        (
            "configs/paper/study-2d-world.toml",
            "configs/train/human-1d-world.toml",
        ),
    ] {
        let cfg =
            StudyConfig::from_file(&repo_root().join(study)).unwrap_or_else(|e| panic!("{e}"));
        let v = cfg.validate().unwrap_or_else(|e| panic!("{study}: {e:?}"));
        let ObjectiveSpec::Rl { trainer, .. } = &v.config.objective else {
            panic!("{study} is not an RL study");
        };
        let space = v.config.design.space.expect("an RL study names its space");
        let design: Vec<f64> = v.bounds.iter().map(|(l, _)| *l).collect();
        let trial = rl_train_config(trainer, space, &design, 42, 2, None).expect("trial config");
        let mut expected = TrainConfig::from_file(repo_root().join(recipe)).expect("recipe");
        expected.design = trial.design.clone();
        expected.seed = 42;
        expected.threads = 2;
        expected.ppo.threads = 2;
        expected.checkpoint_every = 100;
        assert_eq!(trial, expected, "{study} against {recipe}");
        assert_eq!(
            trial.design,
            skate_trainer::DesignSpec::Wheels {
                space,
                params: design
            },
            "{study}"
        );
    }
}
