//! The scenario format v1: what a scene file may say, with the defaults a key takes when it is
//! left out. Units are SI (metres, seconds, hertz, newtons) unless a key ends in `_deg`.
//! World coordinates are ENU (x east, y north, z up), z = 0 on the floor.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Linear RGB, each channel in 0..=1.
pub type Rgb = [f32; 3];

/// One scene: a world, a vehicle with its sensors, a mission, faults, and what counts as a pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short identifier: lowercase letters, digits, `_` and `-` (names output folders).
    pub name: String,
    /// What the scene reproduces and what the right outcome is.
    #[serde(default)]
    pub description: String,
    /// Seed for every random number of the run (textures, sensor noise, link faults).
    #[serde(default)]
    pub seed: u64,
    /// Length of the run in simulated seconds.
    pub duration: f64,
    /// Named materials, referred to by walls, floors, boxes and pillars.
    #[serde(default)]
    pub materials: BTreeMap<String, Material>,
    pub world: World,
    #[serde(default)]
    pub vehicle: Vehicle,
    #[serde(default)]
    pub camera: Camera,
    #[serde(default)]
    pub imu: Imu,
    /// A downward rangefinder; absent means the vehicle has none.
    #[serde(default)]
    pub rangefinder: Option<Rangefinder>,
    #[serde(default)]
    pub vo: VoSettings,
    #[serde(default)]
    pub link: Link,
    /// The flight, step by step; a step without `at` starts when the previous one ends.
    pub mission: Vec<MissionStep>,
    /// Things that go wrong, each at its time.
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// What the run must achieve to pass.
    #[serde(default)]
    pub pass: PassCriteria,
    /// The file it was loaded from (anchors relative asset paths).
    #[serde(skip)]
    #[schemars(skip)]
    pub source: Option<std::path::PathBuf>,
}

/// How a surface looks. Procedural kinds are generated from the scene seed, deterministically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Material {
    /// Textureless: one colour (still lit, so it shows soft light gradients).
    Plain { color: Rgb },
    /// Two-colour checkerboard with squares of `square` metres.
    Checker {
        color_a: Rgb,
        color_b: Rgb,
        square: f32,
    },
    /// Value noise around `color`, features of about `scale` metres, `contrast` 0..=1.
    Noise {
        color: Rgb,
        contrast: f32,
        scale: f32,
    },
    /// Running-bond brick: bricks of `brick_size` [width, height] metres, mortar joints `mortar` wide.
    Brick {
        brick_color: Rgb,
        mortar_color: Rgb,
        brick_size: [f32; 2],
        mortar: f32,
    },
    /// Wood grain around `color`, rings about `grain` metres apart.
    Wood { color: Rgb, grain: f32 },
    /// An image file (PNG/JPEG, sRGB), relative to the scene file or `scenes/assets/`: tiled
    /// every `size` [width, height] metres (a photographed surface), or with `fit = "face"`
    /// stretched once over each face of the solid (a poster, a sign; `size` is then the
    /// solid's).
    Image {
        path: String,
        #[serde(default)]
        size: Option<[f32; 2]>,
        #[serde(default)]
        fit: ImageFit,
    },
}

/// How an image material covers a surface.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ImageFit {
    /// Repeated every `size` metres, aligned to the world axes, as the procedural kinds are.
    #[default]
    Tile,
    /// Once over each face, edge to edge, upright on walls (the image's top up), seen from
    /// outside as printed: a poster is a thin box with this material.
    Face,
}

impl Material {
    /// An image stretched once over each face (`fit = "face"`): its mesh coordinates run
    /// 0..1 per face and it is sampled clamped, not repeated.
    pub fn fits_faces(&self) -> bool {
        matches!(
            self,
            Material::Image {
                fit: ImageFit::Face,
                ..
            }
        )
    }
}

/// The indoor world: rooms and corridors (boxes of walls), obstacles and lights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// Ceiling height of rooms and corridors that do not give their own `height`.
    #[serde(default = "default_ceiling")]
    pub ceiling_height: f32,
    #[serde(default)]
    pub rooms: Vec<Room>,
    #[serde(default)]
    pub corridors: Vec<Corridor>,
    #[serde(default)]
    pub boxes: Vec<BoxObstacle>,
    #[serde(default)]
    pub pillars: Vec<Pillar>,
    #[serde(default)]
    pub ambient: Ambient,
    #[serde(default)]
    pub lights: Vec<Light>,
}

/// An axis-aligned room: floor, ceiling and four walls, seen from inside.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Room {
    /// Optional name, for faults that target its surfaces.
    #[serde(default)]
    pub name: Option<String>,
    /// Centre of the floor, [x, y].
    pub center: [f32; 2],
    /// Inner size, [x, y].
    pub size: [f32; 2],
    /// Ceiling height; defaults to `world.ceiling_height`.
    #[serde(default)]
    pub height: Option<f32>,
    pub walls: String,
    pub floor: String,
    pub ceiling: String,
}

/// A straight corridor from `from` to `to` (floor centre line), open at both ends, so
/// corridors join rooms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Corridor {
    #[serde(default)]
    pub name: Option<String>,
    pub from: [f32; 2],
    pub to: [f32; 2],
    pub width: f32,
    #[serde(default)]
    pub height: Option<f32>,
    pub walls: String,
    pub floor: String,
    pub ceiling: String,
}

/// A box standing on the floor (or at `z` above it): furniture, crates, shelves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BoxObstacle {
    #[serde(default)]
    pub name: Option<String>,
    /// Centre of its base, [x, y, z].
    pub position: [f32; 3],
    /// [x, y, z] extent before rotation.
    pub size: [f32; 3],
    #[serde(default)]
    pub yaw_deg: f32,
    pub material: String,
}

/// A vertical cylinder from the floor to `height` (default: the ceiling).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pillar {
    #[serde(default)]
    pub name: Option<String>,
    pub center: [f32; 2],
    pub radius: f32,
    #[serde(default)]
    pub height: Option<f32>,
    pub material: String,
}

/// Light that reaches every surface equally (bounced light, windows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Ambient {
    /// Irradiance as a fraction of "fully lit" (1.0 saturates a white surface at gain 1).
    #[serde(default = "default_ambient")]
    pub intensity: f32,
    #[serde(default = "white")]
    pub color: Rgb,
}

impl Default for Ambient {
    fn default() -> Self {
        Self {
            intensity: default_ambient(),
            color: white(),
        }
    }
}

/// A light source with inverse-square falloff, reaching zero at `range`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Light {
    Point {
        #[serde(default)]
        name: Option<String>,
        position: [f32; 3],
        /// Irradiance at 1 m, in the units of `ambient.intensity`.
        intensity: f32,
        #[serde(default = "white")]
        color: Rgb,
        range: f32,
    },
    Spot {
        #[serde(default)]
        name: Option<String>,
        position: [f32; 3],
        /// Where it points (need not be unit length).
        direction: [f32; 3],
        /// Half-angle of the cone.
        cone_deg: f32,
        intensity: f32,
        #[serde(default = "white")]
        color: Rgb,
        range: f32,
    },
}

impl Light {
    pub fn name(&self) -> Option<&str> {
        match self {
            Light::Point { name, .. } | Light::Spot { name, .. } => name.as_deref(),
        }
    }
    pub fn position(&self) -> [f32; 3] {
        match self {
            Light::Point { position, .. } | Light::Spot { position, .. } => *position,
        }
    }
}

/// The airframe: a named preset, any of whose values may be overridden.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// `x250` (0.9 kg, 5-inch racer class) or `x450` (1.6 kg, camera quad). Default `x250`.
    #[serde(default)]
    pub preset: Option<String>,
    /// Take-off mass, kg.
    #[serde(default)]
    pub mass: Option<f32>,
    /// Centre to motor axis, m.
    #[serde(default)]
    pub arm_length: Option<f32>,
    /// Thrust of one motor at full throttle, N.
    #[serde(default)]
    pub max_thrust: Option<f32>,
    /// Yaw torque per newton of thrust, m (propeller drag).
    #[serde(default)]
    pub torque_per_thrust: Option<f32>,
    /// First-order lag of rotor speed, s.
    #[serde(default)]
    pub motor_time_constant: Option<f32>,
    /// Thrust curve, as ArduPilot's MOT_THST_EXPO (0 linear .. 1 quadratic).
    #[serde(default)]
    pub thrust_expo: Option<f32>,
    /// Linear drag, N per m/s.
    #[serde(default)]
    pub drag_linear: Option<f32>,
    /// Rotational drag, N·m per rad/s.
    #[serde(default)]
    pub drag_angular: Option<f32>,
}

/// Every vehicle value, resolved from the preset and the overrides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VehicleParams {
    pub mass: f32,
    pub arm_length: f32,
    pub max_thrust: f32,
    pub torque_per_thrust: f32,
    pub motor_time_constant: f32,
    pub thrust_expo: f32,
    pub drag_linear: f32,
    pub drag_angular: f32,
}

/// The presets `vehicle.preset` accepts.
pub const VEHICLE_PRESETS: &[(&str, VehicleParams)] = &[
    (
        "x250",
        VehicleParams {
            mass: 0.9,
            arm_length: 0.125,
            max_thrust: 6.0,
            torque_per_thrust: 0.016,
            motor_time_constant: 0.03,
            thrust_expo: 0.65,
            drag_linear: 0.12,
            drag_angular: 0.004,
        },
    ),
    (
        "x450",
        VehicleParams {
            mass: 1.6,
            arm_length: 0.225,
            max_thrust: 9.0,
            torque_per_thrust: 0.02,
            motor_time_constant: 0.05,
            thrust_expo: 0.65,
            drag_linear: 0.25,
            drag_angular: 0.01,
        },
    ),
];

impl Vehicle {
    /// The preset this vehicle starts from, `None` if its name is unknown.
    pub fn resolve(&self) -> Option<VehicleParams> {
        let name = self.preset.as_deref().unwrap_or("x250");
        let base = VEHICLE_PRESETS.iter().find(|(n, _)| *n == name)?.1;
        Some(VehicleParams {
            mass: self.mass.unwrap_or(base.mass),
            arm_length: self.arm_length.unwrap_or(base.arm_length),
            max_thrust: self.max_thrust.unwrap_or(base.max_thrust),
            torque_per_thrust: self.torque_per_thrust.unwrap_or(base.torque_per_thrust),
            motor_time_constant: self.motor_time_constant.unwrap_or(base.motor_time_constant),
            thrust_expo: self.thrust_expo.unwrap_or(base.thrust_expo),
            drag_linear: self.drag_linear.unwrap_or(base.drag_linear),
            drag_angular: self.drag_angular.unwrap_or(base.drag_angular),
        })
    }
}

/// Where the camera looks from the body (body frame: x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Mount {
    /// `"forward"` or `"down"`.
    Named(NamedMount),
    /// Explicit angles of the optical axis from forward: `{ roll_deg, pitch_deg, yaw_deg }`,
    /// pitch positive looking down.
    Angles(MountAngles),
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum NamedMount {
    Forward,
    Down,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MountAngles {
    #[serde(default)]
    pub roll_deg: f32,
    #[serde(default)]
    pub pitch_deg: f32,
    #[serde(default)]
    pub yaw_deg: f32,
}

impl Mount {
    /// Roll, pitch (down positive) and yaw of the optical axis from body forward, radians.
    pub fn angles_rad(&self) -> [f32; 3] {
        match self {
            Mount::Named(NamedMount::Forward) => [0.0, 0.0, 0.0],
            Mount::Named(NamedMount::Down) => [0.0, std::f32::consts::FRAC_PI_2, 0.0],
            Mount::Angles(a) => [
                a.roll_deg.to_radians(),
                a.pitch_deg.to_radians(),
                a.yaw_deg.to_radians(),
            ],
        }
    }
}

// Hand-written so that a bad mount says what is valid, which an untagged enum cannot.
impl<'de> Deserialize<'de> for Mount {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Mount;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(r#""forward", "down" or { roll_deg, pitch_deg, yaw_deg }"#)
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Mount, E> {
                match s {
                    "forward" => Ok(Mount::Named(NamedMount::Forward)),
                    "down" => Ok(Mount::Named(NamedMount::Down)),
                    other => Err(E::custom(format!(
                        "unknown mount `{other}`, expected \"forward\", \"down\" or {{ roll_deg, pitch_deg, yaw_deg }}"
                    ))),
                }
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<Mount, A::Error> {
                MountAngles::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(Mount::Angles)
            }
        }
        d.deserialize_any(V)
    }
}

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

/// Sensor noise: Gaussian read noise plus shot noise that grows with the signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraNoise {
    /// Standard deviation of read noise, in 8-bit levels.
    #[serde(default = "default_read_noise")]
    pub read: f32,
    /// Shot noise: standard deviation = sqrt(shot · level), in 8-bit levels.
    #[serde(default = "default_shot_noise")]
    pub shot: f32,
}

impl Default for CameraNoise {
    fn default() -> Self {
        Self {
            read: default_read_noise(),
            shot: default_shot_noise(),
        }
    }
}

/// The VO camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    #[serde(default = "default_mount")]
    pub mount: Mount,
    /// Position of the optical centre in the body frame (x forward, y left, z up).
    #[serde(default = "default_camera_offset")]
    pub offset: [f32; 3],
    /// [width, height] in pixels.
    #[serde(default = "default_resolution")]
    pub resolution: [u32; 2],
    /// Horizontal field of view; ignored when `intrinsics` is given.
    #[serde(default)]
    pub fov_deg: Option<f32>,
    #[serde(default)]
    pub intrinsics: Option<Intrinsics>,
    /// Brown–Conrady [k1, k2, p1, p2].
    #[serde(default)]
    pub distortion: [f32; 4],
    /// Frames per second.
    #[serde(default = "default_camera_rate")]
    pub rate: f32,
    /// Exposure time, s (also the motion-blur window).
    #[serde(default = "default_exposure")]
    pub exposure: f32,
    /// Sensor gain: image level = irradiance · gain, saturating at 255.
    #[serde(default = "one")]
    pub gain: f32,
    #[serde(default)]
    pub noise: CameraNoise,
    /// Average sub-frame renders over the exposure.
    #[serde(default)]
    pub motion_blur: bool,
    #[serde(default = "default_blur_samples")]
    pub blur_samples: u32,
}

impl Default for Camera {
    fn default() -> Self {
        toml::from_str("").expect("camera defaults")
    }
}

impl Camera {
    pub const DEFAULT_FOV_DEG: f32 = 90.0;

    /// Intrinsics, from `intrinsics` or from the horizontal field of view (square pixels,
    /// principal point at the image centre).
    pub fn intrinsics(&self) -> Intrinsics {
        if let Some(k) = self.intrinsics {
            return k;
        }
        let [w, h] = self.resolution.map(|v| v as f32);
        let fov = self.fov_deg.unwrap_or(Self::DEFAULT_FOV_DEG).to_radians();
        let f = 0.5 * w / (0.5 * fov).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: 0.5 * w,
            cy: 0.5 * h,
        }
    }
}

/// IMU noise (continuous-time densities, as Kalibr and OpenVINS state them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Imu {
    /// rad/s/√Hz
    #[serde(default = "default_gyro_noise")]
    pub gyro_noise_density: f32,
    /// rad/s²/√Hz
    #[serde(default = "default_gyro_walk")]
    pub gyro_bias_walk: f32,
    /// m/s²/√Hz
    #[serde(default = "default_accel_noise")]
    pub accel_noise_density: f32,
    /// m/s³/√Hz
    #[serde(default = "default_accel_walk")]
    pub accel_bias_walk: f32,
}

impl Default for Imu {
    fn default() -> Self {
        toml::from_str("").expect("imu defaults")
    }
}

/// A downward-looking rangefinder (lidar or sonar) measuring distance to what is below.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Rangefinder {
    #[serde(default = "default_range_min")]
    pub min_range: f32,
    #[serde(default = "default_range_max")]
    pub max_range: f32,
    /// Standard deviation, m.
    #[serde(default = "default_range_noise")]
    pub noise: f32,
    /// Readings per second.
    #[serde(default = "default_range_rate")]
    pub rate: f32,
}

/// The VO under test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct VoSettings {
    /// `klt` (default) or `orb`.
    #[serde(default = "default_frontend")]
    pub frontend: Frontend,
    /// Features kept per frame.
    #[serde(default = "default_max_features")]
    pub max_features: u32,
    /// Processing latency from capture to estimate, s (modelled, deterministic).
    #[serde(default = "default_vo_latency")]
    pub latency: f32,
    /// Use the rangefinder for metric scale (when the vehicle has one).
    #[serde(default = "yes")]
    pub use_rangefinder: bool,
    /// Use the IMU (gyro for rotation priors, accelerometer for scale).
    #[serde(default = "yes")]
    pub use_imu: bool,
    /// Least parallax for triangulating a map point, degrees (left out: the VO's default).
    /// Lower makes maps sooner from little motion; higher makes them better: the points a
    /// low gate keeps are biased near, and a young map's scale then moves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub triangulation_parallax: Option<f32>,
    /// Keyframes in the local bundle adjustment's window (left out: the VO's default, 5; 0
    /// turns it off). More hold a map's scale longer at more cost per keyframe.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub local_ba_keyframes: Option<u32>,
}

impl Default for VoSettings {
    fn default() -> Self {
        toml::from_str("").expect("vo defaults")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Frontend {
    Klt,
    Orb,
}

/// The MAVLink link from the companion computer to the flight controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Which external-navigation messages carry the estimate.
    #[serde(default = "default_nav_message")]
    pub message: NavMessage,
    /// Estimates per second sent (ArduPilot's EKF takes at most 50).
    #[serde(default = "default_link_rate")]
    pub rate: f32,
    /// Transport latency, s.
    #[serde(default)]
    pub latency: f32,
}

impl Default for Link {
    fn default() -> Self {
        toml::from_str("").expect("link defaults")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum NavMessage {
    /// VISION_POSITION_ESTIMATE + VISION_SPEED_ESTIMATE.
    VisionPosition,
    /// ODOMETRY (frame LOCAL_FRD, child BODY_FRD, with quality).
    Odometry,
}

/// One step of the flight. Without `at`, a step starts when the previous one ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "action", rename_all = "snake_case", deny_unknown_fields)]
pub enum MissionStep {
    /// Climb to `altitude` above the floor and hold there.
    Takeoff {
        altitude: f32,
        #[serde(default)]
        at: Option<f64>,
    },
    /// Hold position for `duration`: the phase whose drift the bench measures.
    Hold {
        duration: f64,
        #[serde(default)]
        at: Option<f64>,
    },
    /// Fly to `position` [x, y, z] at up to `speed`.
    Goto {
        position: [f32; 3],
        #[serde(default = "default_speed")]
        speed: f32,
        #[serde(default)]
        at: Option<f64>,
    },
    /// Turn in place to heading `yaw_deg` (ENU: 0 = east, 90 = north) at `rate_deg` per second.
    Yaw {
        yaw_deg: f32,
        #[serde(default = "default_yaw_rate")]
        rate_deg: f32,
        #[serde(default)]
        at: Option<f64>,
    },
    /// Descend and disarm.
    Land {
        #[serde(default)]
        at: Option<f64>,
    },
}

impl MissionStep {
    pub fn at(&self) -> Option<f64> {
        match self {
            MissionStep::Takeoff { at, .. }
            | MissionStep::Hold { at, .. }
            | MissionStep::Goto { at, .. }
            | MissionStep::Yaw { at, .. }
            | MissionStep::Land { at } => *at,
        }
    }
}

/// Something that goes wrong, from `at` for `duration` seconds (absent: until the end).
/// Every kind carries `at` and `duration`; [`Fault::at`] and [`Fault::duration`] read them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// Lights go out (all, or those named in `lights`); ambient drops to `ambient` of itself.
    LightsOff {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        lights: Vec<String>,
        #[serde(default)]
        ambient: f32,
    },
    /// Lights (all, or those named) dim to `factor` of their intensity.
    LightsDim {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        factor: f32,
        #[serde(default)]
        lights: Vec<String>,
    },
    /// Lights flicker at `frequency` Hz, dipping to `1 - depth` of their intensity.
    LightsFlicker {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        frequency: f32,
        depth: f32,
        #[serde(default)]
        lights: Vec<String>,
    },
    /// The camera delivers black frames.
    CameraBlackout {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
    },
    /// The camera repeats the last frame.
    CameraFreeze {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
    },
    /// Exposure multiplies by `factor` (an auto-exposure jump).
    ExposureJump {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        factor: f32,
    },
    /// Motion blur over an `exposure`-second window.
    BlurBurst {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        exposure: f32,
    },
    /// The named surface (a room, corridor, box or pillar) loses its texture: plain `color`.
    PlainSurface {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        target: String,
        #[serde(default = "light_grey")]
        color: Rgb,
    },
    /// Steady wind, [x, y, z] m/s.
    Wind {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        velocity: [f32; 3],
    },
    /// A gust rising to `velocity` and back (1 − cos profile over its duration).
    Gust {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        velocity: [f32; 3],
    },
    /// MAVLink messages to the flight controller arrive `latency` ± `jitter` s late.
    LinkLatency {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        latency: f32,
        #[serde(default)]
        jitter: f32,
    },
    /// Each MAVLink message to the flight controller is lost with `probability`.
    LinkLoss {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        probability: f32,
    },
    /// No MAVLink message reaches the flight controller.
    LinkBlackout {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
    },
    /// IMU biases step by `gyro` (rad/s) and `accel` (m/s²), body frame.
    ImuBiasStep {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default)]
        gyro: [f32; 3],
        #[serde(default)]
        accel: [f32; 3],
    },
    /// The rangefinder returns nothing.
    RangefinderDropout {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
    },
    /// The VO is told a wrong calibration: focal length × `focal_scale`, and no distortion
    /// when `ignore_distortion`.
    Miscalibration {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        #[serde(default = "one")]
        focal_scale: f32,
        #[serde(default)]
        ignore_distortion: bool,
    },
    /// The camera runs at `rate` frames per second.
    LowFrameRate {
        at: f64,
        #[serde(default)]
        duration: Option<f64>,
        rate: f32,
    },
}

/// Every fault kind, as written after `kind =`.
pub const FAULT_KINDS: &[&str] = &[
    "lights_off",
    "lights_dim",
    "lights_flicker",
    "camera_blackout",
    "camera_freeze",
    "exposure_jump",
    "blur_burst",
    "plain_surface",
    "wind",
    "gust",
    "link_latency",
    "link_loss",
    "link_blackout",
    "imu_bias_step",
    "rangefinder_dropout",
    "miscalibration",
    "low_frame_rate",
];

impl Fault {
    fn window(&self) -> (f64, Option<f64>) {
        use Fault::*;
        match self {
            LightsOff { at, duration, .. }
            | LightsDim { at, duration, .. }
            | LightsFlicker { at, duration, .. }
            | CameraBlackout { at, duration }
            | CameraFreeze { at, duration }
            | ExposureJump { at, duration, .. }
            | BlurBurst { at, duration, .. }
            | PlainSurface { at, duration, .. }
            | Wind { at, duration, .. }
            | Gust { at, duration, .. }
            | LinkLatency { at, duration, .. }
            | LinkLoss { at, duration, .. }
            | LinkBlackout { at, duration }
            | ImuBiasStep { at, duration, .. }
            | RangefinderDropout { at, duration }
            | Miscalibration { at, duration, .. }
            | LowFrameRate { at, duration, .. } => (*at, *duration),
        }
    }
    /// Start time, s.
    pub fn at(&self) -> f64 {
        self.window().0
    }
    /// Length, s; `None` lasts until the end of the run.
    pub fn duration(&self) -> Option<f64> {
        self.window().1
    }
    /// Whether the fault is in force at sim time `t` seconds.
    pub fn active_at(&self, t: f64) -> bool {
        let (at, d) = self.window();
        t >= at && d.is_none_or(|d| t < at + d)
    }
    /// The `kind` as written in scene files.
    pub fn kind(&self) -> &'static str {
        let v = serde_json::to_value(self).expect("fault serialises");
        let k = v["kind"].as_str().unwrap_or_default().to_owned();
        FAULT_KINDS
            .iter()
            .find(|n| **n == k)
            .copied()
            .unwrap_or("unknown")
    }
}

/// Pass criteria; a criterion left out is not checked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PassCriteria {
    /// Horizontal hold drift, RMS over hold phases, m.
    #[serde(default)]
    pub hold_drift_rms: Option<f64>,
    /// Horizontal hold drift, maximum, m.
    #[serde(default)]
    pub hold_drift_max: Option<f64>,
    /// Vertical hold error, RMS, m.
    #[serde(default)]
    pub vertical_rms: Option<f64>,
    /// VO absolute trajectory error (aligned), RMS, m.
    #[serde(default)]
    pub vo_ate_rmse: Option<f64>,
    /// Fraction of frames the VO tracked, 0..=1.
    #[serde(default)]
    pub min_tracked_fraction: Option<f64>,
    /// Most VO resets allowed.
    #[serde(default)]
    pub max_vo_resets: Option<u32>,
    /// After a fault that blinds the VO, it must report the loss within this many seconds.
    #[serde(default)]
    pub max_loss_detect_time: Option<f64>,
    /// The drone must end on the ground, disarmed (a failsafe landing counts; so does never
    /// taking off where `must_fly` is false).
    #[serde(default)]
    pub must_land: bool,
    /// The flight controller must arm and fly. False where refusing to take off is the safe
    /// outcome: a VO that sees nothing on the ground must not let the drone arm.
    #[serde(default = "yes")]
    pub must_fly: bool,
    /// The drone must never touch a wall, box or pillar.
    #[serde(default = "yes")]
    pub no_collision: bool,
    /// The flight controller may fail safe (land on losing its navigation). False by default:
    /// a flight whose nav failed part-way did not fly its mission, whatever its other figures.
    /// True where failing safe is the right outcome (a camera that dies, the lights going out).
    #[serde(default)]
    pub allow_failsafe: bool,
    /// Farthest the drone may truly be from a goto's end when the mission moves on (it moves
    /// on when the drone is there, or a few seconds after the set-point arrived), m.
    #[serde(default)]
    pub max_waypoint_miss: Option<f64>,
}

/// A scene without `[pass]` has the defaults of an empty one: no collision, and it must fly.
impl Default for PassCriteria {
    fn default() -> PassCriteria {
        PassCriteria {
            hold_drift_rms: None,
            hold_drift_max: None,
            vertical_rms: None,
            vo_ate_rmse: None,
            min_tracked_fraction: None,
            max_vo_resets: None,
            max_loss_detect_time: None,
            must_land: false,
            must_fly: true,
            no_collision: true,
            allow_failsafe: false,
            max_waypoint_miss: None,
        }
    }
}

fn light_grey() -> Rgb {
    [0.8; 3]
}
fn default_ceiling() -> f32 {
    3.0
}
fn default_ambient() -> f32 {
    0.25
}
fn white() -> Rgb {
    [1.0; 3]
}
fn one() -> f32 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_mount() -> Mount {
    Mount::Named(NamedMount::Forward)
}
fn default_camera_offset() -> [f32; 3] {
    [0.08, 0.0, 0.02]
}
fn default_resolution() -> [u32; 2] {
    [640, 480]
}
fn default_camera_rate() -> f32 {
    30.0
}
fn default_exposure() -> f32 {
    0.005
}
fn default_blur_samples() -> u32 {
    4
}
fn default_read_noise() -> f32 {
    1.5
}
fn default_shot_noise() -> f32 {
    0.05
}
fn default_gyro_noise() -> f32 {
    1.7e-4
}
fn default_gyro_walk() -> f32 {
    2.0e-5
}
fn default_accel_noise() -> f32 {
    2.0e-3
}
fn default_accel_walk() -> f32 {
    3.0e-3
}
fn default_range_min() -> f32 {
    0.05
}
fn default_range_max() -> f32 {
    8.0
}
fn default_range_noise() -> f32 {
    0.01
}
fn default_range_rate() -> f32 {
    20.0
}
fn default_frontend() -> Frontend {
    Frontend::Klt
}
fn default_max_features() -> u32 {
    200
}
fn default_vo_latency() -> f32 {
    0.015
}
fn default_nav_message() -> NavMessage {
    NavMessage::VisionPosition
}
fn default_link_rate() -> f32 {
    30.0
}
fn default_speed() -> f32 {
    1.0
}
fn default_yaw_rate() -> f32 {
    45.0
}
