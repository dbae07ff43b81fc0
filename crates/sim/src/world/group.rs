//! [`RobotGroup`]: several robots sharing one rapier world, stepped together.

use rapier3d::prelude::*;

use super::build::new_physics_world;
use super::robot::Robot;
use super::types::{NUM_JOINTS, SubstepStats};
use crate::config::SimConfig;
use crate::design::Feet;
use crate::error::SimError;
use crate::robot::RobotDescription;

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
