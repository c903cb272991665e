//! The arm's links as [`Shape`]s for renderers: every URDF visual at its world pose.

use nalgebra::Isometry3;

use super::Arm;
use crate::visual::{Shape, VisualPose, VisualRole};

impl Arm {
    /// Appends every link's visual primitives at their world poses (role [`VisualRole::Arm`])
    /// to `out`, which is not cleared.
    pub fn visual_shapes(&self, out: &mut Vec<Shape>) {
        for (link, pose) in self.model.links().iter().zip(self.link_poses()) {
            for v in &link.visuals {
                out.push(Shape {
                    pose: visual_pose(&(pose * v.origin)),
                    geometry: v.geometry,
                    colour: v.colour,
                    role: VisualRole::Arm,
                });
            }
        }
    }

    /// The links' names and world poses at the current joint angles, root first.
    pub fn link_world_poses(&self) -> impl Iterator<Item = (&str, VisualPose)> + '_ {
        self.model
            .links()
            .iter()
            .zip(self.link_poses())
            .map(|(link, pose)| (link.name.as_str(), visual_pose(pose)))
    }
}

/// An isometry as a [`VisualPose`] (quaternion `(w, x, y, z)`).
pub fn visual_pose(pose: &Isometry3<f64>) -> VisualPose {
    let t = pose.translation.vector;
    let r = pose.rotation.quaternion();
    VisualPose {
        position: [t.x, t.y, t.z],
        rotation: [r.w, r.i, r.j, r.k],
    }
}
