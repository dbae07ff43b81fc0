//! Configuration of the physics, the joint controller and the feet. Every field has a default
//! that the physics tests were tuned and checked with; a TOML file overrides any of them.

use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// Rigid-body solver settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics step (s). 200 Hz as in legged_gym.
    pub dt: f32,
    /// Physics steps per policy step: 4 gives the paper's 50 Hz policy.
    pub decimation: usize,
    /// Gravity magnitude (m/s^2), pointing -z.
    pub gravity: f32,
    /// rapier's outer solver iterations (substeps) per step.
    ///
    /// Measured with the physics tests (`tests/physics.rs`) and instruction counts of one
    /// robot (`valgrind --tool=callgrind sim-bench --envs 1`): 4 substeps x 2 PGS passes all
    /// five tests at 2.25 G instructions; 2 x 3 with 2 stabilization iterations passes them
    /// at 1.63 G (1.38x faster; the P configuration's abduction stroke leaks 0.020 m/s, against
    /// 0.018 at 4 x 2 and a limit of 0.05). Cheaper settings fail: 3 x 2 and 2 x 2 lose the
    /// launched robot's speed and let it slide sideways, 4 x 1 lets it sag, 2 x 3 with one
    /// stabilization iteration leaks 0.045 m/s on the P configuration, and warm-starting the
    /// joints changes nothing measurable.
    pub solver_iterations: usize,
    /// rapier's inner PGS iterations per solver iteration. Two or more are needed for four
    /// plain feet to share the load (with one, a foot lifts and the robot creeps sideways).
    pub pgs_iterations: usize,
    /// Contact constraint stiffness (natural frequency, Hz). rapier's default (30) lets a 50 g
    /// wheel sink 3-6 mm into the ground; 240 Hz and above keep it under a millimetre.
    pub contact_natural_frequency: f32,
    /// Contact constraint damping ratio.
    pub contact_damping_ratio: f32,
    /// Ground friction coefficient (combined with each collider's by the average rule).
    pub ground_friction: f32,
    /// rapier's stabilization (position-correction) iterations per solver iteration (see
    /// `solver_iterations`).
    pub stabilization_iterations: usize,
    /// Warm-start the joint constraints from the previous step's impulses (rapier: off by
    /// default).
    pub warmstart_joints: bool,
    /// Enforce the joint position limits of the description as hard-stop constraints. Off by
    /// default: they cost 40 % of a physics step, and the joint-limit penalty of Table II keeps
    /// policies inside the soft limits anyway (the torque limits bound what PD can do).
    pub joint_limits: bool,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 0.005,
            decimation: 4,
            gravity: 9.81,
            solver_iterations: 2,
            pgs_iterations: 3,
            stabilization_iterations: 2,
            warmstart_joints: false,
            contact_natural_frequency: 300.0,
            contact_damping_ratio: 5.0,
            ground_friction: 0.8,
            joint_limits: false,
        }
    }
}

/// The joint PD controller of paper eq. 4: `tau = kp (q_cmd - q) - kd qdot`, clipped to each
/// joint's torque limit, with `q_cmd = q_default + action_scale * action`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Proportional gains for hip, thigh, calf (N m / rad).
    pub kp: [f32; 3],
    /// Derivative gains for hip, thigh, calf (N m s / rad).
    pub kd: [f32; 3],
    /// Scale from policy action to joint target offset (rad).
    pub action_scale: f32,
    /// Actions are clipped to +-clip_actions before scaling.
    pub clip_actions: f32,
}

impl Default for ControlConfig {
    fn default() -> Self {
        // legged_gym's kp = 20 lets the robot sag on free wheels until the rear calves drag,
        // and kp = 40 still sags 3.6 cm and splays the legs; kp = 100 (Unitree's own standing
        // gains are of this order) holds the trunk within 2 cm of the default pose's height.
        // kd = 1 is the largest damping explicit PD stays stable with at dt = 5 ms (see
        // `RobotWorld::step`); it gives a damping ratio of about 0.7 at the knee.
        ControlConfig {
            kp: [100.0, 100.0, 100.0],
            kd: [1.0, 1.0, 1.0],
            action_scale: 0.25,
            clip_actions: 100.0,
        }
    }
}

/// The roller support and passive wheel at each calf tip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WheelConfig {
    /// Wheel radius (m).
    pub radius: f32,
    /// Wheel width (m), for its inertia.
    pub width: f32,
    /// Wheel mass (kg).
    pub mass: f32,
    /// Viscous damping of the wheel bearing (N m s / rad).
    pub damping: f32,
    /// Wheel centre relative to the calf tip, in the body frame of the default standing pose
    /// (m). The support is rigid: it turns with the calf.
    pub support_offset: [f32; 3],
    /// Mass of the 3D-printed support, lumped into the calf (kg).
    pub support_mass: f32,
    /// Friction coefficient of the wheel tread.
    pub friction: f32,
}

impl Default for WheelConfig {
    fn default() -> Self {
        WheelConfig {
            radius: 0.03,
            width: 0.02,
            mass: 0.05,
            damping: 5e-5,
            support_offset: [0.0, 0.0, -0.02],
            support_mass: 0.03,
            friction: 0.8,
        }
    }
}

/// The plain foot of the walking baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootConfig {
    /// Foot sphere radius (m).
    pub radius: f32,
    /// Foot mass, lumped into the calf (kg).
    pub mass: f32,
    pub friction: f32,
}

impl Default for FootConfig {
    fn default() -> Self {
        FootConfig {
            radius: 0.022,
            mass: 0.06,
            friction: 0.8,
        }
    }
}

/// Everything the physical robot needs besides its description and design.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    pub physics: PhysicsConfig,
    pub control: ControlConfig,
    pub wheel: WheelConfig,
    pub foot: FootConfig,
}

impl SimConfig {
    /// Checks that every number is finite and in a range where the simulation means something.
    pub fn validate(&self) -> Result<(), SimError> {
        let p = &self.physics;
        pos("physics.dt", p.dt)?;
        if p.dt > 0.02 {
            return Err(SimError::config("physics.dt", "must be at most 0.02 s"));
        }
        if p.decimation == 0 {
            return Err(SimError::config("physics.decimation", "must be at least 1"));
        }
        pos("physics.gravity", p.gravity)?;
        if p.solver_iterations == 0 || p.pgs_iterations == 0 {
            return Err(SimError::config(
                "physics.solver_iterations",
                "and pgs_iterations must be at least 1",
            ));
        }
        if p.stabilization_iterations > 16 {
            return Err(SimError::config(
                "physics.stabilization_iterations",
                "must be at most 16",
            ));
        }
        pos(
            "physics.contact_natural_frequency",
            p.contact_natural_frequency,
        )?;
        pos("physics.contact_damping_ratio", p.contact_damping_ratio)?;
        nonneg("physics.ground_friction", p.ground_friction)?;
        let c = &self.control;
        for i in 0..3 {
            pos(&format!("control.kp[{i}]"), c.kp[i])?;
            nonneg(&format!("control.kd[{i}]"), c.kd[i])?;
        }
        pos("control.action_scale", c.action_scale)?;
        pos("control.clip_actions", c.clip_actions)?;
        let w = &self.wheel;
        pos("wheel.radius", w.radius)?;
        pos("wheel.width", w.width)?;
        pos("wheel.mass", w.mass)?;
        nonneg("wheel.damping", w.damping)?;
        nonneg("wheel.support_mass", w.support_mass)?;
        nonneg("wheel.friction", w.friction)?;
        for (i, v) in w.support_offset.iter().enumerate() {
            if !v.is_finite() {
                return Err(SimError::config(
                    format!("wheel.support_offset[{i}]"),
                    "must be finite",
                ));
            }
        }
        let f = &self.foot;
        pos("foot.radius", f.radius)?;
        pos("foot.mass", f.mass)?;
        nonneg("foot.friction", f.friction)?;
        Ok(())
    }

    /// Policy step (s): `dt * decimation`.
    pub fn policy_dt(&self) -> f32 {
        self.physics.dt * self.physics.decimation as f32
    }
}

pub(crate) fn pos(field: &str, v: f32) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimError::config(
            field,
            format!("must be finite and positive, got {v}"),
        ))
    }
}

pub(crate) fn nonneg(field: &str, v: f32) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SimError::config(
            field,
            format!("must be finite and non-negative, got {v}"),
        ))
    }
}
