//! Readers for image sequences with ground truth: EuRoC (as `vobench render` writes it), TUM
//! RGB-D and KITTI odometry. Each yields the camera, the body→camera extrinsic, the frame list
//! and (when present) the ground-truth body trajectory.

pub mod euroc;
pub mod euroc_writer;
pub mod kitti;
pub mod tum;
pub mod video;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::Isometry3;
use vo::CameraIntrinsics;

use crate::traj::Trajectory;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Euroc,
    Tum,
    Kitti,
}

impl Layout {
    pub fn name(self) -> &'static str {
        match self {
            Layout::Euroc => "euroc",
            Layout::Tum => "tum",
            Layout::Kitti => "kitti",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Frame {
    pub t_us: u64,
    pub path: PathBuf,
}

#[derive(Clone, Debug)]
pub struct Sequence {
    pub layout: Layout,
    pub camera: CameraIntrinsics,
    pub body_from_camera: Isometry3<f64>,
    pub frames: Vec<Frame>,
    /// Ground-truth body poses (timestamps in seconds), if the sequence has them.
    pub groundtruth: Option<Trajectory>,
    /// The body's IMU (EuRoC `imu0`: body = IMU frame), time-ordered; empty without one.
    pub imu: Vec<vo::ImuSample>,
    /// The downward rangefinder's readings (`range0`, as `vobench render` writes it),
    /// time-ordered; empty without one.
    pub range: Vec<vo::RangeReading>,
}

/// Which layout `dir` has, by its marker files.
pub fn detect(dir: &Path) -> Result<Layout> {
    if !dir.is_dir() {
        bail!("{} is not a directory", dir.display());
    }
    if dir.join("mav0/cam0").is_dir() || dir.join("cam0/data").is_dir() {
        Ok(Layout::Euroc)
    } else if dir.join("rgb.txt").is_file() {
        Ok(Layout::Tum)
    } else if dir.join("image_0").is_dir() && dir.join("calib.txt").is_file() {
        Ok(Layout::Kitti)
    } else {
        bail!(
            "{}: not a known sequence layout; expected EuRoC (mav0/cam0/data/ or cam0/data/), \
             TUM RGB-D (rgb.txt) or KITTI odometry (image_0/ and calib.txt)",
            dir.display()
        )
    }
}

/// Opens a sequence of any supported layout.
pub fn open(dir: &Path) -> Result<Sequence> {
    let seq = match detect(dir)? {
        Layout::Euroc => euroc::open(dir),
        Layout::Tum => tum::open(dir),
        Layout::Kitti => kitti::open(dir),
    }?;
    if seq.frames.is_empty() {
        bail!("{}: the sequence has no frames", dir.display());
    }
    if seq.frames.windows(2).any(|w| w[1].t_us <= w[0].t_us) {
        bail!(
            "{}: frame timestamps are not strictly increasing",
            dir.display()
        );
    }
    Ok(seq)
}

/// Loads a frame as 8-bit grayscale.
pub fn load_gray(path: &Path) -> Result<image::GrayImage> {
    Ok(image::open(path)
        .with_context(|| format!("cannot decode image {}", path.display()))?
        .to_luma8())
}

/// Image size of the first frame (the camera files of TUM and KITTI do not state it).
pub(crate) fn first_size(frames: &[Frame]) -> Result<(usize, usize)> {
    let f = frames.first().context("the sequence has no frames")?;
    let (w, h) = image::image_dimensions(&f.path)
        .with_context(|| format!("cannot read {}", f.path.display()))?;
    Ok((w as usize, h as usize))
}

/// Reads a ground-truth file given on the command line: TUM (8 columns) or KITTI poses
/// (12 columns, using `stamps` for time).
pub fn read_groundtruth(path: &Path, stamps: &[f64]) -> Result<Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let cols = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.split_whitespace().count())
        .with_context(|| format!("{}: no data lines", path.display()))?;
    match cols {
        8 => Trajectory::read_tum(path),
        12 => Trajectory::read_kitti(path, stamps),
        n => bail!(
            "{}: {n} columns; expected TUM (8: t x y z qx qy qz qw) or KITTI poses (12)",
            path.display()
        ),
    }
}
