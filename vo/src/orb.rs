//! ORB features: oriented FAST corners with rotated-BRIEF descriptors, matched by Hamming
//! distance inside a search window around each track's predicted position, with Lowe's ratio
//! test, a cross-check (mutual best) and a distance ceiling.
//!
//! One frame's keypoints are extracted once ([`OrbExtractor::extract`]) and serve both the
//! tracks' matching and the choice of new tracks. Every buffer lives in the extractor and is
//! reused frame to frame, so nothing is allocated per frame once warm.

// Index loops over fixed-size tables read clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

use crate::fast::{Grid, has_run9, shi_tomasi};
use crate::image::GrayImage;

/// A 256-bit rotated-BRIEF descriptor.
pub type Descriptor = [u64; 4];

/// Bits that differ between two descriptors.
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

#[derive(Clone, Copy, Debug)]
pub struct OrbParams {
    /// FAST-9 intensity threshold.
    pub fast_threshold: u8,
    /// Minimum Shi–Tomasi score of a keypoint: rejects sensor-noise corners on flat walls.
    pub min_eig: f32,
    /// Side of the extraction cells, pixels.
    pub cell: usize,
    /// Keypoints kept per extraction cell, strongest FAST score first (at most 8): a track's
    /// corner must be among them to be found again, so textured cells need several.
    pub per_cell: usize,
    /// A match needs at most this many differing bits (of 256).
    pub max_hamming: u32,
    /// Lowe's ratio: the best distance must be below `ratio` × the second best.
    pub ratio: f32,
    /// Half side of the square search window around a track's predicted position, pixels.
    pub search_radius_px: f32,
    /// The same for a track never matched yet (no flow to predict with), pixels.
    pub first_search_radius_px: f32,
}

/// Tuned on the KITTI snippet and the synthetic room: a ratio of 0.8 or a first window of
/// 48 px lost the map on KITTI (a turning, forward-driving car moves features 30–90 px a frame).
impl Default for OrbParams {
    fn default() -> Self {
        Self {
            fast_threshold: 20,
            min_eig: 40.0,
            cell: 16,
            per_cell: 4,
            max_hamming: 64,
            ratio: 0.9,
            search_radius_px: 24.0,
            first_search_radius_px: 64.0,
        }
    }
}

const MAX_PER_CELL: usize = 8;
/// Radius of the intensity-centroid patch (ORB's 31×31 patch).
const HALF_PATCH: i32 = 15;
/// Radius inside which BRIEF sample points lie, so that they stay in the patch when rotated.
const PATTERN_RADIUS: i32 = 13;
/// Pixels kept free at the image border: the centroid patch must fit.
pub const ORB_BORDER: usize = HALF_PATCH as usize + 1;

/// The 256 BRIEF test pairs (x1, y1, x2, y2), drawn once at compile time from a fixed seed:
/// each coordinate the mean of two uniform draws in ±13 (σ ≈ 5.3 px, close to BRIEF's best
/// isotropic Gaussian, σ = patch/5), rejected outside the radius-13 disc.
const PATTERN: [[i8; 4]; 256] = make_pattern(0x0_0b5e_ed0f_5eed);

const fn splitmix64(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

const fn pattern_point(s: &mut u64) -> (i8, i8) {
    let span = (2 * PATTERN_RADIUS + 1) as u64;
    loop {
        let mut c = [0i32; 2];
        let mut k = 0;
        while k < 2 {
            let a = (splitmix64(s) % span) as i32 - PATTERN_RADIUS;
            let b = (splitmix64(s) % span) as i32 - PATTERN_RADIUS;
            c[k] = (a + b) / 2;
            k += 1;
        }
        if c[0] * c[0] + c[1] * c[1] <= PATTERN_RADIUS * PATTERN_RADIUS {
            return (c[0] as i8, c[1] as i8);
        }
    }
}

const fn make_pattern(seed: u64) -> [[i8; 4]; 256] {
    let mut s = seed;
    let mut out = [[0i8; 4]; 256];
    let mut n = 0;
    while n < 256 {
        let (x1, y1) = pattern_point(&mut s);
        let (x2, y2) = pattern_point(&mut s);
        if x1 != x2 || y1 != y2 {
            out[n] = [x1, y1, x2, y2];
            n += 1;
        }
    }
    out
}

/// Half width of the circular centroid patch on each row dy = −15..=15.
const fn make_umax() -> [i32; (2 * HALF_PATCH + 1) as usize] {
    let mut u = [0i32; (2 * HALF_PATCH + 1) as usize];
    let mut dy = -HALF_PATCH;
    while dy <= HALF_PATCH {
        let mut w = 0;
        while (w + 1) * (w + 1) + dy * dy <= HALF_PATCH * HALF_PATCH {
            w += 1;
        }
        u[(dy + HALF_PATCH) as usize] = w;
        dy += 1;
    }
    u
}
const UMAX: [i32; (2 * HALF_PATCH + 1) as usize] = make_umax();

/// Unit vector (cos, sin) of the intensity centroid of the circular patch around (x, y), in
/// image axes (x right, y down); (1, 0) for a patch without a centroid direction. Caller keeps
/// (x, y) at least [`ORB_BORDER`] px inside.
pub fn orientation(img: &GrayImage, x: usize, y: usize) -> (f32, f32) {
    let w = img.width;
    let (mut m10, mut m01) = (0i64, 0i64);
    for dy in -HALF_PATCH..=HALF_PATCH {
        let um = UMAX[(dy + HALF_PATCH) as usize];
        let r = (y as i32 + dy) as usize * w;
        let row = &img.data[r + x - um as usize..=r + x + um as usize];
        // Row sweeps of plain integer sums vectorise.
        // Wrapping ops (sums of at most 31 × 15 × 255 fit): no overflow checks, so debug
        // builds vectorise too.
        let (mut s, mut su) = (0i32, 0i32);
        for (i, &v) in row.iter().enumerate() {
            s = s.wrapping_add(v as i32);
            su = su.wrapping_add((i as i32).wrapping_sub(um).wrapping_mul(v as i32));
        }
        m10 += su as i64;
        m01 += dy as i64 * s as i64;
    }
    let (mx, my) = (m10 as f32, m01 as f32);
    let n = (mx * mx + my * my).sqrt();
    if n > 0.0 {
        (mx / n, my / n)
    } else {
        (1.0, 0.0)
    }
}

/// Orientation bins of the steered pattern (11.25° each, as ORB's 12° lookup).
pub const ANGLE_BINS: usize = 32;

/// The BRIEF pattern turned to each of the [`ANGLE_BINS`] orientations, as pixel offsets for
/// one image width: describing a keypoint is then 512 loads, no trigonometry.
#[derive(Clone, Debug, Default)]
pub struct SteeredPattern {
    width: usize,
    /// `ANGLE_BINS` × 512 offsets from the keypoint (row-major pixel index differences).
    offsets: Vec<i32>,
}

impl SteeredPattern {
    /// Rebuilds the table when the image width changes (once, in practice).
    pub fn ensure(&mut self, width: usize) {
        if self.width == width && !self.offsets.is_empty() {
            return;
        }
        self.width = width;
        self.offsets.clear();
        for b in 0..ANGLE_BINS {
            let a = b as f64 * std::f64::consts::TAU / ANGLE_BINS as f64;
            let (s, c) = a.sin_cos();
            for p in PATTERN {
                for j in 0..2 {
                    let (px, py) = (p[2 * j] as f64, p[2 * j + 1] as f64);
                    let rx = (c * px - s * py).round() as i32;
                    let ry = (s * px + c * py).round() as i32;
                    self.offsets.push(ry * width as i32 + rx);
                }
            }
        }
    }

    /// Rotated BRIEF at (x, y) on the smoothed image, the pattern turned to the nearest bin of
    /// the angle (c, s). Caller keeps (x, y) at least [`ORB_BORDER`] px inside.
    pub fn describe(
        &self,
        smooth: &GrayImage,
        x: usize,
        y: usize,
        (c, s): (f32, f32),
    ) -> Descriptor {
        debug_assert_eq!(smooth.width, self.width);
        let turns = s.atan2(c) / std::f32::consts::TAU; // −½..½
        let bin = ((turns * ANGLE_BINS as f32).round() as i32).rem_euclid(ANGLE_BINS as i32);
        let off = &self.offsets[bin as usize * 512..(bin as usize + 1) * 512];
        let centre = y * smooth.width + x;
        let d = &smooth.data;
        let mut out = [0u64; 4];
        // Bits gather in a register word by word; wrapping offsets keep overflow checks out.
        for (word, pairs) in out.iter_mut().zip(off.chunks_exact(128)) {
            let mut acc = 0u64;
            for (b, pair) in pairs.chunks_exact(2).enumerate() {
                let p = d[centre.wrapping_add_signed(pair[0] as isize)];
                let q = d[centre.wrapping_add_signed(pair[1] as isize)];
                acc |= ((p < q) as u64) << b;
            }
            *word = acc;
        }
        out
    }
}

/// [1 4 6 4 1]²/256 blur of `src` into `dst` (borders clamped): BRIEF's tests compare single
/// pixels, so they need the noise smoothed away first.
pub fn smooth5(src: &GrayImage, tmp: &mut Vec<u16>, dst: &mut GrayImage) {
    let (w, h) = (src.width, src.height);
    dst.reshape(w, h);
    tmp.resize(w * h, 0);
    if w < 5 || h < 5 {
        dst.data.copy_from_slice(&src.data);
        return;
    }
    for y in 0..h {
        let s = &src.data[y * w..(y + 1) * w];
        let t = &mut tmp[y * w..(y + 1) * w];
        for x in 2..w - 2 {
            t[x] = s[x - 2] as u16
                + 4 * s[x - 1] as u16
                + 6 * s[x] as u16
                + 4 * s[x + 1] as u16
                + s[x + 2] as u16;
        }
        for x in [0, 1, w - 2, w - 1] {
            let at = |d: isize| s[(x as isize + d).clamp(0, w as isize - 1) as usize] as u16;
            t[x] = at(-2) + 4 * at(-1) + 6 * at(0) + 4 * at(1) + at(2);
        }
    }
    for y in 0..h {
        let r = |d: isize| (y as isize + d).clamp(0, h as isize - 1) as usize * w;
        let (r0, r1, r2, r3, r4) = (r(-2), r(-1), r(0), r(1), r(2));
        let out = &mut dst.data[y * w..(y + 1) * w];
        for x in 0..w {
            let v = tmp[r0 + x] as u32
                + 4 * tmp[r1 + x] as u32
                + 6 * tmp[r2 + x] as u32
                + 4 * tmp[r3 + x] as u32
                + tmp[r4 + x] as u32;
            out[x] = ((v + 128) >> 8) as u8;
        }
    }
}

/// FAST-9's necessary condition, for every pixel at once: an arc of 9 of the 16 circle pixels
/// holds two neighbouring compass pixels (0, 4, 8, 12) and two neighbouring diagonal ones
/// (2, 6, 10, 14), all brighter than centre + t or all darker than centre − t. Branch-free
/// u8 row sweeps that vectorise; `mask` gets 1 where the full test is worth running (0 within
/// 3 px of the border). It passes every FAST-9 corner and rejects most other pixels.
pub fn fast_pretest(img: &GrayImage, t: u8, mask: &mut Vec<u8>) {
    let (w, h) = (img.width, img.height);
    mask.clear();
    mask.resize(w * h, 0);
    if w < 7 || h < 7 {
        return;
    }
    let d = &img.data;
    // Two neighbouring bits set among four taken in circle order.
    let pair = |a: u8, b: u8, c: u8, e: u8| (a & b) | (b & c) | (c & e) | (e & a);
    for y in 3..h - 3 {
        let r = |dy: isize| &d[(y as isize + dy) as usize * w..(y as isize + dy + 1) as usize * w];
        let (um3, um2, row, dp2, dp3) = (r(-3), r(-2), r(0), r(2), r(3));
        let out = &mut mask[y * w..(y + 1) * w];
        for x in 3..w - 3 {
            let c = row[x];
            let (hi, lo) = (c.saturating_add(t), c.saturating_sub(t));
            // Circle order: 0 (0,−3), 4 (3,0), 8 (0,3), 12 (−3,0); 2 (2,−2), 6 (2,2), 10 (−2,2), 14 (−2,−2).
            let comp = [um3[x], row[x + 3], dp3[x], row[x - 3]];
            let diag = [um2[x + 2], dp2[x + 2], dp2[x - 2], um2[x - 2]];
            let b = |v: u8| (v > hi) as u8;
            let k = |v: u8| (v < lo) as u8;
            let bright = pair(b(comp[0]), b(comp[1]), b(comp[2]), b(comp[3]))
                & pair(b(diag[0]), b(diag[1]), b(diag[2]), b(diag[3]));
            let dark = pair(k(comp[0]), k(comp[1]), k(comp[2]), k(comp[3]))
                & pair(k(diag[0]), k(diag[1]), k(diag[2]), k(diag[3]));
            out[x] = bright | dark;
        }
    }
}

/// Offsets of FAST's 16 circle pixels (clockwise from the top) from the top-left corner of
/// the 7×7 window around the centre, for an image `w` wide.
fn circle_offsets(w: usize) -> [usize; 16] {
    const C: [(usize, usize); 16] = [
        (3, 0),
        (4, 0),
        (5, 1),
        (6, 2),
        (6, 3),
        (6, 4),
        (5, 5),
        (4, 6),
        (3, 6),
        (2, 6),
        (1, 5),
        (0, 4),
        (0, 3),
        (0, 2),
        (1, 1),
        (2, 0),
    ];
    C.map(|(x, y)| y * w + x)
}

/// The FAST-9 test and score of [`fast9_score`], with the circle offsets precomputed: the 16
/// pixels are loaded once and tested as plain arrays. Caller keeps (x, y) ≥ 3 px inside.
#[inline]
fn fast9(img: &GrayImage, off: &[usize; 16], x: usize, y: usize, t: u8) -> Option<u32> {
    let w = img.width;
    let win = &img.data[(y - 3) * w + x - 3..=(y + 3) * w + x + 3];
    let c = win[3 * w + 3];
    // u8 arithmetic that cannot overflow (saturating, abs_diff, wrapping sums): no overflow
    // checks in debug builds, and the 16 lanes vectorise.
    let (hi, lo) = (c.saturating_add(t), c.saturating_sub(t));
    let v: [u8; 16] = off.map(|o| win[o]);
    let (mut bright, mut dark, mut score) = (0u32, 0u32, 0u32);
    for k in 0..16 {
        bright |= ((v[k] > hi) as u32) << k;
        dark |= ((v[k] < lo) as u32) << k;
        score = score.wrapping_add(v[k].abs_diff(c).saturating_sub(t) as u32);
    }
    (has_run9(bright) || has_run9(dark)).then_some(score)
}

/// One frame's keypoints, in extraction-cell order (structure of arrays).
#[derive(Clone, Debug, Default)]
pub struct Keypoints {
    pub px: Vec<[f32; 2]>,
    /// Shi–Tomasi score (how well the corner localises).
    pub score: Vec<f32>,
    pub desc: Vec<Descriptor>,
    /// Matched to a track this frame (so not offered as a new track).
    pub used: Vec<bool>,
}

impl Keypoints {
    pub fn len(&self) -> usize {
        self.px.len()
    }

    pub fn is_empty(&self) -> bool {
        self.px.is_empty()
    }

    fn clear(&mut self) {
        self.px.clear();
        self.score.clear();
        self.desc.clear();
        self.used.clear();
    }
}

/// What matching needs of one track.
#[derive(Clone, Copy, Debug)]
pub struct TrackQuery {
    /// Predicted pixel in the current frame.
    pub guess: [f32; 2],
    pub desc: Descriptor,
    /// Never matched before: searched over the wider first window.
    pub fresh: bool,
}

/// ORB extraction and matching, with all of its per-frame buffers.
#[derive(Clone, Debug, Default)]
pub struct OrbExtractor {
    pub params: OrbParams,
    smooth: GrayImage,
    tmp: Vec<u16>,
    steer: SteeredPattern,
    /// Pixels that pass [`fast_pretest`] (one row-sweep pass over the frame).
    candidates: Vec<u8>,
    pub keypoints: Keypoints,
    /// Keypoints of extraction cell i are `cell_start[i]..cell_start[i + 1]`.
    cell_start: Vec<u32>,
    cols: usize,
    rows: usize,
    /// Per keypoint: the best (distance, track) seen from any track's window (cross-check).
    kp_best: Vec<(u32, u32)>,
    /// Per track: best keypoint, its distance and the second-best distance.
    track_best: Vec<(u32, u32, u32)>,
    /// Per track-grid cell: its best new-track candidate.
    cell_pick: Vec<u32>,
}

impl OrbExtractor {
    pub fn new(params: OrbParams) -> Self {
        Self {
            params,
            ..Default::default()
        }
    }

    /// Extracts the frame's keypoints: in each extraction cell up to `per_cell` FAST-9 corners,
    /// strongest first, each at least 3 px from a stronger one and with a passing Shi–Tomasi
    /// score, each with its orientation and rotated-BRIEF descriptor.
    pub fn extract(&mut self, img: &GrayImage) {
        smooth5(img, &mut self.tmp, &mut self.smooth);
        self.steer.ensure(img.width);
        let p = self.params;
        fast_pretest(img, p.fast_threshold, &mut self.candidates);
        self.keypoints.clear();
        let cell = p.cell.max(8);
        let (w, h) = (img.width, img.height);
        self.cols = w.div_ceil(cell);
        self.rows = h.div_ceil(cell);
        self.cell_start.clear();
        self.cell_start.push(0);
        let b = ORB_BORDER;
        let off = circle_offsets(w);
        for cy in 0..self.rows {
            for cx in 0..self.cols {
                let x0 = (cx * cell).max(b);
                let x1 = ((cx + 1) * cell).min(w.saturating_sub(b));
                let y0 = (cy * cell).max(b);
                let y1 = ((cy + 1) * cell).min(h.saturating_sub(b));
                // The four strongest FAST corners of the cell, strongest first.
                let mut top = [(0u32, 0usize, 0usize); 2 * MAX_PER_CELL];
                let last = top.len() - 1;
                for y in y0..y1 {
                    for x in x0..x1 {
                        if self.candidates[y * w + x] == 0 {
                            continue;
                        }
                        let Some(f) = fast9(img, &off, x, y, p.fast_threshold) else {
                            continue;
                        };
                        if f > top[last].0 {
                            top[last] = (f, x, y);
                            top.sort_unstable_by_key(|c| std::cmp::Reverse(c.0));
                        }
                    }
                }
                let mut kept = [(0usize, 0usize); MAX_PER_CELL];
                let mut n = 0;
                let per_cell = p.per_cell.clamp(1, MAX_PER_CELL);
                for &(f, x, y) in &top {
                    if f == 0 || n == per_cell {
                        break;
                    }
                    // One corner is one keypoint: skip the neighbours of a stronger one.
                    if kept[..n]
                        .iter()
                        .any(|&(kx, ky)| kx.abs_diff(x).max(ky.abs_diff(y)) < 3)
                    {
                        continue;
                    }
                    let s = shi_tomasi(img, x, y);
                    if s < p.min_eig {
                        continue;
                    }
                    kept[n] = (x, y);
                    n += 1;
                    let dir = orientation(img, x, y);
                    self.keypoints.px.push([x as f32, y as f32]);
                    self.keypoints.score.push(s);
                    let desc = self.steer.describe(&self.smooth, x, y, dir);
                    self.keypoints.desc.push(desc);
                    self.keypoints.used.push(false);
                }
                self.cell_start.push(self.keypoints.len() as u32);
            }
        }
    }

    /// Matches each track against this frame's keypoints: the best keypoint in the track's
    /// search window, if it is within `max_hamming`, passes the ratio test against the
    /// window's second best, and the track is also that keypoint's best (cross-check). Fills
    /// `out` (one entry per track: the keypoint's index or `None`) and marks the keypoints used.
    pub fn match_tracks(&mut self, tracks: &[TrackQuery], out: &mut Vec<Option<u32>>) {
        let p = self.params;
        let cell = p.cell.max(8) as f32;
        self.kp_best.clear();
        self.kp_best
            .resize(self.keypoints.len(), (u32::MAX, u32::MAX));
        self.track_best.clear();
        for (ti, t) in tracks.iter().enumerate() {
            let r = if t.fresh {
                p.first_search_radius_px
            } else {
                p.search_radius_px
            };
            let [gx, gy] = t.guess;
            let mut best = (u32::MAX, u32::MAX, u32::MAX); // (keypoint, distance, second)
            if !(gx.is_finite() && gy.is_finite() && self.cols > 0 && self.rows > 0) {
                self.track_best.push(best);
                continue;
            }
            let in_grid = |v: f32, n: usize| (v / cell).floor().clamp(0.0, n as f32 - 1.0) as usize;
            let (cx0, cx1) = (in_grid(gx - r, self.cols), in_grid(gx + r, self.cols));
            let (cy0, cy1) = (in_grid(gy - r, self.rows), in_grid(gy + r, self.rows));
            // The cells of one window row hold one contiguous run of keypoints.
            let runs = (cy0..=cy1).map(|cy| {
                let a = self.cell_start[cy * self.cols + cx0] as usize;
                a..self.cell_start[cy * self.cols + cx1 + 1] as usize
            });
            let kps = &self.keypoints;
            let inside = |k: usize| {
                let [kx, ky] = kps.px[k];
                (kx - gx).abs() <= r && (ky - gy).abs() <= r
            };
            for k in runs.clone().flatten().filter(|&k| inside(k)) {
                let d = hamming(&t.desc, &kps.desc[k]);
                if d < best.1 {
                    best = (k as u32, d, u32::MAX);
                }
                if d < self.kp_best[k].0 {
                    self.kp_best[k] = (d, ti as u32);
                }
            }
            if best.0 != u32::MAX {
                // The runner-up for the ratio test: the best keypoint more than 3 px from the
                // winner (one corner found twice, in neighbouring cells, is not ambiguity).
                let [bx, by] = kps.px[best.0 as usize];
                for k in runs.flatten().filter(|&k| inside(k)) {
                    let [kx, ky] = kps.px[k];
                    if (kx - bx).abs().max((ky - by).abs()) > 3.0 {
                        best.2 = best.2.min(hamming(&t.desc, &kps.desc[k]));
                    }
                }
            }
            self.track_best.push(best);
        }
        out.clear();
        for (ti, &(k, d, second)) in self.track_best.iter().enumerate() {
            let ok = k != u32::MAX
                && d <= p.max_hamming
                && (second == u32::MAX || (d as f32) < p.ratio * second as f32)
                && self.kp_best[k as usize].1 == ti as u32;
            if ok {
                self.keypoints.used[k as usize] = true;
            }
            out.push(ok.then_some(k));
        }
    }

    /// Appends to `out` (keypoint indices) the best unused keypoint, by Shi–Tomasi score, of
    /// every free cell of `grid`, strongest first, at most `max_new`, and marks those cells.
    pub fn new_in_free_cells(&mut self, grid: &mut Grid, max_new: usize, out: &mut Vec<u32>) {
        let kp = &self.keypoints;
        self.cell_pick.clear();
        self.cell_pick.resize(grid.occupied.len(), u32::MAX);
        for k in 0..kp.len() {
            if kp.used[k] {
                continue;
            }
            let [x, y] = kp.px[k];
            let Some(c) = grid.index(x, y) else { continue };
            let j = self.cell_pick[c];
            if !grid.occupied[c] && (j == u32::MAX || kp.score[k] > kp.score[j as usize]) {
                self.cell_pick[c] = k as u32;
            }
        }
        let start = out.len();
        out.extend(self.cell_pick.iter().filter(|&&k| k != u32::MAX));
        out[start..].sort_unstable_by(|&a, &b| {
            kp.score[b as usize]
                .total_cmp(&kp.score[a as usize])
                .then(a.cmp(&b))
        });
        out.truncate(start + max_new);
        for &k in &out[start..] {
            let [x, y] = kp.px[k as usize];
            grid.mark(x, y);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random grey levels on a 6 px lattice, bilinearly interpolated: blobs and corners
    /// everywhere, no repetition.
    fn texture(w: usize, h: usize, seed: u64) -> impl Fn(f32, f32) -> f32 {
        let (gw, gh) = (w / 6 + 3, h / 6 + 3);
        let mut s = seed;
        let lattice: Vec<f32> = (0..gw * gh)
            .map(|_| (splitmix64(&mut s) % 256) as f32)
            .collect();
        move |x: f32, y: f32| {
            let (u, v) = (
                (x / 6.0).clamp(0.0, (gw - 2) as f32),
                (y / 6.0).clamp(0.0, (gh - 2) as f32),
            );
            let (i, j) = (u.floor() as usize, v.floor() as usize);
            let (a, b) = (u - i as f32, v - j as f32);
            let at = |i: usize, j: usize| lattice[j * gw + i];
            (1.0 - a) * (1.0 - b) * at(i, j)
                + a * (1.0 - b) * at(i + 1, j)
                + (1.0 - a) * b * at(i, j + 1)
                + a * b * at(i + 1, j + 1)
        }
    }

    fn image(w: usize, h: usize, f: impl Fn(f32, f32) -> f32) -> GrayImage {
        let mut img = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                img.data[y * w + x] = f(x as f32, y as f32).round().clamp(0.0, 255.0) as u8;
            }
        }
        img
    }

    fn descriptor_at(img: &GrayImage, x: usize, y: usize) -> Descriptor {
        let mut tmp = Vec::new();
        let mut sm = GrayImage::default();
        smooth5(img, &mut tmp, &mut sm);
        let mut steer = SteeredPattern::default();
        steer.ensure(img.width);
        steer.describe(&sm, x, y, orientation(img, x, y))
    }

    #[test]
    fn fast_pretest_and_fast9_agree_with_the_klt_detectors_fast9() {
        let (w, h) = (160, 120);
        let img = image(w, h, texture(w, h, 5));
        let mut mask = Vec::new();
        fast_pretest(&img, 20, &mut mask);
        let off = circle_offsets(w);
        let mut n = 0;
        for y in 3..h - 3 {
            for x in 3..w - 3 {
                let want = crate::fast::fast9_score(&img, x, y, 20);
                n += want.is_some() as usize;
                assert_eq!(fast9(&img, &off, x, y, 20), want, "({x}, {y})");
                assert!(
                    want.is_none() || mask[y * w + x] == 1,
                    "pretest rejects ({x}, {y})"
                );
            }
        }
        assert!(n > 100, "{n} corners");
    }

    #[test]
    fn pattern_is_fixed_inside_the_disc_and_has_no_degenerate_pairs() {
        for p in PATTERN {
            for j in 0..2 {
                let (x, y) = (p[2 * j] as i32, p[2 * j + 1] as i32);
                assert!(x * x + y * y <= PATTERN_RADIUS * PATTERN_RADIUS, "{p:?}");
            }
            assert!(p[0] != p[2] || p[1] != p[3]);
        }
        assert_eq!(PATTERN, make_pattern(0x0_0b5e_ed0f_5eed));
    }

    #[test]
    fn rotated_patch_keeps_its_descriptor_and_other_patches_do_not_match() {
        let (w, h) = (240, 240);
        let tex = texture(w, h, 7);
        let a = image(w, h, &tex);
        // The same scene turned by 30° about the image centre.
        let (c, s) = (30f32.to_radians().cos(), 30f32.to_radians().sin());
        let (ox, oy) = (120.0, 120.0);
        let b = image(w, h, |x, y| {
            let (dx, dy) = (x - ox, y - oy);
            tex(ox + c * dx + s * dy, oy - s * dx + c * dy)
        });
        let mut same = Vec::new();
        let mut other = Vec::new();
        for (px, py) in [
            (120, 120),
            (100, 130),
            (140, 105),
            (125, 90),
            (95, 100),
            (150, 140),
        ] {
            let da = descriptor_at(&a, px, py);
            // Where (px, py) of `a` lands in `b`.
            let (dx, dy) = (px as f32 - ox, py as f32 - oy);
            let (qx, qy) = (ox + c * dx - s * dy, oy + s * dx + c * dy);
            let db = descriptor_at(&b, qx.round() as usize, qy.round() as usize);
            same.push(hamming(&da, &db));
            other.push(hamming(&da, &descriptor_at(&b, 60, 180)));
            other.push(hamming(&da, &descriptor_at(&a, px + 40, py - 35)));
        }
        eprintln!("rotated: {same:?}, unrelated: {other:?}");
        assert!(same.iter().all(|&d| d <= 50), "rotated {same:?}");
        assert!(other.iter().all(|&d| d >= 80), "unrelated {other:?}");
    }

    #[test]
    fn matching_recovers_a_known_shift() {
        let (w, h) = (320, 240);
        let tex = texture(w, h, 11);
        let (sx, sy) = (5.0, -3.0);
        let a = image(w, h, &tex);
        let b = image(w, h, |x, y| tex(x - sx, y - sy));
        let mut orb = OrbExtractor::new(OrbParams::default());
        orb.extract(&a);
        let queries = queries_at(&orb.keypoints, false);
        let from = orb.keypoints.px.clone();
        orb.extract(&b);
        let mut m = Vec::new();
        orb.match_tracks(&queries, &mut m);
        let matched: Vec<_> = m
            .iter()
            .zip(&from)
            .filter_map(|(k, p)| k.map(|k| (orb.keypoints.px[k as usize], *p)))
            .collect();
        let correct = matched
            .iter()
            .filter(|(q, p)| (q[0] - p[0] - sx).abs() <= 1.0 && (q[1] - p[1] - sy).abs() <= 1.0)
            .count();
        eprintln!(
            "{} keypoints, {} matched, {correct} correct",
            queries.len(),
            matched.len()
        );
        assert!(queries.len() >= 100, "only {} keypoints", queries.len());
        assert!(
            matched.len() * 10 >= queries.len() * 6,
            "{} matched",
            matched.len()
        );
        assert!(
            correct * 10 >= matched.len() * 9,
            "{correct} of {} correct",
            matched.len()
        );
    }

    /// One track query per keypoint, guessed where the keypoint is.
    fn queries_at(k: &Keypoints, fresh: bool) -> Vec<TrackQuery> {
        (0..k.len())
            .map(|i| TrackQuery {
                guess: k.px[i],
                desc: k.desc[i],
                fresh,
            })
            .collect()
    }

    #[test]
    fn same_input_gives_identical_output() {
        let (w, h) = (200, 160);
        let tex = texture(w, h, 3);
        let a = image(w, h, &tex);
        let b = image(w, h, |x, y| tex(x - 2.0, y + 1.0));
        let run = || {
            let mut orb = OrbExtractor::new(OrbParams::default());
            orb.extract(&a);
            let q = queries_at(&orb.keypoints, true);
            orb.extract(&b);
            let mut m = Vec::new();
            orb.match_tracks(&q, &mut m);
            (orb.keypoints.px.clone(), orb.keypoints.desc.clone(), m)
        };
        let first = run();
        assert!(!first.0.is_empty());
        assert_eq!(first, run());
    }
}
