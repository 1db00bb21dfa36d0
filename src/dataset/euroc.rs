//! EuRoC MAV layout (also what `vobench render` writes): `[mav0/]cam0/data/<ns>.png`,
//! `cam0/sensor.yaml` (`intrinsics: [fu, fv, cu, cv]`, `distortion_coefficients: [k1, k2, p1,
//! p2]`, `resolution`, `T_BS` body→sensor), `state_groundtruth_estimate0/data.csv`
//! (`#timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, …`, the body pose; or the camera pose
//! when sensor.yaml says "ground truth is of this camera", as `vobench render` writes).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion};
use vo::CameraIntrinsics;

use super::{Frame, Layout, Sequence};
use crate::traj::Trajectory;

fn root(dir: &Path) -> PathBuf {
    if dir.join("mav0").is_dir() {
        dir.join("mav0")
    } else {
        dir.to_path_buf()
    }
}

/// The numbers of `key: [a, b, …]` (possibly spread over lines, as `T_BS: data:` is).
fn yaml_list(text: &str, key: &str, path: &Path) -> Result<Vec<f64>> {
    let start = text
        .lines()
        .scan(0usize, |off, l| {
            let o = *off;
            *off += l.len() + 1;
            Some((o, l))
        })
        .find(|(_, l)| l.trim_start().starts_with(&format!("{key}:")))
        .map(|(o, _)| o)
        .with_context(|| format!("{}: no `{key}:` key", path.display()))?;
    let rest = &text[start..];
    let open = rest
        .find('[')
        .with_context(|| format!("{}: `{key}` is not a [list]", path.display()))?;
    let close = rest[open..]
        .find(']')
        .with_context(|| format!("{}: `{key}` list is not closed", path.display()))?
        + open;
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .with_context(|| format!("{}: `{key}`: `{s}` is not a number", path.display()))
        })
        .collect()
}

pub fn open(dir: &Path) -> Result<Sequence> {
    let r = root(dir);
    let yaml_path = r.join("cam0/sensor.yaml");
    let yaml = std::fs::read_to_string(&yaml_path)
        .with_context(|| format!("cannot read {}", yaml_path.display()))?;
    let k = yaml_list(&yaml, "intrinsics", &yaml_path)?;
    if k.len() != 4 {
        bail!(
            "{}: intrinsics has {} numbers, expected [fu, fv, cu, cv]",
            yaml_path.display(),
            k.len()
        );
    }
    let res = yaml_list(&yaml, "resolution", &yaml_path)?;
    if res.len() != 2 {
        bail!(
            "{}: resolution must be [width, height]",
            yaml_path.display()
        );
    }
    let mut camera =
        CameraIntrinsics::pinhole(res[0] as usize, res[1] as usize, k[0], k[1], k[2], k[3]);
    if yaml.contains("distortion_coefficients") {
        let d = yaml_list(&yaml, "distortion_coefficients", &yaml_path)?;
        match d.len() {
            0 => {}
            4 | 5 => {
                (camera.k1, camera.k2, camera.p1, camera.p2) = (d[0], d[1], d[2], d[3]);
                camera.k3 = d.get(4).copied().unwrap_or(0.0);
            }
            n => bail!(
                "{}: distortion_coefficients has {n} numbers, expected [k1, k2, p1, p2]",
                yaml_path.display()
            ),
        }
    }
    let body_from_camera = if yaml.contains("T_BS") {
        let tbs = &yaml[yaml.find("T_BS").unwrap_or(0)..];
        let m = yaml_list(tbs, "data", &yaml_path)?;
        if m.len() != 16 {
            bail!(
                "{}: T_BS data has {} numbers, expected 16",
                yaml_path.display(),
                m.len()
            );
        }
        let rot = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        Isometry3::from_parts(
            Translation3::new(m[3], m[7], m[11]),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&rot)),
        )
    } else {
        Isometry3::identity()
    };
    let data = r.join("cam0/data");
    let mut frames: Vec<Frame> = Vec::new();
    for e in std::fs::read_dir(&data).with_context(|| format!("cannot list {}", data.display()))? {
        let p = e?.path();
        if p.extension().is_none_or(|x| x != "png") {
            continue;
        }
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let ns: u64 = stem.parse().with_context(|| {
            format!(
                "{}: EuRoC frame names are nanosecond timestamps",
                p.display()
            )
        })?;
        frames.push(Frame {
            t_us: ns / 1000,
            path: p,
        });
    }
    frames.sort_by_key(|f| f.t_us);
    let gt_path = r.join("state_groundtruth_estimate0/data.csv");
    let mut groundtruth = if gt_path.is_file() {
        Some(read_gt(&gt_path)?)
    } else {
        None
    };
    // EuRoC's ground truth is the body pose. `vobench render` writes the camera's pose instead
    // and says so in sensor.yaml; turn it into the body pose, T_WB = T_WC · T_BS⁻¹.
    if yaml.contains("ground truth is of this camera")
        && let Some(g) = groundtruth.as_mut()
    {
        let t_cb = body_from_camera.inverse();
        for p in &mut g.poses {
            *p *= t_cb;
        }
    }
    let imu_path = r.join("imu0/data.csv");
    let imu = if imu_path.is_file() {
        read_imu(&imu_path)?
    } else {
        Vec::new()
    };
    let range_path = r.join("range0/data.csv");
    let range = if range_path.is_file() {
        read_range(&range_path)?
    } else {
        Vec::new()
    };
    Ok(Sequence {
        imu,
        range,
        layout: Layout::Euroc,
        camera,
        body_from_camera,
        frames,
        groundtruth,
    })
}

/// EuRoC's `imu0/data.csv`: `timestamp [ns], w x y z [rad/s], a x y z [m/s²]`, body frame.
fn read_imu(path: &Path) -> Result<Vec<vo::ImuSample>> {
    let what = "timestamp [ns], gyro x y z, accel x y z";
    sensor_rows(path, 7, what, |t_us, v, _| {
        Ok(vo::ImuSample {
            t_us,
            gyro: [v[1], v[2], v[3]],
            accel: [v[4], v[5], v[6]],
        })
    })
}

/// `range0/data.csv` as `vobench render` writes it: `timestamp [ns], range [m]`, one row
/// per reading the downward rangefinder took (none while it reads nothing).
fn read_range(path: &Path) -> Result<Vec<vo::RangeReading>> {
    sensor_rows(path, 2, "timestamp [ns], range [m]", |t_us, v, at| {
        let metres = v[1];
        if !(metres.is_finite() && metres > 0.0) {
            bail!("{at}: range {metres} m is not a positive distance");
        }
        Ok(vo::RangeReading {
            t_us,
            metres: metres as f32,
        })
    })
}

/// The rows of a sensor's `data.csv` (`#` comments skipped): `cols` numbers each, the first a
/// timestamp in ns that must increase; `row` makes a sample from (µs, the numbers, "file:line").
fn sensor_rows<T>(
    path: &Path,
    cols: usize,
    what: &str,
    mut row: impl FnMut(u64, &[f64], &str) -> Result<T>,
) -> Result<Vec<T>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    let mut last_us = None;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = format!("{}:{}", path.display(), n + 1);
        let v = numbers(line, path, n)?;
        if v.len() != cols {
            bail!("{at}: expected {cols} columns ({what}), got {}", v.len());
        }
        if !(v[0].is_finite() && v[0] >= 0.0) {
            bail!("{at}: timestamp {} ns is not a time (≥ 0)", v[0]);
        }
        let t_us = (v[0] / 1000.0).round() as u64;
        if last_us.is_some_and(|p| p >= t_us) {
            bail!("{at}: timestamps must increase");
        }
        last_us = Some(t_us);
        out.push(row(t_us, &v, &at)?);
    }
    Ok(out)
}

/// The comma-separated numbers of line `n` (0-based) of `path`.
fn numbers(line: &str, path: &Path, n: usize) -> Result<Vec<f64>> {
    line.split(',')
        .map(|s| {
            s.trim().parse::<f64>().with_context(|| {
                format!(
                    "{}:{}: `{}` is not a number",
                    path.display(),
                    n + 1,
                    s.trim()
                )
            })
        })
        .collect()
}

fn read_gt(path: &Path) -> Result<Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut t = Trajectory::default();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v = numbers(line, path, n)?;
        if v.len() < 8 {
            bail!(
                "{}:{}: expected at least 8 columns (t, p xyz, q wxyz)",
                path.display(),
                n + 1
            );
        }
        let q = Quaternion::new(v[4], v[5], v[6], v[7]);
        t.push(
            v[0] * 1e-9,
            Isometry3::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ),
        );
    }
    Ok(t)
}
