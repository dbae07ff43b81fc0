//! Open-loop strokes on the X-configured wheels: how fast does each move the robot, and does
//! it stay up? A map of which motions propel the robot at all (what a policy must discover).
//!
//! `cargo run --release -p skate-sim --example strokes [-- psi]`

use skate_sim::world::NUM_JOINTS;
use skate_sim::*;

/// Mean body-frame v_x over seconds 1-5 (or, with `STROKES_SECONDS=T`, over the last second
/// of T seconds: the speed the stroke settles at) and whether the trunk stayed above 0.15 m.
fn run(psi: f32, stroke: &dyn Fn(f32, &mut [f32; NUM_JOINTS])) -> (f32, f32, bool) {
    let seconds: Option<f32> = std::env::var("STROKES_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok());
    let (steps, from) = match seconds {
        Some(t) => ((t / 0.02) as usize, ((t - 1.0).max(0.0) / 0.02) as usize),
        None => (250, 50),
    };
    let feet = Feet::Wheels(WheelAngles::x_config(psi).expect("psi within [-pi/2, pi/2]"));
    let mut w = RobotWorld::new(&RobotDescription::go1(), &SimConfig::default(), feet)
        .expect("valid robot");
    let q0 = *w.default_q();
    let (mut sx, mut sy, mut n, mut up) = (0.0, 0.0, 0, true);
    for step in 0..steps {
        let t = step as f32 * 0.02;
        let mut target = q0;
        stroke(t, &mut target);
        w.step(&target);
        let b = w.base();
        up &= b.position.z > 0.15;
        if step >= from {
            let v = b.rotation.inverse() * b.linvel;
            sx += v.x;
            sy += v.y;
            n += 1;
        }
    }
    (sx / n as f32, sy / n as f32, up)
}

fn saw(p: f32, push: f32) -> f32 {
    if p < push {
        -1.0 + 2.0 * p / push
    } else {
        1.0 - 2.0 * (p - push) / (1.0 - push)
    }
}

fn main() {
    let psi: f32 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.35);
    println!("psi = {psi}");
    for amp in [0.05f32, 0.1, 0.15, 0.25, 0.35] {
        for period in [0.3f32, 0.4, 0.8] {
            for push in [0.5f32, 0.85] {
                let f = move |t: f32, q: &mut [f32; NUM_JOINTS]| {
                    let u = amp * saw((t / period).fract(), push);
                    for leg in 0..4 {
                        q[3 * leg] += if leg == 1 || leg == 2 { u } else { -u };
                    }
                };
                let (vx, vy, up) = run(psi, &f);
                println!(
                    "abduction sawtooth amp {amp:.2} rad period {period} push {push}: v = ({vx:+.3}, {vy:+.3}) m/s{}",
                    if up { "" } else { " FELL" }
                );
            }
        }
    }
    // Trot skating: one diagonal pair (FR+RL or FL+RR) in stance sweeps its feet sideways
    // while the other pair lifts (thigh forward, knee bent) and comes back in the air.
    for amp in [0.05f32, 0.1, 0.2, 0.3] {
        for lift in [0.0f32, 0.2, 0.4] {
            for period in [0.4f32, 0.5, 0.8] {
                let f = move |t: f32, q: &mut [f32; NUM_JOINTS]| {
                    let p = (t / period).fract();
                    for leg in 0..4 {
                        let pair_a = leg == 0 || leg == 3;
                        let ph = if pair_a { p } else { (p + 0.5).fract() };
                        let stance = ph < 0.5;
                        // sweep: -1 -> 1 during stance, back during swing
                        let s = if stance {
                            -1.0 + 4.0 * ph
                        } else {
                            1.0 - 4.0 * (ph - 0.5)
                        };
                        // push each foot outward during stance.
                        let out = if leg == 1 || leg == 2 { 1.0 } else { -1.0 };
                        q[3 * leg] += out * amp * s;
                        if !stance {
                            let h = (std::f32::consts::PI * (ph - 0.5) * 2.0).sin();
                            q[3 * leg + 1] += 0.5 * lift * h;
                            q[3 * leg + 2] -= lift * h;
                        }
                    }
                };
                let (vx, vy, up) = run(psi, &f);
                println!(
                    "trot skate amp {amp:.2} lift {lift:.1} period {period}: v = ({vx:+.3}, {vy:+.3}) m/s{}",
                    if up { "" } else { " FELL" }
                );
            }
        }
    }
}
