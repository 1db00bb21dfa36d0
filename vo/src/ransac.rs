//! RANSAC estimators with adaptive iteration counts and a seeded RNG (deterministic runs):
//! the essential matrix (five-point) with cheirality pose recovery, the translation alone when
//! the gyro gives the rotation (two-point), and rotation only.

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::align::umeyama;
use crate::five_point::{decompose, five_point, sampson};
use crate::triangulate::triangulate;

/// Iterations needed to draw one all-inlier sample with probability `confidence`.
pub fn adaptive_iterations(inlier_ratio: f64, sample: usize, confidence: f64, max: usize) -> usize {
    let w = inlier_ratio.clamp(0.0, 1.0).powi(sample as i32);
    if w >= 1.0 - 1e-12 {
        return 1;
    }
    if w <= 1e-12 {
        return max;
    }
    let n = (1.0 - confidence).ln() / (1.0 - w).ln();
    (n.ceil() as usize).clamp(1, max)
}

/// Draws `k` distinct indices below `n` into `out`.
pub fn sample_distinct(rng: &mut ChaCha8Rng, n: usize, out: &mut [usize]) {
    let mut i = 0;
    while i < out.len() {
        let c = rng.random_range(0..n);
        if !out[..i].contains(&c) {
            out[i] = c;
            i += 1;
        }
    }
}

#[derive(Clone, Debug)]
pub struct RelativePose {
    /// `x2 = R x1 + t`, |t| = 1.
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    /// Inliers in front of both cameras for the chosen (R, t).
    pub num_in_front: usize,
}

/// MSAC cost of an essential matrix (Sampson distances, each capped at `th2`) and its inlier
/// count.
fn msac_score(
    e: &Matrix3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    th2: f64,
) -> (f64, usize) {
    let mut cost = 0.0;
    let mut inl = 0;
    for (p, q) in x1.iter().zip(x2) {
        let d = sampson(e, p, q);
        if d < th2 {
            inl += 1;
            cost += d;
        } else {
            cost += th2;
        }
    }
    (cost, inl)
}

/// Which correspondences an essential matrix explains (Sampson distance below `th2`).
fn inlier_mask(e: &Matrix3<f64>, x1: &[Vector3<f64>], x2: &[Vector3<f64>], th2: f64) -> Vec<bool> {
    x1.iter()
        .zip(x2)
        .map(|(p, q)| sampson(e, p, q) < th2)
        .collect()
}

/// Cheirality: how many of the masked correspondences triangulate in front of both cameras
/// for `x2 = R x1 + t`.
fn count_in_front(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    mask: &[bool],
) -> usize {
    (0..x1.len())
        .filter(|&i| mask[i])
        .filter(|&i| {
            triangulate(
                &Matrix3::identity(),
                &Vector3::zeros(),
                r,
                t,
                &x1[i],
                &x2[i],
            )
            .is_some_and(|p| p.z > 0.0 && (r * p + t).z > 0.0)
        })
        .count()
}

/// Five-point RANSAC on normalised points (z = 1), MSAC scoring on Sampson distance, then pose
/// recovery by cheirality over the inliers. `threshold` is in normalised units.
pub fn essential_ransac(
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    threshold: f64,
    confidence: f64,
    max_iters: usize,
    rng: &mut ChaCha8Rng,
) -> Option<RelativePose> {
    let n = x1.len();
    if n < 8 || n != x2.len() {
        return None;
    }
    let th2 = threshold * threshold;
    let mut idx = [0usize; 5];
    let mut sols = Vec::with_capacity(10);
    let mut best: Option<(f64, Matrix3<f64>)> = None;
    let mut best_inl = 0usize;
    let mut iters = max_iters;
    let mut it = 0;
    while it < iters {
        it += 1;
        sample_distinct(rng, n, &mut idx);
        let a: [Vector3<f64>; 5] = std::array::from_fn(|k| x1[idx[k]]);
        let b: [Vector3<f64>; 5] = std::array::from_fn(|k| x2[idx[k]]);
        sols.clear();
        five_point(&a, &b, &mut sols);
        for e in &sols {
            let (cost, inl) = msac_score(e, x1, x2, th2);
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, *e));
                best_inl = inl;
                iters =
                    adaptive_iterations(inl as f64 / n as f64, 5, confidence, max_iters).max(it);
            }
        }
    }
    let (_, e) = best?;
    let inliers = inlier_mask(&e, x1, x2, th2);
    debug_assert_eq!(inliers.iter().filter(|b| **b).count(), best_inl);
    let mut choice: Option<(usize, Matrix3<f64>, Vector3<f64>)> = None;
    for (r, t) in decompose(&e)? {
        let front = count_in_front(&r, &t, x1, x2, &inliers);
        if choice.as_ref().is_none_or(|c| front > c.0) {
            choice = Some((front, r, t));
        }
    }
    let (num_in_front, rotation, translation) = choice?;
    Some(RelativePose {
        rotation,
        translation,
        num_inliers: best_inl,
        inliers,
        num_in_front,
    })
}

/// Translation direction for a known rotation (`x2 = R x1 + t`, R from the gyro): each
/// correspondence says t ⊥ (R x1) × x2, so two give t, RANSAC finds the inliers (MSAC on the
/// Sampson distance of E = [t]ₓR, `threshold` in normalised units), a least-squares fit over
/// them refines t, and cheirality picks its sign. Small vertical or sideways motion of a
/// forward camera looks almost like a small pitch or yaw to the five-point solver; with the
/// rotation known, that ambiguity is gone.
pub fn translation_ransac(
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    rotation: &Matrix3<f64>,
    threshold: f64,
    confidence: f64,
    max_iters: usize,
    rng: &mut ChaCha8Rng,
) -> Option<RelativePose> {
    let n = x1.len();
    if n < 8 || n != x2.len() {
        return None;
    }
    let th2 = threshold * threshold;
    let normals: Vec<Vector3<f64>> = x1
        .iter()
        .zip(x2)
        .map(|(a, b)| (rotation * a).cross(b))
        .collect();
    let essential = |t: &Vector3<f64>| t.cross_matrix() * rotation;
    let mut idx = [0usize; 2];
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut iters = max_iters;
    let mut it = 0;
    while it < iters {
        it += 1;
        sample_distinct(rng, n, &mut idx);
        let t = normals[idx[0]].cross(&normals[idx[1]]);
        let norm = t.norm();
        if norm.is_nan() || norm <= 1e-12 {
            continue;
        }
        let t = t / norm;
        let (cost, inl) = msac_score(&essential(&t), x1, x2, th2);
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, t));
            iters = adaptive_iterations(inl as f64 / n as f64, 2, confidence, max_iters).max(it);
        }
    }
    let (_, t0) = best?;
    let inliers_of = |t: &Vector3<f64>| inlier_mask(&essential(t), x1, x2, th2);
    // Least squares over the inliers: t spans the null space of Σ n̂ n̂ᵀ.
    let mut inliers = inliers_of(&t0);
    let mut m = Matrix3::zeros();
    for (nv, _) in normals.iter().zip(&inliers).filter(|(_, i)| **i) {
        let l = nv.norm();
        if l > 1e-12 {
            let u = nv / l;
            m += u * u.transpose();
        }
    }
    let eig = m.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let mut t = eig.eigenvectors.column(k).into_owned();
    if t.dot(&t0) < 0.0 {
        t = -t;
    }
    let refined = inliers_of(&t);
    if refined.iter().filter(|b| **b).count() >= inliers.iter().filter(|b| **b).count() {
        inliers = refined;
    } else {
        t = t0;
    }
    let num_inliers = inliers.iter().filter(|b| **b).count();
    let front = |t: &Vector3<f64>| count_in_front(rotation, t, x1, x2, &inliers);
    let (fp, fm) = (front(&t), front(&-t));
    let (translation, num_in_front) = if fp >= fm { (t, fp) } else { (-t, fm) };
    Some(RelativePose {
        rotation: *rotation,
        translation,
        inliers,
        num_inliers,
        num_in_front,
    })
}

/// Pure-rotation model `f2 ≈ R f1` on unit bearings, two-point RANSAC with a Kabsch fit;
/// `threshold` is the angular error in radians. Returns the rotation refitted on all inliers
/// and the inlier mask.
pub fn rotation_ransac(
    f1: &[Vector3<f64>],
    f2: &[Vector3<f64>],
    threshold: f64,
    confidence: f64,
    max_iters: usize,
    rng: &mut ChaCha8Rng,
) -> Option<(Rotation3<f64>, Vec<bool>, usize)> {
    let n = f1.len();
    if n < 3 || n != f2.len() {
        return None;
    }
    let cos_th = threshold.cos();
    let count = |r: &Rotation3<f64>| {
        f1.iter()
            .zip(f2)
            .filter(|(a, b)| (r * *a).dot(b) > cos_th)
            .count()
    };
    let mut idx = [0usize; 2];
    let mut best: Option<(usize, Rotation3<f64>)> = None;
    let mut iters = max_iters;
    let mut it = 0;
    while it < iters {
        it += 1;
        sample_distinct(rng, n, &mut idx);
        let (a0, a1) = (f1[idx[0]], f1[idx[1]]);
        let (b0, b1) = (f2[idx[0]], f2[idx[1]]);
        let src = [a0, a1, a0.cross(&a1)];
        let dst = [b0, b1, b0.cross(&b1)];
        let Some(s) = umeyama(&src, &dst, false) else {
            continue;
        };
        let c = count(&s.rotation);
        if best.as_ref().is_none_or(|b| c > b.0) {
            best = Some((c, s.rotation));
            iters = adaptive_iterations(c as f64 / n as f64, 2, confidence, max_iters).max(it);
        }
    }
    let (_, r) = best?;
    let mask: Vec<bool> = f1
        .iter()
        .zip(f2)
        .map(|(a, b)| (r * a).dot(b) > cos_th)
        .collect();
    let (src, dst): (Vec<_>, Vec<_>) = f1
        .iter()
        .zip(f2)
        .zip(&mask)
        .filter(|(_, m)| **m)
        .map(|((a, b), _)| (*a, *b))
        .unzip();
    let refined = umeyama(&src, &dst, false).map(|s| s.rotation).unwrap_or(r);
    let mask: Vec<bool> = f1
        .iter()
        .zip(f2)
        .map(|(a, b)| (refined * a).dot(b) > cos_th)
        .collect();
    let k = mask.iter().filter(|m| **m).count();
    Some((refined, mask, k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn adaptive_count_shrinks_with_inlier_ratio() {
        assert!(adaptive_iterations(0.9, 5, 0.999, 1000) < 20);
        assert!(adaptive_iterations(0.5, 5, 0.999, 1000) > 200);
        assert_eq!(adaptive_iterations(0.0, 5, 0.999, 1000), 1000);
    }

    #[test]
    fn essential_ransac_recovers_motion_despite_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let r = Rotation3::from_euler_angles(0.02, 0.1, -0.03).into_inner();
        let t = Vector3::new(0.6, 0.05, 0.4).normalize();
        let mut x1 = Vec::new();
        let mut x2 = Vec::new();
        for i in 0..200 {
            let p = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(3.0..12.0),
            );
            let q = r * p + t;
            x1.push(p / p.z);
            let mut b = q / q.z;
            if i % 4 == 0 {
                // 25 % gross outliers.
                b.x += rng.random_range(-0.1..0.1);
                b.y += rng.random_range(-0.1..0.1);
            }
            x2.push(b);
        }
        let rp = essential_ransac(&x1, &x2, 1.0 / 500.0, 0.999, 500, &mut rng).unwrap();
        assert!((rp.rotation - r).norm() < 1e-6);
        assert!((rp.translation - t).norm() < 1e-6);
        assert!(
            rp.num_inliers >= 150 && rp.num_inliers <= 160,
            "{}",
            rp.num_inliers
        );
        assert!(rp.num_in_front >= 145);
    }

    #[test]
    fn translation_ransac_with_a_known_rotation_recovers_the_direction() {
        // A forward camera climbing 2 cm (along its −y) with a tiny pitch: the case where the
        // five-point solver confuses translation and rotation.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let r = Rotation3::from_euler_angles(0.003, 0.0, 0.0).into_inner();
        let t: Vector3<f64> = Vector3::new(0.0, -1.0, 0.05).normalize();
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        for i in 0..150 {
            let p: Vector3<f64> = Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(2.0..8.0),
            );
            let q = r * p + t * 0.02;
            x1.push(p / p.z);
            let mut b = q / q.z;
            if i % 5 == 0 {
                b.x += rng.random_range(-0.05..0.05);
                b.y += rng.random_range(-0.05..0.05);
            }
            x2.push(b);
        }
        let rp = translation_ransac(&x1, &x2, &r, 1.0 / 500.0, 0.999, 100, &mut rng).unwrap();
        assert!((rp.translation - t).norm() < 5e-3, "{}", rp.translation);
        assert_eq!(rp.rotation, r);
        assert!(
            rp.num_inliers >= 115 && rp.num_inliers <= 125,
            "{}",
            rp.num_inliers
        );
        assert!(rp.num_in_front >= 110);
        // A wrong rotation (the gyro lying by 2° about the optical axis, which no translation
        // mimics) cannot explain the points: few inliers.
        let wrong = Rotation3::from_euler_angles(0.003, 0.0, 0.035).into_inner();
        let bad = translation_ransac(&x1, &x2, &wrong, 1.0 / 500.0, 0.999, 100, &mut rng).unwrap();
        assert!(bad.num_inliers < 60, "{}", bad.num_inliers);
    }

    #[test]
    fn rotation_ransac_recovers_a_pure_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.05);
        let f1: Vec<Vector3<f64>> = (0..50)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.5..0.5),
                    1.0,
                )
                .normalize()
            })
            .collect();
        let f2: Vec<Vector3<f64>> = f1.iter().map(|f| r * f).collect();
        let (est, _, k) = rotation_ransac(&f1, &f2, 0.002, 0.999, 200, &mut rng).unwrap();
        assert_eq!(k, 50);
        assert!((est.matrix() - r.matrix()).norm() < 1e-9);
    }
}
