//! What the scene's faults do to the camera at a sim time: light levels, exposure, plain
//! surfaces, motion blur, blackout, freeze and frame rate — one place, so the closed loop and
//! `vobench render` agree.

use scenes::{Fault, Scenario};

use super::{LightState, PlainSurface};
use crate::world::World;

/// The camera-side state of the world at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Conditions {
    pub lights: LightState,
    /// Factor on the gain (exposure jumps).
    pub exposure_scale: f32,
    pub plain_surfaces: Vec<PlainSurface>,
    /// Exposure window to blur over, s, when motion blur is on (camera setting or burst).
    pub blur_exposure: Option<f32>,
    /// The camera delivers a black frame.
    pub blackout: bool,
    /// The camera repeats its last frame.
    pub freeze: bool,
}

fn applies(names: &[String], light: &scenes::Light) -> bool {
    names.is_empty() || light.name().is_some_and(|n| names.iter().any(|x| x == n))
}

/// Frames per second the camera delivers at sim time `t`: its own rate, or the lowest rate of
/// the `low_frame_rate` faults in force (a starved USB bus, a driver falling behind).
pub fn frame_rate(scene: &Scenario, t: f64) -> f32 {
    scene
        .faults
        .iter()
        .filter(|f| f.active_at(t))
        .filter_map(|f| match f {
            Fault::LowFrameRate { rate, .. } => Some(*rate),
            _ => None,
        })
        .fold(scene.camera.rate, f32::min)
}

/// The capture time after one at `t_us`, µs: one period of the rate in force then.
pub fn next_frame_us(scene: &Scenario, t_us: u64) -> u64 {
    let rate = frame_rate(scene, t_us as f64 * 1e-6) as f64;
    t_us + (1e6 / rate).round().max(1.0) as u64
}

impl Conditions {
    /// The conditions at sim time `t` seconds.
    pub fn at(scene: &Scenario, world: &World, t: f64) -> Conditions {
        let mut c = Conditions {
            lights: LightState::new(world),
            exposure_scale: 1.0,
            plain_surfaces: Vec::new(),
            blur_exposure: scene.camera.motion_blur.then_some(scene.camera.exposure),
            blackout: false,
            freeze: false,
        };
        for f in scene.faults.iter().filter(|f| f.active_at(t)) {
            let scale = |c: &mut Conditions, names: &[String], k: f32| {
                for (s, l) in c.lights.lights.iter_mut().zip(&world.lights) {
                    if applies(names, l) {
                        *s *= k;
                    }
                }
            };
            match f {
                Fault::LightsOff {
                    lights, ambient, ..
                } => {
                    scale(&mut c, lights, 0.0);
                    c.lights.ambient *= ambient;
                }
                Fault::LightsDim { factor, lights, .. } => scale(&mut c, lights, *factor),
                Fault::LightsFlicker {
                    at,
                    frequency,
                    depth,
                    lights,
                    ..
                } => {
                    let phase = std::f64::consts::TAU * *frequency as f64 * (t - at);
                    let k = 1.0 - depth * 0.5 * (1.0 - phase.cos() as f32);
                    scale(&mut c, lights, k);
                }
                Fault::ExposureJump { factor, .. } => c.exposure_scale *= factor,
                Fault::BlurBurst { exposure, .. } => c.blur_exposure = Some(*exposure),
                Fault::PlainSurface { target, color, .. } => c.plain_surfaces.push(PlainSurface {
                    target: target.clone(),
                    color: *color,
                }),
                Fault::CameraBlackout { .. } => c.blackout = true,
                Fault::CameraFreeze { .. } => c.freeze = true,
                _ => {}
            }
        }
        c
    }

    /// Sim times of the sub-frames of a frame captured at `t` (centred on it): one time
    /// without blur, `samples` spread over the exposure with it.
    pub fn subframe_times(&self, t: f64, samples: u32) -> Vec<f64> {
        match self.blur_exposure {
            Some(e) if samples > 1 && e > 0.0 => {
                let n = samples.min(super::MAX_SUBFRAMES as u32);
                (0..n)
                    .map(|i| t + e as f64 * ((i as f64 + 0.5) / n as f64 - 0.5))
                    .collect()
            }
            _ => vec![t],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_low_frame_rate_fault_spaces_captures_only_inside_its_window() {
        let text = r#"
name = "t"
duration = 10.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
[[world.rooms]]
center = [0.0, 0.0]
size = [4.0, 4.0]
walls = "m"
floor = "m"
ceiling = "m"
[camera]
rate = 30.0
[[mission]]
action = "takeoff"
altitude = 1.0
[[faults]]
kind = "low_frame_rate"
at = 2.0
duration = 3.0
rate = 5.0
"#;
        let s = scenes::load_str(text, std::path::Path::new("t.toml")).unwrap();
        let mut captures = vec![0u64];
        while *captures.last().unwrap() < 10_000_000 {
            captures.push(next_frame_us(&s, *captures.last().unwrap()));
        }
        let per_second = |from: f64| {
            captures
                .iter()
                .filter(|&&c| c as f64 * 1e-6 >= from && (c as f64 * 1e-6) < from + 1.0)
                .count()
        };
        assert_eq!(per_second(0.5), 30);
        assert_eq!(per_second(3.0), 5);
        assert_eq!(per_second(6.0), 30);
    }

    #[test]
    fn faults_change_lights_exposure_and_surfaces_only_while_active() {
        let text = r#"
name = "t"
duration = 20.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
[[world.rooms]]
name = "room"
center = [0.0, 0.0]
size = [4.0, 4.0]
walls = "m"
floor = "m"
ceiling = "m"
[[world.lights]]
kind = "point"
name = "a"
position = [0.0, 0.0, 2.5]
intensity = 1.0
range = 5.0
[[world.lights]]
kind = "point"
name = "b"
position = [1.0, 0.0, 2.5]
intensity = 1.0
range = 5.0
[[mission]]
action = "takeoff"
altitude = 1.0
[[faults]]
kind = "lights_off"
at = 2.0
duration = 1.0
lights = ["a"]
ambient = 0.5
[[faults]]
kind = "exposure_jump"
at = 5.0
duration = 1.0
factor = 2.0
[[faults]]
kind = "plain_surface"
at = 5.0
target = "room"
[[faults]]
kind = "blur_burst"
at = 7.0
duration = 1.0
exposure = 0.02
"#;
        let s = scenes::load_str(text, std::path::Path::new("t.toml")).unwrap();
        let w = World::from_scenario(&s);
        let c = Conditions::at(&s, &w, 1.0);
        assert_eq!(c.lights, LightState::new(&w));
        assert_eq!(c.subframe_times(1.0, 4), vec![1.0]);
        let c = Conditions::at(&s, &w, 2.5);
        assert_eq!(c.lights.lights, vec![0.0, 1.0]);
        assert_eq!(c.lights.ambient, 0.5);
        let c = Conditions::at(&s, &w, 5.5);
        assert_eq!(c.exposure_scale, 2.0);
        assert_eq!(c.plain_surfaces.len(), 1);
        let c = Conditions::at(&s, &w, 7.5);
        let ts = c.subframe_times(7.5, 4);
        assert_eq!(ts.len(), 4);
        assert!((ts[3] - ts[0] - 0.015).abs() < 1e-6);
    }
}
