//! Absolute pose from 2D–3D matches: Grunert's P3P (the quartic is built by polynomial
//! arithmetic from the law-of-cosines equations, roots from the companion matrix), inside
//! RANSAC, then robust Gauss–Newton refinement that also yields the pose information matrix.

use nalgebra::{Matrix2x3, Matrix3, Matrix4, Matrix6, Rotation3, SMatrix, Vector3, Vector6};
use rand_chacha::ChaCha8Rng;

use crate::align::umeyama;
use crate::ransac::{adaptive_iterations, sample_distinct};

/// A camera pose as world → camera: `x_c = R x_w + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseCw {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl PoseCw {
    pub fn identity() -> Self {
        Self {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }
    pub fn center(&self) -> Vector3<f64> {
        -self.r.transpose() * self.t
    }
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
}

fn poly_mul(a: &[f64], b: &[f64], out: &mut [f64; 5]) {
    *out = [0.0; 5];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
}

/// Real roots of c0 + c1 v + … + c4 v⁴ (eigenvalues of the companion matrix, Newton-polished).
fn quartic_roots(c: &[f64; 5], out: &mut Vec<f64>) {
    out.clear();
    let lead = c[4];
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || lead.abs() < 1e-12 * scale {
        return;
    }
    let mut comp = Matrix4::zeros();
    for i in 0..4 {
        comp[(0, i)] = -c[3 - i] / lead;
    }
    comp[(1, 0)] = 1.0;
    comp[(2, 1)] = 1.0;
    comp[(3, 2)] = 1.0;
    for l in comp.complex_eigenvalues().iter() {
        if l.im.abs() > 1e-6 * (1.0 + l.re.abs()) {
            continue;
        }
        let mut v = l.re;
        for _ in 0..3 {
            let f = (((c[4] * v + c[3]) * v + c[2]) * v + c[1]) * v + c[0];
            let df = ((4.0 * c[4] * v + 3.0 * c[3]) * v + 2.0 * c[2]) * v + c[1];
            if df.abs() < 1e-300 {
                break;
            }
            v -= f / df;
        }
        out.push(v);
    }
}

/// Grunert's P3P: up to four poses from three unit bearings `f` and world points `p`.
pub fn p3p(f: &[Vector3<f64>; 3], p: &[Vector3<f64>; 3], out: &mut Vec<PoseCw>) {
    out.clear();
    let a2 = (p[1] - p[2]).norm_squared();
    let b2 = (p[0] - p[2]).norm_squared();
    let c2 = (p[0] - p[1]).norm_squared();
    if a2 < 1e-12 || b2 < 1e-12 || c2 < 1e-12 {
        return;
    }
    let ca = f[1].dot(&f[2]);
    let cb = f[0].dot(&f[2]);
    let cg = f[0].dot(&f[1]);
    // s2 = u·s1, s3 = v·s1; u = N(v)/D(v); substitute into c² K(v) = b² (1 + u² − 2u cosγ).
    let k = [1.0, -2.0 * cb, 1.0];
    let amc = a2 - c2;
    let nn = [b2 + amc, -2.0 * cb * amc, amc - b2];
    let d = [2.0 * b2 * cg, -2.0 * b2 * ca];
    let (mut n2, mut nd, mut d2, mut kd2) = ([0.0; 5], [0.0; 5], [0.0; 5], [0.0; 5]);
    poly_mul(&nn, &nn, &mut n2);
    poly_mul(&nn, &d, &mut nd);
    poly_mul(&d, &d, &mut d2);
    poly_mul(&k, &d2[..3], &mut kd2);
    let q: [f64; 5] =
        std::array::from_fn(|i| b2 * n2[i] - 2.0 * b2 * cg * nd[i] + b2 * d2[i] - c2 * kd2[i]);
    let mut roots = Vec::with_capacity(4);
    quartic_roots(&q, &mut roots);
    for v in roots {
        if v <= 0.0 {
            continue;
        }
        let kv = 1.0 + v * v - 2.0 * v * cb;
        let dv = d[0] + d[1] * v;
        if kv <= 1e-12 || dv.abs() < 1e-12 {
            continue;
        }
        let u = (nn[0] + nn[1] * v + nn[2] * v * v) / dv;
        if u <= 0.0 {
            continue;
        }
        let s1 = (b2 / kv).sqrt();
        let cam = [f[0] * s1, f[1] * (u * s1), f[2] * (v * s1)];
        if let Some(s) = umeyama(p, &cam, false) {
            out.push(PoseCw {
                r: s.rotation.into_inner(),
                t: s.translation,
            });
        }
    }
}

#[inline]
fn reproj2(pose: &PoseCw, p: &Vector3<f64>, x: &Vector3<f64>) -> f64 {
    let q = pose.apply(p);
    if q.z <= 1e-9 {
        return f64::MAX;
    }
    (q.x / q.z - x.x).powi(2) + (q.y / q.z - x.y).powi(2)
}

#[derive(Clone, Debug)]
pub struct PnpResult {
    pub pose: PoseCw,
    pub inliers: Vec<bool>,
    pub num_inliers: usize,
    /// Information matrix (JᵀWJ / σ²) of the refined pose in the left-perturbation tangent
    /// space (ρ translation, φ rotation) of world→camera, σ = the pixel noise in normalised units.
    pub information: Matrix6<f64>,
    /// RMS reprojection error of the inliers, normalised units.
    pub rms: f64,
}

/// A prior on the world → camera rotation (from the gyro): `r` with 1σ `sigma_rad` per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotationPrior {
    pub r: Matrix3<f64>,
    pub sigma_rad: f64,
}

/// P3P-RANSAC followed by Gauss–Newton. `x` are normalised image points (z = 1), `threshold`
/// and `sigma` are in normalised units.
pub fn pnp_ransac(
    points: &[Vector3<f64>],
    x: &[Vector3<f64>],
    threshold: f64,
    sigma: f64,
    confidence: f64,
    max_iters: usize,
    rng: &mut ChaCha8Rng,
) -> Option<PnpResult> {
    pnp_ransac_with_prior(
        points, x, threshold, sigma, confidence, max_iters, None, rng,
    )
}

/// [`pnp_ransac`] whose refinement also weighs a rotation prior: a camera that sees mostly
/// distant points cannot tell a small sideways move from a small turn in the image alone; the
/// gyro can. The inliers are chosen from the image alone.
#[allow(clippy::too_many_arguments)]
pub fn pnp_ransac_with_prior(
    points: &[Vector3<f64>],
    x: &[Vector3<f64>],
    threshold: f64,
    sigma: f64,
    confidence: f64,
    max_iters: usize,
    prior: Option<&RotationPrior>,
    rng: &mut ChaCha8Rng,
) -> Option<PnpResult> {
    let n = points.len();
    if n < 6 || n != x.len() {
        return None;
    }
    let th2 = threshold * threshold;
    let mut idx = [0usize; 3];
    let mut cands = Vec::with_capacity(4);
    let mut best: Option<(f64, PoseCw)> = None;
    let mut iters = max_iters;
    let mut it = 0;
    while it < iters {
        it += 1;
        sample_distinct(rng, n, &mut idx);
        let f: [Vector3<f64>; 3] = std::array::from_fn(|k| x[idx[k]].normalize());
        let p: [Vector3<f64>; 3] = std::array::from_fn(|k| points[idx[k]]);
        p3p(&f, &p, &mut cands);
        for c in &cands {
            let mut cost = 0.0;
            let mut inl = 0;
            for (pp, xx) in points.iter().zip(x) {
                let e = reproj2(c, pp, xx);
                if e < th2 {
                    cost += e;
                    inl += 1;
                } else {
                    cost += th2;
                }
            }
            if best.as_ref().is_none_or(|b| cost < b.0) {
                best = Some((cost, *c));
                iters =
                    adaptive_iterations(inl as f64 / n as f64, 3, confidence, max_iters).max(it);
            }
        }
    }
    let (_, mut pose) = best?;
    let mut inliers = vec![false; n];
    for _ in 0..2 {
        for (i, m) in inliers.iter_mut().enumerate() {
            *m = reproj2(&pose, &points[i], &x[i]) < th2;
        }
        pose = refine_with_prior(&pose, points, x, &inliers, threshold, 10, prior, sigma).0;
    }
    for (i, m) in inliers.iter_mut().enumerate() {
        *m = reproj2(&pose, &points[i], &x[i]) < th2;
    }
    let (pose, h, rms) = refine_with_prior(&pose, points, x, &inliers, threshold, 3, prior, sigma);
    let num_inliers = inliers.iter().filter(|m| **m).count();
    Some(PnpResult {
        pose,
        inliers,
        num_inliers,
        information: h / (sigma * sigma),
        rms,
    })
}

/// Gauss–Newton with Huber weights (knee at `huber`) over the masked matches. Returns the pose,
/// the (weighted) JᵀJ at the solution and the RMS error.
pub fn refine(
    pose: &PoseCw,
    points: &[Vector3<f64>],
    x: &[Vector3<f64>],
    mask: &[bool],
    huber: f64,
    iters: usize,
) -> (PoseCw, Matrix6<f64>, f64) {
    refine_with_prior(pose, points, x, mask, huber, iters, None, 1.0)
}

/// [`refine`] with an optional rotation prior; `sigma` (the pixel noise, normalised units)
/// puts the prior in the same units as the reprojection terms.
#[allow(clippy::too_many_arguments)]
pub fn refine_with_prior(
    pose: &PoseCw,
    points: &[Vector3<f64>],
    x: &[Vector3<f64>],
    mask: &[bool],
    huber: f64,
    iters: usize,
    prior: Option<&RotationPrior>,
    sigma: f64,
) -> (PoseCw, Matrix6<f64>, f64) {
    let mut cur = *pose;
    let mut h = Matrix6::zeros();
    let mut rms = 0.0;
    for it in 0..=iters {
        h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        let mut sum = 0.0;
        let mut cnt = 0usize;
        for i in 0..points.len() {
            if !mask[i] {
                continue;
            }
            let q = cur.apply(&points[i]);
            if q.z <= 1e-6 {
                continue;
            }
            let iz = 1.0 / q.z;
            let e = [q.x * iz - x[i].x, q.y * iz - x[i].y];
            let en = (e[0] * e[0] + e[1] * e[1]).sqrt();
            sum += en * en;
            cnt += 1;
            let w = if en <= huber { 1.0 } else { huber / en };
            let jp = Matrix2x3::new(iz, 0.0, -q.x * iz * iz, 0.0, iz, -q.y * iz * iz);
            // dq/dρ = I, dq/dφ = −[q]×.
            let qx = Matrix3::new(0.0, -q.z, q.y, q.z, 0.0, -q.x, -q.y, q.x, 0.0);
            let mut j = SMatrix::<f64, 2, 6>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&jp);
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-jp * qx));
            let ev = nalgebra::Vector2::new(e[0], e[1]);
            h += w * j.transpose() * j;
            g += w * j.transpose() * ev;
        }
        if let Some(p) = prior {
            // r = log(R Rₚᵀ); under R ← exp(φ) R its Jacobian is ≈ I.
            let wp = (sigma / p.sigma_rad).powi(2);
            let r = Rotation3::from_matrix_unchecked(cur.r * p.r.transpose()).scaled_axis();
            for k in 0..3 {
                h[(3 + k, 3 + k)] += wp;
                g[3 + k] += wp * r[k];
            }
        }
        rms = if cnt > 0 {
            (sum / cnt as f64).sqrt()
        } else {
            f64::MAX
        };
        if it == iters || cnt < 3 {
            break;
        }
        let Some(chol) = h.cholesky() else { break };
        let dx = -chol.solve(&g);
        let rot = Rotation3::new(Vector3::new(dx[3], dx[4], dx[5])).into_inner();
        cur = PoseCw {
            r: rot * cur.r,
            t: rot * cur.t + Vector3::new(dx[0], dx[1], dx[2]),
        };
        if dx.norm() < 1e-10 {
            break;
        }
    }
    (cur, h, rms)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn scene(
        rng: &mut ChaCha8Rng,
        pose: &PoseCw,
        n: usize,
    ) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let mut pts = Vec::new();
        let mut xs = Vec::new();
        while pts.len() < n {
            let c = Vector3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(2.0..8.0),
            );
            let w = pose.r.transpose() * (c - pose.t);
            pts.push(w);
            xs.push(c / c.z);
        }
        (pts, xs)
    }

    #[test]
    fn p3p_has_the_true_pose_among_its_solutions() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth = PoseCw {
            r: Rotation3::from_euler_angles(0.2, -0.3, 0.1).into_inner(),
            t: Vector3::new(0.5, -0.2, 1.0),
        };
        for _ in 0..20 {
            let (pts, xs) = scene(&mut rng, &truth, 3);
            let f: [Vector3<f64>; 3] = std::array::from_fn(|k| xs[k].normalize());
            let p: [Vector3<f64>; 3] = std::array::from_fn(|k| pts[k]);
            let mut out = Vec::new();
            p3p(&f, &p, &mut out);
            let best = out
                .iter()
                .map(|c| (c.r - truth.r).norm() + (c.t - truth.t).norm())
                .fold(f64::MAX, f64::min);
            assert!(best < 1e-6, "best {best} of {} solutions", out.len());
        }
    }

    #[test]
    fn pnp_ransac_rejects_outliers_and_refines() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let truth = PoseCw {
            r: Rotation3::from_euler_angles(-0.1, 0.4, 0.05).into_inner(),
            t: Vector3::new(-0.3, 0.1, 0.7),
        };
        let (pts, mut xs) = scene(&mut rng, &truth, 120);
        for (i, x) in xs.iter_mut().enumerate() {
            x.x += rng.random_range(-0.5..0.5) / 500.0; // ±0.5 px noise at f = 500
            if i % 5 == 0 {
                x.y += 0.05; // 20 % outliers, 25 px off
            }
        }
        let r = pnp_ransac(&pts, &xs, 2.0 / 500.0, 0.3 / 500.0, 0.999, 300, &mut rng).unwrap();
        assert!(
            (r.pose.r - truth.r).norm() < 5e-3,
            "{}",
            (r.pose.r - truth.r).norm()
        );
        assert!((r.pose.t - truth.t).norm() < 1e-2);
        assert!(
            r.num_inliers >= 90 && r.num_inliers <= 96,
            "{}",
            r.num_inliers
        );
        assert!(r.information.cholesky().is_some());
    }
}
