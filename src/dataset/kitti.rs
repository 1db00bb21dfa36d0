//! KITTI odometry: `image_0/NNNNNN.png`, `calib.txt` (`P0:` 3×4 projection), `times.txt`
//! (seconds), `poses.txt` (camera-to-world 3×4 per frame, optional). Images are rectified.

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::Isometry3;
use vo::CameraIntrinsics;

use super::{Frame, Layout, Sequence, first_size};
use crate::traj::Trajectory;

pub fn open(dir: &Path) -> Result<Sequence> {
    let calib_path = dir.join("calib.txt");
    let calib = std::fs::read_to_string(&calib_path)
        .with_context(|| format!("cannot read {}", calib_path.display()))?;
    let p0 = calib
        .lines()
        .find_map(|l| l.trim().strip_prefix("P0:"))
        .with_context(|| format!("{}: no `P0:` line", calib_path.display()))?;
    let p: Vec<f64> = p0
        .split_whitespace()
        .map(|s| {
            s.parse::<f64>()
                .with_context(|| format!("{}: P0: `{s}` is not a number", calib_path.display()))
        })
        .collect::<Result<_>>()?;
    if p.len() != 12 {
        bail!(
            "{}: P0 has {} numbers, expected 12 (3×4 row-major)",
            calib_path.display(),
            p.len()
        );
    }
    let mut files: Vec<_> = std::fs::read_dir(dir.join("image_0"))
        .with_context(|| format!("cannot list {}", dir.join("image_0").display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let times_path = dir.join("times.txt");
    let stamps: Vec<f64> = if times_path.is_file() {
        let text = std::fs::read_to_string(&times_path)?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(n, l)| {
                l.trim().parse::<f64>().with_context(|| {
                    format!(
                        "{}:{}: `{}` is not a time in seconds",
                        times_path.display(),
                        n + 1,
                        l.trim()
                    )
                })
            })
            .collect::<Result<_>>()?
    } else {
        (0..files.len()).map(|i| i as f64 * 0.1).collect()
    };
    if stamps.len() != files.len() {
        bail!(
            "{}: {} times for {} images in image_0/",
            times_path.display(),
            stamps.len(),
            files.len()
        );
    }
    let frames: Vec<Frame> = files
        .into_iter()
        .zip(&stamps)
        .map(|(path, &t)| Frame {
            t_us: (t * 1e6).round() as u64,
            path,
        })
        .collect();
    let (w, h) = first_size(&frames)?;
    let camera = CameraIntrinsics::pinhole(w, h, p[0], p[5], p[2], p[6]);
    let poses_path = dir.join("poses.txt");
    let groundtruth = if poses_path.is_file() {
        Some(Trajectory::read_kitti(&poses_path, &stamps)?)
    } else {
        None
    };
    Ok(Sequence {
        imu: Vec::new(),
        range: Vec::new(),
        layout: Layout::Kitti,
        camera,
        body_from_camera: Isometry3::identity(),
        frames,
        groundtruth,
    })
}
