//! The five-point relative-pose solver (Stewénius, Engels, Nistér 2006: Gröbner basis /
//! action matrix) and the decomposition of an essential matrix into rotation and translation.
//!
//! Five correspondences give a 4-dimensional null space E = xX + yY + zZ + W. The cubic
//! constraints det(E) = 0 and 2EEᵀE − tr(EEᵀ)E = 0 form ten equations in the 20 monomials of
//! degree ≤ 3 in (x, y, z); Gauss–Jordan elimination on the ten cubic monomials leaves the
//! quotient-ring basis {x², xy, xz, y², yz, z², x, y, z, 1}, on which multiplication by x is a
//! 10×10 action matrix whose real eigenvectors are the (up to ten) solutions.

// Matrix-index loops mirror the algebra.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Complex, Matrix3, SMatrix, SVector, Vector3};

/// Exponents (x, y, z) of the 20 monomials: ten cubics first (eliminated), then the basis.
const EXP: [(u8, u8, u8); 20] = [
    (3, 0, 0),
    (2, 1, 0),
    (2, 0, 1),
    (1, 2, 0),
    (1, 1, 1),
    (1, 0, 2),
    (0, 3, 0),
    (0, 2, 1),
    (0, 1, 2),
    (0, 0, 3),
    (2, 0, 0),
    (1, 1, 0),
    (1, 0, 1),
    (0, 2, 0),
    (0, 1, 1),
    (0, 0, 2),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (0, 0, 0),
];

const fn find(e: (u8, u8, u8)) -> u8 {
    let mut i = 0;
    while i < 20 {
        if EXP[i].0 == e.0 && EXP[i].1 == e.1 && EXP[i].2 == e.2 {
            return i as u8;
        }
        i += 1;
    }
    255
}

/// MUL[i][j]: index of monomial i·j, or 255 when its degree exceeds 3.
const MUL: [[u8; 20]; 20] = {
    let mut t = [[255u8; 20]; 20];
    let mut i = 0;
    while i < 20 {
        let mut j = 0;
        while j < 20 {
            let e = (
                EXP[i].0 + EXP[j].0,
                EXP[i].1 + EXP[j].1,
                EXP[i].2 + EXP[j].2,
            );
            if e.0 + e.1 + e.2 <= 3 {
                t[i][j] = find(e);
            }
            j += 1;
        }
        i += 1;
    }
    t
};

type Poly = [f64; 20];

fn mul(a: &Poly, b: &Poly) -> Poly {
    let mut out = [0.0; 20];
    for i in 0..20 {
        if a[i] == 0.0 {
            continue;
        }
        for j in 0..20 {
            if b[j] == 0.0 {
                continue;
            }
            let k = MUL[i][j];
            debug_assert!(k != 255, "degree overflow in five-point polynomial product");
            out[k as usize] += a[i] * b[j];
        }
    }
    out
}

fn add(a: &Poly, b: &Poly) -> Poly {
    std::array::from_fn(|i| a[i] + b[i])
}

fn scale(a: &Poly, s: f64) -> Poly {
    std::array::from_fn(|i| a[i] * s)
}

/// Essential matrices consistent with five correspondences `x2ᵀ E x1 = 0` (normalised image
/// points, z = 1). Appends up to ten candidates to `out`.
pub fn five_point(x1: &[Vector3<f64>; 5], x2: &[Vector3<f64>; 5], out: &mut Vec<Matrix3<f64>>) {
    // Constraint rows, padded to 9×9 so that the SVD yields the full null space.
    let mut a = SMatrix::<f64, 9, 9>::zeros();
    for i in 0..5 {
        let (p, q) = (x1[i], x2[i]);
        for r in 0..3 {
            for c in 0..3 {
                a[(i, 3 * r + c)] = q[r] * p[c];
            }
        }
    }
    let svd = a.svd(false, true);
    let Some(vt) = svd.v_t else { return };
    let mut order: [usize; 9] = std::array::from_fn(|i| i);
    order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
    // Null-space basis X, Y, Z, W (rows of Vᵀ for the four smallest singular values).
    let basis: [SVector<f64, 9>; 4] = std::array::from_fn(|k| vt.row(order[k]).transpose());
    // E entries as linear polynomials x·X + y·Y + z·Z + W.
    let e: [[Poly; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let mut p = [0.0; 20];
            p[16] = basis[0][3 * r + c];
            p[17] = basis[1][3 * r + c];
            p[18] = basis[2][3 * r + c];
            p[19] = basis[3][3 * r + c];
            p
        })
    });
    let mut m = SMatrix::<f64, 10, 20>::zeros();
    // det(E) = 0.
    let det = {
        let m0 = add(
            &mul(&e[1][1], &e[2][2]),
            &scale(&mul(&e[1][2], &e[2][1]), -1.0),
        );
        let m1 = add(
            &mul(&e[1][0], &e[2][2]),
            &scale(&mul(&e[1][2], &e[2][0]), -1.0),
        );
        let m2 = add(
            &mul(&e[1][0], &e[2][1]),
            &scale(&mul(&e[1][1], &e[2][0]), -1.0),
        );
        add(
            &add(&mul(&e[0][0], &m0), &scale(&mul(&e[0][1], &m1), -1.0)),
            &mul(&e[0][2], &m2),
        )
    };
    for k in 0..20 {
        m[(0, k)] = det[k];
    }
    // EEᵀ (quadratics) and its trace.
    let eet: [[Poly; 3]; 3] = std::array::from_fn(|r| {
        std::array::from_fn(|c| {
            let mut s = [0.0; 20];
            for (a, b) in e[r].iter().zip(&e[c]) {
                s = add(&s, &mul(a, b));
            }
            s
        })
    });
    let tr = add(&add(&eet[0][0], &eet[1][1]), &eet[2][2]);
    // 2·EEᵀE − tr(EEᵀ)·E = 0 (nine cubics).
    for r in 0..3 {
        for c in 0..3 {
            let mut s = [0.0; 20];
            for k in 0..3 {
                s = add(&s, &mul(&eet[r][k], &e[k][c]));
            }
            let eq = add(&scale(&s, 2.0), &scale(&mul(&tr, &e[r][c]), -1.0));
            for k in 0..20 {
                m[(1 + 3 * r + c, k)] = eq[k];
            }
        }
    }
    // Gauss–Jordan with partial pivoting on the ten cubic columns.
    for col in 0..10 {
        let mut piv = col;
        for r in col + 1..10 {
            if m[(r, col)].abs() > m[(piv, col)].abs() {
                piv = r;
            }
        }
        if m[(piv, col)].abs() < 1e-12 {
            return; // degenerate sample
        }
        m.swap_rows(col, piv);
        let p = m[(col, col)];
        for k in 0..20 {
            m[(col, k)] /= p;
        }
        for r in 0..10 {
            if r != col {
                let f = m[(r, col)];
                if f != 0.0 {
                    for k in 0..20 {
                        m[(r, k)] -= f * m[(col, k)];
                    }
                }
            }
        }
    }
    // Action matrix of x on the basis b = (x², xy, xz, y², yz, z², x, y, z, 1):
    // x·b[0..6] are the cubics x³, x²y, x²z, xy², xyz, xz² = −(reduced row)·b.
    let mut act = SMatrix::<f64, 10, 10>::zeros();
    for (row, cubic) in [0usize, 1, 2, 3, 4, 5].into_iter().enumerate() {
        for k in 0..10 {
            act[(row, k)] = -m[(cubic, 10 + k)];
        }
    }
    act[(6, 0)] = 1.0; // x·x = x²
    act[(7, 1)] = 1.0; // x·y = xy
    act[(8, 2)] = 1.0; // x·z = xz
    act[(9, 6)] = 1.0; // x·1 = x
    let eig = act.complex_eigenvalues();
    for i in 0..10 {
        let l: Complex<f64> = eig[i];
        if l.im.abs() > 1e-8 * (1.0 + l.re.abs()) {
            continue;
        }
        let Some(v) = eigenvector(&act, l.re) else {
            continue;
        };
        if v[9].abs() < 1e-12 {
            continue;
        }
        let (x, y, z) = (v[6] / v[9], v[7] / v[9], v[8] / v[9]);
        let mut em = Matrix3::zeros();
        for r in 0..3 {
            for c in 0..3 {
                let k = 3 * r + c;
                em[(r, c)] = x * basis[0][k] + y * basis[1][k] + z * basis[2][k] + basis[3][k];
            }
        }
        let n = em.norm();
        if n > 0.0 && n.is_finite() {
            out.push(em / n);
        }
    }
}

/// Eigenvector of `a` for the real eigenvalue `l`, by two steps of inverse iteration.
fn eigenvector(a: &SMatrix<f64, 10, 10>, l: f64) -> Option<SVector<f64, 10>> {
    let shift = l + 1e-10 * (1.0 + l.abs());
    let lu = (a - SMatrix::<f64, 10, 10>::identity() * shift).lu();
    let mut v = SVector::<f64, 10>::from_element(1.0);
    for _ in 0..2 {
        v = lu.solve(&v)?;
        let n = v.norm();
        if !n.is_finite() || n == 0.0 {
            return None;
        }
        v /= n;
    }
    Some(v)
}

/// The four (R, t) factorisations of an essential matrix, `x2 = R x1 + t`, |t| = 1.
pub fn decompose(e: &Matrix3<f64>) -> Option<[(Matrix3<f64>, Vector3<f64>); 4]> {
    let svd = e.svd(true, true);
    let (mut u, mut vt) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if vt.determinant() < 0.0 {
        vt = -vt;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = u * w * vt;
    let r2 = u * w.transpose() * vt;
    let t: Vector3<f64> = u.column(2).into();
    Some([(r1, t), (r1, -t), (r2, t), (r2, -t)])
}

/// Sampson distance² of a correspondence to the epipolar constraint (normalised units²).
#[inline]
pub fn sampson(e: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
    let ex1 = e * x1;
    let etx2 = e.transpose() * x2;
    let num = x2.dot(&ex1);
    let den = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
    if den <= 0.0 {
        f64::MAX
    } else {
        num * num / den
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn finds_the_true_essential_matrix_among_the_solutions() {
        let r = Rotation3::from_euler_angles(0.05, -0.1, 0.08).into_inner();
        let t = Vector3::new(0.3, -0.1, 0.9).normalize();
        let pts = [
            Vector3::new(0.5, 0.3, 4.0),
            Vector3::new(-1.0, 0.2, 5.0),
            Vector3::new(0.2, -0.8, 3.0),
            Vector3::new(1.2, 1.0, 6.0),
            Vector3::new(-0.4, -0.3, 2.5),
        ];
        let x1: [Vector3<f64>; 5] = std::array::from_fn(|i| pts[i] / pts[i].z);
        let x2: [Vector3<f64>; 5] = std::array::from_fn(|i| {
            let q = r * pts[i] + t;
            q / q.z
        });
        let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
        let e_true = (tx * r).normalize();
        let mut sols = Vec::new();
        five_point(&x1, &x2, &mut sols);
        assert!(!sols.is_empty() && sols.len() <= 10);
        let best = sols
            .iter()
            .map(|e| (e - e_true).norm().min((e + e_true).norm()))
            .fold(f64::MAX, f64::min);
        assert!(
            best < 1e-6,
            "closest solution differs by {best}; {} solutions",
            sols.len()
        );
        // Every solution satisfies the five constraints.
        for e in &sols {
            for i in 0..5 {
                assert!(x2[i].dot(&(e * x1[i])).abs() < 1e-8);
            }
        }
        let dec = decompose(&e_true).unwrap();
        assert!(
            dec.iter()
                .any(|(rr, tt)| (rr - r).norm() < 1e-9 && (tt - t).norm() < 1e-9)
        );
    }
}
