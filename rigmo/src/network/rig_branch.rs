//! Rigging branch: topology-aware attention over the canonical frame, bone tokens at the
//! farthest-point-sampled anchors, cross-attention to the point features, and a head per
//! bone for the Gaussian (Δc, s, q).

use super::decoder::zero_linear;
use super::layers::{CrossBlock, LayerNorm, NeighborBlock};
use super::skinning_layer::quat_from_raw;
use super::Config;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

/// Position encoding: MLP(xyz) + linear(xyz), shared by both branches' inputs.
pub struct PositionEncoding {
    fc1: Linear,
    fc2: Linear,
    lin: Linear,
}

impl PositionEncoding {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Ok(PositionEncoding {
            fc1: linear(3, cfg.hidden, vb.pp("fc1"))?,
            fc2: linear(cfg.hidden, cfg.hidden, vb.pp("fc2"))?,
            lin: linear(3, cfg.hidden, vb.pp("lin"))?,
        })
    }

    /// [.., 3] → [.., H]
    pub fn forward(&self, xyz: &Tensor) -> Result<Tensor> {
        self.fc2.forward(&self.fc1.forward(xyz)?.relu()?)? + self.lin.forward(xyz)?
    }
}

pub struct RigOutput {
    /// [B, K, H] bone tokens after cross-attention.
    pub tokens: Tensor,
    /// [B, K, 3] Gaussian centres, [B, K, 3] scales (standard deviations), [B, K, 4] (w, x, y, z).
    pub centers: Tensor,
    pub scales: Tensor,
    pub quats: Tensor,
}

pub struct RigBranch {
    pos: PositionEncoding,
    blocks: Vec<NeighborBlock>,
    cross: Vec<CrossBlock>,
    head_norm: LayerNorm,
    head1: Linear,
    head2: Linear,
}

impl RigBranch {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Ok(RigBranch {
            pos: PositionEncoding::new(cfg, vb.pp("pos"))?,
            blocks: (0..cfg.rig_layers)
                .map(|i| NeighborBlock::new(cfg, vb.pp(format!("blocks.{i}"))))
                .collect::<Result<_>>()?,
            cross: (0..cfg.cross_layers)
                .map(|i| CrossBlock::new(cfg, vb.pp(format!("cross.{i}"))))
                .collect::<Result<_>>()?,
            head_norm: LayerNorm::new(cfg.hidden, vb.pp("head_norm"))?,
            head1: linear(cfg.hidden, cfg.hidden, vb.pp("head1"))?,
            head2: zero_linear(cfg.hidden, 10, vb.pp("head2"))?,
        })
    }

    /// rest [B, N, 3]; neighbors: flat indices (`Batch::neighbors_rig`); anchors: flat
    /// indices [B·K] into [B·N]; anchor_xyz [B, K, 3].
    pub fn forward(&self, rest: &Tensor, neighbors: &Tensor, slots: usize, anchors: &Tensor, anchor_xyz: &Tensor) -> Result<RigOutput> {
        let (b, n, _) = rest.dims3()?;
        let k = anchor_xyz.dim(1)?;
        let mut x = self.pos.forward(rest)?;
        for blk in &self.blocks {
            x = blk.forward(&x, neighbors, slots)?;
        }
        let h = x.dim(2)?;
        let mut tokens = x.reshape((b * n, h))?.index_select(anchors, 0)?.reshape((b, k, h))?;
        for blk in &self.cross {
            tokens = blk.forward(&tokens, &x)?;
        }
        let raw = self
            .head2
            .forward(&self.head1.forward(&self.head_norm.forward(&tokens)?)?.gelu()?)?;
        // At initialisation: centre on the anchor, σ = 0.08 of the unit cube, identity axes.
        let centers = (anchor_xyz + (raw.narrow(D::Minus1, 0, 3)? * 0.1)?)?;
        let scales = (raw.narrow(D::Minus1, 3, 3)?.exp()? * 0.08)?.clamp(1e-3, 2.0)?;
        let quats = quat_from_raw(&raw.narrow(D::Minus1, 6, 4)?)?;
        Ok(RigOutput {
            tokens,
            centers,
            scales,
            quats,
        })
    }
}
