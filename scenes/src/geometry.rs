//! Where things are in a scene: which room or corridor holds a point, how far the nearest
//! wall is, and what obstacle a point is in. The validator uses it to reject a light or a
//! waypoint inside a wall; the bench uses it to detect collisions.

use crate::schema::{Corridor, Room, Scenario};

/// The free space a point is in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Space {
    /// Ceiling height there, m.
    pub ceiling: f32,
    /// Horizontal distance to the nearest wall of the room or corridor, m.
    pub wall_distance: f32,
}

fn room_space(r: &Room, default_ceiling: f32, p: [f32; 3]) -> Option<Space> {
    let dx = r.size[0] / 2.0 - (p[0] - r.center[0]).abs();
    let dy = r.size[1] / 2.0 - (p[1] - r.center[1]).abs();
    let ceiling = r.height.unwrap_or(default_ceiling);
    (dx >= 0.0 && dy >= 0.0 && p[2] >= 0.0 && p[2] < ceiling).then_some(Space {
        ceiling,
        wall_distance: dx.min(dy),
    })
}

/// Along-axis position and signed side offset of `p` in a corridor's frame.
pub(crate) fn corridor_local(c: &Corridor, p: [f32; 2]) -> (f32, f32, f32) {
    let (ax, ay) = (c.to[0] - c.from[0], c.to[1] - c.from[1]);
    let len = (ax * ax + ay * ay).sqrt().max(1e-9);
    let (ux, uy) = (ax / len, ay / len);
    let (rx, ry) = (p[0] - c.from[0], p[1] - c.from[1]);
    (rx * ux + ry * uy, -rx * uy + ry * ux, len)
}

fn corridor_space(c: &Corridor, default_ceiling: f32, p: [f32; 3]) -> Option<Space> {
    let (along, side, len) = corridor_local(c, [p[0], p[1]]);
    let ceiling = c.height.unwrap_or(default_ceiling);
    let half = c.width / 2.0;
    ((0.0..=len).contains(&along) && side.abs() <= half && p[2] >= 0.0 && p[2] < ceiling).then_some(
        Space {
            ceiling,
            wall_distance: half - side.abs(),
        },
    )
}

impl Scenario {
    /// The free space holding `p` (ENU, m), if any; where spaces overlap (a doorway) the one
    /// with the most room to the walls.
    pub fn space_at(&self, p: [f32; 3]) -> Option<Space> {
        let w = &self.world;
        w.rooms
            .iter()
            .filter_map(|r| room_space(r, w.ceiling_height, p))
            .chain(
                w.corridors
                    .iter()
                    .filter_map(|c| corridor_space(c, w.ceiling_height, p)),
            )
            .max_by(|a, b| a.wall_distance.total_cmp(&b.wall_distance))
    }

    /// The box or pillar within `margin` of `p`, described for an error message.
    pub fn obstacle_at(&self, p: [f32; 3], margin: f32) -> Option<String> {
        let w = &self.world;
        for (i, b) in w.boxes.iter().enumerate() {
            let (s, c) = b.yaw_deg.to_radians().sin_cos();
            let (dx, dy) = (p[0] - b.position[0], p[1] - b.position[1]);
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            let lz = p[2] - b.position[2] - b.size[2] / 2.0;
            if lx.abs() <= b.size[0] / 2.0 + margin
                && ly.abs() <= b.size[1] / 2.0 + margin
                && lz.abs() <= b.size[2] / 2.0 + margin
            {
                return Some(describe("boxes", i, b.name.as_deref()));
            }
        }
        for (i, pl) in w.pillars.iter().enumerate() {
            let d = ((p[0] - pl.center[0]).powi(2) + (p[1] - pl.center[1]).powi(2)).sqrt();
            let h = pl.height.unwrap_or(w.ceiling_height);
            if d <= pl.radius + margin && p[2] <= h + margin {
                return Some(describe("pillars", i, pl.name.as_deref()));
            }
        }
        None
    }

    /// Names of every named room, corridor, box and pillar (targets of `plain_surface`).
    pub fn surface_names(&self) -> Vec<String> {
        let w = &self.world;
        w.rooms
            .iter()
            .filter_map(|r| r.name.clone())
            .chain(w.corridors.iter().filter_map(|c| c.name.clone()))
            .chain(w.boxes.iter().filter_map(|b| b.name.clone()))
            .chain(w.pillars.iter().filter_map(|p| p.name.clone()))
            .collect()
    }
}

fn describe(list: &str, i: usize, name: Option<&str>) -> String {
    match name {
        Some(n) => format!("`{n}` (world.{list}[{i}])"),
        None => format!("world.{list}[{i}]"),
    }
}
