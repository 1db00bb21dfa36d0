//! Grayscale images: a borrowed view for input (any stride) and an owned buffer that keeps its
//! allocation between frames.

use crate::VoError;

/// A borrowed 8-bit grayscale image; rows are `stride` bytes apart.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

impl<'a> ImageView<'a> {
    /// Checks that `data` really holds `height` rows of `stride >= width` bytes.
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, VoError> {
        let needed = if height == 0 {
            0
        } else {
            (height - 1) * stride + width
        };
        if stride < width || data.len() < needed || width == 0 || height == 0 {
            return Err(VoError::ImageSize {
                len: data.len(),
                width,
                height,
                stride,
                needed,
            });
        }
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }
}

/// An owned, tightly packed 8-bit grayscale image.
#[derive(Clone, Debug, Default)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl GrayImage {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// Resizes in place; reuses the allocation when it is large enough.
    pub fn reshape(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0);
    }

    /// Copies a view into this buffer (no allocation once sized).
    pub fn copy_from(&mut self, v: &ImageView) {
        self.reshape(v.width, v.height);
        for y in 0..v.height {
            self.data[y * v.width..(y + 1) * v.width].copy_from_slice(v.row(y));
        }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: self.width,
        }
    }
}
