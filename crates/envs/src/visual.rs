//! What a scene looks like: coloured primitive shapes at world poses, for renderers.
//!
//! Environments that can be drawn implement [`Visual`]: they append the shapes of their current
//! state (bodies, links of a robot, markers such as an attack target) to a caller's buffer. The
//! shapes are plain data in world coordinates (metres, z up), so a renderer needs nothing else.

/// A rigid pose: a position and a unit quaternion `(w, x, y, z)` rotating local to world axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisualPose {
    /// Position of the shape's local origin in world coordinates (m).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `(w, x, y, z)`.
    pub rotation: [f64; 4],
}

impl VisualPose {
    /// A pose at `position` with no rotation.
    pub fn at(position: [f64; 3]) -> Self {
        Self {
            position,
            rotation: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// A primitive shape in its local frame, centred at the local origin (URDF conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometry {
    /// A box with these half extents along local x, y, z (m).
    Cuboid {
        /// Half extents (m).
        half_extents: [f64; 3],
    },
    /// A cylinder along local z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half of the length along z (m).
        half_length: f64,
    },
    /// A capsule along local z: a cylinder of `half_length` with hemispherical caps.
    Capsule {
        /// Radius (m).
        radius: f64,
        /// Half of the cylindrical part's length along z (m).
        half_length: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
}

/// What a shape is, so a renderer can colour or hide kinds of shapes consistently.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VisualRole {
    /// The table, walls and other fixed scenery.
    Scenery,
    /// A link of the robot arm.
    Arm,
    /// The hand and fingers.
    Gripper,
    /// The task's manipulated object (drawer, faucet, window, door, …).
    Object,
    /// A marker that is not a body: a goal or an attack target.
    Marker,
    /// A body of a locomotion robot (torso, limbs).
    Body,
}

/// One coloured primitive at a world pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Where the shape's local frame is.
    pub pose: VisualPose,
    /// The primitive in its local frame.
    pub geometry: Geometry,
    /// Base colour, linear RGB in `[0, 1]`.
    pub colour: [f32; 3],
    /// What the shape is.
    pub role: VisualRole,
}

/// An environment (or anything) whose current state can be drawn.
pub trait Visual {
    /// Appends the shapes of the current state to `out` (which is not cleared).
    fn visual_shapes(&self, out: &mut Vec<Shape>);
}
