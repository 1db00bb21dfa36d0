//! The checks serde cannot make: sizes, ranges, references between keys, geometry (a light
//! inside no room, a waypoint inside a wall) and times (a fault after the end).

use std::path::Path;

use crate::load::KeyPath;
use crate::schema::*;

/// One validation problem at one key.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    pub path: KeyPath,
    pub message: String,
}

struct Checker<'a> {
    s: &'a Scenario,
    issues: Vec<Issue>,
}

fn root() -> KeyPath {
    KeyPath::default()
}

impl Checker<'_> {
    fn fail(&mut self, path: KeyPath, message: impl Into<String>) {
        self.issues.push(Issue {
            path,
            message: message.into(),
        });
    }
    fn positive(&mut self, path: KeyPath, v: f64) {
        if !(v > 0.0 && v.is_finite()) {
            self.fail(path, format!("must be a positive number, got {v}"));
        }
    }
    fn non_negative(&mut self, path: KeyPath, v: f64) {
        if !(v >= 0.0 && v.is_finite()) {
            self.fail(path, format!("must be zero or positive, got {v}"));
        }
    }
    fn in_range(&mut self, path: KeyPath, v: f64, lo: f64, hi: f64) {
        if !(lo..=hi).contains(&v) {
            self.fail(path, format!("must be within {lo}..={hi}, got {v}"));
        }
    }
    fn sizes(&mut self, path: KeyPath, v: &[f32]) {
        if let Some(bad) = v.iter().find(|x| !(**x > 0.0 && x.is_finite())) {
            self.fail(
                path,
                format!("every size must be positive, got {bad} in {v:?}"),
            );
        }
    }
    fn color(&mut self, path: KeyPath, c: &Rgb) {
        if c.iter().any(|x| !(0.0..=1.0).contains(x)) {
            self.fail(
                path,
                format!("colour channels must be within 0..=1 (linear RGB), got {c:?}"),
            );
        }
    }
    fn material(&mut self, path: KeyPath, name: &str) {
        if !self.s.materials.contains_key(name) {
            let valid: Vec<&str> = self.s.materials.keys().map(String::as_str).collect();
            let msg = if valid.is_empty() {
                format!(
                    "material `{name}` is not defined, and the scene defines no [materials.NAME]"
                )
            } else {
                format!(
                    "material `{name}` is not defined; defined materials: {}",
                    valid.join(", ")
                )
            };
            self.fail(path, msg);
        }
    }
}

/// Every problem with a deserialised scene; `base` is the scene file's folder (for assets).
pub fn validate(s: &Scenario, base: &Path) -> Vec<Issue> {
    let mut c = Checker { s, issues: vec![] };
    let r = root;

    if s.name.is_empty()
        || !s
            .name
            .chars()
            .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_' || ch == '-')
    {
        c.fail(
            r().key("name"),
            format!(
                "`{}` is not a valid name: use lowercase letters, digits, `_` and `-`",
                s.name
            ),
        );
    }
    c.positive(r().key("duration"), s.duration);
    if s.duration > 24.0 * 3600.0 {
        c.fail(r().key("duration"), "must be at most one day (86400 s)");
    }

    materials(&mut c, base);
    let before = c.issues.len();
    world(&mut c);
    // Containment checks below mean nothing while the rooms themselves are malformed.
    let spaces_ok = c.issues.len() == before;
    vehicle(&mut c);
    camera(&mut c);
    sensors(&mut c);
    mission(&mut c, spaces_ok);
    faults(&mut c);
    pass(&mut c);
    c.issues
}

fn materials(c: &mut Checker, base: &Path) {
    for (name, m) in &c.s.materials {
        let p = || root().key("materials").key(name);
        match m {
            Material::Plain { color } => c.color(p().key("color"), color),
            Material::Checker {
                color_a,
                color_b,
                square,
            } => {
                c.color(p().key("color_a"), color_a);
                c.color(p().key("color_b"), color_b);
                c.positive(p().key("square"), *square as f64);
            }
            Material::Noise {
                color,
                contrast,
                scale,
            } => {
                c.color(p().key("color"), color);
                c.in_range(p().key("contrast"), *contrast as f64, 0.0, 1.0);
                c.positive(p().key("scale"), *scale as f64);
            }
            Material::Brick {
                brick_color,
                mortar_color,
                brick_size,
                mortar,
            } => {
                c.color(p().key("brick_color"), brick_color);
                c.color(p().key("mortar_color"), mortar_color);
                c.sizes(p().key("brick_size"), brick_size);
                c.positive(p().key("mortar"), *mortar as f64);
            }
            Material::Wood { color, grain } => {
                c.color(p().key("color"), color);
                c.positive(p().key("grain"), *grain as f64);
            }
            Material::Image { path, size, fit } => {
                match (fit, size) {
                    (ImageFit::Tile, Some(size)) => c.sizes(p().key("size"), size),
                    (ImageFit::Tile, None) => c.fail(
                        p().key("size"),
                        "a tiled image needs `size = [width, height]` in metres (or \
                         `fit = \"face\"` to stretch it over each face)"
                            .to_string(),
                    ),
                    (ImageFit::Face, Some(_)) => c.fail(
                        p().key("size"),
                        "`size` has no meaning with `fit = \"face\"`: the image covers each \
                         face of the solid it is on; remove it, or tile with `fit = \"tile\"`"
                            .to_string(),
                    ),
                    (ImageFit::Face, None) => {}
                }
                if crate::resolve_asset(base, path).is_none() {
                    c.fail(
                        p().key("path"),
                        format!(
                            "image `{path}` not found next to the scene file nor in scenes/assets/"
                        ),
                    );
                }
            }
        }
    }
}

fn world(c: &mut Checker) {
    let w = &c.s.world;
    let p = || root().key("world");
    c.positive(p().key("ceiling_height"), w.ceiling_height as f64);
    if w.rooms.is_empty() && w.corridors.is_empty() {
        c.fail(
            p(),
            "the world needs at least one [[world.rooms]] or [[world.corridors]]",
        );
    }
    for (i, room) in w.rooms.iter().enumerate() {
        let q = || p().key("rooms").index(i);
        c.sizes(q().key("size"), &room.size);
        if let Some(h) = room.height {
            c.positive(q().key("height"), h as f64);
        }
        c.material(q().key("walls"), &room.walls);
        c.material(q().key("floor"), &room.floor);
        c.material(q().key("ceiling"), &room.ceiling);
    }
    for (i, cor) in w.corridors.iter().enumerate() {
        let q = || p().key("corridors").index(i);
        c.positive(q().key("width"), cor.width as f64);
        if cor.from == cor.to {
            c.fail(q().key("to"), "a corridor needs `to` different from `from`");
        }
        if let Some(h) = cor.height {
            c.positive(q().key("height"), h as f64);
        }
        c.material(q().key("walls"), &cor.walls);
        c.material(q().key("floor"), &cor.floor);
        c.material(q().key("ceiling"), &cor.ceiling);
    }
    let spaces_ok = w.rooms.iter().all(|r| r.size.iter().all(|v| *v > 0.0))
        && w.corridors.iter().all(|c| c.width > 0.0 && c.from != c.to);
    for (i, b) in w.boxes.iter().enumerate() {
        let q = || p().key("boxes").index(i);
        c.sizes(q().key("size"), &b.size);
        c.material(q().key("material"), &b.material);
        if spaces_ok
            && c.s
                .space_at([b.position[0], b.position[1], b.position[2] + 0.01])
                .is_none()
        {
            c.fail(q().key("position"), "the box stands in no room or corridor");
        }
    }
    for (i, pl) in w.pillars.iter().enumerate() {
        let q = || p().key("pillars").index(i);
        c.positive(q().key("radius"), pl.radius as f64);
        if let Some(h) = pl.height {
            c.positive(q().key("height"), h as f64);
        }
        c.material(q().key("material"), &pl.material);
        if spaces_ok && c.s.space_at([pl.center[0], pl.center[1], 0.01]).is_none() {
            c.fail(
                q().key("center"),
                "the pillar stands in no room or corridor",
            );
        }
    }
    c.non_negative(
        p().key("ambient").key("intensity"),
        w.ambient.intensity as f64,
    );
    c.color(p().key("ambient").key("color"), &w.ambient.color);
    for (i, l) in w.lights.iter().enumerate() {
        let q = || p().key("lights").index(i);
        let (intensity, color, range) = match l {
            Light::Point {
                intensity,
                color,
                range,
                ..
            } => (*intensity, color, *range),
            Light::Spot {
                intensity,
                color,
                range,
                direction,
                cone_deg,
                ..
            } => {
                if direction.iter().all(|d| *d == 0.0) {
                    c.fail(q().key("direction"), "must not be [0, 0, 0]");
                }
                if !(*cone_deg > 0.0 && *cone_deg < 90.0) {
                    c.fail(
                        q().key("cone_deg"),
                        format!("the half-angle must be within 0..90 degrees, got {cone_deg}"),
                    );
                }
                (*intensity, color, *range)
            }
        };
        c.non_negative(q().key("intensity"), intensity as f64);
        c.color(q().key("color"), color);
        c.positive(q().key("range"), range as f64);
        if spaces_ok && c.s.space_at(l.position()).is_none() {
            c.fail(
                q().key("position"),
                format!(
                    "light at {:?} is inside no room or corridor (below its ceiling)",
                    l.position()
                ),
            );
        }
    }
}

fn vehicle(c: &mut Checker) {
    let v = &c.s.vehicle;
    let p = || root().key("vehicle");
    let Some(params) = v.resolve() else {
        let valid: Vec<&str> = VEHICLE_PRESETS.iter().map(|(n, _)| *n).collect();
        c.fail(
            p().key("preset"),
            format!(
                "unknown preset `{}`; valid presets: {}",
                v.preset.as_deref().unwrap_or_default(),
                valid.join(", ")
            ),
        );
        return;
    };
    for (k, val) in [
        ("mass", params.mass),
        ("arm_length", params.arm_length),
        ("max_thrust", params.max_thrust),
        ("torque_per_thrust", params.torque_per_thrust),
        ("motor_time_constant", params.motor_time_constant),
    ] {
        c.positive(p().key(k), val as f64);
    }
    c.in_range(p().key("thrust_expo"), params.thrust_expo as f64, 0.0, 1.0);
    c.non_negative(p().key("drag_linear"), params.drag_linear as f64);
    c.non_negative(p().key("drag_angular"), params.drag_angular as f64);
    let twr = 4.0 * params.max_thrust / (params.mass * 9.81);
    if params.mass > 0.0 && twr < 1.3 {
        c.fail(
            p().key("max_thrust"),
            format!(
                "four motors of {} N lift {:.2}× the weight of {} kg; a multirotor needs at least 1.3× to hold position",
                params.max_thrust, twr, params.mass
            ),
        );
    }
}

fn camera(c: &mut Checker) {
    let cam = &c.s.camera;
    let p = || root().key("camera");
    let [w, h] = cam.resolution;
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        c.fail(
            p().key("resolution"),
            format!("width and height must be within 16..=4096 pixels, got [{w}, {h}]"),
        );
    }
    if let Some(fov) = cam.fov_deg {
        if !(fov > 0.0 && fov < 180.0) {
            c.fail(
                p().key("fov_deg"),
                format!("a pinhole camera's field of view must be within 0..180 degrees (exclusive), got {fov}"),
            );
        }
        if cam.intrinsics.is_some() {
            c.fail(
                p().key("fov_deg"),
                "give either `fov_deg` or `intrinsics`, not both",
            );
        }
    }
    if let Some(k) = cam.intrinsics {
        c.positive(p().key("intrinsics").key("fx"), k.fx as f64);
        c.positive(p().key("intrinsics").key("fy"), k.fy as f64);
        c.in_range(p().key("intrinsics").key("cx"), k.cx as f64, 0.0, w as f64);
        c.in_range(p().key("intrinsics").key("cy"), k.cy as f64, 0.0, h as f64);
    }
    if let Mount::Angles(a) = cam.mount {
        c.in_range(
            p().key("mount").key("pitch_deg"),
            a.pitch_deg as f64,
            -90.0,
            90.0,
        );
    }
    c.positive(p().key("rate"), cam.rate as f64);
    if cam.rate > 1000.0 {
        c.fail(
            p().key("rate"),
            format!("at most 1000 frames per second, got {}", cam.rate),
        );
    }
    c.positive(p().key("exposure"), cam.exposure as f64);
    if cam.rate > 0.0 && cam.exposure > 1.0 / cam.rate {
        c.fail(
            p().key("exposure"),
            format!(
                "exposure {} s is longer than the frame period 1/{} s",
                cam.exposure, cam.rate
            ),
        );
    }
    c.positive(p().key("gain"), cam.gain as f64);
    c.non_negative(p().key("noise").key("read"), cam.noise.read as f64);
    c.non_negative(p().key("noise").key("shot"), cam.noise.shot as f64);
    if !(1..=64).contains(&cam.blur_samples) {
        c.fail(
            p().key("blur_samples"),
            format!("must be within 1..=64, got {}", cam.blur_samples),
        );
    }
    if cam
        .distortion
        .iter()
        .any(|d| !d.is_finite() || d.abs() > 2.0)
    {
        c.fail(
            p().key("distortion"),
            format!(
                "coefficients must be finite and within ±2, got {:?}",
                cam.distortion
            ),
        );
    }
}

fn sensors(c: &mut Checker) {
    let imu = &c.s.imu;
    let p = || root().key("imu");
    c.non_negative(p().key("gyro_noise_density"), imu.gyro_noise_density as f64);
    c.non_negative(p().key("gyro_bias_walk"), imu.gyro_bias_walk as f64);
    c.non_negative(
        p().key("accel_noise_density"),
        imu.accel_noise_density as f64,
    );
    c.non_negative(p().key("accel_bias_walk"), imu.accel_bias_walk as f64);
    if let Some(rf) = &c.s.rangefinder {
        let p = || root().key("rangefinder");
        c.positive(p().key("min_range"), rf.min_range as f64);
        if rf.max_range <= rf.min_range {
            c.fail(
                p().key("max_range"),
                format!(
                    "must exceed min_range ({}), got {}",
                    rf.min_range, rf.max_range
                ),
            );
        }
        c.non_negative(p().key("noise"), rf.noise as f64);
        c.positive(p().key("rate"), rf.rate as f64);
    }
    let vo = &c.s.vo;
    if !(8..=5000).contains(&vo.max_features) {
        c.fail(
            root().key("vo").key("max_features"),
            format!("must be within 8..=5000, got {}", vo.max_features),
        );
    }
    c.in_range(root().key("vo").key("latency"), vo.latency as f64, 0.0, 1.0);
    if let Some(p) = vo.triangulation_parallax {
        c.in_range(
            root().key("vo").key("triangulation_parallax"),
            p as f64,
            0.05,
            10.0,
        );
    }
    if let Some(k) = vo.local_ba_keyframes
        && k != 0
        && !(3..=20).contains(&k)
    {
        c.fail(
            root().key("vo").key("local_ba_keyframes"),
            format!("must be 0 (no bundle adjustment) or within 3..=20, got {k}"),
        );
    }
    let link = &c.s.link;
    c.in_range(root().key("link").key("rate"), link.rate as f64, 0.1, 50.0);
    c.in_range(
        root().key("link").key("latency"),
        link.latency as f64,
        0.0,
        5.0,
    );
}

fn mission(c: &mut Checker, spaces_ok: bool) {
    let s = c.s;
    if s.mission.is_empty() {
        c.fail(
            root().key("mission"),
            "the mission needs at least one step, e.g. [[mission]] action = \"takeoff\"",
        );
        return;
    }
    let mut last_at = 0.0;
    for (i, step) in s.mission.iter().enumerate() {
        let p = || root().key("mission").index(i);
        if let Some(at) = step.at() {
            if !(0.0..s.duration).contains(&at) {
                c.fail(
                    p().key("at"),
                    format!("starts at {at} s, outside the run (0..{} s)", s.duration),
                );
            }
            if at < last_at {
                c.fail(
                    p().key("at"),
                    format!("starts at {at} s, before the previous step's start at {last_at} s"),
                );
            }
            last_at = at;
        }
        match step {
            MissionStep::Takeoff { altitude, .. } => {
                c.positive(p().key("altitude"), *altitude as f64);
                if let Some(ceil) = s.space_at([0.0, 0.0, 0.01]).map(|sp| sp.ceiling)
                    && *altitude > ceil - 0.2
                {
                    c.fail(
                            p().key("altitude"),
                            format!(
                                "{altitude} m is within 0.2 m of the {ceil} m ceiling above the take-off point"
                            ),
                        );
                }
                if i > 0 {
                    continue;
                }
                if spaces_ok && s.space_at([0.0, 0.0, 0.01]).is_none() {
                    c.fail(
                        p(),
                        "the drone takes off at the origin [0, 0], which is inside no room or corridor",
                    );
                }
            }
            MissionStep::Hold { duration, .. } => c.positive(p().key("duration"), *duration),
            MissionStep::Goto {
                position, speed, ..
            } => {
                c.positive(p().key("speed"), *speed as f64);
                match s.space_at(*position) {
                    None if !spaces_ok => {}
                    None => c.fail(
                        p().key("position"),
                        format!(
                            "{position:?} is inside no room or corridor (or above its ceiling)"
                        ),
                    ),
                    Some(sp) => {
                        if let Some(what) = s.obstacle_at(*position, 0.15) {
                            c.fail(
                                p().key("position"),
                                format!("{position:?} is inside or within 0.15 m of {what}"),
                            );
                        } else if sp.wall_distance < 0.15 {
                            c.fail(
                                p().key("position"),
                                format!("{position:?} is within 0.15 m of a wall"),
                            );
                        }
                    }
                }
            }
            MissionStep::Yaw { rate_deg, .. } => c.positive(p().key("rate_deg"), *rate_deg as f64),
            MissionStep::Land { .. } => {}
        }
    }
}

fn faults(c: &mut Checker) {
    let s = c.s;
    for (i, f) in s.faults.iter().enumerate() {
        let p = || root().key("faults").index(i);
        let at = f.at();
        if !(0.0..s.duration).contains(&at) {
            c.fail(
                p().key("at"),
                format!(
                    "{} starts at {at} s, outside the run (0..{} s)",
                    f.kind(),
                    s.duration
                ),
            );
        }
        if let Some(d) = f.duration() {
            c.positive(p().key("duration"), d);
            if at + d > s.duration + 1e-9 {
                c.fail(
                    p().key("duration"),
                    format!(
                        "{} ends at {} s, after the end of the run ({} s)",
                        f.kind(),
                        at + d,
                        s.duration
                    ),
                );
            }
        }
        let light_names = |c: &mut Checker, lights: &[String]| {
            for (j, n) in lights.iter().enumerate() {
                if !s.world.lights.iter().any(|l| l.name() == Some(n.as_str())) {
                    let valid: Vec<&str> = s.world.lights.iter().filter_map(|l| l.name()).collect();
                    c.fail(
                        p().key("lights").index(j),
                        format!(
                            "no light is named `{n}`; named lights: [{}]",
                            valid.join(", ")
                        ),
                    );
                }
            }
        };
        match f {
            Fault::LightsOff {
                lights, ambient, ..
            } => {
                light_names(c, lights);
                c.in_range(p().key("ambient"), *ambient as f64, 0.0, 1.0);
            }
            Fault::LightsDim { factor, lights, .. } => {
                light_names(c, lights);
                c.in_range(p().key("factor"), *factor as f64, 0.0, 1.0);
            }
            Fault::LightsFlicker {
                frequency,
                depth,
                lights,
                ..
            } => {
                light_names(c, lights);
                c.positive(p().key("frequency"), *frequency as f64);
                c.in_range(p().key("depth"), *depth as f64, 0.0, 1.0);
            }
            Fault::ExposureJump { factor, .. } => c.positive(p().key("factor"), *factor as f64),
            Fault::BlurBurst { exposure, .. } => {
                c.positive(p().key("exposure"), *exposure as f64);
                if *exposure > 1.0 / s.camera.rate {
                    c.fail(
                        p().key("exposure"),
                        format!("longer than the frame period 1/{} s", s.camera.rate),
                    );
                }
            }
            Fault::PlainSurface { target, color, .. } => {
                c.color(p().key("color"), color);
                let names = s.surface_names();
                if !names.iter().any(|n| n == target) {
                    c.fail(
                        p().key("target"),
                        format!(
                            "no room, corridor, box or pillar is named `{target}`; named: [{}]",
                            names.join(", ")
                        ),
                    );
                }
            }
            Fault::Gust { duration, .. } if duration.is_none() => {
                c.fail(
                    p(),
                    "a gust needs a `duration` (it rises and falls over it)",
                );
            }
            Fault::LinkLatency {
                latency, jitter, ..
            } => {
                c.in_range(p().key("latency"), *latency as f64, 0.0, 5.0);
                c.in_range(p().key("jitter"), *jitter as f64, 0.0, 5.0);
            }
            Fault::LinkLoss { probability, .. } => {
                c.in_range(p().key("probability"), *probability as f64, 0.0, 1.0);
            }
            Fault::Miscalibration { focal_scale, .. } => {
                c.in_range(p().key("focal_scale"), *focal_scale as f64, 0.5, 2.0);
            }
            Fault::LowFrameRate { rate, .. } => {
                c.positive(p().key("rate"), *rate as f64);
                if *rate > s.camera.rate {
                    c.fail(
                        p().key("rate"),
                        format!("{rate} is above the camera's own rate {}", s.camera.rate),
                    );
                }
            }
            _ => {}
        }
    }
}

fn pass(c: &mut Checker) {
    let pc = &c.s.pass;
    let p = || root().key("pass");
    for (k, v) in [
        ("hold_drift_rms", pc.hold_drift_rms),
        ("hold_drift_max", pc.hold_drift_max),
        ("vertical_rms", pc.vertical_rms),
        ("vo_ate_rmse", pc.vo_ate_rmse),
        ("max_loss_detect_time", pc.max_loss_detect_time),
        ("max_waypoint_miss", pc.max_waypoint_miss),
    ] {
        if let Some(v) = v {
            c.positive(p().key(k), v);
        }
    }
    if let Some(f) = pc.min_tracked_fraction {
        c.in_range(p().key("min_tracked_fraction"), f, 0.0, 1.0);
    }
}
