//! The MJCF writer ([`skate_sim::mjcf`]): the model it writes has the simulator's bodies,
//! joints, mass and actuators, in the canonical joint order.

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

#[test]
fn the_wheeled_robot_has_its_bodies_joints_mass_and_actuators() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let feet = Feet::Wheels(WheelAngles::x_config(0.7));
    let xml = mjcf::mjcf(&desc, &cfg, feet).unwrap();
    let rw = RobotWorld::new(&desc, &cfg, feet).unwrap();

    // Trunk, and per leg hip, thigh, calf and wheel; 12 leg hinges and 4 wheel axles.
    assert_eq!(elements(&xml, "body").len(), 17);
    assert_eq!(elements(&xml, "freejoint").len(), 1);
    let joints = elements(&xml, "joint");
    assert_eq!(joints.len(), 16);
    let damped: Vec<_> = joints
        .iter()
        .filter(|j| attr(j, "damping").parse::<f32>().unwrap() > 0.0)
        .collect();
    assert_eq!(damped.len(), 4, "the four wheel bearings are damped");

    let mass: f32 = elements(&xml, "inertial")
        .iter()
        .map(|t| attr(t, "mass").parse::<f32>().unwrap())
        .sum();
    assert!(
        (mass - rw.mass()).abs() < 1e-4,
        "MJCF mass {mass} against the simulator's {}",
        rw.mass()
    );

    // Actuators in the canonical order (FR, FL, RR, RL; hip, thigh, calf), skipping the
    // wheels, with eq. 4's gains and the torque limits.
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
    // MJCF is written in the default pose).
    let key = elements(&xml, "key");
    let qpos = numbers(attr(key[0], "qpos"));
    assert_eq!(qpos.len(), 7 + 16);
    assert!((qpos[2] - rw.nominal_height()).abs() < 1e-6);
    assert!(qpos[7..].iter().all(|&q| q == 0.0));
    assert_eq!(attr(elements(&xml, "option")[0], "timestep"), "0.005");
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
        "ground, trunk, thigh, calf, foot"
    );
}

#[test]
fn a_design_out_of_bounds_is_an_error() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let err = mjcf::mjcf(&desc, &cfg, Feet::Wheels(WheelAngles::x_config(3.0))).unwrap_err();
    assert!(err.to_string().contains("wheel yaw"), "{err}");
}
