//! A ray-cast synthetic room for VO tests and benchmarks: a textured wall 4 m ahead, a floor
//! 1.2 m below and a wall 3 m to the left of the starting camera (camera frame: x right,
//! y down, z forward).
#![allow(non_snake_case, dead_code)]

use nalgebra::{Isometry3, Vector3};

pub fn hash(i: i64, j: i64, k: i64) -> f64 {
    let mut h = (i as u64).wrapping_mul(0x9E3779B97F4A7C15)
        ^ (j as u64).wrapping_mul(0xC2B2AE3D27D4EB4F)
        ^ (k as u64).wrapping_mul(0x165667B19E3779F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58476D1CE4E5B9);
    h ^= h >> 29;
    (h % 1000) as f64 / 1000.0
}

/// Random-intensity squares (10 cm) with a finer second layer: plenty of FAST corners.
pub fn texture(u: f64, v: f64, plane: i64) -> f64 {
    let a = hash((u / 0.1).floor() as i64, (v / 0.1).floor() as i64, plane);
    let b = hash(
        (u / 0.037).floor() as i64,
        (v / 0.037).floor() as i64,
        plane + 7,
    );
    40.0 + 150.0 * a + 50.0 * b
}

/// Renders the room seen by a camera at pose `t_wc` (camera: x right, y down, z forward; world
/// = camera frame at the start). Wall at z = 4, floor at y = 1.2 (below), left wall at x = −3.
pub fn render_room(t_wc: &Isometry3<f64>, blank: bool, w: usize, h: usize, f: f64) -> Vec<u8> {
    let (W, H, F) = (w, h, f);
    let mut img = vec![0u8; W * H];
    if blank {
        img.iter_mut()
            .enumerate()
            .for_each(|(i, p)| *p = 200 + (i * 7 % 3) as u8);
        return img;
    }
    let c = t_wc.translation.vector;
    let r = t_wc.rotation;
    for y in 0..H {
        for x in 0..W {
            // 2×2 supersampling for anti-aliasing.
            let mut acc = 0.0;
            for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                let d = r * Vector3::new(
                    (x as f64 + sx - W as f64 / 2.0) / F,
                    (y as f64 + sy - H as f64 / 2.0) / F,
                    1.0,
                );
                let mut best = (f64::MAX, 0.0);
                let mut hit = |t: f64, val: f64| {
                    if t > 1e-6 && t < best.0 {
                        best = (t, val);
                    }
                };
                if d.z.abs() > 1e-9 {
                    let t = (4.0 - c.z) / d.z;
                    let p = c + d * t;
                    hit(t, texture(p.x, p.y, 1));
                }
                if d.y.abs() > 1e-9 {
                    let t = (1.2 - c.y) / d.y;
                    let p = c + d * t;
                    hit(t, texture(p.x, p.z, 2));
                }
                if d.x.abs() > 1e-9 {
                    let t = (-3.0 - c.x) / d.x;
                    let p = c + d * t;
                    hit(t, texture(p.z, p.y, 3));
                }
                acc += if best.0 < f64::MAX { best.1 } else { 0.0 };
            }
            img[y * W + x] = (acc / 4.0).clamp(0.0, 255.0) as u8;
        }
    }
    img
}
