//! The sensors a flight controller and the VO read, made from the true physics state with
//! seeded noise, so a run is reproducible: an IMU (white noise from the scene's noise
//! densities, bias random walks, bias steps from `imu_bias_step` faults) and a downward
//! rangefinder (its rate, noise, range limits and `rangefinder_dropout` faults).
//!
//! Everything is in the bench's body frame (FLU); the JSON SITL boundary converts to FRD.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use scenes::{Fault, Scenario};

use crate::physics::State;

/// Independent random streams per sensor, so adding one sensor does not change another's noise.
const IMU_STREAM: u64 = 1;
const RANGE_STREAM: u64 = 2;

fn gauss3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    )
}

/// One IMU reading, body FLU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sim time, µs.
    pub t_us: u64,
    /// Angular rate, rad/s.
    pub gyro: Vector3<f64>,
    /// Specific force, m/s² (+g up when level at rest).
    pub accel: Vector3<f64>,
}

#[derive(Debug, Clone, PartialEq)]
struct BiasStep {
    at: f64,
    duration: Option<f64>,
    gyro: Vector3<f64>,
    accel: Vector3<f64>,
}

/// The IMU model: reading = truth + bias + white noise, the bias a random walk plus any steps.
#[derive(Debug, Clone)]
pub struct Imu {
    cfg: scenes::Imu,
    rng: ChaCha8Rng,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    steps: Vec<BiasStep>,
}

impl Imu {
    pub fn new(cfg: &scenes::Imu, faults: &[Fault], seed: u64) -> Imu {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(IMU_STREAM);
        let steps = faults
            .iter()
            .filter_map(|f| match f {
                Fault::ImuBiasStep {
                    at,
                    duration,
                    gyro,
                    accel,
                } => Some(BiasStep {
                    at: *at,
                    duration: *duration,
                    gyro: Vector3::from(gyro.map(f64::from)),
                    accel: Vector3::from(accel.map(f64::from)),
                }),
                _ => None,
            })
            .collect();
        Imu {
            cfg: *cfg,
            rng,
            gyro_bias: Vector3::zeros(),
            accel_bias: Vector3::zeros(),
            steps,
        }
    }

    /// A reading at `t_us` of the true rate and specific force, `dt` seconds after the
    /// previous one (the sample interval sets the discrete noise: σ = density / √dt).
    pub fn sample(
        &mut self,
        t_us: u64,
        dt: f64,
        rate: Vector3<f64>,
        specific_force: Vector3<f64>,
    ) -> ImuSample {
        let c = &self.cfg;
        let (gyro_sigma, accel_sigma) = if dt > 0.0 {
            (
                c.gyro_noise_density as f64 / dt.sqrt(),
                c.accel_noise_density as f64 / dt.sqrt(),
            )
        } else {
            (0.0, 0.0)
        };
        let sqrt_dt = dt.max(0.0).sqrt();
        self.gyro_bias += gauss3(&mut self.rng) * (c.gyro_bias_walk as f64 * sqrt_dt);
        self.accel_bias += gauss3(&mut self.rng) * (c.accel_bias_walk as f64 * sqrt_dt);
        let t = t_us as f64 * 1e-6;
        let (mut step_g, mut step_a) = (Vector3::zeros(), Vector3::zeros());
        for s in &self.steps {
            if t >= s.at && s.duration.is_none_or(|d| t < s.at + d) {
                step_g += s.gyro;
                step_a += s.accel;
            }
        }
        ImuSample {
            t_us,
            gyro: rate + self.gyro_bias + step_g + gauss3(&mut self.rng) * gyro_sigma,
            accel: specific_force + self.accel_bias + step_a + gauss3(&mut self.rng) * accel_sigma,
        }
    }

    /// The random-walk biases now (without fault steps): (gyro, accel).
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.gyro_bias, self.accel_bias)
    }
}

/// The downward rangefinder: readings at its rate, held in between.
#[derive(Debug, Clone)]
pub struct Rangefinder {
    cfg: scenes::Rangefinder,
    rng: ChaCha8Rng,
    dropouts: Vec<(f64, Option<f64>)>,
    period_us: u64,
    next_us: u64,
    held: Option<RangeReading>,
}

/// A rangefinder reading and when the sensor took it (readings are held between its own
/// samples, so the same reading can serve several steps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeReading {
    pub metres: f64,
    pub t_us: u64,
}

impl Rangefinder {
    pub fn new(cfg: &scenes::Rangefinder, faults: &[Fault], seed: u64) -> Rangefinder {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RANGE_STREAM);
        let dropouts = faults
            .iter()
            .filter_map(|f| match f {
                Fault::RangefinderDropout { at, duration } => Some((*at, *duration)),
                _ => None,
            })
            .collect();
        let period_us = if cfg.rate > 0.0 {
            (1e6 / cfg.rate as f64).round().max(1.0) as u64
        } else {
            1
        };
        Rangefinder {
            cfg: *cfg,
            rng,
            dropouts,
            period_us,
            next_us: 0,
            held: None,
        }
    }

    /// The reading at `t_us` given the true distance along the sensor's axis (`None`:
    /// nothing in the way). `None` when out of range or dropped out.
    pub fn sample(&mut self, t_us: u64, truth: Option<f64>) -> Option<RangeReading> {
        let t = t_us as f64 * 1e-6;
        if self
            .dropouts
            .iter()
            .any(|(at, d)| t >= *at && d.is_none_or(|d| t < at + d))
        {
            self.held = None;
            return None;
        }
        if t_us >= self.next_us {
            self.next_us = t_us - t_us % self.period_us + self.period_us;
            let noise: f64 = self.rng.sample(StandardNormal);
            self.held = truth.and_then(|r| {
                let r = r + noise * self.cfg.noise as f64;
                let (lo, hi) = (self.cfg.min_range as f64, self.cfg.max_range as f64);
                (r >= lo && r <= hi).then_some(RangeReading { metres: r, t_us })
            });
        }
        self.held
    }

    pub fn max_range(&self) -> f64 {
        self.cfg.max_range as f64
    }
}

/// What the sensors read at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readings {
    pub imu: ImuSample,
    /// The rangefinder's reading; `None` when out of range, dropped out, or there is none.
    pub range: Option<RangeReading>,
}

/// Every sensor of a scene's vehicle except the camera.
#[derive(Debug, Clone)]
pub struct Sensors {
    pub imu: Imu,
    pub rangefinder: Option<Rangefinder>,
    last_us: Option<u64>,
}

impl Sensors {
    /// The scene's IMU and (if it has one) rangefinder, seeded from `seed`.
    pub fn for_scenario(s: &Scenario, seed: u64) -> Sensors {
        Sensors {
            imu: Imu::new(&s.imu, &s.faults, seed),
            rangefinder: s
                .rangefinder
                .as_ref()
                .map(|r| Rangefinder::new(r, &s.faults, seed)),
            last_us: None,
        }
    }

    /// Read every sensor from a true state.
    pub fn read(&mut self, state: &State) -> Readings {
        let dt = match self.last_us {
            Some(prev) if state.t_us > prev => (state.t_us - prev) as f64 * 1e-6,
            _ => 0.0,
        };
        self.last_us = Some(state.t_us);
        let imu = self
            .imu
            .sample(state.t_us, dt, state.angular_velocity, state.specific_force);
        let range = self
            .rangefinder
            .as_mut()
            .and_then(|r| r.sample(state.t_us, state.range));
        Readings { imu, range }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imu_cfg() -> scenes::Imu {
        scenes::Imu::default()
    }

    #[test]
    fn imu_noise_matches_its_density_and_is_seeded() {
        let cfg = imu_cfg();
        let dt = 1.0 / 1000.0;
        let mut a = Imu::new(&cfg, &[], 7);
        let mut b = Imu::new(&cfg, &[], 7);
        let mut c = Imu::new(&cfg, &[], 8);
        let n = 20_000;
        let mut sum2 = 0.0;
        let mut same = true;
        let mut differ = false;
        for i in 0..n {
            let t = i as u64 * 1000;
            let sa = a.sample(t, dt, Vector3::zeros(), Vector3::new(0.0, 0.0, 9.8));
            let sb = b.sample(t, dt, Vector3::zeros(), Vector3::new(0.0, 0.0, 9.8));
            let sc = c.sample(t, dt, Vector3::zeros(), Vector3::new(0.0, 0.0, 9.8));
            same &= sa == sb;
            differ |= sa != sc;
            sum2 += (sa.gyro.x - a.biases().0.x).powi(2);
        }
        assert!(same, "same seed, same readings");
        assert!(differ, "another seed, other readings");
        let sigma = (sum2 / n as f64).sqrt();
        let want = cfg.gyro_noise_density as f64 / dt.sqrt();
        assert!((sigma / want - 1.0).abs() < 0.05, "{sigma} vs {want}");
    }

    #[test]
    fn bias_walk_grows_like_the_square_root_of_time() {
        let cfg = imu_cfg();
        let dt = 0.01;
        // Spread of the accel bias after T seconds over many seeds ≈ walk · √T.
        let (t_end, seeds) = (10.0, 200);
        let mut sum2 = 0.0;
        for seed in 0..seeds {
            let mut imu = Imu::new(&cfg, &[], seed);
            for i in 0..(t_end / dt) as u64 {
                imu.sample(i * 10_000, dt, Vector3::zeros(), Vector3::zeros());
            }
            sum2 += imu.biases().1.x.powi(2);
        }
        let sigma = (sum2 / seeds as f64).sqrt();
        let want = cfg.accel_bias_walk as f64 * t_end.sqrt();
        assert!((sigma / want - 1.0).abs() < 0.2, "{sigma} vs {want}");
    }

    #[test]
    fn a_bias_step_fault_shifts_readings_only_while_active() {
        let cfg = scenes::Imu {
            gyro_noise_density: 0.0,
            gyro_bias_walk: 0.0,
            accel_noise_density: 0.0,
            accel_bias_walk: 0.0,
        };
        let f = Fault::ImuBiasStep {
            at: 1.0,
            duration: Some(1.0),
            gyro: [0.01, 0.0, 0.0],
            accel: [0.0, 0.2, 0.0],
        };
        let mut imu = Imu::new(&cfg, &[f], 1);
        let before = imu.sample(500_000, 0.01, Vector3::zeros(), Vector3::zeros());
        let during = imu.sample(1_500_000, 0.01, Vector3::zeros(), Vector3::zeros());
        let after = imu.sample(2_500_000, 0.01, Vector3::zeros(), Vector3::zeros());
        assert_eq!(before.gyro, Vector3::zeros());
        assert!((during.gyro - Vector3::new(0.01, 0.0, 0.0)).norm() < 1e-8);
        assert!((during.accel - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-6);
        assert_eq!(after.accel, Vector3::zeros());
    }

    #[test]
    fn rangefinder_limits_rate_noise_and_dropout() {
        let cfg = scenes::Rangefinder {
            min_range: 0.05,
            max_range: 4.0,
            noise: 0.01,
            rate: 20.0,
        };
        let drop = Fault::RangefinderDropout {
            at: 1.0,
            duration: Some(0.5),
        };
        let mut r = Rangefinder::new(&cfg, &[drop], 3);
        let first = r.sample(0, Some(1.0)).unwrap().metres;
        assert!((first - 1.0).abs() < 0.05);
        // Held until the next 50 ms tick, even though the truth changed.
        assert_eq!(r.sample(10_000, Some(2.0)).map(|r| r.metres), Some(first));
        let next = r.sample(50_000, Some(2.0)).unwrap().metres;
        assert!((next - 2.0).abs() < 0.05);
        assert_eq!(r.sample(100_000, Some(5.0)), None, "beyond max range");
        assert_eq!(r.sample(150_000, None), None, "nothing below");
        assert_eq!(r.sample(200_000, Some(0.01)), None, "below min range");
        assert_eq!(r.sample(1_200_000, Some(1.0)), None, "dropout");
        assert!(
            r.sample(1_600_000, Some(1.0)).is_some(),
            "back after dropout"
        );
    }
}
