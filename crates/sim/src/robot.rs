//! The robot description: a quadruped's links, joints, limits and inertias, loaded from a data
//! file the project owns (`configs/robots/go1.toml`), so that another quadruped is a new file,
//! not new code.
//!
//! The file gives one leg template (written for the front-right leg) that is mirrored for the
//! others; [`RobotDescription::leg`] resolves the template into a concrete [`Leg`].

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// Which side of the sagittal plane a leg is on. Left legs flip every y of the template.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

/// Front or rear. Rear legs flip the x of the hip link's centre of mass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum End {
    Front,
    Rear,
}

/// The floating base.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrunkSpec {
    pub mass: f32,
    pub com: [f32; 3],
    /// Principal moments of inertia in the trunk frame (kg m^2).
    pub inertia: [f32; 3],
    /// Half extents of the collision box (m).
    pub half_extents: [f32; 3],
}

/// One actuated link of the leg template and the joint that drives it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSpec {
    pub mass: f32,
    /// Joint origin in the parent link's frame (not given for the hip: its origin is per leg).
    #[serde(default)]
    pub origin: Option<[f32; 3]>,
    pub com: [f32; 3],
    /// Principal moments of inertia in the link frame (kg m^2).
    pub inertia: [f32; 3],
    /// Joint axis in the parent frame (a unit vector).
    pub axis: [f32; 3],
    /// Joint position limits (rad), lower then upper.
    pub limits: [f32; 2],
    /// Torque limit (N m).
    pub effort: f32,
    /// Velocity limit (rad/s).
    pub velocity: f32,
    /// Radius of the collision capsule along the link, if it has one.
    #[serde(default)]
    pub capsule_radius: Option<f32>,
    /// The link's distal tip in its own frame (the knee for the thigh is the calf origin; the
    /// calf gives its foot here).
    #[serde(default)]
    pub foot: Option<[f32; 3]>,
}

/// The leg template: hip (abduction), thigh (hip flexion), calf (knee).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegTemplate {
    pub hip: LinkSpec,
    pub thigh: LinkSpec,
    pub calf: LinkSpec,
}

/// Where each leg attaches and how the template is mirrored for it.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegMount {
    pub name: String,
    pub side: Side,
    pub end: End,
    /// Hip joint origin in the trunk frame.
    pub hip_origin: [f32; 3],
}

/// Default joint angles of the standing pose, the zero of the action space.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DefaultPose {
    pub hip_right: f32,
    pub hip_left: f32,
    pub thigh_front: f32,
    pub thigh_rear: f32,
    pub calf: f32,
}

/// A whole quadruped as read from its description file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    pub name: String,
    pub trunk: TrunkSpec,
    pub legs: Vec<LegMount>,
    pub leg: LegTemplate,
    pub default_pose: DefaultPose,
}

/// The canonical leg order of the paper and of every array in this crate: FR, FL, RR, RL.
pub const LEG_NAMES: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// One joint of a concrete leg, in the parent's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub origin: [f32; 3],
    pub axis: [f32; 3],
    pub limits: [f32; 2],
    pub effort: f32,
    pub velocity: f32,
}

/// One link of a concrete leg, in its own frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub mass: f32,
    pub com: [f32; 3],
    pub inertia: [f32; 3],
    pub capsule_radius: Option<f32>,
}

/// A leg with the template mirrored for its mount: joints and links hip, thigh, calf.
#[derive(Clone, Debug, PartialEq)]
pub struct Leg {
    pub name: String,
    pub side: Side,
    pub end: End,
    pub joints: [Joint; 3],
    pub links: [Link; 3],
    /// Calf tip in the calf frame.
    pub foot: [f32; 3],
    /// Default joint angles (hip, thigh, calf).
    pub default_q: [f32; 3],
}

impl RobotDescription {
    /// Reads and validates a description file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SimError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            SimError::Parse { message, .. } => SimError::Parse {
                what: path.display().to_string(),
                message,
            },
            other => other,
        })
    }

    /// Parses and validates a description from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let desc: RobotDescription = toml::from_str(text).map_err(|e| SimError::Parse {
            what: "robot description".into(),
            message: e.to_string(),
        })?;
        desc.validate()?;
        Ok(desc)
    }

    /// The Go1 description shipped with the project, compiled into the binary so that a run
    /// never depends on the working directory.
    pub fn go1() -> Self {
        Self::from_toml_str(GO1_TOML).expect("the shipped Go1 description is valid")
    }

    /// Checks the description for what would make the simulation meaningless: legs missing or
    /// unknown, non-finite or non-positive physical figures, empty limits, non-unit axes.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: String, why: &str| SimError::InvalidRobot {
            field,
            why: why.to_string(),
        };
        if self.legs.len() != 4 {
            return Err(bad(
                "legs".into(),
                &format!(
                    "a quadruped needs exactly 4 legs, found {}",
                    self.legs.len()
                ),
            ));
        }
        for (i, want) in LEG_NAMES.iter().enumerate() {
            let leg = &self.legs[i];
            if !LEG_NAMES.contains(&leg.name.as_str()) {
                return Err(SimError::UnknownLeg(leg.name.clone()));
            }
            if leg.name != *want {
                return Err(bad(
                    format!("legs[{i}].name"),
                    &format!(
                        "legs must be listed in the order FR, FL, RR, RL; expected {want}, found {}",
                        leg.name
                    ),
                ));
            }
            finite3(&leg.hip_origin, &format!("legs[{i}].hip_origin"))?;
        }
        let t = &self.trunk;
        positive(t.mass, "trunk.mass")?;
        finite3(&t.com, "trunk.com")?;
        for (k, v) in t.inertia.iter().enumerate() {
            positive(*v, &format!("trunk.inertia[{k}]"))?;
        }
        for (k, v) in t.half_extents.iter().enumerate() {
            positive(*v, &format!("trunk.half_extents[{k}]"))?;
        }
        for (name, link) in [
            ("hip", &self.leg.hip),
            ("thigh", &self.leg.thigh),
            ("calf", &self.leg.calf),
        ] {
            let f = |s: &str| format!("leg.{name}.{s}");
            positive(link.mass, &f("mass"))?;
            finite3(&link.com, &f("com"))?;
            for (k, v) in link.inertia.iter().enumerate() {
                positive(*v, &f(&format!("inertia[{k}]")))?;
            }
            finite3(&link.axis, &f("axis"))?;
            let n = (link.axis.iter().map(|a| a * a).sum::<f32>()).sqrt();
            if (n - 1.0).abs() > 1e-3 {
                return Err(bad(f("axis"), "must be a unit vector"));
            }
            if !(link.limits[0].is_finite() && link.limits[1].is_finite())
                || link.limits[0] >= link.limits[1]
            {
                return Err(bad(f("limits"), "must be finite with lower < upper"));
            }
            positive(link.effort, &f("effort"))?;
            positive(link.velocity, &f("velocity"))?;
            if let Some(r) = link.capsule_radius {
                positive(r, &f("capsule_radius"))?;
            }
            if name != "hip" && link.origin.is_none() {
                return Err(bad(f("origin"), "is required for the thigh and the calf"));
            }
            if let Some(o) = link.origin {
                finite3(&o, &f("origin"))?;
            }
        }
        match self.leg.calf.foot {
            Some(foot) => finite3(&foot, "leg.calf.foot")?,
            None => {
                return Err(bad(
                    "leg.calf.foot".into(),
                    "the calf must give its foot tip",
                ));
            }
        }
        let p = &self.default_pose;
        for (v, n) in [
            (p.hip_left, "hip_left"),
            (p.hip_right, "hip_right"),
            (p.thigh_front, "thigh_front"),
            (p.thigh_rear, "thigh_rear"),
            (p.calf, "calf"),
        ] {
            if !v.is_finite() {
                return Err(bad(format!("default_pose.{n}"), "must be finite"));
            }
        }
        for i in 0..4 {
            let leg = self.leg(i);
            for (j, q) in leg.default_q.iter().enumerate() {
                let [lo, hi] = leg.joints[j].limits;
                if *q < lo || *q > hi {
                    return Err(bad(
                        format!("default_pose ({} joint {j})", leg.name),
                        "lies outside the joint limits",
                    ));
                }
            }
        }
        Ok(())
    }

    /// Leg `i` (FR, FL, RR, RL) with the template mirrored for its mount.
    pub fn leg(&self, i: usize) -> Leg {
        let mount = &self.legs[i];
        let fy = |v: [f32; 3]| match mount.side {
            Side::Right => v,
            Side::Left => [v[0], -v[1], v[2]],
        };
        let joint = |s: &LinkSpec, origin: [f32; 3]| {
            let mut limits = s.limits;
            // Mirroring y flips the sense of rotation about x (the abduction axis): a left leg's
            // limits are the right leg's negated and swapped. Axes along y keep their sense.
            if mount.side == Side::Left && s.axis[0].abs() > 0.5 {
                limits = [-s.limits[1], -s.limits[0]];
            }
            Joint {
                origin,
                axis: s.axis,
                limits,
                effort: s.effort,
                velocity: s.velocity,
            }
        };
        let link = |s: &LinkSpec, com: [f32; 3]| Link {
            mass: s.mass,
            com,
            inertia: s.inertia,
            capsule_radius: s.capsule_radius,
        };
        let t = &self.leg;
        let mut hip_com = fy(t.hip.com);
        if mount.end == End::Rear {
            hip_com[0] = -hip_com[0];
        }
        let p = &self.default_pose;
        let default_q = [
            match mount.side {
                Side::Left => p.hip_left,
                Side::Right => p.hip_right,
            },
            match mount.end {
                End::Front => p.thigh_front,
                End::Rear => p.thigh_rear,
            },
            p.calf,
        ];
        Leg {
            name: mount.name.clone(),
            side: mount.side,
            end: mount.end,
            joints: [
                joint(&t.hip, mount.hip_origin),
                joint(&t.thigh, fy(t.thigh.origin.unwrap_or_default())),
                joint(&t.calf, fy(t.calf.origin.unwrap_or_default())),
            ],
            links: [
                link(&t.hip, hip_com),
                link(&t.thigh, fy(t.thigh.com)),
                link(&t.calf, fy(t.calf.com)),
            ],
            foot: fy(t.calf.foot.unwrap_or_default()),
            default_q,
        }
    }

    /// All four legs in the canonical order.
    pub fn legs(&self) -> [Leg; 4] {
        [self.leg(0), self.leg(1), self.leg(2), self.leg(3)]
    }

    /// Mass of the trunk and the twelve leg links (without wheels or feet).
    pub fn link_mass(&self) -> f32 {
        self.trunk.mass + 4.0 * (self.leg.hip.mass + self.leg.thigh.mass + self.leg.calf.mass)
    }
}

/// The shipped Go1 description (the same text as `configs/robots/go1.toml`).
pub const GO1_TOML: &str = include_str!("../../../configs/robots/go1.toml");

fn positive(v: f32, field: &str) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SimError::InvalidRobot {
            field: field.to_string(),
            why: format!("must be finite and positive, got {v}"),
        })
    }
}

fn finite3(v: &[f32; 3], field: &str) -> Result<(), SimError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SimError::InvalidRobot {
            field: field.to_string(),
            why: format!("must be finite, got {v:?}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn go1_mirrors_the_template() {
        let d = RobotDescription::go1();
        let fr = d.leg(0);
        let fl = d.leg(1);
        let rr = d.leg(2);
        assert_eq!(fr.joints[1].origin, [0.0, -0.08, 0.0]);
        assert_eq!(fl.joints[1].origin, [0.0, 0.08, 0.0]);
        assert_eq!(fl.links[0].com[1], -fr.links[0].com[1]);
        assert_eq!(rr.links[0].com[0], -fr.links[0].com[0]);
        assert_eq!(fl.joints[0].limits, [-0.863, 0.863]);
        assert_eq!(fl.default_q, [0.1, 0.8, -1.5]);
        assert_eq!(rr.default_q, [-0.1, 1.0, -1.5]);
        let m = d.link_mass();
        assert!((m - 12.743).abs() < 1e-3, "lumped Go1 mass {m}");
    }

    #[test]
    fn bad_descriptions_are_clear_errors() {
        let bad_leg = GO1_TOML.replacen("name = \"RL\"", "name = \"XX\"", 1);
        assert!(matches!(
            RobotDescription::from_toml_str(&bad_leg),
            Err(SimError::UnknownLeg(n)) if n == "XX"
        ));
        let nan = GO1_TOML.replacen("mass = 5.204", "mass = nan", 1);
        let e = RobotDescription::from_toml_str(&nan).unwrap_err();
        assert!(e.to_string().contains("trunk.mass"), "{e}");
        let unknown = format!("{GO1_TOML}\nwheels = 3\n");
        let e = RobotDescription::from_toml_str(&unknown).unwrap_err();
        assert!(e.to_string().contains("unknown field"), "{e}");
        let e = RobotDescription::from_file("/nonexistent/robot.toml").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/robot.toml"), "{e}");
    }
}
