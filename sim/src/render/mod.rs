//! The bench's camera: a headless wgpu renderer of the [`World`](crate::world::World).
//!
//! It draws what a drone's VO camera would capture — so VO succeeds in a textured office and
//! fails in a white room or a dark corridor for the reasons it does on a real drone.
//!
//! ```no_run
//! # fn main() -> Result<(), sim::render::RenderError> {
//! use std::sync::Arc;
//! use sim::render::{FrameRequest, Gpu, LightState, Renderer, RenderOptions};
//! let scene = scenes::load_file("scenes/office_hover.toml".as_ref()).unwrap();
//! let world = sim::world::World::from_scenario(&scene);
//! let gpu = Arc::new(Gpu::new()?);                        // one per process
//! let mut r = Renderer::new(gpu, &world, &scene.camera, RenderOptions::default())?;
//! let lights = LightState::new(&world);                  // faults change the scales
//! let body = sim::camera::level_body([0.0, 0.0, 1.2], 0.0);
//! let pose = r.camera().world_from_camera(&body);
//! let frame = r.render(&FrameRequest::still(&pose, &lights, 0))?;
//! assert_eq!(frame.gray.len(), 640 * 480);
//! # Ok(()) }
//! ```
//!
//! Per frame: no pipeline or buffer is created. [`Renderer::submit`] / [`Renderer::collect`]
//! keep up to two frames in flight (double-buffered readback), so the caller can step physics
//! while the frame renders; [`Renderer::render`] does both at once.

mod bench;
mod conditions;
mod gpu;
mod materials;
mod mesh;
mod png;
mod renderer;

pub use bench::{BenchResult, bench_render};
pub use conditions::{Conditions, frame_rate, next_frame_us};
pub use gpu::Gpu;
pub use materials::MaterialTexture;
pub use mesh::Mesh;
pub use png::save_gray_png;
pub use renderer::{
    Frame, FrameRequest, LightState, MAX_LIGHTS, MAX_SUBFRAMES, PlainSurface, RenderOptions,
    Renderer,
};

/// Why a frame could not be made.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No usable GPU or software adapter; the message says what to install.
    #[error("{0}")]
    NoAdapter(String),
    /// A material could not be built (e.g. an image file is missing or unreadable).
    #[error("material: {0}")]
    Material(String),
    /// The scene asks for more than the renderer supports.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// The request was malformed (no poses, wrong light count, too many frames in flight).
    #[error("bad frame request: {0}")]
    Request(String),
    /// The device failed while rendering or reading back.
    #[error("GPU: {0}")]
    Device(String),
}
