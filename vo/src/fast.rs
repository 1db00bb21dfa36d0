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

/// Whether a 16-bit circle mask holds 9 contiguous set bits (wrapping round).
#[inline]
pub(crate) fn has_run9(m: u32) -> bool {
    let mut r = m | (m << 16);
    for _ in 0..8 {
        r &= r >> 1;
    }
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
    for cy in 0..grid.rows {
        for cx in 0..grid.cols {
            if grid.occupied[cy * grid.cols + cx] {
                continue;
            }
            let x0 = (cx * grid.cell).max(b);
            let x1 = ((cx + 1) * grid.cell).min(img.width - b);
            let y0 = (cy * grid.cell).max(b);
            let y1 = ((cy + 1) * grid.cell).min(img.height - b);
            // The three strongest FAST corners of the cell; the Shi–Tomasi score (the costly
            // part) is computed for those only.
            let mut top: [(u32, usize, usize); 3] = [(0, 0, 0); 3];
            for y in y0..y1 {
                for x in x0..x1 {
                    let Some(f) = fast9_score(img, x, y, p.threshold) else {
                        continue;
                    };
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
    fn occupied_cells_are_skipped() {
        let img = square_image();
        let mut grid = Grid::new(64, 64, 16);
        grid.mark(20.0, 20.0);
        let mut out = Vec::new();
        detect_in_free_cells(&img, &mut grid, &FastParams::default(), 100, &mut out);
        assert_eq!(out.len(), 3);
    }
}
