//! [`RobotWorld`]: one robot alone in its own rapier world, with [`Robot`]'s methods without
//! the world argument.

use rapier3d::prelude::*;

use super::build::new_physics_world;
use super::robot::Robot;
use super::types::{BaseState, BodyKind, NUM_JOINTS, Quat, SubstepStats, Vec3};
use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::RobotDescription;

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
