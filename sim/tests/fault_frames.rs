//! Issue 8's acceptance for the faults that change what the camera sees: each one, written in
//! a scene file and taken through `Conditions::at` the way the closed loop takes it, changes the
//! rendered frames as it should while it is in force, and not before.

use std::sync::{Arc, OnceLock};

use nalgebra::Isometry3;
use sim::camera::level_body;
use sim::render::{Conditions, FrameRequest, Gpu, RenderOptions, Renderer};
use sim::world::World;

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Arc::new(Gpu::new().unwrap_or_else(|e| panic!("no adapter: {e}"))))
        .clone()
}

/// The office scene with `faults` (TOML `[[faults]]` tables) and `camera` keys added.
fn office_with(faults: &str, camera: &str) -> scenes::Scenario {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes");
    let mut text = std::fs::read_to_string(root.join("office_hover.toml")).unwrap();
    text = text.replace("[camera]\n", &format!("[camera]\n{camera}\n"));
    text.push_str(faults);
    scenes::load_str(&text, &root.join("office_faults.toml")).unwrap_or_else(|e| panic!("{e}"))
}

struct Cam {
    scene: scenes::Scenario,
    world: World,
    r: Renderer,
}

impl Cam {
    fn new(scene: scenes::Scenario) -> Cam {
        let world = World::from_scenario(&scene);
        let r = Renderer::new(gpu(), &world, &scene.camera, RenderOptions::default()).unwrap();
        Cam { scene, world, r }
    }

    /// The frame captured at `t` with the body at `body(t)`, under the faults in force then
    /// (sub-frames over the exposure when blur is on, as the loop renders them).
    fn frame(&mut self, t: f64, body: impl Fn(f64) -> Isometry3<f64>) -> Vec<u8> {
        let c = Conditions::at(&self.scene, &self.world, t);
        let model = *self.r.camera();
        let poses: Vec<_> = c
            .subframe_times(t, self.scene.camera.blur_samples)
            .into_iter()
            .map(|ts| model.world_from_camera(&body(ts)))
            .collect();
        let req = FrameRequest {
            poses: &poses,
            lights: &c.lights,
            exposure_scale: c.exposure_scale,
            plain_surfaces: &c.plain_surfaces,
            frame_index: 0,
        };
        self.r.render(&req).unwrap().gray.to_vec()
    }
}

fn still(_t: f64) -> Isometry3<f64> {
    level_body([0.0, 0.0, 1.2], 0.0)
}

fn mean(img: &[u8]) -> f64 {
    img.iter().map(|&v| v as f64).sum::<f64>() / img.len() as f64
}

/// Mean absolute difference between horizontal neighbours: texture seen along image rows.
fn row_gradient(img: &[u8]) -> f64 {
    let s: f64 = img
        .chunks(640)
        .flat_map(|row| row.windows(2).map(|p| (p[1] as f64 - p[0] as f64).abs()))
        .sum();
    s / (639.0 * 480.0)
}

const NO_NOISE: &str = "noise = { read = 0.0, shot = 0.0 }";

#[test]
fn light_faults_darken_the_frames_only_while_in_force() {
    let s = office_with(
        r#"
[[faults]]
kind = "lights_off"
at = 2.0
duration = 1.0
[[faults]]
kind = "lights_dim"
at = 4.0
duration = 1.0
factor = 0.3
[[faults]]
kind = "lights_flicker"
at = 6.0
duration = 1.0
frequency = 2.0
depth = 0.9
"#,
        NO_NOISE,
    );
    let mut c = Cam::new(s);
    let lit = mean(&c.frame(1.0, still));
    let off = mean(&c.frame(2.5, still));
    let dim = mean(&c.frame(4.5, still));
    let after = mean(&c.frame(5.5, still));
    // Flicker at 2 Hz: full light at its start, deepest dip a quarter second later.
    let peak = mean(&c.frame(6.0, still));
    let trough = mean(&c.frame(6.25, still));
    eprintln!(
        "mean level: lit {lit:.1}, off {off:.2}, dim {dim:.1}, after {after:.1}, flicker {peak:.1}/{trough:.1}"
    );
    assert!(lit > 40.0, "lit office {lit}");
    assert!(off < 3.0, "lights off {off}");
    // Lamps at 30 %; the ambient share of the light stays.
    assert!(
        dim < 0.9 * lit && dim > off + 5.0,
        "dimmed {dim} vs lit {lit}"
    );
    assert_eq!(after, lit, "the light comes back when the fault ends");
    assert_eq!(peak, lit, "flicker starts at full light");
    assert!(trough < 0.8 * peak, "flicker dip {trough} vs {peak}");
}

#[test]
fn an_exposure_jump_brightens_the_frames_while_in_force() {
    let s = office_with(
        "\n[[faults]]\nkind = \"exposure_jump\"\nat = 2.0\nduration = 1.0\nfactor = 2.0\n",
        NO_NOISE,
    );
    let mut c = Cam::new(s);
    let before = mean(&c.frame(1.0, still));
    let during = mean(&c.frame(2.5, still));
    let after = mean(&c.frame(3.5, still));
    eprintln!("mean level: before {before:.1}, during {during:.1}, after {after:.1}");
    // Twice the gain, less what saturates at 255.
    assert!(during > 1.6 * before, "{before} → {during}");
    assert_eq!(after, before);
}

#[test]
fn a_blur_burst_smears_a_moving_camera_only_while_in_force() {
    let s = office_with(
        "\n[[faults]]\nkind = \"blur_burst\"\nat = 2.0\nduration = 1.0\nexposure = 0.03\n",
        &format!("{NO_NOISE}\nblur_samples = 8"),
    );
    let mut c = Cam::new(s);
    // Flying north (sideways to the east-facing camera) at 6 m/s, at y = -0.5 at capture:
    // 18 cm over a 30 ms exposure.
    let fast = |capture: f64| move |t: f64| level_body([0.0, -0.5 + 6.0 * (t - capture), 1.2], 0.0);
    let sharp = row_gradient(&c.frame(1.5, fast(1.5)));
    let blurred = row_gradient(&c.frame(2.5, fast(2.5)));
    eprintln!("row gradient: sharp {sharp:.2}, blurred {blurred:.2}");
    assert!(blurred < 0.7 * sharp, "sharp {sharp}, blurred {blurred}");
    assert_eq!(
        row_gradient(&c.frame(3.5, fast(3.5))),
        sharp,
        "sharp again after it"
    );
}

#[test]
fn a_plain_surface_fault_wipes_the_texture_of_its_target_while_in_force() {
    let s = office_with(
        "\n[[faults]]\nkind = \"plain_surface\"\nat = 2.0\nduration = 1.0\ntarget = \"office\"\n",
        NO_NOISE,
    );
    let mut c = Cam::new(s);
    // Facing the west brick wall (the crates and the desk are elsewhere).
    let west = |_t: f64| level_body([1.0, -0.5, 1.5], std::f64::consts::PI);
    let textured = row_gradient(&c.frame(1.0, west));
    let plain = row_gradient(&c.frame(2.5, west));
    let back = row_gradient(&c.frame(3.5, west));
    eprintln!("row gradient: textured {textured:.2}, plain {plain:.2}");
    assert!(plain < 0.2 * textured, "textured {textured}, plain {plain}");
    assert_eq!(back, textured);
}
