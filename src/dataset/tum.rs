//! TUM RGB-D: `rgb.txt` (`timestamp filename`), `groundtruth.txt` (TUM format, camera pose).
//! The dataset ships no calibration file; the published intrinsics of the Freiburg 1/2/3
//! cameras are chosen from the directory name, or a `camera.txt` (`fx fy cx cy [k1 k2 p1 p2 k3]`)
//! in the directory overrides them.

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::Isometry3;
use vo::CameraIntrinsics;

use super::{Frame, Layout, Sequence, first_size};
use crate::traj::Trajectory;

pub fn open(dir: &Path) -> Result<Sequence> {
    let list = dir.join("rgb.txt");
    let text = std::fs::read_to_string(&list)
        .with_context(|| format!("cannot read {}", list.display()))?;
    let mut frames = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(t), Some(f)) = (it.next(), it.next()) else {
            bail!(
                "{}:{}: expected `timestamp filename`",
                list.display(),
                n + 1
            );
        };
        let t: f64 = t
            .parse()
            .with_context(|| format!("{}:{}: `{t}` is not a timestamp", list.display(), n + 1))?;
        frames.push(Frame {
            t_us: (t * 1e6).round() as u64,
            path: dir.join(f),
        });
    }
    let (w, h) = first_size(&frames)?;
    let camera = intrinsics(dir, w, h)?;
    let gt = dir.join("groundtruth.txt");
    let groundtruth = if gt.is_file() {
        Some(Trajectory::read_tum(&gt)?)
    } else {
        None
    };
    Ok(Sequence {
        imu: Vec::new(),
        range: Vec::new(),
        layout: Layout::Tum,
        camera,
        body_from_camera: Isometry3::identity(),
        frames,
        groundtruth,
    })
}

fn intrinsics(dir: &Path, w: usize, h: usize) -> Result<CameraIntrinsics> {
    let file = dir.join("camera.txt");
    let v: Vec<f64> = if file.is_file() {
        let text = std::fs::read_to_string(&file)?;
        let v: Vec<f64> = text
            .split_whitespace()
            .map(|s| {
                s.parse::<f64>()
                    .with_context(|| format!("{}: `{s}` is not a number", file.display()))
            })
            .collect::<Result<_>>()?;
        if v.len() != 4 && v.len() != 9 {
            bail!(
                "{}: expected `fx fy cx cy [k1 k2 p1 p2 k3]`, got {} numbers",
                file.display(),
                v.len()
            );
        }
        v
    } else {
        let name = dir.to_string_lossy();
        if name.contains("freiburg1") {
            vec![
                517.3, 516.5, 318.6, 255.3, 0.2624, -0.9531, -0.0054, 0.0026, 1.1633,
            ]
        } else if name.contains("freiburg2") {
            vec![
                520.9, 521.0, 325.1, 249.7, 0.2312, -0.7849, -0.0033, -0.0001, 0.9172,
            ]
        } else if name.contains("freiburg3") {
            vec![535.4, 539.2, 320.1, 247.6]
        } else {
            bail!(
                "{}: cannot tell the TUM camera (no freiburg1/2/3 in the name); write camera.txt with `fx fy cx cy [k1 k2 p1 p2 k3]`",
                dir.display()
            )
        }
    };
    let mut c = CameraIntrinsics::pinhole(w, h, v[0], v[1], v[2], v[3]);
    if v.len() == 9 {
        (c.k1, c.k2, c.p1, c.p2, c.k3) = (v[4], v[5], v[6], v[7], v[8]);
    }
    Ok(c)
}
