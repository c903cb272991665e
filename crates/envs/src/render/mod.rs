//! CPU software rendering of [`Visual`] scenes, and PNG / animated-GIF writers.
//!
//! No window, no GPU: [`Renderer`] tessellates every [`Shape`] from cached unit meshes
//! (boxes, capped cylinders, spheres; a capsule is a tube and two hemispheres), shades the
//! vertices (Lambert from a directional light, a weaker headlight along the view, ambient), and
//! draws the triangles with a z-buffered rasteriser seen by a fixed pinhole [`Camera`] (default
//! [`Camera::corner`], 320×240). Pixels are a pure function of the shapes and the
//! [`RenderConfig`]: the same scene gives the same bytes. With `supersample = s` the image is
//! drawn at `s×` the size and box-filtered down in linear RGB (anti-aliasing); colours are linear
//! RGB in `[0, 1]` and written as 8-bit sRGB.
//!
//! [`write_png`] and [`GifWriter`] write files atomically: a temporary file in the destination's
//! directory, fsynced, then renamed over the destination, so a failed or interrupted write never
//! leaves a partial image (nor a temporary file).
//!
//! ```
//! use envs::render::{Renderer, RenderConfig};
//! use envs::{Env, Info, MetaWorld, Task};
//!
//! let mut env = MetaWorld::new(Task::DrawerOpen, 0);
//! let (mut obs, mut info) = (vec![0.0; 39], Info::new());
//! env.reset(Some(0), &mut obs, &mut info)?;
//! let mut renderer = Renderer::new(RenderConfig::default())?;
//! let frame = renderer.render(&env);
//! assert_eq!((frame.width(), frame.height()), (320, 240));
//! assert!(frame.count_not(RenderConfig::default().background) > 320 * 240 / 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Measured on the project machine (2 vCPU, other builds running): one default frame (320×240,
//! `supersample = 2`) of the reset drawer-open scene with the arm, median 4.3 ms on one thread
//! (`cargo xtask bench --suite envs`, row `render_frame/drawer-open`); a whole 500-step episode
//! with `battle render` (126 frames, GIF palettes included) takes about 2 s.

mod camera;
mod encode;
mod error;
mod frame;
mod math;
mod mesh;
mod raster;

pub use camera::Camera;
pub use encode::{GifWriter, encode_gif, encode_png, read_gif, read_png, write_png};
pub use error::RenderError;
pub use frame::Frame;

use crate::visual::{Shape, Visual};
use math::{dot, mat_vec, normalize, rotation_matrix, sub, unit_quat};
use mesh::UnitMeshes;
use raster::{CamVertex, Raster};

/// The default background colour (sRGB, a pale blue grey).
pub const DEFAULT_BACKGROUND: [u8; 3] = [206, 218, 232];

/// Lighting, background and sampling of a [`Renderer`], with its [`Camera`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderConfig {
    /// The camera (its size is the output frame's).
    pub camera: Camera,
    /// Direction towards the directional light (world; need not be unit length).
    pub light_direction: [f64; 3],
    /// Ambient intensity (lights every surface).
    pub ambient: f32,
    /// Intensity of the directional light (Lambert, `max(0, n·l)`).
    pub diffuse: f32,
    /// Intensity of a light at the camera (Lambert against the view direction), so faces the
    /// main light misses still show their shape.
    pub headlight: f32,
    /// Colour of pixels no shape covers (sRGB).
    pub background: [u8; 3],
    /// Samples per pixel along each axis (1 = none, 2 = 4 samples per pixel), `1..=4`.
    pub supersample: u32,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            camera: Camera::corner(),
            light_direction: [0.4, -0.6, 1.0],
            ambient: 0.25,
            diffuse: 0.6,
            headlight: 0.25,
            background: DEFAULT_BACKGROUND,
            supersample: 2,
        }
    }
}

impl RenderConfig {
    /// Checks the camera (at the supersampled size too), the light and the intensities.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |reason: String| Err(RenderError::InvalidConfig { reason });
        if !(1..=4).contains(&self.supersample) {
            return bad(format!("supersample {} is not in 1..=4", self.supersample));
        }
        self.camera.validate()?;
        let c = self.camera;
        let s = self.supersample;
        if c.width * s > Camera::MAX_SIDE || c.height * s > Camera::MAX_SIDE {
            return bad(format!(
                "{}×{} supersampled {s}× exceeds {} pixels a side",
                c.width,
                c.height,
                Camera::MAX_SIDE
            ));
        }
        if normalize(self.light_direction).is_none() {
            return bad(format!(
                "light_direction {:?} is zero or not finite",
                self.light_direction
            ));
        }
        for (name, v) in [
            ("ambient", self.ambient),
            ("diffuse", self.diffuse),
            ("headlight", self.headlight),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("{name} {v} is not a non-negative number"));
            }
        }
        Ok(())
    }
}

/// Draws [`Shape`]s into [`Frame`]s (see the [module docs](self)). Keeps its meshes and buffers
/// between frames, so rendering allocates nothing after the first frame.
#[derive(Debug, Clone)]
pub struct Renderer {
    config: RenderConfig,
    meshes: UnitMeshes,
    raster: Raster,
    vertices: Vec<CamVertex>,
    shapes: Vec<Shape>,
    /// One output row's sums of samples (scratch of `resolve`).
    sums: Vec<[f32; 3]>,
    /// 8-bit sRGB of linear intensity `i / (LUT_SIZE − 1)`.
    srgb: Vec<u8>,
    background: [f32; 3],
}

/// Entries of the linear → sRGB table: fine enough that every 8-bit sRGB value survives a round
/// trip through linear (the smallest gap between two 8-bit codes is 1/(255·12.92) ≈ 3·10⁻⁴).
const LUT_SIZE: usize = 1 << 16;

impl Renderer {
    /// A renderer for `config` (validated).
    pub fn new(config: RenderConfig) -> Result<Self, RenderError> {
        config.validate()?;
        let srgb = (0..LUT_SIZE)
            .map(|i| {
                let l = i as f64 / (LUT_SIZE - 1) as f64;
                let s = if l <= 0.003_130_8 {
                    12.92 * l
                } else {
                    1.055 * l.powf(1.0 / 2.4) - 0.055
                };
                (s * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        Ok(Self {
            config,
            meshes: UnitMeshes::new(),
            raster: Raster::default(),
            vertices: Vec::new(),
            shapes: Vec::new(),
            sums: Vec::new(),
            srgb,
            background: config.background.map(srgb_to_linear),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    /// Moves the camera (e.g. a tracking camera following a robot), checked as
    /// [`RenderConfig::validate`] checks it; on error the camera is unchanged.
    pub fn set_camera(&mut self, camera: Camera) -> Result<(), RenderError> {
        let config = RenderConfig {
            camera,
            ..self.config
        };
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// Renders the current state of `scene` into a new frame.
    pub fn render(&mut self, scene: &dyn Visual) -> Frame {
        let mut frame = Frame::filled(0, 0, [0; 3]);
        self.render_into(scene, &mut frame);
        frame
    }

    /// Renders the current state of `scene` into `frame` (resized to the camera's size).
    pub fn render_into(&mut self, scene: &dyn Visual, frame: &mut Frame) {
        let mut shapes = std::mem::take(&mut self.shapes);
        shapes.clear();
        scene.visual_shapes(&mut shapes);
        self.render_shapes(&shapes, frame);
        self.shapes = shapes;
    }

    /// Renders `shapes` into `frame` (resized to the camera's size). Shapes with a non-finite
    /// pose or a non-positive size are skipped.
    pub fn render_shapes(&mut self, shapes: &[Shape], frame: &mut Frame) {
        let cfg = self.config;
        let s = cfg.supersample;
        let camera = cfg.camera;
        let hi = camera.with_size(camera.width * s, camera.height * s);
        self.raster.clear(hi, self.background);
        let (right, up, forward) = camera.axes();
        let light = normalize(cfg.light_direction).expect("validated");
        let view = forward.map(|x| -x);
        for shape in shapes {
            let pose = shape.pose;
            if !pose
                .position
                .iter()
                .chain(&pose.rotation)
                .all(|x| x.is_finite())
            {
                continue;
            }
            let Some(parts) = self.meshes.parts(&shape.geometry) else {
                continue;
            };
            let rot = rotation_matrix(unit_quat(pose.rotation));
            for part in parts.into_iter().flatten() {
                self.vertices.clear();
                for (p, n) in part.mesh.positions.iter().zip(&part.mesh.normals) {
                    let (sc, off) = (part.scale, part.offset);
                    let local = [
                        p[0] * sc[0] + off[0],
                        p[1] * sc[1] + off[1],
                        p[2] * sc[2] + off[2],
                    ];
                    let world = math::add(mat_vec(&rot, local), pose.position);
                    // Normals transform with the inverse scale.
                    let nl = normalize([n[0] / sc[0], n[1] / sc[1], n[2] / sc[2]]).unwrap_or(*n);
                    let nw = mat_vec(&rot, nl);
                    let intensity = cfg.ambient
                        + cfg.diffuse * dot(nw, light).max(0.0) as f32
                        + cfg.headlight * dot(nw, view).max(0.0) as f32;
                    let d = sub(world, camera.eye);
                    self.vertices.push(CamVertex {
                        pos: [dot(d, right), dot(d, up), dot(d, forward)],
                        colour: [
                            (shape.colour[0] * intensity).clamp(0.0, 1.0),
                            (shape.colour[1] * intensity).clamp(0.0, 1.0),
                            (shape.colour[2] * intensity).clamp(0.0, 1.0),
                        ],
                    });
                }
                for t in &part.mesh.triangles {
                    let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                    self.raster.triangle(a, b, c);
                }
            }
        }
        self.resolve(frame);
    }

    /// Box-filters the raster down to the camera's size and encodes it as sRGB.
    fn resolve(&mut self, frame: &mut Frame) {
        let camera = self.config.camera;
        let s = self.config.supersample as usize;
        frame.resize(camera.width, camera.height);
        let w = camera.width as usize;
        debug_assert_eq!(self.raster.width(), w * s);
        let norm = 1.0 / (s * s) as f32;
        let scale = (LUT_SIZE - 1) as f32;
        let mut sums = std::mem::take(&mut self.sums);
        sums.resize(w, [0.0; 3]);
        for (y, out_row) in frame.pixels_mut().chunks_exact_mut(3 * w).enumerate() {
            sums.fill([0.0; 3]);
            for sy in 0..s {
                let row = self.raster.colour_row(y * s + sy);
                for (sum, block) in sums.iter_mut().zip(row.chunks_exact(s)) {
                    for c in block {
                        *sum = [sum[0] + c[0], sum[1] + c[1], sum[2] + c[2]];
                    }
                }
            }
            for (px, sum) in out_row.chunks_exact_mut(3).zip(&sums) {
                for (out, v) in px.iter_mut().zip(sum) {
                    // Nearest table entry (the value is in [0, 1]).
                    let l = (v * norm).clamp(0.0, 1.0);
                    *out = self.srgb[(l * scale + 0.5) as usize];
                }
            }
        }
        self.sums = sums;
    }
}

/// Linear intensity of the 8-bit sRGB value `v`.
fn srgb_to_linear(v: u8) -> f32 {
    let s = f64::from(v) / 255.0;
    let l = if s <= 0.040_45 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    };
    l as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_srgb_byte_survives_the_linear_round_trip() {
        let r = Renderer::new(RenderConfig::default()).unwrap();
        for v in 0..=255u8 {
            let l = srgb_to_linear(v);
            let i = (l * (LUT_SIZE - 1) as f32).round() as usize;
            assert_eq!(r.srgb[i], v);
        }
    }

    #[test]
    fn bad_configs_are_errors_naming_the_field() {
        type Breaker = fn(&mut RenderConfig);
        let cases: [(&str, Breaker); 6] = [
            ("supersample", |c| c.supersample = 0),
            ("width", |c| c.camera.width = 0),
            ("fov_y_deg", |c| c.camera.fov_y_deg = 180.0),
            ("light_direction", |c| c.light_direction = [0.0; 3]),
            ("ambient", |c| c.ambient = f32::NAN),
            ("up", |c| c.camera.up = [-1.15, 0.87, -0.55]),
        ];
        for (field, break_it) in cases {
            let mut c = RenderConfig::default();
            break_it(&mut c);
            let err = Renderer::new(c).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
    }

    #[test]
    fn a_moved_camera_is_checked_and_used() {
        let mut r = Renderer::new(RenderConfig::default()).unwrap();
        let bad = Camera::corner().with_size(0, 10);
        assert!(r.set_camera(bad).unwrap_err().to_string().contains("width"));
        assert_eq!(r.config().camera, Camera::corner(), "unchanged on error");
        let small = Camera::corner().with_size(16, 12);
        r.set_camera(small).unwrap();
        let mut frame = Frame::filled(1, 1, [0; 3]);
        r.render_shapes(&[], &mut frame);
        assert_eq!((frame.width(), frame.height()), (16, 12));
    }
}
