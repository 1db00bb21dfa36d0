//! Writing frames as PNG files (the CLI and debugging use it; the closed loop does not).

use std::path::Path;

use super::RenderError;

/// Save 8-bit gray pixels (row-major, `width × height`) as a PNG file.
pub fn save_gray_png(path: &Path, width: u32, height: u32, gray: &[u8]) -> Result<(), RenderError> {
    let img = image::GrayImage::from_raw(width, height, gray.to_vec()).ok_or_else(|| {
        RenderError::Request(format!(
            "{} bytes is not a {width}×{height} gray image",
            gray.len()
        ))
    })?;
    img.save(path)
        .map_err(|e| RenderError::Request(format!("writing {}: {e}", path.display())))
}
