//! The DiT's data: windows encoded once by a frozen RigMo-VAE into their rig cues and
//! posterior-mean motion latents, kept with the window's points so vertex losses and
//! Chamfer distances can be taken. Everything is in the window's normalised coordinates.

use super::condition::RigCondition;
use super::model::MotionLatents;
use crate::network::data::{batch, Window};
use crate::network::RigMoVae;
use candle_core::{Device, Result, Tensor};

/// One encoded window (batch dimension 1 on every tensor, so windows concatenate).
#[derive(Clone, Debug)]
pub struct LatentWindow {
    /// [1, K, H_vae], [1, K, 3], [1, K, 3], [1, K, 4]
    pub tokens: Tensor,
    pub centers: Tensor,
    pub scales: Tensor,
    pub quats: Tensor,
    /// [1, N, K] top-4 weights, [1, N, 3] rest points.
    pub weights: Tensor,
    pub rest: Tensor,
    /// [1, L, N, 3] frames 1..T-1 (the targets).
    pub frames: Tensor,
    /// Unscaled posterior means: [1, K, L, D_dyn], [1, L, D_root].
    pub latents: MotionLatents,
}

/// Encodes windows (all with the same point count) `chunk` at a time.
pub fn encode_windows(vae: &RigMoVae, windows: &[Window], chunk: usize, device: &Device) -> Result<Vec<LatentWindow>> {
    let mut out = Vec::with_capacity(windows.len());
    for group in windows.chunks(chunk.max(1)) {
        let b = batch(group, vae.cfg.neighbors, device)?;
        let enc = vae.encode(&b)?;
        let weights = enc.weights(4)?;
        let t = b.frames.dim(1)?;
        let targets = b.frames.narrow(1, 1, t - 1)?;
        for i in 0..group.len() {
            let one = |x: &Tensor| x.narrow(0, i, 1)?.contiguous()?.detach().copy();
            out.push(LatentWindow {
                tokens: one(&enc.rig.tokens)?,
                centers: one(&enc.rig.centers)?,
                scales: one(&enc.rig.scales)?,
                quats: one(&enc.rig.quats)?,
                weights: one(&weights)?,
                rest: one(&enc.rest)?,
                frames: one(&targets)?,
                latents: MotionLatents {
                    local: one(&enc.post.local_mu)?,
                    root: one(&enc.post.root_mu)?,
                },
            });
        }
    }
    Ok(out)
}

/// A batch of windows with the same point count: (rig condition, latents, target frames).
pub fn stack(windows: &[&LatentWindow]) -> Result<(RigCondition, MotionLatents, Tensor)> {
    let cat = |f: &dyn Fn(&LatentWindow) -> &Tensor| Tensor::cat(&windows.iter().map(|w| f(w)).collect::<Vec<_>>(), 0);
    Ok((
        RigCondition {
            tokens: cat(&|w| &w.tokens)?,
            centers: cat(&|w| &w.centers)?,
            scales: cat(&|w| &w.scales)?,
            weights: cat(&|w| &w.weights)?,
            rest: cat(&|w| &w.rest)?,
        },
        MotionLatents {
            local: cat(&|w| &w.latents.local)?,
            root: cat(&|w| &w.latents.root)?,
        },
        cat(&|w| &w.frames)?,
    ))
}

/// Root-mean-square of the local and root latents over `windows`: the scales that give
/// the diffusion unit-spread data.
pub fn latent_scales(windows: &[LatentWindow]) -> Result<(f64, f64)> {
    let (mut sl, mut nl, mut sr, mut nr) = (0.0, 0usize, 0.0, 0usize);
    for w in windows {
        sl += w.latents.local.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        nl += w.latents.local.elem_count();
        sr += w.latents.root.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        nr += w.latents.root.elem_count();
    }
    let rms = |s: f64, n: usize| if n == 0 || s <= 0.0 { 1.0 } else { (s / n as f64).sqrt() };
    Ok((rms(sl, nl), rms(sr, nr)))
}
