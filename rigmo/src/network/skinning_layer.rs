//! The differentiable Gaussian skinning LBS of section 3.1.3, on tensors. The same
//! formulas as `gaussian.rs`/`skinning.rs` (which the converter applies at full resolution);
//! `tests` checks the two agree.

use candle_core::{Result, Tensor, D};

/// Unit quaternions [.., 4] (w, x, y, z) → rotation matrices [.., 3, 3].
pub fn quat_to_matrix(q: &Tensor) -> Result<Tensor> {
    let w = q.narrow(D::Minus1, 0, 1)?;
    let x = q.narrow(D::Minus1, 1, 1)?;
    let y = q.narrow(D::Minus1, 2, 1)?;
    let z = q.narrow(D::Minus1, 3, 1)?;
    let two = |a: &Tensor, b: &Tensor| -> Result<Tensor> { (a * b)? * 2.0 };
    let one_minus = |a: &Tensor, b: &Tensor| -> Result<Tensor> { ((a.sqr()? + b.sqr()?)? * -2.0)? + 1.0 };
    let r00 = one_minus(&y, &z)?;
    let r01 = (two(&x, &y)? - two(&z, &w)?)?;
    let r02 = (two(&x, &z)? + two(&y, &w)?)?;
    let r10 = (two(&x, &y)? + two(&z, &w)?)?;
    let r11 = one_minus(&x, &z)?;
    let r12 = (two(&y, &z)? - two(&x, &w)?)?;
    let r20 = (two(&x, &z)? - two(&y, &w)?)?;
    let r21 = (two(&y, &z)? + two(&x, &w)?)?;
    let r22 = one_minus(&x, &y)?;
    let m = Tensor::cat(&[r00, r01, r02, r10, r11, r12, r20, r21, r22], D::Minus1)?;
    let mut shape = q.dims().to_vec();
    shape.pop();
    shape.extend([3, 3]);
    m.reshape(shape)
}

/// Identity plus a raw offset, normalised: [.., 4] (w, x, y, z). Zero raw = identity.
pub fn quat_from_raw(raw: &Tensor) -> Result<Tensor> {
    let dims = raw.dims().to_vec();
    let mut id = vec![0f32; 4];
    id[0] = 1.0;
    let id = Tensor::from_vec(id, 4, raw.device())?.broadcast_as(dims.as_slice())?;
    let q = (raw + id)?;
    let norm = (q.sqr()?.sum_keepdim(D::Minus1)? + 1e-12)?.sqrt()?;
    q.broadcast_div(&norm)
}

/// Raw weights softmax_k(−½‖R_kᵀ(v_i − c_k) ⊘ s_k‖²).
/// points [B, N, 3]; centers, scales [B, K, 3]; quats [B, K, 4] → [B, N, K]
pub fn gaussian_weights(points: &Tensor, centers: &Tensor, scales: &Tensor, quats: &Tensor) -> Result<Tensor> {
    let r = quat_to_matrix(quats)?; // [B, K, 3, 3]
    let d = points.unsqueeze(2)?.broadcast_sub(&centers.unsqueeze(1)?)?; // [B, N, K, 3]
                                                                         // Rᵀd: local[c] = Σ_j R[j][c] d[j].
    let local = d.unsqueeze(D::Minus1)?.broadcast_mul(&r.unsqueeze(1)?)?.sum(3)?; // [B, N, K, 3]
    let z = local.broadcast_div(&scales.unsqueeze(1)?)?;
    let logits = (z.sqr()?.sum(D::Minus1)? * -0.5)?;
    candle_nn::ops::softmax(&logits, D::Minus1)
}

/// Keeps the `keep` largest weights per point and renormalises (selection is not
/// differentiated; the kept weights are).
pub fn top_k_weights(weights: &Tensor, keep: usize) -> Result<Tensor> {
    let k = weights.dim(D::Minus1)?;
    if keep >= k {
        return Ok(weights.clone());
    }
    let sorted = weights.detach().sort_last_dim(false)?.0;
    let threshold = sorted.narrow(D::Minus1, keep - 1, 1)?;
    let mask = weights.detach().broadcast_ge(&threshold)?.to_dtype(weights.dtype())?;
    let kept = (weights * mask)?;
    kept.broadcast_div(&(kept.sum_keepdim(D::Minus1)? + 1e-8)?)
}

/// LBS of the rest points by per-bone transforms about pivots, then the root:
/// x̂_ti = R_t^root Σ_k w_ik (R_tk (v_i − p_k) + p_k + t_tk) + t_t^root.
/// rest [B, N, 3], weights [B, N, K], pivots [B, K, 3], local_q [B, T, K, 4],
/// local_t [B, T, K, 3], root_q [B, T, 4], root_t [B, T, 3] → [B, T, N, 3]
pub fn skin_points_lbs(
    rest: &Tensor,
    weights: &Tensor,
    pivots: &Tensor,
    local_q: &Tensor,
    local_t: &Tensor,
    root_q: &Tensor,
    root_t: &Tensor,
) -> Result<Tensor> {
    let (b, n, _) = rest.dims3()?;
    let (_, t, k, _) = local_q.dims4()?;
    let r = quat_to_matrix(local_q)?; // [B, T, K, 3, 3]
                                      // R v as one matmul: [B, T·K·3, 3] @ [B, 3, N].
    let rv = r
        .reshape((b, t * k * 3, 3))?
        .matmul(&rest.transpose(1, 2)?.contiguous()?)?
        .reshape((b, t, k, 3, n))?;
    // (R p)_a = Σ_c R_ac p_c, as a broadcast product (p is shared by all frames).
    let p = pivots.unsqueeze(1)?.unsqueeze(3)?; // [B, 1, K, 1, 3]
    let rp = r.broadcast_mul(&p)?.sum(D::Minus1)?; // [B, T, K, 3]
    let offset = (pivots.unsqueeze(1)?.broadcast_sub(&rp)? + local_t)?; // [B, T, K, 3]
    let x = rv.broadcast_add(&offset.unsqueeze(D::Minus1)?)?; // [B, T, K, 3, N]
    let w = weights.transpose(1, 2)?.unsqueeze(1)?.unsqueeze(3)?; // [B, 1, K, 1, N]
    let blended = x.broadcast_mul(&w)?.sum(2)?; // [B, T, 3, N]
    let rr = quat_to_matrix(root_q)?; // [B, T, 3, 3]
    let rooted = rr.matmul(&blended)?.broadcast_add(&root_t.unsqueeze(D::Minus1)?)?; // [B, T, 3, N]
    rooted.transpose(2, 3)?.contiguous()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussian::{gaussian_weights as weights_f64, GaussianBone};
    use candle_core::Device;
    use glam::{DQuat, DVec3};

    #[test]
    fn tensor_weights_equal_the_solver_ones() {
        let dev = Device::Cpu;
        let bones = [
            GaussianBone {
                center: DVec3::new(0.1, 0.0, 0.0),
                scale: DVec3::new(0.2, 0.1, 0.3),
                rotation: DQuat::from_rotation_z(0.7),
            },
            GaussianBone {
                center: DVec3::new(-0.2, 0.1, 0.05),
                scale: DVec3::new(0.15, 0.25, 0.1),
                rotation: DQuat::from_rotation_x(-0.4),
            },
        ];
        let pts: Vec<DVec3> = (0..7)
            .map(|i| DVec3::new(0.05 * i as f64 - 0.15, 0.02 * i as f64, -0.03 * i as f64))
            .collect();
        let want = weights_f64(&pts, &bones);
        let p = Tensor::from_vec(
            pts.iter().flat_map(|v| v.to_array().map(|x| x as f32)).collect::<Vec<_>>(),
            (1, 7, 3),
            &dev,
        )
        .unwrap();
        let c = Tensor::from_vec(
            bones.iter().flat_map(|b| b.center.to_array().map(|x| x as f32)).collect::<Vec<_>>(),
            (1, 2, 3),
            &dev,
        )
        .unwrap();
        let s = Tensor::from_vec(
            bones.iter().flat_map(|b| b.scale.to_array().map(|x| x as f32)).collect::<Vec<_>>(),
            (1, 2, 3),
            &dev,
        )
        .unwrap();
        let q = Tensor::from_vec(
            bones
                .iter()
                .flat_map(|b| [b.rotation.w, b.rotation.x, b.rotation.y, b.rotation.z].map(|x| x as f32))
                .collect::<Vec<_>>(),
            (1, 2, 4),
            &dev,
        )
        .unwrap();
        let got: Vec<f32> = gaussian_weights(&p, &c, &s, &q).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        for (a, b) in got.iter().zip(&want) {
            assert!((*a as f64 - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn lbs_with_one_bone_is_that_rigid_motion() {
        let dev = Device::Cpu;
        let rest = Tensor::new(&[[[1f32, 0.0, 0.0], [0.0, 2.0, 0.0]]], &dev).unwrap();
        let w = Tensor::new(&[[[1f32], [1.0]]], &dev).unwrap();
        let pivot = Tensor::new(&[[[0f32, 0.0, 0.0]]], &dev).unwrap();
        // 90 degrees about z, then +1 in x; identity root.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let lq = Tensor::new(&[[[[h, 0.0, 0.0, h]]]], &dev).unwrap();
        let lt = Tensor::new(&[[[[1f32, 0.0, 0.0]]]], &dev).unwrap();
        let rq = Tensor::new(&[[[1f32, 0.0, 0.0, 0.0]]], &dev).unwrap();
        let rt = Tensor::new(&[[[0f32, 0.0, 0.0]]], &dev).unwrap();
        let out: Vec<f32> = skin_points_lbs(&rest, &w, &pivot, &lq, &lt, &rq, &rt)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let want = [1.0, 1.0, 0.0, -1.0, 0.0, 0.0];
        for (a, b) in out.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{out:?}");
        }
    }

    /// Finite differences agree with autograd through weights and LBS.
    #[test]
    fn gradient_of_the_skinning_layer_matches_finite_differences() {
        let dev = Device::Cpu;
        let rest = Tensor::new(&[[[0.3f32, 0.1, 0.0], [-0.2, 0.2, 0.1], [0.0, -0.3, 0.2]]], &dev).unwrap();
        let centers = candle_core::Var::from_tensor(&Tensor::new(&[[[0.1f32, 0.0, 0.0], [-0.1, 0.1, 0.0]]], &dev).unwrap()).unwrap();
        let scales = Tensor::new(&[[[0.3f32, 0.3, 0.3], [0.2, 0.4, 0.3]]], &dev).unwrap();
        let quats = Tensor::new(&[[[1f32, 0.0, 0.0, 0.0], [0.9, 0.1, 0.0, 0.0]]], &dev).unwrap();
        let quats =
            quat_from_raw(&(quats - Tensor::new(&[1f32, 0.0, 0.0, 0.0], &dev).unwrap().broadcast_as((1, 2, 4)).unwrap()).unwrap()).unwrap();
        let lq = quat_from_raw(&Tensor::new(&[[[[0f32, 0.1, 0.0, 0.2], [0.0, 0.0, 0.3, 0.0]]]], &dev).unwrap()).unwrap();
        let lt = Tensor::new(&[[[[0.1f32, 0.0, 0.0], [0.0, 0.2, 0.0]]]], &dev).unwrap();
        let rq = Tensor::new(&[[[1f32, 0.0, 0.0, 0.0]]], &dev).unwrap();
        let rt = Tensor::new(&[[[0f32, 0.0, 0.1]]], &dev).unwrap();
        let loss = |c: &Tensor| -> f32 {
            let w = gaussian_weights(&rest, c, &scales, &quats).unwrap();
            let x = skin_points_lbs(&rest, &w, c, &lq, &lt, &rq, &rt).unwrap();
            x.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap()
        };
        let w = gaussian_weights(&rest, centers.as_tensor(), &scales, &quats).unwrap();
        let x = skin_points_lbs(&rest, &w, centers.as_tensor(), &lq, &lt, &rq, &rt).unwrap();
        let grads = x.sqr().unwrap().sum_all().unwrap().backward().unwrap();
        let g: Vec<f32> = grads.get(centers.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let base: Vec<f32> = centers.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        for i in 0..base.len() {
            let eps = 1e-3f32;
            let mut plus = base.clone();
            plus[i] += eps;
            let mut minus = base.clone();
            minus[i] -= eps;
            let lp = loss(&Tensor::from_vec(plus, (1, 2, 3), &dev).unwrap());
            let lm = loss(&Tensor::from_vec(minus, (1, 2, 3), &dev).unwrap());
            let fd = (lp - lm) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 2e-2 * (1.0 + fd.abs()),
                "d/dc[{i}]: autograd {} vs finite difference {fd}",
                g[i]
            );
        }
    }
}
