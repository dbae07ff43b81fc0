//! Robots sharing one rapier world ([`RobotGroup`]): a group of one is the robot alone, bit for
//! bit, and robots in a group do not touch each other.

use skate_sim::world::{NUM_JOINTS, SubstepStats};
use skate_sim::*;

fn feet() -> Feet {
    Feet::Wheels(WheelAngles::x_config(0.5).unwrap())
}

/// A target sequence that makes the robot move: a hip-abduction and knee stroke.
fn stroke(q0: &[f32; NUM_JOINTS], t: usize, gain: f32) -> [f32; NUM_JOINTS] {
    let mut q = *q0;
    let s = (t as f32 * 0.3).sin() * gain;
    for leg in 0..4 {
        q[3 * leg] += 0.3 * s;
        q[3 * leg + 2] += 0.4 * s;
    }
    q
}

#[test]
fn a_group_of_one_is_the_robot_alone_bit_for_bit() {
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let mut alone = RobotWorld::new(&desc, &cfg, feet()).unwrap();
    let mut group = RobotGroup::new(&cfg).unwrap();
    group.add(&desc, feet()).unwrap();
    let q0 = *alone.default_q();
    let mut stats = vec![SubstepStats::default()];
    for t in 0..200 {
        let target = stroke(&q0, t, 1.0);
        let a = alone.step(&target);
        group.step(&[target], &mut stats);
        let g = &stats[0];
        assert_eq!(a.torque_sq.to_bits(), g.torque_sq.to_bits(), "step {t}");
        assert_eq!(
            a.roll_distance.to_bits(),
            g.roll_distance.to_bits(),
            "step {t}"
        );
        assert_eq!(
            alone.base(),
            group.robot(0).base(group.physics()),
            "step {t}"
        );
    }
}

#[test]
fn robots_in_one_world_pass_through_each_other() {
    // Two robots start in the same place; one strokes hard, the other stands. The one standing
    // must stay where a robot standing alone stays, as if the other were not there.
    let (desc, cfg) = (RobotDescription::go1(), SimConfig::default());
    let mut alone = RobotWorld::new(&desc, &cfg, feet()).unwrap();
    let mut group = RobotGroup::new(&cfg).unwrap();
    group.add(&desc, feet()).unwrap();
    group.add(&desc, feet()).unwrap();
    let q0 = *alone.default_q();
    let mut stats = vec![SubstepStats::default(); 2];
    let mut moved = 0.0f32;
    for t in 0..300 {
        alone.step(&q0);
        group.step(&[q0, stroke(&q0, t, 1.5)], &mut stats);
        let w = group.physics();
        let (standing, stroking) = (group.robot(0).base(w), group.robot(1).base(w));
        let d = (standing.position - alone.base().position).length();
        assert!(
            d < 0.005,
            "step {t}: the standing robot is {d} m from where it stands alone"
        );
        moved = moved.max((stroking.position - standing.position).length());
    }
    assert!(
        moved > 0.1,
        "the stroking robot must move through the standing one ({moved} m)"
    );
}
