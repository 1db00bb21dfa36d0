//! Motors and propellers: what ArduPilot's PWM does to thrust.
//!
//! PWM 1000–2000 µs is a throttle command `x` in 0..1. Its steady-state thrust fraction follows
//! ArduPilot's MOT_THST_EXPO curve, `t = (1 − e)·x + e·x²` (the curve ArduPilot linearises),
//! so the commanded rotor speed is `√t` (thrust ∝ speed²). The rotor speed follows its command
//! through a first-order lag of time constant τ, integrated exactly over each step, so the
//! result does not depend on the step size. Yaw torque is `torque_per_thrust` × thrust, applied
//! by the MJCF actuators' gear.

use scenes::VehicleParams;

/// PWM at zero and full throttle, µs (ArduPilot's MOT_PWM_MIN / MOT_PWM_MAX defaults).
pub const PWM_MIN: f64 = 1000.0;
pub const PWM_MAX: f64 = 2000.0;

/// Four motors with their rotor speeds (as a fraction of full speed).
#[derive(Debug, Clone, PartialEq)]
pub struct Motors {
    max_thrust: f64,
    tau: f64,
    expo: f64,
    speed: [f64; 4],
}

impl Motors {
    /// Motors at rest.
    pub fn new(p: &VehicleParams) -> Motors {
        Motors {
            max_thrust: p.max_thrust as f64,
            tau: (p.motor_time_constant as f64).max(0.0),
            expo: (p.thrust_expo as f64).clamp(0.0, 1.0),
            speed: [0.0; 4],
        }
    }

    /// Throttle 0..1 of a PWM pulse; anything at or below PWM_MIN (including 0, "no output")
    /// is off.
    pub fn throttle(pwm: f64) -> f64 {
        if pwm.is_finite() {
            ((pwm - PWM_MIN) / (PWM_MAX - PWM_MIN)).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// Steady-state thrust fraction 0..1 of a throttle.
    pub fn thrust_fraction(&self, throttle: f64) -> f64 {
        expo_curve(self.expo, throttle)
    }

    /// The throttle whose steady-state thrust fraction is `t` (inverse of the expo curve).
    pub fn throttle_for(&self, t: f64) -> f64 {
        let t = t.clamp(0.0, 1.0);
        let e = self.expo;
        if e < 1e-9 {
            t
        } else {
            (-(1.0 - e) + ((1.0 - e).powi(2) + 4.0 * e * t).sqrt()) / (2.0 * e)
        }
    }

    /// The PWM at which the four motors together lift `weight` newtons, µs.
    pub fn pwm_for_total_thrust(&self, weight: f64) -> f64 {
        PWM_MIN + (PWM_MAX - PWM_MIN) * self.throttle_for(weight / (4.0 * self.max_thrust))
    }

    /// Spin every rotor up to the steady state of these commands (a vehicle already flying).
    pub fn settle(&mut self, pwm: [f64; 4]) {
        let e = self.expo;
        for (s, p) in self.speed.iter_mut().zip(pwm) {
            *s = expo_curve(e, Self::throttle(p)).sqrt();
        }
    }

    /// Stop every rotor.
    pub fn stop(&mut self) {
        self.speed = [0.0; 4];
    }

    /// Advance the rotors by `dt` seconds under these commands; returns each motor's thrust
    /// (N) at the end of the step, which the physics applies over the step.
    pub fn step(&mut self, pwm: [f64; 4], dt: f64) -> [f64; 4] {
        let alpha = if self.tau > 0.0 {
            1.0 - (-dt.max(0.0) / self.tau).exp()
        } else {
            1.0
        };
        let e = self.expo;
        for (s, p) in self.speed.iter_mut().zip(pwm) {
            let target = expo_curve(e, Self::throttle(p)).sqrt();
            *s += (target - *s) * alpha;
        }
        self.thrusts()
    }

    /// Each motor's present thrust, N.
    pub fn thrusts(&self) -> [f64; 4] {
        self.speed.map(|s| self.max_thrust * s * s)
    }

    /// Rotor speeds as fractions of full speed.
    pub fn speeds(&self) -> [f64; 4] {
        self.speed
    }
}

/// MOT_THST_EXPO: thrust fraction of a throttle, `(1 − e)·x + e·x²`.
fn expo_curve(e: f64, x: f64) -> f64 {
    (1.0 - e) * x + e * x * x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x250() -> VehicleParams {
        scenes::VEHICLE_PRESETS[0].1
    }

    #[test]
    fn pwm_maps_to_throttle_with_off_below_min() {
        assert_eq!(Motors::throttle(0.0), 0.0);
        assert_eq!(Motors::throttle(900.0), 0.0);
        assert_eq!(Motors::throttle(1500.0), 0.5);
        assert_eq!(Motors::throttle(2500.0), 1.0);
        assert_eq!(Motors::throttle(f64::NAN), 0.0);
    }

    #[test]
    fn expo_curve_inverts_and_ends_at_full_thrust() {
        let m = Motors::new(&x250());
        assert!((m.thrust_fraction(1.0) - 1.0).abs() < 1e-12);
        for t in [0.0, 0.1, 0.37, 0.8, 1.0] {
            assert!((m.thrust_fraction(m.throttle_for(t)) - t).abs() < 1e-12);
        }
        // Expo bends the curve below linear: half throttle gives less than half thrust.
        assert!(m.thrust_fraction(0.5) < 0.5);
    }

    #[test]
    fn rotor_speed_lags_with_the_motor_time_constant_independent_of_step() {
        let p = x250();
        let full = [2000.0; 4];
        let (mut a, mut b) = (Motors::new(&p), Motors::new(&p));
        let tau = p.motor_time_constant as f64;
        a.step(full, tau);
        for _ in 0..100 {
            b.step(full, tau / 100.0);
        }
        // After one time constant the speed is 1 − 1/e of full; thrust is its square.
        let s = 1.0 - (-1.0f64).exp();
        assert!((a.speeds()[0] - s).abs() < 1e-12, "{:?}", a.speeds());
        assert!((b.speeds()[0] - s).abs() < 1e-12);
        assert!((a.thrusts()[0] - p.max_thrust as f64 * s * s).abs() < 1e-9);
    }

    #[test]
    fn hover_pwm_lifts_the_weight() {
        let p = x250();
        let mut m = Motors::new(&p);
        let w = p.mass as f64 * crate::physics::mjcf::GRAVITY;
        let pwm = m.pwm_for_total_thrust(w);
        assert!((1400.0..1700.0).contains(&pwm), "{pwm}");
        m.settle([pwm; 4]);
        let total: f64 = m.thrusts().iter().sum();
        assert!((total - w).abs() < 1e-9, "{total} vs {w}");
    }
}
