//! A z-buffered triangle rasteriser: near-plane clipping, back-face culling, the top-left fill
//! rule and perspective-correct interpolation of Gouraud colours.
//!
//! Triangles arrive in camera coordinates (x right, y up, z depth) with a linear-RGB colour per
//! vertex. The depth buffer stores `1/z` (interpolated exactly in screen space); a fragment is
//! kept if it is strictly nearer than what the pixel holds, so the first of two coincident
//! surfaces wins and the result depends only on the input order, never on timing.

use super::camera::Camera;

/// A vertex in camera space with its shaded colour.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CamVertex {
    /// Camera coordinates (m).
    pub pos: [f64; 3],
    /// Linear RGB.
    pub colour: [f32; 3],
}

/// A projected vertex: pixel coordinates, `1/z` and colour`/z`.
#[derive(Debug, Clone, Copy)]
struct ScreenVertex {
    x: f32,
    y: f32,
    inv_z: f32,
    colour_z: [f32; 3],
}

/// Colour and depth buffers of one image.
#[derive(Debug, Clone, Default)]
pub(crate) struct Raster {
    width: usize,
    height: usize,
    /// `1/z` of the nearest fragment so far (0 = nothing drawn).
    depth: Vec<f32>,
    /// Linear RGB of each pixel.
    colour: Vec<[f32; 3]>,
    /// Camera of the current image, at the raster's resolution.
    camera: Option<Camera>,
    focal: f64,
}

impl Raster {
    /// Clears to `background` (linear RGB) for an image seen by `camera` (its size is the
    /// raster's).
    pub fn clear(&mut self, camera: Camera, background: [f32; 3]) {
        self.width = camera.width as usize;
        self.height = camera.height as usize;
        let n = self.width * self.height;
        self.depth.clear();
        self.depth.resize(n, 0.0);
        self.colour.clear();
        self.colour.resize(n, background);
        self.focal = camera.focal_px();
        self.camera = Some(camera);
    }

    /// Width (pixels).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Linear RGB of pixel `(x, y)`.
    #[cfg(test)]
    pub fn colour(&self, x: usize, y: usize) -> [f32; 3] {
        self.colour[y * self.width + x]
    }

    /// Row `y` of the linear-RGB buffer.
    pub fn colour_row(&self, y: usize) -> &[[f32; 3]] {
        &self.colour[y * self.width..(y + 1) * self.width]
    }

    /// Draws the triangle `(a, b, c)` (counter-clockwise seen from its front) if it faces the
    /// camera: clipped to the near plane, then filled.
    pub fn triangle(&mut self, a: CamVertex, b: CamVertex, c: CamVertex) {
        let Some(camera) = self.camera else { return };
        let near = camera.near;
        let input = [a, b, c];
        if input.iter().all(|v| v.pos[2] >= near) {
            self.fill([a, b, c].map(|v| self.project(v)));
            return;
        }
        // Sutherland–Hodgman against z = near: a triangle becomes at most a quadrilateral.
        let mut poly = [a; 4];
        let mut len = 0;
        for i in 0..3 {
            let (p, q) = (input[i], input[(i + 1) % 3]);
            let (p_in, q_in) = (p.pos[2] >= near, q.pos[2] >= near);
            if p_in {
                poly[len] = p;
                len += 1;
            }
            if p_in != q_in {
                let t = (near - p.pos[2]) / (q.pos[2] - p.pos[2]);
                let tf = t as f32;
                poly[len] = CamVertex {
                    pos: [0, 1, 2].map(|k| p.pos[k] + t * (q.pos[k] - p.pos[k])),
                    colour: [0, 1, 2].map(|k| p.colour[k] + tf * (q.colour[k] - p.colour[k])),
                };
                len += 1;
            }
        }
        for i in 1..len.saturating_sub(1) {
            let tri = [poly[0], poly[i], poly[i + 1]].map(|v| self.project(v));
            self.fill(tri);
        }
    }

    fn project(&self, v: CamVertex) -> ScreenVertex {
        let camera = self.camera.as_ref().expect("cleared before drawing");
        let p = camera.project_camera(v.pos, self.focal);
        let inv_z = (1.0 / p[2]) as f32;
        ScreenVertex {
            x: p[0] as f32,
            y: p[1] as f32,
            inv_z,
            colour_z: [
                v.colour[0] * inv_z,
                v.colour[1] * inv_z,
                v.colour[2] * inv_z,
            ],
        }
    }

    /// Fills a projected triangle. Counter-clockwise in the world is clockwise on the y-down
    /// screen, i.e. a negative [`edge`] area: those are front faces; the rest is culled.
    fn fill(&mut self, v: [ScreenVertex; 3]) {
        let area = edge(&v[0], &v[1], v[2].x, v[2].y);
        if area.is_nan() || area >= 0.0 {
            return; // back face or degenerate
        }
        // Reorder to a positive area: v0, v2, v1.
        let v = [v[0], v[2], v[1]];
        let area = -area;
        let min_x = v.iter().map(|p| p.x).fold(f32::INFINITY, f32::min);
        let max_x = v.iter().map(|p| p.x).fold(f32::NEG_INFINITY, f32::max);
        let min_y = v.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
        let max_y = v.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
        let (w, h) = (self.width as f32, self.height as f32);
        if max_x <= 0.0 || max_y <= 0.0 || min_x >= w || min_y >= h {
            return;
        }
        let x0 = (min_x.floor().max(0.0)) as usize;
        let x1 = (max_x.ceil().min(w)) as usize;
        let y0 = (min_y.floor().max(0.0)) as usize;
        let y1 = (max_y.ceil().min(h)) as usize;
        // Edge i is opposite vertex i; its function is that vertex's barycentric weight × area.
        let edges = [(1, 2), (2, 0), (0, 1)].map(|(i, j)| {
            let (a, b) = (&v[i], &v[j]);
            // w(x, y) = (b.x − a.x)(y − a.y) − (b.y − a.y)(x − a.x) = A·x + B·y + C.
            let ca = -(b.y - a.y);
            let cb = b.x - a.x;
            let cc = (b.y - a.y) * a.x - (b.x - a.x) * a.y;
            // Top-left rule (y down, positive area): a top edge runs right along a row, a left
            // edge runs up; pixels exactly on other edges belong to the neighbour.
            let top_left = (a.y == b.y && b.x > a.x) || b.y < a.y;
            (ca, cb, cc, top_left)
        });
        let inv_area = 1.0 / area;
        for y in y0..y1 {
            let py = y as f32 + 0.5;
            let row = y * self.width;
            // The row's span where every edge function is non-negative, widened by a pixel on
            // each side; the exact test below decides each pixel in it.
            let (mut lo, mut hi) = (x0 as f32, x1 as f32);
            for &(ca, cb, cc, _) in &edges {
                let rest = cb * py + cc;
                if ca > 0.0 {
                    lo = lo.max(-rest / ca - 1.5);
                } else if ca < 0.0 {
                    hi = hi.min(-rest / ca + 1.5);
                } else if rest < 0.0 {
                    hi = lo;
                }
            }
            if hi.is_nan() || lo.is_nan() || hi <= lo {
                continue;
            }
            let (span_lo, span_hi) = (lo.max(x0 as f32) as usize, (hi.min(x1 as f32)) as usize);
            for x in span_lo..span_hi {
                let px = x as f32 + 0.5;
                let mut wts = [0.0f32; 3];
                let mut inside = true;
                for (k, &(ca, cb, cc, top_left)) in edges.iter().enumerate() {
                    let e = ca * px + cb * py + cc;
                    if e < 0.0 || (e == 0.0 && !top_left) {
                        inside = false;
                        break;
                    }
                    wts[k] = e * inv_area;
                }
                if !inside {
                    continue;
                }
                let inv_z = wts[0] * v[0].inv_z + wts[1] * v[1].inv_z + wts[2] * v[2].inv_z;
                let idx = row + x;
                if inv_z > self.depth[idx] {
                    self.depth[idx] = inv_z;
                    let z = 1.0 / inv_z;
                    let (c0, c1, c2) = (v[0].colour_z, v[1].colour_z, v[2].colour_z);
                    let [w0, w1, w2] = wts;
                    self.colour[idx] = [
                        (w0 * c0[0] + w1 * c1[0] + w2 * c2[0]) * z,
                        (w0 * c0[1] + w1 * c1[1] + w2 * c2[1]) * z,
                        (w0 * c0[2] + w1 * c1[2] + w2 * c2[2]) * z,
                    ];
                }
            }
        }
    }
}

/// `(b − a) × (p − a)`: twice the signed area of `(a, b, p)`.
fn edge(a: &ScreenVertex, b: &ScreenVertex, px: f32, py: f32) -> f32 {
    (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        // Looking along +y from the origin, z up: camera x = world x, camera y = world z.
        Camera {
            eye: [0.0, 0.0, 0.0],
            target: [0.0, 1.0, 0.0],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 90.0,
            width: 8,
            height: 8,
            near: 0.1,
        }
    }

    fn v(x: f64, y: f64, z: f64) -> CamVertex {
        CamVertex {
            pos: [x, y, z],
            colour: [1.0, 0.0, 0.0],
        }
    }

    fn covered(r: &Raster) -> usize {
        r.depth.iter().filter(|d| **d > 0.0).count()
    }

    #[test]
    fn front_faces_fill_back_faces_are_culled() {
        let mut r = Raster::default();
        r.clear(camera(), [0.0; 3]);
        // Counter-clockwise in camera space (x right, y up) seen from the camera.
        r.triangle(v(-1.0, -1.0, 1.0), v(1.0, -1.0, 1.0), v(1.0, 1.0, 1.0));
        // Pixels strictly right-below the diagonal (28) plus the 8 whose centres lie on it: the
        // diagonal is this triangle's left edge.
        assert_eq!(covered(&r), 36);
        let mut back = Raster::default();
        back.clear(camera(), [0.0; 3]);
        back.triangle(v(-1.0, -1.0, 1.0), v(1.0, 1.0, 1.0), v(1.0, -1.0, 1.0));
        assert_eq!(covered(&back), 0);
    }

    #[test]
    fn two_triangles_sharing_an_edge_cover_every_pixel_exactly_once() {
        let (a, b, c, d) = (
            v(-1.0, -1.0, 1.0),
            v(1.0, -1.0, 1.0),
            v(1.0, 1.0, 1.0),
            v(-1.0, 1.0, 1.0),
        );
        let draw = |tris: &[[CamVertex; 3]]| {
            let mut r = Raster::default();
            r.clear(camera(), [0.0; 3]);
            for t in tris {
                r.triangle(t[0], t[1], t[2]);
            }
            r.depth.iter().map(|d| *d > 0.0).collect::<Vec<_>>()
        };
        let first = draw(&[[a, b, c]]);
        let second = draw(&[[a, c, d]]);
        let both = draw(&[[a, b, c], [a, c, d]]);
        for i in 0..64 {
            assert!(both[i], "pixel {i} left empty");
            assert!(first[i] != second[i], "pixel {i} drawn by both or neither");
        }
    }

    #[test]
    fn nearer_surface_wins_whatever_the_order() {
        for near_first in [true, false] {
            let mut r = Raster::default();
            r.clear(camera(), [0.0; 3]);
            let quad = |z: f64, colour: [f32; 3]| {
                let p = |x, y| CamVertex {
                    pos: [x * z, y * z, z],
                    colour,
                };
                [p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)]
            };
            let near = quad(1.0, [0.0, 1.0, 0.0]);
            let far = quad(2.0, [0.0, 0.0, 1.0]);
            let order = if near_first { [near, far] } else { [far, near] };
            for q in order {
                r.triangle(q[0], q[1], q[2]);
                r.triangle(q[0], q[2], q[3]);
            }
            assert_eq!(r.colour(3, 3), [0.0, 1.0, 0.0], "near_first {near_first}");
        }
    }

    #[test]
    fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
        let mut r = Raster::default();
        r.clear(camera(), [0.0; 3]);
        // A floor-like triangle from behind the camera to far ahead, below the eye.
        r.triangle(v(-1.0, -0.5, -1.0), v(1.0, -0.5, -1.0), v(0.0, -0.5, 5.0));
        let n = covered(&r);
        assert!(n > 4, "{n} pixels");
        // Its pixels are all in the lower half of the image (below the horizon).
        for y in 0..4 {
            for x in 0..8 {
                assert_eq!(r.depth[y * 8 + x], 0.0, "({x}, {y})");
            }
        }
    }
}
