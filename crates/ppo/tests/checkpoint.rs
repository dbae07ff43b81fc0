//! Checkpoints: round trip, corruption, wrong shapes, bit-exact resume, determinism.

mod common;
use common::{PointEnv, small_cfg};
use safetensors::SafeTensors;
use skate_ppo::{CheckpointError, CollectStats, Ppo, PpoConfig, UpdateStats};
use std::collections::HashMap;

/// Stats with the wall-clock fields zeroed, so runs can be compared exactly.
fn run(ppo: &mut Ppo, env: &mut PointEnv, iters: usize) -> Vec<(CollectStats, UpdateStats)> {
    (0..iters)
        .map(|_| {
            let mut c = ppo.collect(env, |_, _| {}).unwrap();
            let mut u = ppo.update().unwrap();
            c.seconds = 0.0;
            u.seconds = 0.0;
            (c, u)
        })
        .collect()
}

fn trained(iters: usize) -> (Ppo, PointEnv) {
    let mut env = PointEnv::new(16, 30, 3);
    let mut ppo = Ppo::new(small_cfg(), 4, 2, 16, 5).unwrap();
    run(&mut ppo, &mut env, iters);
    (ppo, env)
}

/// Stats compared through their Debug text: NaN fields (no finished episode) compare equal
/// this way, everything else must match to the last bit of its printed shortest form.
fn same(a: &[(CollectStats, UpdateStats)], b: &[(CollectStats, UpdateStats)]) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

/// Checkpoint contents equal (tensors bit for bit, metadata map); the raw bytes may differ
/// because safetensors writes its metadata HashMap in iteration order.
fn same_state(a: &Ppo, b: &Ppo) -> bool {
    let (ba, bb) = (a.to_bytes().unwrap(), b.to_bytes().unwrap());
    let (sa, sb) = (
        SafeTensors::deserialize(&ba).unwrap(),
        SafeTensors::deserialize(&bb).unwrap(),
    );
    let ma = SafeTensors::read_metadata(&ba)
        .unwrap()
        .1
        .metadata()
        .clone();
    let mb = SafeTensors::read_metadata(&bb)
        .unwrap()
        .1
        .metadata()
        .clone();
    let mut na = sa.names();
    na.sort();
    let mut nb = sb.names();
    nb.sort();
    ma == mb
        && na == nb
        && na.iter().all(|n| {
            let (x, y) = (sa.tensor(n).unwrap(), sb.tensor(n).unwrap());
            x.dtype() == y.dtype() && x.shape() == y.shape() && x.data() == y.data()
        })
}

#[test]
fn save_load_gives_identical_actions_and_state() {
    let (ppo, env) = trained(3);
    let dir = std::env::temp_dir().join(format!("skate-ppo-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ckpt.safetensors");
    ppo.save(&path).unwrap();
    let back = Ppo::load(&path).unwrap();
    let obs = env.observations_vec();
    assert_eq!(
        ppo.act_deterministic(&obs).unwrap(),
        back.act_deterministic(&obs).unwrap()
    );
    assert_eq!(ppo.values(&obs).unwrap(), back.values(&obs).unwrap());
    assert_eq!(ppo.config(), back.config());
    assert_eq!(ppo.iteration(), back.iteration());
    assert_eq!(ppo.learning_rate(), back.learning_rate());
    assert_eq!(ppo.log_std(), back.log_std());
    assert_eq!(ppo.obs_normalizer(), back.obs_normalizer());
    assert!(same_state(&ppo, &back));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn resume_continues_the_same_run() {
    let (mut a, mut env_a) = trained(3);
    let bytes = a.to_bytes().unwrap();
    let mut env_b = env_a.clone();
    let stats_a = run(&mut a, &mut env_a, 4);
    let mut b = Ppo::from_bytes(&bytes).unwrap();
    let stats_b = run(&mut b, &mut env_b, 4);
    assert!(
        same(&stats_a, &stats_b),
        "resumed run diverged:\n{stats_a:?}\n{stats_b:?}"
    );
    assert!(same_state(&a, &b), "final states differ");
}

#[test]
fn same_seed_same_run_also_with_threads() {
    for threads in [1, 2] {
        let cfg = PpoConfig {
            threads,
            parallel_min_rows: 32,
            ..small_cfg()
        };
        let go = || {
            let mut env = PointEnv::new(16, 30, 3);
            let mut ppo = Ppo::new(cfg.clone(), 4, 2, 16, 9).unwrap();
            let s = run(&mut ppo, &mut env, 3);
            (s, ppo)
        };
        let (s1, p1) = go();
        let (s2, p2) = go();
        assert!(same(&s1, &s2), "threads {threads}");
        assert!(same_state(&p1, &p2), "threads {threads}");
    }
    // A different seed gives a different run.
    let mut env = PointEnv::new(16, 30, 3);
    let mut p1 = Ppo::new(small_cfg(), 4, 2, 16, 1).unwrap();
    let mut p2 = Ppo::new(small_cfg(), 4, 2, 16, 2).unwrap();
    let mut env2 = env.clone();
    assert!(!same(
        &run(&mut p1, &mut env, 1),
        &run(&mut p2, &mut env2, 1)
    ));
}

#[test]
fn truncated_or_corrupt_files_are_errors_not_panics() {
    let (ppo, _) = trained(1);
    let bytes = ppo.to_bytes().unwrap();
    // Every truncation length on a coarse grid, plus the header region byte by byte.
    let mut cuts: Vec<usize> = (0..200.min(bytes.len())).collect();
    cuts.extend((200..bytes.len()).step_by(97));
    for cut in cuts {
        assert!(
            Ppo::from_bytes(&bytes[..cut]).is_err(),
            "truncated at {cut} loaded"
        );
    }
    // Flipping a byte anywhere is caught (header -> parse/metadata error, data -> checksum).
    let mut n_checksum = 0;
    for pos in (0..bytes.len()).step_by(61) {
        let mut b = bytes.clone();
        b[pos] ^= 0x5a;
        match Ppo::from_bytes(&b) {
            Err(CheckpointError::Checksum { .. }) => n_checksum += 1,
            Err(_) => {}
            Ok(p) => {
                // A flip inside free-form metadata (e.g. the seed digits) may still parse;
                // it must then at least be a valid learner.
                assert_eq!(p.obs_dim(), 4, "flip at {pos} loaded a different shape");
            }
        }
    }
    assert!(
        n_checksum > 10,
        "data corruption should be caught by the checksum"
    );
    assert!(matches!(
        Ppo::from_bytes(b"not a checkpoint at all"),
        Err(CheckpointError::Format(_))
    ));
    assert!(matches!(
        Ppo::load("/nonexistent/dir/x.safetensors"),
        Err(CheckpointError::Io { .. })
    ));
}

/// Re-serialise `bytes` with one metadata entry replaced (tensors and checksum kept).
fn with_metadata(bytes: &[u8], key: &str, value: &str) -> Vec<u8> {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let (_, header) = SafeTensors::read_metadata(bytes).unwrap();
    let mut meta: HashMap<String, String> = header.metadata().clone().unwrap();
    meta.insert(key.to_string(), value.to_string());
    safetensors::serialize(st.tensors(), Some(meta)).unwrap()
}

#[test]
fn wrong_shapes_and_bad_metadata_are_typed_errors() {
    let (ppo, _) = trained(1);
    let bytes = ppo.to_bytes().unwrap();
    // Config says [32, 32] hidden while the tensors are [32, 16].
    let mut cfg = small_cfg();
    cfg.actor_hidden_dims = vec![32, 32];
    let b = with_metadata(&bytes, "config", &serde_json::to_string(&cfg).unwrap());
    assert!(
        matches!(Ppo::from_bytes(&b), Err(CheckpointError::Shape { .. })),
        "{:?}",
        Ppo::from_bytes(&b).err()
    );
    // Fewer layers in the config than in the file.
    cfg.actor_hidden_dims = vec![32];
    let b = with_metadata(&bytes, "config", &serde_json::to_string(&cfg).unwrap());
    assert!(Ppo::from_bytes(&b).is_err());
    // obs_dim disagreeing with the tensors.
    let b = with_metadata(&bytes, "obs_dim", "5");
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::Shape { .. })
    ));
    // Garbage numbers, invalid config values, wrong format tag.
    let b = with_metadata(&bytes, "iteration", "-3");
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::BadMetadata {
            key: "iteration",
            ..
        })
    ));
    let b = with_metadata(&bytes, "learning_rate", "NaN");
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::BadMetadata { .. })
    ));
    let b = with_metadata(&bytes, "config", r#"{"gamma": "x"}"#);
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::Config(_))
    ));
    let b = with_metadata(&bytes, "config", r#"{"clip_param": 5.0}"#);
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::Config(_))
    ));
    let b = with_metadata(&bytes, "format", "something-else");
    assert!(matches!(
        Ppo::from_bytes(&b),
        Err(CheckpointError::WrongFormat { .. })
    ));
    // Tensor data swapped for one of another shape (checksum recomputed by hand is not
    // possible from outside, so this surfaces as a checksum error: still typed, no panic).
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut tensors = st.tensors();
    tensors.retain(|(n, _)| n != "log_std");
    let b = safetensors::serialize(tensors, header.metadata().clone()).unwrap();
    assert!(Ppo::from_bytes(&b).is_err());
}

#[test]
fn cannot_checkpoint_mid_iteration() {
    let mut env = PointEnv::new(16, 30, 3);
    let mut ppo = Ppo::new(small_cfg(), 4, 2, 16, 5).unwrap();
    ppo.collect(&mut env, |_, _| {}).unwrap();
    assert!(matches!(
        ppo.to_bytes(),
        Err(CheckpointError::RolloutPending)
    ));
    ppo.update().unwrap();
    assert!(ppo.to_bytes().is_ok());
    assert!(matches!(ppo.update(), Err(skate_ppo::PpoError::NoRollout)));
}

#[test]
fn replaced_actor_weights_are_checked_and_survive_a_round_trip() {
    let (mut ppo, _) = trained(2);
    let before = Ppo::from_bytes(&ppo.to_bytes().unwrap()).unwrap();
    let n = ppo.actor().params().len();
    // wrong length, NaN, infinity: refused, nothing changes
    assert!(matches!(
        ppo.set_actor_params(&vec![0.0; n + 1]),
        Err(skate_ppo::PpoError::Setup(_))
    ));
    let mut bad = ppo.actor().params().to_vec();
    bad[n / 2] = f32::NAN;
    let e = ppo.set_actor_params(&bad).unwrap_err();
    assert!(e.to_string().contains(&format!("{}", n / 2)), "{e}");
    bad[n / 2] = f32::INFINITY;
    assert!(ppo.set_actor_params(&bad).is_err());
    assert!(same_state(&ppo, &before));
    // a valid vector replaces the actor only, and is what a reload acts with
    let obs = [0.3f32, -0.2, 0.1, 0.5];
    let a0 = ppo.act_deterministic(&obs).unwrap();
    let critic = ppo.critic().params().to_vec();
    let halved: Vec<f32> = ppo.actor().params().iter().map(|x| 0.5 * x).collect();
    ppo.set_actor_params(&halved).unwrap();
    assert_eq!(ppo.actor().params(), &halved[..]);
    assert_eq!(ppo.critic().params(), &critic[..]);
    let a1 = ppo.act_deterministic(&obs).unwrap();
    assert_ne!(a0, a1);
    let back = Ppo::from_bytes(&ppo.to_bytes().unwrap()).unwrap();
    assert_eq!(back.act_deterministic(&obs).unwrap(), a1);
}

/// A learner widened by inputs it has never seen acts and values exactly as the trained one,
/// whatever those inputs hold, and refuses shapes it cannot widen to.
#[test]
fn a_widened_warm_start_computes_what_the_trained_learner_did() {
    let (ppo, _) = trained(3);
    let mut wide = Ppo::new(small_cfg(), 6, 2, 16, 9).unwrap();
    wide.warm_start_widened(&ppo, 2, 2).unwrap();
    let obs = [0.3f32, -1.2, 0.7, 0.05, 2.0, -0.4, 1.1, 0.2];
    let narrow: Vec<f32> = obs.chunks(4).flat_map(|r| r.to_vec()).collect();
    let widened: Vec<f32> = obs
        .chunks(4)
        .flat_map(|r| [r[0], r[1], 0.9, -0.6, r[2], r[3]])
        .collect();
    assert_eq!(
        wide.act_deterministic(&widened).unwrap(),
        ppo.act_deterministic(&narrow).unwrap()
    );
    assert_eq!(wide.values(&widened).unwrap(), ppo.values(&narrow).unwrap());
    assert_eq!(wide.log_std(), ppo.log_std());
    assert_eq!(wide.iteration(), 0, "a fresh run of its own");
    let mut bad = Ppo::new(small_cfg(), 7, 2, 16, 9).unwrap();
    assert!(bad.warm_start_widened(&ppo, 2, 2).is_err());
    let mut same = Ppo::new(small_cfg(), 4, 2, 16, 9).unwrap();
    same.warm_start_from(&ppo).unwrap();
    assert_eq!(
        same.act_deterministic(&narrow).unwrap(),
        ppo.act_deterministic(&narrow).unwrap()
    );
    assert!(same.warm_start_from(&wide).is_err(), "sizes must match");
}
