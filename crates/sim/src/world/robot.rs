//! [`Robot`]: one robot's handles in a rapier world it may share, its PD controller, its
//! state and its reset.

use rapier3d::prelude::*;

use super::kinematics::{leg_poses, lowest_foot_clearance, wrap_angle};
use super::types::{BaseState, BodyKind, NUM_JOINTS, Quat, SubstepStats, Vec3};
use crate::robot::Leg;

pub(super) struct LegHandles {
    pub(super) links: [RigidBodyHandle; 3],
    pub(super) wheel: Option<RigidBodyHandle>,
    /// Wheel axle in the calf frame.
    pub(super) axle_in_calf: Vec3,
    pub(super) thigh_collider: Option<ColliderHandle>,
    pub(super) calf_collider: Option<ColliderHandle>,
    pub(super) foot_collider: ColliderHandle,
}

/// One robot's bodies, joints and colliders in a rapier world, and its controller.
///
/// A `Robot` does not own the world it lives in: every method that reads or moves the robot
/// takes that world, so several robots can share one [`PhysicsWorld`] (see [`super::RobotGroup`]) and
/// one robot can have one to itself ([`super::RobotWorld`]). Robots only collide with the ground, so
/// robots sharing a world pass through each other.
pub struct Robot {
    pub(super) ground: ColliderHandle,
    /// The robot's impulse joints (legs and wheel axles).
    pub(super) joints: Vec<ImpulseJointHandle>,
    pub(super) trunk: RigidBodyHandle,
    pub(super) trunk_collider: ColliderHandle,
    pub(super) legs: [LegHandles; 4],
    pub(super) leg_specs: [Leg; 4],
    /// Joint axes (in the parent frame) in canonical order.
    pub(super) axes: [Vec3; NUM_JOINTS],
    pub(super) kp: [f32; NUM_JOINTS],
    pub(super) kd: [f32; NUM_JOINTS],
    pub(super) effort: [f32; NUM_JOINTS],
    pub(super) default_q: [f32; NUM_JOINTS],
    pub(super) decimation: usize,
    pub(super) dt: f32,
    pub(super) mass: f32,
    pub(super) gravity: f32,
    pub(super) foot_radius: f32,
    pub(super) has_wheels: bool,
    /// Torque applied in the last physics step.
    pub(super) last_torque: [f32; NUM_JOINTS],
    /// Trunk height of the default pose standing on flat ground.
    pub(super) nominal_height: f32,
    /// Wheel centre (or foot centre) in the calf frame.
    pub(super) foot_in_calf: [Vec3; 4],
}

impl Robot {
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
    /// [`Self::after_physics_step`] is called; [`super::RobotGroup`] does the same for many robots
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
