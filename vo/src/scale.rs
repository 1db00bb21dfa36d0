//! Metric scale from a downward rangefinder: the range to the floor is compared with the
//! height, in map units, of the floor made by the triangulated points below the drone. The running estimate is the median of recent samples, so single bad fits
//! (a table under the drone, a wall mistaken for the floor) do not move it.

use nalgebra::Vector3;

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
/// `pts_cam` the map points in the camera frame (map units). The floor is taken as level with
/// respect to the beam (a hovering drone is): each point at least 10° below the plane
/// orthogonal to the beam has a height h = p·ray, and the floor is the densest cluster of
/// heights (ties go to the lower surface, i.e. the larger h). The sample is range / h.
pub fn scale_sample(
    range_m: f64,
    ray: &Vector3<f64>,
    pts_cam: &[Vector3<f64>],
    min_points: usize,
    scratch: &mut Vec<f64>,
) -> Option<f64> {
    scratch.clear();
    let min_cos = (10f64).to_radians().sin();
    let mut dist = 0.0;
    for p in pts_cam {
        let n = p.norm();
        if n > 0.0 && p.dot(ray) / n > min_cos {
            scratch.push(p.dot(ray));
            dist += n;
        }
    }
    if scratch.len() < min_points {
        return None;
    }
    let tol = 0.02 * dist / scratch.len() as f64;
    scratch.sort_by(f64::total_cmp);
    // Densest window of width 2·tol (two pointers over the sorted heights).
    let (mut best, mut best_n, mut j) = ((0usize, 0usize), 0usize, 0usize);
    for i in 0..scratch.len() {
        while scratch[i] - scratch[j] > 2.0 * tol {
            j += 1;
        }
        if i + 1 - j >= best_n {
            best_n = i + 1 - j;
            best = (j, i + 1);
        }
    }
    if best_n < min_points || best_n * 3 < scratch.len() {
        return None;
    }
    let cluster = &scratch[best.0..best.1];
    let h = cluster[cluster.len() / 2];
    (h > 0.0).then(|| range_m / h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_plane_gives_the_scale() {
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
        let s = scale_sample(1.5, &ray, &pts, 20, &mut scratch).unwrap();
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
