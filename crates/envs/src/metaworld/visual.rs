//! What a Meta-World scene looks like ([`Visual`] for [`MetaWorld`]): one shape per rapier
//! collider at its current world pose, the Sawyer arm's links
//! ([`MetaWorld::arm_visual_shapes`], role [`VisualRole::Arm`]), and two markers.
//!
//! The colliders are read generically, so every task (and any task added later) is drawn without
//! code of its own:
//! * **Role** by the collider's body: no body (the table and its retaining walls) is
//!   [`VisualRole::Scenery`]; the hand's colliders (gripper base, claws) are
//!   [`VisualRole::Gripper`]; every other body is the task's [`VisualRole::Object`], coloured
//!   [`OBJECT_FIXED_COLOUR`] if it is fixed (drawer case, faucet base, window frame) and
//!   [`OBJECT_MOVING_COLOUR`] if it moves (drawer, handle, pane).
//! * **Hidden**: sensors, and physics helpers the gripper can never touch, such as the probe
//!   spheres and end-stop boxes that realise the object joints' rigid limits (their collision
//!   groups neither contain nor accept the gripper's).
//! * **Shapes**: cuboids, balls, capsules (any axis) and cylinders (rapier's are along y) map to
//!   [`Geometry`]; round cuboids and round cylinders are drawn with their border added; compound
//!   shapes part by part; any other shape as its local bounding box.
//! * **Markers**: a sphere at the attack target ([`MetaWorld::attack_target`], RAT's
//!   [`ATTACK_TARGET`](super::ATTACK_TARGET) by default) and one at the task's goal (after the
//!   first reset).

use rapier3d::prelude::*;

use super::MetaWorld;
use super::world::{GRIPPER, World};
use crate::visual::{Geometry, Shape, Visual, VisualPose, VisualRole};

/// Colour of the table and walls (light wood).
pub const SCENERY_COLOUR: [f32; 3] = [0.55, 0.38, 0.22];
/// Colour of the gripper (dark grey).
pub const GRIPPER_COLOUR: [f32; 3] = [0.12, 0.12, 0.14];
/// Colour of the fixed parts of the task object (blue grey).
pub const OBJECT_FIXED_COLOUR: [f32; 3] = [0.30, 0.38, 0.50];
/// Colour of the moving parts of the task object (orange).
pub const OBJECT_MOVING_COLOUR: [f32; 3] = [0.85, 0.40, 0.08];
/// Colour of the attack-target marker (magenta: apart from the arm's red links, the orange
/// object and the green goal).
pub const ATTACK_TARGET_COLOUR: [f32; 3] = [0.85, 0.10, 0.85];
/// Colour of the goal marker (green).
pub const GOAL_COLOUR: [f32; 3] = [0.05, 0.75, 0.15];
/// Radius of the attack-target marker (m).
pub const ATTACK_TARGET_RADIUS: f64 = 0.025;
/// Radius of the goal marker (m).
pub const GOAL_RADIUS: f64 = 0.015;

impl Visual for MetaWorld {
    fn visual_shapes(&self, out: &mut Vec<Shape>) {
        collider_shapes(&self.world, out);
        self.arm_visual_shapes(out);
        out.push(marker(
            self.attack_target,
            ATTACK_TARGET_RADIUS,
            ATTACK_TARGET_COLOUR,
        ));
        if !self.needs_reset {
            out.push(marker(self.target, GOAL_RADIUS, GOAL_COLOUR));
        }
    }
}

/// Appends one shape per visible collider of `world` (see the [module docs](self)).
pub fn collider_shapes(world: &World, out: &mut Vec<Shape>) {
    let bodies = &world.physics.bodies;
    for (_, collider) in world.physics.colliders.iter() {
        if !is_visible(collider) {
            continue;
        }
        let (pose, role, colour) = match collider.parent() {
            None => (*collider.position(), VisualRole::Scenery, SCENERY_COLOUR),
            Some(handle) => {
                let body = &bodies[handle];
                // The body's pose is current even before the next physics step (resets move
                // bodies directly); the collider's cached world pose may not be.
                let local = collider
                    .position_wrt_parent()
                    .copied()
                    .unwrap_or(Pose::IDENTITY);
                let pose = *body.position() * local;
                if handle == world.hand {
                    (pose, VisualRole::Gripper, GRIPPER_COLOUR)
                } else if body.is_fixed() {
                    (pose, VisualRole::Object, OBJECT_FIXED_COLOUR)
                } else {
                    (pose, VisualRole::Object, OBJECT_MOVING_COLOUR)
                }
            }
        };
        push_shape(collider.shape(), &pose, role, colour, out);
    }
}

/// Whether a person should see `collider`: not a sensor, and touchable by the gripper (or part
/// of it).
fn is_visible(collider: &Collider) -> bool {
    let groups = collider.collision_groups();
    !collider.is_sensor()
        && (groups.memberships.intersects(GRIPPER) || groups.filter.intersects(GRIPPER))
}

/// Appends the shape(s) of the parry `shape` at the world `pose`.
fn push_shape(
    shape: &dyn rapier3d::parry::shape::Shape,
    pose: &Pose,
    role: VisualRole,
    colour: [f32; 3],
    out: &mut Vec<Shape>,
) {
    let mut push = |local: Pose, geometry: Geometry| {
        out.push(Shape {
            pose: visual_pose(&(*pose * local)),
            geometry,
            colour,
            role,
        });
    };
    let f = f64::from;
    // Rapier's cylinders run along local y, ours along z: a −90° turn about x maps z to y.
    let z_to_y = Pose::from_parts(
        Vector::ZERO,
        Rotation::from_axis_angle(Vector::X, -std::f32::consts::FRAC_PI_2),
    );
    if let Some(c) = shape.as_cuboid() {
        push(Pose::IDENTITY, cuboid(c.half_extents));
    } else if let Some(b) = shape.as_ball() {
        push(
            Pose::IDENTITY,
            Geometry::Sphere {
                radius: f(b.radius),
            },
        );
    } else if let Some(c) = shape.as_capsule() {
        let (a, b) = (c.segment.a, c.segment.b);
        let half = 0.5 * (b - a).length();
        let centre = 0.5 * (a + b);
        if half > 0.0 {
            let turn = Rotation::from_rotation_arc(Vector::Z, (b - a) / (2.0 * half));
            push(
                Pose::from_parts(centre, turn),
                Geometry::Capsule {
                    radius: f(c.radius),
                    half_length: f(half),
                },
            );
        } else {
            let sphere = Geometry::Sphere {
                radius: f(c.radius),
            };
            push(Pose::from_translation(centre), sphere);
        }
    } else if let Some(c) = shape.as_cylinder() {
        let geometry = Geometry::Cylinder {
            radius: f(c.radius),
            half_length: f(c.half_height),
        };
        push(z_to_y, geometry);
    } else if let Some(r) = shape.as_round_cuboid() {
        push(
            Pose::IDENTITY,
            cuboid(r.inner_shape.half_extents + Vector::splat(r.border_radius)),
        );
    } else if let Some(r) = shape.as_round_cylinder() {
        let b = r.border_radius;
        let geometry = Geometry::Cylinder {
            radius: f(r.inner_shape.radius + b),
            half_length: f(r.inner_shape.half_height + b),
        };
        push(z_to_y, geometry);
    } else if let Some(compound) = shape.as_compound() {
        for (local, part) in compound.shapes() {
            push_shape(part.as_ref(), &(*pose * *local), role, colour, out);
        }
    } else {
        let aabb = shape.compute_local_aabb();
        let half = 0.5 * (aabb.maxs - aabb.mins);
        push(Pose::from_translation(aabb.center()), cuboid(half));
    }
}

fn cuboid(half: Vector) -> Geometry {
    Geometry::Cuboid {
        half_extents: [half.x, half.y, half.z].map(f64::from),
    }
}

fn visual_pose(p: &Pose) -> VisualPose {
    let (t, r) = (p.translation, p.rotation);
    VisualPose {
        position: [t.x, t.y, t.z].map(f64::from),
        rotation: [r.w, r.x, r.y, r.z].map(f64::from),
    }
}

fn marker(at: [f64; 3], radius: f64, colour: [f32; 3]) -> Shape {
    Shape {
        pose: VisualPose::at(at),
        geometry: Geometry::Sphere { radius },
        colour,
        role: VisualRole::Marker,
    }
}
