//! The plain data the world speaks in: vectors, body kinds, contact and state records.

use rapier3d::prelude::*;

pub type Vec3 = Vector;
pub type Quat = Rotation;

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
