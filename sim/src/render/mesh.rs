//! The world's solids as one triangle mesh, with normals and UVs in metres (so a texture of
//! a given tile size keeps its real scale on every surface).
//!
//! Triangles wind counter-clockwise seen from outside, normals point out: the camera, inside
//! a room, sees the outer faces of the wall slabs. Vertical faces take u along the face and
//! v downward (images stand upright, brick courses stay level); horizontal faces take world
//! x and y. Solids are grouped by (material, owner) so one draw covers one group, and a
//! `plain_surface` fault can retexture one owner's surfaces alone.

use bytemuck::{Pod, Zeroable};

use crate::world::{Shape, World};

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    pub pos: [f32; 3],
    pub normal: [f32; 3],
    pub uv: [f32; 2],
}

/// A run of indices drawn with one material.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawGroup {
    pub material: usize,
    pub owner: String,
    pub first_index: u32,
    pub index_count: u32,
}

#[derive(Debug, Default)]
pub struct Mesh {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u32>,
    pub groups: Vec<DrawGroup>,
}

/// Segments around a pillar.
const CYLINDER_SEGMENTS: usize = 48;

type V3 = [f32; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn mul(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl Mesh {
    pub fn from_world(world: &World) -> Mesh {
        let mut order: Vec<usize> = (0..world.solids.len()).collect();
        // Obstacles before the room and corridor shells around them: drawn first, the
        // nearer surfaces win the depth test early and the walls behind them are never
        // shaded (each shaded pixel costs on a software rasteriser).
        order.sort_by(|&a, &b| {
            let (sa, sb) = (&world.solids[a], &world.solids[b]);
            let shell = |s: &crate::world::Solid| s.role != crate::world::Role::Obstacle;
            (shell(sa), sa.material, &sa.owner, a).cmp(&(shell(sb), sb.material, &sb.owner, b))
        });
        let mut m = Mesh::default();
        for i in order {
            let s = &world.solids[i];
            let first = m.indices.len() as u32;
            match s.shape {
                Shape::Box { center, half, yaw } => m.push_box(center, half, yaw),
                Shape::Cylinder {
                    center,
                    radius,
                    z0,
                    z1,
                } => m.push_cylinder(center, radius, z0, z1),
            }
            let count = m.indices.len() as u32 - first;
            match m.groups.last_mut() {
                Some(g) if g.material == s.material && g.owner == s.owner => g.index_count += count,
                _ => m.groups.push(DrawGroup {
                    material: s.material,
                    owner: s.owner.clone(),
                    first_index: first,
                    index_count: count,
                }),
            }
        }
        m
    }

    /// A quad centred at `c` with outward normal `n = t × b`, half sizes `a` along t and
    /// `h` along b.
    fn push_quad(&mut self, c: V3, t: V3, b: V3, a: f32, h: f32) {
        let n = cross(t, b);
        let base = self.vertices.len() as u32;
        for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = add(c, add(mul(t, su * a), mul(b, sv * h)));
            self.vertices.push(Vertex {
                pos: p,
                normal: n,
                uv: face_uv(p, n),
            });
        }
        self.indices
            .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    fn push_box(&mut self, c: V3, half: V3, yaw: f32) {
        let (s, co) = yaw.sin_cos();
        let ex = [co, s, 0.0];
        let ey = [-s, co, 0.0];
        let ez = [0.0, 0.0, 1.0];
        let axes = [(ex, half[0]), (ey, half[1]), (ez, half[2])];
        for k in 0..3 {
            for sign in [1.0f32, -1.0] {
                let n = mul(axes[k].0, sign);
                let fc = add(c, mul(n, axes[k].1));
                // In-plane axes: for vertical faces t horizontal (z × n); for horizontal
                // faces the box's own x axis.
                let t = if k == 2 { ex } else { cross(ez, n) };
                let b = cross(n, t);
                let ht = axes
                    .iter()
                    .find(|(a, _)| dot(*a, t).abs() > 0.5)
                    .map(|x| x.1);
                let hb = axes
                    .iter()
                    .find(|(a, _)| dot(*a, b).abs() > 0.5)
                    .map(|x| x.1);
                self.push_quad(fc, t, b, ht.unwrap_or(0.0), hb.unwrap_or(0.0));
            }
        }
    }

    fn push_cylinder(&mut self, c: [f32; 2], r: f32, z0: f32, z1: f32) {
        let n = CYLINDER_SEGMENTS;
        let base = self.vertices.len() as u32;
        for k in 0..=n {
            let th = k as f32 / n as f32 * std::f32::consts::TAU;
            let (s, co) = th.sin_cos();
            let normal = [co, s, 0.0];
            for z in [z0, z1] {
                self.vertices.push(Vertex {
                    pos: [c[0] + r * co, c[1] + r * s, z],
                    normal,
                    uv: [th * r, -z],
                });
            }
        }
        for k in 0..n as u32 {
            let (a0, a1, b0, b1) = (
                base + 2 * k,
                base + 2 * k + 1,
                base + 2 * k + 2,
                base + 2 * k + 3,
            );
            self.indices.extend_from_slice(&[a0, b0, b1, a0, b1, a1]);
        }
        for (z, up) in [(z1, true), (z0, false)] {
            let normal = [0.0, 0.0, if up { 1.0 } else { -1.0 }];
            let centre = self.vertices.len() as u32;
            let p = [c[0], c[1], z];
            self.vertices.push(Vertex {
                pos: p,
                normal,
                uv: face_uv(p, normal),
            });
            for k in 0..n {
                let th = k as f32 / n as f32 * std::f32::consts::TAU;
                let p = [c[0] + r * th.cos(), c[1] + r * th.sin(), z];
                self.vertices.push(Vertex {
                    pos: p,
                    normal,
                    uv: face_uv(p, normal),
                });
            }
            for k in 0..n as u32 {
                let (a, b) = (centre + 1 + k, centre + 1 + (k + 1) % n as u32);
                if up {
                    self.indices.extend_from_slice(&[centre, a, b]);
                } else {
                    self.indices.extend_from_slice(&[centre, b, a]);
                }
            }
        }
    }
}

/// Texture coordinates in metres of a point on a face with normal `n`.
fn face_uv(p: V3, n: V3) -> [f32; 2] {
    if n[2].abs() > 0.5 {
        [p[0], -p[1] * n[2].signum()]
    } else {
        let t = cross([0.0, 0.0, 1.0], n);
        [dot(p, t), -p[2]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_faces_wind_outward_and_uvs_are_metres() {
        let mut m = Mesh::default();
        m.push_box([1.0, 2.0, 0.5], [0.5, 0.25, 0.5], 0.3);
        assert_eq!(m.indices.len(), 36);
        for tri in m.indices.chunks(3) {
            let [a, b, c] = [0, 1, 2].map(|k| m.vertices[tri[k] as usize]);
            let e1 = [
                b.pos[0] - a.pos[0],
                b.pos[1] - a.pos[1],
                b.pos[2] - a.pos[2],
            ];
            let e2 = [
                c.pos[0] - a.pos[0],
                c.pos[1] - a.pos[1],
                c.pos[2] - a.pos[2],
            ];
            let n = cross(e1, e2);
            assert!(dot(n, a.normal) > 0.0, "triangle winds inward");
            // Outward: the normal points away from the box centre.
            let out = [a.pos[0] - 1.0, a.pos[1] - 2.0, a.pos[2] - 0.5];
            assert!(dot(out, a.normal) > 0.0);
            // UV distances equal 3D distances on the face.
            let duv = ((b.uv[0] - a.uv[0]).powi(2) + (b.uv[1] - a.uv[1]).powi(2)).sqrt();
            assert!((duv - dot(e1, e1).sqrt()).abs() < 1e-5);
        }
    }

    #[test]
    fn cylinder_winds_outward() {
        let mut m = Mesh::default();
        m.push_cylinder([0.0, 0.0], 0.2, 0.0, 3.0);
        for tri in m.indices.chunks(3) {
            let [a, b, c] = [0, 1, 2].map(|k| m.vertices[tri[k] as usize]);
            let e1 = [
                b.pos[0] - a.pos[0],
                b.pos[1] - a.pos[1],
                b.pos[2] - a.pos[2],
            ];
            let e2 = [
                c.pos[0] - a.pos[0],
                c.pos[1] - a.pos[1],
                c.pos[2] - a.pos[2],
            ];
            assert!(dot(cross(e1, e2), a.normal) > 0.0);
        }
    }
}
