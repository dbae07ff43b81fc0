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
//! defaults, as a MuJoCo user's model would have them. Joint limits are written only when the
//! simulator enforces them (`physics.joint_limits`, off by default).

use std::collections::{HashMap, HashSet};

use rapier3d::prelude::*;

use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::RobotDescription;
use crate::world::RobotWorld;

/// The MJCF of `desc` with `feet`, under the physics and control of `cfg`.
///
/// # Errors
/// Whatever building the robot in rapier refuses ([`RobotWorld::new`]: an invalid description,
/// configuration or design), and [`SimError::InvalidRobot`] for a collider shape MJCF has no
/// counterpart for (the simulator builds boxes, capsules and spheres only).
pub fn mjcf(desc: &RobotDescription, cfg: &SimConfig, feet: Feet) -> Result<String, SimError> {
    let mut rw = RobotWorld::new(desc, cfg, feet)?;
    // rapier folds a body's mass properties in at its first step; do it now, without stepping.
    let w = rw.physics_mut();
    let handles: Vec<_> = w.bodies.iter().map(|(h, _)| h).collect();
    for h in handles {
        let (bodies, colliders) = (&mut w.bodies, &w.colliders);
        bodies[h].recompute_mass_properties_from_colliders(colliders);
    }
    Writer::new(&rw, cfg).write()
}

fn v(x: Vector) -> String {
    format!("{} {} {}", x.x, x.y, x.z)
}

/// MuJoCo's quaternion order is w x y z.
fn q(r: Rotation) -> String {
    format!("{} {} {} {}", r.w, r.x, r.y, r.z)
}

struct Writer<'a> {
    rw: &'a RobotWorld,
    cfg: &'a SimConfig,
    /// Children of every body, through the joint that attaches them, in insertion order.
    children: HashMap<RigidBodyHandle, Vec<(RigidBodyHandle, &'a ImpulseJoint)>>,
    root: RigidBodyHandle,
    out: String,
    bodies: usize,
    /// Every hinge, in the order written (depth first: per leg hip, thigh, calf, wheel).
    joints: usize,
    /// The hinges the PD drives, in the canonical order (FR, FL, RR, RL; hip, thigh, calf).
    actuated: Vec<String>,
}

impl<'a> Writer<'a> {
    fn new(rw: &'a RobotWorld, cfg: &'a SimConfig) -> Self {
        let world: &'a PhysicsWorld = rw.physics();
        let mut children: HashMap<_, Vec<_>> = HashMap::new();
        let mut is_child = HashSet::new();
        let mut joints: Vec<_> = world.impulse_joints.iter().collect();
        joints.sort_by_key(|(h, _)| h.0.into_raw_parts());
        for (_, j) in joints {
            children.entry(j.body1()).or_default().push((j.body2(), j));
            is_child.insert(j.body2());
        }
        let mut bodies: Vec<_> = world.bodies.iter().map(|(h, _)| h).collect();
        bodies.sort_by_key(|h| h.0.into_raw_parts());
        let root = bodies
            .into_iter()
            .find(|h| !is_child.contains(h))
            .expect("the trunk is the one body no joint attaches");
        Writer {
            rw,
            cfg,
            children,
            root,
            out: String::new(),
            bodies: 0,
            joints: 0,
            actuated: Vec::new(),
        }
    }

    fn line(&mut self, indent: usize, text: &str) {
        self.out.push_str(&" ".repeat(2 * indent));
        self.out.push_str(text);
        self.out.push('\n');
    }

    fn write(mut self) -> Result<String, SimError> {
        let p = &self.cfg.physics;
        self.line(
            0,
            "<!-- Written by skate_sim::mjcf: the skating simulator's robot, read off its rapier \
             world in the default pose. -->",
        );
        self.line(0, "<mujoco model=\"skate_go1\">");
        let option = format!(
            "<option timestep=\"{}\" gravity=\"0 0 {}\"/>",
            p.dt, -p.gravity
        );
        self.line(1, &option);
        self.line(1, "<worldbody>");
        // Robot geoms collide with the ground only (contype 0 / conaffinity 1 against the
        // ground's 1 / 0). rapier combines two frictions by their mean, MuJoCo by the larger
        // one unless a geom has the higher priority: robot geoms do, and carry rapier's mean.
        let ground = format!(
            "<geom name=\"ground\" type=\"plane\" size=\"0 0 1\" contype=\"1\" \
             conaffinity=\"0\" friction=\"{} 0.005 0.0001\"/>",
            p.ground_friction
        );
        self.line(2, &ground);
        self.body(self.root, None, 2)?;
        self.line(1, "</worldbody>");
        self.line(1, "<actuator>");
        let (kp, kd) = (self.cfg.control.kp, self.cfg.control.kd);
        let effort = *self.rw.torque_limits();
        for (k, name) in std::mem::take(&mut self.actuated).iter().enumerate() {
            let a = format!(
                "<position name=\"{name}\" joint=\"{name}\" kp=\"{}\" kv=\"{}\" \
                 forcelimited=\"true\" forcerange=\"{} {}\"/>",
                kp[k % 3],
                kd[k % 3],
                -effort[k],
                effort[k]
            );
            self.line(2, &a);
        }
        self.line(1, "</actuator>");
        let base = self.rw.base();
        let zeros = vec!["0"; self.joints].join(" ");
        self.line(1, "<keyframe>");
        let key = format!(
            "<key name=\"default\" qpos=\"{} {} {zeros}\"/>",
            v(base.position),
            q(base.rotation)
        );
        self.line(2, &key);
        self.line(1, "</keyframe>");
        self.line(0, "</mujoco>");
        Ok(self.out)
    }

    fn body(
        &mut self,
        body: RigidBodyHandle,
        parent: Option<(RigidBodyHandle, &'a ImpulseJoint)>,
        indent: usize,
    ) -> Result<(), SimError> {
        let rw: &'a RobotWorld = self.rw;
        let world = rw.physics();
        let rb = &world.bodies[body];
        let pose = *rb.position();
        let rel = match parent {
            Some((p, _)) => world.bodies[p].position().inverse() * pose,
            None => pose,
        };
        let tag = format!(
            "<body name=\"b{}\" pos=\"{}\" quat=\"{}\">",
            self.bodies,
            v(rel.translation),
            q(rel.rotation)
        );
        self.bodies += 1;
        self.line(indent, &tag);
        match parent {
            None => self.line(indent + 1, "<freejoint name=\"root\"/>"),
            Some((_, j)) => self.joint(j, indent + 1),
        }
        let m = &rb.mass_properties().local_mprops;
        let inertial = format!(
            "<inertial pos=\"{}\" quat=\"{}\" mass=\"{}\" diaginertia=\"{}\"/>",
            v(m.local_com),
            q(m.principal_inertia_local_frame),
            m.mass(),
            v(m.principal_inertia())
        );
        self.line(indent + 1, &inertial);
        for &ch in rb.colliders() {
            let geom = self.geom(&world.colliders[ch])?;
            self.line(indent + 1, &geom);
        }
        let kids = self.children.get(&body).cloned().unwrap_or_default();
        for (child, j) in kids {
            self.body(child, Some((body, j)), indent + 1)?;
        }
        self.line(indent, "</body>");
        Ok(())
    }

    /// A hinge. The wheel axles carry rapier's velocity motor, which is the bearing's viscous
    /// damping; the leg joints have no motor and are driven by the PD actuators.
    fn joint(&mut self, j: &ImpulseJoint, indent: usize) {
        let name = format!("j{}", self.joints);
        self.joints += 1;
        let (damping, range) = match j.data.motor(JointAxis::AngX) {
            Some(motor) => (motor.damping, " limited=\"false\"".to_string()),
            None => {
                let k = self.actuated.len();
                self.actuated.push(name.clone());
                let range = if self.cfg.physics.joint_limits {
                    // The MJCF's zero is the default pose.
                    let [lo, hi] = self.rw.joint_limits()[k];
                    let q0 = self.rw.default_q()[k];
                    format!(" limited=\"true\" range=\"{} {}\"", lo - q0, hi - q0)
                } else {
                    " limited=\"false\"".to_string()
                };
                (0.0, range)
            }
        };
        let tag = format!(
            "<joint name=\"{name}\" type=\"hinge\" pos=\"{}\" axis=\"{}\"{range} damping=\"{damping}\"/>",
            v(j.data.local_anchor2()),
            v(j.data.local_axis2())
        );
        self.line(indent, &tag);
    }

    fn geom(&self, c: &Collider) -> Result<String, SimError> {
        let at = c.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
        let friction = 0.5 * (c.friction() + self.cfg.physics.ground_friction);
        let common = format!(
            "contype=\"0\" conaffinity=\"1\" priority=\"1\" friction=\"{friction} 0.005 0.0001\""
        );
        let shape = c.shape();
        if let Some(b) = shape.as_cuboid() {
            Ok(format!(
                "<geom type=\"box\" size=\"{}\" pos=\"{}\" quat=\"{}\" {common}/>",
                v(b.half_extents),
                v(at.translation),
                q(at.rotation)
            ))
        } else if let Some(s) = shape.as_capsule() {
            Ok(format!(
                "<geom type=\"capsule\" fromto=\"{} {}\" size=\"{}\" {common}/>",
                v(at.transform_point(s.segment.a)),
                v(at.transform_point(s.segment.b)),
                s.radius
            ))
        } else if let Some(s) = shape.as_ball() {
            Ok(format!(
                "<geom type=\"sphere\" size=\"{}\" pos=\"{}\" {common}/>",
                s.radius,
                v(at.translation)
            ))
        } else {
            Err(SimError::InvalidRobot {
                field: "collider".into(),
                why: format!("{:?} has no MJCF counterpart here", shape.shape_type()),
            })
        }
    }
}
