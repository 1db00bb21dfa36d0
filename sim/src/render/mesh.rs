//! The world's solids as one triangle mesh, with normals and UVs in metres (so a texture of
//! a given tile size keeps its real scale on every surface).
//!
//! Triangles wind counter-clockwise seen from outside, normals point out: the camera, inside
//! a room, sees the outer faces of the wall slabs. Vertical faces take u along the face and
//! v downward (images stand upright, brick courses stay level); horizontal faces take world
//! x and y. Solids are grouped by (material, owner) so one draw covers one group, and a
//! `plain_surface` fault can retexture one owner's surfaces alone.
//!
//! Point lights are static in position (faults only scale them), and their irradiance on a
//! plane is smooth on the scale of the distance to the light, so with many point lights the
//! renderer lights most faces per vertex (Gouraud): [`Mesh::lit_by`] cuts such faces into a
//! grid graded with that distance (cells of [`GRADE`] × distance), which keeps the
//! interpolation within about a gray level; faces a light is too close to, where the level
//! is high and steep (a ceiling above a lamp), stay lit per pixel, and so do spot cones
//! everywhere. The grid is not free — lavapipe shades the 4×4 blocks along every triangle
//! edge once per triangle — so with fewer than [`VERTEX_LIT_FROM`] point lights every face
//! is one cell lit per pixel, which is both exact and cheaper.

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
    /// Point lights are applied per vertex (the face is cut finely enough for it).
    pub vertex_lit: bool,
}

#[derive(Debug, Default)]
pub struct Mesh {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u32>,
    pub groups: Vec<DrawGroup>,
}

/// Largest distance between a pillar's polygon and its true circle (the collider), m. The
/// vertices sit outside the circle and the facet middles inside by as much, which needs
/// 32 segments at r = 0.2 m for 0.48 mm; the 48 vertices on the circle used before were
/// 0.43 mm inside. Segments cost: each is a pair of tall, thin triangles, and lavapipe
/// shades the 4×4 blocks along every edge once per triangle (office_hover: 49.2 → 46.9 M
/// instructions per frame; without the pillar 39.3 M).
const CYLINDER_TOLERANCE: f32 = 0.0005;

/// Segments around a pillar of radius `r` and the radius of its vertices: the fewest whose
/// polygon stays within [`CYLINDER_TOLERANCE`] of the circle on both sides (vertices at
/// R = 2r / (1 + cos(π/n)) put both errors at r · tan²(π / 2n)).
fn cylinder_segments(r: f32) -> (usize, f32) {
    let half = (CYLINDER_TOLERANCE / r.max(1e-6)).sqrt().atan();
    let n = (std::f32::consts::PI / (2.0 * half))
        .ceil()
        .clamp(8.0, 256.0) as usize;
    (n, 2.0 * r / (1.0 + (std::f32::consts::PI / n as f32).cos()))
}
/// Cell size of a vertex-lit face as a fraction of the distance to the nearest light. The
/// relative error of interpolating inverse-square light grows as its square, and each
/// triangle costs: lavapipe shades the 4×4 blocks along every edge once per triangle, so
/// cutting finer soon costs more than the per-pixel lighting it saves. Measured on
/// office_hover (instructions per frame, against 79.2 M lit per pixel): 0.2 → 75.9 M,
/// 0.25 → 72.8 M, 0.3 → 71.6 M, 0.35 → 70.7 M; the 8×8-block mean of the image moves by
/// at most 1.5 gray levels at 0.25 and 4 at 0.35.
pub const GRADE: f32 = 0.3;
/// Cell sizes of a vertex-lit face, m (the largest also at most a quarter of the light's
/// range, so the range window stays smooth across a cell).
const CELL_MIN: f32 = 0.05;
const CELL_MAX: f32 = 1.5;
/// A face whose peak irradiance from one point light (its intensity over the squared
/// distance to the face) may exceed this is lit per pixel: there the level is high and
/// changes fast, and a percent of it is several gray levels.
pub const VERTEX_LIT_MAX: f32 = 0.5;

/// Point lights from which on [`Mesh::lit_by`] cuts faces for per-vertex lighting. Measured
/// (callgrind, instructions per 640×480 frame, grid at `GRADE` against every face per
/// pixel, once fragment-stage uniforms were flat inputs): office_hover (2 point lights)
/// 50.7 M against 49.2 M, warehouse_distant (3) 45.6 M against 40.8 M, office_hover with
/// two more lamps (4) 53.1 M against 53.3 M.
pub const VERTEX_LIT_FROM: usize = 5;

/// A point light as the mesh sees it: where it is, its irradiance at 1 m, its range.
#[derive(Debug, Clone, Copy)]
struct PointLight {
    pos: V3,
    peak: f32,
    range: f32,
}

/// How a face is lit and cut.
enum Lighting {
    /// Per pixel, one cell.
    Pixel,
    /// Per vertex: cut positions along the face's two axes.
    Vertex(Vec<f32>, Vec<f32>),
}

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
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
    /// The world's solids, one cell per face (for display: no lighting grid).
    pub fn from_world(world: &World) -> Mesh {
        Mesh::build(world, &[])
    }

    /// The world's solids for the renderer: with fewer than [`VERTEX_LIT_FROM`] point
    /// lights every face lit per pixel, else [`Mesh::graded`].
    pub fn lit_by(world: &World) -> Mesh {
        let points = world
            .lights
            .iter()
            .filter(|l| matches!(l, scenes::Light::Point { .. }))
            .count();
        if points >= VERTEX_LIT_FROM {
            return Mesh::graded(world);
        }
        // With no light to cut for, every face is one cell.
        let mut m = Mesh::build(world, &[]);
        for g in &mut m.groups {
            g.vertex_lit = false;
        }
        m
    }

    /// Faces cut for per-vertex point lighting where that is honest (see the module doc),
    /// the rest marked for per-pixel lighting.
    pub fn graded(world: &World) -> Mesh {
        let lights: Vec<PointLight> = world
            .lights
            .iter()
            .filter_map(|l| match l {
                scenes::Light::Point {
                    position,
                    intensity,
                    color,
                    range,
                    ..
                } => Some(PointLight {
                    pos: *position,
                    peak: intensity * color.iter().fold(0.0f32, |a, &c| a.max(c)),
                    range: *range,
                }),
                scenes::Light::Spot { .. } => None,
            })
            .collect();
        Mesh::build(world, &lights)
    }

    fn build(world: &World, lights: &[PointLight]) -> Mesh {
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
        // Indices of the solid being built: [per-pixel, per-vertex].
        let mut pending: [Vec<u32>; 2] = Default::default();
        for i in order {
            let s = &world.solids[i];
            let fit = world
                .materials
                .get(s.material)
                .is_some_and(|(_, m)| m.fits_faces());
            match s.shape {
                Shape::Box { center, half, yaw } => {
                    m.push_box(center, half, yaw, fit, lights, &mut pending)
                }
                Shape::Cylinder {
                    center,
                    radius,
                    z0,
                    z1,
                } => m.push_cylinder(center, radius, z0, z1, fit, lights, &mut pending),
            }
            for (vertex_lit, idx) in [false, true].into_iter().zip(&mut pending) {
                if idx.is_empty() {
                    continue;
                }
                let first = m.indices.len() as u32;
                let count = idx.len() as u32;
                m.indices.append(idx);
                match m.groups.last_mut() {
                    Some(g)
                        if g.material == s.material
                            && g.owner == s.owner
                            && g.vertex_lit == vertex_lit =>
                    {
                        g.index_count += count
                    }
                    _ => m.groups.push(DrawGroup {
                        material: s.material,
                        owner: s.owner.clone(),
                        first_index: first,
                        index_count: count,
                        vertex_lit,
                    }),
                }
            }
        }
        m
    }

    /// A quad centred at `c` with outward normal `n = t × b`, half sizes `a` along t and
    /// `h` along b, cut into a grid where it is lit per vertex. Its texture coordinates are
    /// metres along the world axes ([`face_uv`]), or with `fit` 0..1 across the face: u along
    /// t, v from the top (+b) down, as an image's rows run.
    #[allow(clippy::too_many_arguments)]
    fn push_quad(
        &mut self,
        c: V3,
        t: V3,
        b: V3,
        a: f32,
        h: f32,
        fit: bool,
        lights: &[PointLight],
        out: &mut [Vec<u32>; 2],
    ) {
        let n = cross(t, b);
        let (ts, bs, vertex_lit) = match face_lighting(c, n, [(t, a), (b, h)], lights) {
            Lighting::Pixel => (vec![-a, a], vec![-h, h], false),
            Lighting::Vertex(ts, bs) => (ts, bs, true),
        };
        let base = self.vertices.len() as u32;
        for &sv in &bs {
            for &su in &ts {
                let p = add(c, add(mul(t, su), mul(b, sv)));
                let uv = if fit {
                    [(su + a) / (2.0 * a), (h - sv) / (2.0 * h)]
                } else {
                    face_uv(p, n)
                };
                self.vertices.push(Vertex {
                    pos: p,
                    normal: n,
                    uv,
                });
            }
        }
        let row = ts.len() as u32;
        let idx = &mut out[usize::from(vertex_lit)];
        for j in 0..bs.len() as u32 - 1 {
            for i in 0..row - 1 {
                let v00 = base + j * row + i;
                let (v10, v01, v11) = (v00 + 1, v00 + row, v00 + row + 1);
                idx.extend_from_slice(&[v00, v10, v11, v00, v11, v01]);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn push_box(
        &mut self,
        c: V3,
        half: V3,
        yaw: f32,
        fit: bool,
        lights: &[PointLight],
        out: &mut [Vec<u32>; 2],
    ) {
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
                let (ht, hb) = (ht.unwrap_or(0.0), hb.unwrap_or(0.0));
                self.push_quad(fc, t, b, ht, hb, fit, lights, out);
            }
        }
    }

    /// With `fit` an image wraps once around the side (top at the top) and fills each cap's
    /// bounding square.
    #[allow(clippy::too_many_arguments)]
    fn push_cylinder(
        &mut self,
        c: [f32; 2],
        r: f32,
        z0: f32,
        z1: f32,
        fit: bool,
        lights: &[PointLight],
        out: &mut [Vec<u32>; 2],
    ) {
        let (n, rv) = cylinder_segments(r);
        // The side: lit per vertex unless a light is close to it; then cut along its height
        // (around it, the segments are already a few centimetres wide).
        let (zc, zh) = ((z0 + z1) / 2.0, (z1 - z0) / 2.0);
        let near: Vec<(f32, f32, f32)> = lights
            .iter()
            .map(|l| {
                let off = ((l.pos[0] - c[0]).hypot(l.pos[1] - c[1]) - r).max(0.0);
                (l.pos[2] - zc, off, l.range)
            })
            .collect();
        let pixel = near
            .iter()
            .zip(lights)
            .any(|(&(_, off, _), l)| l.peak > VERTEX_LIT_MAX * off * off);
        let zs: Vec<f32> = if pixel || lights.is_empty() {
            vec![-zh, zh]
        } else {
            cuts(zh, &near)
        };
        let base = self.vertices.len() as u32;
        for k in 0..=n {
            let th = k as f32 / n as f32 * std::f32::consts::TAU;
            let (s, co) = th.sin_cos();
            let normal = [co, s, 0.0];
            for &dz in &zs {
                let z = zc + dz;
                let uv = if fit {
                    [k as f32 / n as f32, (zh - dz) / (2.0 * zh)]
                } else {
                    [th * r, -z]
                };
                self.vertices.push(Vertex {
                    pos: [c[0] + rv * co, c[1] + rv * s, z],
                    normal,
                    uv,
                });
            }
        }
        let col = zs.len() as u32;
        let idx = &mut out[usize::from(!pixel)];
        for k in 0..n as u32 {
            for j in 0..col - 1 {
                let a0 = base + k * col + j;
                let (a1, b0, b1) = (a0 + 1, a0 + col, a0 + col + 1);
                idx.extend_from_slice(&[a0, b0, b1, a0, b1, a1]);
            }
        }
        for (z, up) in [(z1, true), (z0, false)] {
            let normal = [0.0, 0.0, if up { 1.0 } else { -1.0 }];
            let p = [c[0], c[1], z];
            // A cap is small: one fan, lit per vertex unless a light is close above it.
            let vertex_lit = matches!(
                face_lighting(
                    p,
                    normal,
                    [([1.0, 0.0, 0.0], r), ([0.0, 1.0, 0.0], r)],
                    lights
                ),
                Lighting::Vertex(..)
            );
            let cap_uv = |p: V3| {
                if fit {
                    let y = if up { p[1] - c[1] } else { c[1] - p[1] };
                    [0.5 + (p[0] - c[0]) / (2.0 * rv), 0.5 - y / (2.0 * rv)]
                } else {
                    face_uv(p, normal)
                }
            };
            let centre = self.vertices.len() as u32;
            self.vertices.push(Vertex {
                pos: p,
                normal,
                uv: cap_uv(p),
            });
            for k in 0..n {
                let th = k as f32 / n as f32 * std::f32::consts::TAU;
                let p = [c[0] + rv * th.cos(), c[1] + rv * th.sin(), z];
                self.vertices.push(Vertex {
                    pos: p,
                    normal,
                    uv: cap_uv(p),
                });
            }
            let idx = &mut out[usize::from(vertex_lit)];
            for k in 0..n as u32 {
                let (a, b) = (centre + 1 + k, centre + 1 + (k + 1) % n as u32);
                if up {
                    idx.extend_from_slice(&[centre, a, b]);
                } else {
                    idx.extend_from_slice(&[centre, b, a]);
                }
            }
        }
    }
}

/// How a flat face (centre `c`, unit normal `n`, two in-plane axes with their half sizes) is
/// lit: per pixel if a point light is too close to its plane, else per vertex on a grid
/// graded with the distance to the lights that face it (a face turned away from every
/// light gets no light from them at any point, so one cell is exact).
fn face_lighting(c: V3, n: V3, axes: [(V3, f32); 2], lights: &[PointLight]) -> Lighting {
    let [(t, a), (b, h)] = axes;
    let facing: Vec<(&PointLight, f32)> = lights
        .iter()
        .filter_map(|l| {
            let d = dot(n, sub(l.pos, c));
            (d > 0.0).then_some((l, d))
        })
        .collect();
    // The irradiance on the face is at most the light's over the squared distance to the
    // face's nearest point.
    let near2 = |l: &PointLight, d: f32| {
        let off = sub(l.pos, c);
        let (u, v) = (dot(off, t), dot(off, b));
        let (du, dv) = ((u.abs() - a).max(0.0), (v.abs() - h).max(0.0));
        d * d + du * du + dv * dv
    };
    if facing
        .iter()
        .any(|&(l, d)| l.peak > VERTEX_LIT_MAX * near2(l, d))
    {
        return Lighting::Pixel;
    }
    if facing.is_empty() {
        return Lighting::Vertex(vec![-a, a], vec![-h, h]);
    }
    // Along each axis, the distance from a light to a point of the face is at least the
    // hypotenuse of the light's offset along the axis and its distance to the plane.
    let along = |axis: V3| -> Vec<(f32, f32, f32)> {
        facing
            .iter()
            .map(|&(l, d)| (dot(axis, sub(l.pos, c)), d, l.range))
            .collect()
    };
    Lighting::Vertex(cuts(a, &along(t)), cuts(h, &along(b)))
}

/// Cut positions on `[-half, half]`: steps of `GRADE` × the distance to the nearest light,
/// each light given as (its coordinate along the axis, its distance off it, its range).
fn cuts(half: f32, lights: &[(f32, f32, f32)]) -> Vec<f32> {
    let cell_max = lights
        .iter()
        .fold(CELL_MAX, |m, &(_, _, range)| m.min(range / 4.0))
        .max(CELL_MIN);
    let mut s = vec![-half];
    loop {
        let x = *s.last().expect("starts with -half");
        let r = lights
            .iter()
            .map(|&(p, off, _)| (x - p).hypot(off))
            .fold(f32::MAX, f32::min);
        let step = (GRADE * r).clamp(CELL_MIN, cell_max);
        // Close with the edge rather than leave a sliver cell.
        if x + 1.25 * step >= half {
            s.push(half);
            return s;
        }
        s.push(x + step);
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

    /// Point-light irradiance at `p` (normal `n`), as scene.wgsl's `light` computes it.
    fn irradiance(lights: &[PointLight], p: V3, n: V3) -> f32 {
        lights
            .iter()
            .map(|l| {
                let tl = sub(l.pos, p);
                let d2 = dot(tl, tl).max(1e-4);
                let inv_d = 1.0 / d2.sqrt();
                let ndl = dot(n, tl).max(0.0) * inv_d;
                let x2 = d2 / (l.range * l.range);
                let window = (1.0 - x2 * x2).clamp(0.0, 1.0);
                l.peak * ndl * window * window / d2
            })
            .sum()
    }

    #[test]
    fn vertex_lighting_stays_within_a_few_gray_levels_of_per_pixel() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/office_hover.toml");
        let world = World::from_scenario(&scenes::load_file(&path).unwrap());
        let m = Mesh::graded(&world);
        let lights: Vec<PointLight> = world
            .lights
            .iter()
            .map(|l| match l {
                scenes::Light::Point {
                    position,
                    intensity,
                    range,
                    ..
                } => PointLight {
                    pos: *position,
                    peak: *intensity,
                    range: *range,
                },
                _ => unreachable!("office_hover has point lights only"),
            })
            .collect();
        let (mut worst, mut sum, mut count) = (0.0f32, 0.0f32, 0u32);
        let mut lit = 0;
        for g in m.groups.iter().filter(|g| g.vertex_lit) {
            let range = g.first_index as usize..(g.first_index + g.index_count) as usize;
            for tri in m.indices[range].chunks_exact(3) {
                lit += 1;
                let v = [0, 1, 2].map(|k| m.vertices[tri[k] as usize]);
                let e = v.map(|v| irradiance(&lights, v.pos, v.normal));
                for (wa, wb) in [
                    (0.2, 0.2),
                    (0.6, 0.2),
                    (0.2, 0.6),
                    (0.33, 0.33),
                    (0.5, 0.45),
                ] {
                    let wc = 1.0 - wa - wb;
                    let p = add(add(mul(v[0].pos, wa), mul(v[1].pos, wb)), mul(v[2].pos, wc));
                    let n = add(
                        add(mul(v[0].normal, wa), mul(v[1].normal, wb)),
                        mul(v[2].normal, wc),
                    );
                    let n = mul(n, 1.0 / dot(n, n).sqrt());
                    let gouraud = e[0] * wa + e[1] * wb + e[2] * wc;
                    let err = (gouraud - irradiance(&lights, p, n)).abs();
                    worst = worst.max(err);
                    sum += err;
                    count += 1;
                }
            }
        }
        // The walls, floor and furniture are lit per vertex; the ceiling (0.2 m above the
        // lamps) per pixel.
        assert!(lit > 100, "{lit} vertex-lit triangles");
        assert!(m.groups.iter().any(|g| !g.vertex_lit));
        // Irradiance 1 is 255 gray levels on a white surface at gain 1. Measured: worst
        // 0.016 (4 levels on white, under 2 on the brick), mean 0.0018 (half a level).
        let mean = sum / count as f32;
        assert!(worst < 0.02, "worst Gouraud error {worst}");
        assert!(mean < 0.0025, "mean Gouraud error {mean}");
    }

    #[test]
    fn few_point_lights_light_every_face_per_pixel_in_one_cell() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/office_hover.toml");
        let world = World::from_scenario(&scenes::load_file(&path).unwrap());
        assert!(world.lights.len() < VERTEX_LIT_FROM);
        let m = Mesh::lit_by(&world);
        assert!(m.groups.iter().all(|g| !g.vertex_lit));
        assert_eq!(m.indices.len(), Mesh::from_world(&world).indices.len());
        assert!(Mesh::graded(&world).indices.len() > m.indices.len());
    }

    #[test]
    fn box_faces_wind_outward_and_uvs_are_metres() {
        let mut m = Mesh::default();
        let mut out: [Vec<u32>; 2] = Default::default();
        m.push_box([1.0, 2.0, 0.5], [0.5, 0.25, 0.5], 0.3, false, &[], &mut out);
        m.indices = out.concat();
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
    fn pillar_polygons_stay_within_tolerance_of_the_circle() {
        for r in [0.05f32, 0.2, 0.5, 1.5] {
            let (n, rv) = cylinder_segments(r);
            let mid = rv * (std::f32::consts::PI / n as f32).cos();
            assert!(rv - r <= CYLINDER_TOLERANCE * 1.001, "r {r}: vertices {rv}");
            assert!(r - mid <= CYLINDER_TOLERANCE * 1.001, "r {r}: facets {mid}");
            // And not many more segments than that needs.
            let (m, _) = cylinder_segments_with(r, n - 1);
            assert!(r - m > CYLINDER_TOLERANCE || n == 8, "r {r}: {n} segments");
        }
        assert_eq!(cylinder_segments(0.2).0, 32);
    }

    /// How far inside the circle the facet middles of `n` balanced segments lie.
    fn cylinder_segments_with(r: f32, n: usize) -> (f32, f32) {
        let rv = 2.0 * r / (1.0 + (std::f32::consts::PI / n as f32).cos());
        (rv * (std::f32::consts::PI / n as f32).cos(), rv)
    }

    #[test]
    fn cylinder_winds_outward() {
        let mut m = Mesh::default();
        let mut out: [Vec<u32>; 2] = Default::default();
        m.push_cylinder([0.0, 0.0], 0.2, 0.0, 3.0, false, &[], &mut out);
        m.indices = out.concat();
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
