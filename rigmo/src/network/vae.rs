//! The RigMo-VAE: rigging branch → Gaussian bones and weights; motion branch → posteriors;
//! decoders → per-bone and root SE(3) per frame; differentiable LBS reconstructs frames
//! 1..T-1 from frame 0.

use super::data::{Batch, Rng};
use super::decoder::Decoder;
use super::motion_branch::{MotionBranch, Posterior};
use super::rig_branch::{RigBranch, RigOutput};
use super::skinning_layer::{gaussian_weights, skin_points_lbs, top_k_weights};
use super::Config;
use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

pub struct VaeOutput {
    /// [B, K, 3], [B, K, 3], [B, K, 4]
    pub centers: Tensor,
    pub scales: Tensor,
    pub quats: Tensor,
    /// [B, N, K]
    pub weights: Tensor,
    /// [B, T-1, K, 4], [B, T-1, K, 3], [B, T-1, 4], [B, T-1, 3]
    pub local_q: Tensor,
    pub local_t: Tensor,
    pub root_q: Tensor,
    pub root_t: Tensor,
    /// [B, T-1, N, 3] reconstruction of frames 1..T-1.
    pub recon: Tensor,
    /// Mean KL of the local and root posteriors (summed).
    pub kl: Tensor,
}

/// What the encoder gives: the rest frame [B, N, 3], the rigging branch's bone tokens and
/// Gaussians, and the motion posteriors.
pub struct Encoded {
    pub rest: Tensor,
    pub rig: RigOutput,
    pub post: Posterior,
}

impl Encoded {
    /// [B, N, K] the Gaussian bones' skinning weights on the rest points, top `keep`.
    pub fn weights(&self, keep: usize) -> Result<Tensor> {
        top_k_weights(
            &gaussian_weights(&self.rest, &self.rig.centers, &self.rig.scales, &self.rig.quats)?,
            keep,
        )
    }
}

pub struct RigMoVae {
    pub cfg: Config,
    rig: RigBranch,
    motion: MotionBranch,
    decoder: Decoder,
}

fn kl_mean(mu: &Tensor, logvar: &Tensor) -> Result<Tensor> {
    // −½ (1 + log σ² − μ² − σ²), averaged over elements.
    (((logvar + 1.0)? - mu.sqr()?)? - logvar.exp()?)?.mean_all()? * -0.5
}

impl RigMoVae {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Ok(RigMoVae {
            cfg: cfg.clone(),
            rig: RigBranch::new(cfg, vb.pp("rig"))?,
            motion: MotionBranch::new(cfg, vb.pp("motion"))?,
            decoder: Decoder::new(cfg, vb.pp("decoder"))?,
        })
    }

    /// The rigging branch and the motion posteriors of a batch, without sampling.
    pub fn encode(&self, batch: &Batch) -> Result<Encoded> {
        let rest = batch.frames.narrow(1, 0, 1)?.squeeze(1)?;
        let rig = self
            .rig
            .forward(&rest, &batch.neighbors_rig, batch.slots, &batch.anchors_rig, &batch.anchor_xyz)?;
        let post = self.motion.forward(
            &batch.frames,
            &batch.neighbors_motion,
            batch.slots,
            &batch.anchors_motion,
            &rig.tokens,
        )?;
        Ok(Encoded { rest, rig, post })
    }

    /// Decodes motion latents z_local [B, K, L, z] and z_root [B, L, zr] to
    /// ([B, L, K, 4], [B, L, K, 3], [B, L, 4], [B, L, 3]).
    pub fn decode_motion(&self, z_local: &Tensor, z_root: &Tensor) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
        self.decoder.forward(z_local, z_root)
    }

    /// `noise`: draw z from the posterior with this generator (training) instead of
    /// taking the mean. `top4`: keep four weights per point in the loop (the last part of
    /// training).
    pub fn forward(&self, batch: &Batch, mut noise: Option<&mut Rng>, top4: bool) -> Result<VaeOutput> {
        let Encoded { rest, rig, post } = self.encode(batch)?;
        let mut draw = |mu: &Tensor, logvar: &Tensor| -> Result<Tensor> {
            match noise.as_deref_mut() {
                Some(rng) => {
                    let eps = rng.normal_like(mu)?;
                    mu + (logvar * 0.5)?.exp()?.mul(&eps)?
                }
                None => Ok(mu.clone()),
            }
        };
        let z_local = draw(&post.local_mu, &post.local_logvar)?;
        let z_root = draw(&post.root_mu, &post.root_logvar)?;
        let (local_q, local_t, root_q, root_t) = self.decoder.forward(&z_local, &z_root)?;
        let mut weights = gaussian_weights(&rest, &rig.centers, &rig.scales, &rig.quats)?;
        if top4 {
            weights = top_k_weights(&weights, 4)?;
        }
        let recon = skin_points_lbs(&rest, &weights, &rig.centers, &local_q, &local_t, &root_q, &root_t)?;
        let kl = (kl_mean(&post.local_mu, &post.local_logvar)? + kl_mean(&post.root_mu, &post.root_logvar)?)?;
        Ok(VaeOutput {
            centers: rig.centers,
            scales: rig.scales,
            quats: rig.quats,
            weights,
            local_q,
            local_t,
            root_q,
            root_t,
            recon,
            kl,
        })
    }
}
