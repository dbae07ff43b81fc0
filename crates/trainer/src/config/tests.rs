//! Unit tests of the training config: defaults, partial tables, curricula, overlays.

use super::*;

const DESIGN: &str = "[design]\nkind = \"wheels\"\nspace = \"1d\"\nparams = [0.3]\n";

#[test]
fn an_overlay_states_only_what_it_changes() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("exp")).unwrap();
    let recipe = dir.path().join("recipe.toml");
    std::fs::write(
        &recipe,
        format!("seed = 1\n{DESIGN}[budget]\niterations = 40\nnum_envs = 8\n[ppo]\ninit_noise_std = 0.6\n"),
    )
    .unwrap();
    let full = TrainConfig::from_file(&recipe).unwrap();
    let overlay = dir.path().join("exp/seed5.toml");
    std::fs::write(
        &overlay,
        "recipe = \"../recipe.toml\"\nseed = 5\n[budget]\niterations = 20\n",
    )
    .unwrap();
    let o = TrainConfig::from_file(&overlay).unwrap();
    assert_eq!(o.seed, 5);
    assert_eq!(o.budget.iterations, 20, "the overlay's key wins");
    assert_eq!(
        o.budget.num_envs, 8,
        "the recipe's other keys of that table stay"
    );
    assert_eq!(o.ppo.init_noise_std, 0.6);
    assert_eq!(o.design, full.design);
    // the same as writing the merged file out by hand
    let mut by_hand = full.clone();
    by_hand.seed = 5;
    by_hand.budget.iterations = 20;
    assert_eq!(
        o.to_toml_string().unwrap(),
        by_hand.to_toml_string().unwrap()
    );
    // recipes do not chain; the recipe must be a path; a missing recipe is an I/O error
    let chained = dir.path().join("exp/chained.toml");
    std::fs::write(&chained, "recipe = \"seed5.toml\"\n").unwrap();
    let e = TrainConfig::from_file(&chained).unwrap_err().to_string();
    assert!(e.contains("do not chain"), "{e}");
    std::fs::write(&chained, "recipe = 3\n").unwrap();
    let e = TrainConfig::from_file(&chained).unwrap_err().to_string();
    assert!(e.contains("must be the path"), "{e}");
    std::fs::write(&chained, "recipe = \"nowhere.toml\"\n").unwrap();
    assert!(TrainConfig::from_file(&chained).is_err());
    // an overlay key the trainer does not know is an error naming it
    std::fs::write(&chained, "recipe = \"../recipe.toml\"\nsede = 5\n").unwrap();
    let e = TrainConfig::from_file(&chained).unwrap_err().to_string();
    assert!(e.contains("sede"), "{e}");
}

#[test]
fn a_partial_ppo_table_overrides_only_its_fields() {
    let cfg =
        TrainConfig::from_toml_str(&format!("{DESIGN}[ppo]\ninit_noise_std = 0.6\n")).unwrap();
    assert_eq!(cfg.ppo.init_noise_std, 0.6);
    let d = default_ppo();
    assert_eq!(cfg.ppo.actor_hidden_dims, d.actor_hidden_dims);
    assert_eq!(cfg.ppo.schedule, d.schedule);
    assert_eq!(cfg.ppo.learning_rate, d.learning_rate);
    // The same through JSON, as the coordinator passes it.
    let json = serde_json::json!({
        "design": {"kind": "plain"},
        "ppo": {"threads": 1}
    });
    let cfg: TrainConfig = serde_json::from_value(json).unwrap();
    assert_eq!(cfg.ppo.threads, 1);
    assert_eq!(cfg.ppo.actor_hidden_dims, d.actor_hidden_dims);
    let e = TrainConfig::from_toml_str(&format!("{DESIGN}[ppo]\nturbo = 1\n")).unwrap_err();
    assert!(e.to_string().contains("turbo"), "{e}");
}

#[test]
fn gait_curriculum_holds_then_fades_and_is_off_by_default() {
    let off = Fade::default();
    assert!((0..3000).step_by(100).all(|i| off.factor(i) == 1.0));
    let g = Fade {
        start: 600,
        iterations: 400,
        end: 0.0,
    };
    assert_eq!(g.factor(0), 1.0);
    assert_eq!(g.factor(599), 1.0);
    assert_eq!(g.factor(600), 1.0);
    assert!((g.factor(800) - 0.5).abs() < 1e-6);
    assert_eq!(g.factor(1000), 0.0);
    assert_eq!(g.factor(5000), 0.0);
    let e =
        TrainConfig::from_toml_str(&format!("{DESIGN}[gait_curriculum]\nend = 1.5\n")).unwrap_err();
    assert!(e.to_string().contains("gait_curriculum.end"), "{e}");
    for bad in ["0.0", "1.5", "nan"] {
        let e =
            TrainConfig::from_toml_str(&format!("{DESIGN}[tracking_curriculum]\nend = {bad}\n"))
                .unwrap_err();
        assert!(
            e.to_string().contains("tracking_curriculum.end"),
            "{bad}: {e}"
        );
    }
    for bad in ["-0.1", "1.5", "nan"] {
        let e = TrainConfig::from_toml_str(&format!("{DESIGN}[entropy_curriculum]\nend = {bad}\n"))
            .unwrap_err();
        assert!(
            e.to_string().contains("entropy_curriculum.end"),
            "{bad}: {e}"
        );
    }
    // a bonus faded to nothing is a valid schedule
    let c =
        TrainConfig::from_toml_str(&format!("{DESIGN}[entropy_curriculum]\nend = 0.0\n")).unwrap();
    assert_eq!(c.entropy_curriculum.factor(0), 0.0);
    // a KL target of zero would stop learning: the fade must end above it
    for bad in ["0.0", "-0.5", "1.5", "nan"] {
        let e = TrainConfig::from_toml_str(&format!("{DESIGN}[kl_curriculum]\nend = {bad}\n"))
            .unwrap_err();
        assert!(e.to_string().contains("kl_curriculum.end"), "{bad}: {e}");
    }
    let c = TrainConfig::from_toml_str(&format!(
        "{DESIGN}[kl_curriculum]\nstart = 10\niterations = 10\nend = 0.2\n"
    ))
    .unwrap();
    assert_eq!(c.kl_curriculum.factor(10), 1.0);
    assert!((c.kl_curriculum.factor(15) - 0.6).abs() < 1e-6);
    assert!((c.kl_curriculum.factor(40) - 0.2).abs() < 1e-6);
}

#[test]
fn pushes_are_off_by_default_start_when_told_and_check_their_numbers() {
    let c = TrainConfig::from_toml_str(DESIGN).unwrap();
    assert_eq!(c.push.at(0), None);
    assert_eq!(c.push.at(5000), None);
    let c = TrainConfig::from_toml_str(&format!(
        "{DESIGN}[push]\nstart = 1000\ninterval_steps = 250\nmax_vel = 0.5\n"
    ))
    .unwrap();
    assert_eq!(c.push.at(999), None);
    let on = c.push.at(1000).expect("on from its start");
    assert_eq!((on.interval_steps, on.max_vel), (250, 0.5));
    assert_eq!(c.push.at(1500), Some(on));
    for bad in ["nan", "-0.5", "inf"] {
        let e = TrainConfig::from_toml_str(&format!(
            "{DESIGN}[push]\ninterval_steps = 250\nmax_vel = {bad}\n"
        ))
        .unwrap_err();
        assert!(e.to_string().contains("push.max_vel"), "{bad}: {e}");
    }
    let e = TrainConfig::from_toml_str(&format!("{DESIGN}[push]\nevery = 3\n")).unwrap_err();
    assert!(e.to_string().contains("every"), "{e}");
}

#[test]
fn averaging_is_off_by_default_and_needs_checkpoints_and_no_selection() {
    let c = TrainConfig::from_toml_str(DESIGN).unwrap();
    assert!(!c.averaging.enabled());
    let c = TrainConfig::from_toml_str(&format!(
        "checkpoint_every = 10\n{DESIGN}[averaging]\niterations = 300\n"
    ))
    .unwrap();
    assert_eq!(c.averaging.iterations, 300);
    for (text, needle) in [
        ("checkpoint_every = 0\n", "checkpoint_every = 0"),
        ("checkpoint_every = 500\n", "checkpoint_every = 500"),
    ] {
        let e =
            TrainConfig::from_toml_str(&format!("{text}{DESIGN}[averaging]\niterations = 300\n"))
                .unwrap_err()
                .to_string();
        assert!(e.contains(needle) && e.contains("averaging"), "{e}");
    }
    let e = TrainConfig::from_toml_str(&format!(
        "{DESIGN}[averaging]\niterations = 300\n[selection]\ncheckpoints = 3\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("cannot both"), "{e}");
    let e = TrainConfig::from_toml_str(&format!("{DESIGN}[averaging]\nwindow = 3\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("window"), "{e}");
    let e = TrainConfig::from_toml_str(&format!("{DESIGN}[averaging]\niterations = -3\n"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("averaging") || e.contains("iterations"), "{e}");
}

#[test]
fn selection_is_off_by_default_and_checks_its_numbers() {
    let c = TrainConfig::from_toml_str(DESIGN).unwrap();
    assert!(!c.selection.enabled());
    for (table, field) in [
        ("checkpoints = 3\nepisodes = 0", "selection.episodes"),
        (
            "checkpoints = 3\nfall_weight = nan",
            "selection.fall_weight",
        ),
        ("yaw_weight = -1.0", "selection.yaw_weight"),
        (
            "checkpoints = 3\n[budget]\niterations = 5",
            "checkpoint_every",
        ),
    ] {
        let text = format!("{DESIGN}[selection]\n{table}\n");
        let text = if field == "checkpoint_every" {
            format!("checkpoint_every = 0\n{text}")
        } else {
            text
        };
        let e = TrainConfig::from_toml_str(&text).unwrap_err();
        assert!(e.to_string().contains(field), "{table}: {e}");
    }
    let c = TrainConfig::from_toml_str(&format!("{DESIGN}[selection]\ncheckpoints = 4\n")).unwrap();
    assert!(c.selection.enabled());
    assert!((c.selection.score(0.2, 0.1, 0.02) - 0.35).abs() < 1e-12);
}

#[test]
fn command_curriculum_promotes_on_good_tracking_only() {
    let c = CommandCurriculum {
        start: 0.3,
        step: 0.1,
        max_error_ratio: 0.5,
    };
    assert_eq!(c.next(0.3, 1.0), 0.3);
    assert!((c.next(0.3, 0.4) - 0.4).abs() < 1e-6);
    assert_eq!(c.next(0.95, 0.1), 1.0);
    let e = TrainConfig::from_toml_str(&format!("{DESIGN}[command_curriculum]\nstart = 0\n"))
        .unwrap_err();
    assert!(e.to_string().contains("command_curriculum.start"), "{e}");
}

#[test]
fn a_recipe_and_the_per_trial_fields_make_the_same_config() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/train/human-1d-base.toml"
    );
    let full = TrainConfig::from_file(path).unwrap();
    let mut table = toml::Value::try_from(&full).unwrap();
    let toml::Value::Table(t) = &mut table else {
        panic!("a config serializes as a table")
    };
    // every field of TrainConfig is either a recipe field or a per-trial one
    let full_keys: std::collections::BTreeSet<String> = t.keys().cloned().collect();
    for k in TrainRecipe::PER_TRIAL_KEYS {
        t.remove(k);
    }
    let recipe: TrainRecipe = table.clone().try_into().unwrap();
    let recipe_keys: std::collections::BTreeSet<String> =
        match toml::Value::try_from(&recipe).unwrap() {
            toml::Value::Table(t) => t.keys().cloned().collect(),
            _ => unreachable!(),
        };
    let mut expected = recipe_keys.clone();
    expected.extend(["design", "seed", "threads"].map(String::from));
    assert_eq!(
        full_keys, expected,
        "TrainConfig and TrainRecipe fields drifted"
    );
    let rebuilt = recipe.into_config(
        full.design.clone(),
        full.seed,
        full.threads,
        full.init.clone(),
    );
    assert_eq!(rebuilt, full);
    // a per-trial key is not part of a recipe
    if let toml::Value::Table(t) = &mut table {
        t.insert("seed".into(), toml::Value::Integer(3));
    }
    let e = table.try_into::<TrainRecipe>().unwrap_err();
    assert!(e.to_string().contains("seed"), "{e}");
}
