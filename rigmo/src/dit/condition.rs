//! Condition encoder: static rig cues → K anchor tokens A [B, K, H] and a global token
//! g [B, H], fixed while sampling.
//!
//! Inputs per bone k: the rig branch's latent token (width H_vae), and for the variants
//! that use the decoded rig, the Gaussian centre c_k, its scales s_k, and a summary of
//! the decoded skinning weights: the bone's share of the points Σ_i w_ik / N and the
//! weighted mean of its points Σ_i w_ik v_i / Σ_i w_ik. Raw weights are [N, K] and vary
//! with N, so the encoder reads these per-bone moments instead.

use super::config::{DitConfig, Variant};
use crate::network::layers::{CrossBlock, LayerNorm, Mlp};
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

/// Static rig cues of a batch.
pub struct RigCondition {
    /// [B, K, H_vae] latent bone tokens.
    pub tokens: Tensor,
    /// [B, K, 3] Gaussian centres, [B, K, 3] scales.
    pub centers: Tensor,
    pub scales: Tensor,
    /// [B, N, K] skinning weights on the rest points [B, N, 3].
    pub weights: Tensor,
    pub rest: Tensor,
}

/// Per-bone moments of the weights: [B, K, 4] = (share, weighted mean xyz).
pub fn weight_moments(weights: &Tensor, rest: &Tensor) -> Result<Tensor> {
    let n = weights.dim(1)? as f64;
    let mass = weights.sum(1)?; // [B, K]
    let share = (&mass / n)?.unsqueeze(D::Minus1)?;
    let mean = weights
        .transpose(1, 2)?
        .contiguous()?
        .matmul(rest)?
        .broadcast_div(&(mass + 1e-6)?.unsqueeze(D::Minus1)?)?; // [B, K, 3]
    Tensor::cat(&[share, mean], D::Minus1)
}

pub struct ConditionEncoder {
    token_in: Linear,
    rig_in: Option<Linear>,
    mix: CrossBlock,
    norm: LayerNorm,
    global: Mlp,
}

impl ConditionEncoder {
    pub fn new(cfg: &DitConfig, vae_hidden: usize, vb: VarBuilder) -> Result<Self> {
        let h = cfg.hidden;
        Ok(ConditionEncoder {
            token_in: linear(vae_hidden, h, vb.pp("token_in"))?,
            rig_in: if cfg.variant.uses_decoded_rig() {
                Some(linear(10, h, vb.pp("rig_in"))?)
            } else {
                None
            },
            mix: CrossBlock::with_dims(h, cfg.heads, vb.pp("mix"))?,
            norm: LayerNorm::new(h, vb.pp("norm"))?,
            global: Mlp::new(h, h, vb.pp("global"))?,
        })
    }

    /// → (A [B, K, H], g [B, H]).
    pub fn forward(&self, cond: &RigCondition, variant: Variant) -> Result<(Tensor, Tensor)> {
        let mut a = self.token_in.forward(&cond.tokens)?;
        if let (Some(rig_in), true) = (&self.rig_in, variant.uses_decoded_rig()) {
            let moments = weight_moments(&cond.weights, &cond.rest)?;
            let cues = Tensor::cat(&[&cond.centers, &cond.scales, &moments], D::Minus1)?; // [B, K, 10]
            a = (a + rig_in.forward(&cues)?)?;
        }
        // Bones see each other once, so each anchor knows the figure it belongs to.
        let a = self.mix.forward(&a, &a)?;
        let a = self.norm.forward(&a)?;
        let g = self.global.forward(&a.mean(1)?)?;
        Ok((a, g))
    }
}
