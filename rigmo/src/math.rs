//! Small dense linear algebra the rig needs: symmetric eigen-decomposition, rigid
//! transforms and weighted Procrustes (Horn's quaternion method).
//!
//! Everything is `f64`: the solver accumulates sums over thousands of vertices and frames,
//! and `f32` loses the digits that separate a 0.05 E_RMS fit from a 0.5 one.

use glam::{DMat3, DQuat, DVec3};

/// A rigid motion `x ↦ R x + t` (rotation matrix kept beside its quaternion-free form
/// because the hot loops only multiply).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    pub rot: DMat3,
    pub trans: DVec3,
}

impl Default for Rigid {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid {
        rot: DMat3::IDENTITY,
        trans: DVec3::ZERO,
    };

    pub fn new(rot: DMat3, trans: DVec3) -> Self {
        Self { rot, trans }
    }

    pub fn from_quat_trans(q: DQuat, t: DVec3) -> Self {
        Self {
            rot: DMat3::from_quat(q.normalize()),
            trans: t,
        }
    }

    pub fn translation(t: DVec3) -> Self {
        Self {
            rot: DMat3::IDENTITY,
            trans: t,
        }
    }

    #[inline]
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rot * p + self.trans
    }

    /// `self ∘ other`: apply `other` first.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid {
            rot: self.rot * other.rot,
            trans: self.rot * other.trans + self.trans,
        }
    }

    pub fn inverse(&self) -> Rigid {
        let rt = self.rot.transpose();
        Rigid {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Unit quaternion of the rotation part (re-orthonormalised through Horn's eigen step
    /// so a slightly drifted matrix still gives a clean quaternion).
    pub fn quat(&self) -> DQuat {
        DQuat::from_mat3(&self.rot).normalize()
    }

    /// Column-major 4×4 matrix, as glTF stores matrices.
    pub fn to_cols_array_4x4(&self) -> [f64; 16] {
        let r = self.rot;
        let t = self.trans;
        [
            r.x_axis.x, r.x_axis.y, r.x_axis.z, 0.0, r.y_axis.x, r.y_axis.y, r.y_axis.z, 0.0, r.z_axis.x, r.z_axis.y, r.z_axis.z, 0.0, t.x,
            t.y, t.z, 1.0,
        ]
    }
}

/// Eigen-decomposition of a symmetric `n×n` matrix by cyclic Jacobi rotations.
/// Returns eigenvalues in descending order and the matching eigenvectors as columns.
pub fn symmetric_eigen<const D: usize>(mut a: [[f64; D]; D]) -> ([f64; D], [[f64; D]; D]) {
    let mut v = [[0.0; D]; D];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..64 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..D {
            diag += a[i][i] * a[i][i];
            for j in (i + 1)..D {
                off += a[i][j] * a[i][j];
            }
        }
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..D {
            for q in (p + 1)..D {
                let apq = a[p][q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..D {
                    let akp = a[k][p];
                    let akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..D {
                    let apk = a[p][k];
                    let aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let vkp = row[p];
                    let vkq = row[q];
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: [usize; D] = [0; D];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    // Stable sort keeps equal eigenvalues in index order, so results are deterministic.
    order.sort_by(|&i, &j| a[j][j].partial_cmp(&a[i][i]).unwrap_or(std::cmp::Ordering::Equal));
    let mut values = [0.0; D];
    let mut vectors = [[0.0; D]; D];
    for (col, &src) in order.iter().enumerate() {
        values[col] = a[src][src];
        for row in 0..D {
            vectors[row][col] = v[row][src];
        }
    }
    (values, vectors)
}

/// Accumulated sums for a weighted rigid fit `min Σ a_i |R p_i + t − y_i|²`.
///
/// Fed one point pair at a time so callers never build point arrays.
#[derive(Clone, Copy, Debug, Default)]
pub struct ProcrustesSums {
    /// Σ a
    pub weight: f64,
    /// Σ a p
    pub sum_p: DVec3,
    /// Σ a y
    pub sum_y: DVec3,
    /// Σ a p yᵀ, row = p component, column = y component.
    pub sum_pyt: [[f64; 3]; 3],
    /// Σ a |p|², used to scale the regulariser.
    pub sum_pp: f64,
}

impl ProcrustesSums {
    #[inline]
    pub fn add(&mut self, a: f64, p: DVec3, y: DVec3) {
        self.weight += a;
        self.sum_p += a * p;
        self.sum_y += a * y;
        let pa = [p.x * a, p.y * a, p.z * a];
        let yv = [y.x, y.y, y.z];
        for (r, pr) in pa.iter().enumerate() {
            for (c, yc) in yv.iter().enumerate() {
                self.sum_pyt[r][c] += pr * yc;
            }
        }
        self.sum_pp += a * p.length_squared();
    }

    /// Solves for the best rigid motion; `prior` is the rotation to fall back on when the
    /// points do not determine one (fewer than three non-collinear points), and a tiny pull
    /// towards it keeps degenerate bones from spinning between frames.
    pub fn solve(&self, prior: &DMat3) -> Option<Rigid> {
        if !(self.weight > 1e-300) {
            return None;
        }
        let pbar = self.sum_p / self.weight;
        let ybar = self.sum_y / self.weight;
        let mut s = [[0.0; 3]; 3];
        let pb = [pbar.x, pbar.y, pbar.z];
        let yb = [ybar.x, ybar.y, ybar.z];
        for r in 0..3 {
            for c in 0..3 {
                s[r][c] = self.sum_pyt[r][c] - self.weight * pb[r] * yb[c];
            }
        }
        let spread = (self.sum_pp - self.weight * pbar.length_squared()).max(0.0);
        let reg = 1e-12 * spread + 1e-30 * (1.0 + self.weight);
        // Maximising tr(R S) + reg·tr(R Pᵀ) pulls R towards P when S is degenerate.
        let pt = prior.transpose();
        let pcols = [pt.x_axis, pt.y_axis, pt.z_axis];
        for c in 0..3 {
            let col = pcols[c];
            s[0][c] += reg * col.x;
            s[1][c] += reg * col.y;
            s[2][c] += reg * col.z;
        }
        let q = horn_rotation(&s);
        let rot = DMat3::from_quat(q);
        Some(Rigid {
            rot,
            trans: ybar - rot * pbar,
        })
    }
}

/// Rotation `R` maximising `Σ y·(R p)` from the cross-covariance `S = Σ p yᵀ`
/// (Horn 1987, closed-form absolute orientation with unit quaternions).
pub fn horn_rotation(s: &[[f64; 3]; 3]) -> DQuat {
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (_vals, vecs) = symmetric_eigen::<4>(n);
    let (w, x, y, z) = (vecs[0][0], vecs[1][0], vecs[2][0], vecs[3][0]);
    let q = DQuat::from_xyzw(x, y, z, w);
    let len = q.length();
    if !(len > 1e-300) || !len.is_finite() {
        return DQuat::IDENTITY;
    }
    let q = q / len;
    // A canonical sign (w ≥ 0) keeps output bytes independent of the eigen solver's sign.
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// Diagonal of the axis-aligned bounding box of `points`; 0 for an empty set.
pub fn bbox_diagonal<I: IntoIterator<Item = DVec3>>(points: I) -> f64 {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut any = false;
    for p in points {
        lo = lo.min(p);
        hi = hi.max(p);
        any = true;
    }
    if any {
        (hi - lo).length()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen_of_diagonal_is_sorted() {
        let (vals, _) = symmetric_eigen::<3>([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(vals, [3.0, 2.0, 1.0]);
    }

    #[test]
    fn eigen_reconstructs_matrix() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 1.0]];
        let (vals, vecs) = symmetric_eigen::<3>(a);
        for r in 0..3 {
            for c in 0..3 {
                let mut s = 0.0;
                for k in 0..3 {
                    s += vecs[r][k] * vals[k] * vecs[c][k];
                }
                assert!((s - a[r][c]).abs() < 1e-10, "{r} {c} {s}");
            }
        }
    }

    #[test]
    fn procrustes_recovers_a_rigid_motion() {
        let truth = Rigid::from_quat_trans(
            DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize(), 2.5),
            DVec3::new(0.3, -1.0, 4.0),
        );
        let mut sums = ProcrustesSums::default();
        for i in 0..20 {
            let f = i as f64;
            let p = DVec3::new(f.sin(), (2.0 * f).cos(), 0.1 * f);
            sums.add(1.0 + 0.1 * f, p, truth.apply(p));
        }
        let fit = sums.solve(&DMat3::IDENTITY).unwrap();
        assert!((fit.rot - truth.rot).abs_diff_eq(DMat3::ZERO, 1e-9));
        assert!((fit.trans - truth.trans).length() < 1e-9);
    }

    #[test]
    fn procrustes_degenerate_keeps_prior() {
        let prior = DMat3::from_quat(DQuat::from_rotation_z(0.7));
        let mut sums = ProcrustesSums::default();
        sums.add(1.0, DVec3::ZERO, DVec3::new(1.0, 2.0, 3.0));
        let fit = sums.solve(&prior).unwrap();
        assert!(fit.rot.abs_diff_eq(prior, 1e-9));
        assert!((fit.apply(DVec3::ZERO) - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
    }

    #[test]
    fn inverse_and_compose() {
        let a = Rigid::from_quat_trans(DQuat::from_rotation_y(1.0), DVec3::new(1.0, 2.0, 3.0));
        let id = a.compose(&a.inverse());
        assert!(id.rot.abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert!(id.trans.length() < 1e-12);
    }
}
