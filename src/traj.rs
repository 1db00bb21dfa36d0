//! Trajectories and their errors: TUM files (`t x y z qx qy qz qw`, readable by evo), KITTI pose
//! files, association by timestamp, Umeyama SE(3)/Sim(3) alignment, ATE, RPE and drift.
//! The definitions follow evo (`evo_ape`, `evo_rpe`) so that the numbers agree with it.

use std::path::Path;

use anyhow::{Context, Result, bail};
use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Poses with timestamps in seconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub stamps: Vec<f64>,
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }

    pub fn push(&mut self, t: f64, pose: Isometry3<f64>) {
        self.stamps.push(t);
        self.poses.push(pose);
    }

    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.translation.vector).collect()
    }

    /// Reads a TUM trajectory; `#` lines and blank lines are skipped.
    pub fn read_tum(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut t = Self::default();
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let v = parse_numbers(line, path, n + 1)?;
            if v.len() != 8 {
                bail!(
                    "{}:{}: a TUM line has 8 numbers (t x y z qx qy qz qw), found {}",
                    path.display(),
                    n + 1,
                    v.len()
                );
            }
            let q = Quaternion::new(v[7], v[4], v[5], v[6]);
            if q.norm() < 1e-9 {
                bail!("{}:{}: the quaternion is zero", path.display(), n + 1);
            }
            t.push(
                v[0],
                Isometry3::from_parts(
                    Translation3::new(v[1], v[2], v[3]),
                    UnitQuaternion::from_quaternion(q),
                ),
            );
        }
        Ok(t)
    }

    /// Reads a KITTI odometry pose file (12 numbers of a row-major 3×4 [R|t] per line) with the
    /// given timestamps (one per line of `times`).
    pub fn read_kitti(path: &Path, stamps: &[f64]) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut t = Self::default();
        let lines: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .collect();
        if lines.len() != stamps.len() {
            bail!(
                "{}: {} poses but {} timestamps",
                path.display(),
                lines.len(),
                stamps.len()
            );
        }
        for ((n, line), &s) in lines.into_iter().zip(stamps) {
            let v = parse_numbers(line, path, n + 1)?;
            if v.len() != 12 {
                bail!(
                    "{}:{}: a KITTI pose line has 12 numbers, found {}",
                    path.display(),
                    n + 1,
                    v.len()
                );
            }
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
            t.push(
                s,
                Isometry3::from_parts(Translation3::new(v[3], v[7], v[11]), q),
            );
        }
        Ok(t)
    }

    pub fn write_tum(&self, path: &Path) -> Result<()> {
        let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
        for (t, p) in self.stamps.iter().zip(&self.poses) {
            let (v, q) = (p.translation.vector, p.rotation.coords);
            s.push_str(&format!(
                "{t:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
                v.x, v.y, v.z, q.x, q.y, q.z, q.w
            ));
        }
        std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
    }
}

fn parse_numbers(line: &str, path: &Path, n: usize) -> Result<Vec<f64>> {
    line.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{}:{n}: `{s}` is not a finite number", path.display()))
        })
        .collect()
}

/// Index pairs (into `a`, into `b`) of matching timestamps, as evo's `associate_trajectories`:
/// every stamp of the shorter trajectory takes the nearest stamp of the longer one, if within
/// `max_diff` seconds.
pub fn associate(a: &Trajectory, b: &Trajectory, max_diff: f64) -> Vec<(usize, usize)> {
    let swap = b.len() > a.len();
    let (short, long) = if swap { (a, b) } else { (b, a) };
    let mut out = Vec::new();
    for (i, &t) in short.stamps.iter().enumerate() {
        let k = long.stamps.partition_point(|&s| s < t);
        let mut best: Option<(f64, usize)> = None;
        for j in [k.wrapping_sub(1), k] {
            if let Some(&s) = long.stamps.get(j) {
                let d = (s - t).abs();
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, j));
                }
            }
        }
        if let Some((d, j)) = best
            && d <= max_diff
        {
            out.push(if swap { (i, j) } else { (j, i) });
        }
    }
    out
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alignment {
    None,
    Se3,
    Sim3,
}

/// Absolute trajectory error (translation part) after alignment of `est` onto `gt`.
#[derive(Clone, Debug)]
pub struct Ate {
    pub rmse: f64,
    pub scale: f64,
    pub alignment: vo::align::Similarity,
    /// The estimate positions after alignment.
    pub aligned: Vec<Vector3<f64>>,
}

/// ATE over matched poses (same length, same order), evo's APE with `-a` / `-as`.
pub fn ate(gt: &[Vector3<f64>], est: &[Vector3<f64>], alignment: Alignment) -> Result<Ate> {
    if gt.len() != est.len() || gt.len() < 3 {
        bail!(
            "ATE needs at least 3 matched poses, got {} and {}",
            gt.len(),
            est.len()
        );
    }
    let sim = match alignment {
        Alignment::None => vo::align::Similarity {
            scale: 1.0,
            rotation: Rotation3::identity(),
            translation: Vector3::zeros(),
        },
        Alignment::Se3 | Alignment::Sim3 => {
            vo::align::umeyama(est, gt, alignment == Alignment::Sim3)
                .context("Umeyama alignment failed: the estimate does not move")?
        }
    };
    let aligned: Vec<Vector3<f64>> = est.iter().map(|p| sim.apply(p)).collect();
    let rmse = (aligned
        .iter()
        .zip(gt)
        .map(|(a, g)| (a - g).norm_squared())
        .sum::<f64>()
        / gt.len() as f64)
        .sqrt();
    Ok(Ate {
        rmse,
        scale: sim.scale,
        alignment: sim,
        aligned,
    })
}

/// Consecutive pairs `delta` frames apart (evo's default RPE pairs, delta in frames).
pub fn pairs_by_frames(n: usize, delta: usize) -> Vec<(usize, usize)> {
    (0..n.saturating_sub(delta))
        .map(|i| (i, i + delta))
        .collect()
}

/// Consecutive pairs at least `delta` metres of path apart along `positions`
/// (evo's `filter_pairs_by_path` without `all_pairs`).
pub fn pairs_by_path(positions: &[Vector3<f64>], delta: f64) -> Vec<(usize, usize)> {
    let mut ids = vec![0];
    let mut path = 0.0;
    for i in 1..positions.len() {
        path += (positions[i] - positions[i - 1]).norm();
        if path >= delta {
            ids.push(i);
            path = 0.0;
        }
    }
    ids.windows(2).map(|w| (w[0], w[1])).collect()
}

/// Relative pose error, translation part, RMSE over `pairs` (evo's RPE: E = (Qᵢ⁻¹Qⱼ)⁻¹(Pᵢ⁻¹Pⱼ)).
/// `scale` multiplies the estimate's translations first (1 for metric estimates).
pub fn rpe_rmse(
    gt: &[Isometry3<f64>],
    est: &[Isometry3<f64>],
    pairs: &[(usize, usize)],
    scale: f64,
) -> Result<f64> {
    if gt.len() != est.len() || pairs.is_empty() {
        bail!("RPE needs matched poses and at least one pair");
    }
    let scaled = |p: &Isometry3<f64>| {
        Isometry3::from_parts(Translation3::from(p.translation.vector * scale), p.rotation)
    };
    let mut sum = 0.0;
    for &(i, j) in pairs {
        let q = gt[i].inverse() * gt[j];
        let p = scaled(&est[i]).inverse() * scaled(&est[j]);
        sum += (q.inverse() * p).translation.vector.norm_squared();
    }
    Ok((sum / pairs.len() as f64).sqrt())
}

pub fn path_length(positions: &[Vector3<f64>]) -> f64 {
    positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Drift in % of the distance travelled: the final position error when the estimate (scaled by
/// `scale`) is anchored at the first ground-truth pose, over the ground-truth path length.
pub fn drift_pct(gt: &[Isometry3<f64>], est: &[Isometry3<f64>], scale: f64) -> Result<f64> {
    if gt.len() != est.len() || gt.len() < 2 {
        bail!("drift needs at least 2 matched poses");
    }
    let len = path_length(&gt.iter().map(|p| p.translation.vector).collect::<Vec<_>>());
    if len <= 0.0 {
        bail!("drift is undefined: the ground truth does not move");
    }
    let (g0, e0) = (gt[0], est[0]);
    let last = gt.len() - 1;
    let rel = e0.inverse() * est[last];
    let end = g0 * Translation3::from(rel.translation.vector * scale);
    Ok(100.0 * (end.translation.vector - gt[last].translation.vector).norm() / len)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(n: usize, f: impl Fn(f64) -> Isometry3<f64>) -> Trajectory {
        let mut t = Trajectory::default();
        for i in 0..n {
            t.push(i as f64 * 0.1, f(i as f64));
        }
        t
    }

    #[test]
    fn tum_round_trip_and_association() {
        let a = traj(20, |i| {
            Isometry3::new(
                Vector3::new(i, 0.5 * i, 1.0),
                Vector3::new(0.0, 0.0, 0.05 * i),
            )
        });
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.tum");
        a.write_tum(&p).unwrap();
        let b = Trajectory::read_tum(&p).unwrap();
        assert_eq!(b.len(), 20);
        assert!((b.poses[7].translation.vector - a.poses[7].translation.vector).norm() < 1e-8);
        assert!(b.poses[7].rotation.angle_to(&a.poses[7].rotation) < 1e-7);
        let mut c = Trajectory::default();
        c.push(0.304, a.poses[3]);
        c.push(0.52, a.poses[5]); // 0.02 s off: no match
        assert_eq!(associate(&a, &c, 0.01), vec![(3, 0)]);
        std::fs::write(&p, "0 1 2 3\n").unwrap();
        let e = Trajectory::read_tum(&p).unwrap_err().to_string();
        assert!(e.contains(":1:") && e.contains("8 numbers"), "{e}");
    }

    #[test]
    fn sim3_alignment_removes_scale_and_pose() {
        let gt = traj(30, |i| {
            Isometry3::new(
                Vector3::new(i.sin() * 3.0, i * 0.2, (i * 0.3).cos()),
                Vector3::zeros(),
            )
        });
        let off = Isometry3::new(Vector3::new(5.0, -1.0, 2.0), Vector3::new(0.1, 0.2, -0.3));
        let est: Vec<Vector3<f64>> = gt
            .positions()
            .iter()
            .map(|p| off * nalgebra::Point3::from(*p * 0.25))
            .map(|p| p.coords)
            .collect();
        let a = ate(&gt.positions(), &est, Alignment::Sim3).unwrap();
        assert!(a.rmse < 1e-9 && (a.scale - 4.0).abs() < 1e-9);
        let b = ate(&gt.positions(), &est, Alignment::Se3).unwrap();
        assert!(b.rmse > 0.1);
    }

    #[test]
    fn rpe_and_drift_of_a_known_error() {
        // Estimate runs 10 % long along a straight line: RPE per 1 m step = 0.1 m, drift 10 %.
        let gt = traj(11, |i| Isometry3::translation(i, 0.0, 0.0));
        let est = traj(11, |i| Isometry3::translation(1.1 * i, 0.0, 0.0));
        let pairs = pairs_by_path(&gt.positions(), 1.0);
        assert_eq!(pairs.len(), 10);
        assert!((rpe_rmse(&gt.poses, &est.poses, &pairs, 1.0).unwrap() - 0.1).abs() < 1e-12);
        assert!((drift_pct(&gt.poses, &est.poses, 1.0).unwrap() - 10.0).abs() < 1e-9);
        assert!(drift_pct(&gt.poses, &est.poses, 1.0 / 1.1).unwrap() < 1e-9);
    }
}
