//! Design vectors: the wheel yaw installation angle of each leg, and the paper's three
//! parameterizations of them (Sec. IV-B).
//!
//! * 1D: `[psi_FR, psi_FL, psi_RR, psi_RL] = [-psi, psi, psi, -psi]` (front toes out, rear toes
//!   in for psi > 0: the X configuration of the paper's human-engineered design);
//! * 2D: `psi_front := psi_FL = -psi_FR`, `psi_rear := psi_RL = -psi_RR`;
//! * 4D: each leg free, in the order FR, FL, RR, RL.
//!
//! A positive angle yaws the wheel's rolling direction counter-clockwise seen from above (toward
//! +y, the robot's left) from the body x-axis, in the default standing pose. Because a passive
//! wheel rolls both ways, psi and psi + pi are the same wheel: angles live in [-pi/2, pi/2].

use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// Largest meaningful yaw magnitude (rad): beyond pi/2 the wheel repeats itself.
pub const MAX_YAW: f64 = std::f64::consts::FRAC_PI_2;

/// Checks one wheel yaw angle (rad): finite and within [-pi/2, pi/2] as the simulator holds it,
/// in `f32` (so `pi/2` given as an `f64` passes after its rounding, and nothing wider does). The
/// one check of the bound: [`WheelAngles`] cannot hold an angle it refuses, and [`Bounds`] of a
/// design space use it too, so a design inside the bounds always makes valid wheels.
pub fn check_yaw(v: f64) -> Result<f32, SimError> {
    let a = v as f32;
    if a.is_finite() && a.abs() <= MAX_YAW as f32 {
        Ok(a)
    } else {
        Err(SimError::InvalidDesign(format!(
            "wheel yaw {v} rad must be finite and within [-pi/2, pi/2] (a passive wheel yawed by psi + pi is the same wheel)"
        )))
    }
}

/// The wheel yaw angle of each leg (rad), in the order FR, FL, RR, RL, each within
/// [-pi/2, pi/2] ([`check_yaw`]): the constructors and deserialization check, so every consumer
/// (the robot builder, the MJCF writer, the mirror check) can rely on it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "[f32; 4]", into = "[f32; 4]")]
pub struct WheelAngles([f32; 4]);

impl WheelAngles {
    /// Angles in the order FR, FL, RR, RL; an error names the first one out of range.
    pub fn new(angles: [f32; 4]) -> Result<Self, SimError> {
        for a in angles {
            check_yaw(a as f64)?;
        }
        Ok(WheelAngles(angles))
    }

    /// The same angle pattern as the 1D space: `[-psi, psi, psi, -psi]`.
    pub fn x_config(psi: f32) -> Result<Self, SimError> {
        Self::new([-psi, psi, psi, -psi])
    }

    /// The angles, FR, FL, RR, RL.
    pub fn angles(&self) -> [f32; 4] {
        self.0
    }
}

impl TryFrom<[f32; 4]> for WheelAngles {
    type Error = SimError;
    fn try_from(angles: [f32; 4]) -> Result<Self, SimError> {
        Self::new(angles)
    }
}

impl From<WheelAngles> for [f32; 4] {
    fn from(w: WheelAngles) -> Self {
        w.0
    }
}

/// What the robot stands on: wheels at the given angles, or its plain feet (walking baseline).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feet {
    Wheels(WheelAngles),
    Plain,
}

/// One of the paper's parameterizations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum DesignSpace {
    #[serde(rename = "1d")]
    OneD,
    #[serde(rename = "2d")]
    TwoD,
    #[serde(rename = "4d")]
    FourD,
}

impl DesignSpace {
    pub fn dim(self) -> usize {
        match self {
            DesignSpace::OneD => 1,
            DesignSpace::TwoD => 2,
            DesignSpace::FourD => 4,
        }
    }

    /// Names of the parameters, for tables and plots.
    pub fn param_names(self) -> &'static [&'static str] {
        match self {
            DesignSpace::OneD => &["psi"],
            DesignSpace::TwoD => &["psi_front", "psi_rear"],
            DesignSpace::FourD => &["psi_FR", "psi_FL", "psi_RR", "psi_RL"],
        }
    }

    /// Maps a parameter vector to the four wheel angles. Checks the length and every value
    /// ([`check_yaw`]); a study's own bounds are checked by [`Bounds::check`].
    pub fn expand(self, x: &[f64]) -> Result<WheelAngles, SimError> {
        if x.len() != self.dim() {
            return Err(SimError::InvalidDesign(format!(
                "a {} design has {} parameters, got {}",
                self.label(),
                self.dim(),
                x.len()
            )));
        }
        if let Some(v) = x.iter().find(|v| !v.is_finite()) {
            return Err(SimError::InvalidDesign(format!(
                "design parameters must be finite, got {v}"
            )));
        }
        let f = |v: f64| v as f32;
        match self {
            DesignSpace::OneD => WheelAngles::x_config(f(x[0])),
            DesignSpace::TwoD => WheelAngles::new([-f(x[0]), f(x[0]), -f(x[1]), f(x[1])]),
            DesignSpace::FourD => WheelAngles::new([f(x[0]), f(x[1]), f(x[2]), f(x[3])]),
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            DesignSpace::OneD => "1d",
            DesignSpace::TwoD => "2d",
            DesignSpace::FourD => "4d",
        }
    }
}

/// Box bounds of a design space, one `[lower, upper]` per parameter (rad).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

impl Bounds {
    /// The same interval for every parameter.
    pub fn uniform(space: DesignSpace, lower: f64, upper: f64) -> Result<Self, SimError> {
        let b = Bounds {
            lower: vec![lower; space.dim()],
            upper: vec![upper; space.dim()],
        };
        b.validate(space)?;
        Ok(b)
    }

    /// Bounds must match the space's dimension, be finite, ordered and within +-pi/2.
    pub fn validate(&self, space: DesignSpace) -> Result<(), SimError> {
        if self.lower.len() != space.dim() || self.upper.len() != space.dim() {
            return Err(SimError::InvalidDesign(format!(
                "a {} space needs {} lower and upper bounds, got {} and {}",
                space.label(),
                space.dim(),
                self.lower.len(),
                self.upper.len()
            )));
        }
        for (i, (lo, hi)) in self.lower.iter().zip(&self.upper).enumerate() {
            if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
                return Err(SimError::InvalidDesign(format!(
                    "bound {i} of the {} space must be finite with lower < upper, got [{lo}, {hi}]",
                    space.label()
                )));
            }
            if check_yaw(*lo).is_err() || check_yaw(*hi).is_err() {
                return Err(SimError::InvalidDesign(format!(
                    "bound {i} [{lo}, {hi}] leaves [-pi/2, pi/2]: a passive wheel yawed by psi + pi is the same wheel"
                )));
            }
        }
        Ok(())
    }

    /// Checks a parameter vector against the bounds.
    pub fn check(&self, space: DesignSpace, x: &[f64]) -> Result<(), SimError> {
        space.expand(x)?;
        for (i, v) in x.iter().enumerate() {
            if *v < self.lower[i] || *v > self.upper[i] {
                return Err(SimError::InvalidDesign(format!(
                    "{} = {v} lies outside its bounds [{}, {}]",
                    space.param_names()[i],
                    self.lower[i],
                    self.upper[i]
                )));
            }
        }
        Ok(())
    }
}

/// A design space with its bounds: what a study searches.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DesignDomain {
    pub space: DesignSpace,
    pub bounds: Bounds,
}

impl DesignDomain {
    pub fn new(space: DesignSpace, bounds: Bounds) -> Result<Self, SimError> {
        bounds.validate(space)?;
        Ok(DesignDomain { space, bounds })
    }

    /// Validates `x` and maps it to wheel angles.
    pub fn wheel_angles(&self, x: &[f64]) -> Result<WheelAngles, SimError> {
        self.bounds.check(self.space, x)?;
        self.space.expand(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameterizations_follow_the_paper() {
        let a = DesignSpace::OneD.expand(&[0.3]).unwrap();
        assert_eq!(a.0, [-0.3, 0.3, 0.3, -0.3]);
        let a = DesignSpace::TwoD.expand(&[0.2, -0.4]).unwrap();
        // psi_front := psi_FL = -psi_FR, psi_rear := psi_RL = -psi_RR
        assert_eq!(a.0, [-0.2, 0.2, 0.4, -0.4]);
        let a = DesignSpace::FourD.expand(&[0.1, 0.2, 0.3, 0.4]).unwrap();
        assert_eq!(a.0, [0.1, 0.2, 0.3, 0.4]);
    }

    #[test]
    fn bad_designs_are_clear_errors() {
        let d = DesignDomain::new(
            DesignSpace::OneD,
            Bounds::uniform(DesignSpace::OneD, -0.5, 0.8).unwrap(),
        )
        .unwrap();
        assert!(
            d.wheel_angles(&[0.9])
                .unwrap_err()
                .to_string()
                .contains("outside its bounds")
        );
        assert!(
            d.wheel_angles(&[f64::NAN])
                .unwrap_err()
                .to_string()
                .contains("finite")
        );
        assert!(
            d.wheel_angles(&[0.1, 0.2])
                .unwrap_err()
                .to_string()
                .contains("1 parameters")
        );
        assert!(Bounds::uniform(DesignSpace::TwoD, -2.0, 0.5).is_err());
        assert!(Bounds::uniform(DesignSpace::TwoD, 0.5, 0.5).is_err());
        let short = Bounds {
            lower: vec![0.0],
            upper: vec![0.1],
        };
        assert!(DesignDomain::new(DesignSpace::FourD, short).is_err());
    }
}
