//! Leg kinematics on the description alone (no rapier world): link rotations and poses for
//! given joint angles, the wheel frame, the standing height, and small vector and angle helpers.

use rapier3d::prelude::*;

use super::types::{NUM_JOINTS, Quat, Vec3};
use crate::robot::Leg;

/// How far below the trunk origin the lowest foot reaches (its sphere's bottom), for a trunk
/// at the origin with orientation `base_rot` and joint angles `q`: the trunk height at which
/// that foot just touches flat ground.
pub(super) fn lowest_foot_clearance(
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
pub(super) fn wheel_frame(leg: &Leg, psi: f32) -> Quat {
    Quat::from_rotation_z(psi) * Quat::from_axis_angle(v3(leg.joints[0].axis), leg.default_q[0])
}

/// Rotations of hip, thigh and calf relative to the trunk for joint angles `q`.
pub(super) fn leg_rotations(leg: &Leg, q: &[f32; 3]) -> [Quat; 3] {
    let mut r = Quat::IDENTITY;
    std::array::from_fn(|j| {
        r *= Quat::from_axis_angle(v3(leg.joints[j].axis), q[j]);
        r
    })
}

/// World poses of hip, thigh and calf given the trunk pose and joint angles.
pub(super) fn leg_poses(trunk: &Pose, leg: &Leg, q: &[f32; 3]) -> [Pose; 3] {
    let mut parent = *trunk;
    std::array::from_fn(|j| {
        let jt = &leg.joints[j];
        let p = parent * Pose::from_parts(v3(jt.origin), Quat::from_axis_angle(v3(jt.axis), q[j]));
        parent = p;
        p
    })
}

pub(super) fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

pub(super) fn wrap_angle(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f32::consts::PI {
        a -= two_pi;
    } else if a < -std::f32::consts::PI {
        a += two_pi;
    }
    a
}
