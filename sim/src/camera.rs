//! The camera model: pinhole intrinsics, Brown–Conrady distortion and the body→camera
//! extrinsics of the scene's mount.
//!
//! This is the one definition of the camera. The renderer draws with it and the VO is told
//! its numbers, so a point lands where the VO expects it. Pixel coordinates follow the
//! OpenCV/Kalibr convention: the centre of pixel (i, j) is at (i, j), so the image spans
//! -0.5..w-0.5. (A GPU puts pixel centres at +0.5; the renderer shifts by half a pixel.)
//!
//! Frames: world ENU (z up), body FLU (x forward, y left, z up), camera x right, y down,
//! z forward.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

/// Pinhole intrinsics plus Brown–Conrady distortion, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Brown–Conrady [k1, k2, p1, p2] (OpenCV's order and meaning).
    pub distortion: [f64; 4],
    /// Pose of the camera in the body frame (camera → body).
    pub body_from_camera: Isometry3<f64>,
}

impl CameraModel {
    /// The camera a scene describes.
    pub fn from_scene(cam: &scenes::Camera) -> CameraModel {
        let k = cam.intrinsics();
        let [roll, pitch, yaw] = cam.mount.angles_rad().map(f64::from);
        CameraModel {
            width: cam.resolution[0],
            height: cam.resolution[1],
            fx: k.fx as f64,
            fy: k.fy as f64,
            cx: k.cx as f64,
            cy: k.cy as f64,
            distortion: cam.distortion.map(f64::from),
            body_from_camera: body_from_camera([roll, pitch, yaw], cam.offset.map(f64::from)),
        }
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn is_distorted(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// Normalised undistorted coordinates → normalised distorted coordinates.
    pub fn distort(&self, xn: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2] = self.distortion;
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Normalised distorted → undistorted coordinates (fixed-point iteration, as OpenCV's
    /// `undistortPoints`; converges for the moderate distortion of real lenses).
    pub fn undistort(&self, xd: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2] = self.distortion;
        let mut x = xd;
        for _ in 0..20 {
            let r2 = x.norm_squared();
            let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
            let dx = 2.0 * p1 * x.x * x.y + p2 * (r2 + 2.0 * x.x * x.x);
            let dy = p1 * (r2 + 2.0 * x.y * x.y) + 2.0 * p2 * x.x * x.y;
            x = Vector2::new((xd.x - dx) / radial, (xd.y - dy) / radial);
        }
        x
    }

    /// A point in the camera frame → pixel (with distortion); `None` behind the camera.
    pub fn project_camera(&self, p: &Point3<f64>) -> Option<Vector2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let d = self.distort(Vector2::new(p.x / p.z, p.y / p.z));
        Some(Vector2::new(
            self.fx * d.x + self.cx,
            self.fy * d.y + self.cy,
        ))
    }

    /// A world point seen from a camera at `world_from_camera` → pixel.
    pub fn project_world(
        &self,
        world_from_camera: &Isometry3<f64>,
        p: &Point3<f64>,
    ) -> Option<Vector2<f64>> {
        self.project_camera(&world_from_camera.inverse_transform_point(p))
    }

    /// Pixel → unit-depth ray in the camera frame (z = 1), undoing distortion.
    pub fn unproject(&self, px: Vector2<f64>) -> Vector3<f64> {
        let xd = Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        let x = self.undistort(xd);
        Vector3::new(x.x, x.y, 1.0)
    }

    /// Where the camera is when the body is at `world_from_body`.
    pub fn world_from_camera(&self, world_from_body: &Isometry3<f64>) -> Isometry3<f64> {
        world_from_body * self.body_from_camera
    }
}

/// Camera → body transform of a camera whose optical axis is turned from body forward by
/// `[roll, pitch (down positive), yaw (left positive)]` and whose centre sits at `offset`
/// (body FLU).
pub fn body_from_camera(angles: [f64; 3], offset: [f64; 3]) -> Isometry3<f64> {
    let [roll, pitch, yaw] = angles;
    // Camera axes for a forward camera: x right = -y_body, y down = -z_body, z = x_body.
    let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    // Rotation about +y_body (left) by a positive angle tips the x axis down.
    let mount = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
    Isometry3::from_parts(
        Translation3::new(offset[0], offset[1], offset[2]),
        UnitQuaternion::from_rotation_matrix(&(mount * base)),
    )
}

/// World → body pose of a level body at `position` with heading `yaw` (ENU, 0 = east).
pub fn level_body(position: [f64; 3], yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(dist: [f64; 4]) -> CameraModel {
        CameraModel {
            width: 640,
            height: 480,
            fx: 320.0,
            fy: 320.0,
            cx: 320.0,
            cy: 240.0,
            distortion: dist,
            body_from_camera: body_from_camera([0.0; 3], [0.0; 3]),
        }
    }

    #[test]
    fn forward_camera_looks_along_body_x_with_image_right_to_the_right() {
        let t = body_from_camera([0.0; 3], [0.1, 0.0, 0.0]);
        let z = t * Vector3::z();
        let x = t * Vector3::x();
        let y = t * Vector3::y();
        assert!((z - Vector3::x()).norm() < 1e-12);
        assert!((x + Vector3::y()).norm() < 1e-12, "right is -y (FLU)");
        assert!((y + Vector3::z()).norm() < 1e-12, "image down is -z");
        assert!((t.translation.vector - Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn down_camera_looks_down_with_image_top_forward() {
        let t = body_from_camera([0.0, std::f64::consts::FRAC_PI_2, 0.0], [0.0; 3]);
        assert!((t * Vector3::z() + Vector3::z()).norm() < 1e-12);
        assert!((t * Vector3::y() + Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn undistort_inverts_distort() {
        let c = cam([-0.25, 0.07, 0.001, -0.0015]);
        for &(x, y) in &[(0.0, 0.0), (0.4, -0.3), (-0.9, 0.6), (0.7, 0.7)] {
            let p = Vector2::new(x, y);
            let back = c.undistort(c.distort(p));
            assert!((back - p).norm() < 1e-9, "{p} → {back}");
        }
    }

    #[test]
    fn project_then_unproject_is_the_same_ray() {
        let c = cam([-0.1, 0.01, 0.0005, 0.0002]);
        let p = Point3::new(0.4, -0.2, 2.0);
        let px = c.project_camera(&p).unwrap();
        let ray = c.unproject(px);
        assert!((ray * 2.0 - p.coords).norm() < 1e-9);
        assert!(c.project_camera(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn world_projection_of_a_point_ahead_of_a_level_drone() {
        let c = cam([0.0; 4]);
        let body = level_body([1.0, 2.0, 1.0], std::f64::consts::FRAC_PI_2); // facing north
        let wc = c.world_from_camera(&body);
        // 3 m north and 0.3 m east (to the right), 0.3 m up.
        let px = c.project_world(&wc, &Point3::new(1.3, 5.0, 1.3)).unwrap();
        assert!((px - Vector2::new(352.0, 208.0)).norm() < 1e-9, "{px}");
    }
}
