//! Metric scale from the accelerometer: over a sliding window of tracked frames, the map's
//! camera positions (units) must follow what the specific force, turned into the world by the
//! gyro-propagated rotation and with gravity added back, integrates to (metres, `P_k`), less
//! the camera mount's lever arm turning with the body (metres, `L_k`). A least-squares fit of
//!
//! `x_k − x_0 = λ · (P_k − (L_k − L_0)) + u · T_k + ½ e · T_k²`
//!
//! gives λ = 1/s (units per metre) with the window's unknown start velocity and a constant
//! world acceleration error (accelerometer bias, a tilted gravity direction). It is the
//! tutorial's `estimate_scale` (accelerometer against the image's motion) made robust: a drone
//! at constant velocity or hovering leaves λ confounded with the velocity, and the fit's
//! covariance then says so; a fit is used only when the fit of half a window earlier agrees.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use crate::pipeline::{ImuSample, for_each_held};

/// Standard gravity, m/s².
pub(crate) const G: f64 = 9.80665;
/// The least position error a map is credited with, as a fraction of the window's extent.
const POS_FLOOR: f64 = 0.002;
/// Frames over which the map's position errors are correlated (see [`ImuScale::estimate`]).
const CORRELATION_FRAMES: usize = 10;
/// Per frame, the integrated rotation is pulled this fraction of the way to the map's: the
/// gyro is smooth over a window, the map's rotation is drift-free.
const ROTATION_BLEND: f64 = 0.02;
/// Least RMS accelerometer displacement beyond a constant acceleration, m, for an answer.
const MIN_EXCITATION_M: f64 = 0.03;
/// Fewest window frames for an answer.
const MIN_FRAMES: usize = 20;

/// One frame interval of the window: its length, the world-frame velocity change and the
/// displacement from rest it integrates to, and at its end the map's camera position (units)
/// and the body's offset from the camera (metres, world).
#[derive(Clone, Copy, Debug)]
struct Step {
    dt: f64,
    dv: Vector3<f64>,
    dp: Vector3<f64>,
    x: Vector3<f64>,
    lever: Vector3<f64>,
}

/// The frame a new step starts from: its time and rotation world ← body.
#[derive(Clone, Copy, Debug)]
struct Anchor {
    t_us: u64,
    r_wb: Rotation3<f64>,
}

/// Sliding-window accelerometer scale estimator.
#[derive(Clone, Debug)]
pub struct ImuScale {
    window_s: f64,
    /// Camera position (units) and lever (metres) of the frame the window starts at.
    start: Option<(Vector3<f64>, Vector3<f64>)>,
    steps: VecDeque<Step>,
    last: Option<Anchor>,
    /// Recent fits of this map: (time, scale, relative 1σ).
    fits: VecDeque<(u64, f64, f64)>,
}

impl ImuScale {
    /// A window of `window_s` seconds of frames.
    pub fn new(window_s: f64) -> Self {
        Self {
            window_s,
            start: None,
            steps: VecDeque::new(),
            last: None,
            fits: VecDeque::new(),
        }
    }

    /// Forget the window (a new map has new units).
    pub fn clear(&mut self) {
        self.start = None;
        self.steps.clear();
        self.last = None;
        self.fits.clear();
    }

    /// This frame's fit, confirmed: it is returned only when the fit of half a window ago, in
    /// the same map, agrees with it within 2σ of both. A young or bending map gives fits that
    /// swing by tens of percent while each looks confident; two that agree over time are
    /// what a scale is.
    pub fn confirmed(&mut self) -> Option<(f64, f64)> {
        let now = self.last?.t_us;
        let (s, rel) = self.estimate()?;
        let half_us = (self.window_s * 0.5e6) as u64;
        while self.fits.len() > 1 && now.saturating_sub(self.fits[1].0) >= half_us {
            self.fits.pop_front();
        }
        let before = self
            .fits
            .front()
            .filter(|f| now.saturating_sub(f.0) >= half_us)
            .copied();
        self.fits.push_back((now, s, rel));
        let (_, s0, rel0) = before?;
        let tol = 2.0 * (rel * rel + rel0 * rel0).sqrt();
        ((s / s0).ln().abs() <= tol).then_some((s, rel.max(rel0)))
    }

    /// One frame: its capture time, the IMU samples since the previous frame and the last
    /// sample before them (`held`, which holds until the batch's first), and — where the map
    /// placed the camera — the body's rotation world ← body, the camera's position (units)
    /// and the body's offset from the camera (metres, world). `up` is the VO world's up
    /// (unit). A frame without a pose breaks the window.
    pub fn observe(
        &mut self,
        t_us: u64,
        imu: &[ImuSample],
        held: Option<ImuSample>,
        pose: Option<(Matrix3<f64>, Vector3<f64>, Vector3<f64>)>,
        up: &Vector3<f64>,
    ) {
        let Some((r_wb, x, lever)) = pose else {
            self.clear();
            return;
        };
        let r_map = Rotation3::from_matrix_unchecked(r_wb);
        let mut r_next = r_map;
        match self.last {
            Some(a) if integrable(imu, held, a.t_us, t_us) => {
                let (dv, dp, r_end) = integrate_step(imu, held, a.r_wb, a.t_us, t_us, &(-G * up));
                let dt = (t_us - a.t_us) as f64 * 1e-6;
                self.steps.push_back(Step {
                    dt,
                    dv,
                    dp,
                    x,
                    lever,
                });
                while self.steps.iter().map(|s| s.dt).sum::<f64>() > self.window_s {
                    let first = self.steps.pop_front().expect("non-empty");
                    self.start = Some((first.x, first.lever));
                }
                // The next step starts from the gyro's rotation, pulled toward the map's.
                r_next = pull_toward(r_end, &r_map, ROTATION_BLEND);
            }
            _ => {
                self.steps.clear();
                self.start = Some((x, lever));
            }
        }
        self.last = Some(Anchor { t_us, r_wb: r_next });
    }

    /// The scale (metres per unit) and its relative 1σ from the window, once it holds enough
    /// frames and the motion in it pins the scale down.
    ///
    /// The map's positions are the noisy side, so they are the regressand:
    /// `x_k − x_0 = λ P_k + u T_k + ½ e T_k²` with λ = 1/s. Fitting the other way round (IMU
    /// on map) puts the map's noise in the regressor and biases `s` toward zero — by half and
    /// more on a level leg, where the vertical carries only noise.
    pub fn estimate(&self) -> Option<(f64, f64)> {
        let (x0, lever0) = self.start?;
        // Only a full window: a map's first second is its worst.
        let span: f64 = self.steps.iter().map(|s| s.dt).sum();
        if self.steps.len() < MIN_FRAMES || span < 0.9 * self.window_s {
            return None;
        }
        let mut n = SMatrix::<f64, 7, 7>::zeros();
        let mut b = SVector::<f64, 7>::zeros();
        let (mut yy, mut extent) = (0.0, 0.0f64);
        let (mut t, mut v, mut p) = (0.0, Vector3::zeros(), Vector3::zeros());
        for s in &self.steps {
            p += v * s.dt + s.dp;
            v += s.dv;
            t += s.dt;
            let dx = s.x - x0;
            let moved = p - (s.lever - lever0);
            extent = extent.max(dx.norm());
            for k in 0..3 {
                let mut a = SVector::<f64, 7>::zeros();
                a[0] = moved[k];
                a[1 + k] = t;
                a[4 + k] = 0.5 * t * t;
                n += a * a.transpose();
                b += a * dx[k];
                yy += dx[k] * dx[k];
            }
        }
        let chol = n.cholesky()?;
        let theta = chol.solve(&b);
        let lambda = theta[0];
        if !(lambda.is_finite() && lambda > 0.0) {
            return None;
        }
        // Residual variance from the fit (Σr² = yᵀy − θᵀb for least squares).
        let rows = 3 * self.steps.len();
        // No map is better than a fraction of a percent of the window's extent, however well
        // the line fits.
        let floor = POS_FLOOR * extent;
        let s2 = ((yy - theta.dot(&b)) / (rows as f64 - 7.0)).max(floor * floor);
        // The map's errors are not white: they come in runs (a keyframe's adjustment moves
        // every later pose). Count one independent sample per CORRELATION_FRAMES frames.
        let inflate = CORRELATION_FRAMES as f64;
        let c00 = chol.inverse()[(0, 0)];
        // The accelerometer's own excitation: the RMS of its displacement that no start
        // velocity and constant acceleration explain (the Schur complement of λ is its sum
        // of squares). Below a few centimetres the map's noise decides the fit, however the
        // residuals look (a drone turning on the spot wobbles by millimetres).
        if (1.0 / (c00 * rows as f64)).sqrt() < MIN_EXCITATION_M {
            return None;
        }
        let var = c00 * s2 * inflate;
        let rel = var.sqrt() / lambda;
        Some((1.0 / lambda, rel))
    }
}

/// Whether a step from `from_us` to `to_us` can be integrated: time moves on, some sample
/// (or the one held from before) covers it, and every reading is a number.
pub(crate) fn integrable(
    imu: &[ImuSample],
    held: Option<ImuSample>,
    from_us: u64,
    to_us: u64,
) -> bool {
    to_us > from_us
        && (held.is_some() || !imu.is_empty())
        && imu
            .iter()
            .all(|s| s.accel.iter().chain(&s.gyro).all(|v| v.is_finite()))
}

/// The gyro's rotation `r_end` pulled the fraction `blend` of the way toward the map's
/// `r_map`: the gyro is smooth from frame to frame, the map's rotation does not drift.
pub(crate) fn pull_toward(
    r_end: Rotation3<f64>,
    r_map: &Rotation3<f64>,
    blend: f64,
) -> Rotation3<f64> {
    let pull = (r_end.inverse() * r_map).scaled_axis();
    r_end * Rotation3::new(pull * blend)
}

/// World-frame velocity change and displacement from rest over (`from_us`, `to_us`]: each
/// sample's rates hold until the next, `held` covers the start ([`for_each_held`]); the
/// rotation starts at `r_wb` (the map's) and follows the gyro.
pub(crate) fn integrate_step(
    imu: &[ImuSample],
    held: Option<ImuSample>,
    r_wb: Rotation3<f64>,
    from_us: u64,
    to_us: u64,
    gravity: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>, Rotation3<f64>) {
    let mut r = r_wb;
    let (mut v, mut p) = (Vector3::zeros(), Vector3::zeros());
    for_each_held(imu, held, (from_us, to_us), |cur, h| {
        if h <= 0.0 {
            return;
        }
        let half = Rotation3::new(Vector3::from(cur.gyro) * (0.5 * h));
        let acc = (r * half) * Vector3::from(cur.accel) + gravity;
        p += v * h + 0.5 * acc * h * h;
        v += acc * h;
        r = r * half * half;
    });
    (v, p, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A level body (world = body) moving along x with position `pos(t)` metres; map units of
    /// `unit` metres; 400 Hz IMU, 30 fps frames.
    fn fly(pos: impl Fn(f64) -> f64, acc: impl Fn(f64) -> f64, unit: f64, secs: f64) -> ImuScale {
        let mut est = ImuScale::new(2.0);
        let up = Vector3::z();
        let mut imu_t = 0u64;
        let frame_us = 33_333u64;
        let mut t_us = 0u64;
        let mut held = None;
        while (t_us as f64) * 1e-6 < secs {
            let mut batch = Vec::new();
            while imu_t <= t_us {
                let tt = imu_t as f64 * 1e-6;
                batch.push(ImuSample {
                    t_us: imu_t,
                    gyro: [0.0; 3],
                    accel: [acc(tt), 0.0, G],
                });
                imu_t += 2_500;
            }
            let x = Vector3::new(pos(t_us as f64 * 1e-6) / unit, 0.0, 0.0);
            est.observe(
                t_us,
                &batch,
                held,
                Some((Matrix3::identity(), x, Vector3::zeros())),
                &up,
            );
            held = batch.last().copied().or(held);
            t_us += frame_us;
        }
        est
    }

    #[test]
    fn accelerating_body_gives_its_scale() {
        // x = 0.4 sin(2t): accelerations of up to 1.6 m/s², a brisk drone starting and stopping.
        let est = fly(
            |t| 0.4 * (2.0 * t).sin(),
            |t| -1.6 * (2.0 * t).sin(),
            0.3,
            3.0,
        );
        let (s, rel) = est.estimate().unwrap();
        assert!((s - 0.3).abs() < 3.0 * rel * s, "{s} ± {rel}");
        assert!(rel < 0.05, "{rel}");
    }

    #[test]
    fn constant_velocity_gives_no_confident_scale() {
        // 1 m/s, no acceleration: s trades against the start velocity.
        let est = fly(|t| t, |_| 0.0, 0.3, 3.0);
        if let Some((s, rel)) = est.estimate() {
            assert!(rel > 0.25 || (s - 0.3).abs() < 3.0 * rel * s, "{s} ± {rel}");
        }
    }

    #[test]
    fn a_map_that_lies_about_the_motion_is_not_confident() {
        // The map says the body accelerates while the accelerometer reads nothing.
        let est = fly(|t| 0.5 * t.sin(), |_| 0.0, 0.3, 3.0);
        if let Some((s, rel)) = est.estimate() {
            assert!(rel > 0.25, "{s} ± {rel}");
        }
    }
}
