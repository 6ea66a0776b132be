//! Small dense linear algebra the rig needs: symmetric eigen-decomposition, rigid
//! transforms and weighted Procrustes (Horn's quaternion method).
//!
//! Everything is `f64`: the solver accumulates sums over thousands of vertices and frames,
//! and `f32` loses the digits that separate a 0.05 E_RMS fit from a 0.5 one.

use glam::{DMat3, DQuat, DVec3};

/// A rigid motion `x ↦ R x + t` (rotation matrix kept beside its quaternion-free form
/// because the hot loops only multiply). After the solver's stretch rounds
/// ([`crate::solver::scale`]) a bone's motion may also stretch along three fixed
/// orthonormal axes U: `rot` = R·U·S·Uᵀ with S diagonal and positive. `apply` and
/// `compose` take it as it is; [`Rigid::quat`], [`Rigid::axis_scales`] and
/// [`Rigid::inverse`] separate it.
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

    /// The inverse motion: `rot`'s transpose where it is a rotation (to rounding), so a
    /// rigid motion's inverse keeps its bits, else its matrix inverse.
    pub fn inverse(&self) -> Rigid {
        let rt = if self.is_rotation() {
            self.rot.transpose()
        } else {
            self.rot.inverse()
        };
        Rigid {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Whether `rot` is a rotation to rounding: RᵀR = I within [`SCALE_ROUNDING`].
    pub fn is_rotation(&self) -> bool {
        let g = self.rot.transpose() * self.rot;
        (g - DMat3::IDENTITY).to_cols_array().iter().all(|v| v.abs() <= SCALE_ROUNDING)
    }

    /// The stretch of the linear part: its singular values, largest first, each rounded to
    /// the nearest value the files store ([`singular_parts`], [`round_to_f16_pair`]); 1 to
    /// rounding for a rotation.
    pub fn stretch(&self) -> DVec3 {
        DVec3::from_array(singular_parts(&self.rot).1.to_array().map(round_to_f16_pair))
    }

    /// Unit quaternion of the rotation part: `rot` itself where it is a rotation, else
    /// `rot` with each column divided by its length, which for `rot` = R·S (a stretch along
    /// the frame's own axes, as a joint's node carries it) is R. Re-orthonormalised through
    /// Horn's eigen step, so a slightly drifted matrix still gives a clean quaternion.
    pub fn quat(&self) -> DQuat {
        if self.is_rotation() {
            DQuat::from_mat3(&self.rot).normalize()
        } else {
            let m = self.rot;
            let cols = [m.x_axis, m.y_axis, m.z_axis].map(|c| c / c.length());
            DQuat::from_mat3(&DMat3::from_cols(cols[0], cols[1], cols[2])).normalize()
        }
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

/// How far a rotation matrix's RᵀR may drift from I by rounding alone; a scale track's
/// smallest step (float16 at 1, 2⁻¹¹) is far above it.
const SCALE_ROUNDING: f64 = 1e-9;

/// `x` rounded to the nearest float16 value (ties to even), for `x` in float16's normal
/// range (6.1e-5..65504; the scales this rounds are within 0.5..=2): UsdSkel stores joint
/// scales as half3, so a scale the solver keeps at a float16 value reaches USD exactly,
/// and glTF's float32 holds it exactly too.
pub fn round_to_f16(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    // float16 keeps 11 significant bits: the spacing at x is 2^(exponent − 10).
    let exponent = x.abs().log2().floor();
    let step = (exponent - 10.0).exp2();
    let q = x / step;
    let r = q.round();
    // Ties to even, as IEEE rounding does.
    let r = if (q - q.trunc()).abs() == 0.5 && r % 2.0 != 0.0 {
        r - q.signum()
    } else {
        r
    };
    r * step
}

/// `now` carried `alpha` times further along the step from `last`: the rotation step
/// (`now · lastᵀ`) as a scaled axis, and the image of `pivot` along a straight line.
/// Moving a point rather than the translation keeps the result independent of where the
/// origin is.
pub fn extrapolate_rigid(last: &Rigid, now: &Rigid, alpha: f64, pivot: DVec3) -> Rigid {
    let mut step = DQuat::from_mat3(&(now.rot * last.rot.transpose())).normalize();
    if step.w < 0.0 {
        step = -step;
    }
    let turn = DQuat::from_scaled_axis(step.to_scaled_axis() * alpha);
    let rot = DMat3::from_quat((turn * now.quat()).normalize());
    let (from, to) = (last.apply(pivot), now.apply(pivot));
    Rigid::new(rot, to + (to - from) * alpha - rot * pivot)
}

/// As [`extrapolate_rigid`], for motions with any linear part L (the affine fit's, within
/// its stretch `range`): L steps along a straight line, then is brought back within the
/// range ([`clamp_stretch`]), and the image of `pivot` goes on along a straight line.
/// Affine maps form a linear space, so the straight line is the natural step; a rotation
/// steps off rotations along it, which the clamp leaves to the fit to repair.
pub fn extrapolate_affine(last: &Rigid, now: &Rigid, alpha: f64, pivot: DVec3, range: (f64, f64)) -> Rigid {
    let lin = clamp_stretch(&(now.rot + (now.rot - last.rot) * alpha), range).unwrap_or(now.rot);
    let (from, to) = (last.apply(pivot), now.apply(pivot));
    Rigid::new(lin, to + (to - from) * alpha - lin * pivot)
}

/// `m` split as U·diag(σ)·Vᵀ (its singular value decomposition) with U and V rotations
/// (determinant +1) and σ largest first; σ₃ < 0 where det m < 0. V holds the eigenvectors
/// of mᵀm; U's columns are m·v normalised, built to be orthonormal where σ is (nearly)
/// zero, so a flat or degenerate map still gets rotations.
pub fn singular_parts(m: &DMat3) -> (DMat3, DVec3, DMat3) {
    let gram = m.transpose() * *m;
    let (values, vectors) = symmetric_eigen(gram.transpose().to_cols_array_2d());
    let mut v = DMat3::from_cols_array_2d(&vectors).transpose();
    if v.determinant() < 0.0 {
        v = DMat3::from_cols(v.x_axis, v.y_axis, -v.z_axis);
    }
    let images = [*m * v.x_axis, *m * v.y_axis, *m * v.z_axis];
    let any = |u: DVec3| if u.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let u1 = images[0].try_normalize().unwrap_or(DVec3::X);
    let u2 = (images[1] - u1 * u1.dot(images[1]))
        .try_normalize()
        .unwrap_or_else(|| u1.cross(any(u1)).normalize());
    let u3 = u1.cross(u2);
    let sigma = DVec3::new(u1.dot(images[0]), u2.dot(images[1]), u3.dot(images[2]));
    debug_assert!(values[0] >= values[2]);
    (DMat3::from_cols(u1, u2, u3), sigma, v)
}

/// `m` with each singular value clamped to `range`, U and V kept; a reflection (det m < 0)
/// has its smallest singular value turned positive. `None` for a map that is not finite.
pub fn clamp_stretch(m: &DMat3, range: (f64, f64)) -> Option<DMat3> {
    if !m.is_finite() {
        return None;
    }
    // Most maps are already in range: then the clamp is the identity, and the eigen
    // decomposition behind the singular values (most of an extrapolated round's cost) is
    // not needed. σ within the range is mᵀm's eigenvalues within its square.
    if m.determinant() > 0.0 && eigenvalues_strictly_within(&(m.transpose() * *m), (range.0 * range.0, range.1 * range.1)) {
        return Some(*m);
    }
    let (u, sigma, v) = singular_parts(m);
    let s = sigma.to_array().map(|x| x.clamp(range.0, range.1));
    Some(u * DMat3::from_diagonal(DVec3::from_array(s)) * v.transpose())
}

/// Whether every eigenvalue of the symmetric `a` lies strictly inside (lo, hi): a − lo·I
/// and hi·I − a both positive definite, by their leading principal minors (Sylvester's
/// criterion). A few dozen operations, where the eigenvalues themselves take a Jacobi
/// decomposition. An eigenvalue within rounding of a bound may go either way, which is
/// harmless where the bounds are a guard, as [`crate::solver::transforms::SCALE_RANGE`] is.
pub fn eigenvalues_strictly_within(a: &DMat3, (lo, hi): (f64, f64)) -> bool {
    let positive_definite = |b: DMat3| {
        let (b00, b01, b11) = (b.x_axis.x, b.y_axis.x, b.y_axis.y);
        b00 > 0.0 && b00 * b11 - b01 * b01 > 0.0 && b.determinant() > 0.0
    };
    let shifted = |s: f64| DMat3::from_diagonal(DVec3::splat(s));
    positive_definite(*a - shifted(lo)) && positive_definite(shifted(hi) - *a)
}

/// The rotation of `m`'s polar decomposition m = R·P (P symmetric positive definite), for
/// det m > 0: the rotation nearest m, U·Vᵀ of its singular value decomposition, which is
/// the R maximising tr(Rᵀ m), Horn's problem for S = mᵀ ([`horn_rotation`]).
pub fn polar_rotation(m: &DMat3) -> DMat3 {
    DMat3::from_quat(horn_rotation(&[m.x_axis.to_array(), m.y_axis.to_array(), m.z_axis.to_array()]))
}

/// `x` (in 2⁻¹³..2¹⁵) as a product a·b of two float16 values, the pair whose product is
/// nearest `x` (of equally near ones, the one with b nearest 1): a stretch the files hold.
/// UsdSkel stores joint scales as half3, whose 11 significant bits held the stretch rounds
/// at E_RMS 0.0021 on fox_walk where unrounded stretches reached 0.0005 (session 38): a
/// stretch joint over a fine one multiplies two of them. Their product is exact in
/// float32, so glTF stores the same number in one scale, and within 1e-5 of `x`
/// relatively (7e-6 the worst found, near 1, where products of two 11-bit mantissas lie
/// sparsest; a single float16 is within 2.4e-4); with it fox_walk's rig ended at 0.0004. With a = A·2^(e−10) and b = B·2⁻¹⁰ (A in 1024..2048, B in
/// 513..=2048 integers) the product is A·B·2^(e−20), so the search is over A.
pub fn split_to_f16_pair(x: f64) -> (f64, f64) {
    if !x.is_finite() || x <= 0.0 {
        return (x, 1.0);
    }
    let e = x.log2().floor();
    let target = x / (e - 20.0).exp2();
    let mut best: (f64, f64, f64) = (f64::INFINITY, 0.0, 1024.0);
    for a in 1024..2048 {
        let a = a as f64;
        let b = (target / a).round().clamp(513.0, 2048.0);
        let gap = (a * b - target).abs();
        if gap < best.0 || (gap == best.0 && (b - 1024.0).abs() < (best.2 - 1024.0).abs()) {
            best = (gap, a, b);
        }
    }
    (best.1 * (e - 10.0).exp2(), best.2 / 1024.0)
}

/// The product of [`split_to_f16_pair`]'s pair: the nearest stretch to `x` the files hold.
pub fn round_to_f16_pair(x: f64) -> f64 {
    let (a, b) = split_to_f16_pair(x);
    a * b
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

/// What [`ProcrustesSums::solve_affine`] needs of the source points p alone: Σ a p pᵀ, the
/// centroid p̄, the centred moment's eigen-decomposition and its regularised inverse. A
/// bone's support and bind positions are the same in every frame, so the transform step
/// builds this once per bone, not once per bone and frame (the same numbers either way).
#[derive(Clone, Copy, Debug)]
pub struct AffineSource {
    /// Σ a p pᵀ.
    sum_ppt: DMat3,
    /// p̄ = Σ a p / Σ a.
    pbar: DVec3,
    /// The centred moment Cov's eigenvalues, largest first, and its eigenvectors as columns.
    spreads: [f64; 3],
    axes: DMat3,
    /// The flat-support pull, 1e-6 of Cov's trace.
    pull: f64,
    /// (Cov + pull·I)⁻¹.
    regularised_inverse: DMat3,
}

impl AffineSource {
    /// From Σ a, Σ a p and Σ a p pᵀ over the pairs; `None` for points without weight or
    /// spread, which have no affine fit.
    pub fn new(weight: f64, sum_p: DVec3, sum_ppt: &DMat3) -> Option<Self> {
        if !(weight > 1e-300) {
            return None;
        }
        let pbar = sum_p / weight;
        let cov = *sum_ppt - DMat3::from_cols(pbar * pbar.x, pbar * pbar.y, pbar * pbar.z) * weight;
        let spread = cov.x_axis.x + cov.y_axis.y + cov.z_axis.z;
        if !(spread > 0.0) {
            return None;
        }
        let (spreads, vectors) = symmetric_eigen(cov.transpose().to_cols_array_2d());
        let pull = 1e-6 * spread;
        Some(AffineSource {
            sum_ppt: *sum_ppt,
            pbar,
            spreads,
            axes: DMat3::from_cols_array_2d(&vectors).transpose(),
            pull,
            regularised_inverse: (cov + DMat3::from_diagonal(DVec3::splat(pull))).inverse(),
        })
    }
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
        // Both terms are squared lengths, so a sequence scaled by a power of two gets the
        // same rotations to the last bit (an absolute floor here broke that).
        let reg = 1e-12 * spread + 1e-30 * self.sum_pp;
        if !(reg > 0.0) {
            // Every point at the origin: no rotation moves them, so keep the prior's.
            return Some(Rigid {
                rot: *prior,
                trans: ybar - *prior * pbar,
            });
        }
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

    /// An affine motion `y ≈ R·P p + t` (R a rotation, P symmetric positive definite: any
    /// linear map of positive determinant, in polar form), P's eigenvalues (the map's
    /// singular values) within `range` and passed through `round` (`None`: left as
    /// fitted), fitted from
    /// `start` by `alternations` pairs of steps; `None` where it fits no better than
    /// `start`. `source` holds what the fit needs of the points p alone, from the same
    /// pairs ([`AffineSource::new`]).
    /// With R fixed the best symmetric P solves P·Cov + Cov·P = RᵀC + CᵀR (C = Σ a y xᵀ,
    /// Cov = Σ a x xᵀ, x and y about their centroids), diagonal in Cov's eigenvectors:
    /// P'_ij = B'_ij / (c_i + c_j). Its eigenvalues are then rounded, and with P fixed the
    /// best R is the Procrustes rotation of the stretched points. The first P is the best
    /// unconstrained map's polar factor. A flat support (a patch of surface) leaves P's action
    /// along the normal free, so P gets a pull of 1e-6 of the spread towards `start`'s.
    /// Clamping and rounding can make a map worse than `start`, hence the comparison, which
    /// keeps every transform step from raising the error.
    pub fn solve_affine(
        &self,
        source: &AffineSource,
        start: &Rigid,
        range: (f64, f64),
        round: Option<fn(f64) -> f64>,
        alternations: usize,
    ) -> Option<Rigid> {
        let AffineSource {
            sum_ppt,
            pbar,
            spreads,
            axes: e,
            pull,
            regularised_inverse,
        } = *source;
        let ybar = self.sum_y / self.weight;
        // Column r of C is Σ a x_r y.
        let (pb, yb) = ([pbar.x, pbar.y, pbar.z], [ybar.x, ybar.y, ybar.z]);
        let col = |r: usize| {
            DVec3::new(
                self.sum_pyt[r][0] - self.weight * pb[r] * yb[0],
                self.sum_pyt[r][1] - self.weight * pb[r] * yb[1],
                self.sum_pyt[r][2] - self.weight * pb[r] * yb[2],
            )
        };
        let c = DMat3::from_cols(col(0), col(1), col(2));
        // From the best unconstrained map (its polar factors), where it keeps orientation.
        let best = (c + start.rot * pull) * regularised_inverse;
        let from = if best.is_finite() && best.determinant() > 0.0 {
            best
        } else {
            start.rot
        };
        let mut rot = polar_rotation(&from);
        let mut sym = rot.transpose() * from;
        for _ in 0..alternations {
            let b = e.transpose() * (rot.transpose() * c + c.transpose() * rot + sym * (2.0 * pull)) * e;
            let cols = [0, 1, 2]
                .map(|j| DVec3::from_array([0, 1, 2].map(|i| b.col(j)[i] / (spreads[i].max(0.0) + spreads[j].max(0.0) + 2.0 * pull))));
            let fitted = e * DMat3::from_cols(cols[0], cols[1], cols[2]) * e.transpose();
            let fitted = (fitted + fitted.transpose()) * 0.5;
            if !fitted.is_finite() {
                return None;
            }
            sym = match round {
                // Unrounded and within the range, P is the fit itself: the clamp would
                // only rebuild it from its eigen-decomposition.
                None if eigenvalues_strictly_within(&fitted, range) => fitted,
                _ => {
                    let (values, vectors) = symmetric_eigen(fitted.transpose().to_cols_array_2d());
                    let axes = DMat3::from_cols_array_2d(&vectors).transpose();
                    let round = round.unwrap_or(|x| x);
                    let scales = DVec3::from_array(values.map(|x| round(x.clamp(range.0, range.1))));
                    axes * DMat3::from_diagonal(scales) * axes.transpose()
                }
            };
            // Σ a (P p) yᵀ = P Σ a p yᵀ.
            let mut sum_pyt = [[0.0; 3]; 3];
            for (r, row) in sum_pyt.iter_mut().enumerate() {
                for (cc, val) in row.iter_mut().enumerate() {
                    *val = (0..3).map(|q| sym.col(q)[r] * self.sum_pyt[q][cc]).sum();
                }
            }
            let ppt = sym * sum_ppt * sym;
            let stretched = ProcrustesSums {
                weight: self.weight,
                sum_p: sym * self.sum_p,
                sum_y: self.sum_y,
                sum_pyt,
                sum_pp: ppt.x_axis.x + ppt.y_axis.y + ppt.z_axis.z,
            };
            rot = stretched.solve(&rot)?.rot;
        }
        let lin = rot * sym;
        let new = Rigid::new(lin, ybar - lin * pbar);
        (self.cost(&sum_ppt, &new) < self.cost(&sum_ppt, start)).then_some(new)
    }

    /// Σ a |L p + t − y|² less Σ a |y|² (which is the same for every motion).
    fn cost(&self, sum_ppt: &DMat3, m: &Rigid) -> f64 {
        let mut cross = m.trans.dot(self.sum_y);
        for (r, row) in self.sum_pyt.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                cross += m.rot.col(r)[c] * v;
            }
        }
        let quad = m.rot * *sum_ppt * m.rot.transpose();
        let spread = quad.x_axis.x + quad.y_axis.y + quad.z_axis.z;
        spread + 2.0 * m.trans.dot(m.rot * self.sum_p) + self.weight * m.trans.length_squared() - 2.0 * cross
    }
}

/// Rotation `R` maximising `Σ y·(R p)` from the cross-covariance `S = Σ p yᵀ`
/// (Horn 1987, closed-form absolute orientation with unit quaternions): the eigenvector of
/// the largest eigenvalue of Horn's symmetric 4×4 matrix N.
///
/// The eigenvalue comes from Newton's method on N's characteristic polynomial and the
/// eigenvector from the adjugate of N − λI (the "quaternion characteristic polynomial"
/// method of Theobald 2005), a few hundred operations against a full Jacobi
/// decomposition's thousands; the transform step calls this once per bone and frame. Where
/// the largest eigenvalue is (nearly) repeated, so that the adjugate loses the direction,
/// the Jacobi decomposition decides.
pub fn horn_rotation(s: &[[f64; 3]; 3]) -> DQuat {
    largest_eigenvector_by_polynomial(&horn_matrix(s), s).map_or_else(|| horn_rotation_by_jacobi(s), unit_quaternion)
}

/// Horn's N: for a unit quaternion q (w, x, y, z order), qᵀ N q = tr(R(q) S).
fn horn_matrix(s: &[[f64; 3]; 3]) -> [[f64; 4]; 4] {
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ]
}

/// (w, x, y, z) normalised, with the canonical sign w ≥ 0 (so output bytes do not depend
/// on which solver found the vector); the identity where it has no length.
fn unit_quaternion(q: [f64; 4]) -> DQuat {
    let q = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    let len = q.length();
    if !(len > 1e-300) || !len.is_finite() {
        return DQuat::IDENTITY;
    }
    let q = q / len;
    if q.w < 0.0 {
        -q
    } else {
        q
    }
}

/// The eigenvector of N's largest eigenvalue, or `None` where this method cannot be
/// trusted with it (the top eigenvalue nearly repeated, or no convergence).
///
/// N is traceless, so det(N − λI) = λ⁴ + c₂λ² + c₁λ + c₀ with c₂ = −2|S|², c₁ = −8 det S
/// and c₀ = det N. All its roots are real and the largest is at most √3·|S| (it is
/// max_R tr(RS), at most the sum of S's singular values), so Newton's method started there
/// descends monotonically onto it.
fn largest_eigenvector_by_polynomial(n: &[[f64; 4]; 4], s: &[[f64; 3]; 3]) -> Option<[f64; 4]> {
    let frob2: f64 = s.iter().flatten().map(|v| v * v).sum();
    if !(frob2 > 1e-300) || !frob2.is_finite() {
        return None;
    }
    let det_s = s[0][0] * (s[1][1] * s[2][2] - s[1][2] * s[2][1]) - s[0][1] * (s[1][0] * s[2][2] - s[1][2] * s[2][0])
        + s[0][2] * (s[1][0] * s[2][1] - s[1][1] * s[2][0]);
    let c2 = -2.0 * frob2;
    let c1 = -8.0 * det_s;
    let c0 = det4(n);
    let scale = (3.0 * frob2).sqrt();
    let mut lambda = scale;
    let mut converged = false;
    for _ in 0..64 {
        let l2 = lambda * lambda;
        let f = (l2 + c2) * l2 + c1 * lambda + c0;
        let df = 4.0 * l2 * lambda + 2.0 * c2 * lambda + c1;
        if !(df.abs() > 1e-300) {
            break;
        }
        let step = f / df;
        lambda -= step;
        if step.abs() <= 1e-14 * scale {
            converged = true;
            break;
        }
    }
    if !converged || !lambda.is_finite() {
        return None;
    }
    // For a simple top eigenvalue, adj(N − λI) = Π_{i>1}(λ_i − λ) · v vᵀ: every column is a
    // multiple of the eigenvector v, and the diagonal holds v_j² times the product of the
    // gaps. The column of the largest diagonal entry is the most accurate; a small one
    // means a nearly repeated top eigenvalue.
    let mut a = *n;
    for (i, row) in a.iter_mut().enumerate() {
        row[i] -= lambda;
    }
    let diagonal: [f64; 4] = std::array::from_fn(|j| cofactor(&a, j, j));
    let col = (0..4).max_by(|&i, &j| diagonal[i].abs().total_cmp(&diagonal[j].abs())).unwrap_or(0);
    let best: [f64; 4] = std::array::from_fn(|j| if j == col { diagonal[col] } else { cofactor(&a, col, j) });
    let best_len2: f64 = best.iter().map(|x| x * x).sum();
    let scale3 = scale * scale * scale;
    (best_len2.sqrt() > 1e-6 * scale3).then_some(best)
}

/// The cofactor of entry (`row`, `col`) of the 4×4 `a`: the signed determinant of `a`
/// without that row and column. For symmetric `a` it is entry (`col`, `row`), and so also
/// (`row`, `col`), of the adjugate.
fn cofactor(a: &[[f64; 4]; 4], row: usize, col: usize) -> f64 {
    let others = |skip: usize| -> [usize; 3] {
        match skip {
            0 => [1, 2, 3],
            1 => [0, 2, 3],
            2 => [0, 1, 3],
            _ => [0, 1, 2],
        }
    };
    let (rows, cols) = (others(row), others(col));
    let m = |r: usize, c: usize| a[rows[r]][cols[c]];
    let minor = m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0))
        + m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
    if (row + col).is_multiple_of(2) {
        minor
    } else {
        -minor
    }
}

/// Determinant of a 4×4 matrix by 2×2 minors of its top and bottom row pairs.
fn det4(a: &[[f64; 4]; 4]) -> f64 {
    let top = |i: usize, j: usize| a[0][i] * a[1][j] - a[0][j] * a[1][i];
    let bottom = |i: usize, j: usize| a[2][i] * a[3][j] - a[2][j] * a[3][i];
    top(0, 1) * bottom(2, 3) - top(0, 2) * bottom(1, 3) + top(0, 3) * bottom(1, 2) + top(1, 2) * bottom(0, 3) - top(1, 3) * bottom(0, 2)
        + top(2, 3) * bottom(0, 1)
}

/// [`horn_rotation`] by the full Jacobi decomposition of N alone: its fallback, and the
/// reference the fast path is tested and benchmarked against.
pub fn horn_rotation_by_jacobi(s: &[[f64; 3]; 3]) -> DQuat {
    let (_vals, vecs) = symmetric_eigen::<4>(horn_matrix(s));
    unit_quaternion([vecs[0][0], vecs[1][0], vecs[2][0], vecs[3][0]])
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

    /// The rotation by `angle` about `axis` through `centre`.
    fn turn_about(centre: DVec3, axis: DVec3, angle: f64) -> Rigid {
        let rot = DMat3::from_axis_angle(axis.normalize(), angle);
        Rigid::new(rot, centre - rot * centre)
    }

    fn assert_near(a: &Rigid, b: &Rigid, tol: f64) {
        let d = (a.rot - b.rot).to_cols_array().iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(d < tol && (a.trans - b.trans).length() < tol, "{a:?} vs {b:?}");
    }

    #[test]
    fn extrapolation_continues_a_steady_turn() {
        let (c, axis) = (DVec3::new(1.0, -2.0, 0.5), DVec3::new(0.3, 1.0, -0.2));
        let (last, now) = (turn_about(c, axis, 0.1), turn_about(c, axis, 0.3));
        // About the turn's own centre, one step further is the next angle of the turn.
        assert_near(&extrapolate_rigid(&last, &now, 1.0, c), &turn_about(c, axis, 0.5), 1e-12);
        assert_near(&extrapolate_rigid(&last, &now, 0.5, c), &turn_about(c, axis, 0.4), 1e-12);
        assert_near(&extrapolate_rigid(&last, &now, 0.0, c), &now, 1e-12);
        // A translation goes on along its line, whatever the pivot.
        let (a, b) = (Rigid::translation(DVec3::X), Rigid::translation(DVec3::new(2.0, 1.0, 0.0)));
        assert_near(
            &extrapolate_rigid(&a, &b, 2.0, DVec3::new(5.0, 5.0, 5.0)),
            &Rigid::translation(DVec3::new(4.0, 3.0, 0.0)),
            1e-12,
        );
    }

    #[test]
    fn extrapolation_does_not_depend_on_the_origin() {
        let (c, axis) = (DVec3::new(0.2, 0.4, -1.0), DVec3::new(1.0, 0.2, 0.1));
        let last = Rigid::new(DMat3::from_axis_angle(axis.normalize(), 0.2), DVec3::new(0.1, 0.0, 0.3));
        let now = Rigid::new(DMat3::from_axis_angle(DVec3::Y, 0.5) * last.rot, DVec3::new(0.4, -0.2, 0.3));
        let pivot = DVec3::new(0.5, 0.5, 0.5);
        let moved = extrapolate_rigid(&last, &now, 1.5, pivot);
        // The same motions written about an origin moved to -c: x ↦ S(x + c) - c.
        let shift = Rigid::translation(c);
        let about = |m: &Rigid| shift.inverse().compose(&m.compose(&shift));
        let moved_there = extrapolate_rigid(&about(&last), &about(&now), 1.5, pivot - c);
        assert_near(&about(&moved), &moved_there, 1e-12);
    }

    /// tr(R S): what the rotation solve maximises.
    fn fit(q: DQuat, s: &[[f64; 3]; 3]) -> f64 {
        let r = DMat3::from_quat(q);
        (0..3).map(|a| (0..3).map(|c| r.col(c)[a] * s[c][a]).sum::<f64>()).sum()
    }

    #[test]
    fn the_polynomial_rotation_solve_matches_the_jacobi_one() {
        let mut rng = crate::network::data::Rng::new(7);
        let mut fallbacks = 0;
        for trial in 0..2000 {
            // Cross-covariances of noisy rotated point sets, some nearly rank 1 or 2, at
            // scales far from 1.
            let rot = DQuat::from_axis_angle(rng.unit_vector(), rng.range(0.0, std::f64::consts::PI));
            let flat = [1.0, rng.range(0.0, 1.0), rng.range(0.0, 1.0).powi(1 + trial % 4)];
            let scale = 10f64.powf(rng.range(-6.0, 6.0));
            let r = DMat3::from_quat(rot);
            let mut s = [[0.0; 3]; 3];
            for _ in 0..6 {
                let p = DVec3::new(rng.gaussian() * flat[0], rng.gaussian() * flat[1], rng.gaussian() * flat[2]);
                let y = r * p + 0.05 * DVec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian());
                for a in 0..3 {
                    for c in 0..3 {
                        s[a][c] += scale * p[a] * y[c];
                    }
                }
            }
            let fast = horn_rotation(&s);
            let reference = horn_rotation_by_jacobi(&s);
            if largest_eigenvector_by_polynomial(&horn_matrix(&s), &s).is_none() {
                fallbacks += 1;
            }
            let norm: f64 = s.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            assert!((fast.length() - 1.0).abs() < 1e-12 && fast.w >= 0.0, "trial {trial}: {fast:?}");
            assert!(
                fit(fast, &s) >= fit(reference, &s) - 1e-11 * norm,
                "trial {trial}: fast {} below Jacobi {}",
                fit(fast, &s),
                fit(reference, &s)
            );
            assert!(fast.dot(reference).abs() > 1.0 - 1e-8, "trial {trial}: {fast:?} vs {reference:?}");
        }
        // The fast path is the common one.
        assert!(fallbacks < 20, "{fallbacks} of 2000 fell back to Jacobi");
    }

    #[test]
    fn a_rotation_solve_with_a_repeated_top_eigenvalue_still_maximises() {
        // diag(1, 1, −1): the identity and a half turn about x fit equally well; so does
        // any rotation in between, and the adjugate has no direction to give.
        for s in [
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            [[0.0; 3]; 3],
            [[2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        ] {
            let q = horn_rotation(&s);
            let best = fit(horn_rotation_by_jacobi(&s), &s);
            assert!((q.length() - 1.0).abs() < 1e-12);
            assert!(fit(q, &s) >= best - 1e-12, "{s:?}: {} against {best}", fit(q, &s));
        }
    }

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
        // Coincident points away from the origin, at any scale: still the prior.
        for scale in [1.0, 1.0 / 1_048_576.0] {
            let (p, y) = (DVec3::new(5.0, -1.0, 2.0) * scale, DVec3::new(-3.0, 0.5, 4.0) * scale);
            let mut sums = ProcrustesSums::default();
            sums.add(1.0, p, y);
            sums.add(2.0, p, y);
            let fit = sums.solve(&prior).unwrap();
            assert!(fit.rot.abs_diff_eq(prior, 1e-9), "scale {scale}: {:?}", fit.rot);
            assert!((fit.apply(p) - y).length() < 1e-12 * (1.0 + y.length()), "scale {scale}");
        }
    }

    #[test]
    fn inverse_and_compose() {
        let a = Rigid::from_quat_trans(DQuat::from_rotation_y(1.0), DVec3::new(1.0, 2.0, 3.0));
        let id = a.compose(&a.inverse());
        assert!(id.rot.abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert!(id.trans.length() < 1e-12);
    }

    #[test]
    fn float16_rounding_keeps_eleven_significant_bits() {
        assert_eq!(round_to_f16(1.0), 1.0);
        assert_eq!(round_to_f16(0.5), 0.5);
        assert_eq!(round_to_f16(1.0 + 1e-9), 1.0);
        // Spacing 2⁻¹⁰ on [1, 2) and 2⁻¹¹ on [0.5, 1); halfway goes to the even neighbour.
        assert_eq!(round_to_f16(1.0 + 0.4 * 2f64.powi(-10)), 1.0);
        assert_eq!(round_to_f16(1.0 + 0.6 * 2f64.powi(-10)), 1.0 + 2f64.powi(-10));
        assert_eq!(round_to_f16(1.0 + 0.5 * 2f64.powi(-10)), 1.0);
        assert_eq!(round_to_f16(1.0 + 1.5 * 2f64.powi(-10)), 1.0 + 2.0 * 2f64.powi(-10));
        assert_eq!(round_to_f16(1.0 - 0.6 * 2f64.powi(-11)), 1.0 - 2f64.powi(-11));
        assert_eq!(round_to_f16(-1.3), -round_to_f16(1.3));
        // Every result is a float16 value: 11 significant bits survive a float32 trip.
        for i in 0..1000 {
            let x = 0.5 + 1.5 * i as f64 / 999.0 + 1e-7;
            let r = round_to_f16(x);
            assert!((r - x).abs() <= 2f64.powi(-11) * x.abs(), "{x} → {r}");
            let bits = (r as f32).to_bits();
            assert_eq!(bits & 0x1fff, 0, "{x} → {r} has more than 11 significant bits");
        }
    }

    fn some_axes() -> DMat3 {
        DMat3::from_quat(DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.6).normalize(), 0.9))
    }

    /// A motion that stretches along axes that are not its rotation's: a shear as well.
    fn sheared(angle: f64, scales: DVec3, trans: DVec3) -> Rigid {
        let r = DMat3::from_quat(DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), angle));
        let v = some_axes();
        Rigid::new(r * DMat3::from_diagonal(scales) * v.transpose(), trans)
    }

    #[test]
    fn the_eigenvalue_range_test_agrees_with_the_decomposition() {
        let axes = some_axes();
        let sym = |d: [f64; 3]| axes * DMat3::from_diagonal(DVec3::from_array(d)) * axes.transpose();
        let range = (0.5, 2.0);
        assert!(eigenvalues_strictly_within(&sym([1.9, 0.51, 1.0]), range));
        // One eigenvalue out on either side is not within.
        for d in [
            [2.1, 1.0, 1.0],
            [1.0, 0.49, 1.0],
            [1.0, 1.0, 2.0 + 1e-9],
            [0.5 - 1e-9, 1.0, 1.0],
            [1.0, -1.0, 1.0],
        ] {
            assert!(!eigenvalues_strictly_within(&sym(d), range), "{d:?}");
        }
        // The decomposition's answer wherever the eigenvalues are not within rounding of a
        // bound, over a spread of matrices.
        let mut answers = [0; 2];
        for i in 0..2000 {
            let f = |c: f64| 0.3 + 2.0 * ((i as f64 + c) * 0.618_033_988_749_895).fract();
            let m = sheared(0.1 * i as f64, DVec3::new(f(0.1), f(0.4), f(0.7)), DVec3::ZERO).rot;
            let a = (m + m.transpose()) * 0.5;
            let (values, _) = symmetric_eigen(a.transpose().to_cols_array_2d());
            let inside = values.iter().all(|&x| x > range.0 + 1e-9 && x < range.1 - 1e-9);
            let outside = values.iter().any(|&x| x < range.0 - 1e-9 || x > range.1 + 1e-9);
            let said = eigenvalues_strictly_within(&a, range);
            assert!(if said { !outside } else { !inside }, "{values:?}: {said}");
            answers[said as usize] += 1;
        }
        assert!(answers[0] > 100 && answers[1] > 100, "{answers:?}");
    }

    #[test]
    fn the_polar_rotation_is_the_singular_value_decompositions() {
        for (angle, scales) in [
            (0.7, DVec3::new(1.25, 0.75, 1.5)),
            (2.9, DVec3::new(0.6, 0.6, 1.9)),
            (0.0, DVec3::ONE),
        ] {
            let m = sheared(angle, scales, DVec3::ZERO).rot;
            let (u, _, v) = singular_parts(&m);
            let r = polar_rotation(&m);
            assert!((r - u * v.transpose()).abs_diff_eq(DMat3::ZERO, 1e-12), "{r:?}");
            // R·P with P symmetric positive definite.
            let p = r.transpose() * m;
            assert!((p - p.transpose()).abs_diff_eq(DMat3::ZERO, 1e-12));
        }
        // A map in range is its own clamp, to the bit; one out of range is not.
        let m = sheared(0.7, DVec3::new(1.25, 0.75, 1.5), DVec3::ZERO).rot;
        assert_eq!(clamp_stretch(&m, (0.5, 2.0)), Some(m));
        let clamped = clamp_stretch(&m, (0.5, 1.25)).unwrap();
        assert!((singular_parts(&clamped).1 - DVec3::new(1.25, 1.25, 0.75)).length() < 1e-12);
    }

    #[test]
    fn singular_parts_rebuild_the_map_from_two_rotations() {
        let m = sheared(0.7, DVec3::new(1.25, 0.75, 1.5), DVec3::ZERO).rot;
        let (u, s, v) = singular_parts(&m);
        assert!((u * DMat3::from_diagonal(s) * v.transpose() - m).abs_diff_eq(DMat3::ZERO, 1e-12));
        assert!((u.determinant() - 1.0).abs() < 1e-12 && (v.determinant() - 1.0).abs() < 1e-12);
        assert!((u.transpose() * u).abs_diff_eq(DMat3::IDENTITY, 1e-12));
        assert!(s.abs_diff_eq(DVec3::new(1.5, 1.25, 0.75), 1e-12), "{s:?}");
        // A flat map still gets rotations, and a reflection a negative last value.
        let flat = DMat3::from_diagonal(DVec3::new(2.0, 0.0, 0.0));
        let (u, s, v) = singular_parts(&flat);
        assert!(
            (u.determinant() - 1.0).abs() < 1e-12 && (u * DMat3::from_diagonal(s) * v.transpose() - flat).abs_diff_eq(DMat3::ZERO, 1e-12)
        );
        let mirror = DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0));
        assert!(singular_parts(&mirror).1.z < 0.0);
        // A rotation's stretch is exactly 1; a sheared motion's is its scales, as float16.
        assert_eq!(Rigid::new(some_axes(), DVec3::ONE).stretch(), DVec3::ONE);
        let s = sheared(0.2, DVec3::new(1.1, 0.9, 1.0), DVec3::ZERO).stretch();
        assert_eq!(s, DVec3::new(round_to_f16_pair(1.1), 1.0, round_to_f16_pair(0.9)));
    }

    #[test]
    fn an_affine_motion_extrapolates_its_map_and_pivot_within_the_range() {
        let last = sheared(0.1, DVec3::new(1.0, 1.125, 0.875), DVec3::new(0.0, 1.0, 0.0));
        let now = sheared(0.1, DVec3::new(1.0, 1.25, 0.75), DVec3::new(0.5, 1.0, 0.0));
        let pivot = DVec3::new(1.0, -2.0, 0.5);
        let next = extrapolate_affine(&last, &now, 1.0, pivot, (0.5, 2.0));
        let want = sheared(0.1, DVec3::new(1.0, 1.375, 0.625), DVec3::ZERO);
        assert!((next.rot - want.rot).abs_diff_eq(DMat3::ZERO, 1e-12), "{:?}", next.rot);
        assert!((next.apply(pivot) - (2.0 * now.apply(pivot) - last.apply(pivot))).length() < 1e-12);
        // Far out, every singular value stays within the range, as a float16 value.
        let far = extrapolate_affine(&last, &now, 8.0, pivot, (0.5, 2.0));
        let s = singular_parts(&far.rot).1;
        // (The straight line gives 1, 2.25 and −0.25: the last a reflection.)
        assert!((s - DVec3::new(2.0, 1.0, 0.5)).length() < 1e-12, "{s:?}");
    }

    #[test]
    fn the_affine_fit_recovers_a_sheared_motion_and_never_fits_worse_than_its_start() {
        // float16 scales, so the fit can be exact.
        let truth = sheared(1.1, DVec3::new(0.8125, 1.25, 1.0625), DVec3::new(1.0, 2.0, 3.0));
        let point = |i: usize| DVec3::new((i as f64 * 0.7).sin(), (i as f64 * 1.3).cos(), i as f64 * 0.1);
        let mut sums = ProcrustesSums::default();
        let mut ppt = DMat3::ZERO;
        for i in 0..20 {
            let (p, a) = (point(i), 1.0 + 0.1 * i as f64);
            sums.add(a, p, truth.apply(p));
            ppt += DMat3::from_cols(p * p.x, p * p.y, p * p.z) * a;
        }
        let rigid = sums.solve(&DMat3::IDENTITY).unwrap();
        let source = AffineSource::new(sums.weight, sums.sum_p, &ppt).unwrap();
        let fit = sums.solve_affine(&source, &rigid, (0.5, 2.0), Some(round_to_f16_pair), 2).unwrap();
        // To the flat-support pull's bias (1e-6 of the spread).
        assert!(
            (fit.rot - truth.rot).abs_diff_eq(DMat3::ZERO, 1e-7),
            "{:?} vs {:?}",
            fit.rot,
            truth.rot
        );
        assert!((fit.trans - truth.trans).length() < 1e-7);
        // From the answer itself there is nothing better.
        assert!(sums.solve_affine(&source, &fit, (0.5, 2.0), Some(round_to_f16_pair), 2).is_none());
        // Clamped, every singular value is a stretch the files hold, within the range.
        let clamped = sums
            .solve_affine(&source, &rigid, (0.875, 1.125), Some(round_to_f16_pair), 2)
            .unwrap();
        for s in singular_parts(&clamped.rot).1.to_array() {
            assert!((0.875 - 1e-12..=1.125 + 1e-12).contains(&s), "{s}");
            assert!((round_to_f16_pair(s) - s).abs() < 1e-12, "{s}");
        }
        // Points without weight or without spread have no fit.
        assert!(AffineSource::new(0.0, DVec3::ZERO, &ppt).is_none());
        // (Exact in binary, so the centred moment is exactly zero.)
        let p = DVec3::new(1.0, 2.0, 0.5);
        let one_point = DMat3::from_cols(p * p.x, p * p.y, p * p.z) * 2.0;
        assert!(AffineSource::new(2.0, 2.0 * p, &one_point).is_none());
    }

    #[test]
    fn a_stretch_splits_into_two_float16_values_whose_product_is_within_1e5() {
        let mut worst: f64 = 0.0;
        for i in 0..4000 {
            let x = 0.5 + 1.5 * (i as f64 * 0.618_033_988_749_895).fract();
            let (a, b) = split_to_f16_pair(x);
            assert_eq!((round_to_f16(a), round_to_f16(b)), (a, b), "{x}: {a} · {b}");
            // The product is exact in float32, so glTF holds what USD's two halves give.
            assert_eq!((a * b) as f32 as f64, a * b);
            worst = worst.max(((a * b) - x).abs() / x);
        }
        assert!(worst < 1e-5, "{worst}");
        // A float16 value is its own stretch, its fine factor 1.
        for x in [1.0, 0.5, 2.0, 1.25, round_to_f16(1.1)] {
            assert_eq!(split_to_f16_pair(x), (x, 1.0));
        }
        // The single float16 grid is far coarser.
        assert!((round_to_f16(1.1) - 1.1f64).abs() > 1e-5);
    }
}
