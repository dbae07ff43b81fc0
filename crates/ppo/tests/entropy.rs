//! The entropy bonus set between updates (the trainer's entropy curriculum): it is what pushes
//! the action noise up, a bad value is refused without touching the learner, and the value in
//! force travels with a checkpoint.

mod common;
use common::{PointEnv, small_cfg};
use skate_ppo::Ppo;

fn iterate(ppo: &mut Ppo, env: &mut PointEnv, n: usize) {
    for _ in 0..n {
        ppo.collect(env, |_, _| {}).unwrap();
        ppo.update().unwrap();
    }
}

fn mean_std(ppo: &Ppo) -> f32 {
    let s = ppo.action_std();
    s.iter().sum::<f32>() / s.len() as f32
}

#[test]
fn entropy_bonus_set_between_updates_moves_the_action_noise() {
    let mut env = PointEnv::new(16, 30, 3);
    let mut a = Ppo::new(small_cfg(), 4, 2, 16, 5).unwrap();
    iterate(&mut a, &mut env, 2);
    let mut b = Ppo::from_bytes(&a.to_bytes().unwrap()).unwrap();
    let mut env_b = env.clone();

    a.set_entropy_coef(0.0).unwrap();
    b.set_entropy_coef(1.0).unwrap();
    iterate(&mut a, &mut env, 5);
    iterate(&mut b, &mut env_b, 5);
    let (sa, sb) = (mean_std(&a), mean_std(&b));
    assert!(
        sb > sa * 1.05,
        "a strong bonus did not raise the noise: {sa} vs {sb}"
    );

    // the value in force is part of the checkpoint
    let restored = Ppo::from_bytes(&b.to_bytes().unwrap()).unwrap();
    assert_eq!(restored.config().entropy_coef, 1.0);

    for bad in [f32::NAN, f32::INFINITY, -0.01] {
        let e = a.set_entropy_coef(bad).unwrap_err();
        assert!(e.to_string().contains("entropy_coef"), "{e}");
        assert_eq!(
            a.config().entropy_coef,
            0.0,
            "a refused value changed the learner"
        );
    }
}
