//! Building an [`ArmModel`] from URDF text with `urdf-rs`, with typed errors for anything the
//! kinematics cannot use (`docs/envs.md` §3).

use std::collections::HashMap;

use nalgebra::{Unit, Vector3};
use urdf_rs::JointType;

use super::ArmError;
use super::kinematics::{ArmModel, DOF, JointLimits, Link, LinkVisual, urdf_origin};
use crate::visual::Geometry;

/// Colour of a visual whose material names no colour (linear RGB).
const DEFAULT_COLOUR: [f32; 3] = [0.6, 0.6, 0.6];

impl ArmModel {
    /// Parses `urdf` and builds the tree ending at link `hand`.
    ///
    /// Requirements (each violation is a distinct [`ArmError`]): well-formed URDF; one root;
    /// every joint names existing links, no link has two parents, no cycles; joints are
    /// `fixed` or `revolute` with a non-zero axis and `lower ≤ upper` finite limits; exactly
    /// [`DOF`] revolute joints, all on the path from the root to `hand`; visuals are boxes,
    /// cylinders, capsules or spheres with positive finite sizes.
    pub fn from_urdf(urdf: &str, hand: &str) -> Result<Self, ArmError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| ArmError::Urdf {
            reason: e.to_string(),
        })?;
        let tree = LinkTree::new(&robot)?;
        let colours: HashMap<&str, [f32; 3]> = robot
            .materials
            .iter()
            .filter_map(|m| m.color.as_ref().map(|c| (m.name.as_str(), rgb(c.rgba.0))))
            .collect();
        // The links in breadth-first order, each with its visuals and the joint attaching it.
        let mut links = Vec::with_capacity(tree.order.len());
        let mut joints = Vec::new();
        for &old in &tree.order {
            let src = &robot.links[old];
            let mut link = Link {
                name: src.name.clone(),
                parent: None,
                origin: nalgebra::Isometry3::identity(),
                joint: None,
                visuals: link_visuals(src, &colours)?,
            };
            if let Some(ji) = tree.parent_joint[old] {
                let j = &robot.joints[ji];
                link.parent = Some(tree.new_index[tree.find(&j.parent.link)?]);
                link.origin = urdf_origin(j.origin.xyz.0, j.origin.rpy.0);
                attach_joint(j, &mut link, &mut joints)?;
            }
            links.push(link);
        }
        if joints.len() != DOF {
            return Err(ArmError::JointCount {
                expected: DOF,
                got: joints.len(),
            });
        }
        let hand = tree.new_index[tree.find(hand)?];
        let dof_links = dof_links(&links, &joints, hand)?;
        Ok(Self {
            links,
            joints,
            hand,
            dof_links,
        })
    }
}

/// The URDF's links as a tree: names to indices, the joint attaching each link, and the
/// breadth-first order from the single root (parents before children).
struct LinkTree<'r> {
    link_index: HashMap<&'r str, usize>,
    /// `parent_joint[child]` = index of the joint attaching it.
    parent_joint: Vec<Option<usize>>,
    /// URDF link indices, breadth-first from the root.
    order: Vec<usize>,
    /// `new_index[urdf index]` = position in `order`.
    new_index: Vec<usize>,
}

impl<'r> LinkTree<'r> {
    /// Checks unique names, known links, one parent per link, one root and no cycles.
    fn new(robot: &'r urdf_rs::Robot) -> Result<Self, ArmError> {
        let link_index: HashMap<&str, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect();
        if link_index.len() != robot.links.len() {
            return Err(ArmError::Urdf {
                reason: "two links share a name".into(),
            });
        }
        let mut tree = LinkTree {
            link_index,
            parent_joint: vec![None; robot.links.len()],
            order: Vec::new(),
            new_index: vec![usize::MAX; robot.links.len()],
        };
        for (ji, joint) in robot.joints.iter().enumerate() {
            let child = tree.find(&joint.child.link)?;
            tree.find(&joint.parent.link)?;
            if tree.parent_joint[child].replace(ji).is_some() {
                return Err(ArmError::Urdf {
                    reason: format!("link `{}` has two parent joints", joint.child.link),
                });
            }
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&i| tree.parent_joint[i].is_none())
            .collect();
        if roots.len() != 1 {
            return Err(ArmError::Urdf {
                reason: format!("expected one root link, found {}", roots.len()),
            });
        }
        // Breadth-first from the root: parents before children.
        tree.order.push(roots[0]);
        tree.new_index[roots[0]] = 0;
        let mut head = 0;
        while head < tree.order.len() {
            let parent = tree.order[head];
            head += 1;
            for joint in &robot.joints {
                if tree.find(&joint.parent.link)? == parent {
                    let child = tree.find(&joint.child.link)?;
                    tree.new_index[child] = tree.order.len();
                    tree.order.push(child);
                }
            }
        }
        if tree.order.len() != robot.links.len() {
            return Err(ArmError::Urdf {
                reason: "the joints form a cycle".into(),
            });
        }
        Ok(tree)
    }

    /// The URDF index of link `name`.
    fn find(&self, name: &str) -> Result<usize, ArmError> {
        self.link_index
            .get(name)
            .copied()
            .ok_or_else(|| ArmError::UnknownLink { name: name.into() })
    }
}

/// The visuals of `src`, each coloured by its own material, else by the named material of
/// `colours`, else [`DEFAULT_COLOUR`].
fn link_visuals(
    src: &urdf_rs::Link,
    colours: &HashMap<&str, [f32; 3]>,
) -> Result<Vec<LinkVisual>, ArmError> {
    src.visual
        .iter()
        .map(|v| {
            let colour = v.material.as_ref().map_or(DEFAULT_COLOUR, |m| {
                m.color.as_ref().map_or_else(
                    || {
                        colours
                            .get(m.name.as_str())
                            .copied()
                            .unwrap_or(DEFAULT_COLOUR)
                    },
                    |c| rgb(c.rgba.0),
                )
            });
            Ok(LinkVisual {
                origin: urdf_origin(v.origin.xyz.0, v.origin.rpy.0),
                geometry: geometry(&src.name, &v.geometry)?,
                colour,
            })
        })
        .collect()
}

/// Sets `link`'s joint from the URDF joint `j` attaching it: nothing for `fixed`; for
/// `revolute`, the next degree of freedom with its axis and limits (checked); any other kind
/// is refused.
fn attach_joint(
    j: &urdf_rs::Joint,
    link: &mut Link,
    joints: &mut Vec<JointLimits>,
) -> Result<(), ArmError> {
    match j.joint_type {
        JointType::Fixed => Ok(()),
        JointType::Revolute => {
            let axis = Vector3::from(j.axis.xyz.0);
            let (lower, upper) = (j.limit.lower, j.limit.upper);
            if !(axis.norm() > 1e-9 && axis.iter().all(|v| v.is_finite())) {
                return Err(ArmError::Urdf {
                    reason: format!("joint `{}` has a zero axis", j.name),
                });
            }
            if !(lower.is_finite() && upper.is_finite() && lower <= upper) {
                return Err(ArmError::JointLimits {
                    joint: j.name.clone(),
                    lower,
                    upper,
                });
            }
            link.joint = Some((joints.len(), Unit::new_normalize(axis)));
            joints.push(JointLimits {
                name: j.name.clone(),
                lower,
                upper,
            });
            Ok(())
        }
        ref other => Err(ArmError::UnsupportedJoint {
            joint: j.name.clone(),
            kind: format!("{other:?}").to_lowercase(),
        }),
    }
}

/// The link of every degree of freedom, walking up from the hand: every revolute joint must
/// move the hand.
fn dof_links(
    links: &[Link],
    joints: &[JointLimits],
    hand: usize,
) -> Result<[usize; DOF], ArmError> {
    let mut dof_links = [usize::MAX; DOF];
    let mut at = Some(hand);
    while let Some(i) = at {
        if let Some((dof, _)) = links[i].joint {
            dof_links[dof] = i;
        }
        at = links[i].parent;
    }
    if let Some(dof) = dof_links.iter().position(|&l| l == usize::MAX) {
        return Err(ArmError::JointOffChain {
            joint: joints[dof].name.clone(),
            hand: hand_name(links, hand),
        });
    }
    Ok(dof_links)
}

fn hand_name(links: &[Link], hand: usize) -> String {
    links[hand].name.clone()
}

fn rgb(rgba: [f64; 4]) -> [f32; 3] {
    [rgba[0] as f32, rgba[1] as f32, rgba[2] as f32]
}

/// A URDF geometry as a [`Geometry`] (half sizes), or an error for meshes and bad sizes.
fn geometry(link: &str, g: &urdf_rs::Geometry) -> Result<Geometry, ArmError> {
    let bad = |what: &str| ArmError::Geometry {
        link: link.into(),
        reason: what.into(),
    };
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let out = match *g {
        urdf_rs::Geometry::Box { size } => {
            if !size.iter().all(|&v| positive(v)) {
                return Err(bad("box size must be positive and finite"));
            }
            Geometry::Cuboid {
                half_extents: size.0.map(|v| 0.5 * v),
            }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            if !(positive(radius) && positive(length)) {
                return Err(bad(
                    "cylinder radius and length must be positive and finite",
                ));
            }
            Geometry::Cylinder {
                radius,
                half_length: 0.5 * length,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            if !(positive(radius) && positive(length)) {
                return Err(bad("capsule radius and length must be positive and finite"));
            }
            Geometry::Capsule {
                radius,
                half_length: 0.5 * length,
            }
        }
        urdf_rs::Geometry::Sphere { radius } => {
            if !positive(radius) {
                return Err(bad("sphere radius must be positive and finite"));
            }
            Geometry::Sphere { radius }
        }
        urdf_rs::Geometry::Mesh { .. } => {
            return Err(bad("meshes are not supported (primitive geometry only)"));
        }
    };
    Ok(out)
}
