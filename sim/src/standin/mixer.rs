//! X-quad mixer in ArduPilot's motor order for FRAME_CLASS=1, FRAME_TYPE=1, and its output
//! stage: thrust linearisation (MOT_THST_EXPO), spin range (MOT_SPIN_MIN/MAX) and PWM.
//!
//! Motors: 1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW. Factors as
//! AP_MotorsMatrix computes them (roll cos(a+90°), pitch cos(a), yaw ±1), normalised to 0.5.

/// (roll, pitch, yaw) factor of motors 1..4.
pub const FACTORS: [[f64; 3]; 4] = [
    [-0.5, 0.5, 0.5],   // 1: front-right (45°), CCW
    [0.5, -0.5, 0.5],   // 2: back-left (-135°), CCW
    [0.5, 0.5, -0.5],   // 3: front-left (-45°), CW
    [-0.5, -0.5, -0.5], // 4: back-right (135°), CW
];

#[derive(Debug, Clone, Copy)]
pub struct OutputStage {
    pub expo: f64,
    pub spin_arm: f64,
    pub spin_min: f64,
    pub spin_max: f64,
    pub pwm_min: f64,
    pub pwm_max: f64,
}

impl OutputStage {
    /// Thrust fraction 0..1 → actuator 0..1 (ArduPilot's thrust_to_actuator).
    pub fn actuator(&self, thrust: f64) -> f64 {
        let t = thrust.clamp(0.0, 1.0);
        let e = self.expo;
        let lin = if e.abs() < 1e-6 {
            t
        } else {
            ((e - 1.0) + ((1.0 - e).powi(2) + 4.0 * e * t).sqrt()) / (2.0 * e)
        };
        self.spin_min + (self.spin_max - self.spin_min) * lin
    }

    pub fn pwm(&self, actuator: f64) -> u16 {
        (self.pwm_min + (self.pwm_max - self.pwm_min) * actuator.clamp(0.0, 1.0)).round() as u16
    }
}

/// Mix roll/pitch/yaw (−1..1) and collective thrust (0..1) into four motor thrusts 0..1.
/// Attitude wins over collective when they cannot all be met, and yaw gives way first, as
/// ArduPilot does. Returns the thrusts and whether the output saturated (freezes integrators).
pub fn mix(roll: f64, pitch: f64, yaw: f64, throttle: f64) -> ([f64; 4], bool) {
    let rp: [f64; 4] = FACTORS.map(|f| f[0] * roll + f[1] * pitch);
    let rp_span =
        rp.iter().cloned().fold(f64::MIN, f64::max) - rp.iter().cloned().fold(f64::MAX, f64::min);
    let mut saturated = false;
    let rp_scale = if rp_span > 1.0 {
        saturated = true;
        1.0 / rp_span
    } else {
        1.0
    };
    let rp: [f64; 4] = rp.map(|v| v * rp_scale);
    // Yaw: as much as fits beside roll/pitch.
    let mut y = yaw;
    let room = 1.0 - rp_span.min(1.0);
    if y.abs() * 1.0 > room {
        saturated = true;
        y = y.signum() * room;
    }
    let out: [f64; 4] = std::array::from_fn(|i| rp[i] + FACTORS[i][2] * y);
    let hi = out.iter().cloned().fold(f64::MIN, f64::max);
    let lo = out.iter().cloned().fold(f64::MAX, f64::min);
    let thr = throttle.clamp(-lo, (1.0 - hi).max(-lo));
    if (thr - throttle).abs() > 1e-9 {
        saturated = true;
    }
    (out.map(|v| (v + thr).clamp(0.0, 1.0)), saturated)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_right_slows_the_right_motors() {
        let (t, _) = mix(0.2, 0.0, 0.0, 0.5);
        assert!(
            t[0] < 0.5 && t[3] < 0.5 && t[1] > 0.5 && t[2] > 0.5,
            "{t:?}"
        );
    }

    #[test]
    fn pitch_up_speeds_the_front_and_yaw_right_the_ccw_motors() {
        let (t, _) = mix(0.0, 0.2, 0.0, 0.5);
        assert!(
            t[0] > 0.5 && t[2] > 0.5 && t[1] < 0.5 && t[3] < 0.5,
            "{t:?}"
        );
        let (t, _) = mix(0.0, 0.0, 0.2, 0.5);
        assert!(
            t[0] > 0.5 && t[1] > 0.5 && t[2] < 0.5 && t[3] < 0.5,
            "{t:?}"
        );
    }

    #[test]
    fn collective_gives_way_to_attitude() {
        let (t, sat) = mix(0.4, 0.0, 0.0, 0.95);
        assert!(sat);
        assert!(t.iter().all(|v| *v <= 1.0));
        assert!((t[1] - t[0] - 0.4).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn linearisation_inverts_the_expo_curve() {
        let o = OutputStage {
            expo: 0.65,
            spin_arm: 0.1,
            spin_min: 0.0,
            spin_max: 1.0,
            pwm_min: 1000.0,
            pwm_max: 2000.0,
        };
        for t in [0.0, 0.1, 0.37, 0.8, 1.0] {
            let u = o.actuator(t);
            assert!(((1.0 - 0.65) * u + 0.65 * u * u - t).abs() < 1e-9);
        }
        assert_eq!(o.pwm(0.5), 1500);
    }
}
