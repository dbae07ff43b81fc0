//! Every shipped config parses and validates: the studies (`configs/study-*.toml`,
//! `configs/paper/study-*.toml`) as the coordinator would accept them, and the single-design
//! trainings (`configs/train/*.toml`, `configs/paper/walking-base.toml`) as `skate-train` would.

use std::path::PathBuf;

use skate_coordinator::config::StudyConfig;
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
        let text = std::fs::read_to_string(p).expect("readable");
        let cfg = StudyConfig::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        cfg.validate()
            .unwrap_or_else(|e| panic!("{}: {e:?}", p.display()));
    }
}

#[test]
fn training_configs_validate() {
    let mut all = files("configs/train", "");
    all.extend(files("configs/train/experiments", ""));
    all.push(repo_root().join("configs/paper/walking-base.toml"));
    assert!(all.len() >= 4, "{all:?}");
    for p in &all {
        let cfg = TrainConfig::from_file(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        // `skate-train bench --config P` runs this form (session 17: the shipped Base Frame
        // config's `[averaging]` made it fail).
        let bench = cfg
            .for_benchmark(20)
            .unwrap_or_else(|e| panic!("bench form of {}: {e}", p.display()));
        assert_eq!(bench.budget.iterations, 20);
        assert!(!bench.averaging.enabled() && !bench.selection.enabled());
        assert_eq!(bench.checkpoint_every, 0);
    }
}
