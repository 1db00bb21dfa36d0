//! The stand-in's navigation filter. Not EKF3, but built the way it is where the bench can
//! tell: IMU prediction at the loop rate, external-nav position/velocity fused at the time
//! they were measured through a delay buffer (state history is rewound to the measurement and
//! replayed), measurement noise from the message covariance as ArduPilot computes it, and a
//! `reset_counter` change resetting position to the external nav.
//!
//! Position/velocity/accel-bias: three independent 3-state Kalman filters (N, E, D) driven by
//! the IMU's specific force rotated to NED. Attitude: a complementary (Mahony) filter on the
//! gyro and accelerometer, with yaw corrected from the external nav or compass at the time of
//! the measurement. While external nav steers the velocity, the accelerometer's tilt
//! correction first removes the vehicle's own acceleration (as ArduPilot's DCM does with GPS
//! velocity): a multirotor's accelerometer reads its thrust axis, not gravity, and taking it
//! for gravity levelled the estimate in every sustained manoeuvre, so the filter's velocity
//! read 10 % slow and the position loop overshot a 0.5 m move by a third, then swung back as
//! far, with perfect navigation.

use std::collections::VecDeque;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

pub const GRAVITY: f64 = 9.80665;
/// How far back a measurement may reach (ArduPilot: up to 500 ms of lag).
const HISTORY_US: u64 = 500_000;
const ACCEL_NOISE: f64 = 0.35; // m/s², per √Hz-ish process noise on velocity
const ACCEL_BIAS_WALK: f64 = 0.002;
/// Low-pass corner of the kinematic acceleration taken from the filter's velocity, Hz.
const KIN_ACCEL_HZ: f64 = 5.0;
/// External nav older than this no longer steers the velocity: the tilt correction then takes
/// the accelerometer for gravity again (the vehicle flies level, or lands).
const KIN_ACCEL_NAV_US: u64 = 500_000;

#[derive(Debug, Clone, Copy)]
struct Axis {
    x: Vector3<f64>, // p, v, accel bias
    p: Matrix3<f64>,
}

impl Axis {
    fn new() -> Axis {
        Axis {
            x: Vector3::zeros(),
            p: Matrix3::from_diagonal(&Vector3::new(100.0, 4.0, 0.04)),
        }
    }

    fn predict(&mut self, a: f64, dt: f64) {
        let f = Matrix3::new(1.0, dt, -0.5 * dt * dt, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
        let b = self.x[2];
        self.x = Vector3::new(
            self.x[0] + self.x[1] * dt + 0.5 * (a - b) * dt * dt,
            self.x[1] + (a - b) * dt,
            b,
        );
        let qv = (ACCEL_NOISE * dt).powi(2);
        let qb = (ACCEL_BIAS_WALK * dt).powi(2);
        self.p = f * self.p * f.transpose()
            + Matrix3::from_diagonal(&Vector3::new(0.25 * qv * dt * dt, qv, qb));
    }

    /// Scalar measurement of state `i` with variance `r`.
    fn fuse(&mut self, i: usize, z: f64, r: f64) -> f64 {
        let innov = z - self.x[i];
        let s = self.p[(i, i)] + r;
        let k = self.p.column(i) / s;
        self.x += k * innov;
        let row = self.p.row(i).into_owned();
        self.p -= k * row;
        self.p = 0.5 * (self.p + self.p.transpose());
        innov
    }

    fn reset_pos(&mut self, z: f64, r: f64) {
        self.x[0] = z;
        for j in 0..3 {
            self.p[(0, j)] = 0.0;
            self.p[(j, 0)] = 0.0;
        }
        self.p[(0, 0)] = r;
    }
}

#[derive(Debug, Clone, Copy)]
struct Hist {
    t_us: u64,
    dt: f64,
    a_ned: Vector3<f64>,
    yaw: f64,
    axes: [Axis; 3],
    /// A height measurement (baro) applied right after this step's prediction.
    height: Option<(f64, f64)>,
}

/// Which axes an external-nav position feeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosFusion {
    pub horizontal: bool,
    pub vertical: bool,
}

pub struct Ekf {
    q: UnitQuaternion<f64>,
    gyro_bias: Vector3<f64>,
    axes: [Axis; 3],
    hist: VecDeque<Hist>,
    attitude_init: bool,
    yaw_aligned: bool,
    pos_init_h: bool,
    pos_init_v: bool,
    last_nav_meas_us: Option<u64>,
    /// When external nav was last fused (our clock), and the velocity and low-passed
    /// acceleration (NED) it steers, for the tilt correction.
    last_nav_fused_us: Option<u64>,
    kin_vel: Option<Vector3<f64>>,
    kin_accel: Vector3<f64>,
    now_us: u64,
}

impl Default for Ekf {
    fn default() -> Self {
        Ekf::new()
    }
}

impl Ekf {
    pub fn new() -> Ekf {
        Ekf {
            q: UnitQuaternion::identity(),
            gyro_bias: Vector3::zeros(),
            axes: [Axis::new(); 3],
            hist: VecDeque::new(),
            attitude_init: false,
            yaw_aligned: false,
            pos_init_h: false,
            pos_init_v: false,
            last_nav_meas_us: None,
            last_nav_fused_us: None,
            kin_vel: None,
            kin_accel: Vector3::zeros(),
            now_us: 0,
        }
    }

    /// One IMU step: gyro (rad/s) and specific force (m/s²), body FRD.
    pub fn predict(&mut self, t_us: u64, dt: f64, gyro: Vector3<f64>, accel: Vector3<f64>) {
        self.now_us = t_us;
        if !self.attitude_init {
            // Level from gravity when the accelerometer reads about 1 g (at rest on the skids).
            // A first sample in free fall, or one a breeze pushes sideways, says nothing about
            // which way is down: start level then, and let the tilt correction below take over.
            // Yaw waits for its source.
            if ((accel.norm() - GRAVITY) / GRAVITY).abs() < 0.2 {
                let roll = (-accel.y).atan2(-accel.z);
                let pitch = (accel.x).atan2((accel.y * accel.y + accel.z * accel.z).sqrt());
                self.q = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
            }
            self.attitude_init = true;
        }
        if dt > 0.0 {
            // Mahony tilt correction: the accelerometer's gravity direction vs ours. Weighted
            // down when the specific force is far from 1 g (manoeuvring, bumps).
            let aided = self
                .last_nav_fused_us
                .is_some_and(|t| t_us.saturating_sub(t) < KIN_ACCEL_NAV_US);
            let v = self.velocity();
            match self.kin_vel {
                Some(v0) if aided => {
                    let alpha = dt / (dt + 1.0 / (2.0 * std::f64::consts::PI * KIN_ACCEL_HZ));
                    self.kin_accel += alpha * ((v - v0) / dt - self.kin_accel);
                }
                _ => self.kin_accel = Vector3::zeros(),
            }
            self.kin_vel = Some(v);
            // What gravity alone would make the accelerometer read: its reading less the
            // vehicle's own acceleration (zero without aiding).
            let gravity_body = accel - self.q.inverse() * self.kin_accel;
            let n = gravity_body.norm();
            let mut corr = Vector3::zeros();
            if n > 1e-3 {
                let meas = -gravity_body / n; // "down" as gravity alone would read, body
                let est = self.q.inverse() * Vector3::z(); // NED down in body
                let w = (1.0 - ((n - GRAVITY) / GRAVITY).abs() * 5.0).clamp(0.0, 1.0);
                let e = meas.cross(&est);
                corr = e * (0.5 * w);
                self.gyro_bias -= e * (0.005 * w * dt);
            }
            let omega = gyro - self.gyro_bias + corr;
            self.q *= UnitQuaternion::from_scaled_axis(omega * dt);
            self.q.renormalize();
            let a_ned = self.q * accel + Vector3::new(0.0, 0.0, GRAVITY);
            for (i, ax) in self.axes.iter_mut().enumerate() {
                ax.predict(a_ned[i], dt);
            }
            self.hist.push_back(Hist {
                t_us,
                dt,
                a_ned,
                yaw: self.yaw(),
                axes: self.axes,
                height: None,
            });
            while self
                .hist
                .front()
                .is_some_and(|h| h.t_us + HISTORY_US < t_us)
            {
                self.hist.pop_front();
            }
        }
    }

    /// Rewind to the last step at or before `t_us`, apply `f` there, replay to now.
    /// Returns false if `t_us` is older than the history.
    fn at_time(&mut self, t_us: u64, f: impl FnOnce(&mut [Axis; 3])) -> bool {
        let Some(k) = self.hist.iter().rposition(|h| h.t_us <= t_us) else {
            return false;
        };
        let mut axes = self.hist[k].axes;
        f(&mut axes);
        self.hist[k].axes = axes;
        for j in k + 1..self.hist.len() {
            let h = self.hist[j];
            for (i, ax) in axes.iter_mut().enumerate() {
                ax.predict(h.a_ned[i], h.dt);
            }
            if let Some((z, r)) = h.height {
                axes[2].fuse(0, z, r);
            }
            self.hist[j].axes = axes;
        }
        self.axes = axes;
        true
    }

    /// External-nav position measured at `t_us` (NED, m), noise σ (m). With `reset`, the
    /// position jumps to it (a reset_counter change).
    pub fn fuse_nav_position(
        &mut self,
        t_us: u64,
        pos: Vector3<f64>,
        sigma: f64,
        use_: PosFusion,
        reset: bool,
    ) -> bool {
        if self.last_nav_meas_us.is_some_and(|l| t_us < l) {
            return false; // out of order: EKF3 drops these too
        }
        let r = sigma * sigma;
        let (init_h, init_v) = (self.pos_init_h, self.pos_init_v);
        let ok = self.at_time(t_us, |axes| {
            for (i, ax) in axes.iter_mut().enumerate() {
                let wanted = if i < 2 {
                    use_.horizontal
                } else {
                    use_.vertical
                };
                if !wanted {
                    continue;
                }
                let first = if i < 2 { !init_h } else { !init_v };
                if reset || first {
                    ax.reset_pos(pos[i], r);
                } else {
                    ax.fuse(0, pos[i], r);
                }
            }
        });
        if ok {
            self.last_nav_meas_us = Some(t_us);
            self.last_nav_fused_us = Some(self.now_us);
            self.pos_init_h |= use_.horizontal;
            self.pos_init_v |= use_.vertical;
        }
        ok
    }

    /// External-nav velocity (NED, m/s) measured at `t_us`.
    pub fn fuse_nav_velocity(
        &mut self,
        t_us: u64,
        vel: Vector3<f64>,
        sigma: f64,
        vertical: bool,
    ) -> bool {
        let r = sigma * sigma;
        self.at_time(t_us, |axes| {
            for (i, ax) in axes.iter_mut().enumerate() {
                if i < 2 || vertical {
                    ax.fuse(1, vel[i], r);
                }
            }
        })
    }

    /// A height-below-origin measurement (baro, NED down) taken now.
    pub fn fuse_height_now(&mut self, down: f64, sigma: f64) {
        let r = sigma * sigma;
        if !self.pos_init_v {
            self.axes[2].reset_pos(down, r);
            self.pos_init_v = true;
        } else {
            self.axes[2].fuse(0, down, r);
        }
        if let Some(h) = self.hist.back_mut() {
            h.height = Some((down, r));
            h.axes = self.axes;
        }
    }

    /// Yaw measured at `t_us` (rad, NED): corrects the present yaw by the error it had then.
    pub fn fuse_yaw(&mut self, t_us: u64, yaw: f64, gain: f64) {
        let then = self
            .hist
            .iter()
            .rev()
            .find(|h| h.t_us <= t_us)
            .map(|h| h.yaw)
            .unwrap_or(self.yaw());
        let err = wrap_pi(yaw - then);
        let g = if self.yaw_aligned && err.abs() < 0.5 {
            gain
        } else {
            1.0
        };
        self.q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), g * err) * self.q;
        if !self.yaw_aligned {
            for h in self.hist.iter_mut() {
                h.yaw = wrap_pi(h.yaw + err);
            }
        }
        self.yaw_aligned = true;
    }

    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.q
    }

    pub fn yaw(&self) -> f64 {
        self.q.euler_angles().2
    }

    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.axes[0].x[0], self.axes[1].x[0], self.axes[2].x[0])
    }

    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::new(self.axes[0].x[1], self.axes[1].x[1], self.axes[2].x[1])
    }

    pub fn pos_variance(&self) -> (f64, f64) {
        (
            self.axes[0].p[(0, 0)].max(self.axes[1].p[(0, 0)]),
            self.axes[2].p[(0, 0)],
        )
    }

    pub fn vel_variance(&self) -> f64 {
        self.axes.iter().map(|a| a.p[(1, 1)]).fold(0.0, f64::max)
    }

    pub fn yaw_aligned(&self) -> bool {
        self.yaw_aligned
    }

    /// Horizontal position initialised and its σ under 1 m, height known, yaw aligned.
    pub fn healthy(&self) -> bool {
        let (h, v) = self.pos_variance();
        self.attitude_init
            && self.yaw_aligned
            && self.pos_init_h
            && self.pos_init_v
            && h < 1.0
            && v < 1.0
    }

    pub fn horiz_initialised(&self) -> bool {
        self.pos_init_h
    }
}

pub fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// ArduPilot's external-nav position noise from a covariance upper triangle: cbrt of the
/// sum of squares of the x, y, z variances, floored at VISO_POS_M_NSE; NaN = the parameter.
pub fn position_noise(cov: &[f32; 21], pos_m_nse: f64) -> f64 {
    if cov[0].is_nan() {
        return pos_m_nse;
    }
    let (a, b, c) = (cov[0] as f64, cov[6] as f64, cov[11] as f64);
    (a * a + b * b + c * c).cbrt().max(pos_m_nse)
}

/// The same for the angle terms (indices 15, 18, 20), floored at VISO_YAW_M_NSE.
pub fn angle_noise(cov: &[f32; 21], yaw_m_nse: f64) -> f64 {
    if cov[0].is_nan() {
        return yaw_m_nse;
    }
    let (a, b, c) = (cov[15] as f64, cov[18] as f64, cov[20] as f64);
    (a * a + b * b + c * c).cbrt().max(yaw_m_nse)
}

/// ArduPilot's mapping of a companion's timestamps onto its own clock: the smallest offset
/// (local − remote) seen is taken as zero transport delay, re-estimated over windows so a
/// clock drift is followed; lag is limited to 500 ms.
#[derive(Debug, Clone, Default)]
pub struct JitterCorrection {
    offset: Option<i64>,
    window_min: Option<i64>,
    count: u32,
}

impl JitterCorrection {
    const WINDOW: u32 = 100;
    const MAX_LAG_US: i64 = 500_000;

    pub fn correct(&mut self, remote_us: u64, local_us: u64) -> u64 {
        let d = local_us as i64 - remote_us as i64;
        match self.offset {
            None => self.offset = Some(d),
            Some(o) if d < o => self.offset = Some(d),
            Some(o) if d > o + Self::MAX_LAG_US => self.offset = Some(d),
            _ => {}
        }
        self.window_min = Some(self.window_min.map_or(d, |m| m.min(d)));
        self.count += 1;
        if self.count >= Self::WINDOW {
            self.offset = self.window_min;
            self.window_min = None;
            self.count = 0;
        }
        let t = remote_us as i64 + self.offset.unwrap_or(d);
        t.clamp(local_us as i64 - Self::MAX_LAG_US, local_us as i64)
            .max(0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_noise_is_cbrt_of_squares_clamped_below() {
        let mut c = [0.0f32; 21];
        c[0] = 0.5;
        c[6] = 0.5;
        c[11] = 0.5;
        let want = (3.0f64 * 0.25).cbrt();
        assert!((position_noise(&c, 0.2) - want).abs() < 1e-6);
        c[0] = 0.001;
        c[6] = 0.001;
        c[11] = 0.001;
        assert_eq!(position_noise(&c, 0.2), 0.2);
        c[0] = f32::NAN;
        assert_eq!(position_noise(&c, 0.3), 0.3);
    }

    #[test]
    fn jitter_correction_takes_the_smallest_delay_as_zero() {
        let mut j = JitterCorrection::default();
        // Remote clock 5 s behind; transport delay 20..40 ms.
        let mut out = Vec::new();
        for i in 0..50u64 {
            let remote = 1_000_000 + i * 33_000;
            let delay = 20_000 + (i * 7919 % 20_000);
            out.push(j.correct(remote, remote + 5_000_000 + delay));
        }
        let last_remote = 1_000_000 + 49 * 33_000;
        let mapped = *out.last().unwrap() as i64 - (last_remote as i64 + 5_000_000);
        assert!((20_000..=21_000).contains(&mapped), "{mapped}");
    }

    fn level_accel() -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -GRAVITY)
    }

    #[test]
    fn a_delayed_measurement_is_fused_at_its_own_time() {
        // Moving north at 1 m/s; measurements taken 100 ms before they arrive.
        let mut e = Ekf::new();
        e.fuse_yaw(0, 0.0, 1.0);
        let dt = 1.0 / 1200.0;
        let mut truth_n = 0.0;
        let mut first = true;
        for k in 1..=6000u64 {
            let t = k * 1_000_000 / 1200;
            e.predict(t, dt, Vector3::zeros(), level_accel());
            truth_n += dt;
            let _ = truth_n;
            if k % 40 == 0 && t > 100_000 {
                let tm = t - 100_000;
                let pos = Vector3::new(tm as f64 * 1e-6, 0.0, -1.0);
                e.fuse_nav_position(
                    tm,
                    pos,
                    0.05,
                    PosFusion {
                        horizontal: true,
                        vertical: true,
                    },
                    first,
                );
                e.fuse_nav_velocity(tm, Vector3::new(1.0, 0.0, 0.0), 0.1, true);
                first = false;
            }
        }
        let t_end = 6000.0 / 1200.0;
        assert!(
            (e.position().x - t_end).abs() < 0.02,
            "{} vs {t_end}",
            e.position().x
        );
        assert!((e.velocity().x - 1.0).abs() < 0.02);
        assert!(e.healthy());
    }

    #[test]
    fn a_sustained_acceleration_does_not_level_the_attitude_or_slow_the_velocity() {
        // A quad pitched 5.7° nose down speeds up north at 1 m/s² for 3 s. Its accelerometer
        // reads the thrust axis (no drag), not gravity; the external nav gives positions at
        // 30 Hz. Taken for gravity, that reading levelled the estimate within seconds.
        let a = 1.0;
        let pitch = -(a / GRAVITY).atan();
        let q_true = UnitQuaternion::from_euler_angles(0.0, pitch, 0.0);
        let f_body = Vector3::new(0.0, 0.0, -(a * a + GRAVITY * GRAVITY).sqrt());
        let mut e = Ekf::new();
        let dt = 1.0 / 1200.0;
        let fuse = |e: &mut Ekf, t: u64, n: f64, first: bool| {
            let both = PosFusion {
                horizontal: true,
                vertical: true,
            };
            e.fuse_nav_position(t, Vector3::new(n, 0.0, -1.0), 0.01, both, first);
        };
        // At rest, level, for 2 s; then the push.
        for k in 1..=2400u64 {
            let t = k * 1_000_000 / 1200;
            e.predict(t, dt, Vector3::zeros(), level_accel());
            e.fuse_yaw(t, 0.0, 1.0);
            if k % 40 == 0 {
                fuse(&mut e, t, 0.0, k == 40);
            }
        }
        // Pitch over (the gyro sees the rotation), then accelerate.
        let mut t_us = 2400 * 1_000_000 / 1200;
        for _ in 0..120 {
            t_us += 833;
            e.predict(t_us, dt, Vector3::new(0.0, pitch / 0.1, 0.0), level_accel());
        }
        let (mut n, mut v) = (0.0, 0.0);
        for k in 1..=3600u64 {
            t_us += 833;
            n += v * dt + 0.5 * a * dt * dt;
            v += a * dt;
            e.predict(t_us, dt, Vector3::zeros(), f_body);
            if k % 40 == 0 {
                fuse(&mut e, t_us, n, false);
            }
        }
        let tilt_err = (e.attitude().inverse() * q_true).angle().to_degrees();
        assert!(tilt_err < 0.5, "attitude off by {tilt_err:.2}°");
        assert!(
            (e.velocity().x - v).abs() < 0.02 * v,
            "velocity {:.3} vs {v:.3}",
            e.velocity().x
        );
    }

    #[test]
    fn a_first_sample_pushed_sideways_in_free_fall_does_not_tilt_the_start() {
        // Power-on a hair above the floor in a breeze: the accelerometer reads only the wind's
        // push, then 1 g once the skids touch.
        let mut e = Ekf::new();
        e.predict(
            833,
            0.000833,
            Vector3::zeros(),
            Vector3::new(-0.07, 0.0, 0.0),
        );
        for k in 2..100 {
            e.predict(
                k * 833,
                0.000833,
                Vector3::zeros(),
                Vector3::new(-0.07, 0.0, -GRAVITY),
            );
        }
        let (roll, pitch, _) = e.attitude().euler_angles();
        assert!(
            roll.abs() < 0.01 && pitch.abs() < 0.01,
            "roll {roll}, pitch {pitch}"
        );
    }

    #[test]
    fn a_reset_jumps_position() {
        let mut e = Ekf::new();
        e.fuse_yaw(0, 0.0, 1.0);
        for k in 1..=600u64 {
            e.predict(k * 833, 1.0 / 1200.0, Vector3::zeros(), level_accel());
            if k % 30 == 0 {
                e.fuse_nav_position(
                    k * 833 - 10_000,
                    Vector3::new(1.0, 2.0, -1.0),
                    0.1,
                    PosFusion {
                        horizontal: true,
                        vertical: true,
                    },
                    false,
                );
            }
        }
        assert!((e.position() - Vector3::new(1.0, 2.0, -1.0)).norm() < 0.05);
        e.predict(601 * 833, 1.0 / 1200.0, Vector3::zeros(), level_accel());
        e.fuse_nav_position(
            601 * 833 - 5000,
            Vector3::new(5.0, 2.0, -1.0),
            0.1,
            PosFusion {
                horizontal: true,
                vertical: false,
            },
            true,
        );
        assert!((e.position().x - 5.0).abs() < 0.01, "{}", e.position());
    }
}
