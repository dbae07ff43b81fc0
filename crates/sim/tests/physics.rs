//! Physics tests of the skating simulator (issue: the skating simulator). Each asserts a
//! physical behaviour of the rapier model, not just that it runs.

use skate_sim::world::{NUM_JOINTS, Quat, Vec3};
use skate_sim::*;

fn world(feet: Feet) -> RobotWorld {
    RobotWorld::new(&RobotDescription::go1(), &SimConfig::default(), feet).expect("valid robot")
}

fn wheels(psi: f32) -> Feet {
    Feet::Wheels(WheelAngles::x_config(psi).unwrap())
}

/// Zero action (targets at the default pose) for 10 s.
fn stand(feet: Feet) {
    let mut w = world(feet);
    let nominal = w.nominal_height();
    let start = w.base().position;
    let target = *w.default_q();
    let mut worst_sep = 0.0f32;
    let mut worst_dz = 0.0f32;
    let mut worst_dxy = 0.0f32;
    for step in 0..500 {
        w.step(&target);
        let p = w.base().position;
        if step >= 25 {
            // after the first half second of settling onto the contacts
            worst_dz = worst_dz.max((p.z - nominal).abs());
        }
        worst_dxy = worst_dxy.max(((p.x - start.x).powi(2) + (p.y - start.y).powi(2)).sqrt());
        worst_sep = worst_sep.max(w.max_joint_separation());
    }
    assert!(
        worst_dz < 0.02,
        "{feet:?}: trunk height strayed {worst_dz} m from nominal {nominal}"
    );
    assert!(
        worst_dxy < 0.05,
        "{feet:?}: trunk drifted {worst_dxy} m in x-y"
    );
    assert!(
        worst_sep < 0.002,
        "{feet:?}: a joint separated by {worst_sep} m"
    );
}

#[test]
fn standing_holds_height_place_and_joints() {
    stand(wheels(0.3));
    stand(wheels(0.6));
    stand(Feet::Plain);
}

/// At psi = 0 the wheels roll freely along x, so x is neutrally stable (the paper's point:
/// v_x cannot be controlled): the robot still stands at its height with its joints together,
/// but the slight momentum of settling onto the wheels is never braked.
#[test]
fn standing_on_p_configuration_holds_height() {
    let mut w = world(wheels(0.0));
    let target = *w.default_q();
    for step in 0..500 {
        w.step(&target);
        if step >= 25 {
            let dz = (w.base().position.z - w.nominal_height()).abs();
            assert!(dz < 0.02, "height strayed {dz} m");
        }
        assert!(w.max_joint_separation() < 0.002);
    }
}

/// The P configuration standing in its default pose, every link moving at `v`, wheels rolling.
fn launched(v: Vec3) -> (RobotWorld, [f32; NUM_JOINTS]) {
    let mut w = world(wheels(0.0));
    let q = *w.default_q();
    let h = w.standing_height(Quat::IDENTITY, &q) + 0.001;
    w.reset(Vec3::new(0.0, 0.0, h), Quat::IDENTITY, &q, v, Vec3::ZERO);
    (w, q)
}

#[test]
fn passive_rolling_keeps_speed_and_wheels_roll_at_v_over_r() {
    let (mut w, q) = launched(Vec3::new(1.5, 0.0, 0.0));
    for _ in 0..100 {
        w.step(&q);
    }
    let v = w.base().linvel;
    let speed = (v.x * v.x + v.y * v.y).sqrt();
    assert!(speed >= 1.4, "speed after 2 s is {speed} m/s");
    let r = SimConfig::default().wheel.radius;
    for i in 0..4 {
        let spin = w.wheel_spin(i).abs();
        let expect = speed / r;
        assert!(
            (spin - expect).abs() / expect < 0.05,
            "wheel {i} spins at {spin} rad/s, v/r = {expect}"
        );
    }
}

/// Launched sideways at 0.5 m/s on wheels that roll only forward: friction stops the
/// sliding. The trunk then sways on its compliant (PD) legs at about 2.5 Hz, so "stopped" is
/// measured as it is on a real robot: the wheels no longer slide, and the trunk no longer
/// travels (its mean velocity over the following half second, about one sway period, is near
/// zero).
#[test]
fn sideways_motion_is_stopped_by_friction() {
    let (mut w, q) = launched(Vec3::new(0.0, 0.5, 0.0));
    let mut slip_after = 0.0;
    for step in 0..50 {
        let s = w.step(&q);
        if step >= 25 {
            slip_after += s.slip_distance;
        }
    }
    let y_half = w.base().position.y;
    for _ in 0..25 {
        w.step(&q);
    }
    let y_one = w.base().position.y;
    let mean_v = (y_one - y_half) / 0.5;
    assert!(
        mean_v.abs() < 0.05,
        "trunk still travels sideways at {mean_v} m/s after 0.5 s"
    );
    // Summed over four feet and 0.5 s: under 2 cm of sliding in all after the first 0.5 s.
    assert!(
        slip_after < 0.02,
        "feet still slide: {slip_after} m from 0.5 s to 1 s"
    );
    assert!(y_one.abs() < 0.1, "slid {y_one} m before stopping");
}

/// Open-loop strokes: mean forward speed (body frame) over 4 s after 1 s of spin-up.
fn stroke_speed(psi: f32, stroke: impl Fn(f32, &mut [f32; NUM_JOINTS])) -> f32 {
    let mut w = world(wheels(psi));
    let q0 = *w.default_q();
    let mut sum = 0.0;
    let mut n = 0;
    for step in 0..250 {
        let t = step as f32 * 0.02;
        let mut target = q0;
        stroke(t, &mut target);
        w.step(&target);
        if step >= 50 {
            let b = w.base();
            sum += (b.rotation.inverse() * b.linvel).x;
            n += 1;
        }
    }
    sum / n as f32
}

/// Sagittal-only oscillation: the thighs swing the feet fore and aft at 1 Hz, diagonal pairs
/// in antiphase (a trot in place). No abduction.
fn sagittal(t: f32, target: &mut [f32; NUM_JOINTS]) {
    let w = 2.0 * std::f32::consts::PI;
    for leg in 0..4 {
        let phase = if leg == 0 || leg == 3 {
            0.0
        } else {
            std::f32::consts::PI
        };
        target[3 * leg + 1] += 0.15 * (w * t + phase).sin();
    }
}

/// Hip-abduction skating stroke, all wheels on the ground: the diagonal pairs sweep sideways
/// in antiphase (FL and RR feet to the left while FR and RL go right), slowly (85 % of a
/// 0.8 s period) and back quickly. On X-configured wheels every leg's slow sweep rolls the
/// body forward by delta * cot(psi) without slip; the quick return needs more lateral force
/// than friction gives, so the wheels slide back sideways instead of rolling the body back.
fn skating(t: f32, target: &mut [f32; NUM_JOINTS]) {
    let period = 0.8;
    let push = 0.85;
    let p = (t / period).fract();
    let u = 0.25
        * if p < push {
            -1.0 + 2.0 * p / push
        } else {
            1.0 - 2.0 * (p - push) / (1.0 - push)
        };
    for leg in 0..4 {
        target[3 * leg] += if leg == 1 || leg == 2 { u } else { -u };
    }
}

#[test]
fn p_configuration_cannot_push_forward_but_yawed_wheels_can() {
    let p_sagittal = stroke_speed(0.0, sagittal);
    let p_skating = stroke_speed(0.0, skating);
    let x_skating = stroke_speed(0.35, skating);
    println!(
        "mean v_x: psi = 0 sagittal {p_sagittal}, psi = 0 skating stroke {p_skating}, psi = 0.35 skating stroke {x_skating}"
    );
    assert!(
        p_sagittal.abs() < 0.05,
        "psi = 0 sagittal oscillation moved at {p_sagittal} m/s"
    );
    assert!(
        p_skating.abs() < 0.05,
        "psi = 0 abduction stroke moved at {p_skating} m/s"
    );
    assert!(
        x_skating > 0.3,
        "psi = 0.35 skating stroke reached only {x_skating} m/s"
    );
}
