//! The scene as solid geometry, the one description both the renderer and MuJoCo consume, so
//! the drone collides with exactly what its camera sees.
//!
//! Rooms become a floor slab, a ceiling slab and four wall slabs (with doorways cut where a
//! corridor meets them); corridors become floor, ceiling and two side walls, open at the ends;
//! boxes and pillars stay what they are. Every slab is a [`Solid`] with a material index.

use std::path::PathBuf;

use scenes::{Ambient, Light, Material, Scenario};

/// Thickness of generated walls, floors and ceilings, m (outside the free space).
pub const SLAB: f32 = 0.1;

/// What a solid is, for faults that target surfaces and for logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Floor,
    Ceiling,
    Wall,
    Obstacle,
}

/// A solid's shape in world ENU coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with its centre, half extents (before yaw) and yaw about z (rad).
    Box {
        center: [f32; 3],
        half: [f32; 3],
        yaw: f32,
    },
    /// A vertical cylinder from `z0` to `z1`.
    Cylinder {
        center: [f32; 2],
        radius: f32,
        z0: f32,
        z1: f32,
    },
}

/// One piece of solid geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Solid {
    /// Name of the scene element it came from (room, corridor, box or pillar name, or a
    /// generated `rooms[0]`-style name), so `plain_surface` faults can find it.
    pub owner: String,
    pub role: Role,
    pub shape: Shape,
    /// Index into [`World::materials`].
    pub material: usize,
}

/// Everything solid, lit and coloured in a scene.
#[derive(Debug, Clone)]
pub struct World {
    pub solids: Vec<Solid>,
    /// Materials by index, with their scene names.
    pub materials: Vec<(String, Material)>,
    pub ambient: Ambient,
    pub lights: Vec<Light>,
    /// Seed for procedural textures.
    pub seed: u64,
    /// Folder of the scene file, for image materials.
    pub scene_dir: PathBuf,
}

impl World {
    /// Build the world of a (validated) scene.
    pub fn from_scenario(s: &Scenario) -> World {
        let materials: Vec<(String, Material)> = s
            .materials
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let mat = |name: &str| {
            materials
                .iter()
                .position(|(n, _)| n == name)
                .expect("validated scene refers to defined materials")
        };
        let mut solids = Vec::new();
        let ceiling = s.world.ceiling_height;

        for (i, r) in s.world.rooms.iter().enumerate() {
            let owner = r.name.clone().unwrap_or_else(|| format!("rooms[{i}]"));
            let h = r.height.unwrap_or(ceiling);
            let [cx, cy] = r.center;
            let [hx, hy] = [r.size[0] / 2.0, r.size[1] / 2.0];
            let slab = |z: f32| Shape::Box {
                center: [cx, cy, z],
                half: [hx + SLAB, hy + SLAB, SLAB / 2.0],
                yaw: 0.0,
            };
            let push = |solids: &mut Vec<Solid>, role, shape, m| {
                solids.push(Solid {
                    owner: owner.clone(),
                    role,
                    shape,
                    material: m,
                })
            };
            push(&mut solids, Role::Floor, slab(-SLAB / 2.0), mat(&r.floor));
            push(
                &mut solids,
                Role::Ceiling,
                slab(h + SLAB / 2.0),
                mat(&r.ceiling),
            );
            // Four walls as segments along the inner boundary, each offset outward by SLAB/2.
            let corners = [
                ([cx - hx, cy - hy], [cx + hx, cy - hy], [0.0, -1.0]),
                ([cx + hx, cy - hy], [cx + hx, cy + hy], [1.0, 0.0]),
                ([cx + hx, cy + hy], [cx - hx, cy + hy], [0.0, 1.0]),
                ([cx - hx, cy + hy], [cx - hx, cy - hy], [-1.0, 0.0]),
            ];
            for (a, b, out) in corners {
                for (a, b, z0, z1) in wall_pieces(a, b, h, &s.world.corridors, ceiling) {
                    let shape = wall_box(a, b, out, z0, z1);
                    push(&mut solids, Role::Wall, shape, mat(&r.walls));
                }
            }
        }

        for (i, c) in s.world.corridors.iter().enumerate() {
            let owner = c.name.clone().unwrap_or_else(|| format!("corridors[{i}]"));
            let h = c.height.unwrap_or(ceiling);
            let (dx, dy) = (c.to[0] - c.from[0], c.to[1] - c.from[1]);
            let len = (dx * dx + dy * dy).sqrt();
            let yaw = dy.atan2(dx);
            let mid = [(c.from[0] + c.to[0]) / 2.0, (c.from[1] + c.to[1]) / 2.0];
            let half_w = c.width / 2.0;
            let mut push = |role, shape, m| {
                solids.push(Solid {
                    owner: owner.clone(),
                    role,
                    shape,
                    material: m,
                })
            };
            let slab = |z: f32| Shape::Box {
                center: [mid[0], mid[1], z],
                half: [len / 2.0, half_w + SLAB, SLAB / 2.0],
                yaw,
            };
            push(Role::Floor, slab(-SLAB / 2.0), mat(&c.floor));
            push(Role::Ceiling, slab(h + SLAB / 2.0), mat(&c.ceiling));
            let (nx, ny) = (-yaw.sin(), yaw.cos());
            for side in [-1.0f32, 1.0] {
                let off = side * (half_w + SLAB / 2.0);
                push(
                    Role::Wall,
                    Shape::Box {
                        center: [mid[0] + nx * off, mid[1] + ny * off, h / 2.0],
                        half: [len / 2.0, SLAB / 2.0, h / 2.0],
                        yaw,
                    },
                    mat(&c.walls),
                );
            }
        }

        for (i, b) in s.world.boxes.iter().enumerate() {
            solids.push(Solid {
                owner: b.name.clone().unwrap_or_else(|| format!("boxes[{i}]")),
                role: Role::Obstacle,
                shape: Shape::Box {
                    center: [
                        b.position[0],
                        b.position[1],
                        b.position[2] + b.size[2] / 2.0,
                    ],
                    half: [b.size[0] / 2.0, b.size[1] / 2.0, b.size[2] / 2.0],
                    yaw: b.yaw_deg.to_radians(),
                },
                material: mat(&b.material),
            });
        }
        for (i, p) in s.world.pillars.iter().enumerate() {
            let top = p.height.unwrap_or_else(|| {
                s.space_at([p.center[0], p.center[1], 0.01])
                    .map_or(ceiling, |sp| sp.ceiling)
            });
            solids.push(Solid {
                owner: p.name.clone().unwrap_or_else(|| format!("pillars[{i}]")),
                role: Role::Obstacle,
                shape: Shape::Cylinder {
                    center: p.center,
                    radius: p.radius,
                    z0: 0.0,
                    z1: top,
                },
                material: mat(&p.material),
            });
        }

        World {
            solids,
            materials,
            ambient: s.world.ambient.clone(),
            lights: s.world.lights.clone(),
            seed: s.seed,
            scene_dir: s
                .source
                .as_ref()
                .and_then(|p| p.parent().map(PathBuf::from))
                .unwrap_or_else(|| PathBuf::from(".")),
        }
    }
}

/// A wall slab on the segment a→b (inner face on the segment), from z0 to z1, pushed
/// outward along `out` by half its thickness.
fn wall_box(a: [f32; 2], b: [f32; 2], out: [f32; 2], z0: f32, z1: f32) -> Shape {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = (dx * dx + dy * dy).sqrt();
    Shape::Box {
        center: [
            (a[0] + b[0]) / 2.0 + out[0] * SLAB / 2.0,
            (a[1] + b[1]) / 2.0 + out[1] * SLAB / 2.0,
            (z0 + z1) / 2.0,
        ],
        half: [len / 2.0, SLAB / 2.0, (z1 - z0) / 2.0],
        yaw: dy.atan2(dx),
    }
}

/// The pieces of an axis-aligned wall a→b of height h left after cutting a doorway wherever
/// a corridor's end crosses it: (from, to, z0, z1) each.
fn wall_pieces(
    a: [f32; 2],
    b: [f32; 2],
    h: f32,
    corridors: &[scenes::Corridor],
    default_ceiling: f32,
) -> Vec<([f32; 2], [f32; 2], f32, f32)> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = (dx * dx + dy * dy).sqrt();
    let (ux, uy) = (dx / len, dy / len);
    // Openings as [t0, t1] along the wall, with their height.
    let mut openings: Vec<(f32, f32, f32)> = Vec::new();
    for c in corridors {
        // Where the corridor's centre line crosses the wall's line.
        let (cx, cy) = (c.to[0] - c.from[0], c.to[1] - c.from[1]);
        let denom = cx * uy - cy * ux;
        if denom.abs() < 1e-6 {
            continue; // parallel
        }
        let (wx, wy) = (a[0] - c.from[0], a[1] - c.from[1]);
        let s = (wx * uy - wy * ux) / denom; // along corridor, 0..1
        let t = (wx * cy - wy * cx) / denom; // along wall, metres
        let clen = (cx * cx + cy * cy).sqrt();
        let reach = 0.5 * SLAB / clen + 1e-3;
        if !(-reach..=1.0 + reach).contains(&s) {
            continue;
        }
        let cos = (denom / clen).abs();
        let half = c.width / 2.0 / cos.max(1e-3);
        let (t0, t1) = ((t - half).max(0.0), (t + half).min(len));
        if t1 > t0 {
            openings.push((t0, t1, c.height.unwrap_or(default_ceiling).min(h)));
        }
    }
    openings.sort_by(|x, y| x.0.total_cmp(&y.0));
    // Pieces that reach a corner run on by the slab thickness, so corners close.
    let at = |t: f32| {
        let t = if t <= 0.0 {
            -SLAB
        } else if t >= len {
            len + SLAB
        } else {
            t
        };
        [a[0] + ux * t, a[1] + uy * t]
    };
    let mut pieces = Vec::new();
    let mut t = 0.0;
    for (t0, t1, oh) in openings {
        if t0 > t {
            pieces.push((at(t), at(t0), 0.0, h));
        }
        if oh < h {
            pieces.push((at(t0), at(t1), oh, h)); // lintel above the doorway
        }
        t = t.max(t1);
    }
    if t < len {
        pieces.push((at(t), at(len), 0.0, h));
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(extra: &str) -> Scenario {
        let text = format!(
            r#"
name = "t"
duration = 10.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
ceiling_height = 3.0
[[world.rooms]]
center = [0.0, 0.0]
size = [4.0, 4.0]
walls = "m"
floor = "m"
ceiling = "m"
{extra}
[[mission]]
action = "takeoff"
altitude = 1.0
"#
        );
        scenes::load_str(&text, std::path::Path::new("t.toml")).unwrap()
    }

    #[test]
    fn a_room_is_floor_ceiling_and_four_walls() {
        let w = World::from_scenario(&scene(""));
        let count = |r| w.solids.iter().filter(|s| s.role == r).count();
        assert_eq!(
            (count(Role::Floor), count(Role::Ceiling), count(Role::Wall)),
            (1, 1, 4)
        );
        // The east wall's inner face is at x = 2.
        let east = w
            .solids
            .iter()
            .find_map(|s| match s.shape {
                Shape::Box { center, half, yaw } if s.role == Role::Wall && center[0] > 1.0 => {
                    Some((center, half, yaw))
                }
                _ => None,
            })
            .unwrap();
        assert!((east.0[0] - east.1[1] - 2.0).abs() < 1e-5, "{east:?}");
    }

    #[test]
    fn a_corridor_cuts_a_doorway_in_the_wall_it_leaves_through() {
        let w = World::from_scenario(&scene(
            r#"[[world.corridors]]
from = [2.0, 0.0]
to = [8.0, 0.0]
width = 1.2
height = 2.5
walls = "m"
floor = "m"
ceiling = "m""#,
        ));
        let room_walls: Vec<_> = w
            .solids
            .iter()
            .filter(|s| s.role == Role::Wall && s.owner == "rooms[0]")
            .collect();
        // East wall split in two beside the door, plus a lintel above it: 3 + 3 whole walls.
        assert_eq!(room_walls.len(), 6, "{room_walls:#?}");
        let lintel = room_walls
            .iter()
            .find_map(|s| match s.shape {
                Shape::Box { center, half, .. } if center[2] - half[2] > 0.1 => {
                    Some((center, half))
                }
                _ => None,
            })
            .unwrap();
        assert!((lintel.0[2] - lintel.1[2] - 2.5).abs() < 1e-5);
        assert!(
            (lintel.1[0] - 0.6).abs() < 1e-4,
            "door 1.2 m wide: {lintel:?}"
        );
    }
}
