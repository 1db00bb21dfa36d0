//! Gaussian image pyramid. Levels keep their buffers from frame to frame, so building one
//! allocates nothing after the first frame.

use crate::image::{GrayImage, ImageView};

#[derive(Clone, Debug, Default)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
    /// One row of vertical [1 2 1] sums (scratch of `downsample`).
    column_sums: Vec<u16>,
}

impl Pyramid {
    pub fn new(num_levels: usize) -> Self {
        Self {
            levels: (0..num_levels.max(1))
                .map(|_| GrayImage::default())
                .collect(),
            column_sums: Vec::new(),
        }
    }

    pub fn num_levels(&self) -> usize {
        self.levels.len()
    }

    pub fn level(&self, i: usize) -> &GrayImage {
        &self.levels[i]
    }

    /// Level 0 is a copy of `img`; each further level is a [1 2 1]²/16 blur decimated by two.
    pub fn build(&mut self, img: &ImageView) {
        self.levels[0].copy_from(img);
        for l in 1..self.levels.len() {
            let (lo, hi) = self.levels.split_at_mut(l);
            downsample(&lo[l - 1], &mut hi[0], &mut self.column_sums);
        }
    }
}

/// Separable: each output row first sums its three source rows [1 2 1] per column (a
/// straight sweep the compiler vectorises), then each output pixel three of those sums.
/// Integer sums of the same terms as the 3×3 kernel, so the result is exact.
fn downsample(src: &GrayImage, dst: &mut GrayImage, sums: &mut Vec<u16>) {
    let w = (src.width / 2).max(1);
    let h = (src.height / 2).max(1);
    dst.reshape(w, h);
    let sw = src.width;
    let sh = src.height;
    sums.resize(sw, 0);
    for y in 0..h {
        let y0 = (2 * y).saturating_sub(1);
        let y1 = (2 * y).min(sh - 1);
        let y2 = (2 * y + 1).min(sh - 1);
        let r0 = &src.data[y0 * sw..(y0 + 1) * sw];
        let r1 = &src.data[y1 * sw..(y1 + 1) * sw];
        let r2 = &src.data[y2 * sw..(y2 + 1) * sw];
        // Wrapping sums cannot overflow here (at most 16 × 255) and keep a debug build's
        // overflow checks out of the loops, which would stop them vectorising.
        for (((s, &a), &b), &c) in sums.iter_mut().zip(r0).zip(r1).zip(r2) {
            *s = (a as u16)
                .wrapping_add((b as u16) << 1)
                .wrapping_add(c as u16);
        }
        let out = &mut dst.data[y * w..(y + 1) * w];
        let at = |x: usize| sums[x.min(sw - 1)] as u32;
        // The left edge repeats column 0; inside, 2x ± 1 are both columns of the source.
        out[0] = ((at(0) + 2 * at(0) + at(1) + 8) >> 4) as u8;
        let inner = w.min((sw - 1) / 2);
        for (x, o) in out.iter_mut().enumerate().take(inner).skip(1) {
            let three = &sums[2 * x - 1..2 * x + 2];
            let s = (three[0] as u32)
                .wrapping_add((three[1] as u32) << 1)
                .wrapping_add(three[2] as u32)
                .wrapping_add(8);
            *o = (s >> 4) as u8;
        }
        for (x, o) in out.iter_mut().enumerate().skip(inner.max(1)) {
            let s = at(2 * x - 1) + 2 * at(2 * x) + at(2 * x + 1);
            *o = ((s + 8) >> 4) as u8;
        }
    }
}

/// The 3×3 [1 2 1]² / 16 kernel pixel by pixel, as `downsample` was first written: the
/// reference it must match.
#[cfg(test)]
fn downsample_reference(src: &GrayImage, dst: &mut GrayImage) {
    let w = (src.width / 2).max(1);
    let h = (src.height / 2).max(1);
    dst.reshape(w, h);
    let sw = src.width;
    let sh = src.height;
    for y in 0..h {
        let y0 = (2 * y).saturating_sub(1);
        let y1 = (2 * y).min(sh - 1);
        let y2 = (2 * y + 1).min(sh - 1);
        let r0 = &src.data[y0 * sw..(y0 + 1) * sw];
        let r1 = &src.data[y1 * sw..(y1 + 1) * sw];
        let r2 = &src.data[y2 * sw..(y2 + 1) * sw];
        let out = &mut dst.data[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            let x0 = (2 * x).saturating_sub(1);
            let x1 = (2 * x).min(sw - 1);
            let x2 = (2 * x + 1).min(sw - 1);
            let col = |r: &[u8]| r[x0] as u32 + 2 * r[x1] as u32 + r[x2] as u32;
            let s = col(r0) + 2 * col(r1) + col(r2);
            *o = ((s + 8) >> 4) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_separable_downsample_equals_the_3x3_kernel_at_every_size() {
        for (sw, sh) in [(640, 480), (641, 481), (7, 5), (2, 2), (1, 1), (3, 9)] {
            let src = GrayImage {
                width: sw,
                height: sh,
                data: (0..sw * sh)
                    .map(|i| ((i * 7919 + i / 3) % 256) as u8)
                    .collect(),
            };
            let (mut a, mut b) = (GrayImage::default(), GrayImage::default());
            downsample(&src, &mut a, &mut Vec::new());
            downsample_reference(&src, &mut b);
            assert_eq!((a.width, a.height), (b.width, b.height));
            assert!(a.data == b.data, "{sw}x{sh}");
        }
    }

    #[test]
    fn levels_halve_and_keep_mean() {
        let img = GrayImage {
            width: 64,
            height: 48,
            data: (0..64 * 48).map(|i| (i % 64) as u8 * 3).collect(),
        };
        let mut p = Pyramid::new(3);
        p.build(&img.view());
        assert_eq!((p.level(1).width, p.level(1).height), (32, 24));
        assert_eq!((p.level(2).width, p.level(2).height), (16, 12));
        // A horizontal ramp stays a ramp of twice the slope.
        let l1 = p.level(1);
        let d = l1.get(11, 5) as i32 - l1.get(10, 5) as i32;
        assert_eq!(d, 6);
    }
}
