//! Rig-motion decoders: z_local → (q, t) per bone per frame, z_root → (q, t) per frame.
//! The last layers start at zero, so an untrained decoder outputs identity motion.

use super::layers::LayerNorm;
use super::skinning_layer::quat_from_raw;
use super::Config;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

pub fn zero_linear(inp: usize, out: usize, vb: VarBuilder) -> Result<Linear> {
    let w = vb.get_with_hints((out, inp), "weight", candle_nn::Init::Const(0.0))?;
    let b = vb.get_with_hints(out, "bias", candle_nn::Init::Const(0.0))?;
    Ok(Linear::new(w, Some(b)))
}

struct MotionHead {
    fc1: Linear,
    norm: LayerNorm,
    fc2: Linear,
}

impl MotionHead {
    fn new(z: usize, hidden: usize, vb: VarBuilder) -> Result<Self> {
        Ok(MotionHead {
            fc1: linear(z, hidden, vb.pp("fc1"))?,
            norm: LayerNorm::new(hidden, vb.pp("norm"))?,
            fc2: zero_linear(hidden, 7, vb.pp("fc2"))?,
        })
    }

    /// [.., z] → (quaternion [.., 4] w-first, translation [.., 3])
    fn forward(&self, z: &Tensor) -> Result<(Tensor, Tensor)> {
        let raw = self.fc2.forward(&self.norm.forward(&self.fc1.forward(z)?.gelu()?)?)?;
        let q = quat_from_raw(&raw.narrow(D::Minus1, 0, 4)?)?;
        let t = raw.narrow(D::Minus1, 4, 3)?;
        Ok((q, t))
    }
}

pub struct Decoder {
    local: MotionHead,
    root: MotionHead,
}

impl Decoder {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Ok(Decoder {
            local: MotionHead::new(cfg.z_local, cfg.hidden, vb.pp("local"))?,
            root: MotionHead::new(cfg.z_root, cfg.hidden, vb.pp("root"))?,
        })
    }

    /// z_local [B, K, T-1, z] → ([B, T-1, K, 4], [B, T-1, K, 3]);
    /// z_root [B, T-1, zr] → ([B, T-1, 4], [B, T-1, 3]).
    pub fn forward(&self, z_local: &Tensor, z_root: &Tensor) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
        let (lq, lt) = self.local.forward(&z_local.transpose(1, 2)?.contiguous()?)?;
        let (rq, rt) = self.root.forward(z_root)?;
        Ok((lq, lt, rq, rt))
    }
}
