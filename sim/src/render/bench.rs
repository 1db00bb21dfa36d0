//! Renderer speed for `vobench bench`: milliseconds per frame with readback.

use std::sync::Arc;
use std::time::Instant;

use super::{FrameRequest, Gpu, LightState, RenderError, RenderOptions, Renderer};
use crate::world::World;

/// Renderer figures of one `vobench bench` run.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchResult {
    pub adapter: String,
    /// Mean wall ms per 640×480 frame, readback included, two frames in flight.
    pub render_ms_640x480: f64,
    pub render_ms_320x240: f64,
    /// The same, one frame at a time (submit, wait, read back).
    pub render_ms_640x480_blocking: f64,
    pub render_ms_320x240_blocking: f64,
}

/// Time `frames` frames of `scene` at both sizes along a slow turn (so every frame differs),
/// after a few warm-up frames.
pub fn bench_render(
    gpu: Arc<Gpu>,
    scene: &scenes::Scenario,
    frames: u32,
) -> Result<BenchResult, RenderError> {
    let world = World::from_scenario(scene);
    let one = |w: u32, h: u32| -> Result<(f64, f64), RenderError> {
        let mut cam = scene.camera.clone();
        cam.resolution = [w, h];
        cam.intrinsics = None;
        let mut r = Renderer::new(gpu.clone(), &world, &cam, RenderOptions::default())?;
        let lights = LightState::new(&world);
        let pose = |i: u32| {
            let body = crate::camera::level_body([0.0, 0.0, 1.2], i as f64 * 0.01);
            r.camera().world_from_camera(&body)
        };
        let poses: Vec<_> = (0..frames + 4).map(pose).collect();
        for (i, p) in poses.iter().take(4).enumerate() {
            r.render(&FrameRequest::still(p, &lights, i as u64))?;
        }
        let t = Instant::now();
        for (i, p) in poses.iter().enumerate().skip(4) {
            r.render(&FrameRequest::still(p, &lights, i as u64))?;
        }
        let blocking = t.elapsed().as_secs_f64() * 1e3 / frames as f64;
        let t = Instant::now();
        for (i, p) in poses.iter().enumerate().skip(4) {
            if r.in_flight() == 2 {
                r.collect()?;
            }
            r.submit(&FrameRequest::still(p, &lights, i as u64))?;
        }
        while r.in_flight() > 0 {
            r.collect()?;
        }
        let pipelined = t.elapsed().as_secs_f64() * 1e3 / frames as f64;
        Ok((pipelined, blocking))
    };
    let (p640, b640) = one(640, 480)?;
    let (p320, b320) = one(320, 240)?;
    Ok(BenchResult {
        adapter: gpu.adapter_info(),
        render_ms_640x480: p640,
        render_ms_320x240: p320,
        render_ms_640x480_blocking: b640,
        render_ms_320x240_blocking: b320,
    })
}
