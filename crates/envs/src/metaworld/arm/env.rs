//! The arm inside [`MetaWorld`]: built once per env, reset to a cached pose, moved by the IK
//! after every control step (`docs/envs.md` §1.4–1.5, §3).

use nalgebra::{Isometry3, Vector3};

use super::{Arm, DOF};
use crate::metaworld::MetaWorld;
use crate::metaworld::world::{GRAVITY, HAND_STIFFNESS};
use crate::visual::{Shape, VisualPose};

/// How far the physical hand may be from the arm's hand point before the arm holds it back (m):
/// above the IK's residual anywhere inside the reach (≤ 0.65 mm measured at full speed, ≤ 0.6 mm
/// where orientation is traded for position near the edge; `tests/arm.rs` holds it to 1 mm).
pub const HAND_HOLD_RADIUS: f64 = 1e-3;

/// Further tracking calls on the position alone ([`Arm::follow_position`], two IK iterations
/// each) before a gap above [`HAND_HOLD_RADIUS`] counts as the edge of the reach.
pub const HOLD_EXTRA_TRACKS: usize = 4;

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

    /// Whether the last step (or [`set_hand`](MetaWorld::set_hand)) held the hand back at the
    /// edge of the arm's reach ([`HAND_HOLD_RADIUS`]); `false` after a reset.
    pub fn hand_held(&self) -> bool {
        self.hand_held
    }

    /// After a control step: the arm follows the physical hand, and holds it back where it
    /// cannot follow. A failed IK keeps the last pose; the failure is counted and kept in
    /// [`Arm::failures`] / [`Arm::last_error`].
    pub(crate) fn arm_follow_hand(&mut self) {
        let _ = self.arm.follow(self.world.hand_pos());
        self.hold_hand_on_arm();
    }

    /// After a teleport of the hand: a full IK solve for its new position, then the hold.
    pub(crate) fn arm_place_at_hand(&mut self) {
        let _ = self.arm.place(self.world.hand_pos());
        self.hold_hand_on_arm();
    }

    /// Keeps the hand within [`HAND_HOLD_RADIUS`] of the arm's hand point. A gap above it after
    /// the step's IK gets up to [`HOLD_EXTRA_TRACKS`] further tracking calls on the position
    /// alone (so a fast hand the IK has not caught up with, or one the weighted IK would trade
    /// for orientation, is reached, not held); a gap that remains is the edge of the position
    /// workspace, and [`World::hold_hand`](crate::metaworld::world::World::hold_hand) moves the
    /// hand back onto the arm. Holding on the position-only reach keeps the held hand still:
    /// the weighted IK's compromise point shifts with its target, and a hand held on it creeps
    /// (measured: a 2–4 cm cycle at a far corner). Inside the reach the IK's residual stays
    /// below the radius and nothing changes.
    fn hold_hand_on_arm(&mut self) {
        let hand = self.world.hand_pos();
        let mut extra = 0;
        while self.arm_gap(hand) > HAND_HOLD_RADIUS && extra < HOLD_EXTRA_TRACKS {
            if self.arm.follow_position(hand).is_err() {
                break;
            }
            extra += 1;
        }
        let anchor = self.arm.hand_pose().translation.vector;
        let (low, high) = self.task.hand_bounds();
        self.hand_held =
            self.world
                .hold_hand([anchor.x, anchor.y, anchor.z], HAND_HOLD_RADIUS, low, high);
    }

    /// Distance of `hand` from the arm's hand point (m).
    fn arm_gap(&self, hand: [f64; 3]) -> f64 {
        (Vector3::from(hand) - self.arm.hand_pose().translation.vector).norm()
    }

    /// At reset: the cached reset pose.
    pub(crate) fn arm_reset(&mut self) {
        self.hand_held = false;
        self.arm.set_joint_positions(self.arm_reset_pose);
    }
}
