//! The environment: reward terms against hand-computed values, the cost of transport,
//! determinism, and bad configuration.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use skate_sim::rewards::{
    self, CommandFrame, NUM_TERMS, RewardParams, RewardScales, RewardState, TERM_NAMES,
};
use skate_sim::world::NUM_JOINTS;
use skate_sim::*;

fn state() -> RewardState {
    let mut s = RewardState {
        frame: Some(CommandFrame::Base),
        v_body: [1.0, 0.2, 0.1],
        v_world: [0.5, -0.3, 0.1],
        w_body: [0.1, -0.2, 0.4],
        cmd: [1.2, 0.0, 0.1],
        height: 0.30,
        gravity_body: [0.1, -0.05, -0.99],
        limits: [[-1.0, 1.0]; NUM_JOINTS],
        virtual_legs: [
            [0.02, 0.01, -0.3],
            [0.0, -0.03, -0.3],
            [0.01, 0.0, -0.3],
            [0.0, 0.0, -0.3],
        ],
        collision_forces: vec![0.0, 0.05, 2.0, 30.0],
        touchdown_air_time: [0.3, 0.0, 0.6, 0.0],
        ..Default::default()
    };
    s.action[0] = 0.5;
    s.last_action[0] = 0.1;
    s.qd[1] = 2.0;
    s.last_qd[1] = 1.0;
    s.q[2] = 0.95; // soft limit at 0.9: exceeds by 0.05
    s.q[3] = -0.92; // exceeds by 0.02
    s
}

#[test]
fn every_reward_term_matches_hand_computation() {
    let s = state();
    let p = RewardParams::default();
    let sc = RewardScales::default();
    let dt = 0.02;
    let r = rewards::compute(&s, &sc, &p, 0.33, dt, 1.0);
    let lin_err = ((1.0f32 - 1.2).powi(2) + 0.2f32.powi(2)).sqrt();
    let expect = [
        (-lin_err * lin_err / 0.25).exp(),
        (-(0.4f32 - 0.1).powi(2) / 0.25).exp(),
        (0.30f32 - 0.33).powi(2),
        0.1f32 * 0.1 + 0.05 * 0.05,
        0.01,
        0.01 + 0.04,
        0.4f32 * 0.4,
        (1.0f32 / 0.02).powi(2),
        0.02f32 * 0.02 + 0.01 * 0.01 + 0.03 * 0.03 + 0.01 * 0.01,
        2.0,
        0.05f32 * 0.05 + 0.02 * 0.02,
        (0.3 - 0.5) + (0.6 - 0.5),
        0.0,
        (-lin_err * lin_err / 0.25).exp(),
        (-(0.4f32 - 0.1).powi(2) / 0.25).exp(),
        1.0,
        0.0,
    ];
    for (i, name) in TERM_NAMES.iter().enumerate() {
        assert!(
            (r.raw[i] - expect[i]).abs() < 1e-5,
            "{name}: {} vs hand {}",
            r.raw[i],
            expect[i]
        );
    }
    let scales = sc.as_array();
    let total: f32 = (0..TERM_NAMES.len() - 1)
        .map(|i| scales[i] * dt * expect[i])
        .sum();
    assert!((r.total - total).abs() < 1e-5);
    assert!((r.lin_err - lin_err).abs() < 1e-6);

    // World Frame Command tracks the world velocity and weights yaw by k(e0, e1).
    let mut w = s.clone();
    w.frame = Some(CommandFrame::World);
    let r = rewards::compute(&w, &sc, &p, 0.33, dt, 1.0);
    let lin_err_w = ((0.5f32 - 1.2).powi(2) + 0.3f32.powi(2)).sqrt(); // 0.762 > e1 = 0.6
    assert!((r.lin_err - lin_err_w).abs() < 1e-6);
    assert_eq!(r.k, 0.0);
    assert_eq!(r.raw[1], 0.0);
    // the narrow yaw kernel is weighted by k(e0, e1) as the wide one is
    let yaw_fine = TERM_NAMES
        .iter()
        .position(|n| *n == "ang_vel_z_fine")
        .unwrap();
    assert_eq!(r.raw[yaw_fine], 0.0);
    // a failure pays the termination penalty once, not scaled by dt
    let mut f = s.clone();
    f.failed = true;
    let sc2 = RewardScales {
        termination: -5.0,
        ..RewardScales::default()
    };
    let r = rewards::compute(&f, &sc2, &p, 0.33, dt, 1.0);
    assert_eq!(r.weighted[NUM_TERMS - 1], -5.0);
    // the penalty curriculum scales penalties but neither tracking rewards nor termination
    let r_half = rewards::compute(&f, &sc2, &p, 0.33, dt, 0.5);
    assert_eq!(r_half.weighted[0], r.weighted[0]);
    assert!((r_half.weighted[2] - 0.5 * r.weighted[2]).abs() < 1e-9);
    assert_eq!(r_half.weighted[NUM_TERMS - 1], -5.0);
    let fine = TERM_NAMES
        .iter()
        .position(|n| *n == "lin_vel_xy_fine")
        .unwrap();
    let sc3 = RewardScales {
        lin_vel_xy_fine: 2.0,
        ..RewardScales::default()
    };
    let narrow = RewardParams {
        fine_tracking_sigma: 0.1,
        ..RewardParams::default()
    };
    let r_fine = rewards::compute(&s, &sc3, &narrow, 0.33, dt, 0.5);
    let expect_fine = 2.0 * dt * (-lin_err * lin_err / 0.1).exp();
    assert!((r_fine.weighted[fine] - expect_fine).abs() < 1e-7);
    assert_eq!(
        r_fine.weighted[yaw_fine], 0.0,
        "off unless its scale is set"
    );
    let sc4 = RewardScales {
        ang_vel_z_fine: 0.5,
        ..RewardScales::default()
    };
    let r_yaw = rewards::compute(&s, &sc4, &narrow, 0.33, dt, 0.5);
    let expect_yaw = 0.5 * dt * (-(0.4f32 - 0.1).powi(2) / 0.1).exp();
    assert!((r_yaw.weighted[yaw_fine] - expect_yaw).abs() < 1e-7);
    // the swing reward pays only while the command moves
    let mut still = s.clone();
    still.cmd = [0.05, 0.0, 0.3];
    assert_eq!(
        rewards::compute(&still, &sc, &p, 0.33, dt, 1.0).raw[11],
        0.0
    );
    // the trot schedule: FR and RL swing in the first half-period, FL and RR in the second
    let mut g = s.clone();
    g.gait_phase = Some(0.25);
    g.foot_contact = [false, true, true, false];
    assert_eq!(rewards::compute(&g, &sc, &p, 0.33, dt, 1.0).raw[12], 1.0);
    g.foot_contact = [true; 4];
    assert_eq!(rewards::compute(&g, &sc, &p, 0.33, dt, 1.0).raw[12], 0.5);
    g.gait_phase = Some(0.75);
    g.foot_contact = [false, true, true, false];
    assert_eq!(rewards::compute(&g, &sc, &p, 0.33, dt, 1.0).raw[12], 0.0);
    // standing still: every foot belongs on the ground
    still.gait_phase = Some(0.25);
    still.foot_contact = [true; 4];
    assert_eq!(
        rewards::compute(&still, &sc, &p, 0.33, dt, 1.0).raw[12],
        1.0
    );
}

#[test]
fn yaw_weight_is_the_papers_ramp() {
    assert_eq!(rewards::yaw_weight(0.1, 0.2, 0.6), 1.0);
    assert_eq!(rewards::yaw_weight(0.2, 0.2, 0.6), 1.0);
    assert!((rewards::yaw_weight(0.4, 0.2, 0.6) - 0.5).abs() < 1e-6);
    assert_eq!(rewards::yaw_weight(0.6, 0.2, 0.6), 0.0);
    assert_eq!(rewards::yaw_weight(2.0, 0.2, 0.6), 0.0);
}

#[test]
fn cost_of_transport_is_eq7_and_finite_at_rest() {
    // |tau|^2 = 100, m = 10, g = 10, |xi| = 0.5 -> 100 / 50 = 2
    let c = rewards::cost_of_transport(100.0, 10.0, 10.0, [0.3, 0.4, 0.0], 0.1);
    assert!((c - 2.0).abs() < 1e-6);
    // standing still: the floor of 0.1 m/s
    let c = rewards::cost_of_transport(100.0, 10.0, 10.0, [0.0, 0.0, 0.0], 0.1);
    assert!((c - 10.0).abs() < 1e-5);
    assert!(rewards::cost_of_transport(100.0, 10.0, 10.0, [f32::NAN, 0.0, 0.0], 0.1).is_finite());
    // A standing robot in the environment: finite CoT every step.
    let mut e = standing_env(Default::default());
    for _ in 0..100 {
        let info = e.step(&[0.0; ACT_DIM]);
        assert!(info.cot.is_finite() && info.cot > 0.0, "CoT {}", info.cot);
        assert!(!info.failed);
    }
}

/// One wheeled robot reset at rest without noise, commanded to stand.
fn standing_env(terminations: env::TerminationConfig) -> SkateEnv {
    let cfg = EnvConfig {
        reset: env::ResetConfig {
            lin_vel: 0.0,
            joint_noise: 0.0,
            random_yaw: false,
            random_initial_step: false,
        },
        terminations,
        ..Default::default()
    };
    let mut e = SkateEnv::new(
        &RobotDescription::go1(),
        &cfg,
        Feet::Wheels(WheelAngles::x_config(0.3).unwrap()),
        1,
        0,
    )
    .unwrap();
    e.set_command([0.0; 3]);
    e
}

fn rollout(seed: u64) -> Vec<f32> {
    let cfg = EnvConfig {
        terminations: env::TerminationConfig {
            episode_steps: 40,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut v = VecSkateEnv::new(
        &RobotDescription::go1(),
        &cfg,
        Feet::Wheels(WheelAngles::x_config(0.4).unwrap()),
        6,
        seed,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut trace = Vec::new();
    for _ in 0..60 {
        let a: Vec<f32> = (0..6 * ACT_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let infos = v.step(&a).unwrap();
        trace.extend(infos.iter().map(|i| i.reward));
        trace.extend_from_slice(v.observations());
    }
    trace
}

#[test]
fn same_seed_same_run_bit_for_bit_and_seeds_differ() {
    let a = rollout(7);
    let b = rollout(7);
    assert_eq!(a.len(), b.len());
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
        "same seed diverged"
    );
    let c = rollout(8);
    assert!(
        a.iter().zip(&c).any(|(x, y)| x != y),
        "different seeds gave the same run"
    );
}

#[test]
fn observations_follow_table_one() {
    let cfg = EnvConfig {
        command_frame: CommandFrame::World,
        reset: env::ResetConfig {
            lin_vel: 0.0,
            joint_noise: 0.0,
            random_yaw: false,
            random_initial_step: false,
        },
        ..Default::default()
    };
    let mut e = SkateEnv::new(
        &RobotDescription::go1(),
        &cfg,
        Feet::Wheels(WheelAngles::x_config(0.3).unwrap()),
        3,
        0,
    )
    .unwrap();
    // heading +90 degrees: a world +x command is body -y
    e.reset_to(std::f32::consts::FRAC_PI_2, [0.0; 3], [1.0, 0.0, 0.5]);
    let mut o = [0.0; OBS_DIM];
    e.observe(&mut o);
    assert!(
        o[6].abs() < 1e-5 && (o[7] + 2.0).abs() < 1e-5,
        "command obs {:?}",
        &o[6..9]
    );
    assert!((o[8] - 0.125).abs() < 1e-6);
    assert!(
        (o[11] + 1.0).abs() < 1e-3,
        "projected gravity {:?}",
        &o[9..12]
    );
    assert!(
        o[12..24].iter().all(|x| x.abs() < 1e-4),
        "q - q0 at the default pose"
    );
}

#[test]
fn bad_configuration_is_a_clear_error() {
    let desc = RobotDescription::go1();
    // psi out of bounds
    let e = WheelAngles::new([0.0, 2.0, 0.0, 0.0]).err().unwrap();
    assert!(e.to_string().contains("pi/2"), "{e}");
    let e = WheelAngles::new([0.0, f32::NAN, 0.0, 0.0]).err().unwrap();
    assert!(e.to_string().contains("finite"), "{e}");
    // NaN parameter
    let mut cfg = SimConfig::default();
    cfg.control.kp[1] = f32::NAN;
    let e = RobotWorld::new(&desc, &cfg, Feet::Plain).err().unwrap();
    assert!(e.to_string().contains("control.kp[1]"), "{e}");
    let e = EnvConfig::from_toml_str("[sim.wheel]\nradius = nan\n").unwrap_err();
    assert!(e.to_string().contains("wheel.radius"), "{e}");
    let e = EnvConfig::from_toml_str("[commands]\nspeed = 3\n").unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
    // unknown leg and missing file
    let bad = robot::GO1_TOML.replacen("name = \"FL\"", "name = \"LF\"", 1);
    assert!(matches!(
        RobotDescription::from_toml_str(&bad),
        Err(SimError::UnknownLeg(_))
    ));
    assert!(matches!(
        RobotDescription::from_file("/no/such/robot.toml"),
        Err(SimError::Io { .. })
    ));
    // wrong action buffer
    let mut v = VecSkateEnv::new(&desc, &EnvConfig::default(), Feet::Plain, 2, 0).unwrap();
    assert!(matches!(
        v.step(&[0.0; 5]),
        Err(SimError::ActionShape { .. })
    ));
}

/// The acceleration- and speed-limited tracking floor: a robot that cannot accelerate scores
/// the mean commanded speed (0.95 x E[s | s >= 0.2] for s ~ U(0, 1.5)), and the floor falls
/// with the acceleration towards the instantaneous-step error.
#[test]
fn tracking_floor_is_the_mean_speed_at_zero_acceleration_and_falls_with_it() {
    let c = skate_sim::env::CommandConfig::default();
    let still = c.tracking_floor(0.0, f32::INFINITY, 0.02, 1000, 2000, 1);
    let want = 0.95 * (1.5f64.powi(2) - 0.2f64.powi(2)) / (2.0 * 1.5);
    assert!((still - want).abs() < 0.01, "{still} vs {want}");
    let floors: Vec<f64> = [0.25, 0.5, 1.0, 2.0, 1000.0]
        .iter()
        .map(|&a| c.tracking_floor(a, f32::INFINITY, 0.02, 1000, 500, 1))
        .collect();
    assert!(floors.windows(2).all(|w| w[1] < w[0]), "{floors:?}");
    // infinite acceleration: only the step at each resample is ever off
    assert!(floors[4] < 1e-9, "{floors:?}");
    // a top speed of 0 is a robot that never moves; one above every command changes nothing
    assert_eq!(c.tracking_floor(5.0, 0.0, 0.02, 1000, 2000, 1), still);
    assert_eq!(
        c.tracking_floor(0.5, 1.5, 0.02, 1000, 500, 1),
        c.tracking_floor(0.5, f32::INFINITY, 0.02, 1000, 500, 1)
    );
    // and a lower top speed raises the floor
    assert!(c.tracking_floor(1.0, 0.8, 0.02, 1000, 500, 1) > floors[2] + 0.05);
    // seeded
    assert_eq!(
        c.tracking_floor(0.5, 1.0, 0.02, 1000, 50, 3),
        c.tracking_floor(0.5, 1.0, 0.02, 1000, 50, 3)
    );
}

/// The trainer's tracking curriculum narrows the wide kernels through
/// `set_tracking_sigma_factor`: the same state then earns exp(-e^2 / (f sigma)), and nothing
/// else in the step changes.
#[test]
fn tracking_sigma_factor_narrows_the_tracking_kernels_only() {
    let cfg = EnvConfig::default();
    let make = || {
        SkateEnv::new(
            &RobotDescription::go1(),
            &cfg,
            Feet::Wheels(WheelAngles::x_config(0.4).unwrap()),
            3,
            0,
        )
        .unwrap()
    };
    let (mut wide, mut narrow) = (make(), make());
    narrow.set_tracking_sigma_factor(0.5);
    let sigma = cfg.reward_params.tracking_sigma;
    let dt = cfg.sim.policy_dt();
    let mut checked = 0;
    for _ in 0..30 {
        let a = wide.step(&[0.1; ACT_DIM]);
        let b = narrow.step(&[0.1; ACT_DIM]);
        assert_eq!(
            a.lin_err.to_bits(),
            b.lin_err.to_bits(),
            "the physics diverged"
        );
        assert_eq!(a.cot.to_bits(), b.cot.to_bits());
        let scale = cfg.rewards.lin_vel_xy * dt;
        let want_wide = scale * (-a.lin_err.powi(2) / sigma).exp();
        let want_narrow = scale * (-a.lin_err.powi(2) / (0.5 * sigma)).exp();
        assert!(
            (a.terms[0] - want_wide).abs() < 1e-5,
            "{} vs {want_wide}",
            a.terms[0]
        );
        assert!(
            (b.terms[0] - want_narrow).abs() < 1e-5,
            "{} vs {want_narrow}",
            b.terms[0]
        );
        // the penalties are the same
        for k in 2..NUM_TERMS {
            assert_eq!(
                a.terms[k].to_bits(),
                b.terms[k].to_bits(),
                "{}",
                TERM_NAMES[k]
            );
        }
        if a.lin_err > 0.05 {
            assert!(b.terms[0] < a.terms[0]);
            checked += 1;
        }
    }
    assert!(
        checked > 10,
        "the commands were too close to the motion: {checked} steps"
    );
}

/// A failure names the termination condition that ended it: none while standing, `Height`
/// when the floor is raised over the trunk, `Tilt` for a robot placed upside down.
#[test]
fn failures_name_their_termination_condition() {
    let mut standing = standing_env(Default::default());
    for _ in 0..50 {
        let i = standing.step(&[0.0; ACT_DIM]);
        assert!(!i.failed && i.failure.is_none(), "{:?}", i.failure);
    }
    let mut low = standing_env(env::TerminationConfig {
        min_height: 10.0,
        ..Default::default()
    });
    let i = low.step(&[0.0; ACT_DIM]);
    assert!(i.failed && i.done && !i.timeout);
    assert_eq!(i.failure, Some(Failure::Height));

    let mut flipped = standing_env(Default::default());
    let q = *flipped.world().default_q();
    flipped.world_mut().reset(
        world::Vec3::new(0.0, 0.0, 1.0),
        world::Quat::from_rotation_x(std::f32::consts::PI),
        &q,
        world::Vec3::ZERO,
        world::Vec3::ZERO,
    );
    let i = flipped.step(&[0.0; ACT_DIM]);
    assert!(i.failed);
    assert_eq!(i.failure, Some(Failure::Tilt));
    assert_eq!(Failure::Tilt.name(), "tilt");
}

/// Pushes (the trainer's `[push]`): off unless switched on; when on, a push adds a horizontal
/// velocity change within the bound to the whole robot without pulling its joints apart, and
/// comes at the configured mean rate from the env's own seeded stream.
#[test]
fn pushes_shove_the_whole_robot_and_only_when_on() {
    let term = env::TerminationConfig {
        episode_steps: 10_000,
        ..Default::default()
    };
    let zero = [0.0f32; ACT_DIM];
    // Off by default: 300 steps, no push.
    let mut quiet = standing_env(term.clone());
    for _ in 0..300 {
        assert!(!quiet.step(&zero).pushed);
    }

    // Every step (interval 1): the pushed env's base velocity is the quiet one's plus a
    // horizontal change of at most max_vel per axis, after the same physics step.
    let mut a = standing_env(term.clone());
    let mut b = standing_env(term.clone());
    let push = env::PushConfig {
        interval_steps: 1,
        max_vel: 0.5,
    };
    b.set_push(Some(push)).unwrap();
    let ia = a.step(&zero);
    let ib = b.step(&zero);
    assert!(!ia.pushed && ib.pushed);
    let dv = b.world().base().linvel - a.world().base().linvel;
    assert!(dv.z.abs() < 1e-6, "a push is horizontal: {dv:?}");
    assert!(
        dv.x.abs() <= 0.5 + 1e-6 && dv.y.abs() <= 0.5 + 1e-6,
        "{dv:?}"
    );
    assert!(
        dv.x.abs() + dv.y.abs() > 1e-3,
        "the push moved the robot: {dv:?}"
    );
    assert!(
        b.world().max_joint_separation() < 1e-4,
        "the whole robot moves together: {}",
        b.world().max_joint_separation()
    );

    // A mean interval of 50 steps: about 2 % of steps push, the same ones for the same seed.
    let count = |seed_env: &mut SkateEnv| -> Vec<usize> {
        seed_env
            .set_push(Some(env::PushConfig {
                interval_steps: 50,
                max_vel: 0.3,
            }))
            .unwrap();
        (0..2000)
            .filter(|_| seed_env.step(&zero).pushed)
            .collect::<Vec<_>>()
    };
    let first = count(&mut standing_env(term.clone()));
    let again = count(&mut standing_env(term.clone()));
    assert_eq!(first, again, "pushes come from the seeded stream");
    assert!(
        (20..=65).contains(&first.len()),
        "about 40 pushes in 2000 steps, got {}",
        first.len()
    );

    // Switching off stops them; a bad bound is refused and changes nothing.
    b.set_push(None).unwrap();
    assert!((0..100).all(|_| !b.step(&zero).pushed));
    let err = b
        .set_push(Some(env::PushConfig {
            interval_steps: 10,
            max_vel: f32::NAN,
        }))
        .unwrap_err();
    assert!(err.to_string().contains("push.max_vel"), "{err}");
    assert!((0..100).all(|_| !b.step(&zero).pushed));
}
