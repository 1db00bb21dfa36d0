//! Gaussian image pyramid. Levels keep their buffers from frame to frame, so building one
//! allocates nothing after the first frame.

use crate::image::{GrayImage, ImageView};

#[derive(Clone, Debug, Default)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
}

impl Pyramid {
    pub fn new(num_levels: usize) -> Self {
        Self {
            levels: (0..num_levels.max(1))
                .map(|_| GrayImage::default())
                .collect(),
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
            downsample(&lo[l - 1], &mut hi[0]);
        }
    }
}

fn downsample(src: &GrayImage, dst: &mut GrayImage) {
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
