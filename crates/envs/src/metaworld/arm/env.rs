//! The arm inside [`MetaWorld`]: built once per env, reset to a cached pose, moved by the IK
//! after every control step (`envs.md` §1.4–1.5, §3).

use nalgebra::Isometry3;

use super::{Arm, DOF};
use crate::metaworld::MetaWorld;
use crate::metaworld::world::{GRAVITY, HAND_STIFFNESS};
use crate::visual::{Shape, VisualPose};

/// The Sawyer and its joint angles for the hand at rest after a reset from `hand_init` (the hand
/// sags `g/k` below it). Computed once per env: every reset then starts from the same pose,
/// whatever the previous episode did, and costs no IK.
pub(crate) fn build(hand_init: [f64; 3]) -> (Arm, [f64; DOF]) {
    // The embedded URDF is a constant, tested to parse (tests/arm.rs).
    let mut arm = Arm::sawyer().expect("the embedded Sawyer URDF is valid");
    let sag = f64::from(-GRAVITY / HAND_STIFFNESS);
    // A failed solve keeps the rest posture, which is a consistent pose near every hand_init.
    let _ = arm.place([hand_init[0], hand_init[1], hand_init[2] - sag]);
    let q = arm.joint_positions();
    (arm, q)
}

impl MetaWorld {
    /// The arm (kinematic model, IK state, current pose).
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The arm's joint angles `right_j0..right_j6` (rad) after the last step or reset.
    pub fn arm_joint_positions(&self) -> [f64; DOF] {
        self.arm.joint_positions()
    }

    /// World poses of the arm's links (URDF frames, root first; names in
    /// [`ArmModel::links`](super::ArmModel::links)).
    pub fn arm_link_poses(&self) -> &[Isometry3<f64>] {
        self.arm.link_poses()
    }

    /// The arm's links' names and world poses as [`VisualPose`]s.
    pub fn arm_link_world_poses(&self) -> impl Iterator<Item = (&str, VisualPose)> + '_ {
        self.arm.link_world_poses()
    }

    /// Appends every arm link's URDF visual geometry at its world pose (role
    /// [`VisualRole::Arm`](crate::VisualRole::Arm)) to `out`.
    pub fn arm_visual_shapes(&self, out: &mut Vec<Shape>) {
        self.arm.visual_shapes(out);
    }

    /// After a control step: the arm follows the physical hand. A failed IK keeps the last pose;
    /// the failure is counted and kept in [`Arm::failures`] / [`Arm::last_error`].
    pub(crate) fn arm_follow_hand(&mut self) {
        let _ = self.arm.follow(self.world.hand_pos());
    }

    /// After a teleport of the hand: a full IK solve for its new position.
    pub(crate) fn arm_place_at_hand(&mut self) {
        let _ = self.arm.place(self.world.hand_pos());
    }

    /// At reset: the cached reset pose.
    pub(crate) fn arm_reset(&mut self) {
        self.arm.set_joint_positions(self.arm_reset_pose);
    }
}
