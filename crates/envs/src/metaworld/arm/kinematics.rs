//! The arm's kinematic tree, forward kinematics and the hand Jacobian (`docs/envs.md` §3).
//!
//! Every joint of the tree is fixed or revolute about an axis of its child frame, located at the
//! child frame's origin (URDF convention: `child = parent · origin · rot(axis, q)`). Exactly
//! [`DOF`] joints are revolute; all of them lie on the path from the root to the hand frame.

use nalgebra::{Isometry3, SMatrix, Translation3, Unit, UnitQuaternion, Vector3};

use crate::visual::Geometry;

/// Degrees of freedom of the Sawyer arm (`right_j0` … `right_j6`).
pub const DOF: usize = 7;

/// The hand's geometric Jacobian: 6 rows (linear, angular velocity) by [`DOF`] columns.
pub type Jacobian = SMatrix<f64, 6, DOF>;

/// Joint angles of the arm (rad), `right_j0` first.
pub type JointVector = nalgebra::SVector<f64, DOF>;

/// One primitive visual of a link, in the link frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkVisual {
    /// Pose of the primitive's centre in the link frame.
    pub origin: Isometry3<f64>,
    /// The primitive (URDF conventions: cylinders along local z, centred).
    pub geometry: Geometry,
    /// Base colour, linear RGB in `[0, 1]` (the URDF material's `rgba` without alpha).
    pub colour: [f32; 3],
}

/// One link of the tree and the joint that attaches it to its parent.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// The URDF link name.
    pub name: String,
    /// Index of the parent link (`None` for the root); always smaller than this link's index.
    pub parent: Option<usize>,
    /// Pose of the joint frame in the parent frame (the URDF joint `<origin>`).
    pub origin: Isometry3<f64>,
    /// The joint's degree of freedom (`0..DOF`) and unit axis in the joint frame, if revolute.
    pub joint: Option<(usize, Unit<Vector3<f64>>)>,
    /// The link's visual primitives.
    pub visuals: Vec<LinkVisual>,
}

/// A revolute joint's name and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// The URDF joint name (`right_j0`, …).
    pub name: String,
    /// Lower limit (rad).
    pub lower: f64,
    /// Upper limit (rad).
    pub upper: f64,
}

/// The kinematic tree of the arm, built from a URDF by [`ArmModel::from_urdf`].
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    /// Links in topological order (every parent before its children), the root first.
    pub(crate) links: Vec<Link>,
    /// The revolute joints, by degree of freedom.
    pub(crate) joints: Vec<JointLimits>,
    /// Index of the hand link (the end of the chain the IK drives).
    pub(crate) hand: usize,
    /// For each degree of freedom, the index of the link its joint moves.
    pub(crate) dof_links: [usize; DOF],
}

impl ArmModel {
    /// The links, root first, parents before children.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// The revolute joints' names and limits, `right_j0` first.
    pub fn joints(&self) -> &[JointLimits] {
        &self.joints
    }

    /// Index of the hand link in [`links`](Self::links).
    pub fn hand_index(&self) -> usize {
        self.hand
    }

    /// Lower joint limits (rad).
    pub fn lower(&self) -> JointVector {
        JointVector::from_fn(|i, _| self.joints[i].lower)
    }

    /// Upper joint limits (rad).
    pub fn upper(&self) -> JointVector {
        JointVector::from_fn(|i, _| self.joints[i].upper)
    }

    /// `q` clamped into the joint limits.
    pub fn clamp(&self, q: &JointVector) -> JointVector {
        JointVector::from_fn(|i, _| q[i].clamp(self.joints[i].lower, self.joints[i].upper))
    }

    /// World poses of every link at joint angles `q`, written into `poses` (resized to the link
    /// count; no allocation once it has that length).
    pub fn forward(&self, q: &JointVector, poses: &mut Vec<Isometry3<f64>>) {
        poses.resize(self.links.len(), Isometry3::identity());
        for (i, link) in self.links.iter().enumerate() {
            let parent = link.parent.map_or_else(Isometry3::identity, |p| poses[p]);
            let mut pose = parent * link.origin;
            if let Some((dof, axis)) = link.joint {
                pose *= UnitQuaternion::from_axis_angle(&axis, q[dof]);
            }
            poses[i] = pose;
        }
    }

    /// World pose of the hand frame at `q`.
    pub fn hand_pose(&self, q: &JointVector) -> Isometry3<f64> {
        let mut poses = Vec::with_capacity(self.links.len());
        self.forward(q, &mut poses);
        poses[self.hand]
    }

    /// Geometric Jacobian of the hand frame from link poses computed by
    /// [`forward`](Self::forward): rows 0..3 the linear velocity of the hand origin, rows 3..6
    /// the angular velocity (world frame), per unit joint velocity. Column `j` of a revolute
    /// joint with world axis `a` at point `p` is `(a × (x_hand − p), a)`.
    pub fn jacobian(&self, poses: &[Isometry3<f64>]) -> Jacobian {
        let x = poses[self.hand].translation.vector;
        let mut jac = Jacobian::zeros();
        for (dof, &li) in self.dof_links.iter().enumerate() {
            let axis = self.links[li]
                .joint
                .map_or_else(Vector3::z_axis, |(_, a)| a);
            let pose = &poses[li];
            let a = pose.rotation * axis.into_inner();
            let lin = a.cross(&(x - pose.translation.vector));
            jac.fixed_view_mut::<3, 1>(0, dof).copy_from(&lin);
            jac.fixed_view_mut::<3, 1>(3, dof).copy_from(&a);
        }
        jac
    }
}

/// A URDF `<origin xyz rpy>` as an isometry: `R = Rz(yaw)·Ry(pitch)·Rx(roll)`.
pub fn urdf_origin(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}
