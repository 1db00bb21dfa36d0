//! Pyramidal Lucas–Kanade feature tracking with a forward–backward consistency check.
//!
//! Translation-only LK on small windows, coarse to fine. Within one window every sample has
//! the same sub-pixel fraction, so bilinear weights are computed once per window and the inner
//! loops are plain, vectorisable row sweeps over fixed-size stack arrays (no heap).

// Index loops over fixed-size windows read clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use crate::image::GrayImage;
use crate::pyramid::Pyramid;

/// Largest supported half window (window side 2·MAX_HALF+1).
pub const MAX_HALF: usize = 10;
const MAX_SIDE: usize = 2 * MAX_HALF + 3;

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
        }
    }
}

/// Template window with gradients, sampled from the previous level.
struct Template {
    t: [[f32; MAX_SIDE]; MAX_SIDE],
    gx: [[f32; MAX_SIDE]; MAX_SIDE],
    gy: [[f32; MAX_SIDE]; MAX_SIDE],
    /// Inverse of the 2×2 structure tensor.
    ginv: [f32; 4],
}

/// Samples the (2r+1)² window centred at (x, y) into `out` with bilinear interpolation.
/// Windows overlapping the border are sampled with clamped coordinates (slow path), so that
/// coarse pyramid levels can still guide points near the image edge.
#[inline]
fn sample(img: &GrayImage, x: f32, y: f32, r: usize, out: &mut [[f32; MAX_SIDE]; MAX_SIDE]) {
    let xf = x.floor();
    let yf = y.floor();
    let (ax, ay) = (x - xf, y - yf);
    let w00 = (1.0 - ax) * (1.0 - ay);
    let w01 = ax * (1.0 - ay);
    let w10 = (1.0 - ax) * ay;
    let w11 = ax * ay;
    let side = 2 * r + 1;
    let w = img.width;
    let (xi, yi) = (xf as isize - r as isize, yf as isize - r as isize);
    if xi >= 0 && yi >= 0 && (xi as usize + side + 1) <= w && (yi as usize + side + 1) <= img.height
    {
        let (x0, y0) = (xi as usize, yi as usize);
        for (j, row) in out.iter_mut().enumerate().take(side) {
            let a = &img.data[(y0 + j) * w + x0..(y0 + j) * w + x0 + side + 1];
            let b = &img.data[(y0 + j + 1) * w + x0..(y0 + j + 1) * w + x0 + side + 1];
            for i in 0..side {
                row[i] = w00 * a[i] as f32
                    + w01 * a[i + 1] as f32
                    + w10 * b[i] as f32
                    + w11 * b[i + 1] as f32;
            }
        }
        return;
    }
    let cx = |v: isize| v.clamp(0, w as isize - 1) as usize;
    let cy = |v: isize| v.clamp(0, img.height as isize - 1) as usize;
    for (j, row) in out.iter_mut().enumerate().take(side) {
        let (ya, yb) = (cy(yi + j as isize) * w, cy(yi + j as isize + 1) * w);
        for i in 0..side {
            let (xa, xb) = (cx(xi + i as isize), cx(xi + i as isize + 1));
            let d = &img.data;
            row[i] = w00 * d[ya + xa] as f32
                + w01 * d[ya + xb] as f32
                + w10 * d[yb + xa] as f32
                + w11 * d[yb + xb] as f32;
        }
    }
}

/// Whether (x, y) lies inside the image with a `m`-pixel margin.
#[inline]
fn inside(img: &GrayImage, x: f32, y: f32, m: f32) -> bool {
    x >= m && y >= m && x < img.width as f32 - 1.0 - m && y < img.height as f32 - 1.0 - m
}

fn make_template(
    img: &GrayImage,
    x: f32,
    y: f32,
    h: usize,
    min_eig: f32,
    tpl: &mut Template,
) -> bool {
    let mut big = [[0f32; MAX_SIDE]; MAX_SIDE];
    sample(img, x, y, h + 1, &mut big);
    let side = 2 * h + 1;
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

/// Tracks one point from `prev` to `cur`, starting from the guess. Returns the position in
/// `cur` (level-0 pixels) and the mean absolute photometric error of the final window.
pub fn track_one(
    prev: &Pyramid,
    cur: &Pyramid,
    p: [f32; 2],
    guess: [f32; 2],
    k: &KltParams,
) -> Option<([f32; 2], f32)> {
    let h = k.half_window.clamp(1, MAX_HALF);
    let side = 2 * h + 1;
    let levels = prev.num_levels().min(cur.num_levels());
    let mut tpl = Template {
        t: [[0.0; MAX_SIDE]; MAX_SIDE],
        gx: [[0.0; MAX_SIDE]; MAX_SIDE],
        gy: [[0.0; MAX_SIDE]; MAX_SIDE],
        ginv: [0.0; 4],
    };
    let mut win = [[0f32; MAX_SIDE]; MAX_SIDE];
    // Displacement at level-0 scale.
    let mut d = [guess[0] - p[0], guess[1] - p[1]];
    let mut residual = f32::MAX;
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
            sample(ci, qx, qy, h, &mut win);
            let (mut bx, mut by, mut sad) = (0f32, 0f32, 0f32);
            for j in 0..side {
                for i in 0..side {
                    let e = win[j][i] - tpl.t[j][i];
                    bx += e * tpl.gx[j][i];
                    by += e * tpl.gy[j][i];
                    sad += e.abs();
                }
            }
            residual = sad / (side * side) as f32;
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
    out.clear();
    for (p, g) in pts.iter().zip(guess) {
        let r = track_one(prev, cur, *p, *g, k).and_then(|(q, res)| {
            if res > k.max_residual {
                return None;
            }
            let (b, _) = track_one(cur, prev, q, *p, k)?;
            let e2 = (b[0] - p[0]).powi(2) + (b[1] - p[1]).powi(2);
            (e2 <= k.fb_threshold * k.fb_threshold).then_some(q)
        });
        out.push(r);
    }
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

    #[test]
    fn recovers_a_large_subpixel_shift() {
        let (w, h) = (320, 240);
        let a = pattern(w, h, 0.0, 0.0);
        let b = pattern(w, h, 13.4, -7.7);
        let (mut pa, mut pb) = (Pyramid::new(4), Pyramid::new(4));
        pa.build(&a.view());
        pb.build(&b.view());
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
