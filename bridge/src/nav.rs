//! External-navigation estimates and their MAVLink encoding.
//!
//! The bridge depends on no crate of ours, so an estimate arrives already in MAVLink's frames:
//! position and velocity in local NED, attitude as the body(FRD)→NED rotation, rates in body
//! FRD. The bench converts its ENU/FLU values with `sim::frames` before calling in.

use mavlink::dialects::ardupilotmega::{
    MavEstimatorType, MavFrame, MavMessage, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
    VISION_SPEED_ESTIMATE_DATA,
};

/// One estimate from the companion computer's VO, in MAVLink's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavEstimate {
    /// Capture time of the frame the estimate came from, µs (sim time in the bench).
    pub time_usec: u64,
    /// Position, local NED, m.
    pub position_ned: [f32; 3],
    /// Velocity, local NED, m/s.
    pub velocity_ned: [f32; 3],
    /// Attitude, body(FRD)→NED, `[w, x, y, z]`.
    pub q_wxyz: [f32; 4],
    /// Angular rate, body FRD, rad/s.
    pub rates_frd: [f32; 3],
    /// Pose covariance (x, y, z, roll, pitch, yaw), row-major upper triangle, 21 values;
    /// `covariance[0] = NaN` means "unknown" (ArduPilot then uses its VISO_*_M_NSE parameters).
    pub pose_covariance: [f32; 21],
    /// Velocity covariance upper triangle (vx, vy, vz: 6 values used, the rest NaN).
    pub velocity_covariance: [f32; 6],
    /// Incremented whenever the estimate jumps (a VO reset): the EKF resets to it.
    pub reset_counter: u8,
    /// 0..=100 (ODOMETRY only; −1 = failed).
    pub quality: i8,
}

impl NavEstimate {
    /// An estimate with unknown covariance and full quality.
    pub fn new(
        time_usec: u64,
        position_ned: [f32; 3],
        velocity_ned: [f32; 3],
        q_wxyz: [f32; 4],
    ) -> Self {
        let mut pose_covariance = [0.0; 21];
        pose_covariance[0] = f32::NAN;
        let mut velocity_covariance = [0.0; 6];
        velocity_covariance[0] = f32::NAN;
        NavEstimate {
            time_usec,
            position_ned,
            velocity_ned,
            q_wxyz,
            rates_frd: [0.0; 3],
            pose_covariance,
            velocity_covariance,
            reset_counter: 0,
            quality: 100,
        }
    }

    /// Diagonal pose covariance from standard deviations (m for position, rad for angles).
    pub fn with_pose_sigma(mut self, pos_sigma: f32, ang_sigma: f32) -> Self {
        self.pose_covariance = diag_upper6([pos_sigma.powi(2); 3], [ang_sigma.powi(2); 3]);
        self
    }

    /// Diagonal velocity covariance from a standard deviation, m/s.
    pub fn with_velocity_sigma(mut self, sigma: f32) -> Self {
        let v = sigma * sigma;
        self.velocity_covariance = [v, 0.0, 0.0, v, 0.0, v];
        self
    }
}

/// Indices of the diagonal in a row-major 6×6 upper triangle.
pub const UPPER6_DIAG: [usize; 6] = [0, 6, 11, 15, 18, 20];

fn diag_upper6(a: [f32; 3], b: [f32; 3]) -> [f32; 21] {
    let mut c = [0.0; 21];
    for (k, &i) in UPPER6_DIAG.iter().enumerate() {
        c[i] = if k < 3 { a[k] } else { b[k - 3] };
    }
    c
}

/// Which messages carry the estimate (the scene's `link.message`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavFormat {
    /// VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE.
    VisionPosition,
    /// ODOMETRY, frame MAV_FRAME_LOCAL_FRD, child MAV_FRAME_BODY_FRD.
    Odometry,
}

/// Roll, pitch, yaw (ZYX) of a body(FRD)→NED quaternion `[w, x, y, z]`.
pub fn euler_from_wxyz(q: [f32; 4]) -> [f32; 3] {
    let [w, x, y, z] = q.map(f64::from);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll as f32, pitch as f32, yaw as f32]
}

/// `v` rotated by the inverse of `q` (NED → body FRD for an attitude quaternion).
pub fn rotate_inverse(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let [w, x, y, z] = q.map(f64::from);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    let (w, x, y, z) = (w / n, -x / n, -y / n, -z / n);
    let v = v.map(f64::from);
    // v' = v + 2w(u×v) + 2u×(u×v), u = (x, y, z)
    let u = [x, y, z];
    let c1 = cross(u, v);
    let c2 = cross(u, c1);
    [0, 1, 2].map(|i| (v[i] + 2.0 * w * c1[i] + 2.0 * c2[i]) as f32)
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The messages that carry `est` in `format`, in the order they are sent.
pub fn encode(est: &NavEstimate, format: NavFormat) -> Vec<MavMessage> {
    match format {
        NavFormat::VisionPosition => {
            let [roll, pitch, yaw] = euler_from_wxyz(est.q_wxyz);
            let [x, y, z] = est.position_ned;
            let [vx, vy, vz] = est.velocity_ned;
            let mut vcov = [f32::NAN; 9];
            // VISION_SPEED_ESTIMATE carries a full row-major 3×3.
            let c = est.velocity_covariance;
            vcov[0] = c[0];
            if !c[0].is_nan() {
                vcov = [c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]];
            }
            vec![
                MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
                    usec: est.time_usec,
                    x,
                    y,
                    z,
                    roll,
                    pitch,
                    yaw,
                    covariance: est.pose_covariance,
                    reset_counter: est.reset_counter,
                }),
                MavMessage::VISION_SPEED_ESTIMATE(VISION_SPEED_ESTIMATE_DATA {
                    usec: est.time_usec,
                    x: vx,
                    y: vy,
                    z: vz,
                    covariance: vcov,
                    reset_counter: est.reset_counter,
                }),
            ]
        }
        NavFormat::Odometry => {
            let [x, y, z] = est.position_ned;
            // ODOMETRY's velocity is in the child frame (BODY_FRD); ArduPilot rotates it back by q.
            let [vx, vy, vz] = rotate_inverse(est.q_wxyz, est.velocity_ned);
            let mut velocity_covariance = [f32::NAN; 21];
            let c = est.velocity_covariance;
            if !c[0].is_nan() {
                velocity_covariance = [0.0; 21];
                // vx, vy, vz block of the 6×6 upper triangle: indices 0,1,2 / 6,7 / 11.
                velocity_covariance[0] = c[0];
                velocity_covariance[1] = c[1];
                velocity_covariance[2] = c[2];
                velocity_covariance[6] = c[3];
                velocity_covariance[7] = c[4];
                velocity_covariance[11] = c[5];
                for i in [15, 18, 20] {
                    velocity_covariance[i] = f32::NAN;
                }
            }
            let [rollspeed, pitchspeed, yawspeed] = est.rates_frd;
            vec![MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: est.time_usec,
                x,
                y,
                z,
                q: est.q_wxyz,
                vx,
                vy,
                vz,
                rollspeed,
                pitchspeed,
                yawspeed,
                pose_covariance: est.pose_covariance,
                velocity_covariance,
                frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: est.reset_counter,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
                quality: est.quality,
            })]
        }
    }
}

/// Keeps estimates at least `min_interval_us` apart in capture time: ArduPilot's EKF3 drops
/// external-nav samples less than 20 ms after the previous one, so sending them only wastes
/// the link and hides which sample was used.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    min_interval_us: u64,
    last: Option<u64>,
}

/// ArduPilot's minimum spacing of external-nav samples.
pub const MIN_NAV_INTERVAL_US: u64 = 20_000;

impl RateLimiter {
    pub fn new(min_interval_us: u64) -> Self {
        RateLimiter {
            min_interval_us,
            last: None,
        }
    }

    /// Whether a sample captured at `t_us` may go; if so it becomes the last one sent.
    pub fn admit(&mut self, t_us: u64) -> bool {
        match self.last {
            Some(last) if t_us < last + self.min_interval_us => false,
            _ => {
                self.last = Some(t_us);
                true
            }
        }
    }
}

impl Default for RateLimiter {
    fn default() -> Self {
        RateLimiter::new(MIN_NAV_INTERVAL_US)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_limiter_drops_samples_closer_than_20ms() {
        let mut r = RateLimiter::default();
        assert!(r.admit(1_000_000));
        assert!(!r.admit(1_019_999));
        assert!(r.admit(1_020_000));
        // 30 Hz frames (33.3 ms) all pass; 100 Hz ones pass every other.
        let passed = (0..100).filter(|i| r.admit(2_000_000 + i * 10_000)).count();
        assert_eq!(passed, 50);
    }

    #[test]
    fn odometry_velocity_is_in_body_frd() {
        // Facing east (yaw +90° in NED), flying north at 1 m/s: that is 1 m/s to the body's left,
        // i.e. −1 on FRD's y (right).
        let h = std::f32::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let est = NavEstimate::new(5, [1.0, 2.0, -3.0], [1.0, 0.0, 0.0], q);
        let MavMessage::ODOMETRY(o) = &encode(&est, NavFormat::Odometry)[0] else {
            panic!()
        };
        assert!(
            (o.vx - 0.0).abs() < 1e-6 && (o.vy + 1.0).abs() < 1e-6 && o.vz.abs() < 1e-6,
            "{o:?}"
        );
        assert_eq!((o.x, o.y, o.z), (1.0, 2.0, -3.0));
        assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_FRD);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
    }

    #[test]
    fn euler_of_a_yawed_quaternion() {
        let h = 0.6f32 / 2.0;
        let [r, p, y] = euler_from_wxyz([h.cos(), 0.0, 0.0, h.sin()]);
        assert!(r.abs() < 1e-6 && p.abs() < 1e-6 && (y - 0.6).abs() < 1e-6);
    }

    #[test]
    fn pose_sigma_fills_the_upper_triangle_diagonal() {
        let e = NavEstimate::new(0, [0.0; 3], [0.0; 3], [1.0, 0.0, 0.0, 0.0])
            .with_pose_sigma(0.1, 0.05);
        for (k, i) in UPPER6_DIAG.iter().enumerate() {
            let want = if k < 3 { 0.01 } else { 0.0025 };
            assert!((e.pose_covariance[*i] - want).abs() < 1e-7);
        }
        assert_eq!(e.pose_covariance.iter().filter(|v| **v != 0.0).count(), 6);
    }
}
