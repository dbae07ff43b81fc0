//! The mirror maps against the physics: a robot driven with mirrored actions under the
//! mirrored command moves as the mirror image of the original, and only mirror-symmetric
//! tasks are called symmetric.

use skate_sim::env::ResetConfig;
use skate_sim::rewards::{self, RewardParams, RewardScales, RewardState, TERM_NAMES};
use skate_sim::*;

fn apply(map: &(Vec<usize>, Vec<f32>), x: &[f32]) -> Vec<f32> {
    map.0.iter().zip(&map.1).map(|(&j, &s)| s * x[j]).collect()
}

fn still_start() -> EnvConfig {
    EnvConfig {
        reset: ResetConfig {
            joint_noise: 0.0,
            lin_vel: 0.0,
            random_yaw: false,
            random_initial_step: false,
        },
        ..EnvConfig::default()
    }
}

fn l1(a: &[f32], b: &[f32], range: std::ops::Range<usize>) -> f64 {
    range.map(|i| (a[i] - b[i]).abs() as f64).sum()
}

/// Drives two robots for 1.2 s, one with a stroke pattern under a command, the other with the
/// mirrored pattern under the mirrored command, and compares their observations. The solver
/// is not exactly symmetric (rapier solves the four contacts in turn, and with the default
/// 2 x 3 iterations that order shows), so the test bounds the
/// mismatch against how far apart the two robots are without the mirror. A wrong sign or
/// swap in the maps makes the two of the same order.
#[test]
fn mirrored_actions_drive_the_mirror_image() {
    let desc = RobotDescription::go1();
    let cfg = still_start();
    let obs_map = mirror::observation_map(&cfg);
    let act_map = mirror::action_map();
    for feet in [
        Feet::Wheels(WheelAngles::x_config(0.35).unwrap()),
        Feet::Plain,
    ] {
        let mut a = SkateEnv::new(&desc, &cfg, feet, 1, 0).unwrap();
        let mut b = SkateEnv::new(&desc, &cfg, feet, 1, 1).unwrap();
        a.set_command([0.6, 0.4, 0.5]);
        b.set_command([0.6, -0.4, -0.5]);
        let (mut oa, mut ob) = (vec![0.0; cfg.obs_dim()], vec![0.0; cfg.obs_dim()]);
        let (mut mirrored, mut plain) = ([0.0f64; 3], [0.0f64; 3]);
        let (mut reward_gap, mut reward_sum) = (0.0f64, 0.0f64);
        let mut lateral = 0.0f32;
        for t in 0..60 {
            // A stroke pattern that is not symmetric itself, so the robot drifts and turns.
            let act: Vec<f32> = (0..ACT_DIM)
                .map(|j| {
                    0.4 * ((0.37 * t as f32) + 1.3 * j as f32).sin() + 0.15 * (j % 3) as f32 - 0.1
                })
                .collect();
            let ia = a.step(&act);
            let ib = b.step(&apply(&act_map, &act));
            assert!(
                !ia.done && !ib.done,
                "{feet:?} step {t}: a fall ends the comparison"
            );
            reward_gap += (ia.reward - ib.reward).abs() as f64;
            reward_sum += ia.reward.abs() as f64;
            a.observe(&mut oa);
            b.observe(&mut ob);
            let ma = apply(&obs_map, &oa);
            // The previous action is mirrored exactly.
            assert_eq!(&ma[36..48], &ob[36..48]);
            for (k, r) in [0..12, 12..24, 24..36].into_iter().enumerate() {
                mirrored[k] += l1(&ma, &ob, r.clone());
                plain[k] += l1(&oa, &ob, r);
            }
            lateral = lateral.max(oa[1].abs()).max(oa[5].abs());
        }
        eprintln!(
            "{feet:?}: |M a - b| {mirrored:.2?} against |a - b| {plain:.2?} (base, q, qd); reward gap {:.3}; max |v_y|, |w_z| {lateral:.2}",
            reward_gap / reward_sum
        );
        // The original really moves sideways and turns, so a sign error would show.
        assert!(lateral > 0.1, "{lateral}");
        // Joint velocities are the noisiest (contact impulses): 12 % at most here.
        for (k, bound) in [0.1, 0.1, 0.2].into_iter().enumerate() {
            assert!(
                mirrored[k] < bound * plain[k],
                "{feet:?} {mirrored:?} {plain:?}"
            );
        }
        assert!(reward_gap < 0.25 * reward_sum, "{reward_gap} {reward_sum}");
    }
}

#[test]
fn only_symmetric_tasks_are_called_symmetric() {
    let desc = RobotDescription::go1();
    let cfg = EnvConfig::default();
    let ok = |f: Feet, c: &EnvConfig| mirror::check_symmetric(&desc, &f, c);
    assert!(ok(Feet::Plain, &cfg).is_ok());
    assert!(ok(Feet::Wheels(WheelAngles::x_config(0.35).unwrap()), &cfg).is_ok());
    // psi and psi + pi are the same wheel.
    let pi = std::f32::consts::PI;
    assert!(
        ok(
            Feet::Wheels(WheelAngles::new([-pi / 2.0, pi / 2.0, 0.2, -0.2]).unwrap()),
            &cfg
        )
        .is_ok()
    );
    let e = ok(
        Feet::Wheels(WheelAngles::new([0.1, 0.3, 0.2, -0.2]).unwrap()),
        &cfg,
    )
    .unwrap_err();
    assert!(e.contains("wheel angles"), "{e}");
    let mut one_sided = cfg.clone();
    one_sided.commands.direction_range = [0.0, pi];
    let e = ok(Feet::Plain, &one_sided).unwrap_err();
    assert!(e.contains("directions"), "{e}");
    let mut lopsided = desc.clone();
    lopsided.legs[1].hip_origin[1] += 0.01;
    let e = mirror::check_symmetric(&lopsided, &Feet::Plain, &cfg).unwrap_err();
    assert!(e.contains("hip origins"), "{e}");
}

#[test]
fn the_mirrored_trot_is_the_trot_half_a_period_later() {
    let scales = RewardScales {
        gait: 1.0,
        ..RewardScales::default()
    };
    let gait = TERM_NAMES.iter().position(|n| *n == "gait").unwrap();
    let score = |contact: [bool; 4], phase: f32| {
        let s = RewardState {
            cmd: [0.5, 0.0, 0.0],
            foot_contact: contact,
            gait_phase: Some(phase),
            ..Default::default()
        };
        rewards::compute(&s, &scales, &RewardParams::default(), 0.3, 0.02, 1.0).weighted[gait]
    };
    // FR, FL, RR, RL; the mirror swaps FR <-> FL and RR <-> RL.
    let mirror = |c: [bool; 4]| [c[1], c[0], c[3], c[2]];
    for contact in [
        [true, false, false, true],
        [false, true, true, false],
        [true, true, false, true],
    ] {
        for phase in [0.1f32, 0.3, 0.6, 0.9] {
            let shifted = (phase + 0.5).fract();
            assert_eq!(score(contact, phase), score(mirror(contact), shifted));
        }
    }
    // The clock observation maps to the half-period shift: [sin, cos] -> -[sin, cos].
    let cfg = EnvConfig {
        gait_clock_period: Some(0.4),
        ..EnvConfig::default()
    };
    let (index, sign) = mirror::observation_map(&cfg);
    assert_eq!(&index[OBS_DIM..], &[OBS_DIM, OBS_DIM + 1]);
    assert_eq!(&sign[OBS_DIM..], &[-1.0, -1.0]);
}

/// With the design in the observation, the mirror swaps the left and right wheels and negates
/// their angles: the mirror image of a robot with wheels [FR, FL, RR, RL] is the robot with
/// wheels [-FL, -FR, -RL, -RR], and its observation is the mirrored one.
#[test]
fn the_design_block_mirrors_to_the_mirrored_design() {
    let desc = RobotDescription::go1();
    let cfg = EnvConfig {
        gait_clock_period: Some(0.4),
        design_obs: true,
        ..still_start()
    };
    assert_eq!(cfg.obs_dim(), OBS_DIM + 6);
    let map = mirror::observation_map(&cfg);
    let k = cfg.design_obs_offset();
    assert_eq!(k, OBS_DIM + 2);
    let a = [0.1f32, 0.5, -0.3, 0.9];
    let m = [-0.5f32, -0.1, -0.9, 0.3];
    let mut oa = vec![0.0; cfg.obs_dim()];
    let mut om = vec![0.0; cfg.obs_dim()];
    SkateEnv::new(
        &desc,
        &cfg,
        Feet::Wheels(WheelAngles::new(a).unwrap()),
        1,
        0,
    )
    .unwrap()
    .observe(&mut oa);
    SkateEnv::new(
        &desc,
        &cfg,
        Feet::Wheels(WheelAngles::new(m).unwrap()),
        1,
        0,
    )
    .unwrap()
    .observe(&mut om);
    assert_eq!(&oa[k..], &a);
    assert_eq!(&apply(&map, &oa)[k..], &om[k..]);
    // the X configuration is its own mirror image
    let x = WheelAngles::x_config(0.7).unwrap().angles();
    let mut ox = vec![0.0; cfg.obs_dim()];
    SkateEnv::new(
        &desc,
        &cfg,
        Feet::Wheels(WheelAngles::new(x).unwrap()),
        1,
        0,
    )
    .unwrap()
    .observe(&mut ox);
    assert_eq!(&apply(&map, &ox)[k..], &x);
    // plain feet show zeros
    let mut op = vec![1.0; cfg.obs_dim()];
    SkateEnv::new(&desc, &cfg, Feet::Plain, 1, 0)
        .unwrap()
        .observe(&mut op);
    assert_eq!(&op[k..], &[0.0; 4]);
}
