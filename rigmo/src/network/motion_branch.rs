//! Motion branch: frame-to-frame displacements through spatial neighbour attention, bone
//! queries cross-attending to each frame's point features, temporal attention per bone,
//! and the posteriors: local (μ, log σ²) per bone per frame, root per frame (pooled over
//! bones).

use super::layers::{frame_embedding, CrossBlock, LayerNorm, NeighborBlock};
use super::rig_branch::PositionEncoding;
use super::Config;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

pub struct Posterior {
    /// [B, K, T-1, z] each.
    pub local_mu: Tensor,
    pub local_logvar: Tensor,
    /// [B, T-1, zr] each.
    pub root_mu: Tensor,
    pub root_logvar: Tensor,
}

pub struct MotionBranch {
    disp: Linear,
    pos: PositionEncoding,
    frame: Tensor,
    blocks: Vec<NeighborBlock>,
    cross: Vec<CrossBlock>,
    temporal: CrossBlock,
    root_temporal: CrossBlock,
    local_norm: LayerNorm,
    local_head: Linear,
    root_norm: LayerNorm,
    root_head: Linear,
    z_local: usize,
    z_root: usize,
}

impl MotionBranch {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Ok(MotionBranch {
            disp: linear(3, cfg.hidden, vb.pp("disp"))?,
            pos: PositionEncoding::new(cfg, vb.pp("pos"))?,
            frame: frame_embedding(cfg.frames - 1, cfg.hidden, vb.pp("frame"))?,
            blocks: (0..cfg.motion_layers)
                .map(|i| NeighborBlock::new(cfg, vb.pp(format!("blocks.{i}"))))
                .collect::<Result<_>>()?,
            cross: (0..cfg.cross_layers)
                .map(|i| CrossBlock::new(cfg, vb.pp(format!("cross.{i}"))))
                .collect::<Result<_>>()?,
            temporal: CrossBlock::new(cfg, vb.pp("temporal"))?,
            root_temporal: CrossBlock::new(cfg, vb.pp("root_temporal"))?,
            local_norm: LayerNorm::new(cfg.hidden, vb.pp("local_norm"))?,
            local_head: linear(cfg.hidden, 2 * cfg.z_local, vb.pp("local_head"))?,
            root_norm: LayerNorm::new(cfg.hidden, vb.pp("root_norm"))?,
            root_head: linear(cfg.hidden, 2 * cfg.z_root, vb.pp("root_head"))?,
            z_local: cfg.z_local,
            z_root: cfg.z_root,
        })
    }

    /// frames [B, T, N, 3]; neighbors: flat indices for T-1 stacked frames
    /// (`Batch::neighbors_motion`); anchors: flat indices [B·(T-1)·K] into [B·(T-1)·N];
    /// bone_tokens [B, K, H] from the rigging branch.
    pub fn forward(&self, frames: &Tensor, neighbors: &Tensor, slots: usize, anchors: &Tensor, bone_tokens: &Tensor) -> Result<Posterior> {
        let (b, t, n, _) = frames.dims4()?;
        let (_, k, h) = bone_tokens.dims3()?;
        let steps = t - 1;
        let disp = (frames.narrow(1, 1, steps)? - frames.narrow(1, 0, steps)?)?; // [B, T-1, N, 3]
        let rest = frames.narrow(1, 0, 1)?; // [B, 1, N, 3]
        let frame_emb = self.frame.narrow(0, 0, steps)?.reshape((1, steps, 1, h))?;
        let x = self
            .disp
            .forward(&disp)?
            .broadcast_add(&self.pos.forward(&rest)?)?
            .broadcast_add(&frame_emb)?;
        let mut x = x.reshape((b * steps, n, h))?;
        for blk in &self.blocks {
            x = blk.forward(&x, neighbors, slots)?;
        }
        let anchor_feats = x.reshape((b * steps * n, h))?.index_select(anchors, 0)?.reshape((b, steps, k, h))?;
        let mut q = anchor_feats.broadcast_add(&bone_tokens.unsqueeze(1)?)?.reshape((b * steps, k, h))?;
        for blk in &self.cross {
            q = blk.forward(&q, &x)?;
        }
        // Temporal attention within each bone's stream.
        let per_bone = q
            .reshape((b, steps, k, h))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b * k, steps, h))?;
        let per_bone = self.temporal.forward(&per_bone, &per_bone)?;
        let local = self
            .local_head
            .forward(&self.local_norm.forward(&per_bone)?)?
            .reshape((b, k, steps, 2 * self.z_local))?;
        // Root: pooled over bones, then temporal attention.
        let pooled = q.reshape((b, steps, k, h))?.mean(2)?;
        let pooled = self.root_temporal.forward(&pooled, &pooled)?;
        let root = self.root_head.forward(&self.root_norm.forward(&pooled)?)?;
        Ok(Posterior {
            local_mu: local.narrow(D::Minus1, 0, self.z_local)?,
            local_logvar: local.narrow(D::Minus1, self.z_local, self.z_local)?.clamp(-20.0, 20.0)?,
            root_mu: root.narrow(D::Minus1, 0, self.z_root)?,
            root_logvar: root.narrow(D::Minus1, self.z_root, self.z_root)?.clamp(-20.0, 20.0)?,
        })
    }
}
