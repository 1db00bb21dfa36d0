//! Video files, decoded to 8-bit grayscale by the `ffmpeg` program (Debian package `ffmpeg`),
//! frame by frame through a pipe, so long videos need no temporary files or memory for all
//! frames. Timestamps come from the stream's frame rate.

use std::io::Read;
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Stdio};

use anyhow::{Context, Result, bail};
use vo::CameraIntrinsics;

/// Size and frame rate of the first video stream, from `ffprobe`.
pub fn probe(path: &Path) -> Result<(usize, usize, f64)> {
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=width,height,r_frame_rate",
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .output()
        .map_err(|e| {
            anyhow::anyhow!(
                "cannot run ffprobe ({e}); install the Debian package `ffmpeg` to read videos"
            )
        })?;
    if !out.status.success() {
        bail!(
            "ffprobe cannot read {}: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let s = String::from_utf8_lossy(&out.stdout);
    let v: Vec<&str> = s.trim().split(',').collect();
    if v.len() < 3 {
        bail!(
            "{}: no video stream (ffprobe said `{}`)",
            path.display(),
            s.trim()
        );
    }
    let w: usize = v[0].parse().context("ffprobe width")?;
    let h: usize = v[1].parse().context("ffprobe height")?;
    let fps = match v[2].split_once('/') {
        Some((a, b)) => a.parse::<f64>()? / b.parse::<f64>()?,
        None => v[2].parse::<f64>()?,
    };
    if !(fps.is_finite() && fps > 0.0) || w == 0 || h == 0 {
        bail!(
            "{}: unusable stream (size {w}x{h}, frame rate {})",
            path.display(),
            v[2]
        );
    }
    Ok((w, h, fps))
}

/// Frames of a video as grayscale buffers, in order.
pub struct VideoFrames {
    child: Child,
    stdout: ChildStdout,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
}

impl VideoFrames {
    pub fn open(path: &Path) -> Result<Self> {
        let (width, height, fps) = probe(path)?;
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(["-f", "rawvideo", "-pix_fmt", "gray", "-"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot run ffmpeg ({e}); install the Debian package `ffmpeg` to read videos"
                )
            })?;
        let stdout = child.stdout.take().context("ffmpeg stdout")?;
        Ok(Self {
            child,
            stdout,
            width,
            height,
            fps,
        })
    }

    /// Reads the next frame into `buf`; `Ok(false)` at the end of the video.
    pub fn next_frame(&mut self, buf: &mut Vec<u8>) -> Result<bool> {
        buf.resize(self.width * self.height, 0);
        let mut got = 0;
        while got < buf.len() {
            let n = self
                .stdout
                .read(&mut buf[got..])
                .context("reading frames from ffmpeg")?;
            if n == 0 {
                break;
            }
            got += n;
        }
        if got == buf.len() {
            return Ok(true);
        }
        let status = self.child.wait()?;
        if !status.success() || got != 0 {
            let mut err = String::new();
            if let Some(mut e) = self.child.stderr.take() {
                let _ = e.read_to_string(&mut err);
            }
            let last: Vec<&str> = err.lines().rev().take(5).collect();
            bail!(
                "ffmpeg failed ({status}, {got} bytes of a partial frame): {}",
                last.into_iter().rev().collect::<Vec<_>>().join(" | ")
            );
        }
        Ok(false)
    }
}

impl Drop for VideoFrames {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Camera for a video: a KITTI `calib.txt` (`P0:` line) or a text file
/// `fx fy cx cy [k1 k2 p1 p2 k3]`.
pub fn read_calib(path: &Path, width: usize, height: usize) -> Result<CameraIntrinsics> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let nums = |s: &str| -> Result<Vec<f64>> {
        s.split_whitespace()
            .map(|x| {
                x.parse::<f64>()
                    .with_context(|| format!("{}: `{x}` is not a number", path.display()))
            })
            .collect()
    };
    if let Some(p0) = text.lines().find_map(|l| l.trim().strip_prefix("P0:")) {
        let p = nums(p0)?;
        if p.len() != 12 {
            bail!(
                "{}: P0 has {} numbers, expected 12",
                path.display(),
                p.len()
            );
        }
        return Ok(CameraIntrinsics::pinhole(
            width, height, p[0], p[5], p[2], p[6],
        ));
    }
    let v = nums(&text)?;
    if v.len() != 4 && v.len() != 9 {
        bail!(
            "{}: expected a KITTI `P0:` line or `fx fy cx cy [k1 k2 p1 p2 k3]`, got {} numbers",
            path.display(),
            v.len()
        );
    }
    let mut c = CameraIntrinsics::pinhole(width, height, v[0], v[1], v[2], v[3]);
    if v.len() == 9 {
        (c.k1, c.k2, c.p1, c.p2, c.k3) = (v[4], v[5], v[6], v[7], v[8]);
    }
    Ok(c)
}
