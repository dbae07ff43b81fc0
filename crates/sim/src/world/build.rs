//! Building a robot in a rapier world: the world with its ground, then the robot's trunk, leg
//! links, joints, colliders and wheels from the description, the design and the config.

use rapier3d::prelude::*;

use super::kinematics::{leg_poses, leg_rotations, lowest_foot_clearance, v3, wheel_frame};
use super::robot::{LegHandles, Robot};
use super::types::{NUM_JOINTS, Quat, Vec3};
use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::{Leg, RobotDescription, TrunkSpec};

/// Collision group of the ground.
const GROUND_GROUP: Group = Group::GROUP_1;
/// Collision group of every robot collider: robots touch the ground and nothing else.
const ROBOT_GROUP: Group = Group::GROUP_2;

/// A rapier world with the ground and the integration parameters of `cfg`, and no robot yet.
pub fn new_physics_world(cfg: &SimConfig) -> Result<(PhysicsWorld, ColliderHandle), SimError> {
    cfg.validate()?;
    let p = &cfg.physics;
    let mut world = PhysicsWorld::new();
    world.gravity = Vec3::new(0.0, 0.0, -p.gravity);
    let ip = &mut world.integration_parameters;
    ip.dt = p.dt;
    ip.num_solver_iterations = p.solver_iterations;
    ip.num_internal_pgs_iterations = p.pgs_iterations;
    ip.num_internal_stabilization_iterations = p.stabilization_iterations;
    ip.warmstart_joints = p.warmstart_joints;
    // The ground has no rigid body, so its contacts use the static softness.
    ip.contact_softness =
        SpringCoefficients::new(p.contact_natural_frequency, p.contact_damping_ratio);
    ip.static_contact_softness = ip.contact_softness;
    let ground_groups = InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And);
    let ground = world.insert_collider(
        ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
            .friction(p.ground_friction)
            .collision_groups(ground_groups),
        None,
    );
    Ok((world, ground))
}

impl Robot {
    /// Builds the robot in `world` (made by [`new_physics_world`] from the same `cfg`, whose
    /// ground is `ground`), standing in its default pose with its feet on the ground at the
    /// origin.
    ///
    /// Parts go into the world in a fixed order (trunk; per leg hip, thigh, calf, each body then
    /// its joint then its capsule; then the foot collider, or the wheel body, collider and axle
    /// joint): rapier's handles and its solver order follow insertion, so the order is part of
    /// what makes a run reproducible.
    pub fn insert(
        world: &mut PhysicsWorld,
        ground: ColliderHandle,
        desc: &RobotDescription,
        cfg: &SimConfig,
        feet: Feet,
    ) -> Result<Self, SimError> {
        desc.validate()?;
        cfg.validate()?;
        let legs_spec = desc.legs();
        let has_wheels = matches!(feet, Feet::Wheels(_));
        let (foot_in_calf, axle_in_calf) = foot_frames(&legs_spec, cfg, feet);
        let gains = JointTable::new(&legs_spec, cfg);
        let mut parts = Parts::new(world, cfg, feet, desc.trunk.mass);
        // Standing height: trunk z such that the lowest foot touches z = 0 in the default pose.
        let nominal_height = lowest_foot_clearance(
            &legs_spec,
            &foot_in_calf,
            parts.foot_radius,
            Quat::IDENTITY,
            &gains.default_q,
        );
        let trunk_pose = Pose::from_translation(Vec3::new(0.0, 0.0, nominal_height));
        let (trunk, trunk_collider) = parts.trunk(&desc.trunk, trunk_pose);
        let mut legs = Vec::with_capacity(4);
        for (i, leg) in legs_spec.iter().enumerate() {
            legs.push(parts.leg(
                trunk,
                &trunk_pose,
                leg,
                foot_in_calf[i],
                axle_in_calf[i],
                feet,
                i,
            ));
        }
        let legs: [LegHandles; 4] = legs
            .try_into()
            .unwrap_or_else(|_| unreachable!("four legs"));
        let Parts {
            mass,
            joints,
            foot_radius,
            ..
        } = parts;
        let JointTable {
            axes,
            kp,
            kd,
            effort,
            default_q,
        } = gains;
        Ok(Robot {
            ground,
            joints,
            trunk,
            trunk_collider,
            legs,
            leg_specs: legs_spec,
            axes,
            kp,
            kd,
            effort,
            default_q,
            decimation: cfg.physics.decimation,
            dt: cfg.physics.dt,
            mass,
            gravity: cfg.physics.gravity,
            foot_radius,
            has_wheels,
            last_torque: [0.0; NUM_JOINTS],
            nominal_height,
            foot_in_calf,
        })
    }
}

/// Each foot's centre (the wheel centre, or the plain foot's) and wheel axle in its calf frame,
/// from the default pose and the design's yaw angles.
fn foot_frames(legs: &[Leg; 4], cfg: &SimConfig, feet: Feet) -> ([Vec3; 4], [Vec3; 4]) {
    let mut foot_in_calf = [Vec3::ZERO; 4];
    let mut axle_in_calf = [Vec3::Y; 4];
    for (i, leg) in legs.iter().enumerate() {
        let calf_rot = leg_rotations(leg, &leg.default_q)[2];
        let tip = v3(leg.foot);
        match feet {
            Feet::Wheels(angles) => {
                let off = calf_rot.inverse() * v3(cfg.wheel.support_offset);
                foot_in_calf[i] = tip + off;
                axle_in_calf[i] = (calf_rot.inverse()
                    * (wheel_frame(leg, angles.angles()[i]) * Vec3::Y))
                    .normalize();
            }
            Feet::Plain => foot_in_calf[i] = tip,
        }
    }
    (foot_in_calf, axle_in_calf)
}

/// Per-joint axes, PD gains, effort limits and default angles in canonical order.
struct JointTable {
    axes: [Vec3; NUM_JOINTS],
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    effort: [f32; NUM_JOINTS],
    default_q: [f32; NUM_JOINTS],
}

impl JointTable {
    fn new(legs: &[Leg; 4], cfg: &SimConfig) -> Self {
        let joint = |k: usize| &legs[k / 3].joints[k % 3];
        Self {
            axes: std::array::from_fn(|k| v3(joint(k).axis)),
            kp: std::array::from_fn(|k| cfg.control.kp[k % 3]),
            kd: std::array::from_fn(|k| cfg.control.kd[k % 3]),
            effort: std::array::from_fn(|k| joint(k).effort),
            default_q: std::array::from_fn(|k| legs[k / 3].default_q[k % 3]),
        }
    }
}

/// Inserts a robot's parts into a world and keeps what they add up to: the total mass, summed
/// in insertion order, and the joint handles in insertion order.
struct Parts<'w> {
    world: &'w mut PhysicsWorld,
    cfg: &'w SimConfig,
    groups: InteractionGroups,
    has_wheels: bool,
    foot_radius: f32,
    foot_friction: f32,
    mass: f32,
    joints: Vec<ImpulseJointHandle>,
}

impl<'w> Parts<'w> {
    fn new(world: &'w mut PhysicsWorld, cfg: &'w SimConfig, feet: Feet, trunk_mass: f32) -> Self {
        let (foot_radius, foot_friction) = match feet {
            Feet::Wheels(_) => (cfg.wheel.radius, cfg.wheel.friction),
            Feet::Plain => (cfg.foot.radius, cfg.foot.friction),
        };
        Self {
            world,
            cfg,
            groups: InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And),
            has_wheels: matches!(feet, Feet::Wheels(_)),
            foot_radius,
            foot_friction,
            mass: trunk_mass,
            joints: Vec::with_capacity(16),
        }
    }

    /// The trunk body with its box collider.
    fn trunk(&mut self, t: &TrunkSpec, pose: Pose) -> (RigidBodyHandle, ColliderHandle) {
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(v3(t.com), t.mass, v3(t.inertia))),
        );
        let collider = self.world.insert_collider(
            ColliderBuilder::cuboid(t.half_extents[0], t.half_extents[1], t.half_extents[2])
                .density(0.0)
                .friction(0.8)
                .collision_groups(self.groups),
            Some(body),
        );
        (body, collider)
    }

    /// One leg hanging from the trunk: hip, thigh and calf, then its plain foot or its wheel.
    #[allow(clippy::too_many_arguments)]
    fn leg(
        &mut self,
        trunk: RigidBodyHandle,
        trunk_pose: &Pose,
        leg: &Leg,
        foot_in_calf: Vec3,
        axle_in_calf: Vec3,
        feet: Feet,
        i: usize,
    ) -> LegHandles {
        let poses = leg_poses(trunk_pose, leg, &leg.default_q);
        let mut parent = trunk;
        let mut links = [trunk; 3];
        let mut capsules = [None; 3];
        for j in 0..3 {
            let (body, capsule) = self.link(parent, leg, j, poses[j], foot_in_calf);
            links[j] = body;
            capsules[j] = capsule;
            parent = body;
        }
        let calf = links[2];
        let (wheel, foot_collider) = match feet {
            Feet::Plain => (None, self.plain_foot(calf, foot_in_calf)),
            Feet::Wheels(angles) => {
                let calf_pose = poses[2];
                let (body, collider) = self.wheel(
                    calf,
                    &calf_pose,
                    leg,
                    angles.angles()[i],
                    foot_in_calf,
                    axle_in_calf,
                );
                (Some(body), collider)
            }
        };
        LegHandles {
            links,
            wheel,
            axle_in_calf,
            thigh_collider: capsules[1],
            calf_collider: capsules[2],
            foot_collider,
        }
    }

    /// Link `j` of `leg` (0 hip, 1 thigh, 2 calf) on its revolute joint to `parent`, with a
    /// collision capsule along the thigh and the calf. The calf carries the lumped mass of the
    /// plain foot or of the wheel's roller support.
    fn link(
        &mut self,
        parent: RigidBodyHandle,
        leg: &Leg,
        j: usize,
        pose: Pose,
        foot_in_calf: Vec3,
    ) -> (RigidBodyHandle, Option<ColliderHandle>) {
        let link = &leg.links[j];
        let joint = &leg.joints[j];
        let mut mprops = MassProperties::new(v3(link.com), link.mass, v3(link.inertia));
        self.mass += link.mass;
        if j == 2 {
            let extra = if self.has_wheels {
                self.cfg.wheel.support_mass
            } else {
                self.cfg.foot.mass
            };
            if extra > 0.0 {
                let support_com = if self.has_wheels {
                    (v3(leg.foot) + foot_in_calf) * 0.5
                } else {
                    foot_in_calf
                };
                mprops += MassProperties::new(support_com, extra, Vec3::splat(1e-6));
                self.mass += extra;
            }
        }
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .can_sleep(false)
                .additional_mass_properties(mprops),
        );
        let mut jb = RevoluteJointBuilder::new(v3(joint.axis))
            .local_anchor1(v3(joint.origin))
            .local_anchor2(Vec3::ZERO)
            .contacts_enabled(false);
        if self.cfg.physics.joint_limits {
            jb = jb.limits(joint.limits);
        }
        self.joints
            .push(self.world.insert_impulse_joint(parent, body, jb));
        let tip = match j {
            1 => Some(v3(leg.joints[2].origin)),
            2 => Some(v3(leg.foot)),
            _ => None,
        };
        let capsule = match (link.capsule_radius, tip) {
            (Some(r), Some(tip)) => {
                // Keep the calf's capsule clear of the foot so that only the foot or wheel
                // touches the ground in normal stance.
                let end = if j == 2 {
                    tip * (1.0 - (self.foot_radius + 0.01) / tip.length().max(1e-6))
                } else {
                    tip
                };
                Some(
                    self.world.insert_collider(
                        ColliderBuilder::capsule_from_endpoints(Vec3::ZERO, end, r)
                            .density(0.0)
                            .friction(0.8)
                            .collision_groups(self.groups),
                        Some(body),
                    ),
                )
            }
            _ => None,
        };
        (body, capsule)
    }

    /// A plain foot: a ball collider on the calf.
    fn plain_foot(&mut self, calf: RigidBodyHandle, centre: Vec3) -> ColliderHandle {
        self.world.insert_collider(
            ColliderBuilder::ball(self.foot_radius)
                .translation(centre)
                .density(0.0)
                .friction(self.foot_friction)
                .collision_groups(self.groups),
            Some(calf),
        )
    }

    /// A passive wheel at `centre` (calf frame) turned by `yaw`: a disc-inertia body on a free
    /// revolute joint about `axle`, damped by a zero-velocity motor.
    fn wheel(
        &mut self,
        calf: RigidBodyHandle,
        calf_pose: &Pose,
        leg: &Leg,
        yaw: f32,
        centre: Vec3,
        axle: Vec3,
    ) -> (RigidBodyHandle, ColliderHandle) {
        let w = &self.cfg.wheel;
        // Disc inertia: about the axle m r^2 / 2, about a diameter m r^2 / 4 + m w^2 / 12.
        let ia = 0.5 * w.mass * w.radius * w.radius;
        let id = 0.25 * w.mass * w.radius * w.radius + w.mass * w.width * w.width / 12.0;
        let calf_rot = leg_rotations(leg, &leg.default_q)[2];
        // Principal frame of the wheel in the calf frame: x rolling, y axle, z up.
        let principal = calf_rot.inverse() * wheel_frame(leg, yaw);
        let wheel_pose = *calf_pose * Pose::from_translation(centre);
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(wheel_pose)
                .can_sleep(false)
                .additional_mass_properties(MassProperties::with_principal_inertia_frame(
                    Vec3::ZERO,
                    w.mass,
                    Vec3::new(id, ia, id),
                    principal,
                )),
        );
        self.mass += w.mass;
        // A sphere is the wheel's contact shape: one clean contact point, and the revolute
        // joint makes it roll only about its axle, so sideways motion must slide against
        // friction exactly as a thin wheel's does.
        let collider = self.world.insert_collider(
            ColliderBuilder::ball(self.foot_radius)
                .density(0.0)
                .friction(self.foot_friction)
                .collision_groups(self.groups),
            Some(body),
        );
        let jb = RevoluteJointBuilder::new(axle)
            .local_anchor1(centre)
            .local_anchor2(Vec3::ZERO)
            .contacts_enabled(false)
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, w.damping);
        self.joints
            .push(self.world.insert_impulse_joint(calf, body, jb));
        (body, collider)
    }
}
