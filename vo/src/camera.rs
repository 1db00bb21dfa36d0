//! Pinhole camera with Brown–Conrady distortion (k1 k2 k3 radial, p1 p2 tangential), the
//! model of OpenCV, EuRoC (`radial-tangential`) and TUM RGB-D.

use nalgebra::{Vector2, Vector3};

use crate::VoError;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraIntrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl CameraIntrinsics {
    /// A camera without distortion.
    pub fn pinhole(width: usize, height: usize, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        }
    }

    pub fn validate(&self) -> Result<(), VoError> {
        let finite = [
            self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite || self.fx <= 0.0 || self.fy <= 0.0 || self.width < 32 || self.height < 32 {
            return Err(VoError::Config(format!(
                "camera intrinsics must be finite with fx, fy > 0 and an image of at least 32x32 px, got {self:?}"
            )));
        }
        Ok(())
    }

    pub fn has_distortion(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
            .iter()
            .any(|v| *v != 0.0)
    }

    /// Applies distortion to a normalised image point.
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Pixel → undistorted normalised coordinates (z = 1 plane). Distortion is inverted by
    /// fixed-point iteration, which converges for the mild lenses these datasets use.
    pub fn unproject(&self, u: f64, v: f64) -> Vector2<f64> {
        let d = Vector2::new((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        if !self.has_distortion() {
            return d;
        }
        let mut p = d;
        for _ in 0..20 {
            let (x, y) = (p.x, p.y);
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let dx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
            let dy = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
            let next = Vector2::new((d.x - dx) / radial, (d.y - dy) / radial);
            let done = (next - p).norm_squared() < 1e-24;
            p = next;
            if done {
                break;
            }
        }
        p
    }

    /// Unit bearing vector of a pixel in the camera frame (x right, y down, z forward).
    pub fn bearing(&self, u: f64, v: f64) -> Vector3<f64> {
        let p = self.unproject(u, v);
        Vector3::new(p.x, p.y, 1.0).normalize()
    }

    /// Camera-frame point → pixel (with distortion); `None` behind the camera.
    pub fn project(&self, pc: &Vector3<f64>) -> Option<Vector2<f64>> {
        if pc.z <= 1e-9 {
            return None;
        }
        let d = self.distort(Vector2::new(pc.x / pc.z, pc.y / pc.z));
        Some(Vector2::new(
            self.fx * d.x + self.cx,
            self.fy * d.y + self.cy,
        ))
    }

    /// Mean focal length: converts a pixel threshold into normalised units.
    pub fn focal(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unproject_inverts_project_with_distortion() {
        let mut c = CameraIntrinsics::pinhole(752, 480, 458.654, 457.296, 367.215, 248.375);
        // EuRoC cam0.
        c.k1 = -0.28340811;
        c.k2 = 0.07395907;
        c.p1 = 0.00019359;
        c.p2 = 1.76187114e-05;
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.6, 0.45), (0.7, 0.5)] {
            let pc = Vector3::new(x, y, 1.0);
            let px = c.project(&pc).unwrap();
            let back = c.unproject(px.x, px.y);
            assert!(
                (back - Vector2::new(x, y)).norm() < 1e-9,
                "{x} {y} -> {back}"
            );
        }
    }

    #[test]
    fn rejects_bad_intrinsics() {
        assert!(
            CameraIntrinsics::pinhole(640, 480, 0.0, 500.0, 320.0, 240.0)
                .validate()
                .is_err()
        );
        assert!(
            CameraIntrinsics::pinhole(640, 480, f64::NAN, 500.0, 320.0, 240.0)
                .validate()
                .is_err()
        );
        assert!(
            CameraIntrinsics::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0)
                .validate()
                .is_ok()
        );
    }
}
