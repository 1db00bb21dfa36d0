//! The renderer: pipelines, targets and double-buffered readback, all made once.
//!
//! Two paths, chosen per frame:
//! - **direct** (undistorted camera, one pose): one pass that shades, applies the sensor
//!   (gain, saturation, noise) and writes the 8-bit gray image straight into an R8 target —
//!   the cheapest frame on a software rasteriser;
//! - **accumulate + post** (distortion, or several poses for motion blur): each pose is drawn
//!   into an Rgba16Float target with additive blending (weight 1/n), over a virtual pinhole
//!   view wide enough to cover the distorted image; a full-screen pass then samples it
//!   through the Brown–Conrady model (per output pixel: undistort, look up; without
//!   distortion it reads the texel under the pixel) and applies the sensor.
//!
//! Each shading pipeline comes in two variants: point lights per pixel, and per vertex for
//! the faces [`Mesh::lit_by`] cut for it (only with many point lights: see
//! [`super::mesh::VERTEX_LIT_FROM`]).
//!
//! Noise is computed on the GPU from an integer hash of (pixel, scene seed, frame index):
//! seeded and byte-identical on rerender, and it costs nothing extra on the CPU.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use bytemuck::{Pod, Zeroable};
use nalgebra::{Isometry3, Matrix4, Vector2};
use wgpu::util::DeviceExt;

use super::materials;
use super::mesh::{Mesh, Vertex};
use super::{Gpu, RenderError};
use crate::camera::CameraModel;
use crate::world::World;

/// Most lights a scene may have.
pub const MAX_LIGHTS: usize = 16;
/// Most poses (motion-blur sub-frames) per frame.
pub const MAX_SUBFRAMES: usize = 16;
/// Near and far clip planes, m.
const NEAR: f64 = 0.02;
const FAR: f64 = 200.0;
/// Dynamic uniform offsets are multiples of this (the WebGPU minimum alignment).
const SLOT: u64 = 256;
/// Longest wait for one frame from the device.
const FRAME_TIMEOUT: Duration = Duration::from_secs(60);
/// Longest wait for a finished frame's map callbacks to report (see `collect`).
const CALLBACK_WAIT: Duration = Duration::from_secs(5);

/// Optional outputs besides the gray image, fixed at construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RenderOptions {
    /// Linear RGB (RGBA8, alpha 255) with the same gain and saturation, no noise.
    pub rgb: bool,
    /// Metric depth: camera-frame z in metres per pixel (0 where nothing was hit). In
    /// distorted or motion-blurred frames it is the half-float, exposure-averaged depth of
    /// the nearest undistorted sample (mm-level precision at room scale).
    pub depth: bool,
}

/// Run-time light levels (faults: off, dim, flicker), as factors of the scene's values.
#[derive(Debug, Clone, PartialEq)]
pub struct LightState {
    /// Factor on the ambient intensity.
    pub ambient: f32,
    /// Factor on each light's intensity, in `World::lights` order.
    pub lights: Vec<f32>,
}

impl LightState {
    /// Every light as the scene file says.
    pub fn new(world: &World) -> LightState {
        LightState {
            ambient: 1.0,
            lights: vec![1.0; world.lights.len()],
        }
    }
    /// Everything off, ambient included.
    pub fn dark(world: &World) -> LightState {
        LightState {
            ambient: 0.0,
            lights: vec![0.0; world.lights.len()],
        }
    }
}

/// A surface (room, corridor, box or pillar, by name) drawn in a plain colour instead of its
/// material: the `plain_surface` fault.
#[derive(Debug, Clone, PartialEq)]
pub struct PlainSurface {
    pub target: String,
    pub color: [f32; 3],
}

/// What to render: one camera frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameRequest<'a> {
    /// World ← camera poses over the exposure, in time order, averaged with equal weights
    /// (motion blur). One pose: a sharp frame.
    pub poses: &'a [Isometry3<f64>],
    pub lights: &'a LightState,
    /// Factor on the camera gain (an auto-exposure jump); 1 normally.
    pub exposure_scale: f32,
    pub plain_surfaces: &'a [PlainSurface],
    /// Seeds the sensor noise together with the scene seed: a new value per frame.
    pub frame_index: u64,
}

impl<'a> FrameRequest<'a> {
    /// A sharp frame from one pose, with no fault in force but the given lights.
    pub fn still(
        pose: &'a Isometry3<f64>,
        lights: &'a LightState,
        frame_index: u64,
    ) -> FrameRequest<'a> {
        FrameRequest {
            poses: std::slice::from_ref(pose),
            lights,
            exposure_scale: 1.0,
            plain_surfaces: &[],
            frame_index,
        }
    }
}

/// A rendered frame, borrowed from the renderer until the next `collect`.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub width: u32,
    pub height: u32,
    /// Row-major 8-bit gray, `width × height`.
    pub gray: &'a [u8],
    /// Row-major RGBA8 when [`RenderOptions::rgb`].
    pub rgb: Option<&'a [u8]>,
    /// Row-major camera-frame depth in metres when [`RenderOptions::depth`].
    pub depth: Option<&'a [f32]>,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct LightU {
    pos_inv_r2: [f32; 4],
    color: [f32; 4],
    spot: [f32; 4],
    spot_k: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct FrameU {
    ambient: [f32; 4],
    sensor: [f32; 4],
    seed: [u32; 4],
    lights: [LightU; MAX_LIGHTS],
    /// Light k's intensity × run-time factor at [k / 4][k % 4] (for the fragment stage).
    light_k: [[f32; 4]; MAX_LIGHTS / 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct ViewU {
    view_proj: [[f32; 4]; 4],
    view: [[f32; 4]; 4],
    weight: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct DrawU {
    tint: [f32; 4],
    inv_period: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct PostU {
    k: [f32; 4],
    virt: [f32; 4],
    dist: [f32; 4],
    size: [f32; 4],
}

/// Pinhole intrinsics (fx, fy, cx, cy) in OpenCV pixel coordinates.
type Pinhole = [f64; 4];

struct Draw {
    material: usize,
    owner: String,
    first: u32,
    count: u32,
    /// The plain colour currently written into this draw's slot, if overridden.
    plain: Option<[f32; 3]>,
    /// Drawn with the pipelines that take point lights per vertex.
    vertex_lit: bool,
}

/// One readback slot: staging buffers and the submission they wait on.
struct Slot {
    gray: wgpu::Buffer,
    rgb: Option<wgpu::Buffer>,
    depth: Option<wgpu::Buffer>,
    submission: Option<wgpu::SubmissionIndex>,
    /// Map callbacks that succeeded / failed.
    mapped_ok: Arc<AtomicU32>,
    mapped_err: Arc<AtomicU32>,
}

impl Slot {
    fn buffers(&self) -> impl Iterator<Item = &wgpu::Buffer> {
        std::iter::once(&self.gray)
            .chain(self.rgb.as_ref())
            .chain(self.depth.as_ref())
    }
}

struct Targets {
    gray: wgpu::TextureView,
    rgb: Option<wgpu::TextureView>,
    depth_out: Option<wgpu::TextureView>,
    depth: wgpu::TextureView,
    accum: wgpu::TextureView,
    gray_tex: wgpu::Texture,
    rgb_tex: Option<wgpu::Texture>,
    depth_out_tex: Option<wgpu::Texture>,
}

/// A scene pipeline in two variants: point lights per pixel, and per vertex (for the faces
/// the mesh cut for it).
struct Lit {
    pixel: wgpu::RenderPipeline,
    vertex: wgpu::RenderPipeline,
}

impl Lit {
    /// [per pixel, per vertex], as `Draw::vertex_lit` indexes them.
    fn both(&self) -> [&wgpu::RenderPipeline; 2] {
        [&self.pixel, &self.vertex]
    }
}

struct Pipelines {
    direct: Lit,
    depth_only: wgpu::RenderPipeline,
    accum: Lit,
    post: wgpu::RenderPipeline,
}

/// Renders one camera's frames of one world. Create once per run; call every camera period.
pub struct Renderer {
    gpu: Arc<Gpu>,
    model: CameraModel,
    virt: Pinhole,
    options: RenderOptions,
    world_lights: Vec<scenes::Light>,
    ambient: [f32; 3],
    seed: u64,
    gain: f32,
    noise: [f32; 2],
    pipelines: Pipelines,
    targets: Targets,
    vertex_buf: wgpu::Buffer,
    index_buf: wgpu::Buffer,
    frame_buf: wgpu::Buffer,
    view_buf: wgpu::Buffer,
    draw_buf: wgpu::Buffer,
    frame_bg: wgpu::BindGroup,
    view_bg: wgpu::BindGroup,
    draw_bg: wgpu::BindGroup,
    post_bg: wgpu::BindGroup,
    material_bgs: Vec<wgpu::BindGroup>,
    white_bg: wgpu::BindGroup,
    material_tiles: Vec<[f32; 2]>,
    draws: Vec<Draw>,
    slots: [Slot; 2],
    next_slot: usize,
    in_flight: VecDeque<usize>,
    out_gray: Vec<u8>,
    out_rgb: Vec<u8>,
    out_depth: Vec<f32>,
}

/// A uniform binding of the first `size` bytes of `b`.
fn whole(b: &wgpu::Buffer, size: u64) -> wgpu::BindingResource<'_> {
    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
        buffer: b,
        offset: 0,
        size: wgpu::BufferSize::new(size),
    })
}

fn padded_row(bytes: u32) -> u32 {
    bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// Clip-space projection of a pinhole camera (x right, y down, z forward) whose pixel
/// coordinates follow OpenCV (pixel centres at integers; the GPU's are at +0.5).
fn projection(k: Pinhole, w: u32, h: u32) -> Matrix4<f64> {
    let [fx, fy, cx, cy] = k;
    let (w, h) = (w as f64, h as f64);
    let a = FAR / (FAR - NEAR);
    Matrix4::new(
        2.0 * fx / w,
        0.0,
        (2.0 * cx + 1.0) / w - 1.0,
        0.0, //
        0.0,
        -2.0 * fy / h,
        1.0 - (2.0 * cy + 1.0) / h,
        0.0, //
        0.0,
        0.0,
        a,
        -a * NEAR, //
        0.0,
        0.0,
        1.0,
        0.0,
    )
}

fn cols(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0.0f32; 4]; 4];
    for (c, col) in out.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    out
}

/// The pinhole view that covers every ray of the distorted image (same pixel count).
fn virtual_pinhole(m: &CameraModel) -> Result<Pinhole, RenderError> {
    if !m.is_distorted() {
        return Ok([m.fx, m.fy, m.cx, m.cy]);
    }
    let (w, h) = (m.width as f64, m.height as f64);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let n = 64;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        for px in [
            Vector2::new(-0.5 + t * w, -0.5),
            Vector2::new(-0.5 + t * w, h - 0.5),
            Vector2::new(-0.5, -0.5 + t * h),
            Vector2::new(w - 0.5, -0.5 + t * h),
        ] {
            let r = m.unproject(px);
            // Check the inverse really maps back (the iteration can fail for wild lenses).
            let back = m.project_camera(&r.into()).unwrap_or_default();
            if !r.x.is_finite() || (back - px).norm() > 0.05 {
                return Err(RenderError::Unsupported(format!(
                    "distortion {:?} cannot be inverted at the image border",
                    m.distortion
                )));
            }
            (x0, x1, y0, y1) = (x0.min(r.x), x1.max(r.x), y0.min(r.y), y1.max(r.y));
        }
    }
    if x1 - x0 > 12.0 || y1 - y0 > 12.0 {
        return Err(RenderError::Unsupported(
            "distorted field of view wider than ~160°".into(),
        ));
    }
    let fx = w / (x1 - x0);
    let fy = h / (y1 - y0);
    Ok([fx, fy, -0.5 - fx * x0, -0.5 - fy * y0])
}

/// A light's intensity, as the scene gives it.
fn light_intensity(l: &scenes::Light) -> f32 {
    match l {
        scenes::Light::Point { intensity, .. } | scenes::Light::Spot { intensity, .. } => {
            *intensity
        }
    }
}

/// A light as the shader takes it, its colour scaled by `k` (intensity × run-time factor).
fn light_u(l: &scenes::Light, k: f32) -> LightU {
    let (pos, color, range) = match l {
        scenes::Light::Point {
            position,
            color,
            range,
            ..
        }
        | scenes::Light::Spot {
            position,
            color,
            range,
            ..
        } => (*position, *color, *range),
    };
    let range = range.max(1e-3);
    let mut lu = LightU {
        pos_inv_r2: [pos[0], pos[1], pos[2], 1.0 / (range * range)],
        color: [color[0] * k, color[1] * k, color[2] * k, 0.0],
        spot: [0.0, 0.0, -1.0, -2.0],
        spot_k: [1.0, 0.0, 0.0, 0.0],
    };
    if let scenes::Light::Spot {
        direction,
        cone_deg,
        ..
    } = l
    {
        let n = (direction[0].powi(2) + direction[1].powi(2) + direction[2].powi(2))
            .sqrt()
            .max(1e-9);
        let outer = cone_deg.to_radians();
        // A soft edge over the outer tenth of the cone, as a real spot has.
        let inner = outer * 0.9;
        lu.spot = [
            direction[0] / n,
            direction[1] / n,
            direction[2] / n,
            outer.cos(),
        ];
        lu.spot_k = [1.0 / (inner.cos() - outer.cos()), 0.0, 0.0, 0.0];
    }
    lu
}

/// Three well-mixed 32-bit words from the scene seed and the frame index (SplitMix64).
fn noise_seed(seed: u64, frame: u64) -> [u32; 4] {
    let mut z = seed ^ frame.wrapping_mul(0xD1B5_4A32_D192_ED03);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    };
    let (a, b) = (next(), next());
    [a as u32, (a >> 32) as u32, b as u32, 0]
}

impl Renderer {
    /// Upload a world and build everything a frame needs.
    pub fn new(
        gpu: Arc<Gpu>,
        world: &World,
        camera: &scenes::Camera,
        options: RenderOptions,
    ) -> Result<Renderer, RenderError> {
        let model = CameraModel::from_scene(camera);
        let (w, h) = (model.width, model.height);
        let max_side = gpu.device.limits().max_texture_dimension_2d;
        if w == 0 || h == 0 || w > max_side || h > max_side {
            return Err(RenderError::Unsupported(format!(
                "camera resolution {w}×{h} (this adapter allows up to {max_side})"
            )));
        }
        if world.lights.len() > MAX_LIGHTS {
            return Err(RenderError::Unsupported(format!(
                "{} lights; the renderer takes at most {MAX_LIGHTS}",
                world.lights.len()
            )));
        }
        let virt = virtual_pinhole(&model)?;
        let dev = &gpu.device;
        let queue = &gpu.queue;

        // ---- geometry ----
        let mesh = Mesh::lit_by(world);
        if mesh.indices.is_empty() {
            return Err(RenderError::Unsupported("the world has no solids".into()));
        }
        let vertex_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vertices"),
            contents: bytemuck::cast_slice(&mesh.vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("indices"),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        });

        // ---- bind group layouts ----
        let uniform = |binding, dynamic: bool, size: u64| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: dynamic,
                min_binding_size: wgpu::BufferSize::new(size),
            },
            count: None,
        };
        let texture = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let sampler = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        };
        let frame_size = std::mem::size_of::<FrameU>() as u64;
        let view_size = std::mem::size_of::<ViewU>() as u64;
        let draw_size = std::mem::size_of::<DrawU>() as u64;
        let post_size = std::mem::size_of::<PostU>() as u64;
        let bgl = |label, entries: &[wgpu::BindGroupLayoutEntry]| {
            dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries,
            })
        };
        let frame_bgl = bgl("frame", &[uniform(0, false, frame_size)]);
        // Each material brings its sampler: tiled ones repeat, face-fitted images clamp.
        let material_bgl = bgl("material", &[texture(0), sampler(4)]);
        let draw_bgl = bgl("draw", &[uniform(0, true, draw_size)]);
        let view_bgl = bgl("view", &[uniform(0, true, view_size)]);
        let post_bgl = bgl(
            "post",
            &[texture(1), sampler(2), uniform(3, false, post_size)],
        );

        // ---- uniforms ----
        let buffer = |label, size, usage| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let uni = wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST;
        let frame_buf = buffer("frame", frame_size, uni);
        let view_buf = buffer("views", SLOT * MAX_SUBFRAMES as u64, uni);
        let draw_buf = buffer("draws", SLOT * mesh.groups.len() as u64, uni);
        let post_buf = buffer("post", post_size, uni);

        // ---- materials ----
        let albedo_sampler = |address_mode| {
            dev.create_sampler(&wgpu::SamplerDescriptor {
                label: Some("albedo"),
                address_mode_u: address_mode,
                address_mode_v: address_mode,
                address_mode_w: address_mode,
                mag_filter: wgpu::FilterMode::Linear,
                min_filter: wgpu::FilterMode::Linear,
                mipmap_filter: wgpu::MipmapFilterMode::Linear,
                // Anisotropic filtering is nearly free on a GPU and costs a third of the
                // frame on lavapipe; software rasterisers get plain trilinear.
                anisotropy_clamp: if gpu.is_software() { 1 } else { 16 },
                ..Default::default()
            })
        };
        let repeat_sampler = albedo_sampler(wgpu::AddressMode::Repeat);
        let clamp_sampler = albedo_sampler(wgpu::AddressMode::ClampToEdge);
        let upload = |t: &materials::MaterialTexture, label: &str| {
            let tex = dev.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width: t.width,
                    height: t.height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: t.mips.len() as u32,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba8Unorm,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            });
            for (level, data) in t.mips.iter().enumerate() {
                let (mw, mh) = ((t.width >> level).max(1), (t.height >> level).max(1));
                queue.write_texture(
                    wgpu::TexelCopyTextureInfo {
                        texture: &tex,
                        mip_level: level as u32,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    data,
                    wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(4 * mw),
                        rows_per_image: Some(mh),
                    },
                    wgpu::Extent3d {
                        width: mw,
                        height: mh,
                        depth_or_array_layers: 1,
                    },
                );
            }
            let view = tex.create_view(&Default::default());
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(label),
                layout: &material_bgl,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(&view),
                    },
                    wgpu::BindGroupEntry {
                        binding: 4,
                        resource: wgpu::BindingResource::Sampler(if t.clamp {
                            &clamp_sampler
                        } else {
                            &repeat_sampler
                        }),
                    },
                ],
            })
        };
        let mut material_bgs = Vec::new();
        let mut material_tiles = Vec::new();
        for (i, (name, m)) in world.materials.iter().enumerate() {
            let t = materials::build(m, world.seed, i, &world.scene_dir)
                .map_err(|e| RenderError::Material(format!("`{name}`: {e}")))?;
            material_tiles.push(t.tile);
            material_bgs.push(upload(&t, name));
        }
        let white = materials::MaterialTexture {
            width: 1,
            height: 1,
            tile: [1.0, 1.0],
            clamp: false,
            mips: vec![vec![255; 4]],
        };
        let white_bg = upload(&white, "white");

        // ---- targets ----
        let target = |label, format, usage| {
            dev.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width: w,
                    height: h,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        use wgpu::TextureFormat as F;
        use wgpu::TextureUsages as U;
        let out_usage = U::RENDER_ATTACHMENT | U::COPY_SRC;
        let aux = options.rgb || options.depth;
        let gray_tex = target("gray", F::R8Unorm, out_usage);
        let rgb_tex = aux.then(|| target("rgb", F::Rgba8Unorm, out_usage));
        let depth_out_tex = aux.then(|| target("depth out", F::R32Float, out_usage));
        let depth_tex = target("depth", F::Depth32Float, U::RENDER_ATTACHMENT);
        let accum_tex = target(
            "accum",
            F::Rgba16Float,
            U::RENDER_ATTACHMENT | U::TEXTURE_BINDING,
        );
        let view_of = |t: &wgpu::Texture| t.create_view(&Default::default());
        let targets = Targets {
            gray: view_of(&gray_tex),
            rgb: rgb_tex.as_ref().map(view_of),
            depth_out: depth_out_tex.as_ref().map(view_of),
            depth: view_of(&depth_tex),
            accum: view_of(&accum_tex),
            gray_tex,
            rgb_tex,
            depth_out_tex,
        };

        // ---- bind groups ----
        let frame_bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &frame_bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: whole(&frame_buf, frame_size),
            }],
        });
        let view_bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout: &view_bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: whole(&view_buf, view_size),
            }],
        });
        let draw_bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("draw"),
            layout: &draw_bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: whole(&draw_buf, draw_size),
            }],
        });
        let post_sampler = dev.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("post"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let post_bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("post"),
            layout: &post_bgl,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&targets.accum),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&post_sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: whole(&post_buf, post_size),
                },
            ],
        });

        // ---- pipelines ----
        let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("scene.wgsl").into()),
        });
        let scene_layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[
                Some(&frame_bgl),
                Some(&material_bgl),
                Some(&draw_bgl),
                Some(&view_bgl),
            ],
            immediate_size: 0,
        });
        let post_layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("post"),
            bind_group_layouts: &[Some(&frame_bgl), Some(&post_bgl)],
            immediate_size: 0,
        });
        let vertex_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Vertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
        };
        let plain = |format| {
            Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })
        };
        let gray_targets = [plain(F::R8Unorm)];
        let aux_targets = [plain(F::R8Unorm), plain(F::Rgba8Unorm), plain(F::R32Float)];
        let out_targets: &[Option<wgpu::ColorTargetState>] =
            if aux { &aux_targets } else { &gray_targets };
        let add = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::One,
            dst_factor: wgpu::BlendFactor::One,
            operation: wgpu::BlendOperation::Add,
        };
        let accum_targets = [Some(wgpu::ColorTargetState {
            format: F::Rgba16Float,
            blend: Some(wgpu::BlendState {
                color: add,
                alpha: add,
            }),
            write_mask: wgpu::ColorWrites::ALL,
        })];
        // The shader specialises on these (see `LIGHTS` in scene.wgsl).
        let noise_on = camera.noise.read > 0.0 || camera.noise.shot > 0.0;
        let spots = world.lights.iter().enumerate().fold(0u32, |m, (i, l)| {
            m | (u32::from(matches!(l, scenes::Light::Spot { .. })) << i)
        });
        // The point lights, summed per vertex on the faces the mesh cut for it (if any).
        let points = if mesh.groups.iter().any(|g| g.vertex_lit) {
            ((1u64 << world.lights.len()) - 1) as u32 & !spots
        } else {
            0
        };
        // Each light's fixed part (see `L0_PX` in scene.wgsl): f32 values, exact in f64.
        let mut light_names = Vec::new();
        for (i, l) in world.lights.iter().enumerate() {
            let u = light_u(l, 1.0);
            let [px, py, pz, ir2] = u.pos_inv_r2;
            let [cr, cg, cb, _] = u.color;
            let [sx, sy, sz, sw] = u.spot;
            let sk = u.spot_k[0];
            for (name, v) in [
                ("PX", px),
                ("PY", py),
                ("PZ", pz),
                ("IR2", ir2),
                ("CR", cr),
                ("CG", cg),
                ("CB", cb),
                ("SX", sx),
                ("SY", sy),
                ("SZ", sz),
                ("SW", sw),
                ("SK", sk),
            ] {
                light_names.push((format!("L{i}_{name}"), f64::from(v)));
            }
        }
        let constants = |vertex_lights: u32| {
            let mut c = vec![
                ("LIGHTS", world.lights.len() as f64),
                ("SPOTS", spots as f64),
                ("NOISE", if noise_on { 1.0 } else { 0.0 }),
                ("VERTEX_LIGHTS", vertex_lights as f64),
                ("DISTORTED", if model.is_distorted() { 1.0 } else { 0.0 }),
            ];
            c.extend(light_names.iter().map(|(n, v)| (n.as_str(), *v)));
            c
        };
        let pixel_constants = constants(0);
        let fs_options = wgpu::PipelineCompilationOptions {
            constants: &pixel_constants,
            ..Default::default()
        };
        let scene_pipeline = |label,
                              fs: &str,
                              targets: &[Option<wgpu::ColorTargetState>],
                              depth: (bool, wgpu::CompareFunction),
                              vertex_lights: u32| {
            let constants = constants(vertex_lights);
            let options = wgpu::PipelineCompilationOptions {
                constants: &constants,
                ..Default::default()
            };
            dev.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&scene_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs_main"),
                    compilation_options: options.clone(),
                    buffers: &[Some(vertex_layout.clone())],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode: Some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: F::Depth32Float,
                    depth_write_enabled: Some(depth.0),
                    depth_compare: Some(depth.1),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(fs),
                    compilation_options: options,
                    targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        use wgpu::CompareFunction as Cmp;
        // Both variants, unless no face is lit per vertex (then they are the same).
        let lit = |label, fs, targets, depth| {
            let pixel = scene_pipeline(label, fs, targets, depth, 0);
            let vertex = if points == 0 {
                pixel.clone()
            } else {
                scene_pipeline(label, fs, targets, depth, points)
            };
            Lit { pixel, vertex }
        };
        let direct = lit(
            "direct",
            if aux { "fs_gray_aux" } else { "fs_gray" },
            out_targets,
            (true, Cmp::Less),
        );
        // Additive blending alone would sum every surface along a ray: a depth pre-pass
        // first, then only the fragment at exactly that depth adds.
        let masked = [Some(wgpu::ColorTargetState {
            format: F::Rgba16Float,
            blend: None,
            write_mask: wgpu::ColorWrites::empty(),
        })];
        let depth_only = scene_pipeline(
            "depth pre-pass",
            "fs_depth_only",
            &masked,
            (true, Cmp::Less),
            0,
        );
        let accum = lit(
            "accumulate",
            "fs_accum",
            &accum_targets,
            (false, Cmp::Equal),
        );
        let post = dev.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("post"),
            layout: Some(&post_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_full"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some(if aux { "fs_post_aux" } else { "fs_post" }),
                compilation_options: fs_options.clone(),
                targets: out_targets,
            }),
            multiview_mask: None,
            cache: None,
        });

        // ---- readback slots ----
        let staging = |label, bytes_per_px: u32| {
            buffer(
                label,
                (padded_row(w * bytes_per_px) * h) as u64,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            )
        };
        let slot = || Slot {
            gray: staging("gray staging", 1),
            rgb: aux.then(|| staging("rgb staging", 4)),
            depth: aux.then(|| staging("depth staging", 4)),
            submission: None,
            mapped_ok: Arc::new(AtomicU32::new(0)),
            mapped_err: Arc::new(AtomicU32::new(0)),
        };
        let slots = [slot(), slot()];

        // Static uniforms: the post pass's camera, each draw's material.
        let post_u = PostU {
            k: [model.fx, model.fy, model.cx, model.cy].map(|v| v as f32),
            virt: virt.map(|v| v as f32),
            dist: model.distortion.map(|v| v as f32),
            size: [w as f32, h as f32, 0.0, 0.0],
        };
        queue.write_buffer(&post_buf, 0, bytemuck::bytes_of(&post_u));
        let draws: Vec<Draw> = mesh
            .groups
            .iter()
            .map(|g| Draw {
                material: g.material,
                owner: g.owner.clone(),
                first: g.first_index,
                count: g.index_count,
                plain: None,
                vertex_lit: g.vertex_lit,
            })
            .collect();

        let ambient = world.ambient.color.map(|c| c * world.ambient.intensity);
        let r = Renderer {
            model,
            virt,
            options,
            world_lights: world.lights.clone(),
            ambient,
            seed: world.seed,
            gain: camera.gain,
            noise: [camera.noise.read, camera.noise.shot],
            pipelines: Pipelines {
                direct,
                depth_only,
                accum,
                post,
            },
            targets,
            vertex_buf,
            index_buf,
            frame_buf,
            view_buf,
            draw_buf,
            frame_bg,
            view_bg,
            draw_bg,
            post_bg,
            material_bgs,
            white_bg,
            material_tiles,
            draws,
            slots,
            next_slot: 0,
            in_flight: VecDeque::new(),
            out_gray: vec![0; (w * h) as usize],
            out_rgb: if options.rgb {
                vec![0; (4 * w * h) as usize]
            } else {
                Vec::new()
            },
            out_depth: if options.depth {
                vec![0.0; (w * h) as usize]
            } else {
                Vec::new()
            },
            gpu,
        };
        for i in 0..r.draws.len() {
            r.write_draw(i);
        }
        Ok(r)
    }

    /// The camera this renderer draws: what the VO must be told.
    pub fn camera(&self) -> &CameraModel {
        &self.model
    }

    /// Adapter name and backend, for logs and `metrics.json`'s `timing.adapter`.
    pub fn adapter_info(&self) -> String {
        self.gpu.adapter_info()
    }

    /// Render one frame and wait for it.
    pub fn render(&mut self, req: &FrameRequest) -> Result<Frame<'_>, RenderError> {
        if !self.in_flight.is_empty() {
            return Err(RenderError::Request(
                "render() with frames in flight; collect() them first".into(),
            ));
        }
        self.submit(req)?;
        self.collect()
    }

    /// Frames submitted and not yet collected.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Start a frame without waiting for it (at most two in flight). The device renders
    /// while the caller goes on; [`collect`](Self::collect) returns frames in order.
    pub fn submit(&mut self, req: &FrameRequest) -> Result<(), RenderError> {
        let n = req.poses.len();
        if n == 0 || n > MAX_SUBFRAMES {
            return Err(RenderError::Request(format!(
                "{n} poses; give 1 to {MAX_SUBFRAMES}"
            )));
        }
        if req.lights.lights.len() != self.world_lights.len() {
            return Err(RenderError::Request(format!(
                "light state for {} lights, the world has {}",
                req.lights.lights.len(),
                self.world_lights.len()
            )));
        }
        if self.in_flight.len() >= 2 {
            return Err(RenderError::Request(
                "two frames already in flight; collect() one first".into(),
            ));
        }
        let direct = !self.model.is_distorted() && n == 1;
        self.write_frame(req);
        let k = if direct {
            [self.model.fx, self.model.fy, self.model.cx, self.model.cy]
        } else {
            self.virt
        };
        let proj = projection(k, self.model.width, self.model.height);
        for (i, pose) in req.poses.iter().enumerate() {
            let view = pose.inverse().to_homogeneous();
            let u = ViewU {
                view_proj: cols(&(proj * view)),
                view: cols(&view),
                weight: [1.0 / n as f32, 0.0, 0.0, 0.0],
            };
            self.gpu
                .queue
                .write_buffer(&self.view_buf, i as u64 * SLOT, bytemuck::bytes_of(&u));
        }
        self.apply_plain(req.plain_surfaces);

        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        if direct {
            let (colors, n_out) = self.out_attachments();
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("direct"),
                color_attachments: &colors[..n_out],
                depth_stencil_attachment: Some(self.depth_attachment()),
                ..Default::default()
            });
            self.draw_scene(&mut pass, self.pipelines.direct.both(), 0);
        } else {
            for i in 0..n {
                let load = if i == 0 {
                    wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT)
                } else {
                    wgpu::LoadOp::Load
                };
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("accumulate"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &self.targets.accum,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load,
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: Some(self.depth_attachment()),
                    ..Default::default()
                });
                let depth_only = &self.pipelines.depth_only;
                self.draw_scene(&mut pass, [depth_only, depth_only], i);
                self.draw_scene(&mut pass, self.pipelines.accum.both(), i);
            }
            let (colors, n_out) = self.out_attachments();
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("post"),
                color_attachments: &colors[..n_out],
                ..Default::default()
            });
            pass.set_pipeline(&self.pipelines.post);
            pass.set_bind_group(0, &self.frame_bg, &[]);
            pass.set_bind_group(1, &self.post_bg, &[]);
            pass.draw(0..3, 0..1);
        }

        let slot_index = self.next_slot;
        self.next_slot ^= 1;
        let (w, h) = (self.model.width, self.model.height);
        let slot = &self.slots[slot_index];
        let copy = |enc: &mut wgpu::CommandEncoder, tex: &wgpu::Texture, buf, bpp: u32| {
            enc.copy_texture_to_buffer(
                tex.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: buf,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(padded_row(w * bpp)),
                        rows_per_image: Some(h),
                    },
                },
                wgpu::Extent3d {
                    width: w,
                    height: h,
                    depth_or_array_layers: 1,
                },
            )
        };
        copy(&mut enc, &self.targets.gray_tex, &slot.gray, 1);
        if let (Some(t), Some(b)) = (&self.targets.rgb_tex, &slot.rgb) {
            copy(&mut enc, t, b, 4);
        }
        if let (Some(t), Some(b)) = (&self.targets.depth_out_tex, &slot.depth) {
            copy(&mut enc, t, b, 4);
        }
        let index = self.gpu.queue.submit([enc.finish()]);
        slot.mapped_ok.store(0, Ordering::SeqCst);
        slot.mapped_err.store(0, Ordering::SeqCst);
        for b in slot.buffers() {
            let (ok, err) = (slot.mapped_ok.clone(), slot.mapped_err.clone());
            b.map_async(wgpu::MapMode::Read, .., move |r| {
                if r.is_ok() { ok } else { err }.fetch_add(1, Ordering::SeqCst);
            });
        }
        self.slots[slot_index].submission = Some(index);
        self.in_flight.push_back(slot_index);
        Ok(())
    }

    /// Wait for the oldest frame in flight and read it back.
    pub fn collect(&mut self) -> Result<Frame<'_>, RenderError> {
        let Some(slot_index) = self.in_flight.pop_front() else {
            return Err(RenderError::Request("no frame in flight".into()));
        };
        let slot = &mut self.slots[slot_index];
        let submission = slot.submission.take();
        self.gpu
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: submission,
                timeout: Some(FRAME_TIMEOUT),
            })
            .map_err(|e| RenderError::Device(format!("waiting for a frame: {e}")))?;
        let want = slot.buffers().count() as u32;
        // Where threads share the device (the tests do), another thread's poll may be the one
        // running our map callbacks and may not have finished when ours returns: wait until
        // every callback has reported, within a bound.
        let reported = |slot: &Slot| {
            slot.mapped_ok.load(Ordering::SeqCst) + slot.mapped_err.load(Ordering::SeqCst)
        };
        let until = std::time::Instant::now() + CALLBACK_WAIT;
        while reported(slot) < want && std::time::Instant::now() < until {
            let _ = self.gpu.device.poll(wgpu::PollType::Poll);
            std::thread::yield_now();
        }
        if slot.mapped_err.load(Ordering::SeqCst) > 0
            || slot.mapped_ok.load(Ordering::SeqCst) != want
        {
            for b in slot.buffers() {
                b.unmap();
            }
            return Err(RenderError::Device("reading a frame back failed".into()));
        }
        let (w, h) = (self.model.width as usize, self.model.height as usize);
        let unpad = |buf: &wgpu::Buffer, bpp: usize, out: &mut [u8]| -> Result<(), RenderError> {
            let stride = padded_row((w * bpp) as u32) as usize;
            {
                let data = buf
                    .get_mapped_range(..)
                    .map_err(|e| RenderError::Device(format!("mapping a frame: {e}")))?;
                for (row, dst) in out.chunks_exact_mut(w * bpp).enumerate().take(h) {
                    dst.copy_from_slice(&data[row * stride..row * stride + w * bpp]);
                }
            }
            buf.unmap();
            Ok(())
        };
        unpad(&slot.gray, 1, &mut self.out_gray)?;
        if let Some(b) = &slot.rgb {
            if self.options.rgb {
                unpad(b, 4, &mut self.out_rgb)?;
            } else {
                b.unmap();
            }
        }
        if let Some(b) = &slot.depth {
            if self.options.depth {
                unpad(b, 4, bytemuck::cast_slice_mut(&mut self.out_depth))?;
            } else {
                b.unmap();
            }
        }
        Ok(Frame {
            width: self.model.width,
            height: self.model.height,
            gray: &self.out_gray,
            rgb: self.options.rgb.then_some(&self.out_rgb[..]),
            depth: self.options.depth.then_some(&self.out_depth[..]),
        })
    }

    /// The output attachments (gray, then rgb and depth when asked for) and how many.
    fn out_attachments(&self) -> ([Option<wgpu::RenderPassColorAttachment<'_>>; 3], usize) {
        let att = |view| {
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })
        };
        match (&self.targets.rgb, &self.targets.depth_out) {
            (Some(rgb), Some(d)) => ([att(&self.targets.gray), att(rgb), att(d)], 3),
            _ => ([att(&self.targets.gray), None, None], 1),
        }
    }

    fn depth_attachment(&self) -> wgpu::RenderPassDepthStencilAttachment<'_> {
        wgpu::RenderPassDepthStencilAttachment {
            view: &self.targets.depth,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
            stencil_ops: None,
        }
    }

    fn draw_scene(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        pipelines: [&wgpu::RenderPipeline; 2],
        view: usize,
    ) {
        let mut current = None;
        pass.set_bind_group(0, &self.frame_bg, &[]);
        pass.set_bind_group(3, &self.view_bg, &[(view as u64 * SLOT) as u32]);
        pass.set_vertex_buffer(0, self.vertex_buf.slice(..));
        pass.set_index_buffer(self.index_buf.slice(..), wgpu::IndexFormat::Uint32);
        for (i, d) in self.draws.iter().enumerate() {
            if current != Some(d.vertex_lit) {
                pass.set_pipeline(pipelines[usize::from(d.vertex_lit)]);
                current = Some(d.vertex_lit);
            }
            let bg = if d.plain.is_some() {
                &self.white_bg
            } else {
                &self.material_bgs[d.material]
            };
            pass.set_bind_group(1, bg, &[]);
            pass.set_bind_group(2, &self.draw_bg, &[(i as u64 * SLOT) as u32]);
            pass.draw_indexed(d.first..d.first + d.count, 0, 0..1);
        }
    }

    fn write_frame(&self, req: &FrameRequest) {
        let mut u = FrameU::zeroed();
        let a = req.lights.ambient;
        u.ambient = [
            self.ambient[0] * a,
            self.ambient[1] * a,
            self.ambient[2] * a,
            0.0,
        ];
        let [read, shot] = self.noise;
        u.sensor = [self.gain * req.exposure_scale * 255.0, read, shot, 0.0];
        u.seed = noise_seed(self.seed, req.frame_index);
        for (i, (l, s)) in self.world_lights.iter().zip(&req.lights.lights).enumerate() {
            let k = light_intensity(l) * s;
            u.lights[i] = light_u(l, k);
            u.light_k[i / 4][i % 4] = k;
        }
        self.gpu
            .queue
            .write_buffer(&self.frame_buf, 0, bytemuck::bytes_of(&u));
    }

    fn write_draw(&self, i: usize) {
        let d = &self.draws[i];
        let u = match d.plain {
            Some(c) => DrawU {
                tint: [c[0], c[1], c[2], 1.0],
                inv_period: [1.0, 1.0, 0.0, 0.0],
            },
            None => {
                let t = self.material_tiles[d.material];
                DrawU {
                    tint: [1.0; 4],
                    inv_period: [1.0 / t[0], 1.0 / t[1], 0.0, 0.0],
                }
            }
        };
        self.gpu
            .queue
            .write_buffer(&self.draw_buf, i as u64 * SLOT, bytemuck::bytes_of(&u));
    }

    /// Bring each draw's override in line with the request, writing only what changed.
    fn apply_plain(&mut self, plain: &[PlainSurface]) {
        for i in 0..self.draws.len() {
            let want = plain
                .iter()
                .rev()
                .find(|p| p.target == self.draws[i].owner)
                .map(|p| p.color);
            if want != self.draws[i].plain {
                self.draws[i].plain = want;
                self.write_draw(i);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector4;

    #[test]
    fn projection_puts_points_on_opencv_pixels() {
        let k = [300.0, 310.0, 319.5, 239.5];
        let p = projection(k, 640, 480);
        for &(x, y, z) in &[(0.0, 0.0, 2.0), (0.5, -0.3, 1.5), (-1.0, 0.8, 4.0)] {
            let c = p * Vector4::new(x, y, z, 1.0);
            let (nx, ny, nz) = (c.x / c.w, c.y / c.w, c.z / c.w);
            // Framebuffer coordinates, then OpenCV pixels (-0.5).
            let u = (nx + 1.0) / 2.0 * 640.0 - 0.5;
            let v = (1.0 - ny) / 2.0 * 480.0 - 0.5;
            assert!((u - (k[0] * x / z + k[2])).abs() < 1e-9);
            assert!((v - (k[1] * y / z + k[3])).abs() < 1e-9);
            assert!((0.0..1.0).contains(&nz));
        }
    }

    #[test]
    fn virtual_pinhole_covers_the_distorted_image() {
        let mut m = CameraModel::from_scene(&scenes::Camera::default());
        m.distortion = [-0.2, 0.03, 0.001, -0.001];
        let v = virtual_pinhole(&m).unwrap();
        // Every border pixel of the distorted image lands inside the virtual image.
        for px in [
            Vector2::new(-0.5, -0.5),
            Vector2::new(639.5, 479.5),
            Vector2::new(320.0, -0.5),
            Vector2::new(-0.5, 240.0),
        ] {
            let r = m.unproject(px);
            let (u, vv) = (v[0] * r.x + v[2], v[1] * r.y + v[3]);
            assert!((-0.5 - 1e-6..=639.5 + 1e-6).contains(&u), "{u}");
            assert!((-0.5 - 1e-6..=479.5 + 1e-6).contains(&vv), "{vv}");
        }
    }

    /// The uniform buffers are read by the vertex stages alone: on lavapipe a fragment
    /// stage's uniform load is a per-lane gather (see `L0_PX` in scene.wgsl).
    #[test]
    fn only_vertex_stages_read_uniform_buffers() {
        let src = include_str!("scene.wgsl");
        let vertex_side = ["vs_main", "vs_full", "vertex_light"];
        let mut rest = src;
        let mut seen = 0;
        while let Some(at) = rest.find("\nfn ") {
            rest = &rest[at + 4..];
            let name = &rest[..rest.find('(').unwrap()];
            // The body: up to the brace that closes the first one.
            let open = rest.find('{').unwrap();
            let mut depth = 0;
            let close = rest[open..]
                .char_indices()
                .find(|&(_, c)| {
                    depth += match c {
                        '{' => 1,
                        '}' => -1,
                        _ => 0,
                    };
                    depth == 0
                })
                .unwrap()
                .0;
            let body = &rest[open..open + close];
            seen += 1;
            if vertex_side.contains(&name) {
                continue;
            }
            for u in ["frame.", "draw.", "view.", "post."] {
                assert!(!body.contains(u), "fn {name} reads `{u}`");
            }
        }
        assert!(seen > 10, "{seen} functions found");
    }

    #[test]
    fn noise_seeds_differ_by_frame_and_scene() {
        assert_ne!(noise_seed(1, 0), noise_seed(1, 1));
        assert_ne!(noise_seed(1, 0), noise_seed(2, 0));
        assert_eq!(noise_seed(5, 9), noise_seed(5, 9));
    }
}
