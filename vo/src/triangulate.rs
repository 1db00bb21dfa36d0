//! Two-view triangulation (midpoint of the closest points of the two rays) and the checks a
//! new map point must pass: positive depth, enough parallax, small reprojection error.

use nalgebra::{Matrix3, Vector3};

/// World point from two views. Cameras map world to camera as `x_c = R x_w + t`; `x1`, `x2` are
/// normalised image points (z = 1). `None` for (near-)parallel rays.
pub fn triangulate(
    r1: &Matrix3<f64>,
    t1: &Vector3<f64>,
    r2: &Matrix3<f64>,
    t2: &Vector3<f64>,
    x1: &Vector3<f64>,
    x2: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let c1 = -r1.transpose() * t1;
    let c2 = -r2.transpose() * t2;
    let d1 = (r1.transpose() * x1).normalize();
    let d2 = (r2.transpose() * x2).normalize();
    // Minimise |c1 + a d1 − (c2 + b d2)|².
    let w = c1 - c2;
    let b12 = d1.dot(&d2);
    let den = 1.0 - b12 * b12;
    if den < 1e-12 {
        return None;
    }
    let (e1, e2) = (d1.dot(&w), d2.dot(&w));
    let a = (b12 * e2 - e1) / den;
    let b = (e2 - b12 * e1) / den;
    Some(0.5 * ((c1 + a * d1) + (c2 + b * d2)))
}

/// Parallax angle (radians) at `p` between the two camera centres.
pub fn parallax(c1: &Vector3<f64>, c2: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let (a, b) = ((p - c1).normalize(), (p - c2).normalize());
    a.dot(&b).clamp(-1.0, 1.0).acos()
}

/// Squared reprojection error in normalised units; `None` behind the camera.
#[inline]
pub fn reprojection_error2(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    p: &Vector3<f64>,
    x: &Vector3<f64>,
) -> Option<f64> {
    let q = r * p + t;
    if q.z <= 1e-9 {
        return None;
    }
    Some((q.x / q.z - x.x).powi(2) + (q.y / q.z - x.y).powi(2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn triangulates_an_exact_point() {
        let p = Vector3::new(0.4, -0.3, 5.0);
        let r1 = Matrix3::identity();
        let t1 = Vector3::zeros();
        let r2 = Rotation3::from_euler_angles(0.0, 0.1, 0.0).into_inner();
        let t2 = Vector3::new(-0.5, 0.0, 0.1);
        let x1 = p / p.z;
        let q = r2 * p + t2;
        let x2 = q / q.z;
        let est = triangulate(&r1, &t1, &r2, &t2, &x1, &x2).unwrap();
        assert!((est - p).norm() < 1e-9);
        assert!(triangulate(&r1, &t1, &r1, &t1, &x1, &x1).is_none());
    }
}
