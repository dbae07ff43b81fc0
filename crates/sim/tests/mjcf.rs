//! The MJCF writer ([`skate_sim::mjcf`]): the model it writes has the simulator's bodies where
//! the simulator has them, its joint axes, mass and actuators, in the canonical joint order.

use rapier3d::prelude::{Pose, Rotation, Vector};
use skate_sim::*;

fn attr<'a>(tag: &'a str, name: &str) -> &'a str {
    let key = format!(" {name}=\"");
    let start = tag
        .find(&key)
        .unwrap_or_else(|| panic!("no {name} in {tag}"))
        + key.len();
    let len = tag[start..].find('"').expect("a closed attribute");
    &tag[start..start + len]
}

/// Every element `<name ...>` of the document, as its text up to the closing `>`.
fn elements<'a>(xml: &'a str, name: &str) -> Vec<&'a str> {
    let open = format!("<{name} ");
    xml.match_indices(&open)
        .map(|(i, _)| {
            let end = xml[i..].find('>').expect("a closed tag");
            &xml[i..i + end]
        })
        .collect()
}

fn numbers(s: &str) -> Vec<f32> {
    s.split_whitespace()
        .map(|x| x.parse().expect("a number"))
        .collect()
}

/// The world pose of every body and the world axis of every hinge, composing the relative
/// poses down the tree as MuJoCo does (quaternions read as w x y z).
fn world_frames(xml: &str) -> (Vec<Pose>, Vec<Vector>) {
    let (mut stack, mut bodies, mut axes) = (vec![Pose::IDENTITY], Vec::new(), Vec::new());
    for line in xml.lines().map(str::trim) {
        if line.starts_with("<body ") {
            let p = numbers(attr(line, "pos"));
            let w = numbers(attr(line, "quat"));
            let rel = Pose::from_parts(
                Vector::new(p[0], p[1], p[2]),
                Rotation::from_xyzw(w[1], w[2], w[3], w[0]),
            );
            let pose = *stack.last().unwrap() * rel;
            bodies.push(pose);
            stack.push(pose);
        } else if line.starts_with("</body>") {
            stack.pop();
        } else if line.starts_with("<joint ") {
            let a = numbers(attr(line, "axis"));
            axes.push(stack.last().unwrap().rotation * Vector::new(a[0], a[1], a[2]));
        }
    }
    (bodies, axes)
}

#[test]
fn the_bodies_and_hinges_are_where_the_simulator_has_them() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    for feet in [
        Feet::Wheels(WheelAngles::x_config(0.7).unwrap()),
        Feet::Plain,
    ] {
        let xml = mjcf::mjcf(&desc, &cfg, feet).unwrap();
        let rw = RobotWorld::new(&desc, &cfg, feet).unwrap();
        let (bodies, axes) = world_frames(&xml);
        // Depth first: trunk, then per leg (FR, FL, RR, RL) hip, thigh, calf (and wheel), the
        // order of `link_poses`.
        let want = rw.link_poses();
        assert_eq!(bodies.len(), want.len());
        for (i, (got, want)) in bodies.iter().zip(&want).enumerate() {
            assert!(
                (got.translation - want.translation).length() < 1e-5,
                "body {i} at {:?}, the simulator's at {:?}",
                got.translation,
                want.translation
            );
            assert!(
                got.rotation.dot(want.rotation).abs() > 1.0 - 1e-6,
                "body {i} turned {:?}, the simulator's {:?}",
                got.rotation,
                want.rotation
            );
        }
        let world = rw.physics();
        let mut joints: Vec<_> = world.impulse_joints.iter().collect();
        joints.sort_by_key(|(h, _)| h.0.into_raw_parts());
        assert_eq!(axes.len(), joints.len());
        for (i, (got, (_, j))) in axes.iter().zip(joints).enumerate() {
            let want = *world.bodies[j.body2()].rotation() * j.data.local_axis2();
            assert!(
                (*got - want).length() < 1e-5,
                "hinge {i} about {got:?}, the simulator's about {want:?}"
            );
        }
    }
}

#[test]
fn the_wheeled_robot_has_its_mass_actuators_and_standing_pose() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let feet = Feet::Wheels(WheelAngles::x_config(0.7).unwrap());
    let xml = mjcf::mjcf(&desc, &cfg, feet).unwrap();
    let rw = RobotWorld::new(&desc, &cfg, feet).unwrap();

    // Trunk, and per leg hip, thigh, calf and wheel; 12 leg hinges and 4 damped wheel axles.
    assert_eq!(elements(&xml, "body").len(), 17);
    assert_eq!(elements(&xml, "freejoint").len(), 1);
    let joints = elements(&xml, "joint");
    assert_eq!(joints.len(), 16);
    let damping: Vec<f32> = joints
        .iter()
        .map(|j| attr(j, "damping").parse().unwrap())
        .collect();
    for leg in 0..4 {
        assert_eq!(&damping[4 * leg..4 * leg + 3], &[0.0; 3]);
        assert_eq!(damping[4 * leg + 3], cfg.wheel.damping);
    }

    let mass: f32 = elements(&xml, "inertial")
        .iter()
        .map(|t| attr(t, "mass").parse::<f32>().unwrap())
        .sum();
    assert!(
        (mass - rw.mass()).abs() < 1e-4,
        "MJCF mass {mass} against the simulator's {}",
        rw.mass()
    );

    // Actuators on the leg hinges only, in the canonical order, with eq. 4's gains and each
    // joint's own torque limit (the calf's differs from the hip's and thigh's).
    let actuators = elements(&xml, "position");
    assert_eq!(actuators.len(), 12);
    let order: Vec<&str> = actuators.iter().map(|a| attr(a, "joint")).collect();
    let want: Vec<String> = (0..4)
        .flat_map(|leg| (0..3).map(move |k| format!("j{}", 4 * leg + k)))
        .collect();
    assert_eq!(order, want);
    for (k, a) in actuators.iter().enumerate() {
        assert_eq!(attr(a, "kp").parse::<f32>().unwrap(), cfg.control.kp[k % 3]);
        assert_eq!(attr(a, "kv").parse::<f32>().unwrap(), cfg.control.kd[k % 3]);
        let range = numbers(attr(a, "forcerange"));
        assert_eq!(range, vec![-rw.torque_limits()[k], rw.torque_limits()[k]]);
    }

    // The keyframe stands the trunk at the simulator's standing height, joints at zero (the
    // MJCF is written in the default pose); no joint limits unless the simulator has them.
    let key = elements(&xml, "key");
    let qpos = numbers(attr(key[0], "qpos"));
    assert_eq!(qpos.len(), 7 + 16);
    assert!((qpos[2] - rw.nominal_height()).abs() < 1e-6);
    assert_eq!(&qpos[3..7], &[1.0, 0.0, 0.0, 0.0]);
    assert!(qpos[7..].iter().all(|&q| q == 0.0));
    assert_eq!(attr(elements(&xml, "option")[0], "timestep"), "0.005");
    assert!(!xml.contains(" range=\""));
}

#[test]
fn joint_limits_are_written_from_the_default_pose_when_the_simulator_enforces_them() {
    let desc = RobotDescription::go1();
    let mut cfg = SimConfig::default();
    cfg.physics.joint_limits = true;
    let feet = Feet::Wheels(WheelAngles::x_config(0.7).unwrap());
    let xml = mjcf::mjcf(&desc, &cfg, feet).unwrap();
    let rw = RobotWorld::new(&desc, &cfg, feet).unwrap();
    let limited: Vec<_> = elements(&xml, "joint")
        .into_iter()
        .filter(|j| attr(j, "limited") == "true")
        .collect();
    assert_eq!(limited.len(), 12, "the leg joints, not the wheels");
    for (k, j) in limited.iter().enumerate() {
        let r = numbers(attr(j, "range"));
        let [lo, hi] = rw.joint_limits()[k];
        let q0 = rw.default_q()[k];
        assert!((r[0] - (lo - q0)).abs() < 1e-6 && (r[1] - (hi - q0)).abs() < 1e-6);
    }
}

#[test]
fn undamped_wheels_are_still_wheels() {
    let desc = RobotDescription::go1();
    let mut cfg = SimConfig::default();
    cfg.wheel.damping = 0.0;
    let xml = mjcf::mjcf(
        &desc,
        &cfg,
        Feet::Wheels(WheelAngles::x_config(0.7).unwrap()),
    )
    .unwrap();
    assert_eq!(elements(&xml, "joint").len(), 16);
    assert_eq!(elements(&xml, "position").len(), 12);
}

#[test]
fn plain_feet_have_no_wheel_bodies() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let xml = mjcf::mjcf(&desc, &cfg, Feet::Plain).unwrap();
    assert_eq!(elements(&xml, "body").len(), 13);
    assert_eq!(elements(&xml, "joint").len(), 12);
    assert_eq!(elements(&xml, "position").len(), 12);
    assert_eq!(
        elements(&xml, "geom").len(),
        1 + 1 + 4 * 3,
        "ground, trunk, and per leg thigh, calf, foot"
    );
}

#[test]
fn a_design_out_of_bounds_is_an_error() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    // wheels out of [-pi/2, pi/2] cannot be made, so the writer never sees them
    let err = WheelAngles::x_config(3.0).unwrap_err();
    assert!(err.to_string().contains("wheel yaw"), "{err}");
    let err = serde_json::from_str::<Feet>(r#"{"wheels": [0.0, 3.0, 0.0, 0.0]}"#).unwrap_err();
    assert!(err.to_string().contains("wheel yaw"), "{err}");
    let at_bound = WheelAngles::x_config(std::f64::consts::FRAC_PI_2 as f32).unwrap();
    assert!(mjcf::mjcf(&desc, &cfg, Feet::Wheels(at_bound)).is_ok());
}
