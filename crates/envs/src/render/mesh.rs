//! Unit meshes of the primitive [`Geometry`] kinds, built once per renderer and scaled per shape.
//!
//! Every mesh has per-vertex normals (flat per face for the box and the cylinder caps, smooth on
//! round surfaces) and triangles wound counter-clockwise seen from outside, so the rasteriser can
//! cull back faces. A capsule is three parts: an open tube and two hemispherical caps.

use super::math::{cross, dot, norm, sub};
use crate::visual::Geometry;
use std::f64::consts::PI;

/// Segments around round shapes.
pub const SEGMENTS: usize = 16;
/// Latitude bands of a sphere (half of them per hemisphere).
pub const RINGS: usize = 8;

/// A triangle mesh in its unit frame.
#[derive(Debug, Clone, Default)]
pub(crate) struct UnitMesh {
    /// Vertex positions.
    pub positions: Vec<[f64; 3]>,
    /// Unit vertex normals.
    pub normals: Vec<[f64; 3]>,
    /// Vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl UnitMesh {
    fn vertex(&mut self, p: [f64; 3], n: [f64; 3]) -> u32 {
        self.positions.push(p);
        self.normals.push(n);
        u32::try_from(self.positions.len() - 1).expect("unit meshes are small")
    }

    /// Adds triangle `(a, b, c)` wound so that its face normal agrees with its vertex normals;
    /// degenerate triangles (at the poles of a sphere) are dropped.
    fn triangle(&mut self, a: u32, b: u32, c: u32) {
        let p = |i: u32| self.positions[i as usize];
        let n = |i: u32| self.normals[i as usize];
        let face = cross(sub(p(b), p(a)), sub(p(c), p(a)));
        if norm(face) < 1e-12 {
            return;
        }
        let vn = [0, 1, 2].map(|k| n(a)[k] + n(b)[k] + n(c)[k]);
        if dot(face, vn) >= 0.0 {
            self.triangles.push([a, b, c]);
        } else {
            self.triangles.push([a, c, b]);
        }
    }

    /// The box `[−1, 1]³`, flat-shaded.
    fn cube() -> Self {
        let mut m = Self::default();
        for axis in 0..3 {
            for sign in [-1.0, 1.0] {
                let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut n = [0.0; 3];
                n[axis] = sign;
                let corner = |u: f64, v: f64| {
                    let mut p = n;
                    p[b] = u;
                    p[c] = v;
                    p
                };
                let i0 = m.vertex(corner(-1.0, -1.0), n);
                let i1 = m.vertex(corner(1.0, -1.0), n);
                let i2 = m.vertex(corner(1.0, 1.0), n);
                let i3 = m.vertex(corner(-1.0, 1.0), n);
                m.triangle(i0, i1, i2);
                m.triangle(i0, i2, i3);
            }
        }
        m
    }

    /// The side of the cylinder of radius 1 along z from −1 to 1, smooth-shaded; with flat caps
    /// if `capped`.
    fn cylinder(capped: bool) -> Self {
        let mut m = Self::default();
        let ring = |k: usize| {
            let t = 2.0 * PI * k as f64 / SEGMENTS as f64;
            (t.cos(), t.sin())
        };
        let mut side = Vec::with_capacity(SEGMENTS);
        for k in 0..SEGMENTS {
            let (c, s) = ring(k);
            let lo = m.vertex([c, s, -1.0], [c, s, 0.0]);
            let hi = m.vertex([c, s, 1.0], [c, s, 0.0]);
            side.push((lo, hi));
        }
        for k in 0..SEGMENTS {
            let (a, b) = (side[k], side[(k + 1) % SEGMENTS]);
            m.triangle(a.0, b.0, b.1);
            m.triangle(a.0, b.1, a.1);
        }
        if capped {
            for z in [-1.0, 1.0] {
                let n = [0.0, 0.0, z];
                let centre = m.vertex([0.0, 0.0, z], n);
                let rim: Vec<u32> = (0..SEGMENTS)
                    .map(|k| {
                        let (c, s) = ring(k);
                        m.vertex([c, s, z], n)
                    })
                    .collect();
                for k in 0..SEGMENTS {
                    m.triangle(centre, rim[k], rim[(k + 1) % SEGMENTS]);
                }
            }
        }
        m
    }

    /// The part of the unit sphere between polar angles `from` and `to` (0 = +z pole), in
    /// `bands` latitude bands, smooth-shaded.
    fn sphere_zone(from: f64, to: f64, bands: usize) -> Self {
        let mut m = Self::default();
        let mut rows = Vec::with_capacity(bands + 1);
        for i in 0..=bands {
            let phi = from + (to - from) * i as f64 / bands as f64;
            let (r, z) = (phi.sin(), phi.cos());
            let row: Vec<u32> = (0..SEGMENTS)
                .map(|k| {
                    let t = 2.0 * PI * k as f64 / SEGMENTS as f64;
                    let p = [r * t.cos(), r * t.sin(), z];
                    m.vertex(p, p)
                })
                .collect();
            rows.push(row);
        }
        for i in 0..bands {
            for k in 0..SEGMENTS {
                let k1 = (k + 1) % SEGMENTS;
                let (a, b) = (rows[i][k], rows[i][k1]);
                let (c, d) = (rows[i + 1][k], rows[i + 1][k1]);
                m.triangle(a, c, d);
                m.triangle(a, d, b);
            }
        }
        m
    }
}

/// One scaled and offset unit mesh of a shape, in the shape's local frame:
/// `local = scale ⊙ unit + offset`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Part<'a> {
    /// The unit mesh.
    pub mesh: &'a UnitMesh,
    /// Per-axis scale.
    pub scale: [f64; 3],
    /// Offset after scaling.
    pub offset: [f64; 3],
}

/// The unit meshes every [`Geometry`] is built from.
#[derive(Debug, Clone)]
pub(crate) struct UnitMeshes {
    cube: UnitMesh,
    cylinder: UnitMesh,
    tube: UnitMesh,
    sphere: UnitMesh,
    cap_top: UnitMesh,
    cap_bottom: UnitMesh,
}

impl UnitMeshes {
    /// Tessellates the unit meshes ([`SEGMENTS`] around, [`RINGS`] bands per sphere).
    pub fn new() -> Self {
        Self {
            cube: UnitMesh::cube(),
            cylinder: UnitMesh::cylinder(true),
            tube: UnitMesh::cylinder(false),
            sphere: UnitMesh::sphere_zone(0.0, PI, RINGS),
            cap_top: UnitMesh::sphere_zone(0.0, 0.5 * PI, RINGS / 2),
            cap_bottom: UnitMesh::sphere_zone(0.5 * PI, PI, RINGS / 2),
        }
    }

    /// The parts of `geometry` (one, or three for a capsule); `None` for a geometry with a
    /// non-positive or non-finite size, which is not drawn.
    pub fn parts(&self, geometry: &Geometry) -> Option<[Option<Part<'_>>; 3]> {
        let ok = |v: &[f64]| v.iter().all(|x| *x > 0.0 && x.is_finite());
        let part = |mesh, scale, offset| {
            Some(Part {
                mesh,
                scale,
                offset,
            })
        };
        let zero = [0.0; 3];
        Some(match *geometry {
            Geometry::Cuboid { half_extents: h } => {
                ok(&h).then_some(())?;
                [part(&self.cube, h, zero), None, None]
            }
            Geometry::Sphere { radius: r } => {
                ok(&[r]).then_some(())?;
                [part(&self.sphere, [r; 3], zero), None, None]
            }
            Geometry::Cylinder {
                radius: r,
                half_length: l,
            } => {
                ok(&[r, l]).then_some(())?;
                [part(&self.cylinder, [r, r, l], zero), None, None]
            }
            Geometry::Capsule {
                radius: r,
                half_length: l,
            } => {
                ok(&[r]).then_some(())?;
                if !(l >= 0.0 && l.is_finite()) {
                    return None;
                }
                let tube = if l > 0.0 {
                    part(&self.tube, [r, r, l], zero)
                } else {
                    None
                };
                [
                    tube,
                    part(&self.cap_top, [r; 3], [0.0, 0.0, l]),
                    part(&self.cap_bottom, [r; 3], [0.0, 0.0, -l]),
                ]
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(m: &UnitMeshes) -> [(&'static str, &UnitMesh); 6] {
        [
            ("cube", &m.cube),
            ("cylinder", &m.cylinder),
            ("tube", &m.tube),
            ("sphere", &m.sphere),
            ("cap_top", &m.cap_top),
            ("cap_bottom", &m.cap_bottom),
        ]
    }

    #[test]
    fn every_triangle_faces_outwards() {
        let meshes = UnitMeshes::new();
        for (name, m) in all(&meshes) {
            assert!(!m.triangles.is_empty(), "{name}");
            for t in &m.triangles {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                let face = cross(sub(b, a), sub(c, a));
                let centroid = [0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0);
                // Convex meshes around the origin: outward = away from the origin.
                assert!(dot(face, centroid) > 0.0, "{name}: {t:?} faces inwards");
            }
        }
    }

    #[test]
    fn meshes_are_closed_or_open_as_intended() {
        // A closed triangle mesh uses every edge twice, once in each direction.
        let meshes = UnitMeshes::new();
        for (name, m) in all(&meshes) {
            let mut edges = std::collections::HashMap::new();
            for t in &m.triangles {
                for k in 0..3 {
                    let (a, b) = (
                        m.positions[t[k] as usize],
                        m.positions[t[(k + 1) % 3] as usize],
                    );
                    let key = |p: [f64; 3]| p.map(|x| (x * 1e6).round() as i64);
                    *edges.entry((key(a), key(b))).or_insert(0) += 1;
                }
            }
            let unmatched = edges
                .keys()
                .filter(|(a, b)| !edges.contains_key(&(*b, *a)))
                .count();
            let open = matches!(name, "tube" | "cap_top" | "cap_bottom");
            assert_eq!(unmatched == 0, !open, "{name}: {unmatched} unmatched edges");
        }
    }

    #[test]
    fn unit_sizes_are_respected() {
        let meshes = UnitMeshes::new();
        for (name, m) in all(&meshes) {
            for p in &m.positions {
                assert!(p.iter().all(|x| x.abs() <= 1.0 + 1e-12), "{name}: {p:?}");
            }
        }
        let r = norm(meshes.sphere.positions[5]);
        assert!((r - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_sizes_are_not_drawn_and_capsules_have_three_parts() {
        let m = UnitMeshes::new();
        assert!(m.parts(&Geometry::Sphere { radius: 0.0 }).is_none());
        assert!(m.parts(&Geometry::Sphere { radius: f64::NAN }).is_none());
        let cuboid = Geometry::Cuboid {
            half_extents: [1.0, -1.0, 1.0],
        };
        assert!(m.parts(&cuboid).is_none());
        let capsule = Geometry::Capsule {
            radius: 0.1,
            half_length: 0.2,
        };
        let parts = m.parts(&capsule).unwrap();
        assert!(parts.iter().all(Option::is_some));
        assert_eq!(parts[1].unwrap().offset, [0.0, 0.0, 0.2]);
    }
}
