//! The Motion-DiT: motion latents of the K bone streams and the root stream, projected to
//! width H and stacked into [B, K+1, L, H], denoised by L ISTA blocks conditioned on the
//! rig (A, g), the timestep and the observed frames; outputs the v-prediction in each
//! stream's own latent width.

use super::condition::{ConditionEncoder, RigCondition};
use super::config::DitConfig;
use super::ista::{BlockContext, IstaBlock};
use crate::network::decoder::zero_linear;
use crate::network::layers::{LayerNorm, Mlp};
use candle_core::{Device, Module, Result, Tensor};
use candle_nn::{linear, Linear, VarBuilder};

/// Motion latents of a batch: local [B, K, L, D_dyn], root [B, L, D_root].
#[derive(Clone, Debug)]
pub struct MotionLatents {
    pub local: Tensor,
    pub root: Tensor,
}

impl MotionLatents {
    pub fn map(&self, f: impl Fn(&Tensor) -> Result<Tensor>) -> Result<MotionLatents> {
        Ok(MotionLatents {
            local: f(&self.local)?,
            root: f(&self.root)?,
        })
    }

    pub fn zip(&self, other: &MotionLatents, f: impl Fn(&Tensor, &Tensor) -> Result<Tensor>) -> Result<MotionLatents> {
        Ok(MotionLatents {
            local: f(&self.local, &other.local)?,
            root: f(&self.root, &other.root)?,
        })
    }

    /// Observed frames from `clean`, the rest from `self`; mask [B, L] is 1 where observed.
    pub fn keep_observed(&self, clean: &MotionLatents, mask: &Tensor) -> Result<MotionLatents> {
        let (b, l) = mask.dims2()?;
        let ml = mask.reshape((b, 1, l, 1))?;
        let mr = mask.reshape((b, l, 1))?;
        let keep = |x: &Tensor, c: &Tensor, m: &Tensor| -> Result<Tensor> { x.broadcast_mul(&(1.0 - m)?)? + c.broadcast_mul(m)? };
        Ok(MotionLatents {
            local: keep(&self.local, &clean.local, &ml)?,
            root: keep(&self.root, &clean.root, &mr)?,
        })
    }
}

/// Sinusoidal embedding of `values` → [len, dim] (sin half, cos half).
pub fn sinusoidal(values: &[f64], dim: usize, device: &Device) -> Result<Tensor> {
    let half = dim / 2;
    let mut out = Vec::with_capacity(values.len() * dim);
    for &v in values {
        let row: Vec<f64> = (0..half)
            .map(|i| v * (-(10000f64.ln()) * i as f64 / half.max(1) as f64).exp())
            .collect();
        out.extend(row.iter().map(|a| a.sin() as f32));
        out.extend(row.iter().map(|a| a.cos() as f32));
        out.extend(std::iter::repeat_n(0f32, dim - 2 * half));
    }
    Tensor::from_vec(out, (values.len(), dim), device)
}

pub struct MotionDit {
    pub cfg: DitConfig,
    condition: ConditionEncoder,
    local_in: Linear,
    root_in: Linear,
    observed: Tensor,
    generated: Tensor,
    rest_key: Tensor,
    time: Mlp,
    blocks: Vec<IstaBlock>,
    out_norm: LayerNorm,
    local_out: Linear,
    root_out: Linear,
}

impl MotionDit {
    /// `vae_hidden`, `z_local`, `z_root`: from the RigMo-VAE whose latents this denoises.
    pub fn new(cfg: &DitConfig, vae_hidden: usize, z_local: usize, z_root: usize, vb: VarBuilder) -> Result<Self> {
        let h = cfg.hidden;
        let small = candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        Ok(MotionDit {
            cfg: cfg.clone(),
            condition: ConditionEncoder::new(cfg, vae_hidden, vb.pp("condition"))?,
            local_in: linear(z_local, h, vb.pp("local_in"))?,
            root_in: linear(z_root, h, vb.pp("root_in"))?,
            observed: vb.get_with_hints((1, h), "observed_embedding", small)?,
            generated: vb.get_with_hints((1, h), "generated_embedding", small)?,
            rest_key: vb.get_with_hints((1, h), "rest_embedding", small)?,
            time: Mlp::new(h, h, vb.pp("time"))?,
            blocks: (0..cfg.layers)
                .map(|i| IstaBlock::new(cfg, vb.pp(format!("blocks.{i}"))))
                .collect::<Result<_>>()?,
            out_norm: LayerNorm::new(h, vb.pp("out_norm"))?,
            local_out: zero_linear(h, z_local, vb.pp("local_out"))?,
            root_out: zero_linear(h, z_root, vb.pp("root_out"))?,
        })
    }

    /// Stream tokens [B, S, L, H] of latents, with the stream's condition token added.
    fn tokens(&self, x: &MotionLatents, anchors: &Tensor, global: &Tensor, frame_pos: &Tensor) -> Result<Tensor> {
        let bones = self
            .local_in
            .forward(&x.local.contiguous()?)?
            .broadcast_add(&anchors.unsqueeze(2)?)?;
        let root = self
            .root_in
            .forward(&x.root.contiguous()?)?
            .broadcast_add(&global.unsqueeze(1)?)?
            .unsqueeze(1)?;
        Tensor::cat(&[bones, root], 1)?.broadcast_add(frame_pos)
    }

    /// v̂ for noisy latents `x_t` at diffusion steps `ts` [B]. `clean` holds the observed
    /// frames (read only where `mask` [B, L] is 1); `x_t` must already carry them there.
    pub fn forward(
        &self,
        x_t: &MotionLatents,
        ts: &[usize],
        cond: &RigCondition,
        clean: &MotionLatents,
        mask: &Tensor,
    ) -> Result<MotionLatents> {
        let dev = x_t.local.device();
        let (b, k, l, _) = x_t.local.dims4()?;
        let h = self.cfg.hidden;
        let s = k + 1;
        let (anchors, global) = self.condition.forward(cond, self.cfg.variant)?;
        let frame_pos = sinusoidal(&(0..l).map(|i| i as f64).collect::<Vec<_>>(), h, dev)?.reshape((1, 1, l, h))?;
        let time_in = sinusoidal(&ts.iter().map(|&t| t as f64).collect::<Vec<_>>(), h, dev)?;
        let time = self.time.forward(&time_in)?;
        let condition = Tensor::cat(&[anchors.clone(), global.unsqueeze(1)?], 1)?;
        let mut x = self.tokens(x_t, &anchors, &global, &frame_pos)?;
        let frames = if self.cfg.variant.uses_frames() {
            let m = mask.reshape((b, 1, l, 1))?;
            let flag = m
                .broadcast_mul(&self.observed)?
                .broadcast_add(&(1.0 - &m)?.broadcast_mul(&self.generated)?)?;
            x = x.broadcast_add(&flag)?;
            // Keys: one rest-frame key per stream, then the clean frames; unobserved hidden.
            // Each stream's own condition token (the condition tokens are one per stream).
            let rest = condition.broadcast_add(&self.rest_key)?.unsqueeze(2)?; // [B, S, 1, H]
            let seen = self.tokens(clean, &anchors, &global, &frame_pos)?.broadcast_add(&self.observed)?;
            let keys = Tensor::cat(&[rest, seen], 2)?.reshape((b * s, l + 1, h))?;
            let hide = ((1.0 - mask)? * -1e9)?; // [B, L]
            let bias = Tensor::cat(&[Tensor::zeros((b, 1), mask.dtype(), dev)?, hide], 1)?
                .unsqueeze(1)?
                .broadcast_as((b, s, l + 1))?
                .contiguous()?
                .reshape((b * s, 1, 1, l + 1))?;
            Some((keys, bias))
        } else {
            None
        };
        let ctx = BlockContext {
            time: &time,
            condition: &condition,
            frames: frames.as_ref().map(|(k, b)| (k, b)),
        };
        for blk in &self.blocks {
            x = blk.forward(&x, &ctx)?;
        }
        let y = self.out_norm.forward(&x)?;
        Ok(MotionLatents {
            local: self.local_out.forward(&y.narrow(1, 0, k)?.contiguous()?)?,
            root: self.root_out.forward(&y.narrow(1, k, 1)?.squeeze(1)?.contiguous()?)?,
        })
    }
}
