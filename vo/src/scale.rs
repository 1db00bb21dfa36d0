//! Metric scale from a downward rangefinder: the range to the floor is compared with the
//! height, in map units, of the floor made by the triangulated points below the drone. The running estimate is the median of recent samples, so single bad fits
//! (a table under the drone, a wall mistaken for the floor) do not move it.

use nalgebra::Vector3;

/// Median-of-recent-samples scale estimator (metres per map unit).
#[derive(Clone, Debug)]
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

/// Relative scale doubt per √keyframe since the scale was last fitted: new points are
/// triangulated from the current, slightly off, map, so its scale wanders as a random walk.
/// office_tour's map moved 8.7 % in 58 keyframes between two rangefinder fits (1.1 % per
/// √keyframe). Grown linearly (0.5 % a keyframe) the doubt claimed 25 % after 50 keyframes —
/// 3σ of 3 m against a true error of 0.3 m — and the scale was then dropped as unknown, which
/// failed every tour's navigation 15 s in.
const SCALE_DRIFT_PER_KEYFRAME: f64 = 0.015;

/// The relative 1σ of a scale fitted to `rel`, `keyframes` (parallax-weighted) later.
pub(crate) fn scale_doubt_after(rel: f64, keyframes: f64) -> f64 {
    (rel * rel + SCALE_DRIFT_PER_KEYFRAME.powi(2) * keyframes).sqrt()
}

/// Least relative doubt of a scale from the floor points under the camera.
const FLOOR_SCALE_MIN_REL: f64 = 0.1;
/// Fewest floor samples that make a fit.
const FLOOR_MIN_SAMPLES: usize = 3;

/// The scale from the floor points ([`scale_sample`]) as a fit that ages like any other: its
/// doubt grows with the keyframes made since its newest sample, and samples from before a gap
/// of a keyframe or more are dropped when a new one comes (they describe the map as it was).
/// A forward camera's map rarely holds the floor: on office_tour seven samples of 12–13 s,
/// kept at their σ of then, were adopted at 25.6 s, two corners later, and pulled the scale
/// filter from 4.21 to 4.94 m per unit against a true 3.9.
#[derive(Clone, Debug)]
pub struct FloorFit {
    samples: ScaleEstimator,
    keyframes_since: f64,
}

impl FloorFit {
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: ScaleEstimator::new(capacity),
            keyframes_since: 0.0,
        }
    }

    pub fn clear(&mut self) {
        self.samples.clear();
        self.keyframes_since = 0.0;
    }

    /// A sample (metres per unit).
    pub fn push(&mut self, s: f64) {
        if self.keyframes_since > 1.0 {
            self.samples.clear();
        }
        self.keyframes_since = 0.0;
        self.samples.push(s);
    }

    /// A keyframe was made, counted by its share of a full one.
    pub fn keyframe(&mut self, share: f64) {
        self.keyframes_since += share;
    }

    /// Metres per unit and relative 1σ now.
    pub fn fit(&mut self) -> Option<(f64, f64)> {
        let (m, spread) = self.samples.estimate(FLOOR_MIN_SAMPLES)?;
        let rel = (2.0 * spread).max(FLOOR_SCALE_MIN_REL);
        Some((m, scale_doubt_after(rel, self.keyframes_since)))
    }
}

/// One scale sample: `range_m` is the rangefinder reading along `ray` (unit, camera frame),
/// `pts_cam` the map points in the camera frame (map units). The floor is taken as level with
/// respect to the beam (a hovering drone is): each point at least 10° below the plane
/// orthogonal to the beam has a height h = p·ray, and the floor is the densest cluster of
/// heights (ties go to the lower surface, i.e. the larger h). The sample is range / h.
///
/// A floor spreads both ways across the beam; a horizontal band of a wall in front (a drone
/// close to a wall sees more wall below its horizon than floor) is a line. A cluster whose
/// spread across the beam is that of a line is not taken for the floor.
pub fn scale_sample(
    range_m: f64,
    ray: &Vector3<f64>,
    pts_cam: &[Vector3<f64>],
    min_points: usize,
    scratch: &mut Vec<[f64; 3]>,
) -> Option<f64> {
    scratch.clear();
    let min_cos = (10f64).to_radians().sin();
    // Two directions across the beam.
    let e1 = ray
        .cross(&Vector3::x())
        .try_normalize(1e-6)
        .unwrap_or_else(|| ray.cross(&Vector3::y()).normalize());
    let e2 = ray.cross(&e1);
    let mut dist = 0.0;
    for p in pts_cam {
        let n = p.norm();
        if n > 0.0 && p.dot(ray) / n > min_cos {
            scratch.push([p.dot(ray), p.dot(&e1), p.dot(&e2)]);
            dist += n;
        }
    }
    if scratch.len() < min_points {
        return None;
    }
    let mean_dist = dist / scratch.len() as f64;
    let tol = 0.02 * mean_dist;
    scratch.sort_by(|a, b| a[0].total_cmp(&b[0]));
    // Densest window of width 2·tol (two pointers over the sorted heights).
    let (mut best, mut best_n, mut j) = ((0usize, 0usize), 0usize, 0usize);
    for i in 0..scratch.len() {
        while scratch[i][0] - scratch[j][0] > 2.0 * tol {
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
    // The narrower spread across the beam (smaller eigenvalue of the 2×2 covariance).
    let nf = cluster.len() as f64;
    let (mu, mv) = cluster
        .iter()
        .fold((0.0, 0.0), |(a, b), c| (a + c[1] / nf, b + c[2] / nf));
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for c in cluster {
        let (u, v) = (c[1] - mu, c[2] - mv);
        suu += u * u / nf;
        svv += v * v / nf;
        suv += u * v / nf;
    }
    let half_tr = 0.5 * (suu + svv);
    let narrow = half_tr - (0.25 * (suu - svv).powi(2) + suv * suv).sqrt();
    if narrow.max(0.0).sqrt() < MIN_FLOOR_WIDTH * mean_dist {
        return None;
    }
    let h = cluster[cluster.len() / 2][0];
    (h > 0.0).then(|| range_m / h)
}

/// Least spread (1σ) of a floor cluster across the beam in its narrower direction, as a
/// fraction of the points' mean distance.
const MIN_FLOOR_WIDTH: f64 = 0.1;

/// A new scale fit further from the one in use than this many of their combined σ (in log
/// scale) is a broken fit, not a correction.
pub const SCALE_JUMP_SIGMAS: f64 = 4.0;

/// Whether a new fit (metres per unit, relative 1σ) may replace the one in use (the same, its
/// σ grown since it was fitted). A map's scale wanders by per cent per keyframe; a fit
/// that says it moved by 30× is a bad fit (a floor step read as a climb, a bending map),
/// and adopting it would hand the flight controller poses metres off.
pub fn agrees(fit: (f64, f64), in_use: (f64, f64)) -> bool {
    let sigma = (fit.1 * fit.1 + in_use.1 * in_use.1).sqrt();
    (fit.0 / in_use.0).ln().abs() <= SCALE_JUMP_SIGMAS * sigma
}

/// Where a scale fit comes from, which decides whether it must [`agree`](agrees) with the
/// scale in use before it may replace it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitSource {
    /// The rangefinder's height against the map's vertical ([`HeightScale`]). Exempt: it is
    /// metres against the map's own units now, its σ grows with the line's residuals, and a
    /// step in the floor clears its window. When it disagrees with a more confident filter,
    /// the filter is the wrong one: on office_tour's landing the filter jumped +20 % as the
    /// descent began (the map read the first 0.2 m of it at 16 m per unit against the 11.7 it
    /// had along the leg) and, claiming 2.6–5 %, refused the height fits of 11–12 m per unit
    /// (±2 %) through the whole descent: the drone was placed 0.15–0.19 m below the floor.
    Height,
    /// Floor points under the camera against the range ([`scale_sample`]).
    Floor,
    /// The accelerometer window fit ([`crate::imu_scale`]).
    Window,
    /// The scale filter, which follows the map through its changes and gates each frame
    /// itself ([`crate::scale_filter`]). Exempt.
    Filter,
}

/// The most certain usable fit (metres per unit, relative 1σ) and where it came from: finite
/// and positive, and, unless its source is exempt, [`agrees`] with the scale `in_use`.
pub fn most_certain_fit(
    fits: &[(Option<(f64, f64)>, FitSource)],
    in_use: Option<(f64, f64)>,
) -> Option<((f64, f64), FitSource)> {
    fits.iter()
        .filter_map(|&(fit, source)| fit.map(|f| (f, source)))
        .filter(|((m, rel), _)| m.is_finite() && *m > 0.0 && rel.is_finite())
        .filter(|(fit, source)| {
            matches!(source, FitSource::Height | FitSource::Filter)
                || in_use.is_none_or(|cur| agrees(*fit, cur))
        })
        .min_by(|a, b| a.0.1.total_cmp(&b.0.1))
}

/// A change of height between two consecutive pairs beyond this is a step in the floor, m
/// (a drone climbing at 2 m/s moves 7 cm between two frames at 30 per second).
pub const FLOOR_STEP_M: f64 = 0.15;

/// Metric scale from the rangefinder's height above the floor against the map's vertical
/// coordinate: a drone that climbs (or descends) by Δh metres while its map position moves by
/// Δz units along the vertical has Δh / Δz metres per unit, whatever the floor looks like in
/// the image. A least-squares line h = c + s·z over a window of recent (z, h) pairs gives `s`
/// and its standard deviation from the rangefinder's noise; a drone that does not move
/// vertically gives no (or a very uncertain) answer, never a wrong confident one.
#[derive(Clone, Debug, Default)]
pub struct HeightScale {
    samples: std::collections::VecDeque<(f64, f64)>,
    capacity: usize,
}

impl HeightScale {
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: std::collections::VecDeque::with_capacity(capacity),
            capacity: capacity.max(2),
        }
    }

    pub fn clear(&mut self) {
        self.samples.clear();
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// One pair: the map's vertical coordinate of the body (units) and the height (metres).
    /// A height that jumps by more than [`FLOOR_STEP_M`] from the previous one is a new floor
    /// under the beam (a desk, a box), not a climb: the pairs over the old floor are dropped,
    /// or the fit would read the step against the map's millimetres of vertical noise as a
    /// scale tens of times too large (office_tour seed 3 adopted 135 m per unit, against 3.9,
    /// flying over the desk).
    pub fn push(&mut self, z_units: f64, height_m: f64) {
        if !(z_units.is_finite() && height_m.is_finite()) {
            return;
        }
        if self
            .samples
            .back()
            .is_some_and(|(_, h)| (height_m - h).abs() > FLOOR_STEP_M)
        {
            self.samples.clear();
        }
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back((z_units, height_m));
    }

    /// The slope `s` (metres per unit) and its relative standard deviation, given the 1σ
    /// height noise. The residuals inflate the deviation when the line does not fit (a step
    /// in the floor, a wrong map). `None` with fewer than two samples or no vertical spread.
    pub fn estimate(&self, height_sigma_m: f64) -> Option<(f64, f64)> {
        let n = self.samples.len();
        if n < 2 {
            return None;
        }
        let nf = n as f64;
        let (zm, hm) = self
            .samples
            .iter()
            .fold((0.0, 0.0), |(a, b), (z, h)| (a + z / nf, b + h / nf));
        let (mut szz, mut szh) = (0.0, 0.0);
        for (z, h) in &self.samples {
            szz += (z - zm) * (z - zm);
            szh += (z - zm) * (h - hm);
        }
        // No vertical spread beyond rounding: no fit (a slope through rounding noise could
        // look confident).
        let floor = 1e-6 * (1.0 + zm.abs());
        if szz.is_nan() || szz / nf <= floor * floor {
            return None;
        }
        let s = szh / szz;
        if !(s > 0.0 && s.is_finite()) {
            return None;
        }
        let mut var_h = height_sigma_m * height_sigma_m;
        if n > 2 {
            let res2: f64 = self
                .samples
                .iter()
                .map(|(z, h)| (h - hm - s * (z - zm)).powi(2))
                .sum();
            var_h = var_h.max(res2 / (nf - 2.0));
        }
        let sigma = (var_h / szz).sqrt();
        Some((s, sigma / s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_floor_fit_ages_with_keyframes_and_a_sample_after_a_gap_starts_it_afresh() {
        let mut f = FloorFit::new(31);
        assert_eq!(f.fit(), None);
        for s in [4.0, 4.0, 4.0] {
            f.push(s);
        }
        assert_eq!(f.fit(), Some((4.0, FLOOR_SCALE_MIN_REL)));
        // Half a keyframe later: still the same samples, a little more doubt.
        f.keyframe(0.5);
        let (m, rel) = f.fit().unwrap();
        assert_eq!(m, 4.0);
        assert!(rel > FLOOR_SCALE_MIN_REL);
        // Many keyframes later the old fit is far less certain than a fresh one would be.
        for _ in 0..40 {
            f.keyframe(1.0);
        }
        let (_, rel) = f.fit().unwrap();
        assert_eq!(rel, scale_doubt_after(FLOOR_SCALE_MIN_REL, 40.5));
        assert!(rel > 1.3 * FLOOR_SCALE_MIN_REL, "{rel}");
        // A new sample after the gap replaces the old ones: one is too few to fit.
        f.push(6.0);
        assert_eq!(f.fit(), None);
        f.push(6.0);
        f.push(6.0);
        assert_eq!(f.fit(), Some((6.0, FLOOR_SCALE_MIN_REL)));
    }

    #[test]
    fn a_confident_height_fit_overrules_the_scale_in_use_and_a_floor_fit_does_not() {
        // The scale in use says 13.9 m per unit (±2.6 %); the rangefinder's climb says 11.0
        // (±2 %), 7 σ away, as on office_tour's landing. The height fit wins.
        let in_use = Some((13.9, 0.026));
        let fits = [
            (Some((11.0, 0.02)), FitSource::Height),
            (Some((13.9, 0.026)), FitSource::Filter),
        ];
        let (fit, source) = most_certain_fit(&fits, in_use).unwrap();
        assert_eq!((fit, source), ((11.0, 0.02), FitSource::Height));
        // The same disagreement from floor points or the accelerometer window is a broken
        // fit: the filter stays.
        for source in [FitSource::Floor, FitSource::Window] {
            let fits = [
                (Some((11.0, 0.02)), source),
                (Some((13.9, 0.026)), FitSource::Filter),
            ];
            assert_eq!(
                most_certain_fit(&fits, in_use).unwrap().1,
                FitSource::Filter
            );
        }
        // Agreeing within 4 σ, the more certain one wins whatever its source.
        let fits = [
            (Some((13.5, 0.02)), FitSource::Floor),
            (Some((13.9, 0.026)), FitSource::Filter),
        ];
        assert_eq!(most_certain_fit(&fits, in_use).unwrap().1, FitSource::Floor);
        // Unusable fits are skipped; nothing usable gives nothing.
        let fits = [
            (Some((f64::NAN, 0.01)), FitSource::Height),
            (None, FitSource::Filter),
        ];
        assert_eq!(most_certain_fit(&fits, in_use), None);
    }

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
        // Close to a brick wall, the corners below the horizon sit on its mortar lines: a
        // band of points 0.6 m ahead, 0.9 m below the camera, along the wall. It is level,
        // dense and below the drone, but a line, not a floor.
        let wall: Vec<_> = (0..40)
            .map(|i| Vector3::new(i as f64 * 0.05 - 1.0, 0.9 + 0.002 * (i % 3) as f64, 0.6))
            .map(|p| p / unit)
            .collect();
        assert_eq!(scale_sample(1.5, &ray, &wall, 20, &mut scratch), None);
        let mut est = ScaleEstimator::new(5);
        for v in [0.5, 0.52, 0.49, 3.0, 0.5] {
            est.push(v);
        }
        let (m, spread) = est.estimate(3).unwrap();
        assert_eq!(m, 0.5);
        assert!(spread < 0.05);
    }

    #[test]
    fn height_against_map_vertical_gives_the_scale_and_its_doubt() {
        // 0.25 m per unit; a 0.5 m climb sampled with ±1 cm of alternating noise.
        let mut hs = HeightScale::new(50);
        assert!(hs.estimate(0.01).is_none());
        for k in 0..21 {
            let h = 0.1 + 0.025 * k as f64;
            let noise = if k % 2 == 0 { 0.01 } else { -0.01 };
            hs.push(h / 0.25 + 3.0, h + noise);
        }
        let (s, rel) = hs.estimate(0.01).unwrap();
        assert!((s - 0.25).abs() < 3.0 * rel * s, "{s} ± {rel}");
        assert!(rel < 0.05, "{rel}");
        // No vertical motion: no answer, not a confident wrong one.
        let mut flat = HeightScale::new(50);
        for k in 0..20 {
            flat.push(1.0, 1.2 + 0.001 * k as f64);
        }
        assert!(flat.estimate(0.01).is_none());
    }

    #[test]
    fn a_desk_under_the_beam_is_a_new_floor_not_a_steep_scale() {
        // 3.9 m per unit, level flight: the map's height wobbles by a millimetre in step with
        // nothing, and the beam drops from the floor (1.2 m) onto a desk (0.45 m).
        let mut hs = HeightScale::new(50);
        for k in 0..40 {
            let z = 1.2 / 3.9 + 0.0003 * ((k as f64) * 0.9).sin() - 0.0002 * (k >= 20) as u8 as f64;
            let h = if k < 20 { 1.2 } else { 0.45 };
            hs.push(z, h + 0.002 * ((k as f64) * 1.3).cos());
        }
        // Only the pairs over the desk are left: no vertical motion, so no (confident) answer.
        assert_eq!(hs.len(), 20);
        if let Some((s, rel)) = hs.estimate(0.01) {
            assert!(rel > 0.5, "a confident scale from no climb: {s} ± {rel}");
        }
    }

    #[test]
    fn a_fit_thirty_times_the_scale_in_use_does_not_agree_a_correction_does() {
        // office_tour seed 3: 3.93 m per unit with 15 % doubt, a fit of 135 ± 15 %.
        assert!(!agrees((135.0, 0.15), (3.93, 0.15)));
        // The same map 30 % off, fitted to 5 %: a correction.
        assert!(agrees((5.1, 0.05), (3.93, 0.15)));
        // A confident map and a confident fit 30 % apart: one of them is wrong.
        assert!(!agrees((5.1, 0.02), (3.93, 0.02)));
    }
}
