//! The scene in 3D: the same solids the renderer draws and MuJoCo collides with, as meshes in
//! each material's main colour, and the lights as labelled points.
//!
//! Ceilings go under their own entity so the default layout can leave them out of the 3D
//! view (seen from above, they would hide the room).

use anyhow::Result;
use scenes::{Light, Material};
use sim::render::Mesh;
use sim::world::{Role, World};

use super::Recorder;
use super::sdk as rerun;

/// Log the world's geometry and lights (static: they do not move).
pub fn log_world(rec: &Recorder, world: &World) -> Result<()> {
    // One mesh per (role, owner, material), so each can be picked and hidden by name.
    let mut groups: Vec<(Role, &str, usize, Vec<usize>)> = Vec::new();
    for (i, s) in world.solids.iter().enumerate() {
        match groups
            .iter_mut()
            .find(|(r, o, m, _)| *r == s.role && *o == s.owner && *m == s.material)
        {
            Some(g) => g.3.push(i),
            None => groups.push((s.role, &s.owner, s.material, vec![i])),
        }
    }
    for (role, owner, material, solids) in groups {
        let part = World {
            solids: solids.iter().map(|&i| world.solids[i].clone()).collect(),
            ..world.clone()
        };
        let mesh = Mesh::from_world(&part);
        let (name, mat) = &world.materials[material];
        let [r, g, b] = main_color(mat);
        let entity: rerun::EntityPath = ["world", "scene", role_folder(role), owner, name.as_str()]
            .into_iter()
            .map(rerun::EntityPathPart::from)
            .collect();
        rec.log_static(
            entity,
            &rerun::Mesh3D::new(mesh.vertices.iter().map(|v| v.pos))
                .with_vertex_normals(mesh.vertices.iter().map(|v| v.normal))
                .with_triangle_indices(mesh.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]))
                .with_albedo_factor(rerun::Rgba32::from_linear_unmultiplied_rgba_f32(
                    r, g, b, 1.0,
                )),
        )?;
    }
    if !world.lights.is_empty() {
        let labels: Vec<String> = world
            .lights
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let kind = match l {
                    Light::Point { .. } => "point",
                    Light::Spot { .. } => "spot",
                };
                format!(
                    "{} ({kind})",
                    l.name().map_or(format!("light {i}"), str::to_owned)
                )
            })
            .collect();
        let colors: Vec<rerun::Color> = world
            .lights
            .iter()
            .map(|l| {
                let [r, g, b] = match l {
                    Light::Point { color, .. } | Light::Spot { color, .. } => *color,
                };
                rgb(r, g, b)
            })
            .collect();
        rec.log_static(
            "world/lights",
            &rerun::Points3D::new(world.lights.iter().map(|l| l.position()))
                .with_radii([0.08])
                .with_colors(colors)
                .with_labels(labels),
        )?;
    }
    Ok(())
}

fn role_folder(role: Role) -> &'static str {
    match role {
        Role::Floor => "floor",
        Role::Ceiling => "ceiling",
        Role::Wall => "walls",
        Role::Obstacle => "obstacles",
    }
}

/// The colour a material reads as from a distance (its texture is not drawn).
fn main_color(m: &Material) -> [f32; 3] {
    match m {
        Material::Plain { color }
        | Material::Noise { color, .. }
        | Material::Wood { color, .. } => *color,
        Material::Checker {
            color_a, color_b, ..
        } => [0, 1, 2].map(|i| (color_a[i] + color_b[i]) / 2.0),
        Material::Brick { brick_color, .. } => *brick_color,
        Material::Image { .. } => [0.6, 0.6, 0.6],
    }
}

/// A 0–1 RGB colour as Rerun's 8-bit one.
pub fn rgb(r: f32, g: f32, b: f32) -> rerun::Color {
    let c = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    rerun::Color::from_rgb(c(r), c(g), c(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkerboards_read_as_the_mean_of_their_colours() {
        let m = Material::Checker {
            color_a: [0.0, 0.2, 1.0],
            color_b: [1.0, 0.2, 0.0],
            square: 0.1,
        };
        assert_eq!(main_color(&m), [0.5, 0.2, 0.5]);
    }
}
