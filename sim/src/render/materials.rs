//! Scene materials as tileable albedo textures with full mip chains.
//!
//! Every procedural texture is made on the CPU from the scene seed and the material's index,
//! so a scene looks the same on every run and every machine. A texture covers one tile of a
//! given size in metres and repeats; texel sizes of a few millimetres keep edges sharp at the
//! distances a drone sees walls from, and the mip chain (box-filtered) with trilinear,
//! anisotropic sampling keeps distant texture from aliasing into fake corners.
//! Albedo is stored linear (not sRGB): the renderer's output is linear in irradiance.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scenes::{ImageFit, Material};

use super::RenderError;

/// Target texel size, m.
const TEXEL: f32 = 0.003;
/// Largest texture side, texels.
const MAX_SIDE: u32 = 1024;

/// One material's texture: RGBA8 linear albedo, mip level 0 first.
#[derive(Debug, Clone)]
pub struct MaterialTexture {
    pub width: u32,
    pub height: u32,
    /// Size in metres of one repeat of the texture, [u, v] ([1, 1] for a face-fitted image,
    /// whose mesh coordinates run 0..1 over each face).
    pub tile: [f32; 2],
    /// Sampled clamped to its edges, not repeated: an image fitted to faces, whose opposite
    /// edges would otherwise bleed into each other where filtering reaches across.
    pub clamp: bool,
    pub mips: Vec<Vec<u8>>,
}

fn side(metres: f32) -> u32 {
    ((metres / TEXEL).ceil().max(1.0) as u32)
        .next_power_of_two()
        .clamp(16, MAX_SIDE)
}

/// A tileable lattice of random values with smooth (quintic) interpolation.
struct Lattice {
    n: usize,
    v: Vec<f32>,
}

impl Lattice {
    fn new(n: usize, rng: &mut ChaCha8Rng) -> Lattice {
        Lattice {
            n,
            v: (0..n * n).map(|_| rng.random::<f32>()).collect(),
        }
    }
    /// Value at lattice coordinates (wrapping every `n` cells).
    fn at(&self, x: f32, y: f32) -> f32 {
        let (fx, fy) = (x.floor(), y.floor());
        let (tx, ty) = (x - fx, y - fy);
        let q = |t: f32| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
        let (sx, sy) = (q(tx), q(ty));
        let n = self.n as i64;
        let idx = |i: i64, j: i64| self.v[(j.rem_euclid(n) * n + i.rem_euclid(n)) as usize];
        let (i, j) = (fx as i64, fy as i64);
        let a = idx(i, j) + (idx(i + 1, j) - idx(i, j)) * sx;
        let b = idx(i, j + 1) + (idx(i + 1, j + 1) - idx(i, j + 1)) * sx;
        a + (b - a) * sy
    }
    /// Three octaves of fractal noise in about 0..1, wrapping every `n` base cells.
    fn fbm(&self, x: f32, y: f32) -> f32 {
        let mut sum = 0.0;
        let mut amp = 0.5;
        let mut f = 1.0;
        let mut norm = 0.0;
        for _ in 0..3 {
            sum += amp * self.at(x * f, y * f);
            norm += amp;
            amp *= 0.5;
            f *= 2.0;
        }
        sum / norm
    }
}

fn rng_for(seed: u64, index: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (index as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn to_u8(c: [f32; 3]) -> [u8; 4] {
    let f = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [f(c[0]), f(c[1]), f(c[2]), 255]
}

fn scale(c: [f32; 3], s: f32) -> [f32; 3] {
    [c[0] * s, c[1] * s, c[2] * s]
}

/// Fill a width×height image from `f(u_m, v_m)` (texel centres in metres).
fn paint(w: u32, h: u32, tile: [f32; 2], f: impl Fn(f32, f32) -> [f32; 3]) -> Vec<u8> {
    let mut px = Vec::with_capacity((w * h * 4) as usize);
    for j in 0..h {
        for i in 0..w {
            let u = (i as f32 + 0.5) / w as f32 * tile[0];
            let v = (j as f32 + 0.5) / h as f32 * tile[1];
            px.extend_from_slice(&to_u8(f(u, v)));
        }
    }
    px
}

/// Build the texture of material number `index` of a scene with `seed`.
pub fn build(
    material: &Material,
    seed: u64,
    index: usize,
    scene_dir: &std::path::Path,
) -> Result<MaterialTexture, RenderError> {
    let mut rng = rng_for(seed, index);
    let (tile, w, h, level0) = match material {
        Material::Plain { color } => ([1.0, 1.0], 1, 1, to_u8(*color).to_vec()),
        Material::Checker {
            color_a,
            color_b,
            square,
        } => {
            let t = 2.0 * square;
            let n = side(t);
            let img = paint(n, n, [t, t], |u, v| {
                if ((u / square) as u32 + (v / square) as u32).is_multiple_of(2) {
                    *color_a
                } else {
                    *color_b
                }
            });
            ([t, t], n, n, img)
        }
        Material::Noise {
            color,
            contrast,
            scale: feature,
        } => {
            const CELLS: usize = 32;
            let t = CELLS as f32 * feature;
            let n = side(t);
            let lat = Lattice::new(CELLS, &mut rng);
            let img = paint(n, n, [t, t], |u, v| {
                let f = lat.fbm(u / feature, v / feature);
                scale(*color, 1.0 + contrast * 2.0 * (f - 0.5) * 1.6)
            });
            ([t, t], n, n, img)
        }
        Material::Brick {
            brick_color,
            mortar_color,
            brick_size,
            mortar,
        } => {
            const COLS: usize = 8;
            const ROWS: usize = 8;
            let [bw, bh] = *brick_size;
            let t = [bw * COLS as f32, bh * ROWS as f32];
            let (w, h) = (side(t[0]), side(t[1]));
            let tints: Vec<f32> = (0..COLS * ROWS)
                .map(|_| 0.8 + 0.4 * rng.random::<f32>())
                .collect();
            let grain = Lattice::new(64, &mut rng);
            let img = paint(w, h, t, |u, v| {
                let row = (v / bh) as usize % ROWS;
                let shift = if row % 2 == 1 { 0.5 * bw } else { 0.0 };
                let uu = (u + shift).rem_euclid(t[0]);
                let col = (uu / bw) as usize % COLS;
                let (lu, lv) = (uu - col as f32 * bw, v - row as f32 * bh);
                let half = mortar / 2.0;
                let speck = grain.at(u / t[0] * 64.0 * 4.0, v / t[1] * 64.0 * 4.0);
                if lu < half || lu > bw - half || lv < half || lv > bh - half {
                    scale(*mortar_color, 0.92 + 0.16 * speck)
                } else {
                    scale(*brick_color, tints[row * COLS + col] * (0.9 + 0.2 * speck))
                }
            });
            (t, w, h, img)
        }
        Material::Wood { color, grain } => {
            const RINGS: f32 = 64.0;
            let t = [1.0f32, RINGS * grain];
            let (w, h) = (side(t[0]), side(t[1]));
            let warp = Lattice::new(8, &mut rng);
            let fine = Lattice::new(128, &mut rng);
            let img = paint(w, h, t, |u, v| {
                let (x, y) = (u / t[0], v / t[1]);
                let ring = v / grain + 3.0 * warp.fbm(x * 8.0, y * 8.0);
                let s = 0.5 + 0.5 * (std::f32::consts::TAU * ring).sin();
                let fibre = fine.at(x * 128.0, y * 128.0 * 4.0);
                scale(*color, 0.7 + 0.35 * s * s * s + 0.15 * (fibre - 0.5))
            });
            (t, w, h, img)
        }
        Material::Image { path, size, fit } => {
            let file = scenes::resolve_asset(scene_dir, path).ok_or_else(|| {
                RenderError::Material(format!(
                    "image material `{path}`: no such file next to the scene ({}) or in {}",
                    scene_dir.display(),
                    scenes::assets_dir().display()
                ))
            })?;
            let img = image::open(&file)
                .map_err(|e| RenderError::Material(format!("{}: {e}", file.display())))?
                .to_rgba8();
            // Power-of-two sides for a clean mip chain.
            let pow2 = |v: u32| v.next_power_of_two().clamp(1, 2048);
            let (w, h) = (pow2(img.width()), pow2(img.height()));
            let img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
            let mut px = img.into_raw();
            for c in px.chunks_exact_mut(4) {
                for ch in &mut c[..3] {
                    *ch = SRGB_TO_LINEAR[*ch as usize];
                }
            }
            let tile = match fit {
                ImageFit::Tile => size.unwrap_or([1.0, 1.0]),
                ImageFit::Face => [1.0, 1.0],
            };
            (tile, w, h, px)
        }
    };
    Ok(MaterialTexture {
        width: w,
        height: h,
        tile,
        clamp: material.fits_faces(),
        mips: mip_chain(w, h, level0),
    })
}

/// 8-bit sRGB → 8-bit linear.
static SRGB_TO_LINEAR: std::sync::LazyLock<[u8; 256]> = std::sync::LazyLock::new(|| {
    let mut t = [0u8; 256];
    for (i, v) in t.iter_mut().enumerate() {
        let c = i as f32 / 255.0;
        let l = if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        };
        *v = (l * 255.0).round() as u8;
    }
    t
});

/// Box-filtered mip levels down to 1×1 (sides are powers of two).
fn mip_chain(w: u32, h: u32, level0: Vec<u8>) -> Vec<Vec<u8>> {
    let mut mips = vec![level0];
    let (mut w, mut h) = (w as usize, h as usize);
    while w > 1 || h > 1 {
        let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
        let src = mips.last().expect("level 0");
        let mut dst = vec![0u8; nw * nh * 4];
        for j in 0..nh {
            for i in 0..nw {
                for c in 0..4 {
                    let mut sum = 0u32;
                    for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let x = (2 * i + di).min(w - 1);
                        let y = (2 * j + dj).min(h - 1);
                        sum += src[(y * w + x) * 4 + c] as u32;
                    }
                    dst[(j * nw + i) * 4 + c] = ((sum + 2) / 4) as u8;
                }
            }
        }
        mips.push(dst);
        (w, h) = (nw, nh);
    }
    mips
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lum_std(t: &MaterialTexture) -> f32 {
        let l: Vec<f32> = t.mips[0].chunks(4).map(|c| c[1] as f32).collect();
        let m = l.iter().sum::<f32>() / l.len() as f32;
        (l.iter().map(|v| (v - m).powi(2)).sum::<f32>() / l.len() as f32).sqrt()
    }

    #[test]
    fn procedural_textures_are_deterministic_textured_and_mipped() {
        let dir = std::path::Path::new(".");
        let mats = [
            Material::Checker {
                color_a: [0.9; 3],
                color_b: [0.1; 3],
                square: 0.5,
            },
            Material::Noise {
                color: [0.5; 3],
                contrast: 0.5,
                scale: 0.05,
            },
            Material::Brick {
                brick_color: [0.55, 0.27, 0.18],
                mortar_color: [0.78, 0.76, 0.72],
                brick_size: [0.24, 0.075],
                mortar: 0.012,
            },
            Material::Wood {
                color: [0.55, 0.38, 0.22],
                grain: 0.02,
            },
        ];
        for (i, m) in mats.iter().enumerate() {
            let a = build(m, 7, i, dir).unwrap();
            let b = build(m, 7, i, dir).unwrap();
            assert_eq!(a.mips, b.mips, "{m:?} not deterministic");
            assert!(lum_std(&a) > 8.0, "{m:?} too flat: {}", lum_std(&a));
            assert_eq!(a.mips.last().unwrap().len(), 4);
            assert_eq!(a.mips.len() as u32, a.width.max(a.height).ilog2() + 1);
        }
        let other = build(&mats[1], 8, 1, dir).unwrap();
        assert_ne!(other.mips[0], build(&mats[1], 7, 1, dir).unwrap().mips[0]);
        let plain = build(&Material::Plain { color: [0.5; 3] }, 1, 0, dir).unwrap();
        assert_eq!((plain.width, plain.height), (1, 1));
    }

    #[test]
    fn a_missing_image_is_a_clear_error() {
        let e = build(
            &Material::Image {
                path: "no_such.png".into(),
                size: Some([1.0, 1.0]),
                fit: ImageFit::Tile,
            },
            0,
            0,
            std::path::Path::new("."),
        )
        .unwrap_err();
        assert!(e.to_string().contains("no_such.png"), "{e}");
    }
}
