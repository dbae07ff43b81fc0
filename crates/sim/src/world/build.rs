//! Building a robot in a rapier world: the world with its ground, then the robot's trunk, leg
//! links, joints, colliders and wheels from the description, the design and the config.

use rapier3d::prelude::*;

use super::kinematics::{leg_poses, leg_rotations, lowest_foot_clearance, v3, wheel_frame};
use super::{LegHandles, NUM_JOINTS, Quat, Robot, Vec3};
use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::RobotDescription;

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
    pub fn insert(
        world: &mut PhysicsWorld,
        ground: ColliderHandle,
        desc: &RobotDescription,
        cfg: &SimConfig,
        feet: Feet,
    ) -> Result<Self, SimError> {
        desc.validate()?;
        cfg.validate()?;
        if let Feet::Wheels(a) = feet {
            if let Some(v) =
                a.0.iter()
                    .find(|v| !v.is_finite() || v.abs() > crate::design::MAX_YAW as f32 + 1e-6)
            {
                return Err(SimError::InvalidDesign(format!(
                    "wheel yaw {v} must be finite and within [-pi/2, pi/2]"
                )));
            }
        }
        let robot_groups =
            InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And);
        let mut joints = Vec::with_capacity(16);

        let legs_spec = desc.legs();
        let has_wheels = matches!(feet, Feet::Wheels(_));
        let (foot_radius, foot_friction) = match feet {
            Feet::Wheels(_) => (cfg.wheel.radius, cfg.wheel.friction),
            Feet::Plain => (cfg.foot.radius, cfg.foot.friction),
        };

        // Foot / wheel centres in the calf frame and wheel axles, from the default pose.
        let mut foot_in_calf = [Vec3::ZERO; 4];
        let mut axle_in_calf = [Vec3::Y; 4];
        for (i, leg) in legs_spec.iter().enumerate() {
            let calf_rot = leg_rotations(leg, &leg.default_q)[2];
            let tip = v3(leg.foot);
            match feet {
                Feet::Wheels(angles) => {
                    let off = calf_rot.inverse() * v3(cfg.wheel.support_offset);
                    foot_in_calf[i] = tip + off;
                    axle_in_calf[i] = (calf_rot.inverse()
                        * (wheel_frame(leg, angles.0[i]) * Vec3::Y))
                        .normalize();
                }
                Feet::Plain => foot_in_calf[i] = tip,
            }
        }

        // Standing height: trunk z such that the lowest foot touches z = 0 in the default pose.
        let default_q: [f32; NUM_JOINTS] =
            std::array::from_fn(|k| legs_spec[k / 3].default_q[k % 3]);
        let nominal_height = lowest_foot_clearance(
            &legs_spec,
            &foot_in_calf,
            foot_radius,
            Quat::IDENTITY,
            &default_q,
        );

        let t = &desc.trunk;
        let trunk_pose = Pose::from_translation(Vec3::new(0.0, 0.0, nominal_height));
        let trunk = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(trunk_pose)
                .can_sleep(false)
                .additional_mass_properties(MassProperties::new(v3(t.com), t.mass, v3(t.inertia))),
        );
        let trunk_collider = world.insert_collider(
            ColliderBuilder::cuboid(t.half_extents[0], t.half_extents[1], t.half_extents[2])
                .density(0.0)
                .friction(0.8)
                .collision_groups(robot_groups),
            Some(trunk),
        );

        let mut mass = t.mass;
        let mut axes = [Vec3::ZERO; NUM_JOINTS];
        let mut kp = [0.0; NUM_JOINTS];
        let mut kd = [0.0; NUM_JOINTS];
        let mut effort = [0.0; NUM_JOINTS];
        let mut default_q = [0.0; NUM_JOINTS];
        let mut legs = Vec::with_capacity(4);
        for (i, leg) in legs_spec.iter().enumerate() {
            let poses = leg_poses(&trunk_pose, leg, &leg.default_q);
            let mut parent = trunk;
            let mut links = [trunk; 3];
            let mut thigh_collider = None;
            let mut calf_collider = None;
            for j in 0..3 {
                let link = &leg.links[j];
                let joint = &leg.joints[j];
                let k = 3 * i + j;
                axes[k] = v3(joint.axis);
                kp[k] = cfg.control.kp[j];
                kd[k] = cfg.control.kd[j];
                effort[k] = joint.effort;
                default_q[k] = leg.default_q[j];
                let mut mprops = MassProperties::new(v3(link.com), link.mass, v3(link.inertia));
                mass += link.mass;
                if j == 2 {
                    // The foot (plain) or the roller support (wheels) is lumped into the calf.
                    let extra = if has_wheels {
                        cfg.wheel.support_mass
                    } else {
                        cfg.foot.mass
                    };
                    if extra > 0.0 {
                        let support_com = if has_wheels {
                            (v3(leg.foot) + foot_in_calf[i]) * 0.5
                        } else {
                            foot_in_calf[i]
                        };
                        mprops += MassProperties::new(support_com, extra, Vec3::splat(1e-6));
                        mass += extra;
                    }
                }
                let body = world.insert_body(
                    RigidBodyBuilder::dynamic()
                        .pose(poses[j])
                        .can_sleep(false)
                        .additional_mass_properties(mprops),
                );
                let mut jb = RevoluteJointBuilder::new(v3(joint.axis))
                    .local_anchor1(v3(joint.origin))
                    .local_anchor2(Vec3::ZERO)
                    .contacts_enabled(false);
                if cfg.physics.joint_limits {
                    jb = jb.limits(joint.limits);
                }
                joints.push(world.insert_impulse_joint(parent, body, jb));
                // Collision capsules along the thigh and the calf.
                let tip = if j == 1 {
                    Some(v3(leg.joints[2].origin))
                } else if j == 2 {
                    Some(v3(leg.foot))
                } else {
                    None
                };
                if let (Some(r), Some(tip)) = (link.capsule_radius, tip) {
                    // Keep the capsule clear of the foot so that only the foot or wheel touches
                    // the ground in normal stance.
                    let end = if j == 2 {
                        tip * (1.0 - (foot_radius + 0.01) / tip.length().max(1e-6))
                    } else {
                        tip
                    };
                    let h = world.insert_collider(
                        ColliderBuilder::capsule_from_endpoints(Vec3::ZERO, end, r)
                            .density(0.0)
                            .friction(0.8)
                            .collision_groups(robot_groups),
                        Some(body),
                    );
                    if j == 1 {
                        thigh_collider = Some(h);
                    } else {
                        calf_collider = Some(h);
                    }
                }
                links[j] = body;
                parent = body;
            }
            let calf = links[2];
            let foot_collider;
            let wheel = match feet {
                Feet::Plain => {
                    foot_collider = Some(
                        world.insert_collider(
                            ColliderBuilder::ball(foot_radius)
                                .translation(foot_in_calf[i])
                                .density(0.0)
                                .friction(foot_friction)
                                .collision_groups(robot_groups),
                            Some(calf),
                        ),
                    );
                    None
                }
                Feet::Wheels(angles) => {
                    let w = &cfg.wheel;
                    // Disc inertia: about the axle m r^2 / 2, about a diameter m r^2 / 4 + m w^2 / 12.
                    let ia = 0.5 * w.mass * w.radius * w.radius;
                    let id =
                        0.25 * w.mass * w.radius * w.radius + w.mass * w.width * w.width / 12.0;
                    let calf_rot = leg_rotations(leg, &leg.default_q)[2];
                    // Principal frame of the wheel in the calf frame: x rolling, y axle, z up.
                    let principal = calf_rot.inverse() * wheel_frame(leg, angles.0[i]);
                    let wheel_pose = poses[2] * Pose::from_translation(foot_in_calf[i]);
                    let body = world.insert_body(
                        RigidBodyBuilder::dynamic()
                            .pose(wheel_pose)
                            .can_sleep(false)
                            .additional_mass_properties(
                                MassProperties::with_principal_inertia_frame(
                                    Vec3::ZERO,
                                    w.mass,
                                    Vec3::new(id, ia, id),
                                    principal,
                                ),
                            ),
                    );
                    mass += w.mass;
                    // A sphere is the wheel's contact shape: one clean contact point, and the
                    // revolute joint makes it roll only about its axle, so sideways motion must
                    // slide against friction exactly as a thin wheel's does.
                    foot_collider = Some(
                        world.insert_collider(
                            ColliderBuilder::ball(foot_radius)
                                .density(0.0)
                                .friction(foot_friction)
                                .collision_groups(robot_groups),
                            Some(body),
                        ),
                    );
                    let jb = RevoluteJointBuilder::new(axle_in_calf[i])
                        .local_anchor1(foot_in_calf[i])
                        .local_anchor2(Vec3::ZERO)
                        .contacts_enabled(false)
                        .motor_model(MotorModel::ForceBased)
                        .motor_velocity(0.0, w.damping);
                    joints.push(world.insert_impulse_joint(calf, body, jb));
                    Some(body)
                }
            };
            legs.push(LegHandles {
                links,
                wheel,
                axle_in_calf: axle_in_calf[i],
                thigh_collider,
                calf_collider,
                foot_collider: foot_collider.expect("every leg has a foot collider"),
            });
        }
        let legs: [LegHandles; 4] = legs
            .try_into()
            .unwrap_or_else(|_| unreachable!("four legs"));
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
