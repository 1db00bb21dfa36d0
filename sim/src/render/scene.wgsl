// The camera image of an indoor scene: Lambert surfaces under ambient, point and spot
// lights, then the sensor (gain, saturation, read + shot noise).
//
// Two paths share this file:
// - direct: one pass straight into the R8 gray target (no distortion, no motion blur);
// - accumulate + post: sub-frames summed into an Rgba16Float target (rgb radiance, alpha
//   depth; a depth pre-pass per sub-frame, so only the visible surface adds), then a
//   full-screen pass that applies Brown–Conrady distortion and the sensor.

const MAX_LIGHTS: u32 = 16u;

// Fixed per renderer (the world's light count, the camera's noise), so the shader never
// branches on a uniform: lavapipe (Mesa 22.x) "inlines" uniforms that feed an `if` or a
// loop bound and then recompiles the fragment shader on every draw — milliseconds per
// frame. As pipeline constants they fold away, and the light loop unrolls.
override LIGHTS: u32 = 0u;
// Bit k set: light k is a spot (only spots pay for the cone).
override SPOTS: u32 = 0u;
// Bit k set: light k is summed per vertex (the point lights, in the pipelines that draw the
// faces the mesh cut for it); the others per pixel.
override VERTEX_LIGHTS: u32 = 0u;
override NOISE: bool = false;

struct Light {
    pos_inv_r2: vec4f,  // xyz position (world), 1 / range²
    color: vec4f,       // rgb × intensity × run-time scale, unused
    spot: vec4f,        // spot direction (unit), cos of the cone half-angle (points: -2)
    spot_k: vec4f,      // 1 / (cos where the cone starts to fade − cos of the half-angle)
};

struct Frame {
    ambient: vec4f,       // rgb × intensity × scale, unused
    sensor: vec4f,        // gain × 255, read sigma, shot factor, unused
    seed: vec4u,          // noise seed words
    lights: array<Light, MAX_LIGHTS>,
};

struct View {
    view_proj: mat4x4f,
    view: mat4x4f,        // world → camera (x right, y down, z forward)
    weight: vec4f,        // sub-frame weight
};

struct Draw {
    tint: vec4f,
    inv_period: vec4f,    // 1 / tile size in metres (u, v)
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var tex_sampler: sampler;
@group(1) @binding(0) var albedo_tex: texture_2d<f32>;
@group(2) @binding(0) var<uniform> draw: Draw;
@group(3) @binding(0) var<uniform> view: View;

struct VsIn {
    @location(0) pos: vec3f,
    @location(1) normal: vec3f,
    @location(2) uv: vec2f,
};

struct VsOut {
    // Invariant: the depth pre-pass and the accumulating pass must agree to the bit.
    @builtin(position) @invariant clip: vec4f,
    @location(0) world: vec3f,
    @location(1) normal: vec3f,
    @location(2) uv: vec2f,
    @location(3) depth: f32,
    @location(4) lit: vec3f,          // irradiance of the per-vertex lights
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    let p = vec4f(v.pos, 1.0);
    o.clip = view.view_proj * p;
    o.world = v.pos;
    o.normal = v.normal;
    o.uv = v.uv * draw.inv_period.xy;
    o.depth = (view.view * p).z;
    o.lit = vertex_light(v.normal, v.pos);
    return o;
}

// Irradiance from one light at point `p` with unit normal `n`: Lambert, inverse-square
// windowed smoothly to zero at the range, times a spot's soft-edged cone. Division-free:
// one inverse square root.
fn light(l: Light, n: vec3f, p: vec3f, spot: bool) -> vec3f {
    let to_light = l.pos_inv_r2.xyz - p;
    let d2 = max(dot(to_light, to_light), 1e-4);
    let inv_d = inverseSqrt(d2);
    let ndl = max(dot(n, to_light), 0.0) * inv_d;
    let x2 = d2 * l.pos_inv_r2.w;
    let window = clamp(1.0 - x2 * x2, 0.0, 1.0);
    var a = ndl * window * window * inv_d * inv_d;
    if spot {
        let t = clamp((-dot(to_light, l.spot.xyz) * inv_d - l.spot.w) * l.spot_k.x, 0.0, 1.0);
        a *= t * t * (3.0 - 2.0 * t);
    }
    return l.color.rgb * a;
}

// Irradiance of the per-vertex lights (point lights only) at a vertex, interpolated over
// the face: the mesh cuts those faces finely enough that this stays within a gray level.
fn vertex_light(n: vec3f, p: vec3f) -> vec3f {
    var e = vec3f(0.0);
    if LIGHTS > 0u && (VERTEX_LIGHTS & 1u) != 0u { e += light(frame.lights[0], n, p, false); }
    if LIGHTS > 1u && (VERTEX_LIGHTS & 2u) != 0u { e += light(frame.lights[1], n, p, false); }
    if LIGHTS > 2u && (VERTEX_LIGHTS & 4u) != 0u { e += light(frame.lights[2], n, p, false); }
    if LIGHTS > 3u && (VERTEX_LIGHTS & 8u) != 0u { e += light(frame.lights[3], n, p, false); }
    if LIGHTS > 4u && (VERTEX_LIGHTS & 16u) != 0u { e += light(frame.lights[4], n, p, false); }
    if LIGHTS > 5u && (VERTEX_LIGHTS & 32u) != 0u { e += light(frame.lights[5], n, p, false); }
    if LIGHTS > 6u && (VERTEX_LIGHTS & 64u) != 0u { e += light(frame.lights[6], n, p, false); }
    if LIGHTS > 7u && (VERTEX_LIGHTS & 128u) != 0u { e += light(frame.lights[7], n, p, false); }
    if LIGHTS > 8u && (VERTEX_LIGHTS & 256u) != 0u { e += light(frame.lights[8], n, p, false); }
    if LIGHTS > 9u && (VERTEX_LIGHTS & 512u) != 0u { e += light(frame.lights[9], n, p, false); }
    if LIGHTS > 10u && (VERTEX_LIGHTS & 1024u) != 0u { e += light(frame.lights[10], n, p, false); }
    if LIGHTS > 11u && (VERTEX_LIGHTS & 2048u) != 0u { e += light(frame.lights[11], n, p, false); }
    if LIGHTS > 12u && (VERTEX_LIGHTS & 4096u) != 0u { e += light(frame.lights[12], n, p, false); }
    if LIGHTS > 13u && (VERTEX_LIGHTS & 8192u) != 0u { e += light(frame.lights[13], n, p, false); }
    if LIGHTS > 14u && (VERTEX_LIGHTS & 16384u) != 0u { e += light(frame.lights[14], n, p, false); }
    if LIGHTS > 15u && (VERTEX_LIGHTS & 32768u) != 0u { e += light(frame.lights[15], n, p, false); }
    return e;
}

// Linear radiance of a surface point (albedo × irradiance). Unrolled by hand with constant
// indices: LIGHTS, SPOTS and VERTEX_LIGHTS are pipeline constants, so the unused lines fold
// away.
fn shade(i: VsOut) -> vec3f {
    let n = normalize(i.normal);
    let p = i.world;
    var e = frame.ambient.rgb;
    if VERTEX_LIGHTS != 0u { e += i.lit; }
    if LIGHTS > 0u && (VERTEX_LIGHTS & 1u) == 0u { e += light(frame.lights[0], n, p, (SPOTS & 1u) != 0u); }
    if LIGHTS > 1u && (VERTEX_LIGHTS & 2u) == 0u { e += light(frame.lights[1], n, p, (SPOTS & 2u) != 0u); }
    if LIGHTS > 2u && (VERTEX_LIGHTS & 4u) == 0u { e += light(frame.lights[2], n, p, (SPOTS & 4u) != 0u); }
    if LIGHTS > 3u && (VERTEX_LIGHTS & 8u) == 0u { e += light(frame.lights[3], n, p, (SPOTS & 8u) != 0u); }
    if LIGHTS > 4u && (VERTEX_LIGHTS & 16u) == 0u { e += light(frame.lights[4], n, p, (SPOTS & 16u) != 0u); }
    if LIGHTS > 5u && (VERTEX_LIGHTS & 32u) == 0u { e += light(frame.lights[5], n, p, (SPOTS & 32u) != 0u); }
    if LIGHTS > 6u && (VERTEX_LIGHTS & 64u) == 0u { e += light(frame.lights[6], n, p, (SPOTS & 64u) != 0u); }
    if LIGHTS > 7u && (VERTEX_LIGHTS & 128u) == 0u { e += light(frame.lights[7], n, p, (SPOTS & 128u) != 0u); }
    if LIGHTS > 8u && (VERTEX_LIGHTS & 256u) == 0u { e += light(frame.lights[8], n, p, (SPOTS & 256u) != 0u); }
    if LIGHTS > 9u && (VERTEX_LIGHTS & 512u) == 0u { e += light(frame.lights[9], n, p, (SPOTS & 512u) != 0u); }
    if LIGHTS > 10u && (VERTEX_LIGHTS & 1024u) == 0u { e += light(frame.lights[10], n, p, (SPOTS & 1024u) != 0u); }
    if LIGHTS > 11u && (VERTEX_LIGHTS & 2048u) == 0u { e += light(frame.lights[11], n, p, (SPOTS & 2048u) != 0u); }
    if LIGHTS > 12u && (VERTEX_LIGHTS & 4096u) == 0u { e += light(frame.lights[12], n, p, (SPOTS & 4096u) != 0u); }
    if LIGHTS > 13u && (VERTEX_LIGHTS & 8192u) == 0u { e += light(frame.lights[13], n, p, (SPOTS & 8192u) != 0u); }
    if LIGHTS > 14u && (VERTEX_LIGHTS & 16384u) == 0u { e += light(frame.lights[14], n, p, (SPOTS & 16384u) != 0u); }
    if LIGHTS > 15u && (VERTEX_LIGHTS & 32768u) == 0u { e += light(frame.lights[15], n, p, (SPOTS & 32768u) != 0u); }
    let albedo = textureSample(albedo_tex, tex_sampler, i.uv).rgb * draw.tint.rgb;
    return albedo * e;
}

fn luma(c: vec3f) -> f32 {
    return dot(c, vec3f(0.2126, 0.7152, 0.0722));
}

// A well-mixed 32-bit integer hash (Wellons' "lowbias32"): two multiplies.
fn hash32(v: u32) -> u32 {
    var x = v;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

// One standard normal sample per pixel per frame, from one hash of (pixel, frame seed): the
// sum of its four bytes (Irwin–Hall, n = 4: mean 510, sd 147.8) is close to Gaussian out to
// ±3.4σ, and needs no log, cos or square root.
fn gauss(pix: vec2u) -> f32 {
    let h = hash32(hash32((pix.x | (pix.y << 16u)) ^ frame.seed.x) ^ frame.seed.y);
    let s = (h & 0xffu) + ((h >> 8u) & 0xffu) + ((h >> 16u) & 0xffu) + (h >> 24u);
    return (f32(s) - 510.0) * (1.0 / 147.80054);
}

// The sensor: level = radiance × gain × 255, plus noise, rounded and saturated, as unorm.
fn sensor(radiance: f32, pix: vec2u) -> f32 {
    var level = radiance * frame.sensor.x;
    if NOISE {
        let s = max(level, 0.0);
        let sigma = sqrt(frame.sensor.y * frame.sensor.y + frame.sensor.z * min(s, 255.0));
        level += sigma * gauss(pix);
    }
    return clamp(round(level), 0.0, 255.0) / 255.0;
}

@fragment
fn fs_gray(i: VsOut) -> @location(0) f32 {
    return sensor(luma(shade(i)), vec2u(i.clip.xy));
}

struct AuxOut {
    @location(0) gray: f32,
    @location(1) rgb: vec4f,
    @location(2) depth: f32,
};

@fragment
fn fs_gray_aux(i: VsOut) -> AuxOut {
    let c = shade(i);
    var o: AuxOut;
    o.gray = sensor(luma(c), vec2u(i.clip.xy));
    o.rgb = vec4f(clamp(c * frame.sensor.x / 255.0, vec3f(0.0), vec3f(1.0)), 1.0);
    o.depth = i.depth;
    return o;
}

// Depth pre-pass of a sub-frame: colour writes are masked off.
@fragment
fn fs_depth_only() -> @location(0) vec4f {
    return vec4f(0.0);
}

// Adds the visible surface only (depth test Equal after the pre-pass), weighted.
@fragment
fn fs_accum(i: VsOut) -> @location(0) vec4f {
    return vec4f(shade(i), i.depth) * view.weight.x;
}

// ---- post pass: distortion and sensor over the accumulated sub-frames ----

struct Post {
    k: vec4f,        // real fx, fy, cx, cy (distorted output)
    virt: vec4f,     // virtual pinhole fx, fy, cx, cy of the accumulated image
    dist: vec4f,     // k1, k2, p1, p2
    size: vec4f,     // accumulated image width, height
};

// Bindings 1..3 of group 1, so they never collide with the scene pass's albedo texture.
@group(1) @binding(1) var accum_tex: texture_2d<f32>;
@group(1) @binding(2) var accum_sampler: sampler;
@group(1) @binding(3) var<uniform> post: Post;

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> @builtin(position) vec4f {
    let x = f32(i32(i & 1u) * 4 - 1);
    let y = f32(i32(i >> 1u) * 4 - 1);
    return vec4f(x, y, 0.0, 1.0);
}

// Where output pixel `frag` (framebuffer coordinates) samples the undistorted image.
fn source_uv(frag: vec2f) -> vec2f {
    let px = frag - vec2f(0.5);                       // OpenCV pixel coordinates
    let xd = (px - post.k.zw) / post.k.xy;
    var x = xd;
    for (var it = 0; it < 10; it++) {                 // undistort by fixed-point iteration
        let r2 = dot(x, x);
        let radial = 1.0 + post.dist.x * r2 + post.dist.y * r2 * r2;
        let dx = 2.0 * post.dist.z * x.x * x.y + post.dist.w * (r2 + 2.0 * x.x * x.x);
        let dy = post.dist.z * (r2 + 2.0 * x.y * x.y) + 2.0 * post.dist.w * x.x * x.y;
        x = (xd - vec2f(dx, dy)) / radial;
    }
    let src = x * post.virt.xy + post.virt.zw + vec2f(0.5);
    return src / post.size.xy;
}

@fragment
fn fs_post(@builtin(position) frag: vec4f) -> @location(0) f32 {
    let c = textureSampleLevel(accum_tex, accum_sampler, source_uv(frag.xy), 0.0);
    return sensor(luma(c.rgb), vec2u(frag.xy));
}

@fragment
fn fs_post_aux(@builtin(position) frag: vec4f) -> AuxOut {
    let uv = source_uv(frag.xy);
    let c = textureSampleLevel(accum_tex, accum_sampler, uv, 0.0);
    let texel = vec2i(clamp(floor(uv * post.size.xy), vec2f(0.0), post.size.xy - vec2f(1.0)));
    var o: AuxOut;
    o.gray = sensor(luma(c.rgb), vec2u(frag.xy));
    o.rgb = vec4f(clamp(c.rgb * frame.sensor.x / 255.0, vec3f(0.0), vec3f(1.0)), 1.0);
    o.depth = textureLoad(accum_tex, texel, 0).a;
    return o;
}
