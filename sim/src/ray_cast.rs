//! Rays against the world's solids: the rangefinder's truth where no physics engine runs.
//!
//! In the closed loop MuJoCo casts the rangefinder's ray against the geoms it built from the
//! [`World`]; a kinematic flight (`vobench render`) has no MuJoCo, so this casts the same ray
//! against the same boxes and cylinders, and an offline sequence gets the readings the loop's
//! VO would have had.

use nalgebra::{Point3, Rotation3, Vector3};

use crate::world::{Shape, World};

impl World {
    /// Distance along the unit vector `dir` from `origin` to the nearest solid surface, if one
    /// lies within `max` metres. A ray that starts inside a solid or on its surface reads 0:
    /// a sensor pressed against a surface sees nothing beyond it.
    pub fn ray_cast(&self, origin: Point3<f64>, dir: Vector3<f64>, max: f64) -> Option<f64> {
        self.solids
            .iter()
            .filter_map(|s| s.shape.ray_hit(origin, dir))
            .filter(|&t| t <= max)
            .min_by(f64::total_cmp)
    }
}

impl Shape {
    /// Distance along `dir` to where the ray first meets this shape's surface (t > 0).
    pub fn ray_hit(&self, origin: Point3<f64>, dir: Vector3<f64>) -> Option<f64> {
        match *self {
            Shape::Box { center, half, yaw } => {
                // Into the box's own frame, where it is axis-aligned.
                let to_local = Rotation3::from_axis_angle(&Vector3::z_axis(), -(yaw as f64));
                let c = Point3::new(center[0] as f64, center[1] as f64, center[2] as f64);
                let o = to_local * (origin - c);
                let d = to_local * dir;
                let h = Vector3::new(half[0] as f64, half[1] as f64, half[2] as f64);
                slab_hit(o, d, h)
            }
            Shape::Cylinder {
                center,
                radius,
                z0,
                z1,
            } => cylinder_hit(
                origin.coords - Vector3::new(center[0] as f64, center[1] as f64, 0.0),
                dir,
                radius as f64,
                (z0 as f64, z1 as f64),
            ),
        }
    }
}

/// The slab test for an axis-aligned box of half extents `h` about the origin.
fn slab_hit(o: Vector3<f64>, d: Vector3<f64>, h: Vector3<f64>) -> Option<f64> {
    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..3 {
        if d[i].abs() < 1e-12 {
            if o[i].abs() > h[i] {
                return None;
            }
            continue;
        }
        let (a, b) = ((-h[i] - o[i]) / d[i], (h[i] - o[i]) / d[i]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    first_positive(near, far)
}

/// A vertical cylinder about the z axis from `z0` to `z1`: its side and its two caps.
fn cylinder_hit(o: Vector3<f64>, d: Vector3<f64>, r: f64, (z0, z1): (f64, f64)) -> Option<f64> {
    // Where the ray is within the radius (the infinite cylinder)…
    let a = d.x * d.x + d.y * d.y;
    let b = o.x * d.x + o.y * d.y;
    let c = o.x * o.x + o.y * o.y - r * r;
    let (mut near, mut far) = if a < 1e-12 {
        if c > 0.0 {
            return None;
        }
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        ((-b - s) / a, (-b + s) / a)
    };
    // …and between its caps.
    if d.z.abs() < 1e-12 {
        if o.z < z0 || o.z > z1 {
            return None;
        }
    } else {
        let (p, q) = ((z0 - o.z) / d.z, (z1 - o.z) / d.z);
        near = near.max(p.min(q));
        far = far.min(p.max(q));
    }
    first_positive(near, far)
}

/// Where the ray enters the interval [`near`, `far`] it spends inside a solid: 0 if it
/// starts there, `None` if the solid lies behind it or is missed.
fn first_positive(near: f64, far: f64) -> Option<f64> {
    if near > far || far < 0.0 {
        None
    } else {
        Some(near.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> World {
        let text = r#"
name = "t"
duration = 10.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
ceiling_height = 3.0
[[world.rooms]]
center = [0.0, 0.0]
size = [8.0, 6.0]
walls = "m"
floor = "m"
ceiling = "m"
[[world.boxes]]
position = [1.0, 0.0, 0.0]
size = [0.6, 0.4, 0.5]
yaw_deg = 30.0
material = "m"
[[world.pillars]]
center = [-1.0, 1.0]
radius = 0.2
height = 1.5
material = "m"
[[mission]]
action = "takeoff"
altitude = 1.0
"#;
        World::from_scenario(&scenes::load_str(text, std::path::Path::new("t.toml")).unwrap())
    }

    // The world is f32 (as the GPU and MuJoCo take it): hits are good to about a micrometre.
    const DOWN: Vector3<f64> = Vector3::new(0.0, 0.0, -1.0);

    #[test]
    fn down_reads_the_height_over_floor_box_and_pillar() {
        let w = world();
        let at = |x, y, z| w.ray_cast(Point3::new(x, y, z), DOWN, 8.0);
        let close = |got: Option<f64>, want: f64| {
            let got = got.expect("a hit");
            assert!((got - want).abs() < 1e-5, "{got} against {want}");
        };
        close(at(0.0, -1.0, 1.2), 1.2);
        // Over the yawed box (top at 0.5): its centre; (0.29, 0.19) in its own frame, inside
        // it but outside the unrotated footprint; and (0.29, -0.19) from its centre in the
        // world, inside the unrotated footprint but outside the box.
        close(at(1.0, 0.0, 1.2), 0.7);
        let (s, c) = 30f64.to_radians().sin_cos();
        close(at(1.0 + 0.29 * c - 0.19 * s, 0.29 * s + 0.19 * c, 1.2), 0.7);
        close(at(1.29, -0.19, 1.2), 1.2);
        // The pillar's top cap at 1.5, from above, and the floor beside it.
        close(at(-1.0, 1.1, 2.0), 0.5);
        close(at(-1.0, 1.25, 2.0), 2.0);
        assert_eq!(
            w.ray_cast(Point3::new(0.0, -1.0, 1.2), DOWN, 1.0),
            None,
            "out of range"
        );
        // On the floor, and inside the box: pressed against a surface.
        assert_eq!(at(0.0, -1.0, 0.0), Some(0.0));
        assert_eq!(at(1.0, 0.0, 0.3), Some(0.0));
        // Up from inside the room: the ceiling's underside.
        let up = w.ray_cast(Point3::new(0.0, -1.0, 1.2), -DOWN, 8.0);
        assert!((up.unwrap() - 1.8).abs() < 1e-5, "{up:?}");
    }

    #[test]
    fn sideways_rays_meet_walls_and_the_pillar_side() {
        let w = world();
        // The room is 8 × 6 about the origin: the east wall's inner face is at x = 4.
        let east = w.ray_cast(Point3::new(0.0, -2.0, 1.0), Vector3::x(), 20.0);
        assert!((east.unwrap() - 4.0).abs() < 1e-5, "{east:?}");
        // Towards the pillar (centre (-1, 1), r 0.2) from (-3, 1): its side at x = -1.2.
        let p = w.ray_cast(Point3::new(-3.0, 1.0, 1.0), Vector3::x(), 20.0);
        assert!((p.unwrap() - 1.8).abs() < 1e-5, "{p:?}");
        // Above the pillar's top the ray passes over it to the box, then the wall.
        let over = w.ray_cast(Point3::new(-3.0, 1.0, 1.6), Vector3::x(), 20.0);
        assert!((over.unwrap() - 7.0).abs() < 1e-5, "{over:?}");
    }
}
