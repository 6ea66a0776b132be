//! Gaussian bones (paper §3.1.3): centre c_k, anisotropic scale s_k, rotation q_k, and the
//! soft weights they induce in 3D space, so one set of bones skins any resolution of a mesh.

use crate::math::symmetric_eigen;
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaussianBone {
    pub center: DVec3,
    /// Standard deviation along each local axis; always > 0.
    pub scale: DVec3,
    /// Local axes in world space (unit quaternion).
    pub rotation: DQuat,
}

impl GaussianBone {
    /// `−½ ‖R_kᵀ (v − c_k) ⊘ s_k‖²`, the log of the unnormalised weight.
    #[inline]
    pub fn log_density(&self, v: DVec3) -> f64 {
        let local = self.rotation.inverse() * (v - self.center);
        let z = local / self.scale;
        -0.5 * z.length_squared()
    }

    /// Moment-matched bone for a weighted point set: centre = weighted mean, axes and scales
    /// from the eigen-decomposition of the weighted covariance. `min_scale` keeps flat or
    /// single-vertex bones from a zero axis (which would make the density singular).
    pub fn fit(points: &[DVec3], weights: &[f64], min_scale: f64) -> Option<GaussianBone> {
        let total: f64 = weights.iter().sum();
        if !(total > 0.0) {
            return None;
        }
        let mut mean = DVec3::ZERO;
        for (p, w) in points.iter().zip(weights) {
            mean += *w * *p;
        }
        mean /= total;
        let mut cov = [[0.0; 3]; 3];
        for (p, w) in points.iter().zip(weights) {
            if *w <= 0.0 {
                continue;
            }
            let d = *p - mean;
            let d = [d.x, d.y, d.z];
            for r in 0..3 {
                for c in 0..3 {
                    cov[r][c] += w * d[r] * d[c];
                }
            }
        }
        for row in cov.iter_mut() {
            for v in row.iter_mut() {
                *v /= total;
            }
        }
        let (vals, vecs) = symmetric_eigen::<3>(cov);
        let mut x = DVec3::new(vecs[0][0], vecs[1][0], vecs[2][0]);
        let y = DVec3::new(vecs[0][1], vecs[1][1], vecs[2][1]);
        // Canonical axis signs, so identical input gives identical bytes.
        if x.max_element().abs() < (-x).max_element().abs() {
            x = -x;
        }
        let y = if y.max_element().abs() < (-y).max_element().abs() { -y } else { y };
        let z = x.cross(y).normalize();
        let y = z.cross(x).normalize();
        let rot = DQuat::from_mat3(&DMat3::from_cols(x.normalize(), y, z)).normalize();
        let rot = if rot.w < 0.0 { -rot } else { rot };
        let scale = DVec3::new(vals[0].max(0.0).sqrt(), vals[1].max(0.0).sqrt(), vals[2].max(0.0).sqrt()).max(DVec3::splat(min_scale));
        Some(GaussianBone {
            center: mean,
            scale,
            rotation: rot,
        })
    }
}

/// Dense raw weights: softmax over k of the log densities (log-sum-exp, so far-away vertices
/// still get a finite distribution). Returns [N, K] row-major.
pub fn gaussian_weights(points: &[DVec3], bones: &[GaussianBone]) -> Vec<f64> {
    let k = bones.len();
    let mut out = vec![0.0; points.len() * k];
    for (row, p) in out.chunks_mut(k.max(1)).zip(points) {
        let mut max = f64::NEG_INFINITY;
        for (w, b) in row.iter_mut().zip(bones) {
            *w = b.log_density(*p);
            max = max.max(*w);
        }
        let mut sum = 0.0;
        for w in row.iter_mut() {
            *w = (*w - max).exp();
            sum += *w;
        }
        for w in row.iter_mut() {
            *w /= sum;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_nearer_bone() {
        let bones = [
            GaussianBone {
                center: DVec3::ZERO,
                scale: DVec3::splat(1.0),
                rotation: DQuat::IDENTITY,
            },
            GaussianBone {
                center: DVec3::new(10.0, 0.0, 0.0),
                scale: DVec3::splat(1.0),
                rotation: DQuat::IDENTITY,
            },
        ];
        let w = gaussian_weights(
            &[DVec3::new(1.0, 0.0, 0.0), DVec3::new(5.0, 0.0, 0.0), DVec3::new(1000.0, 0.0, 0.0)],
            &bones,
        );
        assert!(w[0] > 0.99);
        assert!((w[2] - 0.5).abs() < 1e-12);
        assert!(w[5] > 0.999, "far vertices still normalise: {:?}", &w[4..]);
    }

    #[test]
    fn anisotropy_uses_rotation_transpose() {
        // A bone long along world y (local x rotated by +90° about z).
        let bone = GaussianBone {
            center: DVec3::ZERO,
            scale: DVec3::new(10.0, 1.0, 1.0),
            rotation: DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2),
        };
        let along = bone.log_density(DVec3::new(0.0, 5.0, 0.0));
        let across = bone.log_density(DVec3::new(5.0, 0.0, 0.0));
        assert!((along + 0.125).abs() < 1e-12);
        assert!((across + 12.5).abs() < 1e-12);
    }

    #[test]
    fn fit_recovers_moments() {
        let pts: Vec<DVec3> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.37;
                DVec3::new(3.0 * a.sin(), 0.5 * (1.3 * a).cos(), 0.1 * (0.7 * a).sin()) + DVec3::new(1.0, 2.0, 3.0)
            })
            .collect();
        let w = vec![1.0; pts.len()];
        let b = GaussianBone::fit(&pts, &w, 1e-6).unwrap();
        assert!((b.center - DVec3::new(1.0, 2.0, 3.0)).length() < 0.1);
        assert!(b.scale.x > b.scale.y && b.scale.y > b.scale.z);
        let axis = b.rotation * DVec3::X;
        assert!(axis.x.abs() > 0.99);
    }
}
