//! A robot in a rapier world: building it from a description, a design and a config, the
//! joint PD controller, stepping, reading its state, and resetting it. [`Robot`] is the robot
//! in a world it may share; [`RobotWorld`] is one robot alone in its own world.
//!
//! Bodies: the trunk, and per leg a hip, thigh and calf link, each on an impulse revolute
//! joint, plus (with wheels) a wheel body on a free revolute joint at the roller support.
//! Impulse joints are used rather than reduced-coordinate multibodies: 4.6x cheaper per
//! physics step here (63.5 against 294 us with rapier 0.36, measured again in session 24,
//! docs/results.md), and they do not damp the wheel spin (rapier's multibodies damp every
//! angular dof by default). Link frames follow the URDF: a child's frame sits at its joint and
//! equals its parent's at zero joint angle, so a joint angle is the rotation of the child
//! relative to the parent about the joint axis.
//!
//! The PD torque of paper eq. 4 is computed explicitly at every physics step and applied as an
//! equal and opposite pair of torques on child and parent, so the torque used for the cost of
//! transport is exactly the torque the simulator applied.

use rapier3d::prelude::*;

use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::{Leg, RobotDescription};

pub type Vec3 = Vector;
pub type Quat = Rotation;

/// Collision group of the ground.
const GROUND_GROUP: Group = Group::GROUP_1;
/// Collision group of every robot collider: robots touch the ground and nothing else.
const ROBOT_GROUP: Group = Group::GROUP_2;

/// The body a ground contact is reported for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    Trunk,
    Thigh(usize),
    Calf(usize),
    /// A wheel or a plain foot.
    Foot(usize),
}

/// Joint angles, velocities and torques in the canonical order: leg-major (FR, FL, RR, RL),
/// then hip, thigh, calf.
pub const NUM_JOINTS: usize = 12;

/// Measured ground contact of one collider during the last physics step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Magnitude of the contact force (N), summed over the manifold.
    pub force: f32,
}

/// What one policy step of the robot did, accumulated over its physics substeps.
#[derive(Clone, Debug, Default)]
pub struct SubstepStats {
    /// Mean over the substeps of |tau|^2 (N^2 m^2), the numerator of eq. 7.
    pub torque_sq: f32,
    /// Mean over the substeps of the applied torque vector.
    pub torque_mean: [f32; NUM_JOINTS],
    /// Mean mechanical power |tau . qdot| summed over joints (W).
    pub mech_power: f32,
    /// Horizontal distance (m) that wheels in contact covered by rolling, summed over wheels.
    pub roll_distance: f32,
    /// Horizontal distance (m) that contact points slid over the ground, summed over feet.
    pub slip_distance: f32,
}

/// The full rigid-body state of the robot's root, in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseState {
    pub position: Vec3,
    pub rotation: Quat,
    pub linvel: Vec3,
    pub angvel: Vec3,
}

struct LegHandles {
    links: [RigidBodyHandle; 3],
    wheel: Option<RigidBodyHandle>,
    /// Wheel axle in the calf frame.
    axle_in_calf: Vec3,
    thigh_collider: Option<ColliderHandle>,
    calf_collider: Option<ColliderHandle>,
    foot_collider: ColliderHandle,
}

/// One robot's bodies, joints and colliders in a rapier world, and its controller.
///
/// A `Robot` does not own the world it lives in: every method that reads or moves the robot
/// takes that world, so several robots can share one [`PhysicsWorld`] (see [`RobotGroup`]) and
/// one robot can have one to itself ([`RobotWorld`]). Robots only collide with the ground, so
/// robots sharing a world pass through each other.
pub struct Robot {
    ground: ColliderHandle,
    /// The robot's impulse joints (legs and wheel axles).
    joints: Vec<ImpulseJointHandle>,
    trunk: RigidBodyHandle,
    trunk_collider: ColliderHandle,
    legs: [LegHandles; 4],
    leg_specs: [Leg; 4],
    /// Joint axes (in the parent frame) in canonical order.
    axes: [Vec3; NUM_JOINTS],
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    effort: [f32; NUM_JOINTS],
    default_q: [f32; NUM_JOINTS],
    decimation: usize,
    dt: f32,
    mass: f32,
    gravity: f32,
    foot_radius: f32,
    has_wheels: bool,
    /// Torque applied in the last physics step.
    last_torque: [f32; NUM_JOINTS],
    /// Trunk height of the default pose standing on flat ground.
    nominal_height: f32,
    /// Wheel centre (or foot centre) in the calf frame.
    foot_in_calf: [Vec3; 4],
}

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

    /// Total mass of the robot (kg), the m of eq. 7.
    pub fn mass(&self) -> f32 {
        self.mass
    }

    pub fn gravity(&self) -> f32 {
        self.gravity
    }

    /// Trunk height of the default pose on flat ground (m).
    pub fn nominal_height(&self) -> f32 {
        self.nominal_height
    }

    pub fn default_q(&self) -> &[f32; NUM_JOINTS] {
        &self.default_q
    }

    pub fn has_wheels(&self) -> bool {
        self.has_wheels
    }

    pub fn physics_dt(&self) -> f32 {
        self.dt
    }

    pub fn decimation(&self) -> usize {
        self.decimation
    }

    /// Joint position limits in canonical order.
    pub fn joint_limits(&self) -> [[f32; 2]; NUM_JOINTS] {
        let mut l = [[0.0; 2]; NUM_JOINTS];
        for (i, leg) in self.leg_specs.iter().enumerate() {
            for j in 0..3 {
                l[3 * i + j] = leg.joints[j].limits;
            }
        }
        l
    }

    /// Torque limits in canonical order.
    pub fn torque_limits(&self) -> &[f32; NUM_JOINTS] {
        &self.effort
    }

    pub fn base(&self, world: &PhysicsWorld) -> BaseState {
        let b = &world.bodies[self.trunk];
        BaseState {
            position: b.translation(),
            rotation: *b.rotation(),
            linvel: b.linvel(),
            angvel: b.angvel(),
        }
    }

    /// Joint angles and velocities in canonical order.
    pub fn joint_state(
        &self,
        world: &PhysicsWorld,
        q: &mut [f32; NUM_JOINTS],
        qd: &mut [f32; NUM_JOINTS],
    ) {
        let bodies = &world.bodies;
        for (i, leg) in self.legs.iter().enumerate() {
            let mut parent = &bodies[self.trunk];
            for j in 0..3 {
                let child = &bodies[leg.links[j]];
                let k = 3 * i + j;
                let axis = self.axes[k];
                let rel = parent.rotation().inverse() * *child.rotation();
                let s = Vec3::new(rel.x, rel.y, rel.z).dot(axis);
                q[k] = wrap_angle(2.0 * s.atan2(rel.w));
                let axis_w = *parent.rotation() * axis;
                qd[k] = (child.angvel() - parent.angvel()).dot(axis_w);
                parent = child;
            }
        }
    }

    /// Torque applied by the controller in the last physics step, canonical order.
    pub fn last_torque(&self) -> &[f32; NUM_JOINTS] {
        &self.last_torque
    }

    /// Runs one policy step: `decimation` physics steps, each with the PD torque of eq. 4
    /// towards `q_target`, clipped to the torque limits, evaluated from the state at the start
    /// of the physics step and applied as torques. The recorded torque is exactly the applied
    /// one.
    ///
    /// The PD law is explicit on purpose: rapier's implicit joint motors would be stabler at
    /// high kd, but the torque they report (the motor impulse) did not match eq. 4 at a static
    /// equilibrium, and the cost of transport must use the torque really applied. Explicit PD
    /// at dt = 5 ms is stable while kd * dt stays below the lightest link's inertia about its
    /// joint (about 0.005 kg m^2 for the calf with its wheel): the default kd = 1 is.
    pub fn step(&mut self, world: &mut PhysicsWorld, q_target: &[f32; NUM_JOINTS]) -> SubstepStats {
        let mut stats = SubstepStats::default();
        for _ in 0..self.decimation {
            self.apply_pd(world, q_target, &mut stats);
            world.step();
            self.after_physics_step(world, &mut stats);
        }
        stats
    }

    /// The first half of one physics step of [`Self::step`]: the PD torque towards `q_target`
    /// from the current state, applied, and added to `stats` (weighted for a policy step of
    /// `decimation` physics steps). The world is stepped next, then
    /// [`Self::after_physics_step`] is called; [`RobotGroup`] does the same for many robots
    /// around one world step.
    pub fn apply_pd(
        &mut self,
        world: &mut PhysicsWorld,
        q_target: &[f32; NUM_JOINTS],
        stats: &mut SubstepStats,
    ) {
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        let n = self.decimation as f32;
        self.joint_state(world, &mut q, &mut qd);
        let mut tau = [0.0f32; NUM_JOINTS];
        for k in 0..NUM_JOINTS {
            let t = self.kp[k] * (q_target[k] - q[k]) - self.kd[k] * qd[k];
            tau[k] = t.clamp(-self.effort[k], self.effort[k]);
            stats.torque_sq += tau[k] * tau[k] / n;
            stats.torque_mean[k] += tau[k] / n;
            stats.mech_power += (tau[k] * qd[k]).abs() / n;
        }
        self.apply_torques(world, &tau);
        self.last_torque = tau;
    }

    /// Runs one policy step with the given joint torques held (no PD): for tests and
    /// open-loop experiments.
    pub fn step_with_torques(&mut self, world: &mut PhysicsWorld, tau: &[f32; NUM_JOINTS]) {
        for _ in 0..self.decimation {
            self.apply_torques(world, tau);
            self.last_torque = *tau;
            world.step();
        }
    }

    fn apply_torques(&self, world: &mut PhysicsWorld, tau: &[f32; NUM_JOINTS]) {
        let bodies = &mut world.bodies;
        bodies[self.trunk].reset_torques(false);
        for leg in &self.legs {
            for h in leg.links {
                bodies[h].reset_torques(false);
            }
        }
        for (i, leg) in self.legs.iter().enumerate() {
            let mut parent = self.trunk;
            for j in 0..3 {
                let k = 3 * i + j;
                let axis_w = *bodies[parent].rotation() * self.axes[k];
                let t = axis_w * tau[k];
                bodies[leg.links[j]].add_torque(t, false);
                bodies[parent].add_torque(-t, false);
                parent = leg.links[j];
            }
        }
    }

    /// The second half of one physics step of [`Self::step`]: adds the rolling and sliding
    /// distance of the feet in ground contact during the step just taken to `stats`.
    pub fn after_physics_step(&self, world: &PhysicsWorld, stats: &mut SubstepStats) {
        let bodies = &world.bodies;
        for (i, leg) in self.legs.iter().enumerate() {
            if !self.in_contact(world, leg.foot_collider) {
                continue;
            }
            let calf = &bodies[leg.links[2]];
            let (v_center, omega) = match leg.wheel {
                Some(w) => {
                    let wb = &bodies[w];
                    (wb.linvel(), wb.angvel())
                }
                None => {
                    let c = calf.position().transform_point(self.foot_in_calf[i]);
                    (calf.velocity_at_point(c), calf.angvel())
                }
            };
            // Velocity of the material point touching the ground.
            let r = Vec3::new(0.0, 0.0, -self.foot_radius);
            let v_contact = v_center + omega.cross(r);
            stats.slip_distance += Vec3::new(v_contact.x, v_contact.y, 0.0).length() * self.dt;
            if let Some(w) = leg.wheel {
                let axle_w = *calf.rotation() * leg.axle_in_calf;
                let spin = (bodies[w].angvel() - calf.angvel()).dot(axle_w);
                stats.roll_distance += spin.abs() * self.foot_radius * self.dt;
            }
        }
    }

    fn in_contact(&self, world: &PhysicsWorld, collider: ColliderHandle) -> bool {
        world
            .contact_pair(self.ground, collider)
            .is_some_and(|p| p.has_any_active_contact())
    }

    /// Ground contact force (N) on one body during the last physics step.
    pub fn contact_force(&self, world: &PhysicsWorld, kind: BodyKind) -> f32 {
        let h = match kind {
            BodyKind::Trunk => Some(self.trunk_collider),
            BodyKind::Thigh(i) => self.legs[i].thigh_collider,
            BodyKind::Calf(i) => self.legs[i].calf_collider,
            BodyKind::Foot(i) => Some(self.legs[i].foot_collider),
        };
        let Some(h) = h else { return 0.0 };
        match world.contact_pair(self.ground, h) {
            Some(p) if p.has_any_active_contact() => p.total_impulse_magnitude() / self.dt,
            _ => 0.0,
        }
    }

    /// World position of each foot (wheel centre or foot sphere centre), FR, FL, RR, RL.
    pub fn foot_positions(&self, world: &PhysicsWorld) -> [Vec3; 4] {
        let bodies = &world.bodies;
        std::array::from_fn(|i| {
            bodies[self.legs[i].links[2]]
                .position()
                .transform_point(self.foot_in_calf[i])
        })
    }

    /// World position of each thigh joint (the "hip" of the virtual leg), FR, FL, RR, RL.
    pub fn hip_positions(&self, world: &PhysicsWorld) -> [Vec3; 4] {
        let bodies = &world.bodies;
        std::array::from_fn(|i| bodies[self.legs[i].links[1]].translation())
    }

    /// World pose of every link (trunk, then per leg hip, thigh, calf, wheel if any), for
    /// replays and drawings.
    pub fn link_poses(&self, world: &PhysicsWorld) -> Vec<Pose> {
        let bodies = &world.bodies;
        let mut v = vec![*bodies[self.trunk].position()];
        for leg in &self.legs {
            for h in leg.links {
                v.push(*bodies[h].position());
            }
            if let Some(w) = leg.wheel {
                v.push(*bodies[w].position());
            }
        }
        v
    }

    /// Wheel spin relative to the calf about the axle (rad/s), zero for plain feet.
    pub fn wheel_spin(&self, world: &PhysicsWorld, i: usize) -> f32 {
        let bodies = &world.bodies;
        let leg = &self.legs[i];
        match leg.wheel {
            Some(w) => {
                let calf = &bodies[leg.links[2]];
                let axle_w = *calf.rotation() * leg.axle_in_calf;
                (bodies[w].angvel() - calf.angvel()).dot(axle_w)
            }
            None => 0.0,
        }
    }

    /// World rolling direction of each wheel (unit, horizontal part of axle x up), for
    /// analyses; `None` for plain feet.
    pub fn wheel_rolling_dir(&self, world: &PhysicsWorld, i: usize) -> Option<Vec3> {
        let leg = &self.legs[i];
        leg.wheel?;
        let calf = &world.bodies[leg.links[2]];
        let axle = *calf.rotation() * leg.axle_in_calf;
        Some(axle.cross(Vec3::Z).normalize_or_zero())
    }

    /// Places the robot: trunk pose, joint angles, and a rigid-body velocity (linear at the
    /// trunk origin, angular) given to every link; wheels spin to roll without slipping along
    /// their rolling direction. Clears all applied torques.
    pub fn reset(
        &mut self,
        world: &mut PhysicsWorld,
        base_pos: Vec3,
        base_rot: Quat,
        q: &[f32; NUM_JOINTS],
        linvel: Vec3,
        angvel: Vec3,
    ) {
        let trunk_pose = Pose::from_parts(base_pos, base_rot);
        let set = |b: &mut RigidBody, pose: Pose| {
            b.set_position(pose, true);
            let v = linvel + angvel.cross(pose.translation - base_pos);
            b.set_linvel(v, true);
            b.set_angvel(angvel, true);
            b.reset_torques(true);
            b.reset_forces(true);
        };
        set(&mut world.bodies[self.trunk], trunk_pose);
        for (i, leg) in self.leg_specs.iter().enumerate() {
            let qi = [q[3 * i], q[3 * i + 1], q[3 * i + 2]];
            let poses = leg_poses(&trunk_pose, leg, &qi);
            let handles = &self.legs[i];
            for j in 0..3 {
                set(&mut world.bodies[handles.links[j]], poses[j]);
            }
            if let Some(w) = handles.wheel {
                let center = poses[2].transform_point(self.foot_in_calf[i]);
                let pose = Pose::from_parts(center, poses[2].rotation);
                let axle = poses[2].rotation * handles.axle_in_calf;
                let b = &mut world.bodies[w];
                set(b, pose);
                // Roll without slipping: omega = axle * (v . rolling_dir) / r.
                let v = linvel + angvel.cross(center - base_pos);
                let roll_dir = axle.cross(Vec3::Z);
                let spin = v.dot(roll_dir) / self.foot_radius;
                b.set_angvel(angvel + axle * spin, true);
            }
        }
        self.last_torque = [0.0; NUM_JOINTS];
    }

    /// Shoves the whole robot: adds `dv` (m/s, world frame) to the linear velocity of every
    /// body, as an impulse through its center of mass would. The joints see no relative motion;
    /// the wheels keep their spin, so they slip until friction catches up with the new speed.
    pub fn push(&self, world: &mut PhysicsWorld, dv: Vec3) {
        let mut add = |h: RigidBodyHandle| {
            let b = &mut world.bodies[h];
            let v = b.linvel() + dv;
            b.set_linvel(v, true);
        };
        add(self.trunk);
        for leg in &self.legs {
            for &h in &leg.links {
                add(h);
            }
            if let Some(w) = leg.wheel {
                add(w);
            }
        }
    }

    /// Height at which the trunk must be placed for the lowest foot to touch the ground, for the
    /// given base orientation and joint angles.
    pub fn standing_height(&self, base_rot: Quat, q: &[f32; NUM_JOINTS]) -> f32 {
        lowest_foot_clearance(
            &self.leg_specs,
            &self.foot_in_calf,
            self.foot_radius,
            base_rot,
            q,
        )
    }

    /// Largest distance (m) between the two anchor points of any joint: how far the impulse
    /// joints have drifted apart. Near zero for a healthy simulation.
    pub fn max_joint_separation(&self, world: &PhysicsWorld) -> f32 {
        let bodies = &world.bodies;
        self.joints
            .iter()
            .filter_map(|&h| world.impulse_joints.get(h))
            .map(|j| {
                let a = bodies[j.body1()]
                    .position()
                    .transform_point(j.data.local_frame1.translation);
                let b = bodies[j.body2()]
                    .position()
                    .transform_point(j.data.local_frame2.translation);
                (a - b).length()
            })
            .fold(0.0, f32::max)
    }
}

/// One robot alone in its own rapier world: the simulator's unit for tests, evaluations and
/// [`crate::SkateEnv`]. It has [`Robot`]'s methods without the world argument.
pub struct RobotWorld {
    world: PhysicsWorld,
    robot: Robot,
}

impl RobotWorld {
    /// Builds the robot standing in its default pose with its feet on the ground.
    pub fn new(desc: &RobotDescription, cfg: &SimConfig, feet: Feet) -> Result<Self, SimError> {
        let (mut world, ground) = new_physics_world(cfg)?;
        let robot = Robot::insert(&mut world, ground, desc, cfg, feet)?;
        Ok(RobotWorld { world, robot })
    }

    /// The robot, for what does not need the world (mass, limits, default pose, ...).
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    pub fn mass(&self) -> f32 {
        self.robot.mass()
    }

    pub fn gravity(&self) -> f32 {
        self.robot.gravity()
    }

    pub fn nominal_height(&self) -> f32 {
        self.robot.nominal_height()
    }

    pub fn default_q(&self) -> &[f32; NUM_JOINTS] {
        self.robot.default_q()
    }

    pub fn has_wheels(&self) -> bool {
        self.robot.has_wheels()
    }

    pub fn physics_dt(&self) -> f32 {
        self.robot.physics_dt()
    }

    pub fn decimation(&self) -> usize {
        self.robot.decimation()
    }

    pub fn joint_limits(&self) -> [[f32; 2]; NUM_JOINTS] {
        self.robot.joint_limits()
    }

    pub fn torque_limits(&self) -> &[f32; NUM_JOINTS] {
        self.robot.torque_limits()
    }

    pub fn base(&self) -> BaseState {
        self.robot.base(&self.world)
    }

    pub fn joint_state(&self, q: &mut [f32; NUM_JOINTS], qd: &mut [f32; NUM_JOINTS]) {
        self.robot.joint_state(&self.world, q, qd)
    }

    pub fn last_torque(&self) -> &[f32; NUM_JOINTS] {
        self.robot.last_torque()
    }

    /// See [`Robot::step`].
    pub fn step(&mut self, q_target: &[f32; NUM_JOINTS]) -> SubstepStats {
        self.robot.step(&mut self.world, q_target)
    }

    pub fn step_with_torques(&mut self, tau: &[f32; NUM_JOINTS]) {
        self.robot.step_with_torques(&mut self.world, tau)
    }

    pub fn contact_force(&self, kind: BodyKind) -> f32 {
        self.robot.contact_force(&self.world, kind)
    }

    pub fn foot_positions(&self) -> [Vec3; 4] {
        self.robot.foot_positions(&self.world)
    }

    pub fn hip_positions(&self) -> [Vec3; 4] {
        self.robot.hip_positions(&self.world)
    }

    pub fn link_poses(&self) -> Vec<Pose> {
        self.robot.link_poses(&self.world)
    }

    pub fn wheel_spin(&self, i: usize) -> f32 {
        self.robot.wheel_spin(&self.world, i)
    }

    pub fn wheel_rolling_dir(&self, i: usize) -> Option<Vec3> {
        self.robot.wheel_rolling_dir(&self.world, i)
    }

    /// See [`Robot::reset`].
    pub fn reset(
        &mut self,
        base_pos: Vec3,
        base_rot: Quat,
        q: &[f32; NUM_JOINTS],
        linvel: Vec3,
        angvel: Vec3,
    ) {
        self.robot
            .reset(&mut self.world, base_pos, base_rot, q, linvel, angvel)
    }

    pub fn push(&mut self, dv: Vec3) {
        self.robot.push(&mut self.world, dv)
    }

    pub fn standing_height(&self, base_rot: Quat, q: &[f32; NUM_JOINTS]) -> f32 {
        self.robot.standing_height(base_rot, q)
    }

    pub fn max_joint_separation(&self) -> f32 {
        self.robot.max_joint_separation(&self.world)
    }

    /// The complete physical state (rapier world and the controller's last torque) as bytes,
    /// for checkpoints: restoring it continues the simulation bit for bit.
    pub fn snapshot(&self) -> Result<Vec<u8>, SimError> {
        postcard::to_allocvec(&(&self.world, &self.robot.last_torque))
            .map_err(|e| SimError::Snapshot(e.to_string()))
    }

    /// Restores a [`Self::snapshot`] of a world built from the same description, config and
    /// design (the handles must match; a snapshot of another robot is rejected).
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let (world, last_torque): (PhysicsWorld, [f32; NUM_JOINTS]) =
            postcard::from_bytes(bytes).map_err(|e| SimError::Snapshot(e.to_string()))?;
        if world.bodies.len() != self.world.bodies.len()
            || world.colliders.len() != self.world.colliders.len()
            || world.bodies.get(self.robot.trunk).is_none()
        {
            return Err(SimError::Snapshot(
                "the snapshot is of a different robot".into(),
            ));
        }
        self.world = world;
        self.robot.last_torque = last_torque;
        Ok(())
    }

    /// Mutable access to the rapier world, for tests that need to poke at it.
    pub fn physics_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.world
    }

    pub fn physics(&self) -> &PhysicsWorld {
        &self.world
    }
}

/// Several robots sharing one rapier world, stepped together: one world step per physics step
/// for all of them, so rapier solves their joints side by side (its solver fills SIMD lanes
/// with same-colour joints only when a colour holds many joints, which one robot never does).
///
/// Robots collide only with the ground, so they pass through each other. A robot's trajectory
/// depends on its world-mates through the solver's ordering (bitwise, not physically), so a
/// run is reproducible for a fixed grouping.
pub struct RobotGroup {
    world: PhysicsWorld,
    ground: ColliderHandle,
    /// The configuration the world was built with; every robot added uses it, so all of them
    /// share its physics step and decimation.
    cfg: SimConfig,
    robots: Vec<Robot>,
}

impl RobotGroup {
    /// An empty group: a world with the ground of `cfg`.
    pub fn new(cfg: &SimConfig) -> Result<Self, SimError> {
        let (world, ground) = new_physics_world(cfg)?;
        Ok(RobotGroup {
            world,
            ground,
            cfg: cfg.clone(),
            robots: Vec::new(),
        })
    }

    /// Adds a robot standing at the origin in its default pose, built with the group's
    /// configuration; returns its index.
    pub fn add(&mut self, desc: &RobotDescription, feet: Feet) -> Result<usize, SimError> {
        let r = Robot::insert(&mut self.world, self.ground, desc, &self.cfg, feet)?;
        self.robots.push(r);
        Ok(self.robots.len() - 1)
    }

    pub fn len(&self) -> usize {
        self.robots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    pub fn robot(&self, i: usize) -> &Robot {
        &self.robots[i]
    }

    /// The shared world and the robots in it, for reading and resetting one robot.
    pub fn parts_mut(&mut self) -> (&mut PhysicsWorld, &mut [Robot]) {
        (&mut self.world, &mut self.robots)
    }

    pub fn physics(&self) -> &PhysicsWorld {
        &self.world
    }

    /// One policy step for every robot: robot i's PD towards `targets[i]`, `decimation`
    /// world steps; its stats land in `stats[i]` (overwritten).
    pub fn step(&mut self, targets: &[[f32; NUM_JOINTS]], stats: &mut [SubstepStats]) {
        assert_eq!(targets.len(), self.robots.len(), "one target per robot");
        assert_eq!(stats.len(), self.robots.len(), "one stats slot per robot");
        stats.iter_mut().for_each(|s| *s = SubstepStats::default());
        for _ in 0..self.cfg.physics.decimation {
            for ((r, t), s) in self.robots.iter_mut().zip(targets).zip(stats.iter_mut()) {
                r.apply_pd(&mut self.world, t, s);
            }
            self.world.step();
            for (r, s) in self.robots.iter().zip(stats.iter_mut()) {
                r.after_physics_step(&self.world, s);
            }
        }
    }
}

/// How far below the trunk origin the lowest foot reaches (its sphere's bottom), for a trunk
/// at the origin with orientation `base_rot` and joint angles `q`: the trunk height at which
/// that foot just touches flat ground.
fn lowest_foot_clearance(
    legs: &[Leg; 4],
    foot_in_calf: &[Vec3; 4],
    foot_radius: f32,
    base_rot: Quat,
    q: &[f32; NUM_JOINTS],
) -> f32 {
    let trunk_pose = Pose::from_rotation(base_rot);
    let mut lowest = f32::MAX;
    for (i, leg) in legs.iter().enumerate() {
        let qi = [q[3 * i], q[3 * i + 1], q[3 * i + 2]];
        let poses = leg_poses(&trunk_pose, leg, &qi);
        lowest = lowest.min(poses[2].transform_point(foot_in_calf[i]).z - foot_radius);
    }
    -lowest
}

/// The wheel's frame in the body frame of the default pose: x rolling direction, y axle.
///
/// At psi = 0 the axle is the calf's pitch axis (the knee axis, tilted by the default hip
/// abduction): the P configuration of the paper, whose rolling direction stays in the leg's
/// sagittal plane whatever the hip, thigh and knee do. A design angle psi yaws that frame
/// about the body z-axis, so in the default pose the rolling direction deviates by exactly psi
/// from the body x-axis, and the wheel keeps the leg's camber.
fn wheel_frame(leg: &Leg, psi: f32) -> Quat {
    Quat::from_rotation_z(psi) * Quat::from_axis_angle(v3(leg.joints[0].axis), leg.default_q[0])
}

/// Rotations of hip, thigh and calf relative to the trunk for joint angles `q`.
fn leg_rotations(leg: &Leg, q: &[f32; 3]) -> [Quat; 3] {
    let mut r = Quat::IDENTITY;
    std::array::from_fn(|j| {
        r *= Quat::from_axis_angle(v3(leg.joints[j].axis), q[j]);
        r
    })
}

/// World poses of hip, thigh and calf given the trunk pose and joint angles.
fn leg_poses(trunk: &Pose, leg: &Leg, q: &[f32; 3]) -> [Pose; 3] {
    let mut parent = *trunk;
    std::array::from_fn(|j| {
        let jt = &leg.joints[j];
        let p = parent * Pose::from_parts(v3(jt.origin), Quat::from_axis_angle(v3(jt.axis), q[j]));
        parent = p;
        p
    })
}

fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f32::consts::PI {
        a -= two_pi;
    } else if a < -std::f32::consts::PI {
        a += two_pi;
    }
    a
}
