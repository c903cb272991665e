//! A fixed pinhole camera: where it stands, what it looks at, its vertical field of view and the
//! image size. Pixel `(i, j)` covers `[i, i+1) × [j, j+1)` with `(0, 0)` the top-left corner, so
//! the point the camera looks at lands on `(width/2, height/2)`.

use super::RenderError;
use super::math::{cross, dot, normalize, sub};

/// A pinhole camera with a vertical field of view, looking from `eye` at `target`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Position of the pinhole (world, m).
    pub eye: [f64; 3],
    /// The point at the image centre (world, m).
    pub target: [f64; 3],
    /// The world direction that appears upwards in the image (need not be orthogonal to the view).
    pub up: [f64; 3],
    /// Vertical field of view (degrees), in `(0, 180)`.
    pub fov_y_deg: f64,
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Distance of the near clipping plane (m): geometry closer than this is cut away.
    pub near: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Self::corner()
    }
}

impl Camera {
    /// Largest accepted image side (pixels).
    pub const MAX_SIDE: u32 = 8192;

    /// The default view, like Meta-World's `corner` cameras: from the front right of the table
    /// (the robot's side, `y < 0.2`) and above it, looking down at the work space; 320×240, 42°
    /// vertical fov. The whole Sawyer (base at the origin, on the left), the hand's work space,
    /// every task's object and the attack target `(0.45, 0.70, 0.25)` are in view.
    pub fn corner() -> Self {
        Self {
            eye: [1.1, -0.25, 0.8],
            target: [-0.05, 0.62, 0.25],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 42.0,
            width: 320,
            height: 240,
            near: 0.05,
        }
    }

    /// The same camera with another image size.
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// Checks that the camera can produce an image: sides in `1..=MAX_SIDE`, fov in `(0°, 180°)`,
    /// `eye ≠ target`, `up` not along the view, `near > 0`, everything finite.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |reason: String| Err(RenderError::InvalidConfig { reason });
        for (name, side) in [("width", self.width), ("height", self.height)] {
            if side == 0 || side > Self::MAX_SIDE {
                return bad(format!(
                    "camera {name} {side} is not in 1..={}",
                    Self::MAX_SIDE
                ));
            }
        }
        if !(self.fov_y_deg > 0.0 && self.fov_y_deg < 180.0) {
            return bad(format!(
                "camera fov_y_deg {} is not in (0, 180)",
                self.fov_y_deg
            ));
        }
        if !(self.near > 0.0 && self.near.is_finite()) {
            return bad(format!(
                "camera near {} is not a positive number",
                self.near
            ));
        }
        let finite = |v: [f64; 3]| v.iter().all(|x| x.is_finite());
        if !(finite(self.eye) && finite(self.target) && finite(self.up)) {
            return bad(format!(
                "camera eye {:?}, target {:?} or up {:?} is not finite",
                self.eye, self.target, self.up
            ));
        }
        let Some(forward) = normalize(sub(self.target, self.eye)) else {
            return bad(format!("camera eye and target are both {:?}", self.eye));
        };
        let along = normalize(self.up).map_or(1.0, |u| dot(u, forward).abs());
        if along > 1.0 - 1e-9 {
            return bad(format!(
                "camera up {:?} is zero or along the view direction",
                self.up
            ));
        }
        Ok(())
    }

    /// The camera's orthonormal axes `(right, up, forward)` in world coordinates (a valid camera).
    pub fn axes(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let forward = normalize(sub(self.target, self.eye)).unwrap_or([0.0, 1.0, 0.0]);
        let right = normalize(cross(forward, self.up)).unwrap_or([1.0, 0.0, 0.0]);
        let up = cross(right, forward);
        (right, up, forward)
    }

    /// Focal length in pixels: `(height/2) / tan(fov/2)`.
    pub fn focal_px(&self) -> f64 {
        0.5 * f64::from(self.height) / (0.5 * self.fov_y_deg.to_radians()).tan()
    }

    /// World point `p` in camera coordinates `(x right, y up, z depth along the view)`.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let (r, u, f) = self.axes();
        let d = sub(p, self.eye);
        [dot(d, r), dot(d, u), dot(d, f)]
    }

    /// Pixel coordinates `(x, y)` (y down) and depth of the camera-space point `c`; `c[2]` must be
    /// positive.
    pub(crate) fn project_camera(&self, c: [f64; 3], focal: f64) -> [f64; 3] {
        let cx = 0.5 * f64::from(self.width);
        let cy = 0.5 * f64::from(self.height);
        [cx + focal * c[0] / c[2], cy - focal * c[1] / c[2], c[2]]
    }

    /// Where the world point `p` appears: pixel coordinates `(x, y)` (y down, `(0, 0)` the image's
    /// top-left corner) and its depth (m), or `None` if it is not in front of the near plane. The
    /// coordinates may lie outside the image.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let c = self.to_camera(p);
        (c[2] >= self.near).then(|| self.project_camera(c, self.focal_px()))
    }
}
