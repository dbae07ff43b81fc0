//! Mirror-symmetry augmentation: a policy trained only on commands to one side learns the
//! mirrored side from the mirrored samples, and a bad mirror is refused.

mod common;
use common::{PointEnv, eval_tracking_error_y};
use skate_ppo::{Ppo, PpoConfig, PpoError, SignedPermutation};

fn train(symmetry: bool) -> Ppo {
    let cfg = PpoConfig {
        actor_hidden_dims: vec![64, 64],
        critic_hidden_dims: vec![64, 64],
        symmetry_augmentation: symmetry,
        ..PpoConfig::default()
    };
    let n = 64;
    // Only commands to +y during training.
    let mut env = PointEnv::with_cmd_y(n, 100, 7, (0.3, 1.0));
    env.with_mirror = symmetry;
    let mut ppo = Ppo::new(cfg, 4, 2, n, 42).unwrap();
    for _ in 0..100 {
        ppo.collect(&mut env, |_, _| {}).unwrap();
        let u = ppo.update().unwrap();
        assert!(u.kl.is_finite() && u.value_loss.is_finite());
        let rows = if symmetry { 2 } else { 1 } * n * 24 / 4;
        assert_eq!(u.minibatch_size, rows);
    }
    ppo
}

#[test]
fn mirrored_samples_teach_the_unseen_side() {
    let plain = train(false);
    let sym = train(true);
    let seen = (0.3, 1.0);
    let unseen = (-1.0, -0.3);
    let (p_seen, p_unseen) = (
        eval_tracking_error_y(&plain, 60, 99, seen),
        eval_tracking_error_y(&plain, 60, 99, unseen),
    );
    let (s_seen, s_unseen) = (
        eval_tracking_error_y(&sym, 60, 99, seen),
        eval_tracking_error_y(&sym, 60, 99, unseen),
    );
    eprintln!(
        "plain: seen {p_seen:.3} unseen {p_unseen:.3}; symmetric: seen {s_seen:.3} unseen {s_unseen:.3}"
    );
    // Both learn the side they train on.
    assert!(p_seen < 0.3 && s_seen < 0.3, "{p_seen} {s_seen}");
    // Only the augmented one tracks the mirrored commands, about as well as the seen ones.
    assert!(s_unseen < 0.5 * p_unseen, "{s_unseen} vs {p_unseen}");
    assert!(s_unseen < 2.0 * s_seen + 0.05, "{s_unseen} vs {s_seen}");
    // The augmented policy is (nearly) mirror-symmetric: pi(M s) = M pi(s).
    let obs = [0.2f32, 0.4, 0.5, 0.7, -0.1, -0.3, 0.8, 0.2];
    let mirrored = [0.2f32, -0.4, 0.5, -0.7, -0.1, 0.3, 0.8, -0.2];
    let a = sym.act_deterministic(&obs).unwrap();
    let b = sym.act_deterministic(&mirrored).unwrap();
    for r in 0..2 {
        assert!((a[2 * r] - b[2 * r]).abs() < 0.25, "{a:?} {b:?}");
        assert!((a[2 * r + 1] + b[2 * r + 1]).abs() < 0.25, "{a:?} {b:?}");
    }
}

#[test]
fn augmentation_without_a_mirror_is_an_error() {
    let cfg = PpoConfig {
        actor_hidden_dims: vec![8],
        critic_hidden_dims: vec![8],
        symmetry_augmentation: true,
        ..PpoConfig::default()
    };
    let mut env = PointEnv::new(4, 10, 1);
    let mut ppo = Ppo::new(cfg, 4, 2, 4, 1).unwrap();
    let err = ppo.collect(&mut env, |_, _| {}).unwrap_err();
    assert!(matches!(err, PpoError::Setup(_)), "{err}");
    assert!(err.to_string().contains("mirror"), "{err}");
}

#[test]
fn a_mirror_must_be_a_signed_involution() {
    // Not a permutation.
    assert!(SignedPermutation::new(vec![0, 0], vec![1.0, 1.0]).is_err());
    // A 3-cycle is a permutation but not its own inverse.
    assert!(SignedPermutation::new(vec![1, 2, 0], vec![1.0; 3]).is_err());
    // A swap whose two signs differ is not its own inverse either.
    assert!(SignedPermutation::new(vec![1, 0], vec![1.0, -1.0]).is_err());
    // Signs are +-1 only.
    assert!(SignedPermutation::new(vec![0], vec![0.5]).is_err());
    assert!(SignedPermutation::new(vec![0], vec![f32::NAN]).is_err());
    assert!(SignedPermutation::new(vec![0, 1], vec![1.0]).is_err());
    let m = SignedPermutation::new(vec![1, 0, 2], vec![-1.0, -1.0, 1.0]).unwrap();
    let mut out = [0.0; 6];
    m.apply(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &mut out);
    assert_eq!(out, [-2.0, -1.0, 3.0, -5.0, -4.0, 6.0]);
}
