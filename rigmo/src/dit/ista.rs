//! One interleaved spatio-temporal attention (ISTA) block. Index letters: b = batch,
//! s = stream (K bones, then the root), l = latent frame, h = width.
//!
//! Pre-norm residual steps: timestep shift; spatial attention within a frame across the
//! K + 1 streams; temporal attention within a stream across frames; cross-attention to
//! the condition tokens (A, g); frame-level cross-attention from every frame of a stream
//! to that stream's observed frames (hidden by the mask bias); MLP.

use super::config::DitConfig;
use crate::network::layers::{Attention, LayerNorm, Mlp};
use candle_core::{Module, Result, Tensor};
use candle_nn::{linear, Linear, VarBuilder};

/// What every block reads besides the tokens.
pub struct BlockContext<'a> {
    /// [B, H] timestep embedding.
    pub time: &'a Tensor,
    /// [B, K+1, H] anchor tokens then the global token.
    pub condition: &'a Tensor,
    /// [B·S, L+1, H] frame keys: a rest-frame key, then the clean observed frames; and
    /// the additive bias [B·S, 1, 1, L+1] that hides unobserved ones. None: the variant
    /// without the frame pathway.
    pub frames: Option<(&'a Tensor, &'a Tensor)>,
}

pub struct IstaBlock {
    time: Linear,
    norm_spatial: LayerNorm,
    spatial: Attention,
    norm_temporal: LayerNorm,
    temporal: Attention,
    norm_cond: LayerNorm,
    cond: Attention,
    frame: Option<(LayerNorm, Attention)>,
    norm_mlp: LayerNorm,
    mlp: Mlp,
}

impl IstaBlock {
    pub fn new(cfg: &DitConfig, vb: VarBuilder) -> Result<Self> {
        let (h, heads) = (cfg.hidden, cfg.heads);
        Ok(IstaBlock {
            time: linear(h, h, vb.pp("time"))?,
            norm_spatial: LayerNorm::new(h, vb.pp("norm_spatial"))?,
            spatial: Attention::with_dims(h, heads, vb.pp("spatial"))?,
            norm_temporal: LayerNorm::new(h, vb.pp("norm_temporal"))?,
            temporal: Attention::with_dims(h, heads, vb.pp("temporal"))?,
            norm_cond: LayerNorm::new(h, vb.pp("norm_cond"))?,
            cond: Attention::with_dims(h, heads, vb.pp("cond"))?,
            frame: if cfg.variant.uses_frames() {
                Some((
                    LayerNorm::new(h, vb.pp("norm_frame"))?,
                    Attention::with_dims(h, heads, vb.pp("frame"))?,
                ))
            } else {
                None
            },
            norm_mlp: LayerNorm::new(h, vb.pp("norm_mlp"))?,
            mlp: Mlp::new(h, h, vb.pp("mlp"))?,
        })
    }

    /// x [B, S, L, H] → [B, S, L, H].
    pub fn forward(&self, x: &Tensor, ctx: &BlockContext) -> Result<Tensor> {
        let (b, s, l, h) = x.dims4()?;
        let x = x.broadcast_add(&self.time.forward(ctx.time)?.reshape((b, 1, 1, h))?)?;
        // Spatial: [B·L, S, H].
        let xs = x.transpose(1, 2)?.contiguous()?.reshape((b * l, s, h))?;
        let y = self.norm_spatial.forward(&xs)?;
        let xs = (&xs + self.spatial.forward(&y, &y)?)?;
        // Temporal: [B·S, L, H].
        let xt = xs.reshape((b, l, s, h))?.transpose(1, 2)?.contiguous()?.reshape((b * s, l, h))?;
        let y = self.norm_temporal.forward(&xt)?;
        let xt = (&xt + self.temporal.forward(&y, &y)?)?;
        // Condition tokens: [B, S·L, H] to [B, K+1, H].
        let xc = xt.reshape((b, s * l, h))?;
        let xc = (&xc + self.cond.forward(&self.norm_cond.forward(&xc)?, ctx.condition)?)?;
        let mut xf = xc.reshape((b * s, l, h))?;
        if let (Some((norm, attn)), Some((keys, bias))) = (&self.frame, ctx.frames) {
            xf = (&xf + attn.forward_biased(&norm.forward(&xf)?, keys, Some(bias))?)?;
        }
        let xf = (&xf + self.mlp.forward(&self.norm_mlp.forward(&xf)?)?)?;
        xf.reshape((b, s, l, h))
    }
}
