//! Where a frame's time goes: CPU-side submit, the wait for the device, readback.
//!
//! `cargo run --release -p sim --example render_profile -- [scene.toml] [frames] [WxH]`
//!
//! With `RENDER_DUMP=FILE` the blocking run's gray frames are written there back to back
//! (raw 8-bit), so two builds' images can be compared pixel by pixel. `RENDER_SUBFRAMES=N`
//! gives each frame N poses over a 0.01 rad turn (motion blur: the accumulate + post path).

use std::sync::Arc;
use std::time::Instant;

use sim::render::{FrameRequest, Gpu, LightState, RenderOptions, Renderer};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("scenes/office_hover.toml", |s| s.as_str());
    let frames: u32 = args.get(2).map_or(200, |s| s.parse().unwrap());
    let size = args.get(3).map_or("640x480", |s| s.as_str());
    let (w, h) = size.split_once('x').unwrap();
    let scene = scenes::load_file(path.as_ref()).unwrap();
    let world = sim::world::World::from_scenario(&scene);
    let gpu = Arc::new(Gpu::new().unwrap());
    let mut cam = scene.camera.clone();
    cam.resolution = [w.parse().unwrap(), h.parse().unwrap()];
    cam.intrinsics = None;
    let t = Instant::now();
    let mut r = Renderer::new(gpu.clone(), &world, &cam, RenderOptions::default()).unwrap();
    println!(
        "{} setup {:.1} ms",
        gpu.adapter_info(),
        t.elapsed().as_secs_f64() * 1e3
    );
    let lights = LightState::new(&world);
    let subframes: usize = std::env::var("RENDER_SUBFRAMES")
        .map_or(1, |v| v.parse().expect("RENDER_SUBFRAMES: a count"));
    let pose = |r: &Renderer, i: u32| -> Vec<_> {
        (0..subframes)
            .map(|k| {
                let yaw = (i as f64 + k as f64 / subframes as f64) * 0.01;
                let body = sim::camera::level_body([0.0, 0.0, 1.2], yaw);
                r.camera().world_from_camera(&body)
            })
            .collect()
    };
    for i in 0..4 {
        let p = pose(&r, i);
        r.render(&frame(&p, &lights, i)).unwrap();
    }
    let (mut sub, mut wait) = (0.0, 0.0);
    marker_start();
    let c0 = cpu_s();
    let t0 = Instant::now();
    let mut sum = 0u64;
    let mut dump = std::env::var_os("RENDER_DUMP").map(|p| std::fs::File::create(p).unwrap());
    for i in 0..frames {
        let p = pose(&r, i + 4);
        let t = Instant::now();
        r.submit(&frame(&p, &lights, i)).unwrap();
        let t1 = Instant::now();
        let f = r.collect().unwrap();
        sum += f.gray.iter().map(|&v| v as u64).sum::<u64>();
        if let Some(d) = &mut dump {
            std::io::Write::write_all(d, f.gray).unwrap();
        }
        let t2 = Instant::now();
        sub += (t1 - t).as_secs_f64();
        wait += (t2 - t1).as_secs_f64();
    }
    marker_end();
    let n = frames as f64;
    let cpu = (cpu_s() - c0) * 1e3 / n;
    println!(
        "{size} blocking: {:.2} ms/frame (submit {:.2}, collect {:.2}; cpu {cpu:.2} ms), mean gray {:.1}",
        t0.elapsed().as_secs_f64() * 1e3 / n,
        sub * 1e3 / n,
        wait * 1e3 / n,
        sum as f64 / n / f64::from(cam.resolution[0] * cam.resolution[1])
    );
    let t0 = Instant::now();
    for i in 0..frames {
        let p = pose(&r, i + 4);
        if r.in_flight() == 2 {
            r.collect().unwrap();
        }
        r.submit(&frame(&p, &lights, i)).unwrap();
    }
    while r.in_flight() > 0 {
        r.collect().unwrap();
    }
    println!(
        "{size} pipelined: {:.2} ms/frame",
        t0.elapsed().as_secs_f64() * 1e3 / n
    );
}

/// Frame `i` over `poses` (one pose: a sharp frame).
fn frame<'a>(
    poses: &'a [nalgebra::Isometry3<f64>],
    lights: &'a LightState,
    i: u32,
) -> FrameRequest<'a> {
    FrameRequest {
        poses,
        ..FrameRequest::still(&poses[0], lights, i as u64)
    }
}

/// Bracket the blocking frames, so that instruction counts of just those frames (all threads)
/// can be had reproducibly: `valgrind --tool=callgrind --dump-before='*marker_start*'
/// --dump-before='*marker_end*' …` (part 2 of the dump).
#[inline(never)]
fn marker_start() {
    std::hint::black_box(());
}
#[inline(never)]
fn marker_end() {
    std::hint::black_box(());
}

/// CPU seconds of this process so far, every thread (lavapipe's rasteriser threads too).
fn cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}
