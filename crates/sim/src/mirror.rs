//! The robot's left-right mirror symmetry: what reflecting the world in the trunk's x-z plane
//! does to the observation and the action.
//!
//! A learner can use it to train on the mirror image of every sample (rsl_rl's symmetry
//! augmentation; `skate_ppo::symmetry`), which is sound only when the mirrored situation is one
//! of the same task: the robot, its wheels and the command distribution are symmetric.
//! [`check_symmetric`] says whether they are. Every reward term is symmetric (tracking errors,
//! squared tilts and rates, the virtual legs' squared x and y, counts of contacts; the trot
//! schedule swaps its two diagonal pairs, i.e. shifts by half a period).
//!
//! The maps are signed permutations `out[i] = sign[i] * x[index[i]]`, in the layout of
//! [`crate::SkateEnv::observe`] and of the action (FR, FL, RR, RL; hip, thigh, calf each):
//! - body linear velocity, command and projected gravity: y flips;
//! - body angular velocity (a pseudovector): x and z flip, y stays;
//! - the yaw-rate command flips;
//! - joints: FR <-> FL and RR <-> RL; the hip (abduction, about x) angle flips, thigh and calf
//!   (about y) keep theirs, as the left legs' joint limits are the right legs' mirrored
//!   ([`crate::RobotDescription::leg`]);
//! - the gait clock [sin, cos] flips both: the mirror swaps the trot's diagonal pairs, which is
//!   the same as shifting the clock by half a period;
//! - the design's wheel angles (with `design_obs`): FR <-> FL and RR <-> RL, each negated.

use crate::design::Feet;
use crate::env::{ACT_DIM, EnvConfig, OBS_DIM};
use crate::robot::RobotDescription;

/// Leg `i`'s mirror image (FR <-> FL, RR <-> RL).
const MIRROR_LEG: [usize; 4] = [1, 0, 3, 2];

/// The map of one joint-indexed block (12 values).
fn joint_block(offset: usize, index: &mut [usize], sign: &mut [f32]) {
    for leg in 0..4 {
        for k in 0..3 {
            let j = leg * 3 + k;
            index[offset + j] = offset + MIRROR_LEG[leg] * 3 + k;
            sign[offset + j] = if k == 0 { -1.0 } else { 1.0 };
        }
    }
}

/// The action's mirror as `(index, sign)`.
pub fn action_map() -> (Vec<usize>, Vec<f32>) {
    let mut index = vec![0; ACT_DIM];
    let mut sign = vec![1.0; ACT_DIM];
    joint_block(0, &mut index, &mut sign);
    (index, sign)
}

/// The observation's mirror as `(index, sign)`, in the layout `cfg` gives
/// ([`OBS_DIM`], plus 2 with the gait clock, plus the 4 wheel angles with `design_obs`).
pub fn observation_map(cfg: &EnvConfig) -> (Vec<usize>, Vec<f32>) {
    let obs_dim = cfg.obs_dim();
    let mut index: Vec<usize> = (0..obs_dim).collect();
    let mut sign = vec![1.0; obs_dim];
    // v (0..3): y; w (3..6): x and z; command (6..9): y and yaw rate; gravity (9..12): y.
    for i in [1, 3, 5, 7, 8, 10] {
        sign[i] = -1.0;
    }
    for block in [12, 24, 36] {
        joint_block(block, &mut index, &mut sign);
    }
    let design = cfg.design_obs_offset();
    for s in &mut sign[OBS_DIM..design] {
        *s = -1.0;
    }
    if cfg.design_obs {
        // the mirror image of leg i's wheel is leg MIRROR_LEG[i]'s, yawed the other way
        for (leg, &m) in MIRROR_LEG.iter().enumerate() {
            index[design + leg] = design + m;
            sign[design + leg] = -1.0;
        }
    }
    (index, sign)
}

/// Same angle up to a half turn (a passive wheel yawed by psi + pi is the same wheel).
fn same_wheel(a: f32, b: f32) -> bool {
    let d = (a - b) / std::f32::consts::PI;
    (d - d.round()).abs() < 1e-5
}

/// `Ok` if training on mirrored samples of this robot, design and env is training on the same
/// task; otherwise why not.
///
/// Go1's trunk centre of mass is 2 mm off the mid-plane; offsets up to 5 mm are neglected.
pub fn check_symmetric(
    desc: &RobotDescription,
    feet: &Feet,
    cfg: &EnvConfig,
) -> Result<(), String> {
    if let Feet::Wheels(w) = feet {
        let a = w.angles();
        // FR = -FL and RR = -RL (the 1D and 2D spaces are built so; a 4D design may not be).
        if !same_wheel(a[0], -a[1]) || !same_wheel(a[2], -a[3]) {
            return Err(format!(
                "the wheel angles [FR, FL, RR, RL] = {a:?} are not mirror images (FR = -FL, RR = -RL)"
            ));
        }
    }
    let legs = &desc.legs;
    for (i, &m) in MIRROR_LEG.iter().enumerate() {
        let (p, q) = (legs[i].hip_origin, legs[m].hip_origin);
        if (p[0] - q[0]).abs() > 1e-5 || (p[1] + q[1]).abs() > 1e-5 || (p[2] - q[2]).abs() > 1e-5 {
            return Err(format!(
                "the hip origins of {} and {} are not mirror images",
                legs[i].name, legs[m].name
            ));
        }
    }
    let pose = &desc.default_pose;
    if (pose.hip_left + pose.hip_right).abs() > 1e-5 {
        return Err("the default hip angles are not mirror images (hip_left = -hip_right)".into());
    }
    if desc.trunk.com[1].abs() > 5e-3 {
        return Err(format!(
            "the trunk's centre of mass is {} m off the mid-plane",
            desc.trunk.com[1]
        ));
    }
    let [lo, hi] = cfg.commands.direction_range;
    if (lo + hi).abs() > 1e-5 {
        return Err(format!(
            "the command directions [{lo}, {hi}] are not symmetric about the x axis"
        ));
    }
    Ok(())
}
