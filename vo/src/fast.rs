//! FAST-9 corners, scored by the Shi–Tomasi minimum eigenvalue (what KLT needs to track well)
//! and bucketed on a grid so that features spread over the whole image.

use crate::image::GrayImage;

/// The 16-pixel Bresenham circle of radius 3, clockwise from the top.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    pub x: f32,
    pub y: f32,
    /// Shi–Tomasi minimum eigenvalue of the 7×7 structure tensor, per pixel, in (grey/px)².
    pub score: f32,
}

#[derive(Clone, Copy, Debug)]
pub struct FastParams {
    /// Intensity difference a circle pixel needs to count as brighter/darker.
    pub threshold: u8,
    /// Minimum Shi–Tomasi score; rejects corners made by noise on a flat wall.
    pub min_eig: f32,
    /// Pixels kept free at the image border (KLT needs its window inside).
    pub border: usize,
}

impl Default for FastParams {
    fn default() -> Self {
        Self {
            threshold: 20,
            min_eig: 40.0,
            border: 8,
        }
    }
}

/// Whether pixel (x, y) is a FAST-9 corner. Caller keeps (x, y) ≥ 3 px inside the image.
#[inline]
pub fn is_fast9(img: &GrayImage, x: usize, y: usize, t: u8) -> bool {
    fast9_score(img, x, y, t).is_some()
}

/// FAST-9 test with a cheap strength: the summed contrast beyond the threshold over the circle.
#[inline]
pub fn fast9_score(img: &GrayImage, x: usize, y: usize, t: u8) -> Option<u32> {
    let w = img.width as isize;
    let base = (y * img.width + x) as isize;
    let d = &img.data;
    let c = d[base as usize] as i16;
    let hi = c + t as i16;
    let lo = c - t as i16;
    let px = |k: usize| d[(base + CIRCLE[k].1 as isize * w + CIRCLE[k].0 as isize) as usize] as i16;
    // An arc of 9 of 16 contains at least two of the four compass points.
    let (a, b, e, f) = (px(0), px(4), px(8), px(12));
    let nb = (a > hi) as u8 + (b > hi) as u8 + (e > hi) as u8 + (f > hi) as u8;
    let nd = (a < lo) as u8 + (b < lo) as u8 + (e < lo) as u8 + (f < lo) as u8;
    if nb < 2 && nd < 2 {
        return None;
    }
    let mut bright = 0u32;
    let mut dark = 0u32;
    let mut score = 0u32;
    for k in 0..16 {
        let v = px(k);
        bright |= ((v > hi) as u32) << k;
        dark |= ((v < lo) as u32) << k;
        score += ((v - c).abs() - t as i16).max(0) as u32;
    }
    (has_run9(bright) || has_run9(dark)).then_some(score)
}

/// Scratch of [`fast9_row`], kept by the caller across calls (zeroing whole arrays per call
/// would cost more than the test).
struct FastRow {
    bright: [u16; 256],
    dark: [u16; 256],
    score: [u16; 256],
}

/// FAST-9 over a run of pixels of row `y` at once: `score[i]` is [`fast9_score`] of pixel
/// `xs.start + i`, 0 where it is no corner (a corner always scores ≥ 9). Every step is the
/// same for all pixels, in 8- and 16-bit lanes with no branch, so the compiler vectorises
/// the whole test; pixel by pixel, the early exits cost more than they save on texture.
/// Caller keeps the row ≥ 3 px inside the image; runs are at most 256 pixels.
fn fast9_row(img: &GrayImage, xs: std::ops::Range<usize>, y: usize, t: u8, scratch: &mut FastRow) {
    let w = img.width as isize;
    let d = &img.data;
    let n = xs.len().min(256);
    let row = |dx: i32, dy: i32| {
        let start = ((y as isize + dy as isize) * w + xs.start as isize + dx as isize) as usize;
        &d[start..start + n]
    };
    let c = row(0, 0);
    let score = &mut scratch.score[..n];
    // First the compass points (two of the four must pass): on a plain wall no pixel of
    // the run does, and the full test is skipped.
    let (north, east, south, west) = (row(0, -3), row(3, 0), row(0, 3), row(-3, 0));
    let mut any = 0u8;
    for i in 0..n {
        let hi = c[i].saturating_add(t);
        let lo = c[i].saturating_sub(t);
        let count = |a: bool, b: bool, c: bool, d: bool| {
            (a as u8)
                .wrapping_add(b as u8)
                .wrapping_add(c as u8)
                .wrapping_add(d as u8)
        };
        let nb = count(north[i] > hi, east[i] > hi, south[i] > hi, west[i] > hi);
        let nd = count(north[i] < lo, east[i] < lo, south[i] < lo, west[i] < lo);
        any |= ((nb >= 2) | (nd >= 2)) as u8;
    }
    if any == 0 {
        score.fill(0);
        return;
    }
    let bright = &mut scratch.bright[..n];
    let dark = &mut scratch.dark[..n];
    bright.fill(0);
    dark.fill(0);
    score.fill(0);
    // Wrapping operations: they cannot overflow here (a score is at most 16 × 255, shifts
    // are below 16), and the checked ones of a debug build would keep the loops scalar.
    for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
        let v = row(dx, dy);
        let k = k as u32;
        for i in 0..n {
            // In u8 with saturation this is exactly the i16 test: a bound past 0 or 255 is
            // one no pixel can cross either way.
            let hi = c[i].saturating_add(t);
            let lo = c[i].saturating_sub(t);
            bright[i] |= ((v[i] > hi) as u16).wrapping_shl(k);
            dark[i] |= ((v[i] < lo) as u16).wrapping_shl(k);
            score[i] = score[i].wrapping_add(v[i].abs_diff(c[i]).saturating_sub(t) as u16);
        }
    }
    for i in 0..n {
        let corner = has_run9(bright[i] as u32) | has_run9(dark[i] as u32);
        score[i] = if corner { score[i] } else { 0 };
    }
}

/// Whether a 16-bit circle mask holds 9 contiguous set bits (wrapping round).
#[inline]
pub(crate) fn has_run9(m: u32) -> bool {
    // Bit i of r ends up set when bits i..i+9 of the doubled mask all are: runs of 2, 4,
    // 8, then 9 (shifts 1 + 2 + 4 + 1).
    let mut r = m | (m << 16);
    r &= r >> 1;
    r &= r >> 2;
    r &= r >> 4;
    r &= r >> 1;
    r & 0xffff != 0
}

/// Shi–Tomasi minimum eigenvalue of the structure tensor over a 7×7 window (central
/// differences), normalised per pixel. Caller keeps (x, y) ≥ 4 px inside the image.
pub fn shi_tomasi(img: &GrayImage, x: usize, y: usize) -> f32 {
    let w = img.width;
    let d = &img.data;
    let (mut sxx, mut sxy, mut syy) = (0f32, 0f32, 0f32);
    for yy in y - 3..=y + 3 {
        let r = yy * w;
        for xx in x - 3..=x + 3 {
            let gx = (d[r + xx + 1] as f32 - d[r + xx - 1] as f32) * 0.5;
            let gy = (d[r + w + xx] as f32 - d[r - w + xx] as f32) * 0.5;
            sxx += gx * gx;
            sxy += gx * gy;
            syy += gy * gy;
        }
    }
    let n = 49.0;
    let (a, b, c) = (sxx / n, sxy / n, syy / n);
    let tr = a + c;
    let disc = ((a - c) * (a - c) + 4.0 * b * b).sqrt();
    0.5 * (tr - disc)
}

/// A grid of square cells over the image; a cell holds at most one feature.
#[derive(Clone, Debug)]
pub struct Grid {
    pub cell: usize,
    pub cols: usize,
    pub rows: usize,
    pub occupied: Vec<bool>,
}

impl Grid {
    pub fn new(width: usize, height: usize, cell: usize) -> Self {
        let cell = cell.max(8);
        let cols = width.div_ceil(cell);
        let rows = height.div_ceil(cell);
        Self {
            cell,
            cols,
            rows,
            occupied: vec![false; cols * rows],
        }
    }

    pub fn clear(&mut self) {
        self.occupied.iter_mut().for_each(|o| *o = false);
    }

    #[inline]
    pub fn index(&self, x: f32, y: f32) -> Option<usize> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let (cx, cy) = (x as usize / self.cell, y as usize / self.cell);
        (cx < self.cols && cy < self.rows).then_some(cy * self.cols + cx)
    }

    pub fn mark(&mut self, x: f32, y: f32) {
        if let Some(i) = self.index(x, y) {
            self.occupied[i] = true;
        }
    }

    pub fn occupied_count(&self) -> usize {
        self.occupied.iter().filter(|o| **o).count()
    }
}

/// Appends to `out` the best corner of every cell not yet occupied (and marks those cells),
/// strongest first, at most `max_new`. Allocates nothing once `out` has grown.
pub fn detect_in_free_cells(
    img: &GrayImage,
    grid: &mut Grid,
    p: &FastParams,
    max_new: usize,
    out: &mut Vec<Corner>,
) {
    let start = out.len();
    let b = p.border.max(4);
    if img.width <= 2 * b || img.height <= 2 * b {
        return;
    }
    // FAST scores of one cell row (cells are ≤ 256 wide).
    let mut row = FastRow {
        bright: [0; 256],
        dark: [0; 256],
        score: [0; 256],
    };
    assert!(grid.cell <= 256, "grid cell wider than 256 px");
    for cy in 0..grid.rows {
        for cx in 0..grid.cols {
            if grid.occupied[cy * grid.cols + cx] {
                continue;
            }
            let x0 = (cx * grid.cell).max(b);
            let x1 = ((cx + 1) * grid.cell).min(img.width - b);
            let y0 = (cy * grid.cell).max(b);
            let y1 = ((cy + 1) * grid.cell).min(img.height - b);
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            // The three strongest FAST corners of the cell; the Shi–Tomasi score (the costly
            // part) is computed for those only.
            let mut top: [(u32, usize, usize); 3] = [(0, 0, 0); 3];
            for y in y0..y1 {
                fast9_row(img, x0..x1, y, p.threshold, &mut row);
                for (dx, &f) in row.score[..x1 - x0].iter().enumerate() {
                    let (f, x) = (f as u32, x0 + dx);
                    if f > top[2].0 {
                        top[2] = (f, x, y);
                        top.sort_unstable_by_key(|c| std::cmp::Reverse(c.0));
                    }
                }
            }
            let mut best: Option<Corner> = None;
            for &(f, x, y) in &top {
                if f == 0 {
                    continue;
                }
                let s = shi_tomasi(img, x, y);
                if s >= p.min_eig && best.is_none_or(|c| s > c.score) {
                    best = Some(Corner {
                        x: x as f32,
                        y: y as f32,
                        score: s,
                    });
                }
            }
            if let Some(c) = best {
                out.push(c);
            }
        }
    }
    out[start..].sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
    out.truncate(start + max_new);
    for c in &out[start..] {
        grid.mark(c.x, c.y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_image() -> GrayImage {
        // A bright 20×20 square on a dark background: four corners.
        let mut img = GrayImage::new(64, 64);
        for y in 20..40 {
            for x in 20..40 {
                img.data[y * 64 + x] = 200;
            }
        }
        img
    }

    #[test]
    fn finds_the_four_corners_of_a_square_and_nothing_on_flat_areas() {
        let img = square_image();
        let mut grid = Grid::new(64, 64, 16);
        let mut out = Vec::new();
        detect_in_free_cells(&img, &mut grid, &FastParams::default(), 100, &mut out);
        assert_eq!(out.len(), 4, "{out:?}");
        for c in &out {
            let near = |v: f32| (v - 20.0).abs() <= 2.0 || (v - 39.0).abs() <= 2.0;
            assert!(near(c.x) && near(c.y), "{c:?}");
        }
    }

    #[test]
    fn flat_and_noisy_low_contrast_images_give_no_corners() {
        let mut img = GrayImage::new(64, 64);
        for (i, v) in img.data.iter_mut().enumerate() {
            *v = 128 + ((i * 7919) % 5) as u8; // ±2 grey levels of "sensor noise"
        }
        let mut grid = Grid::new(64, 64, 16);
        let mut out = Vec::new();
        detect_in_free_cells(&img, &mut grid, &FastParams::default(), 100, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn the_row_test_scores_every_pixel_as_the_pixel_test_does() {
        // Blocky noise with edges and corners of every contrast, and saturated patches.
        let (w, h) = (120, 40);
        let mut img = GrayImage::new(w, h);
        for (i, v) in img.data.iter_mut().enumerate() {
            let (x, y) = (i % w, i / w);
            let cell = (x / 3 * 7919 + y / 4 * 104729) % 251;
            *v = match cell % 5 {
                0 => 0,
                1 => 255,
                _ => cell as u8,
            };
        }
        let mut row = FastRow {
            bright: [0; 256],
            dark: [0; 256],
            score: [0; 256],
        };
        for t in [5, 20, 60] {
            let mut corners = 0;
            for y in 3..h - 3 {
                fast9_row(&img, 3..w - 3, y, t, &mut row);
                for x in 3..w - 3 {
                    let want = fast9_score(&img, x, y, t).unwrap_or(0);
                    assert_eq!(row.score[x - 3] as u32, want, "({x}, {y}) t {t}");
                    corners += (want > 0) as usize;
                }
            }
            assert!(corners > 20, "a test image with {corners} corners at t {t}");
        }
    }

    #[test]
    fn run9_finds_exactly_the_circular_runs_of_nine() {
        for m in 0u32..1 << 16 {
            let naive = (0..16).any(|s| (0..9).all(|k| m >> ((s + k) % 16) & 1 == 1));
            assert_eq!(has_run9(m), naive, "{m:016b}");
        }
    }

    #[test]
    fn occupied_cells_are_skipped() {
        let img = square_image();
        let mut grid = Grid::new(64, 64, 16);
        grid.mark(20.0, 20.0);
        let mut out = Vec::new();
        detect_in_free_cells(&img, &mut grid, &FastParams::default(), 100, &mut out);
        assert_eq!(out.len(), 3);
    }
}
