//! The air: steady wind and gusts from the scene's faults, and the force they put on the drone.
//!
//! Drag is linear, `F = −c·(v − w)`. The `−c·v` part is MuJoCo joint damping on the free joint
//! (see `physics.py`); the wind part `c·w` arrives as an external world-frame force each step.

use nalgebra::Vector3;
use scenes::Fault;

/// The wind field of a run: every `wind` and `gust` fault of the scene.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Wind {
    parts: Vec<Part>,
}

#[derive(Debug, Clone, PartialEq)]
struct Part {
    at: f64,
    duration: Option<f64>,
    velocity: Vector3<f64>,
    gust: bool,
}

impl Wind {
    /// Still air.
    pub fn calm() -> Wind {
        Wind::default()
    }

    /// The wind of a scene's faults (other kinds are ignored).
    pub fn from_faults(faults: &[Fault]) -> Wind {
        let parts = faults
            .iter()
            .filter_map(|f| match f {
                Fault::Wind {
                    at,
                    duration,
                    velocity,
                } => Some(Part {
                    at: *at,
                    duration: *duration,
                    velocity: Vector3::from(velocity.map(f64::from)),
                    gust: false,
                }),
                Fault::Gust {
                    at,
                    duration,
                    velocity,
                } => Some(Part {
                    at: *at,
                    duration: *duration,
                    velocity: Vector3::from(velocity.map(f64::from)),
                    gust: true,
                }),
                _ => None,
            })
            .collect();
        Wind { parts }
    }

    /// Air velocity at sim time `t` seconds, world ENU, m/s. A gust rises to its velocity and
    /// back over its duration (1 − cos); one without a duration acts as steady wind.
    pub fn velocity_at(&self, t: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for p in &self.parts {
            if t < p.at || p.duration.is_some_and(|d| t >= p.at + d) {
                continue;
            }
            let gain = match (p.gust, p.duration) {
                (true, Some(d)) if d > 0.0 => {
                    0.5 * (1.0 - (2.0 * std::f64::consts::PI * (t - p.at) / d).cos())
                }
                _ => 1.0,
            };
            v += p.velocity * gain;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_wind_and_a_gust_add_up_within_their_windows() {
        let w = Wind::from_faults(&[
            Fault::Wind {
                at: 1.0,
                duration: Some(10.0),
                velocity: [1.0, 0.0, 0.0],
            },
            Fault::Gust {
                at: 2.0,
                duration: Some(2.0),
                velocity: [0.0, 3.0, 0.0],
            },
            Fault::CameraBlackout {
                at: 0.0,
                duration: None,
            },
        ]);
        assert_eq!(w.velocity_at(0.5), Vector3::zeros());
        assert_eq!(w.velocity_at(1.5), Vector3::new(1.0, 0.0, 0.0));
        let peak = w.velocity_at(3.0);
        assert!(
            (peak - Vector3::new(1.0, 3.0, 0.0)).norm() < 1e-12,
            "{peak}"
        );
        assert!((w.velocity_at(2.0).y).abs() < 1e-12);
        assert_eq!(w.velocity_at(11.0), Vector3::zeros());
    }
}
