//! The KL target and the learning-rate floor set between updates (the trainer's KL curriculum):
//! a smaller target brings the adaptive learning rate down and the policy moves less per update,
//! the rate never goes under the floor in force, a bad value is refused without touching the
//! learner, and the values in force travel with a checkpoint.

mod common;
use common::{PointEnv, small_cfg};
use skate_ppo::Ppo;

fn iterate(ppo: &mut Ppo, env: &mut PointEnv, n: usize) -> f64 {
    let mut kl = 0.0;
    for _ in 0..n {
        ppo.collect(env, |_, _| {}).unwrap();
        kl += ppo.update().unwrap().kl;
    }
    kl / n as f64
}

#[test]
fn a_smaller_kl_target_takes_smaller_steps() {
    let mut env = PointEnv::new(16, 30, 3);
    let mut a = Ppo::new(small_cfg(), 4, 2, 16, 5).unwrap();
    iterate(&mut a, &mut env, 2);
    let mut b = Ppo::from_bytes(&a.to_bytes().unwrap()).unwrap();
    let mut env_b = env.clone();
    let target = a.config().desired_kl;

    b.set_desired_kl(target * 0.05).unwrap();
    let kl_a = iterate(&mut a, &mut env, 6);
    let kl_b = iterate(&mut b, &mut env_b, 6);
    assert!(
        b.learning_rate() < a.learning_rate() * 0.5,
        "the learning rate did not follow the target down: {} vs {}",
        b.learning_rate(),
        a.learning_rate()
    );
    assert!(
        kl_b < kl_a * 0.5,
        "the policy moved as much per update: KL {kl_b} vs {kl_a}"
    );

    let restored = Ppo::from_bytes(&b.to_bytes().unwrap()).unwrap();
    assert_eq!(restored.config().desired_kl, target * 0.05);

    for bad in [f32::NAN, f32::INFINITY, 0.0, -0.01] {
        let e = a.set_desired_kl(bad).unwrap_err();
        assert!(e.to_string().contains("desired_kl"), "{e}");
        assert_eq!(
            a.config().desired_kl,
            target,
            "a refused value changed the learner"
        );
    }
}

#[test]
fn the_learning_rate_stays_on_the_floor_in_force() {
    let mut env = PointEnv::new(16, 30, 3);
    let mut a = Ppo::new(small_cfg(), 4, 2, 16, 5).unwrap();
    let floor = a.config().learning_rate * 0.5;
    a.set_lr_min(floor).unwrap();
    // a target this small would take the rate far under the floor
    a.set_desired_kl(1e-9).unwrap();
    iterate(&mut a, &mut env, 3);
    assert_eq!(a.learning_rate(), floor);
    let restored = Ppo::from_bytes(&a.to_bytes().unwrap()).unwrap();
    assert_eq!(restored.config().lr_min, floor);

    let lr_max = a.config().lr_max;
    for bad in [f32::NAN, 0.0, -1e-5, lr_max * 2.0] {
        let e = a.set_lr_min(bad).unwrap_err();
        assert!(e.to_string().contains("lr_min"), "{e}");
        assert_eq!(
            a.config().lr_min,
            floor,
            "a refused value changed the learner"
        );
    }
}
