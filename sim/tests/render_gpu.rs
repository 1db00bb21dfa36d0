//! Issue 3's acceptance tests of the renderer, on whatever adapter this machine has
//! (lavapipe in CI: no GPU, no display). One device is shared by every test of this file.

use std::sync::{Arc, OnceLock};

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector2, Vector3};
use sim::camera::{CameraModel, level_body};
use sim::render::{FrameRequest, Gpu, LightState, PlainSurface, RenderOptions, Renderer};
use sim::world::World;

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        let g = Gpu::new().unwrap_or_else(|e| panic!("no adapter: {e}"));
        eprintln!("adapter: {}", g.adapter_info());
        Arc::new(g)
    })
    .clone()
}

/// A scene from TOML pieces: materials, world body and camera table.
fn scene(materials: &str, world: &str, camera: &str) -> scenes::Scenario {
    let text = format!(
        "name = \"t\"\nseed = 3\nduration = 10.0\n{materials}\n[world]\n{world}\n\
         [camera]\n{camera}\n[[mission]]\naction = \"takeoff\"\naltitude = 1.0\n"
    );
    scenes::load_str(&text, std::path::Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"))
}

const NO_NOISE: &str = "noise = { read = 0.0, shot = 0.0 }";

fn renderer(s: &scenes::Scenario, options: RenderOptions) -> (Renderer, World) {
    let w = World::from_scenario(s);
    let r = Renderer::new(gpu(), &w, &s.camera, options).unwrap();
    (r, w)
}

/// Camera pose looking along world +x from `p`, rolled about the optical axis by `roll`.
fn looking_east(r: &Renderer, p: [f64; 3], yaw: f64, roll: f64) -> Isometry3<f64> {
    let c = r.camera().world_from_camera(&level_body(p, yaw));
    // Undo the mount offset so the optical centre is exactly at p.
    let mut c = Isometry3::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), c.rotation);
    c.rotation *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    c
}

fn mean(img: &[u8]) -> f64 {
    img.iter().map(|&v| v as f64).sum::<f64>() / img.len() as f64
}

/// Mean gradient magnitude over the central half of the image.
fn mean_gradient(img: &[u8], w: usize, h: usize) -> f64 {
    let at = |x: usize, y: usize| img[y * w + x] as f64;
    let (mut sum, mut n) = (0.0, 0);
    for y in h / 4..3 * h / 4 {
        for x in w / 4..3 * w / 4 {
            let gx = at(x + 1, y) - at(x - 1, y);
            let gy = at(x, y + 1) - at(x, y - 1);
            sum += (gx * gx + gy * gy).sqrt() / 2.0;
            n += 1;
        }
    }
    sum / n as f64
}

const ROOM: &str = r#"
[[world.rooms]]
name = "room"
center = [0.0, 0.0]
size = [10.0, 10.0]
walls = "walls"
floor = "walls"
ceiling = "walls"
"#;

/// Sub-pixel position where a row (or column) of the image crosses mid-grey going from
/// dark to bright, searching `from..to`.
fn crossing(sample: impl Fn(i64) -> f64, from: i64, to: i64) -> Option<f64> {
    (from..to).find_map(|i| {
        let (a, b) = (sample(i), sample(i + 1));
        (a < 127.5 && b >= 127.5).then(|| i as f64 + (127.5 - a) / (b - a))
    })
}

/// Least-squares line y = a x + b.
fn fit(pts: &[(f64, f64)]) -> (f64, f64) {
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let a = sxy / sxx;
    (a, my - a * mx)
}

/// Render a white box against black walls and find its top-left silhouette corner from
/// local line fits to its two edges; compare with the camera model's projection.
fn corner_error(distortion: &str) -> (f64, Vector2<f64>, Vector2<f64>) {
    let s = scene(
        "[materials.walls]\nkind = \"plain\"\ncolor = [0.0, 0.0, 0.0]\n\
         [materials.white]\nkind = \"plain\"\ncolor = [1.0, 1.0, 1.0]\n",
        &format!(
            "{ROOM}\n[[world.boxes]]\nname = \"target\"\nposition = [3.0, 0.0, 0.0]\n\
             size = [0.5, 1.0, 1.0]\nmaterial = \"white\"\n\
             [world.ambient]\nintensity = 1.0\n"
        ),
        &format!("resolution = [640, 480]\nfov_deg = 90.0\n{NO_NOISE}\n{distortion}"),
    );
    let (mut r, _w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&World::from_scenario(&s));
    let pose = looking_east(&r, [1.75, 0.0, 0.55], 0.04, 0.09);
    let model: CameraModel = *r.camera();
    let corner = Point3::new(2.75, 0.5, 1.0);
    let want = model.project_world(&pose, &corner).unwrap();
    let frame = r.render(&FrameRequest::still(&pose, &lights, 0)).unwrap();
    let (w, h) = (frame.width as i64, frame.height as i64);
    let g = |x: i64, y: i64| {
        if x < 0 || y < 0 || x >= w || y >= h {
            0.0
        } else {
            frame.gray[(y * w + x) as usize] as f64
        }
    };
    let (cu, cv) = (want.x.round() as i64, want.y.round() as i64);
    // Left edge: rows below the corner, crossing left→right. Top edge: columns right of
    // the corner, crossing top→bottom.
    let left: Vec<(f64, f64)> = (cv + 4..cv + 28)
        .filter_map(|v| crossing(|u| g(u, v), cu - 12, cu + 12).map(|u| (v as f64, u)))
        .collect();
    let top: Vec<(f64, f64)> = (cu + 4..cu + 28)
        .filter_map(|u| crossing(|v| g(u, v), cv - 12, cv + 12).map(|v| (u as f64, v)))
        .collect();
    assert!(
        left.len() > 20 && top.len() > 20,
        "edges not found near {want}"
    );
    let (a, b) = fit(&left); // u = a v + b
    let (c, d) = fit(&top); // v = c u + d
    let u = (a * d + b) / (1.0 - a * c);
    let got = Vector2::new(u, c * u + d);
    ((got - want).norm(), got, want)
}

#[test]
fn a_known_corner_lands_on_its_pinhole_projection() {
    let (err, got, want) = corner_error("");
    assert!(err < 0.5, "corner at {got}, model says {want}: {err:.3} px");
    eprintln!("pinhole corner error {err:.3} px");
}

#[test]
fn a_known_corner_lands_on_its_distorted_projection() {
    let (err, got, want) = corner_error("distortion = [-0.15, 0.02, 0.0005, -0.0003]");
    assert!(err < 0.5, "corner at {got}, model says {want}: {err:.3} px");
    // The distortion really moved it: the pinhole projection is pixels away.
    let (_, _, pinhole) = corner_error("");
    assert!((want - pinhole).norm() > 3.0, "{want} vs {pinhole}");
    eprintln!("distorted corner error {err:.3} px");
}

#[test]
fn depth_to_a_wall_is_metric_within_a_centimetre() {
    let s = scene(
        "[materials.walls]\nkind = \"noise\"\ncolor = [0.6, 0.6, 0.6]\ncontrast = 0.4\nscale = 0.05\n",
        ROOM,
        NO_NOISE,
    );
    let (mut r, w) = renderer(
        &s,
        RenderOptions {
            rgb: true,
            depth: true,
        },
    );
    let lights = LightState::new(&w);
    // Optical centre 4 m from the east wall's inner face (x = 5), facing it squarely.
    let pose = looking_east(&r, [1.0, 0.3, 1.5], 0.0, 0.0);
    let f = r.render(&FrameRequest::still(&pose, &lights, 0)).unwrap();
    let depth = f.depth.unwrap();
    let width = f.width as usize;
    for (x, y) in [(320, 240), (40, 280), (600, 200), (320, 330)] {
        let d = depth[y * width + x];
        // z-depth is the same everywhere on a fronto-parallel wall (these pixels all see
        // the wall: at 4 m, row 330 is 1.1 m below the optical centre, 1.5 m above the floor).
        assert!((d - 4.0).abs() < 0.01, "depth at ({x},{y}) = {d}");
    }
    assert_eq!(f.rgb.unwrap().len(), 640 * 480 * 4);
}

#[test]
fn a_textured_wall_has_many_times_the_gradient_of_a_plain_one() {
    let run = |material: &str| {
        let s = scene(
            &format!("[materials.walls]\n{material}\n"),
            &format!(
                "{ROOM}\n[world.ambient]\nintensity = 0.3\n\
                 [[world.lights]]\nkind = \"point\"\nposition = [3.0, 1.0, 2.5]\n\
                 intensity = 2.0\nrange = 12.0\n"
            ),
            NO_NOISE,
        );
        let (mut r, w) = renderer(&s, RenderOptions::default());
        let lights = LightState::new(&w);
        let pose = looking_east(&r, [3.0, 0.0, 1.5], 0.0, 0.0);
        let f = r.render(&FrameRequest::still(&pose, &lights, 0)).unwrap();
        (mean_gradient(f.gray, 640, 480), f.gray.to_vec())
    };
    let (brick, _) = run(
        "kind = \"brick\"\nbrick_color = [0.55, 0.27, 0.18]\nmortar_color = [0.78, 0.76, 0.72]\n\
         brick_size = [0.24, 0.075]\nmortar = 0.012",
    );
    let (plain, img) = run("kind = \"plain\"\ncolor = [0.8, 0.8, 0.8]");
    eprintln!("mean gradient: brick {brick:.3}, plain {plain:.3}");
    assert!(
        brick > 10.0 * plain.max(0.02),
        "brick {brick}, plain {plain}"
    );
    // The plain wall is still lit: a soft gradient of many levels, not one flat grey.
    let (lo, hi) = (img.iter().min().unwrap(), img.iter().max().unwrap());
    assert!(hi - lo > 20, "plain wall spans {lo}..{hi}");
}

#[test]
fn a_spot_lights_only_its_cone() {
    let run = |direction: &str| {
        let s = scene(
            "[materials.walls]\nkind = \"plain\"\ncolor = [0.8, 0.8, 0.8]\n",
            &format!(
                "{ROOM}\n[world.ambient]\nintensity = 0.0\n\
                 [[world.lights]]\nkind = \"spot\"\nposition = [0.0, 0.0, 1.5]\n\
                 direction = {direction}\ncone_deg = 10.0\nintensity = 10.0\nrange = 12.0\n"
            ),
            NO_NOISE,
        );
        let (mut r, w) = renderer(&s, RenderOptions::default());
        let lights = LightState::new(&w);
        let pose = looking_east(&r, [0.0, 0.0, 1.5], 0.0, 0.0);
        let f = r.render(&FrameRequest::still(&pose, &lights, 0)).unwrap();
        let patch = |cx: usize, cy: usize| {
            let mut v = Vec::new();
            for y in cy - 5..cy + 5 {
                v.extend_from_slice(&f.gray[y * 640 + cx - 5..y * 640 + cx + 5]);
            }
            mean(&v)
        };
        // The optical axis hits the wall inside the 10° cone; 200 px off it is far outside.
        (patch(320, 240), patch(120, 240), patch(520, 240))
    };
    let (centre, left, right) = run("[1.0, 0.0, 0.0]");
    eprintln!("spot towards the wall: centre {centre:.1}, off-axis {left:.1} / {right:.1}");
    assert!(centre > 20.0, "centre {centre}");
    assert!(
        left < 1.0 && right < 1.0,
        "outside the cone: {left}, {right}"
    );
    let (centre, _, _) = run("[-1.0, 0.0, 0.0]");
    assert!(centre < 1.0, "spot turned away, centre {centre}");
}

#[test]
fn a_dark_corridor_is_dark_with_visible_noise() {
    let s = scene(
        "[materials.concrete]\nkind = \"noise\"\ncolor = [0.6, 0.6, 0.6]\ncontrast = 0.4\nscale = 0.08\n",
        "[[world.corridors]]\nfrom = [-1.0, 0.0]\nto = [20.0, 0.0]\nwidth = 1.6\nheight = 2.5\n\
         walls = \"concrete\"\nfloor = \"concrete\"\nceiling = \"concrete\"\n\
         [world.ambient]\nintensity = 0.04\n\
         [[world.lights]]\nkind = \"point\"\nposition = [12.0, 0.0, 2.3]\nintensity = 0.5\nrange = 6.0\n",
        "",
    );
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    let pose = looking_east(&r, [0.0, 0.0, 1.2], 0.0, 0.0);
    let a = r
        .render(&FrameRequest::still(&pose, &lights, 1))
        .unwrap()
        .gray
        .to_vec();
    let b = r
        .render(&FrameRequest::still(&pose, &lights, 2))
        .unwrap()
        .gray
        .to_vec();
    let m = mean(&a);
    // Noise: two frames of the same still scene differ by about √2 × read noise.
    let d: Vec<f64> = a
        .iter()
        .zip(&b)
        .map(|(&x, &y)| x as f64 - y as f64)
        .collect();
    let sd = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    eprintln!("dark corridor mean {m:.2}, frame-to-frame noise sd {sd:.2}");
    assert!(m < 40.0, "mean {m}");
    assert!(
        m > 1.0,
        "mean {m}: the corridor should still be faintly visible"
    );
    assert!(sd > 1.0, "noise sd {sd}");
}

fn office() -> scenes::Scenario {
    scenes::load_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/office_hover.toml"),
    )
    .unwrap()
}

#[test]
fn lights_off_is_near_black_and_lights_on_is_not() {
    let s = office();
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let pose = r
        .camera()
        .world_from_camera(&level_body([0.0, 0.0, 1.2], 0.0));
    let on = mean(
        r.render(&FrameRequest::still(&pose, &LightState::new(&w), 0))
            .unwrap()
            .gray,
    );
    let off = mean(
        r.render(&FrameRequest::still(&pose, &LightState::dark(&w), 0))
            .unwrap()
            .gray,
    );
    eprintln!("office mean: lights on {on:.1}, off {off:.2}");
    assert!(on > 40.0, "lit office mean {on}");
    assert!(off < 3.0, "dark office mean {off}");
}

#[test]
fn same_inputs_give_byte_identical_frames() {
    let s = office();
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    let p0 = r
        .camera()
        .world_from_camera(&level_body([0.0, 0.0, 1.2], 0.3));
    let p1 = r
        .camera()
        .world_from_camera(&level_body([0.5, 0.2, 1.0], -0.4));
    let a = r
        .render(&FrameRequest::still(&p0, &lights, 7))
        .unwrap()
        .gray
        .to_vec();
    let other = r
        .render(&FrameRequest::still(&p1, &lights, 8))
        .unwrap()
        .gray
        .to_vec();
    let b = r
        .render(&FrameRequest::still(&p0, &lights, 7))
        .unwrap()
        .gray
        .to_vec();
    assert_eq!(a, b, "rerender differs");
    assert_ne!(a, other);
    // Another frame index: other noise, same scene.
    let c = r
        .render(&FrameRequest::still(&p0, &lights, 9))
        .unwrap()
        .gray
        .to_vec();
    assert_ne!(a, c);
    assert!((mean(&a) - mean(&c)).abs() < 0.5);
    // Pipelined (two in flight) gives the very same bytes, in order.
    r.submit(&FrameRequest::still(&p0, &lights, 7)).unwrap();
    r.submit(&FrameRequest::still(&p1, &lights, 8)).unwrap();
    assert!(r.submit(&FrameRequest::still(&p1, &lights, 8)).is_err());
    assert_eq!(r.collect().unwrap().gray, &a[..]);
    assert_eq!(r.collect().unwrap().gray, &other[..]);
    // A second renderer of the same scene agrees.
    let (mut r2, _) = renderer(&s, RenderOptions::default());
    assert_eq!(
        r2.render(&FrameRequest::still(&p0, &lights, 7))
            .unwrap()
            .gray,
        &a[..]
    );
}

#[test]
fn motion_blur_averages_subframes_and_a_still_exposure_matches_the_sharp_frame() {
    let mut s = office();
    s.camera.noise = scenes::CameraNoise {
        read: 0.0,
        shot: 0.0,
    };
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    let model = *r.camera();
    let body = |y: f64| model.world_from_camera(&level_body([0.0, y, 1.2], 0.2));
    let sharp = r
        .render(&FrameRequest::still(&body(0.0), &lights, 0))
        .unwrap()
        .gray
        .to_vec();
    // Four identical sub-frames through the accumulate + post path ≈ the direct frame.
    let same = [body(0.0); 4];
    let req = FrameRequest {
        poses: &same,
        ..FrameRequest::still(&same[0], &lights, 0)
    };
    let acc = r.render(&req).unwrap().gray.to_vec();
    let diff: Vec<i32> = sharp
        .iter()
        .zip(&acc)
        .map(|(&a, &b)| a as i32 - b as i32)
        .collect();
    // (A handful of pixels on silhouette edges may differ: the two paths rasterise the
    // same triangles but resolve depth ties differently.)
    let off = diff.iter().filter(|d| d.abs() > 2).count() as f64 / diff.len() as f64;
    let mad = diff.iter().map(|d| d.abs() as f64).sum::<f64>() / diff.len() as f64;
    assert!(
        off < 0.003 && mad < 0.3,
        "post path differs: {off} off, mean {mad}"
    );
    // Moving 21 cm sideways during the exposure smears the texture (~20 px at 3.5 m).
    let moving: Vec<_> = (0..8).map(|i| body(i as f64 * 0.03)).collect();
    let req = FrameRequest {
        poses: &moving,
        ..FrameRequest::still(&moving[0], &lights, 0)
    };
    let blurred = r.render(&req).unwrap().gray.to_vec();
    // Sideways motion smears along image rows: the horizontal gradient drops.
    let gx = |img: &[u8]| {
        let s: f64 = img
            .chunks(640)
            .flat_map(|row| row.windows(2).map(|p| (p[1] as f64 - p[0] as f64).abs()))
            .sum();
        s / (639.0 * 480.0)
    };
    let (gs, gb) = (gx(&sharp), gx(&blurred));
    eprintln!("horizontal gradient sharp {gs:.2}, blurred {gb:.2}");
    assert!(gb < 0.6 * gs, "sharp {gs}, blurred {gb}");
}

#[test]
fn a_plain_surface_fault_removes_the_texture_of_its_target_only() {
    let mut s = office();
    s.camera.noise = scenes::CameraNoise {
        read: 0.0,
        shot: 0.0,
    };
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    // Facing the west brick wall (crates and the desk are elsewhere).
    let pose = r
        .camera()
        .world_from_camera(&level_body([1.0, -0.5, 1.5], std::f64::consts::PI));
    let textured = mean_gradient(
        r.render(&FrameRequest::still(&pose, &lights, 0))
            .unwrap()
            .gray,
        640,
        480,
    );
    let plain = [PlainSurface {
        target: "office".into(),
        color: [0.8; 3],
    }];
    let req = FrameRequest {
        plain_surfaces: &plain,
        ..FrameRequest::still(&pose, &lights, 0)
    };
    let flat = mean_gradient(r.render(&req).unwrap().gray, 640, 480);
    let other = [PlainSurface {
        target: "no such surface".into(),
        color: [0.8; 3],
    }];
    let req = FrameRequest {
        plain_surfaces: &other,
        ..FrameRequest::still(&pose, &lights, 0)
    };
    let unchanged = mean_gradient(r.render(&req).unwrap().gray, 640, 480);
    eprintln!("gradient textured {textured:.2}, plain {flat:.2}");
    assert!(flat < 0.2 * textured, "textured {textured}, plain {flat}");
    assert_eq!(unchanged, textured);
}

#[test]
fn bad_requests_are_errors_not_panics() {
    let s = office();
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    let id = Isometry3::identity();
    let req = FrameRequest {
        poses: &[],
        ..FrameRequest::still(&id, &lights, 0)
    };
    assert!(r.render(&req).is_err());
    let wrong = LightState {
        ambient: 1.0,
        lights: vec![1.0],
    };
    assert!(r.render(&FrameRequest::still(&id, &wrong, 0)).is_err());
    assert!(r.collect().is_err());
}

#[test]
fn a_face_fitted_image_covers_its_poster_once_upright_and_as_printed() {
    // Quadrants told apart: top left white, top right and bottom left black, bottom right grey.
    let dir = std::env::temp_dir().join(format!("vobench_poster_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("quadrants.png");
    image::RgbImage::from_fn(64, 64, |x, y| {
        let v = match (x < 32, y < 32) {
            (true, true) => 255,
            (false, false) => 128,
            _ => 0,
        };
        image::Rgb([v; 3])
    })
    .save(&png)
    .unwrap();
    let s = scene(
        &format!(
            "[materials.walls]\nkind = \"plain\"\ncolor = [0.3, 0.3, 0.3]\n\
             [materials.poster]\nkind = \"image\"\npath = {:?}\nfit = \"face\"\n",
            png.to_str().unwrap()
        ),
        &format!(
            "{ROOM}\n[[world.boxes]]\nname = \"poster\"\nposition = [4.98, 0.3, 1.1]\n\
             size = [0.02, 1.0, 0.8]\nmaterial = \"poster\"\n\
             [world.ambient]\nintensity = 1.0\n"
        ),
        NO_NOISE,
    );
    let (mut r, w) = renderer(&s, RenderOptions::default());
    let lights = LightState::new(&w);
    // Square on to the poster's face (x = 4.97) from 3.97 m: 1.0 × 0.8 m is 80.6 × 64.5 px,
    // centred on the principal point (the poster's centre is at the camera's height).
    let pose = looking_east(&r, [1.0, 0.3, 1.5], 0.0, 0.0);
    let (cx, cy) = (r.camera().cx, r.camera().cy);
    let f = r.render(&FrameRequest::still(&pose, &lights, 0)).unwrap();
    let px = |dx: f64, dy: f64| f.gray[(cy + dy) as usize * 640 + (cx + dx) as usize];
    let (white, black, grey, wall) = (
        px(-20.0, -16.0),
        px(20.0, -16.0),
        px(20.0, 16.0),
        px(-60.0, 0.0),
    );
    assert!(white > 200, "top left {white}");
    assert!(black < 15, "top right {black}");
    assert!(px(-20.0, 16.0) < 15, "bottom left {}", px(-20.0, 16.0));
    assert!((35..80).contains(&grey), "bottom right {grey}");
    assert!((50..110).contains(&wall), "wall {wall}");
    // Once edge to edge: the white quadrant reaches the poster's left edge (40.3 px left of
    // centre) and no further; tiled, a second copy would start there.
    let row = |dx: f64| px(dx, -16.0);
    assert!(
        row(-38.0) > 200 && row(-42.5) < 110,
        "left edge {} {}",
        row(-38.0),
        row(-42.5)
    );
    assert!(
        row(38.0) < 15 && row(42.5) > 50,
        "right edge {} {}",
        row(38.0),
        row(42.5)
    );
    std::fs::remove_dir_all(&dir).ok();
}
