//! Pyramidal Lucas–Kanade feature tracking with a forward–backward consistency check.
//!
//! Translation-only LK on small windows, coarse to fine. Within one window every sample has
//! the same sub-pixel fraction, so bilinear weights are computed once per window, and the
//! inner loops are row sweeps of a fixed padded width over stack arrays (no heap) that the
//! compiler vectorises: the sums keep one accumulator per column.

// Index loops over fixed-size windows read clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use crate::image::GrayImage;
use crate::pyramid::Pyramid;

/// Largest supported half window (window side 2·MAX_HALF+1).
pub const MAX_HALF: usize = 10;
/// Rows of the largest window.
const MAX_ROWS: usize = 2 * MAX_HALF + 1;

#[derive(Clone, Copy, Debug)]
pub struct KltParams {
    /// Half window size: the window is (2h+1)².
    pub half_window: usize,
    /// Gauss–Newton iterations per level at most.
    pub max_iters: u32,
    /// Stop when an update is smaller than this (pixels of the level).
    pub eps: f32,
    /// Forward–backward error above which a track is dropped (pixels, level 0).
    pub fb_threshold: f32,
    /// Mean absolute photometric error above which a track is dropped (grey levels).
    pub max_residual: f32,
    /// Minimum eigenvalue of the window's structure tensor per pixel (trackability).
    pub min_eig: f32,
    /// Threads that share a frame's tracks (each track is followed on its own, so the result
    /// is the same for any count). In the closed loop the VO runs while the renderer's
    /// threads wait for the next capture, so a second core would otherwise idle.
    pub threads: usize,
}

impl Default for KltParams {
    fn default() -> Self {
        Self {
            half_window: 5,
            max_iters: 12,
            eps: 0.02,
            fb_threshold: 1.0,
            max_residual: 30.0,
            min_eig: 0.2,
            threads: default_threads(),
        }
    }
}

/// Two threads where the machine has two cores or more (tracking a few hundred windows gains
/// little from more, and a spawn costs tens of µs).
fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(2))
}

/// Fewer tracks than this are followed on the calling thread alone: below it a spawn costs
/// more than half the tracking.
const PARALLEL_FROM: usize = 32;

/// Rows of a window, each padded from the window's side to `W` columns: every row is whole
/// vectors, so the Gauss–Newton sums vectorise (one accumulator per column, added at the end).
type Rows<const W: usize> = [[f32; W]; MAX_ROWS];

/// Template window with gradients, sampled from the previous level. The padding columns of
/// the gradients are zero, so whatever the current window holds there adds nothing.
struct Template<const W: usize> {
    t: Rows<W>,
    gx: Rows<W>,
    gy: Rows<W>,
    /// Inverse of the 2×2 structure tensor.
    ginv: [f32; 4],
}

/// Bilinear weights and top-left integer pixel of a window of half size `r` centred at (x, y).
#[inline(always)]
fn corner_and_weights(x: f32, y: f32, r: usize) -> (isize, isize, [f32; 4]) {
    let xf = x.floor();
    let yf = y.floor();
    let (ax, ay) = (x - xf, y - yf);
    let w = [
        (1.0 - ax) * (1.0 - ay),
        ax * (1.0 - ay),
        (1.0 - ax) * ay,
        ax * ay,
    ];
    (xf as isize - r as isize, yf as isize - r as isize, w)
}

/// Samples `rows` rows of `cols` columns from the top-left (xi, yi) with bilinear weights `w`
/// into `out`, clamping coordinates at the border (the slow path, for windows that overlap
/// it, so coarse pyramid levels can still guide points near the image edge).
#[allow(clippy::too_many_arguments)]
fn sample_clamped<const W: usize>(
    img: &GrayImage,
    xi: isize,
    yi: isize,
    w: [f32; 4],
    rows: usize,
    cols: usize,
    out: &mut [[f32; W]],
) {
    let width = img.width;
    let cx = |v: isize| v.clamp(0, width as isize - 1) as usize;
    let cy = |v: isize| v.clamp(0, img.height as isize - 1) as usize;
    let d = &img.data;
    for (j, row) in out.iter_mut().enumerate().take(rows) {
        let (ya, yb) = (cy(yi + j as isize) * width, cy(yi + j as isize + 1) * width);
        for i in 0..cols {
            let (xa, xb) = (cx(xi + i as isize), cx(xi + i as isize + 1));
            row[i] = w[0] * d[ya + xa] as f32
                + w[1] * d[ya + xb] as f32
                + w[2] * d[yb + xa] as f32
                + w[3] * d[yb + xb] as f32;
        }
    }
}

/// Samples `rows` × `cols` values from the top-left (xi, yi) with bilinear weights `w` into
/// `out`: plain row sweeps where the block and its one-pixel ring lie inside the image, else
/// with clamped coordinates.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sample_block<const N: usize>(
    img: &GrayImage,
    xi: isize,
    yi: isize,
    w: [f32; 4],
    rows: usize,
    cols: usize,
    out: &mut [[f32; N]],
) {
    let width = img.width;
    if xi < 0 || yi < 0 || xi as usize + cols >= width || yi as usize + rows >= img.height {
        sample_clamped(img, xi, yi, w, rows, cols, out);
        return;
    }
    let (x0, y0) = (xi as usize, yi as usize);
    for (j, row) in out.iter_mut().enumerate().take(rows) {
        let a = &img.data[(y0 + j) * width + x0..][..cols + 1];
        let b = &img.data[(y0 + j + 1) * width + x0..][..cols + 1];
        for i in 0..cols {
            row[i] = w[0] * a[i] as f32
                + w[1] * a[i + 1] as f32
                + w[2] * b[i] as f32
                + w[3] * b[i + 1] as f32;
        }
    }
}

/// Samples the (2r+1)-row window centred at (x, y) into `out`, all `W` columns of each row
/// (the columns past the window's side hold real image values too: the template's zero
/// gradients there cancel them).
#[inline(always)]
fn sample_window<const W: usize>(img: &GrayImage, x: f32, y: f32, r: usize, out: &mut Rows<W>) {
    let (xi, yi, w) = corner_and_weights(x, y, r);
    sample_block(img, xi, yi, w, 2 * r + 1, W, out);
}

/// Whether (x, y) lies inside the image with a `m`-pixel margin.
#[inline(always)]
fn inside(img: &GrayImage, x: f32, y: f32, m: f32) -> bool {
    x >= m && y >= m && x < img.width as f32 - 1.0 - m && y < img.height as f32 - 1.0 - m
}

#[inline(always)]
fn make_template<const W: usize>(
    img: &GrayImage,
    x: f32,
    y: f32,
    h: usize,
    min_eig: f32,
    tpl: &mut Template<W>,
) -> bool {
    // The window with a one-pixel ring for the central-difference gradients.
    let mut big = [[0f32; MAX_ROWS + 2]; MAX_ROWS + 2];
    let (xi, yi, w) = corner_and_weights(x, y, h + 1);
    let side = 2 * h + 1;
    let n = side + 2;
    sample_block(img, xi, yi, w, n, n, &mut big);
    let (mut sxx, mut sxy, mut syy) = (0f32, 0f32, 0f32);
    for j in 0..side {
        for i in 0..side {
            let gx = 0.5 * (big[j + 1][i + 2] - big[j + 1][i]);
            let gy = 0.5 * (big[j + 2][i + 1] - big[j][i + 1]);
            tpl.t[j][i] = big[j + 1][i + 1];
            tpl.gx[j][i] = gx;
            tpl.gy[j][i] = gy;
            sxx += gx * gx;
            sxy += gx * gy;
            syy += gy * gy;
        }
    }
    let n = (side * side) as f32;
    let (a, b, c) = (sxx / n, sxy / n, syy / n);
    let lmin = 0.5 * ((a + c) - ((a - c) * (a - c) + 4.0 * b * b).sqrt());
    let det = sxx * syy - sxy * sxy;
    if lmin < min_eig || det <= 1e-6 {
        return false;
    }
    tpl.ginv = [syy / det, -sxy / det, -sxy / det, sxx / det];
    true
}

/// The Gauss–Newton right-hand side Σ e·∇T over the window's rows, one accumulator per
/// column (so the compiler vectorises across columns), summed at the end.
#[inline(always)]
fn gradient_sums<const W: usize>(win: &Rows<W>, tpl: &Template<W>, rows: usize) -> (f32, f32) {
    let (mut ax, mut ay) = ([0f32; W], [0f32; W]);
    for j in 0..rows {
        let (w, t, gx, gy) = (&win[j], &tpl.t[j], &tpl.gx[j], &tpl.gy[j]);
        for i in 0..W {
            let e = w[i] - t[i];
            ax[i] += e * gx[i];
            ay[i] += e * gy[i];
        }
    }
    (ax.iter().sum(), ay.iter().sum())
}

/// Tracks one point from `prev` to `cur`, starting from the guess. Returns the position in
/// `cur` (level-0 pixels) and the mean absolute photometric error of the final window.
pub fn track_one(
    prev: &Pyramid,
    cur: &Pyramid,
    p: [f32; 2],
    guess: [f32; 2],
    k: &KltParams,
) -> Option<([f32; 2], f32)> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { track_one_avx2(prev, cur, p, guess, k) };
    }
    track_one_any(prev, cur, p, guess, k)
}

/// [`track_one_any`] compiled for AVX2: the window rows (12 floats) take one 8-wide and one
/// 4-wide operation instead of three 4-wide ones. The same operations in the same order, so
/// the same results to the bit (no fused multiply–add: Rust never contracts).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn track_one_avx2(
    prev: &Pyramid,
    cur: &Pyramid,
    p: [f32; 2],
    guess: [f32; 2],
    k: &KltParams,
) -> Option<([f32; 2], f32)> {
    track_one_any(prev, cur, p, guess, k)
}

#[inline(always)]
fn track_one_any(
    prev: &Pyramid,
    cur: &Pyramid,
    p: [f32; 2],
    guess: [f32; 2],
    k: &KltParams,
) -> Option<([f32; 2], f32)> {
    // The narrowest padded row that holds the window: 12 columns for the default 11.
    match 2 * k.half_window.clamp(1, MAX_HALF) + 1 {
        ..=12 => track_one_w::<12>(prev, cur, p, guess, k),
        13..=16 => track_one_w::<16>(prev, cur, p, guess, k),
        _ => track_one_w::<24>(prev, cur, p, guess, k),
    }
}

#[inline(always)]
fn track_one_w<const W: usize>(
    prev: &Pyramid,
    cur: &Pyramid,
    p: [f32; 2],
    guess: [f32; 2],
    k: &KltParams,
) -> Option<([f32; 2], f32)> {
    let h = k.half_window.clamp(1, MAX_HALF);
    let side = 2 * h + 1;
    let levels = prev.num_levels().min(cur.num_levels());
    let mut tpl = Template::<W> {
        t: [[0.0; W]; MAX_ROWS],
        gx: [[0.0; W]; MAX_ROWS],
        gy: [[0.0; W]; MAX_ROWS],
        ginv: [0.0; 4],
    };
    let mut win = [[0f32; W]; MAX_ROWS];
    // Displacement at level-0 scale.
    let mut d = [guess[0] - p[0], guess[1] - p[1]];
    let mut tracked_level0 = false;
    for l in (0..levels).rev() {
        let s = 1.0 / (1u32 << l) as f32;
        let (pi, ci) = (prev.level(l), cur.level(l));
        let (px, py) = (p[0] * s, p[1] * s);
        if !inside(pi, px, py, 0.0) {
            return None;
        }
        if !make_template(
            pi,
            px,
            py,
            h,
            if l == 0 { k.min_eig } else { 0.0 },
            &mut tpl,
        ) {
            if l == 0 {
                return None;
            }
            continue;
        }
        let mut dl = [d[0] * s, d[1] * s];
        let start = dl;
        let mut ok = true;
        for _ in 0..k.max_iters {
            let (qx, qy) = (px + dl[0], py + dl[1]);
            if !inside(ci, qx, qy, 0.0) {
                ok = false;
                break;
            }
            sample_window(ci, qx, qy, h, &mut win);
            let (bx, by) = gradient_sums(&win, &tpl, side);
            let g = &tpl.ginv;
            let ux = g[0] * bx + g[1] * by;
            let uy = g[2] * bx + g[3] * by;
            dl[0] -= ux;
            dl[1] -= uy;
            if ux * ux + uy * uy < k.eps * k.eps {
                break;
            }
        }
        if !ok {
            // Ran off the image: fatal at full resolution; at a coarse level keep the
            // estimate from the level above and let the finer levels try.
            if l == 0 {
                return None;
            }
            dl = start;
        }
        d = [dl[0] / s, dl[1] / s];
        if l == 0 {
            tracked_level0 = true;
        }
    }
    if !tracked_level0 {
        return None;
    }
    // The photometric error of the last window sampled (where the final update started).
    let mut sad = 0f32;
    for j in 0..side {
        for i in 0..side {
            sad += (win[j][i] - tpl.t[j][i]).abs();
        }
    }
    let residual = sad / (side * side) as f32;
    let q = [p[0] + d[0], p[1] + d[1]];
    if !inside(cur.level(0), q[0], q[1], 1.0) {
        return None;
    }
    Some((q, residual))
}

/// Tracks `pts` from `prev` to `cur` (guesses in `guess`), writing the result or `None` per
/// point into `out`; a track is kept only if tracking back lands within `fb_threshold` of where
/// it started and the photometric residual is small.
pub fn track(
    prev: &Pyramid,
    cur: &Pyramid,
    pts: &[[f32; 2]],
    guess: &[[f32; 2]],
    k: &KltParams,
    out: &mut Vec<Option<[f32; 2]>>,
) {
    let one = |p: [f32; 2], g: [f32; 2]| {
        track_one(prev, cur, p, g, k).and_then(|(q, res)| {
            if res > k.max_residual {
                return None;
            }
            let (b, _) = track_one(cur, prev, q, p, k)?;
            let e2 = (b[0] - p[0]).powi(2) + (b[1] - p[1]).powi(2);
            (e2 <= k.fb_threshold * k.fb_threshold).then_some(q)
        })
    };
    let n = pts.len().min(guess.len());
    out.clear();
    let threads = k.threads.clamp(1, n.div_ceil(PARALLEL_FROM).max(1));
    if threads == 1 {
        out.extend(pts.iter().zip(guess).map(|(p, g)| one(*p, *g)));
        return;
    }
    // Interleaved, thread t taking every track i with i % threads == t: the tracks are in age
    // order and cost differs with age and place, so contiguous chunks would be uneven.
    out.resize(n, None);
    let every = |t: usize| -> Vec<Option<[f32; 2]>> {
        (t..n)
            .step_by(threads)
            .map(|i| one(pts[i], guess[i]))
            .collect()
    };
    std::thread::scope(|s| {
        let helpers: Vec<_> = (1..threads)
            .map(|t| {
                // Named, so a profile tells it apart (as `thread::scope`'s own spawn, it
                // panics only where the system can make no thread at all).
                std::thread::Builder::new()
                    .name("vo-track".into())
                    .spawn_scoped(s, move || every(t))
                    .expect("the system refused a thread for KLT tracking")
            })
            .collect();
        for i in (0..n).step_by(threads) {
            out[i] = one(pts[i], guess[i]);
        }
        for (t, h) in (1..).zip(helpers) {
            let got = h.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
            for (j, q) in got.into_iter().enumerate() {
                out[t + j * threads] = q;
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::GrayImage;

    /// A smooth, textured test pattern shifted by (dx, dy).
    fn pattern(w: usize, h: usize, dx: f32, dy: f32) -> GrayImage {
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x as f32 - dx, y as f32 - dy);
                let val = 128.0
                    + 60.0 * (u * 0.11).sin() * (v * 0.07).cos()
                    + 40.0 * ((u + 2.0 * v) * 0.05).sin();
                img.data[y * w + x] = val.clamp(0.0, 255.0) as u8;
            }
        }
        img
    }

    /// Four-level pyramids of the 320×240 pattern and of the pattern shifted by (dx, dy).
    fn shifted_pyramids(dx: f32, dy: f32) -> (Pyramid, Pyramid) {
        let (mut pa, mut pb) = (Pyramid::new(4), Pyramid::new(4));
        pa.build(&pattern(320, 240, 0.0, 0.0).view());
        pb.build(&pattern(320, 240, dx, dy).view());
        (pa, pb)
    }

    #[test]
    fn recovers_a_large_subpixel_shift() {
        let (pa, pb) = shifted_pyramids(13.4, -7.7);
        let pts: Vec<[f32; 2]> = (0..5)
            .flat_map(|i| (0..4).map(move |j| [60.0 + 45.0 * i as f32, 50.0 + 45.0 * j as f32]))
            .collect();
        let mut out = Vec::new();
        track(&pa, &pb, &pts, &pts, &KltParams::default(), &mut out);
        let mut n = 0;
        for (p, q) in pts.iter().zip(&out) {
            if let Some(q) = q {
                assert!(
                    (q[0] - p[0] - 13.4).abs() < 0.15 && (q[1] - p[1] + 7.7).abs() < 0.15,
                    "{p:?} -> {q:?}"
                );
                n += 1;
            }
        }
        assert!(n >= 18, "only {n} of 20 tracked");
    }

    #[test]
    fn any_thread_count_tracks_the_same_to_the_bit() {
        let (pa, pb) = shifted_pyramids(3.3, -1.9);
        // Some near the border, which fail: every thread's results must land in their places.
        let pts: Vec<[f32; 2]> = (0..157)
            .map(|i| [2.0 + (i * 37 % 316) as f32, 2.0 + (i * 53 % 236) as f32])
            .collect();
        let track_with = |threads| {
            let mut out = Vec::new();
            let k = KltParams {
                threads,
                ..KltParams::default()
            };
            track(&pa, &pb, &pts, &pts, &k, &mut out);
            out
        };
        let one = track_with(1);
        assert_eq!(one.len(), pts.len());
        assert!(one.iter().filter(|q| q.is_some()).count() > 100);
        assert!(one.iter().any(|q| q.is_none()));
        let bits = |v: &[Option<[f32; 2]>]| -> Vec<Option<[u32; 2]>> {
            v.iter().map(|q| q.map(|q| q.map(f32::to_bits))).collect()
        };
        for threads in [2, 3, 8] {
            assert_eq!(bits(&track_with(threads)), bits(&one), "{threads} threads");
        }
    }

    #[test]
    fn the_avx2_build_tracks_to_the_bit_as_the_portable_one() {
        // Results must not depend on the CPU the bench runs on (determinism: same scene and
        // seed, same figures), so the AVX2 copy may only be faster. Windows near the border
        // take the clamped path, the rest the row sweeps.
        let (w, h) = (320, 240);
        let (a, b) = (pattern(w, h, 0.0, 0.0), pattern(w, h, 3.3, -2.1));
        let (mut pa, mut pb) = (Pyramid::new(4), Pyramid::new(4));
        pa.build(&a.view());
        pb.build(&b.view());
        let mut n = 0;
        for i in 0..16 {
            for j in 0..12 {
                let p = [4.0 + 20.0 * i as f32 + 0.37, 3.0 + 20.0 * j as f32 + 0.61];
                for k in [
                    KltParams::default(),
                    KltParams {
                        half_window: 7,
                        ..Default::default()
                    },
                ] {
                    let fast = track_one(&pa, &pb, p, p, &k);
                    let portable = track_one_any(&pa, &pb, p, p, &k);
                    let bits = |r: Option<([f32; 2], f32)>| {
                        r.map(|(q, e)| (q[0].to_bits(), q[1].to_bits(), e.to_bits()))
                    };
                    assert_eq!(
                        bits(fast),
                        bits(portable),
                        "at {p:?}, half window {}",
                        k.half_window
                    );
                    n += usize::from(fast.is_some());
                }
            }
        }
        assert!(n > 300, "only {n} tracked");
    }

    #[test]
    fn flat_image_is_not_trackable() {
        let a = GrayImage {
            width: 100,
            height: 100,
            data: vec![90; 10000],
        };
        let mut pa = Pyramid::new(3);
        pa.build(&a.view());
        assert!(track_one(&pa, &pa, [50.0, 50.0], [50.0, 50.0], &KltParams::default()).is_none());
    }
}
