//! A robot in a rapier world: building it from a description, a design and a config, the
//! joint PD controller, stepping, reading its state, and resetting it. [`Robot`] is the robot
//! in a world it may share; [`RobotWorld`] is one robot alone in its own world.
//!
//! Bodies: the trunk, and per leg a hip, thigh and calf link, each on an impulse revolute
//! joint, plus (with wheels) a wheel body on a free revolute joint at the roller support.
//! Impulse joints are used rather than reduced-coordinate multibodies: 4.6x cheaper per
//! physics step here (63.5 against 294 us with rapier 0.36, docs/benchmarks.md), and they do not damp the wheel spin (rapier's multibodies damp every
//! angular dof by default). Link frames follow the URDF: a child's frame sits at its joint and
//! equals its parent's at zero joint angle, so a joint angle is the rotation of the child
//! relative to the parent about the joint axis.
//!
//! The PD torque of paper eq. 4 is computed explicitly at every physics step and applied as an
//! equal and opposite pair of torques on child and parent, so the torque used for the cost of
//! transport is exactly the torque the simulator applied.

mod build;
mod group;
mod kinematics;
mod robot;
mod robot_world;
mod types;

pub use build::new_physics_world;
pub use group::RobotGroup;
pub use robot::Robot;
pub use robot_world::RobotWorld;
pub use types::{BaseState, BodyKind, Contact, NUM_JOINTS, Quat, SubstepStats, Vec3};
