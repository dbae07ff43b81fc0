//! The robot as a MuJoCo model (MJCF), read off the rapier world the simulator builds: for
//! the MuJoCo + rsl_rl speed reference (`crates/trainer/tools/mujoco_rsl_bench.py`), and for
//! looking at or cross-checking a design in MuJoCo's tools.
//!
//! Nothing is re-derived from the description: every body's pose in the default standing pose,
//! its mass properties, its colliders and its revolute joint come from the world, so the MJCF
//! has the same tree of bodies and hinges, masses, inertias and contact shapes. It is written
//! in the default pose, so MuJoCo's zero joint angles are the default pose and a policy's
//! joint offsets are `ctrl` without a shift. The joint PD of eq. 4 becomes position actuators
//! (`kp`, `kv`, the torque limits), evaluated at every physics step inside `mj_step` as
//! [`crate::world::Robot::step`] does; the wheel bearings keep their viscous damping. Robot
//! geoms collide with the ground only. Contact softness and solver are left at MuJoCo's
//! defaults, as a MuJoCo user's model would have them; joint limits are not written (the
//! simulator runs without hard limits by default).

use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;

use rapier3d::prelude::*;

use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::RobotDescription;
use crate::world::RobotWorld;

/// The MJCF of `desc` with `feet`, under the physics and control of `cfg`.
pub fn mjcf(desc: &RobotDescription, cfg: &SimConfig, feet: Feet) -> Result<String, SimError> {
    let mut rw = RobotWorld::new(desc, cfg, feet)?;
    // rapier folds a body's mass properties in at its first step; do it now, without stepping.
    let w = rw.physics_mut();
    let handles: Vec<_> = w.bodies.iter().map(|(h, _)| h).collect();
    for h in handles {
        let (bodies, colliders) = (&mut w.bodies, &w.colliders);
        bodies[h].recompute_mass_properties_from_colliders(colliders);
    }
    Ok(write_mjcf(&rw, cfg))
}

fn v(x: Vector) -> String {
    format!("{} {} {}", x.x, x.y, x.z)
}

/// MuJoCo's quaternion order is w x y z.
fn q(r: Rotation) -> String {
    format!("{} {} {} {}", r.w, r.x, r.y, r.z)
}

fn write_mjcf(rw: &RobotWorld, cfg: &SimConfig) -> String {
    let world = rw.physics();
    let ground_friction = cfg.physics.ground_friction;
    // Children of every body, through the joint that attaches them, in insertion order.
    let mut children: HashMap<RigidBodyHandle, Vec<(RigidBodyHandle, &ImpulseJoint)>> =
        HashMap::new();
    let mut is_child = HashSet::new();
    let mut joints: Vec<_> = world.impulse_joints.iter().collect();
    joints.sort_by_key(|(h, _)| h.0.into_raw_parts());
    for (_, j) in &joints {
        children.entry(j.body1()).or_default().push((j.body2(), j));
        is_child.insert(j.body2());
    }
    let mut bodies: Vec<_> = world.bodies.iter().collect();
    bodies.sort_by_key(|(h, _)| h.0.into_raw_parts());
    let root = bodies
        .iter()
        .map(|(h, _)| *h)
        .find(|h| !is_child.contains(h))
        .expect("the trunk is the one body no joint attaches");

    let mut out = String::new();
    let _ = writeln!(
        out,
        "<!-- Written by `cargo run -p skate-sim --example mjcf`: the skating simulator's robot, \
         read off its rapier world in the default pose. -->"
    );
    let _ = writeln!(out, "<mujoco model=\"skate_go1\">");
    let _ = writeln!(
        out,
        "  <option timestep=\"{}\" gravity=\"0 0 {}\"/>",
        cfg.physics.dt, -cfg.physics.gravity
    );
    let _ = writeln!(out, "  <worldbody>");
    // Robot geoms collide with the ground only: contype 0 / conaffinity 1 against the ground's
    // 1 / 0. MuJoCo takes the larger friction of a pair, rapier the mean: the ground gets a
    // small one and each robot geom the mean rapier would use.
    let _ = writeln!(
        out,
        "    <geom name=\"ground\" type=\"plane\" size=\"0 0 1\" contype=\"1\" conaffinity=\"0\" \
         friction=\"0.01 0.005 0.0001\"/>"
    );
    let mut joint_names = Vec::new();
    let mut actuated = Vec::new();
    let mut counter = 0usize;
    emit_body(
        &mut out,
        world,
        root,
        None,
        &children,
        ground_friction,
        2,
        &mut counter,
        &mut joint_names,
        &mut actuated,
    );
    let _ = writeln!(out, "  </worldbody>");
    let _ = writeln!(out, "  <actuator>");
    let kp = cfg.control.kp;
    let kd = cfg.control.kd;
    let effort = rw.torque_limits();
    for (k, name) in actuated.iter().enumerate() {
        let _ = writeln!(
            out,
            "    <position name=\"{name}\" joint=\"{name}\" kp=\"{}\" kv=\"{}\" \
             forcelimited=\"true\" forcerange=\"{} {}\"/>",
            kp[k % 3],
            kd[k % 3],
            -effort[k],
            effort[k]
        );
    }
    let _ = writeln!(out, "  </actuator>");
    let base = rw.base();
    let _ = writeln!(out, "  <keyframe>");
    let zeros = vec!["0"; joint_names.len()].join(" ");
    let _ = writeln!(
        out,
        "    <key name=\"default\" qpos=\"{} 1 0 0 0 {zeros}\"/>",
        v(base.position)
    );
    let _ = writeln!(out, "  </keyframe>");
    let _ = writeln!(out, "</mujoco>");
    out
}

#[allow(clippy::too_many_arguments)]
fn emit_body(
    out: &mut String,
    world: &PhysicsWorld,
    body: RigidBodyHandle,
    parent: Option<(RigidBodyHandle, &ImpulseJoint)>,
    children: &HashMap<RigidBodyHandle, Vec<(RigidBodyHandle, &ImpulseJoint)>>,
    ground_friction: f32,
    indent: usize,
    counter: &mut usize,
    joint_names: &mut Vec<String>,
    actuated: &mut Vec<String>,
) {
    let pad = " ".repeat(2 * indent);
    let rb = &world.bodies[body];
    let pose = *rb.position();
    let rel = match parent {
        Some((p, _)) => world.bodies[p].position().inverse() * pose,
        None => pose,
    };
    let name = format!("b{}", *counter);
    *counter += 1;
    let _ = writeln!(
        out,
        "{pad}<body name=\"{name}\" pos=\"{}\" quat=\"{}\">",
        v(rel.translation),
        q(rel.rotation)
    );
    match parent {
        None => {
            let _ = writeln!(out, "{pad}  <freejoint name=\"root\"/>");
        }
        Some((_, j)) => {
            let jname = format!("j{}", joint_names.len());
            // The wheel axles carry a velocity motor (the bearing's viscous damping); the leg
            // joints are driven by the PD actuators.
            let damping = j
                .data
                .motor(JointAxis::AngX)
                .map(|m| m.damping)
                .unwrap_or(0.0);
            let _ = writeln!(
                out,
                "{pad}  <joint name=\"{jname}\" type=\"hinge\" pos=\"{}\" axis=\"{}\" \
                 limited=\"false\" damping=\"{damping}\"/>",
                v(j.data.local_anchor2()),
                v(j.data.local_axis2())
            );
            if damping == 0.0 {
                actuated.push(jname.clone());
            }
            joint_names.push(jname);
        }
    }
    let m = &rb.mass_properties().local_mprops;
    let _ = writeln!(
        out,
        "{pad}  <inertial pos=\"{}\" quat=\"{}\" mass=\"{}\" diaginertia=\"{}\"/>",
        v(m.local_com),
        q(m.principal_inertia_local_frame),
        m.mass(),
        v(m.principal_inertia())
    );
    for &ch in rb.colliders() {
        let c = &world.colliders[ch];
        let at = c.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
        let friction = 0.5 * (c.friction() + ground_friction);
        let common =
            format!("contype=\"0\" conaffinity=\"1\" friction=\"{friction} 0.005 0.0001\"");
        let shape = c.shape();
        if let Some(b) = shape.as_cuboid() {
            let _ = writeln!(
                out,
                "{pad}  <geom type=\"box\" size=\"{}\" pos=\"{}\" quat=\"{}\" {common}/>",
                v(b.half_extents),
                v(at.translation),
                q(at.rotation)
            );
        } else if let Some(s) = shape.as_capsule() {
            let a = at.transform_point(s.segment.a);
            let b = at.transform_point(s.segment.b);
            let _ = writeln!(
                out,
                "{pad}  <geom type=\"capsule\" fromto=\"{} {}\" size=\"{}\" {common}/>",
                v(a),
                v(b),
                s.radius
            );
        } else if let Some(s) = shape.as_ball() {
            let _ = writeln!(
                out,
                "{pad}  <geom type=\"sphere\" size=\"{}\" pos=\"{}\" {common}/>",
                s.radius,
                v(at.translation)
            );
        } else {
            panic!(
                "a collider shape the MJCF writer does not know: {:?}",
                shape.shape_type()
            );
        }
    }
    if let Some(kids) = children.get(&body) {
        for &(child, j) in kids {
            emit_body(
                out,
                world,
                child,
                Some((body, j)),
                children,
                ground_friction,
                indent + 1,
                counter,
                joint_names,
                actuated,
            );
        }
    }
    let _ = writeln!(out, "{pad}</body>");
}
