//! Sliding-window bundle adjustment: Levenberg–Marquardt over keyframe poses and map points,
//! with the points eliminated by the Schur complement (so each step solves only a 6k × 6k
//! system for k keyframes) and a Huber loss so a few bad tracks cannot pull the window.
//!
//! Poses are world → camera (`x_c = R x_w + t`); observations are normalised image points
//! (z = 1). The first `fixed` poses stay put: two fixed poses remove the seven-degree gauge
//! freedom (rotation, translation and scale) a monocular window has.
//!
//! [`RotationLink`]s tie pairs of poses to the gyro's rotation between them. Vision alone lets
//! a window turn where the picture is ambiguous — a camera flying at a textured wall trades
//! yaw for sideways motion — and each adjustment then handed the next frames a turned map
//! (11° in 4 s); the gyro knows better over a keyframe interval.

use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Matrix3x6, Rotation3, Vector2};
use nalgebra::{Matrix6x3, Vector3, Vector6};

use crate::pnp::PoseCw;

/// One image measurement of a point in a pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub pose: usize,
    pub point: usize,
    /// Normalised image coordinates (x/z, y/z).
    pub xy: Vector2<f64>,
}

/// The gyro's rotation cam_j ← cam_i between poses `i` and `j` of the window, with its weight
/// against a reprojection residual (the squared ratio of the image noise, normalised, to the
/// rotation's 1σ in radians).
#[derive(Clone, Copy, Debug)]
pub struct RotationLink {
    pub i: usize,
    pub j: usize,
    pub r_ji: Rotation3<f64>,
    pub weight: f64,
}

impl RotationLink {
    /// How far the poses' relative rotation is from the gyro's (axis-angle, rad).
    fn error(&self, poses: &[PoseCw]) -> Vector3<f64> {
        let rel = Rotation3::from_matrix_unchecked(poses[self.j].r * poses[self.i].r.transpose());
        (self.r_ji.inverse() * rel).scaled_axis()
    }
}

#[derive(Clone, Copy, Debug)]
pub struct BundleParams {
    /// Huber threshold on the residual norm, normalised units (≈ pixels / focal).
    pub huber: f64,
    pub max_iterations: usize,
    /// Poses `0..fixed` are held (the gauge); at least 1.
    pub fixed: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct BundleReport {
    pub iterations: usize,
    /// Robust cost before and after (½ Σ ρ(‖r‖²)).
    pub initial_cost: f64,
    pub final_cost: f64,
}

/// Huber ρ of a squared residual and its IRLS weight.
#[inline]
fn huber(e2: f64, k: f64) -> (f64, f64) {
    if e2 <= k * k {
        (e2, 1.0)
    } else {
        let e = e2.sqrt();
        (2.0 * k * e - k * k, k / e)
    }
}

/// Residual and camera-frame point of one observation; `None` behind the camera.
#[inline]
fn residual(
    pose: &PoseCw,
    p: &Vector3<f64>,
    xy: &Vector2<f64>,
) -> Option<(Vector2<f64>, Vector3<f64>)> {
    let c = pose.apply(p);
    if c.z <= 1e-9 {
        return None;
    }
    Some((Vector2::new(c.x / c.z - xy.x, c.y / c.z - xy.y), c))
}

fn cost(
    poses: &[PoseCw],
    points: &[Vector3<f64>],
    obs: &[Observation],
    links: &[RotationLink],
    k: f64,
) -> f64 {
    let gyro: f64 = links
        .iter()
        .map(|l| 0.5 * l.weight * l.error(poses).norm_squared())
        .sum();
    gyro + obs
        .iter()
        .map(
            |o| match residual(&poses[o.pose], &points[o.point], &o.xy) {
                Some((r, _)) => 0.5 * huber(r.norm_squared(), k).0,
                // Behind the camera: as costly as a residual of one radian.
                None => 0.5 * huber(1.0, k).0,
            },
        )
        .sum::<f64>()
}

/// Refines `poses[fixed..]` and all `points` in place, against the observations and the gyro's
/// `links`. Observations or links of unknown poses or points are an error of the caller and
/// panic.
pub fn bundle_adjust(
    poses: &mut [PoseCw],
    points: &mut [Vector3<f64>],
    obs: &[Observation],
    links: &[RotationLink],
    params: &BundleParams,
) -> BundleReport {
    let fixed = params.fixed.max(1).min(poses.len());
    let n_free = poses.len() - fixed;
    let k = params.huber;
    let initial_cost = cost(poses, points, obs, links, k);
    let mut report = BundleReport {
        iterations: 0,
        initial_cost,
        final_cost: initial_cost,
    };
    if obs.is_empty() || points.is_empty() {
        return report;
    }
    // Observations grouped by point, for the Schur complement.
    let mut by_point: Vec<Vec<usize>> = vec![Vec::new(); points.len()];
    for (i, o) in obs.iter().enumerate() {
        by_point[o.point].push(i);
    }
    let nc = 6 * n_free;
    let mut lambda = 1e-4;
    let mut cur = initial_cost;
    // Per-observation Jacobian blocks and per-point normal blocks, reused across iterations.
    let mut jc: Vec<Matrix2x3<f64>> = vec![Matrix2x3::zeros(); obs.len()];
    let mut jcam: Vec<nalgebra::Matrix2x6<f64>> = vec![nalgebra::Matrix2x6::zeros(); obs.len()];
    let mut res: Vec<Vector2<f64>> = vec![Vector2::zeros(); obs.len()];
    let mut wts: Vec<f64> = vec![0.0; obs.len()];
    for it in 0..params.max_iterations {
        report.iterations = it + 1;
        // Linearise.
        for (i, o) in obs.iter().enumerate() {
            let pose = &poses[o.pose];
            let Some((r, c)) = residual(pose, &points[o.point], &o.xy) else {
                wts[i] = 0.0;
                continue;
            };
            let iz = 1.0 / c.z;
            let jp = Matrix2x3::new(iz, 0.0, -c.x * iz * iz, 0.0, iz, -c.y * iz * iz);
            // d x_c / d(v, ω) = [I, −[x_c]×] for x_c' = exp(ω)·x_c + v.
            let mut dc = Matrix3x6::zeros();
            dc.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            dc.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-c.cross_matrix()));
            jcam[i] = jp * dc;
            jc[i] = jp * pose.r;
            res[i] = r;
            wts[i] = huber(r.norm_squared(), k).1;
        }
        // Normal equations: U (cameras), V (points, 3×3 blocks), W (cross), b.
        let mut u = DMatrix::<f64>::zeros(nc, nc);
        let mut bc = DVector::<f64>::zeros(nc);
        let mut v = vec![Matrix3::<f64>::zeros(); points.len()];
        let mut bp = vec![Vector3::<f64>::zeros(); points.len()];
        for (i, o) in obs.iter().enumerate() {
            let w = wts[i];
            if w == 0.0 {
                continue;
            }
            v[o.point] += w * jc[i].transpose() * jc[i];
            bp[o.point] -= w * jc[i].transpose() * res[i];
            if o.pose >= fixed {
                let a = 6 * (o.pose - fixed);
                let jt = jcam[i].transpose();
                let mut blk = u.view_mut((a, a), (6, 6));
                blk += w * jt * jcam[i];
                let mut bb = bc.rows_mut(a, 6);
                bb -= w * jt * res[i];
            }
        }
        // The gyro links: e(ω_i, ω_j) ≈ e + r_jiᵀ ω_j − ω_i for left-multiplied rotation steps.
        for l in links {
            let e = l.error(poses);
            let jj = l.r_ji.inverse().into_inner();
            let ji = -Matrix3::identity();
            let free = |p: usize| (p >= fixed).then(|| 6 * (p - fixed) + 3);
            for (pa, ja) in [(l.i, ji), (l.j, jj)] {
                let Some(a) = free(pa) else { continue };
                let mut bb = bc.rows_mut(a, 3);
                bb -= l.weight * ja.transpose() * e;
                for (pb, jb) in [(l.i, ji), (l.j, jj)] {
                    let Some(b) = free(pb) else { continue };
                    let mut blk = u.view_mut((a, b), (3, 3));
                    blk += l.weight * ja.transpose() * jb;
                }
            }
        }
        // Try steps with growing damping until the cost falls.
        let mut accepted = false;
        for _ in 0..10 {
            let mut s = u.clone();
            for d in 0..nc {
                s[(d, d)] += lambda * (1.0 + s[(d, d)]);
            }
            let mut rhs = bc.clone();
            let mut v_inv = vec![Matrix3::<f64>::zeros(); points.len()];
            for (j, ids) in by_point.iter().enumerate() {
                let mut vj = v[j];
                for d in 0..3 {
                    vj[(d, d)] += lambda * (1.0 + vj[(d, d)]);
                }
                let Some(vi) = vj.try_inverse() else { continue };
                v_inv[j] = vi;
                // S −= W_j V_j⁻¹ W_jᵀ, rhs −= W_j V_j⁻¹ b_j over the point's free-pose rows.
                let blocks: Vec<(usize, Matrix6x3<f64>)> = ids
                    .iter()
                    .filter(|&&i| wts[i] != 0.0 && obs[i].pose >= fixed)
                    .map(|&i| {
                        (
                            6 * (obs[i].pose - fixed),
                            wts[i] * jcam[i].transpose() * jc[i],
                        )
                    })
                    .collect();
                for (a, wa) in &blocks {
                    let wv = wa * vi;
                    let mut rr = rhs.rows_mut(*a, 6);
                    rr -= wv * bp[j];
                    for (b, wb) in &blocks {
                        let mut blk = s.view_mut((*a, *b), (6, 6));
                        blk -= wv * wb.transpose();
                    }
                }
            }
            let dc = if nc == 0 {
                DVector::zeros(0)
            } else {
                match s.cholesky() {
                    Some(ch) => ch.solve(&rhs),
                    None => {
                        lambda *= 10.0;
                        continue;
                    }
                }
            };
            // Back-substitute the points and apply the step to copies.
            let mut new_poses = poses.to_vec();
            for (p, np) in new_poses.iter_mut().enumerate().skip(fixed) {
                let d = Vector6::from_iterator(dc.rows(6 * (p - fixed), 6).iter().copied());
                let rot = Rotation3::new(Vector3::new(d[3], d[4], d[5])).into_inner();
                np.r = rot * np.r;
                np.t = rot * np.t + Vector3::new(d[0], d[1], d[2]);
            }
            let mut new_points = points.to_vec();
            for (j, ids) in by_point.iter().enumerate() {
                let mut b = bp[j];
                for &i in ids {
                    let o = &obs[i];
                    if wts[i] == 0.0 || o.pose < fixed {
                        continue;
                    }
                    let d =
                        Vector6::from_iterator(dc.rows(6 * (o.pose - fixed), 6).iter().copied());
                    b -= wts[i] * jc[i].transpose() * (jcam[i] * d);
                }
                new_points[j] += v_inv[j] * b;
            }
            let c = cost(&new_poses, &new_points, obs, links, k);
            if c < cur {
                poses.copy_from_slice(&new_poses);
                points.copy_from_slice(&new_points);
                let gain = (cur - c) / cur.max(1e-300);
                cur = c;
                lambda = (lambda * 0.1).max(1e-9);
                accepted = true;
                if gain < 1e-8 {
                    report.final_cost = cur;
                    return report;
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    report.final_cost = cur;
    report
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Cameras along a line looking at a cloud of points 3–6 m ahead.
    fn scene(
        rng: &mut ChaCha8Rng,
        n_poses: usize,
        n_points: usize,
    ) -> (Vec<PoseCw>, Vec<Vector3<f64>>) {
        let poses = (0..n_poses)
            .map(|i| {
                let r = Rotation3::from_euler_angles(0.0, 0.03 * i as f64, 0.01 * i as f64)
                    .into_inner();
                let c = Vector3::new(0.3 * i as f64, 0.05 * i as f64, 0.1 * i as f64);
                PoseCw { r, t: -r * c }
            })
            .collect();
        let points = (0..n_points)
            .map(|_| {
                Vector3::new(
                    rng.random_range(-2.0..3.0),
                    rng.random_range(-1.5..1.5),
                    rng.random_range(3.0..6.0),
                )
            })
            .collect();
        (poses, points)
    }

    fn observe(poses: &[PoseCw], points: &[Vector3<f64>]) -> Vec<Observation> {
        let mut obs = Vec::new();
        for (i, p) in poses.iter().enumerate() {
            for (j, x) in points.iter().enumerate() {
                let c = p.apply(x);
                obs.push(Observation {
                    pose: i,
                    point: j,
                    xy: Vector2::new(c.x / c.z, c.y / c.z),
                });
            }
        }
        obs
    }

    fn pose_err(a: &PoseCw, b: &PoseCw) -> (f64, f64) {
        let cos = (((a.r * b.r.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        ((a.center() - b.center()).norm(), cos.acos())
    }

    fn perturb(
        rng: &mut ChaCha8Rng,
        poses: &mut [PoseCw],
        points: &mut [Vector3<f64>],
        fixed: usize,
    ) {
        for p in poses.iter_mut().skip(fixed) {
            let w = Vector3::new(
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.02..0.02),
            );
            let dt = Vector3::new(
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.1..0.1),
            );
            let r = Rotation3::new(w).into_inner();
            p.r = r * p.r;
            p.t = r * p.t + dt;
        }
        for x in points.iter_mut() {
            *x += Vector3::new(
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-0.3..0.3),
            );
        }
    }

    /// The gyro's true rotations between neighbours of a window.
    fn links(poses: &[PoseCw], weight: f64) -> Vec<RotationLink> {
        (1..poses.len())
            .map(|j| RotationLink {
                i: j - 1,
                j,
                r_ji: Rotation3::from_matrix_unchecked(poses[j].r * poses[j - 1].r.transpose()),
                weight,
            })
            .collect()
    }

    #[test]
    fn gyro_links_agree_with_a_true_window_and_hold_its_rotation_where_vision_is_weak() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (truth, pts) = scene(&mut rng, 5, 60);
        let params = BundleParams {
            huber: 2.0 / 320.0,
            max_iterations: 50,
            fixed: 2,
        };
        // True links cost nothing at the truth and do not stop convergence to it.
        let obs = observe(&truth, &pts);
        let (mut poses, mut points) = (truth.clone(), pts.clone());
        perturb(&mut rng, &mut poses, &mut points, 2);
        let rep = bundle_adjust(&mut poses, &mut points, &obs, &links(&truth, 10.0), &params);
        assert!(rep.final_cost < 1e-14, "{rep:?}");
        for (p, t) in poses.iter().zip(&truth) {
            assert!(
                pose_err(p, t).1 < 1e-6,
                "rotation off {} rad",
                pose_err(p, t).1
            );
        }
        // Six points seen through 3 mrad of noise leave the newest poses' rotations loose;
        // the gyro's links (1σ 0.5 mrad against 2 mrad of image noise) pull them in.
        let few = &pts[..6];
        let mut noisy = observe(&truth, few);
        for o in noisy.iter_mut().filter(|o| o.pose >= 2) {
            o.xy += Vector2::new(rng.random_range(-3e-3..3e-3), rng.random_range(-3e-3..3e-3));
        }
        let worst = |with: &[RotationLink]| {
            let (mut poses, mut points) = (truth.clone(), few.to_vec());
            let rep = bundle_adjust(&mut poses, &mut points, &noisy, with, &params);
            assert!(rep.final_cost.is_finite(), "{rep:?}");
            poses
                .iter()
                .zip(&truth)
                .map(|(p, t)| pose_err(p, t).1)
                .fold(0.0, f64::max)
        };
        let (alone, held) = (worst(&[]), worst(&links(&truth, (2e-3f64 / 5e-4).powi(2))));
        assert!(
            held < 0.5 * alone,
            "rotation error {held} rad with the gyro, {alone} rad without"
        );
    }

    #[test]
    fn converges_from_perturbed_poses_and_points_to_the_true_ones() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (truth, pts) = scene(&mut rng, 6, 80);
        let obs = observe(&truth, &pts);
        let (mut poses, mut points) = (truth.clone(), pts.clone());
        perturb(&mut rng, &mut poses, &mut points, 2);
        let params = BundleParams {
            huber: 2.0 / 320.0,
            max_iterations: 50,
            fixed: 2,
        };
        let rep = bundle_adjust(&mut poses, &mut points, &obs, &[], &params);
        assert!(rep.initial_cost > 1e-3, "{rep:?}");
        assert!(rep.final_cost < 1e-16, "{rep:?}");
        for (p, t) in poses.iter().zip(&truth) {
            let (dc, dr) = pose_err(p, t);
            assert!(
                dc < 1e-6 && dr < 1e-7,
                "centre off {dc} m, rotation off {dr} rad"
            );
        }
        for (p, t) in points.iter().zip(&pts) {
            assert!((p - t).norm() < 1e-5, "point off {}", (p - t).norm());
        }
    }

    #[test]
    fn huber_loss_keeps_gross_outliers_from_pulling_the_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (truth, pts) = scene(&mut rng, 6, 100);
        let mut noisy = observe(&truth, &pts);
        // 1-pixel noise (f = 320) everywhere; then one measurement in seven 40 px off.
        let px = 1.0 / 320.0;
        for o in noisy.iter_mut() {
            o.xy += Vector2::new(rng.random_range(-px..px), rng.random_range(-px..px));
        }
        let mut bad = noisy.clone();
        for o in bad.iter_mut().skip(3).step_by(7) {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            o.xy += 40.0 * px * Vector2::new(a.cos(), a.sin());
        }
        let mut start = (truth.clone(), pts.clone());
        perturb(&mut rng, &mut start.0, &mut start.1, 2);
        let worst = |obs: &[Observation], huber: f64| {
            let (mut poses, mut points) = start.clone();
            let params = BundleParams {
                huber,
                max_iterations: 50,
                fixed: 2,
            };
            bundle_adjust(&mut poses, &mut points, obs, &[], &params);
            poses
                .iter()
                .zip(&truth)
                .map(|(p, t)| pose_err(p, t).0)
                .fold(0.0, f64::max)
        };
        let noise_only = worst(&noisy, 2.0 * px);
        let robust = worst(&bad, 2.0 * px);
        let plain = worst(&bad, 1e6);
        assert!(
            robust < 4.0 * noise_only,
            "robust BA with outliers {robust} m vs {noise_only} m without"
        );
        assert!(
            plain > 5.0 * robust,
            "least squares {plain} m vs robust {robust} m"
        );
    }

    #[test]
    fn fixed_poses_do_not_move() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (truth, pts) = scene(&mut rng, 4, 40);
        let obs = observe(&truth, &pts);
        let (mut poses, mut points) = (truth.clone(), pts.clone());
        perturb(&mut rng, &mut poses, &mut points, 0);
        let held = poses[..2].to_vec();
        let params = BundleParams {
            huber: 0.01,
            max_iterations: 20,
            fixed: 2,
        };
        let rep = bundle_adjust(&mut poses, &mut points, &obs, &[], &params);
        assert_eq!(&poses[..2], &held[..]);
        assert!(rep.final_cost < rep.initial_cost);
    }
}
