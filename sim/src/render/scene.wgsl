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
// The camera has lens distortion (else the post pass, there for motion blur alone, reads
// the accumulated image texel for texel).
override DISTORTED: bool = true;

// What the fragment stage needs of the lights, as pipeline constants: on lavapipe (Mesa
// 22.x) a uniform-buffer load in a fragment shader is a per-lane gather with a bounds check
// (~20 instructions per value and 8 pixels, since lane 0 may be masked off), which cost
// nearly half of the shading. Light k's position, 1 / range², colour (× intensity, ×
// run-time factor in `Light::color`), spot direction, cos of the half-angle and 1 / fade
// width; the run-time factors and every other per-frame value reach the fragment stage as
// flat inputs, loaded once per vertex.
override L0_PX: f32 = 0.0; override L0_PY: f32 = 0.0; override L0_PZ: f32 = 0.0; override L0_IR2: f32 = 0.0; override L0_CR: f32 = 0.0; override L0_CG: f32 = 0.0; override L0_CB: f32 = 0.0; override L0_SX: f32 = 0.0; override L0_SY: f32 = 0.0; override L0_SZ: f32 = 0.0; override L0_SW: f32 = -2.0; override L0_SK: f32 = 1.0;
override L1_PX: f32 = 0.0; override L1_PY: f32 = 0.0; override L1_PZ: f32 = 0.0; override L1_IR2: f32 = 0.0; override L1_CR: f32 = 0.0; override L1_CG: f32 = 0.0; override L1_CB: f32 = 0.0; override L1_SX: f32 = 0.0; override L1_SY: f32 = 0.0; override L1_SZ: f32 = 0.0; override L1_SW: f32 = -2.0; override L1_SK: f32 = 1.0;
override L2_PX: f32 = 0.0; override L2_PY: f32 = 0.0; override L2_PZ: f32 = 0.0; override L2_IR2: f32 = 0.0; override L2_CR: f32 = 0.0; override L2_CG: f32 = 0.0; override L2_CB: f32 = 0.0; override L2_SX: f32 = 0.0; override L2_SY: f32 = 0.0; override L2_SZ: f32 = 0.0; override L2_SW: f32 = -2.0; override L2_SK: f32 = 1.0;
override L3_PX: f32 = 0.0; override L3_PY: f32 = 0.0; override L3_PZ: f32 = 0.0; override L3_IR2: f32 = 0.0; override L3_CR: f32 = 0.0; override L3_CG: f32 = 0.0; override L3_CB: f32 = 0.0; override L3_SX: f32 = 0.0; override L3_SY: f32 = 0.0; override L3_SZ: f32 = 0.0; override L3_SW: f32 = -2.0; override L3_SK: f32 = 1.0;
override L4_PX: f32 = 0.0; override L4_PY: f32 = 0.0; override L4_PZ: f32 = 0.0; override L4_IR2: f32 = 0.0; override L4_CR: f32 = 0.0; override L4_CG: f32 = 0.0; override L4_CB: f32 = 0.0; override L4_SX: f32 = 0.0; override L4_SY: f32 = 0.0; override L4_SZ: f32 = 0.0; override L4_SW: f32 = -2.0; override L4_SK: f32 = 1.0;
override L5_PX: f32 = 0.0; override L5_PY: f32 = 0.0; override L5_PZ: f32 = 0.0; override L5_IR2: f32 = 0.0; override L5_CR: f32 = 0.0; override L5_CG: f32 = 0.0; override L5_CB: f32 = 0.0; override L5_SX: f32 = 0.0; override L5_SY: f32 = 0.0; override L5_SZ: f32 = 0.0; override L5_SW: f32 = -2.0; override L5_SK: f32 = 1.0;
override L6_PX: f32 = 0.0; override L6_PY: f32 = 0.0; override L6_PZ: f32 = 0.0; override L6_IR2: f32 = 0.0; override L6_CR: f32 = 0.0; override L6_CG: f32 = 0.0; override L6_CB: f32 = 0.0; override L6_SX: f32 = 0.0; override L6_SY: f32 = 0.0; override L6_SZ: f32 = 0.0; override L6_SW: f32 = -2.0; override L6_SK: f32 = 1.0;
override L7_PX: f32 = 0.0; override L7_PY: f32 = 0.0; override L7_PZ: f32 = 0.0; override L7_IR2: f32 = 0.0; override L7_CR: f32 = 0.0; override L7_CG: f32 = 0.0; override L7_CB: f32 = 0.0; override L7_SX: f32 = 0.0; override L7_SY: f32 = 0.0; override L7_SZ: f32 = 0.0; override L7_SW: f32 = -2.0; override L7_SK: f32 = 1.0;
override L8_PX: f32 = 0.0; override L8_PY: f32 = 0.0; override L8_PZ: f32 = 0.0; override L8_IR2: f32 = 0.0; override L8_CR: f32 = 0.0; override L8_CG: f32 = 0.0; override L8_CB: f32 = 0.0; override L8_SX: f32 = 0.0; override L8_SY: f32 = 0.0; override L8_SZ: f32 = 0.0; override L8_SW: f32 = -2.0; override L8_SK: f32 = 1.0;
override L9_PX: f32 = 0.0; override L9_PY: f32 = 0.0; override L9_PZ: f32 = 0.0; override L9_IR2: f32 = 0.0; override L9_CR: f32 = 0.0; override L9_CG: f32 = 0.0; override L9_CB: f32 = 0.0; override L9_SX: f32 = 0.0; override L9_SY: f32 = 0.0; override L9_SZ: f32 = 0.0; override L9_SW: f32 = -2.0; override L9_SK: f32 = 1.0;
override L10_PX: f32 = 0.0; override L10_PY: f32 = 0.0; override L10_PZ: f32 = 0.0; override L10_IR2: f32 = 0.0; override L10_CR: f32 = 0.0; override L10_CG: f32 = 0.0; override L10_CB: f32 = 0.0; override L10_SX: f32 = 0.0; override L10_SY: f32 = 0.0; override L10_SZ: f32 = 0.0; override L10_SW: f32 = -2.0; override L10_SK: f32 = 1.0;
override L11_PX: f32 = 0.0; override L11_PY: f32 = 0.0; override L11_PZ: f32 = 0.0; override L11_IR2: f32 = 0.0; override L11_CR: f32 = 0.0; override L11_CG: f32 = 0.0; override L11_CB: f32 = 0.0; override L11_SX: f32 = 0.0; override L11_SY: f32 = 0.0; override L11_SZ: f32 = 0.0; override L11_SW: f32 = -2.0; override L11_SK: f32 = 1.0;
override L12_PX: f32 = 0.0; override L12_PY: f32 = 0.0; override L12_PZ: f32 = 0.0; override L12_IR2: f32 = 0.0; override L12_CR: f32 = 0.0; override L12_CG: f32 = 0.0; override L12_CB: f32 = 0.0; override L12_SX: f32 = 0.0; override L12_SY: f32 = 0.0; override L12_SZ: f32 = 0.0; override L12_SW: f32 = -2.0; override L12_SK: f32 = 1.0;
override L13_PX: f32 = 0.0; override L13_PY: f32 = 0.0; override L13_PZ: f32 = 0.0; override L13_IR2: f32 = 0.0; override L13_CR: f32 = 0.0; override L13_CG: f32 = 0.0; override L13_CB: f32 = 0.0; override L13_SX: f32 = 0.0; override L13_SY: f32 = 0.0; override L13_SZ: f32 = 0.0; override L13_SW: f32 = -2.0; override L13_SK: f32 = 1.0;
override L14_PX: f32 = 0.0; override L14_PY: f32 = 0.0; override L14_PZ: f32 = 0.0; override L14_IR2: f32 = 0.0; override L14_CR: f32 = 0.0; override L14_CG: f32 = 0.0; override L14_CB: f32 = 0.0; override L14_SX: f32 = 0.0; override L14_SY: f32 = 0.0; override L14_SZ: f32 = 0.0; override L14_SW: f32 = -2.0; override L14_SK: f32 = 1.0;
override L15_PX: f32 = 0.0; override L15_PY: f32 = 0.0; override L15_PZ: f32 = 0.0; override L15_IR2: f32 = 0.0; override L15_CR: f32 = 0.0; override L15_CG: f32 = 0.0; override L15_CB: f32 = 0.0; override L15_SX: f32 = 0.0; override L15_SY: f32 = 0.0; override L15_SZ: f32 = 0.0; override L15_SW: f32 = -2.0; override L15_SK: f32 = 1.0;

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
    light_k: array<vec4f, 4>,   // light k's intensity × run-time factor at [k / 4][k % 4]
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
@group(1) @binding(0) var albedo_tex: texture_2d<f32>;
@group(1) @binding(4) var tex_sampler: sampler;   // the material's: repeating or clamped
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
    // Per-frame and per-draw uniforms, flat (see the light constants above).
    @location(5) @interpolate(flat) sensor: vec4f,   // frame.sensor
    @location(6) @interpolate(flat) seed: vec2u,     // frame.seed.xy
    @location(7) @interpolate(flat) ambient: vec3f,  // frame.ambient.rgb
    @location(8) @interpolate(flat) tint: vec3f,     // draw.tint.rgb
    // Light k's intensity × run-time factor: component k % 4 of k0..k3.
    @location(9) @interpolate(flat) k0: vec4f,
    @location(10) @interpolate(flat) k1: vec4f,
    @location(11) @interpolate(flat) k2: vec4f,
    @location(12) @interpolate(flat) k3: vec4f,
    @location(13) @interpolate(flat) weight: f32,    // view.weight.x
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
    o.sensor = frame.sensor;
    o.seed = frame.seed.xy;
    o.ambient = frame.ambient.rgb;
    o.tint = draw.tint.rgb;
    o.k0 = frame.light_k[0];
    o.k1 = frame.light_k[1];
    o.k2 = frame.light_k[2];
    o.k3 = frame.light_k[3];
    o.weight = view.weight.x;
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
    var e = i.ambient;
    if VERTEX_LIGHTS != 0u { e += i.lit; }
    if LIGHTS > 0u && (VERTEX_LIGHTS & 1u) == 0u { e += light(pixel_light(0u, i.k0.x), n, p, (SPOTS & 1u) != 0u); }
    if LIGHTS > 1u && (VERTEX_LIGHTS & 2u) == 0u { e += light(pixel_light(1u, i.k0.y), n, p, (SPOTS & 2u) != 0u); }
    if LIGHTS > 2u && (VERTEX_LIGHTS & 4u) == 0u { e += light(pixel_light(2u, i.k0.z), n, p, (SPOTS & 4u) != 0u); }
    if LIGHTS > 3u && (VERTEX_LIGHTS & 8u) == 0u { e += light(pixel_light(3u, i.k0.w), n, p, (SPOTS & 8u) != 0u); }
    if LIGHTS > 4u && (VERTEX_LIGHTS & 16u) == 0u { e += light(pixel_light(4u, i.k1.x), n, p, (SPOTS & 16u) != 0u); }
    if LIGHTS > 5u && (VERTEX_LIGHTS & 32u) == 0u { e += light(pixel_light(5u, i.k1.y), n, p, (SPOTS & 32u) != 0u); }
    if LIGHTS > 6u && (VERTEX_LIGHTS & 64u) == 0u { e += light(pixel_light(6u, i.k1.z), n, p, (SPOTS & 64u) != 0u); }
    if LIGHTS > 7u && (VERTEX_LIGHTS & 128u) == 0u { e += light(pixel_light(7u, i.k1.w), n, p, (SPOTS & 128u) != 0u); }
    if LIGHTS > 8u && (VERTEX_LIGHTS & 256u) == 0u { e += light(pixel_light(8u, i.k2.x), n, p, (SPOTS & 256u) != 0u); }
    if LIGHTS > 9u && (VERTEX_LIGHTS & 512u) == 0u { e += light(pixel_light(9u, i.k2.y), n, p, (SPOTS & 512u) != 0u); }
    if LIGHTS > 10u && (VERTEX_LIGHTS & 1024u) == 0u { e += light(pixel_light(10u, i.k2.z), n, p, (SPOTS & 1024u) != 0u); }
    if LIGHTS > 11u && (VERTEX_LIGHTS & 2048u) == 0u { e += light(pixel_light(11u, i.k2.w), n, p, (SPOTS & 2048u) != 0u); }
    if LIGHTS > 12u && (VERTEX_LIGHTS & 4096u) == 0u { e += light(pixel_light(12u, i.k3.x), n, p, (SPOTS & 4096u) != 0u); }
    if LIGHTS > 13u && (VERTEX_LIGHTS & 8192u) == 0u { e += light(pixel_light(13u, i.k3.y), n, p, (SPOTS & 8192u) != 0u); }
    if LIGHTS > 14u && (VERTEX_LIGHTS & 16384u) == 0u { e += light(pixel_light(14u, i.k3.z), n, p, (SPOTS & 16384u) != 0u); }
    if LIGHTS > 15u && (VERTEX_LIGHTS & 32768u) == 0u { e += light(pixel_light(15u, i.k3.w), n, p, (SPOTS & 32768u) != 0u); }
    let albedo = textureSample(albedo_tex, tex_sampler, i.uv).rgb * i.tint;
    return albedo * e;
}

// Light `j` (a constant after inlining, so this folds to the pipeline constants) with its
// run-time intensity `k`, as the uniform buffer holds it for the vertex stage.
fn pixel_light(j: u32, k: f32) -> Light {
    switch j {
        case 0u: { return Light(vec4f(L0_PX, L0_PY, L0_PZ, L0_IR2), vec4f(vec3f(L0_CR, L0_CG, L0_CB) * k, 0.0), vec4f(L0_SX, L0_SY, L0_SZ, L0_SW), vec4f(L0_SK, 0.0, 0.0, 0.0)); }
        case 1u: { return Light(vec4f(L1_PX, L1_PY, L1_PZ, L1_IR2), vec4f(vec3f(L1_CR, L1_CG, L1_CB) * k, 0.0), vec4f(L1_SX, L1_SY, L1_SZ, L1_SW), vec4f(L1_SK, 0.0, 0.0, 0.0)); }
        case 2u: { return Light(vec4f(L2_PX, L2_PY, L2_PZ, L2_IR2), vec4f(vec3f(L2_CR, L2_CG, L2_CB) * k, 0.0), vec4f(L2_SX, L2_SY, L2_SZ, L2_SW), vec4f(L2_SK, 0.0, 0.0, 0.0)); }
        case 3u: { return Light(vec4f(L3_PX, L3_PY, L3_PZ, L3_IR2), vec4f(vec3f(L3_CR, L3_CG, L3_CB) * k, 0.0), vec4f(L3_SX, L3_SY, L3_SZ, L3_SW), vec4f(L3_SK, 0.0, 0.0, 0.0)); }
        case 4u: { return Light(vec4f(L4_PX, L4_PY, L4_PZ, L4_IR2), vec4f(vec3f(L4_CR, L4_CG, L4_CB) * k, 0.0), vec4f(L4_SX, L4_SY, L4_SZ, L4_SW), vec4f(L4_SK, 0.0, 0.0, 0.0)); }
        case 5u: { return Light(vec4f(L5_PX, L5_PY, L5_PZ, L5_IR2), vec4f(vec3f(L5_CR, L5_CG, L5_CB) * k, 0.0), vec4f(L5_SX, L5_SY, L5_SZ, L5_SW), vec4f(L5_SK, 0.0, 0.0, 0.0)); }
        case 6u: { return Light(vec4f(L6_PX, L6_PY, L6_PZ, L6_IR2), vec4f(vec3f(L6_CR, L6_CG, L6_CB) * k, 0.0), vec4f(L6_SX, L6_SY, L6_SZ, L6_SW), vec4f(L6_SK, 0.0, 0.0, 0.0)); }
        case 7u: { return Light(vec4f(L7_PX, L7_PY, L7_PZ, L7_IR2), vec4f(vec3f(L7_CR, L7_CG, L7_CB) * k, 0.0), vec4f(L7_SX, L7_SY, L7_SZ, L7_SW), vec4f(L7_SK, 0.0, 0.0, 0.0)); }
        case 8u: { return Light(vec4f(L8_PX, L8_PY, L8_PZ, L8_IR2), vec4f(vec3f(L8_CR, L8_CG, L8_CB) * k, 0.0), vec4f(L8_SX, L8_SY, L8_SZ, L8_SW), vec4f(L8_SK, 0.0, 0.0, 0.0)); }
        case 9u: { return Light(vec4f(L9_PX, L9_PY, L9_PZ, L9_IR2), vec4f(vec3f(L9_CR, L9_CG, L9_CB) * k, 0.0), vec4f(L9_SX, L9_SY, L9_SZ, L9_SW), vec4f(L9_SK, 0.0, 0.0, 0.0)); }
        case 10u: { return Light(vec4f(L10_PX, L10_PY, L10_PZ, L10_IR2), vec4f(vec3f(L10_CR, L10_CG, L10_CB) * k, 0.0), vec4f(L10_SX, L10_SY, L10_SZ, L10_SW), vec4f(L10_SK, 0.0, 0.0, 0.0)); }
        case 11u: { return Light(vec4f(L11_PX, L11_PY, L11_PZ, L11_IR2), vec4f(vec3f(L11_CR, L11_CG, L11_CB) * k, 0.0), vec4f(L11_SX, L11_SY, L11_SZ, L11_SW), vec4f(L11_SK, 0.0, 0.0, 0.0)); }
        case 12u: { return Light(vec4f(L12_PX, L12_PY, L12_PZ, L12_IR2), vec4f(vec3f(L12_CR, L12_CG, L12_CB) * k, 0.0), vec4f(L12_SX, L12_SY, L12_SZ, L12_SW), vec4f(L12_SK, 0.0, 0.0, 0.0)); }
        case 13u: { return Light(vec4f(L13_PX, L13_PY, L13_PZ, L13_IR2), vec4f(vec3f(L13_CR, L13_CG, L13_CB) * k, 0.0), vec4f(L13_SX, L13_SY, L13_SZ, L13_SW), vec4f(L13_SK, 0.0, 0.0, 0.0)); }
        case 14u: { return Light(vec4f(L14_PX, L14_PY, L14_PZ, L14_IR2), vec4f(vec3f(L14_CR, L14_CG, L14_CB) * k, 0.0), vec4f(L14_SX, L14_SY, L14_SZ, L14_SW), vec4f(L14_SK, 0.0, 0.0, 0.0)); }
        default: { return Light(vec4f(L15_PX, L15_PY, L15_PZ, L15_IR2), vec4f(vec3f(L15_CR, L15_CG, L15_CB) * k, 0.0), vec4f(L15_SX, L15_SY, L15_SZ, L15_SW), vec4f(L15_SK, 0.0, 0.0, 0.0)); }
    }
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
fn gauss(pix: vec2u, seed: vec2u) -> f32 {
    let h = hash32(hash32((pix.x | (pix.y << 16u)) ^ seed.x) ^ seed.y);
    let pairs = (h & 0x00ff00ffu) + ((h >> 8u) & 0x00ff00ffu);   // two byte sums at once
    let s = (pairs & 0xffffu) + (pairs >> 16u);
    return (f32(s) - 510.0) * (1.0 / 147.80054);
}

// The sensor: level = radiance × gain × 255, plus noise, rounded and saturated, as unorm.
// `sensor` and `seed` are `frame.sensor` and `frame.seed.xy`.
fn sensor(radiance: f32, pix: vec2u, sensor: vec4f, seed: vec2u) -> f32 {
    var level = radiance * sensor.x;
    if NOISE {
        let s = max(level, 0.0);
        let sigma = sqrt(sensor.y * sensor.y + sensor.z * min(s, 255.0));
        level += sigma * gauss(pix, seed);
    }
    return clamp(round(level), 0.0, 255.0) / 255.0;
}

// The pixel of a fragment position (through i32: a single conversion on x86).
fn pixel(frag: vec2f) -> vec2u {
    return vec2u(vec2i(frag));
}

@fragment
fn fs_gray(i: VsOut) -> @location(0) f32 {
    return sensor(luma(shade(i)), pixel(i.clip.xy), i.sensor, i.seed);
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
    o.gray = sensor(luma(c), pixel(i.clip.xy), i.sensor, i.seed);
    o.rgb = vec4f(clamp(c * i.sensor.x / 255.0, vec3f(0.0), vec3f(1.0)), 1.0);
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
    return vec4f(shade(i), i.depth) * i.weight;
}

// ---- post pass: distortion and sensor over the accumulated sub-frames ----

struct Post {
    k: vec4f,        // real fx, fy, cx, cy (distorted output)
    virt: vec4f,     // virtual pinhole fx, fy, cx, cy of the accumulated image
    dist: vec4f,     // k1, k2, p1, p2
    size: vec4f,     // accumulated image width, height
};

// Bindings 1..3 of group 1, so they never collide with the scene pass's albedo texture and
// sampler (0 and 4).
@group(1) @binding(1) var accum_tex: texture_2d<f32>;
@group(1) @binding(2) var accum_sampler: sampler;
@group(1) @binding(3) var<uniform> post: Post;

// The frame and post uniforms, flat (see the light constants above).
struct FullOut {
    @builtin(position) frag: vec4f,
    @location(5) @interpolate(flat) sensor: vec4f,   // frame.sensor
    @location(6) @interpolate(flat) seed: vec2u,     // frame.seed.xy
    @location(7) @interpolate(flat) k: vec4f,        // post.k
    @location(8) @interpolate(flat) virt: vec4f,     // post.virt
    @location(9) @interpolate(flat) dist: vec4f,     // post.dist
    @location(10) @interpolate(flat) size: vec4f,    // post.size
};

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> FullOut {
    let x = f32(i32(i & 1u) * 4 - 1);
    let y = f32(i32(i >> 1u) * 4 - 1);
    return FullOut(vec4f(x, y, 0.0, 1.0), frame.sensor, frame.seed.xy, post.k, post.virt,
                   post.dist, post.size);
}

// Where output pixel `f.frag` (framebuffer coordinates) samples the undistorted image.
fn source_uv(f: FullOut) -> vec2f {
    let px = f.frag.xy - vec2f(0.5);                  // OpenCV pixel coordinates
    let xd = (px - f.k.zw) / f.k.xy;
    var x = xd;
    for (var it = 0; it < 10; it++) {                 // undistort by fixed-point iteration
        let r2 = dot(x, x);
        let radial = 1.0 + f.dist.x * r2 + f.dist.y * r2 * r2;
        let dx = 2.0 * f.dist.z * x.x * x.y + f.dist.w * (r2 + 2.0 * x.x * x.x);
        let dy = f.dist.z * (r2 + 2.0 * x.y * x.y) + 2.0 * f.dist.w * x.x * x.y;
        x = (xd - vec2f(dx, dy)) / radial;
    }
    let src = x * f.virt.xy + f.virt.zw + vec2f(0.5);
    return src / f.size.xy;
}

// The accumulated radiance (rgb) and depth (a) seen by output pixel `f.frag`: through the
// lens, or without distortion the texel under the pixel.
fn accumulated(f: FullOut) -> vec4f {
    if DISTORTED {
        return textureSampleLevel(accum_tex, accum_sampler, source_uv(f), 0.0);
    }
    return textureLoad(accum_tex, vec2i(f.frag.xy), 0);
}

@fragment
fn fs_post(f: FullOut) -> @location(0) f32 {
    let c = accumulated(f);
    return sensor(luma(c.rgb), pixel(f.frag.xy), f.sensor, f.seed);
}

@fragment
fn fs_post_aux(f: FullOut) -> AuxOut {
    let c = accumulated(f);
    var texel = vec2i(f.frag.xy);
    if DISTORTED {
        let uv = source_uv(f);
        texel = vec2i(clamp(floor(uv * f.size.xy), vec2f(0.0), f.size.xy - vec2f(1.0)));
    }
    var o: AuxOut;
    o.gray = sensor(luma(c.rgb), pixel(f.frag.xy), f.sensor, f.seed);
    o.rgb = vec4f(clamp(c.rgb * f.sensor.x / 255.0, vec3f(0.0), vec3f(1.0)), 1.0);
    o.depth = textureLoad(accum_tex, texel, 0).a;
    return o;
}
