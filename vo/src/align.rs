//! Umeyama / Kabsch alignment of point sets: the rotation (and optionally scale) and
//! translation that best map `src` onto `dst` in the least-squares sense.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// A similarity `dst ≈ s·R·src + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

impl Similarity {
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * p) + self.translation
    }
}

/// Umeyama (1991). `with_scale = false` gives the rigid (Kabsch) solution. Returns `None` when
/// the sets differ in length, hold fewer than 2 points, or are all one point.
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Option<Similarity> {
    let n = src.len();
    if n < 2 || n != dst.len() {
        return None;
    }
    let nf = n as f64;
    let ms = src.iter().sum::<Vector3<f64>>() / nf;
    let md = dst.iter().sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (a, b) = (s - ms, d - md);
        cov += b * a.transpose();
        var_s += a.norm_squared();
    }
    cov /= nf;
    var_s /= nf;
    if !cov.iter().all(|v| v.is_finite()) || var_s <= 1e-300 {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut sdiag = Vector3::new(1.0, 1.0, 1.0);
    if (u.determinant() * vt.determinant()) < 0.0 {
        sdiag.z = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&sdiag) * vt;
    let scale = if with_scale {
        let sv = svd.singular_values;
        (sv.x * sdiag.x + sv.y * sdiag.y + sv.z * sdiag.z) / var_s
    } else {
        1.0
    };
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = md - scale * (rotation * ms);
    Some(Similarity {
        scale,
        rotation,
        translation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_similarity() {
        let truth = Similarity {
            scale: 2.5,
            rotation: Rotation3::from_euler_angles(0.3, -0.7, 1.9),
            translation: Vector3::new(1.0, -2.0, 0.5),
        };
        let src: Vec<Vector3<f64>> = (0..10)
            .map(|i| {
                let f = i as f64;
                Vector3::new(f.sin() * 3.0, (f * 1.7).cos(), f * 0.3 - 1.0)
            })
            .collect();
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| truth.apply(p)).collect();
        let est = umeyama(&src, &dst, true).unwrap();
        assert!((est.scale - 2.5).abs() < 1e-9);
        assert!(est.rotation.angle_to(&truth.rotation) < 1e-9);
        assert!((est.translation - truth.translation).norm() < 1e-9);
        let rigid = umeyama(&src, &dst, false).unwrap();
        assert_eq!(rigid.scale, 1.0);
        assert!(rigid.rotation.angle_to(&truth.rotation) < 1e-9);
    }
}
