//! Metric scale from a downward rangefinder: the range to the floor is compared with the
//! distance, in map units, from the camera to a floor plane fitted to the triangulated points
//! below the drone. The running estimate is the median of recent samples, so single bad fits
//! (a table under the drone, a wall mistaken for the floor) do not move it.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A plane n·x = d with |n| = 1.
#[derive(Clone, Copy, Debug)]
pub struct Plane {
    pub normal: Vector3<f64>,
    pub d: f64,
}

/// RANSAC plane through `pts`; inlier distance `tol`. Returns the plane refitted on the inliers
/// (least squares through the centroid) and the inlier count.
pub fn fit_plane(
    pts: &[Vector3<f64>],
    tol: f64,
    iters: usize,
    rng: &mut ChaCha8Rng,
) -> Option<(Plane, usize)> {
    if pts.len() < 3 {
        return None;
    }
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..iters {
        let (i, j, k) = (
            rng.random_range(0..pts.len()),
            rng.random_range(0..pts.len()),
            rng.random_range(0..pts.len()),
        );
        let n = (pts[j] - pts[i]).cross(&(pts[k] - pts[i]));
        let nn = n.norm();
        if nn < 1e-12 {
            continue;
        }
        let n = n / nn;
        let d = n.dot(&pts[i]);
        let c = pts.iter().filter(|p| (n.dot(p) - d).abs() < tol).count();
        if best.as_ref().is_none_or(|b| c > b.0) {
            best = Some((c, Plane { normal: n, d }));
        }
    }
    let (_, pl) = best?;
    let inl: Vec<&Vector3<f64>> = pts
        .iter()
        .filter(|p| (pl.normal.dot(p) - pl.d).abs() < tol)
        .collect();
    if inl.len() < 3 {
        return None;
    }
    let c = inl.iter().copied().sum::<Vector3<f64>>() / inl.len() as f64;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &inl {
        let q = *p - c;
        cov += q * q.transpose();
    }
    let eig = cov.symmetric_eigen();
    let imin = eig.eigenvalues.imin();
    let mut n: Vector3<f64> = eig.eigenvectors.column(imin).into();
    if n.dot(&pl.normal) < 0.0 {
        n = -n;
    }
    Some((
        Plane {
            normal: n,
            d: n.dot(&c),
        },
        inl.len(),
    ))
}

/// Median-of-recent-samples scale estimator (metres per map unit).
#[derive(Clone, Debug, Default)]
pub struct ScaleEstimator {
    samples: Vec<f64>,
    sorted: Vec<f64>,
    capacity: usize,
    next: usize,
}

impl ScaleEstimator {
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: Vec::with_capacity(capacity),
            sorted: Vec::with_capacity(capacity),
            capacity: capacity.max(1),
            next: 0,
        }
    }

    pub fn clear(&mut self) {
        self.samples.clear();
        self.next = 0;
    }

    pub fn push(&mut self, s: f64) {
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        if self.samples.len() < self.capacity {
            self.samples.push(s);
        } else {
            self.samples[self.next] = s;
            self.next = (self.next + 1) % self.capacity;
        }
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Median and the relative spread (median absolute deviation / median), once at least
    /// `min` samples are in.
    pub fn estimate(&mut self, min: usize) -> Option<(f64, f64)> {
        if self.samples.len() < min.max(1) {
            return None;
        }
        self.sorted.clear();
        self.sorted.extend_from_slice(&self.samples);
        self.sorted.sort_by(f64::total_cmp);
        let m = self.sorted[self.sorted.len() / 2];
        for v in self.sorted.iter_mut() {
            *v = (*v - m).abs();
        }
        self.sorted.sort_by(f64::total_cmp);
        let mad = self.sorted[self.sorted.len() / 2];
        Some((m, mad / m))
    }
}

/// One scale sample: `range_m` is the rangefinder reading along `ray` (unit, camera frame),
/// `pts_cam` the map points in the camera frame (map units). Points within `cone` radians of
/// below-the-horizon directions are fitted with a plane whose normal must be within
/// `max_tilt` of the ray; the sample is range / (distance along the ray to that plane).
pub fn scale_sample(
    range_m: f64,
    ray: &Vector3<f64>,
    pts_cam: &[Vector3<f64>],
    min_points: usize,
    rng: &mut ChaCha8Rng,
    scratch: &mut Vec<Vector3<f64>>,
) -> Option<f64> {
    scratch.clear();
    // Candidate floor points: at least 10° below the plane orthogonal to the ray.
    let min_cos = (10f64).to_radians().sin();
    scratch.extend(
        pts_cam
            .iter()
            .filter(|p| p.normalize().dot(ray) > min_cos)
            .copied(),
    );
    if scratch.len() < min_points {
        return None;
    }
    let med_dist = {
        let mut d: Vec<f64> = scratch.iter().map(|p| p.norm()).collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    };
    let (pl, n_in) = fit_plane(scratch, 0.02 * med_dist, 100, rng)?;
    if n_in < min_points || n_in * 2 < scratch.len() {
        return None;
    }
    let cos_tilt = pl.normal.dot(ray).abs();
    if cos_tilt < (25f64).to_radians().cos() {
        return None;
    }
    // The camera is the origin: distance along the ray to the plane n·x = d.
    let along = pl.d / pl.normal.dot(ray);
    (along > 0.0).then(|| range_m / along)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn floor_plane_gives_the_scale() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // Camera looking forward 1.5 m (true) above a floor; the map is in units of 0.5 m.
        let unit = 0.5;
        let ray = Vector3::new(0.0, 1.0, 0.0); // camera y points down
        let mut pts = Vec::new();
        for i in 0..60 {
            let x = (i % 10) as f64 * 0.4 - 2.0;
            let z = 2.0 + (i / 10) as f64 * 0.8;
            pts.push(Vector3::new(x, 1.5, z) / unit);
        }
        // A few wall points in front, not on the floor.
        for i in 0..10 {
            pts.push(Vector3::new(i as f64 * 0.2, -0.5, 6.0) / unit);
        }
        let mut scratch = Vec::new();
        let s = scale_sample(1.5, &ray, &pts, 20, &mut rng, &mut scratch).unwrap();
        assert!((s - unit).abs() < 1e-6, "{s}");
        let mut est = ScaleEstimator::new(5);
        for v in [0.5, 0.52, 0.49, 3.0, 0.5] {
            est.push(v);
        }
        let (m, spread) = est.estimate(3).unwrap();
        assert_eq!(m, 0.5);
        assert!(spread < 0.05);
    }
}
