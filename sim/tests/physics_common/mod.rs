//! Scenes and helpers shared by the physics and JSON SITL tests (real MuJoCo from the venv).
#![allow(dead_code)]

use nalgebra::Vector3;
use sim::physics::{PhysicsOptions, Pose, Quad};

/// A bare 6 × 6 × 3 m room centred on the origin, with `vehicle` lines added to the x250.
pub fn room(vehicle: &str, extra: &str) -> scenes::Scenario {
    let text = format!(
        r#"
name = "physics_test"
duration = 10.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
ceiling_height = 3.0
[[world.rooms]]
center = [0.0, 0.0]
size = [6.0, 6.0]
walls = "m"
floor = "m"
ceiling = "m"
[vehicle]
preset = "x250"
{vehicle}
[rangefinder]
max_range = 8.0
{extra}
[[mission]]
action = "takeoff"
altitude = 1.0
"#
    );
    scenes::load_str(&text, std::path::Path::new("physics_test.toml")).expect("test scene")
}

/// The physics of a scene, starting at `start` (default: on the floor at home).
pub fn quad(s: &scenes::Scenario, start: Option<Pose>) -> Quad {
    let opts = PhysicsOptions {
        start,
        ..PhysicsOptions::default()
    };
    Quad::for_scenario(s, &opts).unwrap_or_else(|e| panic!("physics: {e}"))
}

/// A drone already flying level at `pos`, rotors spun up to hover.
pub fn hovering(s: &scenes::Scenario, pos: [f64; 3]) -> Quad {
    let mut q = quad(s, Some(Pose::level(Vector3::from(pos), 0.0)));
    let h = q.hover_pwm();
    q.motors_mut().settle([h; 4]);
    q
}

/// One servo frame at ArduPilot's default 1200 Hz, µs (rounded).
pub const FRAME_US: u64 = 833;
